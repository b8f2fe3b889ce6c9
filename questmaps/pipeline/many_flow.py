"""The Prefect flow of ``questmaps map-many``: one task per scan, on the chosen task runner.

``map_many`` lists the scans (refusing a missing or empty folder before anything starts), hashes
the run's settings once, submits ``map_scan`` (``questmaps.pipeline.many``) for every scan to the
runner of ``questmaps.scaleout.task_runner`` and shows a progress bar as scans finish.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

# Quiet and patient unless the user's environment says otherwise: the local Prefect server can
# take longer than Prefect's 20 s to start on a busy machine.
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")

from prefect import flow, task
from prefect.cache_policies import NO_CACHE
from prefect.futures import as_completed

from questmaps.config import Config
from questmaps.pipeline.many import (
    ManyResult,
    MapOptions,
    ScanResult,
    finished_row,
    list_scans,
    map_scan,
    run_key,
    scan_name,
)
from questmaps.scaleout import check_scheduler, describe_runner, task_runner


# Resuming is the bundle's stamp (map_many.json), so Prefect keeps no result cache of its own.
@task(name="map-scan", cache_policy=NO_CACHE, persist_result=False, retries=0)
def map_scan_task(scan: str, out_dir: str, config: Config, options: MapOptions, key: str) -> ScanResult:
    return map_scan(Path(scan), Path(out_dir), config=config, options=options, key=key)


@flow(name="map-many", validate_parameters=False, persist_result=False)
def map_many_flow(scans: list[str], out_dir: str, config: Config, options: MapOptions, key: str,
                  progress: bool = True, finished: int = 0) -> list[ScanResult]:
    """Map ``scans`` (those not ``finished`` already, shown on the bar as done); their rows."""
    submitted = [map_scan_task.submit(s, out_dir, config, options, key) for s in scans]
    futures = {fut.task_run_id: scan_name(Path(s)) for fut, s in zip(submitted, scans)}
    rows: list[ScanResult] = []
    bar = _progress_bar(progress)
    with bar:
        job = bar.add_task("mapping", total=len(scans) + finished, completed=finished,
                           last=f"{finished} finished before" if finished else "")
        for fut in as_completed(submitted):
            row = fut.result(raise_on_failure=False)
            if not isinstance(row, ScanResult):  # the task itself crashed (a worker died, ...)
                row = ScanResult(futures[fut.task_run_id], "failed", error=_one_line(row))
            rows.append(row)
            bar.update(job, advance=1, last=f"{row.scan} {row.status}")
    order = {name: i for i, name in enumerate(futures.values())}
    return sorted(rows, key=lambda r: order.get(r.scan, len(order)))


def map_many(scans_dir: Path, out: Path, *, config: Config, options: MapOptions | None = None,
             scheduler: str | None = None, workers: int = 1, processes: bool = False,
             progress: bool = True) -> ManyResult:
    """Map every scan of ``scans_dir`` into ``out/<scan name>/``; their rows, in scan order.

    scheduler / workers / processes: where the tasks run (``questmaps.scaleout.task_runner``).
    Raises InputError (before any work) for a missing or empty folder or an unreachable scheduler.
    """
    options = options or MapOptions()
    scans = list_scans(Path(scans_dir))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if scheduler:
        check_scheduler(scheduler)
    t0 = time.perf_counter()
    key = run_key(config, options)
    # Finished bundles are found here, so a rerun starts no cluster for them (and none at all
    # when everything is done); map_scan checks again on the worker.
    done = {s: finished_row(s, out, key) for s in scans}
    todo = [s for s in scans if done[s] is None]
    rows, engine = [], "nothing to map"
    if todo:
        runner = task_runner(scheduler=scheduler, workers=workers if scheduler else min(workers, len(todo)),
                             processes=processes)
        engine = describe_runner(runner)
        _quiet_dask()
        with _one_api_for_local_workers(runner):
            rows = map_many_flow.with_options(task_runner=runner)(
                [str(s.resolve()) for s in todo], str(out.resolve()), config, options, key, progress,
                len(scans) - len(todo))
    by_name = {r.scan: r for r in rows} | {r.scan: r for r in done.values() if r is not None}
    rows = [by_name[scan_name(s)] for s in scans]
    counts = {k: sum(r.status == k for r in rows) for k in ("mapped", "skipped", "failed")}
    return ManyResult(rows=rows, engine=engine, seconds=time.perf_counter() - t0,
                      counts={k: v for k, v in counts.items() if v})


@contextmanager
def _one_api_for_local_workers(runner):
    """LocalCluster worker processes report their task runs to this process's Prefect API.

    A process without ``PREFECT_API_URL`` starts a local Prefect server of its own; each worker
    process would start one (tens of seconds on two cores, all on one database). So the API this
    process uses, its own local server if need be, goes to the workers in their environment.
    Workers of a remote scheduler get nothing: a 127.0.0.1 address means their own machine
    (give them ``PREFECT_API_URL`` of a server they can reach; README, "Mapping many scans")."""
    kwargs = getattr(runner, "cluster_kwargs", None)
    if getattr(runner, "address", None) or kwargs is None or not kwargs.get("processes", True):
        yield
        return
    from prefect.settings import PREFECT_API_URL

    url = PREFECT_API_URL.value()
    if not url:
        from prefect.server.api.server import SubprocessASGIServer

        server = SubprocessASGIServer()  # the one this process's own flow run then uses
        server.start()
        url = server.api_url
    before = os.environ.get("PREFECT_API_URL")
    os.environ["PREFECT_API_URL"] = url
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("PREFECT_API_URL", None)
        else:
            os.environ["PREFECT_API_URL"] = before


def _progress_bar(show: bool):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("{task.fields[last]}"), disable=not show)


def _one_line(exc: object) -> str:
    text = f"{exc.__class__.__name__}: {exc}" if isinstance(exc, BaseException) else str(exc)
    return text.strip().splitlines()[0] if text.strip() else exc.__class__.__name__


def _quiet_dask() -> None:
    # Worker shutdown chatter ("still alive after 4 s, killing") is not the user's business.
    import logging

    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.ERROR)
