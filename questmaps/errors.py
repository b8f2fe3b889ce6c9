"""User-facing errors: the CLI prints ``str(error)`` on one line and exits non-zero, no traceback."""

from __future__ import annotations

from pathlib import Path


class QuestmapsError(Exception):
    """An error caused by the user's input (file, parameters, checkpoint), not a bug."""

    exit_code = 2

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class InputError(QuestmapsError):
    """Unreadable, empty or malformed input data."""


class CheckpointError(QuestmapsError):
    """A missing, mismatched or incompatible model checkpoint."""


class BundleError(QuestmapsError):
    """A missing map bundle, or one of another schema version."""
