"""Room-labeling metrics (paper Table II): support-weighted P/R/F1, mAP over the 23 classes,
a per-class table, the rare classes on their own, and a confusion matrix.

Conventions: values are fractions in [0, 1]. Precision, recall and F1 are averaged over the classes
present in the ground truth, weighted by their support (sklearn ``average="weighted"``). A
prediction outside the 23 labels (``"unknown"`` for a room without objects) counts as a miss for
its true class and as no class's false positive. AP per class is sklearn's average precision of
that class's score column against one-vs-rest truth; mAP is the mean over the classes with support
> 0. "Rare" classes are those whose Matterport3D frequency (room_types.csv) is at most
``RARE_FREQUENCY``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.label.room_types import LABEL_INDEX, ROOM_LABELS, room_types

RARE_FREQUENCY = 0.01


def rare_labels(max_frequency: float = RARE_FREQUENCY) -> list[str]:
    """Room types whose Matterport3D region frequency is at most ``max_frequency``."""
    return [t.name for t in room_types() if t.frequency <= max_frequency]


@dataclass
class LabelingReport:
    """Scores of one labeler on one split.

    summary: precision, recall, f1, map, accuracy (fractions), n_rooms, and the same four over the
        rare classes (``rare_*``: support-weighted P/R/F1 and mAP restricted to those classes).
    per_class: one row per room type: label, support, precision, recall, f1, ap (NaN where the
        class has no support).
    confusion: int64 (23, 23) counts, rows = truth, columns = prediction, ``ROOM_LABELS`` order;
        predictions outside the labels are not in it (see ``n_unlabeled_predictions``).
    """

    summary: dict[str, float]
    per_class: pd.DataFrame
    confusion: np.ndarray
    n_unlabeled_predictions: int = 0
    rare: list[str] = field(default_factory=rare_labels)


def _weighted(per_class: pd.DataFrame, names: list[str]) -> dict[str, float]:
    rows = per_class[per_class["label"].isin(names) & (per_class["support"] > 0)]
    if rows.empty:
        return {"precision": float("nan"), "recall": float("nan"), "f1": float("nan"), "map": float("nan")}
    w = rows["support"].to_numpy(float)
    return {
        "precision": float(np.average(rows["precision"], weights=w)),
        "recall": float(np.average(rows["recall"], weights=w)),
        "f1": float(np.average(rows["f1"], weights=w)),
        "map": float(rows["ap"].mean()),
    }


def labeling_metrics(
    y_true: list[str], y_pred: list[str], probs: np.ndarray, *, rare: list[str] | None = None
) -> LabelingReport:
    """Score room labels.

    y_true: true labels, each in ``ROOM_LABELS`` (rooms of other labels must be filtered out
        before; they raise ``InputError``).
    y_pred: predicted labels (``ROOM_LABELS`` or anything else, counted as no class).
    probs: float (R, 23) class scores in ``ROOM_LABELS`` order (higher = more likely) for AP.
    """
    from sklearn.metrics import average_precision_score

    probs = np.asarray(probs, np.float64)
    r = len(y_true)
    if r == 0:
        raise InputError("no rooms to score")
    if len(y_pred) != r or probs.shape != (r, len(ROOM_LABELS)):
        raise InputError(
            f"{r} true labels, {len(y_pred)} predictions and scores of shape {probs.shape} do not match"
        )
    unknown = sorted({y for y in y_true if y not in LABEL_INDEX})
    if unknown:
        raise InputError(f"true labels outside the 23 room types: {unknown}")
    if not np.isfinite(probs).all():
        raise InputError("class scores contain NaN/inf")
    t = np.array([LABEL_INDEX[y] for y in y_true])
    p = np.array([LABEL_INDEX.get(y, -1) for y in y_pred])
    k = len(ROOM_LABELS)
    rows = []
    for c, name in enumerate(ROOM_LABELS):
        tp = int(((t == c) & (p == c)).sum())
        support = int((t == c).sum())
        predicted = int((p == c).sum())
        prec = tp / predicted if predicted else 0.0
        rec = tp / support if support else float("nan")
        f1 = 2 * prec * rec / (prec + rec) if support and (prec + rec) > 0 else (0.0 if support else float("nan"))
        ap = float(average_precision_score(t == c, probs[:, c])) if support else float("nan")
        rows.append({"label": name, "support": support, "predicted": predicted, "precision": prec,
                     "recall": rec, "f1": f1, "ap": ap})
    per_class = pd.DataFrame(rows)
    confusion = np.zeros((k, k), np.int64)
    keep = p >= 0
    np.add.at(confusion, (t[keep], p[keep]), 1)
    rare = rare_labels() if rare is None else rare
    summary = _weighted(per_class, list(ROOM_LABELS))
    summary["accuracy"] = float((t == p).mean())
    summary["n_rooms"] = r
    summary |= {f"rare_{key}": v for key, v in _weighted(per_class, rare).items()}
    summary["rare_n_rooms"] = int(per_class[per_class["label"].isin(rare)]["support"].sum())
    return LabelingReport(summary, per_class, confusion, int((~keep).sum()), list(rare))


def plot_confusion(confusion: np.ndarray, path: str | Path, *, title: str = "") -> Path:
    """Row-normalised confusion matrix PNG (counts written in the cells), classes with any truth
    or prediction only. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    used = np.flatnonzero(confusion.sum(0) + confusion.sum(1))
    if used.size == 0:
        used = np.arange(len(ROOM_LABELS))
    sub = confusion[np.ix_(used, used)]
    norm = sub / np.maximum(sub.sum(1, keepdims=True), 1)
    names = [ROOM_LABELS[i] for i in used]
    size = 2.5 + 0.42 * len(used)
    fig, ax = plt.subplots(figsize=(size + 1.5, size))
    im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(used)), names, rotation=70, ha="right", fontsize=8)
    ax.set_yticks(range(len(used)), names, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    for i in range(len(used)):
        for j in range(len(used)):
            if sub[i, j]:
                ax.text(j, i, str(sub[i, j]), ha="center", va="center", fontsize=6,
                        color="white" if norm[i, j] > 0.5 else "black")
    fig.colorbar(im, ax=ax, fraction=0.04, label="share of the true class")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def write_labeling_report(report: LabelingReport, out_dir: str | Path, *, prefix: str = "") -> dict[str, Path]:
    """Write ``<prefix>per_class.csv``, ``<prefix>confusion.csv`` and ``<prefix>confusion.png``
    into ``out_dir`` (each atomically). Returns the paths by kind."""
    out_dir = Path(out_dir)
    paths = {"per_class": out_dir / f"{prefix}per_class.csv", "confusion_csv": out_dir / f"{prefix}confusion.csv",
             "confusion_png": out_dir / f"{prefix}confusion.png"}
    with atomic_path(paths["per_class"]) as tmp:
        report.per_class.assign(rare=report.per_class["label"].isin(report.rare)).to_csv(tmp, index=False)
    with atomic_path(paths["confusion_csv"]) as tmp:
        pd.DataFrame(report.confusion, index=list(ROOM_LABELS), columns=list(ROOM_LABELS)).to_csv(tmp)
    plot_confusion(report.confusion, paths["confusion_png"], title=prefix.rstrip("_"))
    return paths
