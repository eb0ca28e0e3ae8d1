"""One compiled loop for the live path, single runs and batch sweeps.

The controller glue of a controller piece (:func:`_lane_piece`: :func:`_observe`, a
``_law_*``, :func:`_lane_out`) does exactly what
:meth:`stviz.sim.Simulation.step` does for one control period with the Python
controllers (reference sample, heading-frame observation, altitude and yaw
loops, the chosen horizontal law, mixing), on packed float vectors instead of
dataclasses; then the plant of ``stviz.model`` integrates the period and the
divergence check runs. It reuses the compiled laws of ``stviz.control.laws``;
the only arithmetic of its own is the glue the Python controllers do between
those calls (heading rotation, ``1/kappa``), written in the same order so that
both paths give the same floating-point result.

One compiled loop, :func:`_fly`, flies every vehicle of every path: the
dashboard's and ``stviz run``'s one vehicle per control period
(:func:`control_step`, through ``stviz.sim.Simulation``), a whole run with its
trace (:func:`simulate`, :func:`run_preset`: the preview) and batch sweeps
(:func:`run_batch`, which accumulates the metrics of
``stviz.analysis.axis_metrics`` on the fly). It takes vehicles LANES at a time
(``stviz.model.LANES``): each lane's controller runs in turn (scalar: trig and
branches), then ``stviz.model.integrate_block`` steps the lanes' plants side by
side, which the compiler turns into SIMD across vehicles. A lane gives the same
bits alone or with others beside it (no fused multiply-add: no fastmath), so a
vehicle in a batch flies exactly as it does alone. :func:`run_batch` runs
chunks of whole blocks on a thread pool; the compiled loop releases the GIL.
The loop takes the plant, the controller and the metric sums as compiled pieces
(numba ``cfunc``s, called through their C addresses once per block and control
period; :func:`pieces`), so each compiles on its own: the first run after install
compiles the loop, the plant, the sums and only the controllers it flies, each
controller's law alone (its branches on the controller are pruned before typing),
and with a cold cache and a second idle core a helper process compiles part of it
(:func:`prepare`).

Packed layouts (indices are module constants): the gains vector ``G_*``
(:func:`pack_gains`), the reference vector ``R_*`` (:func:`pack_reference`), the
vehicle parameters ``stviz.model.P_*`` (``VehicleParams.as_array``), a trace
row ``C_*`` (= ``stviz.sim.TRACE_COLUMNS``), metrics ``SIDE_*`` (=
``stviz.analysis.METRIC_NAMES``), the controller side ``stviz.sensors.SIDE_*``
(what the controllers believe and how they measure: a controller piece with
sensors on observes ``stviz.sensors.measure``'s measured state, one with sensors
off the lane's true state). Controller ids are positions
in ``stviz.control.BUILTINS``.

numba's cache keys a compiled function on its own source file only: the
kernel's cached machine code embeds the laws, the reference and the plant it
calls; :func:`_drop_stale_cache` clears it when the digest of
``stviz/model.py``, ``stviz/control/laws.py``, ``stviz/reference.py``,
``stviz/analysis.py`` and ``stviz/sensors.py`` changes.
"""

from __future__ import annotations

import gc
import itertools
import math
import os
import threading
import tomllib
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz._jit import JIT_ACTIVE, interpreted_active
from stviz.analysis import METRIC_NAMES, settle_band
from stviz.control import BUILTINS
from stviz.control.base import STATE_SLOTS
from stviz.control.gains import Gains
from stviz.control.laws import (
    SIGMA_X,
    SIGMA_Y,
    altitude_thrust,
    axis_errors,
    equivalent_term,
    first_order_smc,
    pd_axis,
    pid_axis,
    sliding_variable,
    super_twisting_axis,
    torque_limit,
    yaw_torque,
)
from stviz.disturbance import DisturbanceSeries, matched_torque, sample_times, wind_draws
from stviz.errors import UserError
from stviz.model import (
    B_F,
    B_P,
    B_T0,
    B_T1,
    B_W0,
    B_W1,
    B_X,
    BLOCK_ROWS,
    LANES,
    P_ARM,
    P_FMAX,
    P_G,
    P_TAUM,
    P_YAW,
    PARAM_SIZE,
    STATE_SIZE,
    attitude,
    euler_from_quat,
    integrate_block,
    integrate_block_held,
    lane_state,
    mix_values,
)
from stviz.reference import CubicReference, ref_sample
from stviz.sensors import (
    NOISE_SIZE,
    SIDE_IXX,
    SIDE_IYY,
    SIDE_MASS,
    SIDE_ON,
    SIDE_SIZE,
    check_state_width,
    measure,
    model_from_params,
    sensor_state,
)


# The kernel's own functions use numpy's division semantics (no zero checks, as
# stviz.model's RK4 loop does): without the exception path numba prunes the
# atomic reference counting of array arguments. No fastmath anywhere: results
# must equal the reference path's to the last bit.
def _drop_stale_cache() -> None:
    """Forget numba's cached kernel when the physics or laws it inlines have changed.

    numba keys a cached function on its own file only: the kernel inlines
    stviz.model, stviz.control.laws and stviz.reference, so an edit there (or an
    upgrade) would otherwise keep running the old compiled physics.
    """
    from pathlib import Path

    from stviz._jit import kernel_deps_digest

    cache = Path(__file__).resolve().parent / "__pycache__"
    stamp = cache / "kernel.deps-sha256"
    digest = kernel_deps_digest()
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for f in cache.glob("kernel.*.nb[ic]"):
            f.unlink()
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # a read-only install: numba falls back to its own user cache
        pass


if JIT_ACTIVE:
    import numba

    _drop_stale_cache()

    # no C-callable (cfunc) wrapper: nothing calls the kernel through a C pointer, and each
    # wrapper is compile time the first run after install pays
    _OPTIONS = {
        "cache": True,
        "fastmath": False,
        "nogil": True,
        "error_model": "numpy",
        "no_cfunc_wrapper": True,
    }

    def _kjit(func: Any) -> Any:
        return numba.njit(**_OPTIONS)(func)

    def _kjit_inner(func: Any) -> Any:
        # called from the compiled loop only: no Python wrapper to build either
        return numba.njit(**_OPTIONS, no_cpython_wrapper=True)(func)

    def _kjit_inline(func: Any) -> Any:
        # compiled once, inlined by LLVM at each call site (alwaysinline): numba's own inliner
        # would translate and type the body again at every call site, which costs compile time
        return numba.njit(**_OPTIONS, forceinline=True, no_cpython_wrapper=True)(func)

else:  # pragma: no cover - exercised with STVIZ_JIT=0

    def _kjit(func: Any) -> Any:
        return func

    _kjit_inline = _kjit_inner = _kjit


# --- compiled pieces, called through C function pointers ---------------------------------
# The loop (:func:`_fly`), the plant, the metric sums and each controller compile separately:
# :func:`_fly` takes the others' C addresses (numba ``cfunc``s over its work array), so the first
# run compiles only the controllers it flies, and a cold compile splits over two processes.
def _address(a: Any) -> Any:
    """An array's data as a C pointer (compiled); the array itself (interpreted)."""
    return a


def _view(p: Any, n: int) -> Any:
    """The (n,) float64 array at C pointer ``p`` (compiled); ``p`` itself (interpreted)."""
    return p


def _view2(p: Any, n: int, m: int) -> Any:
    """The (n, m) float64 array at C pointer ``p`` (compiled); ``p`` itself (interpreted)."""
    return p


def _call(fn: Any, args: tuple[Any, ...]) -> None:
    """Call piece ``fn`` on ``args``: compiled, ``fn`` is a C function's address (an int, which numba's
    dispatcher types at no cost, where a cfunc object costs tens of microseconds a call); interpreted,
    the piece's Python function."""
    fn(*args)


def _view3(p: Any, n: int, m: int, r: int) -> Any:
    """The (n, m, r) float64 array at C pointer ``p`` (compiled); ``p`` itself (interpreted)."""
    return p


def _viewi(p: Any, n: int) -> Any:
    """The (n,) int64 array at C pointer ``p`` (compiled); ``p`` itself (interpreted)."""
    return p


if JIT_ACTIVE:
    from numba import carray as _carray
    from numba import types as _nt
    from numba.core.extending import intrinsic as _intrinsic
    from numba.core.extending import overload as _overload

    @_intrinsic
    def _data_ptr(typingctx: Any, arr: Any) -> Any:
        sig = _nt.CPointer(arr.dtype)(arr)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return context.make_array(signature.args[0])(context, builder, args[0]).data

        return sig, codegen

    # numba matches an overload's parameter names with its implementation's: no annotations here
    @_overload(_address, jit_options={"cache": True})
    def _ol_address(a):  # type: ignore[no-untyped-def]
        return lambda a: _data_ptr(a)

    @_overload(_view, jit_options={"cache": True})
    def _ol_view(p, n):  # type: ignore[no-untyped-def]
        return lambda p, n: _carray(p, (n,))

    @_overload(_view2, jit_options={"cache": True})
    def _ol_view2(p, n, m):  # type: ignore[no-untyped-def]
        return lambda p, n, m: _carray(p, (n, m))

    @_intrinsic
    def _call_address(typingctx: Any, addr: Any, args: Any) -> Any:
        """Call the C function at address ``addr`` (void return) on the tuple ``args``."""
        from llvmlite import ir

        def codegen(context: Any, builder: Any, signature: Any, llargs: Any) -> Any:
            address, values = llargs
            fnty = ir.FunctionType(ir.VoidType(), [context.get_value_type(t) for t in args.types])
            fnptr = builder.inttoptr(address, fnty.as_pointer())
            builder.call(fnptr, [builder.extract_value(values, i) for i in range(len(args.types))])
            return context.get_dummy_value()

        return _nt.void(addr, args), codegen

    @_overload(_call, jit_options={"cache": True})
    def _ol_call(fn, args):  # type: ignore[no-untyped-def]
        return lambda fn, args: _call_address(fn, args)

    @_overload(_view3, jit_options={"cache": True})
    def _ol_view3(p, n, m, r):  # type: ignore[no-untyped-def]
        return lambda p, n, m, r: _carray(p, (n, m, r))

    @_overload(_viewi, jit_options={"cache": True})
    def _ol_viewi(p, n):  # type: ignore[no-untyped-def]
        return lambda p, n: _carray(p, (n,))


# --- controller ids -------------------------------------------------------------
#: controller names in id order (= ``stviz.control.BUILTINS``)
CONTROLLERS = ("pd", "super-twisting", "smc-sign", "smc-tanh", "pid")
CTRL_PD, CTRL_ST, CTRL_SMC_SIGN, CTRL_SMC_TANH, CTRL_PID = range(5)
if BUILTINS != CONTROLLERS:  # the compiled branches below are written for this order
    raise ImportError(f"stviz.kernel expects controllers {CONTROLLERS}, the registry has {BUILTINS}")


def controller_id(name: str) -> int:
    """Kernel id of a registered controller name."""
    try:
        return CONTROLLERS.index(name)
    except ValueError:
        raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}") from None


# --- packed gains ---------------------------------------------------------------
# super-twisting surface and gains per axis (the surface is also the s diagnostic)
G_STX_K1, G_STX_K2, G_STX_K3, G_STX_G1, G_STX_G2 = range(0, 5)
G_STY_K1, G_STY_K2, G_STY_K3, G_STY_G1, G_STY_G2 = range(5, 10)
# first-order sliding mode
G_SMCX_GAIN, G_SMCX_EPS, G_SMCY_GAIN, G_SMCY_EPS = range(10, 14)
# cascade PD: outer per axis, inner attitude loop; max tilt in rad (converted once)
G_PDX_KP, G_PDX_KD, G_PDY_KP, G_PDY_KD, G_PDA_KP, G_PDA_KD, G_PDA_MAX_TILT = range(14, 21)
# altitude (eq 12) and yaw (eq 14)
G_ALT_KP, G_ALT_KD, G_YAW_A1, G_YAW_A2 = range(21, 25)
# cascade PID: outer per axis (kp, ki, kd), inner attitude loop (kp, ki, kd), max tilt in rad
G_PIDX_KP, G_PIDX_KI, G_PIDX_KD, G_PIDY_KP, G_PIDY_KI, G_PIDY_KD = range(25, 31)
G_PIDA_KP, G_PIDA_KI, G_PIDA_KD, G_PIDA_MAX_TILT = range(31, 35)
# super-twisting's options: integral surface gain per axis; implicit, saturated as 1.0 / 0.0
G_STX_K0, G_STY_K0, G_ST_IMPLICIT, G_ST_SATURATED = range(35, 39)
GAINS_SIZE = 39


def pack_gains(gains: Gains) -> NDArray[np.float64]:
    """Gains -> flat float vector (GAINS_SIZE,) indexed by ``G_*``."""
    g = np.empty(GAINS_SIZE)
    st, smc, pd = gains.super_twisting, gains.smc, gains.pd
    g[G_STX_K1 : G_STX_G2 + 1] = st.x.k1, st.x.k2, st.x.k3, st.x.g1, st.x.g2
    g[G_STY_K1 : G_STY_G2 + 1] = st.y.k1, st.y.k2, st.y.k3, st.y.g1, st.y.g2
    g[G_SMCX_GAIN], g[G_SMCX_EPS] = smc.x.gain, smc.x.eps
    g[G_SMCY_GAIN], g[G_SMCY_EPS] = smc.y.gain, smc.y.eps
    g[G_PDX_KP], g[G_PDX_KD] = pd.x.kp, pd.x.kd
    g[G_PDY_KP], g[G_PDY_KD] = pd.y.kp, pd.y.kd
    g[G_PDA_KP], g[G_PDA_KD] = pd.attitude.kp, pd.attitude.kd
    g[G_PDA_MAX_TILT] = math.radians(pd.attitude.max_tilt_deg)  # as stviz.control.pd does
    g[G_ALT_KP], g[G_ALT_KD] = gains.altitude.kp, gains.altitude.kd
    g[G_YAW_A1], g[G_YAW_A2] = gains.yaw.a1, gains.yaw.a2
    pid = gains.pid
    g[G_PIDX_KP], g[G_PIDX_KI], g[G_PIDX_KD] = pid.x.kp, pid.x.ki, pid.x.kd
    g[G_PIDY_KP], g[G_PIDY_KI], g[G_PIDY_KD] = pid.y.kp, pid.y.ki, pid.y.kd
    g[G_PIDA_KP], g[G_PIDA_KI], g[G_PIDA_KD] = pid.attitude.kp, pid.attitude.ki, pid.attitude.kd
    g[G_PIDA_MAX_TILT] = math.radians(pid.attitude.max_tilt_deg)  # as stviz.control.pid does
    g[G_STX_K0], g[G_STY_K0] = st.x.k0, st.y.k0
    g[G_ST_IMPLICIT] = 1.0 if st.discretization == "implicit" else 0.0
    g[G_ST_SATURATED] = 1.0 if st.saturated else 0.0
    return g


# --- packed reference -----------------------------------------------------------
R_A2X, R_A2Y, R_A3X, R_A3Y, R_TEND, R_ALT, R_YAW, R_X0, R_Y0 = range(9)
R_A4X, R_A4Y, R_A5X, R_A5Y = range(9, 13)  #: the quintic's coefficients (0 for the cubic)
REF_SIZE = 13


def pack_reference(ref: CubicReference) -> NDArray[np.float64]:
    """CubicReference -> flat float vector (REF_SIZE,) indexed by ``R_*`` (t_end may be inf)."""
    r = np.empty(REF_SIZE)
    r[R_A2X], r[R_A2Y] = ref.a2
    r[R_A3X], r[R_A3Y] = ref.a3
    r[R_TEND] = ref.t_end
    r[R_ALT] = ref.altitude
    r[R_YAW] = ref.yaw
    r[R_X0], r[R_Y0] = ref.start
    r[R_A4X], r[R_A4Y] = ref.a4
    r[R_A5X], r[R_A5Y] = ref.a5
    return r


# --- trace row (stviz.sim.TRACE_COLUMNS is this tuple) ---------------------------
KERNEL_COLUMNS = (
    "t",
    "x", "y", "z",
    "x_ref", "y_ref", "z_ref",
    "vx", "vy", "vz",
    "roll", "pitch", "yaw",
    "p", "q", "r",
    "thrust", "tau_x", "tau_y", "tau_z",
    "s_x", "s_y",
    "f1", "f2", "f3", "f4",
    "wind_x", "wind_y", "wind_z",
    "dist_x", "dist_y",
    "w_x", "w_y",
    "rotor1", "rotor2", "rotor3", "rotor4",
)  # fmt: skip
C_T, C_X, C_Y, C_Z, C_XREF, C_YREF, C_ZREF, C_VX, C_VY, C_VZ = range(10)
C_ROLL, C_PITCH, C_YAW, C_P, C_Q, C_R, C_THRUST, C_TAUX, C_TAUY, C_TAUZ = range(10, 20)
C_SX, C_SY, C_F1, C_WINDX, C_DISTX, C_WX, C_ROTOR1 = 20, 21, 22, 26, 29, 31, 33
ROW_SIZE = 37

#: controller state, by controller (``Controller.state_vector``): super-twisting's integral w per
#: axis (x, y) in slots 0, 1; the PID's position integrals (x, y) in 0, 1, attitude integrals in 2, 3
CSTATE_SIZE = STATE_SLOTS

# --- divergence (stviz.sim uses these thresholds; Simulation._check words them) ---
MAX_TILT_DEG = 85.0
MAX_RATE = 60.0
MAX_ERROR = 100.0
_COS_MAX_TILT = math.cos(math.radians(MAX_TILT_DEG))
DIV_NONE, DIV_NONFINITE, DIV_TILT, DIV_RATE, DIV_ERROR = range(5)
DIVERGENCE_REASONS = {
    DIV_NONFINITE: "the state became NaN or infinite",
    DIV_TILT: f"tilt exceeded {MAX_TILT_DEG:.0f} deg (loss of control)",
    DIV_RATE: f"body rate exceeded {MAX_RATE:.0f} rad/s",
    DIV_ERROR: f"tracking error exceeded {MAX_ERROR:.0f} m",
}


@_kjit_inline
def _divergence(s: tuple[float, ...], ref_x: float, ref_y: float, ref_z: float) -> int:
    """Divergence code of state ``s`` (17-tuple) against the reference position (``DIV_*``; 0 = fine)."""
    # x * 0.0 is +-0 for a finite x and NaN for an infinite or NaN one: one sum tests all 17
    # entries (a loop over the tuple put it on the stack and tested them one by one)
    z = (
        (
            ((s[0] * 0.0 + s[1] * 0.0) + (s[2] * 0.0 + s[3] * 0.0))
            + ((s[4] * 0.0 + s[5] * 0.0) + (s[6] * 0.0 + s[7] * 0.0))
        )
        + (
            ((s[8] * 0.0 + s[9] * 0.0) + (s[10] * 0.0 + s[11] * 0.0))
            + ((s[12] * 0.0 + s[13] * 0.0) + (s[14] * 0.0 + s[15] * 0.0))
        )
        + s[16] * 0.0
    )
    if z != 0.0:  # NaN
        return DIV_NONFINITE
    cos_tilt = 1.0 - 2.0 * (s[7] * s[7] + s[8] * s[8])
    if cos_tilt < _COS_MAX_TILT:
        return DIV_TILT
    if abs(s[10]) > MAX_RATE or abs(s[11]) > MAX_RATE or abs(s[12]) > MAX_RATE:
        return DIV_RATE
    dx, dy, dz = s[0] - ref_x, s[1] - ref_y, s[2] - ref_z
    if math.sqrt(dx * dx + dy * dy + dz * dz) > MAX_ERROR:
        return DIV_ERROR
    return DIV_NONE


@_kjit
def check_state(x: NDArray[np.float64], ref_x: float, ref_y: float, ref_z: float) -> int:
    """Divergence code of state ``x`` (17,) against the reference position (``DIV_*``; 0 = fine)."""
    B = np.zeros(BLOCK_ROWS * LANES)
    for i in range(STATE_SIZE):
        B[(B_X + i) * LANES] = x[i]
    return _divergence(lane_state(B, 0), ref_x, ref_y, ref_z)


# --- the kernel's rows of a block (after stviz.model's BLOCK_ROWS) ------------------
KB_G = BLOCK_ROWS  #: gains (``G_*``), GAINS_SIZE rows
KB_R = KB_G + GAINS_SIZE  #: reference (``R_*``), REF_SIZE rows
KB_CS = KB_R + REF_SIZE  #: controller state, CSTATE_SIZE rows
KB_SIDE = KB_CS + CSTATE_SIZE  #: controller-side settings (``stviz.sensors.SIDE_*``), SIDE_SIZE rows
KB_ROWS = KB_SIDE + SIDE_SIZE


@_kjit_inline
def _b(B: NDArray[np.float64], row: int, lane: int) -> float:
    return B[row * LANES + lane]


# --- one control instant of one lane ------------------------------------------------
# What ``Simulation.step()`` does before it integrates, in three parts that the controller pieces
# (:func:`_lane_piece`) put together: the observation (:func:`_observe`, common to every
# controller), the controller's horizontal law (``_law_*``) and the output (:func:`_lane_out`:
# mixing and the trace row). Each part compiles once, whichever pieces use it.

#: what :func:`_observe` returns, by position
(O_T, O_G, O_IYY, O_IXX, O_RX, O_RY, O_RZ, O_ROLL, O_PITCH, O_YAW, O_DROLL, O_DPITCH, O_RA0, O_RA1,
 O_EX1, O_EX2, O_EX3, O_EX4, O_EY1, O_EY2, O_EY3, O_EY4, O_THRUST, O_TAUZ,
 O_KX1, O_KX2, O_KX3, O_KY1, O_KY2, O_KY3, O_SX, O_SY, O_WX, O_WY) = range(34)  # fmt: skip


@_kjit_inline
def _observe(
    B: NDArray[np.float64], ln: int, k: int, period: float, xm: tuple[float, ...]
) -> tuple[float, ...]:
    """The common part of a control instant ``k`` of lane ``ln``: reference, observation, altitude and yaw.

    Samples the reference at t = k * period, observes what the controller sees, ``xm`` (17-tuple:
    the lane's state, or what ``stviz.sensors.measure`` made of it), in the heading frame, runs the
    altitude and yaw loops and the sliding variables; returns the ``O_*`` tuple the laws and
    :func:`_lane_out` read. The controller believes the model of rows KB_SIDE.
    """
    t = k * period
    g = _b(B, B_P + P_G, ln)
    iyy, ixx = _b(B, KB_SIDE + SIDE_IYY, ln), _b(B, KB_SIDE + SIDE_IXX, ln)
    # reference (stviz.reference.CubicReference.sample)
    t_end = _b(B, KB_R + R_TEND, ln)
    rx, rdx, rddx, rdddx = ref_sample(
        t, _b(B, KB_R + R_X0, ln), _b(B, KB_R + R_A2X, ln), _b(B, KB_R + R_A3X, ln),
        _b(B, KB_R + R_A4X, ln), _b(B, KB_R + R_A5X, ln), t_end,
    )  # fmt: skip
    ry, rdy, rddy, rdddy = ref_sample(
        t, _b(B, KB_R + R_Y0, ln), _b(B, KB_R + R_A2Y, ln), _b(B, KB_R + R_A3Y, ln),
        _b(B, KB_R + R_A4Y, ln), _b(B, KB_R + R_A5Y, ln), t_end,
    )  # fmt: skip
    rz = _b(B, KB_R + R_ALT, ln)

    # observation in the heading frame (stviz.control.base.observe), of what the controller sees
    roll, pitch, yaw, droll, dpitch, dyaw, c, s, tan_roll, tan_pitch, cos_tilt = attitude(
        xm[6], xm[7], xm[8], xm[9], xm[10], xm[11], xm[12]
    )
    vx, vy = xm[0] - rx, xm[1] - ry
    ep0, ep1 = c * vx + s * vy, -s * vx + c * vy
    vx, vy = xm[3] - rdx, xm[4] - rdy
    ev0, ev1 = c * vx + s * vy, -s * vx + c * vy
    ra0, ra1 = c * rddx + s * rddy, -s * rddx + c * rddy
    rj0, rj1 = c * rdddx + s * rdddy, -s * rdddx + c * rdddy
    ex1, ex2, ex3, ex4 = axis_errors(SIGMA_X, g, ep0, ev0, tan_pitch, dpitch, 0.0, 0.0, ra0, rj0)
    ey1, ey2, ey3, ey4 = axis_errors(SIGMA_Y, g, ep1, ev1, tan_roll, droll, 0.0, 0.0, ra1, rj1)

    # common loops (stviz.control.base.Controller.update)
    thrust = altitude_thrust(
        _b(B, KB_SIDE + SIDE_MASS, ln),
        g,
        xm[2],
        xm[5],
        rz,
        _b(B, KB_G + G_ALT_KP, ln),
        _b(B, KB_G + G_ALT_KD, ln),
        cos_tilt,
    )
    tau_z = yaw_torque(
        _b(B, KB_G + G_YAW_A1, ln), _b(B, KB_G + G_YAW_A2, ln), yaw, dyaw, _b(B, KB_R + R_YAW, ln)
    )
    kx1, kx2, kx3 = _b(B, KB_G + G_STX_K1, ln), _b(B, KB_G + G_STX_K2, ln), _b(B, KB_G + G_STX_K3, ln)
    ky1, ky2, ky3 = _b(B, KB_G + G_STY_K1, ln), _b(B, KB_G + G_STY_K2, ln), _b(B, KB_G + G_STY_K3, ln)
    s_x = sliding_variable(ex1, ex2, ex3, ex4, kx1, kx2, kx3)
    s_y = sliding_variable(ey1, ey2, ey3, ey4, ky1, ky2, ky3)

    # the controller's integral state as this instant's law uses it (super-twisting's w), for the trace
    w_x, w_y = _b(B, KB_CS + 0, ln), _b(B, KB_CS + 1, ln)
    return (
        t, g, iyy, ixx, rx, ry, rz, roll, pitch, yaw, droll, dpitch, ra0, ra1,
        ex1, ex2, ex3, ex4, ey1, ey2, ey3, ey4, thrust, tau_z,
        kx1, kx2, kx3, ky1, ky2, ky3, s_x, s_y, w_x, w_y,
    )  # fmt: skip


# the horizontal laws: (x-axis torque on pitch, y-axis torque on roll, s_x, s_y)
@_kjit_inline
def _law_pd(B: NDArray[np.float64], ln: int, o: tuple[float, ...]) -> tuple[float, float, float, float]:
    """PD (``stviz.control.pd``) on observation ``o``."""
    g = o[O_G]
    akp, akd, tilt = (
        _b(B, KB_G + G_PDA_KP, ln),
        _b(B, KB_G + G_PDA_KD, ln),
        _b(B, KB_G + G_PDA_MAX_TILT, ln),
    )
    tau_xaxis = pd_axis(
        SIGMA_X, g, o[O_IYY], o[O_EX1], o[O_EX2], o[O_RA0], o[O_PITCH], o[O_DPITCH],
        _b(B, KB_G + G_PDX_KP, ln), _b(B, KB_G + G_PDX_KD, ln), akp, akd, tilt,
    )  # fmt: skip
    tau_yaxis = pd_axis(
        SIGMA_Y, g, o[O_IXX], o[O_EY1], o[O_EY2], o[O_RA1], o[O_ROLL], o[O_DROLL],
        _b(B, KB_G + G_PDY_KP, ln), _b(B, KB_G + G_PDY_KD, ln), akp, akd, tilt,
    )  # fmt: skip
    return tau_xaxis, tau_yaxis, o[O_SX], o[O_SY]


@_kjit_inline
def _law_pid(
    B: NDArray[np.float64], ln: int, o: tuple[float, ...], period: float
) -> tuple[float, float, float, float]:
    """PID (``stviz.control.pid``) on observation ``o``; updates its integrals in rows KB_CS."""
    g, thrust = o[O_G], o[O_THRUST]
    akp, aki, akd, tilt = (
        _b(B, KB_G + G_PIDA_KP, ln),
        _b(B, KB_G + G_PIDA_KI, ln),
        _b(B, KB_G + G_PIDA_KD, ln),
        _b(B, KB_G + G_PIDA_MAX_TILT, ln),
    )
    tau_max = torque_limit(thrust, _b(B, B_P + P_ARM, ln), _b(B, B_P + P_FMAX, ln))
    cs0, cs1 = (KB_CS + 0) * LANES + ln, (KB_CS + 1) * LANES + ln
    cs2, cs3 = (KB_CS + 2) * LANES + ln, (KB_CS + 3) * LANES + ln
    tau_xaxis, B[cs0], B[cs2] = pid_axis(
        SIGMA_X, g, o[O_IYY], o[O_EX1], o[O_EX2], o[O_RA0], o[O_PITCH], o[O_DPITCH],
        _b(B, KB_G + G_PIDX_KP, ln), _b(B, KB_G + G_PIDX_KI, ln), _b(B, KB_G + G_PIDX_KD, ln),
        akp, aki, akd, tilt, tau_max, B[cs0], B[cs2], period,
    )  # fmt: skip
    tau_yaxis, B[cs1], B[cs3] = pid_axis(
        SIGMA_Y, g, o[O_IXX], o[O_EY1], o[O_EY2], o[O_RA1], o[O_ROLL], o[O_DROLL],
        _b(B, KB_G + G_PIDY_KP, ln), _b(B, KB_G + G_PIDY_KI, ln), _b(B, KB_G + G_PIDY_KD, ln),
        akp, aki, akd, tilt, tau_max, B[cs1], B[cs3], period,
    )  # fmt: skip
    return tau_xaxis, tau_yaxis, o[O_SX], o[O_SY]


@_kjit_inline
def _law_st(
    B: NDArray[np.float64], ln: int, o: tuple[float, ...], period: float
) -> tuple[float, float, float, float]:
    """Super-twisting (``stviz.control.super_twisting``) on observation ``o``; updates w in rows KB_CS."""
    kappa_x = SIGMA_X * o[O_G] / o[O_IYY]
    kappa_y = SIGMA_Y * o[O_G] / o[O_IXX]
    cs0, cs1 = (KB_CS + 0) * LANES + ln, (KB_CS + 1) * LANES + ln
    cs2, cs3 = (KB_CS + 2) * LANES + ln, (KB_CS + 3) * LANES + ln
    implicit = _b(B, KB_G + G_ST_IMPLICIT, ln) != 0.0
    saturated = _b(B, KB_G + G_ST_SATURATED, ln) != 0.0
    tau_max = torque_limit(o[O_THRUST], _b(B, B_P + P_ARM, ln), _b(B, B_P + P_FMAX, ln)) if saturated else 0.0
    tau_xaxis, s_x, B[cs0], B[cs2] = super_twisting_axis(
        o[O_EX1], o[O_EX2], o[O_EX3], o[O_EX4], _b(B, KB_G + G_STX_K0, ln), o[O_KX1], o[O_KX2], o[O_KX3],
        _b(B, KB_G + G_STX_G1, ln), _b(B, KB_G + G_STX_G2, ln), kappa_x,
        B[cs0], B[cs2], period, implicit, saturated, tau_max,
    )  # fmt: skip
    tau_yaxis, s_y, B[cs1], B[cs3] = super_twisting_axis(
        o[O_EY1], o[O_EY2], o[O_EY3], o[O_EY4], _b(B, KB_G + G_STY_K0, ln), o[O_KY1], o[O_KY2], o[O_KY3],
        _b(B, KB_G + G_STY_G1, ln), _b(B, KB_G + G_STY_G2, ln), kappa_y,
        B[cs1], B[cs3], period, implicit, saturated, tau_max,
    )  # fmt: skip
    return tau_xaxis, tau_yaxis, s_x, s_y


@_kjit_inline
def _law_smc(
    B: NDArray[np.float64], ln: int, o: tuple[float, ...], smooth: bool
) -> tuple[float, float, float, float]:
    """First-order sliding mode (``stviz.control.smc``, sign, or tanh if ``smooth``) on observation ``o``."""
    kappa_x = SIGMA_X * o[O_G] / o[O_IYY]
    kappa_y = SIGMA_Y * o[O_G] / o[O_IXX]
    s_x, s_y = o[O_SX], o[O_SY]
    nu_x = first_order_smc(
        s_x, _b(B, KB_G + G_SMCX_GAIN, ln), _b(B, KB_G + G_SMCX_EPS, ln) if smooth else 0.0
    )
    nu_y = first_order_smc(
        s_y, _b(B, KB_G + G_SMCY_GAIN, ln), _b(B, KB_G + G_SMCY_EPS, ln) if smooth else 0.0
    )
    tau_xaxis = (
        -equivalent_term(o[O_EX2], o[O_EX3], o[O_EX4], o[O_KX1], o[O_KX2], o[O_KX3]) + nu_x
    ) / kappa_x
    tau_yaxis = (
        -equivalent_term(o[O_EY2], o[O_EY3], o[O_EY4], o[O_KY1], o[O_KY2], o[O_KY3]) + nu_y
    ) / kappa_y
    return tau_xaxis, tau_yaxis, s_x, s_y


@_kjit_inline
def _lane_out(
    B: NDArray[np.float64],
    ln: int,
    row_out: NDArray[np.float64],
    o: tuple[float, ...],
    law: tuple[float, float, float, float],
) -> None:
    """Mix the law's torques ``law`` into the rotor command (rows B_F) and write the trace row
    (ROW_SIZE,) of this instant into ``row_out``: the true state, the reference, the commands."""
    tau_xaxis, tau_yaxis, s_x, s_y = law
    thrust, tau_z = o[O_THRUST], o[O_TAUZ]
    x = lane_state(B, ln)
    f1, f2, f3, f4 = mix_values(
        thrust,
        tau_yaxis,
        tau_xaxis,
        tau_z,
        _b(B, B_P + P_ARM, ln),
        _b(B, B_P + P_YAW, ln),
        _b(B, B_P + P_FMAX, ln),
    )
    o_f = B_F * LANES + ln
    B[o_f], B[o_f + LANES], B[o_f + 2 * LANES], B[o_f + 3 * LANES] = f1, f2, f3, f4

    # the trace row of this instant (stviz.sim.Simulation._row): the true state
    roll, pitch, yaw = o[O_ROLL], o[O_PITCH], o[O_YAW]
    if _b(B, KB_SIDE + SIDE_ON, ln) != 0.0:
        roll, pitch, yaw = euler_from_quat(x[6], x[7], x[8], x[9])
    row_out[C_T] = o[O_T]
    row_out[C_X], row_out[C_Y], row_out[C_Z] = x[0], x[1], x[2]
    row_out[C_XREF], row_out[C_YREF], row_out[C_ZREF] = o[O_RX], o[O_RY], o[O_RZ]
    row_out[C_VX], row_out[C_VY], row_out[C_VZ] = x[3], x[4], x[5]
    row_out[C_ROLL], row_out[C_PITCH], row_out[C_YAW] = roll, pitch, yaw
    row_out[C_P], row_out[C_Q], row_out[C_R] = x[10], x[11], x[12]
    row_out[C_THRUST] = thrust
    row_out[C_TAUX], row_out[C_TAUY], row_out[C_TAUZ] = tau_yaxis, tau_xaxis, tau_z
    row_out[C_SX], row_out[C_SY] = s_x, s_y
    row_out[C_F1], row_out[C_F1 + 1], row_out[C_F1 + 2], row_out[C_F1 + 3] = f1, f2, f3, f4
    for i in range(3):
        row_out[C_WINDX + i] = _b(B, B_W0 + i, ln)
    row_out[C_DISTX], row_out[C_DISTX + 1] = _b(B, B_T0, ln), _b(B, B_T0 + 1, ln)
    row_out[C_WX], row_out[C_WX + 1] = o[O_WX], o[O_WY]
    for i in range(4):
        row_out[C_ROTOR1 + i] = x[13 + i]


# --- metrics, accumulated on the fly (stviz.analysis.axis_metrics) -------------------
#: metric indices, in the order of stviz.analysis.METRIC_NAMES
M_RMSE, M_IAE, M_ISE, M_MAX_ABS, M_FINAL_ABS, M_SETTLING, M_EFFORT, M_CHATTERING, M_MAX_ANGLE = range(9)
N_METRICS = 9
_METRICS = (
    "rmse", "iae", "ise", "max_abs", "final_abs", "settling_time", "effort", "chattering", "max_angle_deg",
)  # fmt: skip
if tuple(METRIC_NAMES) != _METRICS:  # pragma: no cover - a layout change must be mirrored here
    raise ImportError("stviz.kernel's M_* constants no longer match stviz.analysis.METRIC_NAMES")

# accumulator slots per axis
_A_N, _A_T0, _A_T1, _A_SE2, _A_SAE, _A_MAX, _A_LAST, _A_SU2, _A_SDU, _A_UPREV, _A_OUT, _A_TSETTLE = range(12)
_A_MAXANG = 12
_A_SIZE = 13


@_kjit_inner
def _acc_reset(acc: NDArray[np.float64]) -> None:
    for i in range(_A_SIZE):
        acc[i] = 0.0
    acc[_A_TSETTLE] = np.nan


@_kjit_inline
def _accumulate(
    acc: NDArray[np.float64], t: float, e: float, u: float, angle: float, band: float, t_next: float
) -> None:
    """Add one control-rate sample (time t s, error e m, torque u N m, tilt angle rad) to one axis's sums.

    ``t_next`` is the time of the next sample: where |e| has been inside ``band``
    since, if this sample is the last one outside.
    """
    n = acc[_A_N]
    ae = abs(e)
    if n == 0.0:
        acc[_A_T0] = t
        acc[_A_MAX] = ae
    else:
        if n == 1.0:
            acc[_A_T1] = t
        acc[_A_SDU] += abs(u - acc[_A_UPREV])
        if ae > acc[_A_MAX]:
            acc[_A_MAX] = ae
    acc[_A_SE2] += e * e
    acc[_A_SAE] += ae
    acc[_A_LAST] = ae
    acc[_A_SU2] += u * u
    acc[_A_UPREV] = u
    aa = abs(angle)
    if n == 0.0 or aa > acc[_A_MAXANG]:
        acc[_A_MAXANG] = aa
    if ae > band:
        acc[_A_OUT] = 1.0
        acc[_A_TSETTLE] = t_next
    else:
        acc[_A_OUT] = 0.0
    acc[_A_N] = n + 1.0


@_kjit_inner
def _finish(acc: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """Metrics (N_METRICS,) from one axis's sums; NaN where axis_metrics gives NaN or None."""
    n = acc[_A_N]
    if n == 0.0:
        for i in range(N_METRICS):
            out[i] = np.nan
        return
    dt = acc[_A_T1] - acc[_A_T0] if n > 1.0 else 0.0
    span = max(dt * n, 1e-12)
    out[M_RMSE] = math.sqrt(acc[_A_SE2] / n)
    out[M_IAE] = acc[_A_SAE] * dt
    out[M_ISE] = acc[_A_SE2] * dt
    out[M_MAX_ABS] = acc[_A_MAX]
    out[M_FINAL_ABS] = acc[_A_LAST]
    if acc[_A_OUT] != 0.0:
        out[M_SETTLING] = np.nan  # outside the band at the last sample: never settles
    elif math.isnan(acc[_A_TSETTLE]):
        out[M_SETTLING] = acc[_A_T0]  # never outside
    else:
        out[M_SETTLING] = acc[_A_TSETTLE]
    out[M_EFFORT] = acc[_A_SU2] * dt
    out[M_CHATTERING] = acc[_A_SDU] / span
    out[M_MAX_ANGLE] = math.degrees(acc[_A_MAXANG])


#: _fly's work array: the block (KB_ROWS rows), then LANES trace rows, then LANES x 2 metric sums,
_W_ROWS = KB_ROWS * LANES
_W_ACC = _W_ROWS + LANES * ROW_SIZE
_W_LIVE = _W_ACC + LANES * 2 * _A_SIZE  #: then LANES flags: 1.0 while the lane flies this instant
_W_SIZE = _W_LIVE + LANES


@_kjit_inline
def _row_of(W: NDArray[np.float64], lane: int) -> NDArray[np.float64]:
    """The trace row (ROW_SIZE,) of ``lane``'s current instant in _fly's work array."""
    return W[_W_ROWS + lane * ROW_SIZE : _W_ROWS + (lane + 1) * ROW_SIZE]


@_kjit_inline
def _acc_of(W: NDArray[np.float64], slot: int) -> NDArray[np.float64]:
    """The metric sums (_A_SIZE,) of ``slot`` = 2 lane + axis (0 x, 1 y) in _fly's work array."""
    o = _W_ACC + slot * _A_SIZE
    return W[o : o + _A_SIZE]


@_kjit_inline
def _imin(a: int, b: int) -> int:
    return a if a < b else b


def _sums_piece(p: Any, m: int, what: int, pbands: Any, t_next: float, pout: Any) -> None:
    """The metric sums of lanes 0..m-1 in _fly's work array at ``p`` (a piece of its own, as the plant is).

    ``what`` 0 resets them; 1 adds each flying lane's trace row of this instant (settling bands
    ``bands`` (m, 2) m at ``pbands``, next sample at ``t_next`` s); 2 writes their metrics
    (m, 2, N_METRICS), x then y, at ``pout``.
    """
    B = _view(p, _W_SIZE)
    for ln in range(m):
        ax, ay = _acc_of(B, 2 * ln), _acc_of(B, 2 * ln + 1)
        if what == 0:
            _acc_reset(ax)
            _acc_reset(ay)
        elif what == 1:
            if B[_W_LIVE + ln] != 0.0:
                bands = _view2(pbands, m, 2)
                row = _row_of(B, ln)
                _accumulate(
                    ax, row[C_T], row[C_X] - row[C_XREF], row[C_TAUY], row[C_PITCH], bands[ln, 0], t_next
                )
                _accumulate(
                    ay, row[C_T], row[C_Y] - row[C_YREF], row[C_TAUX], row[C_ROLL], bands[ln, 1], t_next
                )
        else:
            out = _view3(pout, m, 2, N_METRICS)
            _finish(ax, out[ln, 0])
            _finish(ay, out[ln, 1])


# --- the pieces _fly calls -------------------------------------------------------------
def _plant_piece(p: Any, m: int, substeps: int, dt: float) -> None:
    """The plant: ``stviz.model.integrate_block`` over lanes 0..m-1 of _fly's work array at ``p``."""
    integrate_block(_view(p, _W_SIZE), m, substeps, dt)


def _held_plant_piece(p: Any, m: int, substeps: int, dt: float) -> None:
    """The plant of a block without motor lag: ``stviz.model.integrate_block_held`` (the same bits)."""
    integrate_block_held(_view(p, _W_SIZE), m, substeps, dt)


def _lane_piece(ctrl_id: int, sensed: bool) -> Any:
    """Controller ``ctrl_id`` at one instant of each flying lane of a block, seeing a measured state if ``sensed``.

    The piece, ``lane(p, m, k, period, pM, pSS, ss_width, pnoise, n_noise, noise_rows, pnoise_idx)``,
    takes _fly's work array at ``p`` (lanes 0..m-1, those flagged flying) and the block's
    controller side: its settings rows ``M`` (m, SIDE_SIZE), sensor state ``SS`` (m, ss_width),
    the noise (n_noise, noise_rows, NOISE_SIZE) and each lane's noise index (m,) (pointers and
    sizes; read only when ``sensed``). ``ctrl_id`` and ``sensed`` are constants of the compiled
    piece: its branches on them are pruned before typing.
    """

    def lane(
        p: Any, m: int, k: int, period: float, pm: Any, pss: Any, ss_w: int, pn: Any, n_noise: int,
        n_rows: int, pni: Any,
    ) -> None:  # fmt: skip
        B = _view(p, _W_SIZE)
        for ln in range(m):
            if B[_W_LIVE + ln] == 0.0:
                continue
            xs = lane_state(B, ln)
            if sensed:  # the controller sees what stviz.sensors.measure makes of the state
                M, SS = _view2(pm, m, SIDE_SIZE), _view2(pss, m, ss_w)
                noise, idx = _view3(pn, n_noise, n_rows, NOISE_SIZE), _viewi(pni, m)
                xs = measure(xs, M[ln], SS[ln], noise[idx[ln]], k, period)
            o = _observe(B, ln, k, period, xs)
            # ctrl_id is a constant of the compiled piece: numba prunes the other branches before typing
            if ctrl_id == CTRL_PD:
                law = _law_pd(B, ln, o)
            elif ctrl_id == CTRL_PID:
                law = _law_pid(B, ln, o, period)
            elif ctrl_id == CTRL_ST:
                law = _law_st(B, ln, o, period)
            else:
                law = _law_smc(B, ln, o, ctrl_id == CTRL_SMC_TANH)
            _lane_out(B, ln, _row_of(B, ln), o, law)

    return lane


@_kjit
def _fly(
    x: NDArray[np.float64],
    cstate: NDArray[np.float64],
    G: NDArray[np.float64],
    P: NDArray[np.float64],
    R: NDArray[np.float64],
    wind: NDArray[np.float64],
    wind_idx: NDArray[np.int64],
    tau: NDArray[np.float64],
    tau_idx: NDArray[np.int64],
    M: NDArray[np.float64],
    SS: NDArray[np.float64],
    noise: NDArray[np.float64],
    noise_idx: NDArray[np.int64],
    d0: int,
    k0: int,
    n_steps: int,
    period: float,
    substeps: int,
    dt: float,
    metrics_from: float,
    bands: NDArray[np.float64],
    trace: NDArray[np.float64],
    metrics: NDArray[np.float64],
    steps_out: NDArray[np.int64],
    code_out: NDArray[np.int64],
    plant: Any,
    lane: Any,
    sums: Any,
) -> None:
    """The one compiled loop: fly N vehicles, LANES at a time, ``n_steps`` control periods from instant ``k0``.

    Every path steps through here: :func:`control_step` (one vehicle, one
    period), :func:`simulate` (one vehicle, a whole run with its trace) and
    :func:`run_batch` (N vehicles, metrics only, on several threads).

    Every vehicle flies controller ``lane`` over plant ``plant``, its metrics summed by ``sums``
    (the pieces of :func:`pieces`: C functions' addresses compiled, Python functions interpreted). Per vehicle v: ``x`` (N, 17)
    state and ``cstate`` (N, CSTATE_SIZE) controller state, both updated in place (at divergence
    they keep the diverged values); ``G`` (N, GAINS_SIZE);
    ``P`` (N, PARAM_SIZE); ``R`` (N, REF_SIZE); the wind ``wind[wind_idx[v]]``
    and torque ``tau[tau_idx[v]]``, (K, 3) series whose row i is control instant
    ``d0 + i`` (held at their last row); ``bands`` (N, 2) settling bands m.
    The controller side (``stviz.sensors``): ``M`` (N, SIDE_SIZE) the believed
    model and the sensor settings; ``SS`` (N, width) the sensor state, updated
    in place (zeros at the start of a run); the noise ``noise[noise_idx[v]]``,
    (K', NOISE_SIZE) standard normals whose row k is control instant k (read by a ``sensed``
    controller piece only). Outputs: ``trace`` (N, n_steps, ROW_SIZE) rows, or (0, ...) for none;
    ``metrics`` (N, 2, N_METRICS) over t >= ``metrics_from``, or (0, ...) for
    none; ``steps_out`` (N,) periods flown; ``code_out`` (N,) ``DIV_*``.
    A vehicle stops at divergence; the row of the diverging period is its last.
    """
    n = x.shape[0]
    # one allocation (each array shape or dtype allocated is a compile of its own): the block,
    # then each lane's trace row of this instant, then each lane's metric sums per axis
    B = np.zeros(_W_SIZE)
    with_trace = trace.shape[0] > 0
    with_metrics = metrics.shape[0] > 0
    start = metrics_from - 1e-12  # the window of stviz.analysis.axis_metrics
    last_w, last_t = wind.shape[1] - 1, tau.shape[1] - 1
    for b0 in range(0, n, LANES):
        m = LANES if n - b0 > LANES else n - b0
        for ln in range(m):
            v = b0 + ln
            for i in range(STATE_SIZE):
                B[(B_X + i) * LANES + ln] = x[v, i]
            for i in range(PARAM_SIZE):
                B[(B_P + i) * LANES + ln] = P[v, i]
            for i in range(GAINS_SIZE):
                B[(KB_G + i) * LANES + ln] = G[v, i]
            for i in range(REF_SIZE):
                B[(KB_R + i) * LANES + ln] = R[v, i]
            for i in range(CSTATE_SIZE):
                B[(KB_CS + i) * LANES + ln] = cstate[v, i]
            for i in range(SIDE_SIZE):
                B[(KB_SIDE + i) * LANES + ln] = M[v, i]
            steps_out[v] = n_steps
            code_out[v] = DIV_NONE  # the lane flies while its code is DIV_NONE
        # the block's rows of the per-vehicle arrays the pieces read (C pointers when compiled)
        pM, pSS, pnidx = _address(M[b0 : b0 + m]), _address(SS[b0 : b0 + m]), _address(noise_idx[b0 : b0 + m])
        pbands, pmetrics = _address(bands[b0 : b0 + m]), _address(metrics[b0 : b0 + m])
        _call(sums, (_address(B), m, 0, pbands, 0.0, pmetrics))
        live = m
        for j in range(n_steps):
            k = k0 + j
            i0 = k - d0 if k > d0 else 0
            ja, jb = _imin(i0, last_w), _imin(i0 + 1, last_w)
            ta, tb = _imin(i0, last_t), _imin(i0 + 1, last_t)
            for ln in range(m):
                flying = code_out[b0 + ln] == DIV_NONE
                B[_W_LIVE + ln] = 1.0 if flying else 0.0
                if flying:
                    wi, ti = wind_idx[b0 + ln], tau_idx[b0 + ln]
                    for i in range(3):
                        B[(B_W0 + i) * LANES + ln] = wind[wi, ja, i]
                        B[(B_W1 + i) * LANES + ln] = wind[wi, jb, i]
                        B[(B_T0 + i) * LANES + ln] = tau[ti, ta, i]
                        B[(B_T1 + i) * LANES + ln] = tau[ti, tb, i]
            _call(lane, (
                _address(B), m, k, period, pM, pSS, SS.shape[1], _address(noise), noise.shape[0],
                noise.shape[1], pnidx,
            ))  # fmt: skip
            _call(plant, (_address(B), m, substeps, dt))
            # the flying lanes' rows of this instant (t = k period, as the controller piece wrote it)
            if with_metrics and k * period >= start:
                _call(sums, (_address(B), m, 1, pbands, (k + 1) * period, pmetrics))
            for ln in range(m):
                v = b0 + ln
                if code_out[v] != DIV_NONE:
                    continue
                row = _row_of(B, ln)
                code = _divergence(lane_state(B, ln), row[C_XREF], row[C_YREF], row[C_ZREF])
                if with_trace:
                    for i in range(ROW_SIZE):
                        trace[v, j, i] = row[i]
                if code != DIV_NONE:
                    steps_out[v] = j + 1
                    code_out[v] = code
                    live -= 1
                    for i in range(STATE_SIZE):
                        x[v, i] = B[(B_X + i) * LANES + ln]
                        # a benign state for the idle lane, which still rides along in integrate_block
                        B[(B_X + i) * LANES + ln] = 1.0 if i == 6 else 0.0
                    for i in range(CSTATE_SIZE):
                        cstate[v, i] = B[(KB_CS + i) * LANES + ln]
            if live == 0:
                break
        for ln in range(m):
            v = b0 + ln
            if code_out[v] == DIV_NONE:
                for i in range(STATE_SIZE):
                    x[v, i] = B[(B_X + i) * LANES + ln]
                for i in range(CSTATE_SIZE):
                    cstate[v, i] = B[(KB_CS + i) * LANES + ln]
        if with_metrics:
            _call(sums, (_address(B), m, 2, pbands, 0.0, pmetrics))


# --- the pieces, compiled on first use; the first compile in two processes ---------------
#: ``STVIZ_COMPILE_PROCESSES``: 1 compiles a cold kernel in this process alone, 2 with a helper
#: process whatever the load; unset: with the helper when a second core is idle (measured while numba
#: loads its registries, see :func:`_start_helper`)
COMPILE_PROCESSES_ENV = "STVIZ_COMPILE_PROCESSES"
#: the keys of the plant pieces: with motor lag, and without (the rotors give the command all along);
#: a controller's is ("lane", ctrl_id, sensed)
PLANT, HELD_PLANT = ("plant", True), ("plant", False)
SUMS = ("sums",)  #: the key of the metric sums' piece
_PIECES: dict[tuple[Any, ...], Any] = {}  #: key -> compiled piece (numba cfunc)
_PY_PIECES: dict[tuple[Any, ...], Any] = {}  #: key -> its Python function (the interpreted kernel)
_PIECES_LOCK = threading.RLock()
#: controller key + plant key -> the addresses of their pieces, as :func:`pieces` hands them out (the
#: cfuncs in _PIECES keep the machine code alive)
_ADDRESSES: dict[tuple[Any, ...], tuple[int, int, int]] = {}


def _piece_function(key: tuple[Any, ...]) -> Any:
    """The Python function of piece ``key`` (its source is the compiled piece's)."""
    fn = _PY_PIECES.get(key)
    if fn is None:
        if key[0] == "lane":
            fn = _PY_PIECES[key] = _lane_piece(int(key[1]), bool(key[2]))
        else:
            fn = _PY_PIECES[key] = {PLANT: _plant_piece, HELD_PLANT: _held_plant_piece, SUMS: _sums_piece}[
                key
            ]
    return fn


def _compile_piece(key: tuple[Any, ...]) -> Any:
    """Compile piece ``key`` as a C function (numba cfunc, from numba's cache when it is there)."""
    import numba

    sig = _piece_signature(str(key[0]))
    return numba.cfunc(sig, cache=True, fastmath=False, error_model="numpy")(_piece_function(key))


def _piece_signature(kind: str) -> Any:
    """The C signature of a piece of ``kind`` (plant, lane or sums)."""
    from numba import types as nt

    f8, i8, p8 = nt.float64, nt.int64, nt.CPointer(nt.float64)
    if kind == "plant":  # work array, lanes, RK4 steps, dt
        return nt.void(p8, i8, i8, f8)
    if kind == "lane":  # work array, lanes, instant, period, the block's controller side
        return nt.void(p8, i8, i8, f8, p8, p8, i8, p8, i8, i8, nt.CPointer(i8))
    return nt.void(p8, i8, i8, p8, f8, p8)  # work array, lanes, what, bands, t_next, out


def _fly_signature() -> tuple[Any, ...]:
    """The argument types every path calls :func:`_fly` with (its one specialisation)."""
    from numba import types as nt

    f8, i8 = nt.float64, nt.int64
    a2, a3, i1 = nt.Array(f8, 2, "C"), nt.Array(f8, 3, "C"), nt.Array(i8, 1, "C")
    plant = lane = sums = i8  # the pieces' addresses
    return (
        a2, a2, a2, a2, a2, a3, i1, a3, i1, a2, a2, a3, i1, i8, i8, i8, f8, i8, f8, f8, a2,
        a3, a3, i1, i1, plant, lane, sums,
    )  # fmt: skip


def pieces(ctrl_id: int, sensed: bool, lag: bool = True) -> tuple[Any, Any, Any]:
    """The plant, the controller and the metric sums' pieces :func:`_fly` flies controller ``ctrl_id`` with.

    ``sensed``: the controller sees the sensors' measured state (``stviz.sensors.SIDE_ON``).
    ``lag``: some vehicle flown has motor lag (``P_TAUM`` > 0); without, the plant is the one
    that holds the rotor thrusts (:data:`HELD_PLANT`: the same bits, about a tenth less work).
    Compiled on first use (the first run after install compiles only the pieces it flies),
    the Python functions while ``stviz._jit.run_interpreted`` is in force. Compiled, what it hands
    out are the pieces' C addresses (:func:`_call` calls them).
    """
    plant, key = piece_keys(ctrl_id, sensed, lag)
    if not JIT_ACTIVE or interpreted_active():
        return _piece_function(plant), _piece_function(key), _piece_function(SUMS)
    got = _ADDRESSES.get(key + plant)
    if got is None:
        prepare([plant, key])
        got = _ADDRESSES[key + plant] = (_PIECES[plant].address, _PIECES[key].address, _PIECES[SUMS].address)
    return got


def piece_keys(ctrl_id: int, sensed: bool, lag: bool = True) -> list[tuple[Any, ...]]:
    """The keys of the plant and controller pieces :func:`pieces` hands out for these arguments."""
    return [PLANT if lag else HELD_PLANT, ("lane", int(ctrl_id), bool(sensed))]


def prepare_ahead(keys: Sequence[tuple[Any, ...]]) -> int:
    """:func:`prepare` the pieces ``keys`` now, together, if the kernel is compiled (0 otherwise).

    For callers about to fly several pieces one after the other (every controller of a run or
    a batch): cold, the compile of all of them splits between two processes at once, where
    each would otherwise compile alone when first flown.
    """
    if not JIT_ACTIVE or interpreted_active():
        return 0
    return prepare(keys)


def built_pieces() -> list[tuple[Any, ...]]:
    """The keys of the pieces compiled (or loaded) in this process so far."""
    return sorted(_PIECES)


def prepare(keys: Sequence[tuple[Any, ...]]) -> int:
    """Compile (or load from numba's cache) the loop, the metric sums and the pieces ``keys``
    (plants, :data:`PLANT` or :data:`HELD_PLANT`, and controllers).

    With a cold cache and a second core idle the compile splits over two processes: a helper process
    compiles its share into numba's cache while this one compiles the rest, then loads the
    helper's share from the cache (``STVIZ_COMPILE_PROCESSES=2`` uses the helper whatever the
    load, ``=1`` never). If the helper fails, this process compiles what it lacks. Returns how
    many compile jobs there were (0: all ready before).
    """
    with _PIECES_LOCK:
        todo = [k for k in dict.fromkeys((SUMS, *keys)) if k not in _PIECES]
        if not todo:
            return 0
        jobs: list[Any] = ([] if _LOOP_OF["fly"].signatures else [_LOOP]) + todo
        fork = _can_fork()
        here, there = _split(jobs, _HELPER_START["fork" if fork else "spawn"])
        helper = _start_helper(there, fork) if there else None
        if helper is None:
            here, there = jobs, []
        COMPILES.append((here, there))
        try:
            _compile_jobs(here)
            if helper is not None:
                helper.wait(timeout=600)
        except BaseException:
            if helper is not None:
                helper.kill()
                helper.wait()
            raise
        _compile_jobs(there)  # from the cache the helper filled (or compiled here if it failed)
        # numba leaves some 150,000 objects alive for the process's lifetime (types, templates,
        # libraries), and every full collection of the garbage collector walked them all: 55-80 ms,
        # landing in whatever allocated next (a batch's set-up). Frozen, collections skip them;
        # what is alive now and later becomes cyclic garbage stays (a collection now frees a few dozen).
        gc.freeze()
        return len(jobs)


#: every :func:`prepare` that compiled: (the jobs done here, those a helper process did)
COMPILES: list[tuple[list[tuple[Any, ...]], list[tuple[Any, ...]]]] = []
_LOOP = ("loop",)  #: the compile job of :func:`_fly` itself
#: :func:`_fly`'s dispatcher, even while ``stviz._jit.run_interpreted`` has swapped the global out
_LOOP_OF = {"fly": _fly}
#: CPU seconds each job takes to compile cold (measured on the 2-core machine the bench runs on), and
#: what a helper process costs before it compiles beyond what this process does (a fork: hardly
#: anything; a new interpreter: its imports)
_COMPILE_COST = {"loop": 1.5, "plant": 1.6, "lane": 2.4, "sums": 0.8}
_HELPER_START = {"fork": 0.05, "spawn": 0.5}


def _compile_jobs(jobs: Sequence[tuple[Any, ...]]) -> None:
    for job in jobs:
        if job == _LOOP:
            _LOOP_OF["fly"].compile(_fly_signature())
        elif job not in _PIECES:
            _PIECES[job] = _compile_piece(job)


def _split(jobs: list[tuple[Any, ...]], start: float) -> tuple[list[Any], list[Any]]:
    """The jobs for this process and those for a helper: the split that finishes first (a few jobs:
    every split is tried), the helper paying its start-up ``start`` (CPU s)."""
    cost = [_COMPILE_COST[j[0]] for j in jobs]
    best: tuple[float, int] = (sum(cost), 0)
    for mask in range(1, 2 ** len(jobs)):
        there = sum(c for i, c in enumerate(cost) if mask >> i & 1)
        best = min(best, (max(sum(cost) - there, start + there), mask))
    mask = best[1]
    return (
        [j for i, j in enumerate(jobs) if not mask >> i & 1],
        [j for i, j in enumerate(jobs) if mask >> i & 1],
    )


def _cpu_sample() -> tuple[float, int, int] | None:
    """(this process's CPU seconds, /proc/stat's all time without guest, its idle + iowait in ticks);
    None where there is no /proc/stat."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        return None
    t = os.times()
    return t.user + t.system, sum(fields[:8]), fields[3] + fields[4]


def _others_busy(sample0: tuple[float, int, int] | None, least: float = 0.1) -> float:
    """How many cores other processes kept busy since ``sample0`` (:func:`_cpu_sample`), over at
    least ``least`` s (it sleeps out the rest); the usable cores where unknown.

    Measured, not the load average: a 1-minute average lags a machine that just went quiet or busy,
    and the count of runnable tasks includes this process's own threads.
    """
    import time

    sample1 = _cpu_sample()
    cores = os.cpu_count() or 1
    if sample0 is None or sample1 is None:  # pragma: no cover - not Linux
        return float(_usable_cores())
    ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    if (sample1[1] - sample0[1]) / ticks / cores < least:
        time.sleep(least - (sample1[1] - sample0[1]) / ticks / cores)
        sample1 = _cpu_sample() or sample1
    window = max(1, sample1[1] - sample0[1]) / ticks / cores  # s
    busy = cores * (1.0 - (sample1[2] - sample0[2]) / max(1, sample1[1] - sample0[1]))
    return max(0.0, busy - (sample1[0] - sample0[0]) / window)


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _can_fork() -> bool:
    """Whether a compile helper would be forked (see :func:`_start_helper`)."""
    return hasattr(os, "fork") and threading.active_count() == 1


def _start_helper(jobs: Sequence[tuple[Any, ...]], fork: bool) -> Any:
    """A process compiling ``jobs`` into numba's cache, if a cold kernel should use one (else None).

    With ``fork`` (:func:`_can_fork`: this process has one thread) the helper is a fork, which
    starts with stviz imported and numba's registries loaded (half a second and a third of one
    that a new interpreter pays before its first job). A process with other threads (the
    dashboard) starts a new interpreter instead: a fork copies only the calling thread, and a lock
    another thread holds would stay held in the child. Either way the helper runs only when a
    second core is idle, measured while numba loads its registries here (which this process's
    first compile does anyway).
    """
    from stviz._jit import kernel_cache_is_cold

    asked = os.environ.get(COMPILE_PROCESSES_ENV, "").strip()
    if asked == "1" or _usable_cores() < 2 or not kernel_cache_is_cold():
        return None
    sample0 = _cpu_sample()
    _load_numba_registries()
    if asked != "2" and _others_busy(sample0) > 0.5:
        return None  # no second idle core: the helper would only share this process's and add its start-up
    return _fork_helper(jobs) if fork else _spawn_helper(jobs)


def _load_numba_registries() -> None:
    """Load numba's typing and lowering registries, which its first compile in a process does."""
    from numba.core.registry import cpu_target

    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()


class _ForkedHelper:
    """The forked compile helper, with the ``wait``/``kill`` of a ``subprocess.Popen``."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def wait(self, timeout: float | None = None) -> int:
        import time

        deadline = None if timeout is None else time.monotonic() + timeout
        delay = 0.001
        while self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
                break
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"the compile helper {self.pid} is still running after {timeout} s")
            time.sleep(delay)
            delay = min(0.01, delay * 2)
        return self.returncode

    def kill(self) -> None:
        if self.returncode is None:
            try:
                os.kill(self.pid, 9)
            except ProcessLookupError:
                pass


def _fork_helper(jobs: Sequence[tuple[Any, ...]]) -> Any:
    try:
        pid = os.fork()
    except OSError:
        return _spawn_helper(jobs)
    if pid:
        return _ForkedHelper(pid)
    code = 1  # the child: compile into the cache and leave without running this process's exit handlers
    try:
        _compile_jobs(jobs)
        code = 0
    finally:
        os._exit(code)


def _spawn_helper(jobs: Sequence[tuple[Any, ...]]) -> Any:
    import subprocess
    import sys
    from pathlib import Path

    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)  # this stviz, whether installed or not
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        return subprocess.Popen(
            [sys.executable, "-c", f"import stviz.kernel as K; K._compile_jobs({list(jobs)!r})"],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        return None


# --- Python faces ---------------------------------------------------------------------
_NO_TRACE = np.empty((0, 1, ROW_SIZE))
_NO_METRICS = np.empty((0, 2, N_METRICS))
_ONE_INDEX = np.zeros(1, dtype=np.int64)
_NO_BANDS = np.zeros((1, 2))
#: the noise of vehicles whose stds are all zero (never read)
NO_NOISE = np.zeros((1, 1, NOISE_SIZE))


def _in(a: Any, dtype: type = np.float64) -> NDArray[Any]:
    """An input array as the compiled loop takes it: C-contiguous and writable (copied if not).

    numba compiles a separate machine-code specialisation for read-only arrays
    (broadcasts, memory maps): one layout keeps it to one compile.
    """
    return np.require(a, dtype=dtype, requirements=["C", "W"])


class _Alias:
    """A writable ``__array_interface__`` onto ``a``'s memory, keeping ``a`` alive."""

    def __init__(self, a: NDArray[Any]) -> None:
        self.base = a
        face = dict(a.__array_interface__)
        face["data"] = (face["data"][0], False)
        self.__array_interface__ = face


def _in_shared(a: Any) -> NDArray[np.float64]:
    """A series the compiled loop only reads (wind, matched torque), without copying a read-only one.

    ``stviz.disturbance.wind_draws`` hands out its kept draws read-only; the loop
    takes them through a writable alias of the same memory (it never writes
    there), so a read-only series costs neither a copy nor a second compile.
    """
    a = np.require(a, dtype=np.float64, requirements=["C"])
    return a if a.flags.writeable else np.asarray(_Alias(a))


def _in_row(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """An input vector as one vehicle's row (1, n)."""
    return _in(a).reshape(1, -1)


def _out_row(a: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """An output (or in-place) vector as one vehicle's row (1, n): a view, so writes reach ``a``."""
    if a.dtype != np.float64 or not a.flags.c_contiguous or not a.flags.writeable:
        raise ValueError(f"{name} must be a writable C-contiguous float64 array")
    return a.reshape(1, -1)


def _fly_one(
    x: NDArray[np.float64],
    cstate: NDArray[np.float64],
    ctrl_id: int,
    G: NDArray[np.float64],
    P: NDArray[np.float64],
    R: NDArray[np.float64],
    wind: NDArray[np.float64],
    tau: NDArray[np.float64],
    k0: int,
    period: float,
    substeps: int,
    dt: float,
    rows: NDArray[np.float64],
    M: NDArray[np.float64] | None,
    SS: NDArray[np.float64] | None,
    noise: NDArray[np.float64] | None,
) -> tuple[int, int]:
    """One vehicle through :func:`_fly` from instant ``k0``, ``rows.shape[1]`` periods, (K, 3)
    series starting at ``k0``; the trace into ``rows`` (1, n, ROW_SIZE). Returns (periods, code).

    ``M`` (SIDE_SIZE,) controller-side settings (None: the true model, sensors off), ``SS`` its
    sensor state (updated in place; None: a fresh one), ``noise`` (K', NOISE_SIZE) or None."""
    steps, code = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    M2 = model_from_params(_in(P)) if M is None else _in_row(M)
    SS2 = sensor_state(M2) if SS is None else _out_row(SS, "SS")
    check_state_width(M2, SS2)
    noise3 = NO_NOISE if noise is None else _in_shared(noise)[None]
    _fly(
        _out_row(x, "x"), _out_row(cstate, "cstate"),
        _in_row(G), _in_row(P), _in_row(R), _in_shared(wind)[None], _ONE_INDEX, _in_shared(tau)[None],
        _ONE_INDEX, M2, SS2, noise3, _ONE_INDEX,
        int(k0), int(k0), rows.shape[1], float(period), int(substeps), float(dt), 0.0, _NO_BANDS,
        rows, _NO_METRICS, steps, code, *pieces(ctrl_id, M2[0, SIDE_ON] != 0.0, _in(P).reshape(-1)[P_TAUM] > 0.0),
    )  # fmt: skip
    return int(steps[0]), int(code[0])


def control_step(
    x: NDArray[np.float64],
    cstate: NDArray[np.float64],
    ctrl_id: int,
    G: NDArray[np.float64],
    P: NDArray[np.float64],
    R: NDArray[np.float64],
    k: int,
    period: float,
    substeps: int,
    dt: float,
    wind0: NDArray[np.float64],
    wind1: NDArray[np.float64],
    tau0: NDArray[np.float64],
    tau1: NDArray[np.float64],
    row_out: NDArray[np.float64],
    M: NDArray[np.float64] | None = None,
    SS: NDArray[np.float64] | None = None,
    noise: NDArray[np.float64] | None = None,
) -> int:
    """One control period from control instant ``k``: what ``Simulation.step()`` does.

    Samples the reference at t = k * period, computes the command for state ``x``
    (17,) with controller ``ctrl_id`` (``CTRL_*``), writes the trace row
    (ROW_SIZE,) of that instant into ``row_out``, integrates ``x`` in place over
    the period (``substeps`` RK4 steps of ``dt``, wind and matched torque going
    linearly from ``*0`` to ``*1``) and updates the controller state ``cstate``
    (CSTATE_SIZE,) in place. Returns the divergence code (``DIV_*``) of the new
    state: nonzero means the run diverged at t = (k + 1) * period.
    One vehicle through the batch loop :func:`_fly`. ``M``, ``SS``, ``noise``: the
    controller side (``stviz.sensors``: settings (SIDE_SIZE,), the sensor state kept from
    step to step, standard normals (K, NOISE_SIZE) by control instant); default the
    true state and model.
    """
    rows = _out_row(row_out, "row_out").reshape(1, 1, ROW_SIZE)
    wind, tau = np.stack((wind0, wind1)), np.stack((tau0, tau1))
    return _fly_one(x, cstate, ctrl_id, G, P, R, wind, tau, k, period, substeps, dt, rows, M, SS, noise)[1]


def simulate(
    x: NDArray[np.float64],
    cstate: NDArray[np.float64],
    ctrl_id: int,
    G: NDArray[np.float64],
    P: NDArray[np.float64],
    R: NDArray[np.float64],
    period: float,
    substeps: int,
    dt: float,
    wind: NDArray[np.float64],
    tau: NDArray[np.float64],
    trace_out: NDArray[np.float64],
    M: NDArray[np.float64] | None = None,
    noise: NDArray[np.float64] | None = None,
) -> tuple[int, int]:
    """Fly ``trace_out.shape[0]`` control periods (or until divergence), one trace row each.

    ``x`` (17,) and ``cstate`` are updated in place; ``wind``, ``tau`` (K, 3):
    m/s and N m at the control instants (held past the end, as
    ``DisturbanceSeries.at``). ``M`` (SIDE_SIZE,), ``noise`` (K, NOISE_SIZE): the
    controller side, as :func:`control_step` takes it. Returns (rows written, divergence code).
    """
    rows = _out_row(trace_out, "trace_out").reshape(1, trace_out.shape[0], ROW_SIZE)
    return _fly_one(x, cstate, ctrl_id, G, P, R, wind, tau, 0, period, substeps, dt, rows, M, None, noise)


# --- Python side ------------------------------------------------------------------
def run_batch(
    x0: NDArray[np.float64],
    G: NDArray[np.float64],
    ctrl: NDArray[np.int64] | int,
    P: NDArray[np.float64],
    R: NDArray[np.float64],
    wind: NDArray[np.float64],
    wind_idx: NDArray[np.int64],
    tau: NDArray[np.float64],
    tau_idx: NDArray[np.int64] | None,
    period: float,
    substeps: int,
    dt: float,
    n_steps: int,
    metrics_from: float,
    bands: NDArray[np.float64],
    M: NDArray[np.float64] | None = None,
    noise: NDArray[np.float64] | None = None,
    noise_idx: NDArray[np.int64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Fly N vehicles through :func:`control_step`'s code, in parallel over blocks of vehicles (threads).

    N is ``len(wind_idx)``. Per vehicle: ``x0`` (N, 17) initial state, ``G`` (N,
    GAINS_SIZE) gains, ``ctrl`` (N,) controller id, ``P`` (N, PARAM_SIZE) vehicle,
    ``R`` (N, REF_SIZE) reference, ``bands`` (N, 2) settling bands m (x, y); each
    may also be given once, for every vehicle (``x0`` (17,), ``G`` (GAINS_SIZE,),
    ``ctrl`` an int, ...). ``wind`` (S, K, 3) m/s at the control instants, vehicle
    v flies ``wind[wind_idx[v]]``; ``tau`` (K, 3) N m for every vehicle, or
    (T, K, 3) with ``tau_idx`` (N,). ``n_steps`` control periods of ``period`` s,
    each ``substeps`` RK4 steps of ``dt`` s. The controller side
    (``stviz.sensors``): ``M`` (N, SIDE_SIZE) or (SIDE_SIZE,), default the true model
    with sensors off; ``noise`` (S', K, NOISE_SIZE) standard normals, vehicle v
    seeing ``noise[noise_idx[v]]`` (default: none, for vehicles without noise).

    A vehicle stops at divergence; its metrics then cover the rows up to it, as
    ``stviz.results.compute_metrics`` of a diverged ``Simulation`` does.

    Returns ``metrics`` (N, 2, N_METRICS), x then y, over the samples with
    t >= metrics_from (indices ``SIDE_*``; a settling time never reached is NaN),
    ``div_time`` (N,) s or NaN, ``div_code`` (N,) ``DIV_*``, ``final_state`` (N, 17).
    Threads: :func:`batch_threads`.
    """
    wind_idx = _in(wind_idx, np.int64)
    n = wind_idx.shape[0]

    def per_vehicle(a: Any, width: int, dtype: type = np.float64) -> NDArray[Any]:
        a = np.asarray(a, dtype=dtype)
        if a.ndim == 1:
            a = np.broadcast_to(a, (n, width))
        if a.shape != (n, width):
            raise ValueError(f"expected shape ({n}, {width}) or ({width},), got {a.shape}")
        return _in(a, dtype)

    ctrl_arr = _in(np.broadcast_to(np.asarray(ctrl, dtype=np.int64), (n,)), np.int64)
    if np.any((ctrl_arr < 0) | (ctrl_arr >= len(CONTROLLERS))):
        raise ValueError(f"controller ids must be in 0..{len(CONTROLLERS) - 1}")
    wind = _in_shared(wind)
    tau = _in_shared(tau)
    if tau.ndim == 2:
        tau = tau[None]
        tau_idx = np.zeros(n, dtype=np.int64)
    elif tau_idx is None:
        raise ValueError("tau of shape (T, K, 3) needs tau_idx")
    tau_idx = _in(tau_idx, np.int64)
    if wind.ndim != 3 or wind.shape[2] != 3 or tau.shape[2] != 3:
        raise ValueError("wind must be (S, K, 3) and tau (K, 3) or (T, K, 3)")
    for name, idx, size in (("wind_idx", wind_idx, wind.shape[0]), ("tau_idx", tau_idx, tau.shape[0])):
        if idx.shape != (n,) or (n and (idx.min() < 0 or idx.max() >= size)):
            raise ValueError(f"{name}: {n} indices in 0..{size - 1} expected")
    x = per_vehicle(x0, STATE_SIZE).copy()
    P_arr = per_vehicle(P, PARAM_SIZE)
    M_arr = _in(model_from_params(P_arr)) if M is None else per_vehicle(M, SIDE_SIZE)
    noise = NO_NOISE if noise is None else _in_shared(noise)
    noise_idx = _in(np.zeros(n, dtype=np.int64) if noise_idx is None else noise_idx, np.int64)
    if noise.ndim != 3 or noise.shape[2] != NOISE_SIZE:
        raise ValueError(f"noise must be (S, K, {NOISE_SIZE})")
    if noise_idx.shape != (n,) or (n and (noise_idx.min() < 0 or noise_idx.max() >= noise.shape[0])):
        raise ValueError(f"noise_idx: {n} indices in 0..{noise.shape[0] - 1} expected")
    SS = sensor_state(M_arr)
    # each _fly call flies one controller piece (controller, sensors on or off) over one plant (motor
    # lag or not): the vehicles go in the order of their pieces, and back (a vehicle flies the same bits in any lane of any block)
    key = 4 * ctrl_arr + 2 * (M_arr[:, SIDE_ON] != 0.0) + (P_arr[:, P_TAUM] > 0.0)
    order = np.argsort(key, kind="stable")
    ordered = bool(np.all(order[1:] > order[:-1]))
    per = [x, np.zeros((n, CSTATE_SIZE)), per_vehicle(G, GAINS_SIZE), P_arr, per_vehicle(R, REF_SIZE),
           wind_idx, tau_idx, M_arr, SS, noise_idx, per_vehicle(bands, 2)]  # fmt: skip
    if not ordered:
        per = [np.ascontiguousarray(a[order]) for a in per]
    xs, cs, Gs, Ps, Rs, wis, tis, Ms, SSs, nis, bs = per
    metrics = np.empty((n, 2, N_METRICS))
    steps = np.zeros(n, dtype=np.int64)
    codes = np.zeros(n, dtype=np.int64)

    def fly(a: int, b: int, fns: tuple[Any, Any, Any]) -> None:
        _fly(
            xs[a:b], cs[a:b], Gs[a:b], Ps[a:b], Rs[a:b], wind, wis[a:b], tau, tis[a:b],
            Ms[a:b], SSs[a:b], noise, nis[a:b], 0, 0, int(n_steps), float(period), int(substeps),
            float(dt), float(metrics_from), bs[a:b], _NO_TRACE, metrics[a:b], steps[a:b], codes[a:b], *fns,
        )  # fmt: skip

    sorted_key = key[order]
    bounds = [0, *(np.flatnonzero(np.diff(sorted_key)) + 1).tolist(), n]
    spans = [(g0, g1, (int(sorted_key[g0]) // 4, bool(sorted_key[g0] // 2 % 2), bool(sorted_key[g0] % 2)))
             for g0, g1 in itertools.pairwise(bounds) if g1 > g0]  # fmt: skip
    prepare_ahead([k for _, _, which in spans for k in piece_keys(*which)])
    groups = [(g0, g1, pieces(*which)) for g0, g1, which in spans]
    # threads, not processes: _fly releases the GIL; a chunk is whole blocks of LANES vehicles
    workers = min(batch_threads(), max(1, -(-n // LANES)))
    if workers <= 1:
        for g0, g1, fns in groups:
            fly(g0, g1, fns)
    else:
        chunk = LANES * max(1, min(8, -(-n // (LANES * workers * 4))))
        jobs = [(a, min(g1, a + chunk), fns) for g0, g1, fns in groups for a in range(g0, g1, chunk)]
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="stviz-batch") as pool:
            for f in [pool.submit(fly, *job) for job in jobs]:
                f.result()
    if not ordered:  # back to the callers' order
        back = np.argsort(order)
        metrics, steps, codes, xs = metrics[back], steps[back], codes[back], xs[back]
    div_time = np.where(codes != DIV_NONE, steps * float(period), np.nan)
    return metrics, div_time, codes, xs


def batch_threads() -> int:
    """Threads :func:`run_batch` flies on: the usable cores (``STVIZ_THREADS`` overrides)."""
    env = os.environ.get("STVIZ_THREADS", "")
    if env.strip().isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class Vehicle:
    """Who vehicle i of a batch is: its controller, its gain overrides and its wind seed."""

    controller: str
    overrides: tuple[str, ...]
    seed: int


@dataclass
class BatchSpec:
    """The arrays :func:`run_batch` takes, plus who each vehicle is (``vehicles``).

    Shapes: ``x0`` (N, 17); ``gains`` (N, GAINS_SIZE); ``ctrl`` (N,); ``params``
    (N, PARAM_SIZE); ``ref`` (N, REF_SIZE); ``wind`` (S, K, 3) m/s, one draw per
    distinct seed; ``wind_idx`` (N,); ``tau`` (K, 3) N m, the matched torque
    (it does not depend on the seed); ``bands`` (N, 2) m. The controller side
    (``stviz.sensors``): ``model`` (N, SIDE_SIZE), None = the true model with
    sensors off; ``noise`` (S', K, NOISE_SIZE) with ``noise_idx`` (N,), None =
    no noise.
    """

    x0: NDArray[np.float64]
    gains: NDArray[np.float64]
    ctrl: NDArray[np.int64]
    params: NDArray[np.float64]
    ref: NDArray[np.float64]
    wind: NDArray[np.float64]
    wind_idx: NDArray[np.int64]
    tau: NDArray[np.float64]
    period: float
    substeps: int
    dt: float
    n_steps: int
    bands: NDArray[np.float64]
    vehicles: list[Vehicle]
    model: NDArray[np.float64] | None = None
    noise: NDArray[np.float64] | None = None
    noise_idx: NDArray[np.int64] | None = None

    @property
    def size(self) -> int:
        return len(self.vehicles)

    def run(self, metrics_from: float = 0.0) -> BatchResult:
        """Fly every vehicle; metrics over t >= ``metrics_from`` s."""
        metrics, div_time, div_code, final = run_batch(
            self.x0,
            self.gains,
            self.ctrl,
            self.params,
            self.ref,
            self.wind,
            self.wind_idx,
            self.tau,
            None,
            self.period,
            self.substeps,
            self.dt,
            self.n_steps,
            metrics_from,
            self.bands,
            self.model,
            self.noise,
            self.noise_idx,
        )
        return BatchResult(self.vehicles, metrics, div_time, div_code, final)


@dataclass
class BatchResult:
    """Per-vehicle results of :meth:`BatchSpec.run`.

    ``metrics`` (N, 2, N_METRICS) for x then y (``SIDE_*``, NaN settling = never);
    ``div_time`` (N,) s, NaN if the vehicle did not diverge; ``div_code`` (N,)
    ``DIV_*``; ``final_state`` (N, 17).
    """

    vehicles: list[Vehicle]
    metrics: NDArray[np.float64]
    div_time: NDArray[np.float64]
    div_code: NDArray[np.int64]
    final_state: NDArray[np.float64]

    def metric(self, name: str, axis: str) -> NDArray[np.float64]:
        """One metric (a name of ``METRIC_NAMES``) of one axis ('x' or 'y') for every vehicle."""
        return self.metrics[:, "xy".index(axis), METRIC_NAMES.index(name)]

    def metrics_of(self, i: int) -> dict[str, dict[str, float | None]]:
        """Vehicle i's metrics as ``{axis: AxisMetrics.as_dict()}`` (None for NaN)."""
        return {
            axis: {
                name: (None if math.isnan(v) else float(v))
                for name, v in zip(METRIC_NAMES, self.metrics[i, a], strict=True)
            }
            for a, axis in enumerate("xy")
        }


_GAIN_TABLES = ("super_twisting", "smc", "pd", "altitude", "yaw", "pid")


def _gains_with(preset: Any, overrides: Sequence[str]) -> Gains:
    """The preset's gains with ``--set``-style overrides on gain tables, validated as ``--set`` is."""
    from stviz.presets import apply_overrides, preset_from_dict, to_toml

    for item in overrides:
        if item.split("=", 1)[0].strip().split(".")[0] not in _GAIN_TABLES:
            raise ValueError(f"gain override {item!r}: only {', '.join(_GAIN_TABLES)} keys vary in a batch")
    table = apply_overrides(tomllib.loads(to_toml(preset)), list(overrides))
    return preset_from_dict(table, f"{preset.name} (gain overrides)").gains


def batch_from_preset(
    preset: Any,
    controllers: str | Sequence[str] = "all",
    gain_overrides: Sequence[str | Sequence[str] | Gains | None] | None = None,
    seeds: Sequence[int] | None = None,
    grid: bool = True,
) -> BatchSpec:
    """Batch arrays for ``preset`` (a ``stviz.presets.Preset``): controllers x gain variants x seeds.

    ``controllers``: ``"all"``, one name or a list of names. ``gain_overrides``:
    the gain variants, each a ``--set`` string on a gain table
    (``"super_twisting.x.L=8"``), a list of them, a ``Gains``, or None (the
    preset's own gains); default: one variant, the preset's. ``seeds``: wind
    seeds; default: the preset's ``sim.seed``. With ``grid`` every combination
    flies, controller-major, then gains, then seed; without, the three lists are
    zipped (a list of length 1 goes with every vehicle). Each distinct seed is one
    ``DisturbanceSeries.generate`` draw of the preset's wind, shared by every
    vehicle with that seed whatever its controller or gains (one seed, one wind),
    and so is its sensor noise when the preset's ``[sensors]`` has some.
    """
    refuse_events(preset, "a batch")
    if isinstance(controllers, str):
        names = list(CONTROLLERS) if controllers == "all" else [controllers]
    else:
        names = list(controllers)
    for name in names:
        controller_id(name)
    variants = list(gain_overrides) if gain_overrides else [None]
    seed_list = [int(s) for s in seeds] if seeds is not None else [int(preset.sim.seed)]
    if not names or not seed_list:
        raise ValueError("a batch needs at least one controller and one seed")
    if grid:
        combos = list(itertools.product(range(len(names)), range(len(variants)), range(len(seed_list))))
    else:
        n = max(len(names), len(variants), len(seed_list))
        for label, seq in (("controllers", names), ("gain_overrides", variants), ("seeds", seed_list)):
            if len(seq) not in (1, n):
                raise ValueError(f"{label}: {len(seq)} entries; zipped lists need 1 or {n}")
        combos = [
            (i if len(names) > 1 else 0, i if len(variants) > 1 else 0, i if len(seed_list) > 1 else 0)
            for i in range(n)
        ]

    packed, labels = [], []
    for var in variants:
        if var is None:
            packed.append(pack_gains(preset.gains))
            labels.append(())
        elif isinstance(var, Gains):
            packed.append(pack_gains(var))
            labels.append(("<Gains>",))
        else:
            items = (var,) if isinstance(var, str) else tuple(var)
            packed.append(pack_gains(_gains_with(preset, items)))
            labels.append(items)

    s = preset.sim
    distinct = list(dict.fromkeys(seed_list))
    slot = {seed: i for i, seed in enumerate(distinct)}
    wind = wind_draws(preset.wind, s.duration, s.control_period, distinct, batch_threads())
    tau = matched_torque(preset.matched, sample_times(s.duration, s.control_period))
    period = s.control_period
    substeps = max(1, int(round(period / s.dt)))  # as Simulation
    reference = preset.build_reference()
    lengths = reference.lengths
    n_veh = len(combos)
    n_steps = int(math.ceil(s.duration / period - 1e-9))
    noise = noise_idx = None
    if preset.sensors.noisy:
        noise = np.stack([preset.sensor_noise(seed) for seed in distinct])
        noise_idx = np.array([slot[seed_list[c[2]]] for c in combos], dtype=np.int64)
    return BatchSpec(
        x0=np.tile(preset.initial_state(), (n_veh, 1)),
        gains=np.ascontiguousarray(np.stack(packed)[[c[1] for c in combos]]),
        ctrl=np.array([controller_id(names[c[0]]) for c in combos], dtype=np.int64),
        params=np.tile(preset.vehicle.as_array(), (n_veh, 1)),
        ref=np.tile(pack_reference(reference), (n_veh, 1)),
        wind=wind,
        wind_idx=np.array([slot[seed_list[c[2]]] for c in combos], dtype=np.int64),
        tau=tau,
        period=period,
        substeps=substeps,
        dt=period / substeps,
        n_steps=n_steps,
        bands=np.tile([settle_band(lengths[0]), settle_band(lengths[1])], (n_veh, 1)),
        vehicles=[Vehicle(names[c], labels[g], seed_list[sd]) for c, g, sd in combos],
        # None: the controllers believe the vehicle (rows follow ``params``) and see the true state
        model=None if preset.controller_side() is None else np.tile(preset.controller_settings(), (n_veh, 1)),
        noise=noise,
        noise_idx=noise_idx,
    )


@dataclass
class KernelRun:
    """One vehicle flown by :func:`run_preset`.

    ``trace`` (n, ROW_SIZE): one row per control step, the columns of
    ``stviz.sim.TRACE_COLUMNS``; ``state`` (17,) the final state; ``div_code``
    ``DIV_*``; ``div_time`` s, or None if it did not diverge.
    """

    trace: NDArray[np.float64]
    state: NDArray[np.float64]
    div_code: int
    div_time: float | None

    def __getitem__(self, column: str) -> NDArray[np.float64]:
        return self.trace[:, KERNEL_COLUMNS.index(column)]


def refuse_events(preset: Any, what: str) -> None:
    """Refuse a preset with timed events (``[[events]]``) where ``what`` flies whole runs in one call.

    Such a call cannot stop at an event's control step, so it would fly the preset's
    start as if nothing changed; ``stviz.sim.Simulation`` (``stviz run``) applies them.
    """
    if getattr(preset, "events", ()):
        raise UserError(
            f"preset {preset.name}: {what} cannot apply its {len(preset.events)} timed event(s) ([[events]]): "
            "it flies each run whole in the compiled loop; fly it with stviz run, or remove the events"
        )


def run_preset(preset: Any, controller: str, series: DisturbanceSeries | None = None) -> KernelRun:
    """Fly ``controller`` on ``preset`` in the compiled loop: what ``Simulation(preset, controller).run()`` does."""
    refuse_events(preset, "a whole run in the compiled loop")
    s = preset.sim
    period = s.control_period
    substeps = max(1, int(round(period / s.dt)))  # as Simulation
    n_steps = int(math.ceil(s.duration / period - 1e-9))
    series = series if series is not None else preset.build_disturbances()
    x = preset.initial_state()
    trace = np.full((n_steps, ROW_SIZE), np.nan)
    rows, code = simulate(
        x,
        np.zeros(CSTATE_SIZE),
        controller_id(controller),
        pack_gains(preset.gains),
        preset.vehicle.as_array(),
        pack_reference(preset.build_reference()),
        period,
        substeps,
        period / substeps,
        series.wind_speed * series.wind_unit,
        series.tau,
        trace,
        preset.controller_settings(),
        preset.sensor_noise() if preset.sensors.noisy else None,
    )
    return KernelRun(trace[:rows], x, int(code), rows * period if code else None)


__all__ = [
    "CONTROLLERS",
    "CSTATE_SIZE",
    "DIVERGENCE_REASONS",
    "GAINS_SIZE",
    "KERNEL_COLUMNS",
    "N_METRICS",
    "REF_SIZE",
    "ROW_SIZE",
    "BatchResult",
    "BatchSpec",
    "KernelRun",
    "Vehicle",
    "batch_from_preset",
    "batch_threads",
    "check_state",
    "control_step",
    "controller_id",
    "pack_gains",
    "pack_reference",
    "refuse_events",
    "run_batch",
    "run_preset",
    "simulate",
]
