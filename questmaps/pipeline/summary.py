"""What one map run did: ``MapSummary`` and its table."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class MapSummary:
    """What ``map_scene`` did.

    labeled_rooms: rooms with a room type; queryable_rooms: rooms with an embedding (>= 1 object);
    labels: room type -> count; timings_s: wall-clock seconds per stage, in run order.
    """

    bundle: Path
    scene_id: str
    levels: int
    rooms: int
    transitions: int
    objects: int
    labeled_rooms: int
    queryable_rooms: int
    labels: dict[str, int]
    segmenter: str
    labeler: str
    timings_s: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def total_s(self) -> float:
        return float(sum(self.timings_s.values()))


def summary_table(summary: MapSummary):
    """A rich Table of ``summary`` (rooms, doorways, labels, time per stage)."""
    from rich.table import Table

    t = Table(title=f"map of {summary.scene_id} -> {summary.bundle}", show_header=False)
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("levels", str(summary.levels))
    t.add_row(
        "rooms",
        f"{summary.rooms} ({summary.labeled_rooms} labeled, {summary.queryable_rooms} queryable)",
    )
    t.add_row("doorways", str(summary.transitions))
    t.add_row("objects", str(summary.objects))
    t.add_row("labels", ", ".join(f"{k} x{v}" for k, v in sorted(summary.labels.items())) or "none")
    t.add_row("segmenter", summary.segmenter)
    t.add_row("labeler", summary.labeler)
    t.add_row(
        "time",
        "  ".join(f"{k} {v:.2f}s" for k, v in summary.timings_s.items())
        + f"  | total {summary.total_s:.2f}s",
    )
    for n in summary.notes:
        t.add_row("note", n)
    return t
