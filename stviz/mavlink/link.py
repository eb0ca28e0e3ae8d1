"""The live vehicle link: read a Pixhawk (PX4 or ArduPilot) over MAVLink, read-only.

``MavlinkLink(url).start()`` opens a pymavlink connection and runs one I/O thread that

* reads the port continuously (non-blocking reads after a short ``select``) and keeps the latest
  values of every system it hears, so a slow caller never sees a backlog of stale messages;
* sends a GCS HEARTBEAT once a second;
* once a vehicle heartbeat is seen, asks for telemetry at useful rates: one
  MAV_CMD_SET_MESSAGE_INTERVAL (COMMAND_LONG) per message, one at a time, each waiting for its
  COMMAND_ACK; a message the vehicle refuses (unsupported, denied, failed) or never acknowledges
  is asked for again with REQUEST_DATA_STREAM (older ArduPilot). The requests are repeated after a
  link loss, a vehicle reboot or a change of the selected system;
* optionally records every decoded message as a .tlog and the ENU pose history as CSV.

``state()`` returns a `VehicleState` snapshot (thread-safe); ages and the link state are computed
when it is called, so a silent link turns "lost" on time without any message arriving.

Read-only by construction
-------------------------
Every outgoing message goes through `MavlinkLink.send`, which accepts only HEARTBEAT,
REQUEST_DATA_STREAM, PARAM_REQUEST_LIST (sent only when a user asks for the parameters) and COMMAND_LONG / COMMAND_INT carrying MAV_CMD_SET_MESSAGE_INTERVAL or
MAV_CMD_REQUEST_MESSAGE (`check_outgoing`), and raises `ReadOnlyError` for anything else; the
I/O thread checks again just before writing. Nothing here arms, moves, sets a mode or a parameter.

Parts
-----
``stviz.mavlink.connection`` parses connection strings (`parse_url`, `LinkSpec`, `LinkError`);
``stviz.mavlink.gate`` is the read-only gate (`check_outgoing`, `ReadOnlyError`);
``stviz.mavlink.state`` holds the snapshots (`VehicleState`, `PoseHistory`) and what is kept per
system; ``stviz.mavlink.inspect`` the inspector's recent messages and parameters. This module is
the I/O thread and re-exports the public names of the others.

Why one thread
--------------
pymavlink's UDP server connection keeps a set of peer addresses that ``recv`` adds to and
``write`` iterates over, and its parser and sequence counter are not locked: reading and writing
from two threads can fail with "set changed size during iteration". The heartbeat sender and the
stream requests are therefore timers of the reader thread; other threads only queue messages.

Frames and time
---------------
Positions and velocities are ENU (m, m/s), attitude the FLU -> ENU quaternion (w, x, y, z) and
ZYX Euler angles in that frame, all converted by `stviz.mavlink.frames`. Position comes from
LOCAL_POSITION_NED; a vehicle that sends none (no local origin) gets GLOBAL_POSITION_INT made local
around its first fix (AMSL altitude relative to that fix). "Vehicle time" is the vehicle's
``time_boot_ms`` in s, stitched across reboots: a step back of more than one second is a reboot,
counted in ``reboots``, and vehicle time continues from where it was.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import math
import os
import select
import socket
import struct
import threading
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.mavlink.frames import (
    euler_ned_to_enu,
    euler_zyx_from_quat,
    global_to_local_enu,
    ned_to_enu,
    quat_from_euler_zyx,
    quat_ned_frd_to_enu_flu,
)

# pymavlink picks MAVLink 1 or 2 when it is first imported: ask for 2 before that happens.
os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # after the MAVLINK20 default above

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_BAUD",
    "DEFAULT_RATES_HZ",
    "DEFAULT_URL",
    "LinkError",
    "LinkSpec",
    "MavlinkLink",
    "PoseHistory",
    "ReadOnlyError",
    "VehicleState",
    "check_outgoing",
    "parse_url",
]

DEFAULT_RATES_HZ: dict[str, float] = {
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "SYS_STATUS": 2.0,
    "GPS_RAW_INT": 2.0,
    "BATTERY_STATUS": 1.0,
}
"""Message rates asked for on a network or USB link (Hz)."""

RADIO_RATES_HZ: dict[str, float] = {
    "ATTITUDE": 10.0,
    "ATTITUDE_QUATERNION": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "GLOBAL_POSITION_INT": 4.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 1.0,
    "BATTERY_STATUS": 0.5,
}
"""Rates for a serial link at <= 57600 baud (a telemetry radio carries about 5 kB/s)."""

CSV_COLUMNS = ("t_unix", "t_vehicle", "x", "y", "z", "qw", "qx", "qy", "qz", "roll", "pitch", "yaw")
"""Columns of the pose CSV (SI units; ENU world, FLU body; angles rad ZYX)."""

HEARTBEAT_PERIOD_S = 1.0
ACK_TIMEOUT_S = 0.8
ACK_TRIES = 3
RATE_WINDOW_S = 2.0
FLUSH_PERIOD_S = 1.0
REOPEN_PERIOD_S = 2.0
REBOOT_STEP_S = 1.0

# REQUEST_DATA_STREAM groups that carry each message (ArduPilot's mapping)
_STREAM_OF = {
    "ATTITUDE": 10,  # MAV_DATA_STREAM_EXTRA1
    "ATTITUDE_QUATERNION": 10,
    "LOCAL_POSITION_NED": 6,  # MAV_DATA_STREAM_POSITION
    "GLOBAL_POSITION_INT": 6,
    "SYS_STATUS": 2,  # MAV_DATA_STREAM_EXTENDED_STATUS
    "GPS_RAW_INT": 2,
    "BATTERY_STATUS": 12,  # MAV_DATA_STREAM_EXTRA3
}

from stviz.mavlink.connection import (  # noqa: E402
    _UINT16_MAX,
    DEFAULT_BAUD,
    DEFAULT_URL,
    LinkError,
    LinkSpec,
    parse_url,
)
from stviz.mavlink.gate import (  # noqa: E402
    _MAV_CMD_SET_MESSAGE_INTERVAL,
    ReadOnlyError,
    _ensure_mavlink2,
    _enum_name,
    _mav,
    check_outgoing,
)
from stviz.mavlink.state import (  # noqa: E402
    _NAN3,
    _NAN4,
    PoseHistory,
    VehicleState,
    _is_vehicle_heartbeat,
    _mode_name,
    _one_line,
    _System,
)


# --- the link -------------------------------------------------------------------------------------
class MavlinkLink:
    """A read-only MAVLink connection to a vehicle; see the module docstring.

    ``url`` a connection string (`parse_url`) or a `LinkSpec`; ``baud`` for serial devices;
    ``lost_after_s`` heartbeat silence that makes the link "lost"; ``system_id`` the system to
    follow (default: the first vehicle heartbeat heard); ``rates`` message name -> Hz to request
    (default `DEFAULT_RATES_HZ`, `RADIO_RATES_HZ` on a serial link at <= 57600 baud; {} requests
    nothing); ``record_tlog`` / ``record_csv`` paths to record to.
    """

    def __init__(
        self,
        url: str | LinkSpec | None = None,
        *,
        baud: int | None = None,
        lost_after_s: float = 3.0,
        system_id: int | None = None,
        rates: dict[str, float] | None = None,
        record_tlog: str | os.PathLike[str] | None = None,
        record_csv: str | os.PathLike[str] | None = None,
        source_system: int = 255,
        source_component: int = 190,  # MAV_COMP_ID_MISSIONPLANNER
    ) -> None:
        self.spec = url if isinstance(url, LinkSpec) else parse_url(url, baud)
        if not lost_after_s > 0:
            raise LinkError(f"{self.spec.url}: lost_after_s must be > 0, got {lost_after_s}")
        self.lost_after_s = float(lost_after_s)
        if rates is None:
            slow = self.spec.kind == "serial" and (self.spec.baud or 0) <= 57600
            rates = RADIO_RATES_HZ if slow else DEFAULT_RATES_HZ
        for name, hz in rates.items():
            if not hasattr(_mav(), f"MAVLINK_MSG_ID_{name}"):
                raise LinkError(f"{self.spec.url}: unknown message {name!r} in rates")
            if not (math.isfinite(hz) and hz > 0):
                raise LinkError(f"{self.spec.url}: rate of {name} must be > 0 Hz, got {hz}")
        self.rates = dict(rates)
        self.record_tlog = Path(record_tlog) if record_tlog is not None else None
        self.record_csv = Path(record_csv) if record_csv is not None else None
        self.source_system = int(source_system)
        self.source_component = int(source_component)

        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: Any = None
        self._broken = False
        self._next_reopen = 0.0
        self._outbox: collections.deque[Any] = collections.deque(maxlen=1000)
        self._systems: dict[int, _System] = {}
        self._wanted_sysid = system_id
        self._selected: int | None = None
        self._bad = 0
        self._unknown = 0
        self._sent: Counter[str] = Counter()
        self._last_error: str | None = None
        # stream requests for the selected system
        self._req_needed = False
        self._req_queue: list[str] = []
        self._req_inflight: tuple[str, float, int] | None = None  # (name, sent_mono, tries)
        self._req_status: dict[str, str] = {}
        self._req_target: tuple[int, int] | None = None
        self._req_acked_once = False
        # recorders
        self._tlog: Any = None
        self._csv_file: Any = None
        self._csv: Any = None
        self._started = False

    # --- lifecycle --------------------------------------------------------------------------------
    def start(self) -> MavlinkLink:
        """Open the port and the recorders, start the I/O thread. LinkError if it cannot."""
        if self._started:
            return self
        _ensure_mavlink2()
        self._conn = self._open()
        try:
            self._open_recorders()
        except BaseException:
            self._close_conn()
            raise
        self._stop.clear()
        self._started = True
        self._thread = threading.Thread(target=self._run, name="stviz-mavlink-link", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the I/O thread, flush and close the recorders, close the port. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_recorders()
        self._close_conn()
        self._started = False

    close = stop

    def __enter__(self) -> MavlinkLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # --- opening ----------------------------------------------------------------------------------
    def _open(self) -> Any:
        spec = self.spec
        shown = spec.url
        kw = {"source_system": self.source_system, "source_component": self.source_component}
        if spec.kind == "serial":
            return self._open_serial(**kw)
        assert spec.host is not None and spec.port is not None
        try:
            socket.getaddrinfo(spec.host, spec.port, socket.AF_INET)
        except OSError:
            raise LinkError(f"{shown}: unknown host {spec.host!r}") from None
        try:
            if spec.kind == "tcp":
                return mavutil.mavlink_connection(spec.pymavlink_device, retries=1, **kw)
            conn = mavutil.mavlink_connection(spec.pymavlink_device, **kw)
            if spec.kind in ("udpin", "udpout"):  # room for a burst while the reader is busy
                with contextlib.suppress(OSError):
                    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            return conn
        except OSError as e:
            verb = "listen on" if spec.kind in ("udpin", "tcpin") else "connect to"
            raise LinkError(f"{shown}: cannot {verb} {spec.host}:{spec.port} ({_one_line(e)})") from None
        except Exception as e:
            raise LinkError(f"{shown}: cannot open ({_one_line(e)})") from None

    def _open_serial(self, **kw: Any) -> Any:
        dev = str(self.spec.device)
        if dev.startswith("/") and not os.path.exists(dev):
            raise LinkError(f"{dev}: no such serial device (is the autopilot plugged in?)")
        try:
            import serial  # noqa: F401  (pyserial; pymavlink imports it for serial ports)
        except ImportError:
            raise LinkError(f"{dev}: serial links need pyserial (pip install pyserial)") from None
        try:
            return mavutil.mavlink_connection(dev, baud=self.spec.baud, **kw)
        except Exception as e:
            raise LinkError(f"{dev}: cannot open serial device ({_one_line(e)})") from None

    def _close_conn(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(Exception):
                conn.close()

    def _open_recorders(self) -> None:
        path = None
        try:
            if self.record_tlog is not None:
                path = self.record_tlog
                self._tlog = open(path, "wb")  # closed in stop()
            if self.record_csv is not None:
                path = self.record_csv
                self._csv_file = open(path, "w", newline="", encoding="utf-8")
                self._csv = csv.writer(self._csv_file)
                self._csv.writerow(CSV_COLUMNS)
        except OSError as e:
            self._close_recorders()
            raise LinkError(f"{path}: cannot write the recording ({_one_line(e)})") from None

    def _close_recorders(self) -> None:
        for f in (self._tlog, self._csv_file):
            if f is not None:
                with contextlib.suppress(Exception):
                    f.flush()
                    f.close()
        self._tlog = self._csv_file = self._csv = None

    def _flush_recorders(self) -> None:
        for f in (self._tlog, self._csv_file):
            if f is not None:
                with contextlib.suppress(Exception):
                    f.flush()

    # --- public API -------------------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        """Queue ``msg`` for sending: the link's only way out. ReadOnlyError unless `check_outgoing`
        allows it."""
        check_outgoing(msg)
        self._outbox.append(msg)

    def request_parameters(self) -> None:
        """Ask the selected vehicle for its parameter list (PARAM_REQUEST_LIST; answers are read
        only: `parameters`). LinkError if no vehicle is selected yet."""
        with self._lock:
            v = self._systems.get(self._selected) if self._selected is not None else None
            if v is None or not v.is_vehicle:
                raise LinkError(f"{self.spec.url}: no vehicle yet to ask for parameters")
            target = (v.sysid, v.compid or 1)
        self.send(_mav().MAVLink_param_request_list_message(*target))

    def parameters(self) -> tuple[dict[str, float], int | None]:
        """The selected vehicle's parameters heard so far, and the count it announced."""
        with self._lock:
            v = self._systems.get(self._selected) if self._selected is not None else None
            return ({}, None) if v is None else (dict(v.params.values), v.params.count)

    def message_series(self, mtype: str, field_name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(arrival time s Unix, value) of ``mtype.field_name`` of the selected system, recent first kept."""
        with self._lock:
            v = self._systems.get(self._selected) if self._selected is not None else None
            return (np.empty(0), np.empty(0)) if v is None else v.recent.series(mtype, field_name)

    def message_fields(self, mtype: str) -> list[str]:
        """The numeric fields of the selected system's latest ``mtype`` message."""
        with self._lock:
            v = self._systems.get(self._selected) if self._selected is not None else None
            return [] if v is None else v.recent.fields(mtype)

    def select_system(self, sysid: int) -> None:
        """Follow another system id (one seen on this link); its streams are requested again."""
        sysid = int(sysid)
        with self._lock:
            if sysid not in self._systems:
                seen = ", ".join(str(s) for s in sorted(self._systems)) or "none"
                raise LinkError(f"{self.spec.url}: system {sysid} not seen on this link (seen: {seen})")
            self._wanted_sysid = sysid
            if self._selected != sysid:
                self._selected = sysid
                self._reset_requests(needed=self._systems[sysid].is_vehicle)

    def wait_for_vehicle(self, timeout: float = 10.0) -> bool:
        """Block until the link is "ok" (a vehicle heartbeat) or ``timeout`` s pass."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.state().link_state == "ok":
                return True
            time.sleep(0.02)
        return self.state().link_state == "ok"

    def state(self) -> VehicleState:
        """A consistent snapshot of the link and the selected vehicle (thread-safe)."""
        now = time.monotonic()
        with self._lock:
            v = self._systems.get(self._selected) if self._selected is not None else None
            seen = {s: r.label() for s, r in sorted(self._systems.items())}
            hb_age = None if v is None or v.hb_mono is None else now - v.hb_mono
            if hb_age is None:
                link_state = "waiting"
            elif hb_age > self.lost_after_s:
                link_state = "lost"
            else:
                link_state = "ok"
            rates: dict[str, float] = {}
            counts: dict[str, int] = {}
            if v is not None:
                span = max(0.5, min(RATE_WINDOW_S, now - v.first_mono))
                for name, dq in v.arrivals.items():
                    n = sum(1 for t in dq if now - t <= RATE_WINDOW_S)
                    rates[name] = n / span
                counts = dict(v.counts)
            last_age = None if v is None or not v.last_mono else now - v.last_mono
            return VehicleState(
                link_state=link_state,
                url=self.spec.url,
                stale=link_state == "lost",
                heartbeat_age_s=hb_age,
                last_message_age_s=last_age,
                system_id=None if v is None else v.sysid,
                component_id=None if v is None else v.compid,
                seen_systems=seen,
                message_rates_hz=rates,
                message_counts=counts,
                bad_packets=self._bad,
                unknown_packets=self._unknown,
                sent_counts=dict(self._sent),
                stream_requests=dict(self._req_status),
                armed=None if v is None else v.armed,
                flight_mode=None if v is None else v.mode,
                autopilot=None
                if v is None or v.autopilot is None
                else _enum_name("MAV_AUTOPILOT", v.autopilot, "MAV_AUTOPILOT_"),
                vehicle_type=None
                if v is None or v.mav_type is None
                else _enum_name("MAV_TYPE", v.mav_type, "MAV_TYPE_"),
                system_status=None
                if v is None or v.system_status is None
                else _enum_name("MAV_STATE", v.system_status, "MAV_STATE_"),
                battery_voltage_v=None if v is None else v.battery_v,
                battery_remaining_pct=None if v is None else v.battery_pct,
                gps_fix_type=None if v is None else v.gps_fix,
                gps_fix=None
                if v is None or v.gps_fix is None
                else _enum_name("GPS_FIX_TYPE", v.gps_fix, "GPS_FIX_TYPE_"),
                gps_satellites=None if v is None else v.gps_sats,
                position_enu=None if v is None else v.pos,
                velocity_enu=None if v is None else v.vel,
                position_source=None if v is None else v.pos_src,
                position_time_unix=None if v is None else v.pos_unix,
                position_time_vehicle=None if v is None else v.pos_vehicle,
                quat_enu_flu=None if v is None else v.quat,
                euler_enu=None if v is None else v.euler,
                attitude_time_unix=None if v is None else v.att_unix,
                attitude_time_vehicle=None if v is None else v.att_vehicle,
                global_position=None if v is None else v.global_pos,
                global_origin=None if v is None else v.origin,
                time_boot_s=None if v is None else v.boot_raw,
                vehicle_time_s=None if v is None or v.boot_raw is None else v.boot_raw + v.boot_offset,
                reboots=0 if v is None else v.reboots,
                last_error=self._last_error,
            )

    def pose_history(self, sysid: int | None = None) -> PoseHistory:
        """The pose samples kept for ``sysid`` (default: the selected system), as arrays."""
        with self._lock:
            sid = self._selected if sysid is None else sysid
            rows = list(self._systems[sid].history) if sid in self._systems else []
        if not rows:
            return PoseHistory(
                np.empty(0), np.empty(0), np.empty((0, 3)), np.empty((0, 4)), np.empty(0, dtype=bool)
            )
        a = np.array([r[:9] for r in rows], dtype=float)
        armed = np.array([bool(r[9]) for r in rows], dtype=bool)
        return PoseHistory(a[:, 0], a[:, 1], a[:, 2:5], a[:, 5:9], armed)

    # --- the I/O thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        next_hb = 0.0
        next_flush = time.monotonic() + FLUSH_PERIOD_S
        idle_readable = 0
        while not self._stop.is_set():
            now = time.monotonic()
            if self._broken:
                self._try_reopen(now)
            if now >= next_hb:
                next_hb = now + HEARTBEAT_PERIOD_S
                self._queue_heartbeat()
            self._service_requests(now)
            self._write_outbox()
            if now >= next_flush:
                next_flush = now + FLUSH_PERIOD_S
                self._flush_recorders()
            if self._conn is None or self._broken:
                self._stop.wait(0.05)
                continue
            readable = self._wait_readable(0.02)
            if self._conn is None or self._broken:
                continue
            got = self._drain()
            if readable and got == 0:
                idle_readable += 1
                if idle_readable > 3:
                    self._stop.wait(0.005)  # a socket that stays readable without data: don't spin
            else:
                idle_readable = 0
        self._write_outbox()

    def _wait_readable(self, timeout: float) -> bool:
        conn = self._conn
        fd = getattr(conn, "fd", None)
        if fd is None:
            self._stop.wait(timeout)
            return False
        try:
            r, _, _ = select.select([fd], [], [], timeout)
        except (OSError, ValueError):
            self._stop.wait(timeout)
            return False
        if r:
            self._check_stream_eof()
        return bool(r)

    def _check_stream_eof(self) -> None:
        """A TCP peer that hung up makes pymavlink print on every read: notice it here instead."""
        conn = self._conn
        if self.spec.kind not in ("tcp", "tcpin"):
            return
        sock = getattr(conn, "port", None)
        if sock is None:
            return
        try:
            data = sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as e:
            data = b""
            self._last_error = f"{self.spec.url}: {_one_line(e)}"
        if data:
            return
        if self.spec.kind == "tcpin":  # back to waiting for the next client
            with contextlib.suppress(Exception):
                sock.close()
            conn.port = None
            conn.fd = conn.listen.fileno()
        else:
            self._last_error = f"{self.spec.url}: connection closed by the peer"
            self._mark_broken()

    def _mark_broken(self) -> None:
        self._broken = True
        self._next_reopen = time.monotonic() + REOPEN_PERIOD_S
        self._close_conn()

    def _try_reopen(self, now: float) -> None:
        if now < self._next_reopen:
            return
        self._next_reopen = now + REOPEN_PERIOD_S
        try:
            self._conn = self._open()
        except LinkError as e:
            self._last_error = str(e)
            return
        self._broken = False
        self._last_error = None

    def _drain(self, max_messages: int = 5000, max_s: float = 0.1) -> int:
        """Read and handle what is waiting (bounded, so the timers keep running in a flood)."""
        conn = self._conn
        udp = self.spec.kind in ("udpin", "udpout")
        n = 0
        t_end = time.monotonic() + max_s
        while n < max_messages:
            try:
                if udp:
                    msgs = self._read_datagram(conn)
                elif self.spec.kind == "tcp":
                    msgs = self._read_tcp(conn)
                else:
                    msgs = [conn.recv_msg()]
            except Exception as e:  # a serial port unplugged, a socket error
                self._last_error = f"{self.spec.url}: read failed ({_one_line(e)})"
                if self.spec.kind in ("serial", "tcp"):
                    self._mark_broken()
                break
            if not msgs or msgs[0] is None:
                break
            for msg in msgs:
                n += 1
                try:
                    self._handle(msg)
                except Exception as e:  # a malformed message must not end the thread
                    self._bad += 1
                    self._last_error = f"{self.spec.url}: could not use a {msg.get_type()} ({_one_line(e)})"
            if n >= 64:
                if time.monotonic() > t_end:
                    break
                self._write_outbox()
        return n

    def _read_tcp(self, conn: Any) -> list[Any]:
        """What the TCP stream holds, parsed; a hang-up breaks the link (pymavlink would print
        "EOF on TCP socket" on every read instead) and it is reopened every few seconds."""
        sock = conn.port
        try:
            data = sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return []
        if not data:
            self._last_error = f"{self.spec.url}: connection closed by the peer"
            self._mark_broken()
            return []
        return conn.mav.parse_buffer(data) or []

    def _read_datagram(self, conn: Any) -> list[Any]:
        """One UDP datagram, parsed on its own: a MAVLink frame never spans two datagrams, so the
        rest of a truncated one is dropped (one bad packet) instead of swallowing the next frame."""
        data = conn.recv()  # pymavlink's recv, which also remembers the peer to answer
        if not data:
            return []
        mav = conn.mav
        if mav.buf_len() > 0 and hasattr(mav, "buf_index"):
            self._bad += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = _mav().HEADER_LEN_V1 + 2
            mav.have_prefix_error = False
        return mav.parse_buffer(data) or []

    # --- sending ----------------------------------------------------------------------------------
    def _queue_heartbeat(self) -> None:
        m = _mav()
        self.send(
            m.MAVLink_heartbeat_message(
                type=m.MAV_TYPE_GCS,
                autopilot=m.MAV_AUTOPILOT_INVALID,
                base_mode=0,
                custom_mode=0,
                system_status=m.MAV_STATE_ACTIVE,
                mavlink_version=3,
            )
        )

    def _write_outbox(self) -> None:
        conn = self._conn
        while self._outbox:
            msg = self._outbox.popleft()
            check_outgoing(msg)  # the same gate again, right before the bytes leave
            if conn is None or self._broken:
                continue
            try:
                conn.mav.send(msg)
            except Exception as e:
                self._last_error = f"{self.spec.url}: send failed ({_one_line(e)})"
                continue
            name = msg.get_type()
            if name in ("COMMAND_LONG", "COMMAND_INT"):
                name = f"{name}:{_enum_name('MAV_CMD', msg.command, 'MAV_CMD_')}"
            self._sent[name] += 1

    # --- stream requests --------------------------------------------------------------------------
    def _reset_requests(self, needed: bool) -> None:
        """(lock held) Forget request progress; ask again at the next service if ``needed``."""
        self._req_needed = needed and bool(self.rates)
        self._req_queue = []
        self._req_inflight = None
        self._req_status = {}
        self._req_target = None
        self._req_acked_once = False

    def _service_requests(self, now: float) -> None:
        with self._lock:
            v = self._systems.get(self._selected) if self._selected is not None else None
            if v is None or v.compid is None:
                return
            if self._req_needed:
                self._req_needed = False
                self._req_target = (v.sysid, v.compid)
                self._req_queue = list(self.rates)
                self._req_status = {name: "pending" for name in self.rates}
                self._req_inflight = None
                self._req_acked_once = False
            if self._req_target is None:
                return
            inflight = self._req_inflight
            if inflight is not None:
                name, sent, tries = inflight
                if now - sent < ACK_TIMEOUT_S:
                    return
                if tries < ACK_TRIES:
                    self._send_interval(name, tries)
                    self._req_inflight = (name, now, tries + 1)
                    return
                self._req_inflight = None
                if self._req_acked_once:
                    self._finish_request(name, "no ack")
                else:  # never acknowledged anything: an older vehicle, stop waiting for the rest
                    for rest in [name, *self._req_queue]:
                        self._finish_request(rest, "no ack")
                    self._req_queue = []
            if self._req_inflight is None and self._req_queue:
                name = self._req_queue.pop(0)
                self._send_interval(name, 0)
                self._req_inflight = (name, now, 1)
            elif self._req_inflight is None and not self._req_queue:
                self._send_fallbacks()

    def _send_interval(self, name: str, confirmation: int) -> None:
        m = _mav()
        assert self._req_target is not None
        sysid, compid = self._req_target
        msg_id = getattr(m, f"MAVLINK_MSG_ID_{name}")
        interval_us = 1e6 / self.rates[name]
        self.send(
            m.MAVLink_command_long_message(
                sysid,
                compid,
                _MAV_CMD_SET_MESSAGE_INTERVAL,
                min(confirmation, 255),
                float(msg_id),
                interval_us,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def _finish_request(self, name: str, result: str) -> None:
        """(lock held) Record how ``name`` was answered; refused ones fall back to REQUEST_DATA_STREAM."""
        if result == "accepted":
            self._req_status[name] = "accepted"
        else:
            self._req_status[name] = f"{result}: REQUEST_DATA_STREAM"

    def _send_fallbacks(self) -> None:
        """(lock held) Once every SET_MESSAGE_INTERVAL is answered: REQUEST_DATA_STREAM for the rest."""
        if self._req_target is None:
            return
        streams: dict[int, float] = {}
        for name, status in self._req_status.items():
            if status.endswith("REQUEST_DATA_STREAM") and name in _STREAM_OF:
                sid = _STREAM_OF[name]
                streams[sid] = max(streams.get(sid, 0.0), self.rates[name])
        m = _mav()
        sysid, compid = self._req_target
        for sid, hz in sorted(streams.items()):
            self.send(m.MAVLink_request_data_stream_message(sysid, compid, sid, max(1, round(hz)), 1))
        self._req_target = None  # done until the next reconnect / reboot / selection

    def _on_ack(self, v: _System, msg: Any) -> None:
        """(lock held) A COMMAND_ACK from the selected system."""
        if msg.command != _MAV_CMD_SET_MESSAGE_INTERVAL or self._req_inflight is None:
            return
        tgt = getattr(msg, "target_system", 0)
        if tgt not in (0, self.source_system):
            return
        m = _mav()
        result = msg.result
        if result == m.MAV_RESULT_IN_PROGRESS:
            return
        name = self._req_inflight[0]
        first_answer = not self._req_acked_once
        self._req_inflight = None
        self._req_acked_once = True
        if result == m.MAV_RESULT_ACCEPTED:
            self._finish_request(name, "accepted")
            return
        label = _enum_name("MAV_RESULT", result, "MAV_RESULT_").lower().replace("_", " ")
        self._finish_request(name, label)
        if result == m.MAV_RESULT_UNSUPPORTED and first_answer:  # the command itself is unknown
            for rest in self._req_queue:
                self._finish_request(rest, label)
            self._req_queue = []

    # --- receiving --------------------------------------------------------------------------------
    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self._bad += 1
            return
        if mtype.startswith("UNKNOWN_"):  # an id this dialect lacks: its CRC cannot be checked
            self._unknown += 1
            return
        t_unix = time.time()
        t_mono = time.monotonic()
        if self._tlog is not None:
            usec = int(t_unix * 1.0e6) & ~3  # the low two bits are the link number in a .tlog
            self._tlog.write(struct.pack(">Q", usec) + bytes(msg.get_msgbuf()))
        sysid = msg.get_srcSystem()
        with self._lock:
            v = self._systems.get(sysid)
            if v is None:
                v = self._systems[sysid] = _System(sysid=sysid, first_mono=t_mono)
            v.last_mono = t_mono
            v.counts[mtype] += 1
            dq = v.arrivals.get(mtype)
            if dq is None:
                dq = v.arrivals[mtype] = deque(maxlen=4096)
            dq.append(t_mono)
            while dq and t_mono - dq[0] > RATE_WINDOW_S:
                dq.popleft()
            v.recent.add(t_unix, msg)
            if mtype == "PARAM_VALUE":
                v.params.add(msg)
            handler = _HANDLERS.get(mtype)
            if handler is not None:
                handler(self, v, msg, t_unix, t_mono)

    def _on_heartbeat(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        m = _mav()
        if not _is_vehicle_heartbeat(msg):
            if v.mav_type is None or not v.is_vehicle:
                v.mav_type = msg.type
                v.autopilot = msg.autopilot
                v.is_gcs = msg.type == m.MAV_TYPE_GCS
            return
        compid = msg.get_srcComponent()
        if v.compid is not None and compid != v.compid and compid != m.MAV_COMP_ID_AUTOPILOT1:
            return  # a second vehicle-like component of the same system: follow the first
        first = v.hb_mono is None
        lost = v.hb_mono is not None and t_mono - v.hb_mono > self.lost_after_s
        v.compid = compid
        v.is_vehicle = True
        v.is_gcs = False
        v.hb_mono = t_mono
        v.mav_type = msg.type
        v.autopilot = msg.autopilot
        v.base_mode = msg.base_mode
        v.system_status = msg.system_status
        v.armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        v.mode = _mode_name(msg)
        if self._selected is None and (self._wanted_sysid is None or self._wanted_sysid == v.sysid):
            self._selected = v.sysid
            self._reset_requests(needed=True)
            if self._csv is not None:  # poses heard before this first heartbeat
                for row in v.history:
                    self._write_csv_row(row)
        elif self._selected == v.sysid and (first or lost):
            self._reset_requests(needed=True)  # back after a loss: the vehicle may have rebooted

    def _vehicle_time(self, v: _System, time_boot_ms: int) -> float:
        tb = float(time_boot_ms) * 1e-3
        v.boot_raw = tb
        if v.boot_last is not None and tb < v.boot_last - REBOOT_STEP_S:
            v.reboots += 1
            v.boot_offset += v.boot_last - tb
            v.boot_last = tb
            if v.sysid == self._selected:
                self._reset_requests(needed=True)  # a rebooted vehicle forgot its stream rates
        elif v.boot_last is None or tb > v.boot_last:
            v.boot_last = tb
        return tb + v.boot_offset

    def _record_pose(self, v: _System, t_unix: float, t_vehicle: float) -> None:
        pos = v.pos or _NAN3
        q = v.quat or _NAN4
        e = v.euler or _NAN3
        row = (t_unix, t_vehicle, *pos, *q, bool(v.armed), *e)
        v.history.append(row)
        if self._csv is not None and v.sysid == self._selected:
            self._write_csv_row(row)

    def _write_csv_row(self, row: tuple) -> None:
        """(lock held) One pose row: t_unix, t_vehicle, x y z, qw qx qy qz, roll pitch yaw."""
        self._csv.writerow([repr(float(a)) for a in (*row[:9], *row[10:13])])

    def _on_local_position(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        ned = (msg.x, msg.y, msg.z)
        vel = (msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(a) for a in (*ned, *vel)):
            return
        t_vehicle = self._vehicle_time(v, msg.time_boot_ms)
        v.has_lpn = True
        v.pos = tuple(float(a) for a in ned_to_enu(ned))  # type: ignore[assignment]
        v.vel = tuple(float(a) for a in ned_to_enu(vel))  # type: ignore[assignment]
        v.pos_src = "LOCAL_POSITION_NED"
        v.pos_unix, v.pos_vehicle = t_unix, t_vehicle
        self._record_pose(v, t_unix, t_vehicle)

    def _on_global_position(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        t_vehicle = self._vehicle_time(v, msg.time_boot_ms)
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if (msg.lat == 0 and msg.lon == 0) or abs(lat) > 90.0 or abs(lon) > 180.0:
            return  # no fix yet
        v.global_pos = (lat, lon, alt)
        if v.origin is None:
            v.origin = (lat, lon, alt)
        if v.has_lpn:
            return
        enu = global_to_local_enu(lat, lon, alt, *v.origin)
        v.pos = (float(enu[0]), float(enu[1]), float(enu[2]))
        vel = ned_to_enu((msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01))
        v.vel = (float(vel[0]), float(vel[1]), float(vel[2]))
        v.pos_src = "GLOBAL_POSITION_INT"
        v.pos_unix, v.pos_vehicle = t_unix, t_vehicle
        self._record_pose(v, t_unix, t_vehicle)

    def _on_attitude_quaternion(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        q = (msg.q1, msg.q2, msg.q3, msg.q4)
        if not all(math.isfinite(a) for a in q) or sum(a * a for a in q) < 1e-6:
            return
        t_vehicle = self._vehicle_time(v, msg.time_boot_ms)
        qe = quat_ned_frd_to_enu_flu(q)
        r, p, y = euler_zyx_from_quat(qe)
        v.has_attq = True
        v.quat = (float(qe[0]), float(qe[1]), float(qe[2]), float(qe[3]))
        v.euler = (float(r), float(p), float(y))
        v.att_unix, v.att_vehicle = t_unix, t_vehicle

    def _on_attitude(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        if not all(math.isfinite(a) for a in (msg.roll, msg.pitch, msg.yaw)):
            return
        t_vehicle = self._vehicle_time(v, msg.time_boot_ms)
        if v.has_attq:
            return  # the quaternion is the same attitude without the Euler singularity
        r, p, y = euler_ned_to_enu(msg.roll, msg.pitch, msg.yaw)
        qe = quat_from_euler_zyx(r, p, y)
        v.quat = (float(qe[0]), float(qe[1]), float(qe[2]), float(qe[3]))
        v.euler = (float(r), float(p), float(y))
        v.att_unix, v.att_vehicle = t_unix, t_vehicle

    def _on_sys_status(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        if v.battery_from_status:
            return
        v.battery_v = None if msg.voltage_battery in (_UINT16_MAX, 0) else msg.voltage_battery * 1e-3
        v.battery_pct = None if msg.battery_remaining < 0 else float(msg.battery_remaining)

    def _on_battery_status(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        if msg.id != 0:
            return
        cells = [c for c in msg.voltages if c not in (_UINT16_MAX, _UINT16_MAX - 1)]
        cells += [c for c in getattr(msg, "voltages_ext", ()) if c not in (0, _UINT16_MAX, _UINT16_MAX - 1)]
        v.battery_from_status = True
        v.battery_v = sum(cells) * 1e-3 if cells else None
        v.battery_pct = None if msg.battery_remaining < 0 else float(msg.battery_remaining)

    def _on_gps_raw(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        v.gps_fix = int(msg.fix_type)
        v.gps_sats = None if msg.satellites_visible == 255 else int(msg.satellites_visible)

    def _on_command_ack(self, v: _System, msg: Any, t_unix: float, t_mono: float) -> None:
        if v.sysid == self._selected:
            self._on_ack(v, msg)


_HANDLERS = {
    "HEARTBEAT": MavlinkLink._on_heartbeat,
    "LOCAL_POSITION_NED": MavlinkLink._on_local_position,
    "GLOBAL_POSITION_INT": MavlinkLink._on_global_position,
    "ATTITUDE_QUATERNION": MavlinkLink._on_attitude_quaternion,
    "ATTITUDE": MavlinkLink._on_attitude,
    "SYS_STATUS": MavlinkLink._on_sys_status,
    "BATTERY_STATUS": MavlinkLink._on_battery_status,
    "GPS_RAW_INT": MavlinkLink._on_gps_raw,
    "COMMAND_ACK": MavlinkLink._on_command_ack,
}
