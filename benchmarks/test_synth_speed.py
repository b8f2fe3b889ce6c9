"""Scan simulation speed: seconds per house at ~2 M points on one core (target <= 2 s).

Wall time is what pytest-benchmark reports; ``extra_info["cpu_s"]`` holds the process CPU time
per call too, which stays meaningful when other jobs share the machine's cores.

Run: ``.venv/bin/python -m pytest benchmarks/test_synth_speed.py --benchmark-only \
--benchmark-enable``
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from questmaps.synth.scan import scan_house
from tests.synth_fixtures import two_room_house

POINTS = 2_000_000
SCAN_EFFECTS = {
    "noise_sigma": 0.008,
    "outlier_share": 0.005,
    "mixed_pixel_share": 0.3,
    "registration_sigma_m": 0.005,
    "registration_sigma_deg": 0.1,
    "ceiling_holes": 2,
    "threads": 1,  # one core, as the target asks
}


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _scan(house, cpu: list[float]):
    start = time.process_time()
    pts, _ = scan_house(house, rng=np.random.default_rng(0), points_target=POINTS, **SCAN_EFFECTS)
    cpu.append(time.process_time() - start)
    return len(pts)


def test_scan_two_room_house(benchmark):
    house, cpu = two_room_house(), []
    n = benchmark.pedantic(_scan, args=(house, cpu), rounds=3, iterations=1, warmup_rounds=1)
    benchmark.extra_info.update(points=n, cpu_s=min(cpu))
    assert n > 0.9 * POINTS


def test_scan_generated_house(benchmark):
    build = pytest.importorskip("questmaps.synth.build")
    from questmaps.synth.stations import place_scanners

    house = build.build_house(seed=3, min_rooms=10, max_rooms=12)
    house = place_scanners(house, rng=np.random.default_rng(0), per_room=(1, 2))
    cpu: list[float] = []
    n = benchmark.pedantic(_scan, args=(house, cpu), rounds=3, iterations=1, warmup_rounds=1)
    benchmark.extra_info.update(
        points=n,
        cpu_s=min(cpu),
        rooms=len(house.rooms),
        stations=len(house.scanner_positions),
        triangles=len(house.triangles),
    )
    assert n > 0.5 * POINTS


def test_generate_scene_end_to_end(benchmark):
    """build_house + stations + scan for one house (the builder's time is included)."""
    pytest.importorskip("questmaps.synth.build")
    from questmaps.synth.generate import generate_scene

    def run(cpu: list[float]) -> int:
        start = time.process_time()
        scene = generate_scene(3, difficulty={"points_target": POINTS}, threads=1)
        cpu.append(time.process_time() - start)
        return len(scene.points)

    cpu: list[float] = []
    n = benchmark.pedantic(run, args=(cpu,), rounds=2, iterations=1, warmup_rounds=0)
    benchmark.extra_info.update(points=n, cpu_s=min(cpu))
    assert n > 0.5 * POINTS
