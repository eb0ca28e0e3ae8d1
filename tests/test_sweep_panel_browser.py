"""The dashboard's sweep panel in headless Chromium: run a grid, see the heat map, click a cell."""

from __future__ import annotations

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from stviz.app.dashboard import Dashboard
from stviz.presets import load_preset
from tests.browser import SCREENSHOTS, free_port, launch, open_page, wait_for

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


@pytest.mark.timeout(300)
def test_sweep_panel_runs_shows_the_heat_map_and_a_click_loads_the_cell():
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port())
    dash.start()
    try:
        with sync_playwright() as p:
            b = launch(p)
            page = open_page(b, dash.url, timeout_ms=120_000)
            page.get_by_text("Sweep", exact=True).first.click()  # the folder starts collapsed
            page.get_by_role("button", name="Run sweep").click()
            wait_for(lambda: dash.sweep_panel.result is not None, 180, "the sweep to finish")
            res = dash.sweep_panel.result
            assert res.shape == (5, 5) and res.best is not None
            wait_for(lambda: dash.sweep_panel.image.visible, 60, "the heat map")
            # the worst row (g2 = 5, too small for the disturbance) is far above the best cell
            mean = np.asarray(res.mean).reshape(res.shape)
            assert mean[:, 0].min() > 10 * mean.min()
            # click the best cell's button: the dashboard now flies those gains
            i = res.best.index
            label = f"{mean.flat[i]:.3g} [{i}]"
            page.get_by_role("button", name=label, exact=True).first.click()
            want = res.preset_of(i).super_twisting
            wait_for(lambda: dash.loop.preset.super_twisting == want, 60, "the cell's gains in the sim")
            page.get_by_text("heat map").first.scroll_into_view_if_needed()
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SCREENSHOTS / "sweep.png"))
            b.close()
    finally:
        dash.stop()
