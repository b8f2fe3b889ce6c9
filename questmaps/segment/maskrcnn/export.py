"""A segmenter checkpoint -> one ONNX file that ONNX Runtime runs without torch.

The graph is what ``TorchNetwork.run`` does for one window: the model's transform (normalise),
backbone, RPN and box/mask heads, with torchvision's own NMS and RoIAlign, ending at the boxes
(model px), labels, scores and the 28 x 28 mask probabilities (pasting at raster resolution stays
in numpy, ``predict.paste_window``). Input ``image``: float32 (C, S, S) with S the checkpoint's
``image_size`` (the plan pads every window to that size); input ``score_thresh``: float32 scalar,
the box head's score threshold (scores above it are kept), so a caller's threshold drops
detections before the mask head as under torch. The checkpoint's meta and the model's own score
floor are stored in the file's metadata (``questmaps_meta``, ``score_floor``).

Exported with torch's TorchScript-based ONNX exporter (``dynamo=False``), opset
``questmaps.runtime.OPSET``; ``tests/test_onnx_runtime.py`` checks the detections against torch.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import torch

from questmaps.runtime import OPSET
from questmaps.segment.maskrcnn.checkpoint import model_from_checkpoint, set_proposals
from questmaps.segment.maskrcnn.model import MaskRCNN


class _Window(torch.nn.Module):
    """One window through the eval-mode network, the score threshold as an input."""

    def __init__(self, model: MaskRCNN) -> None:
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor, score_thresh: torch.Tensor):
        m = self.model
        m.roi_heads.score_thresh = score_thresh  # compared as ``scores > score_thresh``: traced
        batch, _ = m.transform([image])
        feats = m.backbone(batch.tensors)
        proposals, _ = m.rpn(batch, feats)
        dets, _ = m.roi_heads(feats, proposals, batch.image_sizes)
        d = dets[0]
        return d["boxes"], d["labels"], d["scores"], d["masks"]


def export_onnx(checkpoint: Path, out: Path, *, proposals: tuple[int, int] | None = None) -> Path:
    """Write the ONNX graph of segmenter checkpoint ``checkpoint`` to ``out`` (see the module doc).

    proposals: region proposals kept before and after the RPN's NMS (None: the checkpoint's).
    Raises CheckpointError (via ``model_from_checkpoint``) for a missing, corrupt or foreign file.
    """
    import onnx

    model, meta = model_from_checkpoint(Path(checkpoint))
    set_proposals(model, proposals)
    model.eval()
    floor = float(model.roi_heads.score_thresh)
    size, channels = int(meta["image_size"]), int(meta["in_channels"])
    # Any image traces the same graph; this one has structure, so every head runs while tracing.
    gen = torch.Generator().manual_seed(0)
    image = (torch.rand(channels, size, size, generator=gen) > 0.7).float()
    wrapper = _Window(model).eval()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the exporter's tracer and deprecation warnings
        torch.onnx.export(wrapper, (image, torch.tensor(floor, dtype=torch.float32)), str(out),
                          opset_version=OPSET, dynamo=False, input_names=["image", "score_thresh"],
                          output_names=["boxes", "labels", "scores", "masks"],
                          dynamic_axes={"boxes": {0: "n"}, "labels": {0: "n"}, "scores": {0: "n"},
                                        "masks": {0: "n"}})
    model.roi_heads.score_thresh = floor
    proto = onnx.load(str(out))
    for key, value in (("questmaps_meta", json.dumps(meta, default=str)), ("score_floor", repr(floor))):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(proto, str(out))
    return Path(out)
