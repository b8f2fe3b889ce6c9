"""Room programs: which room types a storey holds and how large each should be (m^2).

A program is drawn from the Matterport3D-like frequencies of ``questmaps/data/room_types.csv``:
a few rooms every dwelling has (kitchen, a living space, a bathroom, a bedroom), then the rest
drawn by frequency among filler types with caps (one garage, one dining room, ...). The list is
ordered by zone (public rooms, service rooms, bedroom suites) so that rooms next to each other in
the list end up next to each other in the plan: kitchen next to dining next to living, closets and
bathrooms next to bedrooms. Hallways and staircases are structural (see ``layout``) and are not
part of the program.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from questmaps.label.room_types import room_types

# Zone of each room type: 0 public, 1 service, 2 private. Order within the plan follows zones.
_ZONE = {
    "lobby": 0, "living room": 0, "family room": 0, "lounge": 0, "television room": 0,
    "dining room": 0, "kitchen": 0, "bar": 0, "game room": 0, "library": 0, "conference room": 0,
    "classroom": 0, "laundry room": 1, "utility room": 1, "garage": 1, "gym": 1, "spa": 1,
    "bedroom": 2, "closet": 2, "bathroom": 2, "office": 2,
}
# Public-room order: entry first, the kitchen after dining after living.
_PUBLIC_ORDER = ("lobby", "living room", "family room", "television room", "lounge", "game room",
                 "bar", "library", "conference room", "classroom", "dining room", "kitchen")
_SERVICE_ORDER = ("laundry room", "utility room", "garage", "gym", "spa")
# Most instances of a type per storey.
_CAP = {"kitchen": 1, "living room": 1, "dining room": 1, "garage": 1, "lobby": 1, "family room": 1,
        "laundry room": 1, "game room": 1, "bar": 1, "spa": 1, "gym": 1, "library": 1,
        "television room": 1, "lounge": 1, "classroom": 2, "conference room": 2}
_STRUCTURAL = ("hallway", "staircase")
_GROUND_ONLY = ("garage", "lobby")


@dataclass(frozen=True)
class ProgramRoom:
    """One room to place: its label and target floor area (m^2, inside the walls)."""

    label: str
    area: float


def _typical_area() -> dict[str, float]:
    return {t.name: t.typical_area_m2 for t in room_types()}


def _filler_weights(building: str, ground: bool) -> dict[str, float]:
    freq = {t.name: t.frequency for t in room_types() if t.name not in _STRUCTURAL}
    if not ground:
        for name in _GROUND_ONLY:
            freq.pop(name, None)
    if building == "office":
        boost = {"office": 8.0, "conference room": 8.0, "classroom": 4.0, "lounge": 2.0,
                 "bedroom": 0.02, "garage": 0.0, "laundry room": 0.1, "family room": 0.1,
                 "television room": 0.1, "dining room": 0.2, "living room": 0.05}
        freq = {k: v * boost.get(k, 1.0) for k, v in freq.items()}
    return {k: v for k, v in freq.items() if v > 0}


def _core(building: str, n: int, ground: bool, rng: np.random.Generator) -> list[str]:
    """Rooms every storey of this kind has (at most ``n``)."""
    if building == "office":
        core = ["office", "bathroom", "conference room", "office"]
        if ground and rng.random() < 0.6:
            core.insert(0, "lobby")
        if rng.random() < 0.5:
            core.append("kitchen")
    elif ground:
        living = ["living room", "family room", "lounge", "television room"]
        core = ["kitchen", str(rng.choice(living, p=[0.65, 0.2, 0.07, 0.08])), "bathroom", "bedroom"]
        if n >= 6 and rng.random() < 0.55:
            core.append("dining room")
        if n >= 7 and rng.random() < 0.35:
            core.append("lobby")
    else:
        core = ["bedroom", "bathroom", "bedroom", "closet"]
    return core[:n]


def _order(labels: list[str], rng: np.random.Generator) -> list[str]:
    """Zone order: public, service, then suites (each bedroom with its closets / bathroom)."""
    public = sorted((x for x in labels if _ZONE[x] == 0), key=_PUBLIC_ORDER.index)
    service = [x for x in labels if _ZONE[x] == 1]
    service.sort(key=_SERVICE_ORDER.index)
    bedrooms = [x for x in labels if x in ("bedroom", "office")]
    extras = [x for x in labels if x in ("closet", "bathroom")]
    rng.shuffle(extras)
    suites: list[list[str]] = [[b] for b in bedrooms] or [[]]
    for k, extra in enumerate(extras):
        suites[int(rng.integers(len(suites))) if k >= len(suites) else k].append(extra)
    private = [x for suite in suites for x in suite]
    if rng.random() < 0.5:  # which end of the plan the public zone sits
        return public + service + private
    return private + service[::-1] + public[::-1]


def draw_program(*, building: str, n_rooms: int, ground: bool,
                 rng: np.random.Generator) -> list[ProgramRoom]:
    """``n_rooms`` rooms (labels from the 23 types, no hallway/staircase) in plan order."""
    if n_rooms <= 0:
        return []
    labels = _core(building, n_rooms, ground, rng)
    weights = _filler_weights(building, ground)
    typical = _typical_area()
    while len(labels) < n_rooms:
        names = [k for k in weights if labels.count(k) < _CAP.get(k, 99)]
        p = np.array([weights[k] for k in names])
        labels.append(names[int(rng.choice(len(names), p=p / p.sum()))])
    ordered = _order(labels, rng)
    scale = rng.lognormal(0.0, 0.3, size=len(ordered))
    return [ProgramRoom(x, float(np.clip(typical[x] * s, 0.45 * typical[x], 2.5 * typical[x])))
            for x, s in zip(ordered, scale)]
