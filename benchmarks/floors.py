"""Floors for the map speed benchmarks, built once and cached under ``out/bench/``, and one
``questmaps map`` run in a fresh process with its wall time, per-stage timings and peak memory.

Floors (each a scene folder plus ``scan.ply``, the same points as a bare scan without levels or
ground truth, which is what a user's scanner gives):

* ``office34``: a generated office floor of 34 rooms, L footprint, about 27 m x 33 m turned
  34 degrees, 2.3 M points (seed 3).
* ``house10``: the 10-room, 2 M-point house of ``test_map_speed.py`` (seed 2024).

``run_map`` starts ``questmaps map`` as a child process and reads its peak resident memory from
``os.wait4`` (the kernel's ``ru_maxrss`` of the child), so nothing polls and nothing is missed.

Run directly to print one table row per floor:
``python benchmarks/floors.py office34 --input ply``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "out" / "bench"
QUESTMAPS = [sys.executable, "-c", "from questmaps.cli import main; main()"]

#: name -> generate_scene keywords. Changing one, or a default of the scan difficulty, rebuilds that
#: floor (the cache key is the repr of both).
FLOORS: dict[str, dict] = {
    "office34": dict(
        seed=3, min_rooms=34, max_rooms=34, two_storey_share=0.0,
        style={"building": "office", "footprint": "L", "wall_style": "manhattan", "n_rooms": 34},
        difficulty={"points_target": 2_300_000},
    ),
    "house10": dict(
        seed=2024, min_rooms=10, max_rooms=10, two_storey_share=0.0,
        difficulty={"points_target": 2_000_000},
    ),
}


def floor_dir(name: str) -> Path:
    """The cached folder of floor ``name`` (``scene/`` and ``scan.ply``), built when missing."""
    from questmaps.io.atomic import atomic_dir
    from questmaps.io.pointcloud import write_points
    from questmaps.io.scene_folder import read_scene, write_scene
    from questmaps.synth.generate import generate_scene

    spec = FLOORS[name]
    folder = CACHE / name
    from questmaps.synth.difficulty import resolve_difficulty

    # The generator's defaults are part of the floor: a changed default rebuilds it.
    key = repr(sorted({**spec, "difficulty": resolve_difficulty(spec.get("difficulty"))}.items()))
    if (folder / "spec.txt").is_file() and (folder / "spec.txt").read_text() == key:
        return folder
    kwargs = dict(spec)
    scene = generate_scene(kwargs.pop("seed"), threads=2, **kwargs)
    with atomic_dir(folder) as tmp:
        write_scene(scene, tmp / "scene")
        scene = read_scene(tmp / "scene")
        write_points(tmp / "scan.ply", scene.points, scene.colors)
        (tmp / "spec.txt").write_text(key)
    return folder


@dataclass
class MapRun:
    """One ``questmaps map`` in a fresh process.

    wall_s: wall time of the child (start to exit, interpreter start-up included); cpu_s: its user
    + system CPU time; peak_rss_mb: its peak resident memory (MiB); stages_s: the bundle's
    ``timings_s`` (wall seconds per stage); counts: the bundle's counts.
    """

    wall_s: float
    cpu_s: float
    peak_rss_mb: float
    stages_s: dict
    counts: dict
    bundle: Path

    def row(self) -> str:
        stages = " ".join(f"{k} {v:.2f}" for k, v in self.stages_s.items())
        return (f"wall {self.wall_s:.2f} s, cpu {self.cpu_s:.2f} s, peak {self.peak_rss_mb:.0f} MiB | "
                f"{stages} | rooms {self.counts.get('rooms')} doorways {self.counts.get('transitions')}")


def warm_runtime() -> None:
    """Export the default checkpoints to ONNX once (``questmaps.runtime``'s cache), in a child
    process, so timed maps measure the steady state; the first map after installing does this
    export itself (a few seconds, torch imported that once)."""
    code = ("from questmaps.config import load_config; from questmaps.segment.build import build_segmenter; "
            "from questmaps.label.build import build_room_labeler; c = load_config(); build_segmenter(c); "
            "build_room_labeler(c)")
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "HF_HUB_OFFLINE": "1"})


def run_map(input_path: Path, out: Path, *extra: str, threads: int = 2) -> MapRun:
    """``questmaps map input_path --out out [extra]`` in a child process; raises on failure."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "MPLBACKEND": "Agg",
           "OMP_NUM_THREADS": str(threads)}
    t0 = time.perf_counter()
    proc = subprocess.Popen([*QUESTMAPS, "map", str(input_path), "--out", str(out), *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    output = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"questmaps map failed ({proc.returncode}):\n{output.decode()[-3000:]}")
    doc = json.loads((out / "bundle.json").read_text())
    return MapRun(wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, doc["timings_s"],
                  doc.get("counts", {}), out)


def main(argv: list[str]) -> None:
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("floor", choices=sorted(FLOORS))
    ap.add_argument("--input", choices=("ply", "scene"), default="ply")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("extra", nargs="*", help="more `questmaps map` options")
    args, more = ap.parse_known_args(argv)  # options such as --params go to `questmaps map` too
    args.extra = [*args.extra, *more]
    folder = floor_dir(args.floor)
    src = folder / ("scan.ply" if args.input == "ply" else "scene")
    warm_runtime()
    for _ in range(args.rounds):
        with tempfile.TemporaryDirectory() as tmp:
            print(args.floor, args.input, run_map(src, Path(tmp) / "bundle", *args.extra).row(), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
