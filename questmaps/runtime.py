"""Where the networks run at map and query time: ONNX Runtime (default on CPU) or torch.

Training, evaluation on a GPU and every checkpoint stay torch. At map time, importing torch and
torchvision costs 5-6 s of CPU on every start of ``questmaps map`` / ``query``, more than the
mapping of a 10-room house itself; ONNX Runtime imports in a fraction of a second and runs the
same networks on the CPU as fast. So each checkpoint a map needs is exported to ONNX once (that
one run imports torch), the file is kept in the cache below under the SHA-256 of the checkpoint's
bytes and the exporter's version, and later runs load the ONNX file without importing torch. A
retrained or replaced checkpoint has another hash and is exported again; nothing is ever stale.

``runtime`` (``map.runtime`` in params.yaml): ``auto`` = ONNX Runtime when ``onnxruntime`` is
importable, else torch; ``onnx`` = ONNX Runtime or an error; ``torch`` = torch as before.

Cache folder: ``$QUESTMAPS_CACHE`` when set, else ``$XDG_CACHE_HOME/questmaps``, else
``~/.cache/questmaps``; the ONNX files are under its ``onnx/``, and the graphs ONNX Runtime
optimised from them on this machine under ``onnx/optimised/`` (see :func:`session`); all safe
to delete at any time.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import logging
import os
import threading
from collections.abc import Callable
from pathlib import Path

from questmaps.errors import CheckpointError

log = logging.getLogger(__name__)

RUNTIMES = ("auto", "onnx", "torch")
#: Bumped whenever an exporter changes what it writes: old cache entries are then not reused.
EXPORT_VERSION = "1"
#: ONNX opset of every export.
OPSET = 17


def cache_dir() -> Path:
    """The questmaps cache folder (see the module docstring)."""
    env = os.environ.get("QUESTMAPS_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "questmaps"


def onnx_available() -> bool:
    """Whether ``onnxruntime`` can be imported (checked without importing it)."""
    return importlib.util.find_spec("onnxruntime") is not None


def use_onnx(runtime: str) -> bool:
    """Whether ``runtime`` (``auto`` | ``onnx`` | ``torch``) means ONNX Runtime here."""
    if runtime not in RUNTIMES:
        raise ValueError(f"unknown runtime {runtime!r} (known: {', '.join(RUNTIMES)})")
    if runtime == "torch":
        return False
    if onnx_available():
        return True
    if runtime == "onnx":
        raise CheckpointError("runtime 'onnx' needs the onnxruntime package (pip install onnxruntime)")
    return False


def file_digest(path: Path) -> str:
    """The SHA-256 (hex) of a file's bytes.

    Remembered in the cache (``digests.json``) under the file's absolute path, size and
    modification time, so a 90 MB weights file is not read again at every start; any change to
    the file changes its size or time and it is hashed again.
    """
    path = Path(path)
    st = path.stat()
    stamp = f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}"
    book = _digest_book()
    if stamp in book:
        return book[stamp]
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    book[stamp] = h.hexdigest()
    _save_digest_book(book)
    return book[stamp]


def _digest_book() -> dict[str, str]:
    import json

    try:
        doc = json.loads((cache_dir() / "digests.json").read_text())
        return doc if isinstance(doc, dict) else {}
    except (OSError, ValueError):
        return {}


def _save_digest_book(book: dict[str, str]) -> None:
    import json

    from questmaps.io.atomic import atomic_path

    try:
        with atomic_path(cache_dir() / "digests.json") as tmp:
            tmp.write_text(json.dumps(dict(list(book.items())[-256:])))
    except OSError:  # a read-only cache: hash again next time
        pass


def cached_export(kind: str, source: Path, export: Callable[[Path], None], *, variant: str = "") -> Path:
    """The cached ONNX file of checkpoint ``source`` for ``kind`` (e.g. ``segmenter``), made by
    ``export(tmp_path)`` when it is not there yet (written under a temporary name, then renamed).

    variant: anything else the export depends on (e.g. a threshold baked into the graph).
    When the cache folder cannot be written (a read-only home), the export goes to a folder in
    the system's temporary directory instead, with a logged warning.
    """
    key = hashlib.sha256(f"{file_digest(Path(source))}|{variant}|{EXPORT_VERSION}|{OPSET}".encode()).hexdigest()
    name = f"{kind}-{key[:24]}.onnx"
    folders = [cache_dir() / "onnx", _fallback_dir()]
    for folder in folders:
        if (folder / name).is_file():
            return folder / name
    problem = None
    for folder in folders:
        try:
            return _export_to(folder / name, source, export)
        except OSError as exc:
            problem = problem or exc
            log.warning("cannot write the ONNX cache %s (%s); trying %s", folder, exc, folders[-1])
    raise CheckpointError(f"cannot write the ONNX cache ({getattr(problem, 'strerror', None) or problem}); set "
                          "QUESTMAPS_CACHE to a writable folder or use runtime 'torch'", folders[0] / name)


def _fallback_dir() -> Path:
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"questmaps-cache-{uid}" / "onnx"


def _export_to(path: Path, source: Path, export: Callable[[Path], None]) -> Path:
    from questmaps.io.atomic import atomic_path

    log.info("exporting %s to ONNX (once per checkpoint): %s", source, path)
    with atomic_path(path) as tmp:
        export(tmp)
    return path


def thread_budget() -> int:
    """CPU threads a network may use: ``OMP_NUM_THREADS`` when set, else the CPU count."""
    n = int(os.environ.get("OMP_NUM_THREADS", "0") or 0)
    return n if n > 0 else (os.cpu_count() or 1)


#: Most sessions of one network that :func:`sessions` opens.
MAX_SESSIONS = 4


def sessions(path: Path) -> list:
    """Sessions of ``path`` that together use :func:`thread_budget` threads: up to
    :data:`MAX_SESSIONS` of them, the threads shared out. Windows of one raster go through them
    side by side (``questmaps.segment.maskrcnn.predict.OnnxNetwork``): much of a Mask R-CNN pass
    (RoIAlign, NMS, the scatter of pooled features) runs on one thread, so two one-thread sessions
    on two cores got through the 36 doorway-network windows of a 34-room office floor in 1.7-1.9 s
    against 2.4-2.6 s for one session of two threads, with the same detections."""
    budget = thread_budget()
    k = max(1, min(budget, MAX_SESSIONS))
    if k == 1:
        return [session(path)]
    from concurrent.futures import ThreadPoolExecutor

    shared = _shared_arena()
    # opened side by side: most of a session's start is graph optimisation, which releases the GIL
    with ThreadPoolExecutor(k, thread_name_prefix="questmaps-onnx-open") as pool:
        return list(pool.map(lambda _: session(path, threads=max(1, budget // k), shared_arena=shared), range(k)))


_ARENA: list[bool] = []


def _shared_arena() -> bool:
    """Register one CPU memory arena for the process (once) that pooled sessions share, so k
    sessions of a network do not each keep an arena of its peak (about 25 MB a session of the
    compact Mask R-CNN). False when this ONNX Runtime cannot."""
    if not _ARENA:
        import onnxruntime as ort

        try:
            info = ort.OrtMemoryInfo("Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT)
            ort.create_and_register_allocator(info, ort.OrtArenaCfg(0, -1, -1, -1))
            _ARENA.append(True)
        except Exception as exc:  # noqa: BLE001 - an older runtime: each session keeps its own arena
            log.debug("no shared ONNX Runtime arena (%s)", exc)
            _ARENA.append(False)
    return _ARENA[0]


@functools.lru_cache(maxsize=1)
def _machine_key() -> str:
    """What an optimised graph depends on besides the model: the ONNX Runtime build and the
    CPU (its architecture and instruction-set flags; layout optimisations pick kernels for them)."""
    import platform

    import onnxruntime as ort

    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    flags = " ".join(sorted(line.split(":", 1)[1].split()))
                    break
    except OSError:
        flags = platform.processor()
    text = f"{ort.__version__}|{platform.machine()}|{flags}"
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def optimised_path(path: Path) -> Path:
    """Where :func:`session` keeps ``path``'s graph as ONNX Runtime optimised it on this machine:
    ``optimised/`` beside it, named for the machine (:func:`_machine_key`) and the file's size
    and modification time."""
    path = Path(path)
    st = path.stat()  # a file changed in place is optimised again
    stamp = hashlib.sha256(f"{_machine_key()}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:12]
    return path.parent / "optimised" / f"{path.stem}-{stamp}.onnx"


def session(path: Path, *, threads: int | None = None, shared_arena: bool = False):
    """An ONNX Runtime CPU session of ``path`` with ``threads`` intra-op threads (default: the
    ``OMP_NUM_THREADS`` environment variable when set, else ONNX Runtime's own default);
    ``shared_arena``: allocate from the process's shared arena (:func:`_shared_arena`).

    Most of a session's start is graph optimisation. The first session of a file saves the
    optimised graph in ``optimised/`` beside it (:func:`optimised_path`, keyed on the ONNX Runtime
    version and the CPU, as ONNX Runtime asks of graphs optimised offline); later sessions load
    that and skip the optimisation (about 0.1-0.2 s a session of the compact Mask R-CNN here, against 0.03 s). An
    unreadable optimised file is set aside and the graph optimised again."""
    if not Path(path).is_file():  # refused below with the file named
        return _session(Path(path), threads=threads, shared_arena=shared_arena)
    opt = optimised_path(path)
    if opt.is_file():
        try:
            return _session(opt, threads=threads, shared_arena=shared_arena, optimised=True)
        except CheckpointError:
            log.warning("unreadable optimised ONNX graph %s; optimising %s again", opt, path)
            try:
                opt.unlink()
            except OSError:
                pass
    return _session(path, threads=threads, shared_arena=shared_arena, save_to=opt)


def _session(path: Path, *, threads: int | None, shared_arena: bool, optimised: bool = False,
             save_to: Path | None = None):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    if optimised:
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    tmp = None
    if save_to is not None and os.access(save_to.parent.parent, os.W_OK):
        try:
            save_to.parent.mkdir(exist_ok=True)
            tmp = save_to.with_name(f".{save_to.name}.{os.getpid()}.{threading.get_ident()}.tmp")
            opts.optimized_model_filepath = str(tmp)
        except OSError:
            tmp = None
    n = threads if threads is not None else int(os.environ.get("OMP_NUM_THREADS", "0") or 0)
    if n > 0:
        opts.intra_op_num_threads = n
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    # Idle pool threads sleep instead of spinning (as OMP_WAIT_POLICY=PASSIVE does for torch): a
    # spinning thread holds the core that the map's other work needs on a small machine.
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if shared_arena:
        opts.add_session_config_entry("session.use_env_allocators", "1")
    try:
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # noqa: BLE001 - a truncated or foreign file in the cache
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise CheckpointError(f"unreadable ONNX file ({exc.__class__.__name__}); delete it to export again",
                              path) from None
    if tmp is not None:
        try:
            os.replace(tmp, save_to)  # sessions opened side by side write the same graph
        except OSError:
            tmp.unlink(missing_ok=True)
    return sess
