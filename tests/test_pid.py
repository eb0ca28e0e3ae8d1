"""The PID cascade baseline: its law against hand-worked values, and how it flies (DESIGN §4)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from stviz.control.laws import SIGMA_X, SIGMA_Y, pid_axis, torque_limit
from stviz.disturbance import MatchedSpec
from stviz.presets import Preset, load_preset
from stviz.results import run_one
from stviz.sim import FINISHED

G = 9.81
INERTIA = 0.0121
BIG = 1e9  # a torque limit that never binds


def law(**kw: float) -> tuple[float, float, float]:
    """pid_axis with paper-sim's default gains, overridable by name."""
    args = dict(
        sigma=SIGMA_X, g=G, inertia=INERTIA, e1=0.0, e2=0.0, rdd=0.0, angle=0.0, angle_rate=0.0,
        kp=0.9, ki=0.3, kd=1.6, att_kp=100.0, att_ki=500.0, att_kd=20.0,
        max_tilt=math.radians(35.0), tau_max=BIG, i_pos=0.0, i_att=0.0, period=0.01,
    )  # fmt: skip
    args.update(kw)
    return pid_axis(**args)


def test_position_pid_sets_the_tilt_the_attitude_loop_tracks():
    # e1 = 0.1 m, e2 = 0.2 m/s, i_pos = 0.5 m s, r'' = 0.05 m/s^2:
    # a = 0.05 - 0.9*0.1 - 0.3*0.5 - 1.6*0.2 = 0.05 - 0.09 - 0.15 - 0.32 = -0.51 m/s^2
    # tilt = atan(-0.51 / 9.81) on x (sigma = +1); attitude 0, rate 0, i_att 0:
    # tau = INERTIA * 100 * tilt
    tau, _, _ = law(e1=0.1, e2=0.2, i_pos=0.5, rdd=0.05)
    assert tau == pytest.approx(INERTIA * 100.0 * math.atan(-0.51 / G), rel=1e-12)


def test_y_axis_tilts_the_other_way():
    # y'' = -g tan(roll): the same acceleration demand needs the opposite tilt
    tau_x, _, _ = law(e1=0.1)
    tau_y, _, _ = law(e1=0.1, sigma=SIGMA_Y)
    assert tau_y == pytest.approx(-tau_x, rel=1e-12) and tau_x < 0.0


def test_attitude_pid_terms():
    # tilt command 0 (no position error); angle 0.02 rad, rate 0.3 rad/s, i_att = 0.001 rad s:
    # tau = I (100 (0 - 0.02) + 500 * 0.001 - 20 * 0.3) = I (-2 + 0.5 - 6) = -7.5 I
    tau, _, _ = law(angle=0.02, angle_rate=0.3, i_att=0.001)
    assert tau == pytest.approx(-7.5 * INERTIA, rel=1e-12)


def test_integrals_accumulate_error_times_period():
    # i_pos' = i_pos + e1 T = 0.5 + 0.1 * 0.01; tilt error = tilt - angle, i_att' = i_att + (tilt - 0.02) T
    _, i_pos, i_att = law(e1=0.1, i_pos=0.5, angle=0.02, i_att=0.001)
    tilt = math.atan((-0.9 * 0.1 - 0.3 * 0.5) / G)
    assert i_pos == pytest.approx(0.5 + 0.001, rel=1e-12)
    assert i_att == pytest.approx(0.001 + (tilt - 0.02) * 0.01, rel=1e-12)


def test_tilt_is_limited():
    # a demand of 50 m/s^2 asks for atan(50/9.81) = 79 deg; the command is held at 35 deg
    tau, _, _ = law(rdd=50.0)
    assert tau == pytest.approx(INERTIA * 100.0 * math.radians(35.0), rel=1e-12)


def test_position_integral_holds_while_the_tilt_is_limited_and_would_wind_further():
    # e1 = -1 m at the limit: integrating pushes the demand further past 35 deg: the integral holds
    _, i_pos, _ = law(e1=-1.0, rdd=50.0, i_pos=0.2)
    assert i_pos == 0.2
    # the opposite error unwinds it: integration goes on
    _, i_pos, _ = law(e1=1.0, rdd=50.0, i_pos=0.2)
    assert i_pos == pytest.approx(0.2 + 0.01, rel=1e-12)
    # on y the tilt has the other sign, the acceleration demand the same: a demand of -50 m/s^2
    # winds further with e1 > 0 (the integral lowers it by ki e1 T) and unwinds with e1 < 0
    _, i_pos, _ = law(e1=1.0, rdd=-50.0, i_pos=0.2, sigma=SIGMA_Y)
    assert i_pos == 0.2
    _, i_pos, _ = law(e1=-1.0, rdd=-50.0, i_pos=0.2, sigma=SIGMA_Y)
    assert i_pos == pytest.approx(0.2 - 0.01, rel=1e-12)


def test_attitude_integral_holds_at_the_rotor_limit():
    # tilt error 0.1 rad: tau = INERTIA * 100 * 0.1 = 0.121 N m; a limit of 0.05 N m binds
    _, _, i_att = law(angle=-0.1, tau_max=0.05, i_att=0.002)
    assert i_att == 0.002
    # an error that pulls the torque back from the limit still integrates
    _, _, i_att = law(angle=-0.1, angle_rate=-1.0, tau_max=0.05, i_att=0.002)  # tau = I(10 + 20) > 0.05
    assert i_att == 0.002
    _, _, i_att = law(
        angle=0.1, angle_rate=-1.0, tau_max=0.05, i_att=0.002
    )  # tau = I(-10 + 20) = 0.121 > 0.05
    assert i_att == pytest.approx(0.002 - 0.1 * 0.01, rel=1e-12)


def test_torque_limit_is_the_rotor_headroom():
    # 1.1 kg hover: T = 10.791 N, T/4 = 2.698 N per rotor, fmax 8 N, arm 0.225 m:
    # |tau| <= 2 * 0.225 * min(2.698, 8 - 2.698) = 0.45 * 2.698
    assert torque_limit(10.791, 0.225, 8.0) == pytest.approx(0.45 * 10.791 / 4.0, rel=1e-12)
    # near full thrust the upper limit binds: T = 30 N, min(7.5, 0.5) = 0.5
    assert torque_limit(30.0, 0.225, 8.0) == pytest.approx(0.45 * 0.5, rel=1e-12)
    assert torque_limit(40.0, 0.225, 8.0) == 0.0


LATE = 20.0


def scaled(preset: Preset, factor: float) -> Preset:
    m = preset.matched
    return dataclasses.replace(
        preset, matched=MatchedSpec(m.amplitude * factor, m.frequency, m.bias * factor)
    )


def late(preset: Preset, controller: str) -> dict[str, float]:
    r = run_one(preset, controller, metrics_from=LATE)
    assert r.sim.status == FINISHED, r.sim.divergence
    return {axis: m.rmse for axis, m in r.metrics.items()}


@pytest.mark.parametrize("factor", [0.0, 1.0, 2.0])
def test_pid_tracks_paper_sim_within_3_cm_with_and_without_the_matched_torque(paper_sim, factor):
    rmse = late(scaled(paper_sim, factor), "pid")
    assert max(rmse.values()) <= 0.03, rmse


def test_pid_matches_super_twisting_on_paper_sim_and_chatters_far_less(paper_sim):
    pid = run_one(paper_sim, "pid", metrics_from=LATE).metrics
    st = run_one(paper_sim, "super-twisting", metrics_from=LATE).metrics
    for axis in ("x", "y"):
        assert pid[axis].rmse <= st[axis].rmse, axis  # measured 0.0085/0.0082 m against 0.016/0.011 m
        assert pid[axis].chattering <= st[axis].chattering / 5.0, axis  # measured about 17x less


def test_at_twice_the_disturbance_super_twisting_falls_off_a_cliff_and_pid_does_not(paper_sim):
    """Tables 1-2's g2 (12.75, 12.45) is below twice the torque's rate bound (2 x 8.1 m/s^5)."""
    twice = scaled(paper_sim, 2.0)
    st = late(twice, "super-twisting")
    pid = late(twice, "pid")
    pd = late(twice, "pd")
    for axis in ("x", "y"):
        assert st[axis] >= 0.2, (axis, st)  # measured 0.52 / 1.10 m
        assert pid[axis] <= st[axis] / 10.0, (axis, pid, st)
        assert pd[axis] >= 0.2, (axis, pd)  # PD without integral: decimetres at any amplitude


def test_pid_integral_removes_what_pd_leaves():
    """The same cascade with its integrals off is the PD: the whole difference is integral action."""
    base = load_preset("paper-sim")
    off = [
        "pid.x.ki=0", "pid.y.ki=0", "pid.attitude.ki=0",
        *(f"pid.{a}.{k}={getattr(getattr(base.pd, a), k)!r}" for a in "xy" for k in ("kp", "kd")),
        *(f"pid.attitude.{k}={getattr(base.pd.attitude, k)!r}" for k in ("kp", "kd", "max_tilt_deg")),
    ]  # fmt: skip
    no_integral = late(load_preset("paper-sim", off), "pid")
    pd = late(base, "pd")
    for axis in ("x", "y"):
        assert no_integral[axis] == pytest.approx(pd[axis], rel=1e-6), axis
