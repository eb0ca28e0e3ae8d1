"""The dashboard's "Tune fairly" and envelope panels in headless Chromium: run, see, load."""

from __future__ import annotations

import pytest
from playwright.sync_api import sync_playwright

from stviz.app.dashboard import Dashboard
from stviz.presets import load_preset
from tests.browser import free_port, launch, open_page, wait_for

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


@pytest.mark.timeout(420)
def test_tune_fairly_then_load_and_the_envelope_shows_who_wins():
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port())
    dash.start()
    try:
        with sync_playwright() as p:
            b = launch(p)
            page = open_page(b, dash.url, timeout_ms=120_000)
            # --- tune: pid and super-twisting (ticked by default) on a small budget
            page.get_by_text("Tune fairly", exact=True).first.click()  # the folder starts collapsed
            budget = page.get_by_label("Budget (flights)", exact=True)
            budget.fill("60")
            budget.press("Enter")
            wait_for(lambda: dash.tune_panel.budget.value == 60, 30, "the budget to reach the server")
            page.get_by_role("button", name="Tune", exact=True).click()
            wait_for(lambda: dash.tune_panel.report is not None, 240, "tuning to finish")
            rep = dash.tune_panel.report
            assert set(rep.results) == {"pid", "super-twisting"}
            assert len({r.flights for r in rep.results.values()}) == 1  # the same budget for both
            for r in rep.results.values():
                assert r.after.cost <= r.before.cost
            page.get_by_text("RMSE before m").first.wait_for()  # the table is on the page
            page.get_by_role("button", name="Load all tuned").click()
            want = rep.results["pid"].gains
            wait_for(
                lambda: dash.loop.preset.pid.attitude.ki == want["pid.attitude.ki"], 60, "tuned gains loaded"
            )
            st = dash.loop.preset.super_twisting.x
            assert st.g1 == rep.results["super-twisting"].gains["super_twisting.x.g1"]
            # --- envelope: 3 x 3 cells, pd / pid / super-twisting (ticked by default)
            page.get_by_text("Disturbance envelope", exact=True).first.click()
            page.get_by_role("button", name="Run envelope").click()
            wait_for(lambda: dash.envelope_panel.result is not None, 240, "the envelope to finish")
            env = dash.envelope_panel.result
            assert env.controllers == ["pd", "super-twisting", "pid"] and env.shape == (9, 8)
            wins = env.wins()
            assert sum(wins.values()) == 72
            wait_for(lambda: dash.envelope_panel.image.visible, 60, "the envelope heat map")
            page.get_by_text("diverged cells").first.wait_for()
            b.close()
    finally:
        dash.stop()
