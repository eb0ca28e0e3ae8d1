"""Gain conditions per axis for a preset, labelled necessary or sufficient (DESIGN §6).

Super-twisting (eq 34) closes s' = nu + d with a perturbation d whose rate is
bounded by l2 (m/s^5). Three conditions are checked:

- necessary: g2 > l2 (the integral term must outrun the perturbation's rate);
- sufficient, Levant (1993, 1998): g2 > l2 and g1^2 >= 4 l2 (g2 + l2) / (g2 - l2);
- sufficient, Moreno & Osorio's Lyapunov bound (eq 39 in its published form,
  ``stviz.analysis.gain_condition``), with l1 = 0: conservative, paper-sim's
  gains fail it and fly well.

l2 is taken two ways: from the preset's matched torque (kappa max|tau'|) and as
estimated from a flown super-twisting trace, where the perturbation is s' - nu
(:func:`flown_l2`). A constant bias d0 = kappa * bias is absorbed by the
integral in about |d0| / g2 seconds. For smc-tanh at control period T the
boundary layer is stable in discrete time only for K T / eps < 2.

Pure: no I/O; the dashboard, ``stviz run`` and the tests call it alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.analysis import HurwitzReport, gain_condition, hurwitz
from stviz.control import laws
from stviz.presets import Preset

NECESSARY, SUFFICIENT = "necessary", "sufficient"
#: the flown estimate skips the first seconds (the reaching phase from the initial error)
FLOWN_FROM_S = 2.0
#: the perturbation's rate is estimated over differences this long (s): long enough to average out
#: the sampling ripple of s at T = 10 ms, short against the disturbances' periods
FLOWN_WINDOW_S = 0.1
#: the estimate is this percentile of |d'|, not its maximum: one sample's jump would otherwise set it
FLOWN_PERCENTILE = 99.0


@dataclass(frozen=True)
class Condition:
    """One gain condition on one axis: ``kind`` is NECESSARY or SUFFICIENT; ``detail`` gives the numbers."""

    name: str
    kind: str
    holds: bool
    detail: str
    controller: str = "super-twisting"

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "holds": self.holds,
            "detail": self.detail,
            "controller": self.controller,
        }


@dataclass(frozen=True)
class AxisReport:
    """Everything the analysis shows for one horizontal axis.

    ``l2_preset`` and ``l2_flown`` m/s^5 (None when no trace was given);
    ``bias_absorption_s`` |d0|/g2 s (None without a bias or with g2 = 0).
    """

    hurwitz: HurwitzReport
    l2_preset: float
    l2_flown: float | None
    bias_absorption_s: float | None
    conditions: tuple[Condition, ...]

    def verdict(self) -> str:
        """One phrase for super-twisting on this axis, as preset comments and the README word it.

        "necessary fails" when any necessary condition fails; "sufficient holds" when, for
        every l2 (the preset's, and the flown estimate if there is one), a sufficient
        condition holds; otherwise "only necessary holds".
        """
        st = [c for c in self.conditions if c.controller == "super-twisting"]
        if any(c.kind == NECESSARY and not c.holds for c in st):
            return "necessary fails"
        sources = ["preset"] + (["flown"] if self.l2_flown is not None else [])
        if all(any(c.kind == SUFFICIENT and c.holds and f"({src})" in c.name for c in st) for src in sources):
            return "sufficient holds"
        return "only necessary holds"

    def as_dict(self) -> dict[str, Any]:
        return {
            "hurwitz": self.hurwitz.stable,
            "verdict": self.verdict(),
            "roots": [[r.real, r.imag] for r in self.hurwitz.roots],
            "l2": {"preset": self.l2_preset, "flown": self.l2_flown},
            "bias_absorption_s": self.bias_absorption_s,
            "conditions": [c.as_dict() for c in self.conditions],
        }


def kappa(preset: Preset, axis: str) -> float:
    """|kappa| = g / I of the axis's tilt (pitch for x, roll for y), (m/s^4)/(N m)."""
    ixx, iyy, _ = preset.vehicle.inertia
    return preset.vehicle.gravity / (iyy if axis == "x" else ixx)


def preset_l2(preset: Preset, axis: str) -> float:
    """l2 from the preset's matched torque: kappa * max |d tau / dt| (m/s^5)."""
    return kappa(preset, axis) * preset.matched.rate_bound()


def flown_l2(
    t: NDArray[np.float64],
    s: NDArray[np.float64],
    g1: float,
    g2: float,
    period: float,
    start: float = FLOWN_FROM_S,
    implicit: bool = False,
) -> float | None:
    """l2 estimated from a super-twisting flight: the rate of d = s' - nu (m/s^5).

    ``t`` (n,) s and ``s`` (n,) m/s^3 at the control instants of a run flown from
    t = 0 with gains g1, g2. nu is rebuilt from s alone (eq 34: the integral w
    starts at 0 and steps by -g2 sign(s) T), s' is the forward difference, and
    the estimate is the 99th percentile of |d(t + 0.1 s) - d(t)| / 0.1 s from
    t = ``start`` s on (default 2 s: after the reaching phase; a later start also
    leaves out the time the integral takes to absorb a bias). None if the trace
    is too short. ``implicit``: nu rebuilt with the implicit law
    (``laws.super_twisting_implicit``, ``super_twisting.discretization = "implicit"``).
    """
    s = np.asarray(s, dtype=float)
    if implicit:
        nu = np.empty_like(s)
        w = 0.0
        for i, si in enumerate(s):
            nu[i], w = laws.super_twisting_implicit(float(si), g1, g2, w, period)
    else:
        sg = np.sign(s)
        w = np.concatenate(([0.0], np.cumsum(-g2 * sg * period)[:-1]))
        nu = -g1 * np.sqrt(np.abs(s)) * sg + w
    d = np.diff(s) / period - nu[:-1]
    lag = max(1, int(round(FLOWN_WINDOW_S / period)))
    d = d[np.asarray(t[:-1]) >= start - 1e-9]
    if d.size <= lag:
        return None
    rate = np.abs(d[lag:] - d[:-lag]) / (lag * period)
    return float(np.percentile(rate, FLOWN_PERCENTILE))


def _st_conditions(g1: float, g2: float, l2: float, source: str) -> list[Condition]:
    nec = Condition(
        f"g2 > ℓ2 ({source})",
        NECESSARY,
        bool(g2 > l2),
        f"g2 = {g2:.3g} m/s⁵ {'>' if g2 > l2 else '≤'} ℓ2 = {l2:.3g} m/s⁵",
    )
    if g2 > l2:
        g1_min = math.sqrt(4.0 * l2 * (g2 + l2) / (g2 - l2))
        levant = Condition(
            f"Levant ({source})",
            SUFFICIENT,
            bool(g1 >= g1_min),
            f"g1 = {g1:.3g} {'≥' if g1 >= g1_min else '<'} √(4ℓ2(g2+ℓ2)/(g2−ℓ2)) = {g1_min:.3g} m½/s^2.5",
        )
    else:
        levant = Condition(f"Levant ({source})", SUFFICIENT, False, "needs g2 > ℓ2 first")
    return [nec, levant]


def axis_report(
    preset: Preset,
    axis: str,
    flown: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    start: float = FLOWN_FROM_S,
) -> AxisReport:
    """The conditions of one axis ('x' or 'y').

    ``flown`` = (t, s) of a super-twisting flight of this preset, its l2 estimated from ``start`` s on.
    """
    st = getattr(preset.super_twisting, axis)
    smc = getattr(preset.smc, axis)
    period = preset.sim.control_period
    implicit = preset.super_twisting.discretization == "implicit"
    l2p = preset_l2(preset, axis)
    l2f = flown_l2(flown[0], flown[1], st.g1, st.g2, period, start, implicit) if flown is not None else None
    conds = _st_conditions(st.g1, st.g2, l2p, "preset")
    if l2f is not None:
        conds += _st_conditions(st.g1, st.g2, l2f, "flown")
    mo = gain_condition(st.g1, st.g2, 0.0, l2p)
    conds.append(
        Condition(
            "Moreno–Osorio, conservative Lyapunov bound (preset)",
            SUFFICIENT,
            mo.holds,
            f"g2 = {mo.g2:.3g} {'>' if mo.holds else '≤'} {mo.g2_min:.3g} m/s⁵ (eq 39 corrected, ℓ1 = 0)",
        )
    )
    ratio = smc.gain * period / smc.eps
    conds.append(
        Condition(
            "K·T/ε < 2 (boundary layer stable in discrete time)",
            NECESSARY,
            bool(ratio < 2.0),
            f"K·T/ε = {smc.gain:.3g}·{period:g}/{smc.eps:.3g} = {ratio:.3g}",
            controller="smc-tanh",
        )
    )
    d0 = kappa(preset, axis) * abs(preset.matched.bias)
    absorb = d0 / st.g2 if d0 > 0 and st.g2 > 0 else None
    return AxisReport(hurwitz(st.k1, st.k2, st.k3, st.k0), l2p, l2f, absorb, tuple(conds))


def st_surface(preset: Preset) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """Fly super-twisting on ``preset`` in the compiled loop: (t, {"x": s_x, "y": s_y}).

    A preset with timed events flies through ``stviz.sim.Simulation``, which applies them
    (the whole-run loop cannot).
    """
    if preset.events:
        from stviz.sim import Simulation

        sim = Simulation(preset, "super-twisting")
        sim.run()
        return sim.trace["t"], {"x": sim.trace["s_x"], "y": sim.trace["s_y"]}
    from stviz.kernel import run_preset

    run = run_preset(preset, "super-twisting")
    return run["t"], {"x": run["s_x"], "y": run["s_y"]}


def preset_report(
    preset: Preset,
    flown: tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]] | bool | None = True,
    start: float = FLOWN_FROM_S,
) -> dict[str, AxisReport]:
    """Both axes. ``flown``: (t, {axis: s}) of a super-twisting flight, True to fly one now, None for none;
    the flown l2 is estimated from ``start`` s on (at least 2 s)."""
    if flown is True:
        flown = st_surface(preset)
    start = max(FLOWN_FROM_S, start)
    out = {}
    for axis in ("x", "y"):
        pair = (flown[0], flown[1][axis]) if isinstance(flown, tuple) else None
        out[axis] = axis_report(preset, axis, pair, start)
    return out


def as_json(report: dict[str, AxisReport]) -> dict[str, Any]:
    """``{"x": {...}, "y": {...}}`` for summary.json (DESIGN §6's fields)."""
    return {axis: r.as_dict() for axis, r in report.items()}
