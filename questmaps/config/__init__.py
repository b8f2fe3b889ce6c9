"""The typed configuration: one frozen dataclass per ``params.yaml`` section, one strict loader.

Every default of the system is written here, once. ``load_config(path)`` reads a params file
(the repository's ``params.yaml`` when it exists and no path is given, else these defaults),
refuses unknown keys and wrong types naming the key and the file, and returns a ``Config``.
Entry points (CLI, flows, notebook, benchmarks, the Python API) load it once and hand sections to
the builders (``questmaps.segment.build_segmenter``, ``questmaps.label.build_room_labeler``);
library functions take explicit keyword arguments.

Every section is in ``SECTIONS`` (a name -> dataclass); ``register_section`` adds one (a plugin's),
so a params file with it loads and one without gets its defaults.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from questmaps.config.frames import (
    CaptionOptions,
    ClipOptions,
    DetectConfig,
    ObjectMapConfig,
    ProvidedMaskOptions,
    RenderConfig,
    RenderMaskOptions,
    SamOptions,
)
from questmaps.config.sections import (
    DATASET_SOURCES,
    LABELER_VARIANTS,
    MAP_SEGMENTERS,
    AlignConfig,
    DatasetConfig,
    DifficultyConfig,
    GeometricConfig,
    HybridConfig,
    LabelerConfig,
    MapConfig,
    RasterConfig,
    SegmenterConfig,
    ServeConfig,
    SplitsConfig,
    SynthConfig,
    SynthExtraConfig,
    TaggerConfig,
    TTAConfig,
)
from questmaps.errors import InputError

__all__ = [
    "DATASET_SOURCES", "LABELER_VARIANTS", "MAP_SEGMENTERS", "REPO_PARAMS", "SECTIONS",
    "AlignConfig", "Config", "DatasetConfig", "DifficultyConfig", "GeometricConfig", "HybridConfig",
    "LabelerConfig", "MapConfig", "RasterConfig", "SegmenterConfig", "ServeConfig", "SplitsConfig", "SynthConfig",
    "SynthExtraConfig", "TTAConfig", "RenderConfig", "DetectConfig", "ObjectMapConfig", "RenderMaskOptions",
    "ProvidedMaskOptions", "SamOptions", "CaptionOptions", "ClipOptions", "TaggerConfig", "build_section", "checkpoint_path", "default_config",
    "flatten", "load_config", "models_dir", "register_section", "to_plain",
]

# The repository checkout (an editable install) or nothing (an installed wheel).
_REPO = Path(__file__).resolve().parent.parent.parent
REPO_PARAMS = _REPO / "params.yaml"


def models_dir() -> Path:
    """Where the shipped checkpoints are: ``$QUESTMAPS_MODELS_DIR`` when set, else the
    repository's ``models/`` (wherever the command runs from)."""
    env = os.environ.get("QUESTMAPS_MODELS_DIR")
    return Path(env) if env else _REPO / "models"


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
    "dataset": DatasetConfig,
    "serve": ServeConfig,
    "frames": RenderConfig,
    "detections": DetectConfig,
    "object_map": ObjectMapConfig,
}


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
    return Config({name: cls() for name, cls in SECTIONS.items()})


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
    known = SECTIONS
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


def register_section(name: str, cls: type) -> None:
    """Add a section (a frozen dataclass with defaults for every field) to every loaded config."""
    if name in SECTIONS and SECTIONS[name] is not cls:
        raise ValueError(f"config section {name!r} is already registered")
    SECTIONS[name] = cls
