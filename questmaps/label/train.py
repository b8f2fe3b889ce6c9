"""The ``train_labeler`` stage: build the room -> objects data, train one variant, save it.

Data: the train-split rooms of the scene folders in ``scenes_dir`` plus ``extra_rooms`` furnished
rooms (``questmaps.label.data.furnished_rooms``); validation: the val-split rooms plus
``extra_rooms // 10`` furnished rooms of another seed. Every variant of one seed sees the same
rooms and captions (the matrix is a fair comparison). The room-phrase wording is chosen on the
validation rooms by the averaged-embedding baseline's accuracy (``choose_phrase_wording``) unless
given, and is stored in every checkpoint.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from questmaps.config import LabelerConfig
from questmaps.embed.phrases import phrase_wordings, room_phrase_embeddings
from questmaps.embed.text import TextEmbedder, build_text_embedder
from questmaps.errors import InputError
from questmaps.label.checkpoint import save_checkpoint
from questmaps.label.data import (
    RoomObjects,
    check_training_labels,
    furnished_rooms,
    labeled,
    rooms_from_scene_folders,
)
from questmaps.label.labeler import RoomLabeler, label_prior_from
from questmaps.label.registry import TRAINED_VARIANTS
from questmaps.label.room_types import LABEL_INDEX


def choose_phrase_wording(rooms: list[RoomObjects], *, embedder: TextEmbedder, tau: float = 0.5) -> tuple[str, dict[str, float]]:
    """The phrase wording whose averaged-object-embedding labels are most accurate on ``rooms``
    (labeled, non-empty); ties go to the wording listed first. Returns (wording, accuracy by wording)."""
    rooms = [r for r in labeled(rooms) if len(r)]
    if not rooms:
        raise InputError("no labeled rooms with objects to choose the phrase wording on")
    truth = np.array([LABEL_INDEX[r.label] for r in rooms])
    scores = {}
    for wording in phrase_wordings():
        lab = RoomLabeler(variant="averaged", embedder_name=embedder.name, dim=embedder.dim,
                          phrase_embeddings=room_phrase_embeddings(embedder, wording), phrase_wording=wording,
                          label_prior=label_prior_from([]), tau=tau)
        probs = lab.predict_rooms(rooms).probs
        scores[wording] = float((probs.argmax(1) == truth).mean())
    best = max(phrase_wordings(), key=lambda w: (scores[w], -phrase_wordings().index(w)))
    return best, scores


def build_training_rooms(
    *, scenes_dir: Path | None, embedder: TextEmbedder, extra_rooms: int, seed: int, label_power: float = 0.5,
    tagger: dict | None = None, objects_dir: Path | None = None,
) -> tuple[list[RoomObjects], list[RoomObjects], dict]:
    """(train rooms, validation rooms, a JSON description of them). objects_dir: the scenes'
    fused 3D object maps (the object_map stage's output): the scene rooms hold the objects found
    in their frames instead of their GT objects through the tagger."""
    train, val = [], []
    if scenes_dir is not None and objects_dir is not None:
        from questmaps.label.data import rooms_from_object_maps

        train = rooms_from_object_maps(scenes_dir, objects_dir, split="train", embedder=embedder)
        val = rooms_from_object_maps(scenes_dir, objects_dir, split="val", embedder=embedder)
        check_training_labels(train, where=f"{scenes_dir} (train split, objects from {objects_dir})")
    elif scenes_dir is not None:
        train = rooms_from_scene_folders(scenes_dir, split="train", embedder=embedder, seed=seed, tagger=tagger)
        val = rooms_from_scene_folders(scenes_dir, split="val", embedder=embedder, seed=seed, tagger=tagger)
        check_training_labels(train, where=f"{scenes_dir} (train split)")
    n_scene_train, n_scene_val = len(train), len(val)
    train += furnished_rooms(extra_rooms, embedder=embedder, seed=seed, label_power=label_power, tagger=tagger)
    val += furnished_rooms(extra_rooms // 10, embedder=embedder, seed=seed + 7919, label_power=label_power,
                           tagger=tagger)
    if not labeled(train):
        raise InputError("no training rooms: give a scenes folder with a train split, or extra furnished rooms")
    scenes = None if scenes_dir is None else (Path(scenes_dir).name if Path(scenes_dir).is_absolute() else str(scenes_dir))
    info = {"scenes_dir": scenes, "scene_objects": "fused object maps" if objects_dir is not None else "gt + tagger",
            "scene_rooms_train": n_scene_train, "scene_rooms_val": n_scene_val,
            "furnished_rooms_train": extra_rooms, "furnished_rooms_val": extra_rooms // 10,
            "furnished_label_power": label_power, "tagger": tagger or "defaults", "data_seed": seed}
    return train, val, info


def train_labeler(
    *,
    variant: str,
    scenes_dir: str | Path | None,
    out: str | Path,
    profile: str = "compact",
    embedder: str = "minilm",
    clip_weights: Path | None = None,
    clip_model: str = "ViT-H-14",
    extra_rooms: int = 3000,
    epochs: int | None = None,
    lr: float | None = None,
    layers: int | None = None,
    temperature: float = 0.5,
    max_objects: int = 64,
    phrase_wording: str = "auto",
    seed: int = 0,
    tagger: dict | None = None,
    text_embedder: TextEmbedder | None = None,
    training_rooms: tuple[list[RoomObjects], list[RoomObjects], dict] | None = None,
    track: bool = True,
    objects_dir: Path | None = None,
) -> Path:
    """Train ``variant`` (one of ``TRAINED_VARIANTS``) and write its checkpoint to ``out``
    (atomically). ``epochs``/``lr`` default to the profile's for the room encoder and to each
    baseline's own for the baselines. ``text_embedder`` overrides ``embedder`` (tests, reuse);
    ``training_rooms`` (what ``build_training_rooms`` returns, built with the same embedder) skips
    rebuilding the data when one process trains the whole matrix. ``objects_dir``: train on the
    scenes' fused object maps (``build_training_rooms``). Returns ``out``."""
    if variant not in TRAINED_VARIANTS:
        raise InputError(f"unknown labeler variant {variant!r} (choose from {', '.join(TRAINED_VARIANTS)})")
    torch.manual_seed(seed)
    emb = text_embedder or build_text_embedder(embedder, weights=clip_weights, model_name=clip_model)
    scenes = None if scenes_dir is None else Path(scenes_dir)
    if training_rooms is None:
        training_rooms = build_training_rooms(scenes_dir=scenes, embedder=emb, extra_rooms=extra_rooms, seed=seed,
                                              tagger=tagger, objects_dir=objects_dir)
    train, val, data_info = training_rooms
    if phrase_wording == "auto":
        wording, wording_scores = choose_phrase_wording(val if labeled(val) else train, embedder=emb, tau=temperature)
    else:
        wording, wording_scores = phrase_wording, {}
    phrases = room_phrase_embeddings(emb, wording)
    common = {"profile": profile, "training_data": data_info, "seeds": {"data": seed, "model": seed},
              "phrase_wording_scores": wording_scores, "embedder": emb.name, "dim": emb.dim}
    if variant in ("contrastive", "logits"):
        from questmaps.label.encoder_fit import fit_room_labeler

        model, _ = fit_room_labeler(train, val, variant=variant, embedder_name=emb.name, phrase_embeddings=phrases,
                                    phrase_wording=wording, profile=profile, epochs=epochs, lr=lr, layers=layers,
                                    tau=temperature, max_objects=max_objects, seed=seed)
    elif variant == "averaged":
        model = RoomLabeler(variant="averaged", embedder_name=emb.name, dim=emb.dim, phrase_embeddings=phrases,
                            phrase_wording=wording, label_prior=label_prior_from([r.label for r in labeled(train)]),
                            tau=temperature, max_objects=max_objects)
    elif variant == "statistical":
        from questmaps.label.statistical import StatisticalLabeler

        model = StatisticalLabeler.fit(train, embedder_name=emb.name, dim=emb.dim)
    elif variant == "embedding":
        from questmaps.label.sentence_mlp import SentenceMLPLabeler

        kw = {k: v for k, v in (("epochs", epochs), ("lr", lr)) if v is not None}
        model, _ = SentenceMLPLabeler.fit(train, val, embedder=emb, seed=seed, **kw)
    else:
        from questmaps.label.gnn import GNNLabeler

        kw = {k: v for k, v in (("epochs", epochs), ("lr", lr)) if v is not None}
        model, _ = GNNLabeler.fit(train, val, embedder_name=emb.name, seed=seed, **kw)
    meta = model.checkpoint_meta() | common | {"variant": variant}
    meta.setdefault("phrase_wording", wording)
    path = save_checkpoint(out, meta=meta, state_dict=model.state_dict())
    if track:
        _log_training(meta, path)
    return path


def _log_training(meta: dict, path: Path) -> None:
    """One MLflow run per trained variant: its settings and validation curve (no data)."""
    from questmaps.tracking import ablation_tags, checkpoint_tags, log_run

    hist = meta.get("history", {})
    params = {k: meta.get(k) for k in ("variant", "profile", "embedder", "dim", "phrase_wording", "epochs", "lr",
                                       "tau", "max_objects", "encoder")} | {"training_data": meta["training_data"]}
    metrics = {f"phrase_accuracy_{w}": a for w, a in meta.get("phrase_wording_scores", {}).items()}
    if hist.get("val_accuracy"):
        metrics |= {"val_accuracy_best": max(hist["val_accuracy"]), "train_seconds": hist.get("seconds", 0.0)}
    log_run(experiment="labeler", run_name=f"train-{meta['variant']}", params=params, metrics=metrics,
            tags={"stage": "train_labeler", **checkpoint_tags(path), **ablation_tags(variant=meta["variant"])})


TRAIN_PARAM_KEYS = ("variant", "profile", "embedder", "clip_model", "extra_rooms", "epochs", "lr", "layers",
                    "temperature", "max_objects", "phrase_wording", "seed", "tagger")


def train_from_config(
    config: LabelerConfig, *, scenes_dir: str | Path | None, out: str | Path, clip_weights: Path | None = None,
    overrides: dict | None = None, objects_dir: str | Path | None = None,
) -> Path:
    """``train_labeler`` from the config's ``labeler`` section (+ ``overrides``, e.g. the command
    line's; None values are ignored, unknown keys refused)."""
    overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
    unknown = set(overrides) - set(TRAIN_PARAM_KEYS)
    if unknown:
        raise InputError(f"unknown labeler parameter(s): {', '.join(sorted(unknown))}")
    kwargs = {k: getattr(config, k) for k in TRAIN_PARAM_KEYS if hasattr(config, k)}
    kwargs["tagger"] = asdict(config.tagger)
    kwargs.update(overrides)
    kwargs = {k: v for k, v in kwargs.items() if v is not None}
    return train_labeler(scenes_dir=scenes_dir, out=out, clip_weights=clip_weights,
                         objects_dir=Path(objects_dir) if objects_dir is not None else None, **kwargs)
