"""A synthetic open-vocabulary tagger: the captions a real object detector/captioner would give.

The benchmark must not hand the labeler clean class names. For each ground-truth object this
tagger draws what a ConceptGraphs-style mapper (SAM masks + a captioner) tends to report:

* a synonym of the class (``sofa`` -> ``couch``), sometimes with an attribute (``grey couch``);
* a near miss, a plausible confusion (``sofa`` -> ``bench``), at ``near_miss_rate``;
* a wrong caption, another class's name at random, at ``wrong_rate``;
* nothing (a missed object), at ``miss_rate``;
* a second detection of the same object (over-segmentation), at ``duplicate_rate``;
* spurious detections that belong to no object (``light switch``, ``door``), Poisson with mean
  ``spurious_rate`` x (number of objects), so an empty room stays empty.

The tables are ``questmaps/data/tagger_captions.csv`` (category, caption, kind = synonym |
near_miss), ``tagger_spurious.csv`` (caption, weight) and ``tagger_attributes.csv``. A category not
in the table is captioned with its own name (and never near-missed).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import NamedTuple

import numpy as np

from questmaps.errors import InputError

DEFAULT_MISS_RATE = 0.15
DEFAULT_WRONG_RATE = 0.07
DEFAULT_NEAR_MISS_RATE = 0.15
DEFAULT_SPURIOUS_RATE = 0.2
DEFAULT_DUPLICATE_RATE = 0.05
DEFAULT_ATTRIBUTE_RATE = 0.35


class Tag(NamedTuple):
    """One detection: its caption and the index of the input object it came from (-1: spurious)."""

    caption: str
    source: int


@dataclass(frozen=True)
class _Vocabulary:
    synonyms: dict[str, tuple[str, ...]]
    near_misses: dict[str, tuple[str, ...]]
    categories: tuple[str, ...]
    spurious: tuple[str, ...]
    spurious_p: np.ndarray
    attributes: tuple[str, ...]


def _read_csv(name: str) -> list[dict[str, str]]:
    return list(csv.DictReader(resources.files("questmaps.data").joinpath(name).read_text().splitlines()))


@lru_cache(maxsize=1)
def tagger_vocabulary() -> _Vocabulary:
    """The tagger's caption tables, loaded once."""
    syn: dict[str, list[str]] = {}
    near: dict[str, list[str]] = {}
    for r in _read_csv("tagger_captions.csv"):
        (syn if r["kind"] == "synonym" else near).setdefault(r["category"], []).append(r["caption"])
    spur = _read_csv("tagger_spurious.csv")
    weights = np.array([float(r["weight"]) for r in spur])
    return _Vocabulary(
        synonyms={k: tuple(v) for k, v in syn.items()},
        near_misses={k: tuple(v) for k, v in near.items()},
        categories=tuple(sorted(syn)),
        spurious=tuple(r["caption"] for r in spur),
        spurious_p=weights / weights.sum(),
        attributes=tuple(r["attribute"] for r in _read_csv("tagger_attributes.csv")),
    )


def _check_rate(name: str, value: float) -> None:
    upper = np.inf if name == "spurious_rate" else 1.0  # spurious is a mean count per object
    if not 0.0 <= value <= upper:
        raise InputError(f"tagger {name} must be in [0, {upper}], got {value}")


def tag_objects(
    categories: list[str],
    *,
    rng: np.random.Generator,
    miss_rate: float = DEFAULT_MISS_RATE,
    wrong_rate: float = DEFAULT_WRONG_RATE,
    near_miss_rate: float = DEFAULT_NEAR_MISS_RATE,
    spurious_rate: float = DEFAULT_SPURIOUS_RATE,
    duplicate_rate: float = DEFAULT_DUPLICATE_RATE,
    attribute_rate: float = DEFAULT_ATTRIBUTE_RATE,
) -> list[Tag]:
    """Captions for the objects of one room, as a noisy open-vocabulary tagger would give them.

    categories: the ground-truth categories of the room's objects (object_sizes.csv names).
    Returns detections in random order (the labeler is order-free): ``Tag(caption, source)`` with
    ``source`` the index into ``categories``, or -1 for a spurious detection. Rates are
    probabilities per object, except ``spurious_rate`` (expected spurious detections per object).
    """
    for name, value in (("miss_rate", miss_rate), ("wrong_rate", wrong_rate),
                        ("near_miss_rate", near_miss_rate), ("spurious_rate", spurious_rate),
                        ("duplicate_rate", duplicate_rate), ("attribute_rate", attribute_rate)):
        _check_rate(name, value)
    vocab = tagger_vocabulary()

    def caption_for(i: int, category: str) -> str:
        u = rng.random()
        if u < wrong_rate:
            others = [c for c in vocab.categories if c != category]
            words = vocab.synonyms[others[rng.integers(len(others))]]
        elif u < wrong_rate + near_miss_rate and category in vocab.near_misses:
            words = vocab.near_misses[category]
        else:
            words = vocab.synonyms.get(category, (category,))
        text = words[rng.integers(len(words))]
        if vocab.attributes and rng.random() < attribute_rate:
            text = f"{vocab.attributes[rng.integers(len(vocab.attributes))]} {text}"
        return text

    tags: list[Tag] = []
    for i, category in enumerate(categories):
        if rng.random() < miss_rate:
            continue
        tags.append(Tag(caption_for(i, category), i))
        if rng.random() < duplicate_rate:
            tags.append(Tag(caption_for(i, category), i))
    n_spurious = int(rng.poisson(spurious_rate * len(categories))) if categories else 0
    for j in rng.choice(len(vocab.spurious), size=n_spurious, p=vocab.spurious_p):
        tags.append(Tag(vocab.spurious[int(j)], -1))
    order = rng.permutation(len(tags))
    return [tags[k] for k in order]
