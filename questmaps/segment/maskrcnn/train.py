"""Training the Mask R-CNN segmenter on scene folders: resumable, seeded, logged to MLflow.

``train_segmenter`` trains on the ``train`` split of ``scenes_dir`` (``scenes.parquet``'s ``split``
column; every scene folder when there is none), validates on ``val`` with the COCO AP@0.5 of
``questmaps.metrics.segmentation``, and writes the checkpoint ``out`` (atomically) holding the weights
of the best validation epoch (the last epoch without a validation split). After every epoch the
full training state goes to ``<out>.state.pt``; a rerun with the same settings resumes from it.

Optimiser (paper, Training Details): AdamW, lr 2e-4. From-scratch training adds a linear warm-up
over the first ``warmup_steps`` steps and a cosine decay to 10 % of ``lr``, and clips gradient
norms at 10, because the randomly initialised heads otherwise diverge in the first iterations.
"""

from __future__ import annotations

import copy
import datetime as dt
import hashlib
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from questmaps.config import RasterConfig, SegmenterConfig
from questmaps.errors import CheckpointError, InputError
from questmaps.io.atomic import atomic_path
from questmaps.segment.maskrcnn.checkpoint import save_checkpoint
from questmaps.segment.maskrcnn.dataset import (
    MODES,
    Augment,
    LevelSample,
    SegmentationDataset,
    collate,
    list_scenes,
    load_samples,
)
from questmaps.segment.maskrcnn.distributed import (
    DistContext,
    any_rank,
    barrier,
    device_for,
    epoch_loader,
    init_from_env,
    mean_over_ranks,
    samples_per_rank,
    wrap_model,
)
from questmaps.segment.maskrcnn.model import CLASSES, build_maskrcnn, count_parameters, resolve_arch
from questmaps.segment.maskrcnn.predict import MaskRCNNSegmenter


def state_path(out: Path) -> Path:
    """Where the resumable training state of checkpoint ``out`` lives."""
    return Path(out).with_name(Path(out).name + ".state.pt")


def evaluate_samples(segmenter: MaskRCNNSegmenter, samples: list[LevelSample]) -> dict[str, Any]:
    """COCO AP@0.5 and P/R/F1 (``questmaps.metrics.segmentation``) of ``segmenter`` on ``samples``."""
    from questmaps.metrics.segmentation import SceneMasks, segmentation_metrics
    from questmaps.segment.polygons import polygon_to_mask

    gts, preds = [], []
    for s in samples:
        g = SceneMasks(grid=s.raster.grid, scene_id=s.scene_id, level=s.raster.level)
        for i, p in enumerate(s.rooms):
            m = polygon_to_mask(p, s.raster.grid)
            if m.any():
                g.rooms.append(m)
                g.room_ids.append(i)
        for i, p in enumerate(s.transitions):
            m = polygon_to_mask(p, s.raster.grid)
            if m.any():
                g.transitions.append(m)
                g.transition_ids.append(i)
        gts.append(g)
        preds.append(segmenter.segment(s.raster))
    return segmentation_metrics(gts, preds)


def _lr_factor(step: int, total: int, warmup: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    t = (step - warmup) / max(1, total - warmup)
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))


def _config_hash(cfg: dict) -> str:
    return hashlib.sha1(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _preview(segmenter: MaskRCNNSegmenter, sample: LevelSample, path: Path) -> Path:
    """PNG: the raster channels, the GT rooms/transitions and the predicted ones."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from questmaps.segment.polygons import polygon_to_mask

    r = sample.raster
    seg = segmenter.segment(r)

    def labels(rooms, transitions):
        img = np.zeros(r.grid.shape, np.int32)
        for k, m in enumerate(rooms, start=1):
            img[m] = k
        for m in transitions:
            img[m] = -1
        return img

    gt = labels([polygon_to_mask(p, r.grid) for p in sample.rooms],
                [polygon_to_mask(p, r.grid) for p in sample.transitions])
    pr = labels([x.mask for x in seg.rooms], [x.mask for x in seg.transitions])
    fig, ax = plt.subplots(1, 3, figsize=(12, 4))
    ax[0].imshow(np.moveaxis(r.channels("multi"), 0, -1), origin="lower")
    ax[0].set_title(f"{sample.scene_id} L{r.level}: D, O_ceil, O_floor")
    for a, img, title in ((ax[1], gt, "ground truth"), (ax[2], pr, f"predicted ({seg.method})")):
        shown = np.ma.masked_where(img == 0, img % 20)
        a.imshow(shown, origin="lower", cmap="tab20", vmin=0, vmax=19, interpolation="nearest")
        a.imshow(np.ma.masked_where(img != -1, img), origin="lower", cmap="gray", interpolation="nearest")
        a.set_title(title)
    for a in ax:
        a.set_axis_off()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return path


def train_segmenter(
    *,
    scenes_dir: Path,
    out: Path,
    profile: str,
    mode: str,
    epochs: int,
    batch_size: int,
    lr: float,
    seed: int,
    image_size: int,
    resume: bool = True,
    mlflow_run: bool = True,
    arch: dict | None = None,
    raster_kwargs: dict | None = None,
    max_cell_m: float = 0.1,
    weights: Path | None = None,
    backbone_weights: Path | None = None,
    augment: bool = True,
    warmup_steps: int = 100,
    weight_decay: float = 1e-4,
    val_every: int = 1,
    score_threshold: float = SegmenterConfig.score_threshold,
    time_limit_s: float | None = None,
    num_threads: int | None = None,
    cache_dir: Path | None = None,
    max_scenes: int | None = None,
    extra_scenes_dirs: list[Path] | tuple[Path, ...] = (),
    rasters: dict[Path, Path] | None = None,
    stale_state: str = "error",
    command: str | None = None,
    device: str | None = None,
) -> Path:
    """Train a Mask R-CNN segmenter and write its checkpoint to ``out``; returns ``out``.

    profile: "paper" | "compact" (``arch`` overrides fields of its ArchSpec); mode: "multi" | "single".
    epochs / batch_size / lr / seed / image_size (px): as named. raster_kwargs: passed to the
    rasteriser (cell, slices, ...). time_limit_s: stop after the epoch that crosses this wall-clock
    budget (the checkpoint records the epochs actually run). cache_dir: raster cache (default
    ``<out>.cache``). max_scenes: use only the first n training scenes (quick runs).
    extra_scenes_dirs: more datasets whose ``train`` scenes are added to the training set (e.g. the
    ``synth_extra`` houses); validation stays on ``scenes_dir``'s ``val`` split.
    rasters: dataset folder -> its rasterize-stage output; those scenes' rasters are read from
    there instead of being computed (``load_samples``).
    stale_state: what a training state of other settings or scenes does: "error" (say so) or
    "restart" (set it aside as ``<state>.stale`` and start over; what a pipeline stage wants).
    device: torch device ("cpu", "cuda", ...); None picks CUDA when available.
    Under ``torchrun`` (``WORLD_SIZE`` > 1) the processes train one DDP model, each on its share
    of every epoch; only rank 0 writes files and logs (``questmaps.segment.maskrcnn.distributed``).
    """
    out = Path(out)
    if mode not in MODES:
        raise InputError(f"unknown channel mode {mode!r} (multi|single)")
    if epochs < 1 or batch_size < 1 or lr <= 0:
        raise InputError(f"epochs ({epochs}) and batch_size ({batch_size}) must be >= 1 and lr ({lr}) > 0")
    if num_threads:
        torch.set_num_threads(int(num_threads))
    spec = resolve_arch(profile, arch)
    cache_dir = Path(cache_dir) if cache_dir is not None else out.with_name(out.name + ".cache")
    train_dirs, val_dirs = training_scenes(Path(scenes_dir), extra_scenes_dirs, max_scenes=max_scenes)
    ctx = init_from_env(device)
    if not ctx.is_main:
        barrier(ctx)  # rank 0 fills the raster cache first; the others then read it
    train = [s for s in load_samples(train_dirs, raster_kwargs=raster_kwargs, cache_dir=cache_dir, rasters=rasters)
             if s.rooms or s.transitions]
    val = load_samples(val_dirs, raster_kwargs=raster_kwargs, cache_dir=cache_dir, rasters=rasters) if val_dirs else []
    if ctx.is_main:
        barrier(ctx)
    if not train:
        raise InputError("the training scenes hold no ground-truth rooms or transitions", scenes_dir)

    params = {"profile": profile, "mode": mode, "epochs": epochs, "batch_size": batch_size, "lr": lr,
              "seed": seed, "image_size": image_size, "max_cell_m": max_cell_m, "augment": augment,
              "warmup_steps": warmup_steps, "weight_decay": weight_decay, "raster": raster_kwargs or {},
              "arch": spec.to_dict(), "weights": str(weights) if weights else None,
              "backbone_weights": str(backbone_weights) if backbone_weights else None}
    cfg_hash = _config_hash({k: v for k, v in params.items() if k != "epochs"}
                            | {"scenes": [p.name for p in train_dirs]})
    torch.manual_seed(seed)
    model = build_maskrcnn(profile=profile, in_channels=MODES[mode], image_size=image_size, arch=spec,
                           weights=weights, backbone_weights=backbone_weights)
    dev = device_for(ctx, device)
    model.to(dev)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    data = SegmentationDataset(train, mode=mode, image_size=image_size, max_cell_m=max_cell_m,
                               augment=Augment() if augment else None, seed=seed)
    steps_per_epoch = math.ceil(samples_per_rank(len(data), ctx) / batch_size)
    total_steps = epochs * steps_per_epoch
    history: list[dict] = []
    start_epoch, best, best_score = 0, None, -1.0
    st = state_path(out)
    state = None
    if resume:  # rank 0 first: it may set a stale state aside, which the others then do not find
        if not ctx.is_main:
            barrier(ctx)
        state = load_state(st, cfg_hash, stale_state=stale_state)
        if ctx.is_main:
            barrier(ctx)
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start_epoch = int(state["epoch"])
        history = json.loads(state["history"])
        best_score = float(state["best_score"])
        best = state.get("best_model")
    trained = wrap_model(model, ctx, dev)  # ``model`` stays the bare module (checkpoints, validation)

    meta_base = {
        "profile": profile, "mode": mode, "in_channels": MODES[mode], "image_size": image_size,
        "max_cell_m": max_cell_m, "classes": list(CLASSES), "arch": spec.to_dict(),
        "trained_on": {"dataset": Path(scenes_dir).name, "n_scenes": len(train_dirs),
                       "n_levels": len(train), "n_val_scenes": len(val_dirs),
                       "scenes_meta": _dataset_seeds(Path(scenes_dir)),
                       "extra_datasets": [{"dataset": Path(e).name, **_dataset_seeds(Path(e))}
                                          for e in extra_scenes_dirs]},
        "params": params,
        "world_size": ctx.world_size,
        "command": command or " ".join(["questmaps"] + sys.argv[1:]),
    }
    from questmaps.tracking import ablation_tags, checkpoint_tags, start_run

    t0 = time.monotonic()
    tags = {**ablation_tags(channels=mode, augment=augment), "profile": profile, "stage": "train_segmenter"}
    with start_run(experiment="segmenter", run_name=f"train-{profile}-{mode}", tags=tags,
                   enabled=mlflow_run and ctx.is_main) as run:
        run.log_params({**params, "n_parameters": count_parameters(model), "n_train_levels": len(train),
                        "world_size": ctx.world_size})
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("loss {task.fields[loss]:.3f}"), TimeRemainingColumn())
        with Progress(*columns, transient=False, disable=not ctx.is_main) as progress:
            task = progress.add_task("training", total=total_steps, completed=start_epoch * steps_per_epoch,
                                     loss=float("nan"))
            for epoch in range(start_epoch, epochs):
                def on_step(loss: float, epoch: int = epoch) -> None:
                    progress.update(task, advance=1, loss=loss, description=f"epoch {epoch + 1}/{epochs}")

                record = train_epoch(trained, opt, data, epoch=epoch, seed=seed, batch_size=batch_size, lr=lr,
                                     total_steps=total_steps, warmup_steps=warmup_steps, device=dev, out=out,
                                     on_step=on_step, ctx=ctx)
                if val and ctx.is_main and ((epoch + 1) % val_every == 0 or epoch + 1 == epochs):
                    seg = MaskRCNNSegmenter(copy.deepcopy(model), meta=meta_base, score_threshold=score_threshold)
                    m = evaluate_samples(seg, val)
                    record.update({f"val_{k}": v for k, v in m.items() if isinstance(v, (int, float))})
                    score = (m.get("room_ap50") or 0.0) + (m.get("transition_ap50") or 0.0)
                    if score > best_score:
                        best_score, best = score, copy.deepcopy(model.state_dict())
                model.train()
                history.append(record)
                run.log_metrics({k: v for k, v in record.items() if k != "epoch"}, step=epoch + 1)
                if ctx.is_main:
                    _save_state(st, model, opt, epoch + 1, history, best_score, best, cfg_hash)
                if time_limit_s is not None and any_rank(time.monotonic() - t0 > time_limit_s, ctx):
                    break
        final_epoch = history[-1]["epoch"] if history else start_epoch
        if best is not None:
            model.load_state_dict(best)
        best_val = best_validation(history)
        meta = {**meta_base, "epochs_run": final_epoch,
                "metrics": {"val": {k[4:]: v for k, v in (best_val or {}).items() if k.startswith("val_")},
                            "train_loss_last": history[-1]["loss"] if history else None},
                "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                "history": history}
        if not ctx.is_main:  # rank 0 writes the checkpoint; the others return once it is there
            barrier(ctx)
            return out
        save_checkpoint(model, meta, out)
        run.set_tags(checkpoint_tags(out))  # evaluations find this run by the checkpoint's sha256
        run.log_metrics({f"best_val_{k}": v for k, v in meta["metrics"]["val"].items()})
        if val:
            with tempfile.TemporaryDirectory() as tmp:
                seg = MaskRCNNSegmenter(model, meta=meta, score_threshold=score_threshold)
                for s in val[:2]:
                    run.log_artifact(_preview(seg, s, Path(tmp) / f"preview-{s.scene_id}-L{s.raster.level}.png"),
                                     artifact_path="previews")
    barrier(ctx)
    return out


def training_scenes(scenes_dir: Path, extra_scenes_dirs, *, max_scenes: int | None = None
                    ) -> tuple[list[Path], list[Path]]:
    """(train, val) scene folders: ``scenes_dir``'s ``train`` split (its first ``max_scenes``) plus
    every extra dataset's ``train`` split; validation is ``scenes_dir``'s ``val`` split. Refuses a
    scene in two training datasets, a validation scene among the training ones, or no training
    scene."""
    train_dirs = list_scenes(scenes_dir, "train")
    if max_scenes is not None:
        train_dirs = train_dirs[:max_scenes]
    main_dirs = list(train_dirs)
    for extra in extra_scenes_dirs:
        train_dirs += list_scenes(Path(extra), "train")
    names = [p.name for p in train_dirs]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(f"scene {dup[0]} is in more than one training dataset ({len(dup)} such)",
                         Path(extra_scenes_dirs[0]) if extra_scenes_dirs else scenes_dir)
    val_dirs = list_scenes(scenes_dir, "val") if (scenes_dir / "scenes.parquet").is_file() else []
    if set(val_dirs) == set(main_dirs):
        val_dirs = []  # no split column: nothing held out to validate on
    if {p.name for p in val_dirs} & set(names):
        raise InputError("a validation scene is also a training scene (check the extra datasets' seeds)",
                         scenes_dir)
    if not train_dirs:
        raise InputError("no training scene folders (split 'train') found", scenes_dir)
    return train_dirs, val_dirs


def load_state(st: Path, cfg_hash: str, *, stale_state: str) -> dict | None:
    """The training state at ``st`` if it was made with the same settings and scenes; a state of
    other settings is refused (``stale_state="error"``) or set aside (``"restart"``)."""
    if not st.is_file():
        return None
    try:
        state = torch.load(st, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch.load raises many types
        raise CheckpointError(f"unreadable training state ({exc.__class__.__name__}); delete it to "
                              "start over", st) from None
    if state.get("config_hash") == cfg_hash:
        return state
    if stale_state != "restart":
        raise CheckpointError("training state was made with other settings or scenes; delete it or "
                              "pass --no-resume to start over", st)
    st.replace(st.with_name(st.name + ".stale"))
    print(f"note: {st} was made with other settings or scenes; set aside as {st.name}.stale, "
          "training starts over", file=sys.stderr)
    return None


def train_epoch(model, opt, data, *, epoch: int, seed: int, batch_size: int, lr: float, total_steps: int,
                warmup_steps: int, device, out: Path, on_step: Callable[[float], None],
                ctx: DistContext | None = None) -> dict:
    """One pass over ``data`` (seeded shuffle; under DDP this rank's share of it); the epoch's mean
    losses (averaged over the ranks), its number and last lr."""
    ctx = ctx or DistContext()
    model.train()
    data.epoch = epoch
    steps_per_epoch = math.ceil(samples_per_rank(len(data), ctx) / batch_size)
    loader = epoch_loader(data, ctx=ctx, batch_size=batch_size, seed=seed, epoch=epoch, collate_fn=collate)
    sums: dict[str, float] = {}
    for i, (images, targets) in enumerate(loader):
        step = epoch * steps_per_epoch + i
        for group in opt.param_groups:
            group["lr"] = lr * _lr_factor(step, total_steps, warmup_steps)
        images = [im.to(device) for im in images]
        targets = [{k: v.to(device) for k, v in t.items()} for t in targets]
        losses = model(images, targets)
        loss = sum(losses.values())
        if not torch.isfinite(loss):
            raise CheckpointError(f"training diverged at step {step} (loss {loss.item()}); lower lr", out)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
        for k, v in losses.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach())
        sums["loss"] = sums.get("loss", 0.0) + float(loss.detach())
        on_step(float(loss.detach()))
    record = mean_over_ranks({k: v / steps_per_epoch for k, v in sums.items()}, ctx)
    record["epoch"] = epoch + 1
    record["lr"] = opt.param_groups[0]["lr"]
    return record


def best_validation(history: list[dict]) -> dict | None:
    """The epoch record with the best validation room + transition AP (the last validated one when
    none is better; None without validation)."""
    last_val = next((h for h in reversed(history) if "val_room_ap50" in h), None)
    return max((h for h in history if "val_room_ap50" in h),
               key=lambda h: (h.get("val_room_ap50") or 0) + (h.get("val_transition_ap50") or 0),
               default=last_val)


def _save_state(path: Path, model, opt, epoch: int, history: list, best_score: float, best, cfg_hash: str) -> None:
    doc = {"model": model.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch,
           "history": json.dumps(history), "best_score": best_score, "config_hash": cfg_hash}
    if best is not None:
        doc["best_model"] = best
    with atomic_path(path) as tmp:
        torch.save(doc, tmp)


def _dataset_seeds(scenes_dir: Path) -> dict:
    """Seeds of the generated scenes, from ``scenes.parquet`` when it lists them."""
    index = scenes_dir / "scenes.parquet"
    if not index.is_file():
        return {}
    import pyarrow.parquet as pq

    t = pq.read_table(index)
    out: dict[str, Any] = {"n_total": t.num_rows}
    if "seed" in t.column_names:
        seeds = t["seed"].to_pylist()
        out["seed_min"], out["seed_max"] = int(min(seeds)), int(max(seeds))
    if "split" in t.column_names:
        splits = t["split"].to_pylist()
        out["splits"] = {s: splits.count(s) for s in sorted(set(splits))}
    return out


TRAIN_KEYS = ("profile", "mode", "image_size", "max_cell_m", "epochs", "batch_size", "lr", "warmup_steps",
              "seed", "augment", "time_limit_s", "score_threshold")


def train_from_config(*, scenes_dir: Path, out: Path, segmenter: SegmenterConfig, raster: RasterConfig,
                      extra_scenes_dirs: list[Path] | tuple[Path, ...] = (), **overrides: Any) -> Path:
    """Entry-point helper: ``train_segmenter`` with the config's ``segmenter`` / ``raster`` sections.

    overrides (e.g. from the command line: ``TRAIN_KEYS`` and ``train_segmenter``'s other keyword
    arguments) win over the sections; None values are ignored. The chosen profile's entry of
    ``segmenter.profiles`` becomes the architecture overrides.
    """
    kw: dict[str, Any] = {k: getattr(segmenter, k) for k in TRAIN_KEYS}
    kw.update({k: v for k, v in overrides.items() if v is not None})
    arch = segmenter.profiles.get(kw["profile"])
    return train_segmenter(scenes_dir=Path(scenes_dir), out=Path(out), arch=arch, raster_kwargs=asdict(raster),
                           extra_scenes_dirs=[Path(e) for e in extra_scenes_dirs], **kw)
