"""Adaptive-gain super-twisting (Shtessel, Taleb and Plestan, Automatica 48, 2012): a plug-in controller.

On the paper's sliding surface s = k1 e1 + k2 e2 + k3 e3 + e4 (the gains of
``[super_twisting.x]``/``.y``), with the same equivalent term as the paper's
super-twisting, the switching part is

    nu = -alpha |s|^(1/2) sign(s) + v,   v' = -beta sign(s),
    alpha' = rate sign(|s| - mu)   (alpha > alpha_min; else alpha' = rate),
    beta = 2 eps alpha + lam + 4 eps^2,

so the gains grow while |s| is outside the band mu and shrink once it is
inside: no bound of the disturbance is needed beforehand, only the band.
The gains are the controller's state (alpha starts at alpha0 on reset).
"""

from __future__ import annotations

import math

from stviz.control import Controller


class AdaptiveSuperTwisting(Controller):
    name = "adaptive-st"
    label = "Adaptive-gain super-twisting (plug-in example)"
    summary = "super-twisting whose gains adapt to keep |s| within mu (Shtessel-Taleb-Plestan 2012)"
    tunables = {  # noqa: RUF012 - written as a user would, without ClassVar
        "alpha0": (0.1, 50.0, 2.0, "m^0.5/s^2.5"),
        "rate": (0.1, 200.0, 20.0, "m^0.5/s^3.5"),
        "mu": (0.001, 1.0, 0.05, "m/s^3"),
        "eps": (0.01, 5.0, 1.0, "1/s"),
        "lam": (0.0, 50.0, 1.0, "m/s^5"),
        "alpha_min": (0.01, 10.0, 0.5, "m^0.5/s^2.5"),
    }

    def reset(self):
        self.alpha = [self.gain["alpha0"]] * 2
        self.v = [0.0, 0.0]
        self.alpha_peak = list(self.alpha)  # the largest alpha so far, per axis (a diagnostic)

    def horizontal(self, obs):
        g, T = self.gain, self.period
        out = []
        for axis in range(2):
            e1, e2, e3, e4 = obs.errors[axis]
            k1, k2, k3 = self.surface_gains(axis)
            s = k1 * e1 + k2 * e2 + k3 * e3 + e4
            sign = math.copysign(1.0, s) if s != 0.0 else 0.0
            alpha = self.alpha[axis]
            beta = 2.0 * g["eps"] * alpha + g["lam"] + 4.0 * g["eps"] ** 2
            nu = -alpha * math.sqrt(abs(s)) * sign + self.v[axis]
            self.v[axis] -= beta * sign * T
            if alpha > g["alpha_min"]:
                alpha += g["rate"] * math.copysign(1.0, abs(s) - g["mu"]) * T
            else:
                alpha += g["rate"] * T
            self.alpha[axis] = alpha
            self.alpha_peak[axis] = max(self.alpha_peak[axis], alpha)
            equivalent = k1 * e2 + k2 * e3 + k3 * e4
            out.append((-equivalent + nu) / self.kappa(axis))
        return out[0], out[1]
