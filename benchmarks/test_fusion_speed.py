"""3D object fusion speed at 320x240 on one core (target: >= 10 frames/s end to end with provided
masks and the bundled text embedder; ConceptGraphs' users report hours per scene on a GPU).

A generated house's walk is rendered once. ``test_fusion_speed`` times ``fuse`` alone over the
detections of every frame (lift, downsample, DBSCAN, association, merges, denoising, post-merge);
``test_detect_and_fuse_speed`` times detection (provided masks, filters, tagger captions, sentence
embeddings with the caption cache warm, as a walk repeats its captions) plus fusion, frame by frame.
``extra_info`` holds frames/s from the process CPU time as well as from the wall time (the CPU
figure stays meaningful when other jobs share the cores). OpenMP (open3d's DBSCAN) and torch run
one thread.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python -m pytest benchmarks/test_fusion_speed.py
--benchmark-only --benchmark-enable``
"""

from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.usefixtures("one_torch_thread")

from questmaps.objects.detect import detect_frame
from questmaps.objects.features import build_feature_extractor, categories_of_objects
from questmaps.objects.fusion import fuse
from questmaps.objects.masks import build_mask_generator


@pytest.fixture(scope="module")
def detectors(house, frames):
    from questmaps.embed import build_text_embedder

    masks = build_mask_generator("provided")
    feats = build_feature_extractor("caption", categories=categories_of_objects(house.objects),
                                    embedder=build_text_embedder("minilm"))
    for f in frames:  # warm the caption cache: a walk sees its captions again and again
        detect_frame(f, masks, feats)
    return masks, feats


@pytest.fixture(scope="module")
def detections(frames, detectors):
    masks, feats = detectors
    return [(f, detect_frame(f, masks, feats)) for f in frames]


def _timed(fn, cpu: list[float]):
    start = time.process_time()
    out = fn()
    cpu.append(time.process_time() - start)
    return out


def test_fusion_speed(benchmark, detections):
    cpu: list[float] = []
    omap = benchmark.pedantic(_timed, args=(lambda: fuse(detections), cpu), rounds=2, iterations=1)
    n = len(detections)
    benchmark.extra_info.update(frames=n, detections=sum(len(d) for _, d in detections), objects=len(omap),
                                cpu_fps=n / min(cpu), wall_fps=n / benchmark.stats.stats.min)
    assert len(omap) > 0


def test_detect_and_fuse_speed(benchmark, frames, detectors):
    masks, feats = detectors
    cpu: list[float] = []

    def run():
        return fuse((f, detect_frame(f, masks, feats)) for f in frames)

    omap = benchmark.pedantic(_timed, args=(run, cpu), rounds=2, iterations=1)
    n = len(frames)
    benchmark.extra_info.update(frames=n, objects=len(omap), cpu_fps=n / min(cpu),
                                wall_fps=n / benchmark.stats.stats.min)
    assert len(omap) > 0


def test_refine_detect_and_fuse_speed(benchmark, frames, detectors):
    """What ``questmaps objects`` runs by default (``build_object_map``): each frame's depth
    median-filtered (``object_map.depth_median_px``), its pose refined against the depth fused so
    far (``object_map.refine_poses``: wall headings, then open3d ICP), then detection and fusion."""
    import dataclasses

    from questmaps.config import ObjectMapConfig
    from questmaps.objects.lift import median_depth
    from questmaps.objects.odometry import refine_poses

    masks, feats = detectors
    cfg = ObjectMapConfig()
    cpu: list[float] = []

    def run():
        filtered = (dataclasses.replace(f, depth_m=median_depth(f.depth_m, cfg.depth_median_px)) for f in frames)
        return fuse(((f, detect_frame(f, masks, feats)) for f in refine_poses(filtered, **cfg.odometry_kwargs())),
                    **cfg.fuse_kwargs())

    omap = benchmark.pedantic(_timed, args=(run, cpu), rounds=2, iterations=1)
    n = len(frames)
    benchmark.extra_info.update(frames=n, objects=len(omap), cpu_fps=n / min(cpu),
                                wall_fps=n / benchmark.stats.stats.min)
    assert len(omap) > 0
