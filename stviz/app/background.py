"""What the dashboard's batch panels share: one background job at a time, two ranges, a figure."""

from __future__ import annotations

import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from stviz._jit import interpreted_active
from stviz.errors import UserError


class BackgroundJob:
    """Runs ``work`` in a daemon thread when asked, refusing a second start while one runs.

    ``notify(kind, text)`` hears the refusal; ``run_now`` runs ``work`` in the calling thread
    (tests, scripts) under the same lock.
    """

    def __init__(self, work: Callable[[], Any], what: str, notify: Callable[[str, str], None]) -> None:
        self._work, self._what, self._notify = work, what, notify
        self._busy = threading.Lock()

    def start(self) -> None:
        if interpreted_active():  # a batch interpreted would take minutes: the kernel is seconds away
            self._notify(
                "warning",
                f"{self._what}: the simulation kernel is still compiling (first run after install); "
                "try again in a few seconds",
            )
            return
        if not self._busy.acquire(blocking=False):
            self._notify("warning", f"{self._what} is already running")
            return
        threading.Thread(target=self._run, daemon=True, name=f"stviz-{self._what.split()[-1]}").start()

    def run_now(self) -> Any:
        with self._busy:
            return self._work()

    def _run(self) -> None:
        try:
            self._work()
        finally:
            self._busy.release()


def two_ranges(
    what: str,
    plural: str,
    picks: list[tuple[str, tuple[float, float, float]]],
    key: Callable[[str], str] = str,
) -> dict[str, np.ndarray]:
    """A two-dimensional grid from two (label, (from, to, n)) pickers: ``key(label)`` -> linspace.

    A bad n or the same key twice is a UserError naming ``what`` and the picker.
    """
    grid: dict[str, np.ndarray] = {}
    for label, (a, b, n) in picks:
        if not (float(n).is_integer() and 1 <= n <= 30):
            raise UserError(f"{what} {label}: n must be a whole number from 1 to 30, got {n:g}")
        k = key(label)
        if k in grid:
            raise UserError(f"{what}: choose two different {plural}")
        grid[k] = np.linspace(a, b, int(n))
    return grid


def figure_pixels(write: Callable[[Path], Path], name: str) -> np.ndarray:
    """The RGB pixels of the PNG figure ``write(path)`` makes, for a viser image handle."""
    from PIL import Image

    with tempfile.TemporaryDirectory() as d:
        png = write(Path(d) / name)
        return np.asarray(Image.open(png).convert("RGB"))
