"""Synthetic house generator: layout, doorways, furnishing, mesh and ground truth invariants."""

from __future__ import annotations

import csv
import json
from importlib import resources

import networkx as nx
import numpy as np
import pytest
import shapely
from shapely import wkt
from shapely.geometry import Polygon, box

from questmaps.errors import InputError
from questmaps.label.room_types import ROOM_LABELS
from questmaps.scene import ObjectGT
from questmaps.synth.build import TRANSITION_MARGIN_M, build_house
from questmaps.synth.furnish import furnish_room, sample_categories
from questmaps.synth.house import SURFACE_CLASSES, House
from questmaps.synth.priors import object_classes, object_sizes, room_furniture
from questmaps.synth.style import HELDOUT_TOKENS, draw_style, style_tokens

FLOOR_COVERS = {"rug", "exercise mat"}

STYLES = {
    "rect": {"footprint": "rect", "wall_style": "manhattan", "two_storey": False, "n_rooms": 8},
    "L_angled": {"footprint": "L", "wall_style": "angled", "two_storey": False},
    "U_curved": {"footprint": "U", "wall_style": "curved", "two_storey": False, "n_rooms": 12},
    "T_two": {"footprint": "T", "two_storey": True, "n_rooms": 6},
    "office": {"building": "office", "n_rooms": 10, "two_storey": False},
}


@pytest.fixture(scope="module")
def houses() -> dict[str, House]:
    return {name: build_house(seed=k + 11, style=style) for k, (name, style) in enumerate(STYLES.items())}


def _footprint(o) -> Polygon:
    axes = o.rotation[:2, :2] * o.half_extents[:2]
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], float)
    return Polygon(o.center[:2] + signs @ axes.T)


def _room(h: House, room_id: int):
    return next(r for r in h.rooms if r.room_id == room_id)


def _all(houses: dict[str, House]):
    return list(houses.items())


# --- determinism and counts -------------------------------------------------------------------


def test_same_seed_same_house_and_other_seed_differs():
    a, b, c = build_house(seed=5), build_house(seed=5), build_house(seed=6)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.triangles, b.triangles)
    assert [r.polygon.wkt for r in a.rooms] == [r.polygon.wkt for r in b.rooms]
    assert [(o.category, tuple(o.center)) for o in a.objects] == [
        (o.category, tuple(o.center)) for o in b.objects]
    assert np.array_equal(a.scanner_positions, b.scanner_positions)
    assert a.meta == b.meta
    assert a.meta["seed"] == 5 and c.meta["seed"] == 6
    assert len(a.vertices) != len(c.vertices) or not np.array_equal(a.vertices, c.vertices)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_room_counts_in_range_per_level(seed):
    h = build_house(seed=seed, min_rooms=4, max_rooms=9)
    for lvl in h.levels:
        n = sum(r.level == lvl.index for r in h.rooms)
        assert 4 <= n <= 9
    assert {r.label for r in h.rooms} <= set(ROOM_LABELS)


def test_n_rooms_style_is_exact(houses):
    for name in ("rect", "U_curved", "office"):
        h = houses[name]
        assert len(h.rooms) == STYLES[name]["n_rooms"]


# --- plan geometry ----------------------------------------------------------------------------


def test_rooms_disjoint_and_inside_footprint(houses):
    for name, h in _all(houses):
        outline = wkt.loads(h.meta["footprint_wkt"])
        for lvl in h.levels:
            rooms = [r for r in h.rooms if r.level == lvl.index]
            for r in rooms:
                assert r.polygon.is_valid and r.polygon.area > 1.0, name
                assert r.polygon.within(outline.buffer(1e-6)), name
            for i, a in enumerate(rooms):
                for b in rooms[i + 1 :]:
                    assert a.polygon.intersection(b.polygon).area < 1e-6, (name, a.room_id, b.room_id)


def test_every_room_reachable_through_transitions(houses):
    for name, h in _all(houses):
        g = nx.Graph()
        g.add_nodes_from(r.room_id for r in h.rooms)
        g.add_edges_from((t.room_a, t.room_b) for t in h.transitions)
        assert nx.is_connected(g), name


def test_transitions_lie_between_exactly_their_two_rooms(houses):
    for name, h in _all(houses):
        ids = [t.transition_id for t in h.transitions]
        assert ids == list(range(len(ids)))
        for t in h.transitions:
            assert t.room_a < t.room_b
            if t.kind == "stairs":
                continue
            # The doorway region crosses the wall and reaches TRANSITION_MARGIN_M into both of
            # its rooms, and into no other room.
            into = {r.room_id: r.polygon.intersection(t.polygon).area for r in h.rooms
                    if r.level == t.level}
            near = {rid for rid, a in into.items() if a > 1e-4}
            assert near == {t.room_a, t.room_b}, (name, t)


def test_doorway_sizes_and_lintels(houses):
    kinds = set()
    for name, h in _all(houses):
        for t in h.transitions:
            kinds.add(t.kind)
            if t.kind in ("door_open", "door_closed"):
                rect = np.asarray(shapely.minimum_rotated_rectangle(t.polygon).exterior.coords)
                sides = np.linalg.norm(np.diff(rect, axis=0), axis=1)[:2]
                assert 0.69 <= sides.max() <= 1.21, (name, sides)
                margin = 2 * TRANSITION_MARGIN_M
                assert 0.07 + margin <= sides.min() <= 0.31 + margin, (name, sides)
                assert t.has_lintel
        d = h.meta["dims"]
        assert 0.08 <= d["wall_t"] <= d["ext_t"] <= 0.3
        assert 2.0 <= d["door_top"] <= 2.2 and 2.3 <= d["height"] <= 3.5
        assert 0.6 <= d["sill"] <= 1.0
    assert {"door_open", "door_closed"} <= kinds


def test_two_storey_has_two_levels_joined_by_stairs(houses):
    h = houses["T_two"]
    assert [lvl.index for lvl in h.levels] == [0, 1]
    slab = h.levels[1].floor_z - h.levels[0].ceiling_z
    assert 0.2 <= slab <= 0.35
    stairs = [t for t in h.transitions if t.kind == "stairs"]
    assert len(stairs) == 1
    a, b = _room(h, stairs[0].room_a), _room(h, stairs[0].room_b)
    assert (a.level, b.level) == (0, 1) and a.label == b.label == "staircase"
    assert a.polygon.intersection(b.polygon).area > 0.9 * a.polygon.area  # same XY
    assert np.any(h.triangle_class == SURFACE_CLASSES["stairs"])
    # Steps climb from one floor to the other.
    tri = h.vertices[h.triangles[h.triangle_class == SURFACE_CLASSES["stairs"]]]
    assert tri[..., 2].min() >= h.levels[0].floor_z - 1e-4
    assert tri[..., 2].max() >= h.levels[1].floor_z - 1e-3


def test_single_storey_has_no_stairs(houses):
    h = houses["rect"]
    assert len(h.levels) == 1
    assert not any(t.kind == "stairs" for t in h.transitions)
    assert not np.any(h.triangle_class == SURFACE_CLASSES["stairs"])


# --- objects and scanners ---------------------------------------------------------------------


def test_objects_inside_their_rooms_and_not_overlapping(houses):
    for name, h in _all(houses):
        assert h.objects, name
        assert [o.object_id for o in h.objects] == list(range(len(h.objects)))
        by_room: dict[int, list] = {}
        for o in h.objects:
            room = _room(h, o.room_id)
            assert o.level == room.level
            assert _footprint(o).within(room.polygon.buffer(1e-3)), (name, o.category)
            lvl = h.levels[o.level]
            assert o.center[2] - o.half_extents[2] >= lvl.floor_z - 1e-6
            assert o.center[2] + o.half_extents[2] <= lvl.ceiling_z + 1e-6 or o.category == "stairs"
            if o.category != "stairs":
                by_room.setdefault(o.room_id, []).append(o)
        for objs in by_room.values():
            for i, a in enumerate(objs):
                for b in objs[i + 1 :]:
                    if {a.category, b.category} & FLOOR_COVERS:
                        continue
                    xy = _footprint(a).intersection(_footprint(b)).area
                    za = (a.center[2] - a.half_extents[2], a.center[2] + a.half_extents[2])
                    zb = (b.center[2] - b.half_extents[2], b.center[2] + b.half_extents[2])
                    z = min(za[1], zb[1]) - max(za[0], zb[0])
                    assert xy < 1e-3 or z < 1e-3, (name, a.category, b.category)


def test_scanners_in_free_floor_space(houses):
    for name, h in _all(houses):
        assert len(h.scanner_positions) == len(h.scanner_rooms) >= len(h.rooms) // 2
        for p, rid in zip(h.scanner_positions, h.scanner_rooms):
            room = _room(h, int(rid))
            assert room.polygon.contains(shapely.Point(p[0], p[1])), name
            height = p[2] - h.levels[room.level].floor_z
            assert 1.2 - 1e-4 <= height <= 1.7 + 1e-4
            for o in h.objects:
                if o.room_id == rid and o.center[2] - o.half_extents[2] < p[2]:
                    assert not _footprint(o).contains(shapely.Point(p[0], p[1])), (name, o.category)


# --- mesh ---------------------------------------------------------------------------------------


def test_mesh_is_well_formed(houses):
    classes = set(SURFACE_CLASSES.values())
    for name, h in _all(houses):
        v, t = h.vertices, h.triangles
        assert v.dtype == np.float32 and v.ndim == 2 and v.shape[1] == 3
        assert t.dtype == np.int32 and t.shape[1] == 3 and len(t) > 100
        assert np.isfinite(v).all()
        assert t.min() >= 0 and t.max() < len(v)
        assert h.triangle_class.dtype == np.uint8 and len(h.triangle_class) == len(t)
        assert h.triangle_room.dtype == np.int32 and len(h.triangle_room) == len(t)
        assert set(np.unique(h.triangle_class)) <= classes
        present = {k for k, c in SURFACE_CLASSES.items() if np.any(h.triangle_class == c)}
        assert {"floor", "ceiling", "wall", "window", "furniture", "door_leaf"} <= present, name
        ids = {r.room_id for r in h.rooms} | {-1}
        assert set(np.unique(h.triangle_room)) <= ids
        # Floors of every room are meshed at their level's floor height.
        floors = h.triangle_class == SURFACE_CLASSES["floor"]
        for r in h.rooms:
            sel = floors & (h.triangle_room == r.room_id)
            assert sel.any(), (name, r.room_id)
            z = v[t[sel]][..., 2]
            assert np.allclose(z, h.levels[r.level].floor_z, atol=1e-4)
        lo = min(lvl.floor_z for lvl in h.levels)
        hi = max(lvl.ceiling_z for lvl in h.levels)
        assert v[:, 2].min() >= lo - 1e-3 and v[:, 2].max() <= hi + 1.0


def test_rotation_style_rotates_the_plan():
    a = build_house(seed=21, style={"rotation_deg": 0.0, "footprint": "rect"})
    b = build_house(seed=21, style={"rotation_deg": 30.0, "footprint": "rect"})
    angles = []
    for h in (a, b):
        outline = wkt.loads(h.meta["footprint_wkt"])
        ring = np.asarray(outline.exterior.coords)
        d = np.diff(ring, axis=0)
        longest = d[np.argmax(np.hypot(d[:, 0], d[:, 1]))]
        angles.append(np.degrees(np.arctan2(longest[1], longest[0])) % 90.0)
    assert angles[0] == pytest.approx(0.0, abs=1e-3) or angles[0] == pytest.approx(90.0, abs=1e-3)
    assert angles[1] == pytest.approx(30.0, abs=1e-3)


# --- styles -----------------------------------------------------------------------------------


def test_heldout_styles_never_drawn_unless_asked():
    held = ("curved_walls", "two_storey", "U_footprint", "rotated")
    for seed in range(300):
        st = draw_style(rng=np.random.default_rng(seed), min_rooms=3, max_rooms=15,
                        two_storey_share=0.5, heldout_styles=held)
        assert not style_tokens(st) & set(held)
    h = build_house(seed=2, style={"wall_style": "curved", "footprint": "U"}, heldout_styles=held)
    assert h.meta["style"]["wall_style"] == "curved" and h.meta["style"]["footprint"] == "U"
    # Without the hold-out the same draws do produce those styles.
    drawn = [draw_style(rng=np.random.default_rng(s), min_rooms=3, max_rooms=15,
                        two_storey_share=0.5) for s in range(300)]
    tokens = set().union(*(style_tokens(d) for d in drawn))
    assert set(held) <= tokens


def test_style_recorded_in_meta(houses):
    for name, h in _all(houses):
        st = h.meta["style"]
        for key, value in STYLES[name].items():
            assert st[key] == value
        assert style_tokens(st) <= HELDOUT_TOKENS
        assert json.loads(json.dumps(h.meta)) == h.meta  # plain JSON
        assert h.meta["rooms_per_level"] == [sum(r.level == lv.index for r in h.rooms)
                                             for lv in h.levels]


@pytest.mark.parametrize("style", [
    {"": 1}, {"colour": "red"}, {"footprint": "Z"}, {"wall_style": ""}, {"two_storey": "yes"},
    {"open_plan": 1.5}, {"rotation_deg": float("nan")}, {"n_rooms": 0}, {"building": None},
])
def test_malformed_style_raises(style):
    with pytest.raises(InputError):
        build_house(seed=0, style=style)


def test_bad_arguments_raise():
    with pytest.raises(InputError):
        build_house(seed=0, heldout_styles=("no_such_style",))
    with pytest.raises(InputError):
        build_house(seed=0, style=["footprint", "L"])  # type: ignore[arg-type]
    with pytest.raises(InputError):
        build_house(seed=0, min_rooms=5, max_rooms=4)
    with pytest.raises(InputError):
        build_house(seed=0, heldout_styles=("manhattan_walls", "angled_walls", "curved_walls"))


def test_empty_style_is_the_default_house():
    a, b = build_house(seed=4, style={}), build_house(seed=4)
    assert a.meta == b.meta and np.array_equal(a.vertices, b.vertices)


# --- furnishing -------------------------------------------------------------------------------


def test_priors_tables_cover_all_room_types_and_classes():
    table = room_furniture()
    assert set(table) == set(ROOM_LABELS)
    assert all(table[label] for label in ROOM_LABELS)
    classes = set(object_classes())
    assert len(classes) == 34
    assert {s.mpcat40 for s in object_sizes().values()} <= classes
    text = resources.files("questmaps.data").joinpath("furniture.csv").read_text()
    rows = list(csv.DictReader(text.splitlines()))
    rooms_with = {}
    for r in rows:
        rooms_with.setdefault(r["category"], set()).add(r["room_type"])
    for common in ("plant", "picture"):
        assert len(rooms_with[common]) >= 12
    # Real ambiguity: several living spaces share sofas and TVs.
    for label in ("living room", "family room", "television room", "lounge"):
        assert label in rooms_with["sofa"] and label in rooms_with["television"]


def test_furnish_room_places_objects_inside_and_clear_of_keepout():
    room = box(0.0, 0.0, 5.0, 4.0)
    door = box(0.0, 1.5, 1.0, 2.5)
    for seed in range(20):
        objs = furnish_room(label="living room", polygon=room, room_id=7, level=0, floor_z=0.5,
                            rng=np.random.default_rng(seed), first_object_id=100, keepout=[door],
                            ceiling_z=3.0)
        assert [o.object_id for o in objs] == list(range(100, 100 + len(objs)))
        for o in objs:
            fp = _footprint(o)
            assert fp.within(room.buffer(1e-6)) and fp.intersection(door).area < 1e-6
            assert o.room_id == 7 and o.category in object_sizes()
            assert 0.5 - 1e-9 <= o.center[2] - o.half_extents[2]
            assert o.center[2] + o.half_extents[2] <= 3.0
            assert np.allclose(o.rotation.T @ o.rotation, np.eye(3), atol=1e-9)


def test_furnish_against_wall_objects_face_into_room():
    room = box(0.0, 0.0, 6.0, 5.0)
    seen = 0
    for seed in range(30):
        for o in furnish_room(label="bedroom", polygon=room, room_id=0, level=0, floor_z=0.0,
                              rng=np.random.default_rng(seed)):
            if o.category in ("bed", "wardrobe", "bookshelf", "dresser"):
                seen += 1
                back = o.center[:2] - o.rotation[:2, 1] * o.half_extents[1]
                # The back edge touches a wall and the front axis points inside.
                assert room.exterior.distance(shapely.Point(*back)) < 0.06
                assert room.contains(shapely.Point(*(o.center[:2] + o.rotation[:2, 1] * 0.1)))
    assert seen > 10


def test_furnish_stacks_objects_on_supports():
    stacked = 0
    for seed in range(40):
        objs = furnish_room(label="kitchen", polygon=box(0, 0, 5, 4), room_id=0, level=0,
                            floor_z=0.0, rng=np.random.default_rng(seed))
        counters = [o for o in objs if o.category in ("kitchen counter", "kitchen island")]
        for o in objs:
            if o.category in ("microwave", "kitchen sink", "stove"):
                bottom = o.center[2] - o.half_extents[2]
                tops = [c.center[2] + c.half_extents[2] for c in counters]
                assert any(abs(bottom - t) < 1e-9 for t in tops) or o.category == "microwave"
                stacked += 1
    assert stacked > 20


def test_room_type_changes_contents():
    rng = np.random.default_rng(0)
    bath = [c for _ in range(50) for c in sample_categories(label="bathroom", rng=rng)]
    hall = [c for _ in range(50) for c in sample_categories(label="hallway", rng=rng)]
    assert bath.count("toilet") > 40 and "toilet" not in hall
    assert len(hall) < len(bath) / 2


@pytest.mark.parametrize("polygon", [Polygon(), box(0, 0, 1, 1).difference(box(0, 0, 1, 1)),
                                     Polygon([(0, 0), (1, 1), (1, 0), (0, 1)])])
def test_furnish_bad_polygon_raises(polygon):
    with pytest.raises(InputError):
        furnish_room(label="bedroom", polygon=polygon, room_id=0, level=0, floor_z=0.0,
                     rng=np.random.default_rng(0))


def test_furnish_unknown_label_raises_and_tiny_room_is_empty():
    with pytest.raises(InputError):
        furnish_room(label="ballroom", polygon=box(0, 0, 3, 3), room_id=0, level=0, floor_z=0.0,
                     rng=np.random.default_rng(0))
    objs = furnish_room(label="bedroom", polygon=box(0, 0, 0.3, 0.3), room_id=0, level=0,
                        floor_z=0.0, rng=np.random.default_rng(0))
    assert objs == []


@pytest.mark.parametrize("label, size", [("bathroom", (3.2, 1.1)), ("bathroom", (2.0, 3.3)),
                                         ("dining room", (3.0, 2.6)), ("bedroom", (3.0, 3.0)),
                                         ("kitchen", (2.4, 3.6))])
def test_furniture_leaves_the_door_and_every_floor_object_within_reach(label, size):
    # Narrow rooms, furnished as the generator furnishes them: nothing on the floor walls a
    # door or another object off from the walkway (a shower across a narrow bathroom).
    from questmaps.synth.furnish import out_of_reach, walked_round

    room = box(0.0, 0.0, *size)
    door = box(0.0, 0.2, 0.6, 0.9)
    on_floor = 0
    for seed in range(25):
        objs = furnish_room(label=label, polygon=room, room_id=0, level=0, floor_z=0.0,
                            rng=np.random.default_rng(seed), keepout=[door])
        on_floor += sum(walked_round(o, 0.0) for o in objs)
        lost, doors = out_of_reach(room, objs, floor_z=0.0, keepout=[door])
        assert doors == [] and lost == [], (seed, [objs[i].category for i in lost])
    assert on_floor > 25


def test_out_of_reach_names_what_a_walkway_does_not_reach():
    from questmaps.synth.furnish import out_of_reach

    def thing(category, x0, y0, x1, y1, h=0.9):
        return ObjectGT(object_id=0, room_id=0, level=0, category=category,
                        center=np.array([(x0 + x1) / 2, (y0 + y1) / 2, h / 2]), rotation=np.eye(3),
                        half_extents=np.array([(x1 - x0) / 2, (y1 - y0) / 2, h / 2]))

    room = box(0.0, 0.0, 3.2, 1.1)
    door = box(0.0, 0.2, 0.6, 0.9)
    vanity = thing("bathroom vanity", 2.7, 0.1, 3.2, 1.0)
    across = thing("shower", 1.5, 0.0, 2.4, 1.05, h=2.0)  # a 5 cm gap along one wall
    along = thing("shower", 1.5, 0.0, 2.4, 0.5, h=2.0)  # a 0.6 m passage beside it
    rug = thing("rug", 0.5, 0.0, 3.2, 1.1, h=0.01)  # walked on, not round
    assert out_of_reach(room, [vanity, across], keepout=[door]) == ([0], [])
    assert out_of_reach(room, [vanity, along, rug], keepout=[door]) == ([], [])
    # a wardrobe across the room beside the door: the walkway is the larger far end, so the
    # door is what it does not reach
    blocked = thing("wardrobe", 0.65, 0.0, 1.3, 1.1, h=2.0)
    assert out_of_reach(room, [blocked, vanity], keepout=[door]) == ([], [0])
    assert out_of_reach(box(0.0, 0.0, 0.45, 0.45), [thing("plant", 0.0, 0.0, 0.4, 0.4)]) == ([], [])


def test_a_floor_object_cutting_off_the_far_end_is_placed_elsewhere_or_left_out():
    # a shower spanning the 1.1 m width between the door and the vanity is never kept there
    from questmaps.synth.furnish import _Access, _Placed, _Room

    room = _Room(box(0.0, 0.0, 3.2, 1.1), [box(0.0, 0.2, 0.6, 0.9)])
    placed = _Placed()
    vanity = box(2.7, 0.1, 3.2, 1.0)
    placed.poly.append(vanity)
    placed.standing.append(True)
    access = _Access(room)
    across = box(1.5, 0.0, 2.4, 1.05)  # leaves a 5 cm gap along one wall
    along = box(1.5, 0.0, 2.4, 0.5)  # leaves a 0.6 m passage
    assert access.first_clear(placed, np.array([across])) is None
    assert access.first_clear(placed, np.array([across, along])) == 1
    # a room too small to walk in keeps no walkway: anything that fits is placed
    tiny = _Access(_Room(box(0.0, 0.0, 0.45, 0.45), None))
    assert tiny.first_clear(_Placed(), np.array([box(0.0, 0.0, 0.4, 0.4)])) == 0
