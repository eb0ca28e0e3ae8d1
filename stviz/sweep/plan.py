"""The plan of a sweep: cells x seeds as chunks of batch-kernel vehicles, their disturbance series."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import math
import typing
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.analysis import settle_band
from stviz.control import is_plugin
from stviz.sweep.common import _KERNEL_LOCK, MAX_SERIES_PER_CHUNK, SweepError, _num
from stviz.sweep.keys import _gain_slots, _leaf, _number_kind

if typing.TYPE_CHECKING:
    from stviz import kernel as K
    from stviz.disturbance import MatchedSpec, WindSpec
    from stviz.presets import Preset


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
    model: NDArray[np.float64]  #: the controller side (``stviz.sensors.SIDE_*``)
    noisy: bool  #: its sensors have noise: every seed is its own flight, even on one wind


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
                None if self.model is None else w(self.model),
                None if self.noise is None else w(self.noise),
                None if self.noise_idx is None else w(self.noise_idx),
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
        self.preset, self.dims, self.seeds, self.controller = (
            preset,
            dims,
            seeds,
            controller,
        )
        self.shape = tuple(len(d.values) for d in dims)
        self.n_cells = int(np.prod(self.shape))
        self.idx = np.unravel_index(np.arange(self.n_cells), self.shape)
        s = preset.sim
        self.period = s.control_period
        self.substeps = max(1, int(round(self.period / s.dt)))  # as Simulation and batch_from_preset
        self.dt = self.period / self.substeps
        self.n_steps = int(math.ceil(s.duration / self.period - 1e-9))
        self.ctrl_id = (
            -1 if is_plugin(controller) else K.controller_id(controller)
        )  # -1: stviz.sweep.pool flies it
        self.base_table = preset_table(preset)

        # packed gains of every cell
        base = K.pack_gains(preset.gains)
        self.gains = np.tile(base, (self.n_cells, 1))
        for d, dim in enumerate(dims):
            if not dim.gain:
                continue
            for key in dim.keys:
                for slot, conv in _gain_slots().get(key, ()):  # a plug-in's gain packs into no slot
                    column = np.array([conv(v) for v in dim.values])
                    self.gains[:, slot] = column[self.idx[d]]
        g = self.gains
        self.hurwitz = np.ones(self.n_cells, dtype=bool)
        for k0, k1, k2, k3 in (
            (K.G_STX_K0, K.G_STX_K1, K.G_STX_K2, K.G_STX_K3),
            (K.G_STY_K0, K.G_STY_K1, K.G_STY_K2, K.G_STY_K3),
        ):
            a, b, c, d = g[:, k3], g[:, k2], g[:, k1], g[:, k0]  # stviz.analysis.hurwitz, vectorised
            self.hurwitz &= (
                (c > 0) & (a > 0) & (b * a > c) & ((d == 0) | ((d > 0) & (a * b * c > c * c + a * a * d)))
            )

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
        self._vmodel = np.stack([v.model for v in self.variants])
        self._vnoisy = np.array([v.noisy for v in self.variants])

        # flights: each cell once per distinct wind among its seeds
        self.store = _SeriesStore(s.duration, self.period)
        n_var = len(self.variants)
        wind_ids = np.array(
            [[self.store.wind_id(v.wind, seed) for seed in seeds] for v in self.variants],
            dtype=np.int64,
        ).reshape(n_var, len(seeds))
        self.variant_tau = np.array([self.store.tau_id(v.matched) for v in self.variants], dtype=np.int64)
        uniq, first, inv = [], [], np.empty_like(wind_ids)
        for v in range(n_var):
            # one flight per distinct wind; with sensor noise, per seed (each seed draws its own noise)
            keys = wind_ids[v] * len(seeds) + np.arange(len(seeds)) if self.variants[v].noisy else wind_ids[v]
            _, f, i = np.unique(keys, return_index=True, return_inverse=True)
            uniq.append(wind_ids[v][f])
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
                    apply_overrides(self.base_table, sets),
                    f"--grid cell {label}",
                    check_hurwitz=False,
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
                for f in ("x0", "params", "ref", "bands", "model")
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
        noise = noise_idx = None
        noisy = self._vnoisy[var]
        if noisy.any():  # each seed's sensor noise, as stviz.kernel.batch_from_preset draws it
            from stviz.sensors import noise_draw

            s_ids, s_idx = np.unique(seeds, return_inverse=True)
            noise = np.stack([noise_draw(int(seed), self.n_steps) for seed in s_ids])
            noise_idx = np.where(noisy, s_idx.reshape(-1), 0).astype(np.int64)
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
            model=np.ascontiguousarray(self._vmodel[var]),
            noise=noise,
            noise_idx=noise_idx,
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
        model=p.controller_settings(),
        noisy=p.sensors.noisy,
    )


def _affects(key: str, controller: str) -> bool:
    """Does ``controller`` read the field ``key``? (The surface k1..k3 is shared by the sliding modes.)"""
    parts = key.split(".")
    if parts[0] == "controllers":
        return parts[1] == controller
    if parts[0] == "super_twisting":
        return controller == "super-twisting" or (
            controller.startswith("smc") and parts[2] in ("k1", "k2", "k3")
        )
    if parts[0] == "smc":
        return controller == "smc-tanh" or (controller == "smc-sign" and parts[2] == "gain")
    if parts[0] == "pd":
        return controller == "pd"
    return True
