"""The demo: a synthetic house -> a map -> three queries -> pictures, all under one folder.

::

    <out>/
      scene/                    the generated house (scene folder, with ground truth)
      bundle/                   its map bundle (overview.png and rooms.ply inside)
      heatmap_<query>.png       one similarity heatmap per query (blue -> green -> yellow)
      query_<query>.ply         the first query's cloud coloured by similarity
      answers.json              the three answers (rooms, scores, objects, the route)

It uses the shipped checkpoints when they exist and says plainly what stood in when they do not
(the geometric segmenter, the untrained averaged-embedding labeler).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from questmaps.io.atomic import atomic_path

DEMO_QUERIES = ("a place to cook", "somewhere to sleep", "where can I wash my hands")


@dataclass
class DemoResult:
    """Where the demo wrote things and what it found; answers: a ``topomap.answer`` per query."""

    out: Path
    bundle: Path
    overview: Path
    heatmaps: list[Path]
    ply: Path | None
    answers: list[dict] = field(default_factory=list)
    segmenter: str = ""
    labeler: str = ""


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")[:40] or "query"


def run_demo(
    out: str | Path,
    *,
    seed: int = 7,
    queries: tuple[str, ...] = DEMO_QUERIES,
    heldout_styles: tuple[str, ...] = (),
    min_rooms: int = 6,
    max_rooms: int = 10,
    segmenter: str | None = None,
    raster_params: dict | None = None,
    segmenter_params: dict | None = None,
    console=None,
) -> DemoResult:
    """Generate house ``seed`` (one storey, ``min_rooms``..``max_rooms`` rooms, never a style in
    ``heldout_styles``), map it, run ``queries`` (the last one routed from the first answer's
    room), write the pictures and print where everything is.

    segmenter: ``maskrcnn`` (default), ``hybrid``, ``geometric`` or ``gt``; the first two fall back
    to ``geometric`` (and say so) when ``models/segmenter-compact-multi.pt`` is missing.
    raster_params / segmenter_params: params.yaml sections for ``map_scene`` (defaults: None). console: a rich Console (default: a new one on stdout).
    """
    from rich.console import Console

    from questmaps.io.scene_folder import write_scene
    from questmaps.mapping import DEFAULT_SEGMENTER_CHECKPOINT, map_scene, summary_table
    from questmaps.synth.generate import generate_scene
    from questmaps.topomap import TopoMap, answer, answer_table
    from questmaps.viz.heatmap import plot_heatmap
    from questmaps.viz.ply import write_query_ply

    console = console or Console()
    out = Path(out)
    segmenter = segmenter or "maskrcnn"
    if segmenter in ("maskrcnn", "hybrid") and not DEFAULT_SEGMENTER_CHECKPOINT.is_file():
        segmenter = "geometric"
        console.print(
            f"[yellow]models/{DEFAULT_SEGMENTER_CHECKPOINT.name} not found: rooms come "
            "from the geometric segmenter (no model)[/yellow]"
        )
    console.print(f"building synthetic house {seed} ...")
    scene = generate_scene(
        seed,
        min_rooms=min_rooms,
        max_rooms=max_rooms,
        two_storey_share=0.0,
        heldout_styles=tuple(heldout_styles),
        scene_id=f"demo_{seed}",
    )
    scene_dir = write_scene(scene, out / "scene")
    summary = map_scene(scene_dir, out=out / "bundle", segmenter=segmenter, raster_params=raster_params,
                        segmenter_params=segmenter_params)
    console.print(summary_table(summary))

    tm = TopoMap.load(out / "bundle")
    answers, heatmaps, ply = [], [], None
    for i, q in enumerate(queries):
        start = answers[0]["rooms"][0]["room_id"] if i == len(queries) - 1 and answers else None
        result = answer(tm, q, top_k=3, from_room=start)
        answers.append(result)
        console.print(answer_table(result))
        scores = tm.room_scores(q)
        heatmaps.append(plot_heatmap(tm.bundle, scores, out / f"heatmap_{_slug(q)}.png", query=q))
        if i == 0:
            ply = write_query_ply(tm.bundle, scores, out / f"query_{_slug(q)}.ply")
    with atomic_path(out / "answers.json") as tmp:
        tmp.write_text(json.dumps(answers, indent=2))

    res = DemoResult(
        out=out,
        bundle=out / "bundle",
        overview=out / "bundle" / "overview.png",
        heatmaps=heatmaps,
        ply=ply,
        answers=answers,
        segmenter=summary.segmenter,
        labeler=summary.labeler,
    )
    console.print(f"models: segmenter = {res.segmenter}; labeler = {res.labeler}")
    console.print(f"overview: {res.overview}")
    for h in heatmaps:
        console.print(f"heatmap:  {h}")
    console.print(f"3D (PLY): {ply}  and  {out / 'bundle' / 'rooms.ply'}")
    console.print(f"answers:  {out / 'answers.json'}")
    return res
