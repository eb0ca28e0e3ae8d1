"""Chattering as amplitude, frequency and power of the high-frequency part (issue 11)."""

from __future__ import annotations

import numpy as np
import pytest

from stviz.accuracy import at_period
from stviz.chattering import measure, trace_chattering
from stviz.kernel import run_preset


def test_a_square_ripple_on_a_slow_swing_is_measured_by_its_own_numbers() -> None:
    t = np.arange(0.0, 40.0, 0.01)
    ripple = 0.02 * np.sign(np.sin(2 * np.pi * 10.0 * t + 0.1))  # +-0.02, 10 Hz
    c = measure(t, 0.5 * np.sin(0.2 * t) + ripple, start=20.0)
    assert c.amplitude == pytest.approx(0.02, rel=0.1)
    assert c.frequency_hz == pytest.approx(10.0, abs=0.2)
    assert c.power == pytest.approx(0.02**2, rel=0.15)
    # total variation: 20 switches of 0.04 a second, plus the slow swing's ~0.06/s
    assert c.total_variation == pytest.approx(20 * 0.04, rel=0.15)


def test_a_slow_signal_has_no_chattering() -> None:
    t = np.arange(0.0, 40.0, 0.01)
    c = measure(t, 0.5 * np.sin(0.2 * t), start=20.0)
    assert c.amplitude < 1e-4 and c.power < 1e-8


def test_sampling_too_slow_to_resolve_the_cutoff_gives_none() -> None:
    t = np.arange(0.0, 40.0, 0.5)  # 2 Hz sampling: nothing above 2 Hz to see
    c = measure(t, np.sin(t), start=0.0)
    assert np.isnan(c.amplitude) and np.isfinite(c.total_variation)
    assert c.as_dict()["amplitude"] is None


def _chatter(preset, controller: str, period: float):
    return trace_chattering(run_preset(at_period(preset, period), controller), 20.0)


@pytest.mark.slow
def test_super_twisting_amplitude_falls_with_the_period_while_total_variation_stays(paper_sim) -> None:
    slow, fast = _chatter(paper_sim, "super-twisting", 0.02), _chatter(paper_sim, "super-twisting", 0.0025)
    for axis in ("x", "y"):
        for signal in ("torque", "rotors"):
            a, b = slow[axis][signal], fast[axis][signal]
            assert b.amplitude < a.amplitude / 5, (axis, signal, a, b)  # measured ~7.8x
            assert b.power < a.power / 25
            assert 0.7 < b.total_variation / a.total_variation < 1.3, (axis, signal, a, b)


@pytest.mark.slow
def test_sign_chatters_more_than_tanh_and_super_twisting(paper_sim) -> None:
    sign, tanh, st = (_chatter(paper_sim, c, 0.01) for c in ("smc-sign", "smc-tanh", "super-twisting"))
    for axis in ("x", "y"):
        for signal in ("torque", "rotors"):
            s, others = sign[axis][signal], (tanh[axis][signal], st[axis][signal])
            for o in others:
                assert s.amplitude > 10 * o.amplitude, (axis, signal, s, o)
                assert s.power > 100 * o.power
