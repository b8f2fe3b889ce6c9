"""Closed doors from the scan: a door-wide stretch of wall whose surface steps back into it.

A closed door fills its doorway, so neither occupancy slice shows it: the leaf reads as wall at
floor height and the lintel over it as wall at ceiling height. But a leaf (about 4 cm) is thinner
than the wall it closes (8-25 cm), and it stands inside the wall's thickness, in the frame: seen
from either room, the wall's face steps back by a few centimetres over the door's width, from the
floor to the head of the door. A 5 cm raster cell cannot show that; the points can. The raster
keeps the points of a band of heights where doors stand and little else does (``band_xy``: 0.3 to
1.8 m above the floor, grid-frame XY), and this module reads them along the wall between each pair
of rooms that meet:

- the contact between the two room masks (the cells about as far from one as from the other, as
  for the wall gaps of :mod:`questmaps.segment.doorways`) gives the wall's stretch; its straightest
  part is kept (an L-shaped contact has two walls);
- the wall's direction is the angle, within ``max_turn_deg`` of the contact's, whose cross-wall
  profile of the points is sharpest (the room masks are drawn a little turned and short of the
  wall); its two faces are the two offsets, a wall's thickness apart, that have points along most
  of the wall's ``bin_m`` stretches (a closed door's leaf, or something on the wall, has points
  along only part of it), and its centre line lies midway between them;
- for each face, its depth in a stretch is the ``depth_quantile`` of the points' distances from
  the centre line on its side, and the face itself the ``face_quantile`` of those depths along
  the wall (furniture in front of a face only moves it outwards);
- a stretch is *recessed* when every face seen there (at least ``min_sides``) lies at least
  ``min_step_m`` and at least ``min_step_share`` of its half-thickness behind the face;
- a run of recessed stretches ``min_width_m``-``max_width_m`` long, with the face seen within
  ``flank_m`` beyond both ends, is a closed door (one stretch without points inside it does not
  break it).

Furniture against a wall puts the face in front of it (away from the midline), never behind, and
an open doorway has no points in the band at all, so neither reads as a recess. A wall thinner
than about 10 cm leaves the leaf too close to its faces for the step to stand out of the scan's
noise: such doors stay to the network.

The doorways found are handed to :func:`questmaps.segment.doorways.add_geometric_doorways` with the
wall gaps: they confirm a faint detection or, where no doorway joins the two rooms yet, are added.
No network and no training.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from questmaps.raster.grid import DOOR_BAND_M as BAND_M  # noqa: F401  (the heights the band keeps)
from questmaps.segment.wall_pairs import Gap, room_pairs


def recess_runs(band_rc: np.ndarray, line_rc: np.ndarray, *, cell: float, reach_m: float = 0.15,
                bin_m: float = 0.1, min_points: int = 6, min_step_m: float = 0.02, min_step_share: float = 0.35,
                min_width_m: float = 0.6, max_width_m: float = 1.4, flank_m: float = 0.3,
                max_bend_cells: float = 1.5, min_wall_share: float = 0.4, min_coverage: float = 0.6,
                face_m: tuple[float, float] = (0.035, 0.15), max_turn_deg: float = 8.0,
                depth_quantile: float = 0.5, face_quantile: float = 0.35,
                min_sides: int = 1) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
    """The recessed runs along one wall (see the module doc).

    band_rc: float (N, 2) row / column (cells, fractional) of the band points near the wall;
    line_rc: int (K, 2) the cells of the contact between the two rooms. ``face_m``: the range of
    half-thicknesses a face may have (else it is no wall's); ``min_wall_share``: the share of the
    wall's stretches both faces must be seen in; ``min_coverage``: the share a face must be read in
    (``min_points`` points a stretch); ``max_bend_cells``: how far off one line a contact may be.
    Returns (s0, s1, centre, axis) per run: its extent along ``axis`` (cells, from ``centre``).
    """
    if len(line_rc) < 3 or len(band_rc) < min_points:
        return []
    pts = line_rc.astype(np.float64) + 0.5
    pts = pts[_straightest(pts, tol=max_bend_cells)]  # one straight wall of an L-shaped contact
    if len(pts) < 3:
        return []
    centre = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    axis, normal = vt[0], vt[1]
    s_line = (pts - centre) @ axis
    lo, hi = s_line.min() - 0.5, s_line.max() + 0.5
    reach = reach_m / cell
    # the axis turned onto the wall: the sharpest cross-wall profile, in 1 then 0.2 degree steps
    d = band_rc - centre
    q = d[((d @ axis) >= lo) & ((d @ axis) <= hi)]
    if len(q) < min_points:
        return []
    q = q[:: max(len(q) // 4000, 1)]  # a few thousand points show the angle as well as all of them
    base = np.arctan2(axis[1], axis[0])
    turn = 0.0
    for span, step in ((max_turn_deg, 1.0), (1.0, 0.2)):
        turns = turn + np.deg2rad(np.arange(-span, span + 1e-9, step))
        scores = []
        for a in turns:
            tq = q @ np.array([-np.sin(base + a), np.cos(base + a)])
            h = np.bincount(np.floor((tq - tq.min()) / 0.2).astype(np.int64)).astype(np.float64)
            scores.append(float((h**2).sum()))
        turn = float(turns[int(np.argmax(scores))])
    axis = np.array([np.cos(base + turn), np.sin(base + turn)])
    normal = np.array([-axis[1], axis[0]])
    t0 = float(np.median((pts - centre) @ normal))
    mid = _pile(band_rc, centre, axis, normal, t0, lo, hi, reach, min_points, min_wall_share, cell=cell)
    if mid is None:
        return []
    s = d @ axis
    u = (d @ normal - mid) * cell
    near = (np.abs(u) <= reach_m) & (s >= lo) & (s <= hi)
    if near.sum() < min_points:
        return []
    s, u = s[near], u[near]
    bin_c = max(bin_m / cell, 1.0)
    n_bins = int(np.ceil((hi - lo) / bin_c))
    b = np.clip(((s - lo) / bin_c).astype(np.int64), 0, n_bins - 1)
    recessed = np.ones(n_bins, bool)
    face_seen = np.zeros(n_bins, bool)
    n_sides = np.zeros(n_bins, np.int64)
    for on in (u < 0, u >= 0):
        if on.sum() < min_points:
            continue
        depth, count = _bin_quantiles(b[on], np.abs(u[on]), n_bins, depth_quantile)
        ok = count >= min_points
        if ok.sum() < 4 or ok.mean() < min_coverage:  # this face is not seen along most of the wall
            continue
        face = float(np.quantile(depth[ok], face_quantile))  # the axis runs along the wall
        if not face_m[0] <= face <= face_m[1]:  # no wall's half-thickness
            continue
        step = face - depth
        hole = ok & (step >= np.maximum(min_step_m, min_step_share * face))
        recessed &= hole | ~ok
        n_sides += ok
        face_seen |= ok & ~hole
    recessed &= n_sides >= min_sides
    # a bin without points inside a run (a handle, a shadow) does not break it
    closed = ndimage.binary_closing(np.r_[False, recessed, False], structure=np.ones(3, bool))[1:-1]
    recessed = recessed | (closed & (n_sides == 0))
    flank = max(int(round(flank_m / (bin_c * cell))), 1)
    out = []
    lab, n = ndimage.label(recessed)
    for r in range(1, n + 1):
        idx = np.flatnonzero(lab == r)
        k0, k1 = int(idx[0]), int(idx[-1])
        width = (k1 - k0 + 1) * bin_c * cell
        if not min_width_m <= width <= max_width_m:
            continue
        if not (face_seen[max(k0 - flank, 0):k0].any() and face_seen[k1 + 1:k1 + 1 + flank].any()):
            continue
        out.append((lo + k0 * bin_c, lo + (k1 + 1) * bin_c, centre, axis))
    return out


def _straightest(pts: np.ndarray, *, tol: float) -> np.ndarray:
    """bool mask of the cells (K, 2) on the straight line (within ``tol`` cells) that holds most
    of them, tried every 2 degrees; all of them when they are one line already."""
    c = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    if np.std((pts - c) @ vt[1]) <= tol:
        return np.ones(len(pts), bool)
    best, best_n = None, -1
    for a in np.deg2rad(np.arange(0.0, 180.0, 2.0)):
        t = (pts - c) @ np.array([-np.sin(a), np.cos(a)])
        order = np.sort(t)
        # the densest window of width 2 * tol
        hi = np.searchsorted(order, order + 2 * tol, side="right")
        k = int(np.argmax(hi - np.arange(len(order))))
        n = int(hi[k] - k)
        if n > best_n:
            best_n, best = n, (t >= order[k]) & (t <= order[k] + 2 * tol)
    return best


def _pile(rc, centre, axis, normal, t0, lo, hi, reach, min_points, min_share, cell=0.05,
          thickness_m=(0.05, 0.3), bin_m=0.1) -> float | None:
    """Offset (cells, along ``normal`` from ``centre``) of the wall's centre line, midway between
    its two faces; None when there are too few points or no two faces ``thickness_m`` apart.

    A face runs the length of the wall, a closed door's leaf or a fixture on the wall only part of
    it: across the wall (1 cm steps within ``2 * reach`` of ``t0``), each offset is scored by the
    share of the wall's ``bin_m`` stretches that have points there, and the faces are the two
    peaks of that profile, a wall's thickness apart, that are both seen along most of the wall
    (the pair with the larger lesser share; each at least ``min_share``)."""
    d = rc - centre
    s, t = d @ axis, d @ normal
    keep = (s >= lo) & (s <= hi) & (np.abs(t - t0) <= 2 * reach)
    s, t = s[keep], t[keep] * cell
    if len(t) < min_points:
        return None
    step = 0.01
    n_t = int(np.ceil(4 * reach * cell / step)) + 1
    tk = np.clip(((t - (t0 - 2 * reach) * cell) / step).astype(np.int64), 0, n_t - 1)
    n_s = max(int(np.ceil((hi - lo) * cell / bin_m)), 1)
    sk = np.clip(((s - lo) * cell / bin_m).astype(np.int64), 0, n_s - 1)
    occ = np.zeros((n_s, n_t), bool)
    occ[sk, tk] = True
    occ = ndimage.binary_dilation(occ, structure=np.ones((1, 3), bool))  # a face within +-1 cm
    seen = occ.any(1)
    if seen.sum() < 3:
        return None
    share = occ[seen].mean(0)
    peaks = _peaks(share, distance=3)
    lo_k, hi_k = int(round(thickness_m[0] / step)), int(round(thickness_m[1] / step))
    pairs = [(min(share[a], share[b]), a, b) for i, a in enumerate(peaks) for b in peaks[i + 1:]
             if lo_k <= b - a <= hi_k]
    if not pairs:
        return None
    lesser, a, b = max(pairs)
    if lesser < min_share:
        return None
    return float(t0 - 2 * reach + (a + b + 1) / 2 * step / cell)


def _peaks(y: np.ndarray, *, distance: int) -> np.ndarray:
    """Indices (ascending) of the local maxima of ``y`` (> 0; a flat top at its middle), the higher
    kept where two lie closer than ``distance``."""
    change = np.flatnonzero(np.diff(y) != 0) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, len(y)] - 1
    vals = y[starts]
    left = np.r_[-np.inf, vals[:-1]]
    right = np.r_[vals[1:], -np.inf]
    top = (vals > left) & (vals > right) & (vals > 0)
    cand = (starts[top] + ends[top]) // 2
    kept: list[int] = []
    for k in cand[np.argsort(-y[cand], kind="stable")]:
        if all(abs(k - j) >= distance for j in kept):
            kept.append(int(k))
    return np.array(sorted(kept), np.int64)


def _bin_quantiles(b: np.ndarray, v: np.ndarray, n_bins: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``q`` quantile (lower order statistic) of ``v`` per bin ``b`` (nan where empty) and the
    counts, without a loop over points."""
    order = np.lexsort((v, b))
    b, v = b[order], v[order]
    count = np.bincount(b, minlength=n_bins)
    start = np.r_[0, np.cumsum(count)[:-1]]
    out = np.full(n_bins, np.nan)
    has = count > 0
    out[has] = v[start[has] + np.floor(q * (count[has] - 1)).astype(np.int64)]
    return out, count


def find_closed_doors(
    band_xy: np.ndarray, grid, room_masks: list[np.ndarray], room_ids: list[int], *, band_m: float = 0.4,
    margin_m: float = 0.15, max_points: int = 1_000_000, **run_kwargs,
) -> list:
    """Closed doors (as :class:`~questmaps.segment.wall_pairs.Gap`) in the walls between pairs of rooms.

    band_xy: float (N, 2) grid-frame XY (m) of the level's points in the door band
    (``Raster.band_xy``); grid: the raster's ``GridSpec``; room_masks: bool (H, W) each, on the
    grid; room_ids: one per mask. Pairs within ``2 * band_m`` of each other are read; a door's
    mask is its stretch of the wall widened by ``margin_m`` into the two rooms (the zone a
    ground-truth doorway covers). Beyond ``max_points`` a regular subsample is read (a wall's
    10 cm still holds dozens of points in a dense scan). ``run_kwargs`` go to :func:`recess_runs`.
    """
    if len(room_masks) < 2 or band_xy is None or len(band_xy) == 0:
        return []
    cell, shape = grid.cell, grid.shape
    band_xy = band_xy[:: int(np.ceil(len(band_xy) / max_points))] if len(band_xy) > max_points else band_xy
    rc_all = np.c_[(band_xy[:, 1] - grid.origin_y) / cell, (band_xy[:, 0] - grid.origin_x) / cell]
    # points sorted by row, so each pair reads only the rows of its crop
    ri = np.floor(rc_all).astype(np.int32)
    inside = (ri[:, 0] >= 0) & (ri[:, 0] < shape[0]) & (ri[:, 1] >= 0) & (ri[:, 1] < shape[1])
    rc_all, ri = rc_all[inside], ri[inside]
    order = np.argsort(ri[:, 0], kind="stable")
    rc_all, ri = rc_all[order], ri[order]
    row_start = np.searchsorted(ri[:, 0], np.arange(shape[0] + 1, dtype=np.int32))
    band = max(2, int(round(band_m / cell)))
    margin = margin_m / cell
    min_contact = run_kwargs.get("min_width_m", 0.6) / cell
    doors = []
    for i, j, sl, da, db, zone, line in room_pairs(room_masks, shape, band, min_contact=min_contact):
        p0, p1 = row_start[sl[0].start], row_start[sl[0].stop]
        cc = ri[p0:p1, 1]
        keep = (cc >= sl[1].start) & (cc < sl[1].stop)
        if not keep.any():
            continue
        rc = rc_all[p0:p1][keep] - np.array([sl[0].start, sl[1].start], np.float64)
        cell_rc = np.floor(rc).astype(np.int64)
        rc = rc[zone[cell_rc[:, 0], cell_rc[:, 1]]]
        runs = recess_runs(rc, np.argwhere(line), cell=cell, **run_kwargs)
        if not runs:
            continue
        zr, zc = np.nonzero(zone)
        reach = float(np.median((da + db)[line])) + margin
        for s0, s1, centre, axis in runs:
            zs = (np.c_[zr, zc] + 0.5 - centre) @ axis
            sel = (zs >= s0) & (zs <= s1)
            crop = np.zeros(zone.shape, bool)
            crop[zr[sel], zc[sel]] = True
            crop &= (da <= reach) & (db <= reach)
            if not crop.any():
                continue
            mask = np.zeros(shape, bool)
            mask[sl] = crop
            doors.append(Gap(mask=mask, room_a=int(min(room_ids[i], room_ids[j])),
                             room_b=int(max(room_ids[i], room_ids[j])), width_m=float((s1 - s0) * cell)))
    return doors
