"""Cascade PID baseline (DESIGN §4): what PX4 and ArduPilot fly.

Position PID -> tilt (limited) -> attitude PID, with integral action on both
loops, conditional-integration anti-windup at the tilt and rotor limits and the
derivative terms on the measured velocity and rate. Unlike ``pd`` (the paper's
kind of baseline, no integral action) it removes a constant matched torque and
the steady part of a slow one.
"""

from __future__ import annotations

import math

from stviz.control import laws
from stviz.control.base import Controller, Observation, Tunable, axis_tunables


class PID(Controller):
    """Position PID (reference acceleration feed-forward) -> tilt -> attitude PID, anti-windup."""

    name = "pid"
    label = "PID cascade (PX4/ArduPilot kind)"
    summary = "position PID -> tilt -> attitude PID with anti-windup: the baseline practitioners fly"
    tunable = (
        *axis_tunables("pid", {"kp": (0.05, 10.0), "ki": (0.001, 5.0), "kd": (0.05, 10.0)}),
        Tunable("pid.attitude.kp", 5.0, 800.0),
        Tunable("pid.attitude.ki", 1.0, 5000.0),
        Tunable("pid.attitude.kd", 1.0, 80.0),
    )

    def reset(self) -> None:
        #: integral of the position error e1 (m s) and of the tilt error (rad s), per axis (x, y)
        self.i_pos = [0.0, 0.0]
        self.i_att = [0.0, 0.0]

    def state_vector(self) -> list[float]:
        return [*self.i_pos, *self.i_att]

    def horizontal(self, obs: Observation, thrust: float) -> tuple[float, float]:
        pid = self.gains.pid
        att = pid.attitude
        p = self.params
        ixx, iyy, _ = p.inertia
        tau_max = laws.torque_limit(thrust, p.arm_length, p.max_rotor_thrust)
        out = [0.0, 0.0]
        for axis, (sigma, inertia, gains) in enumerate(
            ((laws.SIGMA_X, iyy, pid.x), (laws.SIGMA_Y, ixx, pid.y))
        ):
            e = obs.errors[axis]
            out[axis], self.i_pos[axis], self.i_att[axis] = laws.pid_axis(
                sigma,
                p.gravity,
                inertia,
                e[0],
                e[1],
                obs.ref_acc[axis],
                obs.angle[axis],
                obs.angle_rate[axis],
                gains.kp,
                gains.ki,
                gains.kd,
                att.kp,
                att.ki,
                att.kd,
                math.radians(att.max_tilt_deg),
                tau_max,
                self.i_pos[axis],
                self.i_att[axis],
                self.period,
            )
        return out[0], out[1]
