"""Mask R-CNN inference: raster -> room and transition instances (``Segmentation``).

Steps: channels of the checkpoint's mode -> scale (the rule of ``dataset.base_scale``) -> one window
or overlapping tiles of ``image_size`` px -> detections -> each 28x28 mask probability map is
resampled at the *raster* cells inside its box (bilinear, continuous box coordinates, so one-cell
doorways are not lost in a rounded box) -> score threshold -> room overlaps resolved (each cell to
the best-scoring room) -> masks to simplified polygons in world metres -> each transition linked to
the two rooms it joins. ``Segmentation.notes`` says whether the raster went in as is, rescaled or tiled.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from questmaps.errors import CheckpointError, InputError
from questmaps.raster.grid import GridSpec, Raster
from questmaps.segment.maskrcnn.crops import CroppedProbs, tight_windows
from questmaps.segment.maskrcnn.spec import (
    MODES,
    ROOM_CLASS,
    TRAIN_HINT,
    TRANSITION_CLASS,
    base_scale,
    resize_channels,
)
from questmaps.segment.polygons import (
    largest_component,
    link_transition,
    mask_to_polygon,
    resolve_overlaps,
)
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

log = logging.getLogger(__name__)


@dataclass
class Detections:
    """Raw detections of one raster, before thresholds and overlap resolution.

    labels: int (N,) 1 room / 2 transition; scores: float (N,); probs: the (N, H, W) mask
    probabilities on the raster grid, as a float32 array or as the windows that hold them
    (:class:`questmaps.segment.maskrcnn.crops.CroppedProbs`, what the network's detections come
    as); boxes: float (N, 4) x1 y1 x2 y2 in raster cells.
    """

    labels: np.ndarray
    scores: np.ndarray
    probs: np.ndarray
    boxes: np.ndarray


@dataclass
class _Plan:
    """How one raster goes into the network: raster (h, w), rescaled (sh, sw), per-axis scales,
    window offsets (x, y) in rescaled px, the window images, whether tiled, the note saying so."""

    shape: tuple[int, int]
    small_shape: tuple[int, int]
    scale: tuple[float, float]
    windows: list[tuple[int, int]]
    images: list[np.ndarray]
    tiled: bool
    note: str


def paste_mask(prob: np.ndarray, box: np.ndarray, shape: tuple[int, int], scale: tuple[float, float],
               offset: tuple[float, float], *, out: np.ndarray | None = None) -> np.ndarray:
    """Resample one M x M mask probability map at raster cell centres.

    prob: float (M, M); box: x1 y1 x2 y2 in model px of the window; raster cell (r, c) has its centre
    at model px ((c + 0.5) * sx - ox, (r + 0.5) * sy - oy) for the window at (ox, oy).
    torchvision projects GT masks into boxes with ``roi_align(aligned=False)``, which puts pixel
    centres at integer coordinates: the half-pixel shift below matches that.
    out: a zero float32 (H, W) array to paste into (default: a new one).
    """
    out = np.zeros(shape, np.float32) if out is None else out
    window = paste_window(prob, box, shape, scale, offset)
    if window is not None:
        r0, r1, c0, c1, values = window
        out[r0:r1, c0:c1] = values
    return out


def _bilinear_axis(coord: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample positions ``coord`` in [-1, 1] on an axis of ``size`` px as ``grid_sample`` reads
    them (``align_corners=False``, border padding): (lower index, upper index, upper weight)."""
    x = np.clip(((coord + 1.0) * size - 1.0) / 2.0, 0.0, size - 1.0)
    lo = np.floor(x).astype(np.int64)
    hi = np.minimum(lo + 1, size - 1)
    return lo, hi, (x - lo).astype(np.float32)


def paste_window(prob: np.ndarray, box: np.ndarray, shape: tuple[int, int], scale: tuple[float, float],
                 offset: tuple[float, float]) -> tuple[int, int, int, int, np.ndarray] | None:
    """:func:`paste_mask` as (r0, r1, c0, c1, float32 values of those raster rows and columns); the
    mask is zero elsewhere. None when the box covers no cell.

    Bilinear resampling with border padding, as ``torch.nn.functional.grid_sample(mode="bilinear",
    padding_mode="border", align_corners=False)``, done per axis (the sample grid is separable).
    """
    prob = np.asarray(prob, np.float32)
    h, w = shape
    sx, sy = scale
    ox, oy = offset
    x0, y0, x1, y1 = (float(v) for v in box)
    c0 = max(0, math.floor((x0 + ox) / sx - 1))
    c1 = min(w, math.ceil((x1 + ox) / sx + 1))
    r0 = max(0, math.floor((y0 + oy) / sy - 1))
    r1 = min(h, math.ceil((y1 + oy) / sy + 1))
    if c1 <= c0 or r1 <= r0:
        return None
    xs = (np.arange(c0, c1) + 0.5) * sx - ox - 0.5
    ys = (np.arange(r0, r1) + 0.5) * sy - oy - 0.5
    u = (2 * (xs - x0) / max(x1 - x0, 1e-6) - 1).astype(np.float32)
    v = (2 * (ys - y0) / max(y1 - y0, 1e-6) - 1).astype(np.float32)
    mh, mw = prob.shape
    xl, xh, wx = _bilinear_axis(u, mw)
    yl, yh, wy = _bilinear_axis(v, mh)
    top = prob[yl] * (1 - wy)[:, None] + prob[yh] * wy[:, None]  # (rows, M)
    val = top[:, xl] * (1 - wx)[None, :] + top[:, xh] * wx[None, :]
    # Only cells whose (shifted) centre lies in the box: the mask says nothing outside it.
    inside = ((ys >= y0) & (ys < y1))[:, None] & ((xs >= x0) & (xs < x1))[None, :]
    return r0, r1, c0, c1, np.where(inside, val, 0.0).astype(np.float32, copy=False)


def _windows(length: int, size: int, overlap: float) -> list[int]:
    if length <= size:
        return [0]
    step = max(1, int(size * (1 - overlap)))
    starts = list(range(0, length - size, step)) + [length - size]
    return sorted(set(starts))


class TorchNetwork:
    """The torch Mask R-CNN behind :class:`MaskRCNNSegmenter` (training, GPUs, ``runtime: torch``).

    Channels-last convolutions take about 40 % less CPU here (the same detections; scores move in
    the sixth decimal). ``model`` itself is converted.
    """

    runtime = "torch"

    def __init__(self, model: Any) -> None:
        import torch

        self.model = model.eval().to(memory_format=torch.channels_last)

    @property
    def score_floor(self) -> float:
        return float(self.model.roi_heads.score_thresh)

    def run(self, images: list[np.ndarray], *, min_score: float | None = None, max_batch: int = 8
            ) -> list[dict[str, np.ndarray]]:
        """The network's detections of each (C, S, S) image: boxes (N, 4) in model px, labels (N,),
        scores (N,), masks (N, 1, 28, 28), in batches of ``max_batch``.

        min_score: the callers keep only scores >= min_score, so the box head drops the rest
        before the mask head (whose work grows with the detections): the same detections come
        out as without it (NMS never lets a lower score suppress a higher one).
        """
        import torch

        m = self.model
        dev = next(m.parameters()).device
        heads = m.roi_heads
        floor = heads.score_thresh
        if min_score is not None:  # the head keeps scores > its threshold: the float32 just below
            heads.score_thresh = max(floor, float(np.nextafter(np.float32(min_score), np.float32(-1))))
        out = []
        try:
            with torch.no_grad():
                for k in range(0, len(images), max_batch):
                    batch, _ = m.transform([torch.from_numpy(im).to(dev) for im in images[k:k + max_batch]])
                    feats = m.backbone(batch.tensors.contiguous(memory_format=torch.channels_last))
                    proposals, _ = m.rpn(batch, feats)
                    dets, _ = m.roi_heads(feats, proposals, batch.image_sizes)
                    # boxes in model px (the transform does not rescale), masks (N, 1, 28, 28)
                    out += [{key: v.cpu().numpy() for key, v in d.items()} for d in dets]
        finally:
            heads.score_thresh = floor
        return out


class OnnxNetwork:
    """The same Mask R-CNN exported to ONNX (``questmaps.segment.maskrcnn.export``), run by ONNX
    Runtime on the CPU without importing torch. The box head's score threshold is an input of
    the graph, so ``min_score`` works as with :class:`TorchNetwork`."""

    runtime = "onnx"

    def __init__(self, session: Any, *, score_floor: float) -> None:
        # one session, or several that run the windows of one call side by side
        self.sessions = list(session) if isinstance(session, (list, tuple)) else [session]
        self._floor = float(score_floor)

    @property
    def session(self) -> Any:
        return self.sessions[0]

    @property
    def score_floor(self) -> float:
        return self._floor

    def run(self, images: list[np.ndarray], *, min_score: float | None = None, max_batch: int = 8
            ) -> list[dict[str, np.ndarray]]:
        """As :meth:`TorchNetwork.run` (one image per call: the graph takes one); with several
        sessions, image i goes through session i mod k, the k on threads of their own."""
        thr = self._floor
        if min_score is not None:
            thr = max(thr, float(np.nextafter(np.float32(min_score), np.float32(-1))))
        feed_thr = np.asarray(thr, np.float32)

        def one(sess: Any, im: np.ndarray) -> dict[str, np.ndarray]:
            boxes, labels, scores, masks = sess.run(
                None, {"image": np.ascontiguousarray(im, np.float32), "score_thresh": feed_thr})
            return {"boxes": boxes, "labels": labels.astype(np.int64, copy=False), "scores": scores, "masks": masks}

        k = min(len(self.sessions), len(images))
        if k <= 1:
            return [one(self.sessions[0], im) for im in images]
        from concurrent.futures import ThreadPoolExecutor

        def share(j: int) -> list[dict[str, np.ndarray]]:
            return [one(self.sessions[j], im) for im in images[j::k]]

        with ThreadPoolExecutor(k, thread_name_prefix="questmaps-onnx") as pool:
            parts = list(pool.map(share, range(k)))
        out: list = [None] * len(images)
        for j, part in enumerate(parts):
            out[j::k] = part
        return out


class MaskRCNNSegmenter:
    """Segments rasters with a trained Mask R-CNN checkpoint.

    score_threshold: minimum detection score kept (both classes); mask_threshold: on the mask
    probability; min_room_m2 / min_transition_m2: smaller instances (after overlap resolution) are
    dropped; tile_overlap: share of a tile shared with its neighbour when tiling; stitch: instances
    cut by inner tile borders are stitched across tiles (``stitch``) rather than dropped (an
    instance longer than a tile, e.g. a corridor, is otherwise lost).
    A single-channel checkpoint reads only D from a Raster (the other channels are ignored);
    an array with the wrong channel count is an InputError.
    """

    def __init__(self, model: Any, *, meta: dict, score_threshold: float = 0.5, mask_threshold: float = 0.5,
                 min_room_m2: float = 0.4, min_transition_m2: float = 0.01, tile_overlap: float = 0.5,
                 max_cell_m: float | None = None, stitch: bool = False):
        # ``model``: a torch MaskRCNN (wrapped in a TorchNetwork) or a ready network object.
        self.network = model if hasattr(model, "run") and hasattr(model, "score_floor") else TorchNetwork(model)
        self.meta = meta
        self.mode = str(meta["mode"])
        self.in_channels = int(meta["in_channels"])
        self.image_size = int(meta["image_size"])
        self.max_cell_m = float(max_cell_m if max_cell_m is not None else meta.get("max_cell_m", 0.1))
        self.score_threshold = score_threshold
        self.mask_threshold = mask_threshold
        self.min_room_m2 = min_room_m2
        self.min_transition_m2 = min_transition_m2
        self.tile_overlap = tile_overlap
        self.stitch = stitch
        self.labels: tuple[int, ...] | None = None  # the classes kept (None: all); a doorway-only pass

    @property
    def name(self) -> str:
        return f"maskrcnn:{self.meta['profile']}:{self.mode}"

    def describe_parts(self) -> list[str]:
        return [str(self.meta.get("source") or self.name)]

    def describe(self) -> str:
        return f"maskrcnn ({', '.join(self.describe_parts())})"

    # -- detection ---------------------------------------------------------------------------
    #: Most model inputs (windows of all the arrays of one ``detect_many`` call) in one forward.
    max_batch = 8

    @property
    def model(self) -> Any:
        """The torch MaskRCNN (``runtime`` torch); AttributeError under ONNX Runtime."""
        return self.network.model

    @property
    def runtime(self) -> str:
        return self.network.runtime

    def _run(self, images: list[np.ndarray], *, min_score: float | None = None) -> list[dict[str, np.ndarray]]:
        """The network's detections of each image, in batches of ``max_batch`` (see
        :meth:`TorchNetwork.run`)."""
        return self.network.run(images, min_score=min_score, max_batch=self.max_batch)

    def detect(self, channels: np.ndarray, *, cell: float) -> tuple[Detections, str]:
        """Raw detections of float32 (C, H, W) channels in [0, 1] with cells of ``cell`` m.

        Also returns a note on how the raster went in (as is, rescaled or tiled).
        """
        return next(self.detect_many([channels], cell=cell))

    def detect_many(self, arrays: list[np.ndarray], *, cell: float,
                    score_thresholds: list[float] | None = None) -> Iterator[tuple[Detections, str]]:
        """:meth:`detect` of each float32 (C, H, W) array (e.g. the turns of test-time augmentation),
        the windows of all of them through the network together; ``score_thresholds``: the score
        kept of each (default ``score_threshold``). Yields one (detections, note) per array, in
        order, each pasted when it is reached: a caller that keeps one at a time holds one
        array's full-raster masks, not all of them."""
        thresholds = [self.score_threshold] * len(arrays) if score_thresholds is None else list(score_thresholds)
        plans = [self._plan(a, cell) for a in arrays]
        images = [im for p in plans for im in p.images]
        dets = self._run(images, min_score=min(thresholds)) if images else []
        k = 0
        for plan, thr in zip(plans, thresholds):
            n = len(plan.images)
            yield self._collect(plan, dets[k:k + n], thr)
            dets[k:k + n] = [None] * n  # the network's output of that array is no longer needed
            k += n

    def _plan(self, channels: np.ndarray, cell: float) -> _Plan:
        c, h, w = channels.shape
        size = self.image_size
        s = base_scale((h, w), cell=cell, image_size=size, max_cell_m=self.max_cell_m)
        small, sx, sy = resize_channels(channels, s)
        sh, sw = small.shape[1:]
        xs, ys = _windows(sw, size, self.tile_overlap), _windows(sh, size, self.tile_overlap)
        tiled = len(xs) * len(ys) > 1
        if tiled:
            note = (f"maskrcnn input: raster {w}x{h} cells rescaled x{s:.2f} to {sw}x{sh} and tiled into "
                    f"{len(xs)}x{len(ys)} windows of {size} px (overlap {self.tile_overlap:.0%})")
        elif s < 1:
            note = f"maskrcnn input: raster {w}x{h} cells rescaled x{s:.2f} to {sw}x{sh} (fits {size} px)"
        else:
            note = f"maskrcnn input: raster {w}x{h} cells as is (fits {size} px, no rescale)"
        windows = [(x, y) for y in ys for x in xs]
        images = []
        for x, y in windows:
            img = np.zeros((c, size, size), np.float32)
            crop = small[:, y:y + size, x:x + size]
            img[:, :crop.shape[1], :crop.shape[2]] = crop
            images.append(img)
        return _Plan((h, w), (sh, sw), (sx, sy), windows, images, tiled, note)

    def _collect(self, plan: _Plan, dets: list[dict[str, np.ndarray]], score_threshold: float
                 ) -> tuple[Detections, str]:
        """One array's detections from the network's output on its windows."""
        (h, w), (sh, sw), (sx, sy), size = plan.shape, plan.small_shape, plan.scale, self.image_size
        whole, cut = [], []  # (x, y, box, label, score, 28 x 28 mask) of each kept detection
        for (x, y), det in zip(plan.windows, dets):
            for b, lab, sc, pm in zip(det["boxes"], det["labels"], det["scores"], det["masks"]):
                if sc < score_threshold or (self.labels is not None and int(lab) not in self.labels):
                    continue  # pasting is the costly part: skip what post-processing drops anyway
                # An instance cut by an inner tile edge is whole in an overlapping neighbour, or,
                # when longer than a tile, stitched from its pieces (``stitch``) when ``stitch``.
                is_cut = plan.tiled and ((b[0] < 1 and x > 0) or (b[1] < 1 and y > 0)
                                         or (b[2] > size - 1 and x + size < sw) or (b[3] > size - 1 and y + size < sh))
                if is_cut and not self.stitch:
                    continue
                (cut if is_cut else whole).append((x, y, b, int(lab), float(sc), pm[0]))

        def pasted(items: list) -> np.ndarray:
            probs = np.zeros((len(items), h, w), np.float32)  # pasted in place: no list to stack
            for i, (x, y, b, _, _, pm) in enumerate(items):
                paste_mask(pm, b, (h, w), (sx, sy), (x, y), out=probs[i])
            return probs

        def boxes_of(items: list) -> list:
            return [[(b[0] + x) / sx, (b[1] + y) / sy, (b[2] + x) / sx, (b[3] + y) / sy] for x, y, b, *_ in items]

        def cropped(windows: list) -> CroppedProbs:
            # each mask as the raster window it was pasted into (paste_window; None: no cell)
            origins = [(0, 0) if win is None else (win[0], win[2]) for win in windows]
            values = [np.zeros((0, 0), np.float32) if win is None else win[4] for win in windows]
            return CroppedProbs((h, w), origins, values)

        windows = [paste_window(m, b, (h, w), (sx, sy), (x, y)) for x, y, b, _, _, m in whole]
        labels = np.asarray([e[3] for e in whole], np.int64)
        scores = np.asarray([e[4] for e in whole], np.float32)
        boxes = np.asarray(boxes_of(whole), np.float32).reshape(-1, 4)
        if not cut:
            if plan.tiled:
                # Tiles overlap, so most detections are one instance seen in several tiles: they
                # are de-duplicated on their pasted windows.
                keep = _unique_windows(windows, labels, scores, self.mask_threshold)
                windows, labels, scores, boxes = [windows[k] for k in keep], labels[keep], scores[keep], boxes[keep]
            return Detections(labels, scores, cropped(windows), boxes), plan.note
        # Pieces cut by inner tile borders, stitched across tiles (``stitch``) on full rasters.
        from questmaps.segment.maskrcnn.stitch import stitch_pieces

        probs = pasted(whole)
        labels, scores, boxes = labels.tolist(), scores.tolist(), boxes.tolist()
        tile_windows = [[int(y / sy), int(math.ceil((y + size) / sy)), int(x / sx), int(math.ceil((x + size) / sx))]
                        for x, y, *_ in cut]
        sl, ss, sp, sb = stitch_pieces(
            np.asarray([e[3] for e in cut], np.int64), np.asarray([e[4] for e in cut], np.float32),
            pasted(cut), np.asarray(boxes_of(cut), np.float32),
            np.asarray(tile_windows, np.int64), whole_masks=[p > self.mask_threshold for p in probs],
            whole_labels=np.asarray(labels, np.int64), thr=self.mask_threshold)
        labels += sl.tolist()
        scores += ss.tolist()
        probs = np.concatenate([probs, sp.astype(np.float32, copy=False)])
        boxes += sb.tolist()
        d = _merge_duplicates(Detections(np.asarray(labels, np.int64), np.asarray(scores, np.float32), probs,
                                         np.asarray(boxes, np.float32).reshape(-1, 4)), self.mask_threshold)
        return Detections(d.labels, d.scores, CroppedProbs.from_dense(d.probs), d.boxes), plan.note

    # -- post-processing -----------------------------------------------------------------------
    def segment(self, raster: Raster) -> Segmentation:
        """Rooms and transitions of one level's raster (see the module docstring)."""
        return self.segment_channels(raster.channels(self.mode), grid=raster.grid, level=raster.level)

    def segment_channels(self, channels: np.ndarray, *, grid: GridSpec, level: int = 0) -> Segmentation:
        """As :meth:`segment` for float32 (C, H, W) channels on ``grid`` (C = the checkpoint's channels)."""
        channels = np.asarray(channels, np.float32)
        if channels.ndim != 3 or channels.shape[0] != self.in_channels:
            raise InputError(
                f"{self.name} expects {self.in_channels} channel(s) "
                f"({'D, O_ceiling, O_floor' if self.in_channels == 3 else 'D'}), got array {channels.shape}")
        if channels.shape[1:] != grid.shape:
            raise InputError(f"channels {channels.shape[1:]} do not match the grid {grid.shape}")
        seg = Segmentation(grid=grid, level=level, method=self.name)
        if not np.isfinite(channels).all():
            raise InputError("raster channels hold NaN or infinite values")
        if channels[0].max() <= 0:
            msg = f"level {level}: no observed floor (the raster holds no points): nothing to segment"
            log.warning(msg)
            seg.notes.append(msg)
            return seg
        det, note = self.detect(channels, cell=grid.cell)
        seg.notes.append(note)
        return postprocess(det, grid=grid, level=level, method=self.name, notes=seg.notes,
                           score_threshold=self.score_threshold, mask_threshold=self.mask_threshold,
                           min_room_m2=self.min_room_m2, min_transition_m2=self.min_transition_m2)


def _merge_duplicates(d: Detections, thr: float, iou: float = 0.5) -> Detections:
    """Greedy per-class de-duplication of tile detections by mask IoU (highest score first).

    Exactly the pairwise mask IoU of the binarised masks, computed only for pairs of one class
    whose tight mask boxes overlap, and only inside the overlap of the two boxes (the union is
    area_i + area_j - intersection): a few cropped comparisons instead of full-raster ones.
    """
    n = len(d.scores)
    if n == 0:
        return d
    binm = d.probs > thr
    rows, cols = binm.any(axis=2), binm.any(axis=1)  # (N, H), (N, W)
    area = binm.sum(axis=(1, 2))
    r0, r1 = np.argmax(rows, axis=1), rows.shape[1] - np.argmax(rows[:, ::-1], axis=1)
    c0, c1 = np.argmax(cols, axis=1), cols.shape[1] - np.argmax(cols[:, ::-1], axis=1)
    k = _greedy_unique(d.scores, d.labels, area, (r0, r1, c0, c1),
                       lambda i, ya, yb, xa, xb: binm[i, ya:yb, xa:xb], iou)
    return Detections(d.labels[k], d.scores[k], d.probs[k], d.boxes[k])


def _greedy_unique(scores: np.ndarray, labels: np.ndarray, area: np.ndarray, box: tuple, crop,
                   iou: float) -> np.ndarray:
    """Indices kept by greedy de-duplication, highest score first: a detection is dropped when its
    mask overlaps a kept one of its class with IoU above ``iou``. area: cells per mask (0: empty,
    kept); box: (r0, r1, c0, c1) arrays of the tight mask boxes; crop(i, ya, yb, xa, xb): mask i's
    cells in that window of the level grid. Only pairs whose boxes overlap are compared, inside the
    overlap (the union is area_i + area_j - intersection)."""
    r0, r1, c0, c1 = box
    has = area > 0
    keep: list[int] = []
    for i in np.argsort(-scores, kind="stable"):
        dup = False
        if has[i] and keep:
            k = np.asarray(keep)
            y0, y1 = np.maximum(r0[k], r0[i]), np.minimum(r1[k], r1[i])
            x0, x1 = np.maximum(c0[k], c0[i]), np.minimum(c1[k], c1[i])
            for j in k[(labels[k] == labels[i]) & has[k] & (y1 > y0) & (x1 > x0)]:
                ya, yb = max(r0[i], r0[j]), min(r1[i], r1[j])
                xa, xb = max(c0[i], c0[j]), min(c1[i], c1[j])
                inter = np.count_nonzero(crop(i, ya, yb, xa, xb) & crop(j, ya, yb, xa, xb))
                if inter / (area[i] + area[j] - inter) > iou:
                    dup = True
                    break
        if not dup:
            keep.append(int(i))
    return np.asarray(keep, np.int64)


def _unique_windows(windows: list, labels: np.ndarray, scores: np.ndarray, thr: float,
                    iou: float = 0.5) -> np.ndarray:
    """The indices :func:`_merge_duplicates` keeps, in its order, for detections given as pasted
    windows ((r0, r1, c0, c1, values) or None, see :func:`paste_window`) instead of full rasters:
    the same masks, boxes, areas and intersections, read inside the windows."""
    n = len(scores)
    if n == 0:
        return np.zeros(0, np.int64)
    # tight boxes r0 r1 c0 c1 of each window's cells above thr, and those cells
    wins, box, area = tight_windows([(0, 0) if w is None else (w[0], w[2]) for w in windows],
                                    [np.zeros((0, 0), np.float32) if w is None else w[4] for w in windows], thr)

    def crop(i, ya, yb, xa, xb):
        return wins[i][ya - box[i, 0]:yb - box[i, 0], xa - box[i, 2]:xb - box[i, 2]]

    return _greedy_unique(scores, labels, area, (box[:, 0], box[:, 1], box[:, 2], box[:, 3]), crop, iou)


def postprocess(det: Detections, *, grid: GridSpec, level: int, method: str, notes: list[str] | None = None,
                score_threshold: float = 0.5, mask_threshold: float = 0.5, min_room_m2: float = 0.4,
                min_transition_m2: float = 0.01) -> Segmentation:
    """Detections -> Segmentation: thresholds, disjoint rooms, polygons in metres, linked transitions."""
    seg = Segmentation(grid=grid, level=level, method=method, notes=list(notes or []))
    cell_area = grid.cell * grid.cell
    keep = det.scores >= score_threshold
    by_class = {}
    for cls in (ROOM_CLASS, TRANSITION_CLASS):
        idx = np.where(keep & (det.labels == cls))[0]
        idx = idx[np.argsort(-det.scores[idx])]
        masks = [det.probs.above(i, mask_threshold) if isinstance(det.probs, CroppedProbs)
                 else det.probs[i] > mask_threshold for i in idx]
        masks = resolve_overlaps(masks, [float(det.scores[i]) for i in idx])
        by_class[cls] = [(m, float(det.scores[i])) for m, i in zip(masks, idx)]
    rooms: list[RoomInstance] = []
    for m, sc in by_class[ROOM_CLASS]:
        m = largest_component(m)
        if m.sum() * cell_area < min_room_m2:
            continue
        rooms.append(RoomInstance(room_id=len(rooms), level=level, mask=m, polygon=mask_to_polygon(m, grid),
                                  score=sc))
    room_masks, room_ids = [r.mask for r in rooms], [r.room_id for r in rooms]
    unlinked = 0
    for m, sc in by_class[TRANSITION_CLASS]:
        m = largest_component(m)
        if m.sum() * cell_area < min_transition_m2:
            continue
        a, b = link_transition(m, room_masks, room_ids)
        unlinked += b is None
        seg.transitions.append(TransitionInstance(
            transition_id=len(seg.transitions), level=level, mask=m, polygon=mask_to_polygon(m, grid),
            score=sc, room_a=a, room_b=b))
    seg.rooms = rooms
    if unlinked:
        seg.notes.append(f"{unlinked} transition(s) touch fewer than two predicted rooms")
    return seg


def load_segmenter(path: str | Path, *, mode: str | None = None, score_threshold: float = 0.5,
                   device: str = "cpu", runtime: str = "torch", proposals: tuple[int, int] | None = None,
                   **kwargs) -> MaskRCNNSegmenter:
    """A :class:`MaskRCNNSegmenter` from a checkpoint file.

    mode: the channel mode the caller wants ("multi" | "single"); a checkpoint trained for the other
    mode raises CheckpointError (None accepts the checkpoint's own). device: where the model runs.
    runtime: ``torch``, or ``onnx`` / ``auto`` (ONNX Runtime on the CPU from the checkpoint's cached
    ONNX export, see ``questmaps.runtime``; ``auto`` falls back to torch without onnxruntime or
    on another device). proposals: the region proposals kept at inference before and after the
    RPN's NMS (torchvision's ``rpn_pre_nms_top_n_test`` / ``rpn_post_nms_top_n_test``; None: the
    checkpoint's own). kwargs go to the segmenter.
    """
    from questmaps.runtime import use_onnx

    path = Path(path)
    if mode is not None and mode not in MODES:
        raise InputError(f"unknown channel mode {mode!r} (multi|single)")
    if proposals is not None:
        proposals = (int(proposals[0]), int(proposals[1]))
        if min(proposals) < 1:
            raise InputError(f"proposals must be two positive counts (before, after the RPN's NMS), got {proposals}")
    if device == "cpu" and use_onnx(runtime):
        network, meta = _onnx_network(path, proposals=proposals)
    else:
        from questmaps.segment.maskrcnn.checkpoint import model_from_checkpoint, set_proposals

        model, meta = model_from_checkpoint(path)
        set_proposals(model, proposals)
        network = TorchNetwork(model.to(device))
    if int(meta["in_channels"]) != MODES.get(meta["mode"], -1):
        raise CheckpointError(f"checkpoint mode {meta['mode']!r} disagrees with in_channels {meta['in_channels']}",
                              path)
    if mode is not None and mode != meta["mode"]:
        raise CheckpointError(
            f"checkpoint is a {meta['mode']}-channel model but {mode}-channel input was asked for; "
            f"train one with `questmaps train-segmenter --mode {mode} ...`", path)
    meta = {**meta, "source": path.name}
    return MaskRCNNSegmenter(network, meta=meta, score_threshold=score_threshold, **kwargs)


def _onnx_network(path: Path, *, proposals: tuple[int, int] | None = None) -> tuple[OnnxNetwork, dict]:
    """The ONNX Runtime network of checkpoint ``path`` and the checkpoint's meta (both from the
    cached export; the first call for a checkpoint exports it, importing torch that once)."""
    from questmaps.runtime import cached_export, sessions

    if not path.is_file():
        raise CheckpointError("no segmenter checkpoint here: " + TRAIN_HINT.format(path=path), path)

    def export(tmp: Path) -> None:
        from questmaps.segment.maskrcnn.export import export_onnx

        export_onnx(path, tmp, proposals=proposals)

    variant = "" if proposals is None else f"proposals={proposals[0]},{proposals[1]}"
    onnx_path = cached_export("segmenter", path, export, variant=variant)
    pool = sessions(onnx_path)
    props = pool[0].get_modelmeta().custom_metadata_map
    try:
        meta = json.loads(props["questmaps_meta"])
        floor = float(props["score_floor"])
    except (KeyError, ValueError):
        raise CheckpointError("cached ONNX file without questmaps meta; delete it to export again",
                              onnx_path) from None
    return OnnxNetwork(pool, score_floor=floor), meta
