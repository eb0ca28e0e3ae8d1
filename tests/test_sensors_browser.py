"""The Sensors folder of the dashboard in headless Chromium: a slider reaches the flown simulation."""

from __future__ import annotations

import pytest
from playwright.sync_api import sync_playwright

from stviz import sensors as SN
from stviz.app.dashboard import Dashboard
from stviz.presets import load_preset
from tests.browser import free_port, launch, set_slider, wait_for


@pytest.mark.slow
def test_sensor_sliders_start_a_run_that_sees_the_sensors():
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port())
    dash.start()
    try:
        with sync_playwright() as p:
            browser = launch(p)
            page = browser.new_page(viewport={"width": 1500, "height": 950})
            page.set_default_timeout(90_000)
            page.goto(dash.url)
            page.get_by_text("Controller", exact=True).wait_for(timeout=60_000)
            wait_for(lambda: dash.loop.flights[0].sim.t > 1.0, 120, "the run to get going")
            page.get_by_text("Sensors (new run)", exact=True).first.click()  # the folder starts collapsed
            set_slider(page, "latency (ms)", 30)
            wait_for(lambda: dash.loop.preset.sensors.latency_ms == 30.0, 60, "the latency to reach the loop")
            set_slider(page, "position σ (m)", 0.25)
            wait_for(lambda: dash.loop.preset.sensors.position_std == 0.25, 60, "the noise to reach the loop")
            sim = dash.loop.flights[0].sim
            # the flown simulation was rebuilt from the new settings: it sees the sensors
            assert sim.start.sensors.latency_ms == 30.0 and sim.start.sensors.position_std == 0.25
            assert sim._M2[0, SN.SIDE_DELAY] == 3.0  # 30 ms = 3 control periods of 10 ms
            set_slider(page, "latency (ms)", 0)
            wait_for(
                lambda: dash.loop.flights[0].sim.start.sensors.latency_ms == 0.0, 60, "latency back to 0"
            )
            browser.close()
    finally:
        dash.stop()
