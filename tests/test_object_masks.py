"""Mask generators: render faults, provided PNGs, SAM loading on a tiny model of the same design."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from questmaps.errors import CheckpointError, InputError
from questmaps.io.frames import Frame, intrinsics_matrix
from questmaps.objects.masks import (
    MaskGenerator,
    RenderMaskGenerator,
    build_mask_generator,
    load_sam,
)

H, W = 40, 60
NONE = dict(miss_small_rate=0.0, partial_rate=0.0, split_rate=0.0, merge_rate=0.0)


def _frame(fid: str = "000000", *, instances: bool = True) -> Frame:
    ids = np.zeros((H, W), np.uint16)
    ids[5:25, 5:25] = 1  # 400 px
    ids[5:25, 25:45] = 2  # touches 1
    ids[30:33, 50:53] = 3  # 9 px, small and apart
    return Frame(id=fid, color=np.full((H, W, 3), 90, np.uint8),
                 depth_m=np.full((H, W), 2.0, np.float32), pose=np.eye(4),
                 K=intrinsics_matrix(50, 50, W / 2, H / 2), instances=ids if instances else None)


def test_render_without_faults_is_the_instance_image():
    gen = build_mask_generator("render", **NONE)
    assert isinstance(gen, MaskGenerator)
    out = gen.masks(_frame())
    assert [s for _, _, s in out] == [1, 2, 3]
    f = _frame()
    for m, c, s in out:
        assert m.dtype == bool and np.array_equal(m, f.instances == s) and 0.85 <= c <= 0.99


def test_render_misses_small_objects():
    out = RenderMaskGenerator(**(NONE | dict(miss_small_rate=1.0, small_px=50))).masks(_frame())
    assert [s for _, _, s in out] == [1, 2]


def test_render_splits_and_merges():
    split = RenderMaskGenerator(**(NONE | dict(split_rate=1.0, small_px=50))).masks(_frame())
    f = _frame()
    assert [s for _, _, s in split] == [1, 1, 2, 2, 3]  # the small one is not split
    for k, sid in ((0, 1), (2, 2)):
        a, b = split[k][0], split[k + 1][0]
        assert not (a & b).any() and np.array_equal(a | b, f.instances == sid)
        assert a.sum() > 100 and b.sum() > 100 and split[k][1] < 0.9
    merged = RenderMaskGenerator(**(NONE | dict(merge_rate=1.0))).masks(f)
    assert len(merged) == 2  # 1 and 2 touch; 3 touches nothing
    assert np.array_equal(merged[0][0], (f.instances == 1) | (f.instances == 2))


def test_render_partial_views():
    out = RenderMaskGenerator(**(NONE | dict(partial_rate=1.0, partial_keep=(0.5, 0.5)))).masks(
        _frame())
    f = _frame()
    for m, _, s in out:
        full = f.instances == s
        assert not (m & ~full).any()
        assert 0.35 <= m.sum() / full.sum() <= 0.75


def test_render_is_seeded_per_frame():
    gen = RenderMaskGenerator(seed=3, split_rate=0.5, merge_rate=0.3, partial_rate=0.5, small_px=50)
    a = gen.masks(_frame("000001"))
    b = gen.masks(_frame("000001"))
    assert len(a) == len(b) and all(np.array_equal(x[0], y[0]) for x, y in zip(a, b))
    outcomes = {tuple(int(m.sum()) for m, _, _ in gen.masks(_frame(f"{i:06d}"))) for i in range(12)}
    assert len(outcomes) > 1


def test_render_empty_and_malformed():
    f = _frame()
    f.instances[:] = 0
    assert build_mask_generator("render").masks(f) == []
    with pytest.raises(InputError, match="no instance image"):
        build_mask_generator("render").masks(_frame(instances=False))
    with pytest.raises(InputError, match="split_rate must be in"):
        build_mask_generator("render", split_rate=2.0)
    with pytest.raises(InputError, match="partial_keep"):
        build_mask_generator("render", partial_keep=[0.9, 0.2])
    with pytest.raises(InputError, match="unexpected keyword"):
        build_mask_generator("render", bogus=1)
    with pytest.raises(InputError, match="unknown mask generator"):
        build_mask_generator("magic")


def test_provided_masks(tmp_path):
    ids = np.zeros((H, W), np.uint16)
    ids[2:10, 2:10] = 7
    ids[20:30, 30:40] = 300
    Image.fromarray(ids).save(tmp_path / "000000.png")
    out = build_mask_generator("provided", folder=tmp_path).masks(_frame())
    assert [(s, c) for _, c, s in out] == [(7, 1.0), (300, 1.0)]
    assert np.array_equal(out[1][0], ids == 300)
    own = build_mask_generator("provided").masks(_frame())  # the frames' own instances
    assert [s for _, _, s in own] == [1, 2, 3]


def test_provided_bad_input(tmp_path):
    gen = build_mask_generator("provided", folder=tmp_path)
    with pytest.raises(InputError, match=r"000000.png: instance image does not exist"):
        gen.masks(_frame())
    Image.fromarray(np.zeros((H + 2, W), np.uint16)).save(tmp_path / "000000.png")
    with pytest.raises(InputError, match="expected 60x40"):
        gen.masks(_frame())
    Image.fromarray(np.zeros((H, W, 3), np.uint8)).save(tmp_path / "000000.png")
    with pytest.raises(InputError, match="one-channel"):
        gen.masks(_frame())
    with pytest.raises(InputError, match="masks folder does not exist"):
        build_mask_generator("provided", folder=tmp_path / "nope")
    with pytest.raises(InputError, match="no instance image"):
        build_mask_generator("provided").masks(_frame(instances=False))


# A SAM of the released design (ViT image encoder, prompt encoder, two-way mask decoder) with a
# 16-wide, one-block image encoder: the loading code of the real checkpoints, on a tiny file.
TINY_SAM = (16, 1, 1, (0,))


@pytest.fixture(scope="module")
def tiny_sam(tmp_path_factory):
    from segment_anything.build_sam import _build_sam

    torch.manual_seed(0)
    model = _build_sam(*TINY_SAM[:3], list(TINY_SAM[3]))
    path = tmp_path_factory.mktemp("sam") / "sam_tiny.pth"
    torch.save(model.state_dict(), path)
    return path


def test_sam_loads_and_segments(tiny_sam):
    torch.set_num_threads(1)
    model = load_sam(tiny_sam, model_type=TINY_SAM)
    assert sum(p.numel() for p in model.image_encoder.parameters()) < 1_000_000  # vit_h: 630M
    gen = build_mask_generator("sam", checkpoint=tiny_sam, model_type=TINY_SAM,
                               points_per_side=2, pred_iou_thresh=0.0,
                               stability_score_thresh=0.0)
    rng = np.random.default_rng(0)
    frame = _frame()
    frame.color = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    out = gen.masks(frame)  # random weights: any number of masks, but of the frame's shape
    for m, c, s in out:
        assert m.shape == (H, W) and m.dtype == bool and 0.0 <= c <= 1.0 and s == -1


def test_sam_refuses_bad_checkpoints(tiny_sam, tmp_path):
    with pytest.raises(CheckpointError, match="is not a SAM"):
        load_sam(tiny_sam, model_type=(32, 1, 2, (0,)))
    with pytest.raises(CheckpointError, match="is not a SAM vit_b"):
        load_sam(tiny_sam, model_type="vit_b")
    with pytest.raises(CheckpointError, match="not found"):
        load_sam(tmp_path / "missing.pth")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        load_sam(junk)
    with pytest.raises(CheckpointError, match="unknown SAM model_type"):
        load_sam(tiny_sam, model_type="vit_x")
    with pytest.raises(CheckpointError, match="need a checkpoint"):
        build_mask_generator("sam")
