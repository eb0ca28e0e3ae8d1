"""Cascade PD: the paper's kind of baseline, with no integral action (DESIGN §4).

The paper compares against a PD controller whose structure and gains it does
not publish. This one is a standard cascade, tuned so that without disturbance
it tracks about as well as super-twisting (a test holds it to that). Without an
integral it cannot remove a matched torque; ``pid`` is the baseline that
practitioners fly.
"""

from __future__ import annotations

import math

from stviz.control import laws
from stviz.control.base import Controller, Observation, Tunable, axis_tunables


class PD(Controller):
    """Position PD (with reference acceleration feed-forward) -> tilt -> attitude PD."""

    name = "pd"
    label = "PD cascade (the paper's baseline, no integral)"
    summary = "the paper's kind of baseline: position PD -> tilt -> attitude PD, no integral action (its gains are unpublished)"
    tunable = (
        *axis_tunables("pd", {"kp": (0.05, 10.0), "kd": (0.05, 10.0)}),
        Tunable("pd.attitude.kp", 5.0, 800.0),
        Tunable("pd.attitude.kd", 1.0, 80.0),
    )

    def horizontal(self, obs: Observation, thrust: float) -> tuple[float, float]:
        pd = self.gains.pd
        att = pd.attitude
        ixx, iyy, _ = self.params.inertia
        out = [0.0, 0.0]
        for axis, (sigma, inertia, gains) in enumerate(
            ((laws.SIGMA_X, iyy, pd.x), (laws.SIGMA_Y, ixx, pd.y))
        ):
            e = obs.errors[axis]
            out[axis] = laws.pd_axis(
                sigma,
                self.params.gravity,
                inertia,
                e[0],
                e[1],
                obs.ref_acc[axis],
                obs.angle[axis],
                obs.angle_rate[axis],
                gains.kp,
                gains.kd,
                att.kp,
                att.kd,
                math.radians(att.max_tilt_deg),
            )
        return out[0], out[1]
