"""The overview picture: rooms coloured and labelled, doorways marked, objects dotted, per level.

Drawn in world metres (x right, y up) over the level's density raster, one panel per level.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from questmaps.io.atomic import atomic_path
from questmaps.topomap.records import MapBundle

DOOR_COLOR = "#d62728"


def room_colors(room_ids: list[int]) -> dict[int, np.ndarray]:
    """A distinct RGB colour (float (3,) in [0, 1]) per room, stable for a given room id."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    # tab20 without its reds (kept for doorways) and greys (kept for "no room"): 16 colours,
    # stepped by 5 (coprime with 16) so neighbouring ids get contrasting colours.
    palette = [cmap(i)[:3] for i in range(20) if i not in (6, 7, 14, 15)]
    return {rid: np.array(palette[(rid * 5) % len(palette)]) for rid in room_ids}


def _background(ax, raster) -> None:
    g = raster.grid
    extent = (g.origin_x, g.origin_x + g.width * g.cell, g.origin_y, g.origin_y + g.height * g.cell)
    ax.imshow(
        np.sqrt(raster.density),
        origin="lower",
        extent=extent,
        cmap="Greys",
        vmin=0,
        vmax=1.2,
        interpolation="nearest",
    )


def _panels(n: int):
    import matplotlib.pyplot as plt

    cols = min(n, 2)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(7.5 * cols, 6.5 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()[:n]


def _add_polygon(ax, patch, xy: np.ndarray) -> None:
    """``ax.add_patch(patch)`` for a straight-edged polygon of data vertices ``xy``: the data
    limits grow by the vertices themselves (``add_patch`` finds the same limits by walking the
    path segment by segment, which takes longer than drawing a long room outline)."""
    ax.add_artist(patch)
    ax.update_datalim(xy)


def level_indices(bundle: MapBundle) -> list[int]:
    """The level indices that have a raster or rooms, lowest first."""
    ids = {r.level for r in bundle.rasters} | {r.level for r in bundle.rooms}
    return sorted(ids) or [0]


def plot_overview(bundle: MapBundle, path: str | Path, *, dpi: int = 130) -> Path:
    """Write the overview PNG of ``bundle`` to ``path`` (atomically). Returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon as MplPolygon

    levels = level_indices(bundle)
    colors = room_colors([r.room_id for r in bundle.rooms])
    fig, axes = _panels(len(levels))
    frame = bundle.objects.frame
    for ax, lvl in zip(axes, levels):
        raster = next((r for r in bundle.rasters if r.level == lvl), None)
        if raster is not None:
            _background(ax, raster)
        for room in (r for r in bundle.rooms if r.level == lvl and not r.polygon.is_empty):
            xy = np.asarray(room.polygon.exterior.coords)
            _add_polygon(
                ax,
                MplPolygon(
                    xy,
                    closed=True,
                    facecolor=(*colors[room.room_id], 0.5),
                    edgecolor=colors[room.room_id] * 0.6,
                    linewidth=1.5,
                ),
                xy,
            )
            p = room.polygon.representative_point()
            score = "" if np.isnan(room.label_score) else f" {room.label_score:.2f}"
            ax.text(
                p.x,
                p.y,
                f"{room.label}{score}\n#{room.room_id}  {room.area_m2:.1f} m²",
                ha="center",
                va="center",
                fontsize=8,
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "alpha": 0.8, "lw": 0},
            )
        for t in (t for t in bundle.transitions if t.level == lvl and not t.polygon.is_empty):
            xy = np.asarray(t.polygon.exterior.coords)
            _add_polygon(
                ax,
                MplPolygon(xy, closed=True, facecolor=DOOR_COLOR, edgecolor=DOOR_COLOR, linewidth=1.0),
                xy,
            )
            c = t.polygon.centroid
            ax.plot(
                [c.x], [c.y], marker="D", color=DOOR_COLOR, markersize=5, markeredgecolor="white"
            )
        on = frame["level"].to_numpy() == lvl
        if on.any():
            c = bundle.objects.centroids[on]
            ax.scatter(c[:, 0], c[:, 1], s=6, c="black", alpha=0.7, linewidths=0, label="objects")
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        n_rooms = sum(r.level == lvl for r in bundle.rooms)
        n_doors = sum(t.level == lvl for t in bundle.transitions)
        ax.set_title(
            f"{bundle.scene_id} · level {lvl} · {n_rooms} room{'s' * (n_rooms != 1)}, "
            f"{n_doors} doorway{'s' * (n_doors != 1)}",
            fontsize=10,
        )
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path
