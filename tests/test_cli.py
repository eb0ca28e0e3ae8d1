"""`stviz run` and `stviz presets` as a user runs them: outputs, shapes, divergence."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from stviz.analysis import METRIC_NAMES
from stviz.control import REGISTRY
from stviz.presets import builtin_presets
from tests.conftest import run_cli

NEEDED_COLUMNS = {"t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "roll", "pitch", "yaw",
                  "tau_x", "tau_y", "tau_z", "s_x", "s_y"}  # fmt: skip


def check_summary(s: dict, controller: str) -> None:
    assert s["preset"] == "paper-sim" and s["controller"] == controller
    assert isinstance(s["duration_s"], float) and isinstance(s["diverged"], bool)
    assert set(s["metrics"]) == {"x", "y"}
    for axis in ("x", "y"):
        assert set(s["metrics"][axis]) == set(METRIC_NAMES)


def read_csv(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    return header, np.array(rows[1:], dtype=float)


def test_presets_lists_every_builtin_with_a_description():
    res = run_cli("presets")
    assert res.returncode == 0
    lines = res.stdout.strip().splitlines()
    assert {ln.split()[0] for ln in lines} == set(builtin_presets())
    assert all(len(ln.split(None, 1)) == 2 for ln in lines)


def test_run_writes_trace_and_summary(tmp_path):
    out = tmp_path / "one"
    res = run_cli("run", "--preset", "paper-sim", "--controller", "super-twisting",
                  "--metrics-from", "20", "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "super-twisting" in res.stdout and "rmse" in res.stdout
    summary = json.loads((out / "summary.json").read_text())
    check_summary(summary, "super-twisting")
    assert summary["duration_s"] == pytest.approx(40.0)
    header, data = read_csv(out / "trace.csv")
    assert NEEDED_COLUMNS <= set(header)
    assert data.shape[0] == 4000 and np.all(np.isfinite(data))
    t = data[:, header.index("t")]
    assert np.allclose(np.diff(t), 0.01)
    # the summary's numbers are the trace's numbers
    late = t >= 20.0
    ex = data[late, header.index("x")] - data[late, header.index("x_ref")]
    assert summary["metrics"]["x"]["rmse"] == pytest.approx(np.sqrt(np.mean(ex**2)), rel=1e-6)
    assert summary["metrics"]["x"]["max_abs"] == pytest.approx(np.abs(ex).max(), rel=1e-6)


def test_run_all_controllers_same_wind_one_folder_each(tmp_path):
    out = tmp_path / "all"
    res = run_cli("run", "--preset", "paper-sim", "--controller", "all", "--out", str(out), "--plot")
    assert res.returncode == 0, res.stderr
    top = json.loads((out / "summary.json").read_text())
    assert set(top["runs"]) == set(REGISTRY)
    for name, s in top["runs"].items():
        check_summary(s, name)
        assert (out / name / "trace.csv").is_file()
        assert json.loads((out / name / "summary.json").read_text()) == s
        for fig in ("tracking_x.png", "tracking_y.png", "error_x.png", "error_y.png"):
            png = (out / name / fig).read_bytes()
            assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert (out / "compare_errors.png").is_file()
    st = top["runs"]["super-twisting"]["metrics"]
    pd = top["runs"]["pd"]["metrics"]
    assert st["y"]["final_abs"] < pd["y"]["final_abs"]


def test_divergence_stops_says_when_and_why_and_writes_what_it_has(tmp_path):
    out = tmp_path / "boom"
    res = run_cli("run", "--preset", "st-undertuned", "--set", "super_twisting.x.L=1",
                  "--set", "super_twisting.y.L=1", "--out", str(out))  # fmt: skip
    assert res.returncode == 1
    assert "diverged at t =" in res.stderr and "Traceback" not in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] is True
    when = summary["divergence"]["time_s"]
    assert 0 < when < 40 and summary["divergence"]["reason"]
    assert summary["duration_s"] == pytest.approx(when)
    header, data = read_csv(out / "trace.csv")
    assert data.shape[0] == round(when / 0.01)  # everything up to the stop, nothing after
    assert data[-1, header.index("t")] < when


def test_core_imports_neither_viser_nor_pymavlink():
    code = (
        "import sys, stviz.cli, stviz.sim, stviz.results, stviz.presets, stviz.analysis;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('viser', 'pymavlink')];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
