"""stviz bench, whole: every figure is there and is a positive number, and CI's log shows them.

No timing asserts (CI machines are noisy): the figures are printed, not judged.
"""

from __future__ import annotations

import argparse
import json
import math

import pytest

from stviz import bench
from stviz.control import REGISTRY

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


@pytest.mark.benchmark
def test_bench_json_has_every_figure_and_prints_them(capsys):
    parser = argparse.ArgumentParser(prog="stviz bench")
    bench.add_arguments(parser)
    assert bench.main(parser.parse_args(["--json"])) == 0
    captured = capsys.readouterr()
    assert bench.COMPILING in captured.err  # said on screen before compiling
    lines = captured.out.strip().splitlines()
    assert len(lines) == 1  # one object
    result = json.loads(lines[0])
    for key in bench.REQUIRED:
        value = result[key]
        assert isinstance(value, (int, float)) and math.isfinite(value) and value > 0, key
    assert result["quick"] is False
    assert set(result["compile_parts_s"]) == {
        "control_step_s",
        "simulate_s",
        "run_batch_s",
    }  # a fresh process
    assert result["realtime_factor"] == pytest.approx(35.0 / (result["single_run_ms"] / 1e3))
    assert set(result["single_run_ms_by_controller"]) == set(REGISTRY)
    assert result["single_run_ms"] == max(result["single_run_ms_by_controller"].values())
    assert result["batch_vehicles"] == 1000 and result["batch_diverged"] == 0
    assert 0 < result["batch_end_to_end_vehicle_seconds_per_s"] <= result["batch_vehicle_seconds_per_s"]
    assert result["batch_setup_s"] > 0 and result["batch_setup_kept_s"] > 0
    # the tune figure: 10,000 flights for each of pid and super-twisting, one kernel call per generation
    assert result["tune_budget"] == bench.TUNE_BUDGET == 10_000
    assert 0.9 * 2 * 10_000 <= result["tune_flights"] <= 2 * 10_000
    assert 0 < result["tune_kernel_s"] <= result["tune_s"]
    assert result["tune_generations"] >= 2 * 4
    assert result["run_process_s"] is None or result["run_process_s"] > 0
    m = result["machine"]
    assert m["lanes"] == 8 and m["batch_threads"] >= 1
    assert m["cores"] >= 1 and m["cpu"] and m["python"].count(".") == 2
    for key in ("numpy", "numba", "scipy"):
        assert m[key][0].isdigit()
    text = bench.format_report(result)
    for key in bench.REQUIRED:
        assert key in text
    with capsys.disabled():
        print("\n" + text)
