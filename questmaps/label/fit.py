"""One training loop for the labeler's torch models (room encoder, sentence MLP, GNN).

AdamW, a cosine learning-rate decay, and the weights of the epoch with the best validation
accuracy kept (ties: the later epoch), so a long ``paper`` run cannot end on an overfit epoch.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
import torch
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn


@dataclass
class FitHistory:
    """Per-epoch mean training loss and validation accuracy; ``best_epoch`` is 0-based."""

    loss: list[float] = field(default_factory=list)
    val_accuracy: list[float] = field(default_factory=list)
    best_epoch: int = -1
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"loss": self.loss, "val_accuracy": self.val_accuracy, "best_epoch": self.best_epoch,
                "seconds": round(self.seconds, 1)}


def fit(
    model: torch.nn.Module,
    *,
    batches: Callable[[np.random.Generator], Iterable],
    loss_fn: Callable[[torch.nn.Module, object], torch.Tensor],
    val_accuracy: Callable[[torch.nn.Module], float],
    epochs: int,
    lr: float,
    seed: int,
    weight_decay: float = 0.01,
    description: str = "training",
) -> FitHistory:
    """Train ``model`` in place and load its best-validation weights at the end.

    batches(rng): the epoch's mini-batches (shuffled with ``rng``); loss_fn(model, batch): a scalar
    loss; val_accuracy(model): accuracy in [0, 1] with the model in eval mode.
    """
    import time

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(epochs, 1), eta_min=lr * 0.05)
    hist = FitHistory()
    best_acc, best_state = -1.0, None
    t0 = time.perf_counter()
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
               TextColumn("{task.fields[info]}"), TimeElapsedColumn())
    with Progress(*columns, transient=True) as progress:
        task = progress.add_task(description, total=epochs, info="")
        for epoch in range(epochs):
            model.train()
            losses = []
            for batch in batches(rng):
                opt.zero_grad()
                loss = loss_fn(model, batch)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                opt.step()
                losses.append(loss.item())
            sched.step()
            model.eval()
            with torch.no_grad():
                acc = float(val_accuracy(model))
            hist.loss.append(float(np.mean(losses)) if losses else float("nan"))
            hist.val_accuracy.append(acc)
            if acc >= best_acc:
                best_acc, best_state, hist.best_epoch = acc, copy.deepcopy(model.state_dict()), epoch
            progress.update(task, advance=1, info=f"loss {hist.loss[-1]:.3f} val acc {acc:.3f}")
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    hist.seconds = time.perf_counter() - t0
    return hist


def minibatches(n: int, batch_size: int, rng: np.random.Generator) -> list[np.ndarray]:
    """A shuffled split of range(n) into index batches of at most ``batch_size``."""
    order = rng.permutation(n)
    return [order[i : i + batch_size] for i in range(0, n, batch_size)]
