"""Hurwitz check, gain condition and metrics against values worked out by hand (DESIGN §6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.analysis import axis_metrics, gain_condition, hurwitz, settle_band


# --- Hurwitz: p^3 + k3 p^2 + k2 p + k1 ---------------------------------------------
def test_hurwitz_roots_of_a_known_cubic():
    # (p + 1)(p + 2)(p + 3) = p^3 + 6 p^2 + 11 p + 6: k1 = 6, k2 = 11, k3 = 6
    rep = hurwitz(6.0, 11.0, 6.0)
    assert rep.stable and rep.reason == ""
    assert [r.real for r in rep.roots] == pytest.approx([-3.0, -2.0, -1.0])  # sorted by real part
    assert [r.imag for r in rep.roots] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert rep.slowest == pytest.approx(-1.0)  # the largest real part
    assert rep.describe() == "Hurwitz; roots -3, -2, -1; slowest decays as exp(-1 t)"


def test_hurwitz_complex_roots():
    # (p + 3)(p^2 + 2p + 5) = p^3 + 5 p^2 + 11 p + 15: roots -3, -1 -+ 2j
    rep = hurwitz(15.0, 11.0, 5.0)
    assert rep.stable
    assert rep.roots == pytest.approx((-3.0, -1.0 - 2.0j, -1.0 + 2.0j))
    assert rep.slowest == pytest.approx(-1.0)
    assert rep.describe() == "Hurwitz; roots -3, -1-2j, -1+2j; slowest decays as exp(-1 t)"


def test_hurwitz_boundary_k2_k3_equal_k1_is_not_stable():
    # (p^2 + 4)(p + 2) = p^3 + 2 p^2 + 4 p + 8: k2 k3 = 8 = k1, roots -2 and +-2j on the axis
    rep = hurwitz(8.0, 4.0, 2.0)
    assert not rep.stable
    assert rep.reason == "k2*k3 must exceed k1"
    assert rep.slowest == pytest.approx(0.0, abs=1e-9)
    assert rep.describe().startswith("NOT Hurwitz (k2*k3 must exceed k1); roots ")


def test_hurwitz_needs_k1_positive():
    # k1 = 0: p (p^2 + p + 1), a root at 0
    rep = hurwitz(0.0, 1.0, 1.0)
    assert not rep.stable and rep.reason == "k1 must be > 0"
    assert rep.slowest == pytest.approx(0.0, abs=1e-12)


def test_hurwitz_needs_k3_positive():
    # k3 = 0 with k1 = 1: p^3 + p + 1 fails both k3 > 0 and k2 k3 = 0 > 1
    rep = hurwitz(1.0, 1.0, 0.0)
    assert not rep.stable
    assert rep.reason == "k3 must be > 0; k2*k3 must exceed k1"
    # k3 < 0 and k2 < 0 with k2 k3 > k1 > 0: only k3's rule fails
    assert hurwitz(1.0, -2.0, -1.0).reason == "k3 must be > 0"


# --- Moreno & Osorio's sufficient condition (eq 39, published form) -------------------
# g1 = 4, l1 = 1, l2 = 2: g1_min = 2 l1 = 2; l2 / g1 = 0.5, (l1 + l2/g1)^2 = 2.25;
# g2_min = g1 (5 l1 g1 + 6 l2 + 4 * 2.25) / (2 (g1 - 2 l1)) = 4 (20 + 12 + 9) / (2 * 2) = 41
def test_gain_condition_thresholds_are_moreno_osorio():
    c = gain_condition(4.0, 41.5, 1.0, 2.0)
    assert c.g1_min == 2.0
    assert c.g2_min == pytest.approx(41.0)
    assert c.holds
    assert (c.g1, c.g2, c.l1, c.l2) == (4.0, 41.5, 1.0, 2.0)
    assert c.describe() == "holds: g1=4 (> 2), g2=41.5 (> 41), assuming l1=1, l2=2"


def test_gain_condition_is_strict_in_g2():
    assert not gain_condition(4.0, 41.0, 1.0, 2.0).holds  # g2 = g2_min exactly
    c = gain_condition(4.0, 40.9, 1.0, 2.0)
    assert not c.holds
    assert c.describe().startswith("FAILS: g1=4 (> 2), g2=40.9 (> 41)")


def test_gain_condition_with_no_state_dependent_part():
    # l1 = 0: g2_min = g1 (6 l2 + 4 l2^2 / g1^2) / (2 g1) = 3 l2 + 2 l2^2 / g1^2
    # g1 = 2, l2 = 3: 9 + 2 * 9 / 4 = 13.5
    c = gain_condition(2.0, 14.0, 0.0, 3.0)
    assert c.g1_min == 0.0 and c.g2_min == pytest.approx(13.5) and c.holds


def test_gain_condition_small_g1_without_a_state_dependent_part():
    # l1 = 0, g1 = 0.5, l2 = 1: g2_min = 3 l2 + 2 l2^2 / g1^2 = 3 + 2 / 0.25 = 11
    c = gain_condition(0.5, 11.5, 0.0, 1.0)
    assert c.g2_min == pytest.approx(11.0) and c.holds


def test_gain_condition_with_only_a_state_dependent_part():
    # l2 = 0, l1 = 0.05, g1 = 0.2: g1_min = 0.1;
    # g2_min = 0.2 (5 * 0.05 * 0.2 + 0 + 4 * 0.05^2) / (2 (0.2 - 0.1)) = 0.2 * 0.06 / 0.2 = 0.06,
    # so g2 = 0.08 is enough although it is below g1_min: g2 is held to g2_min only
    c = gain_condition(0.2, 0.08, 0.05, 0.0)
    assert c.g1_min == pytest.approx(0.1) and c.g2_min == pytest.approx(0.06)
    assert c.holds


def test_gain_condition_reports_the_g2_threshold_even_for_g2_zero():
    c = gain_condition(4.0, 0.0, 1.0, 2.0)  # no integral term: fails, and says what g2 it needs
    assert not c.holds and c.g2_min == pytest.approx(41.0)


def test_gain_condition_needs_g1_above_twice_l1():
    c = gain_condition(2.0, 1e9, 1.0, 2.0)  # g1 = 2 l1 exactly: no g2 is enough
    assert not c.holds and c.g1_min == 2.0 and math.isinf(c.g2_min)
    c = gain_condition(0.0, 1e9, 0.0, 1.0)  # g1 = 0 (l2/g1 undefined): no g2 is enough
    assert not c.holds and math.isinf(c.g2_min)
    c = gain_condition(0.0, 1e9, -1.0, 1.0)  # even when a (meaningless) negative l1 puts g1_min below 0
    assert not c.holds and math.isinf(c.g2_min)


# --- metrics on a tiny series ----------------------------------------------------------
# t = 0, 0.1, 0.2, 0.3 (dt = 0.1, span n dt = 0.4); e = 0.3, -0.2, 0.04, -0.01; tau = 1, -1, 2, 2
T4 = np.array([0.0, 0.1, 0.2, 0.3])
E4 = np.array([0.3, -0.2, 0.04, -0.01])
U4 = np.array([1.0, -1.0, 2.0, 2.0])


def test_metrics_of_a_four_sample_series():
    m = axis_metrics(T4, E4, U4, band=0.05)
    # sum e^2 = 0.09 + 0.04 + 0.0016 + 0.0001 = 0.1317
    assert m.rmse == pytest.approx(math.sqrt(0.1317 / 4))
    assert m.iae == pytest.approx((0.3 + 0.2 + 0.04 + 0.01) * 0.1)  # 0.055
    assert m.ise == pytest.approx(0.1317 * 0.1)
    assert m.max_abs == pytest.approx(0.3)
    assert m.final_abs == pytest.approx(0.01)
    assert m.settling_time == pytest.approx(0.2)  # last |e| > 0.05 is at t = 0.1
    assert m.effort == pytest.approx((1 + 1 + 4 + 4) * 0.1)  # 1.0
    assert m.chattering == pytest.approx((2 + 3 + 0) / 0.4)  # total variation / span = 12.5


def test_metrics_from_a_start_time():
    m = axis_metrics(T4, E4, U4, band=0.05, start=0.1)
    # kept: t = 0.1, 0.2, 0.3; e = -0.2, 0.04, -0.01; tau = -1, 2, 2; span 0.3
    assert m.rmse == pytest.approx(math.sqrt((0.04 + 0.0016 + 0.0001) / 3))
    assert m.iae == pytest.approx(0.25 * 0.1)
    assert m.max_abs == pytest.approx(0.2)
    assert m.settling_time == pytest.approx(0.2)
    assert m.effort == pytest.approx(9 * 0.1)
    assert m.chattering == pytest.approx(3 / 0.3)


def test_a_sample_a_rounding_error_before_start_still_counts():
    t = np.array([0.0, 0.1, 0.3 - 0.1, 0.3])  # 0.3 - 0.1 = 0.19999999999999998
    m = axis_metrics(t, E4, U4, band=0.05, start=0.2)
    assert m.iae == pytest.approx((0.04 + 0.01) * 0.1)  # both last samples, not only one
    assert m.max_abs == pytest.approx(0.04)


def test_settling_band_edge_counts_as_inside():
    e = np.array([0.3, 0.05, -0.05, 0.0])  # |e| = band is inside
    assert axis_metrics(T4, e, U4, band=0.05).settling_time == pytest.approx(0.1)


def test_settling_is_the_start_when_always_inside_and_none_when_it_ends_outside():
    assert axis_metrics(T4, np.full(4, 0.01), U4, band=0.05, start=0.1).settling_time == pytest.approx(0.1)
    assert axis_metrics(T4, np.array([0.0, 0.0, 0.0, 0.06]), U4, band=0.05).settling_time is None
    assert (
        axis_metrics(T4, np.array([0.3, 0.0, 0.0, 0.06]), U4, band=0.05).settling_time is None
    )  # out, in, out


def test_metrics_of_one_sample_and_of_none():
    one = axis_metrics(T4, E4, U4, band=0.05, start=0.3)
    assert one.rmse == pytest.approx(0.01) and one.max_abs == pytest.approx(0.01)
    assert one.iae == 0.0 and one.effort == 0.0 and one.chattering == 0.0  # no period, no variation
    none = axis_metrics(T4, E4, U4, band=0.05, start=1.0)
    assert none.settling_time is None
    assert all(v is None for v in none.as_dict().values())


def test_max_angle_is_the_largest_tilt_in_the_window_in_degrees():
    a = np.array([0.1, -0.5, 0.2, -0.3])  # rad
    assert axis_metrics(T4, E4, U4, band=0.05, angle=a).max_angle_deg == pytest.approx(0.5 * 180 / math.pi)
    assert axis_metrics(T4, E4, U4, band=0.05, start=0.2, angle=a).max_angle_deg == pytest.approx(
        0.3 * 180 / math.pi
    )
    assert math.isnan(axis_metrics(T4, E4, U4, band=0.05).max_angle_deg)  # no angle given


def test_metrics_as_dict_names_every_metric():
    d = axis_metrics(T4, E4, U4, band=0.05).as_dict()
    names = [
        "rmse",
        "iae",
        "ise",
        "max_abs",
        "final_abs",
        "settling_time",
        "effort",
        "chattering",
        "max_angle_deg",
    ]
    assert list(d) == names
    assert d["effort"] == pytest.approx(1.0) and d["settling_time"] == pytest.approx(0.2)
    assert d["max_angle_deg"] is None  # NaN (no angle given) is reported as null


def test_settle_band_is_two_percent_of_the_path_at_least_5_cm():
    assert settle_band(10.0) == pytest.approx(0.2)  # 2 % of 10 m
    assert settle_band(-10.0) == pytest.approx(0.2)  # a path run backwards is as long
    assert settle_band(1.0) == 0.05  # 2 cm < 5 cm
    assert settle_band(0.0) == 0.05
