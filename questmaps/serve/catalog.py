"""The maps a viewer serves: one bundle folder, or a folder whose subfolders are bundles.

Each map gets an id (its folder's name, made URL-safe); requests name maps only by these ids, so
no part of a URL ever becomes a file path. Bundles are read once, when the catalog is built.
"""

from __future__ import annotations

import re
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from questmaps.errors import BundleError, QuestmapsError
from questmaps.topomap import TopoMap, read_bundle_meta


class CachedEmbedder:
    """A text embedder that remembers its last ``size`` single-text encodings, and lets one
    request at a time into the model (the server answers requests from a thread pool).

    ``answer`` embeds the query once per ranked room; the cache makes that one model call.
    """

    def __init__(self, inner, size: int = 256) -> None:
        self.inner, self.name, self.dim = inner, inner.name, inner.dim
        self._one = lru_cache(maxsize=size)(self._encode_one)
        self._lock = threading.Lock()

    def _encode_one(self, text: str) -> np.ndarray:
        with self._lock:
            v = np.asarray(self.inner.encode([text])[0], np.float32)
        v.setflags(write=False)
        return v

    def encode(self, texts: list[str]) -> np.ndarray:
        if len(texts) == 1:
            return self._one(texts[0])[None]
        with self._lock:
            return self.inner.encode(texts)


@dataclass
class MapEntry:
    """One served map. topomap is None when the bundle could not be read (``error`` says why)."""

    map_id: str
    path: Path
    topomap: TopoMap | None = None
    error: str | None = None
    cache: dict = field(default_factory=dict)  # payloads computed once per map (map JSON, cloud)

    @property
    def ok(self) -> bool:
        return self.topomap is not None


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.") or "map"


def _load(path: Path, embedder, shared: dict, runtime: str = "auto") -> TopoMap:
    """The TopoMap of ``path`` with its text embedder built now (a first query must not wait for
    a model to load; a model that cannot load stops the start), one per embedder name."""
    tm = TopoMap.load(path, embedder=embedder, runtime=runtime)
    name = tm.bundle.embedder
    if embedder is None and name:
        if name not in shared:
            shared[name] = CachedEmbedder(tm.embedder)
        tm = TopoMap(tm.bundle, embedder=shared[name], path=path)
    return tm


def find_bundles(path: str | Path) -> list[Path]:
    """``path`` itself when it is a bundle (has bundle.json), else its subfolders that are.

    Raises BundleError when ``path`` is missing or holds no bundle at all.
    """
    path = Path(path)
    if not path.is_dir():
        raise BundleError("no map bundle here (run `questmaps map` first)", path)
    if (path / "bundle.json").is_file():
        return [path]
    found = sorted(p for p in path.iterdir() if p.is_dir() and (p / "bundle.json").is_file())
    if not found:
        raise BundleError(
            "neither a map bundle (no bundle.json) nor a folder of bundles", path
        )
    return found


def build_catalog(path: str | Path, *, embedder=None, runtime: str = "auto") -> dict[str, MapEntry]:
    """Read every bundle under ``path`` (see ``find_bundles``), keyed by map id.

    A single bundle that cannot be read raises its BundleError. In a folder of several, broken
    bundles stay in the catalog with their error (the page lists them), unless all are broken.
    embedder: a text embedder for every map (tests); default: each bundle's own, built on first use,
    run where ``runtime`` says (``auto`` | ``onnx`` | ``torch``).
    """
    paths = find_bundles(path)
    single = len(paths) == 1 and Path(path) == paths[0]
    entries: dict[str, MapEntry] = {}
    shared: dict = {}  # embedder name -> the embedder every map of that space uses
    for p in paths:
        map_id = _slug(p.name)
        while map_id in entries:
            map_id += "_"
        if single:
            entries[map_id] = MapEntry(map_id, p, _load(p, embedder, shared, runtime))
            continue
        try:
            read_bundle_meta(p)
            entries[map_id] = MapEntry(map_id, p, _load(p, embedder, shared, runtime))
        except QuestmapsError as exc:  # named relative to the folder served: no absolute paths
            entries[map_id] = MapEntry(map_id, p, None, str(exc).replace(f"{Path(path)}/", ""))
    if not any(e.ok for e in entries.values()):
        first = next(iter(entries.values()))
        raise BundleError(f"no readable map bundle (first problem: {first.error})", path)
    return entries
