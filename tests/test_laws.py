"""Each control law of ``stviz.control.laws`` against values worked out by hand (DESIGN §4).

Every expected number below is written as the equation with the inputs put in, and
the arithmetic in a comment; none comes from calling the code under test. Inputs are
chosen so that every term is non-zero and distinct, so that a flipped sign, a dropped
term or a swapped operator changes the result.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.control.laws import (
    SIGMA_X,
    SIGMA_Y,
    altitude_thrust,
    axis_errors,
    equivalent_term,
    first_order_smc,
    pd_axis,
    sgn,
    sliding_variable,
    super_twisting,
    wrap_angle,
    yaw_torque,
)
from stviz.model import VehicleParams, attitude, derivative, initial_state, quat_from_euler

G = 9.81


# --- sign ----------------------------------------------------------------------
def test_sgn_is_plus_one_minus_one_and_zero_at_zero():
    assert sgn(3.0) == 1.0
    assert sgn(0.5) == 1.0  # below 1: a threshold of 1 instead of 0 would say 0
    assert sgn(-0.5) == -1.0
    assert sgn(-3.0) == -1.0
    assert sgn(0.0) == 0.0  # sign(0) = 0, so s = 0 asks for no switching


# --- errors e1..e4 (eq 26/49, consistent form) -----------------------------------
# Common inputs: pos 3, r 1; vel 0.5, r' 2; tan(angle) = 0.5 so sec^2 = 1 + 0.25 = 1.25;
# angle rate 0.2; r'' 0.4; r''' 0.1.
ANGLE = math.atan(0.5)


def _errors(sigma: float) -> tuple[float, float, float, float]:
    return axis_errors(sigma, G, 3.0, 0.5, math.tan(ANGLE), 0.2, 1.0, 2.0, 0.4, 0.1)


def test_e1_is_position_error():
    assert _errors(SIGMA_X)[0] == pytest.approx(2.0)  # 3 - 1


def test_e2_is_velocity_error():
    assert _errors(SIGMA_X)[1] == pytest.approx(-1.5)  # 0.5 - 2


def test_e3_is_acceleration_error():
    # e3 = sigma g tan(a) - r'' = 9.81 * 0.5 - 0.4 = 4.905 - 0.4
    assert _errors(SIGMA_X)[2] == pytest.approx(4.505)


def test_e4_is_jerk_error_with_sec_squared():
    # e4 = sigma g a' sec^2(a) - r''' = 9.81 * 0.2 * 1.25 - 0.1 = 2.4525 - 0.1
    assert _errors(SIGMA_X)[3] == pytest.approx(2.3525)


def test_y_axis_sign_flips_the_attitude_terms_only():
    e1, e2, e3, e4 = _errors(SIGMA_Y)
    assert (e1, e2) == (pytest.approx(2.0), pytest.approx(-1.5))
    assert e3 == pytest.approx(-5.305)  # -4.905 - 0.4
    assert e4 == pytest.approx(-2.5525)  # -2.4525 - 0.1


def test_axis_signs_are_plus_for_x_with_pitch_and_minus_for_y_with_roll():
    assert SIGMA_X == 1.0
    assert SIGMA_Y == -1.0


@pytest.mark.parametrize("axis", ["x", "y"])
def test_axis_sign_matches_the_plant(axis):
    """At a tilt a with the vertical balanced (u = m g / cos a), the plant's horizontal
    acceleration is sigma g tan a: body z in world is (sin a, 0, cos a) for pitch,
    (0, -sin a, cos a) for roll. With sin a = 0.6, cos a = 0.8: tan a = 0.75."""
    p = VehicleParams(drag_linear=0.0)
    a = math.atan2(0.6, 0.8)
    euler = (0.0, a, 0.0) if axis == "x" else (a, 0.0, 0.0)
    u = p.mass * G / 0.8
    x = initial_state((0.0, 0.0, 5.0), euler=euler, rotor_thrust=u / 4)
    out = np.empty(17)
    derivative(x, np.full(4, u / 4), np.zeros(3), np.zeros(3), p.as_array(), out)
    sigma, acc = (SIGMA_X, out[3]) if axis == "x" else (SIGMA_Y, out[4])
    assert acc == pytest.approx(sigma * G * 0.75)  # 9.81 * 0.75 = 7.3575, with the axis's sign
    assert out[5] == pytest.approx(0.0, abs=1e-12)


# --- surface and equivalent term (eq 30, 31/33) --------------------------------
def test_sliding_variable_is_k1_e1_plus_k2_e2_plus_k3_e3_plus_e4():
    # k = (2, 3, 5), e = (7, 11, 13, 17): 14 + 33 + 65 + 17
    assert sliding_variable(7.0, 11.0, 13.0, 17.0, 2.0, 3.0, 5.0) == pytest.approx(129.0)


def test_equivalent_term_is_k1_e2_plus_k2_e3_plus_k3_e4():
    # k = (2, 3, 5), (e2, e3, e4) = (11, 13, 17): 22 + 39 + 85
    assert equivalent_term(11.0, 13.0, 17.0, 2.0, 3.0, 5.0) == pytest.approx(146.0)


# --- super-twisting (eq 34) -------------------------------------------------------
def test_super_twisting_positive_s_pushes_down_and_integrates_sign():
    # s = 4, g1 = 3, g2 = 5, w = 0.7, T = 0.01
    # nu = -g1 |s|^(1/2) sign(s) + w = -3 * 2 * 1 + 0.7 = -5.3
    # w' = w - g2 sign(s) T = 0.7 - 5 * 1 * 0.01 = 0.65
    nu, w = super_twisting(4.0, 3.0, 5.0, 0.7, 0.01)
    assert nu == pytest.approx(-5.3)
    assert w == pytest.approx(0.65)


def test_super_twisting_negative_s_pushes_up():
    # s = -9: nu = -3 * 3 * (-1) + 0.7 = 9.7; w' = 0.7 - 5 * (-1) * 0.01 = 0.75
    nu, w = super_twisting(-9.0, 3.0, 5.0, 0.7, 0.01)
    assert nu == pytest.approx(9.7)
    assert w == pytest.approx(0.75)


def test_super_twisting_on_the_surface_is_the_integral_alone():
    nu, w = super_twisting(0.0, 3.0, 5.0, 0.7, 0.01)
    assert nu == pytest.approx(0.7)  # sqrt(0) sign(0) = 0
    assert w == pytest.approx(0.7)  # sign(0) = 0: nothing to integrate


# --- first-order sliding mode ----------------------------------------------------
def test_first_order_smc_with_sign_is_minus_k_sign_s():
    assert first_order_smc(-0.3, 2.0, 0.0) == pytest.approx(2.0)  # -2 * (-1); eps = 0 is "sign"
    assert first_order_smc(0.3, 2.0, -1.0) == pytest.approx(-2.0)  # eps < 0 is "sign" too
    assert first_order_smc(0.0, 2.0, 0.0) == 0.0


def test_first_order_smc_with_tanh_is_minus_k_tanh_s_over_eps():
    # s / eps = 0.6 / 0.3 = 2; tanh 2 = (e^4 - 1) / (e^4 + 1) = 0.96403; -2 * 0.96403
    tanh2 = (math.e**4 - 1) / (math.e**4 + 1)
    assert first_order_smc(0.6, 2.0, 0.3) == pytest.approx(-2.0 * tanh2)
    assert first_order_smc(-0.6, 2.0, 0.3) == pytest.approx(2.0 * tanh2)


# --- altitude (eq 11-12) ----------------------------------------------------------
# m = 1.1, z = 1.5, z' = 0.4, z_d = 2, kp = 3, kd = 2:
# c1 = -kd z' - kp (z - z_d) = -0.8 + 1.5 = 0.7;  m (c1 + g) = 1.1 * 10.51 = 11.561
def test_altitude_thrust_hover_is_m_g():
    assert altitude_thrust(1.1, G, 2.0, 0.0, 2.0, 3.0, 2.0, 1.0) == pytest.approx(1.1 * 9.81)


def test_altitude_thrust_is_m_c1_plus_g_level():
    assert altitude_thrust(1.1, G, 1.5, 0.4, 2.0, 3.0, 2.0, 1.0) == pytest.approx(11.561)


def test_altitude_thrust_divides_by_cos_roll_cos_pitch():
    assert altitude_thrust(1.1, G, 1.5, 0.4, 2.0, 3.0, 2.0, 0.72) == pytest.approx(11.561 / 0.72)
    # what the controllers pass is attitude()'s cos roll cos pitch, whichever way the tilt goes
    roll, pitch = math.acos(0.9), math.acos(0.8)  # cos roll cos pitch = 0.72
    for sr, sp in ((1, 1), (-1, -1), (1, -1)):
        cos_tilt = attitude(*quat_from_euler(sr * roll, sp * pitch, 0.3), 0.0, 0.0, 0.0)[10]
        assert cos_tilt == pytest.approx(0.72, abs=1e-15)
        u = altitude_thrust(1.1, G, 1.5, 0.4, 2.0, 3.0, 2.0, cos_tilt)
        assert u == pytest.approx(11.561 / 0.72)  # 16.0569...


def test_altitude_tilt_guard_holds_the_divisor_at_one_half():
    # roll = pitch = 1.2 rad: cos^2(1.2) = 0.131 < 0.5, held at 0.5: 11.561 / 0.5
    assert altitude_thrust(1.1, G, 1.5, 0.4, 2.0, 3.0, 2.0, math.cos(1.2) ** 2) == pytest.approx(23.122)
    # upside down, cos roll cos pitch = -1: still held at +0.5, never a negative divisor
    assert altitude_thrust(1.1, G, 1.5, 0.4, 2.0, 3.0, 2.0, -1.0) == pytest.approx(23.122)


def test_altitude_thrust_is_never_negative():
    # z = 10 above z_d = 2: c1 = -3 * 8 = -24, c1 + g < 0: the rotors cannot pull down
    assert altitude_thrust(1.1, G, 10.0, 0.0, 2.0, 3.0, 2.0, 1.0) == 0.0


# --- yaw (eq 14) ------------------------------------------------------------------
def test_wrap_angle_keeps_small_angles():
    assert wrap_angle(0.3) == pytest.approx(0.3)
    assert wrap_angle(-2.0) == pytest.approx(-2.0)


def test_wrap_angle_takes_the_short_way_round():
    assert wrap_angle(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)  # 270 deg = -90 deg
    assert wrap_angle(-1.5 * math.pi) == pytest.approx(0.5 * math.pi)
    assert wrap_angle(2 * math.pi + 0.3) == pytest.approx(0.3)
    assert wrap_angle(math.pi) == pytest.approx(math.pi)  # the upper end is pi
    assert abs(wrap_angle(-math.pi)) == pytest.approx(math.pi)


def test_wrap_angle_is_exact_inside_and_whole_turns_off_outside():
    """Inside (-pi, pi] the angle itself, to the bit; outside, the same angle less whole turns
    (to rounding of the turns taken off), never outside (-pi, pi]: both ends and odd multiples of pi."""
    rng = np.random.default_rng(7)
    for a in rng.uniform(-math.pi, math.pi, 1000):
        assert wrap_angle(float(a)) == a
    for a in [*rng.uniform(-60.0, 60.0, 5000), 3 * math.pi, -3 * math.pi, 5 * math.pi, -math.pi, 1e5]:
        w = wrap_angle(float(a))
        assert -math.pi < w <= math.pi, a
        turns = (a - w) / (2 * math.pi)
        assert abs(turns - round(turns)) < 1e-9, a
    assert wrap_angle(-math.pi) == wrap_angle(3 * math.pi) == wrap_angle(-3 * math.pi) == math.pi


def test_yaw_torque_is_minus_a1_rate_minus_a2_error():
    # a1 = 0.5, a2 = 2, psi = 0.3, psi' = 0.4, psi_d = 0.1: -0.5 * 0.4 - 2 * 0.2 = -0.2 - 0.4
    assert yaw_torque(0.5, 2.0, 0.3, 0.4, 0.1) == pytest.approx(-0.6)


def test_yaw_error_is_wrapped_the_short_way_round():
    # psi = 3, psi_d = -3: the raw error 6 rad is 6 - 2 pi = -0.28319 rad the short way;
    # tau = -a2 (6 - 2 pi) = 2 (2 pi - 6) = +0.56637 (unwrapped it would be -12)
    assert yaw_torque(0.5, 2.0, 3.0, 0.0, -3.0) == pytest.approx(2.0 * (2 * math.pi - 6.0))
    # and the same heading reached from the other side: psi = -3, psi_d = 3 -> -0.56637
    assert yaw_torque(0.5, 2.0, -3.0, 0.0, 3.0) == pytest.approx(-2.0 * (2 * math.pi - 6.0))


# --- cascade PD -------------------------------------------------------------------
# g = 8 (any positive g; 8 keeps the ratio simple), I = 0.02, r'' = 1, e1 = -0.4, e2 = -0.2,
# kp = 1.5, kd = 2: a = r'' - kp e1 - kd e2 = 1 + 0.6 + 0.4 = 2; a / g = 0.25;
# attitude: angle 0.1, rate 0.3, att_kp = 40, att_kd = 8.
def _pd(sigma: float, e1: float = -0.4, max_tilt: float = 0.5) -> float:
    return pd_axis(sigma, 8.0, 0.02, e1, -0.2, 1.0, 0.1, 0.3, 1.5, 2.0, 40.0, 8.0, max_tilt)


def test_pd_tilts_by_atan_of_the_demanded_acceleration():
    # tilt = atan(2 / 8) = 0.244979; tau = I (40 (tilt - 0.1) - 8 * 0.3) = 0.02 (5.79915 - 2.4)
    tilt = math.atan(0.25)
    assert _pd(SIGMA_X) == pytest.approx(0.02 * (40.0 * (tilt - 0.1) - 2.4))  # 0.067983


def test_pd_y_axis_tilts_the_other_way():
    # sigma = -1: tilt = atan(2 / -8) = -0.244979; 0.02 (40 (-0.244979 - 0.1) - 2.4) = -0.323983
    tilt = -math.atan(0.25)
    assert _pd(SIGMA_Y) == pytest.approx(0.02 * (40.0 * (tilt - 0.1) - 2.4))


def test_pd_tilt_is_limited_to_max_tilt_both_ways():
    # e1 = -10: a = 1 + 15 + 0.4 = 16.4, atan(16.4 / 8) = 1.117 rad > 0.5: held at +-0.5
    assert _pd(SIGMA_X, e1=-10.0) == pytest.approx(0.02 * (40.0 * (0.5 - 0.1) - 2.4))  # 0.272
    assert _pd(SIGMA_Y, e1=-10.0) == pytest.approx(0.02 * (40.0 * (-0.5 - 0.1) - 2.4))  # -0.528
