"""House styles: the generator settings drawn per house, their validation, and held-out styles.

Style keys (``build_house(style=...)`` overrides any of them; the rest are drawn):

============== ======================================= ============================================
key            values                                  drawn as
============== ======================================= ============================================
building       "residential" | "office" |              residential 0.88, office 0.12 (of the
               "office_floor"                          share left by ``office_floor_share``)
footprint      "rect" | "L" | "T" | "U"                0.40 / 0.30 / 0.15 / 0.15
rotation_deg   float, any angle (deg, about +z)        0/90/180/270 with p 0.3, else uniform 0-360
wall_style     "manhattan" | "angled" | "curved"       0.60 / 0.22 / 0.18
two_storey     bool                                    True with ``two_storey_share``
open_plan      float in [0, 1]: share of connections   0 with p 0.35, else uniform 0.2-1.0
               between public rooms that are wide
               openings without a lintel
closed_doors   float in [0, 1]: share of doors closed  uniform 0.0-0.5
n_rooms        int >= 1, rooms per level               uniform in [min_rooms, max_rooms]
office_plan    office floors only: a plan of           from its own stream (``office.PLAN_WEIGHTS``)
               ``questmaps.synth.office.OFFICE_PLANS``
floor_m        office floors only: long side (m)       uniform 20-80
============== ======================================= ============================================

An ``office_floor`` is a non-residential storey planned round its corridors
(``questmaps.synth.office``); its keys come from a stream of their own, so houses keep the draws
they had before office floors existed. Its room count follows from its size.

Held-out style tokens (``heldout_styles``): drawn styles never have them; a ``style`` dict that
asks for one explicitly gets it. Tokens: ``rect_footprint``, ``L_footprint``, ``T_footprint``,
``U_footprint``, ``manhattan_walls``, ``angled_walls``, ``curved_walls``, ``two_storey``,
``single_storey``, ``office_building``, ``residential_building``, ``open_plan`` (open_plan > 0),
``rotated`` (rotation not a multiple of 90 degrees), ``<plan>_office`` for each office plan
(``ring_office``, ``wings_office``, ...).
"""

from __future__ import annotations

import numpy as np

from questmaps.errors import InputError

BUILDINGS = {"residential": 0.88, "office": 0.12, "office_floor": 0.0}
OFFICE_PLANS = ("single_loaded", "double_loaded", "L", "T", "cross", "ring", "wings")  # = office.OFFICE_PLANS
FOOTPRINTS = {"rect": 0.40, "L": 0.30, "T": 0.15, "U": 0.15}
WALL_STYLES = {"manhattan": 0.60, "angled": 0.22, "curved": 0.18}
STYLE_KEYS = (
    "building", "footprint", "rotation_deg", "wall_style", "two_storey", "open_plan",
    "closed_doors", "n_rooms", "office_plan", "floor_m",
)
HELDOUT_TOKENS = frozenset(
    {f"{f}_footprint" for f in FOOTPRINTS}
    | {f"{w}_walls" for w in WALL_STYLES}
    | {f"{b}_building" for b in BUILDINGS}
    | {"two_storey", "single_storey", "open_plan", "rotated"}
    | {f"{p}_office" for p in OFFICE_PLANS}
)


def style_tokens(style: dict) -> set[str]:
    """The held-out tokens a complete style has (see the module docstring)."""
    rot = float(style["rotation_deg"]) % 90.0
    tokens = {
        f"{style['footprint']}_footprint",
        f"{style['wall_style']}_walls",
        f"{style['building']}_building",
        "two_storey" if style["two_storey"] else "single_storey",
    }
    if style["open_plan"] > 0:
        tokens.add("open_plan")
    if min(rot, 90.0 - rot) > 1e-6:
        tokens.add("rotated")
    if style.get("office_plan"):
        tokens.add(f"{style['office_plan']}_office")
    return tokens


def _check_share(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise InputError(f"style {key!r} must be a number in [0, 1], got {value!r}")
    return float(value)


def validate_style(style: dict) -> dict:
    """A checked copy of a (partial) style dict; raises InputError on unknown keys or values."""
    if not isinstance(style, dict):
        raise InputError(f"style must be a dict, got {type(style).__name__}")
    out: dict = {}
    for key, value in style.items():
        if key not in STYLE_KEYS:
            raise InputError(f"unknown style key {key!r} (known: {', '.join(STYLE_KEYS)})")
        if key == "building" and value not in BUILDINGS:
            raise InputError(f"style 'building' must be one of {sorted(BUILDINGS)}, got {value!r}")
        if key == "footprint" and value not in FOOTPRINTS:
            raise InputError(f"style 'footprint' must be one of {list(FOOTPRINTS)}, got {value!r}")
        if key == "wall_style" and value not in WALL_STYLES:
            raise InputError(f"style 'wall_style' must be one of {list(WALL_STYLES)}, got {value!r}")
        if key == "two_storey" and not isinstance(value, bool):
            raise InputError(f"style 'two_storey' must be true or false, got {value!r}")
        if key == "rotation_deg":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise InputError(f"style 'rotation_deg' must be a finite number, got {value!r}")
            value = float(value)
        if key in ("open_plan", "closed_doors"):
            value = _check_share(key, value)
        if key == "office_plan" and value not in OFFICE_PLANS:
            raise InputError(f"style 'office_plan' must be one of {list(OFFICE_PLANS)}, got {value!r}")
        if key == "floor_m":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 10.0 <= value <= 80.0:
                raise InputError(f"style 'floor_m' must be a number in [10, 80], got {value!r}")
            value = float(value)
        if key == "n_rooms" and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise InputError(f"style 'n_rooms' must be an integer >= 1, got {value!r}")
        out[key] = value
    return out


def _pick(options: dict[str, float], token: str, heldout: set[str], key: str,
          rng: np.random.Generator) -> str:
    names = [k for k in options if token.format(k) not in heldout and options[k] > 0]
    if not names:
        raise InputError(f"heldout_styles exclude every value of style {key!r}")
    p = np.array([options[k] for k in names])
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def draw_style(
    *,
    rng: np.random.Generator,
    min_rooms: int,
    max_rooms: int,
    two_storey_share: float,
    style: dict | None = None,
    heldout_styles: tuple[str, ...] = (),
    office_floor_share: float = 0.0,
    office_rng: np.random.Generator | None = None,
) -> dict:
    """A complete style: the given keys as they are, the rest drawn avoiding ``heldout_styles``.

    office_floor_share: the share of buildings drawn as office floors (0: none, the draws of
    every other building unchanged); their ``office_plan`` / ``floor_m`` come from
    ``office_rng`` (default: a generator seeded from nothing drawn here, ``default_rng(0)``).

    Every key is drawn (consuming the generator the same way) whether or not it is given, so a
    house built with one key overridden shares the rest of its settings with the default house.
    """
    given = validate_style(style or {})
    heldout = set(heldout_styles)
    unknown = heldout - HELDOUT_TOKENS
    if unknown:
        raise InputError(f"unknown heldout style(s) {sorted(unknown)} (known: {sorted(HELDOUT_TOKENS)})")
    if not 1 <= min_rooms <= max_rooms:
        raise InputError(f"need 1 <= min_rooms <= max_rooms, got {min_rooms}, {max_rooms}")
    two_storey_share = _check_share("two_storey_share", two_storey_share)
    share = _check_share("office_floor_share", office_floor_share)
    buildings = dict(BUILDINGS)
    if share > 0:
        buildings = {k: v * (1 - share) for k, v in BUILDINGS.items() if k != "office_floor"}
        buildings["office_floor"] = share
    drawn: dict = {
        "building": _pick(buildings, "{}_building", heldout, "building", rng),
        "footprint": _pick(FOOTPRINTS, "{}_footprint", heldout, "footprint", rng),
        "wall_style": _pick(WALL_STYLES, "{}_walls", heldout, "wall_style", rng),
    }
    rot_axis = float(rng.integers(0, 4) * 90.0)
    rot_free = float(rng.uniform(0.0, 360.0))
    axis_only = rng.random() < 0.3 or "rotated" in heldout
    drawn["rotation_deg"] = rot_axis if axis_only else rot_free
    storey = rng.random() < two_storey_share
    if "two_storey" in heldout:
        storey = False
    if "single_storey" in heldout:
        storey = True
    drawn["two_storey"] = bool(storey)
    open_plan = float(rng.uniform(0.2, 1.0))
    drawn["open_plan"] = 0.0 if (rng.random() < 0.35 or "open_plan" in heldout) else open_plan
    drawn["closed_doors"] = float(rng.uniform(0.0, 0.5))
    drawn["n_rooms"] = int(rng.integers(min_rooms, max_rooms + 1))
    out = drawn | given
    if out["building"] == "office_floor":
        from questmaps.synth.office import draw_office_style

        try:
            out |= draw_office_style(rng=office_rng or np.random.default_rng(0), given=given,
                                     heldout=heldout)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        out["two_storey"] = False
    elif "office_plan" in given or "floor_m" in given:
        raise InputError("style keys 'office_plan' / 'floor_m' need building 'office_floor'")
    return out
