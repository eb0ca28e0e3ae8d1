"""Presets: TOML files <-> frozen dataclasses, every field validated.

A preset is parsed as TOML only (never executed), size-limited, and checked
field by field against the type hints and the bounds in each field's metadata
(``stviz.fields.param``). Every problem is one line naming the source and the
dotted key: ``presets/x.toml: vehicle.mass: must be > 0``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.analysis import hurwitz
from stviz.control.gains import (
    SMC,
    AltitudeGains,
    Gains,
    PDGains,
    PIDGains,
    SuperTwisting,
    UserGains,
    YawGains,
    levant_gains,
)
from stviz.disturbance import DisturbanceSeries, MatchedSpec, WindSpec
from stviz.errors import UserError
from stviz.fields import Bounds, meta, param
from stviz.model import VehicleParams, initial_state
from stviz.reference import SHAPES, CubicReference
from stviz.sensors import ControllerModel, SensorSettings, controller_side, pack_model, sensor_noise

#: a preset larger than this is refused before parsing
MAX_PRESET_BYTES = 256 * 1024


class PresetError(UserError, ValueError):
    """A preset problem, already phrased as one line: ``source: key: what is wrong``."""


@dataclass(frozen=True)
class SimSettings:
    dt: float = param(0.001, "s", "RK4 physics step", gt=0.0, le=0.1)
    control_period: float = param(0.01, "s", "control sample-and-hold period T", gt=0.0, le=1.0)
    duration: float = param(40.0, "s", "simulated time", gt=0.0, le=86400.0)
    seed: int = param(1, "", "seed of the wind and sensor-noise realisations", ge=0, le=2**63 - 1)


@dataclass(frozen=True)
class InitialSettings:
    position: tuple[float, float, float] = param(
        (0.0, 0.0, 2.0), "m", "initial position (x, y, z)", ge=-1e4, le=1e4
    )
    velocity: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "m/s", "initial velocity", ge=-100.0, le=100.0
    )
    euler_deg: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "deg", "initial roll, pitch, yaw", ge=-180.0, le=180.0
    )
    rates: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "rad/s", "initial body rates", ge=-50.0, le=50.0
    )


@dataclass(frozen=True)
class ReferenceSettings:
    lengths: tuple[float, float] = param(
        (15.0, 10.0), "m", "path length per axis H (L_x, L_y)", ge=-1e4, le=1e4
    )
    final_time: float = param(35.0, "s", "arrival time t_f", gt=0.0, le=1e5)
    a2: tuple[float, float] | None = param(
        None, "m/s^2", "literal t^2 coefficients (x, y), instead of lengths", ge=-1e3, le=1e3
    )
    a3: tuple[float, float] | None = param(
        None, "m/s^3", "literal t^3 coefficients (x, y), instead of lengths", ge=-1e3, le=1e3
    )
    altitude: float = param(2.0, "m", "desired altitude z_d", ge=-1e4, le=1e4)
    yaw_deg: float = param(0.0, "deg", "desired yaw psi_d", ge=-180.0, le=180.0)
    start: tuple[float, float] = param((0.0, 0.0), "m", "path start (x, y)", ge=-1e4, le=1e4)
    shape: str = param(
        "cubic", "", "cubic (the paper's; its acceleration steps at t_f) or quintic (arrives smoothly)",
        choices=SHAPES,
    )  # fmt: skip

    def ignored_fields(self) -> set[str]:
        """Fields that literal coefficients override (not written back to TOML)."""
        return {"lengths", "final_time"} if self.a2 is not None else set()


#: tables whose fields may change during a run (a timed event, a dashboard control): the gains,
#: taken by the running controller at its next step, and the disturbances, drawn anew from the
#: same seed (``wind.speed`` rescales the same realisation). Anything else (timing, vehicle,
#: initial state, reference) defines the run itself and changes only by starting a new one.
LIVE_TABLES = ("super_twisting", "smc", "pd", "pid", "altitude", "yaw", "controllers", "wind", "matched")
#: the table of plug-in controllers' gains, ``[controllers.NAME]`` (``stviz.control.gains.UserGains``)
USER_TABLE = "controllers"


class _ControllerNames:
    """The registered controller names, read when checked: plug-ins join the registry at run time."""

    def __iter__(self) -> typing.Iterator[str]:
        from stviz.control import REGISTRY

        return iter(tuple(REGISTRY))

    def __contains__(self, name: object) -> bool:
        return name in tuple(self)

    def __eq__(self, other: object) -> bool:
        return tuple(self) == other

    __hash__ = None  # type: ignore[assignment]


#: the keys of one ``[[events]]`` entry
EVENT_KEYS = ("t", "key", "value")


def live_key(key: str) -> bool:
    """Whether the dotted preset ``key`` may change during a run: a gain, a disturbance field, the controller."""
    table, dot, _ = key.partition(".")
    return key == "controller" or (bool(dot) and table in LIVE_TABLES)


@dataclass(frozen=True)
class Event:
    """A change during the run: from time ``t`` (s) on, the field ``key`` (a dotted preset key,
    as ``--set`` takes it) has ``value``.

    The change applies at a control step: before step k = round(t / sim.control_period), the
    one that samples the state at k T, so the control computed at k T is the first to use it
    (what the dashboard does with a change made while step k is the next to fly). Events at
    the same step apply in the order they are written.
    """

    t: float  #: s
    key: str
    value: bool | int | float | str

    def step(self, control_period: float) -> int:
        """The control step k before which this event applies."""
        return round(self.t / control_period)


@dataclass(frozen=True)
class Preset:
    """Everything one run needs. Tables mirror the TOML file's."""

    name: str = param("custom", "", "preset name")
    description: str = param("", "", "one line shown by `stviz presets`")
    controller: str = param(
        "super-twisting",
        "",
        "controller flown by default",
        choices=_ControllerNames(),  # type: ignore[arg-type]
    )
    sim: SimSettings = field(default_factory=SimSettings)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    initial: InitialSettings = field(default_factory=InitialSettings)
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)
    super_twisting: SuperTwisting = field(default_factory=SuperTwisting)
    smc: SMC = field(default_factory=SMC)
    pd: PDGains = field(default_factory=PDGains)
    altitude: AltitudeGains = field(default_factory=AltitudeGains)
    yaw: YawGains = field(default_factory=YawGains)
    pid: PIDGains = field(default_factory=PIDGains)
    #: plug-in controllers' gains, ``[controllers.NAME]`` tables (only the values given)
    controllers: UserGains = field(default_factory=UserGains)
    wind: WindSpec = field(default_factory=WindSpec)
    matched: MatchedSpec = field(default_factory=MatchedSpec)
    #: what the controllers see (``stviz.sensors``): noise, position hold, latency
    sensors: SensorSettings = field(default_factory=SensorSettings)
    #: what the controllers believe: mass and inertia (default the vehicle's); the plant keeps ``vehicle``
    controller_model: ControllerModel = field(default_factory=ControllerModel)
    #: changes during the run (``[[events]]``), applied by ``stviz.sim.Simulation`` at their steps
    events: tuple[Event, ...] = ()

    @property
    def gains(self) -> Gains:
        return Gains(
            self.super_twisting, self.smc, self.pd, self.altitude, self.yaw, self.pid, self.controllers
        )

    def with_gains(self, gains: Gains) -> Preset:
        return dataclasses.replace(
            self,
            super_twisting=gains.super_twisting,
            smc=gains.smc,
            pd=gains.pd,
            altitude=gains.altitude,
            yaw=gains.yaw,
            pid=gains.pid,
            controllers=gains.controllers,
        )

    def build_reference(self) -> CubicReference:
        r = self.reference
        yaw = math.radians(r.yaw_deg)
        if r.a2 is not None and r.a3 is not None:
            return CubicReference.from_coefficients(r.a2, r.a3, r.altitude, yaw, r.start)
        if r.shape == "quintic":
            return CubicReference.quintic(r.lengths, r.final_time, r.altitude, yaw, r.start)
        return CubicReference.from_lengths(r.lengths, r.final_time, r.altitude, yaw, r.start)

    def build_disturbances(self) -> DisturbanceSeries:
        s = self.sim
        return DisturbanceSeries.generate(self.wind, self.matched, s.duration, s.control_period, s.seed)

    @property
    def n_steps(self) -> int:
        """Control periods in the run."""
        return int(math.ceil(self.sim.duration / self.sim.control_period - 1e-9))

    def controller_settings(self) -> NDArray[np.float64]:
        """The controller side as the kernel takes it (``stviz.sensors.SIDE_*``): believed model, sensors."""
        return pack_model(self.vehicle, self.controller_model, self.sensors, self.sim.control_period)

    def controller_side(self) -> dict[str, Any] | None:
        """What the controllers see and believe, for summaries (``stviz.sensors.controller_side``)."""
        return controller_side(self.vehicle, self.controller_model, self.sensors, self.sim.control_period)

    def sensor_noise(self, seed: int | None = None) -> NDArray[np.float64]:
        """Standard normals (n_steps, 12) of ``seed``'s sensor stream (default ``sim.seed``); read-only."""
        return sensor_noise(self.sensors, self.sim.seed if seed is None else seed, self.n_steps)

    def initial_state(self) -> NDArray[np.float64]:
        i = self.initial
        euler = np.radians(i.euler_deg)
        return initial_state(i.position, i.velocity, euler, i.rates, self.vehicle.hover_thrust / 4.0)


# --- parsing ------------------------------------------------------------------
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _check_number(value: Any, kind: type, where: str, bounds: Any) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PresetError(f"{where}: expected a number, got {_show(value)}")
    if kind is int:
        if isinstance(value, float):
            if not value.is_integer():
                raise PresetError(f"{where}: expected an integer, got {_show(value)}")
            value = int(value)
        problem = _int_violation(value, bounds)
    else:
        try:
            value = float(value)
        except OverflowError:  # TOML integers are unbounded; 400 digits is no float
            raise PresetError(
                f"{where}: must be a finite number (at most about 1.8e308), got {_show(value)}"
            ) from None
        problem = bounds.violation(value)
    if problem:
        raise PresetError(f"{where}: {problem}, got {_show(value)}")
    return value


def _int_violation(value: int, bounds: Any) -> str | None:
    """``Bounds.violation`` for integers, compared exactly.

    Through a float, 2**63 - 1 (the largest seed) rounds up past its own bound,
    and an integer of 400 digits does not convert at all.
    """
    checks = (
        ("must be >", bounds.gt, lambda b: value > b),
        ("must be >=", bounds.ge, lambda b: value >= b),
        ("must be <", bounds.lt, lambda b: value < b),
        ("must be <=", bounds.le, lambda b: value <= b),
    )
    for phrase, bound, inside in checks:
        if bound is not None and not inside(bound):
            shown = int(bound) if float(bound).is_integer() else f"{bound:g}"
            return f"{phrase} {shown}"
    return None


def _show(value: Any) -> str:
    """A value as it reads in an error line: short, whatever its size."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        sign = "a negative" if value < 0 else "an"
        try:
            return f"{sign} integer of {len(str(abs(value)))} digits"
        except ValueError:  # more digits than Python converts to text
            return f"{sign} integer of more than 4300 digits"
    text = json.dumps(value) if isinstance(value, (dict, list)) else repr(value)
    return text if len(text) < 60 else text[:57] + "..."


def _convert(value: Any, hint: Any, where: str, fmeta: dict[str, Any]) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _convert(value, inner[0], where, fmeta)
    if hint is UserGains:
        return _user_gains(value, where)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise PresetError(f"{where}: expected a table, got {_show(value)}")
        return _build(hint, value, where)  # type: ignore[arg-type]
    if origin is tuple:
        if not isinstance(value, list):
            raise PresetError(f"{where}: expected an array of {len(args)} numbers, got {_show(value)}")
        if len(value) != len(args):
            raise PresetError(f"{where}: expected {len(args)} numbers, got {len(value)}")
        return tuple(
            _check_number(v, a, f"{where}[{i}]", fmeta["bounds"])
            for i, (v, a) in enumerate(zip(value, args, strict=False))
        )
    if hint is str:
        if not isinstance(value, str):
            raise PresetError(f"{where}: expected a string, got {_show(value)}")
        choices = fmeta["choices"]
        if choices and value not in choices:
            raise PresetError(f"{where}: {value!r} is not one of {', '.join(choices)}")
        if len(value) > 500:
            raise PresetError(f"{where}: longer than 500 characters")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise PresetError(f"{where}: expected true or false, got {_show(value)}")
        return value
    if hint in (float, int):
        return _check_number(value, hint, where, fmeta["bounds"])
    raise TypeError(f"unsupported field type {hint!r} at {where}")  # a bug, not user input


def _build(cls: type, table: dict[str, Any], prefix: str) -> Any:
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            known = ", ".join(fields)
            raise PresetError(f"{_join(prefix, key)}: unknown key (expected one of: {known})")
    kwargs = {}
    for name, value in table.items():
        kwargs[name] = _convert(value, hints[name], _join(prefix, name), meta(fields[name]))
    if cls.__name__ == "SuperTwistingAxis" and kwargs.get("L") is not None:
        both = [k for k in ("g1", "g2") if k in table]
        if both:
            raise PresetError(
                f"{_join(prefix, both[0])}: give either L (g1, g2 derived from it) or g1 and g2, not both"
            )
    return cls(**kwargs)


def _user_spec(path: list[str], label: str) -> tuple[float, float, float, str] | None:
    """The ``tunables`` entry a ``controllers.NAME[.GAIN]`` path names (None for the NAME table);
    an unknown controller or gain is one line naming ``label``."""
    from stviz.control import REGISTRY, is_plugin

    if len(path) < 2:
        raise PresetError(f"{label}: {USER_TABLE} is a table of controllers; set one of their gains")
    name = path[1]
    if not is_plugin(name):
        known = [n for n in REGISTRY if is_plugin(n)]
        raise PresetError(
            f"{label}: unknown controller {name!r} in [{USER_TABLE}.{name}] ("
            + (f"loaded: {', '.join(known)}; " if known else "no plug-in controller is loaded; ")
            + "load its file with --controller-file)"
        )
    tunables = REGISTRY[name].tunables
    if len(path) == 2:
        return None
    if len(path) > 3 or path[2] not in tunables:
        raise PresetError(
            f"{label}: unknown key {'.'.join(path[2:])!r} in {USER_TABLE}.{name} "
            f"(expected one of: {', '.join(tunables) or 'none: it declares no tunables'})"
        )
    return tunables[path[2]]


def _user_gains(value: Any, where: str) -> UserGains:
    """``[controllers.NAME]`` tables -> UserGains, each value checked against its tunable's range."""
    if not isinstance(value, dict):
        raise PresetError(f"{where}: expected a table, got {_show(value)}")
    tables: dict[str, dict[str, float]] = {}
    for name, table in value.items():
        _user_spec([USER_TABLE, name], _join(where, name))
        if not isinstance(table, dict):
            raise PresetError(f"{_join(where, name)}: expected a table, got {_show(table)}")
        tables[name] = {}
        for key, v in table.items():
            label = f"{where}.{name}.{key}"
            lo, hi, _, _ = _user_spec([USER_TABLE, name, key], label)  # type: ignore[misc]
            tables[name][key] = float(_check_number(v, float, label, Bounds(ge=lo, le=hi)))
    return UserGains.from_tables(tables)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _cross_checks(p: Preset, table: dict[str, Any], check_hurwitz: bool = True) -> None:
    """Checks that involve more than one field."""
    for axis in ("x", "y") if check_hurwitz else ():
        st = getattr(p.super_twisting, axis)
        rep = hurwitz(st.k1, st.k2, st.k3, st.k0)
        if not rep.stable:
            k0 = f", k0={st.k0:g}" if st.k0 else ""
            raise PresetError(
                f"super_twisting.{axis}: k1={st.k1:g}, k2={st.k2:g}, k3={st.k3:g}{k0} is not Hurwitz "
                f"({rep.reason}); the motion on s = 0 would diverge"
            )
    ratio = p.sim.control_period / p.sim.dt
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise PresetError("sim.control_period: must be a whole multiple of sim.dt")
    if p.sim.duration < p.sim.control_period:
        raise PresetError("sim.duration: must be at least one control period")
    ref = table.get("reference", {})
    if (p.reference.a2 is None) != (p.reference.a3 is None):
        raise PresetError("reference.a2: give both a2 and a3, or neither")
    if p.reference.a2 is not None:
        if p.reference.shape != "cubic":
            raise PresetError("reference.shape: literal a2 and a3 are a cubic; give lengths for a quintic")
        clash = [k for k in ("lengths", "final_time") if k in ref]
        if clash:
            raise PresetError(f"reference.{clash[0]}: give lengths and final_time, or a2 and a3, not both")
    if p.reference.a2 is not None and p.reference.a3 is not None:
        for i, axis in enumerate("xy"):
            a2, a3 = p.reference.a2[i], p.reference.a3[i]
            if a3 != 0.0 and (a2 == 0.0 or -2.0 * a2 / (3.0 * a3) <= 0.0):
                raise PresetError(
                    f"reference.a3[{i}]: the {axis} cubic has no stationary point at t > 0 "
                    "(a2 and a3 need opposite signs)"
                )


def preset_from_dict(table: dict[str, Any], source: str, check_hurwitz: bool = True) -> Preset:
    """Build and validate a preset from a parsed TOML table; errors name ``source``.

    ``check_hurwitz=False`` lets the dashboard fly unstable surface gains on
    purpose (to show divergence); files and the command line always check.
    """
    settings = {k: v for k, v in table.items() if k != "events"}
    try:
        preset = _build(Preset, settings, "")
        _cross_checks(preset, settings, check_hurwitz)
        if "events" in table:
            events = _events(preset, table["events"], check_hurwitz)
            preset = dataclasses.replace(preset, events=events)
    except PresetError as err:
        raise PresetError(f"{source}: {err}") from None
    return preset  # type: ignore[no-any-return]


def _events(preset: Preset, entries: Any, check_hurwitz: bool) -> tuple[Event, ...]:
    """Validate ``[[events]]`` entries against ``preset`` (their start), in order; each problem
    names the entry and its field, e.g. ``events[2].value: super_twisting.x.g1: expected a number``.

    Each value is checked by applying it, in order, to the settings the earlier events have
    made, exactly as the run will (``stviz.sim.change_field``); an event keeps the value the
    field then holds (1 for a float field is kept as 1.0).
    """
    if not isinstance(entries, list):
        raise PresetError(f"events: expected an array of tables ([[events]] entries), got {_show(entries)}")
    s = preset.sim
    last = int(math.ceil(s.duration / s.control_period - 1e-9)) - 1  # the last control step flown
    out = []
    current = preset
    for i, entry in enumerate(entries):
        where = f"events[{i}]"
        if not isinstance(entry, dict):
            raise PresetError(f"{where}: expected a table with t, key and value, got {_show(entry)}")
        for name in entry:
            if name not in EVENT_KEYS:
                raise PresetError(f"{where}.{name}: unknown key (expected one of: {', '.join(EVENT_KEYS)})")
        for name in EVENT_KEYS:
            if name not in entry:
                raise PresetError(f"{where}.{name}: missing (each event needs t, key and value)")
        t = float(_check_number(entry["t"], float, f"{where}.t", _AT_OR_AFTER_ZERO))
        if round(t / s.control_period) > last:
            raise PresetError(
                f"{where}.t: {t:g} s is beyond the run (its last control step is at "
                f"t = {last * s.control_period:g} s)"
            )
        key = entry["key"]
        if not isinstance(key, str):
            raise PresetError(
                f"{where}.key: expected a dotted preset key such as wind.speed, got {_show(key)}"
            )
        _check_key_path(key.split("."), f"{where}.key")
        if not live_key(key):
            raise PresetError(
                f"{where}.key: {key} cannot change during a run (an event may change the controller, "
                f"a gain or a disturbance: {', '.join(name + '.*' for name in LIVE_TABLES)})"
            )
        current = with_fields(current, {key: entry["value"]}, f"{where}.value", check_hurwitz)
        out.append(Event(t, key, _field(current, key)))
    return tuple(out)


_AT_OR_AFTER_ZERO = Bounds(ge=0.0)


def field_value(preset: Preset, key: str) -> Any:
    """The value of the dotted ``key`` in ``preset``; a plug-in controller's gain not given is its default."""
    return _field(preset, key)


def _field(preset: Preset, key: str) -> Any:
    """The value of the dotted ``key`` in ``preset`` (a plug-in gain not given: its default)."""
    path = key.split(".")
    if path[0] == USER_TABLE and len(path) == 3:
        spec = _user_spec(path, key)
        return preset.controllers.of(path[1]).get(path[2], spec[2] if spec else None)
    obj: Any = preset
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """TOML text -> table, errors as one line naming ``source``."""
    if len(text.encode("utf-8", "surrogatepass")) > MAX_PRESET_BYTES:
        raise PresetError(f"{source}: larger than {MAX_PRESET_BYTES // 1024} KiB; not a preset")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise PresetError(f"{source}: not valid TOML: {err}") from None
    except ValueError as err:  # an integer longer than Python reads (4300 digits)
        raise PresetError(f"{source}: not valid TOML: {_first_clause(err)}") from None


def _first_clause(err: Exception) -> str:
    """Python's text for an over-long integer, without its advice to call sys.set_int_max_str_digits."""
    return str(err).split(";")[0]


def read_preset_file(path: Path) -> dict[str, Any]:
    """Read a TOML file as a table, refusing huge, binary or non-UTF-8 files with one line."""
    source = str(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise PresetError(f"{source}: no such file") from None
    except OSError as err:
        raise PresetError(f"{source}: cannot read: {err.strerror}") from None
    if not path.is_file():
        raise PresetError(f"{source}: not a regular file")
    if size > MAX_PRESET_BYTES:
        raise PresetError(
            f"{source}: {size} bytes is larger than {MAX_PRESET_BYTES // 1024} KiB; not a preset"
        )
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise PresetError(f"{source}: cannot read: {err.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise PresetError(f"{source}: not UTF-8 text (byte {err.start})") from None
    return parse_toml(text, source)


# --- finding presets ----------------------------------------------------------
def preset_dirs() -> list[Path]:
    """Where built-in presets live: inside the installed package, else the source tree."""
    here = Path(__file__).resolve().parent
    return [d for d in (here / "presets", here.parent / "presets") if d.is_dir()]


@cache
def builtin_presets() -> dict[str, Path]:
    """Built-in preset name -> file."""
    found: dict[str, Path] = {}
    for d in preset_dirs():
        for f in sorted(d.glob("*.toml")):
            found.setdefault(f.stem, f)
    return found


DEFAULT_PRESET = "paper-sim"


def resolve(name_or_path: str) -> tuple[dict[str, Any], str]:
    """A built-in name or a path to a .toml file -> (table, source label)."""
    builtin = builtin_presets()
    if name_or_path in builtin:
        path = builtin[name_or_path]
        return read_preset_file(path), f"presets/{path.name}"
    if name_or_path.endswith(".toml") or "/" in name_or_path or Path(name_or_path).exists():
        return read_preset_file(Path(name_or_path)), name_or_path
    raise PresetError(
        f"--preset: unknown preset {name_or_path!r}; built-in presets are {', '.join(builtin)} "
        "(or give a path to a .toml file)"
    )


def load_preset(name_or_path: str = DEFAULT_PRESET, overrides: list[str] | None = None) -> Preset:
    """Load a built-in or file preset, apply ``key=value`` overrides, validate."""
    table, source = resolve(name_or_path)
    if overrides:
        table = apply_overrides(table, overrides)
        source = f"{source} (with --set)"
    return preset_from_dict(table, source)


def apply_overrides(table: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``dotted.key=value`` overrides (value in TOML syntax, bare words as strings)."""
    out = _deep_copy(table)
    for item in overrides:
        label = f"--set {_show(item)}"
        if "=" not in item:
            raise PresetError(f"{label}: expected key=value, e.g. vehicle.mass=1.2")
        key, raw = item.split("=", 1)
        if not key.strip():
            raise PresetError(f"{label}: no key before '='; expected key=value, e.g. vehicle.mass=1.2")
        _set_path(out, key.strip().split("."), _parse_value(raw.strip(), label), label)
    return out


def _set_path(table: dict[str, Any], path: list[str], value: Any, label: str) -> None:
    """Set ``table[path] = value`` in place after checking the key path against the schema."""
    _check_key_path(path, label)
    node = table
    for part in path[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise PresetError(f"{label}: {part} is not a table")
    node[path[-1]] = value
    # setting L replaces typed-in g1, g2 and vice versa, instead of clashing
    if path[0] == "super_twisting" and len(path) == 3:
        if path[-1] == "L":
            node.pop("g1", None)
            node.pop("g2", None)
            if value is None:
                node.pop("L")
        elif path[-1] in ("g1", "g2") and isinstance(node.get("L"), (int, float)):
            derived = dict(zip(("g1", "g2"), levant_gains(float(node.pop("L"))), strict=True))
            for g in ("g1", "g2"):
                node.setdefault(g, derived[g])


def preset_table(preset: Preset) -> dict[str, Any]:
    """A preset as the TOML table it would be written as."""
    return tomllib.loads(to_toml(preset))


def with_fields(
    preset: Preset, changes: dict[str, Any], source: str = "dashboard", check_hurwitz: bool = True
) -> Preset:
    """A copy of ``preset`` with dotted-key fields changed, validated like a file.

    ``super_twisting.x.L = None`` switches that axis back to typed-in g1, g2
    (kept at their derived values).
    """
    table = preset_table(preset)
    for key, value in changes.items():
        path = key.split(".")
        if path[0] == "super_twisting" and path[-1] == "L" and value is None:
            axis = getattr(preset.super_twisting, path[1])
            _set_path(table, [*path[:-1], "g1"], axis.g1, key)
            _set_path(table, [*path[:-1], "g2"], axis.g2, key)
            table["super_twisting"][path[1]].pop("L", None)
            continue
        _set_path(table, path, value, key)
    return preset_from_dict(table, source, check_hurwitz)


def events_for(t: float, key: str, after: Preset) -> tuple[Event, ...]:
    """The timed events that record a change of ``key`` at ``t`` s which made the settings ``after``.

    One event with the field's new value; an axis switched from L back to typed-in gains
    (``super_twisting.x.L = None``, which TOML cannot hold) is recorded as its g1 and g2.
    """
    value = _field(after, key)
    if value is None and key.startswith("super_twisting.") and key.endswith(".L"):
        axis = key.rsplit(".", 1)[0]
        return tuple(Event(t, f"{axis}.{g}", _field(after, f"{axis}.{g}")) for g in ("g1", "g2"))
    return (Event(t, key, value),)


def _deep_copy(table: dict[str, Any]) -> dict[str, Any]:
    return {k: (_deep_copy(v) if isinstance(v, dict) else v) for k, v in table.items()}


def _check_key_path(path: list[str], label: str) -> None:
    cls: Any = Preset
    for i, part in enumerate(path):
        if cls is UserGains:
            if _user_spec(path, label) is None:
                raise PresetError(f"{label}: {'.'.join(path)} is a table; set one of its keys")
            return
        if not dataclasses.is_dataclass(cls):
            raise PresetError(f"{label}: {'.'.join(path[:i])} is a value, not a table")
        names = [f.name for f in dataclasses.fields(cls)]
        if part not in names:
            where = ".".join(path[:i]) or "the preset"
            raise PresetError(
                f"{label}: unknown key {part!r} in {where} (expected one of: {', '.join(names)})"
            )
        cls = _hints(cls)[part]
    if dataclasses.is_dataclass(cls):
        raise PresetError(f"{label}: {'.'.join(path)} is a table; set one of its keys")


def _parse_value(raw: str, label: str = "--set") -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw  # bare word, e.g. wind.model=dryden
    except ValueError as err:  # an integer longer than Python reads (4300 digits)
        raise PresetError(f"{label}: {_first_clause(err)}") from None


# --- writing ------------------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest repr round-trips exactly
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def to_toml(preset: Preset, header: str = "") -> str:
    """Write a preset as TOML that :func:`load_preset` reads back to an equal preset."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    scalars, tables = [], []
    for f in dataclasses.fields(preset):
        value = getattr(preset, f.name)
        if f.name == "events":
            continue  # written last, as [[events]] entries
        if dataclasses.is_dataclass(value):
            tables.append((f.name, value))
        elif value is not None:
            scalars.append(f"{f.name} = {_toml_value(value)}")
    lines += scalars
    for name, value in tables:
        _write_table(lines, name, value)
    for event in preset.events:
        lines += ["", "[[events]]", f"t = {_toml_value(event.t)}", f"key = {_toml_value(event.key)}"]
        lines.append(f"value = {_toml_value(event.value)}")
    return "\n".join(lines) + "\n"


def _write_table(lines: list[str], name: str, obj: Any) -> None:
    if isinstance(obj, UserGains):
        for controller, items in obj.values:
            lines += ["", f"[{name}.{json.dumps(controller)}]"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in items]
        return
    own, sub = [], []
    skip = obj.ignored_fields() if hasattr(obj, "ignored_fields") else set()
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            sub.append((f"{name}.{f.name}", value))
        elif value is None or f.name in skip:
            continue
        else:
            own.append(f"{f.name} = {_toml_value(value)}")
    if own:
        lines += ["", f"[{name}]", *own]
    for sub_name, value in sub:
        _write_table(lines, sub_name, value)


def describe_presets() -> list[tuple[str, str]]:
    """(name, one-line description) of every built-in preset; broken ones say so."""
    out = []
    for name in builtin_presets():
        try:
            out.append((name, load_preset(name).description))
        except PresetError as err:
            out.append((name, f"(invalid: {err})"))
    return out
