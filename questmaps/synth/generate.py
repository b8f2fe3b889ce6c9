"""Synthetic scanned-house scenes and datasets: House -> stations -> scan -> Scene -> scene folders.

Determinism: scene k of a dataset uses seed ``seed + k``; the house comes from
``build_house(seed=...)``, the difficulty draws and the scan from their own random streams of the
same seed, so a scene is identical across runs and machines (for the same library versions).

Splits are by seed range: the first ``splits["train"]`` share of the seeds is train, then val,
then test. Held-out generator styles (e.g. curved walls) are never drawn outside the test split;
inside it, a ``heldout_share`` of the scenes (evenly spread) is built in a held-out style, so the
test split mixes normal and held-out-style houses (column ``heldout_style``).

Dataset folder::

    <out>/
      scenes.parquet        one row per scene (columns below)
      synth_params.json     the resolved settings of the run
      <scene_id>/           a scene folder (questmaps.io.scene_folder), scene_id = synth_<seed:06d>

scenes.parquet: scene_id, seed, split, heldout_style (bool), heldout_style_name, n_rooms,
n_levels, n_transitions, n_objects, n_points, style_json, ``style_<key>`` (the house style, one
column per key), ``diff_<key>`` (the difficulty draws, one column per knob).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from rich.progress import track

from questmaps.config import SynthConfig, to_plain
from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.io.scene_folder import write_scene
from questmaps.scene import Scene
from questmaps.synth.difficulty import draw_difficulty, resolve_difficulty
from questmaps.synth.house import House
from questmaps.synth.scan import scan_house
from questmaps.synth.scan_effects import draw_ceiling_holes
from questmaps.synth.stations import place_scanners

GENERATOR_VERSION = "1"  # bump when a change alters the scenes a seed produces

_STREAM_DIFFICULTY, _STREAM_SCAN, _STREAM_STYLE = 1, 2, 3  # independent streams of one seed


def _builder_version() -> str:
    """The house builder's version (part of the resume key: a new builder regenerates)."""
    from questmaps.synth import build

    return str(getattr(build, "GENERATOR_VERSION", "?"))


def _build_house(**kwargs) -> House:
    """``questmaps.synth.build.build_house``, imported late (tests replace this function)."""
    from questmaps.synth.build import build_house

    return build_house(**kwargs)


def heldout_style_request(name: str, *, rng: np.random.Generator) -> dict:
    """The ``style`` dict that asks ``build_house`` for the held-out style token ``name``.

    Tokens are those of ``questmaps.synth.style`` (``curved_walls``, ``U_footprint``, ``rotated``,
    ...). Tokens that need a value (``rotated``, ``open_plan``) draw it from ``rng``.
    """
    from questmaps.synth import style as st

    for key, options, suffix in (
        ("footprint", st.FOOTPRINTS, "_footprint"),
        ("wall_style", st.WALL_STYLES, "_walls"),
        ("building", st.BUILDINGS, "_building"),
    ):
        for value in options:
            if name == f"{value}{suffix}":
                return {key: value}
    for plan in st.OFFICE_PLANS:
        if name == f"{plan}_office":
            return {"building": "office_floor", "office_plan": plan}
    if name in ("two_storey", "single_storey"):
        return {"two_storey": name == "two_storey"}
    if name == "open_plan":
        return {"open_plan": float(rng.uniform(0.2, 1.0))}
    if name == "rotated":
        return {"rotation_deg": float(rng.integers(0, 4) * 90.0 + rng.uniform(5.0, 85.0))}
    raise InputError(
        f"unknown held-out style {name!r} (known: {', '.join(sorted(st.HELDOUT_TOKENS))})"
    )


def _pick_unscanned_room(house: House, rng: np.random.Generator) -> tuple[int, ...]:
    """A room with stations and an open doorway (neighbours see in), if another keeps stations."""
    scanned = set(np.asarray(house.scanner_rooms).tolist())
    if len(scanned) < 2:
        return ()
    # Behind a closed door a room would vanish from the scan entirely; real surveys skip a room
    # but still see into it, so only rooms with an open connection qualify.
    seen = [t for t in house.transitions if t.kind != "door_closed"]
    linked = {t.room_a for t in seen} | {t.room_b for t in seen}
    cands = sorted(r.room_id for r in house.rooms if r.room_id in scanned and r.room_id in linked)
    return (int(cands[int(rng.integers(len(cands)))]),) if cands else ()


def generate_scene(
    seed: int,
    *,
    min_rooms: int = 3,
    max_rooms: int = 15,
    two_storey_share: float = 0.15,
    difficulty: dict | None = None,
    style: dict | None = None,
    heldout_styles: tuple[str, ...] | list[str] = (),
    scene_id: str | None = None,
    threads: int = 0,
    office_floor_share: float = 0.0,
) -> Scene:
    """One synthetic scanned house with full ground truth. Deterministic per ``seed``.

    Args:
        seed: house seed (>= 0); also seeds the difficulty draws and the scan.
        min_rooms / max_rooms / two_storey_share: passed to ``build_house``.
        difficulty: knob overrides of ``DEFAULT_DIFFICULTY`` (ranges drawn per scene).
        style: style overrides passed to ``build_house`` (e.g. ``heldout_style_request(name)``).
        heldout_styles: styles ``build_house`` must not draw (unless ``style`` asks for one).
        scene_id: defaults to ``synth_<seed:06d>``.
        threads: open3d threads for the ray casting (0 = all cores).
        office_floor_share: share of buildings drawn as office floors (``build_house``).

    Returns:
        Scene: points float32 (N, 3) m and colors uint8 (N, 3); levels, rooms, transitions and
        objects from the house; meta with seed, style, the difficulty draws, the unscanned room
        ids, ceiling-hole discs (x, y, z, r) and the stations (positions, rooms).
    """
    if seed < 0:
        raise InputError(f"seed must be >= 0, got {seed}")
    house = _build_house(
        seed=seed,
        min_rooms=min_rooms,
        max_rooms=max_rooms,
        two_storey_share=two_storey_share,
        style=style,
        heldout_styles=tuple(heldout_styles),
        **({"office_floor_share": office_floor_share} if office_floor_share else {}),
    )
    rng = np.random.default_rng([seed, _STREAM_DIFFICULTY])
    draws = draw_difficulty(difficulty, rng=rng)
    house = place_scanners(house, rng=rng, per_room=tuple(draws["scanners_per_room"]),
                           coverage=float(draws["station_coverage"]),
                           max_range=min(float(draws["max_range"]), float(draws["station_sight_m"])))
    unscanned = _pick_unscanned_room(house, rng) if draws["unscanned_room"] else ()
    discs = draw_ceiling_holes(
        house,
        rng=rng,
        count=int(draws["ceiling_holes"]),
        radius_range=tuple(draws["ceiling_hole_radius"]),
    )
    # Record what the scene really has (a house may offer no room to leave unscanned).
    draws["unscanned_room"], draws["ceiling_holes"] = bool(unscanned), len(discs)
    points, colors = scan_house(
        house,
        rng=np.random.default_rng([seed, _STREAM_SCAN]),
        points_target=int(draws["points_target"]),
        noise_sigma=float(draws["noise_sigma"]),
        outlier_share=float(draws["outlier_share"]),
        mixed_pixel_share=float(draws["mixed_pixel_share"]),
        unscanned_rooms=unscanned,
        ceiling_hole_discs=discs,
        registration_sigma_m=float(draws["registration_sigma_m"]),
        registration_sigma_deg=float(draws["registration_sigma_deg"]),
        window_return_share=float(draws["window_return_share"]),
        max_range=float(draws["max_range"]),
        threads=threads,
    )
    meta = {
        "seed": int(seed),
        "generator": "questmaps.synth",
        "generator_version": GENERATOR_VERSION,
        "style": house.meta.get("style", {}),
        "house": {k: v for k, v in house.meta.items() if k != "style"},
        "difficulty": draws,
        "unscanned_rooms": list(unscanned),
        "ceiling_hole_discs": np.round(discs, 4).tolist(),
        "scanner_positions": np.round(house.scanner_positions.astype(np.float64), 4).tolist(),
        "scanner_rooms": [int(r) for r in house.scanner_rooms],
    }
    return Scene(
        scene_id=scene_id or f"synth_{seed:06d}",
        points=points,
        colors=colors,
        levels=list(house.levels),
        rooms=list(house.rooms),
        transitions=list(house.transitions),
        objects=list(house.objects),
        meta=_jsonable(meta),
    )


def _jsonable(x: object) -> object:
    """Plain JSON types (numpy scalars/arrays and tuples converted)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


def split_of_scenes(n_scenes: int, splits: dict[str, float]) -> list[str]:
    """Split name of each scene index 0..n_scenes-1: contiguous seed ranges in ``splits`` order.

    Boundaries are ``round(cumulative share * n_scenes)``. Raises InputError unless the shares
    are >= 0 and sum to 1.
    """
    if not splits or any((not isinstance(v, (int, float))) or v < 0 for v in splits.values()):
        raise InputError(f"splits must map names to shares >= 0, got {splits!r}")
    if not math.isclose(sum(splits.values()), 1.0, abs_tol=1e-6):
        raise InputError(f"split shares must sum to 1, got {sum(splits.values()):.4f} ({splits!r})")
    bounds = np.round(np.cumsum(list(splits.values())) * n_scenes).astype(int)
    names = list(splits)
    return [names[int(np.searchsorted(bounds, k, side="right"))] for k in range(n_scenes)]


def heldout_flags(n_test: int, share: float) -> list[bool]:
    """Which of ``n_test`` test scenes use a held-out style: ``share`` of them, evenly spread."""
    return [math.floor((j + 1) * share) > math.floor(j * share) for j in range(n_test)]


SCENES_SCHEMA = pa.schema(
    [
        ("scene_id", pa.string()),
        ("seed", pa.int64()),
        ("split", pa.string()),
        ("heldout_style", pa.bool_()),
        ("heldout_style_name", pa.string()),
        ("n_rooms", pa.int32()),
        ("n_levels", pa.int32()),
        ("n_transitions", pa.int32()),
        ("n_objects", pa.int32()),
        ("n_points", pa.int64()),
        ("style_json", pa.string()),
    ]
)
"""The fixed columns of scenes.parquet; ``style_<key>`` and ``diff_<key>`` columns follow."""


def _scalar(v: object) -> object:
    return (
        v if isinstance(v, (bool, int, float, str)) or v is None else json.dumps(v, sort_keys=True)
    )


def _row(meta: dict, split: str) -> dict:
    s = meta["summary"]
    row = {
        "scene_id": meta["scene_id"],
        "seed": meta["seed"],
        "split": split,
        "heldout_style": bool(meta["heldout_style_name"]),
        "heldout_style_name": meta["heldout_style_name"],
        **{k: s[k] for k in ("n_rooms", "n_levels", "n_transitions", "n_objects", "n_points")},
        "style_json": json.dumps(meta.get("style", {}), sort_keys=True),
    }
    row |= {f"style_{k}": _scalar(v) for k, v in sorted(meta.get("style", {}).items())}
    row |= {f"diff_{k}": _scalar(v) for k, v in sorted(meta["difficulty"].items())}
    return row


def _settings_key(settings: dict) -> str:
    return hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def _existing_meta(folder: Path, key: str) -> dict | None:
    """The meta of a scene folder already generated with the settings ``key``, else None."""
    try:
        meta = json.loads((folder / "scene.json").read_text()).get("meta", {})
    except (OSError, json.JSONDecodeError):
        return None
    return meta if meta.get("settings_key") == key and "summary" in meta else None


def scenes_table(rows: list[dict]) -> pa.Table:
    """scenes.parquet as a pyarrow table: ``SCENES_SCHEMA`` then the style/difficulty columns."""
    df = pd.DataFrame(rows, columns=None if rows else SCENES_SCHEMA.names)
    fixed = pa.Table.from_pandas(
        df[SCENES_SCHEMA.names], schema=SCENES_SCHEMA, preserve_index=False
    )
    extra = [c for c in df.columns if c not in SCENES_SCHEMA.names]
    for c in extra:
        fixed = fixed.append_column(c, pa.array(df[c].tolist()))
    return fixed


def generate_dataset(
    out: str | Path,
    *,
    n_scenes: int,
    seed: int = 0,
    splits: dict[str, float] | None = None,
    heldout_styles: list[str] | tuple[str, ...] = ("curved_walls",),
    heldout_share: float = 0.5,
    min_rooms: int = 3,
    max_rooms: int = 15,
    two_storey_share: float = 0.15,
    difficulty: dict | None = None,
    threads: int = 0,
    progress: bool = True,
    office_floor_share: float = 0.0,
) -> pd.DataFrame:
    """Generate ``n_scenes`` scene folders under ``out`` plus ``out/scenes.parquet``.

    Scene k uses seed ``seed + k``; its split comes from ``split_of_scenes`` (default
    train 0.7 / val 0.1 / test 0.2 by seed order). In the ``test`` split a ``heldout_share`` of
    the scenes is built in one of ``heldout_styles`` (cycling); all other scenes avoid them.
    A scene folder already written with the same seed and settings is kept (a rerun resumes).
    Returns the scenes table (one row per scene, columns as in the module docstring).

    Raises:
        InputError: n_scenes < 1, seed < 0, bad splits, heldout_share outside [0, 1], unknown or
            malformed difficulty knobs.
    """
    plan, run_settings = dataset_plan(
        n_scenes=n_scenes, seed=seed, splits=splits, heldout_styles=heldout_styles,
        heldout_share=heldout_share, min_rooms=min_rooms, max_rooms=max_rooms,
        two_storey_share=two_storey_share, difficulty=difficulty,
        office_floor_share=office_floor_share,
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "synth_params.json") as tmp:
        tmp.write_text(json.dumps(run_settings, indent=2, sort_keys=True))
    rows = [
        make_scene_folder(item, out, threads=threads)
        for item in track(plan, description="synth houses", disable=not progress)
    ]
    return write_scenes_table(rows, out)


def dataset_plan(
    *,
    n_scenes: int,
    seed: int = 0,
    splits: dict[str, float] | None = None,
    heldout_styles: list[str] | tuple[str, ...] = ("curved_walls",),
    heldout_share: float = 0.5,
    min_rooms: int = 3,
    max_rooms: int = 15,
    two_storey_share: float = 0.15,
    difficulty: dict | None = None,
    office_floor_share: float = 0.0,
) -> tuple[list[dict], dict]:
    """Validate the dataset settings and plan its scenes (see ``generate_dataset``).

    Returns (plan, run_settings): one item per scene for ``make_scene_folder``, and the resolved
    settings of the whole run (what ``synth_params.json`` records).
    """
    if n_scenes < 1:
        raise InputError(f"n_scenes must be >= 1, got {n_scenes}")
    if seed < 0:
        raise InputError(f"seed must be >= 0, got {seed}")
    if not 0 <= heldout_share <= 1:
        raise InputError(f"heldout_share must be in [0, 1], got {heldout_share}")
    if min_rooms < 1 or max_rooms < min_rooms:
        raise InputError(f"need 1 <= min_rooms <= max_rooms, got {min_rooms}, {max_rooms}")
    splits = dict(splits) if splits is not None else {"train": 0.7, "val": 0.1, "test": 0.2}
    knobs = resolve_difficulty(difficulty)
    heldout_styles = [str(s) for s in heldout_styles]
    for name in heldout_styles:  # fail on a misspelt style before generating anything
        heldout_style_request(name, rng=np.random.default_rng(0))
    names = split_of_scenes(n_scenes, splits)
    flags = iter(heldout_flags(names.count("test"), heldout_share if heldout_styles else 0.0))
    run_settings = {
        "n_scenes": n_scenes,
        "seed": seed,
        "splits": splits,
        "heldout_styles": heldout_styles,
        "heldout_share": heldout_share,
        "min_rooms": min_rooms,
        "max_rooms": max_rooms,
        "two_storey_share": two_storey_share,
        "difficulty": knobs,
        "generator_version": GENERATOR_VERSION,
    }
    if office_floor_share:  # recorded only when used: earlier datasets keep their resume keys
        run_settings["office_floor_share"] = float(office_floor_share)

    return plan_dataset(
        n_scenes=n_scenes, seed=seed, names=names, flags=flags, heldout_styles=heldout_styles,
        min_rooms=min_rooms, max_rooms=max_rooms, two_storey_share=two_storey_share, knobs=knobs,
        office_floor_share=office_floor_share,
    ), run_settings


def plan_dataset(
    *,
    n_scenes: int,
    seed: int,
    names: list[str],
    flags,
    heldout_styles: list[str],
    min_rooms: int,
    max_rooms: int,
    two_storey_share: float,
    knobs: dict,
    office_floor_share: float = 0.0,
) -> list[dict]:
    """One settings dict per scene: everything that determines it (and its resume ``key``)."""
    plan: list[dict] = []
    n_heldout = 0
    builder_version = _builder_version()
    for k in range(n_scenes):
        s = seed + k
        heldout_name = ""
        if names[k] == "test" and next(flags):
            heldout_name = heldout_styles[n_heldout % len(heldout_styles)]
            n_heldout += 1
        settings = {
            "seed": s,
            "heldout_style_name": heldout_name,
            "heldout_styles": heldout_styles,
            "min_rooms": min_rooms,
            "max_rooms": max_rooms,
            "two_storey_share": two_storey_share,
            "difficulty": knobs,
            "generator_version": GENERATOR_VERSION,
            "builder_version": builder_version,
        }
        if office_floor_share:
            settings["office_floor_share"] = float(office_floor_share)
        plan.append(
            {"scene_id": f"synth_{s:06d}", "split": names[k], "settings": settings,
             "key": _settings_key(settings)}
        )
    return plan


def make_scene_folder(item: dict, out: Path, *, threads: int = 0) -> dict:
    """Generate the scene of one ``plan_dataset`` item into ``out/<scene_id>`` unless a folder
    made with the same settings is already there. Returns its scenes-table row."""
    settings, key, scene_id = item["settings"], item["key"], item["scene_id"]
    meta = _existing_meta(out / scene_id, key)
    if meta is None:
        s, heldout_name = settings["seed"], settings["heldout_style_name"]
        scene = generate_scene(
            s,
            min_rooms=settings["min_rooms"],
            max_rooms=settings["max_rooms"],
            two_storey_share=settings["two_storey_share"],
            difficulty=settings["difficulty"],
            style=(
                heldout_style_request(heldout_name, rng=np.random.default_rng([s, _STREAM_STYLE]))
                if heldout_name
                else None
            ),
            heldout_styles=tuple(settings["heldout_styles"]),
            scene_id=scene_id,
            threads=threads,
            office_floor_share=settings.get("office_floor_share", 0.0),
        )
        scene.meta |= {
            "scene_id": scene_id,
            "settings_key": key,
            "heldout_style_name": heldout_name,
            "summary": {
                "n_rooms": len(scene.rooms),
                "n_levels": len(scene.levels),
                "n_transitions": len(scene.transitions),
                "n_objects": len(scene.objects),
                "n_points": len(scene.points),
            },
        }
        write_scene(scene, out / scene_id)
        meta = scene.meta
    return _row(meta, item["split"])


def write_scenes_table(rows: list[dict], out: Path) -> pd.DataFrame:
    """Write ``out/scenes.parquet`` from scenes-table rows; returns the table as a DataFrame."""
    table = scenes_table(rows)
    with atomic_path(Path(out) / "scenes.parquet") as tmp:
        pq.write_table(table, tmp)
    return table.to_pandas()


def dataset_settings(config: SynthConfig) -> dict:
    """``generate_dataset``'s keyword arguments from the config's ``synth`` section (all but
    ``out``, ``scenes`` and ``seed``, which callers give)."""
    return {
        "splits": {k: v for k, v in asdict(config.splits).items() if v > 0},
        "heldout_styles": tuple(config.heldout_styles),
        "heldout_share": config.heldout_share,
        "min_rooms": config.min_rooms,
        "max_rooms": config.max_rooms,
        "two_storey_share": config.two_storey_share,
        "difficulty": to_plain(config.difficulty),
        "threads": config.threads,
        "office_floor_share": config.office_floor_share,
    }
