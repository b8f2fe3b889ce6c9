"""RoomLabeler: object embeddings of each room -> a label and a room embedding in the text space.

Variants (``variant``):

* ``contrastive`` (paper's Ours): e_CLS of the room encoder, trained so its cosine with the true
  room phrase wins (NT-Xent-like, tau); label = argmax cosine over the 23 room phrases;
* ``logits`` (Ours (Logits)): a linear head on e_CLS trained with cross-entropy; label = argmax
  logit; e_CLS is returned as the embedding but is *not* trained to live in the text space;
* ``averaged`` (ablation, no training): the normalised mean object embedding against the phrases.

Scores and probabilities: for contrastive and averaged ``probs = softmax(cos / tau)`` over the
23 phrases, for logits ``softmax(logits)``; ``scores`` is the probability of the chosen label.

Rooms with no objects (the paper's stated limitation) get a defined result, never a random one:
with the room's floor area given (``areas_m2``), the label is the arg-max of the training label
prior times a log-normal area likelihood around each type's typical area (room_types.csv,
sigma 0.6 in log space), its probability as the score; without the area, the label is
``UNKNOWN_LABEL`` with score 0 and the training label prior as ``probs``. The embedding of an
empty room is a zero row (cosine 0 with every query), the one exception to unit-norm rows.

Rooms with more than ``max_objects`` objects are pooled (``pooling.pool_objects``: k-means into
``max_objects`` tokens), noted in ``notes``.

The encoder runs in torch (a ``RoomEncoder``) or in ONNX Runtime (``onnx_labeler.OnnxRoomEncoder``,
built by ``onnx_labeler.load_onnx_labeler``); this module imports torch only on the torch path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from questmaps.errors import CheckpointError, InputError
from questmaps.label.pooling import pad_rooms, pool_objects
from questmaps.label.room_types import ROOM_LABELS, room_types

if TYPE_CHECKING:
    import torch

    from questmaps.label.model import RoomEncoder

UNKNOWN_LABEL = "unknown"
EMBEDDING_VARIANTS = ("contrastive", "logits", "averaged")
AREA_LOG_SIGMA = 0.6


@dataclass
class LabelResult:
    """Labels for R rooms.

    labels: R strings from ``ROOM_LABELS`` (or ``"unknown"``, see the module doc).
    scores: float32 (R,) probability of the chosen label.
    embeddings: float32 (R, D) room embeddings, unit rows (zero rows for rooms without objects;
        width 0 for baselines that have no text-space room embedding).
    probs: float32 (R, 23) class probabilities in ``ROOM_LABELS`` order.
    notes: R strings, empty unless something was special (no objects, pooled objects).
    """

    labels: list[str]
    scores: np.ndarray
    embeddings: np.ndarray
    probs: np.ndarray
    notes: list[str] = field(default_factory=list)


def softmax(x: np.ndarray, axis: int = -1) -> np.ndarray:
    z = x - x.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def area_prior(area_m2: float, label_prior: np.ndarray) -> np.ndarray:
    """float (23,) p(label | area) ∝ prior(label) * LogNormal(area; typical area of label, 0.6)."""
    typical = np.log([t.typical_area_m2 for t in room_types()])
    loglik = -0.5 * ((np.log(max(area_m2, 1e-3)) - typical) / AREA_LOG_SIGMA) ** 2
    p = np.log(np.maximum(label_prior, 1e-12)) + loglik
    return softmax(p)


def empty_room_result(area_m2: float | None, label_prior: np.ndarray) -> tuple[str, float, np.ndarray, str]:
    """(label, score, probs (23,), note) for a room without objects (see the module doc)."""
    if area_m2 is not None and np.isfinite(area_m2) and area_m2 > 0:
        p = area_prior(float(area_m2), label_prior)
        c = int(np.argmax(p))
        return ROOM_LABELS[c], float(p[c]), p, "no objects: label from the room-area prior"
    return UNKNOWN_LABEL, 0.0, np.asarray(label_prior, np.float64), "no objects: label unknown"


def result_from_probs(probs: np.ndarray, rooms, scored: list[int], label_prior: np.ndarray) -> LabelResult:
    """A baseline's ``LabelResult`` (no room embeddings) from class probabilities (R, 23) filled for
    the room indices in ``scored``; every other room gets ``empty_room_result`` from its area."""
    r = len(rooms)
    probs = np.asarray(probs, np.float64).copy()
    labels, scores, notes = [""] * r, np.zeros(r, np.float32), [""] * r
    done = set(scored)
    for i in range(r):
        if i in done:
            c = int(np.argmax(probs[i]))
            labels[i], scores[i] = ROOM_LABELS[c], probs[i, c]
        else:
            labels[i], scores[i], probs[i], notes[i] = empty_room_result(rooms[i].area_m2, label_prior)
    return LabelResult(labels, scores, np.zeros((r, 0), np.float32), probs.astype(np.float32), notes)


def label_prior_from(labels: list[str]) -> np.ndarray:
    """float (23,) label frequencies with +1 smoothing (so no class has prior 0)."""
    idx = {n: i for i, n in enumerate(ROOM_LABELS)}
    counts = np.ones(len(ROOM_LABELS))
    for y in labels:
        if y in idx:
            counts[idx[y]] += 1
    return counts / counts.sum()


def validate_rooms(object_embeddings: list[np.ndarray], dim: int, embedder: str) -> list[np.ndarray]:
    """float32 (k_i, dim) arrays, each checked: 2-D, width ``dim``, finite. ``InputError`` naming
    the room index otherwise (never a silent wrong answer)."""
    if isinstance(object_embeddings, np.ndarray):
        raise InputError("object_embeddings must be a list with one (k, D) array per room")
    out = []
    for i, e in enumerate(object_embeddings):
        a = np.asarray(e, np.float32)
        if a.ndim == 1 and a.size == 0:
            a = a.reshape(0, dim)
        if a.ndim != 2:
            raise InputError(f"room {i}: object embeddings must be (k, D), got shape {a.shape}")
        if a.shape[1] != dim:
            raise InputError(
                f"room {i}: object embeddings are {a.shape[1]}-d, this labeler expects {dim}-d ({embedder})"
            )
        if not np.isfinite(a).all():
            raise InputError(f"room {i}: object embeddings contain NaN/inf")
        norms = np.linalg.norm(a, axis=1, keepdims=True)
        if (norms < 1e-8).any():
            raise InputError(f"room {i}: an object embedding is all zeros")
        out.append(a / norms)
    return out


class RoomLabeler:
    """A trained (or, for ``averaged``, parameter-free) room labeler. Build with ``load_labeler``
    or ``questmaps.label.train``.

    phrase_embeddings: float32 (23, D) unit room-phrase embeddings (the checkpoint's wording).
    label_prior: float (23,) training label frequencies (+1 smoothed), for the empty-room fallback.
    """

    def __init__(
        self, *, variant: str, embedder_name: str, dim: int, phrase_embeddings: np.ndarray,
        phrase_wording: str, label_prior: np.ndarray, tau: float = 0.5, max_objects: int = 64,
        encoder: RoomEncoder | None = None, meta: dict | None = None,
    ):
        """encoder: a torch ``RoomEncoder``, or anything with ``runs_numpy = True`` called as
        ``encoder(x, valid) -> (unit e_CLS (B, D), softmax probs (B, 23) or None)`` on the numpy
        arrays of ``pooling.pad_rooms`` (the ONNX encoder)."""
        if variant not in EMBEDDING_VARIANTS:
            raise CheckpointError(f"RoomLabeler variant must be one of {EMBEDDING_VARIANTS}, got {variant!r}")
        if variant != "averaged" and encoder is None:
            raise CheckpointError(f"variant {variant!r} needs a trained encoder")
        if phrase_embeddings.shape != (len(ROOM_LABELS), dim):
            raise CheckpointError(f"phrase embeddings have shape {phrase_embeddings.shape}, expected (23, {dim})")
        self.variant = variant
        self.embedder_name = embedder_name
        self.dim = int(dim)
        self.phrase_embeddings = np.asarray(phrase_embeddings, np.float32)
        self.phrase_wording = phrase_wording
        self.label_prior = np.asarray(label_prior, np.float64)
        self.tau = float(tau)
        self.max_objects = int(max_objects)
        if encoder is not None and not getattr(encoder, "runs_numpy", False):
            encoder = encoder.eval()
        self.encoder = encoder
        self.meta = dict(meta or {})

    def check_embedder(self, embedder) -> None:
        """``CheckpointError`` unless ``embedder`` (a TextEmbedder) is the one this labeler was trained on."""
        if embedder.name != self.embedder_name or embedder.dim != self.dim:
            raise CheckpointError(
                f"labeler was trained on {self.embedder_name!r} ({self.dim}-d), "
                f"not {embedder.name!r} ({embedder.dim}-d)"
            )

    def _encode(self, rooms: list[np.ndarray], batch_size: int = 256) -> tuple[np.ndarray, np.ndarray]:
        """(R, D) normalised room embeddings and (R, 23) probabilities for non-empty rooms."""
        if self.variant == "averaged":
            emb = np.stack([r.mean(0) for r in rooms])
            emb /= np.maximum(np.linalg.norm(emb, axis=1, keepdims=True), 1e-12)
            return emb.astype(np.float32), softmax(emb @ self.phrase_embeddings.T / self.tau)
        forward = self.encoder if getattr(self.encoder, "runs_numpy", False) else self._torch_forward
        embs, probs = [], []
        for i in range(0, len(rooms), batch_size):
            e, p = forward(*pad_rooms(rooms[i : i + batch_size], self.dim))
            embs.append(e)
            if self.variant == "logits":
                probs.append(p)
            else:
                probs.append(softmax(e @ self.phrase_embeddings.T / self.tau))
        return np.concatenate(embs).astype(np.float32), np.concatenate(probs)

    def _torch_forward(self, x: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(unit e_CLS (B, D), softmax of the logits (B, 23) or None) of the torch encoder."""
        import torch

        with torch.no_grad():
            e, logits = self.encoder(torch.from_numpy(x), torch.from_numpy(valid))
            e = torch.nn.functional.normalize(e, dim=1).numpy()
            return e, (torch.softmax(logits, 1).numpy() if logits is not None else None)

    def label_rooms(
        self, object_embeddings: list[np.ndarray], *, areas_m2: list[float | None] | None = None
    ) -> LabelResult:
        """Label R rooms from their objects' embeddings.

        object_embeddings: R arrays float32 (k_i, D), D = ``self.dim`` (rows are re-normalised).
        areas_m2: optional R floor areas (m^2), used only for rooms with no objects.
        Raises ``InputError`` for a wrong dimension, NaN/inf or all-zero rows, naming the room.
        """
        rooms = validate_rooms(object_embeddings, self.dim, self.embedder_name)
        r = len(rooms)
        if areas_m2 is not None and len(areas_m2) != r:
            raise InputError(f"{len(areas_m2)} areas given for {r} rooms")
        notes = [""] * r
        pooled = []
        for i, a in enumerate(rooms):
            if len(a) > self.max_objects:
                notes[i] = f"{len(a)} objects pooled into {self.max_objects} (k-means)"
                a = pool_objects(a, self.max_objects)
            pooled.append(a)
        probs = np.zeros((r, len(ROOM_LABELS)), np.float64)
        emb = np.zeros((r, self.dim), np.float32)
        full = [i for i in range(r) if len(pooled[i])]
        if full:
            e, p = self._encode([pooled[i] for i in full])
            emb[full], probs[full] = e, p
        labels = [""] * r
        scores = np.zeros(r, np.float32)
        for i in range(r):
            if len(pooled[i]):
                c = int(np.argmax(probs[i]))
                labels[i], scores[i] = ROOM_LABELS[c], probs[i, c]
                continue
            area = None if areas_m2 is None else areas_m2[i]
            labels[i], scores[i], probs[i], notes[i] = empty_room_result(area, self.label_prior)
        return LabelResult(labels, scores, emb, probs.astype(np.float32), notes)

    def predict_rooms(self, rooms) -> LabelResult:
        """``label_rooms`` for ``questmaps.label.data.RoomObjects`` (areas used for empty rooms)."""
        return self.label_rooms([r.embeddings for r in rooms], areas_m2=[r.area_m2 for r in rooms])

    def state_dict(self) -> dict[str, torch.Tensor]:
        if getattr(self.encoder, "runs_numpy", False):
            raise CheckpointError("an ONNX labeler has no torch state dict (load the checkpoint with runtime torch)")
        import torch

        sd = {"phrase_embeddings": torch.from_numpy(self.phrase_embeddings),
              "label_prior": torch.from_numpy(self.label_prior)}
        if self.encoder is not None:
            sd |= {f"encoder.{k}": v for k, v in self.encoder.state_dict().items()}
        return sd

    def checkpoint_meta(self) -> dict:
        meta = dict(self.meta)
        meta |= {"variant": self.variant, "embedder": self.embedder_name, "dim": self.dim,
                 "phrase_wording": self.phrase_wording, "tau": self.tau, "max_objects": self.max_objects,
                 "pooling": "k-means into max_objects tokens"}
        if self.encoder is not None and hasattr(self.encoder, "cfg"):
            meta["encoder"] = self.encoder.cfg.to_dict()
        return meta

    @classmethod
    def from_checkpoint(cls, meta: dict, state_dict: dict[str, torch.Tensor]) -> RoomLabeler:
        from questmaps.label.model import EncoderConfig, RoomEncoder

        try:
            encoder = None
            if meta["variant"] != "averaged":
                encoder = RoomEncoder(EncoderConfig(**meta["encoder"]))
                enc_sd = {k[len("encoder."):]: v for k, v in state_dict.items() if k.startswith("encoder.")}
                encoder.load_state_dict(enc_sd)
            return cls(
                variant=meta["variant"], embedder_name=meta["embedder"], dim=int(meta["dim"]),
                phrase_embeddings=state_dict["phrase_embeddings"].numpy(),
                phrase_wording=meta["phrase_wording"], label_prior=state_dict["label_prior"].numpy(),
                tau=float(meta.get("tau", 0.5)), max_objects=int(meta.get("max_objects", 64)),
                encoder=encoder, meta=meta,
            )
        except (KeyError, TypeError, RuntimeError) as exc:
            raise CheckpointError(f"checkpoint does not fit a {meta.get('variant')} labeler ({str(exc)[:160]})") from None
