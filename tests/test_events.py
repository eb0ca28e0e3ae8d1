"""Timed events (``[[events]]``): a preset carries mid-run changes, and a run flies them bit for bit.

An event at t applies before control step k = round(t / T): the run keeps its first k rows and
flies the change from row k on, as the dashboard does with a change made while step k is next.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stviz import kernel
from stviz.app.loop import (
    LoadPreset,
    Pause,
    Play,
    Reset,
    SetCompare,
    SetController,
    SetField,
    SimLoop,
)
from stviz.errors import UserError
from stviz.presets import Event, PresetError, load_preset, parse_toml, preset_from_dict, to_toml, with_fields
from stviz.results import run_many
from stviz.sim import COL, FINISHED, RUNNING, Simulation
from tests.conftest import run_cli

GUST = """
[[events]]
t = 12.004
key = "super_twisting.x.g1"
value = 25.0

[[events]]
t = 15.0
key = "matched.amplitude"
value = 0.2
"""


def paper_sim_with(events: str) -> str:
    return to_toml(load_preset("paper-sim")) + events


def load_text(text: str, tmp_path, name: str = "events.toml"):  # type: ignore[no-untyped-def]
    path = tmp_path / name
    path.write_text(text)
    return load_preset(str(path)), path


def fly(sim: Simulation, changes: dict[int, object]) -> np.ndarray:
    """Step ``sim`` to its end, calling ``changes[k](sim)`` just before step k."""
    while sim.status == RUNNING:
        if sim.k in changes:
            changes[sim.k](sim)  # type: ignore[operator]
        sim.step()
    return sim.trace.data


# --- the core: Simulation applies events at their step --------------------------------
def test_a_hand_written_event_flies_as_the_change_made_by_hand_at_its_step(tmp_path, paper_sim):
    preset, _ = load_text(paper_sim_with(GUST), tmp_path)
    assert [e.step(0.01) for e in preset.events] == [1200, 1500]  # 12.004 s rounds to step 1200
    with_events = Simulation(preset, "super-twisting")
    with_events.run()

    g1 = with_fields(paper_sim, {"super_twisting.x.g1": 25.0})
    gust = with_fields(g1, {"matched.amplitude": 0.2})

    def by_hand(at_gain: int, at_gust: int) -> np.ndarray:
        return fly(
            Simulation(paper_sim, "super-twisting"),
            {at_gain: lambda s: s.set_gains(g1.gains), at_gust: lambda s: s.set_disturbances(gust)},
        )

    ours = with_events.trace.data
    assert np.array_equal(ours, by_hand(1200, 1500))  # bit for bit
    plain = Simulation(paper_sim, "super-twisting")
    plain.run()
    # the same up to the event's step, different from that step's control on: the event is what changed it
    assert np.array_equal(ours[:1200], plain.trace.data[:1200])
    assert not np.array_equal(ours[1200], plain.trace.data[1200])
    assert not np.array_equal(ours, by_hand(1201, 1500))  # one step late is another flight
    assert not np.array_equal(ours, by_hand(1200, 1501))


def test_reset_flies_the_events_again_from_the_start(tmp_path):
    preset, _ = load_text(paper_sim_with(GUST), tmp_path)
    sim = Simulation(preset, "super-twisting")
    sim.run()
    first = sim.trace.data.copy()
    assert sim.preset.matched.amplitude == 0.2 and sim.gains.super_twisting.x.g1 == 25.0
    sim.reset()
    assert sim.preset.matched.amplitude == 0.05 and sim.gains.super_twisting.x.g1 == 15.37
    sim.run()
    assert np.array_equal(sim.trace.data, first)


def test_wind_speed_rescales_the_same_realisation_and_compared_runs_stay_apart(tmp_path):
    outdoor = load_preset("paper-outdoor")  # Dryden wind
    text = to_toml(outdoor) + '\n[[events]]\nt = 10.0\nkey = "wind.speed"\nvalue = 6.0\n'
    preset, _ = load_text(text, tmp_path)
    flown = run_many(preset, ["pd", "super-twisting"], analysis=False)  # one shared series, two runs
    for r in flown:
        series = outdoor.build_disturbances()

        def rescale(s, series=series):  # type: ignore[no-untyped-def]
            s.set_disturbances(outdoor, dataclasses.replace(series, wind_speed=6.0))

        by_hand = fly(Simulation(outdoor, r.controller, series=series), {1000: rescale})
        assert np.array_equal(r.sim.trace.data, by_hand), r.controller
        wind, n = r.sim.trace["wind_x"], r.sim.trace.n
        assert np.array_equal(wind[:1000], outdoor.wind.speed * series.wind_unit[:1000, 0])
        assert np.array_equal(wind[1000:], 6.0 * series.wind_unit[1000:n, 0])  # the same gusts, rescaled


def test_a_controller_event_switches_controller_with_its_state_from_zero(tmp_path, paper_sim):
    text = paper_sim_with('[[events]]\nt = 8.0\nkey = "controller"\nvalue = "pd"\n')
    preset, _ = load_text(text, tmp_path)
    sim = Simulation(preset, "super-twisting")
    sim.run()
    by_hand = fly(Simulation(paper_sim, "super-twisting"), {800: lambda s: s.set_controller("pd")})
    assert np.array_equal(sim.trace.data, by_hand) and sim.controller_name == "pd"
    plain = Simulation(paper_sim, "super-twisting")
    plain.run()
    assert not np.array_equal(sim.trace.data, plain.trace.data)


def test_events_round_trip_through_toml(tmp_path):
    text = paper_sim_with(
        GUST
        + '\n[[events]]\nt = 20\nkey = "wind.model"\nvalue = "gust"\n'
        + '\n[[events]]\nt = 21.5\nkey = "wind.speed"\nvalue = 3\n'  # an integer for a float field
        + '\n[[events]]\nt = 22.0\nkey = "super_twisting.y.L"\nvalue = 20.0\n'
    )
    preset, _ = load_text(text, tmp_path)
    assert preset.events[3] == Event(21.5, "wind.speed", 3.0)  # kept as the field holds it
    again = preset_from_dict(parse_toml(to_toml(preset), "again.toml"), "again.toml")
    assert again == preset and again.events == preset.events
    assert to_toml(again) == to_toml(preset)
    assert "[[events]]" not in to_toml(load_preset("paper-sim"))  # no events, no table


def test_set_overrides_the_start_and_the_events_still_apply(tmp_path):
    _, path = load_text(paper_sim_with(GUST), tmp_path)
    p = load_preset(str(path), ["super_twisting.x.g2=20"])
    assert p.super_twisting.x.g2 == 20.0 and len(p.events) == 2


BAD = [
    (
        '[[events]]\nt = 1.0\nkey = "vehicle.mass"\nvalue = 1.3\n',
        "events[0].key",
        "cannot change during a run",
    ),
    ('[[events]]\nt = 1.0\nkey = "sim.dt"\nvalue = 0.002\n', "events[0].key", "cannot change during a run"),
    ('[[events]]\nt = 1.0\nkey = "initial.position"\nvalue = [0, 0, 1]\n', "events[0].key", "cannot change"),
    ('[[events]]\nt = 1.0\nkey = "reference.final_time"\nvalue = 20.0\n', "events[0].key", "cannot change"),
    ('[[events]]\nt = 1.0\nkey = "wind.nope"\nvalue = 1.0\n', "events[0].key", "unknown key 'nope'"),
    ('[[events]]\nt = 1.0\nkey = "wind"\nvalue = 1.0\n', "events[0].key", "is a table"),
    ("[[events]]\nt = 1.0\nkey = 3\nvalue = 1.0\n", "events[0].key", "expected a dotted preset key"),
    (
        '[[events]]\nt = 1.0\nkey = "wind.speed"\nvalue = "strong"\n',
        "events[0].value",
        "wind.speed: expected a number",
    ),
    (
        '[[events]]\nt = 1.0\nkey = "wind.speed"\nvalue = -1.0\n',
        "events[0].value",
        "wind.speed: must be >= 0",
    ),
    ('[[events]]\nt = 1.0\nkey = "wind.model"\nvalue = "tornado"\n', "events[0].value", "is not one of"),
    ('[[events]]\nt = 1.0\nkey = "super_twisting.x.k1"\nvalue = 5.0\n', "events[0].value", "not Hurwitz"),
    ('[[events]]\nt = -0.5\nkey = "wind.speed"\nvalue = 1.0\n', "events[0].t", "must be >= 0"),
    ('[[events]]\nt = nan\nkey = "wind.speed"\nvalue = 1.0\n', "events[0].t", "finite"),
    ('[[events]]\nt = 40.0\nkey = "wind.speed"\nvalue = 1.0\n', "events[0].t", "beyond the run"),
    ('[[events]]\nt = "soon"\nkey = "wind.speed"\nvalue = 1.0\n', "events[0].t", "expected a number"),
    ('[[events]]\nt = 1.0\nkey = "wind.speed"\n', "events[0].value", "missing"),
    ('[[events]]\nt = 1.0\nkey = "wind.speed"\nvalue = 1.0\nwhen = 2\n', "events[0].when", "unknown key"),
    ("[events]\nt = 1.0\n", "events", "expected an array of tables"),
    (
        '[[events]]\nt = 1.0\nkey = "wind.speed"\nvalue = 1.0\n\n[[events]]\nt = 2.0\nkey = "pd.x.kp"\nvalue = true\n',
        "events[1].value",
        "pd.x.kp: expected a number",
    ),
]


@pytest.mark.parametrize(("events", "field", "words"), BAD, ids=[f"{f}-{w}" for _, f, w in BAD])
def test_a_bad_event_is_one_line_naming_the_file_the_entry_and_the_field(events, field, words):
    with pytest.raises(PresetError) as err:
        preset_from_dict(parse_toml(paper_sim_with(events), "f.toml"), "f.toml")
    msg = str(err.value)
    assert msg.startswith(f"f.toml: {field}") and words in msg and "\n" not in msg, msg


@pytest.mark.parametrize("which", [0, 13])  # a fixed key, an event past the end
def test_a_bad_event_on_the_command_line_is_exit_2_one_line(which, tmp_path):
    events, field, words = BAD[which]
    path = tmp_path / "bad.toml"
    path.write_text(paper_sim_with(events))
    res = run_cli("run", "--preset", str(path))
    assert res.returncode == 2, res
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"{path}: {field}" in lines[0] and words in lines[0], res.stderr
    assert "Traceback" not in res.stderr


# --- whole-run paths refuse events rather than drop them ---------------------------------
def test_the_batch_kernel_refuses_a_preset_with_events(tmp_path):
    preset, path = load_text(paper_sim_with(GUST), tmp_path)
    with pytest.raises(UserError, match=r"2 timed event\(s\)"):
        kernel.run_preset(preset, "super-twisting")
    with pytest.raises(UserError, match=r"cannot apply"):
        kernel.batch_from_preset(preset, "super-twisting")
    res = run_cli("sweep", "--preset", str(path), "--grid", "g1=5:25:2")
    assert res.returncode == 2 and "stviz sweep cannot apply its 2 timed event(s)" in res.stderr, res
    assert "Traceback" not in res.stderr


def test_stviz_run_flies_events_for_every_controller_and_reports_conditions(tmp_path):
    _, path = load_text(paper_sim_with(GUST), tmp_path)
    res = run_cli("run", "--preset", str(path), "--controller", "pd", "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr  # its gain conditions fly super-twisting with the events too
    flown = np.loadtxt(tmp_path / "out" / "trace.csv", delimiter=",", skiprows=1)
    assert flown[1500, COL["dist_y"]] == pytest.approx(
        0.01 + 0.2 * np.cos(0.2 * 15.0), abs=1e-8
    )  # dist_y after the gust


# --- the dashboard loop records its changes, and the export flies them ---------------------
def play(loop: SimLoop, seconds: float) -> None:
    loop.playing = True
    loop.speed = 1.0
    for _ in range(round(seconds / 0.05)):
        loop.advance(0.05)


def fly_export(loop: SimLoop, tmp_path, controllers: list[str]):  # type: ignore[no-untyped-def]
    """Write the loop's export, load it as ``stviz run`` does and fly it as ``stviz run`` does."""
    path = tmp_path / "exported.toml"
    path.write_text(to_toml(loop.export_preset(), "exported by the test"))
    preset = load_preset(str(path))
    return preset, {r.controller: r.sim for r in run_many(preset, controllers, analysis=False)}


def test_changes_made_mid_run_in_the_loop_are_flown_by_the_export_bit_for_bit(paper_sim, tmp_path):
    loop = SimLoop(paper_sim, "super-twisting")
    play(loop, 3.0)
    loop.post(SetField("super_twisting.x.g1", 22.0))  # a gain
    play(loop, 2.0)
    loop.post(SetField("matched.amplitude", 0.12))  # a disturbance, drawn again
    loop.post(SetField("wind.model", "gust"))
    play(loop, 1.5)
    loop.post(SetField("wind.speed", 4.0))  # the same gusts, stronger
    loop.post(SetField("super_twisting.y.L", 30.0))
    play(loop, 1.0)
    loop.post(SetField("super_twisting.y.L", None))  # back to typed-in g1, g2: two events
    loop.post(SetController("pd"))
    play(loop, 1.0)
    loop.post(SetController("super-twisting"))
    loop.post(SetField("super_twisting.x.k2", 1.7))
    play(loop, 2.0)
    loop.post(Pause())
    loop.advance(0.0)
    sim = loop.flights[0].sim
    assert sim.status == RUNNING and sim.k == 1050
    preset, flown = fly_export(loop, tmp_path, ["super-twisting"])
    assert preset.super_twisting.x.g1 == 15.37 and preset.matched.amplitude == 0.05  # the start
    assert [(e.t, e.key) for e in preset.events] == [
        (3.0, "super_twisting.x.g1"),
        (5.0, "matched.amplitude"),
        (5.0, "wind.model"),
        (6.5, "wind.speed"),
        (6.5, "super_twisting.y.L"),
        (7.5, "super_twisting.y.g1"),
        (7.5, "super_twisting.y.g2"),
        (7.5, "controller"),
        (8.5, "controller"),
        (8.5, "super_twisting.x.k2"),
    ]
    ours = sim.trace.data
    theirs = flown["super-twisting"].trace.data
    assert np.array_equal(theirs[: len(ours)], ours)  # bit for bit, to where the dashboard paused
    without = Simulation(dataclasses.replace(preset, events=()), "super-twisting")
    without.run()
    assert not np.array_equal(without.trace.data[: len(ours)], ours)  # the events are what makes it equal
    # what stviz run writes is what the dashboard's CSV holds
    res = run_cli("run", "--preset", str(tmp_path / "exported.toml"), "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    lines = (tmp_path / "out" / "trace.csv").read_text().splitlines()
    buf = tmp_path / "dashboard.csv"
    from stviz.results import write_trace_csv

    write_trace_csv(sim, buf)  # the dashboard's "Download run (.csv)" format
    mine = buf.read_text().splitlines()
    assert lines[: len(mine)] == mine


def test_compare_mode_export_flies_every_controller_on_one_realisation(tmp_path):
    loop = SimLoop(load_preset("paper-outdoor"))
    loop.post(SetCompare(True, ("pd", "super-twisting")))
    loop.advance(0.0)
    play(loop, 2.0)
    loop.post(SetField("wind.speed", 5.0))
    loop.post(SetField("pd.x.kp", 1.4))
    play(loop, 2.0)
    loop.post(SetField("matched.frequency", 1.0))
    play(loop, 45.0)  # to the end
    assert all(f.sim.status == FINISHED for f in loop.flights)
    loop.post(SetField("pd.x.kd", 2.0))  # after the end: no flight changes, no event
    loop.advance(0.0)
    preset, flown = fly_export(loop, tmp_path, ["pd", "super-twisting"])
    assert [e.key for e in preset.events] == ["wind.speed", "pd.x.kp", "matched.frequency"]
    for f in loop.flights:
        assert np.array_equal(flown[f.name].trace.data, f.sim.trace.data), f.name


def test_a_reset_starts_the_export_from_the_settings_then(paper_sim, tmp_path):
    loop = SimLoop(paper_sim, "super-twisting")
    play(loop, 1.0)
    loop.post(SetField("super_twisting.x.g2", 20.0))
    play(loop, 1.0)
    loop.post(Reset())
    loop.post(SetField("matched.bias", 0.02))  # before the first step: part of the start, not an event
    play(loop, 1.0)
    loop.post(SetField("super_twisting.x.k3", 1.6))
    play(loop, 1.0)
    preset, flown = fly_export(loop, tmp_path, ["super-twisting"])
    assert preset.super_twisting.x.g2 == 20.0 and preset.matched.bias == 0.02
    assert preset.events == (Event(1.0, "super_twisting.x.k3", 1.6),)
    ours = loop.flights[0].sim.trace.data
    assert np.array_equal(flown["super-twisting"].trace.data[: len(ours)], ours)
    loop.post(Play())
    loop.post(Reset())
    loop.advance(0.0)
    assert loop.export_preset().events == ()


def test_the_loop_flies_a_loaded_preset_without_its_events_and_says_so(tmp_path):
    preset, _ = load_text(paper_sim_with(GUST), tmp_path)
    loop = SimLoop(load_preset("paper-sim"))
    notes: list[tuple[str, str]] = []
    loop.add_listener(lambda kind, text: notes.append((kind, text)))
    loop.post(LoadPreset(preset))
    loop.advance(0.0)
    assert loop.preset.events == () and loop.flights[0].sim.start.events == ()
    assert any(k == "warning" and "2 timed event(s) are not flown here" in t for k, t in notes)
    path, _ = loop.compute_preview()  # the preview flies the settings now: no crash
    assert path.shape[1] == 3
    started = SimLoop(preset)  # stviz serve --preset FILE with events
    assert started.preset.events == ()
