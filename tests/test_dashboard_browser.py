"""The dashboard in real headless Chromium: what a teacher and a researcher do with it."""

from __future__ import annotations

import dataclasses
import io
import json
import time

import numpy as np
import pytest
from PIL import Image

from stviz import sim as S
from stviz.app.dashboard import Dashboard
from stviz.app.loop import LoadPreset
from stviz.presets import load_preset
from tests.browser import SCREENSHOTS, dismiss_webgl_notice, free_port, select, set_slider, wait_for
from tests.conftest import run_cli

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dash():
    preset = dataclasses.replace(load_preset("paper-sim"), controller="pd")
    d = Dashboard(preset, "127.0.0.1", free_port())
    d.start()
    yield d
    d.stop()


@pytest.fixture(scope="module")
def page(browser, dash):  # conftest's browser
    """One page for the module, as a user keeps one tab open: a page load (~10 s here) is paid once, not
    per test; the first test checks it. The tests share the run as they share ``dash``: each puts the
    speed and Compare mode back."""
    ctx = browser.new_context(viewport={"width": 1500, "height": 950}, accept_downloads=True)
    pg = ctx.new_page()
    pg.set_default_timeout(90_000)  # software WebGL on 2 cores: generous, but conditions, not sleeps
    pg.goto(dash.url)
    pg.wait_for_selector("canvas", timeout=60_000)
    pg.get_by_text("Controller", exact=True).wait_for(timeout=60_000)
    yield pg
    ctx.close()


def flight(dash):
    return dash.loop.flights[0].sim


def canvas_image(page) -> np.ndarray:
    png = page.locator("canvas").first.screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def test_page_loads_and_the_scene_renders_and_moves(page, dash):
    first = canvas_image(page)
    assert first.std() > 5  # not a blank canvas: grid, path, vehicle are drawn

    def changed():
        return np.count_nonzero(np.abs(canvas_image(page) - first).sum(axis=2) > 30) > 50

    wait_for(changed, 120, "the 3-D canvas to change as the vehicle flies")
    assert dash.frames_rendered > 10
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    dismiss_webgl_notice(page)
    page.screenshot(path=str(SCREENSHOTS / "dashboard.png"))


def test_controller_dropdown_switches_the_server_simulation(page, dash):
    assert dash.loop.primary == "pd"
    select(page, "Controller", "super-twisting")
    wait_for(
        lambda: flight(dash).controller_name == "super-twisting", 120, "the server sim to fly super-twisting"
    )
    assert dash.loop.primary == "super-twisting"


def test_gain_slider_changes_the_simulation_gain(page, dash):
    set_slider(page, "k1 (1/s³)", 1.25)
    wait_for(lambda: flight(dash).gains.super_twisting.x.k1 == 1.25, 120, "k1 to reach the sim")
    assert dash.loop.preset.super_twisting.x.k1 == 1.25
    set_slider(page, "k1 (1/s³)", 0.9)
    wait_for(lambda: flight(dash).gains.super_twisting.x.k1 == 0.9, 120, "k1 back to 0.9")


def test_controls_hold_still_while_the_status_line_updates(page, dash):
    """The status text changes every frame; the buttons under it must not move (a moving button eats clicks)."""
    reset = page.get_by_role("button", name="Reset", exact=True)
    select(page, "Speed", "20x")  # t runs through more digits, and the lag grows, while we watch
    wait_for(lambda: dash.loop.speed == 20.0, 60, "20x to reach the loop")
    boxes = []
    end = time.monotonic() + 4.0
    while time.monotonic() < end or len(boxes) <= 20:  # a count, not a rate: a loaded machine samples slower
        box = reset.bounding_box()
        assert box is not None
        boxes.append((round(box["x"], 1), round(box["y"], 1)))
        time.sleep(0.05)
    select(page, "Speed", "1x")
    wait_for(lambda: dash.loop.speed == 1.0, 60, "1x to reach the loop")
    assert len(boxes) > 20
    assert len(set(boxes)) == 1, sorted(set(boxes))


def test_reset_returns_to_the_initial_state(page, dash):
    wait_for(lambda: flight(dash).t > 1.5, 120, "the run to get going")
    epoch = dash.loop.epoch
    page.get_by_role("button", name="Reset", exact=True).click()
    wait_for(lambda: dash.loop.epoch > epoch, 120, "the reset to reach the loop")
    wait_for(lambda: flight(dash).trace.n > 0, 60, "the run to restart")
    with dash.loop._lock:  # the trace restarted at t = 0 from the preset's initial state
        sim = flight(dash)
        first = sim.trace.data[0].copy()
        assert sim.trace.n == sim.k
    assert first[S.COL["t"]] == 0.0
    from stviz.app.scene import framing

    path = dash.loop.preset.build_reference().path(100)
    _, centre = framing(np.vstack([path, dash.loop.preset.initial.position]))
    client = next(iter(dash.server.get_clients().values()))  # the page reports the framed camera back
    wait_for(lambda: np.linalg.norm(client.camera.look_at - centre) < 1.0, 60, "the camera framing the path")
    np.testing.assert_array_equal(
        first[[S.COL["x"], S.COL["y"], S.COL["z"]]], dash.loop.preset.initial.position
    )
    assert dash.loop.playing


def test_two_viewers_see_the_same_run(page, dash, browser):
    other = browser.new_page(viewport={"width": 1200, "height": 800})
    other.set_default_timeout(90_000)  # its first click took 15-30 s here (software WebGL)
    other.goto(dash.url)
    other.get_by_text("Controller", exact=True).wait_for(timeout=60_000)
    select(other, "Speed", "2x")
    wait_for(lambda: dash.loop.speed == 2.0, 120, "the second viewer's speed change")
    # the first viewer's control shows what the second one chose
    wait_for(lambda: page.get_by_label("Speed", exact=True).input_value() == "2x", 120, "viewer 1 to see 2x")
    assert len(dash.server.get_clients()) >= 2
    select(page, "Speed", "1x")
    other.close()


def test_compare_mode_flies_the_paper_pd_the_pid_and_super_twisting(page, dash):
    page.get_by_label("Compare mode", exact=True).check()
    three = ["pd", "super-twisting", "pid"]
    wait_for(lambda: [f.name for f in dash.loop.flights] == three, 120, "three flights")
    wait_for(lambda: set(dash._vehicles) == set(three), 120, "three vehicles in the scene")
    assert dash.server.scene._handle_from_node_name.get("/vehicles/pid") is not None
    for n in three:  # each vehicle labelled, and the legend names it with its colour
        assert dash.server.scene._handle_from_node_name.get(f"/vehicles/{n}/label") is not None
    wait_for(lambda: all(n in dash.legend_md.content for n in three), 30, "the legend")
    assert "**pid** purple" in dash.legend_md.content and "**pd** red" in dash.legend_md.content
    wait_for(lambda: flight(dash).t > 6.0, 120, "the comparison to fly a while")
    wait_for(
        lambda: all(f"| {n} | x" in dash.analysis_md.content for n in three), 120, "metrics for every one"
    )
    page.get_by_text("tracking error e_x (m)").first.scroll_into_view_if_needed()
    time.sleep(1.0)
    dismiss_webgl_notice(page)
    page.screenshot(path=str(SCREENSHOTS / "compare.png"))
    page.get_by_label("Compare mode", exact=True).uncheck()
    wait_for(lambda: len(dash.loop.flights) == 1, 120, "back to one flight")


def test_no_stale_run_finished_notice_after_compare_mode_is_ticked(page, dash):
    """The issue's case: a run finishes, Compare mode starts a new comparison; nothing says finished."""
    select(page, "Speed", "20x")
    wait_for(lambda: all(f.sim.status == "finished" for f in dash.loop.flights), 120, "the run to finish")
    page.get_by_text("run finished at t =").first.wait_for(timeout=60_000)
    select(page, "Speed", "1x")
    page.get_by_label("Compare mode", exact=True).check()
    wait_for(
        lambda: len(dash.loop.flights) > 1 and dash.loop.playing and flight(dash).t > 2.0,
        120,
        "the comparison",
    )
    wait_for(
        lambda: page.get_by_text("run finished").count() == 0, 30, "the stale notice to go from the page"
    )
    assert "finished" not in dash.notice_md.content
    page.get_by_label("Compare mode", exact=True).uncheck()
    wait_for(lambda: len(dash.loop.flights) == 1, 120, "back to one flight")


def test_divergence_pauses_with_a_visible_notice_and_reset_recovers(page, dash):
    page.get_by_role("button", name="Reset", exact=True).click()
    set_slider(page, "k1 (1/s³)", 5.0)  # k2 k3 = 2.25 < 5: not Hurwitz
    select(page, "Speed", "20x")
    wait_for(lambda: flight(dash).status == "diverged", 90, "the unstable run to diverge")
    assert not dash.loop.playing
    page.get_by_text("diverged at t =").first.wait_for(timeout=30_000)
    set_slider(page, "k1 (1/s³)", 0.9)
    wait_for(lambda: dash.loop.preset.super_twisting.x.k1 == 0.9, 120, "k1 restored")
    page.get_by_role("button", name="Reset", exact=True).click()
    wait_for(lambda: flight(dash).status == "running" and dash.loop.playing, 120, "reset to recover")
    select(page, "Speed", "1x")


def test_exported_preset_runs_from_the_command_line(page, dash, tmp_path):
    epoch = dash.loop.epoch  # a run in progress: the export holds the flight since its reset
    page.get_by_role("button", name="Reset", exact=True).click()
    wait_for(lambda: dash.loop.epoch > epoch and flight(dash).t > 0.5, 120, "a run in progress")
    set_slider(page, "g2 (m/s⁵)", 20.0)
    wait_for(lambda: dash.loop.preset.super_twisting.x.g2 == 20.0, 120, "g2 to reach the sim")
    with page.expect_download(timeout=30_000) as dl:
        page.get_by_role("button", name="Download preset (.toml)").click()
    path = tmp_path / "exported.toml"
    dl.value.save_as(path)
    exported = load_preset(str(path))  # a change made mid-run is a timed event on the run's start
    assert exported.super_twisting.x.g2 == 20.0 or ("super_twisting.x.g2", 20.0) in [
        (e.key, e.value) for e in exported.events
    ]
    res = run_cli("run", "--preset", str(path), "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["controller"] == dash.loop.primary


def test_run_csv_and_playback_downloads(page, dash, tmp_path):
    wait_for(lambda: flight(dash).t > 1.0, 120, "some flight to export")
    with page.expect_download(timeout=30_000) as dl:
        page.get_by_role("button", name="Download run (.csv)").click()
    csv = tmp_path / dl.value.suggested_filename
    dl.value.save_as(csv)
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "x", "y", "z"]
    with page.expect_download(timeout=60_000) as dl:
        page.get_by_role("button", name="Save playback (.html)").click()
    html = tmp_path / "flight.html"
    dl.value.save_as(html)
    text = html.read_text()
    assert "__VISER_EMBED_DATA__" in text and len(text) > 50_000


def upload(page, path) -> None:
    with page.expect_file_chooser() as chooser:
        page.get_by_role("button", name="Upload preset (.toml)").click()
    chooser.value.set_files(str(path))


def test_uploaded_presets_are_toml_only_and_size_limited(page, dash, tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (400 * 1024))
    upload(page, big)
    page.get_by_text("larger than 256 KiB").first.wait_for()
    code = tmp_path / "evil.toml"
    code.write_text('name = "x"\n__import__("os").system("touch /tmp/stviz-pwned")\n')
    upload(page, code)
    page.get_by_text("not valid TOML").first.wait_for()
    import os

    assert not os.path.exists("/tmp/stviz-pwned")
    good = tmp_path / "mine.toml"
    good.write_text('name = "../../etc/passwd"\ndescription = "a name, not a path"\n[vehicle]\nmass = 1.3\n')
    upload(page, good)
    wait_for(lambda: dash.loop.preset.vehicle.mass == 1.3, 120, "the uploaded preset to load")
    assert dash.loop.preset.name == "../../etc/passwd"  # kept as a label, never opened
    dash.loop.post(LoadPreset(load_preset("paper-sim")))
