"""Snapshots of a MAVLink link: `VehicleState`, `PoseHistory`, and what is kept per system.

Split out of `stviz.mavlink.link`, which re-exports every name here.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.mavlink.gate import _enum_name, _mav, mavutil
from stviz.mavlink.inspect import MessageLog, ParameterTable

__all__ = ["HISTORY_LEN", "PoseHistory", "VehicleState"]

HISTORY_LEN = 36000  # pose samples kept per system (30 min at 20 Hz)

# --- snapshots ------------------------------------------------------------------------------------
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class VehicleState:
    """A snapshot of the link and of the selected vehicle. SI units; None = not known yet.

    Times ``*_time_unix`` are this computer's clock (s since 1970) when the message arrived;
    ``*_time_vehicle`` the vehicle's stitched boot time (s). Ages are computed at snapshot time.
    """

    link_state: str  # "waiting" (no vehicle heartbeat yet), "ok", "lost"
    url: str
    stale: bool  # the link is lost: the pose below is the last one received
    heartbeat_age_s: float | None
    last_message_age_s: float | None
    system_id: int | None
    component_id: int | None
    seen_systems: dict[int, str]
    message_rates_hz: dict[str, float]
    message_counts: dict[str, int]
    bad_packets: int
    unknown_packets: int
    sent_counts: dict[str, int]
    stream_requests: dict[str, str]
    armed: bool | None
    flight_mode: str | None
    autopilot: str | None
    vehicle_type: str | None
    system_status: str | None
    battery_voltage_v: float | None
    battery_remaining_pct: float | None
    gps_fix_type: int | None
    gps_fix: str | None
    gps_satellites: int | None
    position_enu: Vec3 | None
    velocity_enu: Vec3 | None
    position_source: str | None
    position_time_unix: float | None
    position_time_vehicle: float | None
    quat_enu_flu: Quat | None
    euler_enu: Vec3 | None  # roll, pitch, yaw (rad), ZYX in ENU / FLU
    attitude_time_unix: float | None
    attitude_time_vehicle: float | None
    global_position: Vec3 | None  # lat deg, lon deg, alt m AMSL (GLOBAL_POSITION_INT)
    global_origin: Vec3 | None  # the first fix that GLOBAL_POSITION_INT positions are local to
    time_boot_s: float | None  # the vehicle's time since boot, as last reported
    vehicle_time_s: float | None  # the same, stitched across reboots
    reboots: int
    last_error: str | None = None


@dataclass(frozen=True)
class PoseHistory:
    """Pose samples of one system (one per position message), oldest first."""

    t_unix: NDArray[np.float64]  # (n,)
    t_vehicle: NDArray[np.float64]  # (n,)
    pos_enu: NDArray[np.float64]  # (n, 3)
    quat_enu_flu: NDArray[np.float64]  # (n, 4), NaN before the first attitude message
    armed: NDArray[np.bool_]  # (n,)

    def __len__(self) -> int:
        return len(self.t_unix)


_NAN4 = (math.nan, math.nan, math.nan, math.nan)
_NAN3 = (math.nan, math.nan, math.nan)


@dataclass
class _System:
    """Everything heard from one system id (mutated only by the I/O thread, under the lock)."""

    sysid: int
    first_mono: float
    last_mono: float = 0.0
    compid: int | None = None  # component of its vehicle heartbeat
    hb_mono: float | None = None  # last vehicle heartbeat
    is_vehicle: bool = False
    is_gcs: bool = False
    mav_type: int | None = None
    autopilot: int | None = None
    base_mode: int = 0
    system_status: int | None = None
    armed: bool | None = None
    mode: str | None = None
    counts: Counter[str] = field(default_factory=Counter)
    arrivals: dict[str, deque[float]] = field(default_factory=dict)
    battery_v: float | None = None
    battery_pct: float | None = None
    battery_from_status: bool = False
    gps_fix: int | None = None
    gps_sats: int | None = None
    pos: Vec3 | None = None
    vel: Vec3 | None = None
    pos_src: str | None = None
    pos_unix: float | None = None
    pos_vehicle: float | None = None
    has_lpn: bool = False
    quat: Quat | None = None
    euler: Vec3 | None = None
    att_unix: float | None = None
    att_vehicle: float | None = None
    has_attq: bool = False
    global_pos: Vec3 | None = None
    origin: Vec3 | None = None
    boot_last: float | None = None  # latest time_boot (s), the reference for reboot detection
    boot_raw: float | None = None  # last reported time_boot (s)
    boot_offset: float = 0.0
    reboots: int = 0
    was_lost: bool = False
    history: deque[tuple] = field(default_factory=lambda: deque(maxlen=HISTORY_LEN))
    recent: MessageLog = field(default_factory=MessageLog)  # for the inspector
    params: ParameterTable = field(default_factory=ParameterTable)

    def label(self) -> str:
        if self.mav_type is None:
            return "no heartbeat"
        kind = _enum_name("MAV_TYPE", self.mav_type, "MAV_TYPE_")
        if self.is_gcs or not self.is_vehicle:
            return kind
        return f"{kind} ({_enum_name('MAV_AUTOPILOT', self.autopilot or 0, 'MAV_AUTOPILOT_')})"


def _is_vehicle_heartbeat(msg: Any) -> bool:
    """Not a ground station, gimbal, ADS-B receiver, companion computer or invalid autopilot."""
    m = _mav()
    if msg.get_srcComponent() == m.MAV_COMP_ID_GIMBAL:
        return False
    not_vehicle = {
        m.MAV_TYPE_GCS,
        m.MAV_TYPE_GIMBAL,
        m.MAV_TYPE_ADSB,
        m.MAV_TYPE_ONBOARD_CONTROLLER,
        getattr(m, "MAV_TYPE_CAMERA", -1),
        getattr(m, "MAV_TYPE_ANTENNA_TRACKER", -1),
    }
    return msg.type not in not_vehicle and msg.autopilot != m.MAV_AUTOPILOT_INVALID


def _mode_name(msg: Any) -> str:
    """Human flight-mode name: pymavlink's PX4 / ArduPilot mapping, else the base-mode flags."""
    m = _mav()
    name = mavutil.mode_string_v10(msg)
    if msg.autopilot in (m.MAV_AUTOPILOT_PX4, m.MAV_AUTOPILOT_ARDUPILOTMEGA) or not name.startswith("Mode("):
        return name
    flags = msg.base_mode
    for flag, label in (
        (m.MAV_MODE_FLAG_AUTO_ENABLED, "AUTO"),
        (m.MAV_MODE_FLAG_GUIDED_ENABLED, "GUIDED"),
        (m.MAV_MODE_FLAG_STABILIZE_ENABLED, "STABILIZE"),
        (m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, "MANUAL"),
        (m.MAV_MODE_FLAG_TEST_ENABLED, "TEST"),
    ):
        if flags & flag:
            return label
    return name


def _one_line(e: BaseException) -> str:
    text = (getattr(e, "strerror", None) or str(e) or type(e).__name__).strip()
    return text.splitlines()[0][:200] if text else type(e).__name__
