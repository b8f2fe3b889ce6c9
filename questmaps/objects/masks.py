"""Mask generators: one frame -> object masks. The registry ``build_mask_generator(name, **kw)``:

- ``"render"``: masks from a generated frame's instance image with the faults of a real class-
  agnostic segmenter, drawn per frame from a seeded stream: missed small objects, partial views
  (part of the object cut off), over-segmentation (one object split in two) and under-
  segmentation (touching neighbours merged into one mask);
- ``"provided"``: the user's per-frame instance PNGs (the layout of ``frames/instances/``: one
  uint8/uint16 PNG per frame named ``<frame id>.png``, 0 = no object), or the frames' own
  ``instances`` images when no folder is given;
- ``"sam"``: the ``segment-anything`` package's automatic mask generator over a checkpoint file
  the user supplies (the package is imported only here).

Every generator returns ``list[(mask bool (H, W), confidence float in [0, 1], source_id int)]``;
source_id is the instance id a mask came from (-1 when unknown, as for SAM).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from scipy import ndimage

from questmaps.config import RenderMaskOptions, SamOptions
from questmaps.errors import CheckpointError, InputError
from questmaps.io.frames import Frame, read_label_image

Mask = tuple[np.ndarray, float, int]
_R = RenderMaskOptions()
_S = SamOptions()


@runtime_checkable
class MaskGenerator(Protocol):
    """A frame's colour (and, for some, its instance image) -> object masks."""

    name: str

    def masks(self, frame: Frame) -> list[Mask]:
        """[(mask bool (H, W), confidence in [0, 1], source_id)] for one frame."""
        ...


def _instance_masks(ids: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The nonzero ids of a uint16 (H, W) image and each one's bool mask (one pass per id)."""
    present = np.unique(ids)
    present = present[present != 0]
    return present, [ids == i for i in present]


def _frame_rng(seed: int, frame_id: str) -> np.random.Generator:
    """A stream per (seed, frame), so a frame's faults do not depend on which frames came first."""
    return np.random.default_rng([int(seed), zlib.crc32(frame_id.encode())])


def _cut(mask: np.ndarray, keep: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Split ``mask`` by a straight line of random direction: (the part holding a ``keep`` share
    of its pixels, the rest)."""
    ys, xs = np.nonzero(mask)
    angle = rng.uniform(0.0, np.pi)
    proj = xs * np.cos(angle) + ys * np.sin(angle)
    cut = np.quantile(proj, keep)
    side = proj <= cut
    a = np.zeros_like(mask)
    b = np.zeros_like(mask)
    a[ys[side], xs[side]] = True
    b[ys[~side], xs[~side]] = True
    return a, b


def _split_principal(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split ``mask`` in two across its longest axis, through its centroid."""
    ys, xs = np.nonzero(mask)
    pts = np.c_[xs, ys].astype(np.float64)
    centred = pts - pts.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    side = centred @ axis <= 0
    a = np.zeros_like(mask)
    b = np.zeros_like(mask)
    a[ys[side], xs[side]] = True
    b[ys[~side], xs[~side]] = True
    return a, b


@dataclass
class RenderMaskGenerator:
    """Masks from ``frame.instances`` with realistic, seeded faults (rates are per mask).

    miss_small_rate: chance that an object under ``small_px`` pixels in the frame is missed.
    partial_rate: chance that only ``partial_keep`` (drawn in the range) of a mask is kept.
    split_rate: chance that a mask of at least ``2 * small_px`` pixels is split in two.
    merge_rate: chance that a mask is merged with a touching neighbour's.
    Clean masks score confidence U(0.85, 0.99); faulty ones U(0.55, 0.9).
    """

    seed: int = _R.seed
    miss_small_rate: float = _R.miss_small_rate
    small_px: int = _R.small_px
    partial_rate: float = _R.partial_rate
    partial_keep: tuple[float, float] = _R.partial_keep
    split_rate: float = _R.split_rate
    merge_rate: float = _R.merge_rate
    name: str = "render"

    def __post_init__(self) -> None:
        for key in ("miss_small_rate", "partial_rate", "split_rate", "merge_rate"):
            v = getattr(self, key)
            if not 0.0 <= v <= 1.0:
                raise InputError(f"render masks: {key} must be in [0, 1], got {v}")
        lo, hi = self.partial_keep
        if not 0.0 < lo <= hi < 1.0:
            raise InputError(f"render masks: partial_keep must satisfy 0 < lo <= hi < 1, got "
                             f"{self.partial_keep}")
        if self.small_px < 0:
            raise InputError(f"render masks: small_px must be >= 0, got {self.small_px}")

    def masks(self, frame: Frame) -> list[Mask]:
        if frame.instances is None:
            raise InputError(f"frame {frame.id!r} has no instance image: the 'render' masks need "
                             "generated frames (use 'provided' or 'sam')")
        rng = _frame_rng(self.seed, frame.id)
        ids, masks = _instance_masks(frame.instances)
        if len(ids) == 0:
            return []
        area = np.array([m.sum() for m in masks])
        u = rng.random((len(ids), 5))
        alive = ~((area < self.small_px) & (u[:, 0] < self.miss_small_rate))
        merged_into = np.arange(len(ids))
        for i in np.flatnonzero(alive & (u[:, 1] < self.merge_rate)):
            if merged_into[i] != i:
                continue
            ring = ndimage.binary_dilation(masks[i], iterations=2) & ~masks[i]
            touching = np.unique(frame.instances[ring])
            touching = [int(np.searchsorted(ids, t)) for t in touching if t != 0]
            touching = [j for j in touching if alive[j] and merged_into[j] == j and j != i]
            if touching:
                j = touching[int(rng.integers(len(touching)))]
                merged_into[j] = i
        out: list[Mask] = []
        for i in np.flatnonzero(alive):
            if merged_into[i] != i:
                continue
            members = np.flatnonzero(merged_into == i)
            mask = np.logical_or.reduce([masks[j] for j in members]) if len(members) > 1 else masks[i]
            source = int(ids[members[np.argmax(area[members])]])
            faulty = len(members) > 1
            if u[i, 2] < self.partial_rate and mask.sum() >= 2:
                mask = _cut(mask, rng.uniform(*self.partial_keep), rng)[0]
                faulty = True
            if u[i, 3] < self.split_rate and mask.sum() >= 2 * max(self.small_px, 1):
                for part in _split_principal(mask):
                    out.append((part, float(rng.uniform(0.55, 0.9)), source))
                continue
            conf = rng.uniform(0.55, 0.9) if faulty else rng.uniform(0.85, 0.99)
            out.append((mask, float(conf), source))
        return out


@dataclass
class ProvidedMaskGenerator:
    """The user's instance PNGs: ``folder/<frame id>.png`` (or ``frame.instances`` if no folder),
    one mask per nonzero id, confidence 1."""

    folder: Path | None = None
    name: str = "provided"

    def __post_init__(self) -> None:
        if self.folder is not None:
            self.folder = Path(self.folder)
            if not self.folder.is_dir():
                raise InputError("masks folder does not exist", self.folder)

    def masks(self, frame: Frame) -> list[Mask]:
        if self.folder is None:
            if frame.instances is None:
                raise InputError(f"frame {frame.id!r} has no instance image in frames.json and no "
                                 "masks folder was given")
            ids_img = frame.instances
        else:
            ids_img = read_label_image(self.folder / f"{frame.id}.png", frame.depth_m.shape)
        ids, masks = _instance_masks(ids_img)
        return [(m, 1.0, int(i)) for i, m in zip(ids, masks)]


# The three released SAM image encoders (segment_anything.build_sam): embed dim, depth, heads and
# the blocks with global attention. A smaller custom architecture may be given as a tuple.
SAM_ARCHITECTURES: dict[str, tuple[int, int, int, tuple[int, ...]]] = {
    "vit_h": (1280, 32, 16, (7, 15, 23, 31)),
    "vit_l": (1024, 24, 16, (5, 11, 17, 23)),
    "vit_b": (768, 12, 12, (2, 5, 8, 11)),
}


def load_sam(checkpoint: str | Path, *, model_type: str | tuple = "vit_h", device: str = "cpu"):
    """A ``segment_anything`` Sam model with the user's checkpoint loaded (strict).

    model_type: ``vit_h`` / ``vit_l`` / ``vit_b`` or ``(embed_dim, depth, heads, global_blocks)``.
    Raises ``CheckpointError`` when the package is missing, the file is missing or unreadable,
    or the file holds another architecture.
    """
    try:
        import torch
        from segment_anything.build_sam import _build_sam
    except ImportError:
        raise CheckpointError("the 'sam' masks need the segment-anything package "
                              "(pip install segment-anything)") from None
    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise CheckpointError("SAM checkpoint file not found", checkpoint)
    if isinstance(model_type, str):
        if model_type not in SAM_ARCHITECTURES:
            raise CheckpointError(f"unknown SAM model_type {model_type!r} "
                                  f"(known: {sorted(SAM_ARCHITECTURES)})")
        arch = SAM_ARCHITECTURES[model_type]
    else:
        dim, depth, heads, glob = model_type
        arch = (int(dim), int(depth), int(heads), tuple(int(g) for g in glob))
    try:
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file
        raise CheckpointError(f"not a readable torch checkpoint ({type(exc).__name__})",
                              checkpoint) from None
    if isinstance(state, dict) and isinstance(state.get("model"), dict):
        state = state["model"]
    if not isinstance(state, dict):
        raise CheckpointError("does not hold a state dict", checkpoint)
    _check_sam_shape(state, arch, model_type, checkpoint)  # before building a large model
    model = _build_sam(*arch[:3], list(arch[3]), checkpoint=None)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).split("\n")[1].strip() if "\n" in str(exc) else str(exc)
        raise CheckpointError(f"is not a SAM {model_type} checkpoint ({first[:160]})",
                              checkpoint) from None
    return model.to(device).eval()


def _check_sam_shape(state: dict, arch: tuple, model_type, path: Path) -> None:
    """Refuse a state dict whose image encoder width or depth is not ``arch``'s."""
    patch = state.get("image_encoder.patch_embed.proj.weight")
    if patch is None or not hasattr(patch, "shape"):
        raise CheckpointError("is not a SAM checkpoint (no image_encoder.patch_embed)", path)
    blocks = {k.split(".")[2] for k in state if k.startswith("image_encoder.blocks.")}
    width, depth = int(patch.shape[0]), len(blocks)
    if (width, depth) != (arch[0], arch[1]):
        raise CheckpointError(
            f"is not a SAM {model_type} checkpoint (its image encoder is {width} wide and "
            f"{depth} blocks deep; {model_type} is {arch[0]} and {arch[1]})", path)


class SamMaskGenerator:
    """SAM's automatic ("segment everything") mask generator; confidence = predicted IoU."""

    name = "sam"

    def __init__(self, *, checkpoint: str | Path, model_type: str | tuple = _S.model_type,
                 device: str = _S.device, points_per_side: int = _S.points_per_side,
                 points_per_batch: int = 64, pred_iou_thresh: float = _S.pred_iou_thresh,
                 stability_score_thresh: float = _S.stability_score_thresh,
                 min_mask_region_area: int = 0, model=None) -> None:
        sam = model if model is not None else load_sam(checkpoint, model_type=model_type,
                                                       device=device)
        from segment_anything import SamAutomaticMaskGenerator  # present: load_sam checked

        self._generator = SamAutomaticMaskGenerator(
            sam, points_per_side=points_per_side, points_per_batch=points_per_batch,
            pred_iou_thresh=pred_iou_thresh, stability_score_thresh=stability_score_thresh,
            min_mask_region_area=min_mask_region_area,
        )

    def masks(self, frame: Frame) -> list[Mask]:
        import torch

        with torch.inference_mode():
            found = self._generator.generate(frame.color)
        return [(np.asarray(m["segmentation"], bool), float(np.clip(m["predicted_iou"], 0, 1)), -1)
                for m in found]


MASK_GENERATORS = ("render", "provided", "sam")


def build_mask_generator(name: str, **kwargs) -> MaskGenerator:
    """The mask generator called ``name`` (``MASK_GENERATORS``) built with its keyword arguments:
    render (seed, miss_small_rate, small_px, partial_rate, partial_keep, split_rate, merge_rate),
    provided (folder), sam (checkpoint, model_type, device, points_per_side, ...)."""
    try:
        if name == "render":
            if "partial_keep" in kwargs:
                kwargs["partial_keep"] = tuple(kwargs["partial_keep"])
            return RenderMaskGenerator(**kwargs)
        if name == "provided":
            return ProvidedMaskGenerator(**kwargs)
        if name == "sam":
            if kwargs.get("checkpoint") is None and kwargs.get("model") is None:
                raise CheckpointError("the 'sam' masks need a checkpoint file (checkpoint=...)")
            return SamMaskGenerator(**kwargs)
    except TypeError as exc:
        raise InputError(f"mask generator {name!r}: {exc}") from None
    raise InputError(f"unknown mask generator {name!r} (choose {', '.join(MASK_GENERATORS)})")
