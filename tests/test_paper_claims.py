"""The paper's claims (DESIGN §8) as measured inequalities on paper-sim."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stviz.control import REGISTRY
from stviz.disturbance import MatchedSpec
from stviz.presets import Preset, load_preset
from stviz.results import compute_metrics, run_many, run_one
from stviz.sim import FINISHED, Simulation

LATE = 20.0  # s: after the initial transient from (5, 2, 2, 2), while the path is still moving


def late_rmse(preset: Preset, controller: str) -> dict[str, float]:
    r = run_one(preset, controller, metrics_from=LATE)
    assert r.sim.status == FINISHED, r.sim.divergence
    return {axis: m.rmse for axis, m in r.metrics.items()}


def scaled(preset: Preset, factor: float) -> Preset:
    m = preset.matched
    return dataclasses.replace(
        preset, matched=MatchedSpec(m.amplitude * factor, m.frequency, m.bias * factor)
    )


def test_super_twisting_tracks_far_better_than_pd_under_matched_disturbance(paper_sim):
    st = late_rmse(paper_sim, "super-twisting")
    pd = late_rmse(paper_sim, "pd")
    for axis in ("x", "y"):
        assert st[axis] <= 0.5 * pd[axis], (axis, st, pd)
    # and not just relatively: PD is off by decimetres, super-twisting by centimetres
    assert min(pd.values()) > 0.1
    assert max(st.values()) < 0.05


def test_pd_baseline_is_honest_without_disturbance(paper_sim):
    """Without disturbance PD tracks about as well as super-twisting: the gap is the disturbance's."""
    clean = scaled(paper_sim, 0.0)
    st = late_rmse(clean, "super-twisting")
    pd = late_rmse(clean, "pd")
    for axis in ("x", "y"):
        assert pd[axis] <= 2.0 * st[axis], (axis, st, pd)
        assert pd[axis] < 0.05 and st[axis] < 0.05


def test_sign_smc_chatters_far_more_than_super_twisting(paper_sim):
    results = {r.controller: r for r in run_many(paper_sim, ["super-twisting", "smc-sign", "smc-tanh"])}
    for axis in ("x", "y"):
        st = results["super-twisting"].metrics[axis].chattering
        sign = results["smc-sign"].metrics[axis].chattering
        tanh = results["smc-tanh"].metrics[axis].chattering
        assert sign >= 20.0 * st, (axis, sign, st)
        assert tanh < sign / 20.0  # the smoothing of refs [11, 12] removes it


def test_super_twisting_error_is_nearly_independent_of_disturbance_amplitude(paper_sim):
    factors = (0.25, 0.5, 1.0)
    st = [late_rmse(scaled(paper_sim, f), "super-twisting") for f in factors]
    pd = [late_rmse(scaled(paper_sim, f), "pd") for f in factors]
    for axis in ("x", "y"):
        st_axis = [r[axis] for r in st]
        pd_axis = [r[axis] for r in pd]
        assert max(st_axis) <= 1.3 * min(st_axis), (axis, st_axis)
        assert pd_axis[0] < pd_axis[1] < pd_axis[2], (axis, pd_axis)
        assert pd_axis[2] >= 3.0 * pd_axis[0], (axis, pd_axis)  # grows about linearly (x4 amplitude)


def test_gain_condition_is_what_makes_it_robust(paper_sim):
    """g1, g2 too small for the disturbance (st-undertuned) and the rejection is gone."""
    weak = late_rmse(load_preset("st-undertuned"), "super-twisting")
    good = late_rmse(paper_sim, "super-twisting")
    for axis in ("x", "y"):
        assert weak[axis] >= 10.0 * good[axis], (axis, weak, good)


def test_pd_never_settles_under_disturbance_super_twisting_does(paper_sim):
    st = run_one(paper_sim, "super-twisting", metrics_from=LATE).metrics
    pd = run_one(paper_sim, "pd", metrics_from=LATE).metrics
    assert st["x"].settling_time is not None and st["y"].settling_time is not None
    assert pd["y"].settling_time is None or pd["y"].settling_time > 35.0


def test_all_controllers_share_one_wind_realisation():
    preset = load_preset("paper-outdoor")
    results = run_many(preset, list(REGISTRY))
    ref = results[0].sim.trace
    for r in results[1:]:
        tr = r.sim.trace
        n = min(tr.n, ref.n)
        for col in ("wind_x", "wind_y", "wind_z", "dist_x", "dist_y"):
            assert np.array_equal(tr[col][:n], ref[col][:n])
    assert np.std(ref["wind_y"]) > 0.3  # turbulent, not a constant


@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_controller_holds_a_hover(name):
    preset = load_preset(
        "paper-sim",
        [
            "reference.lengths=[0.0, 0.0]",
            "initial.position=[0.0, 0.0, 2.0]",
            "initial.velocity=[0.0, 0.0, 0.0]",
            "matched.amplitude=0.0",
            "matched.bias=0.0",
            "sim.duration=10.0",
        ],
    )
    sim = Simulation(preset, name)
    assert sim.run() == FINISHED
    m = compute_metrics(sim)
    tol = 0.02 if name == "smc-sign" else 1e-6  # sign(s) chatters even at rest
    assert m["x"].max_abs < tol and m["y"].max_abs < tol
    assert abs(sim.x[2] - 2.0) < 1e-3
