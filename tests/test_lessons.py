"""Lessons: the built-in ones load, every claim their captions make holds when flown, bad files are one line."""

from __future__ import annotations

import dataclasses

import pytest

from stviz.control import REGISTRY
from stviz.lessons import Claim, LessonError, builtin_lessons, check_step, load_lesson
from tests.conftest import run_cli

NAMED = ("pd-vs-super-twisting", "chattering", "gains-and-conditions")
STEPS = [(name, i) for name in NAMED for i in range(len(load_lesson(name).steps))]


def test_the_three_named_lessons_are_built_in_with_captions_and_claims():
    assert set(NAMED) <= set(builtin_lessons())
    titles = {load_lesson(n).title for n in NAMED}
    assert titles == {
        "PD vs super-twisting",
        "chattering: sign, tanh, super-twisting",
        "gains and the conditions",
    }
    for name in NAMED:
        lesson = load_lesson(name)
        assert len(lesson.steps) >= 3
        for step in lesson.steps:
            assert len(step.caption.strip()) > 80 and step.claims, (name, step.title)
        assert any(step.preset.events for step in lesson.steps), f"{name}: no step with a timed event"


@pytest.mark.slow
@pytest.mark.parametrize(("name", "index"), STEPS, ids=[f"{n}-{i + 1}" for n, i in STEPS])
def test_every_claim_of_every_step_holds_when_flown(name, index):
    step = load_lesson(name).steps[index]
    results = check_step(step)
    assert len(results) == len(step.claims)
    failed = [(r.claim.describe(), r.detail) for r in results if not r.holds]
    assert not failed, failed


@pytest.mark.slow
def test_a_claim_turned_round_fails():
    """The checker can say no: the paper's comparison with PD and super-twisting swapped."""
    step = load_lesson("pd-vs-super-twisting").steps[0]
    (claim,) = step.claims
    wrong = dataclasses.replace(step, claims=(Claim(claim.than, claim.lower, factor=1.0, start=claim.start),))
    (result,) = check_step(wrong)
    assert not result.holds and "vs" in result.detail
    unstable = dataclasses.replace(step, claims=(Claim(diverges="pd"),))
    assert not check_step(unstable)[0].holds


def test_the_gust_event_of_a_step_is_the_preset_events_machinery():
    step = load_lesson("pd-vs-super-twisting").steps[3]
    (event,) = step.preset.events
    assert (event.t, event.key, event.value) == (15.0, "matched.amplitude", 0.2)
    # a step without a preset starts from the previous step's settings, its events not carried over
    later = load_lesson("pd-vs-super-twisting").steps[2]
    assert later.preset.matched.amplitude == 0.1 and not later.preset.events


BAD = [
    ('title = "x"\n', "steps: expected at least one [[steps]] entry"),
    ('[[steps]]\ncontrollers = ["pd"]\n', "steps[0].preset: missing"),
    ('[[steps]]\npreset = "paper-sim"\ncontrollers = ["pdd"]\n', "steps[0].controllers: unknown controller 'pdd'"),
    ('[[steps]]\npreset = "paper-sim"\ncolour = 1\n', "steps[0].colour: unknown key"),
    ('[[steps]]\npreset = "nope"\n', "steps[0].preset: --preset: unknown preset 'nope'"),
    ('[[steps]]\npreset = "paper-sim"\nevents = [{ t = 99.0, key = "wind.speed", value = 1.0 }]\n',
     "events[0].t: 99 s is beyond the run"),
    ('[[steps]]\npreset = "paper-sim"\nchanges = { "vehicle.mass" = -1.0 }\n', "vehicle.mass"),
    ('[[steps]]\npreset = "paper-sim"\ncontrollers = ["pd"]\n[[steps.claims]]\nlower = "pid"\nthan = "pd"\n',
     "steps[0].claims[0].lower: expected one of this step's controllers"),
    ('[[steps]]\npreset = "paper-sim"\n[[steps.claims]]\nverdict = "fine"\n', "steps[0].claims[0].verdict"),
    ("[[steps]\n", "not valid TOML"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "message"), BAD, ids=[m[:30] for _, m in BAD])
def test_a_bad_lesson_is_one_line_naming_the_file_and_field(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(LessonError) as err:
        load_lesson(str(path))
    line = str(err.value)
    assert "\n" not in line and str(path) in line and message in line, line


def test_the_cli_lists_lessons_and_refuses_a_bad_one_with_exit_2(tmp_path):
    res = run_cli("lessons")
    assert res.returncode == 0, res.stderr
    for name in NAMED:
        assert name in res.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text('[[steps]]\npreset = "paper-sim"\ncontrollers = ["pdd"]\n')
    res = run_cli("serve", "--lesson", str(bad), "--port", "1")
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"stviz: error: {bad}: steps[0].controllers: unknown controller 'pdd' "
        f"(expected: {', '.join(REGISTRY)})"
    ]
