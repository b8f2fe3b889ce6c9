"""`make demo` shows what it claims: the three answers and a route from the kitchen to a
bathroom through detected doorways (shipped checkpoints, default settings)."""

from __future__ import annotations

from pathlib import Path

import pytest

MODELS = Path(__file__).resolve().parent.parent / "models"


@pytest.mark.skipif(not (MODELS / "segmenter-compact-multi.pt").is_file(), reason="no shipped segmenter")
def test_the_demo_routes_from_the_kitchen_to_a_bathroom(tmp_path):
    from questmaps.demo import run_demo

    res = run_demo(tmp_path / "demo")
    first, last = res.answers[0], res.answers[-1]
    assert first["rooms"][0]["label"] == "kitchen"
    route = last["route"]
    assert route is not None, "no route through doorways"
    assert route["labels"][0] == "kitchen" and route["labels"][-1] == "bathroom"
    assert len(route["transitions"]) == len(route["rooms"]) - 1 >= 1
    assert "doorways from wall gaps" in res.segmenter
