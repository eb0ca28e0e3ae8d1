"""``stviz sweep``: a grid of gains (or other preset numbers) x wind seeds through the batch kernel.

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
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import hashlib
import itertools
import json
import math
import shlex
import sys
import threading
import time
import types
import typing
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.analysis import METRIC_NAMES, settle_band
from stviz.errors import MissingDependency, UserError
from stviz.fields import meta

# stviz.kernel, stviz.presets and stviz.disturbance (numba, scipy: about a second) are imported
# where they are used, so that building the command line's parser stays instant
if typing.TYPE_CHECKING:
    from stviz import kernel as K
    from stviz.disturbance import MatchedSpec, WindSpec
    from stviz.presets import Preset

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
#: seconds to wait for a dask scheduler
DASK_CONNECT_TIMEOUT = 10.0

#: short grid keys: super_twisting.<axis>.<key> on the axes of ``--axis``
SHORT_KEYS = ("k1", "k2", "k3", "g1", "g2", "L")
AXES = {"x": ("x",), "y": ("y",), "both": ("x", "y")}
GAIN_TABLES = ("super_twisting", "smc", "pd", "altitude", "yaw", "pid")
#: tables whose numbers may vary over a grid (sim.* is shared by a batch; initial.* are vectors)
SWEEPABLE_TABLES = (*GAIN_TABLES, "vehicle", "reference", "wind", "matched")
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


# --- grid keys ----------------------------------------------------------------------
@functools.cache
def _gain_slots() -> dict[str, tuple[tuple[int, Callable[[float], float]], ...]]:
    """Dotted gain key -> the packed gain slots it sets and how (``stviz.kernel.pack_gains``)."""
    from stviz import kernel as K
    from stviz.control.gains import levant_gains

    def same(v: float) -> float:
        return float(v)

    slots: dict[str, tuple[tuple[int, Callable[[float], float]], ...]] = {}
    for axis, idx in (
        ("x", (K.G_STX_K1, K.G_STX_K2, K.G_STX_K3, K.G_STX_G1, K.G_STX_G2)),
        ("y", (K.G_STY_K1, K.G_STY_K2, K.G_STY_K3, K.G_STY_G1, K.G_STY_G2)),
    ):
        for name, slot in zip(("k1", "k2", "k3", "g1", "g2"), idx, strict=True):
            slots[f"super_twisting.{axis}.{name}"] = ((slot, same),)
        slots[f"super_twisting.{axis}.L"] = (
            (idx[3], lambda v: levant_gains(float(v))[0]),
            (idx[4], lambda v: levant_gains(float(v))[1]),
        )
    simple = {
        "smc.x.gain": K.G_SMCX_GAIN,
        "smc.x.eps": K.G_SMCX_EPS,
        "smc.y.gain": K.G_SMCY_GAIN,
        "smc.y.eps": K.G_SMCY_EPS,
        "pd.x.kp": K.G_PDX_KP,
        "pd.x.kd": K.G_PDX_KD,
        "pd.y.kp": K.G_PDY_KP,
        "pd.y.kd": K.G_PDY_KD,
        "pd.attitude.kp": K.G_PDA_KP,
        "pd.attitude.kd": K.G_PDA_KD,
        "altitude.kp": K.G_ALT_KP,
        "altitude.kd": K.G_ALT_KD,
        "yaw.a1": K.G_YAW_A1,
        "yaw.a2": K.G_YAW_A2,
        "pid.x.kp": K.G_PIDX_KP,
        "pid.x.ki": K.G_PIDX_KI,
        "pid.x.kd": K.G_PIDX_KD,
        "pid.y.kp": K.G_PIDY_KP,
        "pid.y.ki": K.G_PIDY_KI,
        "pid.y.kd": K.G_PIDY_KD,
        "pid.attitude.kp": K.G_PIDA_KP,
        "pid.attitude.ki": K.G_PIDA_KI,
        "pid.attitude.kd": K.G_PIDA_KD,
    }
    slots |= {key: ((slot, same),) for key, slot in simple.items()}
    slots["pd.attitude.max_tilt_deg"] = ((K.G_PDA_MAX_TILT, lambda v: math.radians(float(v))),)
    slots["pid.attitude.max_tilt_deg"] = ((K.G_PIDA_MAX_TILT, lambda v: math.radians(float(v))),)
    return slots


@functools.cache
def _leaf(key: str) -> tuple[Any, dataclasses.Field[Any]] | None:
    """(type hint, dataclass field) of a dotted preset key, or None if there is no such key."""
    from stviz.presets import Preset

    cls: Any = Preset
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(cls):
            return None
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            return None
        hint = typing.get_type_hints(cls)[part]
        if i == len(parts) - 1:
            return hint, fields[part]
        cls = hint
    return None  # pragma: no cover - the loop always returns


def _number_kind(hint: Any) -> type | None:
    """float or int for a numeric field (``float | None`` counts as float), else None."""
    if hint in (float, int):
        return hint  # type: ignore[no-any-return]
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and args in ([float], [int]):
        return args[0]  # type: ignore[no-any-return]
    return None


def resolve_key(name: str, axis: str = "both") -> tuple[str, ...]:
    """A grid key as given (``g1`` or ``pd.x.kp``) -> the dotted preset keys it sets."""
    if axis not in AXES:
        raise SweepError(f"--axis: {axis!r} is not one of x, y, both")
    if name in SHORT_KEYS:
        return tuple(f"super_twisting.{a}.{name}" for a in AXES[axis])
    leaf = _leaf(name)
    if leaf is None:
        raise SweepError(
            f"--grid {name}: unknown key; give {', '.join(SHORT_KEYS)} (super_twisting.<axis>.<key> on "
            "the axes of --axis) or a dotted preset key such as pd.x.kp or matched.amplitude"
        )
    hint, _ = leaf
    if dataclasses.is_dataclass(hint):
        raise SweepError(f"--grid {name}: is a table; give one of its keys")
    table = name.split(".")[0]
    if "." not in name or table not in SWEEPABLE_TABLES:
        raise SweepError(
            f"--grid {name}: only numbers under {', '.join(SWEEPABLE_TABLES)} can vary in a sweep "
            "(sim.* is shared by every vehicle of a batch; seeds come from --seeds)"
        )
    if _number_kind(hint) is None:
        raise SweepError(
            f"--grid {name}: not a single number (a grid varies one number; use --set for the rest)"
        )
    return (name,)


def parse_grid(text: str) -> tuple[str, NDArray[np.float64]]:
    """``KEY=START:STOP:COUNT`` -> (KEY, numpy.linspace(START, STOP, COUNT)); the key is not resolved here."""
    label = f"--grid {_cut(text)!r}"
    form = "expected KEY=START:STOP:COUNT, e.g. g1=10:20:11"
    if "=" not in text:
        raise SweepError(f"{label}: {form}")
    key, spec = text.split("=", 1)
    key = key.strip()
    parts = [p.strip() for p in spec.split(":")]
    if not key or len(parts) != 3:
        raise SweepError(f"{label}: {form}")
    try:
        start, stop = float(parts[0]), float(parts[1])
    except ValueError:
        raise SweepError(
            f"{label}: START and STOP must be numbers, got {_cut(parts[0])!r} and {_cut(parts[1])!r}"
        ) from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise SweepError(f"{label}: START and STOP must be finite numbers")
    try:
        count = int(parts[2])
    except ValueError:
        raise SweepError(f"{label}: COUNT must be a whole number >= 1, got {_cut(parts[2])!r}") from None
    if count < 1:
        raise SweepError(f"{label}: COUNT must be a whole number >= 1, got {_cut(str(count))}")
    if count > MAX_CELLS:
        raise SweepError(
            f"{label}: COUNT {_cut(str(count))} is more than the {MAX_CELLS} cells a sweep may have"
        )
    return key, np.linspace(start, stop, count)


def _cut(text: str, width: int = 40) -> str:
    """``text`` cut short for an error line: a 400-digit COUNT need not be echoed whole."""
    return text if len(text) <= width else text[: width - 3] + "..."


def _num(v: float) -> str:
    """A number as short text that reads back to the same float (TOML and the command line)."""
    v = float(v)
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


# --- the plan -----------------------------------------------------------------------
@dataclass
class _Dim:
    name: str
    keys: tuple[str, ...]
    values: NDArray[np.float64]
    gain: bool


@dataclass
class _Variant:
    """Everything of a cell that is not a packed gain: one per distinct non-gain combination."""

    x0: NDArray[np.float64]
    params: NDArray[np.float64]
    ref: NDArray[np.float64]
    bands: NDArray[np.float64]
    wind: WindSpec
    matched: MatchedSpec


class _SeriesStore:
    """Wind (per WindSpec and seed) and matched torque (per MatchedSpec) series, LRU-cached by id."""

    def __init__(self, duration: float, period: float, capacity: int = 512) -> None:
        self.duration, self.period, self.capacity = duration, period, capacity
        self.wind_ids: dict[tuple[WindSpec, int], int] = {}
        self._wind_key: list[tuple[WindSpec, int]] = []  # id -> a (spec, seed) that draws it
        self._digests: dict[bytes, int] = {}
        self.tau_ids: dict[MatchedSpec, int] = {}
        self._tau_key: list[MatchedSpec] = []
        self._cache: OrderedDict[tuple[str, int], NDArray[np.float64]] = OrderedDict()

    def _draw_wind(self, spec: WindSpec, seed: int) -> NDArray[np.float64]:
        from stviz.disturbance import wind_draw

        return wind_draw(spec, self.duration, self.period, seed)  # what stviz.kernel.batch_from_preset flies

    def _draw_tau(self, spec: MatchedSpec) -> NDArray[np.float64]:
        from stviz.disturbance import matched_torque, sample_times

        return np.ascontiguousarray(matched_torque(spec, sample_times(self.duration, self.period)))

    def _keep(self, key: tuple[str, int], arr: NDArray[np.float64]) -> None:
        self._cache[key] = arr
        self._cache.move_to_end(key)
        while len(self._cache) > self.capacity:
            self._cache.popitem(last=False)

    def wind_id(self, spec: WindSpec, seed: int) -> int:
        """Id of the wind ``spec`` draws from ``seed``; byte-identical winds share one id."""
        key = (spec, seed)
        if key not in self.wind_ids:
            arr = self._draw_wind(spec, seed)
            digest = hashlib.blake2b(arr.tobytes(), digest_size=20).digest() + repr(arr.shape).encode()
            if digest not in self._digests:
                self._digests[digest] = len(self._wind_key)
                self._wind_key.append(key)
                self._keep(("w", self._digests[digest]), arr)
            self.wind_ids[key] = self._digests[digest]
        return self.wind_ids[key]

    def tau_id(self, spec: MatchedSpec) -> int:
        if spec not in self.tau_ids:
            self.tau_ids[spec] = len(self._tau_key)
            self._tau_key.append(spec)
        return self.tau_ids[spec]

    def wind(self, wid: int) -> NDArray[np.float64]:
        key = ("w", wid)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        arr = self._draw_wind(*self._wind_key[wid])
        self._keep(key, arr)
        return arr

    def tau(self, tid: int) -> NDArray[np.float64]:
        key = ("t", tid)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        arr = self._draw_tau(self._tau_key[tid])
        self._keep(key, arr)
        return arr

    @property
    def n_series(self) -> int:
        return len(self._wind_key) + len(self._tau_key)


@functools.cache
def _sweep_chunk_class() -> type:
    """:class:`SweepChunk`, made on first use (it subclasses ``stviz.kernel.BatchSpec``)."""
    from stviz import kernel as K

    @dataclass
    class SweepChunk(K.BatchSpec):  # type: ignore[misc]
        """A :class:`stviz.kernel.BatchSpec` whose vehicles may fly different matched torques.

        ``tau`` is (T, K, 3) here, vehicle v flying ``tau[tau_idx[v]]``; everything
        else is as in BatchSpec.
        """

        tau_idx: NDArray[np.int64] | None = None

        def run(self, metrics_from: float = 0.0) -> K.BatchResult:
            def w(a: NDArray[Any]) -> NDArray[Any]:
                # a dask worker may hand over read-only buffers: numba would compile a new signature
                return np.require(a, requirements=("C", "W"))

            metrics, div_time, div_code, final = K.run_batch(
                w(self.x0),
                w(self.gains),
                w(self.ctrl),
                w(self.params),
                w(self.ref),
                w(self.wind),
                w(self.wind_idx),
                w(self.tau),
                None if self.tau_idx is None else w(self.tau_idx),
                self.period,
                self.substeps,
                self.dt,
                self.n_steps,
                metrics_from,
                w(self.bands),
            )
            return K.BatchResult(self.vehicles, metrics, div_time, div_code, final)

    # pickled (to dask workers) by name: stviz.sweep.SweepChunk
    SweepChunk.__qualname__ = "SweepChunk"
    SweepChunk.__module__ = __name__
    globals()["SweepChunk"] = SweepChunk
    return SweepChunk


def __getattr__(name: str) -> Any:
    if name == "SweepChunk":
        return _sweep_chunk_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def fly_chunk(
    chunk: K.BatchSpec, metrics_from: float, metric_index: int
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Fly one chunk: (metric (N, 2) for x and y, divergence code (N,)). What a dask worker runs."""
    with _KERNEL_LOCK:
        res = chunk.run(metrics_from)
    return np.ascontiguousarray(res.metrics[:, :, metric_index]), res.div_code.copy()


class _Plan:
    """Cells, flights (cell x distinct wind) and chunks of one sweep."""

    def __init__(self, preset: Preset, dims: list[_Dim], seeds: list[int], controller: str) -> None:
        from stviz import kernel as K
        from stviz.presets import preset_table

        K.refuse_events(preset, "stviz sweep")
        self.preset, self.dims, self.seeds, self.controller = preset, dims, seeds, controller
        self.shape = tuple(len(d.values) for d in dims)
        self.n_cells = int(np.prod(self.shape))
        self.idx = np.unravel_index(np.arange(self.n_cells), self.shape)
        s = preset.sim
        self.period = s.control_period
        self.substeps = max(1, int(round(self.period / s.dt)))  # as Simulation and batch_from_preset
        self.dt = self.period / self.substeps
        self.n_steps = int(math.ceil(s.duration / self.period - 1e-9))
        self.ctrl_id = K.controller_id(controller)
        self.base_table = preset_table(preset)

        # packed gains of every cell
        base = K.pack_gains(preset.gains)
        self.gains = np.tile(base, (self.n_cells, 1))
        for d, dim in enumerate(dims):
            if not dim.gain:
                continue
            for key in dim.keys:
                for slot, conv in _gain_slots()[key]:
                    column = np.array([conv(v) for v in dim.values])
                    self.gains[:, slot] = column[self.idx[d]]
        g = self.gains
        self.hurwitz = np.ones(self.n_cells, dtype=bool)
        for k1, k2, k3 in ((K.G_STX_K1, K.G_STX_K2, K.G_STX_K3), (K.G_STY_K1, K.G_STY_K2, K.G_STY_K3)):
            self.hurwitz &= (g[:, k1] > 0) & (g[:, k3] > 0) & (g[:, k2] * g[:, k3] > g[:, k1])

        # variants: one per combination of the non-gain dimensions
        other = [d for d, dim in enumerate(dims) if not dim.gain]
        other_shape = tuple(self.shape[d] for d in other)
        if other:
            self.cell_variant = np.ravel_multi_index(tuple(self.idx[d] for d in other), other_shape)
        else:
            self.cell_variant = np.zeros(self.n_cells, dtype=np.int64)
        self.variants: list[_Variant] = []
        for combo in _indices(other_shape):
            p = preset
            for d, i in zip(other, combo, strict=True):
                for key in dims[d].keys:
                    p = _replace_path(p, key.split("."), dims[d].values[i], _leaf(key)[0])  # type: ignore[index]
            self.variants.append(_variant_of(p))
        self._check_corners(other)
        self._vx0 = np.stack([v.x0 for v in self.variants])
        self._vparams = np.stack([v.params for v in self.variants])
        self._vref = np.stack([v.ref for v in self.variants])
        self._vbands = np.stack([v.bands for v in self.variants])

        # flights: each cell once per distinct wind among its seeds
        self.store = _SeriesStore(s.duration, self.period)
        n_var = len(self.variants)
        wind_ids = np.array(
            [[self.store.wind_id(v.wind, seed) for seed in seeds] for v in self.variants], dtype=np.int64
        ).reshape(n_var, len(seeds))
        self.variant_tau = np.array([self.store.tau_id(v.matched) for v in self.variants], dtype=np.int64)
        uniq, first, inv = [], [], np.empty_like(wind_ids)
        for v in range(n_var):
            u, f, i = np.unique(wind_ids[v], return_index=True, return_inverse=True)
            uniq.append(u)
            first.append(f)
            inv[v] = i.reshape(-1)
        n_u = np.array([len(u) for u in uniq], dtype=np.int64)
        per_cell = n_u[self.cell_variant]
        offsets = np.concatenate(([0], np.cumsum(per_cell)[:-1]))
        self.n_flights = int(per_cell.sum())
        self.flight_cell = np.repeat(np.arange(self.n_cells), per_cell)
        if n_var == 1:
            self.flight_wind = np.tile(uniq[0], self.n_cells)
            self.flight_seed = np.tile(np.asarray(seeds)[first[0]], self.n_cells)
        else:
            self.flight_wind = np.concatenate([uniq[v] for v in self.cell_variant])
            self.flight_seed = np.concatenate([np.asarray(seeds)[first[v]] for v in self.cell_variant])
        self.cell_seed_flight = offsets[:, None] + inv[self.cell_variant]

    def _check_corners(self, other: list[int]) -> None:
        """The corner cells built through ``--set`` on the TOML table give the same gains and preset."""
        from stviz import kernel as K
        from stviz.presets import PresetError, apply_overrides, preset_from_dict

        for corner in _indices(tuple(2 if n > 1 else 1 for n in self.shape)):
            pos = tuple(0 if c == 0 else n - 1 for c, n in zip(corner, self.shape, strict=True))
            cell = int(np.ravel_multi_index(pos, self.shape))
            sets = self.cell_sets(cell)
            label = ", ".join(sets)
            try:
                full = preset_from_dict(
                    apply_overrides(self.base_table, sets), f"--grid cell {label}", check_hurwitz=False
                )
            except PresetError as err:
                raise SweepError(f"--grid: {err}") from None
            fast = K.pack_gains(full.gains)
            if not np.array_equal(fast, self.gains[cell]):
                raise RuntimeError(f"sweep: packed gains of cell {label} differ from the preset's")  # a bug
            expected = _variant_of(full)
            got = self.variants[int(self.cell_variant[cell])]
            same = all(
                np.array_equal(getattr(expected, f), getattr(got, f))
                for f in ("x0", "params", "ref", "bands")
            )
            if not same or expected.wind != got.wind or expected.matched != got.matched:
                raise RuntimeError(f"sweep: the preset of cell {label} differs from the --set one")  # a bug

    def cell_values(self, cell: int) -> dict[str, float]:
        return {dim.name: float(dim.values[self.idx[d][cell]]) for d, dim in enumerate(self.dims)}

    def cell_changes(self, cell: int) -> dict[str, float]:
        out: dict[str, float] = {}
        for d, dim in enumerate(self.dims):
            v = float(dim.values[self.idx[d][cell]])
            for key in dim.keys:
                kind = _number_kind(_leaf(key)[0])  # type: ignore[index]
                out[key] = int(v) if kind is int else v
        return out

    def cell_sets(self, cell: int) -> list[str]:
        return [f"{k}={_num(v)}" for k, v in self.cell_changes(cell).items()]

    def chunk_bounds(self, size: int) -> list[tuple[int, int]]:
        """[lo, hi) flight ranges of at most ``size`` flights and MAX_SERIES_PER_CHUNK distinct series."""
        size = max(1, int(size))
        if self.store.n_series <= MAX_SERIES_PER_CHUNK:
            return [(lo, min(lo + size, self.n_flights)) for lo in range(0, self.n_flights, size)]
        bounds, lo = [], 0
        winds: set[int] = set()
        taus: set[int] = set()
        flight_tau = self.variant_tau[self.cell_variant[self.flight_cell]]
        for f in range(self.n_flights):
            w, t = int(self.flight_wind[f]), int(flight_tau[f])
            grows = (w not in winds) + (t not in taus)
            if f > lo and (f - lo >= size or len(winds) + len(taus) + grows > MAX_SERIES_PER_CHUNK):
                bounds.append((lo, f))
                lo, winds, taus = f, set(), set()
            winds.add(w)
            taus.add(t)
        if lo < self.n_flights:
            bounds.append((lo, self.n_flights))
        return bounds

    def chunk(self, lo: int, hi: int) -> Any:
        """Flights [lo, hi) as a :class:`SweepChunk`."""
        from stviz import kernel as K

        cells = self.flight_cell[lo:hi]
        var = self.cell_variant[cells]
        n = hi - lo
        w_ids, w_idx = np.unique(self.flight_wind[lo:hi], return_inverse=True)
        t_ids, t_idx = np.unique(self.variant_tau[var], return_inverse=True)
        vx0, vparams, vref, vbands = self._vx0, self._vparams, self._vref, self._vbands
        controller = self.controller
        seeds = self.flight_seed[lo:hi]
        sets_of: dict[int, tuple[str, ...]] = {}
        vehicles = []
        for c, seed in zip(cells.tolist(), seeds.tolist(), strict=True):
            if c not in sets_of:
                sets_of[c] = tuple(self.cell_sets(c))
            vehicles.append(K.Vehicle(controller, sets_of[c], int(seed)))
        return _sweep_chunk_class()(
            x0=np.ascontiguousarray(vx0[var]),
            gains=np.ascontiguousarray(self.gains[cells]),
            ctrl=np.full(n, self.ctrl_id, dtype=np.int64),
            params=np.ascontiguousarray(vparams[var]),
            ref=np.ascontiguousarray(vref[var]),
            wind=np.stack([self.store.wind(int(i)) for i in w_ids]),
            wind_idx=np.ascontiguousarray(w_idx.reshape(-1), dtype=np.int64),
            tau=np.stack([self.store.tau(int(i)) for i in t_ids]),
            period=self.period,
            substeps=self.substeps,
            dt=self.dt,
            n_steps=self.n_steps,
            bands=np.ascontiguousarray(vbands[var]),
            vehicles=vehicles,
            tau_idx=np.ascontiguousarray(t_idx.reshape(-1), dtype=np.int64),
        )


def _indices(shape: tuple[int, ...]) -> Iterator[tuple[int, ...]]:
    """Every index tuple of ``shape`` in C order (one empty tuple for shape ())."""
    return itertools.product(*(range(n) for n in shape))


def _replace_path(obj: Any, path: list[str], value: float, hint: Any) -> Any:
    """``obj`` with the dotted field ``path`` set to ``value`` (dataclasses.replace down the path)."""
    if len(path) == 1:
        v: Any = int(value) if _number_kind(hint) is int else float(value)
        return dataclasses.replace(obj, **{path[0]: v})
    return dataclasses.replace(obj, **{path[0]: _replace_path(getattr(obj, path[0]), path[1:], value, hint)})


def _variant_of(p: Preset) -> _Variant:
    from stviz import kernel as K

    reference = p.build_reference()
    lengths = reference.lengths
    return _Variant(
        x0=p.initial_state(),
        params=p.vehicle.as_array(),
        ref=K.pack_reference(reference),
        bands=np.array([settle_band(lengths[0]), settle_band(lengths[1])]),
        wind=p.wind,
        matched=p.matched,
    )


def _affects(key: str, controller: str) -> bool:
    """Does ``controller`` read the field ``key``? (The surface k1..k3 is shared by the sliding modes.)"""
    parts = key.split(".")
    if parts[0] == "super_twisting":
        return controller == "super-twisting" or (
            controller.startswith("smc") and parts[2] in ("k1", "k2", "k3")
        )
    if parts[0] == "smc":
        return controller == "smc-tanh" or (controller == "smc-sign" and parts[2] == "gain")
    if parts[0] == "pd":
        return controller == "pd"
    return True


# --- the result ---------------------------------------------------------------------
@dataclass(frozen=True)
class BestCell:
    """The best cell: its grid values, the preset fields they set, its figures and how to fly it."""

    index: int
    values: dict[str, float]  #: grid name -> value
    changes: dict[str, float]  #: dotted preset key -> value (``stviz.presets.with_fields`` takes it)
    mean: float  #: mean of the metric over seeds and the chosen axes
    worst: float  #: max over seeds of the metric's mean over the chosen axes
    per_axis: dict[str, dict[str, float]]  #: axis -> {"mean", "worst"} over seeds
    command: str  #: the ``stviz run`` command line that flies it (first seed)


@dataclass(eq=False)
class SweepResult:
    """What :func:`run_sweep` measured. Cells are in C order over the grid (first grid slowest).

    ``values`` (cells, seeds, 2): the metric of x then y per cell and seed
    (``settling_time`` never reached is inf); ``diverged_runs`` (cells, seeds);
    ``hurwitz`` (cells,): both axes' k1..k3 Hurwitz (``stviz run`` refuses the
    others, so they are never the best cell).
    """

    preset: Preset
    #: the --preset of the reproduce command (None: not a built-in or a file, see :meth:`command`)
    source: str | None
    #: the --set items that make ``source`` into ``preset`` (None: no such list was found)
    base_overrides: tuple[str, ...] | None
    controller: str
    axis: str
    metric: str
    metrics_from: float
    seeds: list[int]
    grid: dict[str, NDArray[np.float64]]
    keys: dict[str, tuple[str, ...]]
    values: NDArray[np.float64]
    diverged_runs: NDArray[np.bool_]
    hurwitz: NDArray[np.bool_]
    flights: int
    timing: dict[str, Any]
    warnings: list[str] = field(default_factory=list)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.grid.values())

    @property
    def cells(self) -> int:
        return int(np.prod(self.shape))

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[self.axis]

    def _scores(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        sel = [("x", "y").index(a) for a in self.axes]
        per_seed = self.values[:, :, sel].mean(axis=2)  # (cells, seeds)
        return per_seed.mean(axis=1), per_seed.max(axis=1)

    @functools.cached_property
    def table(self) -> dict[str, NDArray[Any]]:
        """One array per column, one row per cell: grid values, ``{metric}_{axis}_mean|worst``,
        ``{metric}_mean|worst`` (over the chosen axes), ``diverged`` (seeds), ``hurwitz``."""
        idx = np.unravel_index(np.arange(self.cells), self.shape)
        out: dict[str, NDArray[Any]] = {}
        for d, (name, vals) in enumerate(self.grid.items()):
            out[name] = vals[idx[d]]
        m = self.metric
        for a, axis in enumerate(("x", "y")):
            out[f"{m}_{axis}_mean"] = self.values[:, :, a].mean(axis=1)
            out[f"{m}_{axis}_worst"] = self.values[:, :, a].max(axis=1)
        mean, worst = self._scores()
        out[f"{m}_mean"], out[f"{m}_worst"] = mean, worst
        out["diverged"] = self.diverged_runs.sum(axis=1).astype(np.int64)
        out["hurwitz"] = self.hurwitz.astype(np.int64)
        return out

    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean of the metric over seeds and chosen axes, shaped as the grid."""
        return self.table[f"{self.metric}_mean"].reshape(self.shape)

    @property
    def worst(self) -> NDArray[np.float64]:
        """Worst case over seeds (of the chosen axes' mean), shaped as the grid."""
        return self.table[f"{self.metric}_worst"].reshape(self.shape)

    def eligible(self) -> NDArray[np.bool_]:
        """Cells that may be the best: never diverged, Hurwitz, finite mean."""
        mean = self.table[f"{self.metric}_mean"]
        return (self.table["diverged"] == 0) & self.hurwitz & np.isfinite(mean)

    def cell_values(self, i: int) -> dict[str, float]:
        idx = np.unravel_index(i, self.shape)
        return {name: float(vals[idx[d]]) for d, (name, vals) in enumerate(self.grid.items())}

    def cell_changes(self, i: int) -> dict[str, float]:
        out: dict[str, float] = {}
        for name, v in self.cell_values(i).items():
            for key in self.keys[name]:
                out[key] = int(v) if _number_kind(_leaf(key)[0]) is int else v  # type: ignore[index]
        return out

    def command(self, i: int) -> str:
        """``stviz run`` command line that flies cell ``i`` on the first seed.

        When the base preset is neither a built-in nor a file plus ``--set`` items
        (an edited preset), ``--preset`` reads ``PRESET.toml``: the base preset
        written by ``stviz.presets.to_toml``.
        """
        reproducible = self.source is not None and self.base_overrides is not None
        where = self.source if reproducible else "PRESET.toml"
        parts = ["stviz", "run", "--preset", shlex.quote(str(where)), "--controller", self.controller]
        sets = list(self.base_overrides or ()) if reproducible else []
        if self.seeds[0] != self.preset.sim.seed:
            sets.append(f"sim.seed={self.seeds[0]}")
        sets += [f"{k}={_num(v)}" for k, v in self.cell_changes(i).items()]
        for s in sets:
            parts += ["--set", shlex.quote(s)]
        parts += ["--metrics-from", _num(self.metrics_from)]
        return " ".join(parts)

    def preset_of(self, i: int) -> Preset:
        """The base preset with cell ``i``'s values (validated as a file is)."""
        from stviz.presets import with_fields

        return with_fields(self.preset, dict(self.cell_changes(i)), source=f"sweep cell {i}")

    @functools.cached_property
    def best(self) -> BestCell | None:
        """The lowest mean over the chosen axes among eligible cells (first on ties), or None."""
        ok = self.eligible()
        if not ok.any():
            return None
        mean, worst = self._scores()
        i = int(np.argmin(np.where(ok, mean, np.inf)))
        t = self.table
        return BestCell(
            index=i,
            values=self.cell_values(i),
            changes=self.cell_changes(i),
            mean=float(mean[i]),
            worst=float(worst[i]),
            per_axis={
                a: {
                    "mean": float(t[f"{self.metric}_{a}_mean"][i]),
                    "worst": float(t[f"{self.metric}_{a}_worst"][i]),
                }
                for a in ("x", "y")
            },
            command=self.command(i),
        )

    # --- outputs ----------------------------------------------------------------
    def to_csv(self, path: str | Path) -> Path:
        """``sweep.csv``: a header row and one row per cell (the columns of :attr:`table`)."""
        path = Path(path)
        cols = self.table
        names = list(cols)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for i in range(self.cells):
                w.writerow([_csv_value(cols[n][i]) for n in names])
        return path

    def summary(self) -> dict[str, Any]:
        """The ``sweep.json`` object: best cell, grid, metric, seeds, timing."""
        best = self.best
        return _finite(
            {
                "preset": self.preset.name,
                "source": self.source,
                "set": None if self.base_overrides is None else list(self.base_overrides),
                "controller": self.controller,
                "axis": self.axis,
                "metric": self.metric,
                "metric_unit": METRIC_UNITS.get(self.metric, ""),
                "metrics_from_s": self.metrics_from,
                "seeds": self.seeds,
                "grid": {
                    name: {"keys": list(self.keys[name]), "values": [float(v) for v in vals]}
                    for name, vals in self.grid.items()
                },
                "cells": self.cells,
                "vehicles": self.cells * len(self.seeds),
                "flights": self.flights,
                "diverged_cells": int((self.table["diverged"] > 0).sum()),
                "not_hurwitz_cells": int((~self.hurwitz).sum()),
                "best": None if best is None else dataclasses.asdict(best),
                "timing": self.timing,
                "warnings": self.warnings,
            }
        )

    def to_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.summary(), indent=2, allow_nan=False) + "\n")
        return path

    def heatmap(self, path: str | Path, dpi: int = 110) -> Path:
        """``heatmap.png``: mean and worst case side by side (2-D grid), or both as lines (1-D)."""
        try:
            import matplotlib
            from matplotlib.colors import LogNorm, Normalize
            from matplotlib.figure import Figure
            from matplotlib.patches import Rectangle
        except ImportError:
            raise MissingDependency(
                "the sweep heat map needs matplotlib: pip install 'stviz[plot]' (or pip install matplotlib)"
            ) from None
        path = Path(path)
        names = list(self.grid)
        unit = METRIC_UNITS.get(self.metric, "")
        label = f"{self.metric} [{unit}]" if unit else self.metric
        axes_txt = " and ".join(self.axes)
        k = len(self.seeds)
        bad = self.table["diverged"] > 0
        mean = np.where(bad, np.nan, self.table[f"{self.metric}_mean"])
        worst = np.where(bad, np.nan, self.table[f"{self.metric}_worst"])
        best = self.best
        title = f"{self.preset.name}, {self.controller}: {self.metric} on {axes_txt} from t = {_num(self.metrics_from)} s"
        if len(names) == 1:
            fig = Figure(figsize=(7.5, 4.2), dpi=dpi)
            ax = fig.add_subplot()
            x = self.grid[names[0]]
            ax.plot(x, mean, "o-", ms=3, lw=1.4, label=f"mean over {k} seed{'s' * (k > 1)}")
            ax.plot(x, worst, "s--", ms=3, lw=1.2, label="worst case (max over seeds)")
            if bad.any():
                ax.plot(x[bad], np.zeros(int(bad.sum())), "x", color="#d62728", ms=7,
                        transform=ax.get_xaxis_transform(), clip_on=False, label="diverged")  # fmt: skip
            if (~self.hurwitz).any():
                nh = ~self.hurwitz & ~bad
                ax.plot(
                    x[nh], mean[nh], "o", mfc="none", mec="#7f7f7f", ms=9, label="not Hurwitz (never best)"
                )
            if best is not None:
                ax.plot([x[best.index]], [best.mean], "*", color="#d62728", ms=14, label="best")
            ax.set(xlabel=_axis_label(names[0], self.keys[names[0]]), ylabel=label, title=title)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        else:
            fig = Figure(figsize=(12.0, 4.8), dpi=dpi, layout="constrained")
            xs, ys = self.grid[names[0]], self.grid[names[1]]
            finite = np.concatenate([mean[np.isfinite(mean)], worst[np.isfinite(worst)]])
            if finite.size and finite.min() > 0 and finite.max() / finite.min() > 50:
                norm: Any = LogNorm(finite.min(), finite.max())
            elif finite.size:
                norm = Normalize(
                    finite.min(), finite.max() if finite.max() > finite.min() else finite.min() + 1e-12
                )
            else:
                norm = Normalize(0.0, 1.0)
            axs = fig.subplots(1, 2, sharey=True)
            cmap = matplotlib.colormaps["viridis"].with_extremes(bad="#d9d9d9")
            panels = (
                (mean, f"mean over {k} seed{'s' * (k > 1)}"),
                (worst, "worst case (max over seeds)"),
            )
            for ax, (z, sub) in zip(axs, panels, strict=True):
                grid = np.ma.masked_invalid(z.reshape(self.shape).T)  # rows = second grid
                mesh = ax.pcolormesh(_edges(xs), _edges(ys), grid, norm=norm, cmap=cmap, shading="flat")
                if self.cells <= 64:  # small grids: the numbers too
                    for i0, x in enumerate(xs):
                        for i1, y in enumerate(ys):
                            if not np.ma.is_masked(grid[i1, i0]):
                                v = float(grid[i1, i0])
                                light = norm(v) < 0.6
                                ax.text(x, y, f"{v:.3g}", ha="center", va="center", fontsize=7,
                                        color="white" if light else "black")  # fmt: skip
                ex, ey = _edges(xs), _edges(ys)
                not_h = np.argwhere(~self.hurwitz.reshape(self.shape))
                for i0, i1 in not_h[:MAX_HATCHED]:  # hatched: flown, but stviz run would refuse them
                    ax.add_patch(Rectangle((ex[i0], ey[i1]), ex[i0 + 1] - ex[i0], ey[i1 + 1] - ey[i1],
                                           fill=False, hatch="//", ec="white", lw=0.0, alpha=0.6))  # fmt: skip
                if best is not None:
                    i0, i1 = np.unravel_index(best.index, self.shape)
                    ax.add_patch(Rectangle((ex[i0], ey[i1]), ex[i0 + 1] - ex[i0], ey[i1 + 1] - ey[i1],
                                           fill=False, ec="#d62728", lw=2.2, label="best"))  # fmt: skip
                    if self.cells > 64:
                        ax.plot([xs[i0]], [ys[i1]], "*", color="#d62728", mec="white", ms=12)
                ax.set(xlabel=_axis_label(names[0], self.keys[names[0]]), title=sub)
            axs[0].set_ylabel(_axis_label(names[1], self.keys[names[1]]))
            fig.colorbar(mesh, ax=list(axs), label=label)
            note = "; red: best cell" + ("; grey: diverged on a seed" if bad.any() else "")
            note += "; hatched: not Hurwitz" if (~self.hurwitz).any() else ""
            fig.suptitle(title + note, fontsize=10)
        fig.savefig(path, format="png")
        return path


def _axis_label(name: str, keys: tuple[str, ...]) -> str:
    return name if keys == (name,) else f"{name} ({', '.join(keys)})"


def _edges(c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cell edges around centres ``c`` (a single centre gets a unit-ish cell)."""
    c = np.asarray(c, dtype=float)
    if c.size == 1:
        h = max(abs(c[0]) * 0.05, 0.5)
        return np.array([c[0] - h, c[0] + h])
    mid = (c[1:] + c[:-1]) / 2.0
    return np.concatenate(([c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]))


def _csv_value(v: Any) -> str:
    if isinstance(v, (np.integer, int)):
        return str(int(v))
    return repr(float(v))


def _finite(obj: Any) -> Any:
    """JSON-safe copy: NaN and inf become None."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _toml_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return _num(v) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_text(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as a --set value")  # pragma: no cover - presets hold no other types


def _sets_between(source: str, target: Preset) -> list[str] | None:
    """``--set`` items that turn preset ``source`` into ``target`` (name, description and controller
    aside), checked by loading them; None if there are none that do."""
    from stviz.presets import load_preset, preset_table

    try:
        base = load_preset(source)
    except UserError:
        return None
    sets: list[str] = []

    def walk(b: dict[str, Any], t: dict[str, Any], prefix: str) -> None:
        for k, v in t.items():
            if not prefix and k in ("name", "description", "controller"):
                continue
            if isinstance(v, dict):
                sub = b.get(k)
                walk(sub if isinstance(sub, dict) else {}, v, f"{prefix}{k}.")
            elif k not in b or b[k] != v or type(b[k]) is not type(v):
                sets.append(f"{prefix}{k}={_toml_text(v)}")

    walk(preset_table(base), preset_table(target), "")
    try:
        again = load_preset(source, sets or None)
    except UserError:
        return None
    fixed = dataclasses.replace(
        again, name=target.name, description=target.description, controller=target.controller
    )
    return sets if fixed == target else None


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
    from stviz import kernel as K
    from stviz.presets import builtin_presets, load_preset

    t_start = time.perf_counter()
    if isinstance(preset, str):
        source = source or preset
        preset = load_preset(preset, list(base_overrides or ()) or None)
        base_overrides = list(base_overrides or ())
    elif base_overrides is None:
        source = source or (preset.name if preset.name in builtin_presets() else None)
        base_overrides = _sets_between(source, preset) if source is not None else None
    if controller not in K.CONTROLLERS:
        raise SweepError(
            f"--controller: unknown controller {controller!r}; expected one of {', '.join(K.CONTROLLERS)}"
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
    if client is None:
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


def _fly_on_dask(
    client: Any,
    plan: _Plan,
    bounds: list[tuple[int, int]],
    metrics_from: float,
    metric_index: int,
    n_workers: int,
) -> Iterator[tuple[tuple[int, int], tuple[NDArray[np.float64], NDArray[np.int64]]]]:
    """Submit the chunks (a few in flight per worker) and yield their results as they come."""
    try:
        from distributed import as_completed
    except ImportError:
        raise MissingDependency("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    token = uuid.uuid4().hex[:12]
    pending = iter(enumerate(bounds))
    where: dict[str, tuple[int, int]] = {}

    def submit() -> Any:
        nxt = next(pending, None)
        if nxt is None:
            return None
        i, (lo, hi) = nxt
        fut = client.submit(
            fly_chunk,
            plan.chunk(lo, hi),
            metrics_from,
            metric_index,
            key=f"stviz-sweep-{token}-{i}",
            pure=False,
        )
        where[fut.key] = (lo, hi)
        return fut

    first = [f for f in (submit() for _ in range(2 * n_workers + 1)) if f is not None]
    live = list(first)
    ac = as_completed(first, loop=client.loop, with_results=True)
    try:
        for fut, result in ac:
            nxt = submit()
            if nxt is not None:
                live.append(nxt)
                ac.add(nxt)
            yield where[fut.key], result
    except UserError:
        raise
    except Exception as err:
        client.cancel(live)
        text = " ".join(str(err).split()) or type(err).__name__
        raise SweepError(f"--dask: a chunk failed on the cluster: {type(err).__name__}: {text}") from None


def connect(address: str, timeout: float | None = None) -> Any:
    """A ``dask.distributed.Client`` on the scheduler at ``address``; one-line errors naming --dask."""
    try:
        from distributed import Client
    except ImportError:
        raise MissingDependency("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        return Client(address, timeout=timeout or DASK_CONNECT_TIMEOUT, set_as_default=False)
    except Exception as err:  # OSError, TimeoutError, ValueError for a malformed address
        text = " ".join(str(err).split()) or type(err).__name__
        raise SweepError(f"--dask: cannot reach a dask scheduler at {address!r}: {text}") from None


# --- command line -------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``stviz sweep``."""
    parser.add_argument("--preset", default="paper-sim", metavar="NAME|FILE.toml",
                        help="built-in preset name or a TOML file (default: paper-sim)")  # fmt: skip
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=START:STOP:COUNT",
        help="a grid axis, numpy.linspace(START, STOP, COUNT); KEY is k1, k2, k3, g1, g2 or L "
        "(super_twisting.<axis>.KEY on --axis) or a dotted preset key (pd.x.kp, matched.amplitude); "
        "give it once or twice",
    )
    parser.add_argument("--axis", default="both", metavar="x|y|both",
                        help="axes the short keys set and the metric is averaged over (default: both)")  # fmt: skip
    parser.add_argument("--controller", default="super-twisting", metavar="NAME|NAMES|all",
                        help="controller flown: pd, pid, super-twisting, smc-sign or smc-tanh (default: super-twisting); "
                        "a comma list or all flies each on the same grid and seeds: the envelope of who wins where")  # fmt: skip
    parser.add_argument("--tuned", type=Path, default=None, metavar="DIR",
                        help="with several controllers: each flies the gains of DIR/NAME.toml where there is "
                        "one (what stviz tune --out wrote), on --preset's vehicle, path and disturbances")  # fmt: skip
    parser.add_argument("--seeds", default="1", metavar="K",
                        help="wind seeds per cell: the preset's seed, seed + 1, ... (default: 1)")  # fmt: skip
    parser.add_argument("--metric", default="rmse", metavar="NAME",
                        help=f"metric to minimise: {', '.join(METRIC_NAMES)} (default: rmse)")  # fmt: skip
    parser.add_argument("--metrics-from", default="20", metavar="SECONDS",
                        help="compute the metric from this time on (default: 20)")  # fmt: skip
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the base preset, as stviz run --set (repeatable)")  # fmt: skip
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="write sweep.csv, heatmap.png and sweep.json here"
    )
    parser.add_argument("--dask", default=None, metavar="ADDRESS",
                        help="fly the chunks on this dask.distributed scheduler (e.g. tcp://127.0.0.1:8786)")  # fmt: skip


class _ProgressBar:
    """A tqdm bar on a terminal's stderr (a plain counter without tqdm); silent otherwise."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self.bar: Any = None
        self.counter = False

    def __call__(self, done: int, total: int) -> None:
        if not self.tty:
            return
        if self.bar is None and not self.counter:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit="vehicle", file=self.stream, desc="sweep", leave=False)
            except ImportError:
                self.counter = True
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
        else:
            self.stream.write(f"\rsweep: {done}/{total} vehicles")
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.counter:
            self.stream.write("\n")


def _int_arg(text: str, name: str, lo: int, hi: int) -> int:
    try:
        v = int(str(text).strip())
    except ValueError:
        raise SweepError(f"{name}: expected a whole number from {lo} to {hi}, got {text!r}") from None
    if not lo <= v <= hi:
        raise SweepError(f"{name}: expected a whole number from {lo} to {hi}, got {v}")
    return v


def _float_arg(text: str, name: str) -> float:
    try:
        v = float(str(text).strip())
    except ValueError:
        raise SweepError(f"{name}: expected seconds, got {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise SweepError(f"{name}: must be a finite number >= 0, got {text!r}")
    return v


def main(args: argparse.Namespace) -> int:
    """``stviz sweep``: 0 with a best cell, 1 if every cell diverged (outputs still written)."""
    from stviz import kernel as K
    from stviz._jit import announce_compile
    from stviz.presets import load_preset

    seeds = _int_arg(args.seeds, "--seeds", 1, MAX_SEEDS)
    metrics_from = _float_arg(args.metrics_from, "--metrics-from")
    if args.axis not in AXES:
        raise SweepError(f"--axis: {args.axis!r} is not one of x, y, both")
    if args.metric not in METRIC_NAMES:
        raise SweepError(
            f"--metric: unknown metric {args.metric!r}; expected one of {', '.join(METRIC_NAMES)}"
        )
    names = (
        [n.strip() for n in args.controller.split(",")] if args.controller != "all" else list(K.CONTROLLERS)
    )
    for name in names:
        if name not in K.CONTROLLERS:
            raise SweepError(
                f"--controller: unknown controller {name!r}; expected all or one of {', '.join(K.CONTROLLERS)}"
            )
    if args.tuned is not None and len(names) < 2:
        raise SweepError(
            "--tuned: gives tuned gains to an envelope of several controllers (--controller a,b)"
        )
    grid: dict[str, NDArray[np.float64]] = {}
    for text in args.grid:
        key, values = parse_grid(text)
        if key in grid:
            raise SweepError(f"--grid {key}: given twice")
        grid[key] = values
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise SweepError(f"--out: {args.out} exists and is not a directory")
    preset = load_preset(args.preset, list(args.overrides))
    dims = _dims(preset, grid, args.axis)  # check the grid before connecting anywhere
    if len(names) > 1:
        return _envelope_main(args, preset, grid, names, seeds, metrics_from)

    client = connect(args.dask) if args.dask else None
    bar = _ProgressBar()

    def progress(done: int, total: int) -> None:
        if done == 0:  # run_sweep has checked everything and starts flying: a typo got one line, not two
            announce_compile()
        bar(done, total)

    try:
        result = run_sweep(
            preset, grid, seeds, args.controller, args.axis, args.metric, metrics_from,
            client=client, progress=progress, source=args.preset, base_overrides=list(args.overrides),
        )  # fmt: skip
    finally:
        bar.close()
        if client is not None:
            client.close()
    t = result.timing
    vehicles = result.cells * len(result.seeds)
    shared = (
        f" ({result.flights} flown: the winds of the seeds are identical)"
        if result.flights < vehicles
        else ""
    )
    print(
        f"sweep: {vehicles} vehicles{shared} in {t['fly_s']:.2f} s on {t['backend']}, "
        f"{t['vehicle_seconds_per_s'] or 0:.0f} vehicle-seconds/s",
        file=sys.stderr,
    )
    for w in result.warnings:
        print(f"stviz: warning: {w}", file=sys.stderr)

    k = len(result.seeds)
    shape = f"{' x '.join(map(str, result.shape))} = " if len(result.shape) > 1 else ""
    seeds_txt = f"seed {result.seeds[0]}" if k == 1 else f"seeds {result.seeds[0]}..{result.seeds[-1]}"
    print(
        f"sweep {result.preset.name}, {result.controller}: {shape}{result.cells} "
        f"cells x {k} {seeds_txt}, {result.metric} on {' and '.join(result.axes)} from t = {_num(metrics_from)} s"
    )
    for d in dims:
        vals = d.values
        span = _num(vals[0]) if vals.size == 1 else f"{_num(vals[0])} .. {_num(vals[-1])}, {vals.size} values"
        keys = "" if d.keys == (d.name,) else f" = {', '.join(d.keys)}"
        print(f"  {d.name}{keys}: {span}")
    diverged = int((result.table["diverged"] > 0).sum())
    not_hurwitz = int((~result.hurwitz).sum())
    print(f"  diverged on some seed: {diverged} of {result.cells} cells; not Hurwitz: {not_hurwitz}")
    best = result.best
    unit = METRIC_UNITS.get(result.metric, "")
    status = 0
    if best is None:
        print("no best cell: every cell diverged (or is not Hurwitz)")
        status = 1
    else:
        cell = ", ".join(f"{k} = {v:.6g}" for k, v in best.values.items())
        print(f"best cell (lowest mean {result.metric}, diverged cells excluded): {cell}")
        per = "; ".join(
            f"{a}: mean {_fmt(best.per_axis[a]['mean'])}, worst {_fmt(best.per_axis[a]['worst'])}"
            for a in ("x", "y")
        )
        print(f"  {result.metric} ({unit}): mean {_fmt(best.mean)}, worst {_fmt(best.worst)} ({per})")
        more = f" (the figures above are over {seeds_txt})" if len(result.seeds) > 1 else ""
        print(f"reproduce{more}:")
        print(f"  {best.command}")
    if args.out is not None:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
            result.to_csv(args.out / "sweep.csv")
            result.to_json(args.out / "sweep.json")
            result.heatmap(args.out / "heatmap.png")  # last: without matplotlib the numbers are kept
        except OSError as err:
            raise SweepError(f"--out: cannot write in {args.out}: {err.strerror or err}") from None
        print(f"wrote {args.out}/ (sweep.csv, heatmap.png, sweep.json)")
    else:
        print("add --out DIR to write sweep.csv, heatmap.png and sweep.json")
    return status


def _envelope_main(
    args: argparse.Namespace,
    preset: Preset,
    grid: dict[str, NDArray[np.float64]],
    names: list[str],
    seeds: int,
    metrics_from: float,
) -> int:
    """``stviz sweep`` with several controllers: the disturbance envelope (``stviz.envelope``)."""
    from stviz._jit import announce_compile
    from stviz.envelope import run_envelope
    from stviz.presets import load_preset

    if args.axis != "both":
        raise SweepError("--axis: an envelope scores both axes; leave --axis out")
    gains_from: dict[str, Preset] = {}
    if args.tuned is not None:
        if not args.tuned.is_dir():
            raise SweepError(f"--tuned: {args.tuned} is not a folder (give the --out DIR of stviz tune)")
        for name in names:
            f = args.tuned / f"{name}.toml"
            if f.is_file():
                gains_from[name] = load_preset(str(f))
        if not gains_from:
            raise SweepError(f"--tuned: {args.tuned} holds none of {', '.join(n + '.toml' for n in names)}")
    client = connect(args.dask) if args.dask else None
    bar = _ProgressBar()

    def progress(done: int, total: int) -> None:
        if done == 0:
            announce_compile()
        bar(done, total)

    try:
        env = run_envelope(
            preset, grid, names, seeds, args.metric, metrics_from, client, progress, gains_from,
            source=args.preset, base_overrides=list(args.overrides),
        )  # fmt: skip
    finally:
        bar.close()
        if client is not None:
            client.close()
    tuned = f"; tuned gains for {', '.join(gains_from)} from {args.tuned}" if gains_from else ""
    print(env.format())
    print(f"gains: {preset.name}'s{tuned}")
    if args.out is not None:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
            env.to_csv(args.out / "envelope.csv")
            env.to_json(args.out / "envelope.json")
            env.heatmap(args.out / "envelope.png")  # last: without matplotlib the numbers are kept
        except OSError as err:
            raise SweepError(f"--out: cannot write in {args.out}: {err.strerror or err}") from None
        print(f"wrote {args.out}/ (envelope.csv, envelope.png, envelope.json)")
    else:
        print("add --out DIR to write envelope.csv, envelope.png and envelope.json")
    return 0


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    return f"{v:.4g}"


__all__ = [
    "CHUNK_SIZE",
    "MAX_CELLS",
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
