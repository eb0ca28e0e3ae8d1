"""Read flight logs into the scene's frames: MAVLink .tlog, ArduPilot DataFlash .bin, PX4 .ulg.

``load_log(path)`` returns a `FlightLog`: positions (ENU, m) and attitude (FLU -> ENU unit
quaternions, w x y z) on their own time axes (s since the first message), with per-type message
counts. ``summarize(path)`` gives a JSON-ready summary. Every problem with the file itself is a
`LogError`, one line naming the file; a truncated file yields what is readable.

Sources, in order of preference
-------------------------------
``.tlog``  position LOCAL_POSITION_NED, else GLOBAL_POSITION_INT made local around the first
           fix (AMSL altitude relative to that fix); attitude ATTITUDE_QUATERNION, else ATTITUDE.
           Only messages from one vehicle are used: the system id that sent the first position
           message (attitude from that system too when it sent any).
``.bin``   position XKF1 (PN/PE/PD, the lowest EKF core logged), else NKF1, else POS (lat/lon
           made local around the first fix); attitude ATT (Roll/Pitch/Yaw, degrees).
``.ulg``   position vehicle_local_position x/y/z (NED), else vehicle_global_position; attitude
           vehicle_attitude q (FRD -> NED). Needs the optional pyulog.

Time
----
A .tlog stores the ground station's wall clock (8 bytes before every packet; pymavlink puts it
in ``msg._timestamp``), which is the log time used here. The vehicle's ``time_boot_ms`` is not
the time axis: it restarts on a reboot and is not even monotone between message streams (in
``vtol-sitl.tlog`` it steps back 1.2 s once). It is used only when the wall clock carries no
information (every stamp equal), and then with each backward step stitched. Every time axis is
made monotone the same way: a step back continues from the previous value.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.errors import UserError
from stviz.mavlink.frames import (
    euler_ned_to_enu,
    global_to_local_enu,
    ned_to_enu,
    quat_from_euler_zyx,
    quat_ned_frd_to_enu_flu,
)

# pymavlink picks MAVLink 1 or 2 when it is first imported: ask for 2 before that happens.
os.environ.setdefault("MAVLINK20", "1")

try:
    from pymavlink import mavutil
except ImportError:  # pragma: no cover - pymavlink is installed wherever this feature is used
    mavutil = None

__all__ = ["KINDS", "FlightLog", "LogError", "load_log", "monotone_time", "summarize", "summary_of"]

KINDS = {".tlog": "tlog", ".bin": "bin", ".ulg": "ulg"}
"""File extension (lower case) -> FlightLog.kind."""

_PLAUSIBLE_EPOCH_S = 1.0e9  # 2001-09-09: a smaller "wall clock" is a boot time, not a date


class LogError(UserError):
    """A flight log that cannot be read; the message is one line and names the file."""


@dataclass
class FlightLog:
    """A flight log in the scene's frames (ENU world, FLU body), SI units."""

    path: Path
    kind: str  # "tlog" | "bin" | "ulg"
    t_pos: NDArray[np.float64]  # (N,) s since the log's first message
    pos_enu: NDArray[np.float64]  # (N, 3) m
    t_att: NDArray[np.float64]  # (M,) s since the log's first message
    quat_enu: NDArray[np.float64]  # (M, 4) unit quaternions (w, x, y, z), body FLU -> world ENU
    message_counts: dict[str, int]
    duration_s: float
    start_time: float | None  # epoch s of the first message, None when the log has no date
    position_source: str = ""  # the message the positions came from, e.g. "LOCAL_POSITION_NED"
    attitude_source: str = ""  # the message the attitude came from, e.g. "ATTITUDE"
    notes: list[str] = field(default_factory=list)  # e.g. "truncated: ..." (one line each)
    firmware: str = ""  # e.g. "ArduCopter V4.6.2 (1ebd4d99)", "PX4 v1.6.0", when the log says it
    t_pos_vehicle: NDArray[np.float64] | None = None  # (N,) the vehicle's own clock (boot s) per position
    t_armed: float | None = None  # log time (s) the vehicle armed, when the log says it
    parameters: dict[str, float] = field(default_factory=dict)  # PARAM_VALUE / PARM / ULog parameters
    series: dict[str, Series] = field(default_factory=dict)  # every numeric field (load_log(fields=True))


@dataclass
class Series:
    """One message type's numeric fields over log time: ``t`` (n,) s and ``fields`` name -> (n,)."""

    t: NDArray[np.float64]
    fields: dict[str, NDArray[np.float64]]


# --- helpers ------------------------------------------------------------------------------------
def monotone_time(t: Any) -> NDArray[np.float64]:
    """Make a time series non-decreasing by stitching every backward step (a reboot, a clock set).

    After a step back, time continues from the previous value with the new increments:
    [0, 1, 2, 0.5, 1.5] -> [0, 1, 2, 2, 3].
    """
    a = np.asarray(t, dtype=float).ravel()
    if a.size < 2:
        return a.copy()
    d = np.diff(a)
    back = np.where(d < 0.0, -d, 0.0)
    return a + np.concatenate([[0.0], np.cumsum(back)])


def _one_line(e: BaseException) -> str:
    text = str(e).strip()
    line = text.splitlines()[0] if text else type(e).__name__
    return line[:200]


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Hide the parsers' own prints ("Skipped N bad bytes", pyulog warnings): errors are ours.

    This swaps sys.stdout/sys.stderr process-wide for the duration of a parse.
    """
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        yield


@contextlib.contextmanager
def _env(name: str, value: str) -> Iterator[None]:
    """Set an environment variable for the duration of the block, then restore it."""
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


def _finite_rows(*arrays: NDArray[np.float64]) -> NDArray[np.bool_]:
    ok = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        a2 = a.reshape(len(a), -1)
        ok &= np.all(np.isfinite(a2), axis=1)
    return ok


def _quats_from_rows(q: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """NED/FRD quaternion rows -> ENU/FLU unit quaternions, dropping non-finite or zero rows."""
    ok = _finite_rows(q)
    if len(q):
        ok &= np.linalg.norm(np.where(np.isfinite(q), q, 0.0), axis=1) > 1e-6
    if not ok.any():
        return np.empty((0, 4)), ok
    return quat_ned_frd_to_enu_flu(q[ok]), ok


def _euler_rows(rpy_rad: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    ok = _finite_rows(rpy_rad)
    if not ok.any():
        return np.empty((0, 4)), ok
    r, p, y = euler_ned_to_enu(rpy_rad[ok, 0], rpy_rad[ok, 1], rpy_rad[ok, 2])
    return np.atleast_2d(quat_from_euler_zyx(r, p, y)), ok


def _local_from_global(latlonalt: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(lat deg, lon deg, alt m) rows -> ENU around the first valid fix; drops (0, 0) and non-finite."""
    ok = _finite_rows(latlonalt)
    if len(latlonalt):
        ok &= ~((latlonalt[:, 0] == 0.0) & (latlonalt[:, 1] == 0.0))
        ok &= (np.abs(latlonalt[:, 0]) <= 90.0) & (np.abs(latlonalt[:, 1]) <= 180.0)
    if not ok.any():
        return np.empty((0, 3)), ok
    g = latlonalt[ok]
    lat0, lon0, alt0 = g[0]
    return np.atleast_2d(global_to_local_enu(g[:, 0], g[:, 1], g[:, 2], lat0, lon0, alt0)), ok


def _empty_att() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.empty(0), np.empty((0, 4))


class _SeriesCollector:
    """Every numeric field of every message, by type, for the inspector (``fields=True``)."""

    def __init__(self) -> None:
        self.rows: dict[str, tuple[list[str], list[int], list[tuple]]] = {}

    def add(self, mtype: str, index: int, msg: Any, names: Any) -> None:
        entry = self.rows.get(mtype)
        if entry is None:
            keep = [f for f in names if _is_number(getattr(msg, f, None))]
            entry = self.rows[mtype] = (keep, [], [])
        keep, idx, vals = entry
        if keep:
            idx.append(index)
            vals.append(tuple(getattr(msg, f, math.nan) for f in keep))

    def build(self, t_all: NDArray[np.float64]) -> dict[str, Series]:
        out: dict[str, Series] = {}
        for mtype, (keep, idx, vals) in self.rows.items():
            if not keep or not idx:
                continue
            cols = list(zip(*vals, strict=True))
            fields = {}
            for f, col in zip(keep, cols, strict=True):
                with contextlib.suppress(TypeError, ValueError):
                    fields[f] = np.asarray(col, dtype=float)
            out[mtype] = Series(t_all[np.asarray(idx, dtype=int)], fields)
        return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# --- .tlog --------------------------------------------------------------------------------------
def _open_tlog(fname: str) -> Any:
    # mavlink_connection() would *execute* a path containing "/bin/" (its child-process mode), so
    # such a path goes straight to the reader mavlink_connection picks for a log file.
    if "/bin/" in fname:
        return mavutil.mavmmaplog(fname)
    return mavutil.mavlink_connection(fname)


#: position sources of a telemetry log, best first
TLOG_POSITION_CHAIN = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_RAW_INT")
#: attitude sources of a telemetry log, best first
TLOG_ATTITUDE_CHAIN = ("ATTITUDE_QUATERNION", "ATTITUDE")
_AUTOPILOTS = {3: "ArduPilot", 12: "PX4"}


def version_text(word: int) -> str:
    """MAVLink's / ULog's packed version (0xMMmmppTT) as "1.6.0" (with "-dev", "-rc" ... unless a release)."""
    w = int(word)
    text = f"{(w >> 24) & 0xFF}.{(w >> 16) & 0xFF}.{(w >> 8) & 0xFF}"
    kind = w & 0xFF
    if kind == 255:
        return text
    return text + {0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc"}.get(kind & 0xC0, "")


def _read_tlog(path: Path, shown: str, keep_fields: bool = False) -> FlightLog:
    if mavutil is None:  # pragma: no cover
        raise LogError(f"{shown}: reading .tlog needs pymavlink (pip install pymavlink)")
    fname = os.fspath(path.absolute())
    try:
        conn = _open_tlog(fname)
    except Exception:
        # the indexed (mmap) reader trips over some garbage; the streaming reader does not
        try:
            conn = mavutil.mavlogfile(fname)
        except Exception as e:
            raise LogError(f"{shown}: not a readable MAVLink telemetry log ({_one_line(e)})") from None

    counts: Counter[str] = Counter()
    wall: list[float] = []  # wall-clock stamp of every decoded message
    boot: list[float] = []  # time_boot_ms (s) carried forward, NaN before the first one
    lpn: list[tuple] = []  # (message index, sysid, x, y, z, boot s)
    gpi: list[tuple] = []  # (index, sysid, lat, lon, alt, boot s)
    gps: list[tuple] = []  # GPS_RAW_INT with a 3-D fix: (index, sysid, lat, lon, alt, boot s)
    beats: list[tuple[int, int, bool]] = []  # vehicle HEARTBEATs: (index, sysid, armed)
    params: dict[str, float] = {}
    banner = version = ""
    collector = _SeriesCollector() if keep_fields else None
    attq: list[tuple[int, int, float, float, float, float]] = []
    att: list[tuple[int, int, float, float, float]] = []
    known = 0
    notes: list[str] = []
    last_boot = math.nan
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            counts[mtype] += 1
            if not mtype.startswith("UNKNOWN_"):
                known += 1
            i = len(wall)
            ts = getattr(msg, "_timestamp", None)
            wall.append(float(ts) if ts is not None else math.nan)
            tb = getattr(msg, "time_boot_ms", None)
            if tb is not None:
                last_boot = float(tb) * 1e-3
            boot.append(last_boot)
            try:
                if collector is not None:
                    collector.add(mtype, i, msg, msg.get_fieldnames())
                if mtype == "LOCAL_POSITION_NED":
                    lpn.append((i, msg.get_srcSystem(), msg.x, msg.y, msg.z, msg.time_boot_ms * 1e-3))
                elif mtype == "GLOBAL_POSITION_INT":
                    gpi.append(
                        (
                            i,
                            msg.get_srcSystem(),
                            msg.lat * 1e-7,
                            msg.lon * 1e-7,
                            msg.alt * 1e-3,
                            msg.time_boot_ms * 1e-3,
                        )
                    )
                elif mtype == "GPS_RAW_INT" and msg.fix_type >= 3:
                    gps.append(
                        (
                            i,
                            msg.get_srcSystem(),
                            msg.lat * 1e-7,
                            msg.lon * 1e-7,
                            msg.alt * 1e-3,
                            msg.time_usec * 1e-6,
                        )
                    )
                elif mtype == "HEARTBEAT" and msg.type not in (6, 18, 26, 27):  # not a GCS, tracker, gimbal
                    beats.append((i, msg.get_srcSystem(), bool(msg.base_mode & 128)))
                    if not version and msg.autopilot in _AUTOPILOTS:
                        version = _AUTOPILOTS[msg.autopilot]
                elif mtype == "PARAM_VALUE":
                    params[str(msg.param_id)] = float(msg.param_value)
                elif mtype == "STATUSTEXT" and not banner and _BANNER.match(str(msg.text)):
                    banner = str(msg.text)
                elif mtype == "AUTOPILOT_VERSION" and msg.flight_sw_version and " " not in version:
                    version = f"{version or 'autopilot'} {version_text(msg.flight_sw_version)}"
                elif mtype == "ATTITUDE_QUATERNION":
                    attq.append((i, msg.get_srcSystem(), msg.q1, msg.q2, msg.q3, msg.q4))
                elif mtype == "ATTITUDE":
                    att.append((i, msg.get_srcSystem(), msg.roll, msg.pitch, msg.yaw))
            except (AttributeError, TypeError):  # a message of another dialect under the same name
                pass
    except Exception as e:  # a parser failure part-way: keep what was read
        notes.append(f"stopped reading after {len(wall)} messages ({_one_line(e)})")
    finally:
        with contextlib.suppress(Exception):
            conn.close()

    if known == 0:
        raise LogError(f"{shown}: no MAVLink messages could be read (not a telemetry log, or corrupt)")

    wall_a = np.asarray(wall, dtype=float)
    start_time: float | None = None
    if np.isfinite(wall_a).all() and (len(wall_a) == 1 or np.ptp(wall_a) > 0.0):
        t_all = monotone_time(wall_a)
        if wall_a[0] >= _PLAUSIBLE_EPOCH_S:
            start_time = float(wall_a[0])
    else:
        # no usable wall clock: vehicle boot time, carried back to the start, stitched at reboots
        boot_a = np.asarray(boot, dtype=float)
        finite = np.isfinite(boot_a)
        if finite.any():
            boot_a[~finite] = boot_a[finite][0]
            t_all = monotone_time(boot_a)
        else:
            t_all = np.zeros(len(wall_a))
        notes.append("no wall-clock timestamps: time from time_boot_ms")
    t_all = t_all - t_all[0]
    duration = float(t_all[-1])

    def select(rows: list[tuple], sysid: int | None) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
        """Rows (index, sysid, values...) of one system -> (log time, values, that sysid)."""
        sid = rows[0][1] if sysid is None or all(r[1] != sysid for r in rows) else sysid
        sel = [r for r in rows if r[1] == sid]
        idx = np.array([r[0] for r in sel], dtype=int)
        vals = np.array([r[2:] for r in sel], dtype=float)
        return t_all[idx], vals, sid

    t_pos, pos, t_veh, sysid, pos_src = np.empty(0), np.empty((0, 3)), np.empty(0), None, ""
    for name, rows in zip(TLOG_POSITION_CHAIN, (lpn, gpi, gps), strict=True):
        if not rows:
            continue
        t_pos, vals, sysid = select(rows, None)
        if name == "LOCAL_POSITION_NED":
            ok = _finite_rows(vals[:, :3])
            pos = np.atleast_2d(ned_to_enu(vals[ok, :3])).reshape(-1, 3)
        else:
            pos, ok = _local_from_global(vals[:, :3])
        t_pos, t_veh = t_pos[ok], vals[ok, 3]
        if len(t_pos):
            pos_src = name
            break
    if not pos_src:
        raise LogError(
            f"{shown}: no position messages ({', '.join(TLOG_POSITION_CHAIN)}) "
            f"among {sum(counts.values())} readable messages"
        )
    armed = [r[0] for r in beats if r[2] and r[1] == sysid]

    if attq:
        t_att, q, _ = select(attq, sysid)
        quat, ok = _quats_from_rows(q)
        t_att, att_src = t_att[ok], "ATTITUDE_QUATERNION"
    elif att:
        t_att, rpy, _ = select(att, sysid)
        quat, ok = _euler_rows(rpy)
        t_att, att_src = t_att[ok], "ATTITUDE"
    else:
        (t_att, quat), att_src = _empty_att(), ""

    return FlightLog(
        path=path,
        kind="tlog",
        t_pos=t_pos,
        pos_enu=pos,
        t_att=t_att,
        quat_enu=quat,
        message_counts=dict(counts),
        duration_s=duration,
        start_time=start_time,
        position_source=pos_src,
        attitude_source=att_src,
        notes=notes,
        firmware=banner or (version if " " in version else ""),
        t_pos_vehicle=t_veh,
        t_armed=float(t_all[armed[0]]) if armed else None,
        parameters=params,
        series=collector.build(t_all) if collector is not None else {},
    )


# --- DataFlash .bin -----------------------------------------------------------------------------
#: position sources of a DataFlash log, best first: (message, how its fields are read)
BIN_POSITION_CHAIN = (("XKF1", "ned"), ("NKF1", "ned"), ("EKF1", "ned"), ("POS", "global"), ("GPS", "gps"))
#: attitude sources of a DataFlash log, best first (Roll/Pitch/Yaw, degrees)
BIN_ATTITUDE_CHAIN = ("ATT", "AHR2")
_BIN_WANTED = {name for name, _ in BIN_POSITION_CHAIN} | set(BIN_ATTITUDE_CHAIN)
_BANNER = re.compile(r"^(APM:\w+|Ardu\w+|Blimp|AntennaTracker|PX4)\s+V?\d+\.\d+")


def _bin_row(mtype: str, m: Any, names: Any, cur: int) -> tuple | None:
    """(time index, core, a, b, c, boot s) of a position or attitude message; None if unusable."""
    boot = float(m.TimeUS) * 1e-6 if "TimeUS" in names else float(getattr(m, "TimeMS", math.nan)) * 1e-3
    if mtype in ("XKF1", "NKF1", "EKF1"):
        core = int(getattr(m, "C", 0)) if "C" in names else 0
        return (cur, core, m.PN, m.PE, m.PD, boot)
    if mtype == "GPS":
        if int(getattr(m, "Status", 0)) < 3:  # no 3-D fix
            return None
        return (cur, int(getattr(m, "I", 0)) if "I" in names else 0, m.Lat, m.Lng, m.Alt, boot)
    if mtype == "POS":
        return (cur, 0, m.Lat, m.Lng, m.Alt, boot)
    return (cur, 0, m.Roll, m.Pitch, m.Yaw, boot)  # ATT, AHR2


def _read_bin(path: Path, shown: str, keep_fields: bool = False) -> FlightLog:
    if mavutil is None:  # pragma: no cover
        raise LogError(f"{shown}: reading .bin needs pymavlink (pip install pymavlink)")
    fname = os.fspath(path.absolute())
    counts: Counter[str] = Counter()
    times: list[float] = []  # _timestamp of messages that carry a time field
    cur = -1  # index in `times` of the latest time seen
    rows: dict[str, list[tuple]] = {name: [] for name in _BIN_WANTED}
    params: dict[str, float] = {}
    firmware = ""
    armed_at = -1
    collector = _SeriesCollector() if keep_fields else None
    notes: list[str] = []
    with _quiet():
        try:
            # pymavlink's compiled DataFlash indexer prints every bad byte to the C-level stderr,
            # out of reach of _quiet(); its pure-Python indexer (as fast here) prints through sys.
            with _env("PYMAVLINK_FAST_INDEX", "0"):
                conn = mavutil.mavlink_connection(fname)
        except Exception as e:
            raise LogError(f"{shown}: not a readable DataFlash log ({_one_line(e)})") from None
        try:
            while True:
                m = conn.recv_msg()
                if m is None:
                    break
                mtype = m.get_type()
                counts[mtype] += 1
                names = getattr(m, "_fieldnames", ())
                if "TimeUS" in names or "TimeMS" in names:
                    times.append(float(m._timestamp))
                    cur = len(times) - 1
                try:
                    if mtype == "PARM":
                        params[str(m.Name)] = float(m.Value)
                    elif mtype == "VER" and getattr(m, "FWS", ""):
                        firmware = str(m.FWS)
                    elif mtype == "MSG" and not firmware and _BANNER.match(str(m.Message)):
                        firmware = str(m.Message)
                    elif cur < 0:  # nothing timed yet
                        continue
                    elif collector is not None:
                        collector.add(mtype, cur, m, names)
                    if mtype in rows:
                        row = _bin_row(mtype, m, names, cur)
                        if row is not None:
                            rows[mtype].append(row)
                    elif armed_at < 0 and (
                        (mtype == "EV" and int(m.Id) == 10) or (mtype == "ARM" and int(m.ArmState) == 1)
                    ):
                        armed_at = cur
                except (AttributeError, TypeError, ValueError):  # an older layout without the field
                    pass
        except Exception as e:
            notes.append(f"stopped reading after {sum(counts.values())} messages ({_one_line(e)})")
        finally:
            with contextlib.suppress(Exception):
                conn.close()

    data_msgs = sum(n for k, n in counts.items() if k not in ("FMT", "FMTU", "UNIT", "MULT"))
    if data_msgs == 0 or not times:
        raise LogError(f"{shown}: no DataFlash messages could be read (not a .bin log, or corrupt)")
    raw = np.asarray(times, dtype=float)
    t_all = monotone_time(raw)
    t0 = t_all[0]
    start_time = float(raw[0]) if raw[0] >= _PLAUSIBLE_EPOCH_S else None
    duration = float(t_all[-1] - t0)

    def to_log_time(index: NDArray[np.float64]) -> NDArray[np.float64]:
        return t_all[index.astype(int)] - t0

    pos_src = ""
    t_pos, pos, t_veh = np.empty(0), np.empty((0, 3)), np.empty(0)
    for name, how in BIN_POSITION_CHAIN:
        r = rows[name]
        if not r:
            continue
        a = np.array(r, dtype=float)
        a = a[a[:, 1] == a[:, 1].min()]  # one EKF core (or GPS): the lowest logged
        if how == "ned":
            ok = _finite_rows(a[:, 2:5])
            pos = np.atleast_2d(ned_to_enu(a[ok, 2:5])).reshape(-1, 3)
        else:
            pos, ok = _local_from_global(a[:, 2:5])
        t_pos, t_veh = to_log_time(a[ok, 0]), a[ok, 5]
        if len(t_pos):
            pos_src = name
            break
    if not pos_src:
        chain = ", ".join(n for n, _ in BIN_POSITION_CHAIN)
        raise LogError(f"{shown}: no position messages ({chain}) among {sum(counts.values())} messages")

    t_att, quat = _empty_att()
    att_src = ""
    for name in BIN_ATTITUDE_CHAIN:
        if rows[name]:
            a = np.array(rows[name], dtype=float)
            quat, ok = _euler_rows(np.radians(a[:, 2:5]))
            t_att = to_log_time(a[ok, 0])
            if len(t_att):
                att_src = name
                break

    return FlightLog(
        path=path,
        kind="bin",
        t_pos=t_pos,
        pos_enu=pos,
        t_att=t_att,
        quat_enu=quat,
        message_counts=dict(counts),
        duration_s=duration,
        start_time=start_time,
        position_source=pos_src,
        attitude_source=att_src,
        notes=notes,
        firmware=firmware,
        t_pos_vehicle=t_veh,
        t_armed=float(t_all[armed_at] - t0) if armed_at >= 0 else None,
        parameters=params,
        series=collector.build(t_all - t0) if collector is not None else {},
    )


# --- PX4 .ulg -----------------------------------------------------------------------------------
#: position topics of a ULog, best first: (topic, fields, how they are read)
ULG_POSITION_CHAIN = (
    ("vehicle_local_position", ("x", "y", "z"), "ned"),
    ("vehicle_global_position", ("lat", "lon", "alt"), "global"),
    ("vehicle_gps_position", ("lat", "lon", "alt"), "gps"),  # int 1e-7 deg, mm (PX4 < 1.14)
    ("sensor_gps", ("latitude_deg", "longitude_deg", "altitude_msl_m"), "global"),  # PX4 >= 1.14
)
#: attitude topics of a ULog, best first: (topic, fields); control_state is PX4 1.5's estimator output
ULG_ATTITUDE_CHAIN = (
    ("vehicle_attitude", ("q[0]", "q[1]", "q[2]", "q[3]")),
    ("control_state", ("q[0]", "q[1]", "q[2]", "q[3]")),
    ("vehicle_attitude", ("roll", "pitch", "yaw")),  # PX4 before quaternions (< 1.5)
)


class _ParserLoop(RuntimeError):
    """A parser read the same bytes over and over (not one of the errors it catches itself)."""


class _GuardedFile(io.BytesIO):
    """The file's bytes, for a parser that may loop on damage: reading many times the file's
    length raises `_ParserLoop` (pyulog 1.3 seeks back forever on some truncated definitions)."""

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self._budget = 16 * len(data) + (1 << 20)

    def read(self, n: int | None = -1) -> bytes:
        out = super().read(n)
        self._budget -= max(len(out), 1)
        if self._budget < 0:
            raise _ParserLoop("read past its budget")
        return out


def _read_ulg(path: Path, shown: str, keep_fields: bool = False) -> FlightLog:
    try:
        from pyulog import ULog
    except ImportError:
        raise LogError(f"{shown}: reading .ulg needs the optional pyulog (pip install pyulog)") from None
    try:
        with _quiet():
            ulog = ULog(_GuardedFile(path.read_bytes()))
    except _ParserLoop:
        raise LogError(
            f"{shown}: not a readable PX4 ULog (damaged: the parser went round in circles)"
        ) from None
    except Exception as e:
        raise LogError(f"{shown}: not a readable PX4 ULog ({_one_line(e)})") from None

    counts: Counter[str] = Counter()
    for d in ulog.data_list:
        counts[d.name] += len(d.data["timestamp"])
    if not counts:
        raise LogError(f"{shown}: no logged topics in this ULog (only a header, or corrupt)")
    t0_us = int(ulog.start_timestamp)
    duration = max(0.0, (int(ulog.last_timestamp) - t0_us) * 1e-6)
    notes = ["file corruption detected: read what was readable"] if ulog.file_corruption else []

    def topic(name: str, fields: tuple[str, ...] = ()) -> dict[str, NDArray[Any]] | None:
        for d in ulog.data_list:
            if d.name == name and d.multi_id == 0 and all(f in d.data for f in fields):
                return d.data
        return None

    def log_time(d: dict[str, NDArray[Any]]) -> NDArray[np.float64]:
        return (d["timestamp"].astype(np.int64) - t0_us) * 1e-6

    pos_src = ""
    t_pos, pos, t_veh = np.empty(0), np.empty((0, 3)), np.empty(0)
    for name, fields, how in ULG_POSITION_CHAIN:
        d = topic(name, fields)
        if d is None:
            continue
        v = np.column_stack([d[f] for f in fields]).astype(float)
        if how == "ned":
            ok = _finite_rows(v)
            pos = np.atleast_2d(ned_to_enu(v[ok])).reshape(-1, 3)
        else:
            if how == "gps":
                v = v * (1e-7, 1e-7, 1e-3)
            if "fix_type" in d:
                v[d["fix_type"] < 3] = np.nan
            pos, ok = _local_from_global(v)
        if ok.any():
            t_pos, t_veh, pos_src = log_time(d)[ok], d["timestamp"][ok] * 1e-6, name
            break
    if not pos_src:
        chain = ", ".join(n for n, _, _ in ULG_POSITION_CHAIN)
        raise LogError(f"{shown}: no position messages ({chain}) among {sum(counts.values())} logged samples")

    t_att, quat = _empty_att()
    att_src = ""
    for name, fields in ULG_ATTITUDE_CHAIN:
        d = topic(name, fields)
        if d is None:
            continue
        v = np.column_stack([d[f] for f in fields]).astype(float)
        quat, ok = _quats_from_rows(v) if len(fields) == 4 else _euler_rows(v)
        if ok.any():
            t_att, att_src = log_time(d)[ok], name
            break

    start_time: float | None = None
    for gps_name in ("vehicle_gps_position", "sensor_gps"):
        g = topic(gps_name, ("time_utc_usec",))
        if g is None:
            continue
        good = np.flatnonzero(g["time_utc_usec"] > 0)
        if len(good):
            k = good[0]
            offset_us = int(g["time_utc_usec"][k]) - int(g["timestamp"][k])
            start_time = (t0_us + offset_us) * 1e-6
            break

    t_armed = None
    for name, field_name, value in (("vehicle_status", "arming_state", 2), ("actuator_armed", "armed", 1)):
        d = topic(name, (field_name,))
        if d is not None:
            hit = np.flatnonzero(d[field_name] == value)
            if len(hit):
                t_armed = float(log_time(d)[hit[0]])
                break

    info = ulog.msg_info_dict
    firmware = ""
    if info.get("ver_sw_release"):
        firmware = f"{info.get('sys_name', 'PX4')} v{version_text(int(info['ver_sw_release']))}"
    elif info.get("ver_sw"):
        firmware = f"{info.get('sys_name', 'PX4')} {str(info['ver_sw'])[:8]}"
    series: dict[str, Series] = {}
    if keep_fields:
        for d in ulog.data_list:
            key = d.name if d.multi_id == 0 else f"{d.name}[{d.multi_id}]"
            fields = {
                k: np.asarray(v, dtype=float)
                for k, v in d.data.items()
                if k != "timestamp" and v.dtype.kind in "iufb"
            }
            series[key] = Series(log_time(d.data), fields)

    return FlightLog(
        path=path,
        kind="ulg",
        t_pos=t_pos,
        pos_enu=pos,
        t_att=t_att,
        quat_enu=quat,
        message_counts=dict(counts),
        duration_s=duration,
        start_time=start_time,
        position_source=pos_src,
        attitude_source=att_src,
        notes=notes,
        firmware=firmware,
        t_pos_vehicle=np.asarray(t_veh, dtype=float),
        t_armed=t_armed,
        parameters={str(k): float(v) for k, v in ulog.initial_parameters.items()},
        series=series,
    )


# --- public -------------------------------------------------------------------------------------
def load_log(path: str | os.PathLike[str], fields: bool = False) -> FlightLog:
    """Read a .tlog, DataFlash .bin or PX4 .ulg flight log; LogError (one line) if it cannot.

    ``fields``: also keep every numeric field of every message type (`FlightLog.series`, for the
    inspector); it makes reading a DataFlash or telemetry log about twice as slow.
    """
    shown = os.fspath(path)
    p = Path(shown)
    kind = KINDS.get(p.suffix.lower())
    if kind is None:
        ext = p.suffix or "(none)"
        raise LogError(f"{shown}: unknown log type {ext!r} (expected .tlog, .bin or .ulg)")
    if not p.exists():
        raise LogError(f"{shown}: no such file")
    if not p.is_file():
        raise LogError(f"{shown}: not a regular file")
    try:
        with p.open("rb") as f:
            empty = f.read(1) == b""
    except OSError as e:
        raise LogError(f"{shown}: cannot read ({e.strerror or _one_line(e)})") from None
    if empty:
        raise LogError(f"{shown}: empty file")
    reader = {"tlog": _read_tlog, "bin": _read_bin, "ulg": _read_ulg}[kind]
    try:
        return reader(p, shown, fields)
    except LogError:
        raise
    except (MemoryError, KeyboardInterrupt):
        raise
    except Exception as e:  # anything else a malformed file provokes stays one line
        raise LogError(f"{shown}: cannot read this {kind} log ({_one_line(e)})") from None


def summary_of(log: FlightLog) -> dict[str, Any]:
    """The JSON-ready summary (see `summarize`) of an already loaded log."""
    dur = log.duration_s
    counts = {k: int(log.message_counts[k]) for k in sorted(log.message_counts)}
    rates = {k: (n / dur if dur > 0 else None) for k, n in counts.items()}
    return {
        "file": os.fspath(log.path),
        "kind": log.kind,
        "duration_s": float(dur),
        "start_time": log.start_time,
        "message_counts": counts,
        "rates_hz": rates,
        "position_enu_range": {
            "min": [float(v) for v in log.pos_enu.min(axis=0)],
            "max": [float(v) for v in log.pos_enu.max(axis=0)],
        },
        "pose_samples": len(log.t_pos),
        "attitude_samples": len(log.t_att),
        "position_source": log.position_source,
        "attitude_source": log.attitude_source,
        "firmware": log.firmware or None,
        "armed_at_s": log.t_armed,
        "parameter_count": len(log.parameters),
        "notes": list(log.notes),
    }


def summarize(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a log and summarise it, JSON-ready:

    {"file", "kind", "duration_s", "start_time", "message_counts": {type: n},
     "rates_hz": {type: n / duration_s}, "position_enu_range": {"min": [x, y, z], "max": [...]},
     "pose_samples": N, "attitude_samples": M, "position_source", "attitude_source",
     "firmware" (None when the log does not say), "armed_at_s" (log time, or None),
     "parameter_count", "notes"}.
    """
    return summary_of(load_log(path))
