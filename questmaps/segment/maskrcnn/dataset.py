"""Mask R-CNN training samples from scene folders: raster channels + GT instance targets, augmented.

A :class:`LevelSample` is one level of one scene: its raster and its GT room / transition polygons
(world metres). :func:`render` maps a sample to a model input through one affine map

    world XY --(grid)--> raster pixel --(scale s)--> model pixel --(augmentation)--> model pixel

The channels go through it with ``cv2.resize(INTER_AREA)`` (averaging, so thin walls survive
downscaling as fractional occupancy) and ``cv2.warpAffine``; the GT polygons go through the same map
with shapely and are rasterised on the model grid, so masks and boxes stay exact however the image
is rotated or scaled (no nearest-neighbour resampling of thin doorway masks).

Scale rule (the same at inference, see ``questmaps.segment.maskrcnn.predict``): a raster no larger than
``image_size`` is not scaled; a larger one is shrunk to fit unless that would make model cells
coarser than ``max_cell_m``, in which case it is shrunk only to ``max_cell_m`` and training sees
random crops (inference tiles).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from shapely import affinity
from shapely.geometry import Polygon, box

from questmaps.errors import InputError
from questmaps.raster.grid import GridSpec, Raster, fit_grid, load_raster, rasterize, save_raster
from questmaps.scene import Scene
from questmaps.segment.maskrcnn.spec import (
    MODES,
    ROOM_CLASS,
    TRANSITION_CLASS,
    base_scale,
    resize_channels,
)
from questmaps.segment.polygons import polygon_to_mask


@dataclass
class LevelSample:
    """One level of one scene with its ground truth.

    rooms / transitions: GT polygons of this level in world XY metres.
    """

    scene_id: str
    raster: Raster
    rooms: list[Polygon] = field(default_factory=list)
    transitions: list[Polygon] = field(default_factory=list)


@dataclass(frozen=True)
class Augment:
    """Augmentation ranges (all off with ``Augment.none()``).

    flip: probability of a mirror; rot90: random quarter turns; rotate_deg: max small rotation
    (applied with probability ``rotate_p``); scale: multiplicative range on the base scale;
    gamma / contrast: ranges for the density channel (D ** gamma * contrast); speckle_drop:
    max share of occupied cells cleared per occupancy channel, speckle_add: max share of free cells
    set (sensor noise, clutter); erase_p / erase_max: probability of 1-3 unscanned rectangles and
    their max side as a share of the image (GT stays: the room is there, only the scan is missing).
    """

    flip: float = 0.5
    rot90: bool = True
    rotate_deg: float = 12.0
    rotate_p: float = 0.4
    scale: tuple[float, float] = (0.8, 1.15)
    gamma: tuple[float, float] = (0.6, 1.6)
    contrast: tuple[float, float] = (0.7, 1.3)
    speckle_drop: float = 0.15
    speckle_add: float = 0.005
    erase_p: float = 0.4
    erase_max: float = 0.25

    @classmethod
    def none(cls) -> Augment:
        return cls(flip=0.0, rot90=False, rotate_deg=0.0, rotate_p=0.0, scale=(1.0, 1.0), gamma=(1.0, 1.0),
                   contrast=(1.0, 1.0), speckle_drop=0.0, speckle_add=0.0, erase_p=0.0)


def _speckle(channels: np.ndarray, rng: np.random.Generator, aug: Augment, mode: str) -> np.ndarray:
    out = channels.copy()
    occ = range(1, out.shape[0]) if mode == "multi" else range(0)
    for k in occ:
        occupied = out[k] > 0
        drop = rng.random(out[k].shape) < rng.uniform(0, aug.speckle_drop)
        add = rng.random(out[k].shape) < rng.uniform(0, aug.speckle_add)
        out[k] = np.where(occupied & drop, 0.0, np.where(~occupied & add, 1.0, out[k]))
    d = out[0]
    if aug.speckle_drop > 0:
        d = np.where(rng.random(d.shape) < rng.uniform(0, aug.speckle_drop) * 0.5, 0.0, d)
    g = rng.uniform(*aug.gamma)
    c = rng.uniform(*aug.contrast)
    out[0] = np.clip(np.power(d, g) * c, 0.0, 1.0)
    return out


def _augment_matrix(size_wh: tuple[float, float], image_size: int, rng: np.random.Generator | None,
                    aug: Augment) -> np.ndarray:
    """3x3 affine on continuous pixel coordinates: scaled raster (w, h) -> model image."""
    w, h = size_wh
    to_centre = np.array([[1, 0, -w / 2], [0, 1, -h / 2], [0, 0, 1]], float)
    m = np.eye(3)
    if rng is not None:
        if rng.random() < aug.flip:
            m = np.diag([-1.0, 1.0, 1.0]) @ m
        if aug.rot90:
            k = int(rng.integers(4))
            t = k * math.pi / 2
            m = np.array([[round(math.cos(t)), -round(math.sin(t)), 0],
                          [round(math.sin(t)), round(math.cos(t)), 0], [0, 0, 1]], float) @ m
        if aug.rotate_deg > 0 and rng.random() < aug.rotate_p:
            t = math.radians(rng.uniform(-aug.rotate_deg, aug.rotate_deg))
            m = np.array([[math.cos(t), -math.sin(t), 0], [math.sin(t), math.cos(t), 0], [0, 0, 1]]) @ m
        s = rng.uniform(*aug.scale)
        m = np.diag([s, s, 1.0]) @ m
    full = m @ to_centre
    # Bounding box of the transformed content, then place it: top-left without augmentation,
    # a random position (a random crop where it does not fit) with it.
    corners = full @ np.array([[0, w, 0, w], [0, 0, h, h], [1, 1, 1, 1]], float)
    lo, hi = corners[:2].min(1), corners[:2].max(1)
    ext = hi - lo
    if rng is None:
        off = -lo
    else:
        slack = image_size - ext
        off = np.array([rng.uniform(min(0.0, s_), max(0.0, s_)) for s_ in slack]) - lo
    return np.array([[1, 0, off[0]], [0, 1, off[1]], [0, 0, 1]], float) @ full


def _warp(channels: np.ndarray, m: np.ndarray, image_size: int) -> np.ndarray:
    # cv2 puts pixel centres at integers; our continuous coordinates put them at +0.5.
    shift = np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1]])
    m_cv = (np.linalg.inv(shift) @ m @ shift)[:2]
    if np.allclose(m_cv, [[1, 0, 0], [0, 1, 0]]):
        out = np.zeros((channels.shape[0], image_size, image_size), np.float32)
        h, w = min(channels.shape[1], image_size), min(channels.shape[2], image_size)
        out[:, :h, :w] = channels[:, :h, :w]
        return out
    return np.stack([
        cv2.warpAffine(ch, m_cv, (image_size, image_size), flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        for ch in channels
    ]).astype(np.float32)


def _instances(polys: list[Polygon], label: int, m: np.ndarray, image_size: int, min_px: float):
    frame = box(0, 0, image_size, image_size)
    grid = GridSpec(0.0, 0.0, 1.0, image_size, image_size)
    out = []
    a, b, c, d, e, f = m[0, 0], m[0, 1], m[1, 0], m[1, 1], m[0, 2], m[1, 2]
    for p in polys:
        q = affinity.affine_transform(p, [a, b, c, d, e, f]).intersection(frame)
        if q.is_empty or q.area < min_px:
            continue
        if not isinstance(q, Polygon):
            q = max((g for g in getattr(q, "geoms", []) if isinstance(g, Polygon)), key=lambda g: g.area,
                    default=None)
            if q is None:
                continue
        mask = polygon_to_mask(q, grid)
        x0, y0, x1, y1 = q.bounds
        if not mask.any():
            # Thinner than a pixel after downscaling: keep the pixel under its centre.
            cx, cy = q.centroid.x, q.centroid.y
            mask[min(int(cy), image_size - 1), min(int(cx), image_size - 1)] = True
        # Boxes need a positive extent for the box coder.
        if x1 - x0 < 1.0:
            x0, x1 = (x0 + x1) / 2 - 0.5, (x0 + x1) / 2 + 0.5
        if y1 - y0 < 1.0:
            y0, y1 = (y0 + y1) / 2 - 0.5, (y0 + y1) / 2 + 0.5
        out.append(([x0, y0, x1, y1], label, mask))
    return out


def render(
    sample: LevelSample,
    *,
    mode: str,
    image_size: int,
    max_cell_m: float = 0.1,
    rng: np.random.Generator | None = None,
    augment: Augment | None = None,
    min_instance_px: float = 2.0,
    min_observed: float = 0.05,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One model input and its Mask R-CNN target.

    Returns image float32 (C, S, S) in [0, 1] (S = image_size, C = 3 multi / 1 single) and target
    {"boxes": float32 (N, 4) x1 y1 x2 y2 model px, "labels": int64 (N,) 1 room / 2 transition,
    "masks": uint8 (N, S, S)}. Without ``rng`` no augmentation is applied and the raster sits at the
    top-left corner (as at inference). Rooms with less than ``min_observed`` of their cells observed
    (D > 0) are left out of the target; ``min_instance_px``: smaller (clipped) instances are left out.
    """
    if mode not in MODES:
        raise InputError(f"unknown channel mode {mode!r} (multi|single)")
    aug = augment if augment is not None else Augment()
    r = sample.raster
    channels = r.channels(mode)
    if rng is not None:
        channels = _speckle(channels, rng, aug, mode)
    s = base_scale(r.grid.shape, cell=r.grid.cell, image_size=image_size, max_cell_m=max_cell_m)
    small, sx, sy = resize_channels(channels, s)
    m = _augment_matrix((small.shape[2], small.shape[1]), image_size, rng, aug)
    image = _warp(small, m, image_size)
    if rng is not None and rng.random() < aug.erase_p:
        for _ in range(int(rng.integers(1, 4))):
            ew, eh = (rng.uniform(0.05, aug.erase_max, 2) * image_size).astype(int)
            ex, ey = rng.integers(0, image_size - ew), rng.integers(0, image_size - eh)
            image[:, ey:ey + eh, ex:ex + ew] = 0.0
    # world -> raster px -> scaled px -> model px
    g = r.grid
    world_to_px = np.array([[1 / g.cell, 0, -g.origin_x / g.cell], [0, 1 / g.cell, -g.origin_y / g.cell],
                            [0, 0, 1]])
    full = m @ np.diag([sx, sy, 1.0]) @ world_to_px
    rooms = _instances(sample.rooms, ROOM_CLASS, full, image_size, min_instance_px)
    if min_observed > 0:
        # A room the scan never saw (an unscanned room, an erased patch) cannot be segmented from the
        # channels; teaching the model to hallucinate it would only raise false positives elsewhere.
        seen = image[0] > 0
        rooms = [i for i in rooms if seen[i[2]].mean() >= min_observed]
    inst = rooms + _instances(sample.transitions, TRANSITION_CLASS, full, image_size, min_instance_px)
    if inst:
        boxes = torch.tensor([i[0] for i in inst], dtype=torch.float32)
        labels = torch.tensor([i[1] for i in inst], dtype=torch.int64)
        masks = torch.from_numpy(np.stack([i[2] for i in inst]).astype(np.uint8))
    else:
        boxes = torch.zeros((0, 4), dtype=torch.float32)
        labels = torch.zeros((0,), dtype=torch.int64)
        masks = torch.zeros((0, image_size, image_size), dtype=torch.uint8)
    return torch.from_numpy(np.ascontiguousarray(image)), {"boxes": boxes, "labels": labels, "masks": masks}


# --- from scene folders -------------------------------------------------------------------------

def scene_rasters(scene: Scene, *, raster_kwargs: dict | None = None) -> list[Raster]:
    """One raster per level of ``scene``, all on one grid (the rasterising stage's function if present)."""
    kw = dict(raster_kwargs or {})
    try:
        from questmaps.raster.scenes import rasterize_scene
    except ImportError:  # the rasterising stage is optional for this module
        rasterize_scene = None
    if rasterize_scene is not None:
        return list(rasterize_scene(scene, door_band=False, **kw))
    from questmaps.levels import split_levels

    if not scene.levels:
        raise InputError(f"scene {scene.scene_id} has no levels")
    grid = fit_grid(scene.points[:, :2], cell=kw.pop("cell", 0.05), padding_m=kw.pop("padding_m", 0.5))
    out = []
    for lv, idx in zip(scene.levels, split_levels(scene.points, scene.levels)):
        out.append(rasterize(scene.points[idx], floor_z=lv.floor_z, ceiling_z=lv.ceiling_z, level=lv.index,
                             grid=grid, **kw))
    return out


def samples_from_scene(scene: Scene, rasters: list[Raster]) -> list[LevelSample]:
    """Pair each level's raster with that level's GT polygons."""
    out = []
    for r in rasters:
        out.append(LevelSample(
            scene_id=scene.scene_id,
            raster=r,
            rooms=[x.polygon for x in scene.rooms if x.level == r.level],
            transitions=[x.polygon for x in scene.transitions if x.level == r.level],
        ))
    return out


def list_scenes(scenes_dir: Path, split: str | None = None) -> list[Path]:
    """Scene folders under ``scenes_dir`` (those of ``split`` when ``scenes.parquet`` has a split column)."""
    from questmaps.io.scene_folder import is_scene_folder

    scenes_dir = Path(scenes_dir)
    if not scenes_dir.is_dir():
        raise InputError("scenes folder not found", scenes_dir)
    index = scenes_dir / "scenes.parquet"
    if split is not None and index.is_file():
        import pyarrow.parquet as pq

        t = pq.read_table(index).to_pylist()
        if t and "split" in t[0]:
            key = "scene_dir" if "scene_dir" in t[0] else "scene_id"
            return [scenes_dir / str(row[key]) for row in t if row["split"] == split
                    and is_scene_folder(scenes_dir / str(row[key]))]
    return sorted(p for p in scenes_dir.iterdir() if is_scene_folder(p))


def load_samples(
    scene_dirs: list[Path],
    *,
    raster_kwargs: dict | None = None,
    cache_dir: Path | None = None,
    progress: bool = True,
    rasters: dict[Path, Path] | None = None,
) -> list[LevelSample]:
    """Level samples of ``scene_dirs``; rasters are cached as NPZ+JSON in ``cache_dir`` when given.

    The cache key is the scene id and the raster parameters, so changed parameters re-rasterise.
    rasters: dataset folder -> the folder its rasters were written to (the rasterize stage's
    ``<out>/<scene_id>/level_*.npz``); scenes of those datasets are read from there, never
    rasterised again (a scene without rasters there is an error naming the folder).
    """
    from rich.progress import track

    from questmaps.io.scene_folder import read_scene

    key = hashlib.sha1(json.dumps(raster_kwargs or {}, sort_keys=True).encode()).hexdigest()[:10]
    given = {Path(k).resolve(): Path(v) for k, v in (rasters or {}).items()}
    out: list[LevelSample] = []
    it = track(scene_dirs, description="reading rasters" if given else "rasterising scenes") if progress else scene_dirs
    for d in it:
        head = read_scene(d, load_points=False)
        stage_dir = given.get(Path(d).resolve().parent)
        if stage_dir is not None:
            from questmaps.raster.scenes import read_scene_rasters

            out.extend(samples_from_scene(head, read_scene_rasters(stage_dir, head.scene_id)))
            continue
        cached = sorted((Path(cache_dir) / key / head.scene_id).glob("level_*.npz")) if cache_dir else []
        if cached:
            rasters = [load_raster(p) for p in cached]
        else:
            rasters = scene_rasters(read_scene(d), raster_kwargs=raster_kwargs)
            if cache_dir:
                for r in rasters:
                    save_raster(r, Path(cache_dir) / key / head.scene_id / f"level_{r.level}.npz")
        out.extend(samples_from_scene(head, rasters))
    return out


def collate(batch: list[tuple[torch.Tensor, dict]]) -> tuple[list[torch.Tensor], list[dict]]:
    return [b[0] for b in batch], [b[1] for b in batch]


class SegmentationDataset(torch.utils.data.Dataset):
    """Torch dataset over level samples; augmentation seeded by (seed, epoch, index) for repeatability."""

    def __init__(self, samples: list[LevelSample], *, mode: str, image_size: int, max_cell_m: float = 0.1,
                 augment: Augment | None = None, seed: int = 0):
        self.samples = samples
        self.mode = mode
        self.image_size = image_size
        self.max_cell_m = max_cell_m
        self.augment = augment
        self.seed = seed
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int):
        rng = None
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, self.epoch, i])
        return render(self.samples[i], mode=self.mode, image_size=self.image_size, max_cell_m=self.max_cell_m,
                      rng=rng, augment=self.augment)

