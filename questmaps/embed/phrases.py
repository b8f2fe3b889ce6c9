"""Room phrases: the text a room label is embedded as (one phrase per label, several wordings).

The wordings live in ``questmaps/data/room_phrases.csv`` (one column per wording, rows in any
order, one per room type). Which wording serves best is measured, not assumed
(``questmaps.label.train.choose_phrase_wording``), and the choice is stored in every checkpoint.
"""

from __future__ import annotations

import csv
from functools import lru_cache
from importlib import resources

import numpy as np

from questmaps.embed.text import TextEmbedder
from questmaps.errors import InputError
from questmaps.label.room_types import ROOM_LABELS


@lru_cache(maxsize=1)
def _table() -> dict[str, dict[str, str]]:
    text = resources.files("questmaps.data").joinpath("room_phrases.csv").read_text()
    rows = {r["label"]: r for r in csv.DictReader(text.splitlines())}
    missing = set(ROOM_LABELS) - set(rows)
    if missing:  # a packaging bug, not user input
        raise RuntimeError(f"room_phrases.csv lacks {sorted(missing)}")
    return rows


def phrase_wordings() -> tuple[str, ...]:
    """The wording names (the CSV's columns after ``label``), e.g. ``bare``, ``article``, ``photo``."""
    first = next(iter(_table().values()))
    return tuple(k for k in first if k != "label")


def room_phrases(wording: str = "article") -> list[str]:
    """The 23 room phrases in ``ROOM_LABELS`` order, in the given wording."""
    if wording not in phrase_wordings():
        raise InputError(f"unknown phrase wording {wording!r} (choose from {', '.join(phrase_wordings())})")
    table = _table()
    return [table[label][wording] for label in ROOM_LABELS]


def room_phrase_embeddings(embedder: TextEmbedder, wording: str = "article") -> np.ndarray:
    """float32 (23, D) unit rows: the room phrases of ``wording`` embedded by ``embedder``."""
    return embedder.encode(room_phrases(wording))
