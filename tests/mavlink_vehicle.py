"""A scripted MAVLink vehicle for the link tests, run as its own process (pymavlink only).

    python tests/mavlink_vehicle.py --url udpout:127.0.0.1:PORT [--sysid 1] [--ack accepted]
        [--rate 50] [--duration 30] [--boot-start 100] [--reboot-after S] [--north-offset M]
        [--capture FILE]

It sends HEARTBEAT (1 Hz; PX4 quadrotor in POSCTL, armed), and ATTITUDE followed by
LOCAL_POSITION_NED at ``--rate`` Hz, both computed by `trajectory` from the message's own
``time_boot_ms``, so a test can recompute every value it should have received. It answers
COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL with COMMAND_ACK ACCEPTED or UNSUPPORTED, or not at all
(``--ack none``), and with ``--capture`` writes one JSON line per message it receives. It exits by
itself after ``--duration`` seconds. ``--reboot-after S`` makes its boot clock jump back to 0.5 s
after S seconds, as a vehicle reboot does.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")


def trajectory(tb: float, north_offset: float = 0.0) -> dict[str, float]:
    """The vehicle's motion at boot time ``tb`` (s), in MAVLink's frames (NED m, m/s; rad)."""
    return {
        "x": 3.0 * math.sin(0.5 * tb) + north_offset,
        "y": 2.0 * math.cos(0.3 * tb),
        "z": -(2.0 + 0.5 * math.sin(0.7 * tb)),
        "vx": 1.5 * math.cos(0.5 * tb),
        "vy": -0.6 * math.sin(0.3 * tb),
        "vz": -0.35 * math.cos(0.7 * tb),
        "roll": 0.2 * math.sin(tb),
        "pitch": 0.1 * math.cos(0.8 * tb),
        "yaw": math.atan2(math.sin(0.5 * tb), math.cos(0.5 * tb)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--ack", choices=("accepted", "unsupported", "none"), default="accepted")
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--boot-start", type=float, default=100.0)
    ap.add_argument("--reboot-after", type=float, default=None)
    ap.add_argument("--north-offset", type=float, default=0.0)
    ap.add_argument("--capture", default=None)
    a = ap.parse_args(argv)

    from pymavlink import mavutil

    m = mavutil.mavlink
    conn = mavutil.mavlink_connection(a.url, source_system=a.sysid, source_component=1)
    capture = open(a.capture, "a", encoding="utf-8") if a.capture else None
    start = time.monotonic()
    boot_base, boot_t0 = a.boot_start, start
    rebooted = False
    next_hb = start
    next_pose = start
    period = 1.0 / a.rate
    custom_mode = 3 << 16  # PX4 main mode POSCTL
    base_mode = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_SAFETY_ARMED
    try:
        while True:
            now = time.monotonic()
            if now - start > a.duration:
                return 0
            if a.reboot_after is not None and not rebooted and now - start >= a.reboot_after:
                rebooted = True
                boot_base, boot_t0 = 0.5, now
            if now >= next_hb:
                next_hb += 1.0
                conn.mav.heartbeat_send(
                    m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, base_mode, custom_mode, m.MAV_STATE_ACTIVE
                )
            if now >= next_pose:
                next_pose += period
                if next_pose < now:
                    next_pose = now + period
                tb_ms = int((boot_base + (now - boot_t0)) * 1000.0)
                s = trajectory(tb_ms / 1000.0, a.north_offset)
                conn.mav.attitude_send(tb_ms, s["roll"], s["pitch"], s["yaw"], 0.0, 0.0, 0.0)
                conn.mav.local_position_ned_send(tb_ms, s["x"], s["y"], s["z"], s["vx"], s["vy"], s["vz"])
            while True:
                msg = conn.recv_msg()
                if msg is None:
                    break
                mtype = msg.get_type()
                if mtype == "BAD_DATA":
                    continue
                if capture is not None:
                    row = {"type": mtype, "src": msg.get_srcSystem()}
                    if mtype in ("COMMAND_LONG", "COMMAND_INT"):
                        row["command"] = int(msg.command)
                        row["param1"] = float(msg.param1)
                        row["param2"] = float(msg.param2)
                    elif mtype == "REQUEST_DATA_STREAM":
                        row["stream"] = int(msg.req_stream_id)
                        row["rate"] = int(msg.req_message_rate)
                    capture.write(json.dumps(row) + "\n")
                    capture.flush()
                if mtype == "COMMAND_LONG" and msg.target_system in (0, a.sysid) and a.ack != "none":
                    if msg.command == m.MAV_CMD_SET_MESSAGE_INTERVAL:
                        result = m.MAV_RESULT_ACCEPTED if a.ack == "accepted" else m.MAV_RESULT_UNSUPPORTED
                        conn.mav.command_ack_send(
                            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                        )
            time.sleep(min(0.002, max(0.0, min(next_pose, next_hb) - time.monotonic())))
    finally:
        if capture is not None:
            capture.close()
        conn.close()


if __name__ == "__main__":
    sys.exit(main())
