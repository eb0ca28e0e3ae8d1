"""Sampling accuracy (issue 11): Levant's O(T^2) for super-twisting against O(T) for sign-based SMC."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stviz.accuracy import KICK_S, at_period, fit_slope, late_s_rms, parse_periods
from tests.conftest import run_cli
from tests.test_cli_input import assert_one_line_error


def test_periods_are_geometric_from_a_down_to_b() -> None:
    assert np.allclose(parse_periods("0.02:0.0025:4"), [0.02, 0.01, 0.005, 0.0025])


def test_plant_step_is_at_most_a_tenth_of_the_period(paper_sim) -> None:
    for period in (0.02, 0.01, 0.0037, 0.0025):
        p = at_period(paper_sim, period)
        assert p.sim.control_period == period
        assert p.sim.dt <= min(paper_sim.sim.dt, period / 10) * (1 + 1e-12)


def test_slope_of_a_known_power_law() -> None:
    t = np.array([0.02, 0.01, 0.005])
    slope, _ = fit_slope(t, 3.0 * t**2)
    assert slope == pytest.approx(2.0)
    assert fit_slope(t, np.array([1.0, np.nan, np.nan]))[0] is None  # one point left: no slope


def test_late_rms_leaves_out_the_kick_window() -> None:
    t = np.arange(0, 40, 0.01)
    s = np.where((t >= 35) & (t < 35 + KICK_S), 1.0, 0.001)
    assert late_s_rms(t, s, s, 20.0, (35.0, 35.0 + KICK_S)) == pytest.approx(0.001)
    assert late_s_rms(t, s, s, 20.0) > 0.1


@pytest.mark.slow
def test_super_twisting_is_second_order_and_sign_first_order(tmp_path) -> None:
    res = run_cli(
        "accuracy", "--preset", "paper-sim", "--controller", "super-twisting,smc-sign",
        "--periods", "0.02:0.0025:4", "--json", "--out", str(tmp_path),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)["controllers"]
    st, sign = out["super-twisting"], out["smc-sign"]
    assert 1.6 <= st["slope"] <= 2.4, st
    assert 0.7 <= sign["slope"] <= 1.3, sign
    assert [p[0] for p in st["points"]] == pytest.approx([0.02, 0.01, 0.005, 0.0025])
    # the kick at t_f left in flattens super-twisting's curve: why it is left out
    assert st["slope_with_kick"] < st["slope"] - 0.5
    assert (tmp_path / "accuracy.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "accuracy.json").read_text()) == json.loads(res.stdout)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--periods", "0.02:0.0025"], "--periods"),
        (["--periods", "0.02:x:4"], "--periods"),
        (["--periods", "0.02:0.0025:1"], "--periods"),
        (["--periods", "0.01:0.01:3"], "--periods"),
        (["--periods", "-0.01:0.001:3"], "--periods"),
        (["--metrics-from", "nan"], "--metrics-from"),
        (["--metrics-from", "40"], "--metrics-from"),
        (["--controller", "nope"], "--controller"),
        (["--controller", ""], "--controller"),
        (["--preset", "no-such-preset"], "no-such-preset"),
    ],
    ids=[
        "two parts",
        "not a number",
        "one period",
        "equal",
        "negative",
        "nan from",
        "no window",
        "unknown controller",
        "empty controller",
        "unknown preset",
    ],
)
def test_bad_arguments_are_one_line_exit_2(args: list[str], name: str) -> None:
    assert_one_line_error(run_cli("accuracy", *args), name)
