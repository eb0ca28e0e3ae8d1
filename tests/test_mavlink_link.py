"""The live link against a scripted vehicle in another process (tests/mavlink_vehicle.py).

Everything runs on 127.0.0.1 with ports picked free at run time; every vehicle process is killed
by its pid at the end of its test (and exits by itself after its --duration anyway). Expected
values are recomputed here from the vehicle's formula and independent rotation matrices, not
from stviz.mavlink.frames.
"""

from __future__ import annotations

import csv
import json
import math
import os
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from stviz.errors import UserError
from stviz.mavlink.link import (
    CSV_COLUMNS,
    DEFAULT_RATES_HZ,
    LinkError,
    MavlinkLink,
    ReadOnlyError,
    check_outgoing,
    parse_url,
)
from stviz.mavlink.logs import load_log
from stviz.mavlink.publisher import SimPublisher, publish_run
from tests.mavlink_vehicle import trajectory
from tests.rotations import TB, T, r_quat, r_zyx

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

VEHICLE = Path(__file__).resolve().parent / "mavlink_vehicle.py"
ALLOWED_COMMANDS = {511, 512}  # SET_MESSAGE_INTERVAL, REQUEST_MESSAGE

pytestmark = pytest.mark.timeout(120)


# --- helpers ------------------------------------------------------------------------------------
def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(pred: Callable[[], object], timeout: float, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


class Vehicles:
    """Starts scripted vehicles; kills each one (by its pid) when the test ends."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, port: int, *args: str) -> subprocess.Popen[bytes]:
        log = open(self.tmp / f"vehicle-{len(self.procs)}.log", "wb")
        env = dict(os.environ, MAVLINK20="1")
        p = subprocess.Popen(
            [sys.executable, str(VEHICLE), "--url", f"udpout:127.0.0.1:{port}", "--duration", "60", *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
        )
        log.close()
        self.procs.append(p)
        return p

    def kill(self, p: subprocess.Popen[bytes]) -> None:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)

    def close(self) -> None:
        for p in self.procs:
            self.kill(p)


@pytest.fixture
def vehicles(tmp_path: Path) -> Iterator[Vehicles]:
    v = Vehicles(tmp_path)
    try:
        yield v
    finally:
        v.close()


@pytest.fixture
def links() -> Iterator[list[MavlinkLink]]:
    made: list[MavlinkLink] = []
    try:
        yield made
    finally:
        for link in made:
            link.stop()


def open_link(links: list[MavlinkLink], port: int, **kw: object) -> MavlinkLink:
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", **kw)  # type: ignore[arg-type]
    links.append(link)
    return link.start()


def expected_enu(tb: float, north_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(position ENU, body FLU -> ENU rotation) the vehicle had at boot time tb."""
    s = trajectory(tb, north_offset)
    ned = np.array([s["x"], s["y"], s["z"]], dtype=np.float32).astype(float)  # sent as float32
    att = [float(np.float32(s[k])) for k in ("roll", "pitch", "yaw")]
    return T @ ned, T @ r_zyx(*att) @ TB


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]], dtype=float).reshape(-1, len(rows[0]))


def read_capture(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


# --- the known trajectory -----------------------------------------------------------------------
def test_csv_and_tlog_match_the_known_trajectory(tmp_path: Path, vehicles: Vehicles, links: list) -> None:
    port = free_udp_port()
    csv_path, tlog_path = tmp_path / "pose.csv", tmp_path / "flight.tlog"
    link = open_link(links, port, record_csv=csv_path, record_tlog=tlog_path)
    proc = vehicles.start(port, "--rate", "50")
    assert link.wait_for_vehicle(10.0), link.state()
    assert wait_until(lambda: link.state().message_counts.get("LOCAL_POSITION_NED", 0) >= 120, 10.0)
    st = link.state()
    vehicles.kill(proc)
    time.sleep(0.2)
    link.stop()

    # what the link says about the vehicle
    assert st.link_state == "ok" and not st.stale
    assert st.system_id == 1 and st.component_id == 1
    assert st.seen_systems == {1: "QUADROTOR (PX4)"}
    assert (st.autopilot, st.vehicle_type, st.flight_mode, st.armed) == ("PX4", "QUADROTOR", "POSCTL", True)
    assert st.position_source == "LOCAL_POSITION_NED"
    assert st.stream_requests == {name: "accepted" for name in DEFAULT_RATES_HZ}
    assert 25.0 < st.message_rates_hz["ATTITUDE"] < 75.0  # 50 Hz sent; a loaded machine jitters
    assert 25.0 < st.message_rates_hz["LOCAL_POSITION_NED"] < 75.0
    assert st.heartbeat_age_s is not None and st.heartbeat_age_s < 1.5
    assert st.reboots == 0 and st.bad_packets == 0
    pos_now, _ = expected_enu(st.position_time_vehicle)
    np.testing.assert_allclose(st.position_enu, pos_now, atol=1e-5)
    vel = trajectory(st.position_time_vehicle)
    np.testing.assert_allclose(st.velocity_enu, [vel["vy"], vel["vx"], -vel["vz"]], atol=1e-5)

    # the CSV, row by row, against the formula at each row's vehicle time
    header, rows = read_csv(csv_path)
    assert tuple(header) == CSV_COLUMNS
    n = st.message_counts["LOCAL_POSITION_NED"]
    assert len(rows) >= n >= 120
    col = {name: i for i, name in enumerate(header)}
    for r in rows:
        pos, rot = expected_enu(r[col["t_vehicle"]])
        np.testing.assert_allclose(r[[col["x"], col["y"], col["z"]]], pos, atol=1e-5)
        q = r[[col["qw"], col["qx"], col["qy"], col["qz"]]]
        np.testing.assert_allclose(r_quat(q), rot, atol=1e-5)
        roll = math.atan2(rot[2, 1], rot[2, 2])
        pitch = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
        yaw = math.atan2(rot[1, 0], rot[0, 0])
        np.testing.assert_allclose(r[[col["roll"], col["pitch"], col["yaw"]]], [roll, pitch, yaw], atol=1e-5)
    assert np.all(np.diff(rows[:, col["t_unix"]]) >= 0)
    assert abs(rows[-1, col["t_unix"]] - time.time()) < 30.0

    # the tlog reloads with the project's own reader and other MAVLink tools' reader
    log = load_log(tlog_path)
    assert log.position_source == "LOCAL_POSITION_NED"
    assert len(log.t_pos) == len(rows)
    np.testing.assert_allclose(log.pos_enu, rows[:, [col["x"], col["y"], col["z"]]], atol=1e-6)
    raw = mavutil.mavlink_connection(str(tlog_path))
    count = 0
    while raw.recv_match(type="LOCAL_POSITION_NED") is not None:
        count += 1
    raw.close()
    assert count == len(rows)


# --- link loss --------------------------------------------------------------------------------
def test_link_lost_on_time_and_recovers(vehicles: Vehicles, links: list) -> None:
    port = free_udp_port()
    lost_after = 1.5
    link = open_link(links, port, lost_after_s=lost_after)
    proc = vehicles.start(port)
    assert link.wait_for_vehicle(10.0)
    assert wait_until(lambda: link.state().stream_requests.get("BATTERY_STATUS") == "accepted", 5.0)
    vehicles.kill(proc)
    t_kill = time.monotonic()
    assert wait_until(lambda: link.state().link_state == "lost", lost_after + 2.0, step=0.01)
    elapsed = time.monotonic() - t_kill
    # the last heartbeat came at most 1 s (its period) before the kill: lost after 0.5 .. 1.5 s
    assert lost_after - 1.0 - 0.3 <= elapsed <= lost_after + 1.0, elapsed
    st = link.state()
    assert st.stale and st.heartbeat_age_s > lost_after
    assert st.position_enu is not None  # the last pose is kept, marked stale
    last_pos_time = st.position_time_unix
    time.sleep(0.3)
    assert link.state().position_time_unix == last_pos_time
    assert link.state().message_rates_hz.get("ATTITUDE", 0.0) < 50.0  # decays with no messages

    vehicles.start(port)
    assert wait_until(lambda: link.state().link_state == "ok", 10.0)
    st = link.state()
    assert not st.stale
    assert wait_until(lambda: link.state().position_time_unix > last_pos_time, 5.0)
    # the streams are asked for again after the loss
    assert wait_until(
        lambda: link.state().sent_counts.get("COMMAND_LONG:SET_MESSAGE_INTERVAL", 0) >= 14, 10.0
    )


# --- garbage on the port -------------------------------------------------------------------------
def test_garbage_and_truncated_frames_do_not_wedge_the_reader(vehicles: Vehicles, links: list) -> None:
    port = free_udp_port()
    link = open_link(links, port)
    vehicles.start(port)
    assert link.wait_for_vehicle(10.0)

    rng = random.Random(20261212)
    enc = mavutil.mavlink.MAVLink(None, srcSystem=77, srcComponent=1)
    frames = [
        enc.heartbeat_encode(2, 12, 0, 0, 4, 3).pack(enc),
        enc.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(enc),
        enc.local_position_ned_encode(1, 1, 2, 3, 0, 0, 0).pack(enc),
    ]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for i in range(10_000):
            kind = i % 4
            if kind == 0:
                data = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300)))
            elif kind == 1:  # a plausible start byte and then noise
                data = bytes([rng.choice((0xFD, 0xFE))]) + bytes(
                    rng.getrandbits(8) for _ in range(rng.randint(0, 60))
                )
            elif kind == 2:  # a real frame cut short
                f = rng.choice(frames)
                data = f[: rng.randint(1, len(f) - 1)]
            else:  # a real frame with one byte flipped (bad CRC)
                f = bytearray(rng.choice(frames))
                f[rng.randrange(1, len(f))] ^= 0xFF
                data = bytes(f)
            tx.sendto(data, ("127.0.0.1", port))
            if i % 100 == 99:
                time.sleep(0.01)  # a flood, but one the receive buffer can hold
    t_done = time.time()
    assert wait_until(lambda: link.state().position_time_unix > t_done + 0.5, 10.0)
    st = link.state()
    assert link.running
    # every datagram is parsed on its own: each garbage one is at least one bad packet, whatever the timing
    assert st.bad_packets >= 5000, st.bad_packets
    assert st.link_state == "ok" and st.system_id == 1
    assert st.seen_systems.get(1) == "QUADROTOR (PX4)"
    pos, _ = expected_enu(st.position_time_vehicle)
    np.testing.assert_allclose(st.position_enu, pos, atol=1e-5)


# --- reboot ---------------------------------------------------------------------------------------
def test_vehicle_reboot_is_counted_and_time_continues(
    tmp_path: Path, vehicles: Vehicles, links: list
) -> None:
    port = free_udp_port()
    csv_path = tmp_path / "pose.csv"
    link = open_link(links, port, record_csv=csv_path)
    vehicles.start(port, "--reboot-after", "1.5")
    assert link.wait_for_vehicle(10.0)
    assert wait_until(lambda: link.state().reboots == 1, 10.0)
    time.sleep(0.5)
    st = link.state()
    assert link.running and st.link_state == "ok" and st.last_error is None
    assert st.reboots == 1
    assert st.time_boot_s is not None and st.time_boot_s < 5.0  # the new boot clock
    assert st.vehicle_time_s > 100.0  # stitched: continues from before the reboot
    offset = st.vehicle_time_s - st.time_boot_s  # vehicle time = boot time + offset since the reboot
    pos, _ = expected_enu(st.position_time_vehicle - offset)
    np.testing.assert_allclose(st.position_enu, pos, atol=1e-5)
    # a rebooted vehicle forgot its stream rates: they are asked for again
    assert wait_until(
        lambda: link.state().sent_counts.get("COMMAND_LONG:SET_MESSAGE_INTERVAL", 0) >= 14, 10.0
    )
    link.stop()
    _, rows = read_csv(csv_path)
    t_vehicle = rows[:, CSV_COLUMNS.index("t_vehicle")]
    assert np.all(np.diff(t_vehicle) > -1e-6)  # monotone across the reboot
    assert t_vehicle[-1] > 101.5


# --- several systems ------------------------------------------------------------------------------
def test_two_systems_listed_one_selected_and_switching(vehicles: Vehicles, links: list) -> None:
    port = free_udp_port()
    link = open_link(links, port)
    vehicles.start(port, "--sysid", "1")
    assert link.wait_for_vehicle(10.0)
    vehicles.start(port, "--sysid", "2", "--north-offset", "100")
    assert wait_until(lambda: set(link.state().seen_systems) == {1, 2}, 10.0)
    st = link.state()
    assert st.system_id == 1  # the first vehicle heard
    assert st.seen_systems == {1: "QUADROTOR (PX4)", 2: "QUADROTOR (PX4)"}
    assert st.position_enu[1] < 50.0  # system 1's north

    link.select_system(2)
    assert wait_until(lambda: link.state().system_id == 2, 2.0)
    assert wait_until(lambda: link.state().position_enu[1] > 50.0, 2.0)
    st = link.state()
    pos, _ = expected_enu(st.position_time_vehicle, north_offset=100.0)
    np.testing.assert_allclose(st.position_enu, pos, atol=1e-4)
    assert st.link_state == "ok"
    assert wait_until(lambda: link.state().stream_requests.get("BATTERY_STATUS") == "accepted", 10.0)

    with pytest.raises(LinkError) as err:
        link.select_system(9)
    assert "\n" not in str(err.value) and "9" in str(err.value)

    # asking for a system up front: it is followed even if another is heard first
    port2 = free_udp_port()
    link2 = open_link(links, port2, system_id=2)
    vehicles.start(port2, "--sysid", "1")
    time.sleep(1.0)
    assert link2.state().link_state == "waiting" and link2.state().system_id is None
    vehicles.start(port2, "--sysid", "2", "--north-offset", "100")
    assert wait_until(lambda: link2.state().system_id == 2, 10.0)


# --- read-only ------------------------------------------------------------------------------------
@pytest.mark.parametrize("ack", ["accepted", "unsupported", "none"])
def test_only_heartbeats_and_rate_requests_are_sent(
    tmp_path: Path, vehicles: Vehicles, links: list, ack: str
) -> None:
    port = free_udp_port()
    capture = tmp_path / "capture.jsonl"
    link = open_link(links, port)
    proc = vehicles.start(port, "--ack", ack, "--capture", str(capture))
    assert link.wait_for_vehicle(10.0)
    done = (
        (
            lambda: (
                all(v == "accepted" for v in link.state().stream_requests.values())
                and link.state().stream_requests
            )
        )
        if ack == "accepted"
        else (lambda: link.state().sent_counts.get("REQUEST_DATA_STREAM", 0) >= 4)
    )
    assert wait_until(done, 10.0), link.state().stream_requests
    time.sleep(1.2)  # at least one more heartbeat
    st = link.state()
    link.stop()
    vehicles.kill(proc)

    got = [r for r in read_capture(capture) if r["src"] == 255]
    assert got, "the vehicle captured nothing from the link"
    types = {r["type"] for r in got}
    assert types <= {"HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "REQUEST_DATA_STREAM"}, types
    assert "HEARTBEAT" in types
    commands = [r for r in got if r["type"] in ("COMMAND_LONG", "COMMAND_INT")]
    assert commands and all(r["command"] in ALLOWED_COMMANDS for r in commands)
    asked = {int(r["param1"]) for r in commands if r["command"] == 511}
    ids = {getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_RATES_HZ}
    streams = {r["stream"] for r in got if r["type"] == "REQUEST_DATA_STREAM"}
    if ack == "accepted":
        assert asked == ids
        for r in commands:  # interval = 1e6 / the requested rate
            name = mavutil.mavlink.mavlink_map[int(r["param1"])].msgname
            assert r["param2"] == pytest.approx(1e6 / DEFAULT_RATES_HZ[name])
        assert not streams
        assert set(st.stream_requests.values()) == {"accepted"}
    elif ack == "unsupported":  # the first answer says the command is unknown: no more of it
        assert asked == {mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE}
        assert streams == {2, 6, 10, 12}
        assert set(st.stream_requests.values()) == {"unsupported: REQUEST_DATA_STREAM"}
    else:  # never acknowledged: three tries of the first, then the old way for all
        assert asked == {mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE}
        assert len(commands) == 3
        assert streams == {2, 6, 10, 12}
        assert set(st.stream_requests.values()) == {"no ack: REQUEST_DATA_STREAM"}
    assert set(st.sent_counts) <= {
        "HEARTBEAT",
        "REQUEST_DATA_STREAM",
        "COMMAND_LONG:SET_MESSAGE_INTERVAL",
        "COMMAND_LONG:REQUEST_MESSAGE",
    }


def test_the_send_gate_refuses_everything_that_could_change_the_vehicle() -> None:
    m = mavutil.mavlink
    link = MavlinkLink("udpin:127.0.0.1:9")  # never started: the gate needs no connection
    refused = [
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0),
        m.MAVLink_command_int_message(1, 1, 0, m.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0, 0, 0, 10),
        m.MAVLink_set_mode_message(1, 1, 0),
        m.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", 20.0, 9),
        m.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        m.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0),
        m.MAVLink_mission_count_message(1, 1, 1),
    ]
    for msg in refused:
        with pytest.raises(ReadOnlyError):
            link.send(msg)
        with pytest.raises(ReadOnlyError):
            check_outgoing(msg)
    allowed = [
        m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        m.MAVLink_request_data_stream_message(1, 1, 10, 20, 1),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 20000, 0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0),
    ]
    for msg in allowed:
        check_outgoing(msg)
        link.send(msg)
    with pytest.raises(ReadOnlyError):
        link.send(b"\xfd\x09raw bytes")
    with pytest.raises(ReadOnlyError, match="COMPONENT_ARM_DISARM"):
        check_outgoing(refused[0])


# --- bad input --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("url", "words"),
    [
        ("foo:127.0.0.1:14550", "unknown scheme"),
        ("http://127.0.0.1:14550", "unknown scheme"),
        ("udpin:127.0.0.1:99999", "out of range"),
        ("udpin:127.0.0.1:port", "not a number"),
        ("udpout::14550", "missing host"),
        ("tcp:127.0.0.1", "expected tcp:HOST:PORT"),
        ("udpout:0.0.0.0:14550", "destination"),
        ("flight.tlog", "flight log"),
        ("/dev/ttyUSB0,fast", "baud"),
        ("just words", "not a connection string"),
    ],
)
def test_bad_urls_are_one_line_naming_the_url(url: str, words: str) -> None:
    with pytest.raises(LinkError) as err:
        MavlinkLink(url)
    text = str(err.value)
    assert isinstance(err.value, UserError)
    assert "\n" not in text and url in text and words in text, text


def test_url_forms() -> None:
    assert parse_url(None).pymavlink_device == "udpin:127.0.0.1:14550"
    assert parse_url("").kind == "udpin"
    assert parse_url("udp:0.0.0.0:14550").kind == "udpin"
    assert parse_url("udpin://127.0.0.1:14540").port == 14540
    assert (parse_url("udpout:127.0.0.1:14550").kind, parse_url("tcpin:0.0.0.0:5760").kind) == (
        "udpout",
        "tcpin",
    )
    assert parse_url("tcp:127.0.0.1:5760").pymavlink_device == "tcp:127.0.0.1:5760"
    acm = parse_url("/dev/ttyACM0")
    assert (acm.kind, acm.device, acm.baud) == ("serial", "/dev/ttyACM0", 57600)
    assert parse_url("/dev/ttyUSB0", baud=115200).baud == 115200
    assert parse_url("/dev/ttyUSB0,921600").baud == 921600
    assert parse_url("COM3").device == "COM3"
    assert (parse_url("COM3:115200").kind, parse_url("COM3:115200").baud) == ("serial", 115200)
    assert parse_url("127.0.0.1:14550").kind == "udpin"  # MAVProxy's bare HOST:PORT
    assert parse_url("serial:///dev/ttyUSB1:115200").device == "/dev/ttyUSB1"


def test_devices_and_ports_that_cannot_be_opened(links: list) -> None:
    dev = "/dev/ttyUSB_stviz_missing_9"
    with pytest.raises(LinkError) as err:
        MavlinkLink(dev, baud=115200).start()
    assert dev in str(err.value) and "\n" not in str(err.value)

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        url = f"udpin:127.0.0.1:{port}"
        with pytest.raises(LinkError) as err:
            MavlinkLink(url).start()
        assert url in str(err.value) and "\n" not in str(err.value)

    closed = free_udp_port()  # nothing listens on this TCP port either (picked a moment ago)
    url = f"tcp:127.0.0.1:{closed}"
    t0 = time.monotonic()
    with pytest.raises(LinkError) as err:
        MavlinkLink(url).start()
    assert url in str(err.value) and time.monotonic() - t0 < 5.0

    with pytest.raises(LinkError) as err:
        MavlinkLink(
            f"udpin:127.0.0.1:{free_udp_port()}", record_csv="/nonexistent-dir-stviz/pose.csv"
        ).start()
    assert "/nonexistent-dir-stviz/pose.csv" in str(err.value)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_tcp_both_ways_and_reconnect(links: list) -> None:
    def fly(url: str) -> tuple[SimPublisher, threading.Event, threading.Thread]:
        pub = SimPublisher(url)
        stop = threading.Event()
        th = threading.Thread(
            target=publish_run, args=("paper-sim",), kwargs={"publisher": pub, "stop": stop}
        )
        th.start()
        return pub, stop, th

    def land(pub: SimPublisher, stop: threading.Event, th: threading.Thread) -> None:
        stop.set()
        th.join(timeout=10)
        pub.close()

    # the vehicle listens, the link connects; the vehicle goes away and comes back
    port = free_tcp_port()
    flight = fly(f"tcpin:127.0.0.1:{port}")
    try:
        link = MavlinkLink(f"tcp:127.0.0.1:{port}", lost_after_s=1.0)
        links.append(link)
        link.start()
        assert link.wait_for_vehicle(10.0)
        assert wait_until(lambda: link.state().stream_requests.get("BATTERY_STATUS") == "accepted", 5.0)
    finally:
        land(*flight)
    assert wait_until(lambda: link.state().link_state == "lost", 5.0)
    assert "closed by the peer" in (link.state().last_error or "") or "cannot connect" in (
        link.state().last_error or ""
    )
    flight = fly(f"tcpin:127.0.0.1:{port}")
    try:
        assert wait_until(lambda: link.state().link_state == "ok", 10.0)  # reconnected by itself
        assert link.state().last_error is None
    finally:
        land(*flight)
    link.stop()

    # the link listens, the vehicle connects
    port = free_tcp_port()
    link = MavlinkLink(f"tcpin:127.0.0.1:{port}")
    links.append(link)
    link.start()
    flight = fly(f"tcp:127.0.0.1:{port}")
    try:
        assert link.wait_for_vehicle(10.0)
        assert wait_until(lambda: link.state().stream_requests.get("BATTERY_STATUS") == "accepted", 5.0)
    finally:
        land(*flight)


def test_start_stop_is_clean_and_idempotent(links: list) -> None:
    port = free_udp_port()
    link = open_link(links, port)
    assert link.running and link.state().link_state == "waiting"
    link.stop()
    link.stop()
    assert not link.running
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # the port is free again
