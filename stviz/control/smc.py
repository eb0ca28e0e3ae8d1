"""First-order sliding mode on the super-twisting surface (DESIGN §4, beyond the paper)."""

from __future__ import annotations

from stviz.control import laws
from stviz.control.base import Controller, Observation, axis_tunables
from stviz.control.super_twisting import SURFACE_BOUNDS


class _FirstOrderSMC(Controller):
    """tau = (1/kappa) (-(k1 e2 + k2 e3 + k3 e4) - K f(s)) with f = sign or tanh(s/eps)."""

    smooth: bool = False

    def horizontal(self, obs: Observation, thrust: float) -> tuple[float, float]:
        out = [0.0, 0.0]
        for axis, smc in enumerate((self.gains.smc.x, self.gains.smc.y)):
            k1, k2, k3 = self.surface_gains(axis)
            e1, e2, e3, e4 = obs.errors[axis]
            s = laws.sliding_variable(e1, e2, e3, e4, k1, k2, k3)
            term = laws.first_order_smc(s, smc.gain, smc.eps if self.smooth else 0.0)
            out[axis] = (-laws.equivalent_term(e2, e3, e4, k1, k2, k3) + term) / self.kappa(axis)
        return out[0], out[1]


class SMCSign(_FirstOrderSMC):
    name = "smc-sign"
    label = "Sliding mode, sign(s)"
    summary = "first-order SMC with a discontinuous sign(s): robust, chatters"
    smooth = False
    tunable = axis_tunables("super_twisting", SURFACE_BOUNDS) + axis_tunables("smc", {"gain": (1.0, 400.0)})


class SMCTanh(_FirstOrderSMC):
    name = "smc-tanh"
    label = "Sliding mode, tanh(s/eps)"
    summary = "first-order SMC smoothed by tanh(s/eps) (refs [11, 12]): less chattering, a boundary layer"
    smooth = True
    tunable = axis_tunables("super_twisting", SURFACE_BOUNDS) + axis_tunables(
        "smc", {"gain": (1.0, 400.0), "eps": (0.01, 5.0)}
    )
