"""Stopping a server a test started in its own process group."""

from __future__ import annotations

import os
import signal
import subprocess


def stop_group(proc: subprocess.Popen, *, timeout: float = 20) -> None:
    """SIGTERM the process group of ``proc`` (started with ``start_new_session=True``), SIGKILL
    it when it has not ended after ``timeout`` seconds."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
