"""A preview of {D, O_ceiling, O_floor}: the three channels side by side, ground truth over them.

Styled after the channels of the paper's pipeline figure: the density map in grey on black, the
ceiling slice in blue and the floor slice in green. Rows are flipped so world +y points up.
Ground-truth rooms are outlined (one colour per room, labelled on the density panel) and
transitions are filled in translucent red, on every panel, so doorways can be checked against
the channels: an open doorway under a lintel is free in O_floor and occupied in O_ceiling.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from questmaps.io.atomic import atomic_path
from questmaps.raster.grid import Raster
from questmaps.scene import Scene

CEILING_RGB = np.array([70, 130, 255], np.float32)
FLOOR_RGB = np.array([60, 220, 90], np.float32)
TRANSITION_RGBA = (255, 40, 40, 110)
TRANSITION_EDGE = (255, 60, 60, 255)
DENSITY_GAIN = 1000.0
ROOM_ALPHA = 170
PANEL_TARGET_PX = 420  # panels smaller than this are scaled up by an integer factor
HEADER_PX = 36
GAP_PX = 6


def _room_rgb(room_id: int) -> tuple[int, int, int]:
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    r, g, b, _ = cmap((room_id * 7) % 20)  # stride 7 (coprime with 20): neighbours contrast
    return int(r * 255), int(g * 255), int(b * 255)


def _font(size: int) -> ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def _channel_images(raster: Raster) -> list[np.ndarray]:
    """uint8 (H, W, 3) images of D, O_ceiling, O_floor, rows flipped (+y up)."""
    # Log scale: cells next to a scanner hold hundreds of times the points of a far wall.
    d = np.log1p(DENSITY_GAIN * np.clip(raster.density, 0.0, 1.0)) / np.log1p(DENSITY_GAIN)
    gray = np.repeat((d * 255.0)[..., None], 3, axis=2)
    ceiling = raster.o_ceiling[..., None] * CEILING_RGB
    floor = raster.o_floor[..., None] * FLOOR_RGB
    return [np.flipud(np.clip(a, 0, 255).astype(np.uint8)) for a in (gray, ceiling, floor)]


def _to_panel_px(raster: Raster, xy: np.ndarray, scale: int) -> list[tuple[float, float]]:
    """World XY (n, 2) -> panel pixels (x right, y down) at integer ``scale``."""
    cr = raster.grid.world_to_pixel(raster.levelled_xy(xy))
    px = cr[:, 0] * scale
    py = (raster.grid.height - cr[:, 1]) * scale
    return list(zip(px.tolist(), py.tolist(), strict=True))


def _draw_gt(
    draw: ImageDraw.ImageDraw, raster: Raster, scene: Scene, scale: int, *, labels: bool
) -> None:
    for t in scene.transitions:
        if t.level != raster.level or t.polygon.is_empty:
            continue
        pts = _to_panel_px(raster, np.asarray(t.polygon.exterior.coords), scale)
        draw.polygon(pts, fill=TRANSITION_RGBA, outline=TRANSITION_EDGE)
    font = _font(max(10, 3 * scale + 8))
    for room in scene.rooms:
        if room.level != raster.level or room.polygon.is_empty:
            continue
        rgb = _room_rgb(room.room_id)
        for ring in [room.polygon.exterior, *room.polygon.interiors]:
            pts = _to_panel_px(raster, np.asarray(ring.coords), scale)
            draw.line(pts, fill=(*rgb, ROOM_ALPHA), width=max(1, scale // 2))
        if labels:
            rp = room.polygon.representative_point()
            (x, y), = _to_panel_px(raster, np.array([[rp.x, rp.y]]), scale)
            draw.text((x, y), room.label, fill=(*rgb, 255), font=font, anchor="mm",
                      stroke_width=2, stroke_fill=(0, 0, 0, 255))


def raster_preview(raster: Raster, scene: Scene | None = None) -> Image.Image:
    """An RGB picture of one level: D | O_ceiling | O_floor, with a header line.

    scene: when given and it has ground truth for ``raster.level``, room outlines (labelled on the
    D panel) and transition polygons are drawn over all three panels.
    """
    h, w = raster.grid.shape
    scale = max(1, PANEL_TARGET_PX // max(h, w))
    panels = []
    for i, img in enumerate(_channel_images(raster)):
        panel = Image.fromarray(img, "RGB").resize((w * scale, h * scale), Image.NEAREST)
        if scene is not None:
            overlay = Image.new("RGBA", panel.size, (0, 0, 0, 0))
            _draw_gt(ImageDraw.Draw(overlay), raster, scene, scale, labels=i == 0)
            panel = Image.alpha_composite(panel.convert("RGBA"), overlay).convert("RGB")
        panels.append(panel)
    pw, ph = panels[0].size
    canvas = Image.new("RGB", (3 * pw + 2 * GAP_PX, ph + HEADER_PX), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    font = _font(13)
    ceiling = f"{raster.ceiling_z:.2f} m" + (" (assumed)" if raster.height_assumed else "")
    title = (
        f"level {raster.level}: floor {raster.floor_z:.2f} m, ceiling {ceiling}; "
        f"cell {raster.grid.cell:g} m, {w} x {h}"
    )
    draw.text((3, 2), title, fill=(0, 0, 0), font=font)
    for i, (panel, name) in enumerate(zip(panels, ("D", "O_ceiling", "O_floor"), strict=True)):
        x = i * (pw + GAP_PX)
        canvas.paste(panel, (x, HEADER_PX))
        draw.text((x + 3, HEADER_PX // 2 + 1), name, fill=(0, 0, 0), font=font)
    return canvas


def save_raster_preview(path: str | Path, rasters: list[Raster], scene: Scene | None = None) -> Path:
    """Write the previews of ``rasters`` (one row per level, lowest first) as a PNG, atomically."""
    path = Path(path)
    images = [raster_preview(r, scene) for r in sorted(rasters, key=lambda r: r.level)]
    if not images:
        raise ValueError("no rasters to preview")
    width = max(im.width for im in images)
    canvas = Image.new("RGB", (width, sum(im.height for im in images) + GAP_PX * (len(images) - 1)),
                       (255, 255, 255))
    y = 0
    for im in images:
        canvas.paste(im, (0, y))
        y += im.height + GAP_PX
    with atomic_path(path) as tmp:
        canvas.save(tmp, format="PNG")
    return path
