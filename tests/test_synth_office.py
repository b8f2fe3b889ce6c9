"""Office floors of the generator: plans, styles, held-out plans, a small built floor."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import shapely

from questmaps.errors import InputError
from questmaps.synth.build import build_house
from questmaps.synth.generate import heldout_style_request
from questmaps.synth.office import OFFICE_PLANS, plan_office
from questmaps.synth.style import HELDOUT_TOKENS, draw_style, style_tokens, validate_style


def _directions(polys) -> int:
    """Distinct wall directions (mod 180, 3-degree bins) of edges over 1.5 m."""
    angles = []
    for p in polys:
        ring = np.asarray(p.exterior.coords)
        d = np.diff(ring, axis=0)
        long = np.hypot(d[:, 0], d[:, 1]) > 1.5
        angles.extend(np.degrees(np.arctan2(d[long, 1], d[long, 0])) % 180.0)
    bins = np.unique(np.round(np.asarray(angles) / 3.0).astype(int) % 60)
    return len(bins)


@pytest.mark.parametrize("plan", OFFICE_PLANS)
def test_plans_tile_the_footprint(plan):
    for seed in range(3):
        out = plan_office(plan=plan, size_m=24.0, ground=True, rng=np.random.default_rng(seed))
        if out is not None:
            break
    assert out is not None
    sk, cells = out
    fp = sk.footprint.polygon
    union = shapely.union_all([c.polygon for c in cells])
    assert fp.symmetric_difference(union).area < 1e-3 * fp.area
    assert sum(c.polygon.area for c in cells) == pytest.approx(fp.area, rel=1e-3)  # disjoint
    labels = Counter(c.label for c in cells)
    assert labels["hallway"] >= 1 and labels["staircase"] >= 1
    assert all(c.polygon.area >= 4.0 for c in cells if c.label != "hallway")
    x0, y0, x1, y1 = fp.bounds
    assert x1 - x0 <= 80.5 and y1 - y0 <= 60.5


def test_ring_and_wings_have_many_wall_directions():
    ring = [plan_office(plan="ring", size_m=40.0, ground=True, rng=np.random.default_rng(s)) for s in range(4)]
    counts = [_directions([c.polygon for c in r[1]]) for r in ring if r is not None]
    assert max(counts) >= 5 and min(counts) >= 2
    wings = [plan_office(plan="wings", size_m=40.0, ground=True, rng=np.random.default_rng(s)) for s in range(4)]
    assert max(_directions([c.polygon for c in w[1]]) for w in wings if w is not None) >= 3


def test_large_floor_stays_within_80_by_60():
    out = plan_office(plan="cross", size_m=200.0, ground=True, rng=np.random.default_rng(1))
    assert out is not None
    x0, y0, x1, y1 = out[0].footprint.polygon.bounds
    assert x1 - x0 <= 80.5 and y1 - y0 <= 60.5 and x1 - x0 > 50


def test_style_keys_and_heldout_plans():
    assert {"ring_office", "wings_office", "office_floor_building"} <= HELDOUT_TOKENS
    assert heldout_style_request("ring_office", rng=np.random.default_rng(0)) == {
        "building": "office_floor", "office_plan": "ring"}
    with pytest.raises(InputError, match="office_plan"):
        validate_style({"office_plan": "spiral"})
    with pytest.raises(InputError, match="floor_m"):
        validate_style({"floor_m": 500})
    with pytest.raises(InputError, match="office_floor"):
        draw_style(rng=np.random.default_rng(0), min_rooms=3, max_rooms=5, two_storey_share=0.0,
                   style={"office_plan": "ring"})
    with pytest.raises(InputError, match="office plan"):
        draw_style(rng=np.random.default_rng(0), min_rooms=3, max_rooms=5, two_storey_share=0.0,
                   style={"building": "office_floor"},
                   heldout_styles=tuple(f"{p}_office" for p in OFFICE_PLANS))
    with pytest.raises(InputError, match="office_floor_share"):
        draw_style(rng=np.random.default_rng(0), min_rooms=3, max_rooms=5, two_storey_share=0.0,
                   office_floor_share=1.5)


def test_office_share_draws_floors_and_avoids_heldout_plans():
    kw = dict(min_rooms=3, max_rooms=8, two_storey_share=0.2)
    plans = []
    for s in range(60):
        st = draw_style(rng=np.random.default_rng(s), office_floor_share=1.0, heldout_styles=("ring_office",),
                        office_rng=np.random.default_rng([s, 5]), **kw)
        assert st["building"] == "office_floor" and not st["two_storey"]
        assert "ring_office" not in style_tokens(st)
        plans.append(st["office_plan"])
    assert "ring" not in plans and len(set(plans)) >= 4
    # Share 0: no office floor, and the other keys are drawn as without the option.
    for s in range(30):
        a = draw_style(rng=np.random.default_rng(s), **kw)
        b = draw_style(rng=np.random.default_rng(s), office_floor_share=0.0, **kw)
        assert a == b and a["building"] != "office_floor" and "office_plan" not in a


def test_small_office_floor_house():
    h = build_house(seed=2, style={"building": "office_floor", "office_plan": "double_loaded", "floor_m": 14.0})
    assert h.meta["style"]["building"] == "office_floor" and len(h.levels) == 1
    labels = Counter(r.label for r in h.rooms)
    assert labels["hallway"] == 1 and labels["staircase"] >= 1
    hall = next(r.room_id for r in h.rooms if r.label == "hallway")
    # every room is reached: doorways form a connected graph over the rooms
    import networkx as nx

    g = nx.Graph([(t.room_a, t.room_b) for t in h.transitions])
    g.add_nodes_from(r.room_id for r in h.rooms)
    assert nx.is_connected(g) and g.degree[hall] >= len(h.rooms) // 2
    cats = {o.category for o in h.objects}
    assert cats & {"desk", "office chair"}
    assert "office" in h.meta


def test_bad_plan_name():
    with pytest.raises(ValueError, match="unknown office plan"):
        plan_office(plan="spiral", size_m=20.0, ground=True, rng=np.random.default_rng(0))


def test_ring_corridor_is_one_room_with_a_hole():
    plans = [plan_office(plan="ring", size_m=40.0, ground=True, rng=np.random.default_rng(s)) for s in range(4)]
    plans = [p for p in plans if p is not None]
    assert plans
    for sk, cells in plans:
        halls = [c.polygon for c in cells if c.label == "hallway"]
        assert len(halls) == 1 and len(sk.hallways) == 1  # no cut, so no wall or doorway across it
        assert len(halls[0].interiors) == 1  # the courtyard or the core inside the ring
        inside = shapely.Polygon(halls[0].interiors[0])
        rooms = [c.polygon for c in cells if c.label != "hallway"]
        assert all(r.intersection(halls[0]).area < 1e-4 for r in rooms)  # disjoint up to the 1 um grid
        assert any(r.within(inside.buffer(1e-6)) for r in rooms) or not any(
            r.intersects(inside.buffer(-0.5)) for r in rooms)  # a core of rooms, or a courtyard left open
