"""The typed configuration: one frozen dataclass per ``params.yaml`` section, one strict loader.

Every default of the system is written here, once. ``load_config(path)`` reads a params file
(the repository's ``params.yaml`` when it exists and no path is given, else these defaults),
refuses unknown keys and wrong types naming the key and the file, and returns a ``Config``.
Entry points (CLI, flows, notebook, benchmarks, the Python API) load it once and hand sections to
the builders (``questmaps.segment.build_segmenter``, ``questmaps.label.build_room_labeler``);
library functions take explicit keyword arguments.

Sections added by other packages register themselves in ``SECTIONS`` (a name -> dataclass), so a
params file with their section loads and one without gets their defaults.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from questmaps.errors import InputError

# The repository checkout (an editable install) or nothing (an installed wheel).
_REPO = Path(__file__).resolve().parent.parent
REPO_PARAMS = _REPO / "params.yaml"


def models_dir() -> Path:
    """Where the shipped checkpoints are: ``$QUESTMAPS_MODELS_DIR`` when set, else the
    repository's ``models/`` (wherever the command runs from)."""
    env = os.environ.get("QUESTMAPS_MODELS_DIR")
    return Path(env) if env else _REPO / "models"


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
class SegmenterConfig:
    """Mask R-CNN architecture profile, training and inference settings, and the training-free
    segmenters' settings. ``profiles``: architecture overrides per profile (checked against
    ``questmaps.segment.maskrcnn.model.ArchSpec`` when a model is built)."""

    profile: str = "compact"
    mode: str = "multi"
    image_size: int = 256
    max_cell_m: float = 0.1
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
    bundle's stored cloud, the tagger of synthetic scenes, the demo house."""

    segmenter: str = "maskrcnn"
    voxel_m: float = 0.05
    tagger_seed: int = 0
    demo_seed: int = 7

    def __post_init__(self) -> None:
        _choice("map.segmenter", self.segmenter, MAP_SEGMENTERS)


def checkpoint_path(name: str) -> Path:
    """A checkpoint named in the config: a bare file name is looked up in ``models_dir()``."""
    p = Path(name)
    return models_dir() / p if len(p.parts) == 1 else p


# --------------------------------------------------------------------------- the whole file


SECTIONS: dict[str, type] = {
    "synth": SynthConfig,
    "synth_extra": SynthExtraConfig,
    "raster": RasterConfig,
    "segmenter": SegmenterConfig,
    "labeler": LabelerConfig,
    "map": MapConfig,
}


#: Sections whose dataclass lives with its package (imported when a config is loaded).
_PACKAGE_SECTIONS = {
    "frames": "questmaps.synth.render:RenderConfig",
    "object_map": "questmaps.objects.map_config:ObjectMapConfig",
    "dataset": "questmaps.datasets.importer:DatasetConfig",
}


def _sections() -> dict[str, type]:
    import importlib

    for name, target in _PACKAGE_SECTIONS.items():
        if name not in SECTIONS:
            module, cls = target.split(":")
            try:
                SECTIONS[name] = getattr(importlib.import_module(module), cls)
            except (ImportError, AttributeError):
                continue
    return SECTIONS


class Config:
    """Every section of a params file, typed: ``config.raster``, ``config.segmenter``, ...

    ``source``: the file it came from (None: the built-in defaults).
    """

    def __init__(self, sections: dict[str, Any], source: Path | None = None) -> None:
        self._sections = dict(sections)
        self.source = source

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["_sections"][name]
        except KeyError:
            raise AttributeError(name) from None

    def section(self, name: str) -> Any:
        return self._sections[name]

    def replace(self, **sections: Any) -> Config:
        """A copy with whole sections replaced (``config.replace(map=replace(config.map, ...))``)."""
        unknown = set(sections) - set(self._sections)
        if unknown:
            raise InputError(f"unknown config section(s) {sorted(unknown)}")
        return Config({**self._sections, **sections}, self.source)

    def to_dict(self) -> dict:
        """Plain YAML/JSON-able dict (tuples as lists), e.g. for MLflow or a bundle's params."""
        return {k: to_plain(v) for k, v in self._sections.items()}

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Config) and self._sections == other._sections

    __hash__ = None  # mutable holder of sections: compared by value, not hashed

    def __repr__(self) -> str:
        return f"Config(source={self.source}, sections={sorted(self._sections)})"


def to_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    return value


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (MLflow params)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def default_config() -> Config:
    return Config({name: cls() for name, cls in _sections().items()})


def load_config(path: str | Path | None = None) -> Config:
    """The params file at ``path`` (default: the repository's ``params.yaml`` when there is one,
    else the built-in defaults), every section typed and checked.

    Raises InputError naming the file and the key for an unreadable file, an unknown section or
    key, or a value of the wrong type."""
    if path is None:
        if not REPO_PARAMS.is_file():
            return default_config()
        path = REPO_PARAMS
    p = Path(path)
    if not p.is_file():
        raise InputError("params file not found", p)
    try:
        doc = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"invalid YAML ({exc.__class__.__name__})", p) from None
    if not isinstance(doc, dict):
        raise InputError("params file must be a mapping of sections", p)
    known = _sections()
    unknown = sorted(set(doc) - set(known))
    if unknown:
        raise InputError(f"unknown section(s) {unknown} (known: {sorted(known)})", p)
    sections = {}
    for name, cls in known.items():
        sections[name] = build_section(cls, doc.get(name), key=name, path=p)
    return Config(sections, p)


def build_section(cls: type, data: Any, *, key: str, path: Path | None = None) -> Any:
    """``cls`` (a frozen dataclass) from a mapping, every value converted to its field's type."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{key} must be a mapping, got {type(data).__name__}", path)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise InputError(f"unknown key(s) {', '.join(f'{key}.{u}' for u in unknown)} "
                         f"(known: {', '.join(sorted(names))})", path)
    kwargs = {k: _convert(hints[k], v, key=f"{key}.{k}", path=path) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except InputError as exc:
        raise InputError(str(exc), path) from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"{key}: {exc}", path) from None


def _convert(tp: Any, v: Any, *, key: str, path: Path | None) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        errors = []
        for a in (a for a in args if a is not type(None)):
            try:
                return _convert(a, v, key=key, path=path)
            except InputError as exc:
                errors.append(exc)
        raise InputError(f"{key}: expected {_name(tp)}, got {v!r}", path)
    if tp is Any:
        return v
    if dataclasses.is_dataclass(tp):
        return build_section(tp, v, key=key, path=path)
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise InputError(f"{key}: expected a list ({_name(tp)}), got {v!r}", path)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], x, key=key, path=path) for x in v)
        if len(v) != len(args):
            raise InputError(f"{key}: expected {len(args)} values, got {len(v)}", path)
        return tuple(_convert(a, x, key=key, path=path) for a, x in zip(args, v))
    if origin is dict:
        if not isinstance(v, dict):
            raise InputError(f"{key}: expected a mapping, got {v!r}", path)
        return {str(k): _convert(args[1], x, key=f"{key}.{k}", path=path) for k, x in v.items()}
    if tp is bool:
        if not isinstance(v, bool):
            raise InputError(f"{key}: expected true/false, got {v!r}", path)
        return v
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise InputError(f"{key}: expected an integer, got {v!r}", path)
        return v
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{key}: expected a number, got {v!r}", path)
        return float(v)
    if tp is str:
        if not isinstance(v, str):
            raise InputError(f"{key}: expected a string, got {v!r}", path)
        return v
    raise InputError(f"{key}: unsupported type {tp}", path)


def _name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _choice(key: str, value: str, known: tuple[str, ...]) -> None:
    if value not in known:
        raise InputError(f"{key}: {value!r} is not one of {', '.join(known)}")


def register_section(name: str, cls: type) -> None:
    """Add a section (a frozen dataclass with defaults for every field) to every loaded config."""
    if name in SECTIONS and SECTIONS[name] is not cls:
        raise ValueError(f"config section {name!r} is already registered")
    SECTIONS[name] = cls
