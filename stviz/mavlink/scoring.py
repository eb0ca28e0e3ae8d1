"""Score a flight log against a preset's cubic reference, and fly the same reference in simulation.

``score_log(log, preset, anchor)`` places the preset's reference on the log (an anchor, see
below), then measures the logged positions against it with `stviz.mavlink.tracking` (the same
metrics as the live mirror and, axis by axis, as the simulations: `stviz.analysis.axis_metrics`).

Anchors
-------
``"origin"``  the reference as the preset defines it (its own start and altitude), in the log's
              local frame, on the vehicle's clock (``time_boot_ms`` / ``TimeUS`` / ULog
              ``timestamp``): a vehicle published by ``stviz run --mavlink-out`` reports its
              simulation this way, so its log scores as the simulation did.
``"arm"``     started at the vehicle's position and log time when it armed.
a number      started at the vehicle's position at that log time (s since the log's start).

The window scored is the preset's ``sim.duration`` from the anchor on (or to the end of the
log), the window the simulations are scored on.

``simulate_from(log, preset, scored, controllers)`` is what the simulation would have done:
`stviz.sim.Simulation` of each controller, started from the logged state at the anchor
(position, velocity from the positions, attitude), flying the same anchored reference.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.errors import UserError
from stviz.mavlink.frames import euler_zyx_from_quat
from stviz.mavlink.tracking import ReferenceAnchor, anchor_at, tracking_metrics
from stviz.reference import CubicReference

__all__ = ["ANCHOR_HELP", "ScoredLog", "parse_anchor", "score_log", "simulate_from"]

ANCHOR_HELP = "origin, arm, or a log time in seconds"


@dataclass
class ScoredLog:
    """A log's positions against an anchored reference, on the time axis the anchor uses."""

    anchor_kind: str  # "origin" | "arm" | "time"
    anchor: ReferenceAnchor  # t0 on `t`'s axis
    reference: CubicReference
    t: NDArray[np.float64]  # (n,) the positions' times on the anchor's axis
    pos_enu: NDArray[np.float64]  # (n, 3)
    log_t0: float  # the anchor's log time (s since the log's start), for the slider and the scene
    window_s: float  # seconds scored from the anchor
    metrics: dict[str, Any]  # axis -> AxisMetrics

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {axis: m.as_dict() for axis, m in self.metrics.items()}
        out["anchor"] = {
            "kind": self.anchor_kind,
            "clock": "vehicle" if self.anchor_kind == "origin" else "log",
            "t0_s": self.anchor.t0,
            "log_time_s": self.log_t0,
            "position_enu": [self.anchor.x, self.anchor.y, self.anchor.z],
            "window_s": self.window_s,
        }
        return out


def parse_anchor(text: str) -> str | float:
    """``--anchor`` text -> "origin", "arm" or seconds; ValueError (one line) otherwise."""
    t = text.strip().lower()
    if t in ("origin", "arm"):
        return t
    try:
        v = float(t)
    except ValueError:
        raise ValueError(f"expected {ANCHOR_HELP}, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"a log time must be a number of seconds >= 0, got {text!r}")
    return v


def score_log(log: Any, preset: Any, anchor: str | float = "origin") -> ScoredLog:
    """Place ``preset``'s reference on ``log`` (a `stviz.mavlink.logs.FlightLog`) and score it.

    UserError (one line, naming the log) if the anchor cannot be placed.
    """
    shown = str(log.path)
    ref = preset.build_reference()
    window = float(preset.sim.duration)
    if anchor == "origin":
        tv = log.t_pos_vehicle
        if tv is None or len(tv) != len(log.t_pos) or not np.isfinite(tv).any():
            raise UserError(f"{shown}: --anchor origin needs the vehicle's clock, which this log lacks")
        t, t0 = np.asarray(tv, dtype=float), 0.0
        a = ReferenceAnchor(t0, float(ref.start[0]), float(ref.start[1]), float(ref.altitude))
        log_t0 = float(np.interp(t0, t, log.t_pos)) if np.all(np.diff(t) >= 0) else 0.0
        kind = "origin"
    else:
        if anchor == "arm":
            if log.t_armed is None:
                raise UserError(f"{shown}: --anchor arm: this log does not say when the vehicle armed")
            t_start, kind = float(log.t_armed), "arm"
        else:
            t_start, kind = float(anchor), "time"
        t = log.t_pos
        try:
            a = anchor_at(t, log.pos_enu, t_start)
        except ValueError:
            raise UserError(
                f"{shown}: --anchor: no position at or after {t_start:g} s (the log has {log.duration_s:.1f} s)"
            ) from None
        ref = dataclasses.replace(ref, start=(a.x, a.y), altitude=a.z)
        log_t0 = a.t0
    sel = (t >= a.t0 - 1e-9) & (t <= a.t0 + window + 1e-9)
    if not sel.any():
        raise UserError(f"{shown}: --anchor: no position in the {window:g} s after the anchor")
    metrics = tracking_metrics(t[sel], log.pos_enu[sel], a, ref)
    return ScoredLog(kind, a, ref, t, log.pos_enu, log_t0, window, metrics)


def logged_state(
    log: Any, scored: ScoredLog
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Position (3,), velocity (3,) and ZYX Euler angles rad (3,) of the vehicle at the anchor.

    Positions and velocity on the anchor's own clock (the vehicle's for ``origin``: a telemetry
    log's wall clock bunches samples as the link delivered them); the velocity is the difference
    of the positions one sample period either side (one-sided at the ends of the log)."""
    order = np.argsort(scored.t, kind="stable")
    t, p = scored.t[order], scored.pos_enu[order]
    t0 = scored.anchor.t0
    pos = np.array([np.interp(t0, t, p[:, k]) for k in range(3)])
    steps = np.diff(t)
    h = 1.01 * float(np.median(steps[steps > 0])) if (steps > 0).any() else 0.0
    lo, hi = max(t0 - h, float(t[0])), min(t0 + h, float(t[-1]))
    if hi > lo:
        p_lo = np.array([np.interp(lo, t, p[:, k]) for k in range(3)])
        p_hi = np.array([np.interp(hi, t, p[:, k]) for k in range(3)])
        vel = (p_hi - p_lo) / (hi - lo)
    else:
        vel = np.zeros(3)
    euler = np.zeros(3)
    if len(log.t_att):
        j = int(np.clip(np.searchsorted(log.t_att, scored.log_t0), 0, len(log.t_att) - 1))
        euler = np.array(euler_zyx_from_quat(log.quat_enu[j]), dtype=float)
    return pos, vel, euler


def simulate_from(log: Any, preset: Any, scored: ScoredLog, controllers: list[str]) -> dict[str, Any]:
    """Each controller flown in `stviz.sim.Simulation` from the logged state at the anchor, on the
    anchored reference: {name: {"status", "metrics": {axis: AxisMetrics}, "t": (n,), "pos": (n, 3)}}
    with ``t`` on the log's clock (s since its start), ready to draw beside the flight."""
    from stviz.results import run_many

    pos, vel, euler = logged_state(log, scored)
    ref = scored.reference
    initial = dataclasses.replace(
        preset.initial,
        position=tuple(float(v) for v in pos),
        velocity=tuple(float(np.clip(v, -100, 100)) for v in vel),
        euler_deg=tuple(float(math.degrees(v)) for v in euler),
        rates=(0.0, 0.0, 0.0),
    )
    settings = dataclasses.replace(preset.reference, start=tuple(ref.start), altitude=float(ref.altitude))
    flown = dataclasses.replace(preset, initial=initial, reference=settings)
    out: dict[str, Any] = {}
    for r in run_many(flown, controllers, analysis=False):
        tr = r.sim.trace
        out[r.controller] = {
            "status": r.sim.status,
            "metrics": r.metrics,
            "t": tr["t"] + scored.log_t0,
            "pos": np.column_stack([tr["x"], tr["y"], tr["z"]]),
        }
    return out


def replay_summary(
    path: str, preset: Any = None, anchor: str | float = "origin", controllers: Any = None
) -> dict:
    """``stviz replay LOG --summary [--score]``: the log's summary, and with a ``preset`` its
    ``"tracking"`` score and ``"simulated"``: each of ``controllers`` flown from the anchor."""
    from stviz.mavlink.logs import load_log, summary_of

    log = load_log(path)
    out = summary_of(log)
    if preset is None:
        return out
    scored = score_log(log, preset, anchor)
    out["tracking"] = scored.summary()
    out["tracking"]["preset"] = preset.name
    sims = simulate_from(log, preset, scored, list(controllers or [preset.controller]))
    out["simulated"] = {
        name: {"status": s["status"], **{axis: m.as_dict() for axis, m in s["metrics"].items()}}
        for name, s in sims.items()
    }
    return out
