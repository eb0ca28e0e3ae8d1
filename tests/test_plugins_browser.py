"""In headless Chromium, against a real `stviz serve --controller-file`: a plug-in controller in the
dropdown and Compare mode, its tunables as sliders that change its gain mid-flight, and a law that
raises: a notice, that flight stopped, the server alive."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

import pytest
from playwright.sync_api import sync_playwright

from stviz import plugins
from stviz.presets import load_preset
from tests.browser import free_port, launch, select, set_slider, wait_for
from tests.test_plugins import BOOM, blocks, write

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("serve")
    law = write(d, "my_law.py", blocks("Your own controller", "python")[0])  # the README's file
    boom = write(d, "boom.py", BOOM)
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "stviz", "serve", "--port", str(port),
         "--controller-file", str(law), "--controller-file", str(boom)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ),
    )  # fmt: skip
    assert proc.stdout is not None
    end, url = time.monotonic() + 120, None
    while time.monotonic() < end and url is None:
        line = proc.stdout.readline()
        if line.startswith("stviz ") and "http://" in line:
            url = line[line.index("http://") :].split()[0]
        elif proc.poll() is not None:
            raise AssertionError(
                f"stviz serve exited {proc.returncode}: {proc.stderr.read() if proc.stderr else ''}"
            )
    assert url, "no URL printed"
    plugins.load_files([law, boom])  # to read the downloaded preset here
    yield proc, url, d
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    plugins.unload_all()


@pytest.fixture(scope="module")
def page(server):
    _, url, _ = server
    with sync_playwright() as p:
        b = launch(p)
        ctx = b.new_context(viewport={"width": 1500, "height": 1100}, accept_downloads=True)
        pg = ctx.new_page()
        pg.set_default_timeout(90_000)  # software WebGL on 2 cores: generous, but conditions, not sleeps
        pg.goto(url)
        pg.get_by_text("Controller", exact=True).wait_for(timeout=60_000)
        yield pg
        b.close()


STATUS = re.compile(r"t =\s*([0-9.]+)\s*s of")


def sim_time(page) -> float:  # type: ignore[no-untyped-def]
    """The simulated time the status line shows."""
    match = STATUS.search(page.get_by_text(STATUS).first.inner_text())
    assert match is not None
    return float(match.group(1))


def test_the_plugin_is_offered_flies_and_its_slider_changes_its_gain_live(server, page):
    proc, _, d = server
    page.get_by_label("Controller", exact=True).click()
    options = page.get_by_role("option").all_inner_texts()
    assert "chain-poles" in options and "boom" in options and "super-twisting" in options, options
    page.keyboard.press("Escape")
    page.get_by_text("Compare mode", exact=True).wait_for()
    assert page.get_by_label("chain-poles", exact=True).count() == 1  # a Compare checkbox of its own

    select(page, "Controller", "chain-poles")
    page.get_by_text("flying chain-poles").first.wait_for(timeout=60_000)
    page.get_by_role("button", name="Reset", exact=True).click()
    page.get_by_role("tab", name="chain-poles").click()  # its Gains tab: one slider per tunable
    page.get_by_text("w (rad/s)").first.wait_for()
    wait_for(lambda: sim_time(page) > 1.0, 120, "the flight to get going")
    set_slider(page, "w (rad/s)", 2.5)  # mid-flight
    t_set = sim_time(page)
    wait_for(lambda: sim_time(page) > t_set + 1.0, 120, "the changed flight to fly on")
    page.get_by_role("button", name="Pause", exact=True).click()

    with page.expect_download(timeout=60_000) as dl:
        page.get_by_role("button", name="Download preset (.toml)").click()
    dl.value.save_as(d / "exported.toml")
    exported = load_preset(str(d / "exported.toml"))
    assert exported.controller == "chain-poles"
    changes = [(e.t, e.value) for e in exported.events if e.key == "controllers.chain-poles.w"]
    assert len(changes) == 1 and changes[0][1] == 2.5 and changes[0][0] > 1.0, exported.events  # mid-flight
    assert exported.controllers.of("chain-poles").get("w", 3.0) == 3.0  # it started at the default
    assert proc.poll() is None


def test_compare_mode_flies_the_plugin_beside_the_builtins(server, page):
    page.get_by_label("chain-poles", exact=True).check()  # beside the default picks: pd, pid, super-twisting
    page.get_by_label("Compare mode", exact=True).check()
    page.get_by_text("flying pd, super-twisting, pid, chain-poles").first.wait_for(timeout=120_000)
    page.get_by_role("button", name="Play", exact=True).click()
    t0 = sim_time(page)
    wait_for(lambda: sim_time(page) > t0 + 1.0, 120, "the four flights to fly")
    page.get_by_label("Compare mode", exact=True).uncheck()
    page.get_by_text("flying chain-poles").first.wait_for(timeout=120_000)


def test_an_unknown_controller_upload_is_refused_with_a_notice(server, page):
    _, _, d = server
    theirs = d / "theirs.toml"
    theirs.write_text("[controllers.their-law]\nkp = 2.0\n")
    with page.expect_file_chooser() as chooser:
        page.get_by_role("button", name="Upload preset (.toml)").click()
    chooser.value.set_files(str(theirs))
    page.get_by_text("unknown controller 'their-law'").first.wait_for()


def test_a_raising_law_is_a_notice_its_flight_stops_and_the_server_goes_on(server, page):
    proc, url, _ = server
    page.get_by_role("button", name="Play", exact=True).click()
    select(page, "Controller", "boom")
    page.get_by_role("button", name="Reset", exact=True).click()  # from t = 0: it raises at 3 s
    page.get_by_text("controller boom raised ZeroDivisionError: my law divided by zero").first.wait_for(
        timeout=120_000
    )
    page.get_by_text("stopped at t = 3.00 s").first.wait_for()
    t_stop = sim_time(page)
    assert 2.9 < t_stop < 3.1
    assert proc.poll() is None
    with urllib.request.urlopen(url, timeout=30) as r:
        assert r.status == 200
    select(page, "Controller", "chain-poles")  # and it flies again
    page.get_by_role("button", name="Reset", exact=True).click()
    page.get_by_role("button", name="Play", exact=True).click()
    wait_for(lambda: sim_time(page) > 1.0, 120, "a new flight after the fault")
