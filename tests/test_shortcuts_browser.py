"""The teacher's keyboard shortcuts in real headless Chromium: space plays / pauses, R resets.

With or without a lesson; never while typing in a field, never as a second click of a focused
button; in a classroom, a class page's key is refused by the server (and disabled on its page).
And a lesson's timed event shows in the page when it fires.
"""

from __future__ import annotations

import re

import pytest

from stviz.app.dashboard import Dashboard
from stviz.app.loop import Pause, Play, Reset, SetSpeed
from stviz.lessons import load_lesson
from stviz.presets import load_preset, with_fields
from tests.browser import free_port, number_input_of, open_page, wait_for

pytestmark = pytest.mark.slow


def long_run():
    return with_fields(load_preset("paper-sim"), {"sim.duration": 900.0})  # never finishes in a test


def sim_t(dash) -> float:
    return dash.loop.flights[0].sim.t


def status(page, state: str):
    """The status line saying ``state`` (``playing`` / ``paused``)."""
    return page.get_by_text(re.compile(rf"· {state} · speed")).first


def run_intents(dash, since: int) -> list[str]:
    """The Play / Pause / Reset intents the loop applied after the first ``since``."""
    kinds = (Play, Pause, Reset)
    return [type(i).__name__ for i in list(dash.loop.applied)[since:] if isinstance(i, kinds)]


def test_space_plays_and_pauses_and_r_resets_without_a_lesson(browser):
    dash = Dashboard(long_run(), "127.0.0.1", free_port())
    dash.start()
    page = open_page(browser, dash.url, 1400, 900)
    try:
        page.get_by_text("Controller", exact=True).wait_for()
        wait_for(lambda: dash.loop.playing and sim_t(dash) > 0.5, 90, "the run to be flying")
        status(page, "playing").wait_for()
        page.keyboard.press("Space")
        status(page, "paused").wait_for()
        assert not dash.loop.playing
        page.keyboard.press("Space")
        status(page, "playing").wait_for()
        assert dash.loop.playing

        mark = len(dash.loop.applied)
        seed = page.get_by_label("Seed", exact=True)
        seed.click()
        seed.press("Space")  # typed into a number box: not a shortcut
        seed.press("r")
        page.get_by_text("Controller", exact=True).click()  # focus leaves the box
        wait_for(lambda: sim_t(dash) > 3.0, 90, "the run past 3 s")
        play = page.get_by_role("button", name="Play", exact=True)
        play.click()  # the focused button: space must not click it again
        page.keyboard.press("Space")
        page.keyboard.press("r")
        wait_for(lambda: "Reset" in run_intents(dash, mark), 90, "the R key's reset")
        page.get_by_text(re.compile(r"\*?0\.00 s\*? of 900 s · paused")).first.wait_for()
        assert sim_t(dash) < 0.5 and not dash.loop.playing
        # in order: the button's Play, space's Pause, R's Reset; nothing from the keys typed in the box
        assert run_intents(dash, mark) == ["Play", "Pause", "Reset"]
    finally:
        page.close()
        dash.stop()


def test_in_a_classroom_only_the_teachers_keys_steer(browser):
    dash = Dashboard(long_run(), "127.0.0.1", free_port(), classroom=True)
    dash.classroom.lock_class_controls = False  # the class page's keys left live: the refusal is the server's
    dash.start()
    room = open_page(browser, dash.url, 1200, 800)
    teacher = None
    try:
        room.get_by_text("Class view").first.wait_for()
        wait_for(lambda: dash.loop.playing and sim_t(dash) > 0.5, 90, "the run to be flying")
        mark, refused = len(dash.loop.applied), dash.classroom.refused
        room.keyboard.press("Space")
        wait_for(lambda: dash.classroom.refused > refused, 60, "the server to refuse the class's key")
        t = sim_t(dash)
        wait_for(lambda: sim_t(dash) > t + 1.0, 60, "the run to go on")
        assert dash.loop.playing and run_intents(dash, mark) == []

        dash.classroom.lock_class_controls = True
        for client in dash.server.get_clients().values():
            dash.classroom.lock(client)  # as each class page is locked when it connects
        room.keyboard.press("Control+K")  # viser's command palette: the shortcuts shown disabled
        command = room.get_by_role("button", name="Play / pause").first
        command.wait_for()
        wait_for(
            lambda: command.is_disabled(),
            60,
            "the class page's play / pause command disabled",
        )
        room.keyboard.press("Escape")

        teacher = open_page(browser, f"{dash.url}/?token={dash.classroom.token}", 1200, 800)
        teacher.get_by_text("Controller", exact=True).wait_for()
        teacher.keyboard.press("Space")
        wait_for(lambda: not dash.loop.playing, 60, "the teacher's space to pause the run")
        status(room, "paused").wait_for()  # for everyone
        assert run_intents(dash, mark) == ["Pause"]
    finally:
        room.close()
        if teacher is not None:
            teacher.close()
        dash.stop()


def test_a_lessons_timed_gust_shows_in_its_slider_and_caption_when_it_fires(browser):
    """Step 4 of the first lesson: at 15 s the matched torque goes to 0.2 N m; the page shows it."""
    lesson = load_lesson("pd-vs-super-twisting")
    dash = Dashboard(lesson.steps[0].preset, "127.0.0.1", free_port(), lesson=lesson)
    dash.start()
    page = open_page(browser, dash.url, 1400, 900)
    try:
        page.get_by_text(f"{lesson.title}: step 1 of").wait_for()
        dash.lesson_panel.go(3)
        page.get_by_text(f"{lesson.title}: step 4 of").wait_for()
        box = number_input_of(page, "matched τ (N m)")
        start = dash.loop.preset.matched.amplitude
        assert start < 0.2
        wait_for(lambda: float(box.input_value()) == start, 60, "the slider at the step's start value")
        assert page.get_by_text("(now in force)").count() == 0
        dash.loop.post(SetSpeed(10.0))
        wait_for(lambda: float(box.input_value()) == 0.2, 120, "the slider to show the gust")
        assert dash.loop.flights[0].sim.t >= 15.0
        page.get_by_text("(now in force)").first.wait_for()
        page.keyboard.press("Space")  # paused, so that at 10x the gust does not fire again at once
        page.keyboard.press("r")  # reset: the gust is pending again
        wait_for(lambda: float(box.input_value()) == start, 60, "the slider back at the start value")
        page.get_by_text("(now in force)").first.wait_for(state="detached")
    finally:
        page.close()
        dash.stop()
