"""A folder of scans -> one map bundle per scan, in parallel, resuming (``questmaps map-many``).

Each scan is mapped by ``questmaps.pipeline.map_scene`` with the arguments ``questmaps map``
would get, as one Prefect task; the tasks run where ``questmaps.scaleout.task_runner`` says (a
Dask scheduler, a LocalCluster of N workers, or one after another here).

Resuming: a finished bundle ``OUT/<scan>/`` holds ``map_many.json`` (written after the bundle,
atomically) with the content hash of the scan's files and of the run's settings (params, the
chosen segmenter and labeler checkpoints) and the size of every bundle file. A scan is skipped
when that stamp matches and its files are all there; otherwise it is mapped again: a bundle of
other inputs, a bundle without a stamp (the run stopped between the bundle and its stamp), a
damaged one. Bundles are written under a temporary name and renamed (``write_bundle``), and
temporary folders left by a killed run are removed before a scan is redone.

A scan that fails is reported in its row of the summary; the others still run.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from questmaps.config import Config
from questmaps.errors import InputError, QuestmapsError
from questmaps.io.atomic import atomic_path
from questmaps.io.pointcloud import READ_SUFFIXES
from questmaps.io.scene_folder import is_scene_folder

STAMP = "map_many.json"
# Params sections that do not change a map (the generator's, the importer's, the viewer's).
IGNORED_SECTIONS = ("synth", "synth_extra", "dataset", "serve")


@dataclass(frozen=True)
class MapOptions:
    """What ``questmaps map`` takes besides the input and ``--out``; None: the params' choice."""

    segmenter: str | None = None
    checkpoint: str | None = None
    labeler_checkpoint: str | None = None
    pictures: bool = True
    units: str = "auto"


@dataclass
class ScanResult:
    """One scan's row: status ``mapped`` | ``skipped`` | ``failed``; seconds of this run."""

    scan: str
    status: str
    seconds: float = 0.0
    rooms: int | None = None
    doorways: int | None = None
    objects: int | None = None
    error: str = ""
    worker: str = ""


@dataclass
class ManyResult:
    rows: list[ScanResult]
    engine: str
    seconds: float
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def failed(self) -> int:
        return sum(r.status == "failed" for r in self.rows)


def list_scans(scans_dir: Path) -> list[Path]:
    """The scans in ``scans_dir``: its scene folders and point-cloud files, by name.

    Raises InputError for a missing folder, a file, or a folder without scans."""
    scans_dir = Path(scans_dir)
    if not scans_dir.exists():
        raise InputError("scans folder not found", scans_dir)
    if not scans_dir.is_dir():
        raise InputError("not a folder (expected a folder of scene folders or point-cloud files)", scans_dir)
    scans = sorted(p for p in scans_dir.iterdir() if not p.name.startswith(".") and (
        (p.is_dir() and is_scene_folder(p)) or (p.is_file() and p.suffix.lower() in READ_SUFFIXES)))
    if not scans:
        raise InputError("no scans inside (expected scene folders with scene.json, or point-cloud "
                         f"files: {', '.join(READ_SUFFIXES)})", scans_dir)
    names = [scan_name(p) for p in scans]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"two scans would write the same bundle {dup[0]!r} (rename one)", scans_dir)
    return scans


def scan_name(scan: Path) -> str:
    """The bundle folder name of a scan: a scene folder's name, a point-cloud file's stem."""
    return scan.name if scan.is_dir() else scan.stem


def _hash_file(h, path: Path) -> None:
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)


def content_hash(path: Path) -> str:
    """sha256 of a file's bytes, or of a folder's relative file names and their bytes."""
    h = hashlib.sha256()
    if path.is_dir():
        for f in sorted(p for p in path.rglob("*") if p.is_file()):
            h.update(f.relative_to(path).as_posix().encode() + b"\0")
            _hash_file(h, f)
            h.update(b"\0")
    else:
        _hash_file(h, path)
    return h.hexdigest()


def run_key(config: Config, options: MapOptions) -> str:
    """Hash of everything besides the scan that a bundle depends on: the params (sections that
    map a scene), the options and the content of the model checkpoints they choose."""
    from questmaps import __version__
    from questmaps.label.build import default_labeler_checkpoint
    from questmaps.segment.build import default_segmenter_checkpoint

    sections = {k: v for k, v in config.to_dict().items() if k not in IGNORED_SECTIONS}
    models = {}
    seg = options.segmenter or config.map.segmenter
    if seg in ("maskrcnn", "hybrid"):
        models["segmenter"] = Path(options.checkpoint) if options.checkpoint else default_segmenter_checkpoint(config)
    models["labeler"] = (Path(options.labeler_checkpoint) if options.labeler_checkpoint
                         else default_labeler_checkpoint(config))
    doc = {"version": __version__, "params": sections, "options": options.__dict__,
           "models": {k: content_hash(p) if p.is_file() else f"missing:{p}" for k, p in models.items()}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def is_finished(bundle: Path, inputs_hash: str) -> bool:
    """``bundle`` holds a stamp for ``inputs_hash`` and every file the stamp lists, at its size."""
    try:
        stamp = json.loads((bundle / STAMP).read_text())
    except (OSError, ValueError):
        return False
    if stamp.get("inputs_hash") != inputs_hash:
        return False
    files = stamp.get("files") or {}
    for rel, size in files.items():
        f = bundle / rel
        if not f.is_file() or f.stat().st_size != size:
            return False
    return bool(files)


def _remove_leftovers(out_dir: Path, name: str) -> None:
    """Temporary folders a killed run left next to the bundle (``write_bundle``'s ``.<name>.*``)."""
    for p in out_dir.glob(f".{name}.*"):
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


def inputs_hash(scan: Path, key: str) -> str:
    """What a scan's bundle depends on: ``key`` (``run_key``) and the scan's content."""
    return hashlib.sha256(f"{key}:{content_hash(Path(scan))}".encode()).hexdigest()


def finished_row(scan: Path, out_dir: Path, key: str) -> ScanResult | None:
    """The ``skipped`` row of a scan whose finished bundle is in ``out_dir`` (what a killed write
    left beside it is removed); else None (also when the scan cannot be read: mapping it then
    says why)."""
    t0 = time.perf_counter()
    name = scan_name(Path(scan))
    try:
        if not is_finished(Path(out_dir) / name, inputs_hash(scan, key)):
            return None
        _remove_leftovers(Path(out_dir), name)
        stamp = json.loads((Path(out_dir) / name / STAMP).read_text())
    except (OSError, ValueError):
        return None
    return ScanResult(name, "skipped", time.perf_counter() - t0, worker=socket.gethostname(), **_counts(stamp))


def map_scan(scan: Path, out_dir: Path, *, config: Config, options: MapOptions, key: str) -> ScanResult:
    """Map one scan into ``out_dir/<scan name>/`` unless its finished bundle is there already.

    Never raises for the scan's own problems: a failure is a row with status ``failed`` and the
    one-line error (``QuestmapsError``'s message; else the exception's type and message)."""
    from questmaps.pipeline.map_scene import map_scene

    scan, out_dir = Path(scan), Path(out_dir)
    name = scan_name(scan)
    bundle = out_dir / name
    worker = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        digest = inputs_hash(scan, key)
        _remove_leftovers(out_dir, name)
        if is_finished(bundle, digest):
            return ScanResult(name, "skipped", time.perf_counter() - t0, worker=worker,
                              **_counts(json.loads((bundle / STAMP).read_text())))
        (bundle / STAMP).unlink(missing_ok=True)
        summary = _first_alone(lambda: map_scene(
            scan, out=bundle, config=config, segmenter=options.segmenter, checkpoint=options.checkpoint,
            labeler_checkpoint=options.labeler_checkpoint, pictures=options.pictures, progress=False,
            units=options.units))
        counts = {"rooms": summary.rooms, "doorways": summary.transitions, "objects": summary.objects}
        files = {p.relative_to(bundle).as_posix(): p.stat().st_size
                 for p in sorted(bundle.rglob("*")) if p.is_file() and p.name != STAMP}
        with atomic_path(bundle / STAMP) as tmp:
            tmp.write_text(json.dumps({"scan": scan.name, "inputs_hash": digest, "counts": counts,
                                       "files": files}, indent=1, sort_keys=True) + "\n")
        return ScanResult(name, "mapped", time.perf_counter() - t0, worker=worker, **counts)
    except QuestmapsError as exc:
        return ScanResult(name, "failed", time.perf_counter() - t0, error=str(exc), worker=worker)
    except Exception as exc:  # noqa: BLE001 - one scan's bug must not stop the others; reported in its row
        return ScanResult(name, "failed", time.perf_counter() - t0, worker=worker,
                          error=f"{exc.__class__.__name__}: {exc}")


_first_lock = threading.Lock()
_warm = threading.Event()


def _first_alone(run):
    """``run()``; until one has succeeded in this process, one at a time. Worker threads sharing
    a process would otherwise race through the first, lazy imports of the models' libraries
    (transformers raises ImportError when two threads import it at once)."""
    if _warm.is_set():
        return run()
    with _first_lock:
        if _warm.is_set():
            return run()
        result = run()
        _warm.set()
        return result


def _counts(stamp: dict) -> dict:
    c = stamp.get("counts") or {}
    return {k: c.get(k) for k in ("rooms", "doorways", "objects")}


def summary_table(result: ManyResult, out_dir: Path):
    """A rich Table: one row per scan (status, rooms, doorways, objects, seconds, error)."""
    from rich.table import Table

    t = Table(title=f"map-many -> {out_dir} ({result.engine})")
    for col in ("scan", "status", "rooms", "doorways", "objects", "seconds", "note"):
        t.add_column(col, justify="right" if col in ("rooms", "doorways", "objects", "seconds") else "left")
    style = {"mapped": "green", "skipped": "cyan", "failed": "red"}
    for r in result.rows:
        t.add_row(r.scan, f"[{style[r.status]}]{r.status}[/]", *("" if v is None else str(v)
                  for v in (r.rooms, r.doorways, r.objects)), f"{r.seconds:.1f}", r.error)
    counts = ", ".join(f"{n} {k}" for k, n in result.counts.items())
    t.caption = f"{len(result.rows)} scans: {counts} in {result.seconds:.1f} s"
    return t
