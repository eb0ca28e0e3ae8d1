"""``stviz bench``: how fast the compiled kernel is on this machine.

Figures, not pass/fail. Every figure but ``compile_s`` is measured warm (numba's
machine code already loaded):

- ``compile_s``: the first run after install, in a fresh process with an empty
  numba cache (``NUMBA_CACHE_DIR`` set to a new directory): the first
  super-twisting control step (``Simulation.step``, what ``stviz run`` and the
  dashboard step), the first whole run (``simulate``) and the first batch
  (``run_batch``). All three fly one compiled loop (``stviz.kernel._fly``) with
  the plant and the super-twisting piece: the first compiles those three, split
  with a helper process when a core is idle (``STVIZ_COMPILE_PROCESSES=1``: one
  process, ``=2``: the helper whatever the load).
- ``single_run_ms``: one 35 s ``paper-sim`` run through ``stviz.kernel.run_preset``,
  median of several per controller, the slowest controller's median;
  ``realtime_factor`` = 35 s / that.
- ``batch_vehicle_seconds_per_s``: 1,000 vehicles x 35 s of ``paper-outdoor``
  (Dryden wind), each with its own L per axis and its own wind seed, in one
  ``BatchSpec.run``: simulated vehicle-seconds per wall second (median of 3).
  ``batch_end_to_end_vehicle_seconds_per_s`` also counts building the batch
  (``batch_setup_s``: ``batch_from_preset`` with no wind kept from before, so
  drawing the 1,000 winds cold); ``batch_setup_kept_s`` is the same build when
  the winds were drawn before (``stviz.disturbance`` keeps them), and
  ``batch_end_to_end_kept_vehicle_seconds_per_s`` the end-to-end figure with it;
  ``batch_setup_normals_s`` is the floor of the cold set-up: the 1,000 seeds'
  normal draws alone, on one thread.
- ``tune_s``: ``stviz tune`` on ``paper-sim`` for pid and super-twisting at a
  budget of 10,000 flights each (one wind seed, the command's defaults);
  ``tune_kernel_s`` is the part spent in the batch kernel (one call per
  generation), the rest is the optimizer and the cost bookkeeping.
- ``preview_ms``: the dashboard's preview after a gain change: the changed
  preset (``with_fields``), a 40 s ``paper-sim`` run through the kernel and the
  (n, 3) path the scene draws.
- ``run_process_s``: ``python -m stviz run --preset paper-sim`` as a process,
  the second of two runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stviz.errors import UserError

#: the keys ``--json`` always has (positive numbers)
REQUIRED = (
    "single_run_ms",
    "realtime_factor",
    "batch_vehicle_seconds_per_s",
    "batch_end_to_end_vehicle_seconds_per_s",
    "preview_ms",
    "compile_s",
    "tune_s",
)
TUNE_BUDGET = 10_000  #: flights per controller of the tune figure
TUNE_CONTROLLERS = ("pid", "super-twisting")
SINGLE_S = 35.0  #: simulated seconds of a single run and of each batch vehicle
COMPILING = "compiling the kernel (first run after install, a few seconds)…"

# run in a fresh interpreter with an empty numba cache: what the first run after install pays
_FRESH = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from stviz import kernel as K
from stviz.presets import load_preset
from stviz.sim import Simulation
t1 = time.perf_counter()
p = load_preset("paper-sim", ["sim.duration=1"])
Simulation(p, "super-twisting").step()
t2 = time.perf_counter()
K.run_preset(p, "super-twisting")
t3 = time.perf_counter()
K.batch_from_preset(p, "super-twisting", seeds=[1, 2]).run(0.0)
t4 = time.perf_counter()
helped = [job for _, there in K.COMPILES for job in there]
print(json.dumps({"import_s": t1 - t0, "control_step_s": t2 - t1, "simulate_s": t3 - t2, "run_batch_s": t4 - t3,
                  "helper_jobs": ["/".join(map(str, job)) for job in helped]}))
"""


def _project_env() -> dict[str, str]:
    """The environment for child processes, with this stviz importable whether installed or not."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def machine() -> dict[str, Any]:
    """CPU model (from /proc/cpuinfo), cores, Python and the numeric libraries' versions."""
    import numba
    import numpy
    import scipy

    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 1
    from stviz.kernel import batch_threads
    from stviz.model import LANES

    flags: set[str] = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    simd = next((f for f in ("avx512f", "avx2", "avx", "sse4_2") if f in flags), "unknown")
    return {
        "cpu": cpu or platform.processor() or "unknown",
        "cores": os.cpu_count() or 1,
        "usable_cores": usable,
        "platform": f"{platform.system()} {platform.machine()}",
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,
        "batch_threads": batch_threads(),
        "lanes": LANES,
        "simd": simd,
    }


def _load() -> float | None:
    """The 1-minute load average (other work on the machine skews every figure)."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def _median_ms(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def _fresh_compile(log: Callable[[str], None]) -> dict[str, Any] | None:
    """Time the first kernel calls in a new interpreter with an empty numba cache (None if it failed)."""
    with tempfile.TemporaryDirectory(prefix="stviz-bench-numba-") as cache:
        env = _project_env()
        env["NUMBA_CACHE_DIR"] = cache
        env.pop("STVIZ_JIT", None)
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _FRESH], capture_output=True, text=True, env=env, timeout=600
            )
        except (OSError, subprocess.TimeoutExpired) as err:
            log(f"  fresh-process compile failed ({err}); timing the first calls in this process instead")
            return None
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        log(f"  fresh-process compile failed ({tail}); timing the first calls in this process instead")
        return None
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    return {k: (v if k == "helper_jobs" else float(v)) for k, v in out.items()}


def _process_run(log: Callable[[str], None]) -> tuple[float | None, str]:
    """Wall time of ``python -m stviz run --preset paper-sim``, the second of two runs."""
    cmd = [sys.executable, "-m", "stviz", "run", "--preset", "paper-sim"]
    env = _project_env()
    times = []
    with tempfile.TemporaryDirectory(prefix="stviz-bench-run-") as cwd:
        for _ in range(2):
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, timeout=300)
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
                log(f"  stviz run exited {proc.returncode}: {tail}")
                return None, f"exit status {proc.returncode}: {tail}"
    return times[1], "python -m stviz run --preset paper-sim, second of two runs"


def _time_tune(preset: Any, budget: int) -> dict[str, Any]:
    """Wall time of ``stviz tune`` for :data:`TUNE_CONTROLLERS` at ``budget``, and the kernel's share."""
    from stviz.sweep import tune as T

    kernel = {"s": 0.0, "calls": 0}
    fly = T.fly_population

    def timed(*args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fly(*args)
        finally:
            kernel["s"] += time.perf_counter() - t0
            kernel["calls"] += 1

    T.fly_population = timed  # type: ignore[assignment]
    try:
        t0 = time.perf_counter()
        report = T.tune(preset, list(TUNE_CONTROLLERS), budget=budget)
        wall = time.perf_counter() - t0
    finally:
        T.fly_population = fly  # type: ignore[assignment]
    return {
        "tune_s": wall,
        "tune_kernel_s": kernel["s"],
        "tune_generations": kernel["calls"],
        "tune_budget": budget,
        "tune_flights": sum(r.flights for r in report.results.values()),
    }


def run_bench(quick: bool = False, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure every figure; ``quick`` uses fewer repeats and vehicles (for tests). Returns a JSON-able dict."""
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    t_bench = time.perf_counter()
    load_start = _load()
    from stviz._jit import JIT_ACTIVE

    if not JIT_ACTIVE:
        raise UserError(
            "stviz bench: the kernel is not compiled (STVIZ_JIT=0 or numba missing); nothing to time"
        )

    repeats = 2 if quick else 7
    sim_repeats = 1 if quick else 3
    n_vehicles = 40 if quick else 1000
    out: dict[str, Any] = {"quick": quick}
    notes: dict[str, str] = {}

    # --- compile ------------------------------------------------------------------
    say(COMPILING)
    fresh = None if quick else _fresh_compile(say)
    t0 = time.perf_counter()
    import numpy as np

    from stviz import kernel as K
    from stviz.presets import load_preset, with_fields
    from stviz.results import run_one
    from stviz.sim import Simulation

    t_import = time.perf_counter() - t0
    p1 = load_preset("paper-sim", ["sim.duration=1"])
    t0 = time.perf_counter()
    Simulation(p1, "super-twisting").step()
    K.run_preset(p1, "super-twisting")
    K.batch_from_preset(p1, "super-twisting", seeds=[1, 2]).run(0.0)
    warmup = time.perf_counter() - t0
    hits = sum(K._fly.stats.cache_hits.values())
    misses = sum(K._fly.stats.cache_misses.values())
    out["warmup_s"] = warmup
    out["import_s"] = t_import
    if misses:
        notes["warmup_s"] = "this process's first kernel calls: compiled (numba's cache was cold or stale)"
    elif hits:
        notes["warmup_s"] = "this process's first kernel calls: loaded from numba's cache"
    else:
        notes["warmup_s"] = "this process's first kernel calls: already loaded in this process"
    if fresh is not None:
        out["compile_s"] = fresh["control_step_s"] + fresh["simulate_s"] + fresh["run_batch_s"]
        out["compile_parts_s"] = {k: fresh[k] for k in ("control_step_s", "simulate_s", "run_batch_s")}
        out["compile_helper_jobs"] = fresh["helper_jobs"]
        notes["compile_s"] = (
            "fresh process, empty numba cache: first control_step + simulate + run_batch "
            "(all three fly the one compiled loop with the plant and the super-twisting piece, so the first "
            "call compiles those and the others reuse them; "
            f"{os.environ.get('STVIZ_COMPILE_PROCESSES', '').strip() or 'up to 2'} compile process(es); "
            f"a helper process compiled: {', '.join(fresh['helper_jobs']) or 'nothing'})"
        )
    else:
        out["compile_s"] = warmup
        notes["compile_s"] = "in this process: " + notes["warmup_s"].split(": ", 1)[1]
    say(f"  compile {out['compile_s']:.2f} s; warm-up here {warmup:.2f} s")

    # --- one vehicle ----------------------------------------------------------------
    say("timing single runs…")
    p35 = load_preset("paper-sim", [f"sim.duration={SINGLE_S:g}"])
    by_ctrl = {c: _median_ms(lambda c=c: K.run_preset(p35, c), repeats) for c in K.CONTROLLERS}
    slowest = max(by_ctrl, key=lambda c: by_ctrl[c])
    out["single_run_ms"] = by_ctrl[slowest]
    out["single_run_ms_by_controller"] = by_ctrl
    notes["single_run_ms"] = (
        f"35 s paper-sim via stviz.kernel.run_preset; the slowest controller's ({slowest}) median of {repeats}"
    )
    out["realtime_factor"] = SINGLE_S / (out["single_run_ms"] / 1e3)
    notes["realtime_factor"] = "35 s / single_run_ms"
    sim_by_ctrl = {c: _median_ms(lambda c=c: run_one(p35, c), sim_repeats) for c in K.CONTROLLERS}
    out["single_run_sim_ms"] = max(sim_by_ctrl.values())
    notes["single_run_sim_ms"] = (
        f"the same through stviz.sim.Simulation + metrics (what stviz run flies), slowest median of {sim_repeats}"
    )

    # --- a batch ----------------------------------------------------------------------
    say(f"timing a batch of {n_vehicles} vehicles…")
    pb = load_preset("paper-outdoor", [f"sim.duration={SINGLE_S:g}"])
    rng = np.random.default_rng(20261212)
    st = pb.super_twisting
    variants = [
        dataclasses.replace(
            pb.gains,
            super_twisting=dataclasses.replace(
                st, x=dataclasses.replace(st.x, L=float(lx)), y=dataclasses.replace(st.y, L=float(ly))
            ),
        )
        for lx, ly in rng.uniform(2.0, 20.0, size=(n_vehicles, 2))
    ]
    from stviz.disturbance import clear_wind_cache

    def build() -> Any:
        return K.batch_from_preset(
            pb, "super-twisting", variants, seeds=list(range(1, n_vehicles + 1)), grid=False
        )

    setups, kept, runs = [], [], []
    for _ in range(sim_repeats):
        clear_wind_cache()  # what a batch of new seeds pays: every wind drawn now
        t0 = time.perf_counter()
        spec = build()
        setups.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = spec.run(metrics_from=0.0)
        runs.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        build()  # the same seeds again: the kept draws
        kept.append(time.perf_counter() - t0)
    clear_wind_cache()
    # what bounds the cold set-up: the normals a Dryden draw needs (3 axes x n samples, plus its
    # initial state), drawn alone on one thread
    noise = np.empty(3 * spec.wind.shape[1] + 5)
    t0 = time.perf_counter()
    for seed in range(1, n_vehicles + 1):
        np.random.default_rng(seed).standard_normal(out=noise)
    out["batch_setup_normals_s"] = time.perf_counter() - t0
    notes["batch_setup_normals_s"] = (
        f"the {n_vehicles} seeds' normal draws alone, one thread: the floor of batch_setup_s"
    )
    out["batch_setup_s"] = statistics.median(setups)
    out["batch_setup_kept_s"] = statistics.median(kept)
    notes["batch_setup_kept_s"] = (
        "the same batch built again: its winds were kept (stviz.disturbance.wind_draws)"
    )
    batch_s = statistics.median(runs)
    flown = float(np.sum(np.where(np.isnan(res.div_time), spec.n_steps * spec.period, res.div_time)))
    out["batch_s"] = batch_s
    out["batch_vehicles"] = n_vehicles
    out["batch_diverged"] = int(np.sum(~np.isnan(res.div_time)))
    out["batch_vehicle_seconds_per_s"] = flown / batch_s
    out["batch_threads"] = K.batch_threads()
    notes["batch_vehicle_seconds_per_s"] = (
        f"{n_vehicles} vehicles x 35 s paper-outdoor (Dryden wind), super-twisting with L per axis "
        f"uniform in [2, 20] and wind seeds 1..{n_vehicles}, BatchSpec.run on {K.batch_threads()} "
        f"threads, median of {sim_repeats}; seconds actually flown / wall seconds"
    )
    out["batch_end_to_end_vehicle_seconds_per_s"] = flown / (batch_s + out["batch_setup_s"])
    out["batch_end_to_end_kept_vehicle_seconds_per_s"] = flown / (batch_s + out["batch_setup_kept_s"])
    notes["batch_end_to_end_kept_vehicle_seconds_per_s"] = (
        "the same with batch_setup_kept_s: a batch whose winds were drawn before (tune, sweeps, a rerun)"
    )
    notes["batch_end_to_end_vehicle_seconds_per_s"] = (
        f"the same, counting batch_setup_s too (drawing the {n_vehicles} Dryden winds cold and packing the arrays)"
    )

    # --- stviz tune ----------------------------------------------------------------------
    budget = 300 if quick else TUNE_BUDGET
    say(f"timing stviz tune ({', '.join(TUNE_CONTROLLERS)}, {budget} flights each)…")
    out.update(_time_tune(load_preset("paper-sim"), budget))
    notes["tune_s"] = (
        f"stviz tune --preset paper-sim --controller {','.join(TUNE_CONTROLLERS)} --budget {budget} "
        f"(1 seed, metrics from 20 s): {out['tune_flights']} flights, {out['tune_kernel_s']:.1f} s of it "
        f"in the batch kernel ({out['tune_generations']} calls, one per generation), the rest the optimizer"
    )

    # --- the dashboard's preview ------------------------------------------------------------
    say("timing the preview…")
    p40 = load_preset("paper-sim")
    series = p40.build_disturbances()  # the dashboard keeps its realisation
    g1 = p40.super_twisting.x.g1
    step = [0]

    def preview() -> Any:
        step[0] += 1
        new = with_fields(p40, {"super_twisting.x.g1": g1 + 0.01 * step[0]}, check_hurwitz=False)
        run = K.run_preset(new, new.controller, dataclasses.replace(series))
        stride = max(1, round(0.1 / new.sim.control_period))
        return np.column_stack((run["x"], run["y"], run["z"]))[::stride]

    out["preview_ms"] = _median_ms(preview, repeats)
    notes["preview_ms"] = (
        f"gain change -> with_fields -> 40 s paper-sim kernel run -> (n, 3) path, median of {repeats}"
    )

    # --- the whole process ----------------------------------------------------------------
    say("timing `python -m stviz run --preset paper-sim` (two processes)…")
    out["run_process_s"], notes["run_process_s"] = _process_run(say)

    out["machine"] = machine()
    out["machine"]["load_average"] = {"start": load_start, "end": _load()}
    out["notes"] = notes
    out["bench_s"] = time.perf_counter() - t_bench
    return out


def format_report(r: dict[str, Any]) -> str:
    """The figures as the readable text ``stviz bench`` prints."""
    m = r["machine"]
    lines = [
        f"stviz bench{' (quick)' if r.get('quick') else ''}: {m['cpu']}, {m['cores']} cores "
        f"({m['usable_cores']} usable), {m['platform']}",
        f"Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, scipy {m['scipy']}; "
        f"batches on {m['batch_threads']} threads, {m['lanes']} vehicles a block (CPU has {m['simd']})",
    ]
    load = m.get("load_average") or {}
    if load.get("start") is not None:
        lines.append(
            f"load average {load['start']:.2f} at the start, {load['end']:.2f} at the end "
            f"(other work on the {m['usable_cores']} cores slows every figure)"
        )
    lines.append("")
    notes = r["notes"]
    by = ", ".join(f"{c} {v:.1f}" for c, v in r["single_run_ms_by_controller"].items())
    rows = [
        ("compile_s", f"{r['compile_s']:.2f} s", notes["compile_s"]),
        ("warmup_s", f"{r['warmup_s']:.2f} s", notes["warmup_s"]),
        ("single_run_ms", f"{r['single_run_ms']:.1f} ms", f"{notes['single_run_ms']} ({by} ms)"),
        ("realtime_factor", f"{r['realtime_factor']:.0f} x", notes["realtime_factor"]),
        ("single_run_sim_ms", f"{r['single_run_sim_ms']:.0f} ms", notes["single_run_sim_ms"]),
        (
            "batch_vehicle_seconds_per_s",
            f"{r['batch_vehicle_seconds_per_s']:.0f}",
            f"{notes['batch_vehicle_seconds_per_s']}; run {r['batch_s']:.2f} s, "
            f"setup {r['batch_setup_s']:.3f} s (its normals alone {r['batch_setup_normals_s']:.3f} s; "
            f"{r['batch_setup_kept_s']:.3f} s with the winds kept), "
            f"{r['batch_diverged']} diverged",
        ),
        (
            "batch_end_to_end_vehicle_seconds_per_s",
            f"{r['batch_end_to_end_vehicle_seconds_per_s']:.0f}",
            notes["batch_end_to_end_vehicle_seconds_per_s"],
        ),
        (
            "batch_end_to_end_kept_vehicle_seconds_per_s",
            f"{r['batch_end_to_end_kept_vehicle_seconds_per_s']:.0f}",
            notes["batch_end_to_end_kept_vehicle_seconds_per_s"],
        ),
        ("tune_s", f"{r['tune_s']:.1f} s", notes["tune_s"]),
        ("preview_ms", f"{r['preview_ms']:.1f} ms", notes["preview_ms"]),
        (
            "run_process_s",
            "-" if r["run_process_s"] is None else f"{r['run_process_s']:.2f} s",
            notes["run_process_s"],
        ),
    ]
    w0 = max(len(a) for a, _, _ in rows)
    w1 = max(len(b) for _, b, _ in rows)
    lines += [f"{a:<{w0}}  {b:>{w1}}  {c}" for a, b, c in rows]
    lines.append(f"(the whole bench took {r['bench_s']:.1f} s)")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``stviz bench``."""
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the text")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="fewer repeats and vehicles, no fresh-process compile (for tests)",
    )


def main(args: argparse.Namespace) -> int:
    """``stviz bench``: progress on stderr, the figures (text or ``--json``) on stdout."""
    result = run_bench(quick=bool(getattr(args, "quick", False)))
    if args.json:
        print(json.dumps(_finite(result), allow_nan=False))
    else:
        print(format_report(result))
    return 0


def _finite(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


__all__ = ["REQUIRED", "add_arguments", "format_report", "machine", "main", "run_bench"]
