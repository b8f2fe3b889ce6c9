"""The map's RoomLabeler on ONNX Runtime: no torch import once the checkpoint is exported.

``load_onnx_labeler(path)`` exports the checkpoint's room encoder once (``questmaps.runtime.
cached_export``, keyed on the checkpoint's bytes; that run imports torch) to a graph

* inputs ``x`` float32 (batch, objects, D) and ``valid`` bool (batch, objects), as
  ``pooling.pad_rooms`` makes them;
* outputs ``embedding`` float32 (batch, D), the L2-normalised e_CLS, and, for the ``logits``
  variant, ``probs`` float32 (batch, 23), the softmax of the head's logits.

Everything else the labeler needs (the checkpoint meta, the room-phrase embeddings, the label
prior) is stored in the same ONNX file's metadata, so later runs read only that file. The
``averaged`` variant has no encoder; its file holds a masked-mean graph and the metadata.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from questmaps import runtime as rt
from questmaps.errors import CheckpointError
from questmaps.label.checkpoint import check_embedder
from questmaps.label.labeler import RoomLabeler

#: Bumped whenever the exported graph or its metadata change (older cache entries are not reused).
EXPORT_VARIANT = "room-encoder-1"
_META, _PHRASES, _PRIOR = "questmaps.meta", "questmaps.phrase_embeddings", "questmaps.label_prior"


class OnnxRoomEncoder:
    """The exported room encoder: ``(x, valid) -> (unit e_CLS (B, D), probs (B, 23) or None)``."""

    runs_numpy = True

    def __init__(self, session, *, logits: bool) -> None:
        self.session = session
        self.logits = logits

    def __call__(self, x: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        out = self.session.run(None, {"x": np.ascontiguousarray(x, np.float32),
                                      "valid": np.ascontiguousarray(valid, bool)})
        return out[0], (out[1] if self.logits else None)


def _pack(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    return json.dumps({"dtype": a.dtype.str, "shape": list(a.shape),
                       "data": base64.b64encode(a.tobytes()).decode("ascii")})


def _unpack(s: str) -> np.ndarray:
    d = json.loads(s)
    return np.frombuffer(base64.b64decode(d["data"]), np.dtype(d["dtype"])).reshape(d["shape"]).copy()


def export_labeler(checkpoint: Path, out: Path) -> None:
    """Write the ONNX file of a RoomLabeler checkpoint (see the module docstring); imports torch."""
    import onnx
    import torch
    from torch import nn

    from questmaps.label.registry import load_labeler

    lab = load_labeler(checkpoint)

    class Graph(nn.Module):
        """RoomEncoder.forward written out op by op (the same weights): nn.MultiheadAttention's own
        forward traces with the export's object count baked into its reshapes."""

        def __init__(self, encoder) -> None:
            super().__init__()
            self.encoder = encoder
            for layer in encoder.encoder.layers if encoder is not None else ():
                if not layer.norm_first or layer.self_attn.in_proj_weight is None:
                    raise CheckpointError("the room encoder's layers are not the exportable kind", checkpoint)

        def forward(self, x: torch.Tensor, valid: torch.Tensor):
            if self.encoder is None:  # averaged: the normalised mean of the real objects
                m = valid.unsqueeze(-1).to(x.dtype)
                return nn.functional.normalize((x * m).sum(1) / m.sum(1).clamp(min=1.0), dim=1)
            enc, b = self.encoder, x.shape[0]
            h = torch.cat([enc.cls.expand(b, 1, -1), x], dim=1)
            keep = torch.cat([torch.ones_like(valid[:, :1]), valid], dim=1)[:, None, None, :]
            for layer in enc.encoder.layers:
                h = h + _attention(layer.self_attn, layer.norm1(h), keep)
                h = h + layer.linear2(layer.activation(layer.linear1(layer.norm2(h))))
            if enc.encoder.norm is not None:
                h = enc.encoder.norm(h)
            e = enc.proj(enc.norm(h[:, 0]))
            e_unit = nn.functional.normalize(e, dim=1)
            return e_unit if enc.head is None else (e_unit, torch.softmax(enc.head(e), 1))

    def _attention(mha, h: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        b, d, heads = h.shape[0], mha.embed_dim, mha.num_heads
        q, k, v = nn.functional.linear(h, mha.in_proj_weight, mha.in_proj_bias).chunk(3, dim=-1)

        def split(y: torch.Tensor) -> torch.Tensor:  # (b, t, d) -> (b, heads, t, d / heads)
            return y.reshape(b, -1, heads, d // heads).transpose(1, 2)

        out = nn.functional.scaled_dot_product_attention(split(q), split(k), split(v), attn_mask=keep)
        return mha.out_proj(out.transpose(1, 2).reshape(b, -1, d))

    logits = lab.variant == "logits"
    graph = Graph(lab.encoder).eval()
    g = torch.Generator().manual_seed(0)
    x = nn.functional.normalize(torch.randn(2, 3, lab.dim, generator=g), dim=-1)
    valid = torch.tensor([[True, True, True], [True, False, False]])
    names = ["embedding", "probs"] if logits else ["embedding"]
    axes = {"x": {0: "batch", 1: "objects"}, "valid": {0: "batch", 1: "objects"}}
    axes |= {n: {0: "batch"} for n in names}
    with torch.no_grad():
        torch.onnx.export(graph, (x, valid), str(out), opset_version=rt.OPSET, dynamo=False,
                          input_names=["x", "valid"], output_names=names, dynamic_axes=axes)
    model = onnx.load(str(out))
    meta = lab.checkpoint_meta()
    for key, value in {_META: json.dumps(meta, sort_keys=True), _PHRASES: _pack(lab.phrase_embeddings),
                       _PRIOR: _pack(lab.label_prior)}.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(out))


def load_onnx_labeler(path: str | Path, *, embedder_name: str | None = None, dim: int | None = None) -> RoomLabeler:
    """``registry.load_labeler`` on ONNX Runtime: the same RoomLabeler (labels, scores and
    embeddings as the torch one's within float error), its encoder an ``OnnxRoomEncoder``.

    ``CheckpointError`` as ``load_labeler`` (missing, foreign or baseline checkpoint, another
    embedder / dimension), and for an unreadable or incomplete file in the ONNX cache.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError("labeler checkpoint not found", path)
    onnx_path = rt.cached_export("labeler", path, lambda out: export_labeler(path, out), variant=EXPORT_VARIANT)
    session = rt.session(onnx_path)
    props = session.get_modelmeta().custom_metadata_map
    try:
        meta = json.loads(props[_META])
        phrases, prior = _unpack(props[_PHRASES]), _unpack(props[_PRIOR])
    except (KeyError, TypeError, ValueError):
        raise CheckpointError("the ONNX file lacks the labeler's metadata; delete it to export again",
                              onnx_path) from None
    check_embedder(meta, embedder_name=embedder_name, dim=dim, path=path)
    variant = meta.get("variant")
    encoder = None if variant == "averaged" else OnnxRoomEncoder(session, logits=variant == "logits")
    try:
        return RoomLabeler(
            variant=variant, embedder_name=meta["embedder"], dim=int(meta["dim"]), phrase_embeddings=phrases,
            phrase_wording=meta["phrase_wording"], label_prior=prior, tau=float(meta.get("tau", 0.5)),
            max_objects=int(meta.get("max_objects", 64)), encoder=encoder, meta=meta,
        )
    except (KeyError, TypeError) as exc:
        raise CheckpointError(f"the ONNX file's labeler meta is incomplete ({str(exc)[:160]})", onnx_path) from None
