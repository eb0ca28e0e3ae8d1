"""Shared by the sweep package: limits, metric units, the error type, number formatting, the progress bar."""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable
from typing import Any

from stviz.errors import UserError

#: most cells in one sweep (the product of the grid sizes)
MAX_CELLS = 100_000
#: most wind seeds per cell
MAX_SEEDS = 1000
#: most vehicles (cells x seeds) in one sweep
MAX_VEHICLES = 1_000_000
#: vehicles per kernel call (one BatchSpec)
CHUNK_SIZE = 2000
#: distinct wind / torque series per chunk (each ~100 kB for 40 s): bounds a chunk's size on the wire
MAX_SERIES_PER_CHUNK = 256
#: most non-Hurwitz cells hatched on a heat map
MAX_HATCHED = 5000

#: short grid keys: super_twisting.<axis>.<key> on the axes of ``--axis``
SHORT_KEYS = ("k1", "k2", "k3", "g1", "g2", "L")
AXES = {"x": ("x",), "y": ("y",), "both": ("x", "y")}
GAIN_TABLES = ("super_twisting", "smc", "pd", "altitude", "yaw", "pid", "controllers")
#: tables whose numbers may vary over a grid (sim.* is shared by a batch; initial.* are vectors)
SWEEPABLE_TABLES = (*GAIN_TABLES, "vehicle", "reference", "wind", "matched", "sensors", "controller_model")
METRIC_UNITS = {
    "rmse": "m",
    "iae": "m s",
    "ise": "m^2 s",
    "max_abs": "m",
    "final_abs": "m",
    "settling_time": "s",
    "effort": "N^2 m^2 s",
    "chattering": "N m/s",
    "max_angle_deg": "deg",
}

# one kernel call at a time per process: each already uses every core (numba prange), and
# a dask worker with several threads must not launch two parallel regions at once
_KERNEL_LOCK = threading.Lock()


class SweepError(UserError, ValueError):
    """Bad sweep input, one line naming the argument (``--grid``, ``--seeds``, ...)."""


def _cut(text: str, width: int = 40) -> str:
    """``text`` cut short for an error line: a 400-digit COUNT need not be echoed whole."""
    return text if len(text) <= width else text[: width - 3] + "..."


def _num(v: float) -> str:
    """A number as short text that reads back to the same float (TOML and the command line)."""
    v = float(v)
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    return f"{v:.4g}"


class ProgressBar:
    """A tqdm bar on a terminal's stderr (a plain counter without tqdm); silent otherwise."""

    def __init__(
        self, desc: str, unit: str, stream: Any = None, on_start: Callable[[], None] | None = None
    ) -> None:
        """``on_start`` runs at the first report of 0 done: the work has checked its input and starts."""
        self.desc, self.unit, self.on_start = desc, unit, on_start
        self.stream = stream if stream is not None else sys.stderr
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self.bar: Any = None
        self.counter = False

    def __call__(self, done: int, total: int) -> None:
        if done == 0 and self.on_start is not None:
            self.on_start()
            self.on_start = None
        if not self.tty:
            return
        if self.bar is None and not self.counter:
            try:
                from tqdm import tqdm

                self.bar = tqdm(
                    total=total,
                    unit=self.unit,
                    file=self.stream,
                    desc=self.desc,
                    leave=False,
                )
            except ImportError:
                self.counter = True
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
        else:
            self.stream.write(f"\r{self.desc}: {done}/{total} {self.unit}s")
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.counter:
            self.stream.write("\n")
