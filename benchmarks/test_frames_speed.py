"""RGB-D frame speed at 320x240 on one core: rendering a generated house's walk, and per-frame
detection (masks + filters + features) with provided masks and the bundled text embedder
(target, with the 3D fusion: >= 10 frames/s in all).

Wall time is what pytest-benchmark reports; ``extra_info`` holds frames/s from the process CPU
time too, which stays meaningful when other jobs share the machine's cores. Detection runs over
the house's frames in walk order with a warm embedder (one encoding done) but an empty caption
cache (``cold``), and again with the captions cached (``warm``): real walks repeat captions.

Run: ``.venv/bin/python -m pytest benchmarks/test_frames_speed.py --benchmark-only \
--benchmark-enable``
"""

from __future__ import annotations

import time

import pytest
from conftest import FRAMES_PER_ROOM

pytestmark = pytest.mark.usefixtures("one_torch_thread")

from questmaps.objects.detect import DetectStats, detect_frame
from questmaps.objects.features import build_feature_extractor, categories_of_objects
from questmaps.objects.masks import build_mask_generator
from questmaps.synth.render import render_house_frames


def _render(house, cpu: list[float]) -> int:
    start = time.process_time()
    n = sum(1 for _ in render_house_frames(house, frames_per_room=FRAMES_PER_ROOM, threads=1))
    cpu.append(time.process_time() - start)
    return n


def test_render_speed(benchmark, house):
    cpu: list[float] = []
    n = benchmark.pedantic(_render, args=(house, cpu), rounds=2, iterations=1, warmup_rounds=0)
    benchmark.extra_info.update(frames=n, cpu_fps=n / min(cpu),
                                wall_fps=n / benchmark.stats.stats.min)
    assert n == FRAMES_PER_ROOM * len(house.rooms)


def _detect_all(frames, masks, features, cpu: list[float], stats: DetectStats) -> int:
    start = time.process_time()
    n = sum(len(detect_frame(f, masks, features, stats=stats)) for f in frames)
    cpu.append(time.process_time() - start)
    return n


@pytest.mark.parametrize("mask_name", ["provided", "render"])
def test_detect_speed(benchmark, house, frames, mask_name):
    masks = build_mask_generator(mask_name)
    categories = categories_of_objects(house.objects)
    cold_cpu: list[float] = []
    fresh = build_feature_extractor("caption", categories=categories)
    fresh.embedder.encode(["warm up"])
    t0 = time.perf_counter()
    _detect_all(frames, masks, fresh, cold_cpu, DetectStats())
    cold_wall = time.perf_counter() - t0
    cpu: list[float] = []
    stats = DetectStats()
    n = benchmark.pedantic(_detect_all, args=(frames, masks, fresh, cpu, stats), rounds=2,
                           iterations=1, warmup_rounds=0)
    benchmark.extra_info.update(
        frames=len(frames), detections=n, cold_wall_fps=len(frames) / cold_wall,
        cold_cpu_fps=len(frames) / cold_cpu[0], warm_cpu_fps=len(frames) / min(cpu),
        warm_wall_fps=len(frames) / benchmark.stats.stats.min,
    )
    assert n > 0
