"""Publish the simulation as a MAVLink 2 vehicle, for ground stations (QGroundControl, MAVSDK,
MAVProxy) and for ``stviz.mavlink.link`` itself.

``SimPublisher(url)`` opens a pymavlink connection (default ``udpout:127.0.0.1:14550``, where a
ground station listens) and ``publish(t, x)`` sends the state vector of `stviz.model`
(x[0:3] position ENU, x[3:6] velocity ENU, x[6:10] quaternion FLU -> ENU (w, x, y, z), x[10:13]
body rates FLU) as a quadrotor would, converted to NED / FRD by `stviz.mavlink.frames`:

==========================  =========  ======================================================
message                     default    clock
==========================  =========  ======================================================
HEARTBEAT                   1 Hz       wall clock (also while the simulation is paused)
SYS_STATUS, BATTERY_STATUS  1 Hz       wall clock
ATTITUDE                    50 Hz      simulation time
ATTITUDE_QUATERNION         50 Hz      simulation time
LOCAL_POSITION_NED          20 Hz      simulation time (origin = home)
GLOBAL_POSITION_INT         20 Hz      simulation time (around ``home``)
GPS_RAW_INT                 5 Hz       simulation time
==========================  =========  ======================================================

Streams are rate-limited on simulation time (``time_boot_ms`` is simulation time in ms, so a
reset of the simulation looks like a vehicle reboot to the ground station); they cannot be
faster than ``publish`` is called (100 Hz at the paper's control period).

What a simple vehicle answers
-----------------------------
``poll()`` (called by every ``publish``; call it while paused) reads what the ground station sends
and answers what a simulated vehicle can:

* COMMAND_LONG / COMMAND_INT addressed to it (target 0 or its own ids), each with a COMMAND_ACK
  to the sender: MAV_CMD_REQUEST_MESSAGE of AUTOPILOT_VERSION (capabilities
  MAV_PROTOCOL_CAPABILITY_MAVLINK2), HOME_POSITION or any message it publishes -> ACCEPTED, then
  the message (the older MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES likewise); of any other message
  (PROTOCOL_VERSION, CAMERA_INFORMATION, ...) -> DENIED (the command is known, the message is
  not available). MAV_CMD_SET_MESSAGE_INTERVAL / MAV_CMD_GET_MESSAGE_INTERVAL of a published
  message -> ACCEPTED (and the new rate, or a MESSAGE_INTERVAL); of another -> DENIED. Every
  other command (arm, take off, set mode, reboot, ...) -> UNSUPPORTED: the simulated vehicle
  flies its preset and takes no orders.
* REQUEST_DATA_STREAM: sets the rates of the matching messages (ArduPilot's stream groups).
* PARAM_REQUEST_LIST / PARAM_REQUEST_READ: one read-only parameter, ``STVIZ_SIM`` = 1 (count 1),
  so a ground station's parameter download completes; PARAM_SET is answered with the unchanged
  value (the parameter protocol's way of refusing a write).
* MISSION_REQUEST_LIST: MISSION_COUNT 0 (no mission, no fence, no rally points).
* PING and TIMESYNC requests are answered as the protocols say.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

import stviz
from stviz.mavlink.frames import (
    T_FLU_FRD,
    enu_to_ned,
    euler_zyx_from_quat,
    local_enu_to_global,
    quat_enu_flu_to_ned_frd,
)
from stviz.mavlink.link import LinkError, LinkSpec, parse_url

# pymavlink as imported by link (with MAVLINK20=1 set first)
from stviz.mavlink.link import mavutil as _mavutil

__all__ = [
    "DEFAULT_HOME",
    "DEFAULT_PUBLISH_URL",
    "DEFAULT_STREAM_RATES_HZ",
    "PARAM_NAME",
    "PublishResult",
    "SimPublisher",
    "publish_run",
]

DEFAULT_PUBLISH_URL = "udpout:127.0.0.1:14550"
"""Where QGroundControl and MAVProxy listen by default."""

DEFAULT_HOME = (47.397742, 8.545594, 488.0)
"""(lat deg, lon deg, alt m AMSL): PX4 SITL's default home, so a ground-station map shows a place."""

DEFAULT_STREAM_RATES_HZ: dict[str, float] = {
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 20.0,
    "GLOBAL_POSITION_INT": 20.0,
    "GPS_RAW_INT": 5.0,
}
"""Streams on simulation time (Hz)."""

_WALL_RATES_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "BATTERY_STATUS": 1.0}

PARAM_NAME = "STVIZ_SIM"
"""The one (read-only) parameter the simulated vehicle reports."""

# ArduPilot's REQUEST_DATA_STREAM groups
_STREAM_GROUPS = {
    2: ("SYS_STATUS", "GPS_RAW_INT"),  # EXTENDED_STATUS
    6: ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),  # POSITION
    10: ("ATTITUDE", "ATTITUDE_QUATERNION"),  # EXTRA1
    12: ("BATTERY_STATUS",),  # EXTRA3
}

_CMD_GET_MESSAGE_INTERVAL = 510
_CMD_SET_MESSAGE_INTERVAL = 511
_CMD_REQUEST_MESSAGE = 512
_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

_CELLS = 4  # a 4S pack: 16.8 V full, 14.0 V empty
_FLIGHT_TIME_S = 1200.0  # the simulated battery empties in 20 minutes of simulation time


def _mav() -> Any:
    return _mavutil.mavlink


def _version_word() -> int:
    """stviz's version as MAVLink's flight_sw_version: major, minor, patch, type (255 = release)."""
    parts = [int(p) if p.isdigit() else 0 for p in str(stviz.__version__).split(".")[:3]]
    parts += [0] * (3 - len(parts))
    return (parts[0] & 0xFF) << 24 | (parts[1] & 0xFF) << 16 | (parts[2] & 0xFF) << 8 | 0xFF


def _i16(v: float) -> int:
    return int(max(-32767, min(32767, round(v))))


class SimPublisher:
    """A simulated quadrotor on a MAVLink link (see the module docstring).

    ``url`` a connection string (`stviz.mavlink.link.parse_url`; udpout to a ground station,
    udpin or tcpin to be connected to); ``system_id`` / ``component_id`` the vehicle's MAVLink
    address (1 / 1 = MAV_COMP_ID_AUTOPILOT1, which MAVSDK and QGroundControl look for);
    ``home`` (lat, lon, alt AMSL) the point that local ENU (0, 0, 0) is; ``rates`` overrides
    `DEFAULT_STREAM_RATES_HZ`. The connection opens at construction (LinkError if it cannot);
    ``close()`` ends it.
    """

    def __init__(
        self,
        url: str | LinkSpec = DEFAULT_PUBLISH_URL,
        system_id: int = 1,
        component_id: int = 1,
        home: tuple[float, float, float] = DEFAULT_HOME,
        rates: dict[str, float] | None = None,
    ) -> None:
        self.spec = url if isinstance(url, LinkSpec) else parse_url(url)
        if not 1 <= int(system_id) <= 255 or not 1 <= int(component_id) <= 255:
            raise LinkError(f"{self.spec.url}: system and component ids must be 1..255")
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        lat, lon, alt = (float(a) for a in home)
        if not (abs(lat) < 89.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
            raise LinkError(f"{self.spec.url}: home {home!r} is not a (lat, lon, alt) away from the poles")
        self.home = (lat, lon, alt)
        self.armed = True
        self.default_rates = dict(DEFAULT_STREAM_RATES_HZ if rates is None else rates)
        self._period: dict[str, float | None] = {}
        for name, hz in {**self.default_rates, **_WALL_RATES_HZ}.items():
            self._period[name] = 1.0 / hz if hz > 0 else None
        self._due: dict[str, float] = {name: -math.inf for name in self._period}
        self._last_t: float | None = None
        self._x: np.ndarray | None = None
        self.last_sent: dict[str, float] = {}
        """Simulation time (s) of the last message of each type sent."""
        self.sent_counts: Counter[str] = Counter()
        self.received_counts: Counter[str] = Counter()
        self.commands_received: Counter[str] = Counter()
        self._conn = self._open()

    # --- connection -------------------------------------------------------------------------------
    def _open(self) -> Any:
        spec = self.spec
        kw = {"source_system": self.system_id, "source_component": self.component_id}
        try:
            if spec.kind == "serial":
                return _mavutil.mavlink_connection(str(spec.device), baud=spec.baud, **kw)
            if spec.kind == "tcp":
                return _mavutil.mavlink_connection(spec.pymavlink_device, retries=1, **kw)
            return _mavutil.mavlink_connection(spec.pymavlink_device, **kw)
        except Exception as e:
            text = (getattr(e, "strerror", None) or str(e) or type(e).__name__).splitlines()[0]
            raise LinkError(f"{spec.url}: cannot open ({text})") from None

    def close(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(Exception):
                conn.close()

    def __enter__(self) -> SimPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _send(self, msg: Any) -> None:
        if self._conn is None:
            return
        with contextlib.suppress(OSError):
            self._conn.mav.send(msg)
        name = msg.get_type()
        self.sent_counts[name] += 1
        if self._last_t is not None:
            self.last_sent[name] = self._last_t

    # --- publishing -------------------------------------------------------------------------------
    def set_armed(self, armed: bool) -> None:
        """Change the armed flag; a change is announced by a HEARTBEAT at once, as autopilots do."""
        if bool(armed) != self.armed:
            self.armed = bool(armed)
            self.send_heartbeat()
            period = self._period.get("HEARTBEAT")
            if period is not None:
                self._due["HEARTBEAT"] = time.monotonic() + period

    def publish(self, t: float, x: ArrayLike, armed: bool | None = None) -> None:
        """Send what is due at simulation time ``t`` (s) for state ``x``, then `poll`."""
        t = float(t)
        state = np.asarray(x, dtype=float)
        if state.shape[0] < 13 or not np.all(np.isfinite(state[:13])):
            raise ValueError(
                "publish needs a finite state vector of at least 13 entries (stviz.model layout)"
            )
        if self._last_t is not None and t < self._last_t - 1e-9:  # the simulation was reset
            self._due = {
                name: (-math.inf if name not in _WALL_RATES_HZ else due) for name, due in self._due.items()
            }
        self._last_t = t
        self._x = state.copy()
        if armed is not None:
            self.set_armed(armed)
        self._send_wall_clock()  # a vehicle's first words are its heartbeat
        for name in DEFAULT_STREAM_RATES_HZ:
            if self._is_due(name, t):
                self._send_stream(name, t, state)
        self.poll()

    def _is_due(self, name: str, now: float) -> bool:
        period = self._period.get(name)
        if period is None:
            return False
        due = self._due.get(name, -math.inf)
        if now + 1e-6 < due:
            return False
        due += period
        if due <= now:  # behind (a pause, a coarse caller): no burst of catch-up messages
            due = now + period
        self._due[name] = due
        return True

    def _send_stream(self, name: str, t: float, x: np.ndarray) -> None:
        builder = getattr(self, f"_msg_{name.lower()}", None)
        if builder is not None:
            self._send(builder(t, x))

    def _time_boot_ms(self, t: float) -> int:
        return max(0, int(round(t * 1000.0)))

    def _msg_attitude(self, t: float, x: np.ndarray) -> Any:
        q_ned = quat_enu_flu_to_ned_frd(x[6:10])
        roll, pitch, yaw = euler_zyx_from_quat(q_ned)
        w = T_FLU_FRD @ x[10:13]
        return _mav().MAVLink_attitude_message(
            self._time_boot_ms(t),
            float(roll),
            float(pitch),
            float(yaw),
            float(w[0]),
            float(w[1]),
            float(w[2]),
        )

    def _msg_attitude_quaternion(self, t: float, x: np.ndarray) -> Any:
        q = quat_enu_flu_to_ned_frd(x[6:10])
        w = T_FLU_FRD @ x[10:13]
        return _mav().MAVLink_attitude_quaternion_message(
            self._time_boot_ms(t), *(float(a) for a in q), float(w[0]), float(w[1]), float(w[2])
        )

    def _msg_local_position_ned(self, t: float, x: np.ndarray) -> Any:
        p = enu_to_ned(x[0:3])
        v = enu_to_ned(x[3:6])
        return _mav().MAVLink_local_position_ned_message(self._time_boot_ms(t), *(float(a) for a in (*p, *v)))

    def _global(self, x: np.ndarray) -> tuple[int, int, int]:
        lla = local_enu_to_global(x[0], x[1], x[2], *self.home)
        return int(round(lla[0] * 1e7)), int(round(lla[1] * 1e7)), int(round(lla[2] * 1e3))

    def _heading_cdeg(self, x: np.ndarray) -> int:
        _, _, yaw = euler_zyx_from_quat(quat_enu_flu_to_ned_frd(x[6:10]))
        return int(round(math.degrees(float(yaw)) * 100.0)) % 36000

    def _msg_global_position_int(self, t: float, x: np.ndarray) -> Any:
        lat, lon, alt = self._global(x)
        v = enu_to_ned(x[3:6]) * 100.0
        return _mav().MAVLink_global_position_int_message(
            self._time_boot_ms(t),
            lat,
            lon,
            alt,
            int(round(float(x[2]) * 1e3)),
            _i16(v[0]),
            _i16(v[1]),
            _i16(v[2]),
            self._heading_cdeg(x),
        )

    def _msg_gps_raw_int(self, t: float, x: np.ndarray) -> Any:
        m = _mav()
        lat, lon, alt = self._global(x)
        v = enu_to_ned(x[3:6])
        ground = math.hypot(float(v[0]), float(v[1]))
        cog = (
            int(round(math.degrees(math.atan2(float(v[1]), float(v[0]))) * 100.0)) % 36000
            if ground > 0.1
            else 65535
        )
        return m.MAVLink_gps_raw_int_message(
            int(round(t * 1e6)),
            m.GPS_FIX_TYPE_3D_FIX,
            lat,
            lon,
            alt,
            80,  # eph: HDOP 0.8
            120,  # epv: VDOP 1.2
            min(65534, int(round(ground * 100.0))),
            cog,
            12,
        )

    def _battery(self) -> tuple[float, int]:
        """(voltage V, remaining %) of the simulated battery at the last simulation time."""
        t = self._last_t or 0.0
        remaining = max(0.0, 100.0 - 100.0 * t / _FLIGHT_TIME_S)
        return _CELLS * (3.5 + 0.7 * remaining / 100.0), int(round(remaining))

    def _msg_heartbeat(self) -> Any:
        m = _mav()
        base = (
            m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
        if self.armed:
            base |= m.MAV_MODE_FLAG_SAFETY_ARMED
        return m.MAVLink_heartbeat_message(
            m.MAV_TYPE_QUADROTOR,
            m.MAV_AUTOPILOT_GENERIC,
            base,
            0,
            m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY,
            3,
        )

    def _msg_sys_status(self) -> Any:
        m = _mav()
        s = m
        sensors = (
            s.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | s.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | s.MAV_SYS_STATUS_SENSOR_3D_MAG
            | s.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | s.MAV_SYS_STATUS_SENSOR_GPS
            | s.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | s.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | s.MAV_SYS_STATUS_AHRS
            | s.MAV_SYS_STATUS_SENSOR_BATTERY
        )
        volts, pct = self._battery()
        return m.MAVLink_sys_status_message(
            sensors, sensors, sensors, 100, int(round(volts * 1e3)), -1, pct, 0, 0, 0, 0, 0, 0
        )

    def _msg_battery_status(self) -> Any:
        m = _mav()
        volts, pct = self._battery()
        cells = [int(round(volts / _CELLS * 1e3))] * _CELLS + [65535] * (10 - _CELLS)
        return m.MAVLink_battery_status_message(
            0,
            m.MAV_BATTERY_FUNCTION_ALL,
            m.MAV_BATTERY_TYPE_LIPO,
            32767,  # temperature unknown
            cells,
            -1,
            -1,
            -1,
            pct,
        )

    def _msg_home_position(self) -> Any:
        lat, lon, alt = self.home
        return _mav().MAVLink_home_position_message(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1e3)),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(round((self._last_t or 0.0) * 1e6)),
        )

    def _msg_autopilot_version(self) -> Any:
        m = _mav()
        return m.MAVLink_autopilot_version_message(
            m.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            _version_word(),
            0,
            0,
            0,
            list(b"stviz\0\0\0"),
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x5354_5649_5A00_0000 | self.system_id,  # "STVIZ" + system id
        )

    def send_heartbeat(self) -> None:
        """Send a HEARTBEAT now (with the current armed flag)."""
        self._send(self._msg_heartbeat())

    # --- incoming -----------------------------------------------------------------------------------
    def poll(self) -> int:
        """Send the wall-clock messages that are due and answer what arrived; returns messages read."""
        self._send_wall_clock()
        n = 0
        while self._conn is not None and n < 1000:
            try:
                msg = self._conn.recv_msg()
            except Exception:
                break
            if msg is None:
                break
            n += 1
            with contextlib.suppress(Exception):  # a malformed request must not stop the vehicle
                self._handle(msg)
        return n

    def _send_wall_clock(self) -> None:
        now = time.monotonic()
        for name in _WALL_RATES_HZ:
            if self._is_due(name, now):
                self._send(getattr(self, f"_msg_{name.lower()}")())

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.system_id) and tc in (0, self.component_id)

    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN_"):
            return
        if msg.get_srcSystem() == self.system_id and msg.get_srcComponent() == self.component_id:
            return
        self.received_counts[mtype] += 1
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_us(msg):
                self._on_command(msg)
        elif mtype == "PARAM_REQUEST_LIST":
            if self._for_us(msg):
                self._send_param()
        elif mtype == "PARAM_REQUEST_READ":
            pid = msg.param_id.rstrip("\0") if isinstance(msg.param_id, str) else ""
            if self._for_us(msg) and (msg.param_index == 0 or (msg.param_index < 0 and pid == PARAM_NAME)):
                self._send_param()
        elif mtype == "PARAM_SET":
            if self._for_us(msg):
                self._send_param()  # unchanged: the parameter is read-only
        elif mtype == "MISSION_REQUEST_LIST":
            if self._for_us(msg):
                self._send(
                    _mav().MAVLink_mission_count_message(
                        msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)
                    )
                )
        elif mtype == "PING":
            if msg.target_system == 0 and msg.target_component == 0:
                self._send(
                    _mav().MAVLink_ping_message(
                        msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                    )
                )
        elif mtype == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(_mav().MAVLink_timesync_message(time.monotonic_ns(), msg.ts1))
        elif mtype == "REQUEST_DATA_STREAM":
            if self._for_us(msg):
                self._on_request_data_stream(msg)

    def _send_param(self) -> None:
        m = _mav()
        self._send(m.MAVLink_param_value_message(PARAM_NAME.encode(), 1.0, m.MAV_PARAM_TYPE_INT32, 1, 0))

    def _ack(self, msg: Any, result: int) -> None:
        self._send(
            _mav().MAVLink_command_ack_message(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _message_name(self, msg_id: int) -> str | None:
        cls = _mav().mavlink_map.get(int(msg_id))
        return None if cls is None else cls.msgname

    def _on_command(self, msg: Any) -> None:
        m = _mav()
        cmd = int(msg.command)
        self.commands_received[_command_name(cmd)] += 1
        if cmd in (_CMD_REQUEST_MESSAGE, _CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            name = (
                "AUTOPILOT_VERSION"
                if cmd == _CMD_REQUEST_AUTOPILOT_CAPABILITIES
                else self._message_name(msg.param1)
            )
            reply = self._requested_message(name)
            if reply is None:
                self._ack(msg, m.MAV_RESULT_DENIED)
                return
            self._ack(msg, m.MAV_RESULT_ACCEPTED)
            self._send(reply)
        elif cmd == _CMD_SET_MESSAGE_INTERVAL:
            name = self._message_name(msg.param1)
            if name not in self._period:
                self._ack(msg, m.MAV_RESULT_DENIED)
                return
            interval_us = float(msg.param2)
            if interval_us < -0.5:
                self._period[name] = None  # -1: stop the stream
            elif interval_us < 0.5:
                default = {**self.default_rates, **_WALL_RATES_HZ}.get(name, 0.0)  # 0: default rate
                self._period[name] = 1.0 / default if default > 0 else None
            else:
                self._period[name] = interval_us * 1e-6
            self._due[name] = -math.inf
            self._ack(msg, m.MAV_RESULT_ACCEPTED)
        elif cmd == _CMD_GET_MESSAGE_INTERVAL:
            name = self._message_name(msg.param1)
            if name not in self._period:
                self._ack(msg, m.MAV_RESULT_DENIED)
                return
            period = self._period[name]
            interval = -1 if period is None else int(round(period * 1e6))
            self._ack(msg, m.MAV_RESULT_ACCEPTED)
            self._send(m.MAVLink_message_interval_message(int(msg.param1), interval))
        else:
            self._ack(msg, m.MAV_RESULT_UNSUPPORTED)

    def _requested_message(self, name: str | None) -> Any:
        if name == "AUTOPILOT_VERSION":
            return self._msg_autopilot_version()
        if name == "HOME_POSITION":
            return self._msg_home_position()
        if name in _WALL_RATES_HZ:
            return getattr(self, f"_msg_{name.lower()}")()
        if name in DEFAULT_STREAM_RATES_HZ and self._x is not None and self._last_t is not None:
            return getattr(self, f"_msg_{name.lower()}")(self._last_t, self._x)
        return None

    def _on_request_data_stream(self, msg: Any) -> None:
        names = (
            [n for group in _STREAM_GROUPS.values() for n in group]
            if msg.req_stream_id == 0  # MAV_DATA_STREAM_ALL
            else list(_STREAM_GROUPS.get(msg.req_stream_id, ()))
        )
        for name in names:
            if name in _WALL_RATES_HZ:
                continue  # link-level messages stay at 1 Hz
            if msg.start_stop == 0 or msg.req_message_rate <= 0:
                self._period[name] = None
            else:
                self._period[name] = 1.0 / float(msg.req_message_rate)
            self._due[name] = -math.inf


def _command_name(cmd: int) -> str:
    entry = _mav().enums.get("MAV_CMD", {}).get(cmd)
    return entry.name if entry is not None else str(cmd)


# --- flying a preset ------------------------------------------------------------------------------
@dataclass(frozen=True)
class PublishResult:
    """How a `publish_run` ended."""

    status: str  # the Simulation's final status, or "stopped"
    sim_time_s: float
    steps: int
    wall_time_s: float
    sent_counts: dict[str, int] = field(default_factory=dict)


def publish_run(
    preset: Any,
    controller: str | None = None,
    url: str | LinkSpec = DEFAULT_PUBLISH_URL,
    realtime: bool = True,
    speed: float = 1.0,
    *,
    system_id: int = 1,
    component_id: int = 1,
    home: tuple[float, float, float] = DEFAULT_HOME,
    publisher: SimPublisher | None = None,
    stop: Any = None,
    on_step: Callable[[float, np.ndarray], None] | None = None,
) -> PublishResult:
    """Fly ``preset`` (a `stviz.presets.Preset`, or a preset name or TOML path) with ``controller``
    (default: the preset's) in `stviz.sim.Simulation` and publish every control step.

    With ``realtime`` the loop sleeps to keep simulation time = ``speed`` x wall time (answering
    the ground station while it waits); without, it runs as fast as it can. ``stop`` (a
    threading.Event) ends it early; ``on_step(t, x)`` is called after each published step. A
    ``publisher`` is used as given (and left open); otherwise one is opened on ``url`` and closed
    at the end, after a last, disarmed heartbeat.
    """
    from stviz.presets import Preset, load_preset
    from stviz.sim import RUNNING, Simulation

    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise LinkError(f"publish speed must be > 0, got {speed!r}")
    p = preset if isinstance(preset, Preset) else load_preset(str(preset))
    sim = Simulation(p, controller or p.controller, record=False)
    pub = publisher if publisher is not None else SimPublisher(url, system_id, component_id, home)
    wall0 = time.monotonic()
    steps = 0
    status = RUNNING
    try:
        pub.publish(sim.t, sim.x, armed=True)
        while status == RUNNING:
            if stop is not None and stop.is_set():
                status = "stopped"
                break
            status = sim.step()
            steps += 1
            pub.publish(sim.t, sim.x, armed=True)
            if on_step is not None:
                on_step(sim.t, sim.x)
            if realtime:
                deadline = wall0 + sim.t / speed
                while True:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or (stop is not None and stop.is_set()):
                        break
                    time.sleep(min(remaining, 0.02))
                    pub.poll()
        if pub.armed:
            pub.set_armed(False)  # announced by a heartbeat
        else:
            pub.send_heartbeat()
    finally:
        if publisher is None:
            pub.close()
    return PublishResult(status, sim.t, steps, time.monotonic() - wall0, dict(pub.sent_counts))
