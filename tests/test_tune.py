"""stviz tune: one optimizer, budget, cost and limits for every controller; never worse than the preset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stviz.control import REGISTRY
from stviz.presets import load_preset
from stviz.results import run_many
from stviz.sweep.tune import INFEASIBLE, Limits, TuneError, population_plan, tune

from .conftest import run_cli

FROM = 20.0


def mean_rmse(preset, controller):  # type: ignore[no-untyped-def]
    """The tune cost re-measured the ordinary way: stviz run's metrics of one flight."""
    m = run_many(preset, [controller], FROM, analysis=False)[0].metrics
    return (m["x"].rmse + m["y"].rmse) / 2.0


@pytest.fixture(scope="module")
def report(paper_sim):  # type: ignore[no-untyped-def]
    return tune(paper_sim, list(REGISTRY), budget=120, n_seeds=1, seed=3, metrics_from=FROM)


def test_every_controller_gets_the_same_budget_and_seeds(report):
    flights = {name: r.flights for name, r in report.results.items()}
    assert set(flights) == set(REGISTRY)
    assert len(set(flights.values())) == 1 and 0.9 * 120 <= next(iter(flights.values())) <= 120, flights


def test_a_tuned_controller_is_never_worse_than_its_preset(report, paper_sim):
    for name, r in report.results.items():
        assert r.after.cost <= r.before.cost, name
        # and flown again as a preset file would be, with the ordinary metrics
        if r.after.feasible:
            assert mean_rmse(r.preset, name) == pytest.approx(r.after.metric, rel=1e-9), name
            assert mean_rmse(r.preset, name) <= mean_rmse(paper_sim, name) + 1e-12, name
        assert r.preset.controller == name


def test_the_same_search_seed_gives_the_same_gains(paper_sim):
    a = tune(paper_sim, ["pid"], budget=60, seed=11, metrics_from=FROM)
    b = tune(paper_sim, ["pid"], budget=60, seed=11, metrics_from=FROM)
    assert a.results["pid"].gains == b.results["pid"].gains
    assert a.results["pid"].after.cost == b.results["pid"].after.cost


def test_limits_bind_and_are_reported(paper_sim):
    # super-twisting chatters 0.135/0.152 N m/s on paper-sim: a 0.1 limit makes the preset infeasible
    rep = tune(
        paper_sim, ["super-twisting"], budget=300, seed=1, metrics_from=FROM, limits=Limits(max_chatter=0.1)
    )
    r = rep.results["super-twisting"]
    assert not r.before.feasible and r.before.cost >= INFEASIBLE
    assert r.after.cost <= r.before.cost
    assert r.after.feasible and r.after.chattering <= 0.1 and r.after.cost < INFEASIBLE
    assert rep.as_dict()["controllers"]["super-twisting"]["limits_met"] == r.after.feasible
    # a tilt limit below what the path needs is met by nobody, and says so
    tight = tune(paper_sim, ["pid"], budget=60, metrics_from=FROM, limits=Limits(max_tilt_deg=0.01))
    assert not tight.results["pid"].after.feasible


def test_population_plan_spends_the_budget():
    pop, gens = population_plan(119, 1, 9)
    assert pop >= 5 and gens >= 4 and 119 - pop < pop * gens <= 119
    assert population_plan(119, 1, 9) == population_plan(119, 1, 10)  # equal budgets, equal flights
    with pytest.raises(TuneError, match="--budget"):
        population_plan(8, 1, 9)


def test_cli_writes_presets_that_fly_as_tuned(tmp_path):
    out = tmp_path / "tuned"
    r = run_cli(
        "tune", "--preset", "paper-sim", "--controller", "pid,super-twisting", "--budget", "120",
        "--metrics-from", "20", "--out", str(out), timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "pid" in r.stdout and "super-twisting" in r.stdout
    summary = json.loads((out / "tune.json").read_text())
    base = load_preset("paper-sim")
    for name in ("pid", "super-twisting"):
        entry = summary["controllers"][name]
        assert set(entry) >= {"cost_before", "cost_after", "gains", "limits_met"}
        assert entry["cost_after"] <= entry["cost_before"]
        flown = run_cli(
            "run", "--preset", str(out / f"{name}.toml"), "--controller", name, "--metrics-from", "20"
        )
        assert flown.returncode == 0, flown.stderr
        tuned = load_preset(str(out / f"{name}.toml"))
        assert mean_rmse(tuned, name) <= mean_rmse(base, name) + 1e-12
        assert mean_rmse(tuned, name) == pytest.approx(entry["after"]["metric"], rel=1e-9)


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--budget", "3"], "--budget"),
        (["--budget", "ten"], "--budget"),
        (["--controller", ""], "--controller"),
        (["--controller", "lqr"], "--controller"),
        (["--max-chatter", "-1"], "--max-chatter"),
        (["--max-tilt-deg", "nan"], "--max-tilt-deg"),
        (["--metrics-from", "99"], "--metrics-from"),
        (["--metric", "speed"], "--metric"),
        (["--out", "/etc/hostname/sub"], "--out"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(args, flag):
    r = run_cli("tune", "--budget", "20", *args) if "--budget" not in args else run_cli("tune", *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.slow
def test_dask_gives_the_same_gains(paper_sim):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
            host="127.0.0.1", protocol="tcp://",
        ) as cluster,
        distributed.Client(cluster, set_as_default=False) as client,
    ):  # fmt: skip
        remote = tune(paper_sim, ["pid"], budget=60, seed=5, metrics_from=FROM, client=client)
    local = tune(paper_sim, ["pid"], budget=60, seed=5, metrics_from=FROM)
    assert remote.results["pid"].gains == local.results["pid"].gains
    np.testing.assert_equal(remote.results["pid"].after.cost, local.results["pid"].after.cost)
