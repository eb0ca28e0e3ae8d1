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


def _njit_numpy_div(func: Any, inline: str = "never") -> Any:
    """``njit`` with numpy's float division semantics (x / 0 -> inf or nan, no zero check).

    For the hot array functions (derivative, integrate, mixing): numba's default
    Python error model checks every division for zero, and the exception path
    that check needs also keeps numba from pruning the atomic reference counting
    of every array argument; together ~3x in the RK4 loop. No divisor here is
    zero for valid parameters and a finite state (n dt > 0, the norm of a unit
    quaternion, mass, inertia, arm, yaw coefficient > 0); a state gone NaN or
    infinite is what the simulation's divergence check reports.
    ``inline="always"`` inlines the function into its compiled callers.
    """
    if not JIT_ACTIVE:
        return func
    import numba

    return numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline=inline)(func)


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
def euler_from_quat(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """Unit quaternion -> ZYX Euler (roll, pitch, yaw) in rad; pitch in [-pi/2, pi/2]."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sp = 2.0 * (qw * qy - qz * qx)
    sp = min(1.0, max(-1.0, sp))
    pitch = math.asin(sp)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@njit
def euler_rates(roll: float, pitch: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """Body rates (p, q, r) rad/s -> ZYX Euler rates (roll', pitch', yaw') rad/s."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    cp = cp if abs(cp) > 1e-6 else math.copysign(1e-6, cp)
    tp = math.sin(pitch) / cp
    droll = p + (q * sr + r * cr) * tp
    dpitch = q * cr - r * sr
    dyaw = (q * sr + r * cr) / cp
    return droll, dpitch, dyaw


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
    arm = params[P_ARM]
    d = params[P_YAW]
    fmax = params[P_FMAX]
    a = 0.5 * (thrust + tau_z / d)  # f1 + f3
    b = 0.5 * (thrust - tau_z / d)  # f2 + f4
    f[0] = 0.5 * (a - tau_x / arm)
    f[2] = 0.5 * (a + tau_x / arm)
    f[1] = 0.5 * (b + tau_y / arm)
    f[3] = 0.5 * (b - tau_y / arm)
    for i in range(4):
        f[i] = min(fmax, max(0.0, f[i]))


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
@_njit_numpy_div
def derivative(
    x: NDArray[np.float64],
    f_cmd: NDArray[np.float64],
    wind: NDArray[np.float64],
    tau_dist: NDArray[np.float64],
    params: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Time derivative of the state (17,) into ``out``.

    ``f_cmd`` (4,) N rotor thrust command; ``wind`` (3,) m/s world wind velocity;
    ``tau_dist`` (3,) N m body torque disturbance (the matched channel).
    """
    inv_m = params[P_INV_MASS]
    g = params[P_G]
    ixx, iyy, izz = params[P_IXX], params[P_IYY], params[P_IZZ]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    # RK4 stages see |q| = 1 + O(dt^2): divide R(q)'s z column by |q|^2, one division, no sqrt
    inv_n2 = 1.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
    p, q, r = x[10], x[11], x[12]

    u, tx, ty, tz = rotor_wrench(x[13], x[14], x[15], x[16], params)

    # body z axis in world = third column of R(q)
    bzx = 2.0 * (qx * qz + qw * qy) * inv_n2
    bzy = 2.0 * (qy * qz - qw * qx) * inv_n2
    bzz = (qw * qw - qx * qx - qy * qy + qz * qz) * inv_n2

    # air-relative drag: the wind force of DESIGN §5
    rvx, rvy, rvz = wind[0] - x[3], wind[1] - x[4], wind[2] - x[5]
    c = params[P_CLIN] + params[P_CQUAD] * math.sqrt(rvx * rvx + rvy * rvy + rvz * rvz)

    out[0], out[1], out[2] = x[3], x[4], x[5]
    out[3] = (u * bzx + c * rvx) * inv_m
    out[4] = (u * bzy + c * rvy) * inv_m
    out[5] = (u * bzz + c * rvz) * inv_m - g

    out[6] = 0.5 * (-qx * p - qy * q - qz * r)
    out[7] = 0.5 * (qw * p + qy * r - qz * q)
    out[8] = 0.5 * (qw * q - qx * r + qz * p)
    out[9] = 0.5 * (qw * r + qx * q - qy * p)

    # J w' = tau + tau_dist - w x J w   (gyroscopic term stays in the plant)
    out[10] = (tx + tau_dist[0] - (q * izz * r - r * iyy * q)) * params[P_INV_IXX]
    out[11] = (ty + tau_dist[1] - (r * ixx * p - p * izz * r)) * params[P_INV_IYY]
    out[12] = (tz + tau_dist[2] - (p * iyy * q - q * ixx * p)) * params[P_INV_IZZ]

    taum = params[P_TAUM]
    for i in range(4):
        out[13 + i] = (f_cmd[i] - x[13 + i]) / taum if taum > 0.0 else 0.0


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
    """Advance ``x`` in place by ``n_steps`` classical RK4 steps of ``dt`` seconds.

    The command is held (zero-order hold of the control period). Wind and
    torque disturbance vary linearly from ``*0`` to ``*1`` across the interval,
    so each RK4 stage sees a smooth input and keeps fourth order.
    With no motor lag the rotor thrusts are set to the command at once.
    """
    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    xt = np.empty(17)
    w = np.empty(3)
    td = np.empty(3)
    integrate_into(x, f_cmd, n_steps, dt, wind0, wind1, tau0, tau1, params, k1, k2, k3, k4, xt, w, td)


@partial(_njit_numpy_div, inline="always")
def integrate_into(
    x: NDArray[np.float64],
    f_cmd: NDArray[np.float64],
    n_steps: int,
    dt: float,
    wind0: NDArray[np.float64],
    wind1: NDArray[np.float64],
    tau0: NDArray[np.float64],
    tau1: NDArray[np.float64],
    params: NDArray[np.float64],
    k1: NDArray[np.float64],
    k2: NDArray[np.float64],
    k3: NDArray[np.float64],
    k4: NDArray[np.float64],
    xt: NDArray[np.float64],
    w: NDArray[np.float64],
    td: NDArray[np.float64],
) -> None:
    """:func:`integrate` with caller-owned scratch: ``k1..k4``, ``xt`` (17,), ``w``, ``td`` (3,).

    For loops that integrate many periods: no allocation, and separate arrays
    rather than views of one buffer. Inlined into compiled callers: a call
    costs two atomic reference counts per array argument.
    """
    if params[P_TAUM] <= 0.0:
        for i in range(4):
            x[13 + i] = f_cmd[i]
    span = n_steps * dt
    for step in range(n_steps):
        for stage in range(4):
            if stage == 0:
                frac = step * dt / span
            elif stage == 3:
                frac = (step + 1) * dt / span
            else:
                frac = (step + 0.5) * dt / span
            for j in range(3):
                w[j] = wind0[j] + frac * (wind1[j] - wind0[j])
                td[j] = tau0[j] + frac * (tau1[j] - tau0[j])
            if stage == 0:
                derivative(x, f_cmd, w, td, params, k1)
                for i in range(17):
                    xt[i] = x[i] + 0.5 * dt * k1[i]
            elif stage == 1:
                derivative(xt, f_cmd, w, td, params, k2)
                for i in range(17):
                    xt[i] = x[i] + 0.5 * dt * k2[i]
            elif stage == 2:
                derivative(xt, f_cmd, w, td, params, k3)
                for i in range(17):
                    xt[i] = x[i] + dt * k3[i]
            else:
                derivative(xt, f_cmd, w, td, params, k4)
        for i in range(17):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        for i in range(6, 10):
            x[i] /= n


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
    x[IQ] = quat_from_euler(float(euler[0]), float(euler[1]), float(euler[2]))
    x[IW] = rates
    x[IF] = rotor_thrust
    return x
