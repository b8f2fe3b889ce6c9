"""Segmenter training over several processes with torch DDP (``torchrun``).

``torchrun --nproc_per_node N -m questmaps train-segmenter ...`` starts N copies of the training;
torchrun sets ``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT``.
With ``WORLD_SIZE`` > 1 each process joins one process group (``nccl`` on GPUs, one GPU per
process by ``LOCAL_RANK``; ``gloo`` on CPUs), wraps the model in ``DistributedDataParallel`` and
trains on its share of every epoch (``DistributedSampler``: the seeded shuffle of the whole
training set, split by rank). Only rank 0 writes the checkpoint, the training state, the MLflow
run and the progress bar; the epoch's losses are averaged over the ranks. Without torchrun
(``WORLD_SIZE`` unset or 1) nothing changes: one process, the seeded ``DataLoader`` shuffle.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DistContext:
    """Where this process is in a DDP run: rank of world_size (local_rank on its machine) and the
    process group's backend; world_size 1: a plain single-process run."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that writes files, logs and shows progress."""
        return self.rank == 0


def init_from_env(device: str | None = None) -> DistContext:
    """Join the process group torchrun describes in the environment (``WORLD_SIZE`` > 1); else a
    single-process context. device: ``cpu`` forces gloo; otherwise CUDA (when present) uses nccl.
    Joining twice (a second training in the same process) reuses the group."""
    world = int(os.environ.get("WORLD_SIZE", "1") or 1)
    if world <= 1:
        return DistContext()
    import torch.distributed as dist

    rank, local = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = torch.cuda.is_available() and (device is None or str(device).startswith("cuda"))
    backend = "nccl" if use_cuda else "gloo"
    if use_cuda:
        torch.cuda.set_device(local)
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    return DistContext(rank=rank, world_size=world, local_rank=local, backend=dist.get_backend())


def device_for(ctx: DistContext, device: str | None) -> torch.device:
    """This process's device: its own GPU (``cuda:<local_rank>``) under nccl, else ``device``
    (default: CUDA when available, else CPU)."""
    if ctx.backend == "nccl":
        return torch.device("cuda", ctx.local_rank)
    if ctx.enabled:
        return torch.device(device or "cpu")
    return torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))


def wrap_model(model: torch.nn.Module, ctx: DistContext, device: torch.device) -> torch.nn.Module:
    """``model`` in ``DistributedDataParallel`` when ``ctx`` is enabled (Mask R-CNN heads can go
    without gradients in a step, hence ``find_unused_parameters``); else ``model``."""
    if not ctx.enabled:
        return model
    from torch.nn.parallel import DistributedDataParallel

    ids = [device.index] if device.type == "cuda" else None
    return DistributedDataParallel(model, device_ids=ids, find_unused_parameters=True)


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    """The model inside a DDP wrapper (what checkpoints and evaluation use)."""
    return getattr(model, "module", model)


def epoch_loader(data, *, ctx: DistContext, batch_size: int, seed: int, epoch: int, collate_fn):
    """The epoch's DataLoader: a seeded shuffle of ``data``; under DDP this rank's share of it
    (``DistributedSampler`` with the same seed on every rank, so the shares are disjoint)."""
    shuffle_seed = seed * 100_003 + epoch
    if ctx.enabled:
        from torch.utils.data.distributed import DistributedSampler

        sampler = DistributedSampler(data, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=True,
                                     seed=seed * 100_003)
        sampler.set_epoch(epoch)
        return torch.utils.data.DataLoader(data, batch_size=batch_size, sampler=sampler, collate_fn=collate_fn,
                                           num_workers=0)
    g = torch.Generator().manual_seed(shuffle_seed)
    return torch.utils.data.DataLoader(data, batch_size=batch_size, shuffle=True, generator=g,
                                       collate_fn=collate_fn, num_workers=0)


def samples_per_rank(n: int, ctx: DistContext) -> int:
    """How many samples each rank sees per epoch (``DistributedSampler`` pads to equal shares)."""
    return -(-n // ctx.world_size) if ctx.enabled else n


def mean_over_ranks(values: dict[str, float], ctx: DistContext) -> dict[str, float]:
    """``values`` averaged over the ranks (every rank gets the same dict); unchanged when alone."""
    if not ctx.enabled or not values:
        return values
    import torch.distributed as dist

    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64,
                     device="cuda" if ctx.backend == "nccl" else "cpu")
    dist.all_reduce(t)
    return {k: float(v) / ctx.world_size for k, v in zip(keys, t.tolist())}


def any_rank(flag: bool, ctx: DistContext) -> bool:
    """True on every rank when ``flag`` is true on any (e.g. rank 0's time limit: all stop)."""
    if not ctx.enabled:
        return flag
    import torch.distributed as dist

    t = torch.tensor([1.0 if flag else 0.0], device="cuda" if ctx.backend == "nccl" else "cpu")
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def barrier(ctx: DistContext) -> None:
    if ctx.enabled:
        import torch.distributed as dist

        dist.barrier()
