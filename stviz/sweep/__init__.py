"""Batches of flights: sweeps, the disturbance envelope and fair tuning, all through the batch kernel.

``stviz sweep``: a grid of gains (or other preset numbers) x wind seeds through the batch kernel.

Every cell of a one- or two-dimensional grid flies under K wind seeds (the
preset's seed, seed + 1, ...; one seed is one wind for every cell) through
:func:`stviz.kernel.run_batch`, in chunks of up to :data:`CHUNK_SIZE` vehicles,
locally or on a dask.distributed cluster (``--dask``: the same numbers; the
chunks are split further so that every worker gets one). The result is a table
with one row per cell: the grid values, the mean and the worst case (max over
seeds) of one metric per axis, the same two over the chosen axes (per seed the
mean over the axes, then the mean and the max over seeds), and how many seeds
diverged. The best cell has the lowest mean over the chosen axes among the cells
that never diverged (and whose k1..k3 are Hurwitz, as ``stviz run`` requires).

Gain-table keys are packed straight into the kernel's gain vectors (``L``
derives g1, g2 by ``levant_gains`` as a preset does); other numbers (``vehicle``,
``reference``, ``wind``, ``matched``) go through the preset, one variant per
distinct combination. The grid's corner cells are also built the slow way
(``--set`` on the preset's TOML table) and must give the same gains and preset,
so the fast path cannot drift from what ``stviz run --set`` flies.

Cells whose seeds would fly byte-identical winds (``wind.model = "none"``, or any
model that does not draw from the seed) are flown once and their result shared:
the table is the same, only faster.

The modules import stviz.kernel, stviz.presets and stviz.disturbance (numba, scipy: about a
second) where they are used, so that building the command line's parser stays instant.

The parts, one file each:

- ``common``: limits, metric units, :class:`SweepError`, number formatting;
- ``keys``: grid keys (short names, dotted preset keys) and the packed gain slots they set;
- ``plan``: cells x seeds as chunks of batch-kernel vehicles and their disturbance series;
- ``result``: :class:`SweepResult`, the best cell and its reproduce command, CSV and JSON;
- ``heatmap``: the figures of a sweep and of an envelope (matplotlib);
- ``run``: :func:`run_sweep`;
- ``cluster``: the same chunks on a dask.distributed cluster;
- ``cli``: ``stviz sweep``;
- ``envelope``: several controllers on one disturbance grid, and who wins each cell;
- ``tune`` and ``tune_cli``: ``stviz tune``, one optimizer, budget, cost and limits for every
  controller.
"""

from __future__ import annotations

from stviz.sweep.cli import add_arguments, main
from stviz.sweep.cluster import connect
from stviz.sweep.common import CHUNK_SIZE, MAX_CELLS, METRIC_UNITS, SweepError
from stviz.sweep.keys import parse_grid, resolve_key
from stviz.sweep.plan import fly_chunk
from stviz.sweep.result import BestCell, SweepResult
from stviz.sweep.run import run_sweep

__all__ = [
    "CHUNK_SIZE",
    "MAX_CELLS",
    "METRIC_UNITS",
    "BestCell",
    "SweepError",
    "SweepResult",
    "add_arguments",
    "connect",
    "fly_chunk",
    "main",
    "parse_grid",
    "resolve_key",
    "run_sweep",
]
