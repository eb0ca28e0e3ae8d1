"""The dashboard's simulation loop: intents in, simulations stepped in real time, snapshots out.

No viser here: GUI callbacks (on viser's thread pool) only ``post()`` intents;
the loop thread applies them, in order, between control steps, and steps every
flown ``Simulation`` (one, or several in compare mode, all on one disturbance
realisation). The renderer reads :meth:`SimLoop.snapshot`. All physics and
control stay in ``stviz.sim``.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from stviz._jit import interpreted_active
from stviz.analysis import AxisMetrics
from stviz.conditions import AxisReport, preset_report
from stviz.control import REGISTRY
from stviz.disturbance import DisturbanceSeries
from stviz.presets import Event, Preset, PresetError, events_for, live_key, with_fields
from stviz.results import compute_metrics
from stviz.sim import COL, DIVERGED, FINISHED, RUNNING, TRACE_COLUMNS, Simulation, change_field

SPEEDS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
#: seconds of history in the live plots
PLOT_WINDOW_S = 20.0
#: plot samples per simulated second (decimated from the 100 Hz control rate)
PLOT_RATE_HZ = 25.0
#: trail samples per simulated second, and how many are kept
TRAIL_RATE_HZ = 10.0
TRAIL_POINTS = 600
#: wall seconds over which the dashboard's worst lag is taken
LAG_WINDOW_S = 10.0
#: further behind than this (wall s), the loop drops the time it owes instead of catching up
MAX_BEHIND_S = 0.5
#: rows a flight's live trace holds (65,536: 655 s at the 100 Hz control rate, about 19 MB);
#: past that it keeps every other row, so it covers the whole run at half the rate, and so on
TRACE_ROWS = 2**16
#: simulated seconds the preview (ghost path) flies: longer presets preview their first part
PREVIEW_S = 300.0
#: the longest run the dashboard flies (s): its disturbance realisation is drawn for the whole
#: run up front (a day-long Dryden wind is 0.5 GB and 25 s of drawing), so longer is refused
LIVE_MAX_DURATION_S = 3600.0
#: changes recorded in one run (each one a timed event of the export); more are refused
MAX_EVENTS = 10_000
#: intents kept in ``SimLoop.applied``
APPLIED_KEPT = 10_000

# --- intents ------------------------------------------------------------------


@dataclass(frozen=True)
class SetField:
    """Change one preset field by dotted key (``super_twisting.x.k1``, ``wind.speed``...)."""

    key: str
    value: object


@dataclass(frozen=True)
class SetController:
    name: str


@dataclass(frozen=True)
class SetCompare:
    """Fly several controllers side by side (``enabled``) and which ones."""

    enabled: bool
    names: tuple[str, ...] = ("pd", "super-twisting")


@dataclass(frozen=True)
class LoadPreset:
    """Fly ``preset`` from t = 0. ``controllers``: fly these (several: side by side), else the
    preset's or the comparison's; ``keep_events``: fly its timed events too (a lesson's step)."""

    preset: Preset
    controllers: tuple[str, ...] = ()
    keep_events: bool = False


@dataclass(frozen=True)
class Play:
    pass


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class Step:
    """Advance one control period while paused."""


@dataclass(frozen=True)
class Reset:
    pass


@dataclass(frozen=True)
class SetSpeed:
    factor: float


@dataclass(frozen=True)
class SetLoop:
    enabled: bool


@dataclass(frozen=True)
class SetMetricsFrom:
    """Compute the live metrics from this simulated time on (s), like ``--metrics-from``."""

    seconds: float


Intent = (
    SetField
    | SetController
    | SetCompare
    | LoadPreset
    | Play
    | Pause
    | Step
    | Reset
    | SetSpeed
    | SetLoop
    | SetMetricsFrom
)


class RingBuffer:
    """Fixed-capacity ring of rows (capacity, width); ``view()`` returns them oldest first."""

    def __init__(self, capacity: int, width: int) -> None:
        self._buf = np.full((capacity, width), np.nan)
        self._n = 0
        self._i = 0

    def push(self, row: NDArray[np.float64]) -> None:
        self._buf[self._i] = row
        self._i = (self._i + 1) % self._buf.shape[0]
        self._n = min(self._n + 1, self._buf.shape[0])

    def clear(self) -> None:
        self._n = 0
        self._i = 0

    def __len__(self) -> int:
        return self._n

    def view(self) -> NDArray[np.float64]:
        if self._n < self._buf.shape[0]:
            return self._buf[: self._n].copy()
        return np.concatenate((self._buf[self._i :], self._buf[: self._i]))


class LiveTrace:
    """A flight's trace since reset in bounded memory: ``Trace``'s interface, at most ``capacity`` rows.

    Every control step is kept until ``capacity`` rows; then every other row is dropped and
    from then on only every second step is kept (``stride`` 2), then 4, and so on: the whole
    run, at 100/``stride`` Hz. Runs shorter than ``capacity`` steps are the full trace, row for
    row as ``stviz run`` writes it.
    """

    def __init__(self, capacity: int = TRACE_ROWS) -> None:
        self._buf = np.full((capacity, len(TRACE_COLUMNS)), np.nan)
        self.n = 0
        self.stride = 1
        self._seen = 0  #: steps offered since clear

    def append(self, row: NDArray[np.float64]) -> None:
        k, self._seen = self._seen, self._seen + 1
        if k % self.stride:
            return
        if self.n == self._buf.shape[0]:
            half = self._buf[::2].copy()  # rows at steps 0, 2s, 4s, ...: those a doubled stride keeps
            self.n = len(half)
            self._buf[: self.n] = half
            self.stride *= 2
            if k % self.stride:
                return
        self._buf[self.n] = row
        self.n += 1

    def clear(self) -> None:
        self.n = 0
        self.stride = 1
        self._seen = 0

    @property
    def data(self) -> NDArray[np.float64]:
        return self._buf[: self.n]

    def __getitem__(self, column: str) -> NDArray[np.float64]:
        return self._buf[: self.n, COL[column]]


def live_duration_problem(preset: Preset) -> str | None:
    """Why the dashboard will not fly ``preset`` (its duration), or None."""
    d = preset.sim.duration
    if d <= LIVE_MAX_DURATION_S:
        return None
    return (
        f"sim.duration: {d:g} s is longer than the dashboard flies ({LIVE_MAX_DURATION_S:g} s at most, "
        "to bound its memory); stviz run --preset FILE flies it headless"
    )


def live_simulation(preset: Preset, name: str, series: DisturbanceSeries) -> Simulation:
    """A ``Simulation`` whose trace is a ``LiveTrace`` (never the whole-duration preallocation)."""
    sim = Simulation(preset, name, series=series, record=False)
    sim.trace = LiveTrace()  # type: ignore[assignment]
    sim.record = True
    return sim


#: trace columns kept for the live plots, in this order
PLOT_COLUMNS = ("t", "x", "x_ref", "y", "y_ref", "s_x", "s_y", "tau_x", "tau_y", "z")


@dataclass
class Flight:
    """One flown controller: its simulation and bounded histories for plots and trail."""

    name: str
    sim: Simulation
    plot: RingBuffer = field(
        default_factory=lambda: RingBuffer(int(PLOT_WINDOW_S * PLOT_RATE_HZ), len(PLOT_COLUMNS))
    )
    trail: RingBuffer = field(default_factory=lambda: RingBuffer(TRAIL_POINTS, 3))
    metrics: dict[str, AxisMetrics] = field(default_factory=dict)

    def record(self) -> None:
        row = self.sim.last_row
        k = self.sim.k - 1  # the step just taken
        per_s = round(1.0 / self.sim.period)
        if k % max(1, round(per_s / PLOT_RATE_HZ)) == 0:
            self.plot.push(row[[COL[c] for c in PLOT_COLUMNS]])
        if k % max(1, round(per_s / TRAIL_RATE_HZ)) == 0:
            self.trail.push(row[[COL["x"], COL["y"], COL["z"]]])

    def clear(self) -> None:
        self.plot.clear()
        self.trail.clear()
        self.metrics = {}


@dataclass(frozen=True)
class FlightView:
    """What the renderer needs of one flight, copied out under the lock."""

    name: str
    t: float
    status: str
    position: NDArray[np.float64]
    quat: NDArray[np.float64]
    ref_position: NDArray[np.float64]
    wind: NDArray[np.float64]
    plot: NDArray[np.float64]
    trail: NDArray[np.float64]
    metrics: dict[str, AxisMetrics]
    divergence: str | None
    state: NDArray[np.float64]  #: the full state vector (17,), for the MAVLink publisher


@dataclass(frozen=True)
class Snapshot:
    preset: Preset
    primary: str
    flights: tuple[FlightView, ...]
    playing: bool
    speed: float
    lag_s: float  #: how late the last control period was stepped against the wall clock (s)
    worst_lag_s: float  #: the worst such lag of the last LAG_WINDOW_S of wall time (s)
    version: int  #: bumps when the flights are rebuilt (preset, compare, vehicle change)
    epoch: int  #: bumps on every reset


def analyse(preset: Preset, start: float = 0.0, flown: bool = True) -> dict[str, AxisReport]:
    """Hurwitz and super-twisting's gain conditions per axis (``stviz.conditions``).

    With ``flown``, l2 is also estimated from a headless super-twisting flight of
    ``preset`` (a few ms in the compiled loop), from ``start`` s on (at least 2 s).
    """
    return preset_report(preset, flown or None, start)


Listener = Callable[[str, str], None]


class SimLoop:
    """Owns the flown simulations; applies intents between steps; keeps real time.

    ``notify(kind, text)`` listeners hear about divergence, the end of a run and
    rejected input (kind: "error", "warning", "info"); ``on_preview`` listeners get
    the predicted path (n, 3) of the primary controller after a change.
    """

    def __init__(
        self,
        preset: Preset,
        controller: str | None = None,
        *,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self._held_notes: list[tuple[str, str]] = []  #: said when the loop starts (no listener yet)
        self.preset = self._without_events(preset, self._held_notes)
        self.primary = controller or preset.controller
        self.compare = False
        self.compare_names: tuple[str, ...] = ("pd", "super-twisting")
        self.playing = True
        self.speed = 1.0
        self.loop_at_end = False
        self.metrics_from = 0.0
        self.periods_stepped = 0  #: control periods advanced since start, across resets
        self.step_times = RingBuffer(6000, 1)  #: wall seconds per control period, last minute
        self.version = 0  #: bumps when the set of flights is rebuilt
        self.epoch = 0  #: bumps on every reset (a new run of the same flights)
        self.lag_s = 0.0  #: how late the last control period was stepped (wall s)
        self.worst_lag_s = 0.0  #: the worst lag of the last LAG_WINDOW_S of wall time (s)
        self.lag_history = RingBuffer(10_000, 1)  #: the lag of every period played (wall s)
        self._clock = clock  #: wall seconds, monotonic
        self._wall: float | None = None  #: wall time of the last advance
        self._played = 0  #: control periods stepped while playing: the schedule's position
        #: the schedule while playing: segments (wall s, position, periods per wall s), one per
        #: speed; period k is due when the segment holding it reaches k. Cleared by a pause.
        self._schedule: deque[tuple[float, float, float]] = deque()
        self._worst: deque[tuple[float, float]] = deque()  #: (wall s, lag s), lags decreasing
        self._auto_paused = False  #: paused by the loop (end, divergence), not by a person
        self._intents: queue.SimpleQueue[Intent] = queue.SimpleQueue()
        self._lock = threading.RLock()
        self._listeners: list[Listener] = []
        self._preview_listeners: list[Callable[[NDArray[np.float64], int], None]] = []
        self._preview_request = threading.Event()
        self._preview_version = 0
        self._preview_pending = False  #: a preview asked for while interpreted (stviz.app.warmup)
        #: the last APPLIED_KEPT intents applied, in order (for tests and the log)
        self.applied: deque[Intent] = deque(maxlen=APPLIED_KEPT)
        self.intent_seq = 0  #: how many intents have started applying
        #: ``intent_seq`` when the run last changed (new flights, a reset): a notice said before
        #: that describes a run that is gone
        self.state_seq = 0
        #: what the run since the last reset started from (its controller the primary one then)
        self.run_start: Preset = self.preset
        #: the changes applied to the flights since the last reset, each at the step it took effect
        self.events: list[Event] = []
        self.flights: list[Flight] = []
        self._build_flights()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # --- wiring ---------------------------------------------------------------
    def add_listener(self, fn: Listener) -> None:
        self._listeners.append(fn)

    def add_preview_listener(self, fn: Callable[[NDArray[np.float64], int], None]) -> None:
        self._preview_listeners.append(fn)

    def post(self, intent: Intent) -> None:
        """Queue an intent; safe from any thread. Applied at the next control step."""
        self._intents.put(intent)

    def _notify(self, kind: str, text: str) -> None:
        for fn in list(self._listeners):
            fn(kind, text)

    # --- flights --------------------------------------------------------------
    @property
    def flown(self) -> tuple[str, ...]:
        if self.compare:
            names = tuple(n for n in REGISTRY if n in self.compare_names)
            return names or (self.primary,)
        return (self.primary,)

    def _build_flights(self) -> None:
        series = self.preset.build_disturbances()
        self.flights = [Flight(n, live_simulation(self.preset, n, series)) for n in self.flown]
        self.version += 1
        self._new_run()

    def _new_run(self) -> None:
        """The flights start from the settings now: the export's base; no changes recorded yet."""
        self.state_seq = self.intent_seq
        self.run_start = dataclasses.replace(self.preset, controller=self.primary)
        self.events = []

    @staticmethod
    def _without_events(preset: Preset, notes: list[tuple[str, str]]) -> Preset:
        """``preset`` without its timed events, which the dashboard does not fly (a note says so)."""
        if not preset.events:
            return preset
        notes.append((
            "warning",
            f"preset {preset.name}: its {len(preset.events)} timed event(s) are not flown here; the "
            "dashboard flies its settings from t = 0 (stviz run --preset FILE flies the events)",
        ))  # fmt: skip
        return dataclasses.replace(preset, events=())

    def _series(self):  # type: ignore[no-untyped-def]
        return self.flights[0].sim.series

    # --- intents --------------------------------------------------------------
    def apply_pending(self) -> int:
        """Apply every queued intent in order; returns how many."""
        n = 0
        while True:
            try:
                intent = self._intents.get_nowait()
            except queue.Empty:
                return n
            with self._lock:
                self._apply(intent)
            self.applied.append(intent)
            n += 1

    def _apply(self, intent: Intent) -> None:
        self.intent_seq += 1
        if isinstance(intent, SetField):
            self._set_field(intent.key, intent.value)
        elif isinstance(intent, SetController):
            if intent.name not in REGISTRY:
                self._notify("error", f"unknown controller {intent.name!r}")
                return
            self.primary = intent.name
            if self.compare:
                self._build_flights()
            else:
                f = self.flights[0]
                self.preset = self._change("controller", intent.name)
                f.name = intent.name
                self.version += 1
            self._request_preview()
        elif isinstance(intent, SetCompare):
            self.compare = intent.enabled
            self.compare_names = tuple(n for n in intent.names if n in REGISTRY)
            self._build_flights()
            self.playing = True  # a new comparison starts flying at once
        elif isinstance(intent, LoadPreset):
            problem = live_duration_problem(intent.preset)
            if problem is not None:
                self._notify("error", f"preset {intent.preset.name} refused: {problem}")
                return
            notes: list[tuple[str, str]] = []
            self.preset = intent.preset if intent.keep_events else self._without_events(intent.preset, notes)
            for kind, text in notes:
                self._notify(kind, text)
            names = tuple(n for n in intent.controllers if n in REGISTRY)
            if names:
                self.compare = len(names) > 1
                self.compare_names = names if self.compare else self.compare_names
                self.primary = names[0]
            else:
                self.primary = intent.preset.controller if not self.compare else self.primary
            self._build_flights()
            self.playing = True
            self._request_preview()
        elif isinstance(intent, Play):
            if all(f.sim.status != RUNNING for f in self.flights):
                self._reset()
            self.playing = True
        elif isinstance(intent, Pause):
            self.playing = False
            self._auto_paused = False
        elif isinstance(intent, Step):
            self.playing = False
            self._step_all()
        elif isinstance(intent, Reset):
            self._reset()
        elif isinstance(intent, SetSpeed):
            self.speed = float(min(max(intent.factor, SPEEDS[0]), SPEEDS[-1]))
        elif isinstance(intent, SetLoop):
            self.loop_at_end = intent.enabled
        elif isinstance(intent, SetMetricsFrom):
            self.metrics_from = max(0.0, float(intent.seconds))

    def _set_field(self, key: str, value: object) -> None:
        if live_key(key) and len(self.events) >= MAX_EVENTS:
            self._notify(
                "error",
                f"rejected: {key}: this run already holds {MAX_EVENTS} changes (each one an event of the "
                "exported preset); press Reset to change more",
            )
            return
        try:
            if live_key(key):
                new = self._change(key, value)
            else:  # vehicle, initial state, reference, timing: a new run
                new = with_fields(self.preset, {key: value}, check_hurwitz=False)
                problem = live_duration_problem(new)
                if problem is not None:
                    raise PresetError(problem)
        except PresetError as err:
            self._notify("error", f"rejected: {err}")
            return
        self.preset = new
        if not live_key(key):
            self._build_flights()
        elif key.startswith("super_twisting."):
            for axis, rep in analyse(new, flown=False).items():
                h = rep.hurwitz
                if not h.stable:
                    self._notify(
                        "warning", f"{axis}-axis surface is not Hurwitz ({h.reason}): expect divergence"
                    )
        self._request_preview()

    def _change(self, key: str, value: object) -> Preset:
        """A live change for every flight from its next step (``stviz.sim.change_field``, as a timed
        event of ``stviz run`` makes it), recorded as events while a flight is running."""
        sims = [f.sim for f in self.flights]
        new = change_field(sims, self.preset, key, value)
        running = [s.k for s in sims if s.status == RUNNING]
        if not running:  # every flight has stopped: this changes no flight (the next run starts from it)
            return new
        k = max(running)  # the flights that still step do so together: one next step k
        if k == 0 and not self.events:  # nothing flown yet: the run starts from it, exactly
            self.run_start = dataclasses.replace(new, controller=self.primary)
        else:
            self.events += events_for(round(k * sims[0].period, 9), key, new)
            del self.events[MAX_EVENTS:]  # the guard in _set_field refused the change past the cap
        return new

    def _reset(self) -> None:
        """Back to t = 0 from the settings now; a pause the loop made itself (end, divergence) is lifted."""
        if self._auto_paused:
            self.playing = True
            self._auto_paused = False
        series = self._series()  # the realisation flown now: what the settings now draw, bit for bit
        for f in self.flights:
            f.sim.reset(self.preset, series)
            f.clear()
        self.epoch += 1
        self._new_run()

    # --- stepping -------------------------------------------------------------
    def _step_all(self) -> bool:
        """One control period for every running flight; False when none is running."""
        any_running = False
        self.periods_stepped += 1
        t0 = time.perf_counter()
        for f in self.flights:
            if f.sim.status != RUNNING:
                continue
            status = f.sim.step()
            f.record()
            any_running = True
            if status == DIVERGED and f.sim.divergence is not None and f.sim.divergence.fault:
                # a plug-in controller's code failed: that flight stops, the others fly on
                others = any(g.sim.status == RUNNING for g in self.flights)
                self.playing = self.playing and others
                self._auto_paused = not others
                self._notify(
                    "error",
                    f"{f.name} stopped at t = {f.sim.divergence.time:.2f} s: {f.sim.divergence.reason}. "
                    + ("The other flights go on; " if others else "Paused; ")
                    + "press Reset to fly it again.",
                )
            elif status == DIVERGED and f.sim.divergence is not None:
                self.playing = False
                self._auto_paused = True
                self._notify(
                    "error", f"{f.name} {f.sim.divergence.describe()}. Paused; press Reset to fly again."
                )
            elif status == FINISHED and all(g.sim.status != RUNNING for g in self.flights):
                if self.loop_at_end:
                    self._reset()
                else:
                    self.playing = False
                    self._auto_paused = True
                    self._notify(
                        "info", f"run finished at t = {f.sim.t:.1f} s; press Reset or Play to fly again"
                    )
        self.step_times.push(np.array([time.perf_counter() - t0]))
        return any_running

    def update_metrics(self) -> None:
        with self._lock:
            for f in self.flights:
                if f.sim.trace.n > 1 and f.sim.t > self.metrics_from:
                    f.metrics = compute_metrics(f.sim, self.metrics_from)

    def advance(self, wall_dt: float | None = None) -> int:
        """Apply intents, then step every control period due by now; returns how many stepped.

        Period k is due at the wall time when the run, played at its speeds since the last
        pause, reaches k periods. ``lag_s`` is how late (wall s) the last period was stepped
        after its due time. A period more than ``MAX_BEHIND_S`` late drops the time still owed
        (the sim stays live), but that period keeps its whole lateness: a stall shows, in
        ``lag_s``, ``worst_lag_s`` and ``lag_history``. Pausing is not lag. Time comes from the
        clock, or, given ``wall_dt``, from a wall time advanced by that much (tests, no clock).
        """
        if wall_dt is None:
            now = self._clock()
            start = now if self._wall is None else self._wall
            stamp = self._clock
        else:
            start = self._wall or 0.0
            now = start + wall_dt

            def stamp() -> float:
                return now

        self._wall = now
        self.apply_pending()
        self._forget_lag(now)
        if not self.playing:
            self._schedule.clear()
            self.lag_s = 0.0
            return 0
        self._follow_speed(start)  # played since the last advance
        steps = 0
        with self._lock:
            while self.playing:
                due = self._due(self._played + 1)
                if due > now + 1e-9:
                    break
                if not self._step_all():
                    break
                self._played += 1
                steps += 1
                done = stamp()
                self._record_lag(done, max(0.0, done - due))
                if done - due > MAX_BEHIND_S:  # drop what is owed; its lateness is recorded above
                    self._schedule.clear()
                    self._follow_speed(done)
                if steps % 10 == 0:  # let intents in between bursts at high speed
                    self.apply_pending()
                    self._follow_speed(stamp())
        return steps

    def _follow_speed(self, wall: float) -> None:
        """Start the schedule at ``wall``, or a new segment there if speed or period changed."""
        rate = self.speed / self.flights[0].sim.period  # periods per wall second
        if not self._schedule:
            self._schedule.append((wall, float(self._played), rate))
            return
        w0, k0, r0 = self._schedule[-1]
        if rate != r0:
            self._schedule.append((wall, k0 + (wall - w0) * r0, rate))

    def _due(self, k: int) -> float:
        """Wall time at which the schedule reaches ``k`` periods (``k`` only grows)."""
        while len(self._schedule) > 1 and self._schedule[1][1] < k:
            self._schedule.popleft()
        w0, k0, rate = self._schedule[0]
        return w0 + (k - k0) / rate

    def _record_lag(self, wall: float, lag: float) -> None:
        self.lag_s = lag
        self.lag_history.push(np.array([lag]))
        while self._worst and self._worst[-1][1] <= lag:
            self._worst.pop()
        self._worst.append((wall, lag))
        self.worst_lag_s = self._worst[0][1]

    def _forget_lag(self, now: float) -> None:
        while self._worst and self._worst[0][0] < now - LAG_WINDOW_S:
            self._worst.popleft()
        self.worst_lag_s = self._worst[0][1] if self._worst else 0.0

    def run(self, stop: threading.Event | None = None, tick: float = 0.005) -> None:
        """Loop thread body: advance by the clock until ``stop`` is set."""
        stop = stop or self._stop
        self._wall = None  # the schedule starts now, not when the loop was built
        self._schedule.clear()
        last_metrics = self._clock()
        while not stop.is_set():
            now = self._clock()
            self.advance()
            if now - last_metrics > 0.5:
                self.update_metrics()
                last_metrics = now
            spent = self._clock() - now
            time.sleep(max(0.0, tick - spent))

    def start(self) -> None:
        """Start the loop thread and the preview worker (daemon threads)."""
        for kind, text in self._held_notes:
            self._notify(kind, text)
        self._held_notes.clear()
        for target in (self.run, self._preview_worker):
            t = threading.Thread(target=target, daemon=True, name=f"stviz-{target.__name__}")
            t.start()
            self._threads.append(t)
        self._request_preview()

    def stop(self) -> None:
        self._stop.set()
        self._preview_request.set()
        for t in self._threads:
            t.join(timeout=5)

    # --- preview --------------------------------------------------------------
    def _request_preview(self) -> None:
        self._preview_version += 1
        self._preview_request.set()

    def compute_preview(self) -> tuple[NDArray[np.float64], int]:
        """Headless run of the primary controller with the current settings: (n, 3) path."""
        with self._lock:
            preset, name, version = self.preset, self.primary, self._preview_version
            series = self._series()
        if preset.sim.duration > PREVIEW_S:  # bounded: a day-long preset previews its first part
            preset = dataclasses.replace(preset, sim=dataclasses.replace(preset.sim, duration=PREVIEW_S))
        sim = Simulation(preset, name, series=dataclasses.replace(series), record=True)
        sim.run()
        tr = sim.trace
        stride = max(1, round(0.1 / sim.period))
        path = np.column_stack((tr["x"], tr["y"], tr["z"]))[::stride]
        return path, version

    def kernel_ready(self) -> None:
        """The compiled functions are back (``stviz.app.warmup``): fly the preview that waited."""
        if self._preview_pending:
            self._preview_pending = False
            self._request_preview()

    def _preview_worker(self) -> None:
        while not self._stop.is_set():
            self._preview_request.wait()
            self._preview_request.clear()
            if self._stop.is_set():
                return
            if interpreted_active():  # the kernel is compiling elsewhere (stviz.app.warmup): later
                self._preview_pending = True
                continue
            try:
                path, version = self.compute_preview()
            except Exception as err:  # a preview must never take the loop down
                self._notify("warning", f"preview failed: {err}")
                continue
            if version == self._preview_version:
                for fn in list(self._preview_listeners):
                    fn(path, version)

    def export_preset(self) -> Preset:
        """The flight since the last reset as a preset: the settings it started from (flying the
        controller it started with) and, as timed events, the changes made during it.

        ``stviz run --preset FILE`` flies it bit for bit as the dashboard did. Changes made after
        every flight stopped (end, divergence) changed no flight and are not in it.
        """
        with self._lock:  # changes made at a step before the step's own timed events, as flown
            events = sorted((*self.events, *self.run_start.events), key=lambda e: e.t)
            return dataclasses.replace(self.run_start, events=tuple(events))

    # --- reading --------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        with self._lock:
            views = []
            for f in self.flights:
                s = f.sim
                wind, _ = s.series.at(s.k)
                views.append(
                    FlightView(
                        name=f.name,
                        t=s.t,
                        status=s.status,
                        position=s.x[0:3].copy(),
                        quat=s.x[6:10].copy(),
                        ref_position=s.reference.sample(s.t).pos,
                        wind=wind.copy(),
                        plot=f.plot.view(),
                        trail=f.trail.view(),
                        metrics=dict(f.metrics),
                        divergence=s.divergence.describe() if s.divergence else None,
                        state=s.x.copy(),
                    )
                )
            return Snapshot(
                self.preset,
                self.primary,
                tuple(views),
                self.playing,
                self.speed,
                self.lag_s,
                self.worst_lag_s,
                self.version,
                self.epoch,
            )

    def lag_percentiles(self) -> dict[str, float]:
        """Percentiles of ``lag_history``: how late each control period was stepped (wall s)."""
        lags = self.lag_history.view()[:, 0]
        if lags.size == 0:
            return {"p50": 0.0, "p95": 0.0, "p99": 0.0, "max": 0.0}
        p50, p95, p99 = np.percentile(lags, [50, 95, 99])
        return {"p50": float(p50), "p95": float(p95), "p99": float(p99), "max": float(lags.max())}
