"""Sliding-mode diagnostics of a flown trace (issue 11): phase portrait, estimator, reaching time.

- The phase portrait (s, s') per axis: s' is the one-period difference of s (m/s^4).
- The super-twisting integral as a disturbance estimator. With s' = nu + d and
  nu = -g1 |s|^(1/2) sign(s) + w (eq 34), holding s = s' = 0 needs w = -d. The matched
  torque tau_d enters d as kappa tau_d (kappa = sigma g / I, ``Controller.kappa``), so on the
  surface w follows -kappa tau_d: :func:`estimator` pairs them.
- The reaching time: the first sample with |s| <= ``REACH_BAND``, against the bound the gains
  imply (:func:`reaching_bound`).

The bound is Moreno & Osorio's Lyapunov estimate (Strict Lyapunov functions for the
super-twisting algorithm, IEEE TAC 57(4), 2012): in zeta = (|s|^(1/2) sign(s), x2), x2 = w + d,
with |x2'| - the perturbation's rate - bounded by l2, V = zeta' P zeta satisfies
V' <= -gamma V^(1/2), so s reaches 0 within 2 V(zeta0)^(1/2) / gamma. Here
zeta' = (A zeta + B rho) / |zeta1| with A = [[-g1/2, 1/2], [-g2, 0]], B = (0, 1) and
|rho| <= l2 |zeta1|; for any eps > 0, Q = -(A'P + PA) - eps l2^2 C'C - PBB'P / eps
(C = (1, 0)) gives V' <= -zeta' Q zeta / |zeta1| <= -lambda_min(Q) |zeta|, hence
gamma = lambda_min(Q) / lambda_max(P)^(1/2). P and eps are searched for the smallest bound
(any P with Q > 0 certifies one). No P found means the gains do not certify reaching for
that l2: the bound is None, which the gain conditions' verdict should agree with.

Pure: numpy and scipy, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.conditions import kappa
from stviz.control import laws
from stviz.presets import Preset

#: |s| below this (m/s^3) counts as reached: about 10x super-twisting's late RMS of s on paper-sim at T = 10 ms
REACH_BAND = 0.05
#: the integral of each axis, and the matched-torque column that enters it (x pitches: dist_y; y rolls: dist_x)
W_COLUMNS = {"x": "w_x", "y": "w_y"}
DIST_COLUMNS = {"x": "dist_y", "y": "dist_x"}
SIGMAS = {"x": laws.SIGMA_X, "y": laws.SIGMA_Y}


def signed_kappa(preset: Preset, axis: str) -> float:
    """kappa = sigma g / I of the axis, (m/s^4)/(N m), signed as ``Controller.kappa``."""
    return SIGMAS[axis] * kappa(preset, axis)


def phase_portrait(s: NDArray[np.float64], period: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(s[:-1], s') with s' = (s[k+1] - s[k]) / T (m/s^4): the sampled loop's own phase plane."""
    s = np.asarray(s, dtype=float)
    return s[:-1], np.diff(s) / period


def estimator(trace: Any, preset: Preset, axis: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(w, -kappa tau_d) of one axis, m/s^4 both: the integral and the matched perturbation it should cancel."""
    return trace[W_COLUMNS[axis]], -signed_kappa(preset, axis) * trace[DIST_COLUMNS[axis]]


def reaching_time(t: NDArray[np.float64], s: NDArray[np.float64], band: float = REACH_BAND) -> float | None:
    """The first time (s) with |s| <= ``band``; None if it never enters."""
    inside = np.nonzero(np.abs(np.asarray(s)) <= band)[0]
    return float(np.asarray(t)[inside[0]]) if inside.size else None


def _eig2(a: Any, b: Any, c: Any) -> tuple[Any, Any]:
    """Eigenvalues (low, high) of the symmetric 2x2 [[a, b], [b, c]] (floats or arrays alike)."""
    mid, rad = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    return mid - rad, mid + rad


def _bounds(p3: Any, a: Any, log_eps: Any, g1: float, g2: float, l2: float, z1: float, z2: float) -> Any:
    """2 V(zeta0)^(1/2) / gamma for P = [[p3^2 + e^a, p3], [p3, 1]] and S-procedure weight e^log_eps;
    inf where Q is not > 0 (elementwise over arrays).

    Q = -(A'P + PA) - eps l2^2 C'C - PBB'P / eps, written out for A = [[-g1/2, 1/2], [-g2, 0]].
    """
    with np.errstate(all="ignore"):
        p1, eps = p3 * p3 + np.exp(a), np.exp(log_eps)
        q11 = g1 * p1 + 2.0 * g2 * p3 - eps * l2 * l2 - p3 * p3 / eps
        q12 = 0.5 * g1 * p3 - 0.5 * p1 + g2 - p3 / eps
        q22 = -p3 - 1.0 / eps
        q_min = _eig2(q11, q12, q22)[0]
        p_min, p_max = _eig2(p1, p3, 1.0)
        V = p1 * z1 * z1 + 2.0 * p3 * z1 * z2 + z2 * z2
        # P numerically singular: V = 0 would not mean zeta = 0
        ok = (q_min > 0) & (p_min > 1e-9 * p_max) & (V > 0) & np.isfinite(V)
        return np.where(ok, 2.0 * np.sqrt(np.abs(V) * p_max) / np.where(ok, q_min, 1.0), np.inf)


def reaching_bound(g1: float, g2: float, l2: float, s0: float, x2_0: float) -> float | None:
    """Moreno–Osorio's Lyapunov bound (s) on the time to reach s = 0 from s0 (m/s^3), x2_0 = w0 + d0 (m/s^4).

    See the module docstring; None when no quadratic P certifies reaching for these gains and l2.
    P and eps: the best of a grid, then of finer grids around it (numpy alone: no scipy.optimize to import).
    """
    if not (g1 > 0 and g2 > 0 and l2 >= 0):
        return None
    z1 = math.copysign(math.sqrt(abs(s0)), s0)
    if z1 == 0.0 and x2_0 == 0.0:
        return 0.0  # at the origin already
    scale = max(g1, math.sqrt(g2), 1.0)
    axes = [
        np.linspace(-3.0 * scale, 0.0, 61),  # p3
        np.linspace(-6.0, 2.0 * math.log(scale) + 4.0, 41),  # a: p1 = p3^2 + e^a
        np.linspace(-10.0, 6.0, 33),  # log eps
    ]
    best = math.inf
    for _ in range(6):
        grid = np.meshgrid(*axes, indexing="ij")
        values = _bounds(*grid, g1, g2, l2, z1, x2_0)
        i = np.unravel_index(int(np.argmin(values)), values.shape)
        if not np.isfinite(values[i]):
            return None
        best = min(best, float(values[i]))
        # zoom: the next grid spans two cells of this one on each side of the best point
        axes = [
            np.linspace(g[i] - 2 * (ax[1] - ax[0]), g[i] + 2 * (ax[1] - ax[0]), 21)
            for g, ax in zip(grid, axes, strict=True)
        ]
    return best


@dataclass(frozen=True)
class AxisDiagnostics:
    """One axis of one flight.

    ``reach_s`` the measured reaching time (s, None: never within ``band``); ``reach_bound_s``
    Moreno–Osorio's bound (s) for the preset's and the flown l2 (None: not certified, or not
    super-twisting); ``estimator_error`` RMS of w + kappa tau_d over RMS of kappa tau_d from
    ``start`` on (super-twisting only: how well the integral estimates the matched perturbation).
    """

    band: float
    reach_s: float | None
    reach_bound_s: dict[str, float | None]
    estimator_error: float | None

    def as_dict(self) -> dict[str, Any]:
        return {
            "band": self.band,
            "reach_s": self.reach_s,
            "reach_bound_s": dict(self.reach_bound_s),
            "estimator_error": self.estimator_error,
        }


def axis_diagnostics(
    trace: Any,
    preset: Preset,
    axis: str,
    controller: str,
    l2: dict[str, float | None],
    start: float = 0.0,
    band: float = REACH_BAND,
) -> AxisDiagnostics:
    """Diagnostics of ``axis`` for a trace flown by ``controller`` on ``preset``; ``l2`` {source: m/s^5}."""
    t, s = trace["t"], trace[f"s_{axis}"]
    reach = reaching_time(t, s, band)
    bounds: dict[str, float | None] = {}
    est = None
    if controller == "super-twisting" and t.size > 2:
        st = getattr(preset.super_twisting, axis)
        period = float(t[1] - t[0])
        x2_0 = (s[1] - s[0]) / period + st.g1 * math.sqrt(abs(s[0])) * math.copysign(1.0, s[0])
        for source, value in l2.items():
            bounds[source] = (
                reaching_bound(st.g1, st.g2, value, float(s[0]), float(x2_0)) if value is not None else None
            )
        w, target = estimator(trace, preset, axis)
        keep = t >= start - 1e-9
        scale = float(np.sqrt(np.mean(target[keep] ** 2))) if np.any(keep) else 0.0
        if scale > 0:
            est = float(np.sqrt(np.mean((w[keep] - target[keep]) ** 2))) / scale
    return AxisDiagnostics(band, reach, bounds, est)
