"""Labeler variants by name (the extension point chosen by ``labeler.variant`` in params.yaml),
and loading any variant's checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

from questmaps.errors import CheckpointError
from questmaps.label.checkpoint import check_embedder, read_checkpoint
from questmaps.label.labeler import EMBEDDING_VARIANTS, LabelResult, RoomLabeler

TRAINED_VARIANTS = ("contrastive", "logits", "averaged", "statistical", "embedding", "gnn")
VARIANTS = TRAINED_VARIANTS + ("llm",)
VARIANT_TITLES = {
    "contrastive": "Ours (Contrastive)",
    "logits": "Ours (Logits)",
    "averaged": "Averaged Object Embeddings",
    "statistical": "Statistical",
    "embedding": "Embedding-based (MiniLM sentence + MLP)",
    "gnn": "GNN (SAGEConv)",
    "llm": "Zero-shot LLM",
}


class RoomClassifier(Protocol):
    """What evaluation needs of every variant."""

    variant: str
    embedder_name: str
    dim: int

    def predict_rooms(self, rooms: list) -> LabelResult: ...


def load_classifier(path: str | Path, *, embedder=None) -> RoomClassifier:
    """Any trained variant's checkpoint. ``embedder`` (a TextEmbedder) is checked against the
    checkpoint's and is required by the embedding-based baseline."""
    meta, sd = read_checkpoint(path)
    if embedder is not None:
        check_embedder(meta, embedder_name=embedder.name, dim=embedder.dim, path=path)
    variant = meta["variant"]
    try:
        if variant in EMBEDDING_VARIANTS:
            return RoomLabeler.from_checkpoint(meta, sd)
        if variant == "statistical":
            from questmaps.label.statistical import StatisticalLabeler

            return StatisticalLabeler.from_checkpoint(meta, sd)
        if variant == "embedding":
            from questmaps.label.sentence_mlp import SentenceMLPLabeler

            return SentenceMLPLabeler.from_checkpoint(meta, sd, embedder=embedder)
        if variant == "gnn":
            from questmaps.label.gnn import GNNLabeler

            return GNNLabeler.from_checkpoint(meta, sd)
    except CheckpointError as exc:
        raise CheckpointError(str(exc), path) from None
    raise CheckpointError(f"unknown labeler variant {variant!r}", path)


def load_labeler(path: str | Path, *, embedder_name: str | None = None, dim: int | None = None) -> RoomLabeler:
    """A RoomLabeler (contrastive | logits | averaged) from its checkpoint; the map tool's entry.

    ``CheckpointError`` when the file is missing or foreign, is a baseline (those need captions or
    positions, not just embeddings), or was trained on another embedder / dimension than given.
    """
    meta, sd = read_checkpoint(path)
    if meta["variant"] not in EMBEDDING_VARIANTS:
        raise CheckpointError(
            f"checkpoint is the {meta['variant']!r} baseline; the map needs one of {', '.join(EMBEDDING_VARIANTS)}", path
        )
    check_embedder(meta, embedder_name=embedder_name, dim=dim, path=path)
    try:
        return RoomLabeler.from_checkpoint(meta, sd)
    except CheckpointError as exc:
        raise CheckpointError(str(exc), path) from None
