"""Room-type label set (the 23 Matterport3D room types used for labeling) and code mappings.

The table lives in ``questmaps/data/room_types.csv`` (code, name, frequency, typical area, phrase);
``frequency`` is an approximate Matterport3D region frequency used by the synthetic generator.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources


@dataclass(frozen=True)
class RoomType:
    code: str
    name: str
    frequency: float
    typical_area_m2: float
    phrase: str


@lru_cache(maxsize=1)
def room_types() -> tuple[RoomType, ...]:
    """The 23 room types, in the fixed class order used by every model and metric."""
    text = resources.files("questmaps.data").joinpath("room_types.csv").read_text()
    rows = csv.DictReader(text.splitlines())
    return tuple(
        RoomType(
            code=r["code"],
            name=r["name"],
            frequency=float(r["frequency"]),
            typical_area_m2=float(r["typical_area_m2"]),
            phrase=r["phrase"],
        )
        for r in rows
    )


ROOM_LABELS: tuple[str, ...] = tuple(t.name for t in room_types())
LABEL_INDEX: dict[str, int] = {name: i for i, name in enumerate(ROOM_LABELS)}

# Matterport3D region codes. 't' (toilet) merges into bathroom; the codes below are regions
# that are kept as rooms but excluded from the 23-class labeling metrics.
MP3D_CODE_TO_LABEL: dict[str, str] = {t.code: t.name for t in room_types()} | {"t": "bathroom"}
MP3D_NON_ROOM_CODES: frozenset[str] = frozenset({"p", "x", "y", "z", "D", "Z", "-"})
UNLABELED = "unlabeled"


def label_from_mp3d_code(code: str) -> str:
    """Map a Matterport3D region code to a room label, or ``UNLABELED`` for non-room codes."""
    return MP3D_CODE_TO_LABEL.get(code, UNLABELED)
