"""Segmenter training under torch DDP: the per-rank shares of an epoch, and two CPU processes
started by torchrun (gloo) training one model of which rank 0 alone writes the checkpoint."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from synth_fixtures import two_room_scene

from questmaps.io.scene_folder import write_scene
from questmaps.segment.maskrcnn.checkpoint import read_checkpoint
from questmaps.segment.maskrcnn.distributed import (
    DistContext,
    epoch_loader,
    init_from_env,
    mean_over_ranks,
    samples_per_rank,
    unwrap,
    wrap_model,
)
from questmaps.segment.maskrcnn.predict import load_segmenter


def _indices(ctx: DistContext, *, n: int = 7, epoch: int = 0, seed: int = 3) -> list[int]:
    data = list(range(n))
    loader = epoch_loader(data, ctx=ctx, batch_size=2, seed=seed, epoch=epoch, collate_fn=lambda b: b)
    return [i for batch in loader for i in batch]


def test_ranks_share_a_seeded_epoch_between_them():
    ranks = [_indices(DistContext(rank=r, world_size=2, backend="gloo")) for r in (0, 1)]
    assert len(ranks[0]) == len(ranks[1]) == samples_per_rank(7, DistContext(world_size=2)) == 4
    assert set(ranks[0]) | set(ranks[1]) == set(range(7))  # every sample; one repeated to pad the shares
    assert ranks == [_indices(DistContext(rank=r, world_size=2, backend="gloo")) for r in (0, 1)]
    assert ranks[0] != _indices(DistContext(rank=0, world_size=2, backend="gloo"), epoch=1)
    alone = _indices(DistContext())
    assert sorted(alone) == list(range(7)) and alone == _indices(DistContext())


def test_without_torchrun_nothing_is_distributed(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    ctx = init_from_env("cpu")
    assert not ctx.enabled and ctx.is_main and ctx.world_size == 1
    model = torch.nn.Linear(2, 2)
    assert wrap_model(model, ctx, torch.device("cpu")) is model and unwrap(model) is model
    assert mean_over_ranks({"loss": 2.0}, ctx) == {"loss": 2.0}
    assert not DistContext(rank=1, world_size=2).is_main


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("ddp-scenes")
    rows = []
    for k, split in enumerate(["train", "train", "train", "val"]):
        sc = two_room_scene(points_target=12_000, seed=k)
        write_scene(sc, root / sc.scene_id)
        rows.append({"scene_id": sc.scene_id, "split": split, "seed": k})
    pq.write_table(pa.Table.from_pylist(rows), root / "scenes.parquet")
    return root


def test_torchrun_two_cpu_processes_train_one_model(scenes, tmp_path):
    out = tmp_path / "ddp.pt"
    env = {**os.environ, "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1", "QUESTMAPS_MLFLOW": "0"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "questmaps", "train-segmenter", "--scenes", str(scenes), "--out", str(out),
           "--profile", "compact", "--epochs", "1", "--batch-size", "1", "--image-size", "64", "--lr", "1e-3",
           "--threads", "1", "--no-mlflow", "--no-resume"]
    res = subprocess.run(cmd, check=False, env=env, capture_output=True, text=True, timeout=300,
                         cwd=Path(__file__).resolve().parents[1])
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    _, meta = read_checkpoint(out)
    assert meta["world_size"] == 2 and meta["epochs_run"] == 1
    # three training levels over two ranks: two steps each (the shorter share padded)
    assert meta["trained_on"]["n_levels"] == 3 and "room_ap50" in meta["metrics"]["val"]
    assert (tmp_path / "ddp.pt.state.pt").is_file()
    assert load_segmenter(out).name == "maskrcnn:compact:multi"  # the bare model's weights, no DDP prefix
