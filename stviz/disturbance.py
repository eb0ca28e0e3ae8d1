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
    spec: WindSpec, duration: float, period: float, seeds: list[int], threads: int = 1
) -> NDArray[np.float64]:
    """:func:`wind_draw` for each seed, stacked (S, n, 3), drawn on ``threads`` threads.

    Each draw is independent (its own generator), so the result does not depend
    on the thread count.
    """
    times = sample_times(duration, period)
    out = np.empty((len(seeds), times.size, 3))

    def draw(i: int) -> None:
        out[i] = spec.speed * wind_shape(spec, times, np.random.default_rng(seeds[i]))

    if threads <= 1 or len(seeds) < 2 or spec.model != "dryden":
        for i in range(len(seeds)):
            draw(i)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="stviz-wind") as pool:
            list(pool.map(draw, range(len(seeds))))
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
