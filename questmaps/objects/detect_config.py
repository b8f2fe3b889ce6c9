"""``build_detectors``: the config's ``detections`` section (``questmaps.config.DetectConfig``:
which mask generator and feature extractor make the per-frame detections, their options, the
ConceptGraphs mask filters) -> the two objects ``detect_frame`` takes."""

from __future__ import annotations

from questmaps.config import (  # noqa: F401 - re-exported under their historical module
    CaptionOptions,
    ClipOptions,
    DetectConfig,
    ProvidedMaskOptions,
    RenderMaskOptions,
    SamOptions,
)


def build_detectors(config: DetectConfig, *, categories: dict[int, str] | None = None,
                    embedder=None, runtime: str = "auto"):
    """(mask generator, feature extractor) of ``config``; ``categories`` (instance id ->
    category), ``embedder`` and ``runtime`` (where the sentence encoder runs when no embedder is
    given) go to the ``caption`` extractor; the ``clip`` extractor's vocabulary is the object
    classes and ``config.background``."""
    from questmaps.objects.features import build_feature_extractor
    from questmaps.objects.masks import build_mask_generator

    masks = build_mask_generator(config.masks, **config.mask_kwargs())
    fkw = config.feature_kwargs()
    if config.features == "caption":
        fkw |= {"categories": categories or {}, "embedder": embedder, "runtime": runtime}
    elif config.features == "clip":  # background words among the captions, so their masks drop
        from questmaps.synth.priors import object_classes

        fkw["vocabulary"] = tuple(object_classes()) + tuple(w for w in config.background
                                                            if w not in object_classes())
    return masks, build_feature_extractor(config.features, **fkw)
