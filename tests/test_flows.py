"""The pipeline: dvc.yaml agrees with params.yaml and flows/, and the stage flows run under a
Prefect test server (per-scene tasks cached on their inputs, shipped checkpoints with cards)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from questmaps.config import load_config

ROOT = Path(__file__).resolve().parents[1]


def _stages() -> dict:
    return yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def _outs(stage: dict) -> list[str]:
    out = []
    for key in ("outs", "metrics", "plots"):
        for item in stage.get(key, []):
            out.append(next(iter(item)) if isinstance(item, dict) else item)
    return out


def _expand(stage: dict, text: str) -> list[str]:
    """``text`` with ``${item.x}`` replaced by each matrix value (one string per combination)."""
    texts = [text]
    for key, values in (stage.get("matrix") or {}).items():
        texts = [t.replace(f"${{item.{key}}}", str(v)) for t in texts for v in values]
    return texts


def test_every_stage_runs_a_flow_and_reads_params_that_exist():
    params = load_config(ROOT / "params.yaml").to_dict()
    for name, stage in _stages().items():
        module = stage["cmd"].split("python -m ", 1)[1].split()[0]
        assert (ROOT / (module.replace(".", "/") + ".py")).is_file(), f"{name}: {module} missing"
        for key in stage.get("params", []):
            cur = params
            for part in key.split("."):
                assert isinstance(cur, dict) and part in cur, f"stage {name} lists params key {key!r}, not in params.yaml"
                cur = cur[part]


def test_every_dependency_exists_or_is_made_by_another_stage():
    stages = _stages()
    produced = {o for s in stages.values() for out in _outs(s) for o in _expand(s, out)}
    for name, stage in stages.items():
        for dep in stage.get("deps", []):
            for path in _expand(stage, dep):
                assert (ROOT / path).exists() or path in produced, f"stage {name}: dependency {path} comes from nowhere"


def test_flows_read_the_keys_of_their_stage():
    """Each flow's argparse entry point is the stage's command (no stray or missing options)."""
    for name, stage in _stages().items():
        cmd = stage["cmd"]
        module = cmd.split("python -m ", 1)[1].split()[0]
        source = (ROOT / (module.replace(".", "/") + ".py")).read_text()
        for word in cmd.split():
            if word.startswith("--"):
                assert f'"{word}"' in source, f"{name}: {module} takes no {word}"


def test_extra_training_houses_take_the_benchmark_settings_and_new_seeds(tmp_path):
    import flows.synth as fs
    from questmaps.errors import InputError

    params = tmp_path / "params.yaml"
    base = {"scenes": 10, "seed": 0, "max_rooms": 5, "heldout_styles": ["curved_walls"]}
    params.write_text(yaml.safe_dump({"synth": base, "synth_extra": {"out": "x", "scenes": 4, "seed": 10}}))
    cfg = fs.extra_config(load_config(params))
    assert (cfg.scenes, cfg.seed, cfg.splits.train, cfg.max_rooms) == (4, 10, 1.0, 5)
    # every house is a training house, so none gets a held-out style
    plan, _ = fs.dataset_plan(n_scenes=cfg.scenes, seed=cfg.seed, splits={"train": cfg.splits.train},
                              heldout_styles=list(cfg.heldout_styles), heldout_share=1.0)
    assert {p["split"] for p in plan} == {"train"} and not any(p["settings"]["heldout_style_name"] for p in plan)
    params.write_text(yaml.safe_dump({"synth": base, "synth_extra": {"scenes": 4, "seed": 8}}))
    with pytest.raises(InputError, match="overlap"):
        fs.extra_config(load_config(params))
    params.write_text(yaml.safe_dump({"synth": base, "synth_extra": {"scenes": 4, "colour": 1}}))
    with pytest.raises(InputError, match="synth_extra.colour"):
        load_config(params)


def test_extra_office_floors_are_training_floors_without_the_held_out_plans(tmp_path):
    import flows.synth as fs
    from questmaps.errors import InputError

    params = tmp_path / "params.yaml"
    base = {"scenes": 10, "seed": 0, "heldout_styles": ["curved_walls"]}
    extra = {"scenes": 4, "seed": 10, "office_floors": 3, "office_seed": 50}
    params.write_text(yaml.safe_dump({"synth": base, "synth_extra": extra}))
    office = fs.extra_office_config(load_config(params))
    assert (office.scenes, office.seed, office.office_floor_share, office.splits.train) == (3, 50, 1.0, 1.0)
    assert set(office.heldout_styles) == {"curved_walls", "ring_office"}
    params.write_text(yaml.safe_dump({"synth": base, "synth_extra": extra | {"office_floors": 0}}))
    assert fs.extra_office_config(load_config(params)) is None
    for seed in (5, 12):  # the benchmark's seeds, the extra houses' seeds
        params.write_text(yaml.safe_dump({"synth": base, "synth_extra": extra | {"office_seed": seed}}))
        with pytest.raises(InputError, match="overlap"):
            fs.extra_office_config(load_config(params))


# --- flows under a Prefect test server -----------------------------------------------------------

@pytest.fixture(scope="module")
def harness():
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=240):
        yield


@pytest.fixture()
def work_cache(tmp_path, monkeypatch):
    import flows.rasterize
    import flows.synth

    cache = tmp_path / "work-cache"
    monkeypatch.setattr(flows.synth, "WORK_CACHE", cache)
    monkeypatch.setattr(flows.rasterize, "WORK_CACHE", cache)
    return cache


def test_synth_and_rasterize_flows_cache_each_scene(harness, work_cache, tmp_path, monkeypatch):
    import flows.synth as fs
    import questmaps.synth.generate as gen
    from flows.rasterize import rasterize_flow

    calls = []  # houses actually generated (a house already in the work cache is not)
    real = gen.generate_scene

    def counting(seed, **kwargs):
        calls.append(seed)
        return real(seed, **kwargs)

    monkeypatch.setattr(gen, "generate_scene", counting)
    from dataclasses import replace

    from questmaps.config import DifficultyConfig, SplitsConfig, SynthConfig

    cfg = SynthConfig(scenes=3, seed=11, min_rooms=3, max_rooms=4, two_storey_share=0.0, threads=1,
                      heldout_share=0.0, difficulty=DifficultyConfig(points_target=40_000),
                      splits=SplitsConfig(train=1.0, val=0.0, test=0.0))  # one split: adding a house moves no other between splits
    assert fs.synth_flow(tmp_path / "a", cfg) == 3
    assert len(calls) == 3
    table = __import__("pandas").read_parquet(tmp_path / "a" / "scenes.parquet")
    assert list(table["split"].unique()) == ["train"] and len(table) == 3

    # the same settings again: every house comes from the cache, the folders are the same
    assert fs.synth_flow(tmp_path / "b", cfg) == 3
    assert len(calls) == 3
    for sid in table["scene_id"]:
        assert (tmp_path / "a" / sid / "scene.json").read_bytes() == (tmp_path / "b" / sid / "scene.json").read_bytes()

    # one more house: only that one is made
    assert fs.synth_flow(tmp_path / "c", replace(cfg, scenes=4)) == 4
    assert len(calls) == 4

    raster = load_config(ROOT / "params.yaml").to_dict()["raster"]
    assert rasterize_flow(tmp_path / "a", tmp_path / "r", raster) == 3
    index = __import__("pandas").read_parquet(tmp_path / "r" / "rasters.parquet")
    assert set(index["scene_id"]) == set(table["scene_id"])
    for sid in table["scene_id"]:
        assert (tmp_path / "r" / sid / "preview.png").is_file()

    # deleting the work cache only causes recomputation
    import shutil

    shutil.rmtree(work_cache / "rasterize")
    assert rasterize_flow(tmp_path / "a", tmp_path / "r2", raster) == 3
    assert all((tmp_path / "r2" / sid / "preview.png").is_file() for sid in table["scene_id"])
    # a changed cloud of the same size is a new fingerprint
    from flows.rasterize import scene_fingerprint

    one = tmp_path / "a" / table["scene_id"][0]
    before = scene_fingerprint(one)
    data = bytearray((one / "points.npz").read_bytes())
    data[-100] ^= 0xFF
    (one / "points.npz").unlink()  # a hard link into the synth cache: write a new file
    (one / "points.npz").write_bytes(bytes(data))
    assert scene_fingerprint(one) != before


def test_ship_models_writes_checkpoints_and_cards(harness, tmp_path):
    from labeler_fixtures import HashEmbedder, toy_rooms

    from flows.ship_models import ship_models_flow
    from questmaps.label.registry import load_labeler
    from questmaps.label.train import train_labeler
    from questmaps.segment.maskrcnn.checkpoint import save_checkpoint
    from questmaps.segment.maskrcnn.model import build_maskrcnn, resolve_arch

    models, metrics = tmp_path / "models", tmp_path / "metrics"
    (models / "trained").mkdir(parents=True)
    metrics.mkdir()
    emb = HashEmbedder()
    rooms = toy_rooms(40, emb, seed=0)
    train_labeler(variant="averaged", scenes_dir=None, out=models / "trained" / "labeler-contrastive.pt",
                  text_embedder=emb, training_rooms=(rooms, rooms[:8], {"toy": True}), phrase_wording="bare",
                  track=False)
    seg = build_maskrcnn(profile="compact", in_channels=3, image_size=64)
    save_checkpoint(seg, {"profile": "compact", "mode": "multi", "in_channels": 3, "image_size": 64,
                          "max_cell_m": 0.1, "classes": ["background", "room", "transition"],
                          "arch": resolve_arch("compact").to_dict()}, models / "segmenter-compact-multi.pt")
    (metrics / "labeler.json").write_text(json.dumps(
        {"variants": ["contrastive"], "n_rooms": 8, "contrastive": {"precision": 0.5, "recall": 0.25, "f1": 0.3,
                                                                   "map": 0.4}}))
    (metrics / "segmenter-multi.json").write_text(json.dumps(
        {"n_scenes": 2, "room_ap50": 0.125, "visible_transitions": {"transition_ap50": 0.375}}))
    (metrics / "segmenter-tta.json").write_text(json.dumps(
        {"n_scenes": 2, "room_ap50": 0.625, "method": "maskrcnn:compact:multi+tta8+align"}))
    (metrics / "segmenter-tta-unaligned.json").write_text(json.dumps(
        {"n_scenes": 2, "room_ap50": 0.5, "method": "maskrcnn:compact:multi+tta8"}))

    done = ship_models_flow(models, metrics)
    assert len(done) == 2  # no single-channel checkpoint: no card for it
    shipped = models / "labeler-compact-contrastive.pt"
    assert load_labeler(shipped, embedder_name=emb.name, dim=emb.dim).variant == "averaged"
    card = (models / "labeler-compact-contrastive.md").read_text()
    assert "0.2500" in card and "dvc repro" in card  # the measured recall, the command
    seg_card = (models / "segmenter-compact-multi.md").read_text()
    assert "0.1250" in seg_card and "train_segmenter@multi" in seg_card
    assert "| test, visible doorways only | n/a | 0.3750 |" in seg_card
    assert "| test (2 scenes, levels as scanned) | 0.1250 |" in seg_card  # no method: not turned
    assert "| test, with test-time augmentation, levels turned onto their walls' axes | 0.6250 |" in seg_card
    assert "| test, with test-time augmentation, levels as scanned | 0.5000 |" in seg_card


def test_evaluate_labeler_names_missing_checkpoints(tmp_path):
    from flows.evaluate_labeler import checkpoints_for
    from questmaps.errors import InputError

    (tmp_path / "labeler-contrastive.pt").write_bytes(b"")
    assert checkpoints_for(tmp_path, ["contrastive"]) == [tmp_path / "labeler-contrastive.pt"]
    with pytest.raises(InputError, match="labeler-gnn.pt"):
        checkpoints_for(tmp_path, ["contrastive", "gnn"])
    shipped = tmp_path / "models"  # the name a shipped checkpoint has in models/
    shipped.mkdir()
    (shipped / "labeler-compact-contrastive.pt").write_bytes(b"")
    assert checkpoints_for(shipped, ["contrastive"]) == [shipped / "labeler-compact-contrastive.pt"]


def test_retraining_compares_versions_measured_the_same_way():
    from flows.retrain import measured_by

    base = {"protocol": "coco-ap50-ranked-detections/2"}
    turned = measured_by({**base, "method": "maskrcnn:compact:multi+align"})
    assert turned == "coco-ap50-ranked-detections/2 (maskrcnn:compact:multi+align)"
    assert turned != measured_by({**base, "method": "maskrcnn:compact:multi"})  # inference changed
    assert measured_by(base) == "coco-ap50-ranked-detections/2"
    assert measured_by({"method": "maskrcnn:compact:multi"}) is None


def test_a_stage_stopped_by_bad_input_says_so_in_one_line(harness, tmp_path, capfd, monkeypatch):
    import sys

    import flows.evaluate_labeler as el
    import flows.object_map as om
    from flows.common import run_stage

    # in the flow itself: no scenes table
    missing = tmp_path / "none"
    monkeypatch.setattr(sys, "argv", ["object_map", "--scenes", str(missing), "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit) as done:
        run_stage(om.main)
    assert done.value.code == 2
    err = capfd.readouterr().err
    # (Prefect's own INFO lines aside: this test server logs at INFO, a stage at WARNING)
    assert "Traceback" not in err and "| ERROR" not in err
    assert err.strip().splitlines()[-1] == f"error: {missing}: no scenes.parquet (run the synth stage first)"
    assert not (tmp_path / "out").exists()
    # in a task of the flow: no labeler checkpoints
    (tmp_path / "models").mkdir()
    monkeypatch.setattr(sys, "argv", ["evaluate_labeler", "--scenes", str(missing), "--models", str(tmp_path / "models"),
                                      "--out", str(tmp_path / "m.json"), "--plots", str(tmp_path / "p")])
    with pytest.raises(SystemExit) as done:
        run_stage(el.main)
    assert done.value.code == 2
    err = capfd.readouterr().err
    assert "Traceback" not in err and "| ERROR" not in err
    assert err.strip().splitlines()[-1].startswith(f"error: {tmp_path / 'models'}: labeler checkpoints missing")
    assert not (tmp_path / "m.json").exists()
    # anything else is a bug, and keeps its traceback
    with pytest.raises(ZeroDivisionError):
        run_stage(lambda: 1 / 0)
