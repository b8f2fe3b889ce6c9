"""`questmaps map` with the defaults users run, in a fresh process, on real-size floors.

Run: ``nice .venv/bin/python -m pytest benchmarks/test_floor_speed.py --benchmark-only
--benchmark-enable -p no:cacheprovider -s`` (``-s`` prints one line per map).

Floors (``benchmarks/floors.py``, built once into ``out/bench/``): a 34-room office floor of
2.3 M points given as a bare scan (``scan.ply``: levels estimated, no ground truth, no objects),
and the 10-room house as a scene folder (its objects go through the tagger and the labeler).
Each map reports its wall time, CPU time, peak resident memory (the child's ``ru_maxrss``) and the
bundle's per-stage wall times (``extra_info``). Targets on 2 cores: office floor
<= 10 s and <= 1.5 GB, house <= 5 s. The bad-input cases (a 20 M-point level, a 200 m x 200 m
floor) record their peak memory and check the 200 m floor is refused in one line.

On a machine shared with other work, wall times grow with the load; CPU time moves less.
"""

from __future__ import annotations

import numpy as np
import pytest
from floors import floor_dir, run_map, warm_runtime

TARGETS = {"office34": (10.0, 1536.0), "house10": (5.0, 1536.0)}


def _record(benchmark, name: str, run) -> None:
    benchmark.extra_info.update(
        {"wall_s": round(run.wall_s, 2), "cpu_s": round(run.cpu_s, 2),
         "peak_rss_mb": round(run.peak_rss_mb), "stage_seconds": run.stages_s,
         "counts": run.counts, "target_wall_s": TARGETS.get(name, (None,))[0]}
    )
    print(f"\n{name}: {run.row()}")


@pytest.mark.parametrize("name, source", [("office34", "scan.ply"), ("house10", "scene")])
def test_map_floor(benchmark, tmp_path, name, source):
    src = floor_dir(name) / source
    warm_runtime()
    runs = []

    def once():
        out = tmp_path / f"bundle{len(runs)}"
        runs.append(run_map(src, out))
        return runs[-1]

    benchmark.pedantic(once, rounds=2, warmup_rounds=0)
    best = min(runs, key=lambda r: r.wall_s)
    _record(benchmark, name, best)
    assert best.counts["rooms"] >= (20 if name == "office34" else 5)


@pytest.fixture(scope="module")
def big_level(tmp_path_factory):
    """A 20 M-point single level: the office floor's points nine times over, each copy jittered
    by 5 mm (the same building scanned nine times as densely)."""
    from questmaps.io.atomic import atomic_path
    from questmaps.io.pointcloud import read_points

    path = floor_dir("office34") / "scan20m.npy"
    if not path.is_file():
        pts, _ = read_points(floor_dir("office34") / "scan.ply")
        rng = np.random.default_rng(0)
        big = np.concatenate([pts + rng.normal(0, 0.005, pts.shape).astype(np.float32) for _ in range(9)])
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.save(fh, big)
    return path


def test_map_20m_point_level(benchmark, tmp_path, big_level):
    runs = []
    benchmark.pedantic(lambda: runs.append(run_map(big_level, tmp_path / "bundle")), rounds=1)
    _record(benchmark, "level20m", runs[0])
    assert runs[0].counts["rooms"] >= 20


def test_200m_floor_is_refused(benchmark, tmp_path):
    """The office floor plus four stray points 100 m from its centre: refused in one line."""
    from questmaps.io.pointcloud import read_points

    pts, _ = read_points(floor_dir("office34") / "scan.ply")
    c = pts.mean(axis=0)
    far = np.array([[c[0] + dx, c[1] + dy, c[2]] for dx in (-100, 100) for dy in (-100, 100)], np.float32)
    path = tmp_path / "huge.npy"
    np.save(path, np.concatenate([pts, far]))
    err = []

    def once():
        try:
            run_map(path, tmp_path / "bundle")
        except RuntimeError as exc:
            err.append(str(exc))

    benchmark.pedantic(once, rounds=1)
    assert err and "a level may have at most" in err[0]
    line = next(ln for ln in err[0].splitlines() if "at most" in ln)
    print(f"\nrefused: {line.strip()}")
