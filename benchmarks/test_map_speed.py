"""`questmaps map` on a ~2 M-point, 10-room synthetic house, in a fresh process (target <= 10 s on
2 cores), so Python start-up, imports and model loading are all counted.

The house's GT objects go through the tagger and the sentence encoder, as in the demo. Mask R-CNN
runs only where the shipped checkpoint exists (models/segmenter-compact-multi.pt).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "models" / "segmenter-compact-multi.pt"
QUESTMAPS = [sys.executable, "-c", "from questmaps.cli import main; main()"]


@pytest.fixture(scope="module")
def house(tmp_path_factory) -> Path:
    from questmaps.io.scene_folder import write_scene
    from questmaps.synth.generate import generate_scene

    scene = generate_scene(
        2024,
        min_rooms=10,
        max_rooms=10,
        two_storey_share=0.0,
        difficulty={"points_target": 2_000_000},
        threads=2,
    )
    assert 1_500_000 < len(scene.points) < 2_600_000 and len(scene.rooms) == 10
    from floors import warm_runtime

    warm_runtime()  # the ONNX exports of the checkpoints, made by the first map after installing
    return write_scene(scene, tmp_path_factory.mktemp("house") / "scene")


def _map(house: Path, out: Path, segmenter: str) -> dict:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "2"}
    subprocess.run(
        [*QUESTMAPS, "map", str(house), "--out", str(out), "--segmenter", segmenter],
        check=True,
        env=env,
        capture_output=True,
    )
    return json.loads((out / "bundle.json").read_text())


@pytest.mark.parametrize("segmenter", ["geometric", "maskrcnn", "hybrid"])
def test_map_2m_points_10_rooms(benchmark, house, tmp_path, segmenter):
    if segmenter != "geometric" and not SHIPPED.is_file():
        pytest.skip(f"{SHIPPED.name} not shipped yet")
    doc = benchmark.pedantic(
        _map, args=(house, tmp_path / "bundle", segmenter), rounds=3, warmup_rounds=0
    )
    benchmark.extra_info["stage_seconds"] = doc["timings_s"]
    assert doc["counts"]["rooms"] >= 3
