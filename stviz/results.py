"""Headless runs and their outputs: summaries, CSV traces, the text table."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stviz.analysis import METRIC_NAMES, AxisMetrics, axis_metrics, settle_band
from stviz.conditions import as_json, preset_report
from stviz.control import REGISTRY
from stviz.presets import Preset
from stviz.sensors import describe
from stviz.sim import TRACE_COLUMNS, TRACE_UNITS, Simulation


@dataclass
class RunResult:
    """One finished (or diverged) headless run."""

    controller: str
    sim: Simulation
    metrics: dict[str, AxisMetrics]
    #: the gain conditions of the preset (``stviz.conditions.as_json``), l2 also estimated from a flight
    analysis: dict[str, Any] | None = None
    #: where the metrics' window starts (s): the chattering numbers and the estimator's error use it too
    metrics_from: float = 0.0
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def chattering(self) -> dict[str, Any]:
        """Amplitude, frequency, power and total variation per axis (``stviz.chattering.as_json``).

        Computed when first asked for (``summary()``, the figures): it imports scipy.signal, which a
        run that writes no summary need not pay for.
        """
        if "chattering" not in self._cache:
            from stviz import chattering

            self._cache["chattering"] = chattering.as_json(
                chattering.trace_chattering(self.sim.trace, self.metrics_from)
            )
        return dict(self._cache["chattering"])

    @property
    def diagnostics(self) -> dict[str, Any] | None:
        """Reaching time and its bound, the estimator's error per axis (``stviz.diagnostics``); None
        without the gain analysis (its l2 sets the bound). Computed when first asked for."""
        if self.analysis is None:
            return None
        if "diagnostics" not in self._cache:
            from stviz.diagnostics import axis_diagnostics

            self._cache["diagnostics"] = {
                axis: axis_diagnostics(
                    self.sim.trace,
                    self.sim.start,
                    axis,
                    self.controller,
                    self.analysis[axis]["l2"],
                    self.metrics_from,
                ).as_dict()
                for axis in ("x", "y")
            }
        return dict(self._cache["diagnostics"])

    def summary(self) -> dict[str, Any]:
        """The ``summary.json`` object of one run."""
        sim = self.sim
        out: dict[str, Any] = {
            "preset": sim.preset.name,
            "controller": self.controller,
            "duration_s": round(sim.t, 9),
            "diverged": sim.divergence is not None,
        }
        if sim.divergence is not None:
            out["divergence"] = {"time_s": sim.divergence.time, "reason": sim.divergence.reason}
        side = sim.preset.controller_side()
        if side is not None:  # what the controllers saw and believed, the latency as flown
            out["controller_side"] = side
        out["metrics"] = {axis: m.as_dict() for axis, m in self.metrics.items()}
        if self.analysis is not None:
            out["analysis"] = self.analysis
        out["chattering"] = self.chattering
        diagnostics = self.diagnostics
        if diagnostics is not None:
            out["diagnostics"] = diagnostics
        return out


def compute_metrics(sim: Simulation, start: float = 0.0) -> dict[str, AxisMetrics]:
    """Per-axis metrics of a run's trace from ``start`` s; x uses the pitch torque, y the roll."""
    tr = sim.trace
    lengths = sim.reference.lengths
    out = {}
    for i, (axis, torque, angle) in enumerate((("x", "tau_y", "pitch"), ("y", "tau_x", "roll"))):
        err = tr[axis] - tr[f"{axis}_ref"]
        out[axis] = axis_metrics(tr["t"], err, tr[torque], settle_band(lengths[i]), start, tr[angle])
    return out


def run_one(
    preset: Preset, controller: str, metrics_from: float = 0.0, sim: Simulation | None = None
) -> RunResult:
    """Run ``controller`` on ``preset`` to the end (or divergence)."""
    sim = sim or Simulation(preset, controller)
    sim.run()
    return RunResult(controller, sim, compute_metrics(sim, metrics_from), metrics_from=metrics_from)


def run_many(
    preset: Preset, controllers: Iterable[str], metrics_from: float = 0.0, analysis: bool = True
) -> list[RunResult]:
    """Run several controllers on one and the same disturbance realisation.

    With ``analysis`` each result carries the preset's gain conditions, l2 estimated from
    the super-twisting flight (flown here if it is not among ``controllers``) from ``metrics_from`` on.
    """
    from stviz import kernel

    series = preset.build_disturbances()
    names = list(controllers)
    sims = [Simulation(preset, name, series=series) for name in names]
    kernel.prepare_ahead([k for sim in sims for k in sim.kernel_piece_keys()])  # a cold compile at once
    results = [run_one(preset, name, metrics_from, sim) for name, sim in zip(names, sims, strict=True)]
    if analysis and results:
        report = as_json(preset_report(preset, _st_flight(results), metrics_from))
        for r in results:
            r.analysis = report
    return results


def _st_flight(results: list[RunResult]) -> Any:
    """(t, {axis: s}) of the super-twisting run among ``results``, or True to fly one."""
    for r in results:
        if r.controller == "super-twisting":
            tr = r.sim.trace
            return tr["t"], {"x": tr["s_x"], "y": tr["s_y"]}
    return True


def controller_names(choice: str) -> list[str]:
    """``all`` -> every registered controller; otherwise a comma-separated list."""
    if choice == "all":
        return list(REGISTRY)
    names = [c.strip() for c in choice.split(",") if c.strip()]
    for n in names:
        if n not in REGISTRY:
            raise ValueError(
                f"--controller: unknown controller {n!r}; expected all or one of {', '.join(REGISTRY)}"
            )
    return names


def write_trace_csv(sim: Simulation, path: Path) -> None:
    """The trace as CSV with a header row (units are in the README and ``TRACE_UNITS``)."""
    data = sim.trace.data
    np.savetxt(path, data, delimiter=",", header=",".join(TRACE_COLUMNS), comments="", fmt="%.9g")


def write_json(obj: Any, path: Path) -> None:
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def write_outputs(results: list[RunResult], out: Path, combined: bool) -> None:
    """Write trace.csv and summary.json per run; with ``combined``, one folder each plus a top summary."""
    out.mkdir(parents=True, exist_ok=True)
    if not combined:
        r = results[0]
        write_trace_csv(r.sim, out / "trace.csv")
        write_json(r.summary(), out / "summary.json")
        return
    for r in results:
        sub = out / r.controller
        sub.mkdir(exist_ok=True)
        write_trace_csv(r.sim, sub / "trace.csv")
        write_json(r.summary(), sub / "summary.json")
    write_json({"runs": {r.controller: r.summary() for r in results}}, out / "summary.json")


def _fmt(v: float | None, width: int) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-".rjust(width)
    if v != 0 and (abs(v) >= 1e4 or abs(v) < 1e-3):
        return f"{v:.2e}".rjust(width)
    return f"{v:.4f}".rjust(width)


HEADERS = {
    "rmse": "rmse m",
    "iae": "iae m.s",
    "ise": "ise m2.s",
    "max_abs": "max|e| m",
    "final_abs": "final m",
    "settling_time": "settle s",
    "effort": "effort",
    "chattering": "chatter",
    "max_angle_deg": "tilt deg",
}


def format_table(results: list[RunResult], metrics_from: float) -> str:
    """The readable summary printed by ``stviz run``."""
    first = results[0].sim
    lines = [
        f"preset {first.preset.name}: {first.n_steps * first.period:g} s simulated, "
        f"RK4 dt = {first.dt * 1e3:g} ms, control T = {first.period * 1e3:g} ms, "
        f"metrics from t = {metrics_from:g} s",
    ]
    side = describe(first.preset.controller_side())
    if side is not None:
        lines.append(side)
    w = 10
    head = f"{'controller':<16}{'axis':<5}" + "".join(HEADERS[m].rjust(w) for m in METRIC_NAMES)
    lines += [head, "-" * len(head)]
    for r in results:
        times = r.sim.trace["t"]
        window = times[times >= metrics_from - 1e-12]
        t0 = float(window[0]) if window.size else None
        for axis, m in r.metrics.items():
            d = m.as_dict()
            cells = [_fmt(d[k], w) for k in METRIC_NAMES]
            if t0 is not None and d["settling_time"] == t0:
                # inside the band from the window's first sample: its time would read as a settling time
                cells[METRIC_NAMES.index("settling_time")] = "in band".rjust(w)
            lines.append(f"{r.controller:<16}{axis:<5}" + "".join(cells))
        if r.sim.divergence is not None:
            lines.append(
                f"  !! {r.controller} {r.sim.divergence.describe()}; metrics cover the run up to then"
            )
    lines.append(
        "effort = integral of tau^2 (N^2 m^2 s); chatter = total variation of tau per second (N m/s); "
        "tilt = largest |pitch| (x) or |roll| (y); "
        "settle = time after which |e| stays within 2 % of the path length "
        "('in band': inside it from the window's start on)"
    )
    return "\n".join(lines)


__all__ = [
    "TRACE_UNITS",
    "RunResult",
    "compute_metrics",
    "controller_names",
    "format_table",
    "run_many",
    "run_one",
    "write_outputs",
]
