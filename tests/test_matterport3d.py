"""The Matterport3D .house reader on a hand-written two-region house."""

from __future__ import annotations

import numpy as np
import pytest

from questmaps.datasets.matterport3d import read_house, rooms_from_house
from questmaps.datasets.mp3d_import import house_to_scene
from questmaps.errors import InputError
from tests.labeler_fixtures import HashEmbedder

HOUSE = """ASCII 1.1
H house_a - 0 1 9 3 0 4 3 3 1 1  0 0 0 0 0  0 0 0 10 5 3  0 0 0 0 0
L 0 3 -  5 2.5 0  0 0 0 10 5 3  0 0 0 0 0
R 0 0 0 0 b  2 2.5 0  0 0 0 4 5 2.6  2.6 0 0 0 0
R 1 0 0 0 k  7 2.5 0  4.1 0 0 10 5 2.7  0 0 0 0 0
R 2 0 0 0 p  12 2.5 0  11 0 0 13 5 2.5  2.5 0 0 0 0
P 0 0 1 door  3.9 2 0 4.2 3 2.1  0 0 0 0
S 0 0 0 floor  2 2.5 0  0 0 1  0 0 0 4 5 0  0 0 0 0 0
S 1 1 0 floor  7 2.5 0  0 0 1  4.1 0 0 10 5 0  0 0 0 0 0
S 2 2 0 floor  12 2.5 0  0 0 1  11 0 0 13 5 0  0 0 0 0 0
V 0 0 floor  0 0 0  0 0 1  0 0 0
V 1 0 floor  4 0 0  0 0 1  0 0 0
V 2 0 floor  4 5 0  0 0 1  0 0 0
V 3 0 floor  0 5 0  0 0 1  0 0 0
V 4 1 floor  4.1 0 0  0 0 1  0 0 0
V 5 1 floor  10 0 0  0 0 1  0 0 0
V 6 1 floor  10 5 0  0 0 1  0 0 0
V 7 1 floor  4.1 5 0  0 0 1  0 0 0
V 8 2 floor  11 0 0  0 0 1  0 0 0
P pano_0 0 0 0  2 2 1.5  0 0 0 0 0
C 0 1 bed 11 bed 0 0 0 0 0
C 1 2 kitchen#cabinet 7 cabinet 0 0 0 0 0
C 2 3 wall 1 wall 0 0 0 0 0
O 0 0 0  2 2 0.5  1 0 0  0 1 0  1 0.8 0.3  0 0 0 0 0 0 0 0
O 1 1 1  8 1 0.4  0 1 0  -1 0 0  0.9 0.3 0.4  0 0 0 0 0 0 0 0
O 2 1 2  7 0 1.3  1 0 0  0 1 0  3 0.1 1.3  0 0 0 0 0 0 0 0
O 3 1 1  9 1 0.4  1 0 0  0 1 0  0.5 0.3 0.4  0 0 0 0 0 0 0 0
E 0 0 0 1.0  2 2 0.5  1 1 0 3 3 1  0 0 0 0 0
"""


@pytest.fixture
def house_file(tmp_path):
    p = tmp_path / "house_a.house"
    p.write_text(HOUSE)
    return p


def test_regions_portals_objects(house_file):
    h = read_house(house_file)
    assert h.name == "house_a" and len(h.levels) == 1 and h.levels[0].ceiling_z == 3.0
    assert [r.label for r in h.regions] == ["bedroom", "kitchen", "unlabeled"]
    bed, kit, porch = h.regions
    assert bed.polygon.area == pytest.approx(20.0) and bed.height == pytest.approx(2.6)
    assert kit.height == pytest.approx(2.7)  # R height 0 -> bbox zmax - pz
    assert porch.polygon is None  # one vertex is no outline
    assert len(h.portals) == 1 and (h.portals[0].region_a, h.portals[0].region_b) == (0, 1)  # panorama not a portal
    assert h.categories[1].name == "kitchen cabinet" and h.categories[1].mpcat40 == "cabinet"
    o = h.objects[1]
    assert o.category == "kitchen cabinet" and o.region == 1
    np.testing.assert_allclose(o.axes[:, 2], [0, 0, 1])  # a2 = a0 x a1
    np.testing.assert_allclose(o.half_extents, [0.9, 0.3, 0.4])


def test_house_to_scene(house_file):
    s = house_to_scene(read_house(house_file))
    assert s.scene_id == "house_a" and [r.room_id for r in s.rooms] == [0, 1]
    assert len(s.transitions) == 1 and s.transitions[0].room_a == 0 and s.transitions[0].room_b == 1
    # the doorway reaches 0.15 m past both outlines (a 0.1 m gap between them)
    assert s.transitions[0].polygon.bounds == pytest.approx((3.75, 2.0, 4.35, 3.0))
    # the wall object is structure: left out; categories are mpcat40 classes
    assert [(o.room_id, o.category) for o in s.objects] == [(0, "bed"), (1, "cabinet"), (1, "cabinet")]
    assert s.points.shape == (0, 3) and s.levels[0].floor_z == 0.0


def test_rooms_from_house_skip_structure(house_file):
    rooms = rooms_from_house(read_house(house_file), embedder=HashEmbedder())
    assert [r.label for r in rooms] == ["bedroom", "kitchen"]
    assert rooms[0].captions == ("bed",) and rooms[1].captions == ("kitchen cabinet", "kitchen cabinet")
    assert rooms[1].embeddings.shape == (2, 48) and rooms[1].area_m2 == pytest.approx(29.5)


@pytest.mark.parametrize("text,match", [
    ("", "ASCII 1.1"),
    ("PLY\n", "ASCII 1.1"),
    ("ASCII 1.1\nL 0 1 - 0 0 0 0 0 0 1 1 1 0 0 0 0 0\n", "no H"),
    ("ASCII 1.1\nH h - 0\nR 0 0 0 0 b 1 2\n", "line 3"),
    ("ASCII 1.1\nH h - 0\nO 0 0 x 1 1 1 1 0 0 0 1 0 1 1 1\n", "malformed O"),
])
def test_malformed_house(tmp_path, text, match):
    p = tmp_path / "bad.house"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        read_house(p)


def test_missing_house(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_house(tmp_path / "none.house")
