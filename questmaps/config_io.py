"""Loading ``params.yaml`` sections at entry points (CLI, flows). Library functions never see it."""

from __future__ import annotations

from pathlib import Path

import yaml

from questmaps.errors import InputError

DEFAULT_PARAMS = Path(__file__).resolve().parent.parent / "params.yaml"


def load_params(path: str | Path | None = None) -> dict:
    """The whole params file (``params.yaml`` of the repository when ``path`` is None)."""
    p = Path(path) if path is not None else DEFAULT_PARAMS
    if not p.is_file():
        if path is None:
            return {}
        raise InputError("params file not found", p)
    try:
        doc = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"invalid YAML ({exc.__class__.__name__})", p) from None
    if not isinstance(doc, dict):
        raise InputError("params file must be a mapping of sections", p)
    return doc


def load_section(path: str | Path | None, section: str) -> dict:
    """One section of the params file as a dict (empty if absent)."""
    sec = load_params(path).get(section, {}) or {}
    if not isinstance(sec, dict):
        raise InputError(f"section {section!r} must be a mapping", path or DEFAULT_PARAMS)
    return dict(sec)
