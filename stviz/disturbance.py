"""Disturbances (DESIGN §5): matched torque disturbance and wind velocity models.

Both are sampled once per control period into arrays, from a seeded
``numpy.random.Generator``: one seed gives one realisation, shared by every
controller compared on it. Between samples the plant sees them vary linearly
(see ``stviz.model.integrate``).

Wind is ``L * shape(t)``: the seeded shape does not depend on the amplitude L,
so changing L live rescales the same gusts instead of drawing new ones.
"""

from __future__ import annotations

import functools
import math
import mmap
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stviz.fields import param

WIND_MODELS = ("none", "constant", "sinusoid", "gust", "dryden")


@dataclass(frozen=True)
class WindSpec:
    """Wind velocity model.

    ``speed`` is the paper's L (m/s): the constant speed, the sinusoid's
    amplitude, the gusts' peak, or Dryden's mean wind (turbulence sigma =
    ``turbulence * speed``). ``direction_deg`` is where the wind blows *towards*,
    counter-clockwise from +x (east).
    """

    model: str = param("none", "", "wind velocity model", choices=WIND_MODELS)
    speed: float = param(0.0, "m/s", "wind amplitude L (the paper's L)", ge=0.0, le=50.0)
    direction_deg: float = param(0.0, "deg", "direction the wind blows towards, from +x", ge=-360.0, le=360.0)
    period: float = param(10.0, "s", "sinusoid period", gt=0.0, le=1e4)
    gust_start: float = param(5.0, "s", "time of the first gust", ge=0.0, le=1e5)
    gust_duration: float = param(3.0, "s", "length of one 1-cosine gust", gt=0.0, le=1e4)
    gust_interval: float = param(10.0, "s", "gust repeat interval", gt=0.0, le=1e5)
    turbulence: float = param(0.3, "", "Dryden sigma as a fraction of the mean speed", ge=0.0, le=5.0)
    length_scale: float = param(
        200.0, "m", "Dryden horizontal length scale (vertical: a quarter)", gt=0.0, le=1e5
    )


@dataclass(frozen=True)
class MatchedSpec:
    """Matched torque disturbance on roll and pitch (eq 23's gamma_ext).

    roll: ``bias + amplitude sin(w t)``, pitch: ``bias + amplitude cos(w t)``.
    Its effect on the sliding variable's derivative is ``kappa * tau``; super-twisting
    rejects it when ``g2`` exceeds the bound on that term's rate, ``|kappa| amplitude w``.
    """

    amplitude: float = param(0.0, "N m", "sinusoidal torque amplitude", ge=0.0, le=100.0)
    frequency: float = param(0.5, "rad/s", "sinusoid angular frequency", ge=0.0, le=1e3)
    bias: float = param(0.0, "N m", "constant torque offset", ge=-100.0, le=100.0)

    def bound(self) -> float:
        """Largest |tau| on one axis (N m)."""
        return abs(self.bias) + abs(self.amplitude)

    def rate_bound(self) -> float:
        """Largest |d tau / dt| on one axis (N m / s)."""
        return abs(self.amplitude * self.frequency)


def sample_times(duration: float, period: float) -> NDArray[np.float64]:
    """Control instants k T for k = 0..K covering ``duration`` (s), plus one for interpolation."""
    n = int(math.ceil(duration / period - 1e-9)) + 2
    return np.arange(n) * period


def wind_shape(spec: WindSpec, times: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    """Unit-amplitude wind (n, 3): multiply by ``spec.speed`` for m/s.

    The generator is always advanced the same way for a given model, so the
    realisation depends only on the seed and the model, not on the amplitude.
    """
    n = times.size
    d = math.radians(spec.direction_deg)
    along = np.array([math.cos(d), math.sin(d), 0.0])
    if spec.model == "none":
        return np.zeros((n, 3))
    if spec.model == "constant":
        return np.tile(along, (n, 1))
    if spec.model == "sinusoid":
        return np.sin(2.0 * math.pi * times / spec.period)[:, None] * along
    if spec.model == "gust":
        tau = (times - spec.gust_start) % spec.gust_interval
        active = (times >= spec.gust_start) & (tau <= spec.gust_duration)
        g = np.where(active, 0.5 * (1.0 - np.cos(2.0 * math.pi * tau / spec.gust_duration)), 0.0)
        return g[:, None] * along
    if spec.model == "dryden":
        dt = float(times[1] - times[0]) if n > 1 else 0.01
        turb = _dryden_unit(n, dt, spec.length_scale, rng)
        lateral = np.array([-along[1], along[0], 0.0])
        up = np.array([0.0, 0.0, 1.0])
        fluct = spec.turbulence * (turb[:, :1] * along + turb[:, 1:2] * lateral + turb[:, 2:3] * up)
        return along + fluct
    raise ValueError(f"unknown wind model {spec.model!r}; expected one of {', '.join(WIND_MODELS)}")


def _dryden_unit(
    n: int, dt: float, length_scale: float, rng: np.random.Generator, airspeed: float = 5.0
) -> NDArray[np.float64]:
    """Dryden turbulence (n, 3) with unit standard deviation per component.

    MIL-F-8785C shaping filters: first order along the wind, second order with a
    lead across and vertically; discretised (bilinear) and fed with seeded white
    noise, scaled so the stationary sigma is exactly 1. The filter starts from a
    state drawn from its own stationary distribution, so the first sample is
    already stationary without a burn-in (which cost ~2 ms a seed in sweeps).
    ``airspeed`` (m/s) sets the frozen-turbulence time scale L/V.
    """
    from scipy import signal  # imported here: it costs ~0.3 s and only Dryden needs it

    scales = (length_scale, length_scale, length_scale / 4.0)
    out = np.empty((n, 3))
    for axis, ls in enumerate(scales):
        b, a, state_sqrt, sigma = _dryden_filter(axis, ls / airspeed, dt)
        zi = state_sqrt @ rng.standard_normal(state_sqrt.shape[1])
        y, _ = signal.lfilter(b, a, rng.standard_normal(n), zi=zi)
        out[:, axis] = y / sigma
    return out


@functools.lru_cache(maxsize=64)
def _dryden_filter(
    axis: int, tc: float, dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """One axis's discrete shaping filter (time constant ``tc`` s) and its stationary statistics.

    Returns (b, a) for ``scipy.signal.lfilter`` (a[0] = 1), a square root S of
    the stationary covariance of lfilter's state (z0 = S w, w unit normal, starts
    the filter in its stationary distribution) and the stationary output sigma
    for unit white noise in. In lfilter's transposed direct form II,
    y[n] = b0 x[n] + z0[n-1] and z[n] = A z[n-1] + B x[n], with
    A[i, 0] = -a[i+1], A[i, i+1] = 1 and B[i] = b[i+1] - a[i+1] b0; the
    covariance solves Sigma = A Sigma A^T + B B^T. Seed-independent: computed
    once per (axis, tc, dt) and shared by every seed of a sweep.
    """
    from scipy import linalg, signal

    if axis == 0:
        num, den = [1.0], [tc, 1.0]
    else:
        num, den = [math.sqrt(3.0) * tc, 1.0], [tc * tc, 2.0 * tc, 1.0]
    bd, ad = signal.bilinear(num, den, fs=1.0 / dt)
    order = len(ad) - 1
    a = np.asarray(ad, dtype=float) / ad[0]
    b = np.asarray(bd, dtype=float) / ad[0]  # bilinear gives b and a of one length
    A = np.zeros((order, order))
    A[:, 0] = -a[1:]
    A[np.arange(order - 1), np.arange(1, order)] = 1.0
    B = b[1:] - a[1:] * b[0]
    cov = linalg.solve_discrete_lyapunov(A, np.outer(B, B))
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    state_sqrt = v * np.sqrt(np.clip(w, 0.0, None))
    sigma = math.sqrt(float(cov[0, 0]) + b[0] ** 2)
    for arr in (b, a, state_sqrt):
        arr.setflags(write=False)
    return b, a, state_sqrt, sigma


def wind_draw(spec: WindSpec, duration: float, period: float, seed: int) -> NDArray[np.float64]:
    """Wind (n, 3) m/s at the control instants drawn from ``seed``: ``generate(...).wind_speed * wind_unit``.

    What a batch needs of a seed, without the matched torque (which no seed changes).
    """
    return wind_draws(spec, duration, period, [seed])[0]


def wind_draws(
    spec: WindSpec, duration: float, period: float, seeds: Sequence[int], threads: int = 1
) -> NDArray[np.float64]:
    """:func:`wind_draw` for each seed, stacked (S, n, 3) m/s, drawn on up to ``threads`` threads.

    Each seed's wind is exactly (bit for bit) ``spec.speed * wind_shape(spec,
    times, default_rng(seed))``, whatever the thread count or the other seeds.
    A Dryden draw costs its random numbers and little else: the shaping filters
    are computed once, the seeds are filtered together, and the draws are kept
    (:data:`WIND_CACHE_BYTES`, least recently used out first), so a batch whose
    seeds were drawn before (the next controller of a tune, a sweep's cells that
    share seeds, the same batch flown again) costs nothing, or one copy.

    The array is read-only: it may be the kept draw itself.
    """
    times = sample_times(duration, period)
    n, seeds = times.size, [int(s) for s in seeds]
    if spec.model != "dryden":  # no randomness: one shape for every seed
        one = spec.speed * wind_shape(spec, times, np.random.default_rng(0))
        out = np.ascontiguousarray(np.broadcast_to(one, (len(seeds), n, 3)))
        out.setflags(write=False)
        return out
    dt = float(times[1] - times[0]) if n > 1 else 0.01
    keys = [(spec, n, dt, s) for s in seeds]
    with _wind_lock:
        kept = [_wind_cache.get(k) for k in keys]
        for k, hit in zip(keys, kept, strict=True):
            if hit is not None:
                _wind_cache.move_to_end(k)
    if kept and all(hit is not None for hit in kept):
        batch = kept[0][1]  # type: ignore[index]
        if len(batch) == len(seeds) and all(h[1] is batch and h[2] == i for i, h in enumerate(kept)):  # type: ignore[index]
            return batch  # the very batch drawn before, seed for seed
    todo = list(dict.fromkeys(s for s, hit in zip(seeds, kept, strict=True) if hit is None))
    fresh = _draw_dryden(spec, times, todo, threads) if todo else None
    if fresh is not None and len(todo) == len(seeds):
        out = fresh  # every seed new and distinct: the draw is the batch
    else:
        out = _fresh_winds(len(seeds), n)
        at = {s: i for i, s in enumerate(todo)}
        for i, (s, hit) in enumerate(zip(seeds, kept, strict=True)):
            out[i] = hit[0] if hit is not None else fresh[at[s]]  # type: ignore[index]
    out.setflags(write=False)
    if fresh is not None:
        _keep_winds(spec, n, dt, todo, fresh)
    return out


#: bytes of Dryden draws kept between calls (a 40 s seed at 10 ms is 96 kB; 1,000 of them 96 MB)
WIND_CACHE_BYTES = 256 * 2**20
#: a batch's winds this large get a mapping of their own (numpy advises huge pages from 4 MiB)
_MAPPED_FROM_BYTES = 2**22
#: seeds drawn together: their noise, filtered rows and winds stay in one core's cache
_DRAW_CHUNK = 8

_Kept = tuple[NDArray[np.float64], NDArray[np.float64], int]
#: (spec, n, dt, seed) -> (that seed's wind, read-only; the batch it is row i of; i)
_wind_cache: OrderedDict[tuple[WindSpec, int, float, int], _Kept] = OrderedDict()
_wind_cache_bytes = 0
_wind_lock = threading.Lock()


def clear_wind_cache() -> None:
    """Forget every kept Dryden draw: the next draw of any seed is a cold one."""
    global _wind_cache_bytes
    with _wind_lock:
        _wind_cache.clear()
        _wind_cache_bytes = 0


def _fresh_winds(s: int, n: int) -> NDArray[np.float64]:
    """An uninitialised (s, n, 3) float array for a batch's winds, in small pages when it is large.

    numpy asks the kernel for transparent huge pages on large arrays; on a first touch
    the kernel may then compact memory to find them, which cost the first cold batches
    of a process 0.2-0.3 s of system time each here (1,000 seeds x 35 s is 84 MB). A
    private anonymous mapping without that advice is faulted in 4 kB pages: 10-20 ms
    more CPU than huge pages that come free at once, and never the stall.
    """
    nbytes = s * n * 3 * 8
    if nbytes < _MAPPED_FROM_BYTES or not hasattr(mmap, "MAP_PRIVATE"):  # small, or not a POSIX mmap
        return np.empty((s, n, 3))
    buf = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE)
    return np.frombuffer(buf, dtype=np.float64).reshape(s, n, 3)


def _keep_winds(spec: WindSpec, n: int, dt: float, seeds: list[int], drawn: NDArray[np.float64]) -> None:
    """Keep seed i's draw, ``drawn[i]`` (read-only; the batch stays in memory while one of its rows is kept)."""
    global _wind_cache_bytes
    drawn.setflags(write=False)
    with _wind_lock:
        for i, s in enumerate(seeds):
            key = (spec, n, dt, s)
            if key not in _wind_cache:
                _wind_cache_bytes += drawn[i].nbytes
            _wind_cache[key] = (drawn[i], drawn, i)
            _wind_cache.move_to_end(key)
        while _wind_cache_bytes > WIND_CACHE_BYTES and _wind_cache:
            _wind_cache_bytes -= _wind_cache.popitem(last=False)[1][0].nbytes


def _draw_dryden(
    spec: WindSpec, times: NDArray[np.float64], seeds: list[int], threads: int
) -> NDArray[np.float64]:
    """Dryden winds (S, n, 3) m/s of ``seeds``: ``speed *`` :func:`wind_shape`, many seeds at once.

    Per seed, one ``standard_normal`` call draws what :func:`_dryden_unit` draws in
    six (a Generator's normals do not depend on how the calls split them), the
    filters' initial states are its ``@`` products, and one compiled pass
    (``stviz._dryden.dryden_winds``: lfilter's recurrence, the divide by sigma and
    the mixing into the wind frame, in their operations and order) writes its wind.
    """
    from stviz._dryden import dryden_winds  # compiled on the first Dryden batch only

    n = times.size
    dt = float(times[1] - times[0]) if n > 1 else 0.01
    airspeed = 5.0  # _dryden_unit's default
    ls = spec.length_scale
    filters = [_dryden_filter(axis, s / airspeed, dt) for axis, s in enumerate((ls, ls, ls / 4.0))]
    coef = np.zeros((3, 2, 3))
    spans, at, zat = [], 0, 0
    for axis, (b, a, state_sqrt, _) in enumerate(filters):  # the order _dryden_unit draws them in
        k = state_sqrt.shape[1]
        assert b.size == a.size == k + 1 == (2 if axis == 0 else 3)  # the orders dryden_winds runs
        coef[axis, 0, : k + 1], coef[axis, 1, : k + 1] = b, a
        spans.append((at, at + k, zat))
        at, zat = at + k + n, zat + k
    starts = np.array([x0 for _, x0, _ in spans], dtype=np.int64)
    sigma = np.array([f[3] for f in filters])
    d = math.radians(spec.direction_deg)
    along = np.array([math.cos(d), math.sin(d), 0.0])
    frame = np.array([along, [-along[1], along[0], 0.0], [0.0, 0.0, 1.0]])  # as wind_shape
    out = _fresh_winds(len(seeds), n)

    def chunk(first: int) -> None:
        m = min(len(seeds), first + _DRAW_CHUNK) - first
        noise, zi = np.empty((m, at)), np.empty((m, zat))
        # the generators first: built between fills they cost twice as much (the GIL is held)
        for j, rng in enumerate([np.random.default_rng(s) for s in seeds[first : first + m]]):
            rng.standard_normal(out=noise[j])
        for j in range(m):
            for (_, _, state_sqrt, _), (z0, x0, zk) in zip(filters, spans, strict=True):
                zi[j, zk : zk + x0 - z0] = state_sqrt @ noise[j, z0:x0].copy()  # as _dryden_unit
        dryden_winds(
            noise, starts, zi, coef, sigma, frame, spec.turbulence, spec.speed, out[first : first + m]
        )

    starts_of_chunks = range(0, len(seeds), _DRAW_CHUNK)
    if threads <= 1 or len(starts_of_chunks) < 2:
        for first in starts_of_chunks:
            chunk(first)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(
            max_workers=min(threads, len(starts_of_chunks)), thread_name_prefix="stviz-wind"
        ) as pool:
            list(pool.map(chunk, starts_of_chunks))
    return out


def matched_torque(spec: MatchedSpec, times: NDArray[np.float64]) -> NDArray[np.float64]:
    """Matched torque disturbance (n, 3) N m on body roll, pitch, yaw."""
    out = np.zeros((times.size, 3))
    out[:, 0] = spec.bias + spec.amplitude * np.sin(spec.frequency * times)
    out[:, 1] = spec.bias + spec.amplitude * np.cos(spec.frequency * times)
    return out


@dataclass
class DisturbanceSeries:
    """Disturbances sampled at the control instants.

    ``times`` (n,) s; ``wind_unit`` (n, 3) unit-amplitude wind shape;
    ``wind_speed`` m/s (L, live-adjustable); ``tau`` (n, 3) N m matched torque.
    """

    times: NDArray[np.float64]
    wind_unit: NDArray[np.float64]
    wind_speed: float
    tau: NDArray[np.float64]
    period: float

    @classmethod
    def generate(
        cls, wind: WindSpec, matched: MatchedSpec, duration: float, period: float, seed: int
    ) -> DisturbanceSeries:
        """Draw one realisation for ``duration`` s at control period ``period`` s from ``seed``."""
        times = sample_times(duration, period)
        rng = np.random.default_rng(seed)
        return cls(times, wind_shape(wind, times, rng), wind.speed, matched_torque(matched, times), period)

    def at(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(wind m/s (3,), torque N m (3,)) at control instant k, held past the end."""
        k = min(k, self.times.size - 1)
        return self.wind_speed * self.wind_unit[k], self.tau[k]
