"""The controller interface: ``reset()`` and one hot method, ``update(t, x, ref)``.

Every controller shares the paper's altitude (eq 11-12) and yaw (eq 14) loops
(:meth:`Controller.altitude`, :meth:`Controller.yaw`, which a subclass may
override) and differs in how it turns the horizontal tracking errors into roll
and pitch torques (:meth:`Controller.horizontal`).

Plug-in controllers (``stviz.plugins``) subclass the same class: they declare
``tunables`` (gain -> (min, max, default, unit)), read the values in force as
``self.gain[name]``, and may write ``horizontal(obs)`` without the thrust.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from stviz.control import laws
from stviz.control.gains import Gains
from stviz.model import VehicleParams, attitude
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
    ``ref_acc`` (2,) m/s^2 reference acceleration in the heading frame;
    ``cos_tilt``: cos(roll) cos(pitch), what the altitude loop divides by.
    """

    euler: tuple[float, float, float]
    rates: tuple[float, float, float]
    errors: NDArray[np.float64]
    angle: tuple[float, float]
    angle_rate: tuple[float, float]
    ref_acc: tuple[float, float]
    cos_tilt: float


def observe(x: NDArray[np.float64], ref: RefSample, g: float) -> Observation:
    """Errors and attitude of state ``x`` (17,) against ``ref``, for gravity ``g`` m/s^2."""
    roll, pitch, yaw, droll, dpitch, dyaw, c, s, tan_roll, tan_pitch, cos_tilt = attitude(
        x[6], x[7], x[8], x[9], x[10], x[11], x[12]
    )

    def heading(vx: float, vy: float) -> tuple[float, float]:
        return c * vx + s * vy, -s * vx + c * vy

    ep = heading(x[0] - ref.pos[0], x[1] - ref.pos[1])
    ev = heading(x[3] - ref.vel[0], x[4] - ref.vel[1])
    ra = heading(ref.acc[0], ref.acc[1])
    rj = heading(ref.jerk[0], ref.jerk[1])
    angle = (pitch, roll)
    angle_rate = (dpitch, droll)
    tan_angle = (tan_pitch, tan_roll)
    errors = np.empty((2, 4))
    for i, sigma in enumerate((laws.SIGMA_X, laws.SIGMA_Y)):
        errors[i] = laws.axis_errors(
            sigma, g, ep[i], ev[i], tan_angle[i], angle_rate[i], 0.0, 0.0, ra[i], rj[i]
        )
    return Observation((roll, pitch, yaw), (droll, dpitch, dyaw), errors, angle, angle_rate, ra, cos_tilt)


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


#: a plug-in controller's gain: (min, max, default, unit)
TunableSpec = tuple[float, float, float, str]


class Controller(ABC):
    """Base of all controllers: altitude and yaw loops, surface diagnostics.

    Subclasses implement :meth:`horizontal`, returning the (x, y) axis torques,
    i.e. (pitch torque, roll torque) in N m, from the :class:`Observation`;
    ``horizontal(obs)`` or ``horizontal(obs, thrust)`` (the collective thrust, N,
    is also ``self.thrust``).
    """

    name: ClassVar[str]
    label: ClassVar[str]
    summary: ClassVar[str]
    #: the gains ``stviz tune`` searches for this controller (altitude and yaw loops are shared: not tuned)
    tunable: ClassVar[tuple[Tunable, ...]] = ()
    #: a plug-in controller's own gains, gain -> (min, max, default, unit): its dashboard sliders, its
    #: ``[controllers.NAME]`` preset table, and (as ``controllers.NAME.gain``) ``tunable`` for tune and sweep
    tunables: ClassVar[dict[str, TunableSpec]] = {}
    _takes_thrust: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        n_args = len(inspect.signature(cls.horizontal).parameters)
        cls._takes_thrust = n_args >= 3  # (self, obs, thrust) or (self, obs)
        if "tunables" in cls.__dict__ and isinstance(getattr(cls, "name", None), str):
            cls.tunable = tuple(
                Tunable(f"controllers.{cls.name}.{k}", float(lo), float(hi), log=lo > 0 and hi >= 10 * lo)
                for k, (lo, hi, *_rest) in cls.tunables.items()
            )

    def __init__(self, gains: Gains, params: VehicleParams, period: float) -> None:
        self.params = params
        self.period = period
        self.thrust = params.mass * params.gravity
        self.t = 0.0  #: s, the time of the sample being computed (set by update)
        self.set_gains(gains)
        self.reset()

    def set_gains(self, gains: Gains) -> None:
        """Change gains live; controller state (integrals) is kept. ``self.gain``: this controller's
        ``tunables`` in force (the preset's ``[controllers.NAME]`` values over the defaults)."""
        self.gains = gains
        self.gain = {k: float(spec[2]) for k, spec in self.tunables.items()} | gains.controllers.of(self.name)

    def reset(self) -> None:
        """Clear controller state (integrals). Called on reset and on a controller switch."""

    def state_vector(self) -> list[float]:
        """The controller's state (integrals) in the kernel's layout, STATE_SLOTS long (zeros if none)."""
        return [0.0] * STATE_SLOTS

    @abstractmethod
    def horizontal(self, obs: Observation, thrust: float) -> tuple[float, float]:
        """(x-axis torque on pitch, y-axis torque on roll) in N m, at collective ``thrust`` N."""

    def altitude(self, x: NDArray[np.float64], ref: RefSample, obs: Observation) -> float:
        """Collective thrust (N) for state ``x`` (17,): the paper's altitude PD (eq 11-12)."""
        p, alt = self.params, self.gains.altitude
        return laws.altitude_thrust(p.mass, p.gravity, x[2], x[5], ref.pos[2], alt.kp, alt.kd, obs.cos_tilt)

    def yaw(self, obs: Observation, ref: RefSample) -> float:
        """Yaw torque (N m): the paper's yaw PD (eq 14)."""
        yg = self.gains.yaw
        return laws.yaw_torque(yg.a1, yg.a2, obs.euler[2], obs.rates[2], ref.yaw)

    def surface(self, axis: int, plain: float) -> float:
        """The sliding variable this controller reports for ``axis`` in the trace: the plain surface
        of eq 30 (``plain``) unless the law slides on another one (super-twisting's integral surface)."""
        return plain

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
        self.t = t
        obs = observe(x, ref, self.params.gravity)
        thrust = self.thrust = self.altitude(x, ref, obs)
        tau_z = self.yaw(obs, ref)
        if self._takes_thrust:
            tau_xaxis, tau_yaxis = self.horizontal(obs, thrust)
        else:
            tau_xaxis, tau_yaxis = self.horizontal(obs)  # type: ignore[call-arg]
        s = np.empty(2)
        for axis in range(2):
            e = obs.errors[axis]
            s[axis] = self.surface(
                axis, laws.sliding_variable(e[0], e[1], e[2], e[3], *self.surface_gains(axis))
            )
        return Command(thrust, np.array([tau_yaxis, tau_xaxis, tau_z]), s)
