"""``import_dataset``: real datasets -> the same scene folders as ``questmaps synth`` writes.

::

    <out>/
      <scene_id>/            a scene folder (questmaps.io.scene_folder) + frames/ when converted
      scenes.parquet         one row per scene: SCENES_SCHEMA (scene_id, split, source, counts)
      import_params.json     the settings of the run (kind, density, ...; no absolute paths)

Splits: Matterport3D's official benchmark lists (``questmaps/data/mp3d_splits.csv``; scans
not listed are ``train``), Structured3D's by scene id, ScanNet's from
``scannetv2_{train,val,test}.txt`` in the dataset root when they are there (else ``unsplit``).
"""

from __future__ import annotations

import csv
import hashlib
import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from rich.progress import track

from questmaps.config import DatasetConfig
from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.io.scene_folder import write_scene

KINDS = ("matterport3d", "structured3d", "scannet")
IMPORTER_VERSION = "1"  # bump when an importer's output changes: reruns then re-import
SOURCES = ("synth",) + KINDS

SCENES_SCHEMA = pa.schema(
    [
        ("scene_id", pa.string()),
        ("split", pa.string()),
        ("source", pa.string()),
        ("n_rooms", pa.int32()),
        ("n_levels", pa.int32()),
        ("n_transitions", pa.int32()),
        ("n_objects", pa.int32()),
        ("n_points", pa.int64()),
        ("n_frames", pa.int32()),
        ("frames_error_m", pa.float32()),  # median depth-to-cloud distance (frame_check); null: no frames
        ("transitions_source", pa.string()),
    ]
)


@lru_cache(maxsize=1)
def mp3d_split_table() -> dict[str, str]:
    text = resources.files("questmaps.data").joinpath("mp3d_splits.csv").read_text()
    return {r["scan"]: r["split"] for r in csv.DictReader(text.splitlines())}


def scannet_splits(root: Path) -> dict[str, str]:
    out = {}
    for split in ("train", "val", "test"):
        p = root / f"scannetv2_{split}.txt"
        if p.is_file():
            out |= {line.strip(): split for line in p.read_text().splitlines() if line.strip()}
    return out


def _list(kind: str, root: Path) -> list[str]:
    if kind == "matterport3d":
        from questmaps.datasets.mp3d_import import list_mp3d_scans

        return list_mp3d_scans(root)
    if kind == "structured3d":
        from questmaps.datasets.s3d_import import list_s3d_scenes

        return list_s3d_scenes(root)
    from questmaps.datasets.scannet import list_scannet_scenes

    return list_scannet_scenes(root)


def _split_of(kind: str, root: Path, scene: str) -> str:
    if kind == "matterport3d":
        return mp3d_split_table().get(scene, "train")
    if kind == "structured3d":
        from questmaps.datasets.structured3d import official_split

        return official_split(scene)
    return scannet_splits(root).get(scene, "unsplit")


def _load(kind: str, root: Path, scene: str, *, density: float, voxel_m: float, annotations: Path | None):
    if kind == "matterport3d":
        from questmaps.datasets.mp3d_import import load_mp3d_scan

        return load_mp3d_scan(root, scene, density=density, annotations_dir=annotations)
    if kind == "structured3d":
        from questmaps.datasets.s3d_import import load_s3d_scene

        return load_s3d_scene(root, scene, voxel_m=voxel_m)
    from questmaps.datasets.scannet import load_scannet_scene

    return load_scannet_scene(root, scene)


def _frames(kind: str, root: Path, scene: str, *, stride: int, max_frames: int | None, depth_is_ray: bool):
    """(frame iterator, depth scale) or None when the scene has no frames."""
    if kind == "matterport3d":
        from questmaps.datasets import mp3d_frames, mp3d_import

        d = mp3d_import.scan_dir(root, scene)
        if mp3d_frames.has_mp3d_frames(d, scene):
            return mp3d_frames.iter_mp3d_frames(d, scene, stride=stride, max_frames=max_frames), mp3d_frames.MP3D_DEPTH_SCALE
    elif kind == "structured3d":
        from questmaps.datasets import s3d_import

        if s3d_import.has_s3d_frames(root, scene):
            return s3d_import.iter_s3d_frames(root, scene, max_frames=max_frames, depth_is_ray=depth_is_ray), 1000.0
    else:
        from questmaps.datasets import scannet

        if scannet.has_scannet_frames(root, scene):
            return scannet.iter_scannet_frames(root, scene, stride=stride, max_frames=max_frames), 1000.0
    return None


def _count_frames(folder: Path) -> int:
    index = folder / "frames" / "frames.json"
    return len(json.loads(index.read_text())["frames"]) if index.is_file() else 0


def _import_key(kind: str, scene: str, settings: dict) -> str:
    """What determines an imported scene folder: importer version and settings."""
    doc = {"v": IMPORTER_VERSION, "kind": kind, "scene": scene, **settings}
    return hashlib.sha1(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def _annotations_sha1(kind: str, scene: str, annotations: Path | None) -> str | None:
    """The content hash of a Matterport3D scan's door annotation file (None: no file)."""
    if kind != "matterport3d" or annotations is None:
        return None
    from questmaps.datasets.door_annotations import annotation_path

    f = annotation_path(annotations, scene)
    return hashlib.sha1(f.read_bytes()).hexdigest() if f.is_file() else None


def _existing_meta(folder: Path, key: str) -> dict | None:
    try:
        meta = json.loads((folder / "scene.json").read_text()).get("meta", {})
    except (OSError, json.JSONDecodeError):
        return None
    return meta if meta.get("import_key") == key and "import_row" in meta else None


def _set_meta(folder: Path, **fields) -> None:
    doc = json.loads((folder / "scene.json").read_text())
    doc["meta"] |= fields
    with atomic_path(folder / "scene.json") as tmp:
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=True))


def import_scene(kind: str, root: str | Path, scene: str, out: str | Path, *, density: float = 500.0,
                 voxel_m: float = 0.02, frames: bool = True, frame_stride: int = 10,
                 max_frames: int | None = None, annotations: str | Path | None = None,
                 perspective_depth: str = "z", resume: bool = True) -> dict:
    """Import one scene into ``out/<scene>`` (scene folder, then its frames/). Returns its row
    of scenes.parquet. With ``resume``, a folder imported with the same settings is kept; when
    only its Matterport3D door annotation file changed, just its transitions are rewritten."""
    if kind not in KINDS:
        raise InputError(f"unknown dataset {kind!r} (one of {', '.join(KINDS)})")
    root, out = Path(root), Path(out)
    ann = Path(annotations) if annotations else None
    settings = {"density": density, "voxel_m": voxel_m, "frames": frames, "frame_stride": frame_stride,
                "max_frames": max_frames or 0}
    if kind == "structured3d":
        settings["perspective_depth"] = perspective_depth
    key, ann_sha = _import_key(kind, scene, settings), _annotations_sha1(kind, scene, ann)
    meta = _existing_meta(out / scene, key) if resume else None
    if meta is not None:
        row = meta["import_row"]
        if meta.get("annotations_sha1") != ann_sha:  # only the doorways changed: rewrite them
            from questmaps.datasets.mp3d_import import refresh_transitions

            changed = refresh_transitions(root, scene, out / scene, annotations_dir=ann)
            row = row | {"n_transitions": changed["n_transitions"],
                         "transitions_source": changed["transitions_source"]}
            _set_meta(out / scene, annotations_sha1=ann_sha, import_row=row)
        return row
    scene_obj = _load(kind, root, scene, density=density, voxel_m=voxel_m, annotations=ann)
    split = _split_of(kind, root, scene)
    row = {
        "scene_id": scene, "split": split, "source": kind, "n_rooms": len(scene_obj.rooms),
        "n_levels": len(scene_obj.levels), "n_transitions": len(scene_obj.transitions),
        "n_objects": len(scene_obj.objects), "n_points": len(scene_obj.points), "n_frames": 0,
        "frames_error_m": None,
        "transitions_source": str(scene_obj.meta.get("transitions_source", "doors" if kind == "structured3d" else "none")),
    }
    scene_obj.meta |= {"split": split, "scene_id": scene}
    folder = write_scene(scene_obj, out / scene)
    if frames:
        got = _frames(kind, root, scene, stride=frame_stride, max_frames=max_frames,
                      depth_is_ray=perspective_depth == "ray")
        if got is not None:
            from questmaps.io.frames import write_frames

            write_frames(folder / "frames", got[0], depth_scale=got[1])
    row["n_frames"] = _count_frames(folder)
    if row["n_frames"]:
        from questmaps.datasets.frame_check import frames_cloud_error

        err = frames_cloud_error(folder)
        row["frames_error_m"] = None if err is None else round(err, 4)
    # the key goes in last: a folder whose frames failed is imported again next time
    _set_meta(folder, import_key=key, import_row=row, annotations_sha1=ann_sha)
    return row


def write_scenes_table(rows: list[dict], out: Path) -> Path:
    table = pa.Table.from_pylist(rows, schema=SCENES_SCHEMA)
    with atomic_path(out / "scenes.parquet") as tmp:
        pq.write_table(table, tmp)
    return out / "scenes.parquet"


def plan_import(kind: str, root: str | Path, *, scenes=None, split: str | None = None) -> list[str]:
    """The scene ids an import would read: all under ``root`` (or ``scenes``, which must all be
    there), only those of ``split`` when given. ``InputError`` when none is left."""
    if kind not in KINDS:
        raise InputError(f"unknown dataset {kind!r} (one of {', '.join(KINDS)})")
    root = Path(root)
    available = _list(kind, root)
    wanted = list(scenes) if scenes else available
    missing = [s for s in wanted if s not in available]
    if missing:
        raise InputError(f"{len(missing)} scene(s) not found, e.g. {missing[0]!r}", root)
    if split:
        wanted = [s for s in wanted if _split_of(kind, root, s) == split]
    if not wanted:
        raise InputError(f"no {kind} scenes to import" + (f" in split {split!r}" if split else ""), root)
    return wanted


def import_dataset(kind: str, root: str | Path, out: str | Path, *, scenes=None, split: str | None = None,
                   density: float = 500.0, voxel_m: float = 0.02, frames: bool = True,
                   frame_stride: int = 10, max_frames: int | None = None,
                   annotations: str | Path | None = None, perspective_depth: str = "z",
                   resume: bool = True, progress: bool = True) -> list[dict]:
    """Import the scenes of a dataset (all, or ``scenes``; only ``split`` when given) into
    ``out`` and write ``out/scenes.parquet``. Returns one summary dict per scene. A scene folder
    already imported with the same settings is kept (``resume``), so a rerun only does what
    changed."""
    root, out = Path(root), Path(out)
    wanted = plan_import(kind, root, scenes=scenes, split=split)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"kind": kind, "scenes": wanted, "split": split or "", "density": density, "voxel_m": voxel_m,
                "frames": frames, "frame_stride": frame_stride, "max_frames": max_frames or 0,
                "annotations": str(annotations) if annotations else "", "perspective_depth": perspective_depth}
    with atomic_path(out / "import_params.json") as tmp:
        tmp.write_text(json.dumps(settings, indent=2, sort_keys=True))
    rows = [import_scene(kind, root, s, out, density=density, voxel_m=voxel_m, frames=frames,
                         frame_stride=frame_stride, max_frames=max_frames, annotations=annotations,
                         perspective_depth=perspective_depth, resume=resume)
            for s in track(wanted, description=f"import {kind}", disable=not progress)]
    write_scenes_table(rows, out)
    return rows


def import_from_config(cfg: DatasetConfig, *, out: str | Path | None = None, progress: bool = True) -> list[dict]:
    """``import_dataset`` with the settings of a ``DatasetConfig`` (source must not be synth)."""
    if cfg.source == "synth":
        raise InputError("dataset.source is synth: generate the scenes with the synth stage")
    return import_dataset(cfg.source, cfg.root, out or cfg.out, scenes=cfg.scenes or None, split=cfg.split or None,
                          density=cfg.density, voxel_m=cfg.voxel_m, frames=cfg.frames,
                          frame_stride=cfg.frame_stride, max_frames=cfg.max_frames or None,
                          annotations=cfg.annotations if cfg.source == "matterport3d" else None,
                          perspective_depth=cfg.perspective_depth,
                          progress=progress)


def summary_table(rows: list[dict]):
    """A rich Table of import summaries (one row per scene), what ``questmaps import`` prints."""
    from rich.table import Table

    table = Table(title=f"{len(rows)} scene(s) imported")
    cols = ("scene_id", "split", "n_levels", "n_rooms", "n_transitions", "n_objects", "n_points", "n_frames",
            "frames_error_m", "transitions_source")
    for c in cols:
        table.add_column(c.removeprefix("n_"), justify="right" if c.startswith(("n_", "frames_")) else "left")
    for r in rows:
        table.add_row(*(f"{r[c]:,}" if isinstance(r[c], int) else "-" if r[c] is None else str(r[c]) for c in cols))
    return table
