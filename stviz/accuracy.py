"""Sampling accuracy (Levant 1993, 2003): the late RMS of s against the control period T.

With control period T, sliding-mode control holds |s| in a band O(T^r) at best, r the
sliding order: O(T^2) for super-twisting (second order, s and s' both held), O(T) for a
first-order law with sign(s). :func:`accuracy` flies each controller at periods spread
geometrically and fits the slope of log(late RMS of s) against log T.

Every flight is the compiled loop (``stviz.kernel.run_preset``; a plug-in controller
``stviz.sim.Simulation``) on the preset with only
``sim.control_period`` and ``sim.dt`` changed: the plant step is at most T/10 and at most the
preset's dt, so the figure measures the sampling of the control, not the integrator. All
controllers at one T fly one disturbance realisation.

The window is the late window of the metrics (t >= ``metrics_from``) without the
``KICK_S`` seconds from the reference's arrival t_f: there the cubic's acceleration steps,
s jumps by k3 times that step (0.118 m/s^3 on paper-sim) and the controller reaches again.
That kick is the reference's, the same at every T: left in, it sets a floor under
super-twisting's RMS from T = 5 ms down and the slope reads 1.0 instead of 2 (measured,
2026-12-16). Both are reported: ``points`` without the kick, ``points_with_kick`` with it.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.errors import UserError
from stviz.presets import Preset

#: at least this many RK4 steps per control period
SUBSTEPS_MIN = 10
#: seconds left out from the reference's arrival t_f (super-twisting re-reaches in < 0.1 s at T <= 20 ms)
KICK_S = 0.5


class AccuracyError(UserError, ValueError):
    """Bad ``stviz accuracy`` input: one line naming the argument, exit 2."""


@dataclass(frozen=True)
class Curve:
    """One controller's points: ``periods`` (n,) s, ``s_rms`` (n,) m/s^3 (NaN where it diverged),
    ``slope`` of the least-squares line through the finite points in log-log (None if < 2);
    ``s_rms_with_kick`` and ``slope_with_kick`` the same over the whole late window."""

    controller: str
    periods: NDArray[np.float64]
    s_rms: NDArray[np.float64]
    slope: float | None
    intercept: float | None
    s_rms_with_kick: NDArray[np.float64]
    slope_with_kick: float | None

    def as_dict(self) -> dict[str, Any]:
        def points(values: NDArray[np.float64]) -> list[list[float | None]]:
            return [
                [float(t), (float(v) if math.isfinite(v) else None)]
                for t, v in zip(self.periods, values, strict=True)
            ]

        return {
            "slope": self.slope,
            "points": points(self.s_rms),
            "slope_with_kick": self.slope_with_kick,
            "points_with_kick": points(self.s_rms_with_kick),
        }


def parse_periods(text: str) -> NDArray[np.float64]:
    """``a:b:n`` -> n periods (s) spread geometrically from a down (or up) to b."""
    parts = str(text).split(":")
    if len(parts) != 3:
        raise AccuracyError(f"--periods: expected a:b:n (seconds, seconds, count), got {text!r}")
    try:
        a, b = float(parts[0]), float(parts[1])
        n = int(parts[2])
    except ValueError:
        raise AccuracyError(
            f"--periods: expected a:b:n with numbers a, b and a whole count n, got {text!r}"
        ) from None
    if not (math.isfinite(a) and math.isfinite(b) and 0 < a <= 1.0 and 0 < b <= 1.0):
        raise AccuracyError(f"--periods: a and b must be periods in (0, 1] s, got {text!r}")
    if not 2 <= n <= 50:
        raise AccuracyError(f"--periods: n must be 2 to 50 periods to fit a slope, got {n}")
    if a == b:
        raise AccuracyError(f"--periods: a and b are equal ({a:g} s); a slope needs two different periods")
    return np.geomspace(a, b, n)


def at_period(preset: Preset, period: float) -> Preset:
    """``preset`` with control period ``period`` s and a plant step dt <= min(preset dt, period/10)."""
    from stviz.presets import with_fields

    substeps = max(SUBSTEPS_MIN, math.ceil(period / preset.sim.dt - 1e-9))
    return with_fields(
        preset,
        {"sim.control_period": float(period), "sim.dt": float(period) / substeps},
        f"{preset.name} (T = {period:g} s)",
    )


def late_s_rms(
    t: NDArray[np.float64],
    s_x: NDArray[np.float64],
    s_y: NDArray[np.float64],
    start: float,
    skip: tuple[float, float] | None = None,
) -> float:
    """RMS of s over both axes (m/s^3) for samples with t >= ``start`` s outside ``skip`` = [a, b) s;
    NaN if there are none."""
    keep = t >= start - 1e-9
    if skip is not None:
        keep &= (t < skip[0] - 1e-9) | (t >= skip[1] - 1e-9)
    if not np.any(keep):
        return math.nan
    return float(np.sqrt(0.5 * np.mean(s_x[keep] ** 2 + s_y[keep] ** 2)))


def fit_slope(periods: NDArray[np.float64], values: NDArray[np.float64]) -> tuple[float | None, float | None]:
    """(slope, intercept) of log(values) against log(periods) over the finite, positive values."""
    ok = np.isfinite(values) & (values > 0)
    if np.count_nonzero(ok) < 2:
        return None, None
    slope, intercept = np.polyfit(np.log(periods[ok]), np.log(values[ok]), 1)
    return float(slope), float(intercept)


def accuracy(
    preset: Preset, controllers: list[str], periods: NDArray[np.float64], metrics_from: float
) -> list[Curve]:
    """Fly every controller at every period (compiled loop); one Curve per controller.

    A flight that diverges before its end has no late RMS (NaN) and is left out of the fit. A
    plug-in controller (no compiled law) flies through ``stviz.sim.Simulation`` instead.
    """
    from stviz.control import is_plugin
    from stviz.kernel import run_preset
    from stviz.sim import Simulation

    t_f = float(getattr(preset.build_reference(), "t_end", math.inf))
    rms = np.full((2, len(controllers), len(periods)), np.nan)
    for j, period in enumerate(periods):
        p = at_period(preset, float(period))
        series = p.build_disturbances()
        for i, name in enumerate(controllers):
            if is_plugin(name):
                sim = Simulation(p, name, series=series)
                flew, run = sim.run() != "diverged", sim.trace
            else:
                kr = run_preset(p, name, series)
                flew, run = kr.div_code == 0, kr
            if flew:
                t, sx, sy = run["t"], run["s_x"], run["s_y"]
                rms[0, i, j] = late_s_rms(t, sx, sy, metrics_from, (t_f, t_f + KICK_S))
                rms[1, i, j] = late_s_rms(t, sx, sy, metrics_from)
    curves = []
    for i, name in enumerate(controllers):
        slope, intercept = fit_slope(periods, rms[0, i])
        with_kick = fit_slope(periods, rms[1, i])[0]
        curves.append(
            Curve(name, np.asarray(periods, dtype=float), rms[0, i], slope, intercept, rms[1, i], with_kick)
        )
    return curves


def as_json(curves: list[Curve]) -> dict[str, Any]:
    """``{"controllers": {NAME: {"slope": float, "points": [[T, s_rms], ...], "slope_with_kick", "points_with_kick"}}}``."""
    return {"controllers": {c.controller: c.as_dict() for c in curves}}


def format_table(curves: list[Curve], preset: Preset, metrics_from: float) -> str:
    t_f = float(getattr(preset.build_reference(), "t_end", math.inf))
    lines = [
        f"preset {preset.name}: RMS of s (both axes, m/s^3) from t = {metrics_from:g} s against the control "
        f"period T; plant dt <= min({preset.sim.dt * 1e3:g} ms, T/{SUBSTEPS_MIN})",
        f"{'controller':<16}{'window':<11}"
        + "".join(f"{f'T={t * 1e3:.4g} ms':>14}" for t in curves[0].periods)
        + f"{'slope':>9}",
    ]
    for c in curves:
        for label, values, slope in (
            ("no kick", c.s_rms, c.slope),
            ("with kick", c.s_rms_with_kick, c.slope_with_kick),
        ):
            cells = "".join(f"{v:>14.3e}" if math.isfinite(v) else f"{'diverged':>14}" for v in values)
            text = f"{slope:>9.2f}" if slope is not None else f"{'-':>9}"
            lines.append(f"{c.controller:<16}{label:<11}{cells}{text}")
    lines.append(
        f"no kick: without t = {t_f:g} to {t_f + KICK_S:g} s, where the reference arrives and its acceleration "
        "step kicks s; slope of log(RMS s) against log T: Levant's is 2 for super-twisting, 1 for sign-based SMC"
    )
    return "\n".join(lines)


# --- command line -------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``stviz accuracy``."""
    parser.add_argument("--preset", default="paper-sim", metavar="NAME|FILE.toml",
                        help="built-in preset name or a TOML file (default: paper-sim)")  # fmt: skip
    parser.add_argument("--controller", default="super-twisting,smc-sign", metavar="NAMES|all",
                        help="controllers, a comma list or all (default: super-twisting,smc-sign)")  # fmt: skip
    parser.add_argument("--periods", default="0.02:0.0025:4", metavar="A:B:N",
                        help="N control periods spread geometrically from A down to B s (default: 0.02:0.0025:4)")  # fmt: skip
    parser.add_argument("--metrics-from", default="20", metavar="SECONDS",
                        help="the late window: RMS of s from this time on (default: 20)")  # fmt: skip
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a preset field, as stviz run --set (repeatable)")  # fmt: skip
    from stviz import plugins

    plugins.add_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--out", type=Path, metavar="DIR", help="write accuracy.png and accuracy.json here")


def main(args: argparse.Namespace, names: list[str]) -> int:
    """``stviz accuracy``; ``names`` the checked controller list, ``args.out`` already checked writable.

    Exit 0, or 1 when a flight diverged (its point is null and left out of the fit).
    """
    from stviz.kernel import refuse_events
    from stviz.presets import load_preset

    periods = parse_periods(args.periods)
    try:
        start = float(args.metrics_from)
    except ValueError:
        raise AccuracyError(f"--metrics-from: expected seconds, got {args.metrics_from!r}") from None
    if not (math.isfinite(start) and start >= 0):
        raise AccuracyError(f"--metrics-from: must be a finite number >= 0, got {args.metrics_from!r}")
    preset = load_preset(args.preset, args.overrides)
    refuse_events(preset, "stviz accuracy")
    if start >= preset.sim.duration - float(periods.max()):
        raise AccuracyError(
            f"--metrics-from: {start:g} s leaves no late window in a {preset.sim.duration:g} s run"
        )
    for t in periods:
        at_period(preset, float(t))  # a period the preset cannot take is one line, before flying
    curves = accuracy(preset, names, periods, start)
    if args.json:
        print(json.dumps(as_json(curves)))
    else:
        print(format_table(curves, preset, start))
    if args.out is not None:
        from stviz.plots import write_accuracy_figure
        from stviz.results import write_json

        try:
            args.out.mkdir(parents=True, exist_ok=True)
            write_json(as_json(curves), args.out / "accuracy.json")
            write_accuracy_figure(curves, preset.name, start, args.out / "accuracy.png")
        except OSError as err:
            raise AccuracyError(f"--out: cannot write in {args.out}: {err.strerror or err}") from None
        if not args.json:
            print(f"wrote {args.out}/accuracy.png and accuracy.json")
    return 1 if any(not np.all(np.isfinite(c.s_rms)) for c in curves) else 0
