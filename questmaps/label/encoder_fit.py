"""Training the room encoder: the ``contrastive`` and ``logits`` variants of ``RoomLabeler``.

Batches pad each room's object tokens (``model.collate``); rooms with more than ``max_objects``
objects are pooled as at inference. Rooms without objects are left out of training (they take
the fallback at inference). As augmentation, each object token of a training room is dropped
with probability ``token_dropout`` (at least one kept): a tagger misses objects, so the labeler
should not rely on any single one.
"""

from __future__ import annotations

import numpy as np
import torch

from questmaps.errors import InputError
from questmaps.label.data import RoomObjects, labeled
from questmaps.label.fit import FitHistory, fit
from questmaps.label.labeler import RoomLabeler, label_prior_from
from questmaps.label.model import (
    PROFILES,
    EncoderConfig,
    RoomEncoder,
    contrastive_loss,
    pool_objects,
)
from questmaps.label.room_types import LABEL_INDEX


def length_buckets(lengths: np.ndarray, batch_size: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Mini-batches of rooms of similar object counts (less padding, ~2x faster on CPU): rooms are
    shuffled, sorted by length within chunks of 20 batches, cut into batches, and the batches
    shuffled."""
    order = rng.permutation(len(lengths))
    chunk = batch_size * 20
    batches = []
    for s in range(0, len(order), chunk):
        part = order[s : s + chunk]
        part = part[np.argsort(lengths[part], kind="stable")]
        batches += [part[i : i + batch_size] for i in range(0, len(part), batch_size)]
    return [batches[i] for i in rng.permutation(len(batches))]


def _tokens(rooms: list[RoomObjects], max_objects: int) -> tuple[list[np.ndarray], np.ndarray]:
    keep = [r for r in labeled(rooms) if len(r)]
    xs = [pool_objects(r.embeddings, max_objects) for r in keep]
    ys = np.array([LABEL_INDEX[r.label] for r in keep], np.int64)
    return xs, ys


def fit_room_labeler(
    train: list[RoomObjects],
    val: list[RoomObjects],
    *,
    variant: str,
    embedder_name: str,
    phrase_embeddings: np.ndarray,
    phrase_wording: str,
    profile: str = "compact",
    epochs: int | None = None,
    lr: float | None = None,
    layers: int | None = None,
    tau: float = 0.5,
    batch_size: int = 64,
    max_objects: int = 64,
    token_dropout: float = 0.1,
    seed: int = 0,
) -> tuple[RoomLabeler, FitHistory]:
    """Train a ``contrastive`` or ``logits`` RoomLabeler on ``train``, selecting on ``val``.

    phrase_embeddings: float32 (23, D) unit room phrases (the contrastive targets; kept in the
    labeler for inference). ``profile`` gives layers/heads/dropout/epochs/lr (``model.PROFILES``);
    ``epochs``, ``lr`` and ``layers`` override it. Returns the labeler and the training history.
    """
    if variant not in ("contrastive", "logits"):
        raise InputError(f"fit_room_labeler trains contrastive or logits, not {variant!r}")
    if profile not in PROFILES:
        raise InputError(f"unknown labeler profile {profile!r} (choose from {', '.join(PROFILES)})")
    prof = PROFILES[profile]
    epochs = prof["epochs"] if epochs is None else epochs
    lr = prof["lr"] if lr is None else lr
    dim = int(phrase_embeddings.shape[1])
    xs, ys = _tokens(train, max_objects)
    vx, vy = _tokens(val, max_objects)
    if len(xs) == 0:
        raise InputError("no training rooms with objects and one of the 23 labels")
    if xs[0].shape[1] != dim:
        raise InputError(f"training objects are {xs[0].shape[1]}-d, room phrases are {dim}-d")
    cfg = EncoderConfig(dim=dim, layers=prof["layers"] if layers is None else layers, heads=prof["heads"],
                        ff_mult=prof["ff_mult"], dropout=prof["dropout"], logits_head=variant == "logits")
    torch.manual_seed(seed)
    model = RoomEncoder(cfg)
    phrases = torch.from_numpy(np.asarray(phrase_embeddings, np.float32))
    prior = label_prior_from([r.label for r in labeled(train)])
    labeler = RoomLabeler(variant=variant, embedder_name=embedder_name, dim=dim, phrase_embeddings=phrase_embeddings,
                          phrase_wording=phrase_wording, label_prior=prior, tau=tau, max_objects=max_objects,
                          encoder=model)

    lengths = np.array([len(x) for x in xs])

    def batches(rng: np.random.Generator):
        from questmaps.label.model import collate

        for idx in length_buckets(lengths, batch_size, rng):
            rooms = []
            for i in idx:
                x = xs[i]
                if token_dropout > 0 and len(x) > 1:
                    keep = rng.random(len(x)) >= token_dropout
                    keep[rng.integers(len(x))] = True
                    x = x[keep]
                rooms.append(x)
            x, valid = collate(rooms, dim)
            yield x, valid, torch.from_numpy(ys[idx])

    def loss_fn(m: RoomEncoder, batch) -> torch.Tensor:
        x, valid, y = batch
        e, logits = m(x, valid)
        if variant == "logits":
            return torch.nn.functional.cross_entropy(logits, y)
        return contrastive_loss(e, phrases, y, tau)

    def val_accuracy(m: RoomEncoder) -> float:
        if not len(vx):
            return 0.0
        labeler.encoder = m
        _, probs = labeler._encode(vx)
        return float((probs.argmax(1) == vy).mean())

    hist = fit(model, batches=batches, loss_fn=loss_fn, val_accuracy=val_accuracy, epochs=epochs, lr=lr,
               seed=seed, description=f"{variant} labeler")
    labeler.encoder = model.eval()
    labeler.meta |= {"profile": profile, "epochs": epochs, "lr": lr, "batch_size": batch_size,
                     "token_dropout": token_dropout, "seed": seed, "history": hist.to_dict(),
                     "n_train_rooms": len(xs), "n_val_rooms": len(vx)}
    return labeler, hist
