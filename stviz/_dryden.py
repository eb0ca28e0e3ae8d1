"""The compiled half of a Dryden batch draw (``stviz.disturbance.wind_draws``): filter, scale, mix.

Imported only when a Dryden batch is drawn, so nothing else compiles it or pays for it: the
first such draw after install compiles it (numba's cache keeps it for later processes).

One pass per seed does what ``stviz.disturbance.wind_shape`` does with ``scipy.signal.lfilter``,
a divide by sigma and numpy's elementwise mixing, in exactly their floating-point operations
and order, so every seed's wind is the readable draw's to the last bit (no fastmath: no fused
multiply-add, nothing reassociated). The filter is scipy's transposed direct form II
(``DOUBLE_filt`` in scipy/signal's ``lfilter.c.src``, with a[0] = 1):

    y = Z[0] + b[0] x
    Z[i] = (Z[i+1] + x b[i+1]) - y a[i+1]      for the middle delays
    Z[-1] = x b[-1] - y a[-1]

With ``STVIZ_JIT=0`` the same function runs as Python: slow (about a hundred times), the same bits.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz._jit import JIT_ACTIVE


def _compiled(func: Any) -> Any:
    """The kernel's options (stviz.kernel ``_OPTIONS``): cached, no fastmath, GIL released, numpy's division."""
    if not JIT_ACTIVE:
        return func
    import numba

    return numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", no_cfunc_wrapper=True)(
        func
    )


@_compiled
def dryden_winds(
    noise: NDArray[np.float64],
    starts: NDArray[np.int64],
    zi: NDArray[np.float64],
    coef: NDArray[np.float64],
    sigma: NDArray[np.float64],
    frame: NDArray[np.float64],
    turbulence: float,
    speed: float,
    out: NDArray[np.float64],
) -> None:
    """Write ``out[j] = speed * wind_shape(...)`` (n, 3) m/s of each seed j of a chunk.

    ``noise`` (m, K): seed j's unit normals, in which axis ``a``'s input is
    ``noise[j, starts[a]:starts[a] + n]``; ``zi`` (m, 5): the filters' initial states, axis 0's
    (first order) in column 0, axis 1's in 1:3, axis 2's in 3:5 (second order); ``coef``
    (3, 2, 3): axis a's ``b`` in ``coef[a, 0]`` and ``a`` in ``coef[a, 1]`` (a[0] = 1; axis 0
    uses the first two); ``sigma`` (3,): the stationary output sigmas; ``frame`` (3, 3): the
    rows along, lateral and up (unit vectors, world frame); ``turbulence`` and ``speed`` as
    :class:`stviz.disturbance.WindSpec`; ``out`` (m, n, 3), written.
    """
    n = out.shape[1]
    b0, a0 = coef[0, 0], coef[0, 1]
    b1, a1 = coef[1, 0], coef[1, 1]
    b2, a2 = coef[2, 0], coef[2, 1]
    for j in range(out.shape[0]):
        x = noise[j]
        s0, s1, s2 = starts[0], starts[1], starts[2]
        z00 = zi[j, 0]
        z10, z11 = zi[j, 1], zi[j, 2]
        z20, z21 = zi[j, 3], zi[j, 4]
        w = out[j]
        for i in range(n):
            x0, x1, x2 = x[s0 + i], x[s1 + i], x[s2 + i]
            # along: first order
            y0 = z00 + b0[0] * x0
            z00 = x0 * b0[1] - y0 * a0[1]
            # lateral and vertical: second order
            y1 = z10 + b1[0] * x1
            z10 = (z11 + x1 * b1[1]) - y1 * a1[1]
            z11 = x1 * b1[2] - y1 * a1[2]
            y2 = z20 + b2[0] * x2
            z20 = (z21 + x2 * b2[1]) - y2 * a2[1]
            z21 = x2 * b2[2] - y2 * a2[2]
            t0, t1, t2 = y0 / sigma[0], y1 / sigma[1], y2 / sigma[2]
            # speed * (along + turbulence * (t0 along + t1 lateral + t2 up)), left to right
            for c in range(3):
                v = t0 * frame[0, c] + t1 * frame[1, c]
                v = v + t2 * frame[2, c]
                w[i, c] = speed * (frame[0, c] + turbulence * v)
