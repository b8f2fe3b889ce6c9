"""Fixtures the benchmarks share: a generated house, its rendered frames, one torch thread."""

from __future__ import annotations

import pytest
import torch

from questmaps.synth.render import render_house_frames

FRAMES_PER_ROOM = 16


@pytest.fixture()
def one_torch_thread():
    """One torch thread for the benchmark (the frames/s targets are per core); restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def house():
    from questmaps.synth.build import build_house

    return build_house(seed=3, min_rooms=8, max_rooms=10)


@pytest.fixture(scope="module")
def frames(house):
    return list(render_house_frames(house, frames_per_room=FRAMES_PER_ROOM, threads=1))
