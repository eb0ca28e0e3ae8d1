"""`stviz replay` in headless Chromium: the log vehicle moves, the time slider seeks."""

from __future__ import annotations

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from stviz.app.replay import ReplayDashboard, pose_at
from stviz.mavlink.logs import load_log
from tests.browser import SCREENSHOTS, free_port, launch, open_page, set_slider, wait_for
from tests.conftest import SHARED

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def app():
    a = ReplayDashboard(
        load_log(SHARED / "data" / "px4-sitl-takeoff.ulg"), "127.0.0.1", free_port(), speed=2.0
    )
    a.start()
    yield a
    a.stop()


def test_pose_interpolation_hits_the_samples():
    log = load_log(SHARED / "data" / "px4-sitl-takeoff.ulg")
    for i in (0, len(log.t_pos) // 2, len(log.t_pos) - 1):
        pos, _ = pose_at(log, float(log.t_pos[i]))
        assert pos == pytest.approx(log.pos_enu[i])
    _, q = pose_at(log, float(log.t_att[10]))
    assert q == pytest.approx(log.quat_enu[10]) or q == pytest.approx(-log.quat_enu[10])
    mid = 0.5 * (log.t_att[10] + log.t_att[11])
    assert np.linalg.norm(pose_at(log, float(mid))[1]) == pytest.approx(1.0)


def test_replay_plays_and_seeks_in_the_browser(app):
    with sync_playwright() as p:
        b = launch(p)
        page = open_page(b, app.url, 1400, 900)
        page.get_by_text("Time (s)", exact=True).wait_for()
        wait_for(lambda: app.t > 1.0, 60, "playback to advance")
        page.get_by_role("button", name="Pause", exact=True).click()
        wait_for(lambda: not app.playing, 60, "pause")
        top = round(
            float(app.log.t_pos[np.argmax(app.log.pos_enu[:, 2])]), 1
        )  # highest point of the take-off
        set_slider(page, "Time (s)", top)
        wait_for(lambda: abs(app.t - top) < 1e-6, 60, "the slider to seek the server")
        assert pose_at(app.log, app.t)[0][2] > 2.0  # the vehicle is drawn there, ~2.2 m up
        page.get_by_text(f"t = {top:.1f} s").first.wait_for()  # the page shows the seeked pose
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SCREENSHOTS / "replay.png"))
        page.get_by_role("button", name="Play", exact=True).click()
        wait_for(lambda: app.t > top + 0.5 or app.t >= app.log.duration_s, 60, "playback to resume")
        b.close()
