"""Mask R-CNN + geometric fill-in: rooms the network missed are added, doorways relinked."""

from __future__ import annotations

import numpy as np
import pytest
from test_geometric import D_AB, A, B, scan_raster

from questmaps.errors import InputError
from questmaps.raster.grid import GridSpec
from questmaps.segment.geometric.segmenter import GeometricSegmenter
from questmaps.segment.hybrid import HybridSegmenter, merge_segmentations
from questmaps.segment.polygons import link_transition, mask_to_polygon, polygon_to_mask
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance


class FakeNetwork:
    """Returns the given rooms (polygons) and doorways, as a network would, on the raster's grid."""

    name = "fake"

    def __init__(self, rooms, doors):
        self.rooms, self.doors = rooms, doors

    def segment(self, raster):
        g = raster.grid
        rooms = [RoomInstance(i, 0, polygon_to_mask(p, g), p, 0.9) for i, p in enumerate(self.rooms)]
        trans = []
        for i, d in enumerate(self.doors):
            m = polygon_to_mask(d.buffer(0.15), g)
            a, b = link_transition(m, [r.mask for r in rooms], [r.room_id for r in rooms])
            trans.append(TransitionInstance(i, 0, m, d, 0.8, a, b))
        notes = ["1 transition(s) touch fewer than two predicted rooms"] if any(t.room_b is None for t in trans) else []
        return Segmentation(g, 0, rooms, trans, "fake", notes)


def test_a_missed_room_is_added_and_the_doorway_relinked():
    r = scan_raster([A, B], [(D_AB, "lintel")])
    seg = HybridSegmenter(FakeNetwork([A], [D_AB]), GeometricSegmenter()).segment(r)
    assert len(seg.rooms) == 2
    added = seg.rooms[1]
    assert added.score <= 0.5 and added.polygon.intersection(B).area > 0.9 * B.area
    assert not (seg.rooms[0].mask & added.mask).any()  # still disjoint
    t = seg.transitions[0]
    assert {t.room_a, t.room_b} == {0, 1}
    assert any("added by the geometric segmenter" in n for n in seg.notes)
    assert not any("fewer than two" in n for n in seg.notes)
    assert seg.method.startswith("hybrid(fake")


def test_nothing_is_added_when_the_network_found_every_room():
    r = scan_raster([A, B], [(D_AB, "lintel")])
    seg = HybridSegmenter(FakeNetwork([A, B], [D_AB]), GeometricSegmenter()).segment(r)
    assert len(seg.rooms) == 2 and len(seg.transitions) == 1
    assert not any("added" in n for n in seg.notes)


def test_geometric_doorways_join_only_when_asked():
    r = scan_raster([A, B], [(D_AB, "lintel")])
    without = HybridSegmenter(FakeNetwork([A, B], []), GeometricSegmenter()).segment(r)
    assert without.transitions == []
    with_doors = HybridSegmenter(FakeNetwork([A, B], []), GeometricSegmenter(), add_doors=True).segment(r)
    assert len(with_doors.transitions) == 1 and with_doors.transitions[0].score <= 0.5
    assert {with_doors.transitions[0].room_a, with_doors.transitions[0].room_b} == {0, 1}


def test_grids_must_agree_and_a_failing_fill_in_keeps_the_network_result():
    r = scan_raster([A, B], [(D_AB, "lintel")])
    net = FakeNetwork([A, B], [D_AB]).segment(r)
    other = Segmentation(GridSpec(0.0, 0.0, 0.05, 10, 10), 0)
    with pytest.raises(InputError, match="different grids"):
        merge_segmentations(net, other, max_covered=0.1, min_room_m2=1.0, score_scale=0.5, method="h")

    class Failing:
        def segment(self, raster):
            raise InputError("no free floor region")

    seg = HybridSegmenter(FakeNetwork([A, B], [D_AB]), Failing()).segment(r)
    assert len(seg.rooms) == 2 and any("fill-in skipped" in n for n in seg.notes)
    assert mask_to_polygon(seg.rooms[0].mask, r.grid).area == pytest.approx(A.area, rel=0.05)
    assert np.array_equal(seg.rooms[1].mask, net.rooms[1].mask)


def test_merging_leaves_both_inputs_as_they_were():
    r = scan_raster([A, B], [(D_AB, "lintel")])
    net = FakeNetwork([A], []).segment(r)
    geo = GeometricSegmenter().segment(r)
    before = (len(net.rooms), len(net.transitions), len(geo.rooms), len(geo.transitions))
    out = merge_segmentations(net, geo, max_covered=1.0, min_room_m2=1.0, score_scale=0.5, method="h",
                              add_doors=True)
    assert len(out.rooms) == 2 and len(out.transitions) == 1
    assert (len(net.rooms), len(net.transitions), len(geo.rooms), len(geo.transitions)) == before


def test_map_builds_segmenters_from_the_params_section(tmp_path):
    from questmaps.config import load_config
    from questmaps.segment.build import build_segmenter, default_segmenter_checkpoint

    params = tmp_path / "p.yaml"
    params.write_text("segmenter:\n  geometric:\n    door_margin_m: 0.0\n    min_room_area_m2: 2.0\n")
    seg = build_segmenter(load_config(params), name="geometric")
    assert seg.settings.door_margin_m == 0.0 and seg.settings.min_room_area_m2 == 2.0
    params.write_text("segmenter:\n  geometric:\n    door_width: 1.0\n")
    with pytest.raises(InputError, match="segmenter.geometric.door_width"):
        load_config(params)
    params.write_text("segmenter:\n  score_threshold: 0.7\n  hybrid:\n    min_room_m2: 5.0\n"
                      "  geometric:\n    door_margin_m: 0.1\n")
    cfg = load_config(params)
    if not default_segmenter_checkpoint(cfg).is_file():
        pytest.skip("no shipped segmenter checkpoint")
    seg = build_segmenter(cfg, name="hybrid")
    assert seg.describe().startswith("hybrid") and seg.min_room_m2 == 5.0
    # the map keeps what scores 0.7; the network's floor is lowered to the lone rooms' candidates
    assert seg.network.keep_above == 0.7 and seg.geometric.settings.door_margin_m == 0.1
    assert seg.network.network.score_threshold == min(cfg.segmenter.doorways.lone_min_score,
                                                      cfg.segmenter.corridors.min_score)
