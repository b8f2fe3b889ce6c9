"""The per-scene evaluation picture: predicted room / transition masks against GT outlines.

Left panel: the input channels (density grey, ceiling slice blue, floor slice green, both cyan).
Right panel: predicted rooms as coloured masks with their scores, predicted transitions in red,
GT room outlines in black and GT transition outlines in orange, all over the density channel.
Drawn in world metres (x right, y up) through the raster grid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from questmaps.io.atomic import atomic_path
from questmaps.metrics.segmentation import SceneMasks
from questmaps.raster.grid import Raster
from questmaps.segment.types import Segmentation

GT_ROOM_COLOR = "black"
GT_TRANSITION_COLOR = "#ff7f0e"
PRED_TRANSITION_RGB = np.array([0.84, 0.15, 0.16])


def channel_image(raster: Raster) -> np.ndarray:
    """float (H, W, 3) RGB of the three channels: D as grey, O_ceiling blue, O_floor green."""
    d = np.sqrt(np.clip(raster.density, 0, 1))
    rgb = np.repeat((0.15 + 0.6 * d)[..., None], 3, axis=2)
    rgb[raster.o_ceiling] = [0.2, 0.35, 0.95]
    rgb[raster.o_floor] = [0.2, 0.75, 0.3]
    rgb[raster.o_ceiling & raster.o_floor] = [0.1, 0.75, 0.85]
    return rgb


def prediction_image(raster: Raster, pred: Segmentation, *, alpha: float = 0.55) -> np.ndarray:
    """float (H, W, 3) RGB: predicted room masks tinted per room, transitions red, over density."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    # tab20 without its reds (transitions are red) and greys (the density is grey).
    palette = [np.array(cmap(i)[:3]) for i in range(20) if i not in (6, 7, 14, 15)]
    d = np.sqrt(np.clip(raster.density, 0, 1))
    rgb = np.repeat((1.0 - 0.7 * d)[..., None], 3, axis=2)
    for k, room in enumerate(pred.rooms):
        color = palette[(k * 5) % len(palette)]
        rgb[room.mask] = (1 - alpha) * rgb[room.mask] + alpha * color
    for t in pred.transitions:
        rgb[t.mask] = PRED_TRANSITION_RGB
    return rgb


def plot_segmentation(
    raster: Raster,
    pred: Segmentation,
    path: str | Path,
    *,
    gt: SceneMasks | None = None,
    title: str = "",
    dpi: int = 110,
) -> Path:
    """Write the two-panel PNG for one scene level to ``path`` (atomically). Returns ``path``.

    raster: the level's channels; pred: the segmenter's output on ``raster.grid``; gt: GT masks on
    the same grid (outlines drawn when given); title: text above the panels (e.g. scene id, metrics).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = raster.grid
    extent = (g.origin_x, g.origin_x + g.width * g.cell, g.origin_y, g.origin_y + g.height * g.cell)
    xs, ys = g.cell_centers()
    aspect = g.height / max(g.width, 1)
    fig, (ax_in, ax_out) = plt.subplots(1, 2, figsize=(13, max(3.5, 6.2 * aspect + 0.8)))
    ax_in.imshow(channel_image(raster), origin="lower", extent=extent, interpolation="nearest")
    ax_in.set_title("input: D (grey), O_ceiling (blue), O_floor (green), both (cyan)", fontsize=9)
    ax_out.imshow(prediction_image(raster, pred), origin="lower", extent=extent, interpolation="nearest")
    if gt is not None:
        for masks, color, width in ((gt.rooms, GT_ROOM_COLOR, 1.0), (gt.transitions, GT_TRANSITION_COLOR, 1.2)):
            for m in masks:
                # Outlined within the mask's bounding box and a cell round it: the same line as on the
                # whole grid, without a full-size float copy per instance (a large floor's 200 GT
                # masks took gigabytes, kept by the figure until it closed).
                rows, cols = np.nonzero(m.any(axis=1))[0], np.nonzero(m.any(axis=0))[0]
                if not len(rows):
                    continue
                r = slice(max(rows[0] - 1, 0), rows[-1] + 2)
                c = slice(max(cols[0] - 1, 0), cols[-1] + 2)
                ax_out.contour(xs[c], ys[r], m[r, c].astype(float), levels=[0.5], colors=color, linewidths=width)
    for room in pred.rooms:
        rows, cols = np.nonzero(room.mask)
        if len(rows):
            # Label at the cell nearest the centroid, so the text sits inside L-shaped rooms.
            k = np.argmin((rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2)
            ax_out.text(xs[cols[k]], ys[rows[k]], f"R{room.room_id} {room.score:.2f}", fontsize=7,
                        ha="center", va="center", bbox={"fc": "white", "alpha": 0.7, "pad": 1, "lw": 0})
    for t in pred.transitions:
        rows, cols = np.nonzero(t.mask)
        if len(rows):
            ax_out.text(xs[int(cols.mean())], ys[int(rows.mean())], f"{t.score:.2f}", fontsize=6,
                        color="#7f0000", ha="left", va="bottom")
    n_gt = "" if gt is None else f" vs GT {len(gt.rooms)} rooms / {len(gt.transitions)} transitions"
    ax_out.set_title(
        f"{pred.method or 'prediction'}: {len(pred.rooms)} rooms / {len(pred.transitions)} transitions"
        f"{n_gt}\nGT rooms black, GT transitions orange, predicted transitions red",
        fontsize=9,
    )
    for ax in (ax_in, ax_out):
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path
