"""In headless Chromium: change a flight mid-run, download its preset, and `stviz run` flies it bit for bit."""

from __future__ import annotations

import dataclasses

import pytest
from playwright.sync_api import sync_playwright

from stviz.app.dashboard import Dashboard
from stviz.presets import load_preset
from stviz.results import write_trace_csv
from stviz.sim import RUNNING, Simulation
from tests.browser import free_port, launch, set_slider, wait_for
from tests.conftest import run_cli

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dash():
    d = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port())  # flies super-twisting
    d.start()
    yield d
    d.stop()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


def flight(dash):
    return dash.loop.flights[0].sim


def download(page, button: str, path):  # type: ignore[no-untyped-def]
    with page.expect_download(timeout=60_000) as dl:
        page.get_by_role("button", name=button).click()
    dl.value.save_as(path)
    return path


def test_a_flight_changed_mid_run_downloads_as_a_preset_that_stviz_run_flies_bit_for_bit(
    dash, browser, tmp_path
):
    ctx = browser.new_context(viewport={"width": 1500, "height": 950}, accept_downloads=True)
    page = ctx.new_page()
    page.set_default_timeout(90_000)  # software WebGL on 2 cores: generous, but conditions, not sleeps
    page.goto(dash.url)
    page.get_by_text("Controller", exact=True).wait_for(timeout=60_000)

    epoch = dash.loop.epoch
    page.get_by_role("button", name="Reset", exact=True).click()  # a run from t = 0, with 40 s ahead
    wait_for(lambda: dash.loop.epoch > epoch, 120, "the reset to reach the loop")
    wait_for(lambda: flight(dash).t > 1.0, 120, "the run to get going")
    set_slider(page, "g2 (m/s⁵)", 20.0)  # a gain, mid-run
    wait_for(lambda: flight(dash).gains.super_twisting.x.g2 == 20.0, 120, "g2 to reach the sim")
    set_slider(page, "matched τ (N m)", 0.12)  # and a disturbance
    wait_for(lambda: flight(dash).preset.matched.amplitude == 0.12, 120, "the torque to reach the sim")
    t_changed = flight(dash).t
    wait_for(lambda: flight(dash).t > t_changed + 1.0, 120, "the changed flight to fly on")
    page.get_by_role("button", name="Pause", exact=True).click()
    wait_for(lambda: not dash.loop.playing, 120, "the pause to reach the loop")
    assert flight(dash).status == RUNNING  # paused mid-run, not at the end

    toml = download(page, "Download preset (.toml)", tmp_path / "exported.toml")
    csv = download(page, "Download run (.csv)", tmp_path / "dashboard.csv")
    ctx.close()
    preset = load_preset(str(toml))
    keys = [e.key for e in preset.events]
    assert "super_twisting.x.g2" in keys and "matched.amplitude" in keys, keys
    assert preset.super_twisting.x.g2 == 12.75 and preset.matched.amplitude == 0.05  # the start, at t = 0
    assert "[[events]] at the end are the changes made during the flight" in toml.read_text()

    res = run_cli(
        "run", "--preset", str(toml), "--controller", "super-twisting", "--out", str(tmp_path / "out")
    )
    assert res.returncode == 0, res.stderr
    ours = csv.read_text().splitlines()
    theirs = (tmp_path / "out" / "trace.csv").read_text().splitlines()
    assert len(ours) > 300 and ours[0] == theirs[0]
    # both write the same %.9g text: equal lines are the same flight, to where the dashboard paused
    assert theirs[: len(ours)] == ours

    # and the events are what makes it equal: the start alone flies another flight
    plain = Simulation(dataclasses.replace(preset, events=()), "super-twisting")
    plain.run()
    write_trace_csv(plain, tmp_path / "plain.csv")
    assert (tmp_path / "plain.csv").read_text().splitlines()[: len(ours)] != ours
