"""Plug-in controllers (``--controller-file``, ``stviz.plugins``) and the notebook API (``stviz.fly``).

The README's own controller file and notebook example are flown from the README's text, as
someone outside the project would copy them.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pytest

from stviz import plugins
from stviz.app.loop import SetCompare, SetField, SimLoop
from stviz.control import BUILTINS, REGISTRY
from stviz.presets import PresetError, load_preset, preset_from_dict, to_toml
from stviz.results import run_many, run_one
from stviz.sim import DIVERGED, RUNNING, Simulation
from tests.conftest import ROOT, run_cli

EXAMPLES = ROOT / "stviz" / "examples"
LQR, ADAPTIVE = EXAMPLES / "lqr.py", EXAMPLES / "adaptive_st.py"

#: raises at t >= 3 s; flies as super-twisting until then (a subclass of a built-in is a plug-in too)
BOOM = """
from stviz.control.super_twisting import SuperTwisting


class Boom(SuperTwisting):
    name = "boom"
    label = "super-twisting that raises at 3 s"
    summary = "a broken law"

    def horizontal(self, obs, thrust):
        if self.t >= 3.0:
            raise ZeroDivisionError("my law divided by zero")
        return super().horizontal(obs, thrust)
"""

#: returns NaN from t >= 0.5 s
NAN_LAW = """
from stviz.control.super_twisting import SuperTwisting


class NanLaw(SuperTwisting):
    name = "nan-law"
    label = "returns NaN at 0.5 s"
    summary = "a broken law"
    tunables = {"after": (0.0, 10.0, 0.5, "s")}

    def horizontal(self, obs, thrust):
        tx, ty = super().horizontal(obs, thrust)
        return (float("nan") if self.t >= self.gain["after"] else tx), ty
"""


def section(title: str) -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else None]


def blocks(title: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", section(title), flags=re.S)


def write(tmp_path: Path, name: str, code: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(code))
    return path


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    d = tmp_path_factory.mktemp("plugins")
    names = plugins.load_files([LQR, ADAPTIVE, write(d, "boom.py", BOOM), write(d, "nan_law.py", NAN_LAW)])
    assert names == ["lqr", "adaptive-st", "boom", "nan-law"]
    yield d
    plugins.unload_all()  # the other test modules see the built-ins only
    assert tuple(REGISTRY) == BUILTINS


# --- the interface ------------------------------------------------------------------------------
def test_tunables_become_tunable_keys_under_the_controllers_table(loaded):
    lqr = REGISTRY["lqr"]
    assert [t.key for t in lqr.tunable] == [f"controllers.lqr.{k}" for k in lqr.tunables]
    q_acc = next(t for t in lqr.tunable if t.key.endswith("q_acc"))
    assert not q_acc.log and (q_acc.lo, q_acc.hi) == (0.0, 1000.0)  # a range from 0 cannot be searched in log
    assert all(t.log for t in lqr.tunable if not t.key.endswith("q_acc"))
    sim = Simulation(load_preset("paper-sim"), "lqr")
    assert sim.controller is not None and sim.controller.gain == {k: v[2] for k, v in lqr.tunables.items()}


@pytest.mark.parametrize(
    ("code", "words"),
    [
        ("def broken(:\n", "SyntaxError"),
        ("import no_such_module_here\n", "ModuleNotFoundError"),
        ("x = 1\n", "defines no subclass"),
        (BOOM.replace('name = "boom"', 'name = "pid"'), "is a built-in name"),
        (BOOM.replace('name = "boom"', 'name = "Boom Law"'), "name must be"),
        (NAN_LAW.replace("(0.0, 10.0, 0.5, ", "(0.0, 10.0, 50.0, "), "default 50 is outside [0, 10]"),
        (NAN_LAW.replace("(0.0, 10.0, 0.5, ", "(10.0, 0.0, 0.5, "), "min 10 must be below max 0"),
        (NAN_LAW.replace('(0.0, 10.0, 0.5, "s")', "(0.0, 10.0)"), "expected (min, max, default, unit)"),
    ],
)
def test_a_bad_controller_file_is_one_line_naming_it(tmp_path, code, words):
    path = write(tmp_path, "bad_law.py", code)
    with pytest.raises(plugins.PluginError) as err:
        plugins.load_file(path)
    msg = str(err.value)
    assert msg.startswith(f"--controller-file {path}") and words in msg and "\n" not in msg, msg


def test_the_command_line_refuses_a_bad_file_with_exit_2(tmp_path):
    res = run_cli("run", "--controller-file", str(tmp_path / "missing.py"), "--controller", "x")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip() == f"stviz: error: --controller-file {tmp_path / 'missing.py'}: no such file"


# --- presets: [controllers.NAME] ----------------------------------------------------------------
@pytest.mark.parametrize(
    ("table", "where", "words"),
    [
        ({"controllers": {"nope": {"k": 1.0}}}, "controllers.nope", "unknown controller 'nope'"),
        ({"controllers": {"lqr": {"q_pos": 1.0, "q_foo": 2.0}}}, "controllers.lqr.q_foo", "unknown key"),
        ({"controllers": {"lqr": {"q_pos": 5000.0}}}, "controllers.lqr.q_pos", "must be <= 1000"),
        ({"controllers": {"lqr": {"r": "small"}}}, "controllers.lqr.r", "expected a number"),
        ({"controllers": {"lqr": {"r": math.nan}}}, "controllers.lqr.r", "finite"),
        ({"controllers": {"lqr": 3}}, "controllers.lqr", "expected a table"),
        ({"controller": "nope"}, "controller", "'nope' is not one of"),
    ],
)
def test_controllers_tables_are_validated_like_every_field(loaded, table, where, words):
    with pytest.raises(PresetError) as err:
        preset_from_dict(table, "f.toml")
    msg = str(err.value)
    assert msg.startswith(f"f.toml: {where}") and words in msg and "\n" not in msg, msg


def test_controllers_tables_round_trip_and_set_the_gains(loaded):
    p = load_preset(
        "paper-sim", ["controllers.lqr.q_pos=250", "controllers.adaptive-st.mu=0.1", "controller=lqr"]
    )
    again = preset_from_dict(tomllib.loads(to_toml(p)), "again")
    assert again == p and '[controllers."adaptive-st"]' in to_toml(p)
    sim = Simulation(p, "lqr")
    assert sim.controller is not None and sim.controller.gain["q_pos"] == 250.0
    assert sim.controller.gain["q_int"] == REGISTRY["lqr"].tunables["q_int"][2]  # not given: the default


def test_set_on_an_unknown_controller_is_one_line_exit_2():
    res = run_cli("run", "--set", "controllers.nope.kp=1")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "controllers.nope" in lines[0] and "--controller-file" in lines[0], lines


def test_an_uploaded_preset_naming_an_unknown_controller_is_refused_with_a_notice(loaded):
    from stviz.app.dashboard import Dashboard
    from tests.browser import free_port

    class Upload:  # what viser hands the upload callback: event.target.value.{name, content}
        def __init__(self, name: str, content: bytes) -> None:
            self.target = type("T", (), {"value": type("F", (), {"name": name, "content": content})()})()

    d = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port())
    try:
        before = d.loop.preset
        d._on_upload(Upload("theirs.toml", b'controller = "their-law"\n'))
        assert "upload rejected" in d._last_notice and "their-law" in d._last_notice, d._last_notice
        d._on_upload(Upload("gains.toml", b"[controllers.their-law]\nkp = 2.0\n"))
        assert "unknown controller 'their-law'" in d._last_notice, d._last_notice
        d.loop.apply_pending()
        assert d.loop.preset is before  # nothing was loaded
    finally:
        d.stop()


# --- errors in user code --------------------------------------------------------------------------
def test_a_law_returning_nan_stops_its_flight_naming_it_and_the_time(loaded):
    sim = Simulation(load_preset("paper-sim"), "nan-law")
    assert sim.run() == DIVERGED
    div = sim.divergence
    assert div is not None and div.fault and div.time == pytest.approx(0.5)
    assert "controller nan-law returned a non-finite command" in div.reason and "nan" in div.reason
    assert sim.trace.n == 50 and np.all(np.isfinite(sim.trace.data))  # stopped before flying the NaN


def test_in_the_dashboard_a_raising_law_stops_its_flight_and_the_others_fly_on(loaded):
    notices: list[tuple[str, str]] = []
    loop = SimLoop(load_preset("paper-sim"))
    loop.add_listener(lambda kind, text: notices.append((kind, text)))
    loop.post(SetCompare(True, ("pid", "boom")))
    loop.apply_pending()
    loop.speed = 1.0
    while loop.flights[0].sim.t < 4.0:
        loop.advance(0.05)
    flights = {f.name: f.sim for f in loop.flights}
    assert flights["boom"].status == DIVERGED and flights["pid"].status == RUNNING
    assert flights["boom"].divergence.time == pytest.approx(3.0)
    assert loop.playing  # the others go on
    errors = [text for kind, text in notices if kind == "error"]
    assert len(errors) == 1 and "boom" in errors[0] and "t = 3.00 s" in errors[0], errors
    assert "ZeroDivisionError: my law divided by zero" in errors[0] and "go on" in errors[0]


def test_a_slider_changes_a_plugin_gain_live_keeping_its_state(loaded):
    loop = SimLoop(load_preset("paper-sim", ["controller=lqr"]))
    loop.playing, loop.speed = True, 1.0
    for _ in range(20):
        loop.advance(0.05)
    sim = loop.flights[0].sim
    ctrl = sim.controller
    k_before, integral = ctrl.k.copy(), list(ctrl.integral)
    loop.post(SetField("controllers.lqr.q_pos", 300.0))
    loop.apply_pending()
    assert sim.controller is ctrl and ctrl.gain["q_pos"] == 300.0
    assert ctrl.integral == integral  # the state is kept
    assert not np.allclose(ctrl.k, k_before)  # the Riccati gains were recomputed
    assert loop.preset.controllers.of("lqr") == {"q_pos": 300.0}


@pytest.mark.slow
def test_a_raising_law_in_run_is_one_line_and_exit_1(tmp_path):
    path = write(tmp_path, "boom.py", BOOM)
    out = tmp_path / "out"
    res = run_cli("run", "--controller-file", str(path), "--controller", "boom", "--set", "sim.duration=5",
                  "--out", str(out))  # fmt: skip
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip() == (
        "stviz: boom diverged at t = 3.00 s: controller boom raised ZeroDivisionError: my law divided by zero"
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] and summary["divergence"]["time_s"] == pytest.approx(3.0)


# --- the README's controller and the examples ----------------------------------------------------
@pytest.mark.slow
def test_the_readme_controller_file_flies_beside_super_twisting(tmp_path):
    code = blocks("Your own controller", "python")[0]
    path = write(tmp_path, "my_law.py", code)
    out = tmp_path / "runs"
    res = run_cli("run", "--controller-file", str(path), "--controller", "chain-poles,super-twisting",
                  "--metrics-from", "20", "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    runs = json.loads((out / "summary.json").read_text())["runs"]
    assert list(runs) == ["chain-poles", "super-twisting"]
    assert not runs["chain-poles"]["diverged"]
    # four poles at -3 rad/s and no integral: the matched torque (kappa 0.05 N m = 40 m/s^4 on e4')
    # holds it off by about 40 / 3^4 = 0.5 m, as far as the paper's kind of PD
    rmse = runs["chain-poles"]["metrics"]["x"]["rmse"]
    assert 0.1 < rmse < 1.0 and rmse > 10 * runs["super-twisting"]["metrics"]["x"]["rmse"]
    trace = np.loadtxt(out / "chain-poles" / "trace.csv", delimiter=",", skiprows=1)
    assert trace.shape[0] == 4000


@pytest.mark.slow
def test_the_lqr_example_beats_the_paper_pd_and_chatters_less_than_super_twisting(loaded):
    res = {
        r.controller: r.metrics
        for r in run_many(load_preset("paper-sim"), ["pd", "super-twisting", "lqr"], 20.0, analysis=False)
    }
    for axis in ("x", "y"):
        assert res["lqr"][axis].rmse < res["pd"][axis].rmse / 5
        assert res["lqr"][axis].rmse < 0.1
        assert res["lqr"][axis].chattering < res["super-twisting"][axis].chattering / 5


@pytest.mark.slow
def test_the_adaptive_example_rescues_undertuned_super_twisting(loaded):
    p = load_preset("st-undertuned")  # g2 = 6.6 below the perturbation's l2 = 8.1 m/s^5
    res = {r.controller: r for r in run_many(p, ["super-twisting", "adaptive-st"], 20.0, analysis=False)}
    for axis in ("x", "y"):
        assert res["adaptive-st"].metrics[axis].rmse < res["super-twisting"].metrics[axis].rmse / 20
    ctrl = res["adaptive-st"].sim.controller
    assert all(peak > 5 * ctrl.gain["alpha0"] for peak in ctrl.alpha_peak), ctrl.alpha_peak  # raised them
    assert all(a < ctrl.gain["alpha0"] for a in ctrl.alpha), (
        ctrl.alpha
    )  # and lowered them once inside the band
    for r, bound in ((res["adaptive-st"], 2 * ctrl.gain["mu"]), (res["super-twisting"], None)):
        tr = r.sim.trace
        late = tr["t"] >= 20.0
        s95 = [float(np.percentile(np.abs(tr[f"s_{a}"][late]), 95)) for a in ("x", "y")]
        if bound is not None:
            assert max(s95) < bound, s95  # |s| held near the band mu
        else:
            assert min(s95) > 1.0, s95  # the fixed, too small gains lose the surface


# --- the notebook API -----------------------------------------------------------------------------
@pytest.mark.slow
def test_the_api_summary_is_what_summary_json_holds(loaded, tmp_path):
    import stviz

    out = tmp_path / "out"
    res = run_cli("run", "--controller-file", str(LQR), "--controller", "lqr,super-twisting",
                  "--metrics-from", "20", "--out", str(out), "--plot")  # fmt: skip
    assert res.returncode == 0, res.stderr
    runs = stviz.compare(controllers="lqr,super-twisting", controller_file=LQR, metrics_from=20)
    assert json.loads(json.dumps(runs.summary())) == json.loads((out / "summary.json").read_text())
    one = stviz.fly(controller="lqr", metrics_from=20)
    assert json.loads(json.dumps(one.summary())) == json.loads((out / "lqr" / "summary.json").read_text())
    csv = np.loadtxt(out / "lqr" / "trace.csv", delimiter=",", skiprows=1)
    assert np.allclose(one.trace["x"], csv[:, 1], rtol=1e-8, atol=1e-9) and set(one.trace) >= {
        "t",
        "x",
        "s_x",
    }
    figs = one.plot(out=tmp_path / "figs")  # the figures of --plot, as Figures and as the same files
    cli_pngs = sorted(p.name for p in (out / "lqr").glob("*.png"))
    assert len(figs) == len(cli_pngs) >= 4 and all(f.axes for f in figs)
    assert sorted(p.name for p in (tmp_path / "figs").glob("*.png")) == cli_pngs
    with pytest.raises(PresetError, match=r"controllers\.lqr\.q_pos: must be <= 1000"):
        stviz.fly(controller="lqr", set={"controllers.lqr.q_pos": 1e6})


@pytest.mark.slow
def test_the_readme_notebook_example_prints_what_the_readme_says():
    code = blocks("stviz in a notebook", "python")[0]
    shown = blocks("stviz in a notebook", "text")[0]
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stdout == shown


# --- sweeps, tune and the MAVLink publisher ---------------------------------------------------------
@pytest.mark.slow
def test_a_sweep_over_a_plugin_gain_flies_what_stviz_run_flies(loaded):
    from stviz.sweep import run_sweep

    p = load_preset("paper-sim", ["sim.duration=25"])
    res = run_sweep(p, {"controllers.lqr.q_pos": [2.0, 10.0]}, seeds=1, controller="lqr", metrics_from=10)
    for i, q in enumerate((2.0, 10.0)):
        cell = load_preset("paper-sim", ["sim.duration=25", f"controllers.lqr.q_pos={q:g}"])
        m = run_one(cell, "lqr", 10.0).metrics
        assert res.values[i, 0].tolist() == [m["x"].rmse, m["y"].rmse]  # bit for bit: one engine
    assert res.values[0, 0, 0] != res.values[1, 0, 0]


@pytest.mark.slow
def test_tune_searches_a_plugin_tunables_and_is_never_worse(loaded):
    from stviz.sweep.tune import tune_controller

    p = load_preset("paper-sim", ["sim.duration=25"])
    r = tune_controller(p, "lqr", budget=21, seeds=[1], metrics_from=10)
    assert r.flights == 21 and r.after.cost <= r.before.cost
    assert set(r.gains) == {f"controllers.lqr.{k}" for k in REGISTRY["lqr"].tunables}
    assert r.preset.controllers.of("lqr") == {k.split(".")[-1]: v for k, v in r.gains.items()}


@pytest.mark.slow
def test_the_mavlink_publisher_flies_a_plugin(loaded, tmp_path):
    import socket

    from pymavlink import mavutil

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=190)
    try:
        res = run_cli("run", "--controller-file", str(LQR), "--controller", "lqr", "--set", "sim.duration=2",
                      "--mavlink-out", f"udpout:127.0.0.1:{port}")  # fmt: skip
        assert res.returncode == 0, res.stderr
        positions = []
        while (msg := gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)) is not None:
            positions.append((msg.x, msg.y, msg.z))
    finally:
        gcs.close()
    assert len(positions) > 10
    north, east, down = positions[0]  # paper-sim starts at (x, y, z) = (5, 2, 2) m ENU
    assert abs(north - 2.0) < 0.3 and abs(east - 5.0) < 0.3 and abs(down + 2.0) < 0.3, positions[0]


@pytest.mark.slow
def test_an_installed_package_registers_its_controller_by_entry_point(tmp_path):
    import os

    site = tmp_path / "site"
    (site / "theirpkg").mkdir(parents=True)
    (site / "theirpkg" / "__init__.py").write_text(BOOM.replace('name = "boom"', 'name = "their-law"'))
    info = site / "theirpkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: theirpkg\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[stviz.controllers]\ntheir-law = theirpkg:Boom\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(site)])}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "stviz", *args], capture_output=True, text=True,
                              env=env, cwd=tmp_path, timeout=300)  # fmt: skip

    res = run("run", "--controller", "their-law,pd", "--set", "sim.duration=1")
    assert res.returncode == 0, res.stderr
    assert "their-law" in res.stdout and "pd " in res.stdout
    (info / "entry_points.txt").write_text("[stviz.controllers]\ntheir-law = theirpkg:Missing\n")
    res = run("run", "--controller", "pd", "--set", "sim.duration=1")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [
        "stviz: error: entry point their-law = theirpkg:Missing (stviz.controllers): cannot load: "
        "AttributeError: module 'theirpkg' has no attribute 'Missing'"
    ], res.stderr


@pytest.mark.slow
def test_a_plugin_sweep_on_dask_equals_the_local_one(loaded):
    distributed = pytest.importorskip("distributed")
    from stviz.sweep import run_sweep

    p = load_preset("paper-sim", ["sim.duration=25"])
    grid, kw = {"controllers.lqr.q_vel": [5.0, 20.0]}, {"seeds": 2, "controller": "lqr", "metrics_from": 10}
    local = run_sweep(p, grid, **kw)
    with (
        distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
                                 host="127.0.0.1", protocol="tcp://") as cluster,
        distributed.Client(cluster, set_as_default=False) as client,
    ):  # fmt: skip
        on_dask = run_sweep(p, grid, client=client, **kw)
    assert on_dask.timing["backend"].startswith("dask")
    np.testing.assert_array_equal(on_dask.values, local.values)
    assert np.all(np.isfinite(local.values))
