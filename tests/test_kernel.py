"""The compiled kernel against the reference path (Simulation with the Python controllers)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from stviz import kernel as K
from stviz import sim as S
from stviz.analysis import METRIC_NAMES
from stviz.control import REGISTRY
from stviz.control.gains import Gains
from stviz.model import P_CQUAD, P_TAUM
from stviz.presets import load_preset
from stviz.results import compute_metrics
from stviz.sim import DIVERGED, FINISHED, TRACE_COLUMNS, Simulation

CONTROLLERS = list(REGISTRY)
PRESETS = ("paper-sim", "paper-outdoor")
UNDERTUNED = ("st-undertuned", ["super_twisting.x.L=1", "super_twisting.y.L=1"])
ABS_TOL = 1e-9
REL_TOL = 1e-9


@pytest.fixture(scope="module")
def presets():
    return {name: load_preset(name) for name in PRESETS}


@pytest.fixture(scope="module")
def reference_runs(presets):
    """Simulation(preset, controller).run() for every preset and controller."""
    runs = {}
    for pname, preset in presets.items():
        for name in CONTROLLERS:
            sim = Simulation(preset, name, engine="reference")
            assert sim.run() == FINISHED
            runs[pname, name] = sim
    return runs


def close(a: float | None, b: float) -> bool:
    """Relative 1e-9 equality, NaN (the kernel) meaning None (the reference)."""
    if a is None or (isinstance(a, float) and math.isnan(a)):
        return math.isnan(b)
    return abs(a - b) <= REL_TOL * max(abs(a), abs(b), 1e-300)


# --- layouts ------------------------------------------------------------------------
def test_layouts_match_the_reference_path():
    assert K.KERNEL_COLUMNS == TRACE_COLUMNS
    assert K.ROW_SIZE == len(TRACE_COLUMNS)
    consts = {"t": K.C_T, "x": K.C_X, "x_ref": K.C_XREF, "vx": K.C_VX, "roll": K.C_ROLL, "p": K.C_P}
    consts |= {"thrust": K.C_THRUST, "tau_x": K.C_TAUX, "tau_y": K.C_TAUY, "tau_z": K.C_TAUZ}
    consts |= {"s_x": K.C_SX, "s_y": K.C_SY, "f1": K.C_F1, "wind_x": K.C_WINDX, "dist_x": K.C_DISTX}
    assert {name: S.COL[name] for name in consts} == consts
    assert (K.MAX_TILT_DEG, K.MAX_RATE, K.MAX_ERROR) == (S.MAX_TILT_DEG, S.MAX_RATE, S.MAX_ERROR)
    assert list(K.CONTROLLERS) == CONTROLLERS
    assert [K.controller_id(n) for n in CONTROLLERS] == [0, 1, 2, 3, 4]
    assert tuple(METRIC_NAMES)[K.M_SETTLING] == "settling_time"
    assert tuple(METRIC_NAMES)[K.M_CHATTERING] == "chattering"
    with pytest.raises(ValueError, match="unknown controller"):
        K.controller_id("lqr")


def test_pack_gains_puts_every_field_in_its_slot():
    g = Gains()
    st = dataclasses.replace(
        g.super_twisting,
        x=dataclasses.replace(g.super_twisting.x, k1=1.1, k2=1.2, k3=1.3, g1=1.4, g2=1.5),
        y=dataclasses.replace(g.super_twisting.y, k1=2.1, k2=2.2, k3=2.3, g1=2.4, g2=2.5),
    )
    v = K.pack_gains(dataclasses.replace(g, super_twisting=st))
    assert v.shape == (K.GAINS_SIZE,)
    assert list(v[K.G_STX_K1 : K.G_STX_G2 + 1]) == [1.1, 1.2, 1.3, 1.4, 1.5]
    assert list(v[K.G_STY_K1 : K.G_STY_G2 + 1]) == [2.1, 2.2, 2.3, 2.4, 2.5]
    assert v[K.G_PDA_MAX_TILT] == math.radians(g.pd.attitude.max_tilt_deg)
    assert (v[K.G_YAW_A1], v[K.G_YAW_A2]) == (g.yaw.a1, g.yaw.a2)
    assert np.all(np.isfinite(v))


# --- one vehicle ----------------------------------------------------------------------
@pytest.mark.parametrize("pname", PRESETS)
@pytest.mark.parametrize("name", CONTROLLERS)
def test_kernel_trace_equals_simulation_trace(presets, reference_runs, pname, name):
    ref = reference_runs[pname, name]
    run = K.run_preset(presets[pname], name)
    assert run.div_code == K.DIV_NONE and run.div_time is None
    assert run.trace.shape == ref.trace.data.shape == (ref.n_steps, len(TRACE_COLUMNS))
    for col in ("x", "y", "z", "roll", "pitch", "yaw", "tau_x", "tau_y", "tau_z", "s_x", "s_y"):
        assert np.max(np.abs(run[col] - ref.trace[col])) <= ABS_TOL, col
    assert np.max(np.abs(run.trace - ref.trace.data)) <= ABS_TOL  # every column
    assert np.max(np.abs(run.state - ref.x)) <= ABS_TOL


@pytest.mark.parametrize("name", CONTROLLERS)
def test_public_control_step_steps_like_simulation(name):
    """The dashboard's entry point, driven from Python one period at a time."""
    preset = load_preset("paper-outdoor", ["sim.duration=3"])
    sim = Simulation(preset, name, engine="reference")
    series = sim.series
    x = preset.initial_state()
    cstate = np.zeros(K.CSTATE_SIZE)
    g, p, r = K.pack_gains(preset.gains), preset.vehicle.as_array(), K.pack_reference(sim.reference)
    row = np.empty(K.ROW_SIZE)
    for k in range(sim.n_steps):
        sim.step()
        wind0, tau0 = series.at(k)
        wind1, tau1 = series.at(k + 1)
        code = K.control_step(
            x, cstate, K.controller_id(name), g, p, r, k, sim.period, sim.substeps, sim.dt,
            wind0, wind1, tau0, tau1, row,
        )  # fmt: skip
        assert code == K.DIV_NONE
        assert np.max(np.abs(row - sim.last_row)) <= ABS_TOL
        assert np.max(np.abs(x - sim.x)) <= ABS_TOL
    assert np.max(np.abs(cstate - sim.controller.state_vector())) <= ABS_TOL
    if name in ("super-twisting", "pid"):
        assert np.any(cstate != 0.0)
    else:
        assert np.all(cstate == 0.0)  # no state outside super-twisting and the PID


def test_divergence_at_the_same_time_in_both_paths():
    preset = load_preset(UNDERTUNED[0], UNDERTUNED[1])
    sim = Simulation(preset, "super-twisting", engine="reference")
    assert sim.run() == DIVERGED
    run = K.run_preset(preset, "super-twisting")
    assert run.div_code != K.DIV_NONE
    assert run.div_time == pytest.approx(sim.divergence.time, abs=1e-12)
    assert sim.divergence.time < 10.0  # within seconds, as the preset says
    assert run.trace.shape == sim.trace.data.shape
    assert np.max(np.abs(run.trace - sim.trace.data)) <= ABS_TOL
    reason = K.DIVERGENCE_REASONS[run.div_code]
    assert reason.split()[0] == sim.divergence.reason.split()[0]  # same check fired

    batch = K.batch_from_preset(
        load_preset(UNDERTUNED[0]), ["super-twisting", "pd"], [UNDERTUNED[1]], seeds=[preset.sim.seed]
    )
    res = batch.run(metrics_from=0.0)
    assert res.div_time[0] == pytest.approx(sim.divergence.time, abs=1e-12)
    assert res.div_code[0] == run.div_code
    m = compute_metrics(sim, 0.0)  # the reference's metrics of a diverged run cover the rows up to it
    for axis in ("x", "y"):
        for name in METRIC_NAMES:
            assert close(getattr(m[axis], name), res.metric(name, axis)[0]), (axis, name)
    pd_sim = Simulation(
        preset, "pd", engine="reference"
    )  # pd ignores the super-twisting gains: no divergence
    assert pd_sim.run() == FINISHED and math.isnan(res.div_time[1])


def test_check_state_codes():
    x = load_preset("paper-sim").initial_state()
    assert K.check_state(x, x[0], x[1], x[2]) == K.DIV_NONE
    assert K.check_state(x, x[0] + 101.0, x[1], x[2]) == K.DIV_ERROR
    y = x.copy()
    y[11] = 61.0
    assert K.check_state(y, y[0], y[1], y[2]) == K.DIV_RATE
    y = x.copy()
    y[6:10] = (math.cos(math.radians(43.0)), math.sin(math.radians(43.0)), 0.0, 0.0)  # roll 86 deg
    assert K.check_state(y, y[0], y[1], y[2]) == K.DIV_TILT
    y[3] = np.nan
    assert K.check_state(y, y[0], y[1], y[2]) == K.DIV_NONFINITE


def test_check_state_finds_a_non_finite_entry_wherever_it_is_and_a_huge_finite_one_is_not():
    x = load_preset("paper-sim").initial_state()
    for i in range(len(x)):
        for bad in (math.inf, -math.inf, math.nan):
            y = x.copy()
            y[i] = bad
            assert K.check_state(y, x[0], x[1], x[2]) == K.DIV_NONFINITE, (i, bad)
    y = x.copy()
    y[13:17] = 1e308  # rotor thrusts no other test looks at: finite, however large
    assert K.check_state(y, x[0], x[1], x[2]) == K.DIV_NONE


# --- batches --------------------------------------------------------------------------
@pytest.mark.parametrize(("pname", "start"), [("paper-sim", 20.0), ("paper-outdoor", 0.0)])
def test_batch_metrics_equal_compute_metrics(presets, reference_runs, pname, start):
    preset = presets[pname]
    batch = K.batch_from_preset(preset, "all")
    assert [v.controller for v in batch.vehicles] == CONTROLLERS
    res = batch.run(metrics_from=start)
    assert np.all(np.isnan(res.div_time))
    for i, name in enumerate(CONTROLLERS):
        ref = compute_metrics(reference_runs[pname, name], start)
        for a, axis in enumerate(("x", "y")):
            for j, metric in enumerate(METRIC_NAMES):
                assert close(getattr(ref[axis], metric), res.metrics[i, a, j]), (name, axis, metric)
        assert res.metrics_of(i)["x"]["rmse"] == pytest.approx(ref["x"].rmse, rel=REL_TOL)
        assert np.max(np.abs(res.final_state[i] - reference_runs[pname, name].x)) <= ABS_TOL


def test_a_vehicle_in_a_batch_flies_as_it_does_alone():
    preset = load_preset("paper-outdoor", ["sim.duration=12"])
    variants = [None, "super_twisting.x.L=4", ["super_twisting.y.g2=2.0", "smc.x.gain=40"], "pid.x.ki=1.5"]
    batch = K.batch_from_preset(preset, "all", variants, seeds=[3, 11])
    assert batch.size == len(CONTROLLERS) * 4 * 2
    res = batch.run(metrics_from=5.0)
    for i in (0, 5, 13, 22, 31, 39):
        v = batch.vehicles[i]
        alone = K.batch_from_preset(preset, [v.controller], [list(v.overrides) or None], seeds=[v.seed])
        one = alone.run(metrics_from=5.0)
        np.testing.assert_array_equal(one.metrics[0], res.metrics[i])
        np.testing.assert_array_equal(one.final_state[0], res.final_state[i])
        # and the single-vehicle loop on the same preset, seed and gains
        single_preset = load_preset("paper-outdoor", ["sim.duration=12", f"sim.seed={v.seed}", *v.overrides])
        run = K.run_preset(single_preset, v.controller)
        np.testing.assert_array_equal(run.state, res.final_state[i])
    # flat arguments: x0, G, ctrl, P, R, bands given once for every vehicle
    metrics, div_time, _, final = K.run_batch(
        batch.x0[0], batch.gains[0], int(batch.ctrl[0]), batch.params[0], batch.ref[0], batch.wind,
        np.zeros(3, dtype=np.int64), batch.tau, None, batch.period, batch.substeps, batch.dt, batch.n_steps,
        5.0, batch.bands[0],
    )  # fmt: skip
    np.testing.assert_array_equal(metrics[2], res.metrics[0])
    assert np.all(np.isnan(div_time))
    np.testing.assert_array_equal(final[1], res.final_state[0])


def test_seeds_give_different_winds_shared_by_every_controller():
    preset = load_preset("paper-outdoor", ["sim.duration=8"])
    batch = K.batch_from_preset(preset, ["super-twisting", "pd"], seeds=[1, 2, 1])
    assert batch.wind.shape[0] == 2  # one draw per distinct seed
    assert [v.seed for v in batch.vehicles] == [1, 2, 1, 1, 2, 1]
    w = batch.wind[batch.wind_idx]
    assert np.array_equal(w[0], w[2]) and np.array_equal(w[0], w[3])
    assert np.max(np.abs(w[0] - w[1])) > 0.1
    assert np.array_equal(w[1], w[4])
    own = preset.build_disturbances()  # the preset's own seed, 7
    other = K.batch_from_preset(preset, "pd", seeds=[preset.sim.seed])
    assert np.array_equal(other.wind[0], own.wind_speed * own.wind_unit)
    res = batch.run()
    assert res.metric("rmse", "y")[0] != res.metric("rmse", "y")[1]  # a different wind flown
    assert res.metric("rmse", "y")[0] == res.metric("rmse", "y")[2]  # the same one twice


def test_batch_accepts_gains_objects_and_refuses_other_tables():
    preset = load_preset("paper-sim", ["sim.duration=4"])
    st = preset.super_twisting
    weaker = dataclasses.replace(
        preset.gains, super_twisting=dataclasses.replace(st, x=dataclasses.replace(st.x, L=2.0))
    )
    batch = K.batch_from_preset(preset, "super-twisting", [weaker, "super_twisting.x.L=2"])
    np.testing.assert_array_equal(batch.gains[0], batch.gains[1])
    with pytest.raises(ValueError, match="only super_twisting"):
        K.batch_from_preset(preset, "pd", ["vehicle.mass=2"])
    with pytest.raises(ValueError, match="zipped"):
        K.batch_from_preset(preset, ["pd", "smc-sign"], seeds=[1, 2, 3], grid=False)
    zipped = K.batch_from_preset(preset, ["pd", "smc-sign", "pd"], seeds=[1, 2, 3], grid=False)
    assert [(v.controller, v.seed) for v in zipped.vehicles] == [("pd", 1), ("smc-sign", 2), ("pd", 3)]


@pytest.mark.parametrize("preset_name", ["paper-sim", "paper-outdoor", "st-undertuned"])
def test_simulation_engines_are_bit_identical(preset_name):
    """The dashboard and the CLI step through the kernel; the Python controllers are the reference."""
    preset = load_preset(preset_name)
    for name in REGISTRY:
        a = Simulation(preset, name, engine="kernel")
        b = Simulation(preset, name, engine="reference")
        assert a.run() == b.run()
        assert np.array_equal(a.trace.data, b.trace.data, equal_nan=True)
        assert (a.divergence is None) == (b.divergence is None)
        if a.divergence is not None:
            assert a.divergence == b.divergence


# --- blocks of LANES vehicles -----------------------------------------------------------
def _solo(batch, i, metrics_from):
    """Vehicle i of ``batch`` flown alone (a block of one lane: the compiler's scalar path)."""
    pick = [i]
    return K.run_batch(
        batch.x0[pick], batch.gains[pick], batch.ctrl[pick], batch.params[pick], batch.ref[pick],
        batch.wind, batch.wind_idx[pick], batch.tau, None, batch.period, batch.substeps, batch.dt,
        batch.n_steps, metrics_from, batch.bands[pick],
    )  # fmt: skip


def test_lanes_of_a_block_fly_as_each_vehicle_does_alone(monkeypatch):
    """19 vehicles = blocks of 8, 8 and 3: mixed controllers, gains, winds, vehicles, some diverging."""
    assert K.LANES == 8
    preset = load_preset("st-undertuned", ["sim.duration=10"])
    variants = [None, ["super_twisting.x.L=1", "super_twisting.y.L=1"], "pd.x.kp=1.5"]
    batch = K.batch_from_preset(preset, ["super-twisting", "pd", "smc-tanh"], variants, seeds=[1, 2])
    keep = [*range(batch.size), 0]  # 19 vehicles
    batch = dataclasses.replace(
        batch,
        x0=batch.x0[keep], gains=batch.gains[keep], ctrl=batch.ctrl[keep], params=batch.params[keep].copy(),
        ref=batch.ref[keep], wind_idx=batch.wind_idx[keep], bands=batch.bands[keep],
        vehicles=[batch.vehicles[i] for i in keep],
    )  # fmt: skip
    assert batch.size == 19
    batch.params[::3, P_TAUM] = 0.03  # motor lag and quadratic drag on some lanes
    batch.params[1::4, P_CQUAD] = 0.05
    res = batch.run(metrics_from=2.0)
    diverged = ~np.isnan(res.div_time)
    assert 0 < diverged.sum() < batch.size  # lanes stop mid-block while the others fly on
    for i in range(batch.size):
        metrics, div_time, code, final = _solo(batch, i, 2.0)
        np.testing.assert_array_equal(metrics[0], res.metrics[i])
        np.testing.assert_array_equal(final[0], res.final_state[i])
        np.testing.assert_array_equal(div_time[0], res.div_time[i])
        assert code[0] == res.div_code[i]
    # the same bits on one thread as on several
    monkeypatch.setenv("STVIZ_THREADS", "1")
    assert K.batch_threads() == 1
    again = batch.run(metrics_from=2.0)
    np.testing.assert_array_equal(again.metrics, res.metrics)
    np.testing.assert_array_equal(again.final_state, res.final_state)


def test_a_lagged_vehicle_in_a_batch_matches_the_reference_path():
    """Motor lag and quadratic drag through the SIMD lanes against the Python controllers, to 1e-9."""
    preset = load_preset("paper-outdoor", ["sim.duration=8", "vehicle.motor_time_constant=0.03",
                                           "vehicle.drag_quadratic=0.05"])  # fmt: skip
    batch = K.batch_from_preset(preset, "all", [None, None])  # 8 vehicles: one full block
    res = batch.run(metrics_from=1.0)
    for i, v in enumerate(batch.vehicles):
        sim = Simulation(preset, v.controller, engine="reference")
        assert sim.run() == FINISHED
        ref = compute_metrics(sim, 1.0)
        for a, axis in enumerate(("x", "y")):
            for j, metric in enumerate(METRIC_NAMES):
                assert close(getattr(ref[axis], metric), res.metrics[i, a, j]), (v.controller, axis, metric)
        assert np.max(np.abs(res.final_state[i] - sim.x)) <= ABS_TOL


def test_every_path_shares_one_compiled_loop():
    """Read-only and broadcast inputs are copied, not compiled for: one machine-code specialisation."""
    if not hasattr(K._fly, "signatures"):
        pytest.skip("interpreted (STVIZ_JIT=0)")
    preset = load_preset("paper-sim", ["sim.duration=0.5"])
    Simulation(preset, "pd").run()
    K.run_preset(preset, "smc-sign")
    batch = K.batch_from_preset(preset, "all", seeds=[1, 2])
    for arr in (batch.x0, batch.gains, batch.ctrl, batch.params, batch.ref, batch.wind, batch.tau):
        arr.setflags(write=False)
    batch.run()
    g = K.pack_gains(preset.gains)
    g.setflags(write=False)
    x, row = preset.initial_state(), np.empty(K.ROW_SIZE)
    z = np.zeros(3)
    K.control_step(x, np.zeros(2), 1, g, preset.vehicle.as_array(), batch.ref[0], 0, 0.01, 10, 0.001,
                   z, z, z, z, row)  # fmt: skip
    assert len(K._fly.signatures) == 1, K._fly.signatures
    with pytest.raises(ValueError, match="x must be a writable"):
        K.control_step(x[::2], np.zeros(2), 1, g, preset.vehicle.as_array(), batch.ref[0], 0, 0.01, 10,
                       0.001, z, z, z, z, row)  # fmt: skip


_COLD_FIRST_CALLS = r"""
import json, sys
from stviz import kernel as K
from stviz.control import laws
from stviz.presets import load_preset
from stviz.sim import Simulation
if sys.argv[1] == "spawn":  # another thread: the helper is a new interpreter, not a fork
    import threading
    threading.Thread(target=threading.Event().wait, daemon=True).start()
p = load_preset("paper-sim", ["sim.duration=0.5"])
sim = Simulation(p, "super-twisting")
sim.run()
out = {"pieces": sorted(map(list, K._PIECES))}
out["other_laws"] = {n: len(getattr(laws, n).signatures) for n in ("pd_axis", "pid_axis", "first_order_smc")}
out["hits"] = {"loop": sum(K._fly.stats.cache_hits.values())}
out["hits"].update({"/".join(map(str, k)): v.cache_hits for k, v in K._PIECES.items()})
batch = K.batch_from_preset(p, "all", seeds=[1, 2]).run()
out["loop_signatures"] = len(K._fly.signatures)
out["compiles"] = [[list(map(list, part)) for part in c] for c in K.COMPILES]
out["x"] = sim.x.tolist()
out["metrics"] = batch.metrics.tolist()
print(json.dumps(out))
"""


@pytest.mark.slow
@pytest.mark.parametrize(("processes", "helper"), [("2", "fork"), ("2", "spawn"), ("1", "fork")])
def test_a_cold_kernel_compiles_only_what_it_flies_in_two_processes(tmp_path, processes, helper):
    """With an empty numba cache the first run compiles the loop, the plant, the metric sums and its
    one controller (the other laws are pruned, not compiled); in two processes (a fork, or a new
    interpreter when the process has other threads) the helper's share comes from the cache it
    filled, nothing else does; the flights equal this process's."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    if not hasattr(K._fly, "signatures"):
        pytest.skip("interpreted (STVIZ_JIT=0)")
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one usable core: the kernel compiles in one process")
    root = str(Path(K.__file__).resolve().parent.parent)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=root)
    env[K.COMPILE_PROCESSES_ENV] = processes
    proc = subprocess.run([sys.executable, "-c", _COLD_FIRST_CALLS, helper], capture_output=True, text=True,
                          env=env, cwd=root, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["pieces"] == [
        ["lane", K.CTRL_ST, False],
        list(K.HELD_PLANT),
        ["sums"],
    ]  # paper-sim: no motor lag
    assert out["other_laws"] == {"pd_axis": 0, "pid_axis": 0, "first_order_smc": 0}
    (here, there), *later = out["compiles"]
    # the batch of every controller then compiles the other four laws in one go (kernel.prepare_ahead)
    assert len(later) == 1
    assert sorted(map(tuple, later[0][0] + later[0][1])) == [
        ("lane", i, False) for i in range(5) if i != K.CTRL_ST
    ]
    jobs = [K._LOOP, K.SUMS, K.HELD_PLANT, ("lane", K.CTRL_ST, False)]
    assert sorted(map(tuple, here + there)) == sorted(jobs)
    if processes == "2":  # shared as _split shares it, the helper paying its start
        assert [here, there] == [list(map(list, part)) for part in K._split(jobs, K._HELPER_START[helper])]
        assert here and there
    else:
        assert not there
    helped = {"/".join(map(str, job)) for job in there} if processes == "2" else set()
    assert out["hits"] == {job: int(job in helped) for job in out["hits"]}
    assert out["loop_signatures"] == 1
    preset = load_preset("paper-sim", ["sim.duration=0.5"])
    sim = Simulation(preset, "super-twisting")
    sim.run()
    assert out["x"] == sim.x.tolist()
    np.testing.assert_array_equal(
        np.array(out["metrics"]), K.batch_from_preset(preset, "all", seeds=[1, 2]).run().metrics
    )
