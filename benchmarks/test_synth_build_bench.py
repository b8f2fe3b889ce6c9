"""Speed of the house generator: ``build_house`` (target: a 10-room house well under 1 s) and
``furnish_room`` (target: under 5 ms per room).

Run: ``pytest benchmarks/test_synth_build_bench.py --benchmark-enable``
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import box

from questmaps.synth.build import build_house
from questmaps.synth.furnish import furnish_room


def test_build_house_10_rooms(benchmark):
    seeds = iter(range(10_000))
    house = benchmark(lambda: build_house(seed=next(seeds), style={"n_rooms": 10, "two_storey": False}))
    assert len(house.rooms) == 10


def test_build_house_two_storey(benchmark):
    seeds = iter(range(10_000))
    house = benchmark(lambda: build_house(seed=next(seeds), style={"n_rooms": 8, "two_storey": True}))
    assert len(house.levels) == 2


def test_furnish_room_living_room(benchmark):
    rng = np.random.default_rng(0)
    room = box(0.0, 0.0, 5.5, 4.2)  # a typical 23 m^2 living room
    objs = benchmark(lambda: furnish_room(label="living room", polygon=room, room_id=0, level=0,
                                          floor_z=0.0, rng=rng, ceiling_z=2.6))
    assert objs


def test_furnish_room_bedroom(benchmark):
    rng = np.random.default_rng(0)
    room = box(0.0, 0.0, 4.0, 3.5)
    objs = benchmark(lambda: furnish_room(label="bedroom", polygon=room, room_id=0, level=0,
                                          floor_z=0.0, rng=rng, ceiling_z=2.6))
    assert objs
