"""Stations planned for line of sight (questmaps.synth.stations.sight_stations)."""

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from questmaps.errors import InputError
from questmaps.synth.difficulty import resolve_difficulty
from questmaps.synth.stations import _grid_in, _sight, sight_stations


def _ring() -> Polygon:
    """A 2 m wide corridor around a 16 x 16 m courtyard."""
    return box(0, 0, 20, 20).difference(box(2, 2, 18, 18))


def test_convex_room_seen_whole_gets_no_station():
    room = box(0, 0, 5, 4)
    assert sight_stations(room, room.buffer(-0.35), [np.array([2.5, 2.0])], coverage=0.95, max_range=20.0,
                          limit=10) == []


def test_ring_corridor_gets_stations_until_covered():
    ring = _ring()
    free = ring.buffer(-0.35)
    first = [np.array([1.0, 1.0])]
    samples = _grid_in(ring.buffer(-0.1), 0.6, 600)
    before = _sight(ring, np.array(first), samples, 20.0).any(axis=0).mean()
    assert before < 0.6  # one corner sees two sides of the ring only
    added = sight_stations(ring, free, first, coverage=0.95, max_range=20.0, limit=10)
    assert 1 <= len(added) <= 4
    assert all(free.contains(Polygon([(x - 0.01, y - 0.01), (x + 0.01, y - 0.01), (x + 0.01, y + 0.01)]))
               for x, y in added)
    seen = _sight(ring, np.array(first + added), samples, 20.0).any(axis=0).mean()
    assert seen >= 0.95


def test_range_limits_what_a_station_sees():
    corridor = box(0, 0, 30, 2)
    samples = _grid_in(corridor.buffer(-0.1), 0.6, 600)
    added = sight_stations(corridor, corridor.buffer(-0.35), [np.array([1.0, 1.0])], coverage=0.9, max_range=6.0,
                           limit=10)
    assert len(added) >= 2  # a 30 m corridor is not seen from one end within 6 m
    seen = _sight(corridor, np.array([[1.0, 1.0], *added]), samples, 6.0).any(axis=0).mean()
    assert seen >= 0.9
    one = sight_stations(corridor, corridor.buffer(-0.35), [np.array([1.0, 1.0])], coverage=0.9, max_range=6.0,
                         limit=1)
    assert len(one) == 1 and np.allclose(one[0], added[0])


def test_coverage_knob_is_a_share():
    assert resolve_difficulty({"station_coverage": 0.8})["station_coverage"] == 0.8
    with pytest.raises(InputError, match="share"):
        resolve_difficulty({"station_coverage": 1.5})
