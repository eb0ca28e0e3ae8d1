"""The simulation as a MAVLink vehicle, from the dashboard and from `stviz run --mavlink-out`."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from stviz.app.dashboard import Dashboard
from stviz.mavlink.publisher import SimPublisher
from stviz.presets import load_preset
from tests.browser import free_port, wait_for
from tests.test_mavlink_link import free_udp_port


def listen(port: int):  # type: ignore[no-untyped-def]
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)


def recv(conn, kinds: set[str], timeout: float = 20.0):  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=list(kinds), blocking=True, timeout=0.5)
        if m is not None:
            return m
    raise AssertionError(f"no {kinds} within {timeout} s")


@pytest.mark.timeout(120)
def test_dashboard_publishes_its_first_flight_as_a_vehicle():
    port = free_udp_port()
    peer = listen(port)
    dash = Dashboard(
        load_preset("paper-sim"), "127.0.0.1", free_port(), publisher=SimPublisher(f"udpout:127.0.0.1:{port}")
    )
    dash.start()
    try:
        hb = recv(peer, {"HEARTBEAT"})
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        wait_for(lambda: dash.loop.flights[0].sim.t > 2.0, 30, "some flight")
        sim = dash.loop.flights[0].sim
        for _ in range(30):  # each sample is the simulation's state at the time it carries
            m = recv(peer, {"LOCAL_POSITION_NED"})
            t = m.time_boot_ms / 1000.0
            with dash.loop._lock:
                tr = sim.trace.data.copy()
            k = int(np.argmin(np.abs(tr[:, 0] - t)))
            assert abs(tr[k, 0] - t) < 0.0051  # published at a control instant (ms resolution)
            # the trace row holds the state at the start of that period; the publisher may send
            # the state after it: at most one period (10 ms) of flight apart
            enu = np.array([m.y, m.x, -m.z])
            assert np.linalg.norm(enu - tr[k, 1:4]) < 0.05, (t, enu, tr[k, 1:4])
    finally:
        dash.stop()
        peer.close()


@pytest.mark.timeout(120)
def test_run_realtime_mavlink_out_flies_at_wall_clock_speed():
    port = free_udp_port()
    peer = listen(port)
    proc = subprocess.Popen(
        [sys.executable, "-m", "stviz", "run", "--set", "sim.duration=3", "--realtime",
         "--mavlink-out", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        first = recv(peer, {"LOCAL_POSITION_NED"}, 60.0)
        t0 = time.monotonic()
        last = first
        while proc.poll() is None:
            m = peer.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if m is not None:
                last = m
        wall = time.monotonic() - t0
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "finished after 3.00 s simulated" in out
        sim_span = (last.time_boot_ms - first.time_boot_ms) / 1000.0
        assert sim_span > 2.0 and wall > 0.8 * sim_span  # real time, not as fast as possible
        assert abs(last.x - 0.0) < 30  # sane NED numbers
    finally:
        if proc.poll() is None:
            proc.kill()
        peer.close()
