"""Sensors, latency and a wrong model: what the controllers see and believe (``stviz.sensors``).

The measurement layer by hand (hold, noise scaling, delay), both engines bit-identical with it,
a batch lane as the vehicle flies alone, sweeps and tune flying it, the validation of every new
key, and the effects the issue asks for on paper-sim with super-twisting, stated as inequalities.
The teaching presets' captions are held here too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz import kernel as K
from stviz import sensors as SN
from stviz.model import euler_from_quat, quat_from_euler
from stviz.presets import PresetError, load_preset
from stviz.results import compute_metrics
from stviz.sim import Simulation
from stviz.sweep import run_sweep
from stviz.sweep.tune import Limits, _Flyer
from tests.conftest import run_cli

LATE = 20.0
CLI_CASES = ("sensors.latency_ms=600", "controller_model.mass=0")
ALL_ON = [
    "sensors.position_std=0.05",
    "sensors.velocity_std=0.02",
    "sensors.attitude_std_deg=0.5",
    "sensors.rate_std_deg=2",
    "sensors.position_rate_hz=7",
    "sensors.latency_ms=30",
    "controller_model.mass=1.3",
    "controller_model.inertia=[0.015, 0.01, 0.03]",
]


def _settings(period: float = 0.01, **kw: float) -> np.ndarray:
    from stviz.model import VehicleParams

    return SN.pack_model(VehicleParams(), SN.ControllerModel(), SN.SensorSettings(**kw), period)


def _state(k: int) -> tuple[float, ...]:
    """A state whose every entry says which instant it is: position (k, 2k, 3k), and so on."""
    q = quat_from_euler(0.01 * k, -0.02 * k, 0.03 * k)
    return (
        float(k),
        2.0 * k,
        3.0 * k,
        0.1 * k,
        0.2 * k,
        0.3 * k,
        *q,
        0.01 * k,
        0.02 * k,
        0.03 * k,
        1.0,
        2.0,
        3.0,
        4.0,
    )


# --- the measurement layer by hand -----------------------------------------------------
def test_position_is_held_between_fixes_with_the_noise_of_its_fix():
    M = _settings(position_std=0.5, position_rate_hz=5.0)  # T = 10 ms: a fix every 20 instants
    SS = SN.sensor_state(M[None])[0]
    noise = np.random.default_rng(0).standard_normal((100, SN.NOISE_SIZE))
    for k in range(61):
        m = SN.measure(_state(k), M, SS, noise, k, 0.01)
        fix = (k // 20) * 20
        expected = [i * fix + 0.5 * noise[fix, i - 1] for i in (1, 2, 3)]
        assert m[0:3] == pytest.approx(expected, abs=1e-12), k
        assert m[3:] == _state(k)[3:], k  # nothing else is touched


def test_noise_is_scaled_by_each_std_in_its_unit():
    M = _settings(velocity_std=0.2, attitude_std_deg=2.0, rate_std_deg=10.0)
    SS = SN.sensor_state(M[None])[0]
    noise = np.random.default_rng(1).standard_normal((5, SN.NOISE_SIZE))
    x = _state(3)
    m = SN.measure(x, M, SS, noise, 3, 0.01)
    assert m[0:3] == x[0:3]
    assert np.allclose(np.subtract(m[3:6], x[3:6]), 0.2 * noise[3, 3:6], atol=1e-15)
    euler_true = np.array(euler_from_quat(*x[6:10]))
    euler_seen = np.array(euler_from_quat(*m[6:10]))
    assert np.allclose(euler_seen - euler_true, math.radians(2.0) * noise[3, 6:9], atol=1e-12)
    assert math.isclose(np.linalg.norm(m[6:10]), 1.0, abs_tol=1e-15)
    assert np.allclose(np.subtract(m[10:13], x[10:13]), math.radians(10.0) * noise[3, 9:12], atol=1e-15)
    assert m[13:] == x[13:]


@pytest.mark.parametrize(("latency_ms", "periods"), [(30.0, 3), (34.0, 3), (36.0, 4), (4.0, 0)])
def test_latency_is_whole_control_periods_and_starts_from_the_first_measurement(latency_ms, periods):
    M = _settings(latency_ms=latency_ms)
    assert M[SN.SIDE_DELAY] == periods
    SS = SN.sensor_state(M[None])[0]
    noise = np.zeros((1, SN.NOISE_SIZE))
    for k in range(12):
        m = SN.measure(_state(k), M, SS, noise, k, 0.01)
        assert m[:13] == _state(max(0, k - periods))[:13], k


def test_sensor_noise_is_seeded_on_its_own_stream():
    s = SN.SensorSettings(position_std=0.1)
    a, b = SN.sensor_noise(s, 1, 400), SN.sensor_noise(s, 2, 400)
    assert a.shape == (400, SN.NOISE_SIZE) and not a.flags.writeable
    np.testing.assert_array_equal(a, SN.noise_draw(1, 400))
    assert not np.allclose(a, b)
    wind_stream = np.random.default_rng(1).standard_normal((400, SN.NOISE_SIZE))
    assert not np.allclose(a, wind_stream)  # not the wind's draws
    assert 0.95 < a.std() < 1.05 and abs(a.mean()) < 0.05
    assert SN.sensor_noise(SN.SensorSettings(latency_ms=20), 1, 400).shape == (1, SN.NOISE_SIZE)  # none drawn


# --- the engines, the batch, sweeps and tune ------------------------------------------
def test_engines_are_bit_identical_with_sensors_and_a_wrong_model():
    preset = load_preset("paper-outdoor", ["sim.duration=3", *ALL_ON])
    series = preset.build_disturbances()
    for name in K.CONTROLLERS:
        a = Simulation(preset, name, series=series)
        b = Simulation(preset, name, series=series, engine="reference")
        a.run()
        b.run()
        np.testing.assert_array_equal(a.trace.data, b.trace.data, err_msg=name)
        # and the whole-run loop (the preview) flies the same bits
        np.testing.assert_array_equal(K.run_preset(preset, name, series).trace, a.trace.data, err_msg=name)


def test_trace_holds_the_true_state_while_the_controller_sees_the_measured_one():
    noisy = load_preset("paper-sim", ["sim.duration=2", "sensors.position_std=0.5"])
    clean = load_preset("paper-sim", ["sim.duration=2"])
    a, b = K.run_preset(noisy, "super-twisting"), K.run_preset(clean, "super-twisting")
    assert a["x"][0] == b["x"][0] == 5.0  # the first row: the true initial position, not a noisy one
    assert a["s_x"][0] != b["s_x"][0]  # the controller's s is computed from what it sees
    # the plant's path moves smoothly (no 0.5 m jumps from the noise); the measurement does not
    assert np.max(np.abs(np.diff(a["x"]))) < 0.05


def test_a_vehicle_with_sensors_flies_in_a_batch_as_it_does_alone():
    base = load_preset("paper-outdoor", ["sim.duration=6"])
    noisy = load_preset("paper-outdoor", ["sim.duration=6", *ALL_ON])
    batches = [K.batch_from_preset(p, ["pd", "super-twisting", "pid"], seeds=[3, 11]) for p in (noisy, base)]
    assert batches[0].noise is not None and batches[0].noise.shape[0] == 2
    assert batches[1].model is None and batches[1].noise is None  # the true state and model: nothing extra
    # one batch of 12 vehicles: six with sensors and a wrong model, six without
    b0, b1 = batches
    metrics, _, _, final = K.run_batch(
        np.vstack([b0.x0, b1.x0]), np.vstack([b0.gains, b1.gains]), np.concatenate([b0.ctrl, b1.ctrl]),
        np.vstack([b0.params, b1.params]), np.vstack([b0.ref, b1.ref]), b0.wind,
        np.concatenate([b0.wind_idx, b1.wind_idx]), b0.tau, None, b0.period, b0.substeps, b0.dt, b0.n_steps,
        1.0, np.vstack([b0.bands, b1.bands]), np.vstack([b0.model, SN.model_from_params(b1.params)]), b0.noise,
        np.concatenate([b0.noise_idx, np.zeros(6, dtype=np.int64)]),
    )  # fmt: skip
    for i, v in enumerate(b0.vehicles + b1.vehicles):
        p = load_preset("paper-outdoor", ["sim.duration=6", f"sim.seed={v.seed}", *(ALL_ON if i < 6 else [])])
        sim = Simulation(p, v.controller)
        sim.run()
        np.testing.assert_array_equal(final[i], sim.x, err_msg=str((i, v)))
        ref = compute_metrics(sim, 1.0)
        assert metrics[i, 0, 0] == pytest.approx(ref["x"].rmse, rel=1e-9), (i, v)
    assert not np.array_equal(final[0], final[6])  # the sensors changed the flight


def test_sweeps_fly_sensors_one_flight_per_seed_and_grid_their_keys():
    p = load_preset("paper-sim", ["sim.duration=6"])
    res = run_sweep(p, {"sensors.position_std": [0.0, 0.2]}, seeds=[1, 2], metrics_from=2.0)
    # no wind: the clean cell flies once, the noisy cell once per seed
    assert res.flights == 3
    for c, std in enumerate((0.0, 0.2)):
        for s, seed in enumerate((1, 2)):
            q = load_preset(
                "paper-sim", ["sim.duration=6", f"sim.seed={seed}", f"sensors.position_std={std}"]
            )
            run = Simulation(q, "super-twisting")
            run.run()
            assert res.values[c, s, 0] == pytest.approx(compute_metrics(run, 2.0)["x"].rmse, rel=1e-9)
    assert res.values[1, 0, 0] != res.values[1, 1, 0]  # two seeds, two noise realisations
    assert res.values[1].mean() > res.values[0].mean()


def test_tune_flies_the_preset_sensors_and_model():
    p = load_preset("paper-sim", ["sim.duration=5", "sensors.position_std=0.2", "sensors.latency_ms=20"])
    flyer = _Flyer(p, "super-twisting", [1, 4], "rmse", 1.0, Limits())
    values = np.array([[getattr(getattr(p.super_twisting, t.key.split(".")[1]), t.key.split(".")[2])
                        for t in flyer.tunables]])  # fmt: skip
    got = flyer.evaluate(values)[0].metric
    want = []
    for seed in (1, 4):
        sim = Simulation(load_preset("paper-sim", ["sim.duration=5", "sensors.position_std=0.2",
                                                   "sensors.latency_ms=20", f"sim.seed={seed}"]), "super-twisting")  # fmt: skip
        sim.run()
        m = compute_metrics(sim, 1.0)
        want += [m["x"].rmse, m["y"].rmse]
    assert got == pytest.approx(np.mean(want), rel=1e-9)


# --- validation -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("item", "words"),
    [
        ("sensors.position_std=-0.1", "sensors.position_std: must be >= 0"),
        ("sensors.latency_ms=600", "sensors.latency_ms: must be <= 500"),
        ("sensors.position_rate_hz=nan", "sensors.position_rate_hz: must be a finite number"),
        ("sensors.attitude_std_deg='big'", "sensors.attitude_std_deg: expected a number"),
        ("sensors.gps=1", "unknown key 'gps' in sensors"),
        ("controller_model.mass=0", "controller_model.mass: must be > 0"),
        ("controller_model.inertia=[0.01, 0.01]", "controller_model.inertia: expected 3 numbers"),
    ],
)
def test_bad_sensor_and_model_keys_are_one_line_exit_2(item, words):
    with pytest.raises(PresetError) as err:
        load_preset("paper-sim", [item])
    assert words in str(err.value)
    if item not in CLI_CASES:
        return  # the command line words every PresetError the same way: two cases show it
    r = run_cli("run", "--preset", "paper-sim", "--set", item)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_a_file_with_a_bad_sensor_key_names_the_file(tmp_path):
    f = tmp_path / "noisy.toml"
    f.write_text("[sensors]\nlatency_ms = -5\n")
    r = run_cli("run", "--preset", str(f))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(f) in lines[0] and "sensors.latency_ms: must be >= 0" in lines[0], r.stderr


# --- the effects on paper-sim with super-twisting, and the teaching presets --------------
def _late(preset, controllers=("super-twisting",)):  # type: ignore[no-untyped-def]
    """Late-window (t >= 20 s) RMSE (x, y), mean altitude error and RMS of s (x, y), per controller."""
    out = {}
    for name in controllers:
        run = K.run_preset(preset, name)
        late = run["t"] >= LATE
        rms = [float(np.sqrt(np.mean((run[a][late] - run[f"{a}_ref"][late]) ** 2))) for a in "xy"]
        s = [float(np.sqrt(np.mean(run[f"s_{a}"][late] ** 2))) for a in "xy"]
        z = float(np.mean(run["z"][late] - run["z_ref"][late])) if late.any() else math.nan
        out[name] = {"rmse": rms, "z": z, "s": s, "diverged": run.div_time}
    return out


def _same_as_paper_sim(name: str, sets: list[str]) -> None:
    """A teaching preset is paper-sim with ``sets``: its caption's comparisons with paper-sim are fair."""
    import dataclasses

    a, b = load_preset(name), load_preset("paper-sim", sets)
    assert dataclasses.replace(a, name=b.name, description=b.description) == b


@pytest.mark.slow
def test_position_noise_of_5_cm_raises_the_late_rmse_at_least_1_5_times(paper_sim):
    clean = _late(paper_sim)["super-twisting"]
    noisy = _late(load_preset("paper-sim", ["sensors.position_std=0.05"]))["super-twisting"]
    assert noisy["diverged"] is None
    for a in range(2):
        assert noisy["rmse"][a] >= 1.5 * clean["rmse"][a], (a, noisy, clean)


@pytest.mark.slow
def test_wrong_mass_preset_flies_high_by_what_the_altitude_pd_implies(paper_sim):
    """controller_model.mass = 1.43 (wrong-mass): every controller flies g (1 - m / m_believed) / k_Pz high; x, y as before."""
    _same_as_paper_sim("wrong-mass", ["controller_model.mass=1.43"])
    p = load_preset("wrong-mass")
    predicted = p.vehicle.gravity * (1.0 - p.vehicle.mass / 1.43) / p.altitude.kp  # 0.566 m
    names = K.CONTROLLERS
    clean, wrong = _late(paper_sim, names), _late(p, names)
    for name in names:
        assert wrong[name]["diverged"] is None, name
        assert abs(clean[name]["z"]) < 0.01, name
        assert wrong[name]["z"] == pytest.approx(predicted, rel=0.02), name
        for a in range(2):
            assert wrong[name]["rmse"][a] == pytest.approx(clean[name]["rmse"][a], rel=0.05), (name, a)


@pytest.mark.slow
def test_late_control_preset_30_ms_flies_and_lets_s_cycle(paper_sim):
    """sensors.latency_ms = 30 (late-control): super-twisting flies, s no longer settles, the error grows;
    the pd hardly notices and the pid stays within 2 cm; at 50 ms the pid diverges, super-twisting not."""
    _same_as_paper_sim("late-control", ["sensors.latency_ms=30"])
    names = ("pd", "super-twisting", "pid")
    clean, late = _late(paper_sim, names), _late(load_preset("late-control"), names)
    st, st0 = late["super-twisting"], clean["super-twisting"]
    assert st["diverged"] is None
    for a in range(2):
        assert st["rmse"][a] >= 4.0 * st0["rmse"][a], (a, st, st0)
        assert st["s"][a] >= 10.0 * st0["s"][a], (a, st, st0)
        assert late["pd"]["rmse"][a] == pytest.approx(clean["pd"]["rmse"][a], rel=0.05), a
        assert late["pid"]["rmse"][a] <= 0.02, a
    at50 = _late(load_preset("paper-sim", ["sensors.latency_ms=50"]), ("super-twisting", "pid"))
    assert at50["pid"]["diverged"] is not None and at50["pid"]["diverged"] <= 0.3
    assert at50["super-twisting"]["diverged"] is None


@pytest.mark.slow
def test_gps_noise_preset_noise_sets_the_error(paper_sim):
    """gps-noise: super-twisting's late RMSE >= 10x paper-sim's; its lead over the pd under 1.5x."""
    _same_as_paper_sim(
        "gps-noise", ["sensors.position_std=0.5", "sensors.position_rate_hz=5", "sensors.velocity_std=0.1"]
    )
    names = ("pd", "super-twisting")
    clean, gps = _late(paper_sim, names), _late(load_preset("gps-noise"), names)
    for a in range(2):
        assert clean["pd"]["rmse"][a] >= 20.0 * clean["super-twisting"]["rmse"][a], a  # paper-sim's lead
        assert gps["super-twisting"]["rmse"][a] >= 10.0 * clean["super-twisting"]["rmse"][a], a
        assert (
            gps["super-twisting"]["rmse"][a] < gps["pd"]["rmse"][a] < 1.5 * gps["super-twisting"]["rmse"][a]
        ), a


# --- the dashboard and the run summary ---------------------------------------------------
def test_a_sensor_slider_starts_a_new_run_flown_with_the_sensors(paper_sim):
    from stviz.app.dashboard import SENSOR_SLIDERS
    from stviz.app.loop import SetCompare, SetField, SimLoop

    keys = {spec.key for spec in SENSOR_SLIDERS}
    assert keys == {f"sensors.{f}" for f in SN.SensorSettings.__dataclass_fields__}  # one slider per key
    loop = SimLoop(paper_sim)
    loop.post(SetCompare(True, ("pd", "super-twisting")))
    loop.playing, loop.speed = True, 1.0
    for _ in range(20):
        loop.advance(0.05)
    assert all(f.sim.k > 0 for f in loop.flights)
    loop.post(SetField("sensors.latency_ms", 30.0))
    loop.post(SetField("sensors.position_std", 0.3))
    loop.advance(0.0)
    assert loop.preset.sensors.latency_ms == 30.0 and loop.preset.sensors.position_std == 0.3
    for f in loop.flights:  # a new run: from t = 0, every flight seeing the sensors
        assert f.sim.k == 0 and f.sim.preset.sensors.position_std == 0.3
    for _ in range(20):
        loop.advance(0.05)
    a, b = (f.sim for f in loop.flights)
    # both controllers see one noise realisation, and the preview flies what the run flies
    np.testing.assert_array_equal(a._noise3, b._noise3)
    run = K.run_preset(loop.preset, b.controller_name)
    np.testing.assert_array_equal(run.trace[: b.trace.n], b.trace.data)
    loop.post(SetField("sensors.latency_ms", -3.0))
    loop.advance(0.0)
    assert loop.preset.sensors.latency_ms == 30.0  # refused, with a notice


def test_run_summary_reports_the_latency_as_flown(tmp_path):
    r = run_cli(
        "run", "--preset", "paper-sim", "--set", "sim.duration=1", "--set", "sensors.latency_ms=34",
        "--set", "controller_model.mass=1.2", "--out", str(tmp_path),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "latency 34 ms flown as 3 control periods = 30 ms" in r.stdout
    import json

    side = json.loads((tmp_path / "summary.json").read_text())["controller_side"]
    assert side["sensors"]["delay_periods"] == 3 and side["sensors"]["latency_effective_ms"] == 30.0
    assert side["controller_model"]["mass"] == 1.2 and side["vehicle"]["mass"] == 1.1
