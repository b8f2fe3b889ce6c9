"""The ``detections:`` section of params.yaml: which mask generator and feature extractor make the
per-frame detections, their options, and the mask filters (ConceptGraphs' defaults).

The generators' and extractors' keyword defaults are these fields; ``build_detectors`` turns a
loaded config into the two objects ``detect_frame`` takes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class RenderMaskOptions:
    """Faults of the ``render`` masks (rates per mask; see ``RenderMaskGenerator``)."""

    seed: int = 0
    miss_small_rate: float = 0.3
    small_px: int = 300
    partial_rate: float = 0.1
    partial_keep: tuple[float, float] = (0.4, 0.8)
    split_rate: float = 0.08
    merge_rate: float = 0.05


@dataclass(frozen=True)
class ProvidedMaskOptions:
    """``provided`` masks: a folder of ``<frame id>.png`` instance images (None: the frames' own)."""

    folder: str | None = None


@dataclass(frozen=True)
class SamOptions:
    """``sam`` masks: the user's checkpoint file and the automatic mask generator's settings."""

    checkpoint: str | None = None
    model_type: str = "vit_h"
    device: str = "cpu"
    points_per_side: int = 32
    pred_iou_thresh: float = 0.88
    stability_score_thresh: float = 0.95


@dataclass(frozen=True)
class CaptionOptions:
    """``caption`` features: the tagger confusion of the captions and its seed."""

    seed: int = 0
    wrong_rate: float = 0.07
    near_miss_rate: float = 0.15
    attribute_rate: float = 0.35


@dataclass(frozen=True)
class ClipOptions:
    """``clip`` features: open_clip model, the user's weights file, crop padding (px)."""

    weights: str | None = None
    model_name: str = "ViT-H-14"
    pad_px: int = 20


@dataclass(frozen=True)
class DetectConfig:
    """masks: ``render`` | ``provided`` | ``sam``; features: ``caption`` | ``clip``.

    min_mask_px: masks under this many pixels are dropped (also masks with fewer valid-depth
    pixels); max_box_frac: masks whose box covers more of the image are dropped (background);
    min_confidence: masks the generator scores lower are dropped.
    """

    masks: str = "render"
    features: str = "caption"
    min_mask_px: int = 25
    max_box_frac: float = 0.5
    min_confidence: float = 0.25
    render: RenderMaskOptions = field(default_factory=RenderMaskOptions)
    provided: ProvidedMaskOptions = field(default_factory=ProvidedMaskOptions)
    sam: SamOptions = field(default_factory=SamOptions)
    caption: CaptionOptions = field(default_factory=CaptionOptions)
    clip: ClipOptions = field(default_factory=ClipOptions)

    def mask_kwargs(self) -> dict:
        """Keyword arguments of ``build_mask_generator(self.masks, ...)``."""
        return asdict(getattr(self, self.masks)) if self.masks in ("render", "provided", "sam") \
            else {}

    def feature_kwargs(self) -> dict:
        """Keyword arguments of ``build_feature_extractor(self.features, ...)``."""
        return asdict(getattr(self, self.features)) if self.features in ("caption", "clip") \
            else {}


def build_detectors(config: DetectConfig, *, categories: dict[int, str] | None = None,
                    embedder=None):
    """(mask generator, feature extractor) of ``config``; ``categories`` (instance id ->
    category) and ``embedder`` go to the ``caption`` extractor."""
    from questmaps.objects.features import build_feature_extractor
    from questmaps.objects.masks import build_mask_generator

    masks = build_mask_generator(config.masks, **config.mask_kwargs())
    fkw = config.feature_kwargs()
    if config.features == "caption":
        fkw |= {"categories": categories or {}, "embedder": embedder}
    return masks, build_feature_extractor(config.features, **fkw)
