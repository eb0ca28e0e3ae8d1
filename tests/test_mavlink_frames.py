"""NED/FRD -> ENU/FLU conversions: known poses, both attitude paths, geodetic round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.mavlink import frames as fr
from stviz.model import quat_from_euler, rotation_matrix
from tests.rotations import TB, T, r_zyx

DEG = math.pi / 180.0


X_FLU, LEFT_FLU, UP_FLU = np.eye(3)


def enu_matrix_from_ned_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return T @ r_zyx(roll, pitch, yaw) @ TB


# --- vectors ------------------------------------------------------------------------------------
def test_ned_to_enu_axes():
    np.testing.assert_array_equal(fr.ned_to_enu([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])  # north
    np.testing.assert_array_equal(fr.ned_to_enu([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])  # east
    np.testing.assert_array_equal(fr.ned_to_enu([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])  # down


def test_ned_to_enu_batch_matches_matrix_and_inverts():
    v = np.random.default_rng(1).normal(size=(50, 3))
    out = fr.ned_to_enu(v)
    assert out.shape == (50, 3)
    np.testing.assert_allclose(out, v @ T.T)
    np.testing.assert_allclose(fr.enu_to_ned(out), v)
    assert not np.shares_memory(out, v)


def test_ned_to_enu_rejects_bad_shape():
    with pytest.raises(ValueError):
        fr.ned_to_enu([1.0, 2.0])


def test_frame_matrices_are_proper_rotations():
    for m in (fr.T_NED_ENU, fr.T_FLU_FRD):
        np.testing.assert_allclose(m @ m.T, np.eye(3))
        assert np.linalg.det(m) == pytest.approx(1.0)
        np.testing.assert_allclose(m @ m, np.eye(3))  # its own inverse
    np.testing.assert_array_equal(fr.T_NED_ENU, T)
    np.testing.assert_array_equal(fr.T_FLU_FRD, TB)


# --- attitude: known poses ----------------------------------------------------------------------
def test_level_nose_north_is_enu_yaw_90():
    roll, pitch, yaw = fr.euler_ned_to_enu(0.0, 0.0, 0.0)
    assert (roll, pitch) == pytest.approx((0.0, 0.0))
    assert yaw == pytest.approx(90 * DEG)
    q = fr.quat_ned_frd_to_enu_flu([1.0, 0.0, 0.0, 0.0])  # identity: FRD aligned with NED
    r = fr.quat_to_matrix(q)
    np.testing.assert_allclose(r @ X_FLU, [0, 1, 0], atol=1e-12)  # nose points north
    np.testing.assert_allclose(r @ UP_FLU, [0, 0, 1], atol=1e-12)  # level
    assert fr.euler_zyx_from_quat(q)[2] == pytest.approx(90 * DEG)


def test_nose_east_is_enu_yaw_0():
    roll, pitch, yaw = fr.euler_ned_to_enu(0.0, 0.0, 90 * DEG)
    assert (roll, pitch, yaw) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    q_ned = fr.quat_from_euler_zyx(0.0, 0.0, 90 * DEG)
    r = fr.quat_to_matrix(fr.quat_ned_frd_to_enu_flu(q_ned))
    np.testing.assert_allclose(r @ X_FLU, [1, 0, 0], atol=1e-12)  # nose points east


def test_nose_west_wraps_to_pi():
    # NED yaw -90 (west) -> ENU yaw 180; the wrap puts it at +pi, not -pi
    assert fr.euler_ned_to_enu(0.0, 0.0, -90 * DEG)[2] == pytest.approx(math.pi)
    assert fr.euler_ned_to_enu(0.0, 0.0, 180 * DEG)[2] == pytest.approx(-90 * DEG)


def test_positive_roll_lowers_right_wing_in_both_conventions():
    roll_ned = 30 * DEG
    # FRD: the right wing is +y; a +30° roll about north lowers it (NED z positive = down)
    right_ned = r_zyx(roll_ned, 0.0, 0.0) @ [0.0, 1.0, 0.0]
    assert right_ned[2] == pytest.approx(math.sin(roll_ned))
    roll, pitch, yaw = fr.euler_ned_to_enu(roll_ned, 0.0, 0.0)
    assert roll == pytest.approx(30 * DEG)
    assert pitch == pytest.approx(0.0)
    # FLU-in-ENU: the right wing is -y_flu, and it must point down (ENU z negative) by sin 30°
    for r in (
        r_zyx(roll, pitch, yaw),
        fr.quat_to_matrix(fr.quat_ned_frd_to_enu_flu(fr.quat_from_euler_zyx(roll_ned, 0.0, 0.0))),
    ):
        right_enu = r @ -LEFT_FLU
        assert right_enu[2] == pytest.approx(-math.sin(roll_ned))
        np.testing.assert_allclose(r @ X_FLU, [0, 1, 0], atol=1e-12)  # still nose north


def test_nose_up_pitch_is_negative_pitch_in_flu():
    pitch_ned = 10 * DEG  # aerospace: positive pitch = nose up
    nose_ned = r_zyx(0.0, pitch_ned, 0.0) @ [1.0, 0.0, 0.0]
    assert nose_ned[2] == pytest.approx(-math.sin(pitch_ned))  # up = negative down
    roll, pitch, yaw = fr.euler_ned_to_enu(0.0, pitch_ned, 0.0)
    assert pitch == pytest.approx(-10 * DEG)
    nose_enu = r_zyx(roll, pitch, yaw) @ X_FLU
    assert nose_enu[2] == pytest.approx(math.sin(pitch_ned))  # nose up in ENU too
    assert nose_enu[1] == pytest.approx(math.cos(pitch_ned))  # and towards north


# --- attitude: random poses ---------------------------------------------------------------------
@pytest.fixture
def random_euler() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    n = 500
    return (
        rng.uniform(-math.pi, math.pi, n),
        rng.uniform(-0.49 * math.pi, 0.49 * math.pi, n),
        rng.uniform(-math.pi, math.pi, n),
    )


def test_quaternion_and_euler_paths_agree(random_euler):
    roll, pitch, yaw = random_euler
    q_ned = fr.quat_from_euler_zyx(roll, pitch, yaw)
    via_quat = fr.quat_ned_frd_to_enu_flu(q_ned)
    via_euler = fr.quat_from_euler_zyx(*fr.euler_ned_to_enu(roll, pitch, yaw))
    np.testing.assert_allclose(via_quat, via_euler, atol=1e-12)  # both canonical (w >= 0)
    r_e, p_e, y_e = fr.euler_zyx_from_quat(via_quat)
    r_x, p_x, y_x = fr.euler_ned_to_enu(roll, pitch, yaw)
    np.testing.assert_allclose(p_e, p_x, atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (r_e - r_x))), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (y_e - y_x))), 0.0, atol=1e-9)


def test_matches_matrix_formula_and_scene_convention(random_euler):
    roll, pitch, yaw = random_euler
    q_ned = fr.quat_from_euler_zyx(roll, pitch, yaw)
    q_enu = fr.quat_ned_frd_to_enu_flu(q_ned)
    r_enu = fr.quat_to_matrix(q_enu)
    r_e, p_e, y_e = fr.euler_ned_to_enu(roll, pitch, yaw)
    for i in range(0, len(roll), 25):
        expected = enu_matrix_from_ned_euler(roll[i], pitch[i], yaw[i])
        np.testing.assert_allclose(r_enu[i], expected, atol=1e-12)
        # the scene's own rotation and Euler conventions (stviz.model) agree
        np.testing.assert_allclose(rotation_matrix(q_enu[i]), expected, atol=1e-12)
        np.testing.assert_allclose(r_zyx(r_e[i], p_e[i], y_e[i]), expected, atol=1e-12)
        q_model = quat_from_euler(r_e[i], p_e[i], y_e[i])
        q_model = q_model if q_model[0] >= 0 else -q_model
        np.testing.assert_allclose(q_model, q_enu[i], atol=1e-12)


def test_conversions_are_involutions(random_euler):
    roll, pitch, yaw = random_euler
    q = fr.quat_from_euler_zyx(roll, pitch, yaw)
    np.testing.assert_allclose(fr.quat_enu_flu_to_ned_frd(fr.quat_ned_frd_to_enu_flu(q)), q, atol=1e-12)
    back = fr.euler_enu_to_ned(*fr.euler_ned_to_enu(roll, pitch, yaw))
    np.testing.assert_allclose(back[1], pitch, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back[0] - roll))), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back[2] - yaw))), 0.0, atol=1e-12)


def test_quaternion_input_is_normalised_and_sign_free():
    q = fr.quat_from_euler_zyx(0.1, -0.2, 0.3)
    a = fr.quat_ned_frd_to_enu_flu(q)
    np.testing.assert_allclose(fr.quat_ned_frd_to_enu_flu(-3.0 * q), a, atol=1e-12)
    assert np.linalg.norm(a) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        fr.quat_ned_frd_to_enu_flu([0.0, 0.0, 0.0, 0.0])


def test_scalar_in_scalar_out():
    out = fr.euler_ned_to_enu(0.1, 0.2, 0.3)
    assert all(isinstance(v, float) for v in out)
    arr = fr.euler_ned_to_enu(np.zeros(3), np.zeros(3), np.zeros(3))
    assert all(v.shape == (3,) for v in arr)


def test_wrap_pi_range():
    a = np.linspace(-10, 10, 2001)
    w = fr.wrap_pi(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    assert fr.wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert fr.wrap_pi(3 * math.pi) == pytest.approx(math.pi)


# --- geodetic -----------------------------------------------------------------------------------
def test_global_to_local_known_offsets():
    home = (-35.363261, 149.165230, 584.0)  # ArduPilot's SITL home (Canberra)
    r = fr.EARTH_RADIUS_M
    one_m_lat = math.degrees(1.0 / r)
    one_m_lon = math.degrees(1.0 / (r * math.cos(math.radians(home[0]))))
    np.testing.assert_allclose(fr.global_to_local_enu(*home, *home), [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(
        fr.global_to_local_enu(home[0] + 10 * one_m_lat, home[1], home[2], *home), [0, 10, 0], atol=1e-6
    )
    np.testing.assert_allclose(
        fr.global_to_local_enu(home[0], home[1] + 10 * one_m_lon, home[2] + 5, *home), [10, 0, 5], atol=1e-6
    )


def test_global_to_local_against_haversine():
    home_lat, home_lon = 47.3977, 8.5456  # PX4's SITL home (Zurich)
    rng = np.random.default_rng(3)
    lat = home_lat + rng.uniform(-0.003, 0.003, 100)  # a few hundred metres
    lon = home_lon + rng.uniform(-0.003, 0.003, 100)
    enu = fr.global_to_local_enu(lat, lon, np.zeros(100), home_lat, home_lon, 0.0)
    p1, p2 = np.radians(home_lat), np.radians(lat)
    dphi, dlmb = p2 - p1, np.radians(lon - home_lon)
    h = np.sin(dphi / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dlmb / 2) ** 2
    dist = 2 * fr.EARTH_RADIUS_M * np.arcsin(np.sqrt(h))
    np.testing.assert_allclose(np.hypot(enu[:, 0], enu[:, 1]), dist, rtol=1e-4, atol=0.01)


@pytest.mark.parametrize(
    "home",
    [(-35.363261, 149.165230, 584.0), (47.3977, 8.5456, 488.0), (0.0, 179.9995, 0.0), (60.0, -0.0001, 10.0)],
)
def test_global_local_round_trips(home):
    rng = np.random.default_rng(11)
    enu = rng.uniform(-2000, 2000, size=(200, 3))
    lla = fr.local_enu_to_global(enu[:, 0], enu[:, 1], enu[:, 2], *home)
    assert np.all(lla[:, 1] >= -180) and np.all(lla[:, 1] < 180)
    back = fr.global_to_local_enu(lla[:, 0], lla[:, 1], lla[:, 2], *home)
    np.testing.assert_allclose(back, enu, atol=1e-6)
    # and the other way round
    lla2 = fr.local_enu_to_global(*fr.global_to_local_enu(lla[:, 0], lla[:, 1], lla[:, 2], *home).T, *home)
    np.testing.assert_allclose(lla2, lla, atol=1e-9)
    one = fr.local_enu_to_global(10.0, -20.0, 3.0, *home)
    assert one.shape == (3,)
    np.testing.assert_allclose(fr.global_to_local_enu(*one, *home), [10.0, -20.0, 3.0], atol=1e-6)
