"""The Mask R-CNN under ONNX Runtime (``questmaps.runtime``, ``segment.maskrcnn.export``): the same
detections and segmentation as torch, the export cached per checkpoint content, clear errors,
and a map that never imports torch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from questmaps.errors import CheckpointError
from questmaps.segment.maskrcnn.checkpoint import save_checkpoint
from questmaps.segment.maskrcnn.model import build_maskrcnn
from questmaps.segment.maskrcnn.predict import load_segmenter, paste_window

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "models" / "segmenter-compact-multi.pt"


@pytest.fixture()
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("QUESTMAPS_CACHE", str(folder))
    return folder


@pytest.fixture(scope="module")
def house_raster():
    from questmaps.raster.scenes import rasterize_scene
    from questmaps.synth.generate import generate_scene

    scene = generate_scene(11, min_rooms=6, max_rooms=6, two_storey_share=0.0,
                           difficulty={"points_target": 300_000}, threads=1)
    return rasterize_scene(scene)[0]


def _tiny_checkpoint(path: Path, seed: int = 0) -> Path:
    from questmaps.segment.maskrcnn.model import resolve_arch

    torch.manual_seed(seed)
    m = build_maskrcnn(profile="compact", in_channels=3, image_size=64)
    meta = {"profile": "compact", "mode": "multi", "in_channels": 3, "image_size": 64, "max_cell_m": 0.1,
            "arch": resolve_arch("compact").to_dict()}
    return save_checkpoint(m, meta, path)


def test_paste_window_equals_grid_sample():
    import torch.nn.functional as F

    rng = np.random.default_rng(3)
    prob = rng.random((28, 28)).astype(np.float32)
    for box, scale, offset in (([10.3, 20.1, 13.7, 38.2], (1.0, 1.0), (0, 0)),
                               ([1.0, 2.0, 60.0, 41.5], (0.52, 0.48), (12, 30)),
                               ([5.0, 5.0, 5.5, 9.0], (0.5, 0.5), (0, 0))):
        r0, r1, c0, c1, got = paste_window(prob, np.asarray(box), (90, 120), scale, offset)
        sx, sy = scale
        xs = (np.arange(c0, c1) + 0.5) * sx - offset[0] - 0.5
        ys = (np.arange(r0, r1) + 0.5) * sy - offset[1] - 0.5
        u = 2 * (xs - box[0]) / (box[2] - box[0]) - 1
        v = 2 * (ys - box[1]) / (box[3] - box[1]) - 1
        gy, gx = np.meshgrid(v, u, indexing="ij")
        grid = torch.from_numpy(np.stack([gx, gy], -1)[None].astype(np.float32))
        ref = F.grid_sample(torch.from_numpy(prob)[None, None], grid, mode="bilinear",
                            padding_mode="border", align_corners=False)[0, 0].numpy()
        inside = ((ys >= box[1]) & (ys < box[3]))[:, None] & ((xs >= box[0]) & (xs < box[2]))[None, :]
        np.testing.assert_allclose(got, np.where(inside, ref, 0), atol=2e-6)


@pytest.mark.skipif(not SHIPPED.is_file(), reason="shipped checkpoint missing")
def test_onnx_segmentation_equals_torch(cache, house_raster):
    onnx_seg = load_segmenter(SHIPPED, runtime="onnx", score_threshold=0.05)
    torch_seg = load_segmenter(SHIPPED, runtime="torch", score_threshold=0.05)
    assert onnx_seg.runtime == "onnx" and torch_seg.runtime == "torch"
    assert onnx_seg.meta["image_size"] == torch_seg.meta["image_size"]
    channels = house_raster.channels("multi")
    plan = torch_seg._plan(channels, house_raster.grid.cell)
    for thr in (0.05, 0.5):  # the graph's score threshold input drops what the caller drops
        a, b = torch_seg._run(plan.images, min_score=thr), onnx_seg._run(plan.images, min_score=thr)
        for da, db in zip(a, b):
            assert len(da["scores"]) == len(db["scores"]) > 0
            assert (db["scores"] >= np.float32(thr) - 1e-6).all()
            oa, ob = np.lexsort((da["scores"], da["labels"])), np.lexsort((db["scores"], db["labels"]))
            np.testing.assert_array_equal(da["labels"][oa], db["labels"][ob])
            np.testing.assert_allclose(da["scores"][oa], db["scores"][ob], atol=1e-3)
            np.testing.assert_allclose(da["boxes"][oa], db["boxes"][ob], atol=0.05)
            np.testing.assert_allclose(da["masks"][oa], db["masks"][ob], atol=1e-2)
    sa, sb = torch_seg.segment(house_raster), onnx_seg.segment(house_raster)
    assert len(sa.rooms) == len(sb.rooms) >= 3 and len(sa.transitions) == len(sb.transitions)
    for x, y in zip(sa.rooms + sa.transitions, sb.rooms + sb.transitions):
        assert (x.mask & y.mask).sum() / (x.mask | y.mask).sum() > 0.99
        assert abs(x.score - y.score) < 1e-3


def test_export_is_cached_per_checkpoint_content(cache, tmp_path, monkeypatch):
    import questmaps.segment.maskrcnn.export as export

    ckpt = _tiny_checkpoint(tmp_path / "a.pt")
    seg = load_segmenter(ckpt, runtime="onnx")
    files = sorted((cache / "onnx").glob("segmenter-*.onnx"))
    assert len(files) == 1 and seg.runtime == "onnx" and seg.meta["source"] == "a.pt"

    def fail(*_):
        raise AssertionError("exported again")

    monkeypatch.setattr(export, "export_onnx", fail)
    load_segmenter(ckpt, runtime="onnx")  # same bytes: the cached file, no export
    monkeypatch.undo()
    monkeypatch.setenv("QUESTMAPS_CACHE", str(cache))
    _tiny_checkpoint(ckpt, seed=1)  # retrained in place: another hash, exported again
    load_segmenter(ckpt, runtime="onnx")
    assert len(sorted((cache / "onnx").glob("segmenter-*.onnx"))) == 2


def test_onnx_errors_name_the_file(cache, tmp_path):
    with pytest.raises(CheckpointError, match="train-segmenter"):
        load_segmenter(tmp_path / "missing.pt", runtime="onnx")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="unreadable"):
        load_segmenter(bad, runtime="onnx")
    assert not list((cache / "onnx").glob("*.onnx"))  # nothing half-written
    ckpt = _tiny_checkpoint(tmp_path / "a.pt")
    with pytest.raises(CheckpointError, match="single-channel|multi-channel"):
        load_segmenter(ckpt, runtime="onnx", mode="single")
    (cached,) = (cache / "onnx").glob("segmenter-*.onnx")
    cached.write_bytes(b"truncated")
    with pytest.raises(CheckpointError, match="delete it") as err:
        load_segmenter(ckpt, runtime="onnx")
    assert str(cached) in str(err.value)


@pytest.mark.skipif(not SHIPPED.is_file(), reason="shipped checkpoint missing")
def test_map_of_a_scan_does_not_import_torch(cache, tmp_path):
    """With the export cached, ``questmaps map`` of a bare scan runs without torch."""
    from questmaps.io.pointcloud import write_points
    from questmaps.synth.generate import generate_scene

    scene = generate_scene(12, min_rooms=4, max_rooms=4, two_storey_share=0.0,
                           difficulty={"points_target": 150_000}, threads=1)
    scan = write_points(tmp_path / "scan.ply", scene.points, scene.colors)
    load_segmenter(SHIPPED, runtime="onnx")  # warm the cache (this process imports torch)
    doorways = SHIPPED.with_name("segmenter-compact-multi-doorways.pt")
    if doorways.is_file():  # the map's second network
        load_segmenter(doorways, runtime="onnx")
    code = ("import sys, json; from questmaps.pipeline.map_scene import map_scene; "
            f"s = map_scene({str(scan)!r}, out={str(tmp_path / 'b')!r}, progress=False); "
            "print(json.dumps({'torch': 'torch' in sys.modules, 'rooms': s.rooms}))")
    env = {**os.environ, "QUESTMAPS_CACHE": str(cache), "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True,
                         cwd=ROOT)
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    assert doc["rooms"] >= 2
    assert doc["torch"] is False


def test_unwritable_cache_falls_back_to_the_temporary_folder(tmp_path, monkeypatch):
    import questmaps.runtime as rt

    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setenv("QUESTMAPS_CACHE", str(blocker / "cache"))  # under a file: mkdir fails
    monkeypatch.setattr(rt, "_fallback_dir", lambda: tmp_path / "fallback" / "onnx")
    seg = load_segmenter(_tiny_checkpoint(tmp_path / "a.pt"), runtime="onnx")
    assert seg.runtime == "onnx" and len(list((tmp_path / "fallback" / "onnx").glob("segmenter-*.onnx"))) == 1
    monkeypatch.setattr(rt, "_fallback_dir", lambda: blocker / "fallback")
    with pytest.raises(CheckpointError, match="QUESTMAPS_CACHE"):
        load_segmenter(_tiny_checkpoint(tmp_path / "b.pt", seed=2), runtime="onnx")


def test_fewer_proposals_are_a_separate_export_and_bound_the_detections(cache, tmp_path):
    from questmaps.errors import InputError

    ckpt = _tiny_checkpoint(tmp_path / "tiny.pt")
    default = load_segmenter(ckpt, runtime="onnx", score_threshold=0.0)
    few = load_segmenter(ckpt, runtime="onnx", score_threshold=0.0, proposals=(4, 1))
    assert len(list((cache / "onnx").glob("segmenter-*.onnx"))) == 2  # one export per proposal count
    torch_few = load_segmenter(ckpt, runtime="torch", score_threshold=0.0, proposals=(4, 1))
    assert torch_few.model.rpn._post_nms_top_n["testing"] == 1 and torch_few.model.rpn._pre_nms_top_n["testing"] == 4
    image = (np.random.default_rng(0).random((3, 64, 64)) > 0.6).astype(np.float32)
    many = default.network.run([image], min_score=0.0)[0]
    one = few.network.run([image], min_score=0.0)[0]
    # one proposal gives at most one box per class (room, doorway)
    assert len(one["scores"]) <= 2 <= len(many["scores"])
    with pytest.raises(InputError, match="two positive counts"):
        load_segmenter(ckpt, runtime="torch", proposals=(0, 5))


def test_sessions_side_by_side_give_each_window_its_own_detections_in_order(cache, tmp_path, monkeypatch):
    from questmaps.segment.maskrcnn.predict import OnnxNetwork

    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    ckpt = _tiny_checkpoint(tmp_path / "tiny.pt", seed=2)
    net = load_segmenter(ckpt, runtime="onnx", score_threshold=0.0).network
    assert len(net.sessions) == 3  # one thread each
    rng = np.random.default_rng(5)
    images = [(rng.random((3, 64, 64)) > p).astype(np.float32) for p in (0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)]
    pooled = net.run(images, min_score=0.0)
    alone = OnnxNetwork(net.sessions[0], score_floor=net.score_floor).run(images, min_score=0.0)
    assert len(pooled) == len(images)
    for a, b in zip(pooled, alone):
        for key in ("boxes", "labels", "scores", "masks"):
            assert np.array_equal(a[key], b[key]), key
    # the windows differ, so a mix-up of their order would show
    assert not all(np.array_equal(a["scores"], pooled[0]["scores"]) for a in pooled[1:])
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert len(load_segmenter(ckpt, runtime="onnx").network.sessions) == 1
