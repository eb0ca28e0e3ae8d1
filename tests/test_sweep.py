"""stviz sweep: the table against independent runs, the outputs, bad input, and the dask path."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import socket

import numpy as np
import pytest

from stviz import sweep
from stviz.errors import UserError
from stviz.presets import load_preset
from stviz.results import run_one

PRESET = "paper-outdoor"  # Dryden wind: each seed is a different wind
BASE = ["sim.duration=12"]
GRID = {"g1": np.linspace(2.0, 6.0, 3), "g2": np.linspace(3.0, 7.0, 3)}
SEEDS = 2
FROM = 5.0
REL = 1e-9


def close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= REL * max(abs(a), abs(b), 1e-300)


@pytest.fixture(scope="module")
def preset():
    return load_preset(PRESET, BASE)


@pytest.fixture(scope="module")
def result(preset):
    return sweep.run_sweep(
        preset, GRID, SEEDS, "super-twisting", "both", "rmse", FROM, source=PRESET, base_overrides=BASE
    )


@pytest.fixture(scope="module")
def reference(result, preset):
    """run_one on the preset with each cell's gains and each seed: (cells, seeds, 2) rmse, diverged."""
    seeds = [preset.sim.seed + i for i in range(SEEDS)]
    values = np.empty((9, SEEDS, 2))
    diverged = np.zeros((9, SEEDS), dtype=bool)
    for c, (g1, g2) in enumerate((g1, g2) for g1 in GRID["g1"].tolist() for g2 in GRID["g2"].tolist()):
        for s, seed in enumerate(seeds):
            sets = [f"super_twisting.{a}.{k}={v!r}" for a in "xy" for k, v in (("g1", g1), ("g2", g2))]
            p = load_preset(PRESET, [*BASE, f"sim.seed={seed}", *sets])
            r = run_one(p, "super-twisting", FROM)
            values[c, s] = r.metrics["x"].rmse, r.metrics["y"].rmse
            diverged[c, s] = r.sim.divergence is not None
    return values, diverged


def test_table_equals_independent_runs(result, reference):
    values, diverged = reference
    assert result.shape == (3, 3) and result.cells == 9
    assert result.seeds == [7, 8]
    assert result.flights == 18  # Dryden: two different winds per cell
    t = result.table
    np.testing.assert_array_equal(t["g1"], np.repeat(GRID["g1"], 3))
    np.testing.assert_array_equal(t["g2"], np.tile(GRID["g2"], 3))
    assert np.max(np.abs(values[:, 0, :] - values[:, 1, :])) > 1e-6  # the seeds fly different winds
    for c in range(9):
        for s in range(SEEDS):
            for a in range(2):
                assert close(result.values[c, s, a], values[c, s, a]), (c, s, a)
        for a, axis in enumerate("xy"):
            assert close(t[f"rmse_{axis}_mean"][c], values[c, :, a].mean())
            assert close(t[f"rmse_{axis}_worst"][c], values[c, :, a].max())
        assert close(t["rmse_mean"][c], values[c].mean(axis=1).mean())
        assert close(t["rmse_worst"][c], values[c].mean(axis=1).max())
    np.testing.assert_array_equal(t["diverged"], diverged.sum(axis=1))


def test_best_cell_is_the_argmin(result, reference):
    values, diverged = reference
    mean = values.mean(axis=(1, 2))
    mean[diverged.any(axis=1)] = np.inf
    best = result.best
    assert best is not None and best.index == int(np.argmin(mean))
    assert best.values == {
        "g1": float(result.table["g1"][best.index]),
        "g2": float(result.table["g2"][best.index]),
    }
    assert best.changes["super_twisting.x.g1"] == best.changes["super_twisting.y.g1"] == best.values["g1"]
    assert close(best.mean, mean[best.index])
    assert best.command.startswith(
        f"stviz run --preset {PRESET} --controller super-twisting --set sim.duration=12"
    )
    assert "--set super_twisting.y.g2=" in best.command and best.command.endswith("--metrics-from 5")
    # the best cell's preset flies what the table says on the first seed
    r = run_one(result.preset_of(best.index), "super-twisting", FROM)
    assert close(r.metrics["x"].rmse, result.values[best.index, 0, 0])


def test_csv_png_json_written(result, tmp_path):
    csv_path = result.to_csv(tmp_path / "sweep.csv")
    lines = csv_path.read_text().splitlines()
    assert lines[0].split(",") == [
        "g1", "g2", "rmse_x_mean", "rmse_x_worst", "rmse_y_mean", "rmse_y_worst",
        "rmse_mean", "rmse_worst", "diverged", "hurwitz",
    ]  # fmt: skip
    assert len(lines) == 1 + 9
    row = lines[1 + result.best.index].split(",")
    assert float(row[6]) == result.best.mean  # repr round-trips
    png = result.heatmap(tmp_path / "heatmap.png")
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    summary = json.loads(result.to_json(tmp_path / "sweep.json").read_text())
    assert summary["best"]["index"] == result.best.index
    assert summary["seeds"] == [7, 8] and summary["metric"] == "rmse"
    assert summary["grid"]["g1"]["keys"] == ["super_twisting.x.g1", "super_twisting.y.g1"]
    assert summary["timing"]["fly_s"] > 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stviz sweep")
    sweep.add_arguments(p)
    return p


def _args(*extra: str) -> argparse.Namespace:
    return _parser().parse_args(["--preset", PRESET, *(a for s in BASE for a in ("--set", s)), *extra])


def test_cli_prints_the_best_cell_and_writes_outputs(result, tmp_path, capsys):
    out = tmp_path / "cli"
    grids = ["--grid", "g1=2:6:3", "--grid", "g2=3:7:3"]
    rc = sweep.main(_args(*grids, "--seeds", "2", "--metrics-from", "5", "--out", str(out)))
    assert rc == 0
    text = capsys.readouterr().out
    best = result.best
    assert (
        f"best cell (lowest mean rmse, diverged cells excluded): g1 = {best.values['g1']:.6g}, g2 = " in text
    )
    assert best.command in text
    assert {p.name for p in out.iterdir()} == {"sweep.csv", "heatmap.png", "sweep.json"}
    assert (out / "sweep.csv").read_text() == result.to_csv(tmp_path / "again.csv").read_text()


def test_one_dimensional_sweep_over_a_non_gain_key(tmp_path):
    """matched.amplitude goes through the preset (a torque per cell); pd gains through the packed path."""
    base = load_preset("paper-sim", ["sim.duration=8"])
    grid = {"matched.amplitude": [0.0, 0.05, 0.2], "pd.x.kp": [0.6, 0.9]}
    res = sweep.run_sweep(base, grid, seeds=3, controller="pd", metrics_from=2.0)
    assert res.flights == res.cells == 6  # no wind in paper-sim: the three seeds are flown once
    for c in range(res.cells):
        sets = [f"{k}={v!r}" for k, v in res.cell_changes(c).items()]
        r = run_one(load_preset("paper-sim", ["sim.duration=8", *sets]), "pd", 2.0)
        for s in range(3):
            assert close(res.values[c, s, 0], r.metrics["x"].rmse)
            assert close(res.values[c, s, 1], r.metrics["y"].rmse)
    one = sweep.run_sweep(base, {"L": np.linspace(0.5, 12.0, 4)}, axis="x", metrics_from=2.0)
    assert one.keys == {"L": ("super_twisting.x.L",)}
    png = one.heatmap(tmp_path / "line.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_diverged_cells_are_counted_and_never_best():
    base = load_preset("paper-sim", ["sim.duration=12"])
    res = sweep.run_sweep(base, {"L": [0.5, 12.0, 30.0]}, seeds=2, metrics_from=2.0)
    r = run_one(load_preset("paper-sim", ["sim.duration=12", "super_twisting.x.L=0.5", "super_twisting.y.L=0.5"]),
                "super-twisting", 2.0)  # fmt: skip
    assert r.sim.divergence is not None
    assert list(res.table["diverged"]) == [2, 0, 0]
    assert res.best is not None and res.best.index != 0
    assert close(res.values[0, 0, 0], r.metrics["x"].rmse)  # metrics up to the divergence


def test_reproduce_command_of_an_edited_preset():
    """A Preset object edited away from its built-in: the command carries the differences as --set."""
    import shlex

    from stviz.presets import with_fields

    edited = with_fields(
        load_preset("paper-sim"), {"super_twisting.x.L": 9.0, "matched.amplitude": 0.02, "sim.duration": 5.0}
    )
    res = sweep.run_sweep(edited, {"g2": [10.0, 12.5]}, axis="y", metrics_from=1.0)
    argv = shlex.split(res.best.command)
    assert argv[:4] == ["stviz", "run", "--preset", "paper-sim"]
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    assert {"super_twisting.x.L=9", "matched.amplitude=0.02", "sim.duration=5"} <= set(sets)
    flown = load_preset("paper-sim", sets)
    assert flown == res.preset_of(res.best.index)
    r = run_one(flown, "super-twisting", 1.0)
    assert close(r.metrics["y"].rmse, res.values[res.best.index, 0, 1])
    unnamed = sweep.run_sweep(
        dataclasses.replace(edited, name="mine"), {"g2": [10.0, 12.5]}, axis="y", metrics_from=1.0
    )
    assert unnamed.best.command.startswith("stviz run --preset PRESET.toml")


@pytest.mark.parametrize(
    ("grids", "says"),
    [
        (["g1=1:2"], "expected KEY=START:STOP:COUNT"),
        (["g1=a:b:3"], "START and STOP must be numbers"),
        (["nope=1:2:3"], "unknown key"),
        (["g1=1:2:0"], "COUNT must be a whole number >= 1"),
        (["g1=1:nan:3"], "finite"),
        (["g1=1:2:2.5"], "COUNT must be a whole number"),
        (["g1"], "expected KEY=START:STOP:COUNT"),
        (["sim.dt=0.001:0.002:2"], "only numbers under"),
        (["vehicle.inertia=0:1:2"], "not a single number"),
        (["initial.position=0:1:2"], "only numbers under"),
        (["g1=-5:5:3"], "super_twisting.x.g1 must be >= 0"),
        (["g1=1:2:3", "g1=3:4:3"], "given twice"),
        (["g1=1:2:1000", "g2=1:2:1000"], "1000 x 1000 = 1000000 cells"),
    ],
)
def test_bad_grids_raise_user_errors_naming_grid(grids, says):
    with pytest.raises(UserError) as err:
        sweep.main(_args(*(a for g in grids for a in ("--grid", g))))
    msg = str(err.value)
    assert msg.startswith("--grid") and "\n" not in msg
    assert says in msg


@pytest.mark.parametrize(
    ("extra", "names"),
    [
        (["--seeds", "0"], "--seeds"),
        (["--seeds", "two"], "--seeds"),
        (["--metric", "speed"], "--metric"),
        (["--controller", "lqr"], "--controller"),
        (["--axis", "z"], "--axis"),
        (["--metrics-from", "12"], "--metrics-from"),
        (["--metrics-from", "-1"], "--metrics-from"),
        ([], "--grid"),
    ],
)
def test_other_bad_arguments(extra, names):
    grid = [] if not extra else ["--grid", "g1=2:6:3"]
    with pytest.raises(UserError) as err:
        sweep.main(_args(*grid, *extra))
    assert str(err.value).startswith(names)


def test_grid_conflicts():
    base = load_preset("paper-sim", ["sim.duration=4"])
    with pytest.raises(UserError, match="--grid L: L derives g1 and g2"):
        sweep.run_sweep(base, {"L": [1.0, 2.0], "g1": [3.0, 4.0]}, metrics_from=0.0)
    with pytest.raises(UserError, match="already sets"):
        sweep.run_sweep(base, {"g1": [1.0, 2.0], "super_twisting.y.g1": [3.0, 4.0]}, metrics_from=0.0)
    with pytest.raises(UserError, match="at most two grids"):
        sweep.run_sweep(base, {"k1": [0.5], "g1": [3.0], "g2": [4.0]}, metrics_from=0.0)
    warned = sweep.run_sweep(base, {"g1": [10.0, 15.0]}, controller="pd", metrics_from=0.0)
    assert warned.warnings and "pd does not use" in warned.warnings[0]


# --- dask -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    # processes=False with host= needs the tcp protocol (inproc addresses take no host)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        dashboard_address=None,
        host="127.0.0.1",
        protocol="tcp://",
    ) as cl:
        assert cl.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cl


def test_dask_gives_the_same_table(cluster, preset, result):
    from distributed import Client

    with Client(cluster, set_as_default=False) as client:
        seen = []
        on_dask = sweep.run_sweep(
            preset, GRID, SEEDS, "super-twisting", "both", "rmse", FROM, client=client,
            progress=lambda done, total: seen.append((done, total)),
        )  # fmt: skip
        small = sweep.run_sweep(preset, GRID, SEEDS, metrics_from=FROM, client=client, chunk_size=4)
    assert on_dask.timing["backend"].startswith("dask") and small.timing["chunks"] == 5
    assert seen[0] == (0, 18) and seen[-1] == (18, 18)
    for other in (on_dask, small):
        assert list(other.table) == list(result.table)
        for name, col in result.table.items():
            np.testing.assert_array_equal(other.table[name], col, err_msg=name)
        np.testing.assert_array_equal(other.values, result.values)
        assert other.best == result.best


def test_cli_dask_address(cluster, result, tmp_path, capsys):
    grids = ["--grid", "g1=2:6:3", "--grid", "g2=3:7:3", "--seeds", "2", "--metrics-from", "5"]
    rc = sweep.main(_args(*grids, "--dask", cluster.scheduler_address, "--out", str(tmp_path)))
    assert rc == 0
    assert result.best.command in capsys.readouterr().out
    assert (tmp_path / "sweep.csv").read_text() == result.to_csv(tmp_path / "local.csv").read_text()


def test_unreachable_scheduler_is_a_user_error(monkeypatch):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(sweep.cluster, "DASK_CONNECT_TIMEOUT", 1.0)
    with pytest.raises(UserError) as err:
        sweep.main(_args("--grid", "g1=2:6:3", "--dask", f"tcp://127.0.0.1:{port}"))
    assert str(err.value).startswith("--dask: cannot reach a dask scheduler")
