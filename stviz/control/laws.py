"""Control laws as scalar functions (DESIGN §4), shared by every controller.

Written as plain float code so the same source runs interpreted and compiled.

Axis conventions (see ``stviz.model``): in ENU/FLU at yaw 0, the horizontal
accelerations are ``x'' = +g tan(theta)`` and ``y'' ~ -g tan(phi)``. Each
horizontal axis therefore has a sign ``sigma`` (+1 for x with pitch, -1 for y
with roll) and an input gain ``kappa = sigma g / I`` (eq 21's kappa_t, with
the sign the frame implies). The paper's x-axis minus sign (eq 15, 47) is the
same thing seen through its transposed rotation matrix.
"""

from __future__ import annotations

import math

from stviz._jit import njit

SIGMA_X = 1.0  #: x'' = +g tan(theta)
SIGMA_Y = -1.0  #: y'' ~ -g tan(phi)


@njit
def sgn(s: float) -> float:
    """sign(s) with sign(0) = 0."""
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@njit
def axis_errors(
    sigma: float,
    g: float,
    pos: float,
    vel: float,
    tan_angle: float,
    angle_rate: float,
    r: float,
    rd: float,
    rdd: float,
    rddd: float,
) -> tuple[float, float, float, float]:
    """Tracking errors e1..e4 of one horizontal axis, the consistent form of eq 26/49.

    ``e3 = sigma g tan(a) - r''`` and ``e4 = sigma g a' sec^2(a) - r'''`` are the
    acceleration and jerk errors implied by the attitude (the paper writes
    ``phi - y_d'`` and ``phi'``, dropping g and mistyping the derivative order).
    ``tan_angle`` is tan(a) (``stviz.model.attitude`` gives it). Units: m, m/s, m/s^2, m/s^3.
    """
    t = tan_angle
    e1 = pos - r
    e2 = vel - rd
    e3 = sigma * g * t - rdd
    e4 = sigma * g * angle_rate * (1.0 + t * t) - rddd
    return e1, e2, e3, e4


@njit
def sliding_variable(e1: float, e2: float, e3: float, e4: float, k1: float, k2: float, k3: float) -> float:
    """Eq 30: s = k1 e1 + k2 e2 + k3 e3 + e4 (m/s^3)."""
    return k1 * e1 + k2 * e2 + k3 * e3 + e4


@njit
def equivalent_term(e2: float, e3: float, e4: float, k1: float, k2: float, k3: float) -> float:
    """k1 e2 + k2 e3 + k3 e4: the part of s' the control cancels (eq 31, 33)."""
    return k1 * e2 + k2 * e3 + k3 * e4


@njit
def super_twisting(s: float, g1: float, g2: float, integral: float, period: float) -> tuple[float, float]:
    """Eq 34: nu = -g1 |s|^(1/2) sign(s) + w, with w = -g2 * integral of sign(s).

    ``integral`` is w before this sample; returns (nu, w after one period).
    The integral is the controller's state, reset with the controller.
    """
    nu = -g1 * math.sqrt(abs(s)) * sgn(s) + integral
    return nu, integral - g2 * sgn(s) * period


@njit
def super_twisting_implicit(
    s: float, g1: float, g2: float, integral: float, period: float
) -> tuple[float, float]:
    """Eq 34 discretised implicitly: (nu, w after one period), after Brogliato, Polyakov & Efimov
    (IEEE TAC 2020), with the perturbation the integral has estimated kept in the prediction.

    The explicit law evaluates |s|^(1/2) sign(s) and sign(s) at the sample. The implicit one
    evaluates them at the predicted next sample s+ = s + h (nu + d), solving
    nu = -g1 |s+|^(1/2) sign(s+) + w+, w+ = w - h g2 sign(s+), sign(0) the set [-1, 1], with the
    perturbation d estimated by the integral itself (d = -w, what w converges to). Then
    s+ = s - h g1 |s+|^(1/2) sign(s+) - h^2 g2 sign(s+): when |s| <= h^2 g2 the solution is
    s+ = 0 (the set-valued sign takes s / (h^2 g2)); otherwise sign(s+) = sign(s) and |s+|^(1/2)
    is the positive root of r + h g1 r^(1/2) = |s| - h^2 g2. No gain makes the predicted s+
    overshoot zero: that removes the discretisation chattering of the explicit law.

    Under a constant d, s then stays within the band |s| <= h^2 g2. The purely nominal
    prediction s+ = s + h nu (d = 0) settles at s = h d instead, under a
    matched perturbation d: on paper-sim (d about 31 m/s^4) an offset of 0.3 m/s^3, 0.36 m RMSE.
    """
    h = period
    band = h * h * g2
    if abs(s) <= band:
        # s+ = 0: w moves by -h g2 sign, the sign valued s / (h^2 g2), i.e. by -s / h
        w = integral - s / h if band > 0.0 else integral
        return w, w
    sig = sgn(s)
    root = 0.5 * (-h * g1 + math.sqrt(h * h * g1 * g1 + 4.0 * (abs(s) - band)))
    w = integral - h * g2 * sig
    return -g1 * root * sig + w, w


@njit
def super_twisting_axis(
    e1: float,
    e2: float,
    e3: float,
    e4: float,
    k0: float,
    k1: float,
    k2: float,
    k3: float,
    g1: float,
    g2: float,
    kappa: float,
    w: float,
    z: float,
    period: float,
    implicit: bool,
    saturated: bool,
    tau_max: float,
) -> tuple[float, float, float, float]:
    """Super-twisting on one horizontal axis, with its options. Returns (tau N m, s, w', z').

    s = k0 z + k1 e1 + k2 e2 + k3 e3 + e4, with z the integral of e1 (the
    integral surface: k0 > 0 drives a constant unmatched force's offset
    k3 d / k1 to zero; k0 = 0 is the paper's surface, eq 30). tau = (-(k0 e1 +
    k1 e2 + k2 e3 + k3 e4) + nu) / kappa, nu from :func:`super_twisting` or, with
    ``implicit``, :func:`super_twisting_implicit`. With ``saturated`` the torque
    is held within the rotors' authority ``tau_max`` (:func:`torque_limit`) and
    the integral w does not move while the torque is at that limit and moving it
    would push further (conditional integration, the anti-windup of a saturated
    super-twisting in the spirit of Golkani et al. 2018).
    """
    s = sliding_variable(e1, e2, e3, e4, k1, k2, k3)
    eq = equivalent_term(e2, e3, e4, k1, k2, k3)
    if k0 != 0.0:
        s = s + k0 * z
        eq = eq + k0 * e1
        z = z + e1 * period
    if implicit:
        nu, w_next = super_twisting_implicit(s, g1, g2, w, period)
    else:
        nu, w_next = super_twisting(s, g1, g2, w, period)
    tau = (-eq + nu) / kappa
    if saturated:
        held = min(tau_max, max(-tau_max, tau))
        if held != tau:
            if (w_next - w) / kappa * tau > 0.0:  # moving w would push the torque further out
                w_next = w
            tau = held
    return tau, s, w_next, z


@njit
def first_order_smc(s: float, gain: float, eps: float) -> float:
    """First-order sliding-mode term: -K sign(s) (eps <= 0) or -K tanh(s/eps)."""
    if eps <= 0.0:
        return -gain * sgn(s)
    return -gain * math.tanh(s / eps)


@njit
def altitude_thrust(
    mass: float,
    g: float,
    z: float,
    vz: float,
    z_ref: float,
    kp: float,
    kd: float,
    cos_tilt: float,
) -> float:
    """Eq 11-12: u = m (c1 + g) / (cos(phi) cos(theta)), c1 = -kd z' - kp (z - z_d). N.

    ``cos_tilt`` is cos(phi) cos(theta) (``stviz.model.attitude`` gives it). The tilt
    compensation is guarded: below cos(phi)cos(theta) = 0.5 (60 deg) it is held there
    instead of dividing by a vanishing number.
    """
    c1 = -kd * vz - kp * (z - z_ref)
    tilt = max(0.5, cos_tilt)
    return max(0.0, mass * (c1 + g) / tilt)


@njit
def wrap_angle(a: float) -> float:
    """Angle wrapped to (-pi, pi]: ``a`` itself inside, else ``a`` less whole turns.

    Arithmetic, not atan2(sin a, cos a): an angle inside is returned as it is (no rounding), and
    that atan2 with its sine and cosine was about 5 % of the batch kernel's time.
    """
    if -math.pi < a <= math.pi:
        return a
    r = a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))  # in [-pi, pi) up to rounding
    return r + 2.0 * math.pi if r <= -math.pi else (r - 2.0 * math.pi if r > math.pi else r)


@njit
def yaw_torque(a1: float, a2: float, yaw: float, yaw_rate: float, yaw_ref: float) -> float:
    """Eq 14: tau_psi = -a1 psi' - a2 (psi - psi_d), N m (error wrapped)."""
    return -a1 * yaw_rate - a2 * wrap_angle(yaw - yaw_ref)


@njit
def pd_axis(
    sigma: float,
    g: float,
    inertia: float,
    e1: float,
    e2: float,
    rdd: float,
    angle: float,
    angle_rate: float,
    kp: float,
    kd: float,
    att_kp: float,
    att_kd: float,
    max_tilt: float,
) -> float:
    """Cascade PD for one horizontal axis: position PD -> tilt -> attitude PD torque (N m).

    Position loop: a = r'' - kp e1 - kd e2 (with the reference's acceleration as
    feed-forward, as any practical PD tracker has); tilt = atan(a / (sigma g)),
    limited to ``max_tilt`` rad; attitude loop: tau = I (att_kp (tilt - a) - att_kd a').
    """
    acc = rdd - kp * e1 - kd * e2
    tilt = math.atan(acc / (sigma * g))
    tilt = min(max_tilt, max(-max_tilt, tilt))
    return inertia * (att_kp * (tilt - angle) - att_kd * angle_rate)


@njit
def torque_limit(thrust: float, arm: float, fmax: float) -> float:
    """Largest roll or pitch torque (N m) the rotors give at collective ``thrust`` N without clipping.

    The mixer puts thrust/4 -+ tau/(2 arm) on the two rotors of an arm, each held
    in [0, fmax]: |tau| <= 2 arm min(thrust/4, fmax - thrust/4) (0 when the
    collective alone saturates). The PID's attitude integral stops winding up there.
    """
    quarter = 0.25 * thrust
    return max(0.0, 2.0 * arm * min(quarter, fmax - quarter))


@njit
def pid_axis(
    sigma: float,
    g: float,
    inertia: float,
    e1: float,
    e2: float,
    rdd: float,
    angle: float,
    angle_rate: float,
    kp: float,
    ki: float,
    kd: float,
    att_kp: float,
    att_ki: float,
    att_kd: float,
    max_tilt: float,
    tau_max: float,
    i_pos: float,
    i_att: float,
    period: float,
) -> tuple[float, float, float]:
    """Cascade PID for one horizontal axis, as PX4 and ArduPilot fly it. Returns (tau N m, i_pos', i_att').

    Position loop: a = r'' - kp e1 - ki i_pos - kd e2, with ``i_pos`` the integral
    of e1 (m s) and the reference acceleration as feed-forward; the D term acts on
    the measured velocity (e2 = v - r', r' a smooth feed-forward), not on a
    differentiated error. Tilt = atan(a / (sigma g)), limited to ``max_tilt`` rad.
    Attitude loop: tau = I (att_kp (tilt - a) + att_ki i_att - att_kd a'), with
    ``i_att`` the integral of the tilt error (rad s) and the D term on the measured
    angle rate (no kick when the tilt command jumps).

    Anti-windup by conditional integration: an integral holds while its loop's
    output is at its limit (the tilt at ``max_tilt``, the torque at ``tau_max``,
    see :func:`torque_limit`) and integrating would push it further.
    """
    acc = rdd - kp * e1 - ki * i_pos - kd * e2
    tilt_raw = math.atan(acc / (sigma * g))
    tilt = min(max_tilt, max(-max_tilt, tilt_raw))
    # integrating e1 moves the tilt by -ki e1 period / (sigma g) (times a positive factor)
    if (tilt_raw - tilt) * (-e1 * sigma) <= 0.0:
        i_pos = i_pos + e1 * period
    err = tilt - angle
    tau = inertia * (att_kp * err + att_ki * i_att - att_kd * angle_rate)
    excess = tau - min(tau_max, max(-tau_max, tau))
    if excess * err <= 0.0:
        i_att = i_att + err * period
    return tau, i_pos, i_att
