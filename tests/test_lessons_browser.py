"""The built-in lessons in headless Chromium: they open, step forward and back, show their captions."""

from __future__ import annotations

import pytest

from stviz.app.dashboard import Dashboard
from stviz.app.loop import SetSpeed
from stviz.lessons import load_lesson
from tests.browser import free_port, wait_for

pytestmark = pytest.mark.slow


def first_words(step) -> str:
    """A phrase of the step's caption as the page shows it (its first bold words)."""
    return step.caption.split("**")[1]


def flown(dash) -> tuple[str, ...]:
    return tuple(sorted(f.name for f in dash.loop.flights))


@pytest.mark.parametrize("name", ["pd-vs-super-twisting", "chattering", "gains-and-conditions"])
def test_a_lesson_opens_steps_forward_and_back_and_shows_its_captions(browser, name):
    lesson = load_lesson(name)
    dash = Dashboard(lesson.steps[0].preset, "127.0.0.1", free_port(), lesson=lesson)
    dash.start()
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.set_default_timeout(90_000)
    try:
        page.goto(dash.url)
        page.get_by_text(f"{lesson.title}: step 1 of {len(lesson.steps)}").wait_for()
        page.get_by_text(first_words(lesson.steps[0])).first.wait_for()
        wait_for(
            lambda: flown(dash) == tuple(sorted(lesson.steps[0].controllers)), 60, "step 1's controllers"
        )
        page.get_by_role("button", name="Next", exact=True).click()
        page.get_by_text(f"{lesson.title}: step 2 of {len(lesson.steps)}").wait_for()
        page.get_by_text(first_words(lesson.steps[1])).first.wait_for()
        wait_for(
            lambda: flown(dash) == tuple(sorted(lesson.steps[1].controllers)), 60, "step 2's controllers"
        )
        page.keyboard.press("ArrowRight")  # the teacher's key for the next step
        page.get_by_text(f"{lesson.title}: step 3 of {len(lesson.steps)}").wait_for()
        wait_for(lambda: dash.loop.preset.events == lesson.steps[2].preset.events, 60, "step 3's settings")
        page.get_by_role("button", name="Back", exact=True).click()
        page.get_by_text(f"{lesson.title}: step 2 of {len(lesson.steps)}").wait_for()
        page.get_by_role("button", name="Back", exact=True).click()
        page.get_by_text(f"{lesson.title}: step 1 of {len(lesson.steps)}").wait_for()
        wait_for(lambda: flown(dash) == tuple(sorted(lesson.steps[0].controllers)), 60, "step 1 again")
        assert dash.loop.playing and dash.loop.preset.matched == lesson.steps[0].preset.matched
    finally:
        page.close()
        dash.stop()


def test_a_step_with_a_gust_flies_it_in_the_dashboard():
    """Step 4 of the first lesson: the timed event reaches the flights at 15 s."""
    lesson = load_lesson("pd-vs-super-twisting")
    dash = Dashboard(lesson.steps[0].preset, "127.0.0.1", free_port(), lesson=lesson)
    dash.start()
    try:
        dash.lesson_panel.go(3)
        dash.loop.post(SetSpeed(20.0))
        wait_for(lambda: dash.loop.flights[0].sim.t > 16.0, 120, "the run past the gust")
        assert all(f.sim.preset.matched.amplitude == 0.2 for f in dash.loop.flights)
        exported = dash.loop.export_preset()
        assert [(e.t, e.key) for e in exported.events] == [(15.0, "matched.amplitude")]
    finally:
        dash.stop()
