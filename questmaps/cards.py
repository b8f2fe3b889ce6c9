"""Pieces shared by the model cards (``questmaps.segment.maskrcnn.card``, ``questmaps.label.model_card``)."""

from __future__ import annotations

from typing import Any


def fmt(v: Any) -> str:
    """A table cell: floats to 4 decimals, None as n/a."""
    if isinstance(v, float):
        return f"{v:.4f}"
    return "n/a" if v is None else str(v)


def metric_table(rows: dict[str, dict], keys: list[str] | tuple[str, ...], first: str) -> list[str]:
    """Markdown table lines: one row per ``rows`` entry (its name, then ``keys`` of its dict)."""
    lines = [f"| {first} | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for name, m in rows.items():
        lines.append(f"| {name} | " + " | ".join(fmt(m.get(k)) for k in keys) + " |")
    return lines
