"""The one place segmenters are built: ``build_segmenter(config, ...)``.

The map (``questmaps map``, ``map_scene``), the evaluation (``questmaps evaluate-segmenter`` and
the DVC ``evaluate_*`` stages), the demo, the notebook and the benchmarks all call it, so the same
config builds the same system everywhere. Segmenters by name:

- ``maskrcnn``: the checkpoint (default ``models/segmenter-<profile>-<mode>.pt``), wrapped in
  test-time augmentation when ``segmenter.tta.enabled`` and turned onto the walls' axes when
  ``segmenter.align.enabled`` (``tta=`` / ``align=`` override those two switches), its corridor
  pieces joined (and the corridors no room claims filled in, ``segmenter.corridors.fill``) when
  ``segmenter.corridors.enabled``, its doorways confirmed / added from wall
  gaps when ``segmenter.doorways.enabled``;
- ``hybrid``: the same with geometric fill-in (``segmenter.hybrid``);
- ``geometric``: training-free (``segmenter.geometric``);
- ``gt``: a scene's ground-truth rooms (needs ``scene=``).

Every segmenter describes itself (``describe()``), e.g. ``maskrcnn (segmenter-compact-multi.pt,
test-time augmentation x4, turned onto the walls' axes)``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from questmaps.config import MAP_SEGMENTERS, Config, checkpoint_path
from questmaps.errors import CheckpointError, InputError
from questmaps.scene import Scene
from questmaps.segment.types import Segmenter

SEGMENTERS = MAP_SEGMENTERS


def default_segmenter_checkpoint(config: Config, *, mode: str | None = None) -> Path:
    """``models/segmenter-<profile>-<mode>.pt`` for the config's profile (and mode)."""
    seg = config.segmenter
    return checkpoint_path(f"segmenter-{seg.profile}-{mode or seg.mode}.pt")


def build_segmenter(
    config: Config,
    *,
    name: str | None = None,
    checkpoint: str | Path | None = None,
    scene: Scene | None = None,
    score_threshold: float | None = None,
    tta: bool | None = None,
    align: bool | None = None,
    doorways: bool | None = None,
    corridors: bool | None = None,
    doorway_network: bool | None = None,
) -> Segmenter:
    """The segmenter ``name`` (default ``config.map.segmenter``) as ``config`` sets it up.

    checkpoint: a Mask R-CNN checkpoint (maskrcnn, hybrid); default from the config.
    score_threshold: the Mask R-CNN's kept-detection floor (default ``segmenter.score_threshold``;
        evaluations pass a low floor so AP ranks every detection).
    tta, align, doorways, corridors: force test-time augmentation / alignment / doorways from wall
        gaps / joining corridor pieces on or off (default: the config's).
    doorway_network: force the second, native-resolution doorway network on or off (default: the
        config's, when its checkpoint file exists; forced on, a missing file is an error).
    Raises InputError (unknown name, gt without GT rooms) or CheckpointError (missing file).
    """
    name = name or config.map.segmenter
    settings = config.segmenter
    if name == "gt":
        from questmaps.segment.gt import GTSegmenter

        if scene is None or not scene.rooms:
            source = scene.meta.get("source") if scene is not None else None
            raise InputError("the gt segmenter needs a scene folder with ground-truth rooms", source)
        return GTSegmenter(rooms=scene.rooms, transitions=scene.transitions)
    if name == "geometric":
        from questmaps.segment.geometric import GeometricSegmenter

        return GeometricSegmenter(settings.geometric)
    if name not in ("maskrcnn", "hybrid"):
        raise InputError(f"unknown segmenter {name!r} (known: {', '.join(SEGMENTERS)})")
    path = Path(checkpoint) if checkpoint is not None else default_segmenter_checkpoint(config)
    doorways = settings.doorways.enabled if doorways is None else doorways
    corridors = settings.corridors.enabled if corridors is None else corridors
    floor, keep_above = settings.score_threshold if score_threshold is None else score_threshold, None
    # The faint detections the doorways of lone rooms and of corridors and the corridor pieces read:
    # the network keeps them, and the operating threshold comes back after those steps.
    wanted = [settings.doorways.lone_min_score] if doorways and settings.doorways.lone_rooms else []
    wanted += [settings.doorways.corridor_min_score] if doorways and settings.doorways.corridor_rooms else []
    wanted += [settings.corridors.min_score] if corridors else []
    if wanted and min(wanted) < floor:
        floor, keep_above = min(wanted), floor
    if not path.is_file():
        hint = "" if checkpoint is not None else " (train one, or map with --segmenter geometric)"
        raise CheckpointError(f"segmenter checkpoint not found{hint}", path)
    from questmaps.segment.maskrcnn.predict import load_segmenter

    network = load_segmenter(
        path, score_threshold=floor, max_cell_m=settings.max_cell_m, stitch=settings.stitch_tiles, runtime=config.map.runtime,
    )
    seg = _wrapped(network, settings, tta=tta, align=align)
    door_path = doorway_checkpoint(config) if (doorway_network is None or doorway_network) else None
    if door_path is not None and doorway_network is None and not settings.doorway_network.enabled:
        door_path = None
    if door_path is not None and not door_path.is_file():
        if doorway_network or settings.doorway_network.checkpoint is not None:
            raise CheckpointError("doorway network checkpoint not found", door_path)
        door_path = None
    if door_path is not None:
        from questmaps.segment.twoscale import TwoScaleSegmenter

        dn = settings.doorway_network
        door_net = load_segmenter(door_path, score_threshold=floor, max_cell_m=dn.max_cell_m,
                                  stitch=dn.stitch_tiles, tile_overlap=dn.tile_overlap, runtime=config.map.runtime,
                                  proposals=dn.proposals)
        from questmaps.segment.maskrcnn.spec import TRANSITION_CLASS

        door_net.labels = (TRANSITION_CLASS,)  # its rooms are not used: not pasted, stitched or voted
        door_tta = tta if dn.tta else False
        # only its doorways are kept: its rooms are not voted
        seg = TwoScaleSegmenter(seg, _wrapped(door_net, settings, tta=door_tta, align=align, classes=("transition",),
                                              transforms=dn.transforms), door_path.name,
                                link_score=settings.doorways.room_score)  # the rooms the doorway steps keep
    if doorways or corridors:
        from questmaps.segment.doorways import GapDoorwaySegmenter

        door_settings = asdict(settings.doorways) if doorways else {
            **asdict(settings.doorways), "add": False, "confirm": False, "lone_rooms": False,
            "corridor_rooms": False}
        seg = GapDoorwaySegmenter(seg, door_settings, keep_above=keep_above, doorways=doorways,
                                  corridors=asdict(settings.corridors) if corridors else None)
    if name == "hybrid":
        from questmaps.segment.geometric import GeometricSegmenter
        from questmaps.segment.hybrid import HybridSegmenter

        return HybridSegmenter(seg, GeometricSegmenter(settings.geometric), **asdict(settings.hybrid))
    return seg


#: The segmenters the evaluation stages score, by stage name: (segmenter, channel mode, tta).
#: ``tta=None`` follows ``segmenter.tta.enabled``.
def doorway_checkpoint(config: Config) -> Path:
    """The doorway network's checkpoint: ``segmenter.doorway_network.checkpoint``, else
    ``models/segmenter-<profile>-<mode>-doorways.pt``."""
    seg = config.segmenter
    return checkpoint_path(seg.doorway_network.checkpoint or f"segmenter-{seg.profile}-{seg.mode}-doorways.pt")


def _wrapped(network, settings, *, tta: bool | None, align: bool | None, classes: tuple[str, ...] | None = None,
             transforms: tuple[str, ...] | None = None) -> Segmenter:
    """``network`` with test-time augmentation and alignment as the config (or the overrides) say;
    ``classes`` / ``transforms``: the classes voted and the transforms (default the config's)."""
    seg: Segmenter = network
    if settings.tta.enabled if tta is None else tta:
        from dataclasses import replace

        from questmaps.segment.tta import TTASegmenter

        tta_config = settings.tta if classes is None else replace(settings.tta, classes=classes)
        tta_config = tta_config if transforms is None else replace(tta_config, transforms=tuple(transforms))
        seg = TTASegmenter.from_config(network, tta_config)
    if settings.align.enabled if align is None else align:
        from questmaps.segment.align import AlignedSegmenter

        seg = AlignedSegmenter.from_config(seg, settings.align)
    return seg


EVALUATED = {
    "multi": ("maskrcnn", "multi", False),
    "single": ("maskrcnn", "single", False),
    "tta": ("maskrcnn", "multi", True),
    "hybrid": ("hybrid", "multi", None),
    "geometric": ("geometric", None, None),
    "maskrcnn": ("maskrcnn", None, None),  # what ``questmaps map`` runs
}


def build_evaluated_segmenter(
    config: Config, name: str, *, align: bool = True, checkpoint: str | Path | None = None,
) -> tuple[Segmenter, float | None]:
    """(segmenter, operating threshold) scored by ``evaluate_segmenter`` as ``name`` (a key of
    ``EVALUATED``): Mask R-CNN ones keep every detection down to the AP floor (AP ranks them all,
    as COCO) and P/R/F1 apply the config's ``score_threshold``; the others return only what they
    keep (threshold None). ``align=False``: levels as scanned (the alignment ablation). The
    network ablations (``multi``, ``single``, ``tta``) measure the room network's own doorways;
    ``maskrcnn`` and ``hybrid`` add the doorway network as ``questmaps map`` does."""
    from questmaps.segment.evaluate import AP_FLOOR

    if name not in EVALUATED:
        raise InputError(f"unknown evaluated segmenter {name!r} (known: {', '.join(EVALUATED)})")
    kind, mode, tta = EVALUATED[name]
    if kind == "geometric":
        return build_segmenter(config, name="geometric"), None
    if checkpoint is None:
        checkpoint = default_segmenter_checkpoint(config, mode=mode)
    if kind == "hybrid":
        seg = build_segmenter(config, name="hybrid", checkpoint=checkpoint, align=None if align else False)
        return seg, None
    seg = build_segmenter(config, name="maskrcnn", checkpoint=checkpoint, score_threshold=AP_FLOOR,
                          tta=tta, align=None if align else False,
                          doorway_network=None if mode is None else False)
    return seg, config.segmenter.score_threshold


def describe(segmenter: object) -> str:
    """A segmenter's one-line description (its ``describe()``, else its class name)."""
    d = getattr(segmenter, "describe", None)
    return d() if callable(d) else type(segmenter).__name__
