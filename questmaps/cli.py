"""The ``questmaps`` command: one function per verb, no logic (each calls the library)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from questmaps.errors import InputError, QuestmapsError

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)


def _fail(exc: QuestmapsError) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(exc.exit_code)


def _config(path: Path | None):
    """The typed params (``questmaps.config``): ``path``, else the repository's params.yaml, else
    the built-in defaults."""
    from questmaps.config import load_config

    return load_config(path)


@app.command()
def synth(
    out: Path = typer.Option(..., "--out", help="Folder for the scene folders and scenes.parquet"),
    scenes: int = typer.Option(20, "--scenes", min=1, help="Number of houses"),
    seed: int = typer.Option(0, "--seed", help="First seed; scene k uses seed + k"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (synth section)"),
) -> None:
    """Generate synthetic scanned houses with ground truth."""
    from questmaps.synth.generate import dataset_settings, generate_dataset

    try:
        generate_dataset(out, n_scenes=scenes, seed=seed, **dataset_settings(_config(params).synth))
    except QuestmapsError as exc:
        _fail(exc)


@app.command()
def rasterize(
    scenes_dir: Path = typer.Argument(..., help="A scene folder, or a folder of scene folders"),
    out: Path | None = typer.Option(None, "--out", help="Output folder (default: SCENES_DIR/rasters)"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (raster section)"),
    preview: bool = typer.Option(True, help="Write a PNG preview per scene"),
) -> None:
    """Rasterise scenes into {D, O_ceiling, O_floor} (+ metadata and PNG previews)."""
    from dataclasses import asdict

    from questmaps.raster.scenes import rasterize_dataset

    try:
        rasterize_dataset(scenes_dir, out=out, preview=preview, **asdict(_config(params).raster))
    except QuestmapsError as exc:
        _fail(exc)


@app.command()
def frames(
    path: Path = typer.Argument(..., help="A generated scene folder, or a dataset folder (scenes.parquet)"),
    splits: str | None = typer.Option(None, "--splits", help="Only these splits, e.g. train,val (datasets)"),
    force: bool = typer.Option(False, "--force", help="Render again even when the frames are up to date"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (frames section)"),
) -> None:
    """Render posed RGB-D frames (colour, depth, instance ids) of generated scenes into frames/."""
    from rich.console import Console
    from rich.table import Table

    from questmaps.synth.render_folders import render_dataset_frames, render_scene_folder

    try:
        cfg = _config(params).frames
        if (path / "scenes.parquet").is_file():
            wanted = tuple(s.strip() for s in splits.split(",")) if splits else None
            rows = render_dataset_frames(path, config=cfg, splits=wanted).to_dict("records")
        else:
            rows = [render_scene_folder(path, config=cfg, force=force)]
        table = Table("scene", "frames", "seconds", "rendered", title=f"frames of {path}")
        for r in rows:
            table.add_row(str(r["scene_id"]), str(r["n_frames"]), f"{r['seconds']:.1f}", str(r["rendered"]))
        Console().print(table)
    except QuestmapsError as exc:
        _fail(exc)


@app.command()
def objects(
    path: Path = typer.Argument(..., metavar="SCENE_OR_FRAMES", help="A scene folder with frames/, or a frames folder"),
    out: Path = typer.Option(..., "--out", help="Objects table to write (Parquet); object_points.npz goes beside it"),
    masks: str | None = typer.Option(None, "--masks", help="render | provided | sam (default: params detections.masks)"),
    masks_folder: Path | None = typer.Option(None, "--masks-folder", help="provided masks: <frame id>.png instance images"),
    sam_checkpoint: Path | None = typer.Option(None, "--sam-checkpoint", help="sam masks: the checkpoint file"),
    features: str | None = typer.Option(None, "--features", help="caption | clip (default: params detections.features)"),
    clip_weights: Path | None = typer.Option(None, "--clip-weights", help="clip features: open_clip weights file"),
    progress: bool = typer.Option(True, help="Show a progress bar over the frames"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (detections and object_map sections)"),
) -> None:
    """Fuse posed RGB-D frames into a 3D object map (ConceptGraphs-style) and write its objects table."""
    from dataclasses import replace

    from questmaps.objects.export import object_map_for_folder

    try:
        _quiet_model_loading()
        config = _config(params)
        det = config.detections
        det = replace(det, masks=masks or det.masks, features=features or det.features,
                      provided=replace(det.provided, folder=str(masks_folder) if masks_folder else det.provided.folder),
                      sam=replace(det.sam, checkpoint=str(sam_checkpoint) if sam_checkpoint else det.sam.checkpoint),
                      clip=replace(det.clip, weights=str(clip_weights) if clip_weights else det.clip.weights))
        res = object_map_for_folder(path, config=config.object_map, detect=det, out=out, progress=progress,
                                    runtime=config.map.runtime)
        fr, dt = res.frames, res.detect
        skipped = ", ".join(f"{k} {v}" for k, v in fr.skipped.items()) or "none"
        dropped = ", ".join(f"{k} {v}" for k, v in dt.dropped.items()) or "none"
        typer.echo(f"frames: {fr.read} read of {fr.listed} (skipped: {skipped})")
        typer.echo(f"masks: {dt.masks}, kept {dt.kept} (dropped: {dropped})")
        typer.echo(f"wrote {out}: {len(res.records)} objects ({res.embedder})")
    except QuestmapsError as exc:
        _fail(exc)


@app.command("objects-import")
def objects_import(
    kind: str = typer.Argument(..., help="conceptgraphs | scannet | boxes"),
    source: Path = typer.Argument(..., help="conceptgraphs: pcd_saves/*.pkl.gz; scannet: the scans folder; boxes: CSV/Parquet"),
    scene: str | None = typer.Option(None, "--scene", help="scannet: the scene id (sceneXXXX_XX)"),
    out: Path = typer.Option(..., "--out", help="Objects table to write (Parquet)"),
    reembed: bool = typer.Option(False, "--reembed", help="conceptgraphs: embed the class names with the sentence "
                                 "encoder instead of keeping the saved CLIP features"),
) -> None:
    """Import an object map you already have (ConceptGraphs save, ScanNet instances, a box table)."""
    from questmaps.embed import build_text_embedder
    from questmaps.objects.importers import (
        read_box_table,
        read_conceptgraphs_map,
        read_scannet_instances,
    )
    from questmaps.objects.records import write_object_records

    try:
        _quiet_model_loading()
        runtime = _config(None).map.runtime
        if kind == "conceptgraphs":
            emb = build_text_embedder("minilm", runtime=runtime) if reembed else None
            records = read_conceptgraphs_map(source, text_embedder=emb)
            name = emb.name if emb is not None else "open_clip:ViT-H-14"
        elif kind in ("scannet", "boxes"):
            emb = build_text_embedder("minilm", runtime=runtime)
            if kind == "scannet":
                if not scene:
                    raise InputError("scannet needs --scene SCENE_ID", source)
                records = read_scannet_instances(source, scene, text_embedder=emb)
            else:
                records = read_box_table(source, text_embedder=emb)
            name = emb.name
        else:
            raise InputError(f"unknown object map kind {kind!r} (conceptgraphs | scannet | boxes)")
        write_object_records(records, out, embedder=name)
        typer.echo(f"wrote {out}: {len(records)} objects ({name})")
    except QuestmapsError as exc:
        _fail(exc)


@app.command("train-segmenter")
def train_segmenter(
    scenes: Path = typer.Option(..., "--scenes", help="Folder of scene folders (+ scenes.parquet with a split column)"),
    out: Path = typer.Option(..., "--out", help="Checkpoint file to write, e.g. models/segmenter-compact-multi.pt"),
    extra_scenes: list[Path] = typer.Option(
        [], "--extra-scenes", help="Another dataset whose train scenes are added (repeatable; validation stays on --scenes)"),
    profile: str | None = typer.Option(None, "--profile", help="compact | paper (default: params.yaml)"),
    mode: str | None = typer.Option(None, "--mode", help="multi | single (default: params.yaml)"),
    epochs: int | None = typer.Option(None, "--epochs", min=1),
    batch_size: int | None = typer.Option(None, "--batch-size", min=1),
    lr: float | None = typer.Option(None, "--lr"),
    seed: int | None = typer.Option(None, "--seed"),
    image_size: int | None = typer.Option(None, "--image-size", min=32),
    time_limit: float | None = typer.Option(None, "--time-limit", help="Stop after the epoch past this many seconds"),
    threads: int | None = typer.Option(None, "--threads", min=1, help="torch CPU threads"),
    max_scenes: int | None = typer.Option(None, "--max-scenes", min=1, help="Use only the first N training scenes"),
    weights: Path | None = typer.Option(None, "--weights", help="Detector weights to start from"),
    backbone_weights: Path | None = typer.Option(None, "--backbone-weights", help="Backbone state dict (e.g. ResNet-50)"),
    resume: bool = typer.Option(True, help="Resume from OUT.state.pt when it exists"),
    mlflow: bool = typer.Option(True, help="Log the run to MLflow"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (segmenter + raster sections)"),
) -> None:
    """Train the Mask R-CNN room/transition segmenter and write its checkpoint."""
    from questmaps.segment.maskrcnn.train import train_from_config

    try:
        config = _config(params)
        path = train_from_config(
            scenes_dir=scenes, out=out, segmenter=config.segmenter, raster=config.raster,
            profile=profile, mode=mode, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed,
            image_size=image_size, time_limit_s=time_limit, num_threads=threads, max_scenes=max_scenes,
            weights=weights, backbone_weights=backbone_weights, resume=resume, mlflow_run=mlflow,
            extra_scenes_dirs=list(extra_scenes),
        )
        typer.echo(f"wrote {path}")
    except QuestmapsError as exc:
        _fail(exc)


@app.command("evaluate-segmenter")
def evaluate_segmenter(
    scenes_dir: Path = typer.Argument(..., help="Dataset folder (scene folders + scenes.parquet), or one scene"),
    segmenter: str = typer.Option(
        "maskrcnn", "--segmenter",
        help="maskrcnn (what `questmaps map` runs) | multi | single | tta | hybrid | geometric "
             "(the DVC evaluate stages of the same names)"),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="Mask R-CNN checkpoint (default: the config's)"),
    align: bool = typer.Option(True, help="Turn levels onto their walls' axes when segmenter.align.enabled"),
    out: Path = typer.Option(..., "--out", help="Metrics JSON to write, e.g. metrics/segmenter_geometric.json"),
    pictures: Path | None = typer.Option(None, "--pictures", help="Folder for per-scene PNGs and per_scene.csv"),
    split: str = typer.Option("test", "--split", help="Split of scenes.parquet to use ('all': every scene)"),
    max_scenes: int | None = typer.Option(None, "--max-scenes", min=1, help="Only the first N scenes"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (segmenter + raster sections)"),
) -> None:
    """Score a segmenter (AP@0.5, P/R/F1 for rooms and transitions) on a split of generated scenes."""
    from dataclasses import asdict

    from questmaps.segment.build import build_evaluated_segmenter
    from questmaps.segment.evaluate import evaluate_segmenter as run_evaluation

    try:
        config = _config(params)
        seg, operating = build_evaluated_segmenter(config, segmenter, align=align, checkpoint=checkpoint)
        res = run_evaluation(
            segmenter=seg, scenes_dir=scenes_dir, out_metrics=out, out_dir=pictures,
            split=None if split == "all" else split, raster_params=asdict(config.raster),
            max_scenes=max_scenes, name=segmenter, operating_threshold=operating,
        )
        keys = ("room_ap50", "transition_ap50", "room_f1", "transition_f1")
        typer.echo(f"wrote {out}: " + ", ".join(f"{k} {res[k]}" for k in keys) + f" ({res['n_scenes']} scenes)")
    except QuestmapsError as exc:
        _fail(exc)


@app.command("train-labeler")
def train_labeler(
    out: Path = typer.Option(..., "--out", help="Checkpoint to write, e.g. models/labeler-compact-contrastive.pt"),
    scenes: Path | None = typer.Option(None, "--scenes", help="Dataset folder (scene folders + scenes.parquet)"),
    variant: str | None = typer.Option(None, "--variant", help="contrastive | logits | averaged | statistical | embedding | gnn"),
    profile: str | None = typer.Option(None, "--profile", help="compact | paper (default: params.yaml)"),
    epochs: int | None = typer.Option(None, "--epochs", min=1),
    lr: float | None = typer.Option(None, "--lr"),
    extra_rooms: int | None = typer.Option(None, "--extra-rooms", min=0, help="Furnished training rooms added"),
    seed: int | None = typer.Option(None, "--seed"),
    clip_weights: Path | None = typer.Option(None, "--clip-weights", help="open_clip weights (embedder: clip)"),
    threads: int = typer.Option(1, "--threads", min=1, help="torch CPU threads"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (labeler section)"),
) -> None:
    """Train one room-labeler variant (or baseline) on tagged synthetic rooms and write its checkpoint."""
    import torch

    from questmaps.label.train import train_from_config

    try:
        torch.set_num_threads(threads)
        cli = {"variant": variant, "profile": profile, "epochs": epochs, "lr": lr, "extra_rooms": extra_rooms,
               "seed": seed}
        path = train_from_config(_config(params).labeler, scenes_dir=scenes, out=out, clip_weights=clip_weights,
                                 overrides=cli)
        typer.echo(f"wrote {path}")
    except QuestmapsError as exc:
        _fail(exc)


@app.command("evaluate-labeler")
def evaluate_labeler(
    checkpoints: list[Path] = typer.Argument(..., help="Labeler checkpoints (one per variant)"),
    scenes: Path | None = typer.Option(None, "--scenes", help="Dataset folder (scene folders + scenes.parquet)"),
    out: Path = typer.Option(..., "--out", help="Metrics JSON to write, e.g. metrics/labeler.json"),
    report_dir: Path = typer.Option(Path("metrics/labeler"), "--report-dir", help="Per-class tables, confusion PNGs"),
    split: str = typer.Option("test", "--split"),
    furnished_test_rooms: int | None = typer.Option(None, "--furnished-test-rooms", min=0),
    llm_path: Path | None = typer.Option(None, "--llm-path", help="Local causal LM folder (zero-shot baseline)"),
    clip_weights: Path | None = typer.Option(None, "--clip-weights", help="open_clip weights (clip checkpoints)"),
    mlflow: bool = typer.Option(True, help="Log the results to MLflow"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (labeler section)"),
) -> None:
    """Score labeler checkpoints (P/R/F1, mAP, rare classes) on the test rooms, as in Table II."""
    from questmaps.label.evaluate import evaluate_labeler as run_evaluation

    try:
        from dataclasses import asdict

        cfg = _config(params).labeler
        n_extra = furnished_test_rooms if furnished_test_rooms is not None else cfg.furnished_test_rooms
        res = run_evaluation(checkpoints=checkpoints, scenes_dir=scenes, out_metrics=out, out_dir=report_dir,
                             split=split, seed=cfg.seed, furnished_test_rooms=n_extra,
                             llm_path=llm_path, clip_weights=clip_weights, tagger=asdict(cfg.tagger), track=mlflow)
        for v in res["variants"]:
            s = res[v]
            shown = s.get("status") or " ".join(f"{k} {s[k]:.3f}" for k in ("precision", "recall", "f1", "map"))
            typer.echo(f"{v:12s} {shown}")
        typer.echo(f"wrote {out}")
    except QuestmapsError as exc:
        _fail(exc)


def _quiet_model_loading() -> None:
    # Nothing reaches for a model hub (the bundled sentence encoder reads its package folder and
    # imports no transformers; other models may).
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")


@app.command("map")
def map_(
    input_path: Path = typer.Argument(..., metavar="INPUT", help="A point-cloud file or a scene folder"),
    out: Path = typer.Option(..., "--out", help="Folder for the map bundle"),
    objects: Path | None = typer.Option(None, "--objects", help="Objects table (Parquet: centroid, caption[, embedding])"),
    segmenter: str | None = typer.Option(None, "--segmenter", help="hybrid | maskrcnn | geometric | gt (default: params map.segmenter)"),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="Segmenter checkpoint (maskrcnn)"),
    labeler: Path | None = typer.Option(None, "--labeler", help="Room labeler checkpoint"),
    model: str | None = typer.Option(None, "--model", help="Segmenter from the MLflow registry: models:/NAME@ALIAS"),
    labeler_model: str | None = typer.Option(None, "--labeler-model", help="Labeler from the registry: models:/NAME@ALIAS"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (map, raster and segmenter sections)"),
    pictures: bool = typer.Option(True, help="Write overview.png and rooms.ply into the bundle"),
    units: str = typer.Option("auto", "--units", help="Units of a point-cloud file: auto | m | mm"),
) -> None:
    """Map one scene: levels, raster, rooms and doorways, objects, labels -> a queryable bundle."""
    from rich.console import Console

    from questmaps.pipeline import map_scene, summary_table

    try:
        _quiet_model_loading()
        if model or labeler_model:
            from questmaps.registry import resolve_checkpoint

            checkpoint = resolve_checkpoint(model) if model else checkpoint
            labeler = resolve_checkpoint(labeler_model) if labeler_model else labeler
        summary = map_scene(
            input_path, out=out, config=_config(params), segmenter=segmenter, checkpoint=checkpoint,
            labeler_checkpoint=labeler, objects=objects, pictures=pictures, units=units,
        )
        Console().print(summary_table(summary))
    except QuestmapsError as exc:
        _fail(exc)


@app.command("map-many")
def map_many(
    scans_dir: Path = typer.Argument(..., help="A folder of scans: scene folders and/or point-cloud files"),
    out: Path = typer.Option(..., "--out", help="Folder for the bundles (one per scan: OUT/<scan name>/)"),
    scheduler: str | None = typer.Option(None, "--scheduler", envvar="QUESTMAPS_DASK_SCHEDULER",
                                         help="Dask scheduler address (tcp://host:8786) whose workers map"),
    workers: int = typer.Option(2, "--workers", min=1, help="Without --scheduler: local Dask workers (1: one after another)"),
    processes: bool = typer.Option(False, "--processes/--threads",
                                   help="Local workers as processes, or as threads of this process (quicker to start)"),
    segmenter: str | None = typer.Option(None, "--segmenter", help="hybrid | maskrcnn | geometric | gt (default: params map.segmenter)"),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="Segmenter checkpoint (maskrcnn)"),
    labeler: Path | None = typer.Option(None, "--labeler", help="Room labeler checkpoint"),
    model: str | None = typer.Option(None, "--model", help="Segmenter from the MLflow registry: models:/NAME@ALIAS"),
    labeler_model: str | None = typer.Option(None, "--labeler-model", help="Labeler from the registry: models:/NAME@ALIAS"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (as for `questmaps map`)"),
    pictures: bool = typer.Option(True, help="Write overview.png and rooms.ply into each bundle"),
    units: str = typer.Option("auto", "--units", help="Units of point-cloud files: auto | m | mm"),
) -> None:
    """Map every scan of a folder in parallel (as `questmaps map` does each); skip finished ones."""
    from rich.console import Console

    from questmaps.pipeline.many import MapOptions, summary_table

    try:
        _quiet_model_loading()
        config = _config(params)
        if model or labeler_model:  # resolved once here: every worker maps with the same files
            from questmaps.registry import resolve_checkpoint

            checkpoint = resolve_checkpoint(model) if model else checkpoint
            labeler = resolve_checkpoint(labeler_model) if labeler_model else labeler
        from questmaps.pipeline.many_flow import map_many as run_many

        opts = MapOptions(segmenter=segmenter, checkpoint=str(checkpoint) if checkpoint else None,
                          labeler_checkpoint=str(labeler) if labeler else None, pictures=pictures, units=units)
        result = run_many(scans_dir, out, config=config, options=opts, scheduler=scheduler, workers=workers,
                          processes=processes)
        Console().print(summary_table(result, out))
    except QuestmapsError as exc:
        _fail(exc)
    if result.failed:
        raise typer.Exit(1)


@app.command()
def query(
    bundle: Path = typer.Argument(..., help="A map bundle folder (from `questmaps map`)"),
    text: str = typer.Argument(..., help='What to look for, e.g. "a place to cook"'),
    top_k: int = typer.Option(5, "--top-k", min=1, help="Number of rooms to list"),
    as_json: bool = typer.Option(False, "--json", help="Print JSON for programs"),
    from_room: str | None = typer.Option(None, "--from", help="Room id or label to route from"),
    heatmap: Path | None = typer.Option(None, "--heatmap", help="Write the similarity heatmap PNG here"),
    ply: Path | None = typer.Option(None, "--ply", help="Write the cloud coloured by similarity here"),
) -> None:
    """Rank the rooms of a map by similarity to a text query; optionally route there."""
    import json

    from rich.console import Console

    from questmaps.topomap.query import TopoMap, answer, answer_table

    try:
        _quiet_model_loading()
        tm = TopoMap.load(bundle, runtime=_config(None).map.runtime)
        result = answer(tm, text, top_k=top_k, from_room=from_room)
        if heatmap is not None or ply is not None:
            scores = tm.room_scores(text)
            if heatmap is not None:
                from questmaps.viz.heatmap import plot_heatmap

                result["heatmap"] = str(plot_heatmap(tm.bundle, scores, heatmap, query=text))
            if ply is not None:
                from questmaps.viz.ply import write_query_ply

                result["ply"] = str(write_query_ply(tm.bundle, scores, ply))
        if as_json:
            typer.echo(json.dumps(result, indent=2))
        else:
            Console().print(answer_table(result))
            for key in ("heatmap", "ply"):
                if key in result:
                    typer.echo(f"{key}: {result[key]}")
    except QuestmapsError as exc:
        _fail(exc)


@app.command()
def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Folder for the scene, bundle and pictures"),
    seed: int | None = typer.Option(None, "--seed", help="House seed (default: params map.demo_seed)"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (map section)"),
) -> None:
    """Build a synthetic house, map it, run three queries and write the pictures."""
    from questmaps.demo import run_demo

    try:
        _quiet_model_loading()
        run_demo(out, config=_config(params), seed=seed)
    except QuestmapsError as exc:
        _fail(exc)



@app.command()
def serve(
    bundle: Path = typer.Argument(..., help="A map bundle folder, or a folder of bundles"),
    host: str | None = typer.Option(None, "--host", help="Address to listen on (default: params serve.host, 127.0.0.1)"),
    port: int | None = typer.Option(None, "--port", help="Port (default: params serve.port, 8000)"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (serve section)"),
) -> None:
    """Open a map in the browser: floor plans, a query box, routes, objects and the 3D scan."""
    from questmaps.serve import serve as serve_map

    try:
        _quiet_model_loading()
        config = _config(params)
        cfg = config.serve
        serve_map(bundle, host=host or cfg.host, port=cfg.port if port is None else port, params=cfg,
                  runtime=config.map.runtime)
    except QuestmapsError as exc:
        _fail(exc)


@app.command("import")
def import_(
    kind: str = typer.Argument(..., help="matterport3d | structured3d | scannet"),
    root: Path = typer.Argument(..., help="The dataset's folder (e.g. Matterport3D's v1/scans)"),
    out: Path = typer.Option(..., "--out", help="Folder for the scene folders and scenes.parquet"),
    scenes: list[str] = typer.Option([], "--scenes", help="Scene ids to import (repeatable; default: all)"),
    split: str | None = typer.Option(None, "--split", help="Only this split (train | val | test)"),
    density: float | None = typer.Option(None, "--density", help="Points per m2 sampled from meshes"),
    frames: bool | None = typer.Option(None, "--frames/--no-frames", help="Convert the posed RGB-D frames"),
    frame_stride: int | None = typer.Option(None, "--frame-stride", min=1, help="Every n-th frame"),
    max_frames: int | None = typer.Option(None, "--max-frames", min=1, help="At most this many frames a scene"),
    annotations: Path | None = typer.Option(None, "--annotations", help="Matterport3D door annotations folder"),
    params: Path | None = typer.Option(None, "--params", help="params.yaml (dataset section: the defaults)"),
) -> None:
    """Import a real dataset into scene folders (the same as `questmaps synth` writes)."""
    from rich.console import Console

    from questmaps.datasets.importer import import_dataset, summary_table

    try:
        cfg = _config(params).dataset
        if annotations is not None and not annotations.is_dir():
            raise InputError("door annotations folder not found", annotations)
        ann = annotations if annotations is not None else (Path(cfg.annotations) if cfg.annotations else None)
        rows = import_dataset(
            kind, root, out, scenes=list(scenes) or None, split=split,
            density=cfg.density if density is None else density, voxel_m=cfg.voxel_m,
            frames=cfg.frames if frames is None else frames,
            frame_stride=cfg.frame_stride if frame_stride is None else frame_stride,
            max_frames=max_frames if max_frames is not None else (cfg.max_frames or None),
            annotations=ann if kind == "matterport3d" and ann is not None and ann.is_dir() else None,
            perspective_depth=cfg.perspective_depth,
        )
        Console().print(summary_table(rows))
    except QuestmapsError as exc:
        _fail(exc)


annotations_app = typer.Typer(add_completion=False, no_args_is_help=True,
                              help="Matterport3D door annotations (docs/door_annotations.md).")
app.add_typer(annotations_app, name="annotations")


@annotations_app.command("validate")
def annotations_validate(
    files: list[Path] = typer.Argument(..., help="Annotation files (<scan>.geojson)"),
    mp3d_root: Path | None = typer.Option(None, "--mp3d-root", help="Check regions against <root>/<scan>/...house"),
) -> None:
    """Check annotation files; print one line per problem, exit 1 when there is any."""
    from questmaps.datasets.door_annotations import validate_files

    try:
        problems = validate_files(files, mp3d_root=mp3d_root)
    except QuestmapsError as exc:
        _fail(exc)
    for line in problems:
        typer.echo(line)
    if problems:
        raise typer.Exit(1)
    typer.echo(f"{len(files)} file(s): no problems")


@annotations_app.command("derive")
def annotations_derive(
    house_file: Path = typer.Argument(..., help="house_segmentations/<scan>.house"),
    out: Path = typer.Option(Path("data/annotations/matterport3d"), "--out", help="Annotations folder"),
) -> None:
    """Create or update a scan's annotation file from its portals (hand edits are kept)."""
    from questmaps.datasets.door_annotations import derive_file

    try:
        typer.echo(f"wrote {derive_file(house_file, out)}")
    except QuestmapsError as exc:
        _fail(exc)


def main() -> None:  # pragma: no cover - entry point
    # torch's OpenMP threads spin while they wait for work; on two cores shared with other work
    # the spinning thread holds the core the working one needs (the network took twice the CPU
    # and wall time). Waiting threads sleep instead (set before torch loads; the user's wins).
    import os

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    try:
        app()
    except QuestmapsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except SystemExit as done:
        code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
        if done.code is not None and not isinstance(done.code, int):
            print(done.code, file=sys.stderr)
        if len(sys.argv) > 1 and sys.argv[1] in FAST_EXIT_COMMANDS:
            _exit_now(code)
        raise


#: Commands that hold no background work at their end (no MLflow, Prefect or server threads):
#: their process ends as soon as their output is flushed.
FAST_EXIT_COMMANDS = ("map", "query", "demo")


def _exit_now(code: int) -> None:
    """End the process with ``code`` once stdout, stderr and logging are flushed, skipping the
    interpreter's teardown of every imported module, ONNX Runtime's thread pools and
    matplotlib (about half a second after a map here, for nothing: every output file is already
    complete and renamed into place). ``QUESTMAPS_FULL_EXIT=1`` keeps the normal teardown."""
    import logging
    import os

    if os.environ.get("QUESTMAPS_FULL_EXIT"):
        sys.exit(code)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)
