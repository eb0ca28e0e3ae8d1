"""Super-twisting's options and the quintic reference, as measured effects.

Each option is flown against the paper's law on the same preset; the inequalities
are what the presets' captions and the README claim (issue 11, item 6-8).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz import chattering, kernel
from stviz.analysis import hurwitz
from stviz.control import REGISTRY, laws
from stviz.presets import PresetError, load_preset
from stviz.reference import CubicReference
from stviz.sim import Simulation

LATE = 20.0


def _late(run, column):  # type: ignore[no-untyped-def]
    late = run["t"] >= LATE
    return run[column][late]


def _rms(a):  # type: ignore[no-untyped-def]
    return float(np.sqrt(np.mean(np.asarray(a) ** 2)))


def _tv_per_s(run, column):  # type: ignore[no-untyped-def]
    u, t = _late(run, column), _late(run, "t")
    return float(np.sum(np.abs(np.diff(u))) / (t[-1] - t[0]))


# --- laws by hand ----------------------------------------------------------------------
def test_implicit_law_lands_on_zero_inside_the_band_and_solves_its_equation_outside():
    h, g1, g2 = 0.02, 15.0, 12.0
    # |s| <= h^2 g2 = 0.0048: the predicted next s is 0, nu = w - s / h (deadbeat on the estimate)
    nu, w = laws.super_twisting_implicit(0.003, g1, g2, -2.0, h)
    assert w == pytest.approx(-2.0 - 0.003 / h) and nu == w
    # outside: sign(s+) = sign(s) and s+ = s - h g1 |s+|^(1/2) sign - h^2 g2 sign, with s+ of s's sign
    for s in (0.5, -0.5, 3.0):
        nu, w = laws.super_twisting_implicit(s, g1, g2, 1.0, h)
        assert w == pytest.approx(1.0 - h * g2 * math.copysign(1.0, s))
        s_next = s + h * (nu - 1.0)  # the prediction with the integral's estimate d = -w
        assert s_next * s > 0  # no overshoot of zero, whatever the gains
        assert s_next == pytest.approx(
            s - h * g1 * math.sqrt(abs(s_next)) * math.copysign(1, s) - h * h * g2 * math.copysign(1, s)
        )
    # the explicit law at the same point overshoots zero for a large g1
    nu_e, _ = laws.super_twisting(0.01, 60.0, g2, 0.0, h)
    assert 0.01 + h * nu_e < 0


def test_saturated_law_holds_the_torque_and_freezes_the_integral_only_when_pushing_out():
    args = dict(e1=0.0, e2=0.0, e3=0.0, e4=-5.0, k0=0.0, k1=1.0, k2=1.0, k3=1.0, g1=10.0, g2=10.0,
                kappa=800.0, z=0.0, period=0.01, implicit=False)  # fmt: skip
    tau, s, w, _ = laws.super_twisting_axis(**args, w=0.0, saturated=False, tau_max=0.001)
    assert s == -5.0 and tau > 0.001 and w > 0.0  # unsaturated law: w grows with -sign(s)
    tau_s, _, w_s, _ = laws.super_twisting_axis(**args, w=0.0, saturated=True, tau_max=0.001)
    assert tau_s == 0.001 and w_s == 0.0  # held, and the integral does not wind up
    # a torque held at +limit whose integral would move it back in still integrates
    tau_b, _, w_b, _ = laws.super_twisting_axis(
        **{**args, "e4": 5.0}, w=3000.0, saturated=True, tau_max=0.001
    )
    assert tau_b == 0.001 and w_b == pytest.approx(3000.0 - 10.0 * 0.01)


def test_integral_surface_law_by_hand():
    # s = k0 z + k1 e1 + k2 e2 + k3 e3 + e4 = 0.5*2 + 1*0.1 + 2*0.2 + 3*0.3 + 0.4 = 2.8
    # tau = (-(k0 e1 + k1 e2 + k2 e3 + k3 e4) + nu) / kappa, nu = -g1 sqrt(2.8) + w; z' = z + e1 T
    tau, s, w, z = laws.super_twisting_axis(
        0.1, 0.2, 0.3, 0.4, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 100.0, 0.7, 2.0, 0.01, False, False, 0.0
    )
    assert s == pytest.approx(2.8)
    nu = -4.0 * math.sqrt(2.8) + 0.7
    assert tau == pytest.approx((-(0.5 * 0.1 + 1.0 * 0.2 + 2.0 * 0.3 + 3.0 * 0.4) + nu) / 100.0)
    assert w == pytest.approx(0.7 - 5.0 * 0.01) and z == pytest.approx(2.0 + 0.1 * 0.01)
    # k0 = 0: the paper's surface, and z is left alone
    _, s0, _, z0 = laws.super_twisting_axis(
        0.1, 0.2, 0.3, 0.4, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 100.0, 0.7, 2.0, 0.01, False, False, 0.0
    )
    assert s0 == pytest.approx(1.8) and z0 == 2.0


def test_integral_surface_hurwitz_is_the_quartic_routh_condition():
    # p^4 + 4.6 p^3 + 4.5 p^2 + 3.5 p + k0: abc = 72.45 > c^2 + a^2 k0 = 12.25 + 21.16 k0 iff k0 < 2.845
    assert hurwitz(3.5, 4.5, 4.6, 1.0).stable and hurwitz(3.5, 4.5, 4.6, 2.8).stable
    rep = hurwitz(3.5, 4.5, 4.6, 2.9)
    assert not rep.stable and "k0" in rep.reason and rep.slowest > 0  # the roots agree with Routh
    assert len(hurwitz(3.5, 4.5, 4.6, 1.0).roots) == 4 and len(hurwitz(3.5, 4.5, 4.6).roots) == 3
    with pytest.raises(PresetError, match=r"super_twisting.x: .*k0=3 is not Hurwitz"):
        load_preset("paper-outdoor", ["super_twisting.x.k0=3"])


# --- both engines ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "overrides",
    [
        ['super_twisting.discretization="implicit"', "sim.control_period=0.02"],
        ["super_twisting.x.k0=0.3", "super_twisting.y.k0=0.2"],
        ['reference.shape="quintic"'],
        # gains large enough, rotors weak enough, that the torque reaches the rotors' authority
        [
            "super_twisting.saturated=true",
            "vehicle.max_rotor_thrust=3.2",
            "super_twisting.x.g1=150",
            "super_twisting.x.g2=3000",
            "super_twisting.y.g1=150",
            "super_twisting.y.g2=3000",
            "sim.duration=12",
        ],
    ],
    ids=["implicit", "integral-surface", "quintic", "saturated"],
)
def test_options_fly_bit_identically_on_both_engines(overrides):
    preset = load_preset("paper-sim", overrides)
    for name in REGISTRY if 'reference.shape="quintic"' in overrides else ["super-twisting"]:
        a = Simulation(preset, name, engine="kernel")
        b = Simulation(preset, name, engine="reference")
        assert a.run() == b.run()
        assert np.array_equal(a.trace.data, b.trace.data, equal_nan=True), name


# --- the claims the presets make -------------------------------------------------------------
@pytest.mark.slow
def test_implicit_discretisation_removes_the_discretisation_chattering_at_20_ms():
    explicit = kernel.run_preset(
        load_preset("st-implicit", ['super_twisting.discretization="explicit"']), "super-twisting"
    )
    implicit = kernel.run_preset(load_preset("st-implicit"), "super-twisting")
    for s_col, tau in (("s_x", "tau_y"), ("s_y", "tau_x")):
        # the chattering of the torque: 18x less total variation (caption: 0.14 -> 0.0078 N m/s)
        assert _tv_per_s(implicit, tau) < _tv_per_s(explicit, tau) / 10
        # and the surface is held more tightly, not less (caption: 0.017 -> 0.0049 m/s^3)
        assert _rms(_late(implicit, s_col)) < _rms(_late(explicit, s_col)) / 2.5
    # the chattering amplitude (stviz.chattering, after Perez-Ventura & Fridman) on the torque and on
    # the rotors after lag and clipping: 0.0026 -> 0.0002 N m, 0.0059 -> 0.0005 N; the explicit law
    # chatters at the Nyquist frequency (25 Hz at T = 20 ms), the implicit one does not
    ce, ci = chattering.trace_chattering(explicit, LATE), chattering.trace_chattering(implicit, LATE)
    for axis in ("x", "y"):
        for signal in ("torque", "rotors"):
            assert ci[axis][signal].amplitude < ce[axis][signal].amplitude / 5, (axis, signal)
        assert ce[axis]["torque"].frequency_hz == pytest.approx(25.0, abs=1.0)
        assert ci[axis]["torque"].frequency_hz < 20.0


def test_the_integrals_estimate_in_the_prediction_keeps_s_in_the_band_the_nominal_one_does_not():
    # s' = nu + d, d constant, on the law alone (what the docstring of super_twisting_implicit says)
    h, g1, g2, d = 0.01, 15.37, 12.75, 31.0

    def nominal(s: float, w: float) -> tuple[float, float]:  # Brogliato et al. with s+ = s + h nu
        q = s + h * w
        if abs(q) <= h * h * g2:
            return w - q / h, w - q / h
        sig = math.copysign(1.0, q)
        root = 0.5 * (-h * g1 + math.sqrt(h * h * g1 * g1 + 4.0 * (abs(q) - h * h * g2)))
        return -g1 * root * sig + w - h * g2 * sig, w - h * g2 * sig

    for law, lo, hi in (
        (laws.super_twisting_implicit, 0.0, h * h * g2 * (1 + 1e-9)),
        (nominal, 0.9 * h * d, 1.1 * h * d),
    ):
        s, w, late = 1.0, 0.0, []
        for k in range(20000):
            nu, w = law(s, g1, g2, w, h) if law is not nominal else nominal(s, w)
            s += h * (nu + d)
            if k >= 19000:
                late.append(abs(s))
        assert lo <= min(late) and max(late) <= hi, (law, min(late), max(late))
    # ours: within h^2 g2 = 0.0013 m/s^3; nominal: parked at h d = 0.31 m/s^3


@pytest.mark.slow
def test_quintic_reference_removes_the_kick_of_s_at_the_arrival():
    jumps = {}
    for shape in ("cubic", "quintic"):
        preset = load_preset("paper-sim", [f'reference.shape="{shape}"'])
        run = kernel.run_preset(preset, "super-twisting")
        k = int(round(preset.reference.final_time / preset.sim.control_period))
        jumps[shape] = abs(run["s_x"][k] - run["s_x"][k - 1]), abs(run["s_x"][k - 1] - run["s_x"][k - 2])
    assert jumps["cubic"][0] > 0.1  # -0.118 m/s^3: the acceleration step at t_f
    # the quintic's step at t_f is no larger than an ordinary step-to-step change of s
    assert jumps["quintic"][0] < 2 * jumps["quintic"][1] and jumps["quintic"][0] < 0.01


@pytest.mark.slow
def test_outdoors_the_integral_surface_turns_the_verdict_and_the_pid_still_wins():
    plain, integral = load_preset("paper-outdoor"), load_preset("paper-outdoor-integral")

    def rmse(preset, name):  # type: ignore[no-untyped-def]
        run = kernel.run_preset(preset, name)
        return [_rms(_late(run, a) - _late(run, f"{a}_ref")) for a in ("x", "y")]

    st, st_i, pd, pid = (
        rmse(plain, "super-twisting"),
        rmse(integral, "super-twisting"),
        rmse(plain, "pd"),
        rmse(plain, "pid"),
    )
    assert all(s > p for s, p in zip(st, pd, strict=True))  # the paper's surface loses to PD outdoors
    assert all(s < p for s, p in zip(st_i, pd, strict=True))  # with the integral surface it wins
    assert st_i[1] < st[1] / 5  # the y offset of the wind (caption: 0.666 -> 0.074 m)
    assert all(
        p < s for p, s in zip(pid, st_i, strict=True)
    )  # the PID with integral action still tracks better


@pytest.mark.slow
def test_saturated_variant_keeps_the_torque_within_the_rotors_authority():
    over = {}
    for sat in ("false", "true"):
        preset = load_preset(
            "paper-sim",
            [f"super_twisting.saturated={sat}", "vehicle.max_rotor_thrust=3.2", "super_twisting.x.g1=150",
             "super_twisting.x.g2=3000", "super_twisting.y.g1=150", "super_twisting.y.g2=3000"],
        )  # fmt: skip
        run = kernel.run_preset(preset, "super-twisting")
        v = preset.vehicle
        limit = np.array([laws.torque_limit(u, v.arm_length, v.max_rotor_thrust) for u in run["thrust"]])
        over[sat] = int(
            np.sum(np.abs(run["tau_y"]) > limit + 1e-12) + np.sum(np.abs(run["tau_x"]) > limit + 1e-12)
        )
    assert over["false"] > 10  # 47 samples on x alone: the plain law asks for more than the rotors give
    assert over["true"] == 0


def test_quintic_reference_by_hand():
    # H (10 u^2 - 20 u^3 + 15 u^4 - 4 u^5), u = t / t_f, H = 15 m, t_f = 35 s
    ref = CubicReference.quintic((15.0, 10.0), 35.0)
    assert ref.shape == "quintic" and ref.lengths == pytest.approx((15.0, 10.0))
    s = ref.sample(17.5)  # u = 1/2: p = 10/4 - 20/8 + 15/16 - 4/32 = 0.8125, p' = 20 u (1-u)^3 = 1.25
    assert s.pos[0] == pytest.approx(15.0 * 0.8125) and s.vel[0] == pytest.approx(15.0 * 1.25 / 35.0)
    # p'' = 20 (1-u)^2 (1-4u) = -5 at u = 1/2; p''' = -120 (1-u)(1-2u) = 0 there
    assert s.acc[0] == pytest.approx(15.0 * -5.0 / 35.0**2) and s.jerk[0] == pytest.approx(0.0, abs=1e-12)
    end = ref.sample(35.0 - 1e-9)  # arriving: velocity, acceleration and jerk all go to zero
    assert abs(end.vel[0]) < 1e-9 and abs(end.acc[0]) < 1e-6 and abs(end.jerk[0]) < 1e-6
    start = ref.sample(0.0)  # and it leaves from rest with acceleration 20 H / t_f^2
    assert start.vel[0] == 0.0 and start.acc[0] == pytest.approx(20.0 * 15.0 / 35.0**2)
