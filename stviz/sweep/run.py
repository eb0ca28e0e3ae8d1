"""Running a sweep: seeds, grid dimensions, and :func:`run_sweep` (locally or on a Dask cluster)."""

from __future__ import annotations

import math
import time
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz import plugins
from stviz.analysis import METRIC_NAMES
from stviz.control import REGISTRY, is_plugin
from stviz.fields import meta
from stviz.sweep.cluster import _fly_on_dask
from stviz.sweep.common import (
    AXES,
    CHUNK_SIZE,
    GAIN_TABLES,
    MAX_CELLS,
    MAX_SEEDS,
    MAX_VEHICLES,
    SweepError,
    _num,
)
from stviz.sweep.keys import _leaf, _number_kind, resolve_key
from stviz.sweep.plan import _affects, _Dim, _Plan, fly_chunk
from stviz.sweep.result import SweepResult, _sets_between

if typing.TYPE_CHECKING:
    from stviz.presets import Preset


# --- running ------------------------------------------------------------------------
Progress = Callable[[int, int], None]


def _seed_list(preset: Preset, seeds: int | Sequence[int]) -> list[int]:
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        if not 1 <= int(seeds) <= MAX_SEEDS:
            raise SweepError(f"--seeds: must be a whole number from 1 to {MAX_SEEDS}, got {seeds}")
        out = [int(preset.sim.seed) + i for i in range(int(seeds))]
    else:
        out = [int(s) for s in seeds]
        if not 1 <= len(out) <= MAX_SEEDS:
            raise SweepError(f"--seeds: give 1 to {MAX_SEEDS} seeds, got {len(out)}")
    if any(s < 0 or s > 2**63 - 1 for s in out):
        raise SweepError(
            "--seeds: seeds must be in 0 .. 2**63 - 1 (the preset's seed plus K - 1 is too large)"
        )
    return out


def _dims(preset: Preset, grid: Mapping[str, Any], axis: str) -> list[_Dim]:
    if not grid:
        raise SweepError("--grid: give one or two grids, e.g. --grid g1=10:20:11 --grid g2=8:16:9")
    if len(grid) > 2:
        raise SweepError(f"--grid: at most two grids (a heat map has two axes), got {len(grid)}")
    dims, seen = [], {}
    for name, values in grid.items():
        keys = resolve_key(str(name), axis)
        vals = np.asarray(values, dtype=float).reshape(-1) if np.ndim(values) <= 1 else None
        if vals is None or vals.size == 0:
            raise SweepError(f"--grid {name}: expected a non-empty 1-D list of values")
        if not np.all(np.isfinite(vals)):
            raise SweepError(f"--grid {name}: values must be finite numbers")
        for key in keys:
            if key in seen:
                raise SweepError(f"--grid {name}: sets {key}, which --grid {seen[key]} already sets")
            seen[key] = name
            hint, fld = _leaf(key)  # type: ignore[misc]
            bounds = meta(fld)["bounds"]
            for v in (vals.min(), vals.max()):
                problem = bounds.violation(float(v))
                if problem:
                    raise SweepError(f"--grid {name}: {key} {problem}, got {_num(v)}")
            if _number_kind(hint) is int and not np.all(vals == np.round(vals)):
                raise SweepError(f"--grid {name}: {key} takes whole numbers")
        dims.append(_Dim(str(name), keys, vals, all(k.split(".")[0] in GAIN_TABLES for k in keys)))
    for a in ("x", "y"):
        prefix = f"super_twisting.{a}."
        if prefix + "L" in seen and (prefix + "g1" in seen or prefix + "g2" in seen):
            other = seen.get(prefix + "g1") or seen.get(prefix + "g2")
            raise SweepError(
                f"--grid {seen[prefix + 'L']}: L derives g1 and g2 of {prefix[:-1]}, which --grid {other} "
                "also sets; vary one or the other"
            )
    n_cells = int(np.prod([d.values.size for d in dims]))
    if n_cells > MAX_CELLS:
        shape = " x ".join(str(d.values.size) for d in dims)
        raise SweepError(f"--grid: {shape} = {n_cells} cells; a sweep has at most {MAX_CELLS}")
    return dims


def run_sweep(
    preset: Preset | str,
    grid: Mapping[str, NDArray[np.float64] | Sequence[float]],
    seeds: int | Sequence[int] = 1,
    controller: str = "super-twisting",
    axis: str = "both",
    metric: str = "rmse",
    metrics_from: float = 20.0,
    client: Any = None,
    progress: Progress | None = None,
    *,
    chunk_size: int = CHUNK_SIZE,
    source: str | None = None,
    base_overrides: Sequence[str] | None = None,
) -> SweepResult:
    """Fly every grid cell under every seed through the batch kernel; see the module docstring.

    ``preset``: a Preset, or a built-in name / TOML path (loaded with
    ``base_overrides``). ``grid``: name -> values, one or two entries; a name is a
    short key (``g1``, ``k1``, ``L``...: super_twisting.<axis>.<key> on the
    axes of ``axis``) or a dotted preset key. ``seeds``: a count K (the preset's
    seed, seed + 1, ...) or the seeds themselves. ``metric``: one of
    ``stviz.analysis.METRIC_NAMES`` over t >= ``metrics_from`` s. ``client``: a
    ``dask.distributed.Client`` to fly the chunks on, else in this process.
    ``progress(done, total)`` hears the vehicles flown after each chunk.
    ``source`` and ``base_overrides`` (the ``--preset`` and ``--set`` items the
    preset came from) only go into the reproduce command line; when not given,
    they are found by comparing the preset with the built-in of its name.
    """
    from stviz.presets import builtin_presets, load_preset

    t_start = time.perf_counter()
    if isinstance(preset, str):
        source = source or preset
        preset = load_preset(preset, list(base_overrides or ()) or None)
        base_overrides = list(base_overrides or ())
    elif base_overrides is None:
        source = source or (preset.name if preset.name in builtin_presets() else None)
        base_overrides = _sets_between(source, preset) if source is not None else None
    if controller not in REGISTRY:
        raise SweepError(
            f"--controller: unknown controller {controller!r}; expected one of {', '.join(REGISTRY)}"
        )
    if axis not in AXES:
        raise SweepError(f"--axis: {axis!r} is not one of x, y, both")
    if metric not in METRIC_NAMES:
        raise SweepError(f"--metric: unknown metric {metric!r}; expected one of {', '.join(METRIC_NAMES)}")
    metrics_from = float(metrics_from)
    if not (math.isfinite(metrics_from) and 0.0 <= metrics_from < preset.sim.duration):
        raise SweepError(
            f"--metrics-from: must be >= 0 and before the end of the run ({preset.sim.duration:g} s), "
            f"got {metrics_from:g}"
        )
    seed_list = _seed_list(preset, seeds)
    dims = _dims(preset, grid, axis)
    n_cells = int(np.prod([d.values.size for d in dims]))
    if n_cells * len(seed_list) > MAX_VEHICLES:
        raise SweepError(
            f"--seeds: {n_cells} cells x {len(seed_list)} seeds = {n_cells * len(seed_list)} vehicles; "
            f"at most {MAX_VEHICLES}"
        )
    warnings = []
    for d in dims:
        unused = [key for key in d.keys if not _affects(key, controller)]
        if unused:
            warnings.append(
                f"--grid {d.name}: {controller} does not use {', '.join(unused)}; those values change nothing"
            )
    plan = _Plan(preset, dims, seed_list, controller)
    metric_index = METRIC_NAMES.index(metric)
    t_planned = time.perf_counter()

    size = int(chunk_size)
    n_workers = 1
    if client is not None:
        try:
            n_workers = max(1, len(client.nthreads()))
        except Exception:  # a client that cannot say: one worker
            n_workers = 1
        size = min(size, max(1, math.ceil(plan.n_flights / n_workers)))
    bounds = plan.chunk_bounds(size)
    vals = np.empty((plan.n_flights, 2))
    codes = np.zeros(plan.n_flights, dtype=np.int64)
    done = 0
    if progress is not None:
        progress(0, plan.n_flights)
    if is_plugin(controller):  # no compiled law: whole flights on the reference engine, over processes
        from stviz.sweep.pool import FlightPool

        specs = [
            (tuple(plan.cell_sets(int(c))), int(s))
            for c, s in zip(plan.flight_cell, plan.flight_seed, strict=True)
        ]
        with FlightPool(plugins.loaded_files(), client) as pool:
            m, codes = pool.fly(plan.base_table, controller, specs, metrics_from,
                                None if progress is None else lambda d: progress(d, plan.n_flights))  # fmt: skip
        vals, bounds = m[:, :, metric_index], [(0, plan.n_flights)]
    elif client is None:
        for lo, hi in bounds:
            v, c = fly_chunk(plan.chunk(lo, hi), metrics_from, metric_index)
            vals[lo:hi], codes[lo:hi] = v, c
            done += hi - lo
            if progress is not None:
                progress(done, plan.n_flights)
    else:
        for (lo, hi), (v, c) in _fly_on_dask(client, plan, bounds, metrics_from, metric_index, n_workers):
            vals[lo:hi], codes[lo:hi] = v, c
            done += hi - lo
            if progress is not None:
                progress(done, plan.n_flights)
    t_flown = time.perf_counter()

    if metric == "settling_time":
        vals = np.where(np.isnan(vals), np.inf, vals)  # never settles: the worst
    per = vals[plan.cell_seed_flight]  # (cells, seeds, 2)
    diverged = codes[plan.cell_seed_flight] != 0
    fly_s = t_flown - t_planned
    timing = {
        "total_s": round(t_flown - t_start, 6),
        "prepare_s": round(t_planned - t_start, 6),
        "fly_s": round(fly_s, 6),
        "chunks": len(bounds),
        "chunk_size": size,
        "flights": plan.n_flights,
        "flights_per_s": round(plan.n_flights / fly_s, 3) if fly_s > 0 else None,
        "vehicle_seconds_per_s": round(plan.n_flights * plan.n_steps * plan.period / fly_s, 3)
        if fly_s > 0
        else None,
        "backend": "this machine" if client is None else f"dask ({n_workers} worker{'s' * (n_workers > 1)})",
    }
    return SweepResult(
        preset=preset,
        source=source,
        base_overrides=None if base_overrides is None else tuple(base_overrides),
        controller=controller,
        axis=axis,
        metric=metric,
        metrics_from=metrics_from,
        seeds=seed_list,
        grid={d.name: d.values for d in dims},
        keys={d.name: d.keys for d in dims},
        values=per,
        diverged_runs=diverged,
        hurwitz=plan.hurwitz.copy(),
        flights=plan.n_flights,
        timing=timing,
        warnings=warnings,
    )
