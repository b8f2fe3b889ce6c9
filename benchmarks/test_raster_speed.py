"""Speed of ``rasterize`` ({D, O_ceiling, O_floor}) against a bare ``np.bincount`` over the same
points and grid, measured in the same run. Run: ``make bench`` (or
``pytest benchmarks/test_raster_speed.py --benchmark-only --benchmark-enable -s``).

Two clouds:

* ``uniform``: 5 M points uniformly random over a 24 m x 16 m footprint and 2.8 m of height
  (0.05 m cells, a 500 x 340 grid). Random cell order is the worst case for the counting step.
* ``scan``: a generated house (``questmaps.synth``, ~2 M points in scan order), one level.

Two references (best of the rounds, in CPU time of this process, so other load on the machine
distorts less):

* ``bincount``: ``np.bincount`` of the points' flat cell indices, precomputed -- the counting
  alone, the floor of any numpy implementation; timed interleaved with ``rasterize``.
  Target: rasterize within 3x of it.
* ``density_only``: the plain-numpy D channel from the points (flat index + bincount), what a
  density map costs when written the obvious way.

Target: >= 10 M points/s on one core.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from questmaps.raster.grid import fit_grid, rasterize

ROUNDS = 9


def _uniform():
    n = 5_000_000
    rng = np.random.default_rng(0)
    pts = np.empty((n, 3), np.float32)
    pts[:, 0] = rng.uniform(-12.0, 12.0, n)
    pts[:, 1] = rng.uniform(-8.0, 8.0, n)
    pts[:, 2] = rng.uniform(0.0, 2.8, n)
    return pts, 0.0, 2.8


def _scan():
    from questmaps.synth.generate import generate_scene

    scene = generate_scene(1, difficulty={"points_target": 2_000_000}, threads=1, two_storey_share=0.0)
    lv = scene.levels[0]
    return scene.points, lv.floor_z, lv.ceiling_z


@pytest.fixture(scope="module", params=["uniform", "scan"])
def cloud(request):
    pts, floor_z, ceiling_z = {"uniform": _uniform, "scan": _scan}[request.param]()
    grid = fit_grid(pts[:, :2], cell=0.05, padding_m=0.5)
    flat = (
        ((pts[:, 1] - grid.origin_y) / grid.cell).astype(np.intp) * grid.width
        + ((pts[:, 0] - grid.origin_x) / grid.cell).astype(np.intp)
    )
    return request.param, pts, floor_z, ceiling_z, grid, flat


def _density_only(pts, grid):
    col = ((pts[:, 0] - grid.origin_x) / grid.cell).astype(np.intp)
    row = ((pts[:, 1] - grid.origin_y) / grid.cell).astype(np.intp)
    counts = np.bincount(row * grid.width + col, minlength=grid.width * grid.height)
    return counts / counts.max()


def _seconds(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def test_rasterize_vs_bincount(benchmark, cloud):
    name, pts, floor_z, ceiling_z, grid, flat = cloud
    n_points = len(pts)
    n_cells = grid.width * grid.height

    def run():
        return rasterize(pts, floor_z=floor_z, ceiling_z=ceiling_z, grid=grid)

    raster = benchmark.pedantic(run, rounds=3, iterations=1, warmup_rounds=1)
    assert raster.n_points == n_points
    # bincount and rasterize interleaved round by round, so a busy machine slows both alike.
    # density_only runs apart: its large temporaries would slow the next call's allocations.
    times: dict[str, list[float]] = {"rasterize": [], "bincount": [], "density_only": []}
    for _ in range(ROUNDS):
        times["bincount"].append(_seconds(lambda: np.bincount(flat, minlength=n_cells)))
        times["rasterize"].append(_seconds(run))
    for _ in range(ROUNDS):
        times["density_only"].append(_seconds(lambda: _density_only(pts, grid)))
    best = {k: min(v) for k, v in times.items()}
    mpts = {k: n_points / v / 1e6 for k, v in best.items()}
    ratio = best["rasterize"] / best["bincount"]
    benchmark.extra_info.update(
        {
            "cloud": name,
            "points": n_points,
            "grid": f"{grid.width}x{grid.height}",
            "rasterize_Mpts_s": round(mpts["rasterize"], 1),
            "bincount_Mpts_s": round(mpts["bincount"], 1),
            "density_only_Mpts_s": round(mpts["density_only"], 1),
            "ratio_vs_bincount": round(ratio, 2),
            "ratio_vs_density_only": round(best["rasterize"] / best["density_only"], 2),
        }
    )
    print(
        f"\n[{name}, {n_points} points, grid {grid.width}x{grid.height}] rasterize "
        f"{mpts['rasterize']:.1f} M pts/s | bare bincount {mpts['bincount']:.1f} M pts/s "
        f"(ratio {ratio:.2f}) | plain-numpy density {mpts['density_only']:.1f} M pts/s"
    )
    assert mpts["rasterize"] >= 10.0
