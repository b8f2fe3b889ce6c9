"""Mask R-CNN segmenter: builders (paper config), training steps, checkpoints, inference post-processing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from shapely.geometry import box

from questmaps.config import default_config, load_config
from questmaps.errors import CheckpointError, InputError
from questmaps.raster.grid import GridSpec, Raster
from questmaps.segment.build import build_segmenter
from questmaps.segment.maskrcnn.checkpoint import read_checkpoint, save_checkpoint
from questmaps.segment.maskrcnn.dataset import Augment, LevelSample, render
from questmaps.segment.maskrcnn.model import PROFILES, build_maskrcnn, resolve_arch
from questmaps.segment.maskrcnn.predict import MaskRCNNSegmenter, load_segmenter, paste_mask

torch.set_num_threads(1)


def _meta(mode: str = "multi", image_size: int = 64, profile: str = "compact") -> dict:
    return {"profile": profile, "mode": mode, "in_channels": 3 if mode == "multi" else 1,
            "image_size": image_size, "max_cell_m": 0.1, "classes": ["background", "room", "transition"],
            "arch": resolve_arch(profile).to_dict()}


def _two_room_raster(*, cell: float = 0.05, pad: float = 0.5) -> tuple[Raster, list, list]:
    """Hand-made channels: two rooms 4 x 3.3 m and 3 x 3.3 m, walls 0.15 m, a doorway with a lintel."""
    rooms = [box(0.0, 0.0, 4.0, 3.3), box(4.15, 0.0, 7.15, 3.3)]
    doors = [box(4.0, 1.2, 4.15, 2.1)]
    w = round((7.3 + 2 * pad) / cell)
    h = round((3.45 + 2 * pad) / cell)
    grid = GridSpec(-0.15 - pad, -0.15 - pad, cell, w, h)
    xs, ys = grid.cell_centers()
    xx, yy = np.meshgrid(xs, ys)
    inside_any = (xx > -0.15) & (xx < 7.3) & (yy > -0.15) & (yy < 3.45)
    interior = ((xx > 0) & (xx < 4) | (xx > 4.15) & (xx < 7.15)) & (yy > 0) & (yy < 3.3)
    door = (xx > 4.0) & (xx < 4.15) & (yy > 1.2) & (yy < 2.1)
    wall = inside_any & ~interior & ~door
    density = np.where(wall, 1.0, np.where(interior | door, 0.2, 0.0)).astype(np.float32)
    o_floor = wall.copy()
    o_ceiling = wall | door
    r = Raster(density=density, o_ceiling=o_ceiling, o_floor=o_floor, grid=grid, level=0, floor_z=0.0,
               ceiling_z=2.6)
    return r, rooms, doors


class FixedDetections(MaskRCNNSegmenter):
    """The real post-processing over fixed detections given in *world* boxes (one window only)."""

    def __init__(self, world_boxes: list[tuple], labels: list[int], scores: list[float], grid: GridSpec, **kw):
        model = build_maskrcnn(profile="compact", in_channels=3, image_size=64)
        super().__init__(model, meta=_meta(image_size=256), **kw)
        self.world_boxes, self.labels, self.scores, self.grid = world_boxes, labels, scores, grid
        self.calls = 0

    def _run(self, images, **_):
        self.calls += len(images)
        # The single window holds the raster at scale s from the top-left corner.
        h, w = self.grid.shape
        s = min(1.0, self.image_size / max(h, w))
        sx, sy = round(w * s) / w if s < 1 else 1.0, round(h * s) / h if s < 1 else 1.0
        out = []
        for _ in images:
            bxs = []
            for x0, y0, x1, y1 in self.world_boxes:
                c0, r0 = self.grid.world_to_pixel(np.array([x0, y0]))
                c1, r1 = self.grid.world_to_pixel(np.array([x1, y1]))
                bxs.append([c0 * sx, r0 * sy, c1 * sx, r1 * sy])
            n = len(bxs)
            out.append({"boxes": torch.tensor(bxs, dtype=torch.float32).reshape(n, 4),
                        "labels": torch.tensor(self.labels, dtype=torch.int64),
                        "scores": torch.tensor(self.scores, dtype=torch.float32),
                        "masks": torch.ones((n, 1, 28, 28))})
        return out


# --- builders --------------------------------------------------------------------------------

def test_paper_profile_is_configured_as_the_paper_says():
    m = build_maskrcnn(profile="paper", in_channels=3, image_size=64)
    ag = m.rpn.anchor_generator
    assert ag.sizes == ((32,), (64,), (128,), (256,))
    assert ag.aspect_ratios == ((0.5, 1.0, 2.0),) * 4
    assert m.roi_heads.nms_thresh == 0.5
    assert m.roi_heads.box_roi_pool.featmap_names == ["0", "1", "2", "3"]
    assert m.roi_heads.mask_roi_pool.featmap_names == ["0", "1", "2", "3"]
    assert m.roi_heads.box_roi_pool.output_size == (7, 7)
    assert m.roi_heads.mask_roi_pool.output_size == (14, 14)
    assert m.roi_heads.box_head.fc6.out_features == 1024
    m.eval()
    with torch.no_grad():
        feats = m.backbone(torch.zeros(1, 3, 64, 64))
    # Exactly four levels (layers 1-4, strides 4..32): no extra max-pool level.
    assert list(feats) == ["0", "1", "2", "3"]
    assert [f.shape[-1] for f in feats.values()] == [16, 8, 4, 2]
    assert m.rpn.head.cls_logits.out_channels == 3


@pytest.mark.parametrize("profile", ["paper", "compact"])
@pytest.mark.parametrize("mode,channels", [("multi", 3), ("single", 1)])
def test_builds_for_both_profiles_and_modes(profile, mode, channels):
    m = build_maskrcnn(profile=profile, in_channels=channels, image_size=64)
    first = m.backbone.body.conv1
    assert first.in_channels == channels
    assert len(m.transform.image_mean) == channels
    m.eval()
    with torch.no_grad():
        out = m([torch.rand(channels, 64, 64)])
    assert set(out[0]) >= {"boxes", "labels", "scores", "masks"}


def test_compact_checkpoint_is_small(tmp_path):
    m = build_maskrcnn(profile="compact", in_channels=3)
    p = save_checkpoint(m, _meta(image_size=256), tmp_path / "c.pt")
    assert p.stat().st_size <= 25 * 1024 * 1024


def test_params_yaml_profiles_match_the_code_defaults():
    section = load_config().segmenter
    for name in PROFILES:
        assert resolve_arch(name, section.profiles.get(name)) == PROFILES[name], name


def test_mismatched_anchor_levels_are_refused():
    with pytest.raises(CheckpointError, match="one tuple per level"):
        build_maskrcnn(profile="paper", in_channels=3, arch={"anchor_sizes": [[32, 64, 128, 256]]})
    with pytest.raises(CheckpointError, match="in_channels"):
        build_maskrcnn(profile="compact", in_channels=2)
    with pytest.raises(CheckpointError, match="unknown segmenter profile"):
        build_maskrcnn(profile="huge", in_channels=3)


# --- training steps --------------------------------------------------------------------------

def _sample() -> LevelSample:
    r, rooms, doors = _two_room_raster()
    return LevelSample("hand", r, rooms, doors)


def test_forward_backward_step_learns_something():
    torch.manual_seed(0)
    m = build_maskrcnn(profile="compact", in_channels=3, image_size=128)
    m.train()
    img, tgt = render(_sample(), mode="multi", image_size=128)
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3)
    first = None
    for _ in range(4):
        losses = m([img, img], [tgt, tgt])
        loss = sum(losses.values())
        assert torch.isfinite(loss)
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = float(loss.detach()) if first is None else first
    assert float(loss.detach()) < first
    assert set(losses) == {"loss_classifier", "loss_box_reg", "loss_mask", "loss_objectness", "loss_rpn_box_reg"}


def test_images_without_targets_give_finite_losses():
    m = build_maskrcnn(profile="compact", in_channels=1, image_size=64)
    m.train()
    empty = LevelSample("empty", _two_room_raster()[0], [], [])
    img, tgt = render(empty, mode="single", image_size=64)
    assert tgt["boxes"].shape == (0, 4) and tgt["masks"].shape == (0, 64, 64)
    losses = m([img], [tgt])
    assert all(torch.isfinite(v) for v in losses.values())
    assert float(losses["loss_box_reg"].detach()) == 0.0 and float(losses["loss_mask"].detach()) == 0.0


def test_render_keeps_masks_inside_boxes_under_augmentation():
    s = _sample()
    for seed in range(6):
        img, tgt = render(s, mode="multi", image_size=96, rng=np.random.default_rng(seed), augment=Augment())
        assert img.shape == (3, 96, 96) and 0.0 <= float(img.min()) and float(img.max()) <= 1.0
        assert len(tgt["labels"]) >= 1
        for b, m in zip(tgt["boxes"], tgt["masks"]):
            assert m.any(), "thin doorway lost"
            rows, cols = np.nonzero(m.numpy())
            assert cols.min() >= b[0] - 1 and cols.max() <= b[2] + 1
            assert rows.min() >= b[1] - 1 and rows.max() <= b[3] + 1


def test_render_without_augmentation_matches_the_raster():
    s = _sample()
    img, tgt = render(s, mode="multi", image_size=256)  # fits: no scaling, top-left
    h, w = s.raster.grid.shape
    assert np.allclose(img[2, :h, :w].numpy(), s.raster.o_floor)
    assert list(tgt["labels"]) == [1, 1, 2]
    # doorway strip: 3 cells x 18 cells at 0.05 m
    door = tgt["masks"][2].numpy()
    assert door.sum() == 3 * 18


def test_render_rejects_unknown_mode():
    with pytest.raises(InputError):
        render(_sample(), mode="rgb", image_size=64)


# --- checkpoints -----------------------------------------------------------------------------

def test_checkpoint_round_trip(tmp_path):
    m = build_maskrcnn(profile="compact", in_channels=1, image_size=64)
    p = save_checkpoint(m, _meta("single"), tmp_path / "s.pt")
    seg = load_segmenter(p)
    assert seg.mode == "single" and seg.in_channels == 1 and seg.name == "maskrcnn:compact:single"
    x = torch.rand(1, 64, 64)
    m.eval()
    with torch.no_grad():
        a = m.backbone(x[None])["0"]
        b = seg.model.backbone(x[None])["0"]
    state = seg.model.state_dict()
    assert all(torch.equal(v, state[k]) for k, v in m.state_dict().items())
    assert torch.allclose(a, b, atol=1e-5)  # the segmenter convolves channels-last
    _, meta = read_checkpoint(p)
    assert meta["schema_version"] == "1.0"


def test_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="train-segmenter"):
        load_segmenter(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="unreadable"):
        load_segmenter(bad)
    m = build_maskrcnn(profile="compact", in_channels=1, image_size=64)
    single = save_checkpoint(m, _meta("single"), tmp_path / "single.pt")
    with pytest.raises(CheckpointError, match="single-channel model"):
        load_segmenter(single, mode="multi")
    with pytest.raises(CheckpointError, match="shape mismatch"):
        build_maskrcnn(profile="compact", in_channels=3, image_size=64, weights=single)
    torch.save({"state_dict": m.state_dict(), "meta": {**_meta("single"), "schema_version": "9.0"}},
               tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="schema"):
        load_segmenter(tmp_path / "future.pt")
    torch.save({"x": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a questmaps"):
        load_segmenter(tmp_path / "foreign.pt")


def test_backbone_weights_load_strictly(tmp_path):
    src = build_maskrcnn(profile="compact", in_channels=3, image_size=64)
    trunk = {k[len("backbone.body."):]: v for k, v in src.state_dict().items() if k.startswith("backbone.body.")}
    torch.save(trunk, tmp_path / "trunk.pt")
    m = build_maskrcnn(profile="compact", in_channels=3, image_size=64, backbone_weights=tmp_path / "trunk.pt")
    assert torch.equal(m.backbone.body.conv1.weight, src.backbone.body.conv1.weight)
    # An RGB stem is averaged for a one-channel input.
    m1 = build_maskrcnn(profile="compact", in_channels=1, image_size=64, backbone_weights=tmp_path / "trunk.pt")
    assert torch.allclose(m1.backbone.body.conv1.weight, src.backbone.body.conv1.weight.mean(1, keepdim=True))
    trunk["layer1.0.conv1.weight"] = torch.zeros(3, 3, 3, 3)
    torch.save(trunk, tmp_path / "wrong.pt")
    with pytest.raises(CheckpointError, match="shape mismatch"):
        build_maskrcnn(profile="compact", in_channels=3, image_size=64, backbone_weights=tmp_path / "wrong.pt")


# --- inference post-processing ---------------------------------------------------------------

def test_segment_gives_disjoint_rooms_and_linked_transitions():
    r, rooms, doors = _two_room_raster()
    # Room boxes overlapping each other by 0.2 m in the wall; the doorway box on the wall.
    seg = FixedDetections([(-0.1, -0.1, 4.15, 3.4), (3.95, -0.1, 7.2, 3.4), (4.0, 1.2, 4.15, 2.1)],
                          [1, 1, 2], [0.9, 0.8, 0.7], r.grid)
    out = seg.segment(r)
    assert len(out.rooms) == 2 and len(out.transitions) == 1
    a, b = out.rooms[0].mask, out.rooms[1].mask
    assert not (a & b).any()
    t = out.transitions[0]
    assert {t.room_a, t.room_b} == {0, 1}
    assert t.polygon.intersection(doors[0]).area / doors[0].area > 0.6
    assert out.rooms[0].polygon.intersection(rooms[0]).area / rooms[0].area > 0.9
    assert "as is" in out.notes[0]


def test_score_threshold_drops_weak_detections():
    r, _, _ = _two_room_raster()
    seg = FixedDetections([(0, 0, 4, 3.3), (4.15, 0, 7.15, 3.3)], [1, 1], [0.9, 0.3], r.grid,
                          score_threshold=0.5)
    out = seg.segment(r)
    assert len(out.rooms) == 1 and not out.transitions


def test_one_room_scene_gives_one_room_and_no_transition():
    r, _, _ = _two_room_raster()
    seg = FixedDetections([(0, 0, 7.15, 3.3)], [1], [0.95], r.grid)
    out = seg.segment(r)
    assert len(out.rooms) == 1 and out.transitions == []


def test_empty_raster_gives_an_empty_segmentation_with_a_note():
    r, _, _ = _two_room_raster()
    r.density[:] = 0
    r.o_floor[:] = False
    r.o_ceiling[:] = False
    seg = FixedDetections([(0, 0, 4, 3.3)], [1], [0.9], r.grid)
    out = seg.segment(r)
    assert out.rooms == [] and "no observed floor" in out.notes[0] and seg.calls == 0


def test_wrong_channel_count_is_an_input_error():
    r, _, _ = _two_room_raster()
    seg = FixedDetections([], [], [], r.grid)
    with pytest.raises(InputError, match="expects 3 channel"):
        seg.segment_channels(r.channels("single"), grid=r.grid)


def test_single_channel_checkpoint_reads_only_density(tmp_path):
    m = build_maskrcnn(profile="compact", in_channels=1, image_size=64)
    seg = load_segmenter(save_checkpoint(m, _meta("single"), tmp_path / "s.pt"))
    r, _, _ = _two_room_raster()
    out = seg.segment(r)  # a multi-channel raster: D is selected
    assert out.method == "maskrcnn:compact:single"


def test_large_rasters_are_rescaled_or_tiled():
    r, _, _ = _two_room_raster()  # 166 x 89 cells at 0.05 m
    seg = FixedDetections([], [], [], r.grid)
    seg.image_size = 128  # x0.77 -> 0.065 m cells: rescale
    assert "rescaled" in seg.segment(r).notes[0]
    seg.image_size = 64  # x0.39 -> 0.13 m > 0.1 m: tile at 0.1 m cells (83 x 45 -> 2 x 1 windows)
    out = seg.segment(r)
    assert "tiled into 2x1 windows" in out.notes[0]
    assert seg.calls == 1 + 2


def test_paste_mask_follows_the_box_at_raster_resolution():
    prob = torch.ones(28, 28)
    m = paste_mask(prob, np.array([10.0, 20.0, 13.0, 38.0]), (64, 64), (1.0, 1.0), (0, 0)) > 0.5
    rows, cols = np.nonzero(m)
    assert cols.min() == 10 and cols.max() == 12 and rows.min() == 20 and rows.max() == 37
    # At half scale the same model box covers twice as many raster cells.
    m2 = paste_mask(prob, np.array([10.0, 20.0, 13.0, 38.0]), (128, 128), (0.5, 0.5), (0, 0)) > 0.5
    assert m2.sum() == pytest.approx(4 * m.sum(), rel=0.15)


# --- registry --------------------------------------------------------------------------------

def test_builder(tmp_path):
    cfg = default_config()
    with pytest.raises(InputError, match="unknown segmenter"):
        build_segmenter(cfg, name="magic")
    m = build_maskrcnn(profile="compact", in_channels=3, image_size=64)
    p = save_checkpoint(m, _meta(), tmp_path / "m.pt")
    plain = build_segmenter(cfg, name="maskrcnn", checkpoint=p, tta=False, align=False, doorways=False,
                            corridors=False, doorway_network=False)
    assert isinstance(plain, MaskRCNNSegmenter)
    assert plain.describe() == "maskrcnn (m.pt)"
    assert build_segmenter(cfg, name="maskrcnn", checkpoint=p).describe() == (
        "maskrcnn (m.pt, test-time augmentation x4, turned onto the walls' axes, doorways from "
        "segmenter-compact-multi-doorways.pt at the raster's cell size, corridor pieces joined, corridors filled in, "
        "doorways from wall gaps, closed doors from the scan, "
        "doorways of lone rooms, doorways into corridors)")
    assert build_segmenter(cfg, name="maskrcnn", checkpoint=p, doorways=False, doorway_network=False).describe() == (
        "maskrcnn (m.pt, test-time augmentation x4, turned onto the walls' axes, corridor pieces joined, "
        "corridors filled in)")
    with pytest.raises(CheckpointError, match="not found"):
        build_segmenter(cfg, name="maskrcnn", checkpoint=Path(tmp_path / "nope.pt"))
