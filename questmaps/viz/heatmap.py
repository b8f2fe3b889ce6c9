"""The query heatmap (paper Fig. 4): the top view coloured by each room's similarity to a query.

Colours run blue -> green -> yellow (matplotlib's viridis) from the least to the most similar room,
normalised over the rooms of the map; points outside rooms, and rooms without an embedding, are
grey. Where the bundle stores its downsampled cloud the points are drawn (as in the paper);
otherwise the room polygons are filled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from questmaps.io.atomic import atomic_path
from questmaps.topomap.records import MapBundle
from questmaps.viz.overview import DOOR_COLOR, _background, _panels, level_indices

NO_SCORE_GREY = np.array([0.82, 0.82, 0.82])


def similarity_colors(scores: dict[int, float], room_ids: np.ndarray) -> np.ndarray:
    """float (n, 3) RGB in [0, 1] per entry of ``room_ids`` (int (n,)): viridis over the min-max
    normalised ``scores`` (room_id -> cosine); grey for rooms without a score (or -1)."""
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    out = np.tile(NO_SCORE_GREY, (len(room_ids), 1))
    if not scores:
        return out
    vals = np.array(list(scores.values()), np.float64)
    lo, hi = vals.min(), vals.max()
    span = hi - lo if hi > lo else 1.0
    for rid, s in scores.items():
        sel = room_ids == rid
        if sel.any():
            out[sel] = cmap((s - lo) / span)[:3]
    return out


def plot_heatmap(
    bundle: MapBundle, scores: dict[int, float], path: str | Path, *, query: str, dpi: int = 130
) -> Path:
    """Write the heatmap PNG of ``scores`` (room_id -> cosine similarity to ``query``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Polygon as MplPolygon

    levels = level_indices(bundle)
    fig, axes = _panels(len(levels))
    best = max(scores, key=scores.get) if scores else None
    point_level = _point_levels(bundle)
    for ax, lvl in zip(axes, levels):
        rooms = [r for r in bundle.rooms if r.level == lvl and not r.polygon.is_empty]
        raster = next((r for r in bundle.rasters if r.level == lvl), None)
        if raster is not None and bundle.points is not None and len(bundle.points):
            on = point_level == lvl
            colors = similarity_colors(scores, bundle.point_rooms[on])
            fill = similarity_colors(scores, np.array([r.room_id for r in rooms]))
            _cell_image(ax, raster, bundle.points[on], colors, [r.polygon for r in rooms], fill)
        else:
            if raster is not None:
                _background(ax, raster)
            fill = similarity_colors(scores, np.array([r.room_id for r in rooms]))
            for r, c in zip(rooms, fill):
                ax.add_patch(
                    MplPolygon(
                        np.asarray(r.polygon.exterior.coords),
                        closed=True,
                        facecolor=c,
                        edgecolor="none",
                        alpha=0.9,
                    )
                )
        for r in rooms:
            xy = np.asarray(r.polygon.exterior.coords)
            top = r.room_id == best
            ax.plot(
                xy[:, 0], xy[:, 1], color="black" if top else "white", linewidth=2.0 if top else 0.8
            )
            p = r.polygon.representative_point()
            s = scores.get(r.room_id)
            ax.text(
                p.x,
                p.y,
                f"{r.label}\n{'-' if s is None else f'{s:.2f}'}",
                ha="center",
                va="center",
                fontsize=8,
                fontweight="bold" if top else "normal",
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "alpha": 0.75, "lw": 0},
            )
        for t in (t for t in bundle.transitions if t.level == lvl and not t.polygon.is_empty):
            c = t.polygon.centroid
            ax.plot(
                [c.x], [c.y], marker="D", color=DOOR_COLOR, markersize=4, markeredgecolor="white"
            )
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f'"{query}" · level {lvl}', fontsize=11)
    if scores:
        vals = list(scores.values())
        sm = ScalarMappable(norm=Normalize(min(vals), max(vals)), cmap="viridis")
        fig.colorbar(sm, ax=list(axes), shrink=0.8, label="cosine similarity to the query")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight")
    plt.close(fig)
    return path


def _cell_image(
    ax, raster, points: np.ndarray, colors: np.ndarray, polygons: list, fill: np.ndarray
) -> None:
    """Draw the top view on the raster's grid: each cell takes the colour of its highest point
    (so walls show as grey lines), darkened where the density channel is high; cells without
    points take their room's colour (``polygons`` with ``fill`` RGB rows), others stay white."""
    from questmaps.segment.polygons import polygon_to_mask

    g = raster.grid
    cr = np.floor(g.world_to_pixel(points[:, :2])).astype(np.int64)
    ok = (cr[:, 0] >= 0) & (cr[:, 0] < g.width) & (cr[:, 1] >= 0) & (cr[:, 1] < g.height)
    order = np.flatnonzero(ok)[np.argsort(points[ok, 2])]  # higher points written last, so they win
    img = np.ones((g.height, g.width, 3))
    for poly, c in zip(polygons, fill):  # under the points: sparse scans leave no holes in rooms
        img[polygon_to_mask(poly, g)] = c
    img[cr[order, 1], cr[order, 0]] = colors[order]
    shade = (
        1.0 - 0.35 * np.sqrt(np.clip(raster.density, 0, 1))[..., None]
    )  # dense cells (walls) darker
    filled = np.zeros(g.shape, bool)
    filled[cr[ok, 1], cr[ok, 0]] = True
    img[filled] = img[filled] * shade[filled]
    extent = (g.origin_x, g.origin_x + g.width * g.cell, g.origin_y, g.origin_y + g.height * g.cell)
    ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")


def _point_levels(bundle: MapBundle) -> np.ndarray:
    """int (M,) level of each stored point: its room's level, else the highest floor below it."""
    if bundle.points is None or len(bundle.points) == 0:
        return np.zeros(0, np.int64)
    from questmaps.objects.assign import object_levels

    lvl = object_levels(bundle.points, bundle.levels).astype(np.int64)
    room_level = {r.room_id: r.level for r in bundle.rooms}
    for rid, lv in room_level.items():
        lvl[bundle.point_rooms == rid] = lv
    return lvl
