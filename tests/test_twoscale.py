"""Rooms from the room network, doorways from the native-resolution doorway network."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from questmaps.config import default_config
from questmaps.config.sections import DoorwayNetworkConfig
from questmaps.errors import CheckpointError, InputError
from questmaps.raster.grid import GridSpec
from questmaps.segment.build import build_segmenter, doorway_checkpoint
from questmaps.segment.twoscale import TwoScaleSegmenter
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

MODELS = Path(__file__).resolve().parent.parent / "models"


def _mask(shape, rows, cols):
    m = np.zeros(shape, bool)
    m[rows, cols] = True
    return m


class _Fixed:
    def __init__(self, seg: Segmentation, name: str):
        self.seg, self.name = seg, name

    def segment(self, raster):
        return self.seg

    def describe_parts(self):
        return [self.name]


def _seg(grid, rooms, transitions, method):
    return Segmentation(grid=grid, level=0, rooms=rooms, transitions=transitions, method=method, notes=[method])


def test_rooms_of_the_first_network_and_doorways_of_the_second():
    grid = GridSpec(origin_x=0.0, origin_y=0.0, cell=0.05, width=30, height=20)
    room_a = RoomInstance(0, 0, _mask(grid.shape, slice(0, 20), slice(0, 14)), None, 0.9)
    room_b = RoomInstance(1, 0, _mask(grid.shape, slice(0, 20), slice(16, 30)), None, 0.8)
    coarse_door = TransitionInstance(0, 0, _mask(grid.shape, slice(0, 4), slice(12, 18)), None, 0.6, 0, 1)
    fine_room = RoomInstance(0, 0, _mask(grid.shape, slice(0, 10), slice(0, 30)), None, 0.95)
    fine_doors = [TransitionInstance(5, 0, _mask(grid.shape, slice(8, 12), slice(13, 17)), None, 0.7, 3, 4),
                  TransitionInstance(9, 0, _mask(grid.shape, slice(15, 18), slice(2, 6)), None, 0.3)]
    rooms_net = _Fixed(_seg(grid, [room_a, room_b], [coarse_door], "rooms"), "room net")
    doors_net = _Fixed(_seg(grid, [fine_room], fine_doors, "doors"), "door net")
    two = TwoScaleSegmenter(rooms_net, doors_net, "doors.pt")
    out = two.segment(None)
    assert [r.room_id for r in out.rooms] == [0, 1] and out.rooms[0].mask is room_a.mask
    assert len(out.transitions) == 2
    for k, (t, src) in enumerate(zip(out.transitions, fine_doors)):
        assert t.transition_id == k and t.score == src.score and np.array_equal(t.mask, src.mask)
    # linked to the room network's rooms they touch, not to the doorway network's own (3, 4)
    assert (out.transitions[0].room_a, out.transitions[0].room_b) == (0, 1)
    assert (out.transitions[1].room_a, out.transitions[1].room_b) == (0, None)
    assert out.method == "rooms+doorway-net"
    assert out.notes[-1] == "doorways: 2 from the doorway network, 1 touching fewer than two rooms"
    assert two.describe() == "maskrcnn (room net, doorways from doors.pt at the raster's cell size)"
    # only the rooms the map keeps are linked: a doorway to a room below the operating score
    # would join nothing once that room is dropped
    # (room 1 scores 0.8), and candidates below the operating score stay unlinked
    sure = [replace(fine_doors[0], score=0.95), replace(fine_doors[1], score=0.6)]
    strict = TwoScaleSegmenter(rooms_net, _Fixed(_seg(grid, [fine_room], sure, "doors"), "door net"), "doors.pt",
                               link_score=0.85).segment(None)
    assert [(t.room_a, t.room_b) for t in strict.transitions] == [(0, None), (None, None)]
    assert strict.notes[-1] == "doorways: 2 from the doorway network, 1 touching fewer than two rooms"


def test_the_default_doorway_checkpoint_and_its_switches(tmp_path):
    cfg = default_config()
    assert doorway_checkpoint(cfg).name == "segmenter-compact-multi-doorways.pt"
    ckpt = MODELS / "segmenter-compact-multi.pt"
    if not doorway_checkpoint(cfg).is_file():
        pytest.skip("no shipped doorway network")
    on = build_segmenter(cfg, name="maskrcnn", checkpoint=ckpt, tta=False, align=False, doorways=False, corridors=False)
    assert isinstance(on, TwoScaleSegmenter) and "doorways from segmenter-compact-multi-doorways.pt" in on.describe()
    off = build_segmenter(cfg, name="maskrcnn", checkpoint=ckpt, tta=False, align=False, doorways=False,
                          corridors=False, doorway_network=False)
    assert not isinstance(off, TwoScaleSegmenter)
    disabled = cfg.replace(segmenter=replace(cfg.segmenter, doorway_network=DoorwayNetworkConfig(enabled=False)))
    assert not isinstance(build_segmenter(disabled, name="maskrcnn", checkpoint=ckpt, tta=False, align=False,
                                          doorways=False, corridors=False), TwoScaleSegmenter)
    missing = cfg.replace(segmenter=replace(cfg.segmenter, doorway_network=DoorwayNetworkConfig(
        checkpoint=str(tmp_path / "nowhere.pt"))))
    with pytest.raises(CheckpointError, match="doorway network checkpoint not found"):
        build_segmenter(missing, name="maskrcnn", checkpoint=ckpt, tta=False, align=False)


def test_a_missing_default_doorway_network_leaves_the_room_networks_doorways(tmp_path, monkeypatch):
    import questmaps.segment.build as build

    monkeypatch.setattr(build, "doorway_checkpoint", lambda config: tmp_path / "absent.pt")
    seg = build.build_segmenter(default_config(), name="maskrcnn", checkpoint=MODELS / "segmenter-compact-multi.pt",
                                tta=False, align=False, doorways=False, corridors=False)
    assert not isinstance(seg, TwoScaleSegmenter)
    with pytest.raises(CheckpointError):
        build.build_segmenter(default_config(), name="maskrcnn", checkpoint=MODELS / "segmenter-compact-multi.pt",
                              tta=False, align=False, doorway_network=True)


def test_the_doorway_network_settings_are_checked():
    with pytest.raises(InputError, match="doorway_network.max_cell_m"):
        DoorwayNetworkConfig(max_cell_m=0.0)
    with pytest.raises(InputError, match="doorway_network.tile_overlap"):
        DoorwayNetworkConfig(tile_overlap=1.0)
    with pytest.raises(InputError, match="doorway_network.proposals"):
        DoorwayNetworkConfig(proposals=(300, 0))
    with pytest.raises(InputError, match="doorway_network.proposals"):
        DoorwayNetworkConfig(proposals=(300,))


def test_the_doorway_network_gets_its_own_overlap_and_turns():
    cfg = default_config()
    if not doorway_checkpoint(cfg).is_file():
        pytest.skip("no shipped doorway network")
    dn = replace(cfg.segmenter.doorway_network, tile_overlap=0.25, transforms=("identity", "rot180"))
    seg = build_segmenter(cfg.replace(segmenter=replace(cfg.segmenter, doorway_network=dn)), name="maskrcnn",
                          checkpoint=MODELS / "segmenter-compact-multi.pt", align=False, doorways=False,
                          corridors=False)
    door_tta = seg.doorways
    assert door_tta.transforms == ("identity", "rot180") and door_tta.base.tile_overlap == 0.25
    assert seg.rooms.transforms == tuple(cfg.segmenter.tta.transforms)  # the room network keeps its own
    assert seg.rooms.base.tile_overlap == 0.5


def test_the_shipped_doorway_network_segments_a_raster():
    from test_geometric import D_AB, A, B, scan_raster

    cfg = default_config()
    if not doorway_checkpoint(cfg).is_file():
        pytest.skip("no shipped doorway network")
    raster = scan_raster([A, B], [(D_AB, "lintel")])
    seg = build_segmenter(cfg, name="maskrcnn", checkpoint=MODELS / "segmenter-compact-multi.pt").segment(raster)
    assert any("from the doorway network" in n for n in seg.notes)
    for inst in [*seg.rooms, *seg.transitions]:
        assert inst.mask.shape == raster.grid.shape
