"""Where per-scene Prefect tasks run: a Dask cluster (``prefect-dask``) or local threads.

One scheduler address decides it everywhere: ``questmaps map-many --scheduler tcp://host:8786``
and the DVC stages' per-scene flows (``flows/synth.py``, ``flows/rasterize.py``) read
``$QUESTMAPS_DASK_SCHEDULER``. Without an address, ``map-many --workers N`` (N > 1) starts a
temporary ``distributed.LocalCluster`` of N single-threaded workers for the run (threads of this
process; ``--processes`` for worker processes), and
N = 1 runs the scans one after another in this process (no cluster to start: the baseline).

A cluster of many machines: ``dask scheduler`` on one, ``dask worker tcp://<it>:8786`` on each
(README, "Mapping many scans"). Prefect task runs report to the Prefect API the client uses; for
workers on other machines that must be a server they can reach (``PREFECT_API_URL``).
"""

from __future__ import annotations

import logging
import os
import socket
from urllib.parse import urlsplit

from questmaps.errors import InputError

SCHEDULER_ENV = "QUESTMAPS_DASK_SCHEDULER"


def check_scheduler(address: str, *, timeout_s: float = 5.0) -> str:
    """``address`` (``tcp://host:port``; a bare ``host:port`` gets ``tcp://``) once a TCP
    connection to it opens; else InputError naming it (instead of the client's long wait)."""
    address = address.strip()
    if "://" not in address:
        address = f"tcp://{address}"
    parts = urlsplit(address)
    if parts.scheme not in ("tcp", "tls") or not parts.hostname or parts.port is None:
        raise InputError(f"not a Dask scheduler address {address!r} (expected tcp://host:port)")
    try:
        with socket.create_connection((parts.hostname, parts.port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise InputError(f"Dask scheduler {address} is not reachable ({exc.__class__.__name__}); "
                         "start one with `dask scheduler`") from None
    return address


def task_runner(*, scheduler: str | None = None, workers: int = 1, processes: bool = False):
    """The Prefect task runner for a batch of per-scene tasks.

    scheduler: a running Dask scheduler (``tcp://host:port``): tasks go to its workers.
    workers: without a scheduler, > 1 starts a LocalCluster of that many one-thread workers:
        threads of this process (default; nothing to start, and the heavy steps run in numpy /
        torch code that releases the interpreter lock), or with ``processes`` worker processes
        (each imports and loads the models again: on two busy cores that start-up cost more
        than the parallelism gave); 1 runs tasks one at a time here.
    """
    if scheduler:
        from prefect_dask import DaskTaskRunner

        return DaskTaskRunner(address=check_scheduler(scheduler))
    if workers > 1:
        from prefect_dask import DaskTaskRunner

        return DaskTaskRunner(cluster_kwargs={
            "n_workers": int(workers), "threads_per_worker": 1, "processes": processes,
            "dashboard_address": None, "silence_logs": logging.ERROR,
        })
    from prefect.task_runners import ThreadPoolTaskRunner

    return ThreadPoolTaskRunner(max_workers=1)


def scene_task_runner(max_workers: int = 2):
    """What a DVC stage's per-scene flow runs on: the Dask scheduler at
    ``$QUESTMAPS_DASK_SCHEDULER`` when it is set, else ``max_workers`` local threads."""
    address = os.environ.get(SCHEDULER_ENV, "").strip()
    if address:
        return task_runner(scheduler=address)
    from prefect.task_runners import ThreadPoolTaskRunner

    return ThreadPoolTaskRunner(max_workers=max_workers)


def describe_runner(runner) -> str:
    """One line for a summary: ``dask tcp://...``, ``dask LocalCluster of 2 workers``, ``1 thread``."""
    address = getattr(runner, "address", None)
    if address:
        return f"dask {address}"
    kwargs = getattr(runner, "cluster_kwargs", None)
    if kwargs is not None:
        kind = "processes" if kwargs.get("processes", True) else "threads"
        return f"dask LocalCluster of {kwargs.get('n_workers')} workers ({kind})"
    n = getattr(runner, "_max_workers", None) or 1
    return f"{n} local thread{'s' if n != 1 else ''}"
