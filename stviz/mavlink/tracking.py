"""Tracking error of a real flight against the paper's cubic reference (pure numpy, no pymavlink).

A real vehicle does not start where the simulation does, nor at t = 0. An `ReferenceAnchor` fixes
where and when the reference starts: the cubic of `stviz.reference.CubicReference.from_lengths`
is built with ``start`` = the anchor's (x, y), ``altitude`` = the anchor's z, and runs on the
time axis ``t - anchor.t0``. Before ``t0`` the reference holds its start point.

Times are on whatever axis the caller uses (vehicle time, or this computer's clock), as long as
samples and anchor use the same one. Metrics (`tracking_metrics`) are `stviz.analysis.axis_metrics`
per axis, on the samples resampled to a uniform grid (a telemetry stream is not evenly spaced),
with settling times in seconds since the anchor. A real vehicle reports no control torque:
effort and chattering are NaN.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stviz.analysis import AxisMetrics, axis_metrics, settle_band
from stviz.reference import CubicReference

__all__ = [
    "AXES",
    "ReferenceAnchor",
    "anchor_at",
    "anchored_reference",
    "arming_anchor",
    "reference_positions",
    "tracking_errors",
    "tracking_metrics",
]

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class ReferenceAnchor:
    """Where (ENU m) and when (s, on the caller's time axis) the reference starts."""

    t0: float
    x: float
    y: float
    z: float

    @classmethod
    def from_sample(cls, t: float, pos_enu: ArrayLike) -> ReferenceAnchor:
        p = np.asarray(pos_enu, dtype=float).reshape(3)
        if not (math.isfinite(float(t)) and np.all(np.isfinite(p))):
            raise ValueError("an anchor needs a finite time and position")
        return cls(float(t), float(p[0]), float(p[1]), float(p[2]))

    @property
    def position(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.z])

    def reference(
        self, lengths: tuple[float, float] = (15.0, 10.0), final_time: float = 35.0, yaw: float = 0.0
    ) -> CubicReference:
        """The paper's cubic (eq 54: lengths H m, arrival time t_f s) starting at this anchor."""
        return anchored_reference(self, lengths, final_time, yaw)


def anchored_reference(
    anchor: ReferenceAnchor,
    lengths: tuple[float, float] = (15.0, 10.0),
    final_time: float = 35.0,
    yaw: float = 0.0,
) -> CubicReference:
    """`CubicReference.from_lengths` with start = anchor (x, y) and altitude = anchor z."""
    return CubicReference.from_lengths(
        (float(lengths[0]), float(lengths[1])),
        float(final_time),
        altitude=anchor.z,
        yaw=float(yaw),
        start=(anchor.x, anchor.y),
    )


def anchor_at(t: ArrayLike, pos_enu: ArrayLike, t_start: float) -> ReferenceAnchor:
    """The anchor at the first sample at or after ``t_start``; ValueError if there is none."""
    ta = np.asarray(t, dtype=float).ravel()
    p = np.asarray(pos_enu, dtype=float).reshape(-1, 3)
    if len(ta) != len(p):
        raise ValueError(f"{len(ta)} times for {len(p)} positions")
    ok = np.flatnonzero((ta >= t_start) & np.all(np.isfinite(p), axis=1) & np.isfinite(ta))
    if ok.size == 0:
        raise ValueError(f"no position sample at or after t = {t_start}")
    i = int(ok[0])
    return ReferenceAnchor.from_sample(ta[i], p[i])


def _states_to_arrays(states: Iterable[Any], time: str) -> tuple[NDArray, NDArray, NDArray]:
    """VehicleState-like objects -> (t, pos, armed), one row per distinct position sample."""
    attr = {"unix": "position_time_unix", "vehicle": "position_time_vehicle"}.get(time)
    if attr is None:
        raise ValueError(f"time must be 'unix' or 'vehicle', got {time!r}")
    ts: list[float] = []
    ps: list[Any] = []
    arm: list[bool] = []
    for s in states:
        t = getattr(s, attr, None)
        p = getattr(s, "position_enu", None)
        if t is None or p is None or (ts and t == ts[-1]):
            continue  # no position yet, or the same sample polled twice
        ts.append(float(t))
        ps.append(p)
        arm.append(bool(getattr(s, "armed", False)))
    return (
        np.asarray(ts, dtype=float),
        np.asarray(ps, dtype=float).reshape(-1, 3),
        np.asarray(arm, dtype=bool),
    )


def arming_anchor(
    states_or_t: Any,
    pos_enu: ArrayLike | None = None,
    armed: ArrayLike | None = None,
    *,
    time: str = "unix",
) -> ReferenceAnchor | None:
    """The anchor at the first sample after the vehicle arms, or None if it never does.

    Either arrays ``arming_anchor(t, pos_enu, armed)`` (e.g. from ``MavlinkLink.pose_history()``),
    or a sequence of `stviz.mavlink.link.VehicleState` snapshots ``arming_anchor(states)`` (their
    ``position_time_unix``, or ``position_time_vehicle`` with ``time="vehicle"``). A vehicle already
    armed at the first sample is anchored there (when it armed is not known).
    """
    if pos_enu is None:
        t, p, a = _states_to_arrays(states_or_t, time)
    else:
        if armed is None:
            raise ValueError("arming_anchor(t, pos_enu, armed) needs the armed flags")
        t = np.asarray(states_or_t, dtype=float).ravel()
        p = np.asarray(pos_enu, dtype=float).reshape(-1, 3)
        a = np.asarray(armed, dtype=bool).ravel()
        if not len(t) == len(p) == len(a):
            raise ValueError(f"{len(t)} times, {len(p)} positions and {len(a)} armed flags")
    good = np.isfinite(t) & np.all(np.isfinite(p), axis=1)
    idx = np.flatnonzero(a & good)
    if idx.size == 0:
        return None
    i = int(idx[0])
    return ReferenceAnchor.from_sample(t[i], p[i])


def reference_positions(t: ArrayLike, anchor: ReferenceAnchor, ref: CubicReference) -> NDArray[np.float64]:
    """The reference position (n, 3) at each time of ``t`` (reference time = t - anchor.t0)."""
    ta = np.asarray(t, dtype=float).ravel()
    return np.array([ref.sample(float(ti - anchor.t0)).pos for ti in ta]).reshape(-1, 3)


def tracking_errors(
    t: ArrayLike, pos_enu: ArrayLike, anchor: ReferenceAnchor, ref: CubicReference
) -> NDArray[np.float64]:
    """Position minus reference, (n, 3) m, for samples at times ``t`` (n,) and ``pos_enu`` (n, 3)."""
    ta = np.asarray(t, dtype=float).ravel()
    p = np.asarray(pos_enu, dtype=float).reshape(-1, 3)
    if len(ta) != len(p):
        raise ValueError(f"{len(ta)} times for {len(p)} positions")
    return p - reference_positions(ta, anchor, ref)


def tracking_metrics(
    t: ArrayLike,
    pos_enu: ArrayLike,
    anchor: ReferenceAnchor,
    ref: CubicReference,
    start: float = 0.0,
    dt: float | None = None,
) -> dict[str, AxisMetrics]:
    """`stviz.analysis.axis_metrics` for x, y and z from ``start`` s after the anchor.

    Samples are sorted, de-duplicated and linearly resampled onto a uniform grid of step ``dt``
    (default: the median sample spacing) from the anchor on, so the integrals (iae, ise) are
    per second as in the simulation. The band is `stviz.analysis.settle_band` of each axis's path
    length (z: no path, so the 5 cm minimum). ``settling_time`` is in seconds since the anchor.
    effort and chattering are NaN: a real vehicle reports no control torque.
    """
    ta = np.asarray(t, dtype=float).ravel()
    p = np.asarray(pos_enu, dtype=float).reshape(-1, 3)
    if len(ta) != len(p):
        raise ValueError(f"{len(ta)} times for {len(p)} positions")
    ok = np.isfinite(ta) & np.all(np.isfinite(p), axis=1)
    ta, p = ta[ok], p[ok]
    order = np.argsort(ta, kind="stable")
    ta, p = ta[order], p[order]
    if len(ta):
        keep = np.concatenate([[True], np.diff(ta) > 0])
        ta, p = ta[keep], p[keep]
    rel = ta - anchor.t0
    sel = rel >= -1e-12
    rel, p = rel[sel], p[sel]
    nan = math.nan
    empty = AxisMetrics(nan, nan, nan, nan, nan, None, nan, nan)
    if rel.size == 0:
        return {a: empty for a in AXES}
    if rel.size == 1:
        grid, pg = rel, p
    else:
        step = float(np.median(np.diff(rel))) if dt is None else float(dt)
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"resampling step must be > 0, got {step}")
        n = int(math.floor((rel[-1] - rel[0]) / step + 1e-9)) + 1
        grid = rel[0] + step * np.arange(n)
        pg = np.column_stack([np.interp(grid, rel, p[:, k]) for k in range(3)])
    ref_pos = np.array([ref.sample(float(g)).pos for g in grid]).reshape(-1, 3)
    err = pg - ref_pos
    lengths = (*ref.lengths, 0.0)
    zeros = np.zeros(len(grid))
    out: dict[str, AxisMetrics] = {}
    for k, axis in enumerate(AXES):
        m = axis_metrics(grid, err[:, k], zeros, settle_band(lengths[k]), start=start)
        out[axis] = dataclasses.replace(m, effort=nan, chattering=nan)
    return out
