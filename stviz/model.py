"""Quadrotor rigid-body model (DESIGN §2): parameters, state layout, rotors, RK4.

Frames: world ENU with z up, body FLU (x forward, y left, z up). Attitude is a
unit quaternion (w, x, y, z), body -> world. Euler angles are ZYX (yaw psi,
pitch theta, roll phi), used only for control and display.

Sign conventions follow from the frames and differ from the paper's printed
ones (its rotation matrix eq 3 is the transpose of body->world): here, at
yaw 0 and hover thrust, ``x'' = +g tan(theta)`` and ``y'' = -g tan(phi)/cos(theta)``.
The controllers carry that sign explicitly (see ``stviz.control.laws``).

Rotor layout from eq 4 (plus configuration, arm length l):

* rotor 1 at body -y (right), rotor 3 at +y (left): ``tau_phi = l (f3 - f1)``
* rotor 2 at body -x (back),  rotor 4 at +x (front): ``tau_theta = l (f2 - f4)``
* yaw reaction: ``tau_psi = d ((f1 + f3) - (f2 + f4))``. Eq 4 prints
  ``d ((f1 + f2) - (f3 + f4))``, which pairs rotors across both arms and would
  couple yaw into roll and pitch; the physical plus-configuration row is used.

The gyroscopic term ``-omega x J omega`` is in the plant (eq 6, 9); no
controller cancels it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz._jit import JIT_ACTIVE, njit
from stviz.fields import param


def _njit_numpy_div(func: Any, inline: str = "never", python: bool = True) -> Any:
    """``njit`` with numpy's float division semantics (x / 0 -> inf or nan, no zero check).

    For the hot array functions (derivative, integrate, mixing): numba's default
    Python error model checks every division for zero, and the exception path
    that check needs also keeps numba from pruning the atomic reference counting
    of every array argument; together ~3x in the RK4 loop. No divisor here is
    zero for valid parameters and a finite state (n dt > 0, the norm of a unit
    quaternion, mass, inertia, arm, yaw coefficient > 0); a state gone NaN or
    infinite is what the simulation's divergence check reports.
    ``inline="always"`` has numba inline the function into its compiled callers
    (it translates and types the body again at every call site: kept for small
    helpers taking arrays); ``inline="llvm"`` compiles it once and has LLVM
    inline it at every call site (``forceinline``): the same machine code for
    the plant's float-tuple functions at a fraction of the compile time.
    ``python=False``: called from compiled code only, no Python wrapper to build.
    """
    if not JIT_ACTIVE:
        return func
    import numba

    options: dict[str, Any] = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}
    if inline == "llvm":
        options["forceinline"] = True
    else:
        options["inline"] = inline
    return numba.njit(**options, no_cpython_wrapper=not python)(func)


# --- state layout -------------------------------------------------------------
#: position (m, world ENU)
IP = slice(0, 3)
#: velocity (m/s, world)
IV = slice(3, 6)
#: attitude quaternion (w, x, y, z), body -> world
IQ = slice(6, 10)
#: body angular rate (rad/s, FLU)
IW = slice(10, 13)
#: rotor thrusts (N), rotors 1..4
IF = slice(13, 17)
STATE_SIZE = 17

# --- packed parameter vector (for the compiled kernels) -----------------------
P_MASS, P_G, P_IXX, P_IYY, P_IZZ, P_ARM, P_YAW, P_FMAX, P_TAUM, P_CLIN, P_CQUAD = range(11)
#: derived entries: reciprocals the RK4 loop multiplies by instead of dividing (once per run)
P_INV_MASS, P_INV_IXX, P_INV_IYY, P_INV_IZZ = range(11, 15)
PARAM_SIZE = 15


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the quadrotor.

    The paper gives only the mass (Table 3, 1.10 kg). Inertia and arm length are
    plausible values for a 1.1 kg, ~450 mm frame (an F450 class airframe).
    """

    mass: float = param(1.10, "kg", "vehicle mass (Table 3)", gt=0.0, le=100.0)
    gravity: float = param(9.81, "m/s^2", "gravitational acceleration", gt=0.0, le=100.0)
    inertia: tuple[float, float, float] = param(
        (0.0121, 0.0121, 0.0223), "kg m^2", "principal inertia (Ixx, Iyy, Izz)", gt=0.0, le=100.0
    )
    arm_length: float = param(0.225, "m", "rotor to centre of mass (l of eq 4)", gt=0.0, le=10.0)
    yaw_moment_coeff: float = param(
        0.016, "m", "rotor reaction torque per newton of thrust (d of eq 4)", gt=0.0, le=1.0
    )
    max_rotor_thrust: float = param(8.0, "N", "thrust limit of one rotor", gt=0.0, le=1e4)
    motor_time_constant: float = param(0.0, "s", "first-order rotor lag; 0 = instantaneous", ge=0.0, le=1.0)
    drag_linear: float = param(0.25, "N/(m/s)", "air-relative linear drag: the wind force", ge=0.0, le=100.0)
    drag_quadratic: float = param(0.0, "N/(m/s)^2", "air-relative quadratic drag", ge=0.0, le=100.0)

    def as_array(self) -> NDArray[np.float64]:
        """Pack into the float vector the kernels take, indexed by ``P_*``."""
        p = np.empty(PARAM_SIZE)
        p[P_MASS] = self.mass
        p[P_G] = self.gravity
        p[P_IXX], p[P_IYY], p[P_IZZ] = self.inertia
        p[P_ARM] = self.arm_length
        p[P_YAW] = self.yaw_moment_coeff
        p[P_FMAX] = self.max_rotor_thrust
        p[P_TAUM] = self.motor_time_constant
        p[P_CLIN] = self.drag_linear
        p[P_CQUAD] = self.drag_quadratic
        p[P_INV_MASS] = 1.0 / self.mass
        p[P_INV_IXX], p[P_INV_IYY], p[P_INV_IZZ] = (1.0 / i for i in self.inertia)
        return p

    @property
    def hover_thrust(self) -> float:
        """Total thrust (N) that balances gravity."""
        return self.mass * self.gravity


# --- rotations ----------------------------------------------------------------
@njit
def quat_from_euler(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """ZYX Euler angles (rad) -> unit quaternion (w, x, y, z), body -> world."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    q = np.empty(4)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy
    return q


@njit
def _euler_terms(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float, float, float]:
    """The arguments of the ZYX Euler angles of a unit quaternion: roll = atan2(a_r, b_r),
    pitch = asin(s_p) (clamped to [-1, 1]), yaw = atan2(a_y, b_y); returns (a_r, b_r, s_p, a_y, b_y)."""
    sp = 2.0 * (qw * qy - qz * qx)
    return (
        2.0 * (qw * qx + qy * qz),
        1.0 - 2.0 * (qx * qx + qy * qy),
        min(1.0, max(-1.0, sp)),
        2.0 * (qw * qz + qx * qy),
        1.0 - 2.0 * (qy * qy + qz * qz),
    )


@njit
def euler_from_quat(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """Unit quaternion -> ZYX Euler (roll, pitch, yaw) in rad; pitch in [-pi/2, pi/2]."""
    ar, br, sp, ay, by = _euler_terms(qw, qx, qy, qz)
    return math.atan2(ar, br), math.asin(sp), math.atan2(ay, by)


@njit
def _euler_rates_sc(
    sr: float, cr: float, sp: float, cp: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """:func:`euler_rates` from the sines and cosines of roll and pitch."""
    cp = cp if abs(cp) > 1e-6 else math.copysign(1e-6, cp)
    tp = sp / cp
    droll = p + (q * sr + r * cr) * tp
    dpitch = q * cr - r * sr
    dyaw = (q * sr + r * cr) / cp
    return droll, dpitch, dyaw


@njit
def euler_rates(roll: float, pitch: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """Body rates (p, q, r) rad/s -> ZYX Euler rates (roll', pitch', yaw') rad/s.

    Near straight up or down the cosine of pitch that divides is held at 1e-6 with its sign.
    """
    return _euler_rates_sc(math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch), p, q, r)


@njit
def _unit(a: float, b: float) -> tuple[float, float]:
    """(sin, cos) of atan2(a, b), from a and b: (0, 1) where atan2 has no direction (a = b = 0)."""
    h = math.sqrt(a * a + b * b)
    if h > 0.0:
        return a / h, b / h
    return 0.0, 1.0


@njit
def attitude(
    qw: float, qx: float, qy: float, qz: float, p: float, q: float, r: float
) -> tuple[float, float, float, float, float, float, float, float, float, float, float]:
    """What a controller observes of unit quaternion (qw..qz) and body rates (p, q, r) rad/s.

    Returns (roll, pitch, yaw, roll', pitch', yaw', cos yaw, sin yaw, tan roll, tan pitch,
    cos roll cos pitch). The angles are :func:`euler_from_quat`'s, bit for bit. Their sines and
    cosines come from the quaternion's own entries (sin roll = a_r / |(a_r, b_r)|, sin pitch = s_p,
    cos pitch = sqrt(1 - s_p^2), ...), not from sin and cos of the angles: the same numbers up to
    rounding, at a square root and a division each instead of a sine and a cosine (the library's
    trigonometry was about a seventh of the batch kernel's time). The cosines that divide (tan roll,
    tan pitch, the rates) are held at 1e-6 with their sign, as :func:`euler_rates` holds pitch's.
    """
    ar, br, sp, ay, by = _euler_terms(qw, qx, qy, qz)
    roll, pitch, yaw = math.atan2(ar, br), math.asin(sp), math.atan2(ay, by)
    sr, cr = _unit(ar, br)
    sy, cy = _unit(ay, by)
    cp = math.sqrt((1.0 - sp) * (1.0 + sp))
    droll, dpitch, dyaw = _euler_rates_sc(sr, cr, sp, cp, p, q, r)
    tr = sr / (cr if abs(cr) > 1e-6 else math.copysign(1e-6, cr))
    tp = sp / (cp if abs(cp) > 1e-6 else math.copysign(1e-6, cp))  # _euler_rates_sc's, the same division
    return roll, pitch, yaw, droll, dpitch, dyaw, cy, sy, tr, tp, cr * cp


def rotation_matrix(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternion (4,) -> body->world rotation matrix (3, 3)."""
    w, x, y, z = quat / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --- rotors -------------------------------------------------------------------
@njit
def mix(
    thrust: float, tau_x: float, tau_y: float, tau_z: float, params: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Total thrust (N) and body torques (N m) -> rotor thrusts (4,) N, each clipped to [0, f_max].

    Inverse of the plus-configuration mixing in the module docstring. Clipping
    is what limits the vehicle: a saturated command is not what the plant gets.
    """
    f = np.empty(4)
    mix_into(thrust, tau_x, tau_y, tau_z, params, f)
    return f


@partial(_njit_numpy_div, inline="llvm")
def mix_values(
    thrust: float, tau_x: float, tau_y: float, tau_z: float, arm: float, d: float, fmax: float
) -> tuple[float, float, float, float]:
    """:func:`mix` on scalars: arm length ``arm`` m, yaw coefficient ``d`` m, rotor limit ``fmax`` N."""
    a = 0.5 * (thrust + tau_z / d)  # f1 + f3
    b = 0.5 * (thrust - tau_z / d)  # f2 + f4
    f1 = 0.5 * (a - tau_x / arm)
    f3 = 0.5 * (a + tau_x / arm)
    f2 = 0.5 * (b + tau_y / arm)
    f4 = 0.5 * (b - tau_y / arm)
    return (
        min(fmax, max(0.0, f1)),
        min(fmax, max(0.0, f2)),
        min(fmax, max(0.0, f3)),
        min(fmax, max(0.0, f4)),
    )


@_njit_numpy_div
def mix_into(
    thrust: float,
    tau_x: float,
    tau_y: float,
    tau_z: float,
    params: NDArray[np.float64],
    f: NDArray[np.float64],
) -> None:
    """:func:`mix` writing the rotor thrusts into ``f`` (4,) instead of a new array."""
    f[0], f[1], f[2], f[3] = mix_values(
        thrust, tau_x, tau_y, tau_z, params[P_ARM], params[P_YAW], params[P_FMAX]
    )


@njit
def rotor_wrench(
    f1: float, f2: float, f3: float, f4: float, params: NDArray[np.float64]
) -> tuple[float, float, float, float]:
    """Rotor thrusts (N) -> (total thrust N, tau_x, tau_y, tau_z N m) in the body frame."""
    arm = params[P_ARM]
    d = params[P_YAW]
    return (
        f1 + f2 + f3 + f4,
        arm * (f3 - f1),
        arm * (f2 - f4),
        d * ((f1 + f3) - (f2 + f4)),
    )


# --- dynamics -----------------------------------------------------------------
# The plant is written once, on tuples of floats (``_rhs``, ``_rk4_step``), so
# that numba keeps the state in registers. Two loops call it: ``integrate_block``
# steps up to LANES vehicles side by side and is what every compiled path runs
# (the dashboard and ``stviz run`` with one vehicle, batch sweeps with LANES);
# ``integrate`` and ``derivative`` are its array-shaped faces for one vehicle.

#: vehicles per block: the lanes ``integrate_block`` steps side by side (SIMD across vehicles)
LANES = 8

# Block layout: a flat float array of rows, each row LANES wide (row r, lane l at
# r * LANES + l), so that lane l of every row is at a constant offset and the
# compiler can step the lanes together. The kernel appends its own rows after these.
B_X = 0  #: state, STATE_SIZE rows
B_F = B_X + STATE_SIZE  #: rotor thrust command (N), 4 rows
B_W0 = B_F + 4  #: wind (m/s, world) at the start of the interval, 3 rows
B_W1 = B_W0 + 3  #: wind at its end
B_T0 = B_W1 + 3  #: matched torque disturbance (N m, body) at the start, 3 rows
B_T1 = B_T0 + 3  #: at the end
B_P = B_T1 + 3  #: vehicle parameters (``P_*``), PARAM_SIZE rows
BLOCK_ROWS = B_P + PARAM_SIZE


@partial(_njit_numpy_div, inline="llvm", python=False)
def _rhs_body(
    s: tuple[float, ...],
    w: tuple[float, float, float],
    td: tuple[float, float, float],
    pp: tuple[float, ...],
) -> tuple[float, ...]:
    """The rigid body's derivative (13-tuple: position, velocity, quaternion, rates; the quaternion's
    entries are 2 q', see :func:`_axpy_held`) of state ``s`` (17-tuple; its rotors give thrusts
    s[13:17] N), world wind ``w`` (m/s), body torque disturbance ``td`` (N m), parameters ``pp``
    (``P_*``)."""
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    p, q, r = s[10], s[11], s[12]
    f1, f2, f3, f4 = s[13], s[14], s[15], s[16]
    inv_m = pp[P_INV_MASS]
    ixx, iyy, izz = pp[P_IXX], pp[P_IYY], pp[P_IZZ]
    # RK4 stages see |q| = 1 + O(dt^2): divide R(q)'s z column by |q|^2, one division, no sqrt
    inv_n2 = 1.0 / (qw * qw + qx * qx + qy * qy + qz * qz)

    # rotor wrench (rotor_wrench)
    arm, d = pp[P_ARM], pp[P_YAW]
    u = f1 + f2 + f3 + f4
    tx = arm * (f3 - f1)
    ty = arm * (f2 - f4)
    tz = d * ((f1 + f3) - (f2 + f4))

    # The accelerations are written for few operations: u/m scales the body z axis (the third
    # column of R(q) / |q|^2) in one factor, the drag is per unit mass, and w x J w is q r (Izz -
    # Iyy), ... (two multiplications a stage fewer per axis than J w formed first, the inertia
    # differences shared by the four stages): 52 vector operations fewer an RK4 step in all.
    a1 = u * inv_m * inv_n2
    a2 = 2.0 * a1
    # air-relative drag: the wind force of DESIGN section 5
    rvx, rvy, rvz = w[0] - s[3], w[1] - s[4], w[2] - s[5]
    cm = (pp[P_CLIN] + pp[P_CQUAD] * math.sqrt(rvx * rvx + rvy * rvy + rvz * rvz)) * inv_m

    return (
        s[3],
        s[4],
        s[5],
        (qx * qz + qw * qy) * a2 + cm * rvx,
        (qy * qz - qw * qx) * a2 + cm * rvy,
        (qw * qw - qx * qx - qy * qy + qz * qz) * a1 + cm * rvz - pp[P_G],
        # 2 q' (the half is in the steps: see _axpy_held)
        -qx * p - qy * q - qz * r,
        qw * p + qy * r - qz * q,
        qw * q - qx * r + qz * p,
        qw * r + qx * q - qy * p,
        # J w' = tau + tau_dist - w x J w   (gyroscopic term stays in the plant)
        (tx + td[0] - q * r * (izz - iyy)) * pp[P_INV_IXX],
        (ty + td[1] - r * p * (ixx - izz)) * pp[P_INV_IYY],
        (tz + td[2] - p * q * (iyy - ixx)) * pp[P_INV_IZZ],
    )


@partial(_njit_numpy_div, inline="llvm", python=False)
def _with_rotors(x: tuple[float, ...], f1: float, f2: float, f3: float, f4: float) -> tuple[float, ...]:
    """The rigid body's 13 entries of ``x`` and the four rotor entries ``f1..f4``: a 17-tuple."""
    return (
        x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12], f1, f2, f3, f4,
    )  # fmt: skip


@partial(_njit_numpy_div, inline="llvm", python=False)
def _rhs(
    s: tuple[float, ...],
    fc: tuple[float, float, float, float],
    w: tuple[float, float, float],
    td: tuple[float, float, float],
    pp: tuple[float, ...],
) -> tuple[float, ...]:
    """State derivative (17-tuple, with 2 q' as :func:`_rhs_body`) of state ``s`` (17-tuple) under
    rotor command ``fc`` (N), world wind ``w`` (m/s), body torque disturbance ``td`` (N m),
    parameters ``pp`` (``P_*``)."""
    d = _rhs_body(s, w, td, pp)
    taum = pp[P_TAUM]
    lag = taum > 0.0
    return _with_rotors(
        d,
        (fc[0] - s[13]) / taum if lag else 0.0,
        (fc[1] - s[14]) / taum if lag else 0.0,
        (fc[2] - s[15]) / taum if lag else 0.0,
        (fc[3] - s[16]) / taum if lag else 0.0,
    )


@partial(_njit_numpy_div, inline="llvm", python=False)
def _axpy(s: tuple[float, ...], h: float, k: tuple[float, ...]) -> tuple[float, ...]:
    """s + h k for 17-tuples."""
    return _with_rotors(
        _axpy_held(s, h, k), s[13] + h * k[13], s[14] + h * k[14], s[15] + h * k[15], s[16] + h * k[16]
    )


@partial(_njit_numpy_div, inline="llvm", python=False)
def _axpy_held(s: tuple[float, ...], h: float, k: tuple[float, ...]) -> tuple[float, ...]:
    """s + h k for the rigid body (k a 13-tuple), the rotor thrusts s[13:17] held: a 17-tuple.

    The derivatives give 2 q' for the quaternion (k[6:10]), and the half is taken here, on the
    step: (h / 2) (2 q') has the bits of h q', since halving is exact, and it is one
    multiplication a step instead of four a stage.
    """
    hq = 0.5 * h
    return (
        s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4],
        s[5] + h * k[5], s[6] + hq * k[6], s[7] + hq * k[7], s[8] + hq * k[8], s[9] + hq * k[9],
        s[10] + h * k[10], s[11] + h * k[11], s[12] + h * k[12], s[13], s[14], s[15], s[16],
    )  # fmt: skip


# RK4's weighted sum k1 + 2 k2 + 2 k3 + k4 is taken a stage at a time, in that order (the same
# operations as the one expression), so that a stage's derivative is dead once it is added: with
# four derivatives alive at the end the block loop spilled a fifth of its vector registers.
@partial(_njit_numpy_div, inline="llvm", python=False)
def _sum2(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """a + 2 b for the rigid body's 13 entries."""
    return (
        a[0] + 2.0 * b[0], a[1] + 2.0 * b[1], a[2] + 2.0 * b[2], a[3] + 2.0 * b[3], a[4] + 2.0 * b[4],
        a[5] + 2.0 * b[5], a[6] + 2.0 * b[6], a[7] + 2.0 * b[7], a[8] + 2.0 * b[8], a[9] + 2.0 * b[9],
        a[10] + 2.0 * b[10], a[11] + 2.0 * b[11], a[12] + 2.0 * b[12],
    )  # fmt: skip


@partial(_njit_numpy_div, inline="llvm", python=False)
def _sum1(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """a + b for the rigid body's 13 entries."""
    return (
        a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5], a[6] + b[6],
        a[7] + b[7], a[8] + b[8], a[9] + b[9], a[10] + b[10], a[11] + b[11], a[12] + b[12],
    )  # fmt: skip


@partial(_njit_numpy_div, inline="llvm", python=False)
def _sum2_lag(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """a + 2 b for 17-tuples."""
    return _with_rotors(
        _sum2(a, b), a[13] + 2.0 * b[13], a[14] + 2.0 * b[14], a[15] + 2.0 * b[15], a[16] + 2.0 * b[16]
    )


@partial(_njit_numpy_div, inline="llvm", python=False)
def _sum1_lag(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """a + b for 17-tuples."""
    return _with_rotors(_sum1(a, b), a[13] + b[13], a[14] + b[14], a[15] + b[15], a[16] + b[16])


@partial(_njit_numpy_div, inline="llvm", python=False)
def _rk4_finish(s: tuple[float, ...], h6: float, k: tuple[float, ...]) -> tuple[float, ...]:
    """s + h6 k for 17-tuples (k RK4's weighted sum), then the quaternion renormalised."""
    return _with_rotors(
        _rk4_finish_held(s, h6, k),
        s[13] + h6 * k[13],
        s[14] + h6 * k[14],
        s[15] + h6 * k[15],
        s[16] + h6 * k[16],
    )


@partial(_njit_numpy_div, inline="llvm", python=False)
def _rk4_finish_held(s: tuple[float, ...], h6: float, k: tuple[float, ...]) -> tuple[float, ...]:
    """:func:`_rk4_finish` for the rigid body (k at least a 13-tuple), the rotor thrusts s[13:17] held."""
    hq = 0.5 * h6  # k[6:10] sum 2 q' (see _axpy_held)
    x6 = s[6] + hq * k[6]
    x7 = s[7] + hq * k[7]
    x8 = s[8] + hq * k[8]
    x9 = s[9] + hq * k[9]
    n = math.sqrt(x6 * x6 + x7 * x7 + x8 * x8 + x9 * x9)
    return (
        s[0] + h6 * k[0], s[1] + h6 * k[1], s[2] + h6 * k[2], s[3] + h6 * k[3], s[4] + h6 * k[4],
        s[5] + h6 * k[5], x6 / n, x7 / n, x8 / n, x9 / n, s[10] + h6 * k[10], s[11] + h6 * k[11],
        s[12] + h6 * k[12], s[13], s[14], s[15], s[16],
    )  # fmt: skip


@partial(_njit_numpy_div, inline="always")
def lane_state(B: NDArray[np.float64], lane: int) -> tuple[float, ...]:
    """The state (17-tuple) of ``lane`` in block ``B``."""
    o = B_X * LANES + lane
    L = LANES
    return (
        B[o], B[o + L], B[o + 2 * L], B[o + 3 * L], B[o + 4 * L], B[o + 5 * L], B[o + 6 * L],
        B[o + 7 * L], B[o + 8 * L], B[o + 9 * L], B[o + 10 * L], B[o + 11 * L], B[o + 12 * L],
        B[o + 13 * L], B[o + 14 * L], B[o + 15 * L], B[o + 16 * L],
    )  # fmt: skip


@partial(_njit_numpy_div, inline="always")
def _store_state(B: NDArray[np.float64], lane: int, s: tuple[float, ...]) -> None:
    o = B_X * LANES + lane
    L = LANES
    B[o], B[o + L], B[o + 2 * L], B[o + 3 * L], B[o + 4 * L], B[o + 5 * L] = (
        s[0],
        s[1],
        s[2],
        s[3],
        s[4],
        s[5],
    )
    B[o + 6 * L], B[o + 7 * L], B[o + 8 * L], B[o + 9 * L] = s[6], s[7], s[8], s[9]
    B[o + 10 * L], B[o + 11 * L], B[o + 12 * L] = s[10], s[11], s[12]
    B[o + 13 * L], B[o + 14 * L], B[o + 15 * L], B[o + 16 * L] = s[13], s[14], s[15], s[16]


@partial(_njit_numpy_div, inline="always")
def lane_params(B: NDArray[np.float64], lane: int) -> tuple[float, ...]:
    """The vehicle parameters (PARAM_SIZE-tuple, ``P_*``) of ``lane`` in block ``B``."""
    o = B_P * LANES + lane
    L = LANES
    return (
        B[o], B[o + L], B[o + 2 * L], B[o + 3 * L], B[o + 4 * L], B[o + 5 * L], B[o + 6 * L],
        B[o + 7 * L], B[o + 8 * L], B[o + 9 * L], B[o + 10 * L], B[o + 11 * L], B[o + 12 * L],
        B[o + 13 * L], B[o + 14 * L],
    )  # fmt: skip


@partial(_njit_numpy_div, inline="always")
def _lane3(B: NDArray[np.float64], row: int, lane: int, frac: float) -> tuple[float, float, float]:
    """Rows ``row..row+2`` at the start of the interval plus ``frac`` of the way to the end rows.

    ``row`` is B_W0 or B_T0; the end values are the three rows after (B_W1, B_T1).
    """
    o = row * LANES + lane
    e = o + 3 * LANES
    L = LANES
    return (
        B[o] + frac * (B[e] - B[o]),
        B[o + L] + frac * (B[e + L] - B[o + L]),
        B[o + 2 * L] + frac * (B[e + 2 * L] - B[o + 2 * L]),
    )


def _integrator(held: bool) -> Any:
    """:func:`integrate_block`, or with ``held`` :func:`integrate_block_held`: ``held`` is a constant
    of the compiled function, so numba prunes the other branch before typing."""

    def integrate_block(B: NDArray[np.float64], n: int, n_steps: int, dt: float) -> None:
        L = LANES
        for lane in range(n):
            if held or B[(B_P + P_TAUM) * L + lane] <= 0.0:
                for i in range(4):
                    B[(B_X + 13 + i) * L + lane] = B[(B_F + i) * L + lane]
        span = n_steps * dt
        h, hh, h6 = dt, 0.5 * dt, dt / 6.0
        for step in range(n_steps):
            fa = step * dt / span
            fm = (step + 0.5) * dt / span
            fb = (step + 1) * dt / span
            for lane in range(n):  # the loop the compiler runs across SIMD lanes
                s = lane_state(B, lane)
                pp = lane_params(B, lane)
                wa, ta = _lane3(B, B_W0, lane, fa), _lane3(B, B_T0, lane, fa)
                wm, tm = _lane3(B, B_W0, lane, fm), _lane3(B, B_T0, lane, fm)
                wb, tb = _lane3(B, B_W0, lane, fb), _lane3(B, B_T0, lane, fb)
                if held:  # the rotors give the command all along: only the rigid body moves
                    k = _rhs_body(s, wa, ta, pp)
                    acc = k
                    k = _rhs_body(_axpy_held(s, hh, k), wm, tm, pp)
                    acc = _sum2(acc, k)
                    k = _rhs_body(_axpy_held(s, hh, k), wm, tm, pp)
                    acc = _sum2(acc, k)
                    k = _rhs_body(_axpy_held(s, h, k), wb, tb, pp)
                    _store_state(B, lane, _rk4_finish_held(s, h6, _sum1(acc, k)))
                else:
                    o = B_F * L + lane
                    fc = (B[o], B[o + L], B[o + 2 * L], B[o + 3 * L])
                    k = _rhs(s, fc, wa, ta, pp)
                    acc = k
                    k = _rhs(_axpy(s, hh, k), fc, wm, tm, pp)
                    acc = _sum2_lag(acc, k)
                    k = _rhs(_axpy(s, hh, k), fc, wm, tm, pp)
                    acc = _sum2_lag(acc, k)
                    k = _rhs(_axpy(s, h, k), fc, wb, tb, pp)
                    _store_state(B, lane, _rk4_finish(s, h6, _sum1_lag(acc, k)))

    integrate_block.__doc__ = _INTEGRATE_DOC + (_HELD_DOC if held else "")
    integrate_block.__name__ = integrate_block.__qualname__ = (
        "integrate_block_held" if held else "integrate_block"
    )
    return _njit_numpy_div(integrate_block)


_INTEGRATE_DOC = """Advance lanes ``0..n-1`` of block ``B`` (n <= LANES) by ``n_steps`` RK4 steps of ``dt`` s.

    Each lane holds the command (rows B_F) for the whole interval (the
    zero-order hold of the control period); its wind and torque disturbance go
    linearly from rows B_W0, B_T0 to B_W1, B_T1 across the interval, so each RK4
    stage sees a smooth input and keeps fourth order. With no motor lag the
    rotor thrusts are set to the command at once. Lanes are independent: a lane
    gives the same bits whichever other lanes fly beside it.
    """
_HELD_DOC = """
    For blocks whose lanes have no motor lag (``P_TAUM`` <= 0; the lag is not read): the rotor
    thrusts are set to the command and only the rigid body is stepped. The bits are
    :func:`integrate_block`'s: with no lag it steps each thrust by h * 0.0, which leaves a
    thrust as it is (a command is never -0.0 or NaN: ``mix_values`` clips it into [+0, fmax]).
    The lag's arithmetic is about a tenth of the RK4's.
    """
integrate_block = _integrator(False)
integrate_block_held = _integrator(True)


@partial(_njit_numpy_div, inline="always")
def pack_lane(
    B: NDArray[np.float64],
    lane: int,
    x: NDArray[np.float64],
    f_cmd: NDArray[np.float64],
    wind0: NDArray[np.float64],
    wind1: NDArray[np.float64],
    tau0: NDArray[np.float64],
    tau1: NDArray[np.float64],
    params: NDArray[np.float64],
) -> None:
    """Write one vehicle's state, command, disturbances and parameters into ``lane`` of ``B``."""
    L = LANES
    for i in range(STATE_SIZE):
        B[(B_X + i) * L + lane] = x[i]
    for i in range(4):
        B[(B_F + i) * L + lane] = f_cmd[i]
    for i in range(3):
        B[(B_W0 + i) * L + lane] = wind0[i]
        B[(B_W1 + i) * L + lane] = wind1[i]
        B[(B_T0 + i) * L + lane] = tau0[i]
        B[(B_T1 + i) * L + lane] = tau1[i]
    for i in range(PARAM_SIZE):
        B[(B_P + i) * L + lane] = params[i]


@_njit_numpy_div
def derivative(
    x: NDArray[np.float64],
    f_cmd: NDArray[np.float64],
    wind: NDArray[np.float64],
    tau_dist: NDArray[np.float64],
    params: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Time derivative of the state (17,) into ``out`` (the plant of ``integrate_block``, one vehicle).

    ``f_cmd`` (4,) N rotor thrust command; ``wind`` (3,) m/s world wind velocity;
    ``tau_dist`` (3,) N m body torque disturbance (the matched channel).
    """
    B = np.zeros(BLOCK_ROWS * LANES)
    pack_lane(B, 0, x, f_cmd, wind, wind, tau_dist, tau_dist, params)
    o = B_F * LANES
    fc = (B[o], B[o + LANES], B[o + 2 * LANES], B[o + 3 * LANES])
    k = _rhs(lane_state(B, 0), fc, _lane3(B, B_W0, 0, 0.0), _lane3(B, B_T0, 0, 0.0), lane_params(B, 0))
    for i in range(STATE_SIZE):
        out[i] = 0.5 * k[i] if 6 <= i < 10 else k[i]  # _rhs gives 2 q'


@_njit_numpy_div
def integrate(
    x: NDArray[np.float64],
    f_cmd: NDArray[np.float64],
    n_steps: int,
    dt: float,
    wind0: NDArray[np.float64],
    wind1: NDArray[np.float64],
    tau0: NDArray[np.float64],
    tau1: NDArray[np.float64],
    params: NDArray[np.float64],
) -> None:
    """Advance ``x`` (17,) in place by ``n_steps`` classical RK4 steps of ``dt`` seconds.

    One vehicle through :func:`integrate_block` (see there: command held, wind
    and torque disturbance linear from ``*0`` to ``*1`` across the interval).
    """
    B = np.zeros(BLOCK_ROWS * LANES)
    pack_lane(B, 0, x, f_cmd, wind0, wind1, tau0, tau1, params)
    integrate_block(B, 1, n_steps, dt)
    s = lane_state(B, 0)
    for i in range(STATE_SIZE):
        x[i] = s[i]


def initial_state(
    position: NDArray[np.float64] | tuple[float, float, float],
    velocity: NDArray[np.float64] | tuple[float, float, float] = (0.0, 0.0, 0.0),
    euler: NDArray[np.float64] | tuple[float, float, float] = (0.0, 0.0, 0.0),
    rates: NDArray[np.float64] | tuple[float, float, float] = (0.0, 0.0, 0.0),
    rotor_thrust: float = 0.0,
) -> NDArray[np.float64]:
    """Build a state vector (17,) from position m, velocity m/s, ZYX Euler rad, body rates rad/s."""
    x = np.zeros(STATE_SIZE)
    x[IP] = position
    x[IV] = velocity
    # a one-off call from Python: the Python body gives the same bits (libm's sin and cos, the
    # same products) without compiling it and numpy's allocator for the first run
    x[IQ] = getattr(quat_from_euler, "py_func", quat_from_euler)(
        float(euler[0]), float(euler[1]), float(euler[2])
    )
    x[IW] = rates
    x[IF] = rotor_thrust
    return x
