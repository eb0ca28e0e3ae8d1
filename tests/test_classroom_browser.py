"""``stviz serve --classroom`` in real headless Chromium: the teacher steers, the class only watches.

Two browser contexts (two cookie jars, as two machines in a room) and a raw websocket client
speaking viser's own message format. The refusal is the server's: one test gives the class
page working controls (not disabled) and checks that its click changes nothing.
"""

from __future__ import annotations

import msgspec
import pytest
import viser
from websockets.sync.client import connect

from stviz.app.dashboard import Dashboard
from stviz.presets import load_preset, with_fields
from tests.browser import free_port, wait_for

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dash():
    preset = with_fields(load_preset("paper-sim"), {"sim.duration": 900.0})  # flies through the module
    d = Dashboard(preset, "127.0.0.1", free_port(), classroom=True)
    d.start()
    yield d
    d.stop()


def open_view(browser, url: str):
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    page = ctx.new_page()
    page.set_default_timeout(90_000)
    page.goto(url)
    page.get_by_text("Controller", exact=True).wait_for(timeout=90_000)
    return ctx, page


def teacher_url(dash) -> str:
    return f"{dash.url}/?token={dash.classroom.token}"


def pause_button(page):
    return page.get_by_role("button", name="Pause", exact=True)


def sim_t(dash) -> float:
    return dash.loop.flights[0].sim.t


def test_the_token_is_long_and_only_the_teacher_url_sets_the_cookie(dash):
    import urllib.request

    assert len(dash.classroom.token) >= 22  # token_urlsafe(32): 43 characters, 256 bits
    with urllib.request.urlopen(f"{dash.url}/?token=wrong") as r:
        assert r.headers.get("Set-Cookie") is None
    with urllib.request.urlopen(f"{dash.url}/") as r:
        assert r.headers.get("Set-Cookie") is None
    with urllib.request.urlopen(teacher_url(dash)) as r:
        assert dash.classroom.token in r.headers["Set-Cookie"]
        assert "HttpOnly" in r.headers["Set-Cookie"]


def test_a_class_page_with_working_buttons_still_cannot_pause(dash, browser):
    """Not the hidden button: the class page's Pause is enabled here, clicked, and refused by the server."""
    dash.classroom.lock_class_controls = False
    ctx, page = open_view(browser, dash.url)
    try:
        wait_for(lambda: dash.loop.playing and sim_t(dash) > 0.5, 60, "the run to be flying")
        refused = dash.classroom.refused
        assert pause_button(page).is_enabled()
        pause_button(page).click()
        wait_for(lambda: dash.classroom.refused > refused, 60, "the server to refuse the class's click")
        t = sim_t(dash)
        wait_for(lambda: sim_t(dash) > t + 1.0, 60, "the run to go on")
        assert dash.loop.playing
        assert not any(type(i).__name__ == "Pause" for i in dash.loop.applied)
    finally:
        dash.classroom.lock_class_controls = True
        ctx.close()


def test_teacher_pauses_for_everyone_and_the_class_sees_it_with_its_controls_locked(dash, browser):
    tctx, teacher = open_view(browser, teacher_url(dash))
    cctx, room = open_view(browser, dash.url)
    try:
        room.get_by_text("Class view").first.wait_for()
        wait_for(lambda: pause_button(room).is_disabled(), 60, "the class page's Pause to be disabled")
        assert (
            room.get_by_text("Download preset (.toml)").count() == 0
            or not room.get_by_text("Download preset (.toml)").first.is_visible()
        )
        assert pause_button(teacher).is_enabled()
        wait_for(lambda: dash.loop.playing, 30, "the run to be playing")
        pause_button(teacher).click()
        wait_for(lambda: not dash.loop.playing, 60, "the teacher's Pause to pause the run")
        room.get_by_text("paused").first.wait_for(timeout=60_000)  # the class's status line says so
        t = sim_t(dash)
        teacher.get_by_role("button", name="Play", exact=True).click()
        wait_for(lambda: dash.loop.playing and sim_t(dash) > t, 60, "the teacher's Play")
    finally:
        tctx.close()
        cctx.close()


def _raw_client(dash, cookie: str | None):
    headers = {"Cookie": cookie} if cookie else None
    ws = connect(
        f"ws://127.0.0.1:{dash.port}",
        subprotocols=[f"viser-v{viser.__version__}"],
        additional_headers=headers,
        open_timeout=30,
    )
    camera = {
        "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, -10.0, 5.0],
        "fov": 1.0, "near": 0.01, "far": 1000.0, "image_height": 480, "image_width": 640,
        "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0],
    }  # fmt: skip
    ws.send(msgspec.msgpack.encode(camera))  # viser counts a client as connected after its camera
    return ws


def _set_k1(ws, dash, value: float) -> None:
    uuid = dash.sliders["super_twisting.x.k1"]._impl.uuid
    ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}}))


def test_a_raw_websocket_client_without_the_token_cannot_change_a_gain(dash):
    k1 = dash.loop.preset.super_twisting.x.k1
    refused = dash.classroom.refused
    with _raw_client(dash, None) as ws:
        _set_k1(ws, dash, 1.7)
        wait_for(lambda: dash.classroom.refused > refused, 30, "the server to refuse the raw client")
    assert dash.loop.preset.super_twisting.x.k1 == k1
    assert dash.sliders["super_twisting.x.k1"].value == k1  # viser's own state did not move either
    with _raw_client(dash, f"{dash.classroom.cookie_name}=not-the-token") as ws:
        _set_k1(ws, dash, 1.7)
        wait_for(lambda: dash.classroom.refused > refused + 1, 30, "a wrong cookie refused too")
    assert dash.loop.preset.super_twisting.x.k1 == k1
    # the same message with the teacher's cookie does change it: the refusal above is the token's
    with _raw_client(dash, f"{dash.classroom.cookie_name}={dash.classroom.token}") as ws:
        _set_k1(ws, dash, 1.7)
        wait_for(lambda: dash.loop.preset.super_twisting.x.k1 == 1.7, 30, "the teacher's k1 to apply")
        _set_k1(ws, dash, k1)
        wait_for(lambda: dash.loop.preset.super_twisting.x.k1 == k1, 30, "k1 back")
