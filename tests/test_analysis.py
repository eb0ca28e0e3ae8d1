"""Hurwitz check, the super-twisting gain condition, metrics on known signals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.analysis import axis_metrics, gain_condition, hurwitz


def test_hurwitz_table_gains_are_stable_and_roots_solve_the_cubic():
    for k in ((0.9, 1.5, 1.5), (0.7, 1.5, 1.6), (3.5, 4.5, 4.6), (3.1, 4.3, 4.5)):
        rep = hurwitz(*k)
        assert rep.stable, rep.describe()
        assert rep.slowest < 0
        for r in rep.roots:
            assert abs(r**3 + k[2] * r**2 + k[1] * r + k[0]) < 1e-9


@pytest.mark.parametrize("k", [(1.0, 0.5, 1.0), (-1.0, 2.0, 2.0), (1.0, 2.0, -0.5), (2.0, 1.0, 2.0)])
def test_non_hurwitz_is_reported_with_a_root_in_the_right_half_plane(k):
    rep = hurwitz(*k)
    assert not rep.stable and rep.reason
    assert rep.slowest >= -1e-12


def test_gain_condition_matches_published_formula():
    c = gain_condition(15.37, 12.75, 0.0, 3.0)
    assert c.g2_min == pytest.approx(3 * 3.0 + 2 * 9.0 / 15.37**2)
    assert c.holds
    c = gain_condition(3.0, 4.0, 2.0, 1.0)
    assert not c.holds and c.g1_min == 4.0 and math.isinf(c.g2_min)
    c = gain_condition(10.0, 100.0, 1.0, 2.0)
    expect = 10 * (5 * 1 * 10 + 6 * 2 + 4 * (1 + 0.2) ** 2) / (2 * (10 - 2))
    assert c.g2_min == pytest.approx(expect)


def test_metrics_on_a_known_signal():
    t = np.arange(0, 10, 0.01)
    e = np.where(t < 4.0, 1.0, 0.01)
    u = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # switches every sample: TV = 2 per sample
    m = axis_metrics(t, e, u, band=0.05)
    assert m.max_abs == 1.0 and m.final_abs == pytest.approx(0.01)
    assert m.settling_time == pytest.approx(4.0)
    assert m.iae == pytest.approx(4.0 + 0.06, rel=1e-6)
    assert m.rmse == pytest.approx(math.sqrt((400 + 600 * 1e-4) / 1000))
    assert m.effort == pytest.approx(10.0)
    assert m.chattering == pytest.approx(2 * 999 / 10.0)
    late = axis_metrics(t, e, u, band=0.05, start=5.0)
    assert late.max_abs == pytest.approx(0.01) and late.settling_time == pytest.approx(5.0)
    never = axis_metrics(t, np.ones_like(t), u, band=0.05)
    assert never.settling_time is None
