"""The disturbance envelope: several controllers on one disturbance grid, and who wins where."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stviz.presets import with_fields
from stviz.results import run_many
from stviz.sweep import SweepError
from stviz.sweep.envelope import NOBODY, run_envelope

FROM = 20.0
#: paper-sim's matched torque at 1/5, 1, 2 and 4 times its amplitude (and bias) of 0.05 (0.01) N m
AMPLITUDES = np.array([0.01, 0.05, 0.1, 0.2])
NAMES = ["pd", "super-twisting", "pid"]


@pytest.fixture(scope="module")
def env(paper_sim):  # type: ignore[no-untyped-def]
    return run_envelope(paper_sim, {"matched.amplitude": AMPLITUDES}, NAMES, metrics_from=FROM)


def test_each_cell_is_the_same_flight_as_stviz_run(env, paper_sim):
    for i, amp in enumerate(AMPLITUDES):
        preset = with_fields(paper_sim, {"matched.amplitude": float(amp)})
        for name in NAMES:
            r = run_many(preset, [name], FROM, analysis=False)[0]
            assert env.diverged(name)[i] == (r.sim.divergence is not None), (name, amp)
            if r.sim.divergence is None:
                want = (r.metrics["x"].rmse + r.metrics["y"].rmse) / 2
                assert env.mean(name)[i] == pytest.approx(want, rel=1e-9), (name, amp)


def test_the_winner_is_the_lowest_among_those_that_did_not_diverge(env):
    win = env.winner()
    for i in range(AMPLITUDES.size):
        alive = {n: env.mean(n)[i] for n in NAMES if not env.diverged(n)[i]}
        if not alive:
            assert win[i] == NOBODY
        else:
            assert NAMES[win[i]] == min(alive, key=alive.get)
    assert sum(env.wins().values()) == AMPLITUDES.size


def test_the_cliff_super_twisting_diverges_at_four_times_and_pid_wins_from_twice(env):
    # measured: at 4x (0.2 N m) super-twisting (Tables 1-2) diverges; PID and PD fly
    assert env.diverged("super-twisting")[3] and not env.diverged("pid")[3] and not env.diverged("pd")[3]
    assert NAMES[env.winner()[2]] == "pid" and NAMES[env.winner()[3]] == "pid"
    # and PD without integral action never wins: decimetres at every amplitude
    assert env.wins()["pd"] == 0 and env.mean("pd").min() > 0.05


def test_outputs(env, tmp_path):
    csv = env.to_csv(tmp_path / "envelope.csv").read_text().splitlines()
    assert csv[0].split(",") == [
        "matched.amplitude", "rmse_pd", "diverged_pd", "rmse_super-twisting", "diverged_super-twisting",
        "rmse_pid", "diverged_pid", "winner",
    ]  # fmt: skip
    assert len(csv) == 1 + AMPLITUDES.size and csv[-1].endswith(",pid")
    s = json.loads(env.to_json(tmp_path / "envelope.json").read_text())
    assert s["wins"] == env.wins() and s["per_controller"]["super-twisting"]["diverged_cells"] >= 1
    png = env.heatmap(tmp_path / "envelope.png")
    assert png.stat().st_size > 10_000


def test_an_envelope_needs_two_different_controllers(paper_sim):
    with pytest.raises(SweepError, match="--controller"):
        run_envelope(paper_sim, {"matched.amplitude": AMPLITUDES}, ["pid"])
    with pytest.raises(SweepError, match="--controller"):
        run_envelope(paper_sim, {"matched.amplitude": AMPLITUDES}, ["pid", "pid"])


def test_cli_envelope_with_tuned_gains(tmp_path):
    from .conftest import run_cli

    tuned = tmp_path / "tuned"
    r = run_cli("tune", "--controller", "pd,super-twisting", "--budget", "60", "--out", str(tuned))
    assert r.returncode == 0, r.stderr
    out = tmp_path / "env"
    r = run_cli(
        "sweep", "--preset", "paper-sim", "--controller", "pd,pid,super-twisting",
        "--grid", "matched.amplitude=0.05:0.2:3", "--tuned", str(tuned), "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "tuned gains for pd, super-twisting" in r.stdout and "wins" in r.stdout
    s = json.loads((out / "envelope.json").read_text())
    assert s["controllers"] == ["pd", "pid", "super-twisting"] and sum(s["wins"].values()) == 3
    assert (out / "envelope.png").stat().st_size > 10_000 and (out / "envelope.csv").is_file()
    bad = run_cli(
        "sweep", "--controller", "pd,pid", "--grid", "matched.amplitude=0:0.1:2", "--tuned", str(out)
    )
    assert bad.returncode == 2 and "--tuned" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_every_controller_has_its_dashboard_colour_in_the_winner_map():
    from stviz.app.scene import COLORS, hex_color
    from stviz.control import REGISTRY
    from stviz.sweep.heatmap import COLOURS

    assert set(COLORS) == set(REGISTRY) == set(COLOURS)
    assert all(hex_color(COLORS[n]).lower() == COLOURS[n] for n in REGISTRY)
