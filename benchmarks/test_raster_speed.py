"""Speed of ``rasterize`` ({D, O_ceiling, O_floor}) against a bare ``np.bincount`` over the same
points and grid, measured in the same run. Run: ``make bench`` (or ``pytest benchmarks/test_raster_speed.py
--benchmark-only --benchmark-enable -s``).

Points: 5 M uniformly random over a 24 m x 16 m footprint (0.05 m cells, 500 x 340 grid) and
2.8 m of height -- random cell order is the worst case for the counting step's cache.

Two reference points, both timed interleaved with ``rasterize`` (min over rounds):

* ``bincount``: ``np.bincount`` of the points' flat cell indices, precomputed -- the counting
  alone, the floor of any numpy implementation. Target: rasterize within 3x of it.
* ``density_only``: the plain-numpy D channel from the points (flat index + bincount), what a
  density map costs when written the obvious way.

Target: >= 10 M points/s on one core.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from questmaps.raster import fit_grid, rasterize

N_POINTS = 5_000_000
ROUNDS = 9


@pytest.fixture(scope="module")
def cloud():
    rng = np.random.default_rng(0)
    pts = np.empty((N_POINTS, 3), np.float32)
    pts[:, 0] = rng.uniform(-12.0, 12.0, N_POINTS)
    pts[:, 1] = rng.uniform(-8.0, 8.0, N_POINTS)
    pts[:, 2] = rng.uniform(0.0, 2.8, N_POINTS)
    grid = fit_grid(pts[:, :2], cell=0.05, padding_m=0.5)
    flat = (
        ((pts[:, 1] - grid.origin_y) / grid.cell).astype(np.intp) * grid.width
        + ((pts[:, 0] - grid.origin_x) / grid.cell).astype(np.intp)
    )
    return pts, grid, flat


def _density_only(pts, grid):
    col = ((pts[:, 0] - grid.origin_x) / grid.cell).astype(np.intp)
    row = ((pts[:, 1] - grid.origin_y) / grid.cell).astype(np.intp)
    counts = np.bincount(row * grid.width + col, minlength=grid.width * grid.height)
    return counts / counts.max()


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def test_rasterize_vs_bincount(benchmark, cloud):
    pts, grid, flat = cloud
    n_cells = grid.width * grid.height

    def run():
        return rasterize(pts, floor_z=0.0, ceiling_z=2.8, grid=grid)

    raster = benchmark.pedantic(run, rounds=3, iterations=1, warmup_rounds=1)
    assert raster.n_points == N_POINTS
    # The references and rasterize interleaved round by round, so a busy machine slows all alike.
    times: dict[str, list[float]] = {"rasterize": [], "bincount": [], "density_only": []}
    for _ in range(ROUNDS):
        times["bincount"].append(_seconds(lambda: np.bincount(flat, minlength=n_cells)))
        times["density_only"].append(_seconds(lambda: _density_only(pts, grid)))
        times["rasterize"].append(_seconds(run))
    best = {k: min(v) for k, v in times.items()}
    mpts = {k: N_POINTS / v / 1e6 for k, v in best.items()}
    ratio = best["rasterize"] / best["bincount"]
    benchmark.extra_info.update(
        {
            "points": N_POINTS,
            "grid": f"{grid.width}x{grid.height}",
            "rasterize_Mpts_s": round(mpts["rasterize"], 1),
            "bincount_Mpts_s": round(mpts["bincount"], 1),
            "density_only_Mpts_s": round(mpts["density_only"], 1),
            "ratio_vs_bincount": round(ratio, 2),
            "ratio_vs_density_only": round(best["rasterize"] / best["density_only"], 2),
        }
    )
    print(
        f"\nrasterize {mpts['rasterize']:.1f} M pts/s | bare bincount {mpts['bincount']:.1f} M pts/s"
        f" (ratio {ratio:.2f}) | plain-numpy density {mpts['density_only']:.1f} M pts/s"
    )
    assert mpts["rasterize"] >= 10.0
