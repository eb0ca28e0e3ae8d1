"""Super-twisting trajectory tracking (eq 26-34, 47-51, DESIGN §4)."""

from __future__ import annotations

from stviz.control import laws
from stviz.control.base import Controller, Observation, axis_tunables

#: the sliding surface's search bounds, shared by every controller on it (super-twisting, smc-sign,
#: smc-tanh). Every controller's bounds are its dashboard sliders' ranges (a log scale needs lo > 0).
SURFACE_BOUNDS = {"k1": (0.05, 10.0), "k2": (0.1, 15.0), "k3": (0.1, 15.0)}


class SuperTwisting(Controller):
    """Second-order sliding mode on s = k1 e1 + k2 e2 + k3 e3 + e4, per horizontal axis.

    tau = (1/kappa) (-(k1 e2 + k2 e3 + k3 e4) + nu), nu = -g1 |s|^(1/2) sign(s) - g2 int sign(s),
    so that s' = nu + (uncertainty), as eq 35 states.
    """

    name = "super-twisting"
    label = "Super-twisting (2nd-order SMC)"
    summary = "the paper's controller: continuous, rejects matched disturbances exactly"
    tunable = axis_tunables("super_twisting", {**SURFACE_BOUNDS, "g1": (0.5, 60.0), "g2": (0.5, 150.0)})

    def reset(self) -> None:
        #: w = -g2 * integral of sign(s) per axis, the controller's state
        self.integral = [0.0, 0.0]

    def state_vector(self) -> list[float]:
        return [*self.integral, 0.0, 0.0]

    def horizontal(self, obs: Observation, thrust: float) -> tuple[float, float]:
        out = [0.0, 0.0]
        for axis, st in enumerate((self.gains.super_twisting.x, self.gains.super_twisting.y)):
            e1, e2, e3, e4 = obs.errors[axis]
            s = laws.sliding_variable(e1, e2, e3, e4, st.k1, st.k2, st.k3)
            nu, self.integral[axis] = laws.super_twisting(s, st.g1, st.g2, self.integral[axis], self.period)
            eq = laws.equivalent_term(e2, e3, e4, st.k1, st.k2, st.k3)
            out[axis] = (-eq + nu) / self.kappa(axis)
        return out[0], out[1]
