"""Scan difficulty knobs: defaults, validation, and the per-scene draws.

A knob is a number (used as is) or a ``[lo, hi]`` pair drawn uniformly per scene (integers when
both ends are integers). ``*_share`` knobs are per-scene probabilities; ``ceiling_hole_radius``
and ``scanners_per_room`` are passed on as ranges. params.yaml ``synth.difficulty`` overrides
any of ``DEFAULT_DIFFICULTY``.
"""

from __future__ import annotations

import numpy as np

from questmaps.errors import InputError

# Knob -> default. A number is used as is; a [lo, hi] pair is drawn uniformly per scene
# (integers when both ends are integers). *_share knobs are probabilities per scene.
DEFAULT_DIFFICULTY: dict[str, object] = {
    "points_target": 2_000_000,  # rays cast per house (~ points returned)
    "noise_sigma": [0.003, 0.015],  # m, range noise std at 0 m
    "outlier_share": [0.0, 0.01],  # share of points at a wrong range
    "mixed_pixel_share": [0.1, 0.6],  # share of depth-edge pixels that are mixed
    "registration_sigma_m": [0.0, 0.01],  # m, per-station misalignment
    "registration_sigma_deg": [0.0, 0.15],  # deg, per-station yaw misalignment
    "window_return_share": [0.05, 0.4],  # share of rays that glass returns
    "max_range": [8.0, 20.0],  # m, scanner range (depth cameras ~8 m, lidars 20 m+)
    "unscanned_room_share": 0.1,  # probability that one room has no station
    "ceiling_hole_share": 0.15,  # probability of holes in the ceiling
    "ceiling_holes": [1, 4],  # how many, when there are holes
    "ceiling_hole_radius": [0.3, 1.2],  # m, radius range of a hole (passed as a range)
    "scanners_per_room": [1, 2],  # stations per room (passed as a range; +1 in big rooms)
    "station_coverage": 0.9,  # stations added until this share of each room's floor is in sight (0: none) ...
    "station_sight_m": 6.0,  # ... within this distance (m) of a station (and the scanner's range)
}
_PASSED_AS_RANGE = ("ceiling_hole_radius", "scanners_per_room")
_PROBABILITIES = ("unscanned_room_share", "ceiling_hole_share")
_SHARES = _PROBABILITIES + ("station_coverage",)  # knobs in [0, 1]


def _is_pair(v: object) -> bool:
    return (
        isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
    )


def resolve_difficulty(difficulty: dict | None) -> dict:
    """``DEFAULT_DIFFICULTY`` updated by ``difficulty``; InputError on unknown or bad knobs."""
    out = dict(DEFAULT_DIFFICULTY)
    for key, value in (difficulty or {}).items():
        if key not in DEFAULT_DIFFICULTY:
            raise InputError(
                f"unknown difficulty knob {key!r} (known: {', '.join(sorted(DEFAULT_DIFFICULTY))})"
            )
        if isinstance(value, bool) or not (isinstance(value, (int, float)) or _is_pair(value)):
            raise InputError(f"difficulty knob {key!r} must be a number or [lo, hi], got {value!r}")
        lo, hi = (value, value) if not _is_pair(value) else value
        if lo > hi or lo < 0:
            raise InputError(f"difficulty knob {key!r} needs 0 <= lo <= hi, got {value!r}")
        if key in _SHARES and hi > 1:
            raise InputError(f"difficulty knob {key!r} is a share in [0, 1], got {value!r}")
        out[key] = list(value) if _is_pair(value) else value
    return out


def _draw(value: object, rng: np.random.Generator) -> float | int:
    if not _is_pair(value):
        return value  # type: ignore[return-value]
    lo, hi = value  # type: ignore[misc]
    if isinstance(lo, int) and isinstance(hi, int):
        return int(rng.integers(lo, hi + 1))
    return float(rng.uniform(lo, hi))


def draw_difficulty(difficulty: dict | None, *, rng: np.random.Generator) -> dict:
    """Concrete per-scene scan settings drawn from the knob ranges (JSON-serialisable).

    Returns the scalar knobs drawn (points_target, noise_sigma, outlier_share, ...), booleans
    ``unscanned_room`` and ``ceiling_holes`` > 0 when the scene has them, and the ranges
    ``ceiling_hole_radius`` and ``scanners_per_room`` unchanged.
    """
    knobs = resolve_difficulty(difficulty)
    out: dict[str, object] = {}
    for key in sorted(knobs):  # fixed draw order
        if key in _PASSED_AS_RANGE:
            v = knobs[key]
            out[key] = list(v) if _is_pair(v) else [v, v]
        elif key in _PROBABILITIES:
            continue
        else:
            out[key] = _draw(knobs[key], rng)
    out["points_target"] = int(out["points_target"])
    out["unscanned_room"] = bool(rng.random() < float(_draw(knobs["unscanned_room_share"], rng)))
    holes = rng.random() < float(_draw(knobs["ceiling_hole_share"], rng))
    out["ceiling_holes"] = int(out["ceiling_holes"]) if holes else 0
    return out
