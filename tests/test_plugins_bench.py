"""How fast a plug-in controller flies, next to the compiled built-ins: printed, never judged.

A plug-in flies on the Python reference engine (one Python step per control period), the
built-ins on the compiled loop; CI's log shows both (README, How fast a plug-in flies).
"""

from __future__ import annotations

import json
import os
import statistics
import time

import numpy as np
import pytest

from stviz import kernel as K
from stviz import plugins
from stviz.presets import load_preset
from stviz.sim import Simulation
from stviz.sweep import run_sweep
from tests.test_plugins import EXAMPLES, blocks, write

pytestmark = [pytest.mark.benchmark, pytest.mark.slow]


def median_s(fn, repeats: int = 3) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def test_a_plugin_run_and_sweep_beside_the_compiled_builtins(tmp_path):
    law = write(tmp_path, "my_law.py", blocks("Your own controller", "python")[0])
    plugins.load_files([law, EXAMPLES / "lqr.py", EXAMPLES / "adaptive_st.py"])
    try:
        p35 = load_preset("paper-sim", ["sim.duration=35"])
        K.run_preset(p35, "super-twisting")  # compiled (or loaded from numba's cache) before timing
        out: dict[str, object] = {"load_average": round(os.getloadavg()[0], 2)}
        run_s = {
            name: median_s(lambda n=name: Simulation(p35, n).run())
            for name in ("chain-poles", "lqr", "adaptive-st")
        }
        run_s["super-twisting (reference engine)"] = median_s(
            lambda: Simulation(p35, "super-twisting", engine="reference").run()
        )
        run_s["super-twisting (compiled, Simulation)"] = median_s(
            lambda: Simulation(p35, "super-twisting").run()
        )
        run_s["super-twisting (compiled, kernel.run_preset)"] = median_s(
            lambda: K.run_preset(p35, "super-twisting")
        )
        out["run_35s_s"] = {k: round(v, 4) for k, v in run_s.items()}

        # the law's own share of a step: horizontal() alone on the observations of a flight
        sim = Simulation(p35, "chain-poles")
        from stviz.control.base import observe

        obs = observe(sim.x, sim.reference.sample(0.0), p35.vehicle.gravity)
        law_s = median_s(lambda: [sim.controller.horizontal(obs) for _ in range(sim.n_steps)])
        out["chain_poles_law_share"] = round(law_s / run_s["chain-poles"], 3)

        outdoor = load_preset("paper-outdoor", ["sim.duration=35"])
        grid = {"controllers.lqr.q_pos": np.linspace(1.0, 20.0, 4)}
        t0 = time.perf_counter()
        res = run_sweep(outdoor, grid, seeds=10, controller="lqr", metrics_from=20)
        out["sweep_lqr_40_vehicles"] = {
            "wall_s": round(time.perf_counter() - t0, 2),
            **{k: res.timing[k] for k in ("vehicle_seconds_per_s", "backend")},
        }
        t0 = time.perf_counter()
        st = run_sweep(
            outdoor, {"L": np.linspace(2.0, 20.0, 4)}, seeds=10, controller="super-twisting", metrics_from=20
        )
        out["sweep_super_twisting_40_vehicles"] = {
            "wall_s": round(time.perf_counter() - t0, 2),
            "vehicle_seconds_per_s": st.timing["vehicle_seconds_per_s"],
        }
        print("plug-in bench:", json.dumps(out))
        assert all(v > 0 for v in run_s.values()) and res.flights == 40
    finally:
        plugins.unload_all()
