import numpy as np
import pytest
from scipy import ndimage
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from questmaps.errors import InputError
from questmaps.metrics.segmentation import gt_masks, mask_iou, segmentation_metrics
from questmaps.raster.grid import GridSpec, Raster, fit_grid
from questmaps.scene import RoomGT, TransitionGT
from questmaps.segment.geometric.segmenter import GeometricSegmenter, geometric_segment
from questmaps.segment.polygons import polygon_to_mask

WALL = 0.15


def _faces(solid: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Cells a surface between ``solid`` and ``free`` passes through: its points (with noise) land
    on both sides of the boundary, so both neighbouring cell rows are occupied."""
    eight = np.ones((3, 3), bool)
    return (solid & ndimage.binary_dilation(free, eight)) | (free & ndimage.binary_dilation(solid, eight))


def scan_raster(
    rooms: list[Polygon],
    doors: list[tuple[Polygon, str]] = (),
    furniture: list[tuple[Polygon, bool]] = (),
    *,
    cell: float = 0.05,
    outliers: float = 0.0,
    seed: int = 0,
) -> Raster:
    """The raster a scan of these rooms would give, drawn directly on the grid.

    rooms: interiors (world m); walls of thickness WALL surround them. doors: (footprint in the
    wall, kind) with kind "lintel" (floor free, lintel above), "open" (no lintel) or "closed"
    (a leaf fills it). furniture: (footprint, tall) - tall furniture reaches the ceiling slice.
    Only surfaces a scanner inside the rooms sees are occupied: wall faces (the cell rows either
    side of the face), lintel faces, furniture; wall interiors and the outside stay empty. ``outliers`` scatters that share of
    cells as stray points (density everywhere, a quarter of them in each slice).
    """
    rng = np.random.default_rng(seed)
    inner = unary_union(rooms)
    outline = inner.buffer(WALL, join_style="mitre")
    x0, y0, x1, y1 = outline.bounds
    grid = fit_grid(np.array([[x0, y0], [x1, y1]]), cell=cell, padding_m=0.5)
    empty = np.zeros(grid.shape, bool)

    def union(geoms):
        return np.any([polygon_to_mask(g, grid) for g in geoms] or [empty], axis=0)

    open_floor = union([d for d, k in doors if k != "closed"])
    lintel = union([d for d, k in doors if k in ("lintel", "closed")])
    leaf = union([d for d, k in doors if k == "closed"])
    furn = union([f for f, _ in furniture])
    tall = union([f for f, t in furniture if t])
    free = polygon_to_mask(inner, grid) | open_floor
    solid = polygon_to_mask(outline, grid) & ~free
    o_floor = _faces(solid | leaf, free & ~leaf) | furn
    o_ceiling = _faces(solid | lintel, free & ~lintel) | tall
    density = np.where(free, rng.uniform(0.1, 0.4, grid.shape), 0.0)
    density[o_floor | o_ceiling] = 1.0
    if outliers:
        stray = rng.random(grid.shape) < outliers
        density[stray] = np.maximum(density[stray], 0.02)
        o_floor = o_floor | (stray & (rng.random(grid.shape) < 0.25))
        o_ceiling = o_ceiling | (stray & (rng.random(grid.shape) < 0.25))
    return Raster(density.astype(np.float32), o_ceiling, o_floor, grid, 0, 0.0, 2.6)


# Three rooms: A | B side by side (door with lintel), C above both (A-C opening without lintel,
# B-C door with lintel).
A = box(0.0, 0.0, 4.0, 3.3)
B = box(4.15, 0.0, 7.15, 3.3)
C = box(0.0, 3.45, 7.15, 6.0)
D_AB = box(4.0, 1.2, 4.15, 2.1)
D_AC = box(1.0, 3.3, 2.0, 3.45)
D_BC = box(5.0, 3.3, 5.9, 3.45)


def _region(door: Polygon, margin: float = 0.15) -> Polygon:
    """The GT doorway region of a rectangular wall strip: the strip widened across the wall by
    ``margin`` into both rooms (as the generator's ``transition_region``)."""
    pts = np.asarray(door.minimum_rotated_rectangle.exterior.coords)[:3]
    e1, e2 = pts[1] - pts[0], pts[2] - pts[1]
    n = e1 if np.linalg.norm(e1) < np.linalg.norm(e2) else e2
    n = n / np.linalg.norm(n) * margin
    return unary_union([door, affinity.translate(door, *n), affinity.translate(door, *-n)]).convex_hull


def _gt(raster, rooms, doors):
    return gt_masks(
        [RoomGT(i, 0, "room", p) for i, p in enumerate(rooms)],
        [TransitionGT(i, 0, _region(d), 0, 1) for i, d in enumerate(doors)],
        raster.grid,
        level=0,
    )


def _best_iou(gt_list, pred_list) -> np.ndarray:
    """Per GT mask, its best IoU with any predicted mask."""
    iou = mask_iou(gt_list, pred_list)
    return iou.max(axis=1) if iou.size else np.zeros(len(gt_list))


def test_doorway_with_lintel_splits_two_rooms_and_is_linked():
    r = scan_raster([A, B], [(D_AB, "lintel")])
    seg = geometric_segment(r)
    gt = _gt(r, [A, B], [D_AB])
    assert len(seg.rooms) == 2 and len(seg.transitions) == 1
    assert (_best_iou(gt.rooms, [x.mask for x in seg.rooms]) > 0.9).all()
    assert _best_iou(gt.transitions, [seg.transitions[0].mask])[0] > 0.6
    t = seg.transitions[0]
    assert {t.room_a, t.room_b} == {0, 1}
    assert seg.method == "geometric"


def test_three_rooms_with_and_without_lintel_score_perfectly():
    r = scan_raster([A, B, C], [(D_AB, "lintel"), (D_AC, "open"), (D_BC, "lintel")], [(box(1, 1, 2, 2), False)])
    seg = geometric_segment(r)
    res = segmentation_metrics([_gt(r, [A, B, C], [D_AB, D_AC, D_BC])], [seg])
    assert res["room_ap50"] == pytest.approx(1.0)
    assert res["transition_ap50"] == pytest.approx(1.0)
    neck = [t for t in seg.transitions if t.score < 0.9]
    assert len(neck) == 1 and any("without a lintel" in n for n in seg.notes)


def test_masks_are_disjoint_and_polygons_in_world_metres():
    r = scan_raster([A, B, C], [(D_AB, "lintel"), (D_AC, "open"), (D_BC, "lintel")])
    seg = geometric_segment(r)
    owners = np.sum([x.mask for x in seg.rooms], axis=0)
    assert owners.max() == 1
    doors = np.any([t.mask for t in seg.transitions], axis=0)
    in_walls = np.any([polygon_to_mask(d, r.grid) for d in (D_AB, D_AC, D_BC)], axis=0)
    assert not (owners.astype(bool) & doors & in_walls).any()  # the opening itself belongs to no room
    # a transition reaches the 0.15 m threshold into the rooms on both sides, as the GT regions do
    assert (owners.astype(bool) & doors).sum() * r.grid.cell**2 <= 3 * 2 * 0.15 * 1.0 + 0.1
    for x in seg.rooms + seg.transitions:
        assert x.polygon.area == pytest.approx(x.mask.sum() * r.grid.cell**2, rel=0.1)
        assert 0.0 <= x.score <= 1.0
    big = max(seg.rooms, key=lambda x: x.mask.sum())
    assert big.polygon.intersection(C).area > 0.9 * C.area


def test_wide_opening_and_l_shaped_room_are_not_over_split():
    # An L-shaped room (no neck) and a 3 m wide opening between two rooms stay one room each.
    ell = Polygon([(0, 0), (6, 0), (6, 2), (2, 2), (2, 5), (0, 5)])
    r = scan_raster([ell])
    assert len(geometric_segment(r).rooms) == 1
    left, right = box(0, 0, 3.5, 3.5), box(3.65, 0, 7, 3.5)
    r = scan_raster([left, right], [(box(3.5, 0.25, 3.65, 3.25), "open")])
    assert len(geometric_segment(r).rooms) == 1  # open plan: a known failure, merged


def test_tall_furniture_is_filled_into_its_room():
    room = box(0, 0, 5, 4)
    r = scan_raster([room], furniture=[(box(2, 1.5, 3, 2.5), True), (box(0, 3.4, 1.5, 4), False)])
    seg = geometric_segment(r)
    assert len(seg.rooms) == 1 and seg.transitions == []
    assert _best_iou(_gt(r, [room], []).rooms, [seg.rooms[0].mask])[0] > 0.93


def test_closed_door_gives_rooms_but_no_transition():
    r = scan_raster([A, B], [(D_AB, "closed")])
    seg = geometric_segment(r)
    assert len(seg.rooms) == 2 and seg.transitions == []


@pytest.mark.parametrize("cell", [0.04, 0.1])
def test_parameters_in_metres_work_at_other_resolutions(cell):
    # Shifted off the cell lattice so no wall line runs exactly through cell centres.
    rooms = [affinity.translate(g, 0.013, 0.017) for g in (A, B, C)]
    doors = [affinity.translate(g, 0.013, 0.017) for g in (D_AB, D_AC, D_BC)]
    r = scan_raster(rooms, list(zip(doors, ["lintel", "open", "lintel"])), cell=cell)
    res = segmentation_metrics([_gt(r, rooms, doors)], [geometric_segment(r)])
    assert res["room_f1"] == pytest.approx(1.0)
    assert res["transition_f1"] == pytest.approx(1.0)


def test_rotated_house_and_stray_points():
    rot = {"angle": 27.0, "origin": (0, 0)}
    rooms = [affinity.rotate(g, **rot) for g in (A, B, C)]
    doors = [affinity.rotate(g, **rot) for g in (D_AB, D_AC, D_BC)]
    r = scan_raster(rooms, list(zip(doors, ["lintel", "open", "lintel"])), outliers=0.03, seed=3)
    res = segmentation_metrics([_gt(r, rooms, doors)], [geometric_segment(r)])
    assert res["room_f1"] == pytest.approx(1.0)
    assert res["transition_recall"] >= 2 / 3


def test_one_room_scene():
    r = scan_raster([box(0, 0, 3, 3)])
    seg = geometric_segment(r)
    assert len(seg.rooms) == 1 and seg.transitions == []


def test_empty_and_malformed_rasters_raise_clear_errors():
    grid = GridSpec(0.0, 0.0, 0.05, 40, 30)
    z = np.zeros(grid.shape, bool)
    empty = Raster(np.zeros(grid.shape, np.float32), z, z, grid, 0, 0.0, 2.6)
    with pytest.raises(InputError, match="no observed floor"):
        geometric_segment(empty)
    full = np.ones(grid.shape, bool)
    walls_only = Raster(np.ones(grid.shape, np.float32), full, full, grid, 0, 0.0, 2.6)
    with pytest.raises(InputError, match="no free floor region"):
        geometric_segment(walls_only)
    bad = Raster(np.zeros((3, 3), np.float32), z, z, grid, 0, 0.0, 2.6)
    with pytest.raises(InputError, match="shape"):
        geometric_segment(bad)


def test_segmenter_object_matches_function():
    r = scan_raster([A, B], [(D_AB, "lintel")])
    a = GeometricSegmenter(min_room_area_m2=2.0).segment(r)
    b = geometric_segment(r, min_room_area_m2=2.0)
    assert [x.mask.sum() for x in a.rooms] == [x.mask.sum() for x in b.rooms]
    assert [x.score for x in a.transitions] == [x.score for x in b.transitions]
