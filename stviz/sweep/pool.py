"""Plug-in controllers in sweeps and tune: whole flights on the Python reference engine.

A plug-in controller has no compiled law, so the batch kernel cannot fly it. Here each
flight is a ``stviz.sim.Simulation`` of the preset with its ``--set`` items and wind
seed, scored by the same metrics as ``stviz run`` (``stviz.results.compute_metrics``),
and the flights are spread over worker processes (``spawn``: each loads the
controller files itself) or over a Dask cluster's workers, which load them from the
same paths (a cluster on this machine, or one that sees the same files).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.analysis import METRIC_NAMES

#: one flight: its --set items (dotted key=value) and its wind seed
FlightSpec = tuple[tuple[str, ...], int]


def fly_flights(
    table: dict[str, Any],
    controller: str,
    flights: Sequence[FlightSpec],
    metrics_from: float,
    files: Sequence[str] = (),
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Fly each flight of the preset ``table``: (metrics (N, 2, N_METRICS) in ``METRIC_NAMES``
    order, x then y, NaN settling = never; divergence code (N,), 0 = none). What a worker runs."""
    from stviz import plugins
    from stviz.presets import apply_overrides, preset_from_dict
    from stviz.results import compute_metrics
    from stviz.sim import Simulation

    plugins.ensure_files(files)
    metrics = np.full((len(flights), 2, len(METRIC_NAMES)), np.nan)
    codes = np.zeros(len(flights), dtype=np.int64)
    for i, (sets, seed) in enumerate(flights):
        cell = apply_overrides(table, [*sets, f"sim.seed={seed}"])
        preset = preset_from_dict(cell, f"flight {', '.join(sets)}", check_hurwitz=False)
        sim = Simulation(preset, controller, engine="reference")
        sim.run()
        if sim.trace.n:
            for a, m in enumerate(compute_metrics(sim, metrics_from).values()):
                d = m.as_dict()
                metrics[i, a] = [math.nan if d[k] is None else d[k] for k in METRIC_NAMES]
        codes[i] = 0 if sim.divergence is None else 1
    return metrics, codes


def workers() -> int:
    """Worker processes for plug-in flights: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


class FlightPool:
    """Worker processes (or a Dask client) that fly :func:`fly_flights` chunks; kept for a tune's generations."""

    def __init__(self, files: Sequence[str], client: Any = None, n_workers: int | None = None) -> None:
        self.files = tuple(files)
        self.client = client
        self.n_workers = n_workers or (len(client.nthreads()) if client is not None else workers())
        self._pool: ProcessPoolExecutor | None = None

    def fly(
        self,
        table: dict[str, Any],
        controller: str,
        flights: Sequence[FlightSpec],
        metrics_from: float,
        progress: Callable[[int], None] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Every flight, in order: (metrics (N, 2, N_METRICS), codes (N,)); ``progress(done)`` per chunk."""
        n = len(flights)
        size = max(1, math.ceil(n / (4 * self.n_workers)))
        bounds = [(lo, min(lo + size, n)) for lo in range(0, n, size)]
        metrics = np.empty((n, 2, len(METRIC_NAMES)))
        codes = np.empty(n, dtype=np.int64)
        args = [(table, controller, list(flights[lo:hi]), metrics_from, self.files) for lo, hi in bounds]
        if self.client is not None:
            futures = [self.client.submit(fly_flights, *a, pure=False) for a in args]
            results = (f.result() for f in futures)
        elif self.n_workers == 1 or len(bounds) == 1:
            results = (fly_flights(*a) for a in args)
        else:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(self.n_workers, mp_context=get_context("spawn"))
            results = iter([self._pool.submit(fly_flights, *a) for a in args])
            results = (f.result() for f in results)
        done = 0
        for (lo, hi), (m, c) in zip(bounds, results, strict=True):
            metrics[lo:hi], codes[lo:hi] = m, c
            done += hi - lo
            if progress is not None:
                progress(done)
        return metrics, codes

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def __enter__(self) -> FlightPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
