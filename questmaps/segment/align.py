"""Turning a level onto its walls' axes before the Mask R-CNN sees it, and the masks back.

A scan's frame rarely lines up with its building: a house scanned at 30 degrees puts every wall
on a diagonal of the raster. The network is trained on turned houses too, but its boxes are
axis-aligned: a long narrow room on a diagonal (a hallway, a row of offices) gets a box that mostly
covers its neighbours, box NMS then suppresses one of two parallel rooms, and a 28 x 28 mask
stretched over such a box draws a thin diagonal room coarsely. On the validation houses, with
test-time augmentation and levels as scanned, the 8 turned levels had room AP 0.872 against 1.0
for the 3 on the grid axes. Turning them first (``python benchmarks/align_choice.py``, shipped
model): room AP 0.884 -> 0.966 and doorway AP 0.711 -> 0.842 without test-time augmentation,
0.906 -> 0.958 and 0.803 -> 0.885 with all eight of its transforms; on the turned levels alone
0.872 -> 0.947 (with).

:func:`wall_angle` finds the dominant wall direction from the ceiling slice (walls and lintels;
the floor slice when the ceiling slice is nearly empty) by projection profiles: occupied cells
projected onto a pair of perpendicular axes pile into sharp peaks when the axes run along the
walls. :class:`AlignedSegmenter` turns the raster channels by that angle onto a new canvas cropped
to the scanned cells, runs the wrapped detector there (a :class:`MaskRCNNSegmenter` or a
:class:`~questmaps.segment.tta.TTASegmenter`), turns every mask probability back onto the level's
own grid and post-processes there as a single pass would: the output lives on the input raster's
grid, and its notes say by how much the level was turned. Levels within ``min_angle_deg`` of the
axes go through unturned. Training-free; it works for any building whose walls mostly meet at
right angles or run parallel (curved or angled walls only need a straight majority).

Wings turned against each other (a ring of offices round a courtyard, a corridor bending at 30
degrees) have no single right turn. With ``max_directions`` > 1, :func:`wall_directions` finds
each direction that at least ``min_direction_share`` of the wall cells follow (every wall cell
votes with its structure-tensor orientation), :func:`direction_regions` gives every cell the
direction most walls within ``region_window_m`` follow, the detector runs once per direction,
and each instance is kept from the pass turned onto the walls of the region most of its mask lies
in. None of 36 generated houses (seeds 2000-2023, 3000-3011) has a second direction at the default
share, so houses take the single turn as before. On four generated ring office floors (seeds
5000-5003, 31-74 rooms, a plan kept out of training) with the shipped house-trained model, three
directions gave room F1 0.882 -> 0.885, doorway AP 0.526 -> 0.547, doorway recall 0.390 ->
0.391, at two passes a level; with the checkpoint fine-tuned on office floors it lost (room F1
0.938 -> 0.909, doorway AP 0.602 -> 0.576): a network that has seen turned wings reads them well
enough, and a pass turned for one wing cuts the rooms that span two. ``max_directions`` is 1 by
default.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from questmaps.config import AlignConfig
from questmaps.errors import InputError
from questmaps.raster.grid import Raster
from questmaps.segment.geometric.channels import cells, observed_mask
from questmaps.segment.maskrcnn.crops import CroppedProbs, as_cropped, mask_boxes
from questmaps.segment.maskrcnn.predict import Detections, postprocess
from questmaps.segment.types import Segmentation

#: Fewest occupied slice cells an angle is estimated from (fewer: the level is left as it is).
MIN_WALL_CELLS = 50


def _profile_score(xy: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Sharpness (sum of squared bin counts) of the projections onto axes turned by ``angles`` (rad)."""
    out = np.empty(len(angles))
    for k, a in enumerate(angles):
        c, s = np.cos(a), np.sin(a)
        u = xy[:, 0] * c + xy[:, 1] * s
        v = -xy[:, 0] * s + xy[:, 1] * c
        hu = np.bincount(np.floor(u - u.min()).astype(np.int64))
        hv = np.bincount(np.floor(v - v.min()).astype(np.int64))
        out[k] = float(hu @ hu + hv @ hv)
    return out


def wall_angle(raster: Raster, *, coarse_deg: float = 1.0, fine_deg: float = 0.1) -> float | None:
    """The dominant wall direction of a level, in degrees in [-45, 45), or None without walls.

    Turning the raster by minus this angle (counter-clockwise in cell coordinates: column x, row y)
    puts the walls on the grid axes. Searched every ``coarse_deg``, then every ``fine_deg`` around
    the best coarse angle.
    """
    occ = raster.o_ceiling if int(raster.o_ceiling.sum()) >= MIN_WALL_CELLS else raster.o_floor
    rows, cols = np.nonzero(occ)
    if rows.size < MIN_WALL_CELLS:
        return None
    xy = np.stack([cols, rows], 1).astype(np.float64) + 0.5
    coarse = np.radians(np.arange(-45.0, 45.0, coarse_deg))
    best = float(coarse[int(np.argmax(_profile_score(xy, coarse)))])
    fine = best + np.radians(np.arange(-coarse_deg, coarse_deg + 1e-9, fine_deg))
    a = float(np.degrees(fine[int(np.argmax(_profile_score(xy, fine)))]))
    return (a + 45.0) % 90.0 - 45.0


def wall_cells(raster: Raster) -> np.ndarray:
    """bool (H, W): the slice the wall directions are read from (the ceiling slice: walls and
    lintels, furniture below it; the floor slice when the ceiling slice is nearly empty)."""
    occ = raster.o_ceiling if int(raster.o_ceiling.sum()) >= MIN_WALL_CELLS else raster.o_floor
    return np.asarray(occ, bool)


def _fold(deg: np.ndarray) -> np.ndarray:
    """Angles (deg) folded onto [-45, 45): walls meeting at right angles share a direction."""
    return (np.asarray(deg) + 45.0) % 90.0 - 45.0


def cell_directions(occ: np.ndarray, *, sigma: float = 2.0, min_coherence: float = 0.5) -> np.ndarray:
    """float32 (H, W): each wall cell's direction (deg in [-45, 45), see :func:`wall_angle`) from
    the structure tensor of the blurred slice; NaN off the walls, at corners and in clutter (where
    the local gradients do not agree on one orientation, coherence < ``min_coherence``)."""
    img = cv2.GaussianBlur(occ.astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    jxx = cv2.GaussianBlur(gx * gx, (0, 0), sigma)
    jyy = cv2.GaussianBlur(gy * gy, (0, 0), sigma)
    jxy = cv2.GaussianBlur(gx * gy, (0, 0), sigma)
    diff = jxx - jyy
    coherence = np.sqrt(diff * diff + 4 * jxy * jxy) / np.maximum(jxx + jyy, 1e-9)
    # the gradient's direction is across the wall; folded by 90 degrees it is the wall's too
    deg = _fold(np.degrees(0.5 * np.arctan2(2 * jxy, diff)))
    out = np.full(occ.shape, np.nan, np.float32)
    keep = occ & (coherence >= min_coherence)
    out[keep] = deg[keep]
    return out


def wall_directions(raster: Raster, *, max_directions: int = 4, min_share: float = 0.15,
                    min_separation_deg: float = 10.0, tolerance_deg: float = 4.0) -> list[float]:
    """The wall directions of a level (deg in [-45, 45)), the strongest first: one for a building
    whose walls meet at right angles, several for wings turned against each other. Empty without
    walls.

    Each wall cell votes for its own direction (:func:`cell_directions`); a direction is kept when
    at least ``min_share`` of the votes lie within ``tolerance_deg`` of it and it is at least
    ``min_separation_deg`` from a stronger one. Each direction is then refined by the projection
    profiles (:func:`wall_angle`'s search) of the cells voting for it.
    """
    occ = wall_cells(raster)
    if int(occ.sum()) < MIN_WALL_CELLS:
        return []
    deg = cell_directions(occ)
    votes = deg[np.isfinite(deg)]
    if votes.size < MIN_WALL_CELLS:
        a = wall_angle(raster)
        return [] if a is None else [a]
    hist = np.bincount(np.floor(votes + 45.0).astype(np.int64) % 90, minlength=90).astype(np.float64)
    width = int(round(tolerance_deg))
    # votes within the tolerance of each whole degree (the histogram is circular)
    near = sum(np.roll(hist, k) for k in range(-width, width + 1))
    rows, cols = np.nonzero(occ)
    found: list[float] = []
    for k in np.argsort(-near, kind="stable"):
        centre = float(k) - 45.0 + 0.5
        if near[k] < min_share * votes.size or len(found) >= max_directions:
            break
        if any(abs(_fold(np.array(centre - f))) < min_separation_deg for f in found):
            continue
        mine = np.isfinite(deg[rows, cols]) & (np.abs(_fold(deg[rows, cols] - centre)) <= tolerance_deg + 1)
        xy = np.stack([cols[mine], rows[mine]], 1).astype(np.float64) + 0.5
        fine = np.radians(centre + np.arange(-tolerance_deg - 1, tolerance_deg + 1 + 1e-9, 0.1))
        refined = float(_fold(np.degrees(fine[int(np.argmax(_profile_score(xy, fine)))])))
        if not any(abs(_fold(np.array(refined - f))) < min_separation_deg for f in found):
            found.append(refined)
    return found


def direction_regions(raster: Raster, directions: list[float], *, window_m: float = 3.0,
                      tolerance_deg: float = 6.0) -> np.ndarray:
    """int16 (H, W): for every cell, the index in ``directions`` of the walls around it (the
    direction most wall cells within ``window_m`` follow; the nearest such wall's where none is
    that close)."""
    occ = wall_cells(raster)
    deg = cell_directions(occ)
    h, w = occ.shape
    if len(directions) <= 1:
        return np.zeros((h, w), np.int16)
    size = max(3, int(round(window_m / raster.grid.cell)) | 1)
    share = []
    votes = np.zeros((h, w), bool)
    for d in directions:
        mine = np.isfinite(deg) & (np.abs(_fold(np.nan_to_num(deg) - d)) <= tolerance_deg)
        votes |= mine
        share.append(cv2.boxFilter(mine.astype(np.float32), -1, (size, size), normalize=False))
    label = np.argmax(np.stack(share), 0).astype(np.int16)
    some = np.max(np.stack(share), 0) > 0
    if not some.all() and votes.any():
        from scipy import ndimage

        _, (ri, ci) = ndimage.distance_transform_edt(~some, return_indices=True)
        label = label[ri, ci]
    return label


@dataclass(frozen=True)
class Turn:
    """An affine map from a level's grid (x = column, y = row) onto a turned canvas of ``shape``."""

    matrix: np.ndarray  # float64 (2, 3): canvas = matrix @ [x, y, 1]
    shape: tuple[int, int]  # canvas (rows, cols)
    angle_deg: float

    @classmethod
    def onto_axes(cls, seen: np.ndarray, angle_deg: float, *, margin: int = 4) -> Turn:
        """The turn by ``-angle_deg`` with the canvas cropped to the turned ``seen`` cells plus ``margin``."""
        h, w = seen.shape
        # A linear map's extremes over a row of cells lie at its first and last cell: those two of
        # each row give the same canvas as every cell does.
        rows = np.flatnonzero(seen.any(axis=1))
        if rows.size == 0:
            rows, cols = np.array([0, h - 1]), np.array([0, w - 1])
        else:
            first = np.argmax(seen[rows], axis=1)
            last = w - 1 - np.argmax(seen[rows, ::-1], axis=1)
            rows, cols = np.concatenate([rows, rows]), np.concatenate([first, last])
        a = np.radians(-angle_deg)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        # cell corners, so every seen cell lands wholly inside the canvas
        corners = np.concatenate([np.stack([cols + dx, rows + dy], 1) for dx in (0, 1) for dy in (0, 1)])
        turned = corners @ rot.T
        lo = np.floor(turned.min(0)) - margin
        hi = np.ceil(turned.max(0)) + margin
        matrix = np.hstack([rot, -lo[:, None]])
        shape = (int(hi[1] - lo[1]), int(hi[0] - lo[0]))
        return cls(matrix=matrix, shape=shape, angle_deg=angle_deg)

    def forward(self, image: np.ndarray, *, nearest: bool = True) -> np.ndarray:
        """A (H, W) image of the level's grid on the turned canvas (outside: 0)."""
        flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.warpAffine(np.ascontiguousarray(image, np.float32), self.matrix, (self.shape[1], self.shape[0]),
                              flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def backward(self, image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """A (rows, cols) canvas image back on a level grid of ``shape`` (bilinear; outside: 0)."""
        return cv2.warpAffine(np.ascontiguousarray(image, np.float32), self.matrix, (shape[1], shape[0]),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=0)

    def backward_window(self, values: np.ndarray, window: tuple[int, int, int, int],
                        shape: tuple[int, int]) -> tuple[tuple[int, int], np.ndarray]:
        """:meth:`backward` of a canvas image that is zero outside ``window`` (r0, r1, c0, c1) and
        ``values`` inside it: the level-grid window that can be non-zero, as (origin, values).
        Only that window is resampled."""
        r0, r1, c0, c1 = window
        if r1 <= r0 or c1 <= c0:
            return (0, 0), np.zeros((0, 0), np.float32)
        # level cells whose sample point falls within a cell of the window (bilinear reach: one more)
        lin, t = self.matrix[:, :2], self.matrix[:, 2]
        corners = np.array([[c0 - 1, r0 - 1], [c1, r0 - 1], [c0 - 1, r1], [c1, r1]], np.float64)
        level = (corners - t) @ np.linalg.inv(lin).T
        x0, y0 = np.floor(level.min(0)).astype(int) - 1
        x1, y1 = np.ceil(level.max(0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, shape[1]), min(y1, shape[0])
        if x1 <= x0 or y1 <= y0:
            return (0, 0), np.zeros((0, 0), np.float32)
        # window-local: canvas (x, y) - (c0, r0) = lin @ ((x', y') + (x0, y0)) + t - (c0, r0)
        local = np.hstack([lin, (lin @ np.array([x0, y0], np.float64) + t - np.array([c0, r0], np.float64))[:, None]])
        out = cv2.warpAffine(np.ascontiguousarray(values, np.float32), local, (x1 - x0, y1 - y0),
                             flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=0)
        return (y0, x0), out


def segment_detected(net, raster: Raster, *, method: str,
                      detect: Callable[[np.ndarray, float], tuple[Detections, list[str]]]) -> Segmentation:
    """A level's Segmentation from ``detect(channels, cell) -> (detections, notes)`` on the raster's
    channels for ``net`` (a :class:`MaskRCNNSegmenter`), post-processed with ``net``'s thresholds.

    Rasters with nothing observed or bad values go to ``net`` itself, for its own message.
    """
    channels = np.asarray(raster.channels(net.mode), np.float32)
    grid = raster.grid
    if channels.ndim != 3 or channels[0].max() <= 0 or not np.isfinite(channels).all():
        return net.segment_channels(channels, grid=grid, level=raster.level)
    det, notes = detect(channels, grid.cell)
    return postprocess(det, grid=grid, level=raster.level, method=method, notes=notes,
                       score_threshold=net.score_threshold, mask_threshold=net.mask_threshold,
                       min_room_m2=net.min_room_m2, min_transition_m2=net.min_transition_m2)


@dataclass
class AlignedSegmenter:
    """Runs ``detector`` on each level turned onto its walls' axes (see the module docstring).

    detector: an object with ``detect(channels, cell=...) -> (Detections, note)``, ``mode`` (or a
    ``base`` that has it) and the thresholds of a :class:`MaskRCNNSegmenter` (on itself or its
    ``base``). min_angle_deg: levels turned less than this from the axes are not turned. margin_m:
    the turned canvas reaches this far past the scanned cells.
    """

    detector: object
    min_angle_deg: float = 1.0
    margin_m: float = 0.5
    max_directions: int = 1
    min_direction_share: float = 0.15
    region_window_m: float = 3.0

    def __post_init__(self) -> None:
        if not 0 <= self.min_angle_deg < 45 or self.margin_m < 0:
            raise InputError(f"segmenter.align: min_angle_deg must be in [0, 45) and margin_m >= 0, got "
                             f"{self.min_angle_deg}, {self.margin_m}")
        if self.max_directions < 1 or not 0 < self.min_direction_share <= 1 or self.region_window_m <= 0:
            raise InputError("segmenter.align: max_directions must be >= 1, min_direction_share in (0, 1] and "
                             f"region_window_m > 0, got {self.max_directions}, {self.min_direction_share}, "
                             f"{self.region_window_m}")

    @classmethod
    def from_config(cls, detector: object, config: AlignConfig) -> AlignedSegmenter:
        """From the config's ``segmenter.align`` (its ``enabled`` switch is the caller's business)."""
        return cls(detector, min_angle_deg=config.min_angle_deg, margin_m=config.margin_m,
                   max_directions=config.max_directions, min_direction_share=config.min_direction_share,
                   region_window_m=config.region_window_m)

    @property
    def network(self):
        """The :class:`MaskRCNNSegmenter` whose thresholds and channel mode apply."""
        return getattr(self.detector, "base", self.detector)

    @property
    def name(self) -> str:
        return f"{getattr(self.detector, 'name', 'maskrcnn')}+align"

    def describe_parts(self) -> list[str]:
        inner = getattr(self.detector, "describe_parts", None)
        return (inner() if callable(inner) else [self.name]) + ["turned onto the walls' axes"]

    def describe(self) -> str:
        return f"maskrcnn ({', '.join(self.describe_parts())})"

    def segment(self, raster: Raster) -> Segmentation:
        return segment_detected(self.network, raster, method=self.name,
                                detect=lambda channels, cell: self.detect_turned(raster, channels, cell))

    def detect_turned(self, raster: Raster, channels: np.ndarray, cell: float) -> tuple[Detections, list[str]]:
        """The detector's detections of ``raster`` (its ``channels``), turned onto the walls' axes
        and back; and notes on how it went in. With ``max_directions`` > 1 and wings whose walls
        run in other directions, each part is read from the pass turned onto its own walls."""
        if self.max_directions > 1:
            directions = wall_directions(raster, max_directions=self.max_directions,
                                         min_share=self.min_direction_share)
            if len(directions) > 1:
                return self._detect_wings(raster, channels, cell, directions)
        angle = wall_angle(raster)
        if angle is None or abs(angle) < self.min_angle_deg:
            det, note = self.detector.detect(channels, cell=cell)
            why = "no walls to align to" if angle is None else f"walls within {self.min_angle_deg:g} deg of the axes"
            return det, [note, f"not turned ({why})"]
        det, note, canvas = self._turned(raster, channels, cell, angle)
        return det, [note, f"turned {-angle:+.1f} deg onto the walls' axes ({canvas[1]}x{canvas[0]} cells)"]

    def _turned(self, raster: Raster, channels: np.ndarray, cell: float,
                angle: float) -> tuple[Detections, str, tuple[int, int]]:
        """The detector's detections with the level turned by ``-angle`` deg, back on its grid;
        the detector's note and the turned canvas's shape."""
        shape = channels.shape[1:]
        if abs(angle) < self.min_angle_deg:
            det, note = self.detector.detect(channels, cell=cell)
            return det, note, shape
        # The canvas holds the scanned area (stray range outliers beyond it would widen the
        # canvas and shrink the level at the network's input size).
        seen = observed_mask(raster.density, window_cells=cells(0.45, cell, minimum=3) | 1)
        turn = Turn.onto_axes(seen, angle, margin=cells(self.margin_m, cell))
        turned = np.stack([turn.forward(c) for c in channels])
        det, note = self.detector.detect(turned, cell=cell)
        crops = as_cropped(det.probs)
        back = [turn.backward_window(v, crops.window(i), shape) for i, v in enumerate(crops.values)]
        probs = CroppedProbs(shape, [o for o, _ in back], [v for _, v in back])
        det = Detections(det.labels, det.scores, probs, mask_boxes(probs, self.network.mask_threshold))
        return det, note, turn.shape

    def _detect_wings(self, raster: Raster, channels: np.ndarray, cell: float,
                      directions: list[float]) -> tuple[Detections, list[str]]:
        """One pass per wall direction; an instance is kept from the pass turned onto the walls of
        the part of the level most of its mask lies in (:func:`direction_regions`)."""
        shape = channels.shape[1:]
        regions = direction_regions(raster, directions, window_m=self.region_window_m)
        thr = self.network.mask_threshold
        labels, scores, probs, notes = [], [], [], []
        for k, angle in enumerate(directions):
            det, note, _ = self._turned(raster, channels, cell, angle)
            notes.append(note)
            crops = as_cropped(det.probs)
            for i in range(len(det.labels)):
                r0, r1, c0, c1 = crops.window(i)
                on = crops.values[i] > thr
                if not on.any():
                    continue
                if int(np.argmax(np.bincount(regions[r0:r1, c0:c1][on], minlength=len(directions)))) != k:
                    continue
                labels.append(det.labels[i])
                scores.append(det.scores[i])
                probs.append(crops[[i]])
        if probs:
            p = CroppedProbs.concatenate(probs, shape)
            det = Detections(np.asarray(labels), np.asarray(scores, np.float32), p, mask_boxes(p, thr))
        else:
            det = Detections(np.zeros(0, np.int64), np.zeros(0, np.float32), CroppedProbs.empty(shape),
                             np.zeros((0, 4), np.float32))
        share = np.bincount(regions.ravel(), minlength=len(directions)) / regions.size
        parts = ", ".join(f"{-a:+.1f} deg ({100 * sh:.0f} %)" for a, sh in zip(directions, share))
        note = f"{len(directions)} wall directions: each part turned onto its own walls' axes ({parts})"
        return det, [notes[0], note]
