"""The one stepper: ``Simulation.step()`` advances one control period.

The shape follows scipy's ``OdeSolver``: an object with a ``status`` and a
``step()``, driven by thin loops (``run``, the dashboard, the MAVLink
publisher). Nothing else in stviz integrates the plant or calls a controller.

Two engines run the same physics and laws (``stviz.model``,
``stviz.control.laws``): ``"kernel"`` (default) steps through the compiled
loop of ``stviz.kernel`` (what ``kernel.control_step`` does, with the arrays
kept between steps), the one the batch sweeps fly too; ``"reference"`` calls
the readable Python controller classes. Tests hold them bit-identical.
Plug-in controllers (``stviz.plugins``) always fly on the reference engine, and
one that raises or returns NaN or inf stops its flight as a divergence that
names it, the time and the exception.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz import kernel, sensors
from stviz.control import REGISTRY, Controller, Gains, is_plugin, make_controller
from stviz.control.base import Command
from stviz.disturbance import DisturbanceSeries
from stviz.model import IP, P_TAUM, STATE_SIZE, VehicleParams, euler_from_quat, integrate, mix
from stviz.presets import Event, Preset, PresetError, live_key, with_fields
from stviz.reference import CubicReference, RefSample

# The divergence thresholds and the trace columns live in the kernel (numba needs them
# there as constants); the reference engine uses the same ones.
TRACE_COLUMNS = kernel.KERNEL_COLUMNS
MAX_TILT_DEG, MAX_RATE, MAX_ERROR = kernel.MAX_TILT_DEG, kernel.MAX_RATE, kernel.MAX_ERROR
COL = {name: i for i, name in enumerate(TRACE_COLUMNS)}
_REF_COLS = [COL["x_ref"], COL["y_ref"], COL["z_ref"]]
_ZERO_INDEX = np.zeros(1, dtype=np.int64)
_NO_BANDS = np.zeros((1, 2))
_NO_METRICS = np.empty((0, 2, kernel.N_METRICS))
#: units for the CSV header comment and the docs
TRACE_UNITS = {
    "t": "s", "x": "m", "y": "m", "z": "m", "x_ref": "m", "y_ref": "m", "z_ref": "m",
    "vx": "m/s", "vy": "m/s", "vz": "m/s", "roll": "rad", "pitch": "rad", "yaw": "rad",
    "p": "rad/s", "q": "rad/s", "r": "rad/s", "thrust": "N", "tau_x": "N m",
    "tau_y": "N m", "tau_z": "N m", "s_x": "m/s^3", "s_y": "m/s^3", "f1": "N", "f2": "N",
    "f3": "N", "f4": "N", "wind_x": "m/s", "wind_y": "m/s", "wind_z": "m/s",
    "dist_x": "N m", "dist_y": "N m", "w_x": "m/s^3", "w_y": "m/s^3",
    "rotor1": "N", "rotor2": "N", "rotor3": "N", "rotor4": "N",
}  # fmt: skip


class Trace:
    """Samples at the control rate, one row per control step, columns ``TRACE_COLUMNS``.

    Preallocated for ``capacity`` rows; ``data`` is the filled part, (n, len(TRACE_COLUMNS)).
    """

    def __init__(self, capacity: int) -> None:
        self._buf = np.full((max(capacity, 1), len(TRACE_COLUMNS)), np.nan)
        self.n = 0

    def append(self, row: NDArray[np.float64]) -> None:
        if self.n == self._buf.shape[0]:  # grow only if a caller steps past the planned end
            self._buf = np.vstack([self._buf, np.full_like(self._buf, np.nan)])
        self._buf[self.n] = row
        self.n += 1

    def clear(self) -> None:
        self.n = 0

    @property
    def data(self) -> NDArray[np.float64]:
        return self._buf[: self.n]

    def __getitem__(self, column: str) -> NDArray[np.float64]:
        return self._buf[: self.n, COL[column]]


@dataclass(frozen=True)
class Divergence:
    """Why and when a run stopped early."""

    time: float  #: s
    reason: str
    #: a plug-in controller raised or returned NaN/inf (its code, not the flight, failed)
    fault: bool = False

    def describe(self) -> str:
        return f"diverged at t = {self.time:.2f} s: {self.reason}"


class _ControllerFault(Exception):
    """A plug-in controller raised or returned NaN/inf; the text names it and what happened."""


RUNNING, FINISHED, DIVERGED = "running", "finished", "diverged"
ENGINES = ("kernel", "reference")


class Simulation:
    """Plant, reference, disturbances and one controller, stepped one control period at a time.

    Live changes (gains, controller, wind amplitude, disturbances: :func:`change_field`) take
    effect at the next :meth:`step`; the preset's timed events (``[[events]]``) are such
    changes, each made before its control step; :meth:`reset` returns to the start.
    """

    def __init__(
        self,
        preset: Preset,
        controller: str = "super-twisting",
        series: DisturbanceSeries | None = None,
        record: bool = True,
        engine: str = "kernel",
    ) -> None:
        if engine not in ENGINES:
            raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
        if controller not in REGISTRY:
            raise ValueError(f"unknown controller {controller!r}; expected one of {', '.join(REGISTRY)}")
        self.engine = engine
        self.gains: Gains = preset.gains
        self.controller_name = controller
        #: the Python controller object (reference engine only)
        self.controller: Controller | None = None
        # the kernel's arrays for this one vehicle, shaped as stviz.kernel._fly takes them (kept, not rebuilt)
        self._x2 = np.zeros((1, STATE_SIZE))
        self._cs2 = np.zeros((1, kernel.CSTATE_SIZE))
        self._cstate = self._cs2[0]
        self._G2 = kernel.pack_gains(self.gains)[None]
        self._row3 = np.empty((1, 1, kernel.ROW_SIZE))
        self._steps1, self._code1 = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
        self._dist_of: tuple[DisturbanceSeries, float] | None = None
        self._wind3 = self._tau3 = np.zeros((1, 1, 3))
        self._begin(preset, series)
        self._start_controller = controller
        self.record = record
        self.trace = Trace(self.n_steps if record else 1)
        self.reset()

    def _begin(self, start: Preset, series: DisturbanceSeries | None) -> None:
        """Take ``start`` as what the run starts from: timing, vehicle, reference, disturbances, events."""
        #: the preset the run starts from, with its timed events; ``preset`` is the settings now
        self.start = start
        self.params: VehicleParams = start.vehicle
        self._p = self.params.as_array()
        self.period = start.sim.control_period
        self.substeps = max(1, int(round(self.period / start.sim.dt)))
        self.dt = self.period / self.substeps
        self.n_steps = int(math.ceil(start.sim.duration / self.period - 1e-9))
        self.reference: CubicReference = start.build_reference()
        self._start_series = series if series is not None else start.build_disturbances()
        self._P2 = self._p[None]
        self._R2 = kernel.pack_reference(self.reference)[None]
        # the controller side: the believed model, the sensors, their state (kept between steps) and noise
        #: what the Python controllers are built with: the vehicle with [controller_model]'s mass and inertia
        self.believed: VehicleParams = start.controller_model.believed(start.vehicle)
        self._M2 = start.controller_settings()[None]
        self._SS2 = sensors.sensor_state(self._M2)
        self._noise3 = np.require(start.sensor_noise()[None], np.float64, ["C"])
        if not self._noise3.flags.writeable:  # the kept draw is read-only: the loop reads it through an alias
            self._noise3 = kernel._in_shared(self._noise3)
        self._sensing = bool(self._M2[0, sensors.SIDE_ON])
        #: (step, index in the file, event), by step; events at one step in file order
        self._timeline: list[tuple[int, int, Event]] = sorted(
            ((e.step(self.period), i, e) for i, e in enumerate(start.events)), key=lambda item: item[0]
        )

    @property
    def x(self) -> NDArray[np.float64]:
        """The plant state (17,), updated in place by every step."""
        return self._x2[0]

    @x.setter
    def x(self, value: NDArray[np.float64]) -> None:
        self._x2[0] = value

    # --- live changes ---------------------------------------------------------
    def reset(self, start: Preset | None = None, series: DisturbanceSeries | None = None) -> None:
        """Back to t = 0 of the run: the start's initial state, gains, disturbances and controller,
        its timed events pending again, the controller's state cleared; the trace restarts.

        With ``start``, that preset is the run's start from now on, flown by the current
        controller on ``series`` (default: drawn from ``start``): the dashboard's Reset, which
        starts over from the settings it has now.
        """
        if start is not None:
            self._begin(start, series)
            self._start_controller = self.controller_name
        #: the settings in force now: the start's, with the timed events applied so far
        self.preset = replace(self.start, events=()) if self.start.events else self.start
        self.series = self._start_series
        self._next_event = 0
        self.gains = self.start.gains
        self._G2[0] = kernel.pack_gains(self.gains)
        self.controller_name = self._start_controller
        self._make_controller()  # state from zero; the reference engine's controller anew, on these gains
        self.x = self.start.initial_state()
        self._SS2[:] = 0.0  # the sensors start afresh: no held position, an empty delay line
        self.k = 0
        self.status = RUNNING
        self.divergence: Divergence | None = None
        self.trace.clear()
        self.last_row = np.full(len(TRACE_COLUMNS), np.nan)

    def _make_controller(self) -> None:
        self._plugin = is_plugin(self.controller_name)  # no compiled law: the Python object flies it
        self._cid = -1 if self._plugin else kernel.controller_id(self.controller_name)
        self._cstate[:] = 0.0
        if self.engine == "reference" or self._plugin:
            self.controller = make_controller(self.controller_name, self.gains, self.believed, self.period)

    def set_controller(self, name: str) -> None:
        """Switch controller; its state starts from zero (the plant state is kept)."""
        if name not in REGISTRY:
            raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(REGISTRY)}")
        self.controller_name = name
        self._make_controller()

    def set_gains(self, gains: Gains) -> None:
        """New gains for the running controller (its integral state is kept)."""
        self.gains = gains
        self._G2[0] = kernel.pack_gains(gains)
        if self.controller is not None:
            self.controller.set_gains(gains)

    def set_disturbances(self, preset: Preset, series: DisturbanceSeries | None = None) -> None:
        """Take ``preset``'s wind and matched disturbance (or ``series`` drawn from them) from now on."""
        self.preset = replace(self.preset, wind=preset.wind, matched=preset.matched)
        self.series = series if series is not None else self.preset.build_disturbances()

    # --- stepping -------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time (s) of the current state."""
        return self.k * self.period

    def step(self) -> str:
        """Advance one control period: timed events due, sample, control, mix, integrate, check. Returns status."""
        if self.status != RUNNING:
            return self.status
        if self._next_event < len(self._timeline) and self._timeline[self._next_event][0] <= self.k:
            self._apply_events()
        if self.engine == "kernel" and not self._plugin:
            code = self._kernel_step()
            self.last_row = self._row3[0, 0].copy()
            ref_pos = self.last_row[_REF_COLS] if code != kernel.DIV_NONE else None
        else:
            wind0, tau0 = self.series.at(self.k)
            wind1, tau1 = self.series.at(self.k + 1)
            try:
                ref_pos = self._reference_step(wind0, wind1, tau0, tau1)
            except _ControllerFault as fault:
                self.status = DIVERGED
                self.divergence = Divergence(self.t, str(fault), fault=True)
                return self.status
        if self.record:
            self.trace.append(self.last_row)
        self.k += 1
        # the reference engine checks every step; the kernel has checked and words only a divergence
        reason = self._check(ref_pos) if ref_pos is not None else None
        if reason is not None:
            self.status = DIVERGED
            self.divergence = Divergence(self.t, reason)
        elif self.k >= self.n_steps:
            self.status = FINISHED
        return self.status

    def _apply_events(self) -> None:
        """The timed events due before this step, in order, each as the dashboard applies a change."""
        while self._next_event < len(self._timeline) and self._timeline[self._next_event][0] <= self.k:
            _, index, event = self._timeline[self._next_event]
            self._next_event += 1
            change_field([self], self.preset, event.key, event.value, f"{self.start.name}: events[{index}]")

    def kernel_piece_keys(self) -> list[tuple[Any, ...]]:
        """The kernel pieces this simulation flies now (``stviz.kernel.piece_keys``; none on the reference engine)."""
        if self.engine != "kernel" or self._plugin:
            return []
        return kernel.piece_keys(*self._piece_args())

    def _piece_args(self) -> tuple[int, bool, bool]:
        """(controller id, sensors on, motor lag): what picks this simulation's kernel pieces."""
        return self._cid, bool(self._M2[0, sensors.SIDE_ON] != 0.0), bool(self._P2[0, P_TAUM] > 0.0)

    def _kernel_step(self) -> int:
        """One period through the compiled loop (what ``kernel.control_step`` does, without rebuilding arrays)."""
        series = self.series
        if self._dist_of is None or self._dist_of[0] is not series or self._dist_of[1] != series.wind_speed:
            # the series as m/s at the control instants (DisturbanceSeries.at), redone when L or the series changes
            self._wind3 = np.require((series.wind_speed * series.wind_unit)[None], np.float64, ["C", "W"])
            self._tau3 = np.require(series.tau[None], np.float64, ["C", "W"])
            self._dist_of = (series, series.wind_speed)
        kernel._fly(
            self._x2, self._cs2, self._G2, self._P2, self._R2,
            self._wind3, _ZERO_INDEX, self._tau3, _ZERO_INDEX, self._M2, self._SS2, self._noise3, _ZERO_INDEX,
            0, self.k, 1,
            self.period, self.substeps, self.dt, 0.0, _NO_BANDS, self._row3, _NO_METRICS,
            self._steps1, self._code1, *kernel.pieces(*self._piece_args()),
        )  # fmt: skip
        return int(self._code1[0])

    def _reference_step(
        self,
        wind0: NDArray[np.float64],
        wind1: NDArray[np.float64],
        tau0: NDArray[np.float64],
        tau1: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """One period through the Python controller classes (the readable reference); the reference position."""
        assert self.controller is not None
        t = self.t
        ref = self.reference.sample(t)
        w = self.controller.state_vector()[:2]  # the integral state this instant's law uses
        seen = self.x
        if self._sensing:  # what the sensors make of the state (stviz.sensors, as the kernel does)
            seen = np.array(
                sensors.measure(
                    tuple(self.x), self._M2[0], self._SS2[0], self._noise3[0], self.k, self.period
                )
            )
        if self._plugin:
            cmd = self._guarded_update(t, seen, ref)
        else:
            cmd = self.controller.update(t, seen, ref)
        f_cmd = mix(cmd.thrust, cmd.torque[0], cmd.torque[1], cmd.torque[2], self._p)
        self.last_row = self._row_of(t, ref.pos, cmd.thrust, cmd.torque, cmd.s, f_cmd, wind0, tau0, w)
        integrate(self.x, f_cmd, self.substeps, self.dt, wind0, wind1, tau0, tau1, self._p)
        return ref.pos

    def _guarded_update(self, t: float, seen: NDArray[np.float64], ref: RefSample) -> Command:
        """A plug-in controller's command; its exception or a NaN/inf command as a :class:`_ControllerFault`."""
        assert self.controller is not None
        who = f"controller {self.controller_name}"
        try:
            cmd = self.controller.update(t, seen.copy(), ref)  # a copy: user code cannot move the plant
            values = np.array([cmd.thrust, *cmd.torque], dtype=float)
        except Exception as err:  # the user's code: whatever it raises stops this flight, not the program
            text = " ".join(str(err).split())
            raise _ControllerFault(
                f"{who} raised {type(err).__name__}{': ' + text if text else ''}"
            ) from None
        if not np.all(np.isfinite(values)):
            raise _ControllerFault(
                f"{who} returned a non-finite command (thrust {values[0]:g} N, torques "
                f"{values[1]:g}, {values[2]:g}, {values[3]:g} N m)"
            )
        return cmd

    def run(self) -> str:
        """Step until finished or diverged; returns the final status."""
        while self.step() == RUNNING:
            pass
        return self.status

    def _row_of(
        self,
        t: float,
        ref_pos: NDArray[np.float64],
        thrust: float,
        torque: NDArray[np.float64],
        s: NDArray[np.float64],
        f_cmd: NDArray[np.float64],
        wind: NDArray[np.float64],
        tau: NDArray[np.float64],
        w: Sequence[float],
    ) -> NDArray[np.float64]:
        x = self.x
        roll, pitch, yaw = euler_from_quat(x[6], x[7], x[8], x[9])
        return np.concatenate(
            (
                [t],
                x[0:3],
                ref_pos,
                x[3:6],
                [roll, pitch, yaw],
                x[10:13],
                [thrust],
                torque,
                s,
                f_cmd,
                wind,
                tau[:2],
                w,
                x[13:17],
            )
        )

    def _check(self, ref_pos: NDArray[np.float64]) -> str | None:
        x = self.x
        if not np.all(np.isfinite(x)):
            return "the state became NaN or infinite"
        cos_tilt = 1.0 - 2.0 * (x[7] ** 2 + x[8] ** 2)
        if cos_tilt < math.cos(math.radians(MAX_TILT_DEG)):
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
            return f"tilt {tilt:.0f} deg exceeded {MAX_TILT_DEG:.0f} deg (loss of control)"
        rate = float(np.max(np.abs(x[10:13])))
        if rate > MAX_RATE:
            return f"body rate {rate:.0f} rad/s exceeded {MAX_RATE:.0f} rad/s"
        err = float(np.linalg.norm(x[IP] - ref_pos))
        if err > MAX_ERROR:
            return f"tracking error {err:.0f} m exceeded {MAX_ERROR:.0f} m"
        return None


def change_field(
    sims: Sequence[Simulation],
    preset: Preset,
    key: str,
    value: object,
    source: str = "dashboard",
    check_hurwitz: bool = False,
) -> Preset:
    """Change the field ``key`` of ``preset`` (the settings the running ``sims`` fly) to ``value``
    and give it to them from their next control step; returns the new settings.

    The one place a run changes in flight: the dashboard's controls and a preset's timed events
    both come here, so a replayed change flies bit for bit as the live one did. ``sims`` share one
    disturbance realisation (compare mode) and keep sharing one: a gain reaches each controller
    (its integral state kept), ``controller`` switches controller (its state from zero),
    ``wind.speed`` rescales the same realisation, any other ``wind.*`` or ``matched.*`` field
    draws the series again from the same seed (from t = 0 of the run, so the run goes on at its
    step k). The value is validated like a preset file's (errors name ``source`` and the key); a
    key that is not live (``stviz.presets.live_key``: timing, vehicle, initial state, reference)
    is refused, since it changes only with a new run.
    """
    if not live_key(key):
        raise PresetError(f"{source}: {key}: cannot change during a run; it changes only with a new run")
    new = with_fields(replace(preset, events=()), {key: value}, source, check_hurwitz)
    table = key.partition(".")[0]
    if key == "controller":
        for s in sims:
            s.set_controller(new.controller)
    elif key == "wind.speed" and sims:
        series = replace(sims[0].series, wind_speed=new.wind.speed)  # the same gusts, rescaled
        for s in sims:
            s.set_disturbances(new, series)
    elif table in ("wind", "matched"):
        series = new.build_disturbances()
        for s in sims:
            s.set_disturbances(new, series)
    else:
        for s in sims:
            s.set_gains(new.gains)
    for s in sims:
        s.preset = new
    return new
