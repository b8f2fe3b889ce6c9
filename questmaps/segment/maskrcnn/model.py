"""Mask R-CNN builders for room / transition instance segmentation (paper, Method A.2, Training Details).

Two profiles, both torchvision ``MaskRCNN`` with 3 classes (0 background, 1 room, 2 transition):

* ``paper``: ResNet-50, layer outputs 1, 2, 3 and 4 through an FPN with exactly four output levels
  (no extra max-pool level), so the paper's four anchor sizes (32,), (64,), (128,), (256,) px with
  aspect ratios 0.5, 1.0, 2.0 map one-to-one onto the levels; MultiScaleRoIAlign box (7x7) and
  mask (14x14) poolers over those four levels; box NMS 0.5.
* ``compact``: a narrow ResNet-style backbone (BasicBlocks, GroupNorm), a 64-channel FPN and thin heads
  that train on two CPU cores in minutes (checkpoint ~ a few MB). Its anchors are smaller and more
  elongated than the paper's because doorways on a 256 px raster are only ~2-4 px thick and 10-20 px
  long: no paper anchor overlaps such a box with IoU above ~0.05.

No weights are ever downloaded (``weights=None`` everywhere). A user-supplied detector file
(``weights``) or backbone file (``backbone_weights``, e.g. a torchvision ResNet-50 state dict) is loaded
strictly; any key or shape mismatch raises :class:`~questmaps.errors.CheckpointError`.

Inputs are the raster channels already in [0, 1] (C = 3 for ``multi`` {D, O_ceiling, O_floor}, C = 1 for
``single`` D); the model normalises them with mean 0.5 / std 0.5 per channel, so unobserved cells
(and padding) map to -1. The internal transform never resizes: callers give square images of
``image_size`` px (see :mod:`questmaps.segment.maskrcnn.dataset`).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from torch import nn

import questmaps.segment.maskrcnn.vision  # noqa: F401  (before torchvision: see there)

# isort: split
from torchvision.models import resnet50
from torchvision.models._utils import IntermediateLayerGetter
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.models.resnet import BasicBlock
from torchvision.ops import FeaturePyramidNetwork, MultiScaleRoIAlign

from questmaps.errors import CheckpointError
from questmaps.segment.maskrcnn.spec import CLASSES, ROOM_CLASS, TRANSITION_CLASS  # noqa: F401  (re-exported)


@dataclass(frozen=True)
class ArchSpec:
    """Everything that defines a Mask R-CNN profile's architecture (stored in every checkpoint).

    backbone: ``resnet50`` (torchvision) or ``narrow_resnet`` (stage widths ``widths``, ``blocks``
        BasicBlocks per stage). norm: ``batch`` | ``frozen_batch`` | ``group`` (GroupNorm, 8 groups).
    returned_layers: backbone stages fed to the FPN (1 = stride 4 ... 4 = stride 32).
    anchor_sizes: one tuple of sizes (px) per FPN level; aspect_ratios (h / w) shared by all levels.
    box_head_dim: width of the TwoMLPHead; mask_head_layers: conv widths of the mask head.
    """

    backbone: str
    norm: str
    returned_layers: tuple[int, ...]
    fpn_channels: int
    anchor_sizes: tuple[tuple[int, ...], ...]
    aspect_ratios: tuple[float, ...]
    box_head_dim: int
    mask_head_layers: tuple[int, ...]
    mask_predictor_dim: int
    widths: tuple[int, ...] = (64, 128, 256, 512)
    blocks: tuple[int, ...] = (1, 1, 1, 1)
    rpn_pre_nms_top_n_train: int = 2000
    rpn_post_nms_top_n_train: int = 2000
    rpn_pre_nms_top_n_test: int = 1000
    rpn_post_nms_top_n_test: int = 1000
    rpn_batch_size_per_image: int = 256
    box_batch_size_per_image: int = 512
    box_nms_thresh: float = 0.5
    box_score_thresh: float = 0.05
    box_detections_per_img: int = 100
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ArchSpec:
        """Build from a plain dict (params.yaml / checkpoint meta); lists become tuples."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise CheckpointError(f"unknown architecture keys {sorted(unknown)} (known: {sorted(names)})")
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k == "anchor_sizes":
                v = tuple(tuple(int(s) for s in level) for level in v)
            elif isinstance(v, list):
                v = tuple(v)
            kw[k] = v
        return cls(**kw)

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: (list(map(list, v)) if k == "anchor_sizes" else list(v) if isinstance(v, tuple) else v)
                for k, v in d.items()}


PROFILES: dict[str, ArchSpec] = {
    "paper": ArchSpec(
        backbone="resnet50",
        norm="batch",
        returned_layers=(1, 2, 3, 4),
        fpn_channels=256,
        anchor_sizes=((32,), (64,), (128,), (256,)),
        aspect_ratios=(0.5, 1.0, 2.0),
        box_head_dim=1024,
        mask_head_layers=(256, 256, 256, 256),
        mask_predictor_dim=256,
        box_nms_thresh=0.5,
    ),
    "compact": ArchSpec(
        backbone="narrow_resnet",
        norm="group",
        returned_layers=(1, 2, 3, 4),
        fpn_channels=64,
        widths=(32, 48, 96, 128),
        blocks=(1, 1, 1, 1),
        anchor_sizes=((8, 16), (32, 48), (64, 96), (128, 224)),
        aspect_ratios=(0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0),
        box_head_dim=256,
        mask_head_layers=(64, 64),
        mask_predictor_dim=64,
        rpn_pre_nms_top_n_train=1000,
        rpn_post_nms_top_n_train=500,
        rpn_pre_nms_top_n_test=500,
        rpn_post_nms_top_n_test=300,
        rpn_batch_size_per_image=256,
        box_batch_size_per_image=128,
        box_nms_thresh=0.5,
    ),
}


def resolve_arch(profile: str, overrides: Mapping[str, Any] | None = None) -> ArchSpec:
    """The profile's :class:`ArchSpec` with ``overrides`` (e.g. from params.yaml) applied."""
    if profile not in PROFILES:
        raise CheckpointError(f"unknown segmenter profile {profile!r} (known: {sorted(PROFILES)})")
    base = PROFILES[profile]
    if not overrides:
        return base
    return ArchSpec.from_dict({**base.to_dict(), **dict(overrides)})


def _norm_layer(norm: str):
    from torchvision.ops import FrozenBatchNorm2d

    if norm == "batch":
        return nn.BatchNorm2d
    if norm == "frozen_batch":
        return FrozenBatchNorm2d
    if norm == "group":
        return lambda c: nn.GroupNorm(min(8, c), c)
    raise CheckpointError(f"unknown norm {norm!r} (batch|frozen_batch|group)")


class NarrowResNet(nn.Module):
    """A ResNet-18-style trunk with small, configurable widths (children in forward order).

    Input float (B, in_channels, H, W); ``layer1`` .. ``layer4`` output strides 4, 8, 16, 32 with
    ``widths[0..3]`` channels.
    """

    def __init__(self, *, in_channels: int, widths: tuple[int, ...], blocks: tuple[int, ...], norm_layer):
        super().__init__()
        stem = widths[0]
        self.conv1 = nn.Conv2d(in_channels, stem, 3, stride=2, padding=1, bias=False)
        self.bn1 = norm_layer(stem)
        self.relu = nn.ReLU(inplace=True)
        # Max-pooling keeps one-cell-thin walls that a strided convolution could skip over.
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        prev = stem
        for i, (w, n) in enumerate(zip(widths, blocks)):
            stride = 1 if i == 0 else 2
            layers = []
            for b in range(n):
                s = stride if b == 0 else 1
                down = None
                if s != 1 or prev != w:
                    down = nn.Sequential(nn.Conv2d(prev, w, 1, stride=s, bias=False), norm_layer(w))
                layers.append(BasicBlock(prev, w, stride=s, downsample=down, norm_layer=norm_layer))
                prev = w
            setattr(self, f"layer{i + 1}", nn.Sequential(*layers))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - used via IntermediateLayerGetter
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class FourLevelFPN(nn.Module):
    """Backbone trunk -> FPN with one output level per returned layer and no extra pooled level.

    torchvision's ``BackboneWithFPN`` always appends a max-pool level ("pool"); the paper's four
    anchor sizes need exactly the four levels of layers 1-4. Output: OrderedDict "0".."3" of float
    (B, out_channels, H / stride, W / stride).
    """

    def __init__(self, trunk: nn.Module, *, returned_layers: tuple[int, ...], in_channels_list: list[int],
                 out_channels: int):
        super().__init__()
        return_layers = {f"layer{k}": str(i) for i, k in enumerate(returned_layers)}
        self.body = IntermediateLayerGetter(trunk, return_layers=return_layers)
        self.fpn = FeaturePyramidNetwork(in_channels_list=in_channels_list, out_channels=out_channels,
                                         extra_blocks=None)
        self.out_channels = out_channels

    def forward(self, x: torch.Tensor) -> OrderedDict[str, torch.Tensor]:
        return self.fpn(self.body(x))


def _trunk(arch: ArchSpec, in_channels: int) -> tuple[nn.Module, list[int]]:
    norm_layer = _norm_layer(arch.norm)
    if arch.backbone == "resnet50":
        trunk = resnet50(weights=None, norm_layer=norm_layer)
        if in_channels != 3:
            trunk.conv1 = nn.Conv2d(in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
            nn.init.kaiming_normal_(trunk.conv1.weight, mode="fan_out", nonlinearity="relu")
        stage = [256, 512, 1024, 2048]
    elif arch.backbone == "narrow_resnet":
        if len(arch.widths) != 4 or len(arch.blocks) != 4:
            raise CheckpointError("narrow_resnet needs 4 widths and 4 block counts")
        trunk = NarrowResNet(in_channels=in_channels, widths=arch.widths, blocks=arch.blocks,
                             norm_layer=norm_layer)
        stage = list(arch.widths)
    else:
        raise CheckpointError(f"unknown backbone {arch.backbone!r} (resnet50|narrow_resnet)")
    return trunk, [stage[k - 1] for k in arch.returned_layers]


def build_maskrcnn(
    *,
    profile: str,
    in_channels: int,
    num_classes: int = len(CLASSES),
    weights: Path | None = None,
    backbone_weights: Path | None = None,
    image_size: int = 256,
    arch: Mapping[str, Any] | ArchSpec | None = None,
) -> MaskRCNN:
    """A torchvision Mask R-CNN for ``profile`` ("paper" | "compact") on ``in_channels`` inputs.

    in_channels: 3 for multi-channel {D, O_ceiling, O_floor}, 1 for single-channel D.
    weights: a detector state dict file (or one of our checkpoints) to load strictly.
    backbone_weights: a state dict file of the trunk alone (e.g. torchvision's ResNet-50 ImageNet
        file; its ``fc.*`` keys are ignored, and a 3-channel ``conv1`` is averaged for 1 channel).
    image_size: side (px) of the square inputs; the transform never rescales them.
    arch: overrides of the profile's :class:`ArchSpec` fields (or a whole ArchSpec).
    """
    spec = arch if isinstance(arch, ArchSpec) else resolve_arch(profile, arch)
    if in_channels not in (1, 3):
        raise CheckpointError(f"in_channels must be 1 (single) or 3 (multi), got {in_channels}")
    if len(spec.anchor_sizes) != len(spec.returned_layers):
        raise CheckpointError(
            f"{len(spec.anchor_sizes)} anchor size tuples for {len(spec.returned_layers)} FPN levels: "
            "give one tuple per level"
        )
    if len({len(s) for s in spec.anchor_sizes}) != 1:
        raise CheckpointError("every FPN level needs the same number of anchor sizes")
    trunk, in_list = _trunk(spec, in_channels)
    if backbone_weights is not None:
        _load_backbone(trunk, Path(backbone_weights), in_channels)
    backbone = FourLevelFPN(trunk, returned_layers=spec.returned_layers, in_channels_list=in_list,
                            out_channels=spec.fpn_channels)
    levels = [str(i) for i in range(len(spec.returned_layers))]
    anchors = AnchorGenerator(sizes=spec.anchor_sizes,
                              aspect_ratios=(tuple(spec.aspect_ratios),) * len(spec.anchor_sizes))
    box_pool = MultiScaleRoIAlign(featmap_names=levels, output_size=7, sampling_ratio=2)
    mask_pool = MultiScaleRoIAlign(featmap_names=levels, output_size=14, sampling_ratio=2)
    c = spec.fpn_channels
    model = MaskRCNN(
        backbone,
        num_classes=None,
        min_size=image_size,
        max_size=image_size,
        image_mean=[0.5] * in_channels,
        image_std=[0.5] * in_channels,
        rpn_anchor_generator=anchors,
        rpn_pre_nms_top_n_train=spec.rpn_pre_nms_top_n_train,
        rpn_post_nms_top_n_train=spec.rpn_post_nms_top_n_train,
        rpn_pre_nms_top_n_test=spec.rpn_pre_nms_top_n_test,
        rpn_post_nms_top_n_test=spec.rpn_post_nms_top_n_test,
        rpn_batch_size_per_image=spec.rpn_batch_size_per_image,
        box_roi_pool=box_pool,
        box_head=TwoMLPHead(c * 7 * 7, spec.box_head_dim),
        box_predictor=FastRCNNPredictor(spec.box_head_dim, num_classes),
        box_batch_size_per_image=spec.box_batch_size_per_image,
        box_nms_thresh=spec.box_nms_thresh,
        box_score_thresh=spec.box_score_thresh,
        box_detections_per_img=spec.box_detections_per_img,
        mask_roi_pool=mask_pool,
        mask_head=MaskRCNNHeads(c, list(spec.mask_head_layers), 1),
        mask_predictor=MaskRCNNPredictor(spec.mask_head_layers[-1], spec.mask_predictor_dim, num_classes),
    )
    if weights is not None:
        load_state_dict_strict(model, read_state_dict(Path(weights)), Path(weights))
    return model


def read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """A state dict from ``path``: a bare state dict or one of our checkpoints ({"state_dict", "meta"})."""
    if not path.is_file():
        raise CheckpointError("weights file not found", path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for corrupt / foreign files
        raise CheckpointError(f"not a readable torch weights file ({exc.__class__.__name__})", path) from None
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError("file holds no state dict of tensors", path)
    return obj


def load_state_dict_strict(module: nn.Module, state: Mapping[str, torch.Tensor], path: Path) -> None:
    """Load ``state`` into ``module``; any missing / unexpected key or shape mismatch -> CheckpointError."""
    own = module.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    shapes = [f"{k} {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in own.items()
              if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if missing or unexpected or shapes:
        parts = []
        if shapes:
            parts.append(f"{len(shapes)} shape mismatches (e.g. {shapes[0]})")
        if missing:
            parts.append(f"{len(missing)} missing keys (e.g. {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected keys (e.g. {unexpected[0]})")
        raise CheckpointError(
            "weights do not fit this architecture: " + "; ".join(parts)
            + " (was it trained with another profile or channel mode?)", path)
    module.load_state_dict(state, strict=True)


def _load_backbone(trunk: nn.Module, path: Path, in_channels: int) -> None:
    state = {k: v for k, v in read_state_dict(path).items() if not k.startswith("fc.")}
    w = state.get("conv1.weight")
    own = trunk.state_dict()
    if (w is not None and "conv1.weight" in own and w.shape[1] == 3 and in_channels == 1
            and own["conv1.weight"].shape[1] == 1):
        # An RGB stem on a one-channel input: the mean filter responds like it did to grey images.
        state["conv1.weight"] = w.mean(dim=1, keepdim=True)
    # BatchNorm's counter is absent from FrozenBatchNorm / older files; it carries no learned value.
    for k in own:
        if k.endswith("num_batches_tracked") and k not in state:
            state[k] = own[k]
    load_state_dict_strict(trunk, state, path)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())

