"""Benchmark, not a pass/fail timing test: real-time keeping of the dashboard loop.

Compare mode (pd + super-twisting) at 1x with a real browser connected; prints
the loop's lag percentiles and the server's CPU time per simulated second.
The README quotes these figures.
"""

from __future__ import annotations

import json
import time

import pytest
from playwright.sync_api import sync_playwright

from stviz.app.dashboard import Dashboard
from stviz.app.loop import SetCompare, SetLoop
from stviz.presets import load_preset
from tests.browser import free_port, launch, open_page, wait_for

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow

WALL_S = 20.0


@pytest.mark.benchmark
def test_dashboard_keeps_real_time_in_compare_mode_with_a_browser(capsys):
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port())
    dash.loop.post(SetCompare(True, ("pd", "super-twisting")))
    dash.loop.post(SetLoop(True))
    dash.start()
    try:
        with sync_playwright() as p:
            browser = launch(p)
            page = open_page(browser, dash.url, 1400, 900)
            page.get_by_text("Controller", exact=True).wait_for(timeout=60_000)
            wait_for(lambda: len(dash.loop.flights) == 2, 30, "compare mode")
            dash.loop.lag_history.clear()
            cpu0, wall0 = time.process_time(), time.perf_counter()
            steps0 = dash.loop.periods_stepped
            frames0 = dash.frames_rendered
            time.sleep(WALL_S)
            cpu = time.process_time() - cpu0
            wall = time.perf_counter() - wall0
            steps = dash.loop.periods_stepped - steps0
            frames = dash.frames_rendered - frames0
            browser.close()
    finally:
        dash.stop()
    sim_s = steps * dash.loop.flights[0].sim.period  # both vehicles advance each period
    lag = dash.loop.lag_percentiles()
    figures = {
        "wall_s": round(wall, 2),
        "simulated_s": round(sim_s, 2),
        "vehicles": 2,
        "lag_ms": {k: round(v * 1e3, 1) for k, v in lag.items()},
        "server_cpu_s_per_simulated_s": round(cpu / max(sim_s, 1e-9), 3),
        "render_fps": round(frames / wall, 1),
    }
    with capsys.disabled():
        print("\ndashboard benchmark:", json.dumps(figures))
    assert frames > 0 and lag["max"] >= 0.0
