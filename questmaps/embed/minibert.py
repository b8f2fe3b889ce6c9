"""A small BERT encoder in plain torch, for the bundled sentence encoder (all-MiniLM-L6-v2).

It computes what ``transformers.BertModel`` computes for ``last_hidden_state`` (absolute
positions, post-LayerNorm layers, the attention mask applied to the keys), reading the same
``config.json`` and state-dict keys, without importing ``transformers``: that import costs
~8 s of every ``questmaps map``/``query`` start on a small machine. The pooler is not built
(mean pooling does not use it). ``load_bert`` checks the weights file names exactly the
parameters the config asks for.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from questmaps.errors import CheckpointError

# keys of a BertModel state dict that an encoder without a pooler does not use
_UNUSED_KEYS = ("embeddings.position_ids", "pooler.dense.weight", "pooler.dense.bias")


def _gelu_tanh(x: torch.Tensor) -> torch.Tensor:
    return F.gelu(x, approximate="tanh")


_ACTIVATIONS = {
    "gelu": F.gelu,  # exact (erf), as transformers' "gelu"
    "gelu_new": _gelu_tanh,
    "gelu_pytorch_tanh": _gelu_tanh,
    "relu": F.relu,
}


@dataclass(frozen=True)
class BertConfig:
    """The fields of a BERT ``config.json`` that the encoder needs."""

    vocab_size: int
    hidden_size: int
    num_hidden_layers: int
    num_attention_heads: int
    intermediate_size: int
    max_position_embeddings: int
    type_vocab_size: int
    layer_norm_eps: float
    hidden_act: str
    pad_token_id: int = 0

    @classmethod
    def from_file(cls, path: Path) -> BertConfig:
        path = Path(path)
        try:
            raw = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"cannot read the BERT config ({type(exc).__name__})", path) from None
        if raw.get("model_type", "bert") != "bert":
            raise CheckpointError(f"not a BERT config (model_type {raw.get('model_type')!r})", path)
        if raw.get("position_embedding_type", "absolute") != "absolute":
            raise CheckpointError(
                f"unsupported position_embedding_type {raw['position_embedding_type']!r}", path)
        act = raw.get("hidden_act", "gelu")
        if act not in _ACTIVATIONS:
            raise CheckpointError(f"unsupported hidden_act {act!r}", path)
        try:
            cfg = cls(
                vocab_size=int(raw["vocab_size"]),
                hidden_size=int(raw["hidden_size"]),
                num_hidden_layers=int(raw["num_hidden_layers"]),
                num_attention_heads=int(raw["num_attention_heads"]),
                intermediate_size=int(raw["intermediate_size"]),
                max_position_embeddings=int(raw["max_position_embeddings"]),
                type_vocab_size=int(raw.get("type_vocab_size", 2)),
                layer_norm_eps=float(raw.get("layer_norm_eps", 1e-12)),
                hidden_act=act,
                pad_token_id=int(raw.get("pad_token_id") or 0),
            )
        except KeyError as exc:
            raise CheckpointError(f"the BERT config has no {exc.args[0]!r}", path) from None
        if cfg.hidden_size % cfg.num_attention_heads:
            raise CheckpointError("hidden_size is not a multiple of num_attention_heads", path)
        return cfg


# The layers hold uninitialised tensors (``torch.empty``) until ``load_bert`` assigns the file's:
# no random init to throw away, and no meta-device construction (which imports torch._dynamo,
# ~2 s).


def _empty(*shape: int) -> nn.Parameter:
    return nn.Parameter(torch.empty(*shape), requires_grad=False)


class _Linear(nn.Module):
    def __init__(self, d_in: int, d_out: int) -> None:
        super().__init__()
        self.weight = _empty(d_out, d_in)
        self.bias = _empty(d_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(x, self.weight, self.bias)


class _LayerNorm(nn.Module):
    def __init__(self, d: int, eps: float) -> None:
        super().__init__()
        self.weight = _empty(d)
        self.bias = _empty(d)
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.layer_norm(x, self.weight.shape, self.weight, self.bias, self.eps)


class _Embedding(nn.Module):
    def __init__(self, n: int, d: int) -> None:
        super().__init__()
        self.weight = _empty(n, d)

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        return F.embedding(ids, self.weight)


class _Embeddings(nn.Module):
    def __init__(self, cfg: BertConfig) -> None:
        super().__init__()
        self.word_embeddings = _Embedding(cfg.vocab_size, cfg.hidden_size)
        self.position_embeddings = _Embedding(cfg.max_position_embeddings, cfg.hidden_size)
        self.token_type_embeddings = _Embedding(cfg.type_vocab_size, cfg.hidden_size)
        self.LayerNorm = _LayerNorm(cfg.hidden_size, cfg.layer_norm_eps)

    def forward(self, input_ids: torch.Tensor, token_type_ids: torch.Tensor) -> torch.Tensor:
        positions = torch.arange(input_ids.shape[1], device=input_ids.device)
        x = self.word_embeddings(input_ids) + self.token_type_embeddings(token_type_ids)
        x = x + self.position_embeddings(positions)[None]
        return self.LayerNorm(x)


class _SelfAttention(nn.Module):
    def __init__(self, cfg: BertConfig) -> None:
        super().__init__()
        self.heads = cfg.num_attention_heads
        self.scale = 1.0 / math.sqrt(cfg.hidden_size // cfg.num_attention_heads)
        self.query = _Linear(cfg.hidden_size, cfg.hidden_size)
        self.key = _Linear(cfg.hidden_size, cfg.hidden_size)
        self.value = _Linear(cfg.hidden_size, cfg.hidden_size)

    def forward(self, x: torch.Tensor, keep: torch.Tensor | None) -> torch.Tensor:
        n, t, d = x.shape
        h = self.heads

        def split(y: torch.Tensor) -> torch.Tensor:  # (n, t, d) -> (n, h, t, d / h)
            return y.view(n, t, h, d // h).transpose(1, 2)

        q, k, v = split(self.query(x)), split(self.key(x)), split(self.value(x))
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=keep, scale=self.scale)
        return out.transpose(1, 2).reshape(n, t, d)


class _DenseNorm(nn.Module):
    """dense -> residual add -> LayerNorm (BERT's ``*.output`` blocks)."""

    def __init__(self, d_in: int, d_out: int, eps: float) -> None:
        super().__init__()
        self.dense = _Linear(d_in, d_out)
        self.LayerNorm = _LayerNorm(d_out, eps)

    def forward(self, x: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
        return self.LayerNorm(self.dense(x) + residual)


class _Attention(nn.Module):
    def __init__(self, cfg: BertConfig) -> None:
        super().__init__()
        self.self = _SelfAttention(cfg)
        self.output = _DenseNorm(cfg.hidden_size, cfg.hidden_size, cfg.layer_norm_eps)

    def forward(self, x: torch.Tensor, keep: torch.Tensor | None) -> torch.Tensor:
        return self.output(self.self(x, keep), x)


class _Intermediate(nn.Module):
    def __init__(self, cfg: BertConfig) -> None:
        super().__init__()
        self.dense = _Linear(cfg.hidden_size, cfg.intermediate_size)
        self.act = _ACTIVATIONS[cfg.hidden_act]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.dense(x))


class _Layer(nn.Module):
    def __init__(self, cfg: BertConfig) -> None:
        super().__init__()
        self.attention = _Attention(cfg)
        self.intermediate = _Intermediate(cfg)
        self.output = _DenseNorm(cfg.intermediate_size, cfg.hidden_size, cfg.layer_norm_eps)

    def forward(self, x: torch.Tensor, keep: torch.Tensor | None) -> torch.Tensor:
        x = self.attention(x, keep)
        return self.output(self.intermediate(x), x)


class _Encoder(nn.Module):
    def __init__(self, cfg: BertConfig) -> None:
        super().__init__()
        self.layer = nn.ModuleList(_Layer(cfg) for _ in range(cfg.num_hidden_layers))


class MiniBert(nn.Module):
    """BERT without the pooler: token ids -> last hidden states (n, t, hidden_size).

    Module names follow ``transformers.BertModel``, so its state dict loads as is.
    """

    def __init__(self, cfg: BertConfig) -> None:
        super().__init__()
        self.config = cfg
        self.embeddings = _Embeddings(cfg)
        self.encoder = _Encoder(cfg)

    def forward(
        self, input_ids: torch.Tensor, attention_mask: torch.Tensor | None = None,
        token_type_ids: torch.Tensor | None = None,
    ) -> torch.Tensor:
        if token_type_ids is None:
            token_type_ids = torch.zeros_like(input_ids)
        x = self.embeddings(input_ids, token_type_ids)
        keep = None
        if attention_mask is not None and not bool(attention_mask.all()):
            # (n, 1, 1, t): every query attends to the batch item's real tokens only
            keep = attention_mask.bool()[:, None, None, :]
        for layer in self.encoder.layer:
            x = layer(x, keep)
        return x


def _read_state_dict(folder: Path) -> dict[str, torch.Tensor]:
    st, pt = folder / "model.safetensors", folder / "pytorch_model.bin"
    try:
        if st.is_file():
            from safetensors.torch import load_file

            return load_file(str(st), device="cpu")
        if pt.is_file():
            return torch.load(pt, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - safetensors / torch raise many types for a bad file
        raise CheckpointError(
            f"cannot read the BERT weights ({type(exc).__name__}: {str(exc)[:200]})",
            st if st.is_file() else pt) from None
    raise CheckpointError("no model.safetensors or pytorch_model.bin", folder)


def load_bert(folder: Path) -> MiniBert:
    """The BERT encoder of a Hugging Face model folder (``config.json`` + weights), in eval mode.

    Raises ``CheckpointError`` when a weight the config asks for is missing, a key is not one of
    BERT's, or a shape does not fit the config.
    """
    folder = Path(folder)
    cfg = BertConfig.from_file(folder / "config.json")
    state = _read_state_dict(folder)
    for k in _UNUSED_KEYS:
        state.pop(k, None)
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    model = MiniBert(cfg)
    want = set(model.state_dict())
    missing, unexpected = sorted(want - set(state)), sorted(set(state) - want)
    if missing or unexpected:
        parts = [f"missing {len(missing)} key(s), e.g. {missing[0]!r}"] if missing else []
        parts += [f"unexpected {len(unexpected)} key(s), e.g. {unexpected[0]!r}"] if unexpected else []
        raise CheckpointError("the BERT weights do not fit the config: " + "; ".join(parts), folder)
    try:
        model.load_state_dict(state, strict=True, assign=True)
    except RuntimeError as exc:
        first = next((ln.strip() for ln in str(exc).splitlines()[1:] if ln.strip()), str(exc))
        raise CheckpointError(f"the BERT weights do not fit the config: {first[:200]}", folder) from None
    return model.eval()


class SentenceEncoder(nn.Module):
    """``bert`` -> mean over the attention mask -> L2 norm: the sentence-transformers pipeline of
    a mean-pooled, normalised encoder as one module, for the ONNX export (inputs int64 (n, t);
    the mask is always applied, so a traced graph has no batch-dependent branch)."""

    def __init__(self, bert: MiniBert) -> None:
        super().__init__()
        self.bert = bert

    def forward(
        self, input_ids: torch.Tensor, token_type_ids: torch.Tensor, attention_mask: torch.Tensor,
    ) -> torch.Tensor:
        x = self.bert.embeddings(input_ids, token_type_ids)
        keep = attention_mask.bool()[:, None, None, :]
        for layer in self.bert.encoder.layer:
            x = layer(x, keep)
        mask = attention_mask.unsqueeze(-1).to(x.dtype)
        mean = (x * mask).sum(1) / mask.sum(1).clamp(min=1e-9)
        return F.normalize(mean, dim=1)


def export_sentence_encoder(folder: Path, out: Path, *, opset: int) -> None:
    """Write the mean-pooled, normalised sentence encoder of ``folder`` as an ONNX graph: inputs
    input_ids, token_type_ids, attention_mask int64 (batch, seq); output embedding float32
    (batch, hidden_size)."""
    model = SentenceEncoder(load_bert(folder)).eval()
    ids = torch.tensor([[101, 2023, 2003, 102], [101, 7592, 102, 0]], dtype=torch.long)
    args = (ids, torch.zeros_like(ids), (ids != 0).long())
    axes = {0: "batch", 1: "seq"}
    with torch.no_grad():
        torch.onnx.export(
            model, args, str(out), opset_version=opset, dynamo=False,
            input_names=["input_ids", "token_type_ids", "attention_mask"], output_names=["embedding"],
            dynamic_axes={"input_ids": axes, "token_type_ids": axes, "attention_mask": axes,
                          "embedding": {0: "batch"}},
        )
