"""Sliding-mode diagnostics (issue 11): reaching time and its bound, the integral as an estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.diagnostics import estimator, phase_portrait, reaching_bound, reaching_time
from stviz.kernel import run_preset
from stviz.presets import load_preset
from stviz.results import run_many


def _sta_reaching_time(g1: float, g2: float, l2: float, s0: float, x2_0: float, dt: float = 1e-5) -> float:
    """The continuous super-twisting loop s' = -g1|s|^1/2 sign s + x2, x2' = -g2 sign s + rho, |rho| <= l2,
    stepped finely with the worst-signed rho (pushing x2 along s), until s first crosses 0."""
    s, x2, t = s0, x2_0, 0.0
    sign0 = math.copysign(1.0, s0)
    while t < 200.0:
        rho = l2 * sign0 * 0.999  # works against the integral, as hard as the bound allows
        s += dt * (-g1 * math.sqrt(abs(s)) * math.copysign(1.0, s) + x2)
        x2 += dt * (-g2 * math.copysign(1.0, s) + rho)
        t += dt
        if s * sign0 <= 0:
            return t
    return math.inf


@pytest.mark.parametrize(
    ("g1", "g2", "l2", "s0", "x2_0"), [(3.0, 4.0, 1.0, 2.0, 0.0), (5.0, 6.0, 3.0, -1.0, 2.0)]
)
def test_the_bound_holds_on_the_continuous_loop(g1, g2, l2, s0, x2_0) -> None:
    bound = reaching_bound(g1, g2, l2, s0, x2_0)
    assert bound is not None
    measured = _sta_reaching_time(g1, g2, l2, s0, x2_0)
    assert measured <= bound


def test_no_bound_when_the_integral_cannot_outrun_the_perturbation() -> None:
    assert reaching_bound(2.6, 6.6, 8.1, 7.4, 0.0) is None  # g2 <= l2: the necessary condition fails
    assert reaching_bound(15.37, 12.75, 8.1, 7.4, 0.0) is not None


def test_bound_grows_with_the_initial_distance() -> None:
    near, far = reaching_bound(15.37, 12.75, 8.1, 0.5, 0.0), reaching_bound(15.37, 12.75, 8.1, 5.0, 0.0)
    assert near < far


def test_reaching_time_is_the_first_entry_into_the_band() -> None:
    t = np.arange(0, 5, 0.01)
    s = np.exp(-t) * 2.0
    assert reaching_time(t, s, 0.05) == pytest.approx(math.log(40.0), abs=0.011)
    assert reaching_time(t, s + 1.0, 0.05) is None


def test_phase_portrait_is_the_one_period_difference() -> None:
    s, ds = phase_portrait(np.array([0.0, 0.5, 0.75]), 0.5)
    assert np.allclose(s, [0.0, 0.5]) and np.allclose(ds, [1.0, 0.5])


@pytest.mark.slow
def test_super_twisting_integral_estimates_the_matched_perturbation(paper_sim) -> None:
    run = run_preset(paper_sim, "super-twisting")
    late = run["t"] >= 20.0
    for axis in ("x", "y"):
        w, target = (v[late] for v in estimator(run, paper_sim, axis))
        assert np.sqrt(np.mean((w - target) ** 2)) < 0.05 * np.sqrt(np.mean(target**2)), axis
        # the pairing is the physics, not a fit: the other axis's torque does not explain w
        other = estimator(run, paper_sim, "y" if axis == "x" else "x")[1][late]
        assert np.sqrt(np.mean((w - other) ** 2)) > 0.5 * np.sqrt(np.mean(target**2))


@pytest.mark.slow
def test_summary_reaching_time_within_its_bound_and_undertuned_has_none() -> None:
    good = run_many(load_preset("paper-sim"), ["super-twisting", "smc-sign"], 20.0)
    for axis in ("x", "y"):
        d = good[0].summary()["diagnostics"][axis]
        assert d["reach_s"] is not None
        for source in ("preset", "flown"):
            assert d["reach_bound_s"][source] is not None and d["reach_s"] <= d["reach_bound_s"][source]
        assert d["estimator_error"] < 0.05
        assert good[1].summary()["diagnostics"][axis]["reach_bound_s"] == {}  # no bound for smc-sign
    bad = run_many(load_preset("st-undertuned"), ["super-twisting"], 20.0)[0].summary()["diagnostics"]
    assert all(bad[a]["reach_bound_s"]["preset"] is None for a in ("x", "y"))
