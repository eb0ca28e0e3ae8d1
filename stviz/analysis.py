"""Analysis shown live and in summaries (DESIGN §6): Hurwitz, gain condition, metrics."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class HurwitzReport:
    """Stability of p^3 + k3 p^2 + k2 p + k1 (the motion on s = 0).

    ``roots`` complex (3,); ``slowest`` the largest real part (1/s): the
    convergence rate on the surface is ``-slowest``; ``reason`` says why it fails.
    """

    stable: bool
    roots: tuple[complex, ...]
    slowest: float
    reason: str

    def describe(self) -> str:
        roots = ", ".join(_fmt_root(r) for r in self.roots)
        if self.stable:
            return f"Hurwitz; roots {roots}; slowest decays as exp({self.slowest:.3g} t)"
        return f"NOT Hurwitz ({self.reason}); roots {roots}"


def _fmt_root(r: complex) -> str:
    if abs(r.imag) < 1e-12:
        return f"{r.real:.3g}"
    return f"{r.real:.3g}{r.imag:+.3g}j"


def hurwitz(k1: float, k2: float, k3: float, k0: float = 0.0) -> HurwitzReport:
    """Routh-Hurwitz for the motion on s = 0: p^3 + k3 p^2 + k2 p + k1, stable iff k1 > 0, k3 > 0
    and k2 k3 > k1; with an integral surface gain k0 > 0 the quartic p^4 + k3 p^3 + k2 p^2 + k1 p + k0,
    stable iff every gain is > 0, k3 k2 > k1 and k3 k2 k1 > k1^2 + k3^2 k0."""
    roots = np.roots([1.0, k3, k2, k1, k0] if k0 != 0.0 else [1.0, k3, k2, k1])
    r = tuple(complex(x) for x in sorted(roots, key=lambda z: (z.real, z.imag)))
    reasons = []
    if not k1 > 0:
        reasons.append("k1 must be > 0")
    if not k3 > 0:
        reasons.append("k3 must be > 0")
    if not k2 * k3 > k1:
        reasons.append("k2*k3 must exceed k1")
    if k0 != 0.0 and not k0 > 0:
        reasons.append("k0 must be >= 0")
    if k0 != 0.0 and not k3 * k2 * k1 > k1 * k1 + k3 * k3 * k0:
        reasons.append("k3*k2*k1 must exceed k1^2 + k3^2*k0")
    return HurwitzReport(not reasons, r, float(max(x.real for x in r)), "; ".join(reasons))  # type: ignore[arg-type]


@dataclass(frozen=True)
class GainCondition:
    """Moreno & Osorio's sufficient condition for super-twisting (eq 39, corrected).

    g1 > 2 l1 and g2 > g1 (5 l1 g1 + 6 l2 + 4 (l1 + l2/g1)^2) / (2 (g1 - 2 l1)),
    for perturbations bounded by |d1| <= l1 |s|^(1/2) and |d2| <= l2 (eq 38).
    Eq 39 prints the surface gain k1 where g1 belongs and l2 where l1 belongs.
    """

    holds: bool
    g1: float
    g2: float
    l1: float
    l2: float
    g1_min: float
    g2_min: float

    def describe(self) -> str:
        verdict = "holds" if self.holds else "FAILS"
        return (
            f"{verdict}: g1={self.g1:.3g} (> {self.g1_min:.3g}), g2={self.g2:.3g} "
            f"(> {self.g2_min:.3g}), assuming l1={self.l1:.3g}, l2={self.l2:.3g}"
        )


def gain_condition(g1: float, g2: float, l1: float, l2: float) -> GainCondition:
    """Check the sufficient condition for gains g1, g2 and perturbation bounds l1, l2."""
    g1_min = 2.0 * l1
    if g1 > g1_min and g1 > 0:
        g2_min = g1 * (5 * l1 * g1 + 6 * l2 + 4 * (l1 + l2 / g1) ** 2) / (2 * (g1 - 2 * l1))
    else:
        g2_min = math.inf
    return GainCondition(bool(g1 > g1_min and g2 > g2_min), g1, g2, l1, l2, g1_min, g2_min)


METRIC_NAMES = (
    "rmse",
    "iae",
    "ise",
    "max_abs",
    "final_abs",
    "settling_time",
    "effort",
    "chattering",
    "max_angle_deg",
)


@dataclass(frozen=True)
class AxisMetrics:
    """Tracking metrics of one axis over a window.

    rmse m; iae m s (integral |e|); ise m^2 s (integral e^2); max_abs, final_abs m;
    settling_time s (absolute time after which |e| stays inside the band, None
    if it never does); effort N^2 m^2 s (integral tau^2); chattering N m/s
    (total variation of the control torque per second); max_angle_deg deg
    (largest |tilt| of the axis's attitude angle).
    """

    rmse: float
    iae: float
    ise: float
    max_abs: float
    final_abs: float
    settling_time: float | None
    effort: float
    chattering: float
    #: largest |tilt| of the axis (pitch for x, roll for y) in the window, deg; NaN if not given
    max_angle_deg: float = math.nan

    def as_dict(self) -> dict[str, float | None]:
        return {k: (None if v is None or not math.isfinite(v) else float(v)) for k, v in asdict(self).items()}


def axis_metrics(
    t: NDArray[np.float64],
    error: NDArray[np.float64],
    torque: NDArray[np.float64],
    band: float,
    start: float = 0.0,
    angle: NDArray[np.float64] | None = None,
) -> AxisMetrics:
    """Metrics for samples ``t`` (n,) s, ``error`` (n,) m, ``torque`` (n,) N m from ``start`` s.

    ``angle`` (n,) rad: the axis's tilt (pitch for x, roll for y), for ``max_angle_deg``.

    Samples are at the control rate; integrals are rectangle sums over the
    sample period (the signals are held between samples).
    """
    keep = t >= start - 1e-12
    t, e, u = t[keep], error[keep], torque[keep]
    a = angle[keep] if angle is not None else None
    if t.size == 0:
        nan = math.nan
        return AxisMetrics(nan, nan, nan, nan, nan, None, nan, nan)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    span = max(dt * t.size, 1e-12)
    ae = np.abs(e)
    outside = np.nonzero(ae > band)[0]
    if outside.size == 0:
        settling: float | None = float(t[0])
    elif outside[-1] == t.size - 1:
        settling = None
    else:
        settling = float(t[outside[-1] + 1])
    return AxisMetrics(
        rmse=float(np.sqrt(np.mean(e * e))),
        iae=float(np.sum(ae) * dt),
        ise=float(np.sum(e * e) * dt),
        max_abs=float(np.max(ae)),
        final_abs=float(ae[-1]),
        settling_time=settling,
        effort=float(np.sum(u * u) * dt),
        chattering=float(np.sum(np.abs(np.diff(u))) / span),
        max_angle_deg=math.degrees(float(np.max(np.abs(a)))) if a is not None else math.nan,
    )


def settle_band(path_length: float) -> float:
    """Settling band for an axis: 2 % of its path length, at least 5 cm."""
    return max(0.05, 0.02 * abs(path_length))
