"""The MAVLink inspector in a real browser: a field picked on a live scripted vehicle plots and
changes; in replay, the same with the time slider; parameters listed, requested only when asked."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from stviz.app.dashboard import Dashboard
from stviz.app.replay import ReplayDashboard
from stviz.mavlink.link import MavlinkLink
from stviz.mavlink.logs import load_log
from stviz.presets import load_preset
from tests.browser import SCREENSHOTS, free_port, opened_page, select, set_slider, wait_for
from tests.conftest import DATA
from tests.test_mavlink_link import VEHICLE, free_udp_port

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow

VALUE = re.compile(r"= \*{0,2}(-?[0-9.e+-]+)")


def shown_value(page, name: str) -> float | None:  # type: ignore[no-untyped-def]
    """The number the page shows for ``name`` (e.g. "EKF1.PN"), or None if not shown yet."""
    loc = page.get_by_text(name).first
    if loc.count() == 0:
        return None
    m = re.search(r"=\s*(-?[0-9][0-9.e+-]*)", loc.locator("xpath=..").inner_text())
    return float(m.group(1)) if m else None


@pytest.mark.timeout(300)
def test_inspector_plots_a_live_field_and_asks_parameters_only_when_told(tmp_path, browser):
    port = free_udp_port()
    capture = tmp_path / "received.jsonl"
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", lost_after_s=3.0)
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port(), mavlink=link)
    dash.start()
    proc = subprocess.Popen(
        [sys.executable, str(VEHICLE), "--url", f"udpout:127.0.0.1:{port}", "--duration", "280",
         "--capture", str(capture)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        wait_for(lambda: link.state().link_state == "ok", 60, "the vehicle's heartbeat")
        insp = dash.vehicle_panel.inspector
        with opened_page(browser, dash.url) as page:  # the module's browser (conftest)
            page.get_by_text("MAVLink inspector").first.click()
            page.get_by_text("message types").first.wait_for()
            wait_for(lambda: "ATTITUDE" in insp.type_dd.options, 30, "ATTITUDE among the types")
            select(page, "Message", "ATTITUDE")
            wait_for(lambda: "roll" in insp.field_dd.options, 30, "the fields of ATTITUDE")
            select(page, "Field", "roll")
            page.get_by_text("ATTITUDE.roll").first.wait_for()
            first = wait_for(lambda: shown_value(page, "ATTITUDE.roll"), 30, "a value")
            # the scripted vehicle rolls 0.2 sin(t): the shown value moves, and stays in that range
            wait_for(
                lambda: abs((shown_value(page, "ATTITUDE.roll") or first) - first) > 1e-3, 30, "it to change"
            )
            assert abs(shown_value(page, "ATTITUDE.roll") or 0.0) <= 0.2 + 1e-6
            t, v = insp.plot.data
            src = insp.source
            assert len(t) > 20 and np.ptp(v) > 0.01  # seconds since the mirror started, the last 30
            assert 0 <= t[0] and t[-1] - t[0] <= 30.0 + 1e-6 and t[-1] <= time.time() - src.t0
            # the rate table lists what the vehicle sends, at about its rate (50 Hz)
            rates = dict((k, hz) for k, _, hz in insp.source.rates())
            assert 30 < rates["ATTITUDE"] < 70
            # nothing asked the parameters yet; the button does, once
            asked = lambda: [  # noqa: E731
                r
                for r in map(json.loads, capture.read_text().splitlines())
                if r.get("type") == "PARAM_REQUEST_LIST"
            ]
            assert capture.exists() and asked() == []
            page.get_by_text("Parameters", exact=True).first.click()
            page.get_by_role("button", name="Request parameter list").click()
            wait_for(lambda: len(asked()) == 1, 30, "PARAM_REQUEST_LIST at the vehicle")
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SCREENSHOTS / "inspector-live.png"))
    finally:
        proc.kill()
        proc.wait(timeout=10)
        dash.stop()


@pytest.mark.slow  # flies a simulation from the logged state
@pytest.mark.timeout(300)
def test_inspector_follows_the_replay_time_slider(browser):
    from stviz.mavlink.scoring import score_log, simulate_from

    log = load_log(DATA / "arducopter-3.3-pixhawk.bin", fields=True)
    preset = load_preset("paper-sim")
    scored = score_log(log, preset, "arm")
    sims = simulate_from(log, preset, scored, ["super-twisting"])
    app = ReplayDashboard(log, "127.0.0.1", free_port(), speed=1.0, score=(scored, sims))
    app.start()
    try:
        with opened_page(browser, app.url, 1400, 1000) as page:
            page.get_by_role("button", name="Pause", exact=True).click()
            wait_for(lambda: not app.playing, 60, "pause")
            # the score of the flight and of the simulated controller, as the scoring computed them
            page.get_by_text("anchored at arm").first.wait_for()
            page.get_by_text(f"{scored.metrics['x'].rmse:.3f}").first.wait_for()
            page.get_by_text("super-twisting (simulated, finished)").first.wait_for()
            page.get_by_text("MAVLink inspector").first.click()
            page.get_by_text("37 message types").first.wait_for()
            select(page, "Message", "EKF1")
            wait_for(lambda: "PN" in app.inspector.field_dd.options, 30, "the fields of EKF1")
            select(page, "Field", "PN")
            seen = {}
            for t in (90.0, 150.0):
                set_slider(page, "Time (s)", t)
                wait_for(lambda t=t: abs(app.t - t) < 1e-6, 60, "the slider to seek")
                page.get_by_text(f"at t ≤ {t:.1f} s").first.wait_for()
                seen[t] = shown_value(page, "EKF1.PN")
                # EKF1.PN is north, the ENU y of the last position sample at or before t
                k = int(np.flatnonzero(log.t_pos <= t)[-1])
                assert seen[t] == pytest.approx(log.pos_enu[k, 1], abs=1e-3)
                pt, _ = app.inspector.plot.data
                assert pt[-1] <= t and pt[0] >= t - 30.0 - 1e-9 and len(pt) > 100
            assert abs(seen[150.0] - seen[90.0]) > 1.0  # the vehicle flew north in between
            page.get_by_text("Parameters", exact=True).first.click()
            page.get_by_text("491 of 491 parameters").first.wait_for()
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SCREENSHOTS / "inspector-replay.png"))
    finally:
        app.stop()
