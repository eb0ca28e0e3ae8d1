"""Seeded disturbances: one seed, one realisation; amplitudes scale as stated."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.disturbance import WIND_MODELS, DisturbanceSeries, MatchedSpec, WindSpec


@pytest.mark.parametrize("model", WIND_MODELS)
def test_same_seed_same_wind_and_amplitude_only_scales(model):
    spec = WindSpec(model=model, speed=3.0)
    a = DisturbanceSeries.generate(spec, MatchedSpec(), 60.0, 0.01, seed=5)
    b = DisturbanceSeries.generate(spec, MatchedSpec(), 60.0, 0.01, seed=5)
    c = DisturbanceSeries.generate(WindSpec(model=model, speed=6.0), MatchedSpec(), 60.0, 0.01, seed=5)
    assert np.array_equal(a.wind_unit, b.wind_unit)
    assert np.array_equal(a.wind_unit, c.wind_unit)
    assert c.at(123)[0] == pytest.approx(2.0 * a.at(123)[0])


def test_different_seed_different_turbulence():
    spec = WindSpec(model="dryden", speed=3.0)
    a = DisturbanceSeries.generate(spec, MatchedSpec(), 60.0, 0.01, seed=1)
    b = DisturbanceSeries.generate(spec, MatchedSpec(), 60.0, 0.01, seed=2)
    assert not np.allclose(a.wind_unit, b.wind_unit)


def test_dryden_has_mean_speed_and_requested_sigma():
    spec = WindSpec(model="dryden", speed=3.0, direction_deg=90.0, turbulence=0.3, length_scale=20.0)
    s = DisturbanceSeries.generate(spec, MatchedSpec(), 4000.0, 0.01, seed=11)
    w = s.wind_speed * s.wind_unit
    assert w[:, 1].mean() == pytest.approx(3.0, abs=0.1)  # blows towards +y
    assert abs(w[:, 0].mean()) < 0.1
    for axis in range(3):
        assert w[:, axis].std() == pytest.approx(0.9, rel=0.1)


def test_gust_is_one_minus_cosine_with_peak_L():
    spec = WindSpec(model="gust", speed=6.0, gust_start=2.0, gust_duration=2.0, gust_interval=10.0)
    s = DisturbanceSeries.generate(spec, MatchedSpec(), 30.0, 0.01, seed=0)
    w = s.wind_speed * s.wind_unit[:, 0]
    t = s.times
    assert w[t < 1.99].max() == 0.0
    assert w[np.argmin(abs(t - 3.0))] == pytest.approx(6.0)  # mid-gust
    assert w[np.argmin(abs(t - 13.0))] == pytest.approx(6.0)  # next gust
    assert w[(t > 4.01) & (t < 11.99)].max() == 0.0


def test_matched_torque_bounds():
    spec = MatchedSpec(amplitude=0.05, frequency=0.2, bias=0.01)
    s = DisturbanceSeries.generate(WindSpec(), spec, 100.0, 0.01, seed=0)
    assert np.abs(s.tau[:, :2]).max() <= spec.bound() + 1e-12
    rate = np.abs(np.diff(s.tau[:, :2], axis=0)).max() / 0.01
    assert rate <= spec.rate_bound() * (1 + 1e-3)
    assert np.all(s.tau[:, 2] == 0.0)
    assert s.tau[0, 1] == pytest.approx(0.06)
    assert math.isclose(spec.rate_bound(), 0.01)


def test_dryden_starts_in_its_stationary_distribution():
    """No burn-in: across seeds the very first sample already has unit sigma and zero mean."""
    spec = WindSpec(model="dryden", speed=1.0, turbulence=1.0, length_scale=200.0)
    first = np.array(
        [DisturbanceSeries.generate(spec, MatchedSpec(), 2.0, 0.01, seed=s).wind_unit[0] for s in range(1500)]
    )
    turb = first - np.array([1.0, 0.0, 0.0])  # minus the mean wind (along +x)
    for axis in range(3):
        assert turb[:, axis].std() == pytest.approx(1.0, rel=0.1), axis
        assert abs(turb[:, axis].mean()) < 0.1


def test_a_batch_of_wind_draws_is_each_seed_drawn_alone_on_any_thread_count():
    from stviz.disturbance import wind_draws

    spec = WindSpec(model="dryden", speed=3.0)
    seeds = [4, 1, 9, 4, 2]
    one = wind_draws(spec, 6.0, 0.01, seeds, threads=1)
    two = wind_draws(spec, 6.0, 0.01, seeds, threads=2)
    assert np.array_equal(one, two)
    for i, seed in enumerate(seeds):
        s = DisturbanceSeries.generate(spec, MatchedSpec(), 6.0, 0.01, seed=seed)
        assert np.array_equal(one[i], s.wind_speed * s.wind_unit)
    assert not np.array_equal(one[0], one[1])
