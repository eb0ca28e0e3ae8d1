"""The live vehicle in the dashboard: a scripted MAVLink vehicle over loopback UDP, a real browser."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from stviz.app.dashboard import Dashboard
from stviz.mavlink.link import MavlinkLink
from stviz.presets import load_preset
from tests.browser import SCREENSHOTS, free_port, launch, open_page, wait_for
from tests.test_mavlink_link import VEHICLE, free_udp_port

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


def start_vehicle(port: int) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, str(VEHICLE), "--url", f"udpout:127.0.0.1:{port}", "--duration", "90"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


@pytest.mark.timeout(300)
def test_dashboard_mirrors_a_vehicle_scores_it_and_says_when_the_link_is_lost(tmp_path):
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", lost_after_s=2.0, record_csv=tmp_path / "pose.csv")
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port(), mavlink=link)
    dash.start()
    proc = start_vehicle(port)
    try:
        with sync_playwright() as p:
            b = launch(p)
            page = open_page(b, dash.url)
            page.get_by_text("Vehicle (MAVLink)").first.wait_for()
            panel = dash.vehicle_panel
            wait_for(lambda: link.state().link_state == "ok", 60, "the vehicle's heartbeat")
            page.get_by_text("link ok").first.wait_for()
            # the drawn vehicle is where the link says it is (ENU), and it moves
            wait_for(lambda: link.state().position_enu is not None, 30, "a position")
            p0 = np.array(panel.vehicle.position)
            wait_for(
                lambda: np.linalg.norm(np.array(panel.vehicle.position) - p0) > 0.05, 30, "the mirror to move"
            )
            st = link.state()
            assert np.linalg.norm(np.array(panel.vehicle.position) - np.array(st.position_enu)) < 0.5
            # the scripted vehicle is armed from the start: anchored at arming, or by the button
            page.get_by_role("button", name="Start reference here").click()
            wait_for(lambda: panel.anchor is not None, 30, "the reference anchor")
            page.get_by_text("tracking since the anchor").first.wait_for()
            time.sleep(1.0)
            page.get_by_text("Vehicle (MAVLink)").first.scroll_into_view_if_needed()
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SCREENSHOTS / "mirror.png"))
            # cut the vehicle: "link lost" at once (threshold 2 s), the pose kept and marked stale
            proc.kill()
            proc.wait(timeout=10)
            cut = time.monotonic()
            page.get_by_text("vehicle link lost").first.wait_for()
            assert time.monotonic() - cut < 2.0 + 3.0  # threshold + one telemetry refresh + browser lag
            assert link.state().stale and panel.vehicle.position is not None
            # and it recovers by itself when messages come back
            proc = start_vehicle(port)
            page.get_by_text("vehicle link recovered").first.wait_for()
            assert link.state().link_state == "ok"
            b.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        dash.stop()
    rows = (tmp_path / "pose.csv").read_text().splitlines()
    assert len(rows) > 50  # the CSV recording was flushed on stop
