"""The synthetic open-vocabulary tagger."""

from __future__ import annotations

import numpy as np
import pytest

from questmaps.errors import InputError
from questmaps.label.tagger import Tag, tag_objects, tagger_vocabulary
from questmaps.synth.priors import object_sizes

CLEAN = {"miss_rate": 0, "wrong_rate": 0, "near_miss_rate": 0, "spurious_rate": 0, "duplicate_rate": 0, "attribute_rate": 0}


def test_every_generator_category_has_captions():
    vocab = tagger_vocabulary()
    assert set(object_sizes()) <= set(vocab.synonyms)
    assert all(len(vocab.synonyms[c]) >= 2 for c in object_sizes())


def test_clean_tagger_gives_synonyms_with_sources():
    cats = ["sofa", "bed", "toilet", "sofa"]
    tags = tag_objects(cats, rng=np.random.default_rng(0), **CLEAN)
    assert sorted(t.source for t in tags) == [0, 1, 2, 3]
    syn = tagger_vocabulary().synonyms
    for t in tags:
        assert isinstance(t, Tag) and t.caption in syn[cats[t.source]]


def test_empty_room_stays_empty_and_unknown_category_keeps_its_name():
    assert tag_objects([], rng=np.random.default_rng(0)) == []
    tags = tag_objects(["spaceship"], rng=np.random.default_rng(0), **CLEAN)
    assert tags == [Tag("spaceship", 0)]


def test_rates_are_respected_over_many_objects():
    cats = ["bed"] * 4000
    rng = np.random.default_rng(1)
    tags = tag_objects(cats, rng=rng, miss_rate=0.2, wrong_rate=0.1, near_miss_rate=0.0, spurious_rate=0.25,
                       duplicate_rate=0.0, attribute_rate=0.0)
    real = [t for t in tags if t.source >= 0]
    spurious = [t for t in tags if t.source < 0]
    assert abs(len(real) / 4000 - 0.8) < 0.03
    assert abs(len(spurious) / 4000 - 0.25) < 0.03
    wrong = [t for t in real if t.caption not in tagger_vocabulary().synonyms["bed"]]
    assert abs(len(wrong) / len(real) - 0.1) < 0.03  # other classes' synonyms can coincide rarely
    assert {t.caption for t in spurious} <= set(tagger_vocabulary().spurious)


def test_near_misses_duplicates_and_attributes():
    rng = np.random.default_rng(2)
    tags = tag_objects(["sofa"] * 2000, rng=rng, miss_rate=0, wrong_rate=0, near_miss_rate=1.0, spurious_rate=0,
                       duplicate_rate=0.5, attribute_rate=1.0)
    vocab = tagger_vocabulary()
    assert abs(len(tags) / 2000 - 1.5) < 0.05
    for t in tags[:200]:
        attr, noun = t.caption.split(" ", 1)
        assert attr in vocab.attributes and noun in vocab.near_misses["sofa"]


def test_deterministic_for_a_seed():
    cats = ["bed", "lamp", "desk", "rug"]
    a = tag_objects(cats, rng=np.random.default_rng(5))
    b = tag_objects(cats, rng=np.random.default_rng(5))
    assert a == b


@pytest.mark.parametrize("kw", [{"miss_rate": 1.5}, {"wrong_rate": -0.1}, {"spurious_rate": -1.0}])
def test_bad_rates(kw):
    with pytest.raises(InputError):
        tag_objects(["bed"], rng=np.random.default_rng(0), **kw)
