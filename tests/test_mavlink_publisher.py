"""The simulated vehicle on MAVLink, read by independent peers: MAVSDK (its C++ core, through the
``mavsdk`` 4.x Python binding) and plain pymavlink; and the tracking anchor on a link recording.

All traffic stays on 127.0.0.1 (ports picked free at run time). Expected values are computed here
from the simulation's state with rotation matrices and a flat-earth formula written out in this
file, not with stviz.mavlink.frames.
"""

from __future__ import annotations

import asyncio
import math
import os
import socket
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from stviz.analysis import axis_metrics, settle_band
from stviz.mavlink.link import MavlinkLink
from stviz.mavlink.publisher import PARAM_NAME, SimPublisher, publish_run
from stviz.mavlink.tracking import (
    ReferenceAnchor,
    anchor_at,
    anchored_reference,
    arming_anchor,
    reference_positions,
    tracking_errors,
    tracking_metrics,
)
from stviz.presets import load_preset
from stviz.sim import RUNNING, Simulation
from tests.rotations import TB, T, r_quat
from tests.test_mavlink_link import free_udp_port, wait_until

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

HOME = (46.5197, 6.5660, 372.0)  # lat, lon, alt AMSL: not the publisher's default, to see it used
R_EARTH = 6378137.0


def ned_euler_deg(x: np.ndarray) -> np.ndarray:
    """ZYX (roll, pitch, yaw) degrees of the FRD body in NED, for the simulation state x."""
    r = T @ r_quat(x[6:10]) @ TB
    roll = math.atan2(r[2, 1], r[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, r[2, 0])))
    yaw = math.atan2(r[1, 0], r[0, 0])
    return np.degrees([roll, pitch, yaw])


def local_enu(lat: float, lon: float, alt: float) -> np.ndarray:
    """Flat-earth ENU (m) around HOME."""
    lat0, lon0, alt0 = HOME
    east = math.radians(lon - lon0) * R_EARTH * math.cos(math.radians(lat0))
    north = math.radians(lat - lat0) * R_EARTH
    return np.array([east, north, alt - alt0])


def yaw_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


class Flight:
    """publish_run in a thread, recording every published state by its time in ms."""

    def __init__(self, pub: SimPublisher, preset: str = "paper-sim", realtime: bool = True) -> None:
        self.pub = pub
        self.states: dict[int, np.ndarray] = {}
        self.stop = threading.Event()
        self.result = None
        sim0 = Simulation(load_preset(preset), record=False)
        self.states[0] = sim0.x.copy()

        def run() -> None:
            self.result = publish_run(
                preset, None, realtime=realtime, publisher=pub, stop=self.stop, on_step=self._record
            )

        self.thread = threading.Thread(target=run, daemon=True)

    def _record(self, t: float, x: np.ndarray) -> None:
        self.states[int(round(t * 1000.0))] = x.copy()

    def __enter__(self) -> Flight:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=10)


# --- MAVSDK ---------------------------------------------------------------------------------------
@pytest.mark.timeout(120)
def test_mavsdk_connects_and_reads_position_and_attitude() -> None:
    import mavsdk  # in the test extra: a missing package fails here rather than skipping
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    logs: list[tuple[str, str]] = []

    def on_log(level, message, file, line) -> bool:
        logs.append((level.name, message))
        return True  # keep MAVSDK's own printing out of the test output

    mavsdk.log_subscribe(on_log)
    port = free_udp_port()
    pub = SimPublisher(f"udpout:127.0.0.1:{port}", home=HOME)

    async def scenario() -> dict:
        out: dict = {"positions": [], "attitudes": []}
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as m:
            # MAVSDK >= 2 spells a listening UDP port udpin://HOST:PORT (udp:// is deprecated)
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            with Flight(pub) as flight:
                system = await asyncio.wait_for(m.first_autopilot(timeout_s=15.0), 20.0)
                assert system is not None, "MAVSDK found no autopilot"
                out["sysid"] = await system.get_system_id()
                out["connected"] = await system.is_connected()
                tel = TelemetryAsync(system)

                async def collect(gen, key: str, n: int) -> None:
                    try:
                        async for item in gen:
                            out[key].append(item)
                            if len(out[key]) >= n:
                                break
                    finally:
                        await gen.aclose()  # unsubscribes now, not when garbage-collected

                await asyncio.wait_for(
                    asyncio.gather(
                        collect(tel.subscribe_position(), "positions", 30),
                        collect(tel.subscribe_attitude_euler(), "attitudes", 60),
                    ),
                    30.0,
                )
                out["armed"] = await tel.armed()
                home = await tel.home()
                out["home"] = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
                flight.stop.set()
                await asyncio.get_running_loop().run_in_executor(None, flight.thread.join, 10.0)
                await asyncio.sleep(0.5)
                out["last_position"] = await tel.position()
                out["last_attitude"] = await tel.attitude_euler()
                out["armed_after"] = await tel.armed()
                out["states"] = flight.states
        return out

    try:
        out = asyncio.run(asyncio.wait_for(scenario(), 90.0))
    finally:
        mavsdk.log_unsubscribe()
        pub.close()

    states: dict[int, np.ndarray] = out["states"]
    assert out["sysid"] == 1 and out["connected"]
    assert out["armed"] is True and out["armed_after"] is False  # the final heartbeat disarms
    np.testing.assert_allclose(out["home"], HOME, atol=1e-6)

    # every attitude MAVSDK reports is the simulation's at its timestamp, in MAVLink's NED / FRD
    for e in out["attitudes"]:
        x = states[int(round(e.timestamp_us / 1000.0))]
        want = ned_euler_deg(x)
        assert abs(e.roll_deg - want[0]) < 0.01 and abs(e.pitch_deg - want[1]) < 0.01
        assert yaw_diff_deg(e.yaw_deg, want[2]) < 0.01
        # MAVSDK's yaw is the NED heading: the simulation's nose points along ENU +x, i.e. east
        assert yaw_diff_deg(e.yaw_deg, 90.0 - math.degrees(2 * math.atan2(x[9], x[6]))) < 2.0

    # every position MAVSDK reports is one the simulation passed through (lat/lon 1e-7 deg ~ 1 cm)
    path = np.array([x[0:3] for x in states.values()])
    for p in out["positions"]:
        enu = local_enu(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
        assert np.min(np.linalg.norm(path - enu, axis=1)) < 0.05
        assert abs(p.relative_altitude_m - enu[2]) < 0.01

    # the last values: exactly the last published samples
    t_gpi = int(round(pub.last_sent["GLOBAL_POSITION_INT"] * 1000.0))
    p = out["last_position"]
    np.testing.assert_allclose(
        local_enu(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m), states[t_gpi][0:3], atol=0.02
    )
    e = out["last_attitude"]
    want = ned_euler_deg(states[int(round(e.timestamp_us / 1000.0))])
    np.testing.assert_allclose([e.roll_deg, e.pitch_deg], want[:2], atol=0.01)

    # MAVSDK asked for what it needs (AUTOPILOT_VERSION, HOME_POSITION) and got answers
    assert pub.commands_received["MAV_CMD_REQUEST_MESSAGE"] >= 2
    assert pub.sent_counts["AUTOPILOT_VERSION"] >= 1 and pub.sent_counts["HOME_POSITION"] >= 1
    complaints = [(lvl, msg) for lvl, msg in logs if lvl in ("WARN", "ERROR")]
    assert not complaints, complaints


# --- plain pymavlink: rates, values and answers -----------------------------------------------------
@pytest.mark.timeout(120)
def test_rates_values_and_answers_seen_by_pymavlink() -> None:
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=190)
    pub = SimPublisher(f"udpout:127.0.0.1:{port}", system_id=7, home=HOME)
    m = mavutil.mavlink
    got: list = []

    def read_for(seconds: float) -> list:
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = gcs.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                msg._wall = time.monotonic()
                out.append(msg)
        return out

    try:
        with Flight(pub) as flight:
            got += read_for(3.5)
            # a ground station's questions
            gcs.mav.command_long_send(
                7, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
            )
            gcs.mav.command_long_send(7, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
            gcs.mav.command_long_send(
                7, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_CAMERA_INFORMATION, 0, 0, 0, 0, 0, 0
            )
            gcs.mav.param_request_list_send(7, 1)
            gcs.mav.mission_request_list_send(7, 1)
            gcs.mav.command_long_send(
                7, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, m.MAVLINK_MSG_ID_ATTITUDE, 200000, 0, 0, 0, 0, 0
            )
            gcs.mav.command_long_send(
                9, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )  # not for it
            answers = read_for(2.5)
            states = dict(flight.states)
    finally:
        pub.close()
        gcs.close()

    by_type: dict[str, list] = {}
    for msg in got:
        by_type.setdefault(msg.get_type(), []).append(msg)
    assert {msg.get_srcSystem() for msg in got} == {7}

    # stream rates, on simulation time: exact spacing of time_boot_ms
    for name, period_ms in (
        ("ATTITUDE", 20),
        ("ATTITUDE_QUATERNION", 20),
        ("LOCAL_POSITION_NED", 50),
        ("GLOBAL_POSITION_INT", 50),
    ):
        tb = np.array([msg.time_boot_ms for msg in by_type[name]])
        assert len(tb) > 20, name
        assert set(np.diff(tb)) == {period_ms}, (name, set(np.diff(tb)))
    gps = np.array([msg.time_usec for msg in by_type["GPS_RAW_INT"]])
    assert set(np.diff(gps)) == {200000}
    for name in ("HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS"):  # 1 Hz on the wall clock
        wall = [msg._wall for msg in by_type[name]]
        assert 3 <= len(wall) <= 5, (name, len(wall))
        assert all(0.6 < d < 1.4 for d in np.diff(wall)), (name, np.diff(wall))
    hb = by_type["HEARTBEAT"][-1]
    assert (hb.type, hb.autopilot) == (m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_GENERIC)
    assert hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_srcComponent() == 1

    # values against the simulation state at each message's time
    for msg in by_type["LOCAL_POSITION_NED"]:
        x = states[msg.time_boot_ms]
        np.testing.assert_allclose([msg.x, msg.y, msg.z], T @ x[0:3], atol=1e-5)
        np.testing.assert_allclose([msg.vx, msg.vy, msg.vz], T @ x[3:6], atol=1e-5)
    for msg in by_type["ATTITUDE_QUATERNION"]:
        x = states[msg.time_boot_ms]
        np.testing.assert_allclose(
            r_quat([msg.q1, msg.q2, msg.q3, msg.q4]), T @ r_quat(x[6:10]) @ TB, atol=1e-6
        )
        np.testing.assert_allclose([msg.rollspeed, msg.pitchspeed, msg.yawspeed], TB @ x[10:13], atol=1e-6)
    for msg in by_type["ATTITUDE"]:
        x = states[msg.time_boot_ms]
        np.testing.assert_allclose(np.degrees([msg.roll, msg.pitch]), ned_euler_deg(x)[:2], atol=1e-4)
    for msg in by_type["GLOBAL_POSITION_INT"]:
        x = states[msg.time_boot_ms]
        np.testing.assert_allclose(
            local_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3), x[0:3], atol=0.02
        )
        assert abs(msg.relative_alt - 1000.0 * x[2]) <= 1.0
        np.testing.assert_allclose([msg.vx, msg.vy, msg.vz], 100.0 * (T @ x[3:6]), atol=1.0)

    # answers
    acks = [a for a in answers if a.get_type() == "COMMAND_ACK"]
    results = [(a.command, a.result) for a in acks]
    assert (m.MAV_CMD_REQUEST_MESSAGE, m.MAV_RESULT_ACCEPTED) in results
    assert (m.MAV_CMD_REQUEST_MESSAGE, m.MAV_RESULT_DENIED) in results  # a message it has not
    assert (m.MAV_CMD_COMPONENT_ARM_DISARM, m.MAV_RESULT_UNSUPPORTED) in results
    assert (m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_RESULT_ACCEPTED) in results
    assert len(acks) == 4  # nothing for the command addressed to system 9
    assert all((a.target_system, a.target_component) == (250, 190) for a in acks)
    version = [a for a in answers if a.get_type() == "AUTOPILOT_VERSION"]
    assert version and version[0].capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    params = [a for a in answers if a.get_type() == "PARAM_VALUE"]
    assert [(p.param_id, p.param_count, p.param_index) for p in params] == [(PARAM_NAME, 1, 0)]
    counts = [a for a in answers if a.get_type() == "MISSION_COUNT"]
    assert [c.count for c in counts] == [0]
    # the new ATTITUDE interval (200 ms) took effect
    tb = [a.time_boot_ms for a in answers if a.get_type() == "ATTITUDE"]
    assert len(tb) >= 4 and set(np.diff(tb[-4:])) == {200}
    assert all(a.get_srcSystem() == 7 for a in answers)


# --- publish_run pacing -------------------------------------------------------------------------------
@pytest.mark.timeout(60)
def test_publish_run_keeps_real_time_and_speed() -> None:
    port = free_udp_port()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", port))
    try:
        stop = threading.Event()
        timer = threading.Timer(1.5, stop.set)
        timer.start()
        res = publish_run("paper-sim", "pd", f"udpout:127.0.0.1:{port}", realtime=True, speed=2.0, stop=stop)
        timer.cancel()
        assert res.status == "stopped"
        assert res.sim_time_s == pytest.approx(2.0 * res.wall_time_s, abs=0.2)
        assert res.sent_counts["ATTITUDE"] == pytest.approx(res.sim_time_s * 50.0, abs=3)
        fast = publish_run(
            load_preset("paper-sim", ["sim.duration=3"]), None, f"udpout:127.0.0.1:{port}", realtime=False
        )
        assert fast.status == "finished" and fast.sim_time_s == pytest.approx(3.0)
        assert fast.wall_time_s < 3.0
        assert fast.steps == 300
    finally:
        sink.close()


# --- tracking: anchored on arming, against the simulation's own errors --------------------------------
@pytest.mark.timeout(120)
def test_tracking_anchors_at_arming_and_matches_the_simulation() -> None:
    port = free_udp_port()
    t_arm = 1.0
    # the reference starts where the vehicle is at arming, so the anchored reference is the sim's
    preset = load_preset("paper-sim", ["reference.start=[5.0, 2.0]", "sim.duration=8"])
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", rates={}).start()
    pub = SimPublisher(f"udpout:127.0.0.1:{port}", home=HOME)
    try:
        sim = Simulation(preset, "super-twisting")
        x0 = sim.x.copy()
        for k in range(int(t_arm / 0.01)):  # on the ground, disarmed
            pub.publish(k * 0.01, x0, armed=False)
            time.sleep(0.001)
        pub.publish(t_arm + sim.t, sim.x, armed=True)
        while True:
            status = sim.step()
            pub.publish(t_arm + sim.t, sim.x, armed=True)
            time.sleep(0.001)
            if status != RUNNING:
                break
        t_end = t_arm + sim.t
        assert wait_until(lambda: (link.state().position_time_vehicle or 0.0) >= t_end - 0.051, 10.0)
        hist = link.pose_history()
    finally:
        link.stop()
        pub.close()

    assert hist.armed[0] == False and hist.armed[-1] == True  # noqa: E712
    anchor = arming_anchor(hist.t_vehicle, hist.pos_enu, hist.armed)
    assert anchor is not None
    assert anchor.t0 == pytest.approx(t_arm, abs=1e-9)
    np.testing.assert_allclose(anchor.position, x0[0:3], atol=1e-5)
    ref = anchored_reference(anchor, preset.reference.lengths, preset.reference.final_time)
    assert ref.start == (anchor.x, anchor.y) and ref.altitude == anchor.z
    assert ref.lengths == pytest.approx(preset.reference.lengths)

    # errors on the link's samples = the simulation's own x - x_ref at the same times
    trace = sim.trace
    row_of = {int(t): i for i, t in enumerate(np.round(trace["t"] * 1000.0).astype(int))}
    ms = np.round((hist.t_vehicle - t_arm) * 1000.0).astype(int)
    keep = (hist.t_vehicle >= anchor.t0) & np.array([int(k) in row_of for k in ms])
    t_v, pos = hist.t_vehicle[keep], hist.pos_enu[keep]
    idx = [row_of[int(k)] for k in ms[keep]]
    assert len(idx) > 100 and len(idx) >= 0.95 * np.count_nonzero(hist.t_vehicle >= anchor.t0) - 1
    err = tracking_errors(t_v, pos, anchor, ref)
    sim_err = np.column_stack(
        [trace["x"] - trace["x_ref"], trace["y"] - trace["y_ref"], trace["z"] - trace["z_ref"]]
    )[idx]
    np.testing.assert_allclose(err, sim_err, atol=2e-5)
    np.testing.assert_allclose(reference_positions(t_v[:1], anchor, ref), [[5.0, 2.0, x0[2]]], atol=1e-12)

    # metrics: axis_metrics on the same 20 Hz samples of the simulation, torque-free
    metrics = tracking_metrics(t_v, pos, anchor, ref)
    t_rel = trace["t"][idx]
    for k, axis in enumerate("xyz"):
        band = settle_band((*preset.reference.lengths, 0.0)[k])
        want = axis_metrics(t_rel, sim_err[:, k], np.zeros(len(idx)), band)
        got = metrics[axis]
        assert got.rmse == pytest.approx(want.rmse, rel=1e-3, abs=1e-6)
        assert got.max_abs == pytest.approx(want.max_abs, rel=1e-3, abs=1e-6)
        assert got.iae == pytest.approx(want.iae, rel=1e-3, abs=1e-6)
        if want.settling_time is None:
            assert got.settling_time is None
        else:
            assert got.settling_time == pytest.approx(want.settling_time, abs=0.051)
        assert math.isnan(got.effort) and math.isnan(got.chattering)


def test_anchor_helpers() -> None:
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    pos = np.array([[0, 0, 0], [1, 1, 0], [2, 2, 1], [3, 3, 2], [4, 4, 2]], dtype=float)
    a = anchor_at(t, pos, 0.9)
    assert (a.t0, a.x, a.y, a.z) == (1.0, 2.0, 2.0, 1.0)
    with pytest.raises(ValueError):
        anchor_at(t, pos, 5.0)
    assert arming_anchor(t, pos, [False, False, False, False, False]) is None
    assert arming_anchor(t, pos, [False, False, True, True, False]).t0 == 1.0
    assert arming_anchor(t, pos, [True] * 5).t0 == 0.0  # armed from the start: anchored there
    # from VehicleState-like snapshots: unpositioned and repeated samples are skipped
    snaps = [
        SimpleNamespace(position_enu=None, position_time_unix=None, position_time_vehicle=None, armed=False),
        SimpleNamespace(
            position_enu=(0, 0, 0), position_time_unix=10.0, position_time_vehicle=1.0, armed=False
        ),
        SimpleNamespace(
            position_enu=(0, 0, 0), position_time_unix=10.0, position_time_vehicle=1.0, armed=True
        ),
        SimpleNamespace(
            position_enu=(1, 2, 3), position_time_unix=10.1, position_time_vehicle=1.1, armed=True
        ),
    ]
    a = arming_anchor(snaps)
    assert (a.t0, a.x, a.y, a.z) == (10.1, 1.0, 2.0, 3.0)
    assert arming_anchor(snaps, time="vehicle").t0 == 1.1
    ref = ReferenceAnchor(2.0, 1.0, -1.0, 3.0).reference((15.0, 10.0), 35.0)
    np.testing.assert_allclose(ref.sample(0.0).pos, [1.0, -1.0, 3.0])
    np.testing.assert_allclose(ref.sample(35.0).pos, [16.0, 9.0, 3.0])
    e = tracking_errors(
        [2.0, 37.0], [[1.0, -1.0, 3.0], [16.0, 9.5, 3.0]], ReferenceAnchor(2.0, 1.0, -1.0, 3.0), ref
    )
    np.testing.assert_allclose(e, [[0, 0, 0], [0, 0.5, 0]], atol=1e-12)
