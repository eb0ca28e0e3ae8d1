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
        #: z = integral of the position error e1 per axis (the integral surface, with k0 > 0)
        self.position_integral = [0.0, 0.0]
        self._s = [0.0, 0.0]

    def state_vector(self) -> list[float]:
        return [*self.integral, *self.position_integral]

    def horizontal(self, obs: Observation, thrust: float) -> tuple[float, float]:
        st = self.gains.super_twisting
        p = self.params
        tau_max = laws.torque_limit(thrust, p.arm_length, p.max_rotor_thrust) if st.saturated else 0.0
        out = [0.0, 0.0]
        for axis, ax in enumerate((st.x, st.y)):
            e1, e2, e3, e4 = obs.errors[axis]
            out[axis], self._s[axis], self.integral[axis], self.position_integral[axis] = laws.super_twisting_axis(
                e1, e2, e3, e4, ax.k0, ax.k1, ax.k2, ax.k3, ax.g1, ax.g2, self.kappa(axis),
                self.integral[axis], self.position_integral[axis], self.period,
                st.discretization == "implicit", st.saturated, tau_max,
            )  # fmt: skip
        return out[0], out[1]

    def surface(self, axis: int, plain: float) -> float:
        """s as this law used it (with k0 > 0 the integral surface; else equal to ``plain``)."""
        return self._s[axis]
