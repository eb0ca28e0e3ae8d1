"""Physics of the plant: equilibria, free fall, torques, rotations, integrator order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.model import (
    VehicleParams,
    derivative,
    euler_from_quat,
    euler_rates,
    initial_state,
    integrate,
    mix,
    quat_from_euler,
    rotation_matrix,
    rotor_wrench,
)

ZERO3 = np.zeros(3)


def step(x, f, n, dt, params, wind=ZERO3, tau=ZERO3):
    integrate(x, np.asarray(f, float), n, dt, wind, wind, tau, tau, params.as_array())
    return x


def test_hover_equilibrium_holds_still():
    p = VehicleParams()
    x = initial_state((1.0, -2.0, 3.0))
    f = [p.hover_thrust / 4] * 4
    step(x, f, 20_000, 1e-3, p)  # 20 s
    assert np.max(np.abs(x[0:3] - (1.0, -2.0, 3.0))) < 1e-9
    assert np.max(np.abs(x[3:6])) < 1e-9
    assert np.max(np.abs(x[10:13])) < 1e-12


def test_free_fall_follows_half_g_t_squared():
    p = VehicleParams(drag_linear=0.0)
    x = initial_state((0.0, 0.0, 100.0), velocity=(1.0, 0.0, 0.0))
    step(x, [0, 0, 0, 0], 2000, 1e-3, p)  # 2 s, rotors off
    assert x[2] == pytest.approx(100.0 - 0.5 * p.gravity * 4.0, abs=1e-9)
    assert x[5] == pytest.approx(-p.gravity * 2.0, abs=1e-9)
    assert x[0] == pytest.approx(2.0, abs=1e-9)  # horizontal velocity unchanged


def test_pure_roll_torque_rolls_right_way():
    p = VehicleParams()
    d = 0.2
    hover = p.hover_thrust / 4
    f = [hover - d, hover, hover + d, hover]  # f3 > f1: tau_phi = l (f3 - f1) > 0
    _u, tx, ty, tz = rotor_wrench(*f, p.as_array())
    assert (tx, ty, tz) == (pytest.approx(p.arm_length * 2 * d), 0.0, 0.0)
    x = initial_state((0.0, 0.0, 10.0))
    t = 0.2
    step(x, f, 200, 1e-3, p)
    roll, pitch, yaw = euler_from_quat(*x[6:10])
    alpha = tx / p.inertia[0]
    assert x[10] == pytest.approx(alpha * t, rel=1e-9)  # p = alpha t, no other rate
    assert abs(x[11]) < 1e-12 and abs(x[12]) < 1e-12
    assert roll == pytest.approx(0.5 * alpha * t * t, rel=1e-6)
    assert abs(pitch) < 1e-12 and abs(yaw) < 1e-12
    assert x[4] < 0  # FLU: positive roll tilts thrust to -y


def test_yaw_row_is_plus_configuration_and_does_not_couple():
    p = VehicleParams()
    _u, tx, ty, tz = rotor_wrench(3.0, 2.0, 3.0, 2.0, p.as_array())
    assert tx == 0.0 and ty == 0.0
    assert tz == pytest.approx(p.yaw_moment_coeff * 2.0)


def test_mixer_inverts_wrench_and_clips():
    p = VehicleParams()
    pa = p.as_array()
    f = mix(11.0, 0.05, -0.03, 0.01, pa)
    assert rotor_wrench(*f, pa) == pytest.approx((11.0, 0.05, -0.03, 0.01))
    f = mix(100.0, 0.0, 0.0, 0.0, pa)
    assert np.all(f == p.max_rotor_thrust)
    f = mix(1.0, 5.0, 0.0, 0.0, pa)
    assert np.all(f >= 0.0)


@pytest.mark.parametrize("angles", [(0.3, -0.2, 1.0), (-1.2, 0.7, -2.5), (0.0, 1.4, 3.0)])
def test_quaternion_euler_round_trip_and_rotation(angles):
    q = quat_from_euler(*angles)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert euler_from_quat(*q) == pytest.approx(angles, abs=1e-12)
    r = rotation_matrix(q)
    assert r @ r.T == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    phi, th, psi = angles
    rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
    ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
    assert r == pytest.approx(rz @ ry @ rx, abs=1e-12)  # ZYX, body -> world


def test_euler_rates_match_finite_difference_of_attitude():
    p = VehicleParams()
    x = initial_state((0, 0, 0), euler=(0.3, -0.4, 0.5), rates=(0.7, -0.2, 0.4))
    e0 = np.array(euler_from_quat(*x[6:10]))
    rates = np.array(euler_rates(e0[0], e0[1], *x[10:13]))
    h = 1e-6
    step(x, [0, 0, 0, 0], 1, h, VehicleParams(inertia=(1.0, 1.0, 1.0)))  # equal inertia: rates constant
    e1 = np.array(euler_from_quat(*x[6:10]))
    assert (e1 - e0) / h == pytest.approx(rates, rel=1e-4)
    del p


def test_torque_free_tumble_conserves_energy_and_momentum():
    """The gyroscopic term in the plant: |J w| and w.J.w are invariants without torque."""
    p = VehicleParams(inertia=(0.01, 0.02, 0.03))
    J = np.diag(p.inertia)
    x = initial_state((0, 0, 0), rates=(1.0, 0.1, 2.0))
    w0 = x[10:13].copy()
    h0 = rotation_matrix(x[6:10]) @ (J @ w0)
    e0 = w0 @ J @ w0
    step(x, [0, 0, 0, 0], 5000, 1e-3, p)
    w = x[10:13]
    assert not np.allclose(w, w0, atol=1e-2)  # it does tumble (intermediate axis dynamics)
    assert w @ J @ w == pytest.approx(e0, rel=1e-8)
    assert rotation_matrix(x[6:10]) @ (J @ w) == pytest.approx(h0, rel=1e-6, abs=1e-9)


def _drag_decay_error(dt: float) -> float:
    p = VehicleParams(mass=1.0, drag_linear=5.0, gravity=1e-30)
    x = initial_state((0, 0, 0), velocity=(1.0, 0.0, 0.0))
    n = int(round(1.0 / dt))
    step(x, [0, 0, 0, 0], n, dt, p)
    return abs(x[3] - math.exp(-5.0))


def _spin_error(dt: float) -> float:
    p = VehicleParams(inertia=(0.02, 0.02, 0.04))
    r = 3.0
    x = initial_state((0, 0, 0), rates=(0.0, 0.0, r))
    n = int(round(2.0 / dt))
    step(x, [0, 0, 0, 0], n, dt, p)
    exact = np.array([math.cos(r), 0.0, 0.0, math.sin(r)])  # q(t) = (cos rt/2, 0, 0, sin rt/2), t = 2
    return float(np.linalg.norm(x[6:10] - exact))


@pytest.mark.parametrize("error", [_drag_decay_error, _spin_error])
def test_rk4_is_fourth_order(error):
    e1, e2, e3 = error(0.1), error(0.05), error(0.025)
    order1 = math.log2(e1 / e2)
    order2 = math.log2(e2 / e3)
    assert 3.7 < order1 < 4.4 and 3.7 < order2 < 4.4, (e1, e2, e3)


def test_wind_pushes_through_drag():
    p = VehicleParams(drag_linear=0.5, drag_quadratic=0.0)
    x = initial_state((0, 0, 5), rotor_thrust=p.hover_thrust / 4)
    out = np.empty(17)
    derivative(x, np.full(4, p.hover_thrust / 4), np.array([3.0, 0, 0]), ZERO3, p.as_array(), out)
    assert out[3] == pytest.approx(0.5 * 3.0 / p.mass)
    assert out[5] == pytest.approx(0.0, abs=1e-12)


def test_matched_torque_disturbance_enters_attitude():
    p = VehicleParams()
    x = initial_state((0, 0, 5))
    out = np.empty(17)
    derivative(x, np.full(4, p.hover_thrust / 4), ZERO3, np.array([0.0, 0.02, 0.0]), p.as_array(), out)
    assert out[11] == pytest.approx(0.02 / p.inertia[1])
    assert out[10] == 0.0 and out[12] == 0.0
