"""What the controllers see and believe: sensor noise, position hold, latency, a wrong model.

The plant keeps the true state and ``[vehicle]``; the controllers see a
*measured state* and believe ``[controller_model]``. One function,
:func:`measure`, builds the measured state for both engines (the compiled
kernel and ``Simulation(engine="reference")``), so they stay bit-identical:

- position: true position plus noise (``position_std`` m), sampled only when a
  position update arrives (``position_rate_hz``; 0 = at every control instant)
  and held, noise included, until the next one (a GPS fix);
- velocity plus noise (``velocity_std`` m/s, world frame);
- attitude: the true ZYX Euler angles plus noise (``attitude_std_deg``), made a
  quaternion again (``stviz.model.quat_from_euler``);
- body rates plus noise (``rate_std_deg`` deg/s); rotor states copied;
- latency: the controller at instant k gets the measurement of instant k - D,
  D = round(latency / control period) whole periods (before the first instant,
  the first measurement), from a ring buffer in the vehicle's sensor state.

Noise is standard normals drawn once per seed for the control instants
(:func:`sensor_noise`, its own stream of ``sim.seed``, not the wind's) and
scaled by the stds, so every controller of a comparison sees one realisation.
With every setting at zero the controllers get the true state itself
(:func:`sensors_active` is false and nothing here runs).

Packed layouts: the controller-side settings ``SIDE_*`` (:func:`pack_model`, one
row per vehicle) and the persistent sensor state ``SS_*`` (:func:`sensor_state`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz._jit import njit
from stviz.fields import param
from stviz.model import VehicleParams, euler_from_quat, quat_from_euler

#: most latency a preset may ask for (ms): the ring buffer holds that many control periods
MAX_LATENCY_MS = 500.0


@dataclass(frozen=True)
class SensorSettings:
    """The ``[sensors]`` table: noise stds, the position update rate and the latency. 0 = ideal."""

    position_std: float = param(0.0, "m", "position noise std (per axis)", ge=0.0, le=100.0)
    velocity_std: float = param(0.0, "m/s", "velocity noise std (per axis)", ge=0.0, le=100.0)
    attitude_std_deg: float = param(0.0, "deg", "roll, pitch, yaw noise std", ge=0.0, le=30.0)
    rate_std_deg: float = param(0.0, "deg/s", "body rate noise std", ge=0.0, le=1000.0)
    position_rate_hz: float = param(
        0.0,
        "Hz",
        "position updates per second, held between them (0 = every control instant)",
        ge=0.0,
        le=1e4,
    )
    latency_ms: float = param(
        0.0,
        "ms",
        "computation and transport delay, rounded to whole control periods",
        ge=0.0,
        le=MAX_LATENCY_MS,
    )

    @property
    def noisy(self) -> bool:
        """Whether any noise std is nonzero (then noise is drawn)."""
        return any(
            v > 0.0 for v in (self.position_std, self.velocity_std, self.attitude_std_deg, self.rate_std_deg)
        )

    def delay_periods(self, period: float) -> int:
        """The latency in whole control periods of ``period`` s: D = round(latency / period)."""
        return int(round(self.latency_ms / 1000.0 / period))

    def active(self) -> bool:
        """Whether the controllers see anything but the true state."""
        return self.noisy or self.position_rate_hz > 0.0 or self.latency_ms > 0.0


@dataclass(frozen=True)
class ControllerModel:
    """The ``[controller_model]`` table: the mass and inertia the controllers believe (default: the vehicle's)."""

    mass: float | None = param(
        None, "kg", "mass the controllers believe (default: vehicle.mass)", gt=0.0, le=100.0
    )
    inertia: tuple[float, float, float] | None = param(
        None, "kg m^2", "inertia the controllers believe (default: vehicle.inertia)", gt=0.0, le=100.0
    )

    def believed(self, vehicle: VehicleParams) -> VehicleParams:
        """``vehicle`` with this model's mass and inertia: what the Python controllers are built with."""
        from dataclasses import replace

        return replace(
            vehicle,
            mass=vehicle.mass if self.mass is None else self.mass,
            inertia=vehicle.inertia if self.inertia is None else self.inertia,
        )


def controller_side(
    vehicle: VehicleParams, model: ControllerModel, sensors: SensorSettings, period: float
) -> dict[str, Any] | None:
    """What the controllers see and believe, for a run's summary (None: the true state and model).

    ``latency_effective_ms`` is the latency flown: rounded to whole control periods.
    """
    believed = model.believed(vehicle)
    wrong = believed.mass != vehicle.mass or believed.inertia != vehicle.inertia
    if not sensors.active() and not wrong:
        return None
    d = sensors.delay_periods(period)
    return {
        "sensors": {
            **{f.name: getattr(sensors, f.name) for f in fields(sensors)},
            "delay_periods": d,
            "latency_effective_ms": round(d * period * 1000.0, 9),
        },
        "controller_model": {"mass": believed.mass, "inertia": list(believed.inertia)},
        "vehicle": {"mass": vehicle.mass, "inertia": list(vehicle.inertia)},
    }


def describe(side: dict[str, Any] | None) -> str | None:
    """One line for ``stviz run``'s table: what differs from the true state and model."""
    if side is None:
        return None
    s, m, v = side["sensors"], side["controller_model"], side["vehicle"]
    parts = []
    if s["position_std"] or s["position_rate_hz"]:
        held = f" held at {s['position_rate_hz']:g} Hz" if s["position_rate_hz"] else ""
        parts.append(f"position std {s['position_std']:g} m{held}")
    for key, label, unit in (("velocity_std", "velocity", "m/s"), ("attitude_std_deg", "attitude", "deg"),
                             ("rate_std_deg", "rates", "deg/s")):  # fmt: skip
        if s[key]:
            parts.append(f"{label} std {s[key]:g} {unit}")
    if s["latency_ms"]:
        parts.append(
            f"latency {s['latency_ms']:g} ms flown as {s['delay_periods']} control periods "
            f"= {s['latency_effective_ms']:g} ms"
        )
    if m != v:
        parts.append(
            f"controllers believe mass {m['mass']:g} kg, inertia {m['inertia']} (vehicle: {v['mass']:g} kg, {v['inertia']})"
        )
    return "controller side: " + "; ".join(parts)


# --- controller-side settings, one row per vehicle ------------------------------------
SIDE_MASS, SIDE_IXX, SIDE_IYY, SIDE_IZZ = range(4)  #: the believed model (kg, kg m^2)
SIDE_ON = 4  #: 1.0 when the controllers see a measured state, 0.0 for the true one
SIDE_POS_STD, SIDE_VEL_STD, SIDE_ATT_STD, SIDE_RATE_STD = range(5, 9)  #: m, m/s, rad, rad/s
SIDE_POS_RATE = 9  #: position updates per second (0 = every instant)
SIDE_DELAY = 10  #: latency in whole control periods D
SIDE_SIZE = 11

# --- persistent sensor state, one row per vehicle -------------------------------------
SS_INIT = 0  #: 0 until the first measurement, then 1
SS_HELD = 1  #: the held position measurement (3)
SS_RING = 4  #: ring buffer: D + 1 measurements of MEAS_SIZE values (position, velocity, quaternion, rates)
MEAS_SIZE = 13
#: columns of the noise draws: position (3), velocity (3), attitude (3), rates (3)
NOISE_SIZE = 12
#: the spawn key of the sensor noise's stream of ``sim.seed`` (the wind draws from ``sim.seed`` itself)
SENSOR_STREAM = 1


def pack_model(
    vehicle: VehicleParams, model: ControllerModel, sensors: SensorSettings, period: float
) -> NDArray[np.float64]:
    """Controller-side settings (SIDE_SIZE,) indexed by ``SIDE_*``, for control period ``period`` s."""
    believed = model.believed(vehicle)
    m = np.zeros(SIDE_SIZE)
    m[SIDE_MASS] = believed.mass
    m[SIDE_IXX], m[SIDE_IYY], m[SIDE_IZZ] = believed.inertia
    m[SIDE_ON] = 1.0 if sensors.active() else 0.0
    m[SIDE_POS_STD], m[SIDE_VEL_STD] = sensors.position_std, sensors.velocity_std
    m[SIDE_ATT_STD], m[SIDE_RATE_STD] = (
        math.radians(sensors.attitude_std_deg),
        math.radians(sensors.rate_std_deg),
    )
    m[SIDE_POS_RATE] = sensors.position_rate_hz
    m[SIDE_DELAY] = sensors.delay_periods(period)
    return m


def model_from_params(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Settings (N, SIDE_SIZE) for vehicles ``P`` (N, PARAM_SIZE): the true model, sensors off."""
    from stviz.model import P_IXX, P_IYY, P_IZZ, P_MASS

    P = np.atleast_2d(P)
    m = np.zeros((P.shape[0], SIDE_SIZE))
    m[:, SIDE_MASS], m[:, SIDE_IXX], m[:, SIDE_IYY], m[:, SIDE_IZZ] = (
        P[:, P_MASS],
        P[:, P_IXX],
        P[:, P_IYY],
        P[:, P_IZZ],
    )
    return m


def sensor_state(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """A fresh sensor state (N, width) for settings ``M`` (N, SIDE_SIZE): room for the longest delay."""
    M = np.atleast_2d(M)
    delay = int(M[:, SIDE_DELAY].max()) if M.shape[0] and M[:, SIDE_ON].any() else 0
    return np.zeros((M.shape[0], SS_RING + (delay + 1) * MEAS_SIZE))


def check_state_width(M: NDArray[np.float64], SS: NDArray[np.float64]) -> None:
    """Refuse a sensor state too narrow for the delays of ``M`` (the compiled loop does not check)."""
    delays = M[:, SIDE_DELAY][M[:, SIDE_ON] != 0.0]
    if delays.size and SS.shape[1] < SS_RING + (int(delays.max()) + 1) * MEAS_SIZE:
        raise ValueError(
            f"sensor state of width {SS.shape[1]} too narrow for a delay of {int(delays.max())} periods"
        )


@lru_cache(maxsize=16)
def noise_draw(seed: int, n: int) -> NDArray[np.float64]:
    """Standard normals (n, NOISE_SIZE) of ``seed``'s sensor stream, read-only (the last few kept)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SENSOR_STREAM,)))
    out = rng.standard_normal((n, NOISE_SIZE))
    out.flags.writeable = False
    return out


def sensor_noise(sensors: SensorSettings, seed: int, n: int) -> NDArray[np.float64]:
    """Standard normals (n, NOISE_SIZE) for control instants 0..n-1, from ``seed``'s sensor stream.

    Read-only and shared (kept for the last few seeds); one row of zeros when no std is nonzero.
    """
    if not sensors.noisy:
        return np.zeros((1, NOISE_SIZE))
    return noise_draw(int(seed), int(n))


@njit
def measure(
    x: tuple[float, ...],
    M: NDArray[np.float64],
    SS: NDArray[np.float64],
    noise: NDArray[np.float64],
    k: int,
    period: float,
) -> tuple[float, ...]:
    """The measured state (17-tuple) the controller uses at control instant ``k``.

    ``x`` the true state (17-tuple); ``M`` (SIDE_SIZE,) settings; ``SS`` the
    vehicle's sensor state, updated in place (zeros before the first call);
    ``noise`` (K, NOISE_SIZE) standard normals, row min(k, K - 1) for instant k;
    ``period`` s. See the module docstring for what each part does.
    """
    kk = min(k, noise.shape[0] - 1)
    first = SS[SS_INIT] == 0.0
    rate = M[SIDE_POS_RATE]
    fresh = first or rate <= 0.0
    if not fresh:  # a position update arrived since the last instant
        fresh = math.floor(k * period * rate + 1e-9) != math.floor((k - 1) * period * rate + 1e-9)
    if fresh:
        sp = M[SIDE_POS_STD]
        if sp > 0.0:
            SS[SS_HELD], SS[SS_HELD + 1] = x[0] + sp * noise[kk, 0], x[1] + sp * noise[kk, 1]
            SS[SS_HELD + 2] = x[2] + sp * noise[kk, 2]
        else:
            SS[SS_HELD], SS[SS_HELD + 1], SS[SS_HELD + 2] = x[0], x[1], x[2]
    p0, p1, p2 = SS[SS_HELD], SS[SS_HELD + 1], SS[SS_HELD + 2]
    sv = M[SIDE_VEL_STD]
    v0, v1, v2 = x[3], x[4], x[5]
    if sv > 0.0:
        v0, v1, v2 = v0 + sv * noise[kk, 3], v1 + sv * noise[kk, 4], v2 + sv * noise[kk, 5]
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    sa = M[SIDE_ATT_STD]
    if sa > 0.0:
        roll, pitch, yaw = euler_from_quat(q0, q1, q2, q3)
        q = quat_from_euler(roll + sa * noise[kk, 6], pitch + sa * noise[kk, 7], yaw + sa * noise[kk, 8])
        q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    w0, w1, w2 = x[10], x[11], x[12]
    sr = M[SIDE_RATE_STD]
    if sr > 0.0:
        w0, w1, w2 = w0 + sr * noise[kk, 9], w1 + sr * noise[kk, 10], w2 + sr * noise[kk, 11]
    d = int(M[SIDE_DELAY])
    if d > 0:
        size = d + 1
        if first:  # before the first instant: the first measurement
            for j in range(size):
                o = SS_RING + j * MEAS_SIZE
                SS[o], SS[o + 1], SS[o + 2], SS[o + 3], SS[o + 4], SS[o + 5] = p0, p1, p2, v0, v1, v2
                SS[o + 6], SS[o + 7], SS[o + 8], SS[o + 9] = q0, q1, q2, q3
                SS[o + 10], SS[o + 11], SS[o + 12] = w0, w1, w2
        o = SS_RING + (k % size) * MEAS_SIZE
        SS[o], SS[o + 1], SS[o + 2], SS[o + 3], SS[o + 4], SS[o + 5] = p0, p1, p2, v0, v1, v2
        SS[o + 6], SS[o + 7], SS[o + 8], SS[o + 9] = q0, q1, q2, q3
        SS[o + 10], SS[o + 11], SS[o + 12] = w0, w1, w2
        o = SS_RING + ((k - d) % size) * MEAS_SIZE
        p0, p1, p2, v0, v1, v2 = SS[o], SS[o + 1], SS[o + 2], SS[o + 3], SS[o + 4], SS[o + 5]
        q0, q1, q2, q3 = SS[o + 6], SS[o + 7], SS[o + 8], SS[o + 9]
        w0, w1, w2 = SS[o + 10], SS[o + 11], SS[o + 12]
    SS[SS_INIT] = 1.0
    return (p0, p1, p2, v0, v1, v2, q0, q1, q2, q3, w0, w1, w2, x[13], x[14], x[15], x[16])


__all__ = [
    "MAX_LATENCY_MS",
    "NOISE_SIZE",
    "SIDE_SIZE",
    "ControllerModel",
    "SensorSettings",
    "measure",
    "model_from_params",
    "pack_model",
    "sensor_noise",
    "sensor_state",
]
