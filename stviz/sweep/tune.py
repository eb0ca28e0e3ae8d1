"""Fair tuning: every controller gets the same optimizer, budget, cost and limits (``stviz tune``).

A comparison is only as good as its baseline. Here each controller searches
the gains it declares (``Controller.tunable``) with scipy's differential
evolution, vectorised onto the batch kernel: one generation is one batch of
vehicles. All controllers share:

- the budget: at most ``budget`` flights each (a candidate costs one flight
  per wind seed);
- the cost: the mean over seeds and both axes of ``metric`` (default RMSE,
  m) over t >= ``metrics_from`` s;
- the limits: chattering <= ``max_chatter`` N m/s and tilt <= ``max_tilt_deg``
  on every seed and axis. A candidate outside them costs
  ``INFEASIBLE + violation``, one that diverges ``DIVERGED + ...``: worse than
  any candidate inside, so the search only trades among feasible ones once it
  has found some;
- the seed of the search (``seed``): the same command gives the same gains.

The preset's own gains are a member of the first generation, and differential
evolution never replaces a member with a worse one: a tuned controller is never
worse than its preset under this cost.

Pure core: no I/O but the optional Dask client; ``stviz.cli`` writes the files.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.analysis import METRIC_NAMES, settle_band
from stviz.control import REGISTRY, is_plugin
from stviz.control.base import Tunable
from stviz.errors import UserError
from stviz.presets import Preset, field_value, with_fields

#: cost of a candidate outside the limits (plus its relative violation): above any feasible RMSE
INFEASIBLE = 100.0
#: cost of a candidate that diverged on some seed (plus the share of seeds it diverged on)
DIVERGED = 1000.0
#: fewest candidates in a generation (scipy's differential evolution needs 5)
MIN_POPULATION = 5
#: half the first generation lies within x/÷ NEAR of the preset's gains (log-scale gains) ...
NEAR = 3.0
#: ... or within this share of the bounds' width (linear-scale gains)
NEAR_LINEAR = 0.2

Progress = Callable[[int, int], None]


class TuneError(UserError, ValueError):
    """Bad tune input, one line naming the argument."""


@dataclass(frozen=True)
class Limits:
    """The constraints every tuned controller must meet (None: no limit)."""

    max_chatter: float | None = None  #: N m/s, on every seed and axis
    max_tilt_deg: float | None = None  #: deg, on every seed and axis

    def as_dict(self) -> dict[str, float | None]:
        return {"max_chatter": self.max_chatter, "max_tilt_deg": self.max_tilt_deg}


@dataclass(frozen=True)
class Evaluation:
    """One gain vector flown on every seed: its cost and what the limits look at."""

    cost: float  #: the penalised cost the optimizer sees
    metric: float  #: the mean metric over seeds and axes (NaN if it diverged)
    chattering: float  #: the worst over seeds and axes, N m/s
    tilt_deg: float  #: the worst over seeds and axes
    diverged: bool
    feasible: bool

    def as_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if not math.isfinite(v) else float(v)

        return {
            "cost": num(self.cost),
            "metric": num(self.metric),
            "chattering": num(self.chattering),
            "tilt_deg": num(self.tilt_deg),
            "diverged": self.diverged,
            "limits_met": self.feasible,
        }


@dataclass
class TuneResult:
    """One controller's tuning: before and after, the gains found, and the flights spent."""

    controller: str
    before: Evaluation
    after: Evaluation
    gains: dict[str, float]
    preset: Preset  #: the preset with the tuned gains, flying ``controller`` by default
    flights: int
    generations: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "cost_before": self.before.as_dict()["cost"],
            "cost_after": self.after.as_dict()["cost"],
            "before": self.before.as_dict(),
            "after": self.after.as_dict(),
            "limits_met": self.after.feasible,
            "gains": self.gains,
            "flights": self.flights,
            "generations": self.generations,
        }


@dataclass
class TuneReport:
    """Every controller's :class:`TuneResult`, and the settings they shared."""

    preset: Preset
    metric: str
    metrics_from: float
    seeds: list[int]
    budget: int
    seed: int
    limits: Limits
    results: dict[str, TuneResult] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "preset": self.preset.name,
            "metric": self.metric,
            "metrics_from": self.metrics_from,
            "wind_seeds": self.seeds,
            "budget": self.budget,
            "seed": self.seed,
            "limits": self.limits.as_dict(),
            "controllers": {name: r.as_dict() for name, r in self.results.items()},
        }


class _Flyer:
    """Flies gain vectors of one controller on one preset's wind seeds through the batch kernel."""

    def __init__(
        self,
        preset: Preset,
        controller: str,
        seeds: Sequence[int],
        metric: str,
        metrics_from: float,
        limits: Limits,
        client: Any = None,
    ) -> None:
        from stviz import kernel as K
        from stviz.disturbance import matched_torque, sample_times, wind_draws
        from stviz.sweep.keys import _gain_slots

        K.refuse_events(preset, "stviz tune")
        self.K = K
        self.preset = preset
        self.tunables: tuple[Tunable, ...] = REGISTRY[controller].tunable
        if not self.tunables:
            raise TuneError(f"--controller: {controller} declares no tunable gains; nothing to tune")
        self.pool = None
        if is_plugin(controller):  # no compiled law: whole flights on the reference engine, over processes
            from stviz import plugins
            from stviz.presets import preset_table
            from stviz.sweep.pool import FlightPool

            self.pool, self.table, self.controller = (
                FlightPool(plugins.loaded_files(), client),
                preset_table(preset),
                controller,
            )
        slots = _gain_slots()
        self.slots = [slots.get(t.key, ()) for t in self.tunables]
        self.ctrl = -1 if self.pool else K.controller_id(controller)
        self.seeds = list(seeds)
        s = preset.sim
        self.period = s.control_period
        self.substeps = max(1, int(round(self.period / s.dt)))  # as Simulation
        self.n_steps = int(math.ceil(s.duration / self.period - 1e-9))
        self.wind = wind_draws(preset.wind, s.duration, self.period, self.seeds, K.batch_threads())
        # the controller side: believed model, sensors, and each seed's sensor noise (as batch_from_preset)
        self.model = preset.controller_settings()
        self.noise = (
            np.stack([preset.sensor_noise(seed) for seed in self.seeds]) if preset.sensors.noisy else None
        )
        self.tau = matched_torque(preset.matched, sample_times(s.duration, self.period))
        self.base = K.pack_gains(preset.gains)
        ref = preset.build_reference()
        self.ref = K.pack_reference(ref)
        self.bands = np.array([settle_band(ref.lengths[0]), settle_band(ref.lengths[1])])
        self.metric_index = METRIC_NAMES.index(metric)
        self.metrics_from = metrics_from
        self.limits = limits
        self.client = client
        self.flights = 0

    def packed(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Gain vectors (M, n_tunables) -> packed gains (M, GAINS_SIZE)."""
        G = np.tile(self.base, (values.shape[0], 1))
        for j, slot_list in enumerate(self.slots):
            for slot, conv in slot_list:
                G[:, slot] = [conv(v) for v in values[:, j]]
        return G

    def evaluate(self, values: NDArray[np.float64]) -> list[Evaluation]:
        """Fly every gain vector (M, n_tunables) on every seed; one Evaluation each."""
        m, k = values.shape[0], len(self.seeds)
        G = np.repeat(self.packed(values), k, axis=0)  # candidate-major, then seed
        wind_idx = np.tile(np.arange(k, dtype=np.int64), m)
        args = (
            self.preset.initial_state(), G, self.ctrl, self.preset.vehicle.as_array(), self.ref, self.wind,
            wind_idx, self.tau, self.period, self.substeps, self.n_steps, self.metrics_from,
            np.tile(self.bands, (G.shape[0], 1)), self.model, self.noise, None if self.noise is None else wind_idx,
        )  # fmt: skip
        if self.pool is not None:
            from stviz.sweep.common import _num

            specs = [
                (tuple(f"{t.key}={_num(v)}" for t, v in zip(self.tunables, row, strict=True)), seed)
                for row in values
                for seed in self.seeds
            ]
            metrics, codes = self.pool.fly(self.table, self.controller, specs, self.metrics_from)
        elif self.client is None:
            metrics, codes = fly_population(*args)
        else:
            metrics, codes = self.client.submit(fly_population, *args, pure=False).result()
        self.flights += m * k
        metrics = metrics.reshape(m, k, 2, -1)
        diverged = (codes.reshape(m, k) != 0).any(axis=1)
        out = []
        for i in range(m):
            vals = metrics[i, :, :, self.metric_index]
            chat = _worst(metrics[i, :, :, self.K.M_CHATTERING])
            tilt = _worst(metrics[i, :, :, self.K.M_MAX_ANGLE])
            if diverged[i]:
                share = float((codes.reshape(m, k)[i] != 0).mean())
                out.append(Evaluation(DIVERGED + share, math.nan, chat, tilt, True, False))
                continue
            metric = float(np.mean(vals))
            violation = 0.0
            if self.limits.max_chatter is not None:
                violation += max(0.0, chat / self.limits.max_chatter - 1.0)
            if self.limits.max_tilt_deg is not None:
                violation += max(0.0, tilt / self.limits.max_tilt_deg - 1.0)
            if not math.isfinite(metric):
                out.append(Evaluation(DIVERGED, metric, chat, tilt, False, False))
            elif violation > 0.0:
                out.append(Evaluation(INFEASIBLE + violation, metric, chat, tilt, False, False))
            else:
                out.append(Evaluation(metric, metric, chat, tilt, False, True))
        return out


def fly_population(
    x0: NDArray[np.float64],
    G: NDArray[np.float64],
    ctrl: int,
    P: NDArray[np.float64],
    R: NDArray[np.float64],
    wind: NDArray[np.float64],
    wind_idx: NDArray[np.int64],
    tau: NDArray[np.float64],
    period: float,
    substeps: int,
    n_steps: int,
    metrics_from: float,
    bands: NDArray[np.float64],
    M: NDArray[np.float64] | None = None,
    noise: NDArray[np.float64] | None = None,
    noise_idx: NDArray[np.int64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """One generation through ``stviz.kernel.run_batch``: (metrics (N, 2, N_METRICS), divergence codes (N,)).
    ``M``, ``noise``, ``noise_idx``: the controller side, as ``run_batch`` takes it.

    A plain function of arrays, so a Dask worker can run it (``--dask``) and give the same numbers.
    """
    from stviz import kernel as K

    metrics, _, codes, _ = K.run_batch(
        x0, G, ctrl, P, R, wind, wind_idx, tau, None, period, substeps, period / substeps, n_steps,
        metrics_from, bands, M, noise, noise_idx,
    )  # fmt: skip
    return metrics, codes


def _worst(a: NDArray[np.float64]) -> float:
    """The largest finite value (NaN if none: a vehicle that diverged at once)."""
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def _to_unit(t: Tunable, v: float) -> float:
    return math.log(v) if t.log else v


def _from_unit(t: Tunable, u: float) -> float:
    return math.exp(u) if t.log else u


def _current(preset: Preset, key: str) -> float:
    return float(field_value(preset, key))


def population_plan(budget: int, n_seeds: int, n_params: int) -> tuple[int, int]:
    """(candidates per generation, generations) for at most ``budget`` flights.

    Generations count the initial one (scipy's ``maxiter + 1``). At least 4
    generations; the population at most 15 per gain (scipy's default), then
    spread so that population x generations uses the budget (less than one
    generation's worth is left). The plan does not depend on the controller
    unless the 15-per-gain cap binds, so equal budgets fly equal flights.
    """
    candidates = budget // max(1, n_seeds)
    pop = max(MIN_POPULATION, min(15 * n_params, candidates // 4))
    generations = candidates // pop
    if generations >= 2:
        pop = max(MIN_POPULATION, candidates // generations)
    if generations < 2:
        raise TuneError(
            f"--budget: {budget} flights over {n_seeds} seed(s) is {candidates} candidates, "
            f"fewer than two generations of {pop} for {n_params} gains; give at least "
            f"{2 * pop * n_seeds}"
        )
    return pop, generations


def tune_controller(
    preset: Preset,
    controller: str,
    budget: int,
    seeds: Sequence[int],
    seed: int = 0,
    metric: str = "rmse",
    metrics_from: float = 20.0,
    limits: Limits | None = None,
    client: Any = None,
    progress: Progress | None = None,
) -> TuneResult:
    """Differential evolution over ``controller``'s tunable gains on ``preset``; see the module docstring."""
    from scipy.optimize import differential_evolution

    limits = limits or Limits()
    flyer = _Flyer(preset, controller, seeds, metric, metrics_from, limits, client)
    tun = flyer.tunables
    x0 = np.array([_current(preset, t.key) for t in tun])
    # bounds hold the preset's own gains, so they can be the first member
    bounds = [
        (_to_unit(t, min(t.lo, v) if v > 0 or not t.log else t.lo), _to_unit(t, max(t.hi, v)))
        for t, v in zip(tun, x0, strict=True)
    ]
    # a gain of 0 on a log scale (an integral switched off) starts from its lower bound
    x0u = np.array(
        [
            _to_unit(t, v) if (v > 0 or not t.log) else lo
            for t, v, (lo, _) in zip(tun, x0, bounds, strict=True)
        ]
    )
    k = len(seeds)
    # the preset itself is flown first (k flights of the budget), then the generations
    pop, generations = population_plan(budget - k, k, len(tun))
    total = pop * generations * k + k
    before = flyer.evaluate(x0[None])[0]
    if progress is not None:
        progress(flyer.flights, total)
    best: dict[str, Any] = {"cost": before.cost, "values": x0, "eval": before}

    def objective(u: NDArray[np.float64]) -> NDArray[np.float64]:
        rows = u.T if u.ndim == 2 else u[None]  # scipy's vectorized call: (n_params, S)
        values = np.array([[_from_unit(t, x) for t, x in zip(tun, row, strict=True)] for row in rows])
        # the preset's own gains, not their round trip through log and scipy's [0, 1] scaling
        values[np.all(np.isclose(rows, x0u, rtol=1e-12, atol=1e-12), axis=1)] = x0
        evals = flyer.evaluate(values)
        for row, e in zip(values, evals, strict=True):
            if e.cost < best["cost"]:  # strictly better only: ties keep the preset
                best.update(cost=e.cost, values=row.copy(), eval=e)
        if progress is not None:
            progress(flyer.flights, total)
        return np.array([e.cost for e in evals])

    # The first generation (seeded): the preset's gains; half the rest a Latin hypercube over the
    # whole bounds, half one over a box of x/÷ NEAR around the preset (clipped to the bounds), so that
    # a small budget refines the preset as well as exploring.
    from scipy.stats import qmc

    lo_u, hi_u = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
    rng = np.random.default_rng(int(seed))
    n_far = (pop - 1) // 2
    far = lo_u + qmc.LatinHypercube(d=len(tun), seed=rng).random(n_far) * (hi_u - lo_u)
    span = np.array(
        [math.log(NEAR) if t.log else NEAR_LINEAR * (b[1] - b[0]) for t, b in zip(tun, bounds, strict=True)]
    )
    near_lo, near_hi = np.maximum(lo_u, x0u - span), np.minimum(hi_u, x0u + span)
    near = near_lo + qmc.LatinHypercube(d=len(tun), seed=rng).random(pop - 1 - n_far) * (near_hi - near_lo)
    init = np.vstack((x0u, far, near))
    try:
        differential_evolution(
            objective,
            bounds,
            seed=int(seed),
            maxiter=generations - 1,
            init=init,
            updating="deferred",
            vectorized=True,
            polish=False,
            tol=0.0,
            atol=0.0,
        )
    finally:
        if flyer.pool is not None:
            flyer.pool.close()
    gains = {t.key: float(v) for t, v in zip(tun, best["values"], strict=True)}
    tuned = with_tuned_gains(preset, gains, f"stviz tune ({controller})")
    tuned = dataclasses.replace(
        tuned,
        name=f"{preset.name}-tuned-{controller}",
        description=f"{preset.description} [{controller} gains from stviz tune]".strip(),
        controller=controller,
    )
    return TuneResult(controller, before, best["eval"], gains, tuned, flyer.flights, generations)


def with_tuned_gains(preset: Preset, gains: dict[str, float], source: str = "stviz tune") -> Preset:
    """``preset`` with tuned ``gains`` (dotted key -> value); an axis derived from L gets typed-in g1, g2."""
    changes: dict[str, Any] = {}
    for axis in ("x", "y"):
        tuned_axis = any(k.startswith(f"super_twisting.{axis}.") for k in gains)
        if tuned_axis and getattr(preset.super_twisting, axis).L is not None:
            changes[f"super_twisting.{axis}.L"] = None  # typed-in g1, g2 from now on
    changes |= gains
    return with_fields(preset, changes, source=source, check_hurwitz=False)


def tune(
    preset: Preset,
    controllers: Sequence[str],
    budget: int = 120,
    n_seeds: int = 1,
    seed: int = 0,
    metric: str = "rmse",
    metrics_from: float = 20.0,
    limits: Limits | None = None,
    client: Any = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> TuneReport:
    """Tune each of ``controllers`` on ``preset`` with the same budget, seeds, cost and limits."""
    if not controllers:
        raise TuneError("--controller: no controller named")
    for name in controllers:
        if name not in REGISTRY:
            raise TuneError(
                f"--controller: unknown controller {name!r}; expected all or one of {', '.join(REGISTRY)}"
            )
    if metric not in METRIC_NAMES:
        raise TuneError(f"--metric: unknown metric {metric!r}; expected one of {', '.join(METRIC_NAMES)}")
    if not (math.isfinite(metrics_from) and 0.0 <= metrics_from < preset.sim.duration):
        raise TuneError(
            f"--metrics-from: must be >= 0 and before the end of the run ({preset.sim.duration:g} s), "
            f"got {metrics_from:g}"
        )
    seeds = [int(preset.sim.seed) + i for i in range(n_seeds)]
    limits = limits or Limits()
    report = TuneReport(preset, metric, float(metrics_from), seeds, int(budget), int(seed), limits)
    for name in controllers:

        def one(done: int, total: int, name: str = name) -> None:
            if progress is not None:
                progress(name, done, total)

        report.results[name] = tune_controller(
            preset, name, budget, seeds, seed, metric, metrics_from, limits, client, one
        )
    return report


def format_report(report: TuneReport) -> str:
    """The table ``stviz tune`` prints."""
    unit = {"rmse": "m"}.get(report.metric, "")
    lim = report.limits
    lines = [
        f"preset {report.preset.name}: {report.metric} ({unit or 'see README'}) from t = {report.metrics_from:g} s, "
        f"mean over {len(report.seeds)} seed(s) and both axes; budget {report.budget} flights each, "
        f"search seed {report.seed}; limits: chatter <= {lim.max_chatter if lim.max_chatter is not None else '-'} N m/s, "
        f"tilt <= {lim.max_tilt_deg if lim.max_tilt_deg is not None else '-'} deg",
    ]
    head = f"{'controller':<16}{'before':>10}{'after':>10}{'chatter':>10}{'tilt deg':>10}{'limits':>8}{'flights':>9}"
    lines += [head, "-" * len(head)]
    for name, r in report.results.items():

        def fmt(e: Evaluation) -> str:
            return "diverged" if e.diverged else f"{e.metric:.4f}" + ("" if e.feasible else "!")

        lines.append(
            f"{name:<16}{fmt(r.before):>10}{fmt(r.after):>10}{r.after.chattering:>10.4f}{r.after.tilt_deg:>10.2f}"
            f"{'met' if r.after.feasible else 'NOT met':>8}{r.flights:>9}"
        )
    lines.append("before/after: the mean metric; ! = outside the limits (a cost no feasible gains pay)")
    return "\n".join(lines)


__all__ = [
    "Limits",
    "TuneError",
    "TuneReport",
    "TuneResult",
    "format_report",
    "population_plan",
    "tune",
    "tune_controller",
    "with_tuned_gains",
]
