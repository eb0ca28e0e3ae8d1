"""The plant of ``stviz.model`` term by term, against values worked out by hand (DESIGN §2).

Mixing and rotor limits, the rigid-body derivative (thrust along body z, gravity,
drag, the gyroscopic term, torques entering J w', quaternion kinematics, motor lag),
the rotations, and the RK4 loop with its zero-order hold and linearly interpolated
disturbances. Each expected value is the equation with numbers put in, not a call
to the code under test.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from stviz.model import (
    BLOCK_ROWS,
    LANES,
    P_ARM,
    P_CLIN,
    P_CQUAD,
    P_FMAX,
    P_G,
    P_INV_IXX,
    P_INV_IYY,
    P_INV_IZZ,
    P_INV_MASS,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_MASS,
    P_TAUM,
    P_YAW,
    VehicleParams,
    attitude,
    derivative,
    euler_from_quat,
    euler_rates,
    initial_state,
    integrate,
    integrate_block,
    integrate_block_held,
    lane_state,
    mix,
    mix_into,
    mix_values,
    pack_lane,
    quat_from_euler,
    rotation_matrix,
    rotor_wrench,
)

ZERO3 = np.zeros(3)
G = 9.81

#: a unit quaternion with four different non-zero components (so that no two can be
#: swapped unseen): (w, x, y, z) = (6, 2, 4, 5)/9, 36 + 4 + 16 + 25 = 81
Q = (6 / 9, 2 / 9, 4 / 9, 5 / 9)
#: its rotation matrix, entry by entry from R(q), in 81ths:
#: R00 = 81 - 2(y^2 + z^2) = 81 - 82 = -1, R01 = 2(xy - wz) = 2(8 - 30) = -44, R02 = 2(xz + wy) = 2(10 + 24) = 68
#: R10 = 2(xy + wz) = 2(8 + 30) = 76,     R11 = 81 - 2(x^2 + z^2) = 81 - 58 = 23, R12 = 2(yz - wx) = 2(20 - 12) = 16
#: R20 = 2(xz - wy) = 2(10 - 24) = -28,   R21 = 2(yz + wx) = 2(20 + 12) = 64, R22 = 81 - 2(x^2 + y^2) = 81 - 40 = 41
R_Q = np.array([[-1.0, -44.0, 68.0], [76.0, 23.0, 16.0], [-28.0, 64.0, 41.0]]) / 81


def params(**kw: object) -> VehicleParams:
    """Round numbers for hand arithmetic: m = 1.25 (1/m = 0.8), J = diag(0.01, 0.02, 0.04),
    arm 0.2, yaw coefficient 0.01, no drag unless asked."""
    base: dict[str, object] = dict(
        mass=1.25,
        gravity=G,
        inertia=(0.01, 0.02, 0.04),
        arm_length=0.2,
        yaw_moment_coeff=0.01,
        max_rotor_thrust=8.0,
        drag_linear=0.0,
        drag_quadratic=0.0,
    )
    base.update(kw)
    return VehicleParams(**base)  # type: ignore[arg-type]


def state(
    vel=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), rotors=(0.0, 0.0, 0.0, 0.0)
) -> np.ndarray:
    """State (17,) at position (1, 2, 3) with the given parts."""
    return np.array([1.0, 2.0, 3.0, *vel, *quat, *rates, *rotors], dtype=float)


def xdot(x, p: VehicleParams, f_cmd=None, wind=ZERO3, tau=ZERO3) -> np.ndarray:
    out = np.full(17, np.nan)
    fc = x[13:17] if f_cmd is None else np.asarray(f_cmd, float)
    derivative(x, fc, np.asarray(wind, float), np.asarray(tau, float), p.as_array(), out)
    return out


# --- parameters -------------------------------------------------------------------
def test_parameter_vector_packs_each_field_and_the_reciprocals():
    p = VehicleParams(
        mass=1.25,
        gravity=9.5,
        inertia=(0.01, 0.02, 0.04),
        arm_length=0.2,
        yaw_moment_coeff=0.01,
        max_rotor_thrust=7.0,
        motor_time_constant=0.05,
        drag_linear=0.3,
        drag_quadratic=0.1,
    )
    a = p.as_array()
    assert (a[P_MASS], a[P_G], a[P_IXX], a[P_IYY], a[P_IZZ]) == (1.25, 9.5, 0.01, 0.02, 0.04)
    assert (a[P_ARM], a[P_YAW], a[P_FMAX], a[P_TAUM], a[P_CLIN], a[P_CQUAD]) == (
        0.2,
        0.01,
        7.0,
        0.05,
        0.3,
        0.1,
    )
    assert a[P_INV_MASS] == pytest.approx(0.8)  # 1 / 1.25
    assert (a[P_INV_IXX], a[P_INV_IYY], a[P_INV_IZZ]) == pytest.approx((100.0, 50.0, 25.0))


def test_hover_thrust_is_m_g():
    assert params().hover_thrust == pytest.approx(12.2625)  # 1.25 * 9.81


def test_default_vehicle_is_the_papers_mass():
    p = VehicleParams()
    assert p.mass == 1.10  # Table 3
    assert p.gravity == 9.81


# --- rotors: wrench and mixing (eq 4, plus configuration) ---------------------------
def test_rotor_wrench_is_eq4_with_the_plus_configuration_yaw_row():
    # f = (2, 3, 3.5, 1), arm 0.2, d 0.01 (no difference is 1, so l * diff and l / diff differ):
    # u = 9.5; tau_x = l (f3 - f1) = 0.2 * 1.5 = 0.3; tau_y = l (f2 - f4) = 0.2 * 2 = 0.4;
    # tau_z = d ((f1 + f3) - (f2 + f4)) = 0.01 * (5.5 - 4) = 0.015
    u, tx, ty, tz = rotor_wrench(2.0, 3.0, 3.5, 1.0, params().as_array())
    assert (u, tx, ty, tz) == pytest.approx((9.5, 0.3, 0.4, 0.015))


# thrust 10, tau = (0.09, -0.045, 0.016), arm 0.225, d 0.016:
# a = f1 + f3 = (10 + 0.016/0.016) / 2 = 5.5; b = f2 + f4 = (10 - 1) / 2 = 4.5
# tau_x / l = 0.4: f1 = (5.5 - 0.4) / 2 = 2.55, f3 = (5.5 + 0.4) / 2 = 2.95
# tau_y / l = -0.2: f2 = (4.5 - 0.2) / 2 = 2.15, f4 = (4.5 + 0.2) / 2 = 2.35
MIXED = (2.55, 2.15, 2.95, 2.35)


def test_mix_values_inverts_eq4():
    f = mix_values(10.0, 0.09, -0.045, 0.016, 0.225, 0.016, 8.0)
    assert f == pytest.approx(MIXED)


def test_mix_with_the_parameter_vector_gives_the_same_rotors():
    p = VehicleParams(arm_length=0.225, yaw_moment_coeff=0.016, max_rotor_thrust=8.0)
    assert mix(10.0, 0.09, -0.045, 0.016, p.as_array()) == pytest.approx(MIXED)
    out = np.full(4, np.nan)
    mix_into(10.0, 0.09, -0.045, 0.016, p.as_array(), out)
    assert out == pytest.approx(MIXED)


@pytest.mark.parametrize(
    "torques, rotors",
    [
        # thrust 1 (each pair 0.5), a torque of 0.9 N m over arm 0.225 = 4 N of differential:
        # the pushed rotor gets (0.5 + 4) / 2 = 2.25, the other (0.5 - 4) / 2 = -1.75 -> 0,
        # the idle pair (0.5) / 2 = 0.25 each
        ((0.9, 0.0, 0.0), (0.0, 0.25, 2.25, 0.25)),
        ((-0.9, 0.0, 0.0), (2.25, 0.25, 0.0, 0.25)),
        ((0.0, 0.9, 0.0), (0.25, 2.25, 0.25, 0.0)),
        ((0.0, -0.9, 0.0), (0.25, 0.0, 0.25, 2.25)),
        # yaw 0.048 / d 0.016 = 3: a = (1 + 3) / 2 = 2 -> f1 = f3 = 1; b = (1 - 3) / 2 = -1 -> -0.5 -> 0
        ((0.0, 0.0, 0.048), (1.0, 0.0, 1.0, 0.0)),
        ((0.0, 0.0, -0.048), (0.0, 1.0, 0.0, 1.0)),
    ],
)
def test_each_rotor_is_clipped_at_zero(torques, rotors):
    assert mix_values(1.0, *torques, 0.225, 0.016, 8.0) == pytest.approx(rotors)


def test_each_rotor_is_clipped_at_its_limit():
    assert mix_values(40.0, 0.0, 0.0, 0.0, 0.225, 0.016, 8.0) == (8.0, 8.0, 8.0, 8.0)  # 10 N each asked
    # thrust 30, tau_x 0.9: f1 = (15 - 4) / 2 = 5.5, f3 = (15 + 4) / 2 = 9.5 -> 8; f2 = f4 = 7.5
    assert mix_values(30.0, 0.9, 0.0, 0.0, 0.225, 0.016, 8.0) == pytest.approx((5.5, 7.5, 8.0, 7.5))
    # thrust 30, tau_y 0.9: f2 = 9.5 -> 8, f4 = 5.5; f1 = f3 = 7.5
    assert mix_values(30.0, 0.0, 0.9, 0.0, 0.225, 0.016, 8.0) == pytest.approx((7.5, 8.0, 7.5, 5.5))


# --- the derivative, term by term ----------------------------------------------------
def test_position_rate_is_velocity():
    out = xdot(state(vel=(1.0, -2.0, 3.0)), params())
    assert out[0:3] == pytest.approx([1.0, -2.0, 3.0])


def test_gravity_pulls_down_at_g_without_thrust():
    out = xdot(state(), params())
    assert out[3:6] == pytest.approx([0.0, 0.0, -9.81])


def test_thrust_acts_along_body_z():
    # rotors 2.5 N each: u = 10 N; body z in world = third column of R(Q) = (68, 16, 41)/81;
    # a = u/m bz - g e_z = 8 * (68, 16, 41)/81 - (0, 0, 9.81) = (544, 128, 328)/81 - (0, 0, 9.81)
    out = xdot(state(quat=Q, rotors=(2.5, 2.5, 2.5, 2.5)), params())
    assert out[3:6] == pytest.approx([544 / 81, 128 / 81, 328 / 81 - 9.81])


def test_thrust_direction_does_not_depend_on_the_quaternion_norm():
    # 2 Q = (12, 4, 8, 10)/9 is the same attitude, |2Q|^2 = 4
    out = xdot(state(quat=tuple(2 * c for c in Q), rotors=(2.5, 2.5, 2.5, 2.5)), params())
    assert out[3:6] == pytest.approx([544 / 81, 128 / 81, 328 / 81 - 9.81])


def test_thrust_is_the_sum_of_the_rotor_states_not_the_command():
    # rotors (1, 2, 3, 4) at level attitude: u = 10, a_z = 10 * 0.8 - 9.81 = -1.81,
    # whatever the command (with a motor lag the rotors have not caught up yet)
    out = xdot(state(rotors=(1.0, 2.0, 3.0, 4.0)), params(motor_time_constant=0.05), f_cmd=(8, 8, 8, 8))
    assert out[5] == pytest.approx(-1.81)


def test_drag_pulls_toward_the_wind_linear_plus_quadratic():
    # wind (3, -5, 2.5), velocity (1, 1, -0.5): air-relative (2, -6, 3), |.| = sqrt(4 + 36 + 9) = 7;
    # c = c_lin + c_quad |v_rel| = 0.5 + 0.1 * 7 = 1.2; F = 1.2 (2, -6, 3) = (2.4, -7.2, 3.6);
    # a = F / m - g e_z = 0.8 F - g e_z = (1.92, -5.76, 2.88 - 9.81)
    p = params(drag_linear=0.5, drag_quadratic=0.1)
    out = xdot(state(vel=(1.0, 1.0, -0.5)), p, wind=(3.0, -5.0, 2.5))
    assert out[3:6] == pytest.approx([1.92, -5.76, -6.93])


def test_gyroscopic_term_is_minus_omega_cross_j_omega():
    # w = (1, 2, 3), J = diag(0.01, 0.02, 0.04): J w = (0.01, 0.04, 0.12)
    # w x J w = (2*0.12 - 3*0.04, 3*0.01 - 1*0.12, 1*0.04 - 2*0.01) = (0.12, -0.09, 0.02)
    # w' = -J^-1 (w x J w) = (-0.12/0.01, 0.09/0.02, -0.02/0.04) = (-12, 4.5, -0.5)
    out = xdot(state(rates=(1.0, 2.0, 3.0)), params())
    assert out[10:13] == pytest.approx([-12.0, 4.5, -0.5])


def test_rotor_and_matched_torques_enter_j_omega_dot():
    # rotors (2, 3, 3.5, 1): tau = (0.3, 0.4, 0.015) (see the wrench test);
    # disturbance (0.02, -0.02, 0.005): w' = ((0.3 + 0.02)/0.01, (0.4 - 0.02)/0.02, (0.015 + 0.005)/0.04)
    out = xdot(state(rotors=(2.0, 3.0, 3.5, 1.0)), params(), tau=(0.02, -0.02, 0.005))
    assert out[10:13] == pytest.approx([32.0, 19.0, 0.5])


def test_quaternion_rate_is_half_q_times_omega():
    # q' = 1/2 q (x) (0, w), q = (6, 2, 4, 5)/9, w = (3, 2, 5), in 9ths:
    # w: -(x p + y q + z r) / 2 = -(6 + 8 + 25) / 2 = -39/2
    # x: (w p + y r - z q) / 2 = (18 + 20 - 10) / 2 = 14
    # y: (w q - x r + z p) / 2 = (12 - 10 + 15) / 2 = 17/2
    # z: (w r + x q - y p) / 2 = (30 + 4 - 12) / 2 = 11
    out = xdot(state(quat=Q, rates=(3.0, 2.0, 5.0)), params())
    assert out[6:10] == pytest.approx([-39 / 18, 14 / 9, 17 / 18, 11 / 9])


def test_motor_lag_is_first_order_toward_the_command():
    # tau_m = 0.05: f' = (f_cmd - f) / tau_m = ((3, 1, 4, 0.5) - (1, 2, 3, 4)) / 0.05 = (40, -20, 20, -70)
    out = xdot(state(rotors=(1.0, 2.0, 3.0, 4.0)), params(motor_time_constant=0.05), f_cmd=(3, 1, 4, 0.5))
    assert out[13:17] == pytest.approx([40.0, -20.0, 20.0, -70.0])


def test_without_motor_lag_the_rotor_states_do_not_move():
    out = xdot(state(rotors=(1.0, 2.0, 3.0, 4.0)), params(), f_cmd=(2, 2, 2, 2))
    assert np.all(out[13:17] == 0.0)


# --- rotations --------------------------------------------------------------------
def test_rotation_matrix_of_a_known_quaternion():
    assert rotation_matrix(np.array(Q)) == pytest.approx(R_Q, abs=1e-12)
    assert rotation_matrix(2.0 * np.array(Q)) == pytest.approx(R_Q, abs=1e-12)  # normalised first


# roll = pitch = yaw = pi/3, half angles pi/6: c = sqrt(3)/2, s = 1/2, so
# w = c^3 + s^3 = (3 sqrt3 + 1)/8,  x = s c^2 - c s^2 = (3 - sqrt3)/8,
# y = c s c + s c s = (3 + sqrt3)/8, z = c^2 s - s^2 c = (3 - sqrt3)/8
R3 = math.sqrt(3.0)
Q60 = ((3 * R3 + 1) / 8, (3 - R3) / 8, (3 + R3) / 8, (3 - R3) / 8)


def test_quaternion_from_zyx_euler():
    assert quat_from_euler(math.pi / 3, math.pi / 3, math.pi / 3) == pytest.approx(Q60, abs=1e-15)
    # single axes: (cos a/2, sin a/2 along the axis); a = 1: cos 0.5, sin 0.5
    c, s = math.cos(0.5), math.sin(0.5)
    assert quat_from_euler(1.0, 0.0, 0.0) == pytest.approx([c, s, 0, 0], abs=1e-15)
    assert quat_from_euler(0.0, 1.0, 0.0) == pytest.approx([c, 0, s, 0], abs=1e-15)
    assert quat_from_euler(0.0, 0.0, 1.0) == pytest.approx([c, 0, 0, s], abs=1e-15)


def test_zyx_euler_from_quaternion():
    assert euler_from_quat(*Q60) == pytest.approx((math.pi / 3,) * 3, abs=1e-12)
    # (w, x, y, z) = (6, 2, 4, 5)/9, in 81ths: roll = atan2(2(wx + yz), 81 - 2(x^2 + y^2)) = atan2(64, 41),
    # pitch = asin(2(wy - zx)/81) = asin(28/81), yaw = atan2(2(wz + xy), 81 - 2(y^2 + z^2)) = atan2(76, -1)
    assert euler_from_quat(*Q) == pytest.approx((math.atan2(64, 41), math.asin(28 / 81), math.atan2(76, -1)))


def test_euler_from_quaternion_clamps_a_rounding_past_straight_up_or_down():
    h = math.sqrt(0.5) * (1 + 1e-9)  # |2(wy - zx)| = 1 + 2e-9: asin alone would fail
    assert euler_from_quat(h, 0.0, h, 0.0)[1] == pytest.approx(math.pi / 2)
    assert euler_from_quat(h, 0.0, -h, 0.0)[1] == pytest.approx(-math.pi / 2)


def test_euler_rates_of_body_rates():
    # roll pi/6 (sin 1/2, cos sqrt3/2), pitch pi/3 (cos 1/2, tan sqrt3), (p, q, r) = (1, 2, 3):
    # k = q sin(roll) + r cos(roll) = 1 + 3 sqrt3 / 2
    # roll' = p + k tan(pitch) = 1 + sqrt3 + 4.5; pitch' = q cos(roll) - r sin(roll) = sqrt3 - 1.5;
    # yaw' = k / cos(pitch) = 2 + 3 sqrt3
    rates = euler_rates(math.pi / 6, math.pi / 3, 1.0, 2.0, 3.0)
    assert rates == pytest.approx((5.5 + R3, R3 - 1.5, 2 + 3 * R3))


def test_euler_rates_past_straight_up_use_the_negative_cosine():
    # pitch 2 pi/3: cos -1/2, tan -sqrt3; roll 0, (p, q, r) = (1, 2, 3): k = q * 0 + r * 1 = 3
    # roll' = 1 + 3 (-sqrt3); pitch' = q = 2; yaw' = 3 / (-1/2) = -6
    assert euler_rates(0.0, 2 * math.pi / 3, 1.0, 2.0, 3.0) == pytest.approx((1 - 3 * R3, 2.0, -6.0))


def test_euler_rates_guard_the_division_at_straight_up():
    # pitch = pi/2: cos pitch (6e-17) is held at 1e-6 with its sign; r = 1e-6 at roll 0:
    # yaw' = r cos(roll) / 1e-6 = 1, roll' = p + r * sin(pitch) / 1e-6 = 1
    assert euler_rates(0.0, math.pi / 2, 0.0, 0.0, 1e-6) == pytest.approx((1.0, 0.0, 1.0))
    # just past it the cosine is negative (-1e-8): held at -1e-6
    assert euler_rates(0.0, math.pi / 2 + 1e-8, 0.0, 0.0, 1e-6) == pytest.approx((-1.0, 0.0, -1.0))
    # outside the guard (cos = sin(1.5e-6) = 1.5e-6 > 1e-6) the cosine itself divides: r = 1.5e-6 gives 1
    assert euler_rates(0.0, math.pi / 2 - 1.5e-6, 0.0, 0.0, 1.5e-6) == pytest.approx((1.0, 0.0, 1.0))


def test_attitude_gives_the_angles_their_rates_and_trigonometry_from_the_quaternion():
    # Q = (6, 2, 4, 5)/9, in 81ths (see above): roll = atan2(64, 41), sin pitch = 28/81, yaw = atan2(76, -1);
    # 64^2 + 41^2 = 81^2 - 28^2 = 76^2 + 1 = 5777, so cos pitch = sqrt(5777)/81, tan roll = 64/41,
    # tan pitch = 28/sqrt(5777), cos yaw = -1/sqrt(5777), sin yaw = 76/sqrt(5777), cos roll cos pitch = 41/81
    h = math.sqrt(5777.0)
    got = attitude(*Q, 1.0, 2.0, 3.0)
    assert got[:3] == euler_from_quat(*Q)  # the angles, bit for bit
    # rates: k = q sin(roll) + r cos(roll) = (128 + 123)/h; roll' = 1 + k tan(pitch), pitch' = (82 - 192)/h,
    # yaw' = k / cos(pitch)
    k = 251.0 / h
    assert got[3:6] == pytest.approx((1 + k * 28 / h, -110.0 / h, k * 81 / h), rel=1e-14)
    assert got[6:] == pytest.approx((-1 / h, 76 / h, 64 / 41, 28 / h, 41 / 81), rel=1e-14)


def test_attitude_agrees_with_the_trigonometry_of_the_angles_everywhere():
    rng = np.random.default_rng(5)
    for q in rng.normal(size=(500, 4)):
        q /= np.linalg.norm(q)
        w = tuple(rng.normal(size=3))
        roll, pitch, yaw, *rest = attitude(*q, *w)
        assert rest[:3] == pytest.approx(euler_rates(roll, pitch, *w), rel=1e-9, abs=1e-12)
        assert rest[3:] == pytest.approx(
            (math.cos(yaw), math.sin(yaw), math.tan(roll), math.tan(pitch), math.cos(roll) * math.cos(pitch)),
            rel=1e-9,
            abs=1e-12,
        )


def test_attitude_stays_finite_straight_up_and_at_a_level_roll_of_ninety_degrees():
    h = math.sqrt(0.5)
    up = attitude(h, 0.0, h, 0.0, 0.1, 0.2, 0.3)  # pitch +90 deg: roll and yaw have no direction
    assert all(math.isfinite(v) for v in up)
    assert up[1] == pytest.approx(math.pi / 2) and up[9] == pytest.approx(1e6, rel=1e-9)  # tan held: 1/1e-6
    side = attitude(h, h, 0.0, 0.0, 0.1, 0.2, 0.3)  # roll 90 deg: cos roll (-2e-16 here) held at -1e-6
    assert all(math.isfinite(v) for v in side)
    assert side[0] == pytest.approx(math.pi / 2) and side[8] == pytest.approx(-1e6, rel=1e-6)


def test_initial_state_puts_each_part_in_its_place():
    x = initial_state((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (0.0, 0.0, 1.0), (7.0, 8.0, 9.0), 2.5)
    c, s = math.cos(0.5), math.sin(0.5)  # yaw 1 rad: (cos 1/2, 0, 0, sin 1/2)
    assert x == pytest.approx([1, 2, 3, 4, 5, 6, c, 0, 0, s, 7, 8, 9, 2.5, 2.5, 2.5, 2.5])


# --- RK4 with held command and interpolated disturbances -------------------------------
def step(
    x, p: VehicleParams, f_cmd, n: int, dt: float, wind=(ZERO3, ZERO3), tau=(ZERO3, ZERO3)
) -> np.ndarray:
    integrate(x, np.asarray(f_cmd, float), n, dt, *map(np.asarray, wind), *map(np.asarray, tau), p.as_array())
    return x


def test_torque_ramp_across_the_interval_is_integrated_exactly():
    """Isotropic J (no gyroscopic coupling): w' = tau(t)/I with tau linear from tau0 to tau1,
    so w(T) = (tau0 + tau1) T / (2 I); RK4 is exact for it.
    T = 10 * 0.01 = 0.1 s, I = 0.02: w(T) = (0.04, 0.06, 0.016) * 0.1 / 0.04 = (0.1, 0.15, 0.04)."""
    p = params(inertia=(0.02, 0.02, 0.02))
    tau0, tau1 = np.array([0.01, -0.02, 0.004]), np.array([0.03, 0.08, 0.012])
    x = step(state(), p, (0, 0, 0, 0), 10, 0.01, tau=(tau0, tau1))
    assert x[10:13] == pytest.approx([0.1, 0.15, 0.04], rel=1e-12)


def _wind_ramp_exact(w0: float, w1: float, g: float, k: float, t: float) -> tuple[float, float]:
    """v' = k (w0 + a s - v) - g, v(0) = 0, a = (w1 - w0)/t, solved by hand: with c = w0 - g/k,
    v = c (1 - e^-kt) + a (t - (1 - e^-kt)/k) and the displacement its integral."""
    a = (w1 - w0) / t
    c = w0 - g / k
    e = math.exp(-k * t)
    v = c * (1 - e) + a * (t - (1 - e) / k)
    d = c * (t - (1 - e) / k) + a * (t * t / 2 - t / k + (1 - e) / k**2)
    return v, d


def test_wind_ramp_across_the_interval_drives_velocity_and_position():
    """No thrust, linear drag c = 1.25 so k = c/m = 1 /s; wind linear from w0 to w1 over 0.5 s."""
    p = params(drag_linear=1.25)
    w0, w1 = np.array([1.0, -2.0, 0.5]), np.array([3.0, 1.0, -1.5])
    x = step(state(), p, (0, 0, 0, 0), 50, 0.01, wind=(w0, w1))
    for i, g in enumerate((0.0, 0.0, G)):
        v, d = _wind_ramp_exact(w0[i], w1[i], g, 1.0, 0.5)
        # RK4's own error here is ~h^4 |c| t / 120 ~ 4e-10 m/s (c = w0 - g/k reaches -9.3 m/s on z)
        assert x[3 + i] == pytest.approx(v, rel=1e-9, abs=1e-9)
        assert x[i] == pytest.approx((1.0, 2.0, 3.0)[i] + d, rel=1e-9, abs=1e-9)


def test_spin_at_constant_rate_turns_the_quaternion():
    """Isotropic J: w = (2, 3, 6) stays constant, |w| = 7; q(t) = (cos 7t/2, (2, 3, 6)/7 sin 7t/2).
    At t = 0.1: half angle 0.35."""
    p = params(inertia=(0.02, 0.02, 0.02))
    x = step(state(rates=(2.0, 3.0, 6.0)), p, (0, 0, 0, 0), 10, 0.01)
    c, s = math.cos(0.35), math.sin(0.35)
    # RK4's phase error: ~(h |w| / 2)^5 / 120 = 4e-10 per step
    assert x[6:10] == pytest.approx([c, 2 / 7 * s, 3 / 7 * s, 6 / 7 * s], rel=1e-7)
    assert x[10:13] == pytest.approx([2.0, 3.0, 6.0], rel=1e-12)


def test_quaternion_is_renormalised_every_step():
    # steps of 0.1 s at 7 rad/s lose ~1.3e-5 of |q| per RK4 step unless renormalised (an odd
    # number of steps, so that dividing by |q|^2 instead of |q| shows too: it alternates 1/r, 1)
    p = params(inertia=(0.02, 0.02, 0.02))
    x = step(state(rates=(2.0, 3.0, 6.0)), p, (0, 0, 0, 0), 9, 0.1)
    assert abs(np.linalg.norm(x[6:10]) - 1.0) < 1e-14


def test_torque_ramp_about_a_fixed_axis_turns_by_the_integral_of_the_rate():
    """Isotropic J, torque along n = (2, 3, 6)/7 growing linearly from 0.07 to 0.21 N m over T = 0.1 s:
    |w|(t) = (0.07 t + 0.14 t^2 / (2T)) / I about the fixed axis n, so w(T) = 0.28 T / (2 I) = 0.7 n
    and the angle turned is (0.07 T^2 / 3 + 0.21 T^2 / 6) / I = (0.07/3 + 0.035) * 0.01 / 0.02."""
    p = params(inertia=(0.02, 0.02, 0.02))
    n = np.array([2.0, 3.0, 6.0]) / 7
    x = step(state(), p, (0, 0, 0, 0), 10, 0.01, tau=(0.07 * n, 0.21 * n))
    angle = (0.07 / 3 + 0.035) * 0.01 / 0.02
    assert x[10:13] == pytest.approx(0.7 * n, rel=1e-12)
    c, s = math.cos(angle / 2), math.sin(angle / 2)
    assert x[6:10] == pytest.approx([c, *(s * n)], rel=1e-9)


def test_without_motor_lag_the_rotors_take_the_command_at_once():
    x = step(state(), params(), (1.0, 2.0, 3.0, 4.0), 1, 0.001)
    assert np.all(x[13:17] == [1.0, 2.0, 3.0, 4.0])


def test_motor_lag_approaches_the_command_exponentially():
    # f(t) = f_cmd + (f0 - f_cmd) e^(-t / tau_m); t = 0.1, tau_m = 0.05: e^-2
    p = params(motor_time_constant=0.05)
    f0, fc = np.array([0.0, 1.0, 0.0, 1.0]), np.array([2.0, 3.0, 4.0, 5.0])
    x = step(state(rotors=tuple(f0)), p, fc, 100, 0.001)
    assert x[13:17] == pytest.approx(fc + (f0 - fc) * math.exp(-2.0), rel=1e-9)


def _two_vehicles() -> tuple[Any, ...]:
    """Vehicle b's parameters, states a and b, commands a and b, b's wind and torque (start, end):
    b differs from a (the default vehicle) in every state, command, disturbance and parameter row."""
    pb = VehicleParams(
        mass=0.9,
        gravity=9.7,
        inertia=(0.011, 0.013, 0.021),
        arm_length=0.18,
        yaw_moment_coeff=0.02,
        max_rotor_thrust=6.0,
        motor_time_constant=0.0,
        drag_linear=0.2,
        drag_quadratic=0.05,
    )
    xa = state(rotors=(0.0, 1.0, 0.0, 1.0))
    xb = np.array([-4.0, 5.0, 7.0, 0.5, -0.25, 0.75, *Q, 0.2, 0.3, 0.6, 1.5, 2.5, 3.5, 0.5])
    fa, fb = np.array([2.0, 3.0, 4.0, 5.0]), np.array([3.0, 2.0, 1.0, 4.0])
    wb = (np.array([1.0, 2.0, 3.0]), np.array([2.0, -1.0, 0.5]))
    tb = (np.array([0.001, 0.002, -0.001]), np.array([-0.002, 0.001, 0.003]))
    return pb, xa, xb, fa, fb, wb, tb


def test_block_lanes_fly_independently():
    """Two vehicles that differ in every state, command, disturbance and parameter row share a
    block; each lane ends where the same vehicle flown alone ends, bit for bit (the promise of
    ``integrate_block``), over two calls that hold the same command. Lane 1 (not lane 0, so that
    a lane offset dropped or negated shows) also against its hand solution: rotor lag 0.05 s to
    (2, 3, 4, 5) from (0, 1, 0, 1), f = fc + (f0 - fc) e^(-t/0.05)."""
    pa = params(motor_time_constant=0.05)
    pb, xa, xb, fa, fb, (wb0, wb1), (tb0, tb1) = _two_vehicles()
    B = np.zeros(BLOCK_ROWS * LANES)
    pack_lane(B, 1, xa, fa, ZERO3, ZERO3, ZERO3, ZERO3, pa.as_array())
    pack_lane(B, 0, xb, fb, wb0, wb1, tb0, tb1, pb.as_array())
    integrate_block(B, 2, 50, 0.001)
    integrate_block(B, 2, 50, 0.001)
    alone_a, alone_b = xa.copy(), xb.copy()
    for _ in range(2):
        step(alone_a, pa, fa, 50, 0.001)
        step(alone_b, pb, fb, 50, 0.001, wind=(wb0, wb1), tau=(tb0, tb1))
    assert np.array_equal(np.array(lane_state(B, 1)), alone_a)
    assert np.array_equal(np.array(lane_state(B, 0)), alone_b)
    f0 = np.array([0.0, 1.0, 0.0, 1.0])
    assert alone_a[13:17] == pytest.approx(fa + (f0 - fa) * math.exp(-2.0), rel=1e-9)
    assert np.all(alone_b[13:17] == fb)  # no lag: the rotors are the command


def test_the_held_plant_steps_lag_free_lanes_to_the_same_bits():
    """``integrate_block_held`` (the kernel's plant for blocks without motor lag) leaves each lane
    where ``integrate_block`` does, bit for bit: lanes that differ in state, command, wind, torque
    disturbance and parameters (quadratic drag too), over two calls, one of them still tumbling; and
    its rotors are the command."""
    pb, xa, xb, fa, fb, (wb0, wb1), (tb0, tb1) = _two_vehicles()
    blocks = []
    for _ in range(2):
        B = np.zeros(BLOCK_ROWS * LANES)
        pack_lane(B, 0, xa, fa, ZERO3, ZERO3, ZERO3, ZERO3, params().as_array())
        pack_lane(B, 1, xb, fb, wb0, wb1, tb0, tb1, pb.as_array())
        blocks.append(B)
    for _ in range(2):
        integrate_block(blocks[0], 2, 50, 0.001)
        integrate_block_held(blocks[1], 2, 50, 0.001)
    for lane, f in ((0, fa), (1, fb)):
        held, full = np.array(lane_state(blocks[1], lane)), np.array(lane_state(blocks[0], lane))
        assert held.tobytes() == full.tobytes()
        assert np.all(held[13:17] == f)
    assert not np.allclose(np.array(lane_state(blocks[1], 1))[:13], xb[:13])  # it did fly


def test_initial_state_defaults_to_rest_level_and_rotors_off():
    x = initial_state((1.0, 2.0, 3.0))
    assert np.all(x == [1, 2, 3, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
