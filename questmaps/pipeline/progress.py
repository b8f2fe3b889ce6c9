"""Progress bars and wall-clock timings of the map's stages."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Self


class Stages:
    """A rich progress bar per stage plus wall-clock timings (``timings_s``)."""

    def __init__(self, *, show: bool) -> None:
        self.timings_s: dict[str, float] = {}
        self._progress = None
        if show:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                TextColumn("{task.description:<10}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
            )

    def __enter__(self) -> Self:
        if self._progress is not None:
            self._progress.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.stop()

    @contextmanager
    def stage(self, name: str, total: int = 1) -> Iterator[Callable[..., None]]:
        """Time a stage; yields ``advance()`` to move its bar by one item (``total`` items)."""
        task = self._progress.add_task(name, total=max(total, 1)) if self._progress else None
        t0 = time.perf_counter()

        def advance(n: int = 1) -> None:
            if task is not None:
                self._progress.advance(task, n)

        yield advance
        self.timings_s[name] = self.timings_s.get(name, 0.0) + time.perf_counter() - t0
        if task is not None:
            self._progress.update(task, completed=max(total, 1))
