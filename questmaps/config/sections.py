"""The sections of ``params.yaml``: one frozen dataclass each, with every default of the system.

``questmaps.config`` loads them (strictly) and re-exports them; see its docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from questmaps.errors import InputError


def _choice(key: str, value: str, known: tuple[str, ...]) -> None:
    if value not in known:
        raise InputError(f"{key}: {value!r} is not one of {', '.join(known)}")


# --------------------------------------------------------------------------- synth


@dataclass(frozen=True)
class SplitsConfig:
    train: float = 0.7
    val: float = 0.1
    test: float = 0.2


@dataclass(frozen=True)
class DifficultyConfig:
    """Scan difficulty (``questmaps.synth.difficulty``): a number is fixed, a [lo, hi] pair is
    drawn uniformly per scene (integers if both ends are integers)."""

    points_target: int = 2_000_000
    noise_sigma: float | tuple[float, float] = (0.003, 0.015)
    outlier_share: float | tuple[float, float] = (0.0, 0.01)
    mixed_pixel_share: float | tuple[float, float] = (0.1, 0.6)
    registration_sigma_m: float | tuple[float, float] = (0.0, 0.01)
    registration_sigma_deg: float | tuple[float, float] = (0.0, 0.15)
    window_return_share: float | tuple[float, float] = (0.05, 0.4)
    max_range: float | tuple[float, float] = (8.0, 20.0)
    unscanned_room_share: float = 0.1
    ceiling_hole_share: float = 0.15
    ceiling_holes: int | tuple[int, int] = (1, 4)
    ceiling_hole_radius: float | tuple[float, float] = (0.3, 1.2)
    scanners_per_room: int | tuple[int, int] = (1, 2)
    station_coverage: float = 0.9
    station_sight_m: float = 6.0


@dataclass(frozen=True)
class SynthConfig:
    out: str = "data/scenes"
    scenes: int = 100
    seed: int = 0
    splits: SplitsConfig = field(default_factory=SplitsConfig)
    min_rooms: int = 3
    max_rooms: int = 15
    two_storey_share: float = 0.15
    office_floor_share: float = 0.0
    heldout_styles: tuple[str, ...] = ("curved_walls",)
    heldout_share: float = 0.5
    threads: int = 0
    difficulty: DifficultyConfig = field(default_factory=DifficultyConfig)


@dataclass(frozen=True)
class SynthExtraConfig:
    out: str = "data/scenes-extra"
    scenes: int = 450
    seed: int = 100
    office_floors: int = 60
    office_seed: int = 7000
    office_heldout: tuple[str, ...] = ("ring_office",)


# --------------------------------------------------------------------------- raster


@dataclass(frozen=True)
class RasterConfig:
    """``questmaps.raster.rasterize_scene``'s settings (see ``questmaps.raster.grid``)."""

    cell: float = 0.05
    padding_m: float = 0.5
    min_count: int = 1
    ceiling_slice: tuple[float, float] = (0.7, 0.9)
    floor_slice: tuple[float, float] = (0.1, 0.3)
    default_height: float = 2.6
    image_size: int = 256
    level_tilt: bool = True
    max_cells: int = 4_000_000


# --------------------------------------------------------------------------- segmenter


@dataclass(frozen=True)
class TTAConfig:
    enabled: bool = True
    transforms: tuple[str, ...] = ("identity", "rot90", "rot180", "rot270")
    classes: tuple[str, ...] = ("room", "transition")
    candidate_score: float = 0.3
    group_iou: float = 0.5


@dataclass(frozen=True)
class AlignConfig:
    enabled: bool = True
    min_angle_deg: float = 1.0
    margin_m: float = 0.5
    max_directions: int = 1
    min_direction_share: float = 0.15
    region_window_m: float = 3.0


@dataclass(frozen=True)
class GeometricConfig:
    """``questmaps.segment.geometric.geometric_segment``'s settings (lengths m, areas m2)."""

    wall_gap_m: float = 0.4
    line_m: float = 0.3
    line_fill: float = 0.75
    observed_window_m: float = 0.45
    neck_ratio: float = 0.7
    max_opening_m: float = 2.5
    min_room_area_m2: float = 1.0
    door_width_m: tuple[float, float] = (0.5, 2.5)
    door_seen: float = 0.75
    grow_m: float = 0.05
    door_margin_m: float = 0.15
    simplify_m: float | None = None


@dataclass(frozen=True)
class HybridConfig:
    max_covered: float = 1.0
    open_m: float = 0.3
    min_room_m2: float = 3.0
    score_scale: float = 0.5
    add_doors: bool = False


@dataclass(frozen=True)
class DoorwaysConfig:
    """Doorways from wall gaps between predicted rooms (``questmaps.segment.doorways``)."""

    enabled: bool = True
    add: bool = True
    confirm: bool = True
    room_score: float = 0.5
    add_score: float = 0.6
    confirm_score: float = 0.7
    confirm_iou: float = 0.3
    one_per_pair: bool = True
    band_m: float = 0.4
    min_width_m: float = 0.5
    max_width_m: float = 2.5
    min_floor_share: float = 0.5
    margin_m: float = 0.15
    flank_m: float = 0.3
    chance: float = 0.01
    window_m: float = 1.5
    max_lintel_share: float = 0.5
    lone_rooms: bool = True
    lone_min_score: float = 0.2
    lone_score: float = 0.55
    corridor_rooms: bool = True
    corridor_min_score: float = 0.1
    corridor_score: float = 0.55
    corridor_min_length_m: float = 7.5
    closed_doors: bool = True
    closed_min_step_m: float = 0.02
    closed_face_quantile: float = 0.35


@dataclass(frozen=True)
class CorridorsConfig:
    """Corridor pieces joined into one room, and corridors no kept room claims filled in from the
    geometry (``questmaps.segment.corridors``): ``fill`` turns the second on; ``fill_min_m2``,
    ``fill_min_neighbours``, ``fill_hole_m2`` and ``fill_score`` are ``fill_corridors``'
    ``min_m2``, ``min_neighbours``, ``hole_m2`` and ``score`` (``contact_m`` and
    ``min_elongation`` serve both)."""

    enabled: bool = True
    min_score: float = 0.1
    contact_m: float = 1.0
    min_elongation: float = 3.0
    fill: bool = True
    fill_min_m2: float = 8.0
    fill_min_neighbours: int = 2
    fill_hole_m2: float = 15.0
    fill_score: float = 0.6

    def __post_init__(self) -> None:
        if self.fill_min_m2 <= 0 or self.fill_hole_m2 < 0 or self.fill_min_neighbours < 0:
            raise InputError("segmenter.corridors: fill_min_m2 must be > 0, fill_hole_m2 and "
                             "fill_min_neighbours >= 0")
        if not 0 <= self.fill_score <= 1:
            raise InputError(f"segmenter.corridors.fill_score must be in [0, 1], got {self.fill_score}")


@dataclass(frozen=True)
class DoorwayNetworkConfig:
    """A second Mask R-CNN, fine-tuned at the raster's own cell size, whose doorways replace the
    room network's (``questmaps.segment.twoscale``). Used when enabled and its checkpoint file
    exists; ``checkpoint`` None means ``models/segmenter-<profile>-<mode>-doorways.pt``, and a
    checkpoint named here that is missing is an error. ``tta``: the doorway network gets the room
    network's test-time augmentation too (``segmenter.tta``, when that is on), with ``transforms``
    (None: ``segmenter.tta.transforms``). ``tile_overlap``: the share of a 256 px tile its neighbour
    shares. ``stitch_tiles`` is off: a doorway (at most 2.5 m, 50 px) is whole in some tile, and
    stitching changed no figure on houses and ring floors while costing time (params.yaml).
    ``proposals``: region proposals kept per tile before and after the RPN's NMS (None: the
    checkpoint's own, 500 and 300 for the compact profile)."""

    enabled: bool = True
    checkpoint: str | None = None
    max_cell_m: float = 0.05
    tile_overlap: float = 0.5
    stitch_tiles: bool = False
    tta: bool = True
    transforms: tuple[str, ...] | None = None
    proposals: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if not self.max_cell_m > 0:
            raise InputError(f"segmenter.doorway_network.max_cell_m must be > 0, got {self.max_cell_m}")
        if self.proposals is not None and (len(self.proposals) != 2 or min(self.proposals) < 1):
            raise InputError("segmenter.doorway_network.proposals must be two positive counts (before and after "
                             f"the RPN's NMS) or null, got {list(self.proposals)}")
        if not 0 <= self.tile_overlap < 1:
            raise InputError(f"segmenter.doorway_network.tile_overlap must be in [0, 1), got {self.tile_overlap}")


@dataclass(frozen=True)
class SegmenterConfig:
    """Mask R-CNN architecture profile, training and inference settings, and the training-free
    segmenters' settings. ``profiles``: architecture overrides per profile (checked against
    ``questmaps.segment.maskrcnn.model.ArchSpec`` when a model is built)."""

    profile: str = "compact"
    mode: str = "multi"
    image_size: int = 256
    max_cell_m: float = 0.1
    stitch_tiles: bool = False
    epochs: int = 28
    batch_size: int = 2
    lr: float = 0.001
    warmup_steps: int = 100
    seed: int = 0
    augment: bool = True
    time_limit_s: float | None = 5400.0
    score_threshold: float = 0.5
    profiles: dict[str, dict[str, Any]] = field(default_factory=dict)
    tta: TTAConfig = field(default_factory=TTAConfig)
    align: AlignConfig = field(default_factory=AlignConfig)
    geometric: GeometricConfig = field(default_factory=GeometricConfig)
    hybrid: HybridConfig = field(default_factory=HybridConfig)
    doorways: DoorwaysConfig = field(default_factory=DoorwaysConfig)
    corridors: CorridorsConfig = field(default_factory=CorridorsConfig)
    doorway_network: DoorwayNetworkConfig = field(default_factory=DoorwayNetworkConfig)

    def __post_init__(self) -> None:
        _choice("segmenter.mode", self.mode, ("multi", "single"))
        _choice("segmenter.profile", self.profile, ("compact", "paper"))


# --------------------------------------------------------------------------- labeler


@dataclass(frozen=True)
class TaggerConfig:
    """What the synthetic open-vocabulary tagger gets wrong (``questmaps.label.tagger``)."""

    miss_rate: float = 0.15
    wrong_rate: float = 0.07
    near_miss_rate: float = 0.15
    spurious_rate: float = 0.2
    duplicate_rate: float = 0.05
    attribute_rate: float = 0.35


LABELER_VARIANTS = ("contrastive", "logits", "averaged", "statistical", "embedding", "gnn")


@dataclass(frozen=True)
class LabelerConfig:
    variant: str = "contrastive"
    variants: tuple[str, ...] = LABELER_VARIANTS
    profile: str = "compact"
    embedder: str = "minilm"
    clip_model: str = "ViT-H-14"
    epochs: int | None = None
    lr: float | None = None
    temperature: float = 0.5
    seed: int = 0
    max_objects: int = 64
    extra_rooms: int = 3000
    phrase_wording: str = "auto"
    furnished_test_rooms: int = 2000
    tagger: TaggerConfig = field(default_factory=TaggerConfig)

    def __post_init__(self) -> None:
        _choice("labeler.variant", self.variant, LABELER_VARIANTS)
        for v in self.variants:
            _choice("labeler.variants", v, LABELER_VARIANTS)
        _choice("labeler.profile", self.profile, ("compact", "paper"))
        _choice("labeler.embedder", self.embedder, ("minilm", "clip"))


# --------------------------------------------------------------------------- map


MAP_SEGMENTERS = ("maskrcnn", "hybrid", "geometric", "gt")


@dataclass(frozen=True)
class MapConfig:
    """``questmaps map``: which segmenter (its checkpoint: ``models/segmenter-<profile>-<mode>.pt``
    of the segmenter section; the labeler's: ``models/labeler-<profile>-<variant>.pt``), the
    bundle's stored cloud, the tagger of synthetic scenes, the demo house, and where the networks
    run (``runtime``: ``auto`` | ``onnx`` | ``torch``, see ``questmaps.runtime``)."""

    segmenter: str = "maskrcnn"
    voxel_m: float = 0.05
    tagger_seed: int = 0
    demo_seed: int = 7
    runtime: str = "auto"

    def __post_init__(self) -> None:
        _choice("map.segmenter", self.segmenter, MAP_SEGMENTERS)
        _choice("map.runtime", self.runtime, ("auto", "onnx", "torch"))


# --------------------------------------------------------------------------- dataset


DATASET_SOURCES = ("synth", "matterport3d", "structured3d", "scannet")


@dataclass(frozen=True)
class DatasetConfig:
    """Where the DAG's scenes come from (``questmaps.datasets``).

    source: ``synth`` (the ``synth`` section generates them) or a dataset to import.
    root: the dataset's folder (imports only). scenes: scene ids to import (empty: all).
    split: import only this split (empty: all). density: points per m2 sampled from meshes.
    voxel_m: voxel size (m) that thins back-projected / supplied clouds (0 keeps all).
    frames: convert the posed RGB-D frames. frame_stride / max_frames: which frames.
    annotations: folder of Matterport3D door annotations (``<scan>.geojson``).
    perspective_depth: ``z`` or ``ray``: how Structured3D's perspective depth is read.
    """

    source: str = "synth"
    root: str = ""
    out: str = "data/scenes"
    scenes: tuple[str, ...] = ()
    split: str = ""
    density: float = 500.0
    voxel_m: float = 0.02
    frames: bool = True
    frame_stride: int = 10
    max_frames: int = 0
    annotations: str = "data/annotations/matterport3d"
    perspective_depth: str = "z"

    def __post_init__(self) -> None:
        if self.source not in DATASET_SOURCES:
            raise InputError(f"dataset.source must be one of {list(DATASET_SOURCES)}, got {self.source!r}")
        if self.source != "synth" and not self.root:
            raise InputError(f"dataset.root is needed to import {self.source}")
        if self.perspective_depth not in ("z", "ray"):
            raise InputError(f"dataset.perspective_depth must be z or ray, got {self.perspective_depth!r}")
        if self.density <= 0 or self.voxel_m < 0 or self.frame_stride < 1 or self.max_frames < 0:
            raise InputError("dataset: density must be > 0, voxel_m >= 0, frame_stride >= 1, max_frames >= 0")


# --------------------------------------------------------------------------- serve


@dataclass(frozen=True)
class ServeConfig:
    """``questmaps serve``. host / port: where it listens (loopback unless told otherwise).

    max_query_chars: the longest query text accepted (longer: 422).
    max_top_k: the most rooms one query may ask for (more: 422).
    objects_per_room: objects listed with each ranked room (best match first).
    cloud_max_points: the 3D view's cloud is subsampled to at most this many points.
    """

    host: str = "127.0.0.1"
    port: int = 8000
    max_query_chars: int = 200
    max_top_k: int = 50
    objects_per_room: int = 5
    cloud_max_points: int = 200_000
