"""The big-screen layout (``stviz serve --present``) in headless Chromium at 1920×1080."""

from __future__ import annotations

import dataclasses

import pytest

from stviz.app.dashboard import PRESENT_PLOTS_WIDTH, Dashboard
from stviz.app.loop import SetCompare, SetLoop
from stviz.presets import load_preset
from tests.browser import SCREENSHOTS, dismiss_webgl_notice, free_port, wait_for

pytestmark = pytest.mark.slow


def test_the_plots_are_wide_beside_the_scene_with_labels_and_legend(browser):
    dash = Dashboard(dataclasses.replace(load_preset("paper-sim")), "127.0.0.1", free_port(), present=True)
    dash.loop.post(SetCompare(True, ("pd", "pid", "super-twisting")))
    dash.loop.post(SetLoop(True))  # flying, not finished, whenever the page is ready
    dash.compare_cb.value = True
    dash.start()
    page = browser.new_page(viewport={"width": 1920, "height": 1080})
    page.set_default_timeout(90_000)
    try:
        page.goto(dash.url)
        page.get_by_text("tracking error e_x (m)").first.wait_for()
        wait_for(lambda: 8.0 < dash.loop.flights[0].sim.t < 30.0, 200, "the comparison in mid-flight")
        box = page.locator(".uplot canvas").first.bounding_box()
        assert box is not None and box["width"] >= 0.75 * PRESENT_PLOTS_WIDTH, box  # the side bar's are ~350
        assert box["x"] < 200  # docked left, beside the scene
        page.get_by_text("**pd** red".replace("**", "")).first.wait_for()  # the legend, as rendered
        dismiss_webgl_notice(page)
        page.screenshot(path=str(SCREENSHOTS / "presentation.png"))
    finally:
        page.close()
        dash.stop()
