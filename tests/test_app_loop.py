"""The dashboard's sim loop without a browser: intents, compare mode, divergence, export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stviz.app.loop import (
    LoadPreset,
    Pause,
    Play,
    Reset,
    SetCompare,
    SetController,
    SetField,
    SetSpeed,
    SimLoop,
    Step,
    analyse,
)
from stviz.presets import load_preset, to_toml
from stviz.results import compute_metrics
from stviz.sim import DIVERGED, FINISHED, Simulation
from tests.conftest import run_cli


def fly(loop: SimLoop, seconds: float) -> None:
    """Advance the loop by simulated seconds (as the thread would, without waiting)."""
    loop.playing = True
    loop.speed = 1.0
    for _ in range(int(seconds / 0.05)):
        loop.advance(0.05)


def test_intents_apply_in_order_at_the_next_step(paper_sim):
    loop = SimLoop(paper_sim)
    posted = [
        SetField("super_twisting.x.k1", 1.2),
        SetController("pd"),
        SetField("super_twisting.x.k1", 1.4),
        SetSpeed(5.0),
        SetField("pd.x.kp", 1.7),
        SetController("super-twisting"),
    ]
    for i in posted:
        loop.post(i)
    assert loop.preset.super_twisting.x.k1 == 0.9  # nothing happens until the loop runs
    loop.advance(0.0)
    assert list(loop.applied) == posted
    assert loop.preset.super_twisting.x.k1 == 1.4  # the last of two writes wins
    assert loop.flights[0].sim.gains.super_twisting.x.k1 == 1.4
    assert loop.flights[0].sim.controller_name == "super-twisting"
    assert loop.preset.pd.x.kp == 1.7 and loop.speed == 5.0


def test_gain_change_takes_effect_on_the_running_sim_without_restart(paper_sim):
    loop = SimLoop(paper_sim)
    fly(loop, 2.0)
    t_before = loop.flights[0].sim.t
    loop.post(SetField("super_twisting.y.g2", 30.0))
    loop.advance(0.01)
    sim = loop.flights[0].sim
    assert sim.t > t_before  # kept flying, no reset
    assert sim.gains.super_twisting.y.g2 == 30.0


def test_rejected_input_is_a_notice_not_a_crash(paper_sim):
    loop = SimLoop(paper_sim)
    notes = []
    loop.add_listener(lambda kind, text: notes.append((kind, text)))
    loop.post(SetField("vehicle.mass", -1.0))
    loop.post(SetField("wind.model", "tornado"))
    loop.advance(0.0)
    assert loop.preset.vehicle.mass == 1.1
    assert [k for k, _ in notes] == ["error", "error"]
    assert "vehicle.mass" in notes[0][1] and "wind.model" in notes[1][1]


def test_pause_step_reset(paper_sim):
    loop = SimLoop(paper_sim)
    fly(loop, 1.0)
    loop.post(Pause())
    loop.advance(0.5)
    t = loop.flights[0].sim.t
    loop.post(Step())
    loop.advance(0.5)
    assert loop.flights[0].sim.t == pytest.approx(t + 0.01)
    loop.post(Reset())
    loop.advance(0.0)
    sim = loop.flights[0].sim
    assert sim.t == 0.0 and np.array_equal(sim.x, paper_sim.initial_state())
    loop.post(Play())
    loop.advance(0.2)
    assert sim.t == pytest.approx(0.2)


def test_compare_mode_flies_on_one_disturbance_realisation():
    loop = SimLoop(load_preset("paper-outdoor"))
    loop.post(SetCompare(True, ("pd", "super-twisting", "smc-tanh")))
    loop.advance(0.0)
    names = [f.name for f in loop.flights]
    assert names == ["pd", "super-twisting", "smc-tanh"]
    assert len({id(f.sim.series) for f in loop.flights}) == 1
    fly(loop, 3.0)
    ts = {f.sim.t for f in loop.flights}
    assert len(ts) == 1  # they step together
    pos = [f.sim.x[:3] for f in loop.flights]
    assert not np.allclose(pos[0], pos[1])  # different controllers, different flights
    loop.post(SetField("wind.speed", 6.0))
    loop.advance(0.0)
    assert all(f.sim.series.wind_speed == 6.0 for f in loop.flights)


def test_non_hurwitz_gains_diverge_pause_and_say_when(paper_sim):
    loop = SimLoop(paper_sim)
    notes = []
    loop.add_listener(lambda kind, text: notes.append((kind, text)))
    loop.post(SetField("super_twisting.x.k1", 5.0))  # k2 k3 = 2.25 < k1: not Hurwitz
    loop.advance(0.0)
    assert any(k == "warning" and "not Hurwitz" in t for k, t in notes)
    fly(loop, 40.0)
    sim = loop.flights[0].sim
    assert sim.status == DIVERGED and not loop.playing
    err = [t for k, t in notes if k == "error"]
    assert err and "diverged at t =" in err[-1]
    loop.post(Reset())  # and reset recovers
    loop.post(SetField("super_twisting.x.k1", 0.9))
    loop.post(Play())
    fly(loop, 1.0)
    assert sim.status != DIVERGED or loop.flights[0].sim.status != DIVERGED


def test_load_preset_and_analysis():
    loop = SimLoop(load_preset("paper-sim"))
    loop.post(LoadPreset(load_preset("paper-outdoor")))
    loop.advance(0.0)
    assert loop.preset.name == "paper-outdoor" and loop.flights[0].sim.preset.wind.model == "dryden"
    a = analyse(loop.preset)
    assert a["x"].hurwitz.stable and a["x"].l2_preset == pytest.approx(9.81 / 0.0121 * 0.01 * 0.5)
    assert a["x"].l2_flown is not None and a["x"].verdict() == "necessary fails"


def test_preview_is_the_same_core_run(paper_sim):
    loop = SimLoop(paper_sim)
    loop.post(SetField("super_twisting.x.g1", 20.0))
    loop.advance(0.0)
    path, _ = loop.compute_preview()
    ref = Simulation(loop.preset, "super-twisting")
    ref.run()
    assert np.allclose(path, np.column_stack((ref.trace["x"], ref.trace["y"], ref.trace["z"]))[::10])


def test_exported_preset_reproduces_the_dashboard_run_exactly(paper_sim, tmp_path):
    loop = SimLoop(paper_sim)
    for intent in (
        SetController("pd"),
        SetField("pd.x.kp", 1.3),
        SetField("super_twisting.y.L", 20.0),
        SetField("wind.model", "dryden"),
        SetField("wind.speed", 2.5),
        SetField("matched.amplitude", 0.03),
        SetField("sim.seed", 42),
        SetController("super-twisting"),
        Reset(),
    ):
        loop.post(intent)
    loop.advance(0.0)
    fly(loop, 45.0)  # to the end of the 40 s run
    sim = loop.flights[0].sim
    assert sim.status == FINISHED
    f = tmp_path / "exported.toml"
    f.write_text(to_toml(loop.export_preset(), "exported by the test"))
    res = run_cli("run", "--preset", str(f), "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    header = (tmp_path / "out" / "trace.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(tmp_path / "out" / "trace.csv", delimiter=",", skiprows=1)
    ours = sim.trace.data
    assert data.shape == ours.shape
    assert np.allclose(data, ours, rtol=1e-8, atol=1e-9)  # CSV keeps 9 significant digits
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["controller"] == "super-twisting"
    mine = {axis: m.as_dict() for axis, m in compute_metrics(sim).items()}
    assert summary["metrics"] == mine  # bit-identical run: every metric equal, not just close
    assert header[0] == "t"
