"""The dashboard holds bounded memory whatever a viewer does, and its notices follow the run."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from stviz.app import loop as L
from stviz.app.loop import LiveTrace, LoadPreset, SetCompare, SetField, SimLoop
from stviz.presets import Event, with_fields
from stviz.sim import TRACE_COLUMNS, Simulation


def fly(loop: SimLoop, seconds: float) -> None:
    loop.playing = True
    for _ in range(int(round(seconds / 0.05))):
        loop.advance(0.05)


def heard(loop: SimLoop) -> list[tuple[str, str]]:
    notes: list[tuple[str, str]] = []
    loop.add_listener(lambda kind, text: notes.append((kind, text)))
    return notes


def test_live_trace_is_the_full_trace_row_for_row_for_a_short_run(paper_sim):
    loop = SimLoop(paper_sim, "super-twisting")
    fly(loop, 3.0)
    live = loop.flights[0].sim.trace
    ref = Simulation(paper_sim, "super-twisting")
    for _ in range(live.n):
        ref.step()
    assert live.n == 300 and live.stride == 1
    np.testing.assert_array_equal(live.data, ref.trace.data)


def test_live_trace_past_its_capacity_keeps_the_whole_run_at_a_lower_rate():
    tr = LiveTrace(capacity=8)
    for k in range(100):
        row = np.full(len(TRACE_COLUMNS), float(k))
        tr.append(row)
        assert tr.n <= 8
    t = tr["t"]
    assert tr.stride == 16  # 100 steps in 8 rows: kept every 16th
    np.testing.assert_array_equal(t, np.arange(0, 100, 16)[: tr.n])
    assert t[0] == 0.0 and t[-1] >= 100 - tr.stride  # from the start to the last stride
    tr.clear()
    tr.append(np.zeros(len(TRACE_COLUMNS)))
    assert tr.n == 1 and tr.stride == 1


def test_a_preset_longer_than_the_dashboard_flies_is_refused_naming_the_field(paper_sim):
    loop = SimLoop(paper_sim)
    notes = heard(loop)
    day = with_fields(paper_sim, {"sim.duration": 86400.0})
    loop.post(LoadPreset(day))
    loop.post(SetField("sim.duration", 7200.0))
    loop.apply_pending()
    assert loop.preset.sim.duration == paper_sim.sim.duration
    assert len(notes) == 2 and all(k == "error" and "sim.duration: " in t for k, t in notes)
    assert "86400 s is longer" in notes[0][1] and "7200 s is longer" in notes[1][1]


def test_the_longest_allowed_run_in_four_controller_compare_preallocates_no_whole_run_trace(paper_sim):
    hour = with_fields(paper_sim, {"sim.duration": L.LIVE_MAX_DURATION_S})
    loop = SimLoop(hour)
    loop.post(SetCompare(True, ("pd", "pid", "super-twisting", "smc-tanh")))
    fly(loop, 0.5)
    assert len(loop.flights) == 4
    for f in loop.flights:
        assert f.sim.trace._buf.shape[0] == L.TRACE_ROWS < f.sim.n_steps
    path, _ = loop.compute_preview()  # the ghost path flies PREVIEW_S, not the hour
    assert len(path) == pytest.approx(L.PREVIEW_S / 0.1, abs=2)


def test_changes_past_the_event_cap_are_refused_with_a_notice(paper_sim, monkeypatch):
    monkeypatch.setattr(L, "MAX_EVENTS", 3)
    loop = SimLoop(paper_sim)
    notes = heard(loop)
    fly(loop, 0.2)
    for i in range(5):
        loop.post(SetField("super_twisting.x.g2", 20.0 + i))
        fly(loop, 0.05)
    assert len(loop.events) == 3
    assert loop.preset.super_twisting.x.g2 == 22.0  # the 4th and 5th did not apply
    refused = [t for k, t in notes if k == "error"]
    assert len(refused) == 2 and "super_twisting.x.g2: this run already holds 3 changes" in refused[0]


def test_a_run_finished_notice_is_older_than_the_comparison_that_follows(paper_sim):
    short = with_fields(paper_sim, {"sim.duration": 1.0})
    loop = SimLoop(short)
    notes = heard(loop)
    seqs: list[int] = []
    loop.add_listener(lambda kind, text: seqs.append(loop.intent_seq))
    fly(loop, 1.5)
    assert notes and "run finished" in notes[-1][1]
    assert loop.state_seq <= seqs[-1]  # said about the run that is still the current one
    loop.post(SetCompare(True, ("pd", "super-twisting")))
    fly(loop, 0.2)
    assert loop.playing and loop.flights[0].sim.t > 0.1
    assert loop.state_seq > seqs[-1]  # the dashboard clears a notice older than the run


def test_a_notice_said_with_the_change_that_made_the_run_stays(paper_sim):
    loop = SimLoop(paper_sim)
    seqs: list[int] = []
    loop.add_listener(lambda kind, text: seqs.append(loop.intent_seq))
    with_events = dataclasses.replace(paper_sim, events=(Event(1.0, "matched.amplitude", 0.1),))
    loop.post(LoadPreset(with_events))
    loop.apply_pending()
    assert seqs and loop.state_seq == seqs[-1]  # "its timed events are not flown": about this run


SCRIPT = """
import json, resource, time
from stviz.app.loop import SetCompare, SimLoop
from stviz.presets import load_preset, with_fields
preset = with_fields(load_preset("{preset}"), {{"sim.duration": {duration}}})
loop = SimLoop(preset)
loop.post(SetCompare(True, ("pd", "pid", "super-twisting", "smc-tanh")))
def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
loop.playing, loop.speed = True, 20.0
out = {{"rss_after_build_mb": None}}
loop.advance(0.0); out["rss_after_build_mb"] = rss()
t0 = time.perf_counter()
while loop.flights[0].sim.t < {fly}:
    loop.advance(0.05); loop.update_metrics()
out["flown_s"] = loop.flights[0].sim.t
out["trace_rows"] = loop.flights[0].sim.trace.n
out["stride"] = loop.flights[0].sim.trace.stride
loop.compute_preview()
out["rss_mb"] = rss()
out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
out["wall_s"] = time.perf_counter() - t0
print(json.dumps(out))
"""


@pytest.mark.benchmark
@pytest.mark.slow
@pytest.mark.parametrize("preset", ["paper-sim"])  # paper-outdoor (Dryden): README, 60 s more
def test_bench_rss_of_the_longest_allowed_run_in_four_controller_compare(preset):
    """RSS of a process flying the longest run the dashboard takes, four controllers, past the trace cap."""
    fly_s = 1.2 * L.TRACE_ROWS * 0.01  # past the cap: the traces have halved once
    code = SCRIPT.format(preset=preset, duration=L.LIVE_MAX_DURATION_S, fly=fly_s)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"\n{preset} sim.duration {L.LIVE_MAX_DURATION_S:g} s, 4 controllers: {json.dumps(out)}")
    assert out["stride"] == 2 and out["trace_rows"] <= L.TRACE_ROWS
