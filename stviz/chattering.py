"""Chattering measured as the sliding-mode literature does (after Pérez-Ventura & Fridman, 2019).

Chattering is the high-frequency oscillation a sliding-mode loop sustains: it has an amplitude,
a frequency and a power (Pérez-Ventura & Fridman characterise it by the amplitude and
frequency of the self-excited oscillation and the average power it costs). Total variation per
second, the ``chattering`` metric of ``stviz.analysis``, grows with both amplitude and frequency
and so cannot tell a small fast ripple from a large slow one: it stays about flat for
super-twisting as T falls while the ripple's amplitude falls ~8×. Each signal here gets:

- ``amplitude``: half the swing of the high-frequency part, (p99 − p1)/2 (the signal's unit);
- ``frequency_hz``: the peak of the high-frequency part's spectrum (Welch), Hz;
- ``power``: the mean square of the high-frequency part (the unit squared);
- ``total_variation``: Σ|Δu| per second over the raw signal (unit/s), the old index.

The high-frequency part is the signal minus its zero-phase low-pass (4th-order Butterworth at
``CUTOFF_HZ``, filtered over the whole run and then windowed, so the window's edges add no
transient): the tracking task lives below 0.5 Hz on every built-in preset. Measured on the
commanded torque of each axis and on the rotor thrusts after motor lag and clipping (the pair
that makes the axis's torque: rotors 2 and 4 for x, 1 and 3 for y, as half their difference, N).

Computed from the trace in Python (``scipy.signal``), not in the compiled kernel, which
accumulates only the total variation. Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: the high-frequency part is what lies above this (Hz)
CUTOFF_HZ = 2.0
#: the rotor pair of each axis's torque: (plus, minus) columns; x pitches with 4 - 2, y rolls with 1 - 3
ROTOR_PAIRS = {"x": ("rotor4", "rotor2"), "y": ("rotor1", "rotor3")}
#: the commanded torque of each axis (x moves by pitch, y by roll)
TORQUES = {"x": "tau_y", "y": "tau_x"}


@dataclass(frozen=True)
class Chatter:
    """Chattering of one signal over a window; NaN where it cannot be measured (see the module)."""

    amplitude: float
    frequency_hz: float
    power: float
    total_variation: float

    def as_dict(self) -> dict[str, float | None]:
        return {k: (float(v) if math.isfinite(v) else None) for k, v in asdict(self).items()}


NAN_CHATTER = Chatter(math.nan, math.nan, math.nan, math.nan)


def high_frequency(
    u: NDArray[np.float64], period: float, cutoff_hz: float = CUTOFF_HZ
) -> NDArray[np.float64] | None:
    """``u`` (n,) sampled every ``period`` s minus its zero-phase low-pass at ``cutoff_hz``;
    None when the sampling cannot resolve anything above the cutoff or the record is too short."""
    from scipy.signal import butter, sosfiltfilt

    fs = 1.0 / period
    if cutoff_hz >= 0.45 * fs or u.size < 64 or not np.all(np.isfinite(u)):
        return None
    sos = butter(4, cutoff_hz, fs=fs, output="sos")
    return u - sosfiltfilt(sos, u)


def measure(
    t: NDArray[np.float64], u: NDArray[np.float64], start: float = 0.0, cutoff_hz: float = CUTOFF_HZ
) -> Chatter:
    """Chattering of ``u`` (n,) sampled at times ``t`` (n,) s (uniform), over t >= ``start`` s."""
    from scipy.signal import welch

    t, u = np.asarray(t, dtype=float), np.asarray(u, dtype=float)
    keep = t >= start - 1e-9
    if t.size < 2 or np.count_nonzero(keep) < 2:
        return NAN_CHATTER
    period = float(t[1] - t[0])
    w = u[keep]
    tv = float(np.sum(np.abs(np.diff(w))) / (period * w.size))
    hf_all = high_frequency(u, period, cutoff_hz)
    if hf_all is None:
        return Chatter(math.nan, math.nan, math.nan, tv)
    hf = hf_all[keep]
    lo, hi = np.percentile(hf, [1.0, 99.0])
    freq, psd = welch(hf, fs=1.0 / period, nperseg=min(hf.size, 1024))
    above = freq > cutoff_hz
    peak = float(freq[above][np.argmax(psd[above])]) if np.any(above) and np.any(psd[above] > 0) else math.nan
    return Chatter(float(hi - lo) / 2.0, peak, float(np.mean(hf * hf)), tv)


def trace_chattering(trace: Any, start: float = 0.0) -> dict[str, dict[str, Chatter]]:
    """``{axis: {"torque": Chatter (N m), "rotors": Chatter (N)}}`` of a trace (``trace[column]`` arrays)."""
    t = trace["t"]
    out = {}
    for axis in ("x", "y"):
        plus, minus = ROTOR_PAIRS[axis]
        out[axis] = {
            "torque": measure(t, trace[TORQUES[axis]], start),
            "rotors": measure(t, 0.5 * (trace[plus] - trace[minus]), start),
        }
    return out


def as_json(report: dict[str, dict[str, Chatter]]) -> dict[str, Any]:
    """For summary.json: ``{axis: {"torque": {...}, "rotors": {...}}}`` with None for NaN."""
    return {axis: {sig: c.as_dict() for sig, c in sigs.items()} for axis, sigs in report.items()}
