"""The ``questmaps`` command: one function per verb, no logic (each calls the library)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from questmaps.errors import QuestmapsError

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)


def _fail(exc: QuestmapsError) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(exc.exit_code)


def _params(path: Path | None, section: str) -> dict:
    from questmaps.params import load_section

    return load_section(path, section)


@app.command()
def synth(
    out: Path = typer.Option(..., "--out", help="Folder for the scene folders and scenes.parquet"),
    scenes: int = typer.Option(20, "--scenes", min=1, help="Number of houses"),
    seed: int = typer.Option(0, "--seed", help="First seed; scene k uses seed + k"),
    params: Optional[Path] = typer.Option(None, "--params", help="params.yaml (synth section)"),
) -> None:
    """Generate synthetic scanned houses with ground truth."""
    from questmaps.synth.generate import generate_dataset

    try:
        cfg = _params(params, "synth")
        for key in ("out", "scenes", "seed"):  # given on the command line
            cfg.pop(key, None)
        generate_dataset(out, n_scenes=scenes, seed=seed, **cfg)
    except QuestmapsError as exc:
        _fail(exc)


@app.command()
def rasterize(
    scenes_dir: Path = typer.Argument(..., help="A scene folder, or a folder of scene folders"),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default: SCENES_DIR/rasters)"),
    params: Optional[Path] = typer.Option(None, "--params", help="params.yaml (raster section)"),
    preview: bool = typer.Option(True, help="Write a PNG preview per scene"),
) -> None:
    """Rasterise scenes into {D, O_ceiling, O_floor} (+ metadata and PNG previews)."""
    from questmaps.rasterize_scenes import rasterize_dataset

    try:
        cfg = _params(params, "raster")
        rasterize_dataset(scenes_dir, out=out, preview=preview, **cfg)
    except QuestmapsError as exc:
        _fail(exc)


def main() -> None:  # pragma: no cover - entry point
    try:
        app()
    except QuestmapsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
