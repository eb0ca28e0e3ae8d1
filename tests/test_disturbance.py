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


def _one_by_one(spec, duration, period, seeds):  # type: ignore[no-untyped-def]
    """The readable draw, a seed at a time: speed * wind_shape(spec, times, default_rng(seed))."""
    from stviz.disturbance import sample_times, wind_shape

    times = sample_times(duration, period)
    return np.stack([spec.speed * wind_shape(spec, times, np.random.default_rng(s)) for s in seeds])


@pytest.mark.parametrize(
    "spec, duration, period",
    [
        (WindSpec(model="dryden", speed=3.0), 35.0, 0.01),
        (
            WindSpec(model="dryden", speed=3.0, direction_deg=30.0, turbulence=0.5, length_scale=50.0),
            7.0,
            0.01,
        ),
        (WindSpec(model="dryden", speed=6.0, direction_deg=-135.0, length_scale=800.0), 12.345, 0.02),
        (WindSpec(model="dryden", speed=0.0, turbulence=5.0), 0.0, 0.01),
        (WindSpec(model="gust", speed=6.0), 20.0, 0.01),
    ],
)
def test_a_batch_draws_every_seed_bit_for_bit_as_the_readable_draw(spec, duration, period):
    """Many seeds at once (chunks, threads, kept draws) give each seed's wind_shape draw, to the last bit."""
    from stviz.disturbance import clear_wind_cache, wind_draws

    seeds = [3, 0, 17, 2**40 + 1, *range(100, 121), 3]  # a repeat, more than one chunk
    want = _one_by_one(spec, duration, period, seeds)
    clear_wind_cache()
    for threads in (1, 2, 3):
        got = wind_draws(spec, duration, period, seeds, threads=threads)
        assert got.view(np.uint64).tobytes() == want.view(np.uint64).tobytes(), threads
        clear_wind_cache()
    # kept draws, alone and mixed with new seeds in another order
    wind_draws(spec, duration, period, seeds[5:12])
    mixed = [seeds[8], 999, *seeds[:6], 998]
    got = wind_draws(spec, duration, period, mixed, threads=2)
    assert np.array_equal(got.view(np.uint64), _one_by_one(spec, duration, period, mixed).view(np.uint64))


def test_a_drawn_batch_is_kept_read_only_and_handed_out_again():
    from stviz import disturbance as D

    spec = WindSpec(model="dryden", speed=3.0)
    D.clear_wind_cache()
    a = D.wind_draws(spec, 10.0, 0.01, [1, 2, 3])
    assert not a.flags.writeable
    with pytest.raises(ValueError):
        a[0, 0, 0] = 1.0
    assert D.wind_draws(spec, 10.0, 0.01, [1, 2, 3]) is a  # the same seeds: no new draw, no copy
    b = D.wind_draws(spec, 10.0, 0.01, [3, 1])  # kept rows, copied into a new batch
    assert np.array_equal(b, a[[2, 0]]) and b is not a
    # a speed or a duration of its own is a draw of its own, and L only scales the same gusts
    c = D.wind_draws(WindSpec(model="dryden", speed=6.0), 10.0, 0.01, [1, 2, 3])
    assert np.array_equal(c, 2.0 * a)  # x2 is exact: 6 x == 2 (3 x) to the last bit
    assert D.wind_draws(spec, 12.0, 0.01, [1]).shape == (1, 1202, 3)
    D.clear_wind_cache()
    assert D.wind_draws(spec, 10.0, 0.01, [1, 2, 3]) is not a


def test_kept_draws_stay_within_their_memory_bound(monkeypatch):
    from stviz import disturbance as D

    spec = WindSpec(model="dryden", speed=3.0)
    D.clear_wind_cache()
    one = D.wind_draws(spec, 10.0, 0.01, [1])[0].nbytes
    monkeypatch.setattr(D, "WIND_CACHE_BYTES", 3 * one)
    D.wind_draws(spec, 10.0, 0.01, [1, 2, 3, 4, 5])
    assert len(D._wind_cache) == 3 and D._wind_cache_bytes == 3 * one  # the least recently used went first
    assert {k[-1] for k in D._wind_cache} == {3, 4, 5}
    D.clear_wind_cache()


def test_a_kept_read_only_wind_flies_as_a_fresh_copy_without_a_second_compile():
    from stviz import kernel as K
    from stviz.disturbance import wind_draws
    from stviz.presets import load_preset

    p = load_preset("paper-outdoor", ["sim.duration=3"])
    spec = K.batch_from_preset(p, ["super-twisting", "pid"], seeds=[1, 2])
    assert not spec.wind.flags.writeable
    assert np.array_equal(spec.wind, wind_draws(p.wind, 3.0, p.sim.control_period, [1, 2]))
    kept = spec.wind
    spec.wind = kept.copy()  # writable
    fresh = spec.run(1.0)
    compiled = len(getattr(K._fly, "signatures", ()))
    spec.wind = kept
    again = spec.run(1.0)
    assert np.array_equal(again.metrics, fresh.metrics, equal_nan=True)
    assert np.array_equal(again.final_state, fresh.final_state)
    assert len(getattr(K._fly, "signatures", ())) == compiled  # read-only flies the same specialisation


@pytest.mark.parametrize(
    "spec, duration, period",
    [
        (WindSpec(model="dryden", speed=3.0, turbulence=0.0), 5.0, 0.01),  # no gusts: the mean wind
        (WindSpec(model="dryden", speed=4.0, direction_deg=90.0, length_scale=0.5), 0.005, 0.01),  # n = 3
        (
            WindSpec(model="dryden", speed=50.0, direction_deg=180.0, turbulence=5.0, length_scale=1e5),
            0.3,
            0.001,
        ),
        (WindSpec(model="dryden", speed=2.0, direction_deg=-270.0), 0.0, 0.05),  # n = 2
    ],
)
def test_the_compiled_pass_and_its_python_body_both_draw_the_readable_winds(
    spec, duration, period, monkeypatch
):
    """The compiled filter-and-mix pass, and the same function run as Python (what ``STVIZ_JIT=0``
    runs), give wind_shape's bits: the extremes of direction, turbulence, length scale and length."""
    from stviz import _dryden
    from stviz.disturbance import clear_wind_cache, wind_draws

    seeds = [7, 0, 2**63 - 1, *range(30, 41)]
    want = _one_by_one(spec, duration, period, seeds)
    clear_wind_cache()
    got = wind_draws(spec, duration, period, seeds, threads=2)
    assert got.view(np.uint64).tobytes() == want.view(np.uint64).tobytes()
    if spec.turbulence == 0.0:
        assert np.array_equal(got, np.broadcast_to([spec.speed, 0.0, 0.0], got.shape))
    monkeypatch.setattr(
        _dryden, "dryden_winds", getattr(_dryden.dryden_winds, "py_func", _dryden.dryden_winds)
    )
    clear_wind_cache()
    got = wind_draws(spec, duration, period, seeds[:3])
    assert got.view(np.uint64).tobytes() == want[:3].view(np.uint64).tobytes()
    clear_wind_cache()


@pytest.mark.slow
def test_only_a_dryden_batch_loads_the_compiled_pass():
    """Importing the kernel, flying other winds, or drawing one Dryden series (wind_shape) neither
    compiles nor imports the pass; a Dryden batch does."""
    import subprocess
    import sys

    code = (
        "import sys; import stviz.kernel, stviz.cli, stviz.disturbance as D;"
        "D.wind_draws(D.WindSpec(model='gust', speed=1.0), 2.0, 0.01, [1, 2]);"
        "D.DisturbanceSeries.generate(D.WindSpec(model='dryden', speed=1.0), D.MatchedSpec(), 2.0, 0.01, 1);"
        "print('stviz._dryden' in sys.modules);"
        "D.wind_draws(D.WindSpec(model='dryden', speed=1.0), 2.0, 0.01, [1, 2]);"
        "print('stviz._dryden' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["False", "True"]


def test_a_batch_in_a_mapping_of_its_own_is_the_same_read_only_winds(monkeypatch):
    """Large batches are drawn into a private mapping (small pages): the same bits, read-only, flown alike."""
    from stviz import disturbance as D

    spec = WindSpec(model="dryden", speed=3.0, direction_deg=45.0)
    seeds = [5, 1, *range(60, 75)]
    monkeypatch.setattr(D, "_MAPPED_FROM_BYTES", 0)
    D.clear_wind_cache()
    got = D.wind_draws(spec, 4.0, 0.01, seeds, threads=2)
    assert got.view(np.uint64).tobytes() == _one_by_one(spec, 4.0, 0.01, seeds).view(np.uint64).tobytes()
    with pytest.raises(ValueError):
        got[0, 0, 0] = 1.0
    mixed = D.wind_draws(spec, 4.0, 0.01, [1, 99, 5])  # kept rows and a new seed, copied into another
    assert np.array_equal(mixed, _one_by_one(spec, 4.0, 0.01, [1, 99, 5]))
    D.clear_wind_cache()
