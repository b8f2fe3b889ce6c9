"""Test-time augmentation: dihedral transforms and their inverses, voting, the wrapped segmenter."""

from __future__ import annotations

import numpy as np
import pytest

from questmaps.errors import InputError
from questmaps.raster.grid import GridSpec, Raster
from questmaps.segment.maskrcnn.model import ROOM_CLASS, TRANSITION_CLASS
from questmaps.segment.maskrcnn.predict import Detections
from questmaps.segment.tta import DIHEDRAL, TTASegmenter, forward, inverse, vote


@pytest.mark.parametrize("name", sorted(DIHEDRAL))
def test_inverse_undoes_forward_on_non_square_stacks(name):
    a = np.arange(2 * 5 * 7).reshape(2, 5, 7)
    assert np.array_equal(inverse(forward(a, name), name), a)


def test_the_eight_transforms_are_distinct():
    a = np.arange(12).reshape(3, 4)
    seen = {forward(a, n).tobytes() + bytes(forward(a, n).shape) for n in DIHEDRAL}
    assert len(seen) == 8
    assert np.array_equal(forward(a, "flip"), a[:, ::-1])
    assert np.array_equal(forward(a, "rot180"), a[::-1, ::-1])


def _det(shape, items):
    """Detections from (label, score, (r0, r1, c0, c1)) boxes of probability 1."""
    probs = np.zeros((len(items), *shape), np.float32)
    for k, (_, _, (r0, r1, c0, c1)) in enumerate(items):
        probs[k, r0:r1, c0:c1] = 1.0
    return Detections(np.array([i[0] for i in items], np.int64), np.array([i[1] for i in items], np.float32),
                      probs, np.zeros((len(items), 4), np.float32))


def test_vote_groups_one_detection_per_pass_and_averages():
    shape = (20, 20)
    a = _det(shape, [(ROOM_CLASS, 0.9, (0, 10, 0, 10)), (ROOM_CLASS, 0.8, (10, 20, 10, 20))])
    b = _det(shape, [(ROOM_CLASS, 0.7, (0, 10, 1, 10)), (ROOM_CLASS, 0.6, (0, 10, 0, 9))])
    out = vote([a, b])
    order = np.argsort(-out.scores)
    scores = out.scores[order]
    # the top-left room: 0.9 (pass a) + 0.7 (pass b, best of b's two overlapping ones) over 2 passes
    assert scores[0] == pytest.approx(0.8)
    # pass b's second top-left detection may not join the group pass b already has a member in
    assert sorted(np.round(out.scores, 3)) == [0.3, 0.4, 0.8]
    # the bottom-right room only pass a found: half its score, its own mask
    lone = out.probs[np.argmin(np.abs(out.scores - 0.4))]
    assert lone[15, 15] == 1.0 and lone[5, 5] == 0.0
    # member masks are averaged: column 0 is in a's mask, not in b's best one
    top = out.probs[order[0]]
    assert top[5, 0] == pytest.approx(0.5) and top[5, 5] == pytest.approx(1.0)


def test_vote_keeps_classes_apart_and_handles_empty_passes():
    shape = (10, 10)
    a = _det(shape, [(ROOM_CLASS, 0.9, (0, 5, 0, 5)), (TRANSITION_CLASS, 0.9, (0, 5, 0, 5))])
    empty = _det(shape, [])
    out = vote([a, empty])
    assert sorted(out.labels.tolist()) == [ROOM_CLASS, TRANSITION_CLASS]
    assert np.allclose(out.scores, 0.45)
    assert len(vote([empty, empty]).labels) == 0
    with pytest.raises(ValueError):
        vote([])


class FakeBase:
    """Stands in for MaskRCNNSegmenter: finds the lit rectangle of channel 0 as a room and, where
    ``biased``, only when it sits in the top rows of what it is shown (not rotation-invariant)."""

    name = "fake"
    mode = "multi"
    mask_threshold = 0.5
    min_room_m2 = 0.0
    min_transition_m2 = 0.0

    def __init__(self, *, biased=False):
        self.score_threshold = 0.5
        self.biased = biased
        self.thresholds_seen = []

    def detect(self, channels, *, cell):
        self.thresholds_seen.append(self.score_threshold)
        lit = channels[0] > 0.5
        h = lit.shape[0]
        items = []
        if lit.any() and (not self.biased or np.nonzero(lit)[0].mean() < h / 2):
            probs = lit[None].astype(np.float32)
            items.append((ROOM_CLASS, 0.9, probs))
        door = channels[1] > 0.5
        if door.any():
            items.append((TRANSITION_CLASS, 0.8, door[None].astype(np.float32)))
        if not items:
            return _det(lit.shape, []), "as is"
        return (Detections(np.array([i[0] for i in items]), np.array([i[1] for i in items], np.float32),
                           np.concatenate([i[2] for i in items]), np.zeros((len(items), 4), np.float32)), "as is")

    def segment_channels(self, channels, *, grid, level=0):
        raise AssertionError("not reached for observed rasters")


def _raster(room, door=None):
    h, w = 12, 16
    d = np.zeros((h, w), np.float32)
    r0, r1, c0, c1 = room
    d[r0:r1, c0:c1] = 1.0
    oc = np.zeros((h, w), bool)
    if door is not None:
        a0, a1, b0, b1 = door
        oc[a0:a1, b0:b1] = True
    return Raster(density=d, o_ceiling=oc, o_floor=np.zeros((h, w), bool), grid=GridSpec(0, 0, 0.1, w, h),
                  level=0, floor_z=0.0, ceiling_z=2.5)


def test_an_orientation_invariant_network_gives_the_single_pass_answer():
    base = FakeBase()
    seg = TTASegmenter(base, classes=("room",)).segment(_raster((2, 6, 3, 9), door=(6, 7, 5, 7)))
    assert len(seg.rooms) == 1 and seg.rooms[0].score == pytest.approx(0.9)
    assert seg.rooms[0].mask[2:6, 3:9].all() and seg.rooms[0].mask.sum() == 24
    assert len(seg.transitions) == 1 and seg.transitions[0].score == pytest.approx(0.8)
    assert "8 transforms, room voted" in seg.notes[0]
    both = TTASegmenter(FakeBase()).segment(_raster((2, 6, 3, 9), door=(6, 7, 5, 7)))  # the defaults
    assert "8 transforms, room and transition voted" in both.notes[0]
    assert both.transitions[0].score == pytest.approx(0.8) and both.transitions[0].mask[6, 5:7].all()
    assert base.thresholds_seen == [0.3] * 8 and base.score_threshold == 0.5  # restored


def test_a_room_seen_in_only_some_orientations_is_demoted():
    # top rows: the biased network sees it untransformed and flipped, not turned upside down
    raster = _raster((1, 4, 3, 9))
    two = TTASegmenter(FakeBase(biased=True), transforms=("identity", "flip")).segment(raster)
    assert len(two.rooms) == 1 and two.rooms[0].score == pytest.approx(0.9)
    four = TTASegmenter(FakeBase(biased=True), transforms=("identity", "flip", "rot180", "flip_rot180")).segment(
        raster)  # + rot180, flip_rot180: 2 of 4 passes
    assert four.rooms == []  # score 0.45 < 0.5


def test_unvoted_classes_come_from_the_identity_pass():
    raster = _raster((2, 6, 3, 9), door=(6, 7, 5, 7))
    seg = TTASegmenter(FakeBase(), transforms=("rot90", "flip"), classes=()).segment(raster)
    assert seg.rooms[0].score == pytest.approx(0.9) and len(seg.transitions) == 1
    assert "3 transforms, nothing voted" in seg.notes[0]  # identity added in front


def test_passes_paste_only_what_the_vote_uses():
    # At the evaluation floor (final threshold 0.05) only the identity pass needs its low-score
    # detections, and only when some class is not voted.
    raster = _raster((2, 6, 3, 9), door=(6, 7, 5, 7))
    all_voted = FakeBase()
    all_voted.score_threshold = 0.05
    TTASegmenter(all_voted, transforms=("identity", "flip", "rot90")).segment(raster)
    assert all_voted.thresholds_seen == [0.3, 0.3, 0.3] and all_voted.score_threshold == 0.05
    rooms_only = FakeBase()
    rooms_only.score_threshold = 0.05
    seg = TTASegmenter(rooms_only, transforms=("identity", "flip"), classes=("room",)).segment(raster)
    assert rooms_only.thresholds_seen == [0.05, 0.3] and len(seg.transitions) == 1


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="unknown test-time transforms"):
        TTASegmenter(FakeBase(), transforms=("mirror",))
    with pytest.raises(InputError, match="unknown classes"):
        TTASegmenter(FakeBase(), classes=("door",))
    from questmaps.config import TTAConfig

    seg = TTASegmenter.from_config(FakeBase(), TTAConfig(transforms=("flip",), classes=("room",)))
    assert seg.transforms == ("identity", "flip")


def _config(**tta):
    from dataclasses import replace

    from questmaps.config import TTAConfig, default_config

    cfg = default_config()
    return cfg.replace(segmenter=replace(cfg.segmenter, tta=TTAConfig(**tta)))


def test_builder_wraps_the_network_only_when_enabled():
    from pathlib import Path

    from questmaps.segment.build import build_segmenter
    from questmaps.segment.maskrcnn.predict import MaskRCNNSegmenter

    ckpt = Path(__file__).resolve().parent.parent / "models" / "segmenter-compact-multi.pt"
    off = build_segmenter(_config(enabled=False, classes=("room",)), name="maskrcnn", checkpoint=ckpt, align=False, doorways=False, corridors=False, doorway_network=False)
    assert isinstance(off, MaskRCNNSegmenter)
    on = build_segmenter(_config(transforms=("flip",)), name="maskrcnn", checkpoint=ckpt, align=False, doorways=False, corridors=False, doorway_network=False)
    assert isinstance(on, TTASegmenter) and on.name == "maskrcnn:compact:multi+tta2"
    hybrid = build_segmenter(_config(), name="hybrid", checkpoint=ckpt, align=False, doorways=False, corridors=False, doorway_network=False)
    assert isinstance(hybrid.network, TTASegmenter)


def test_the_shipped_network_with_tta_on_a_non_square_raster():
    from pathlib import Path

    from test_geometric import D_AB, A, B, scan_raster

    from questmaps.segment.build import build_segmenter

    ckpt = Path(__file__).resolve().parent.parent / "models" / "segmenter-compact-multi.pt"
    raster = scan_raster([A, B], [(D_AB, "lintel")])
    assert raster.grid.shape[0] != raster.grid.shape[1]
    all8 = tuple(DIHEDRAL)
    seg = build_segmenter(_config(transforms=all8), name="maskrcnn", checkpoint=ckpt, align=False).segment(raster)
    assert "8 transforms, room and transition voted" in seg.notes[0]
    for inst in [*seg.rooms, *seg.transitions]:
        assert inst.mask.shape == raster.grid.shape and 0.5 <= inst.score <= 1.0
    covered = np.zeros(raster.grid.shape, int)
    for r in seg.rooms:
        covered += r.mask
    assert covered.max() <= 1  # rooms stay disjoint after voting


def test_a_map_says_how_many_passes_it_runs():
    from pathlib import Path

    from questmaps.segment.build import build_segmenter

    ckpt = Path(__file__).resolve().parent.parent / "models" / "segmenter-compact-multi.pt"
    plain = build_segmenter(_config(enabled=False), name="maskrcnn", checkpoint=ckpt, align=False, doorways=False, corridors=False, doorway_network=False)
    assert plain.describe() == f"maskrcnn ({ckpt.name})"
    default = build_segmenter(_config(), name="maskrcnn", checkpoint=ckpt, align=False, doorways=False, corridors=False, doorway_network=False)
    assert default.describe().endswith("test-time augmentation x4)")  # the config's four quarter turns
    two = build_segmenter(_config(transforms=("flip",)), name="hybrid", checkpoint=ckpt, align=False, doorways=False, corridors=False, doorway_network=False)
    assert "test-time augmentation x2 + geometric fill-in" in two.describe()  # identity is always run


class DoorsOnlyBase(FakeBase):
    """A network restricted to doorways (its ``labels``), as the doorway network of the map."""

    labels = (TRANSITION_CLASS,)

    def detect(self, channels, *, cell):
        det, note = super().detect(channels, cell=cell)
        keep = det.labels == TRANSITION_CLASS
        return Detections(det.labels[keep], det.scores[keep], det.probs[keep], det.boxes[keep]), note


def test_a_class_the_network_does_not_return_is_not_kept_from_the_identity_pass():
    # Voting doorways only on a doorway-only network: no class is left to keep unvoted, so the
    # identity pass is not read down to the evaluation floor (its faint doorways went nowhere).
    raster = _raster((2, 6, 3, 9), door=(6, 7, 5, 7))
    base = DoorsOnlyBase()
    base.score_threshold = 0.05
    seg = TTASegmenter(base, transforms=("identity", "rot180"), classes=("transition",)).segment(raster)
    assert base.thresholds_seen == [0.3, 0.3] and base.score_threshold == 0.05
    assert seg.rooms == [] and len(seg.transitions) == 1 and seg.transitions[0].score == pytest.approx(0.8)
    assert "2 transforms, transition voted" in seg.notes[0]
