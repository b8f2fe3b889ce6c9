"""Labeling metrics: weighted P/R/F1, mAP, rare classes, confusion matrix."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import precision_recall_fscore_support

from questmaps.errors import InputError
from questmaps.label.room_types import LABEL_INDEX, ROOM_LABELS
from questmaps.metrics.labeling import labeling_metrics, rare_labels, write_labeling_report


def onehot(labels: list[str]) -> np.ndarray:
    p = np.full((len(labels), 23), 0.01)
    for i, y in enumerate(labels):
        if y in LABEL_INDEX:
            p[i, LABEL_INDEX[y]] = 1.0
    return p


def test_perfect_labels():
    y = ["bedroom", "kitchen", "bathroom", "bedroom", "spa"]
    rep = labeling_metrics(y, y, onehot(y))
    for k in ("precision", "recall", "f1", "map", "accuracy"):
        assert rep.summary[k] == pytest.approx(1.0)
    assert rep.summary["rare_f1"] == pytest.approx(1.0) and rep.summary["rare_n_rooms"] == 1
    assert rep.confusion.sum() == 5 and np.trace(rep.confusion) == 5


def test_matches_sklearn_weighted_average():
    rng = np.random.default_rng(0)
    names = ["bedroom", "kitchen", "bathroom", "office", "hallway"]
    y = list(rng.choice(names, 60))
    p = [yy if rng.random() < 0.6 else str(rng.choice(names)) for yy in y]
    rep = labeling_metrics(y, p, rng.random((60, 23)))
    present = sorted(set(y))
    ps, rs, fs, _ = precision_recall_fscore_support(y, p, labels=present, average="weighted", zero_division=0)
    assert rep.summary["precision"] == pytest.approx(ps)
    assert rep.summary["recall"] == pytest.approx(rs)
    assert rep.summary["f1"] == pytest.approx(fs)


def test_unknown_predictions_are_misses_and_ap_uses_scores():
    y = ["bedroom", "bedroom", "kitchen", "kitchen"]
    p = ["bedroom", "unknown", "kitchen", "kitchen"]
    probs = np.zeros((4, 23))
    probs[:, LABEL_INDEX["bedroom"]] = [0.9, 0.1, 0.5, 0.2]  # the missed bedroom ranks below both kitchens
    probs[:, LABEL_INDEX["kitchen"]] = [0.1, 0.2, 0.8, 0.9]
    rep = labeling_metrics(y, p, probs)
    row = rep.per_class.set_index("label").loc["bedroom"]
    assert row["recall"] == 0.5 and row["precision"] == 1.0
    assert row["ap"] == pytest.approx((1 / 1 + 2 / 4) / 2)  # positives at ranks 1 and 4
    assert rep.n_unlabeled_predictions == 1
    assert rep.summary["map"] == pytest.approx((0.75 + 1.0) / 2)


def test_bad_inputs():
    with pytest.raises(InputError, match="no rooms"):
        labeling_metrics([], [], np.zeros((0, 23)))
    with pytest.raises(InputError, match="do not match"):
        labeling_metrics(["bedroom"], ["bedroom", "kitchen"], np.zeros((1, 23)))
    with pytest.raises(InputError, match="outside the 23"):
        labeling_metrics(["porch"], ["bedroom"], np.zeros((1, 23)))
    with pytest.raises(InputError, match="NaN"):
        labeling_metrics(["bedroom"], ["bedroom"], np.full((1, 23), np.nan))


def test_rare_labels_are_the_long_tail():
    rare = rare_labels()
    assert {"spa", "classroom", "bar", "gym"} <= set(rare)
    assert "bedroom" not in rare and all(r in ROOM_LABELS for r in rare)


def test_report_files(tmp_path):
    y = ["bedroom", "kitchen", "bathroom", "kitchen"]
    p = ["bedroom", "bathroom", "bathroom", "kitchen"]
    rep = labeling_metrics(y, p, onehot(p))
    paths = write_labeling_report(rep, tmp_path, prefix="x_")
    assert paths["confusion_png"].read_bytes()[:4] == b"\x89PNG"
    table = paths["per_class"].read_text().splitlines()
    assert table[0].startswith("label,support") and len(table) == 24
    assert not list(tmp_path.glob(".*tmp*"))
