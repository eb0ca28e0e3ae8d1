"""Cubic reference trajectory (eq 53-54, DESIGN §3), and a quintic that arrives smoothly.

Per horizontal axis ``r(t) = r0 + a2 t^2 + a3 t^3`` with ``a2 = 3H/t_f^2`` and
``a3 = -2H/t_f^3``: it starts at rest at ``r0`` and arrives at rest at
``r0 + H`` at ``t_f``, then holds there. Altitude and yaw are constants.

The cubic's acceleration steps from -6H/t_f^2 to 0 at t_f, which kicks the sliding
variable (by k3 6H/t_f^2 + 12H/t_f^3: 0.114 m/s^3 on paper-sim's x). The quintic
``r0 + H (10 u^2 - 20 u^3 + 15 u^4 - 4 u^5)``, u = t/t_f, starts from rest as the cubic
does and arrives with velocity, acceleration and jerk all zero (velocity 20 H u (1-u)^3 / t_f),
so nothing steps at t_f. (The minimum-jerk 10 u^3 - 15 u^4 + 6 u^5 would still step the
jerk there, by 60 H / t_f^3.)

Eq 52 prints coefficients (0.0125, 0.000138; 0.00833, 0.0000925) that are
this formula with H = (15, 10) m and t_f = 60 s, not the 35 s the text states;
``CubicReference.from_coefficients`` builds the literal eq 52 curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stviz._jit import njit


@njit
def cubic_sample(
    t: float, r0: float, a2: float, a3: float, t_end: float
) -> tuple[float, float, float, float]:
    """One axis at time t (s): (r m, r' m/s, r'' m/s^2, r''' m/s^3), held after ``t_end``."""
    if t < 0.0:
        return r0, 0.0, 0.0, 0.0
    tt = t if t < t_end else t_end
    r = r0 + a2 * tt * tt + a3 * tt * tt * tt
    if t >= t_end:
        return r, 0.0, 0.0, 0.0
    return r, 2.0 * a2 * t + 3.0 * a3 * t * t, 2.0 * a2 + 6.0 * a3 * t, 6.0 * a3


@njit
def ref_sample(
    t: float, r0: float, a2: float, a3: float, a4: float, a5: float, t_end: float
) -> tuple[float, float, float, float]:
    """One axis of ``r0 + a2 t^2 + a3 t^3 + a4 t^4 + a5 t^5`` at time t (s), held after ``t_end``:
    position m and its first three derivatives. With a4 = a5 = 0 exactly :func:`cubic_sample`."""
    if a4 == 0.0 and a5 == 0.0:
        return cubic_sample(t, r0, a2, a3, t_end)
    if t < 0.0:
        return r0, 0.0, 0.0, 0.0
    tt = t if t < t_end else t_end
    r = r0 + tt * tt * (a2 + tt * (a3 + tt * (a4 + tt * a5)))
    if t >= t_end:
        return r, 0.0, 0.0, 0.0
    v = t * (2.0 * a2 + t * (3.0 * a3 + t * (4.0 * a4 + t * 5.0 * a5)))
    a = 2.0 * a2 + t * (6.0 * a3 + t * (12.0 * a4 + t * 20.0 * a5))
    j = 6.0 * a3 + t * (24.0 * a4 + t * 60.0 * a5)
    return r, v, a, j


#: reference shapes: the paper's cubic, and the quintic that arrives with zero acceleration and jerk
SHAPES = ("cubic", "quintic")


@dataclass(frozen=True)
class RefSample:
    """Reference at one instant: position (3,) m and its first three derivatives, yaw rad."""

    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    acc: NDArray[np.float64]
    jerk: NDArray[np.float64]
    yaw: float


@dataclass(frozen=True)
class CubicReference:
    """Cubic path in x and y, constant altitude and yaw.

    ``a2``, ``a3``: (2,) coefficients for x and y; ``start``: (2,) m offset r0;
    ``t_end``: s, time after which the path is held; ``altitude`` m; ``yaw`` rad;
    ``a4``, ``a5``: the quintic's coefficients (zero for the cubic).
    """

    a2: tuple[float, float]
    a3: tuple[float, float]
    t_end: float
    altitude: float = 2.0
    yaw: float = 0.0
    start: tuple[float, float] = (0.0, 0.0)
    a4: tuple[float, float] = (0.0, 0.0)
    a5: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_lengths(
        cls,
        lengths: tuple[float, float],
        final_time: float,
        altitude: float = 2.0,
        yaw: float = 0.0,
        start: tuple[float, float] = (0.0, 0.0),
    ) -> CubicReference:
        """Eq 54: path lengths H (m) for x and y, arrival time t_f (s)."""
        tf = final_time
        a2 = (3.0 * lengths[0] / tf**2, 3.0 * lengths[1] / tf**2)
        a3 = (-2.0 * lengths[0] / tf**3, -2.0 * lengths[1] / tf**3)
        return cls(a2, a3, tf, altitude, yaw, start)

    @classmethod
    def quintic(
        cls,
        lengths: tuple[float, float],
        final_time: float,
        altitude: float = 2.0,
        yaw: float = 0.0,
        start: tuple[float, float] = (0.0, 0.0),
    ) -> CubicReference:
        """H (10 u^2 - 20 u^3 + 15 u^4 - 4 u^5), u = t / t_f: at rest at both ends, and
        arriving with zero acceleration and jerk (see the module docstring)."""
        tf, (hx, hy) = final_time, lengths
        return cls(
            (10.0 * hx / tf**2, 10.0 * hy / tf**2),
            (-20.0 * hx / tf**3, -20.0 * hy / tf**3),
            tf, altitude, yaw, start,
            (15.0 * hx / tf**4, 15.0 * hy / tf**4),
            (-4.0 * hx / tf**5, -4.0 * hy / tf**5),
        )  # fmt: skip

    @classmethod
    def from_coefficients(
        cls,
        a2: tuple[float, float],
        a3: tuple[float, float],
        altitude: float = 2.0,
        yaw: float = 0.0,
        start: tuple[float, float] = (0.0, 0.0),
    ) -> CubicReference:
        """Literal coefficients (eq 52); held from the first stationary point t = -2 a2 / (3 a3).

        Eq 52's rounded coefficients put x's and y's stationary points 0.4 s apart
        (60.4 s, 60.0 s); holding both from the earlier one moves x by < 1 mm.
        """
        ends = [-2.0 * a2[i] / (3.0 * a3[i]) for i in range(2) if a3[i] != 0.0]
        t_end = min(ends) if ends else math.inf
        return cls(a2, a3, t_end, altitude, yaw, start)

    @property
    def lengths(self) -> tuple[float, float]:
        """Path length per axis (m): displacement from start to the held point."""
        t = self.t_end
        return tuple(  # type: ignore[return-value]
            self.a2[i] * t * t + self.a3[i] * t**3 + self.a4[i] * t**4 + self.a5[i] * t**5 for i in range(2)
        )

    @property
    def shape(self) -> str:
        """``"cubic"`` or ``"quintic"``."""
        return "cubic" if self.a4 == (0.0, 0.0) and self.a5 == (0.0, 0.0) else "quintic"

    def sample(self, t: float) -> RefSample:
        """Reference at time t (s)."""
        out = np.empty((4, 3))
        for axis in range(2):
            out[:, axis] = ref_sample(
                t, self.start[axis], self.a2[axis], self.a3[axis], self.a4[axis], self.a5[axis], self.t_end
            )
        out[:, 2] = (self.altitude, 0.0, 0.0, 0.0)
        return RefSample(out[0], out[1], out[2], out[3], self.yaw)

    def path(self, n: int = 200) -> NDArray[np.float64]:
        """The whole path from t = 0 to t_end as (n, 3) points in m (for drawing)."""
        ts = np.linspace(0.0, self.t_end, n)
        return np.array([self.sample(float(t)).pos for t in ts])
