"""The controller interface: ``reset()`` and one hot method, ``update(t, x, ref)``.

Every controller shares the paper's altitude (eq 11-12) and yaw (eq 14) loops
and differs only in how it turns the horizontal tracking errors into roll and
pitch torques.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from stviz.control import laws
from stviz.control.gains import Gains
from stviz.model import VehicleParams, euler_from_quat, euler_rates
from stviz.reference import RefSample


@dataclass(frozen=True)
class Command:
    """One control sample, held for a control period.

    ``thrust`` N; ``torque`` (3,) N m body (roll, pitch, yaw);
    ``s`` (2,) the sliding variable of eq 30 for x and y (m/s^3), computed on
    the super-twisting surface for every controller so they can be compared.
    """

    thrust: float
    torque: NDArray[np.float64]
    s: NDArray[np.float64]


@dataclass(frozen=True)
class Observation:
    """What the horizontal laws see, in the heading frame (yaw removed).

    ``errors`` (2, 4): e1..e4 for x then y (m, m/s, m/s^2, m/s^3);
    ``angle``, ``angle_rate`` (2,): pitch for x, roll for y (rad, rad/s);
    ``ref_acc`` (2,) m/s^2 reference acceleration in the heading frame.
    """

    euler: tuple[float, float, float]
    rates: tuple[float, float, float]
    errors: NDArray[np.float64]
    angle: tuple[float, float]
    angle_rate: tuple[float, float]
    ref_acc: tuple[float, float]


def observe(x: NDArray[np.float64], ref: RefSample, g: float) -> Observation:
    """Errors and attitude of state ``x`` (17,) against ``ref``, for gravity ``g`` m/s^2."""
    roll, pitch, yaw = euler_from_quat(x[6], x[7], x[8], x[9])
    droll, dpitch, dyaw = euler_rates(roll, pitch, x[10], x[11], x[12])
    c, s = math.cos(yaw), math.sin(yaw)

    def heading(vx: float, vy: float) -> tuple[float, float]:
        return c * vx + s * vy, -s * vx + c * vy

    ep = heading(x[0] - ref.pos[0], x[1] - ref.pos[1])
    ev = heading(x[3] - ref.vel[0], x[4] - ref.vel[1])
    ra = heading(ref.acc[0], ref.acc[1])
    rj = heading(ref.jerk[0], ref.jerk[1])
    angle = (pitch, roll)
    angle_rate = (dpitch, droll)
    errors = np.empty((2, 4))
    for i, sigma in enumerate((laws.SIGMA_X, laws.SIGMA_Y)):
        errors[i] = laws.axis_errors(sigma, g, ep[i], ev[i], angle[i], angle_rate[i], 0.0, 0.0, ra[i], rj[i])
    return Observation((roll, pitch, yaw), (droll, dpitch, dyaw), errors, angle, angle_rate, ra)


#: length of a controller's state vector, the layout the compiled kernel keeps per vehicle
STATE_SLOTS = 4


@dataclass(frozen=True)
class Tunable:
    """One gain an optimizer may move: a dotted preset key and its search bounds.

    ``log``: search on a log scale (gains spanning decades). ``stviz tune`` gives
    every controller the same optimizer, budget, cost and limits over its own list.
    """

    key: str
    lo: float
    hi: float
    log: bool = True


def axis_tunables(table: str, bounds: dict[str, tuple[float, float]]) -> tuple[Tunable, ...]:
    """The same bounds on the x and y tables of ``table`` (``{field: (lo, hi)}``)."""
    return tuple(
        Tunable(f"{table}.{axis}.{k}", lo, hi) for axis in ("x", "y") for k, (lo, hi) in bounds.items()
    )


class Controller(ABC):
    """Base of all controllers: altitude and yaw loops, surface diagnostics.

    Subclasses implement :meth:`horizontal`, returning the (x, y) axis torques,
    i.e. (pitch torque, roll torque) in N m.
    """

    name: ClassVar[str]
    label: ClassVar[str]
    summary: ClassVar[str]
    #: the gains ``stviz tune`` searches for this controller (altitude and yaw loops are shared: not tuned)
    tunable: ClassVar[tuple[Tunable, ...]] = ()

    def __init__(self, gains: Gains, params: VehicleParams, period: float) -> None:
        self.params = params
        self.period = period
        self.gains = gains
        self.reset()

    def set_gains(self, gains: Gains) -> None:
        """Change gains live; controller state (integrals) is kept."""
        self.gains = gains

    def reset(self) -> None:
        """Clear controller state (integrals). Called on reset and on a controller switch."""

    def state_vector(self) -> list[float]:
        """The controller's state (integrals) in the kernel's layout, STATE_SLOTS long (zeros if none)."""
        return [0.0] * STATE_SLOTS

    @abstractmethod
    def horizontal(self, obs: Observation, thrust: float) -> tuple[float, float]:
        """(x-axis torque on pitch, y-axis torque on roll) in N m, at collective ``thrust`` N."""

    def surface_gains(self, axis: int) -> tuple[float, float, float]:
        st = self.gains.super_twisting.x if axis == 0 else self.gains.super_twisting.y
        return st.k1, st.k2, st.k3

    def kappa(self, axis: int) -> float:
        """Input gain of s' (eq 21): sigma g / I, in (m/s^4)/(N m): a torque tau moves s' by kappa tau."""
        ixx, iyy, _ = self.params.inertia
        if axis == 0:
            return laws.SIGMA_X * self.params.gravity / iyy
        return laws.SIGMA_Y * self.params.gravity / ixx

    def update(self, t: float, x: NDArray[np.float64], ref: RefSample) -> Command:
        """Control sample at time t (s) for state ``x`` (17,)."""
        p = self.params
        obs = observe(x, ref, p.gravity)
        roll, pitch, yaw = obs.euler
        alt = self.gains.altitude
        thrust = laws.altitude_thrust(p.mass, p.gravity, x[2], x[5], ref.pos[2], alt.kp, alt.kd, roll, pitch)
        yg = self.gains.yaw
        tau_z = laws.yaw_torque(yg.a1, yg.a2, yaw, obs.rates[2], ref.yaw)
        tau_xaxis, tau_yaxis = self.horizontal(obs, thrust)
        s = np.empty(2)
        for axis in range(2):
            e = obs.errors[axis]
            s[axis] = laws.sliding_variable(e[0], e[1], e[2], e[3], *self.surface_gains(axis))
        return Command(thrust, np.array([tau_yaxis, tau_xaxis, tau_z]), s)
