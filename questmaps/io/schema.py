"""Readers shared by every versioned file of the project: JSON documents with a schema version,
Parquet tables with required columns. Each raises the caller's error type (``InputError`` or
``BundleError``) with a one-line message naming the file."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from questmaps.errors import InputError, QuestmapsError


def read_versioned_json(
    path: Path, *, version: str, what: str, error: type[QuestmapsError] = InputError, hint: str = "",
) -> dict:
    """The JSON object at ``path`` whose ``schema_version`` has ``version``'s major number.

    what: names the document in messages (e.g. ``"scene"``); hint: appended to the version error
    (e.g. how to rebuild the file)."""
    if not path.is_file():
        raise error(f"{what} file missing", path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise error(f"invalid JSON ({exc.msg} at line {exc.lineno})", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"unreadable ({exc.__class__.__name__})", path) from None
    if not isinstance(doc, dict):
        raise error(f"{path.name} must hold a JSON object", path)
    found = str(doc.get("schema_version", "?"))
    if found.split(".")[0] != version.split(".")[0]:
        raise error(f"{what} schema version {found!r} is not supported (this questmaps reads "
                    f"{version}){hint}", path)
    return doc


def read_parquet(path: Path, *, required: list[str] | tuple[str, ...] = (), what: str = "table",
                 error: type[QuestmapsError] = InputError, schema_only: bool = False):
    """The Parquet table at ``path`` (its schema when ``schema_only``), checked to hold
    ``required`` columns."""
    if not path.is_file():
        raise error(f"{what} not found", path)
    try:
        table = pq.read_schema(path) if schema_only else pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise error(f"not a readable Parquet file ({str(exc)[:120]})", path) from None
    names = table.names if schema_only else table.column_names
    missing = [c for c in required if c not in names]
    if missing:
        raise error(f"{what} lacks column(s) {', '.join(missing)}", path)
    return table


#: The columns every transitions table has (GT in a scene folder, predicted in a bundle); each
#: adds its own (GT: kind, has_lintel; bundle: score).
TRANSITION_FIELDS = [
    ("transition_id", pa.int32()),
    ("level", pa.int16()),
    ("polygon_wkt", pa.string()),
    ("room_a", pa.int32()),
    ("room_b", pa.int32()),
]


def transition_columns(transitions) -> dict[str, pa.Array]:
    """The shared columns of ``transitions`` (records with transition_id, level, polygon (shapely),
    room_a, room_b)."""
    t = list(transitions)
    return {
        "transition_id": pa.array([x.transition_id for x in t], pa.int32()),
        "level": pa.array([x.level for x in t], pa.int16()),
        "polygon_wkt": pa.array([x.polygon.wkt for x in t], pa.string()),
        "room_a": pa.array([x.room_a for x in t], pa.int32()),
        "room_b": pa.array([x.room_b for x in t], pa.int32()),
    }
