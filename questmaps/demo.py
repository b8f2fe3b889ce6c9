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

from questmaps.config import Config, load_config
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
    config: Config | None = None,
    seed: int | None = None,
    queries: tuple[str, ...] = DEMO_QUERIES,
    min_rooms: int = 6,
    max_rooms: int = 10,
    console=None,
) -> DemoResult:
    """Generate house ``seed`` (default ``config.map.demo_seed``; one storey, ``min_rooms``..
    ``max_rooms`` rooms, never a style held out of training in ``config.synth.heldout_styles``),
    map it as ``questmaps map`` does with ``config`` (``load_config()`` when None), run ``queries``
    (the last one routed from the first answer's room), write the pictures and print where
    everything is. A Mask R-CNN segmenter whose checkpoint is missing falls back to ``geometric``
    (and says so). console: a rich Console (default: a new one on stdout).
    """
    from rich.console import Console

    from questmaps.io.scene_folder import write_scene
    from questmaps.pipeline import map_scene, summary_table
    from questmaps.segment.build import default_segmenter_checkpoint
    from questmaps.synth.generate import generate_scene
    from questmaps.topomap.query import TopoMap, answer, answer_table
    from questmaps.viz.heatmap import plot_heatmap
    from questmaps.viz.ply import write_query_ply

    console = console or Console()
    config = config if config is not None else load_config()
    seed = config.map.demo_seed if seed is None else seed
    out = Path(out)
    segmenter = config.map.segmenter
    checkpoint = default_segmenter_checkpoint(config)
    if segmenter in ("maskrcnn", "hybrid") and not checkpoint.is_file():
        segmenter = "geometric"
        console.print(
            f"[yellow]models/{checkpoint.name} not found: rooms come "
            "from the geometric segmenter (no model)[/yellow]"
        )
    console.print(f"building synthetic house {seed} ...")
    scene = generate_scene(
        seed,
        min_rooms=min_rooms,
        max_rooms=max_rooms,
        two_storey_share=0.0,
        heldout_styles=tuple(config.synth.heldout_styles),
        scene_id=f"demo_{seed}",
    )
    scene_dir = write_scene(scene, out / "scene")
    summary = map_scene(scene_dir, out=out / "bundle", config=config, segmenter=segmenter)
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
