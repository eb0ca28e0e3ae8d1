"""LQR with integral action (LQI) on each horizontal axis: a plug-in controller.

Each axis of the quadrotor, seen through the paper's errors e1..e4 (position,
velocity, acceleration, jerk; ``Observation.errors``), is a chain of four
integrators driven by the torque: e4' = kappa tau (+ disturbance). Adding the
integral of e1 as a fifth state, the law u = -K z, z = (int e1, e1, e2, e3, e4),
minimises the integral of q_int (int e1)^2 + q_pos e1^2 + q_vel e2^2 +
q_acc e3^2 + r u^2 (K from the continuous algebraic Riccati equation,
recomputed when a gain changes), and tau = u / kappa. The integral removes a constant matched torque,
as the PID's does.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_are

from stviz.control import Controller


class LQI(Controller):
    name = "lqr"
    label = "LQR with integral action (plug-in example)"
    summary = "LQI on each axis's 4-integrator chain e1..e4, gains from the Riccati equation"
    tunables = {  # noqa: RUF012 - written as a user would, without ClassVar
        "q_int": (0.001, 100.0, 1.0, "1/(m^2 s^2)"),
        "q_pos": (0.01, 1000.0, 10.0, "1/m^2"),
        "q_vel": (0.01, 1000.0, 10.0, "s^2/m^2"),
        "q_acc": (0.0, 1000.0, 10.0, "s^4/m^2"),
        "r": (1e-6, 1.0, 1e-4, "s^8/m^2"),
    }

    def set_gains(self, gains):
        super().set_gains(gains)
        a = np.diag(np.ones(4), 1)  # d/dt (int e1, e1, e2, e3, e4) = (e1, e2, e3, e4, u)
        b = np.zeros((5, 1))
        b[4, 0] = 1.0
        g = self.gain
        q = np.diag([g["q_int"], g["q_pos"], g["q_vel"], g["q_acc"], 0.0])
        p = solve_continuous_are(a, b, q, np.array([[g["r"]]]))
        self.k = (b.T @ p / g["r"]).ravel()

    def reset(self):
        self.integral = [0.0, 0.0]  # int e1 dt per axis, m s

    def horizontal(self, obs):
        out = []
        for axis in range(2):
            e = obs.errors[axis]
            self.integral[axis] += e[0] * self.period
            z = np.array([self.integral[axis], *e])
            out.append(-float(self.k @ z) / self.kappa(axis))
        return out[0], out[1]
