"""Flying interpreted while the kernel compiles elsewhere (``stviz._jit.run_interpreted``,
``stviz.app.warmup``): the same bits as compiled, nothing compiled meanwhile, and the
signatures handed from the warm-up process to the dashboard."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from stviz import _jit, kernel
from stviz.control import BUILTINS
from stviz.presets import load_preset
from stviz.sim import Simulation

pytestmark = pytest.mark.skipif(not _jit.JIT_ACTIVE, reason="numba is off: nothing to swap")


@pytest.fixture
def interpreted():
    """Interpreted for the test's first part; compiled again whatever happens."""
    try:
        yield
    finally:
        _jit.run_compiled()
    assert not _jit.interpreted_active()


@pytest.mark.parametrize("preset_name", ["paper-sim", "paper-outdoor"])
def test_a_flight_begun_interpreted_and_ended_compiled_is_the_compiled_flight_bit_for_bit(
    preset_name, interpreted
):
    preset = load_preset(preset_name)
    series = preset.build_disturbances()
    compiled = {n: Simulation(preset, n, series=series) for n in BUILTINS}
    for sim in compiled.values():
        for _ in range(120):
            sim.step()
    swapped = _jit.run_interpreted()
    assert swapped > 20 and _jit.interpreted_active()
    assert not _jit._is_dispatcher(kernel._fly)  # the loop's Python body runs now
    mixed = {n: Simulation(preset, n, series=series) for n in BUILTINS}
    for sim in mixed.values():
        for _ in range(80):
            sim.step()
    assert _jit.run_compiled() >= swapped
    assert _jit._is_dispatcher(kernel._fly)
    for sim in mixed.values():
        for _ in range(40):
            sim.step()
    for name in BUILTINS:
        a, b = compiled[name].trace.data, mixed[name].trace.data
        assert a.shape == b.shape == (120, a.shape[1])
        assert np.all(np.isfinite(a[:, 1:4]))
        diff = np.flatnonzero(~((a == b) | (np.isnan(a) & np.isnan(b))).all(axis=1))
        assert diff.size == 0, f"{name} on {preset_name}: rows {diff[:5]} differ"
        assert np.array_equal(compiled[name].x, mixed[name].x)


def test_signatures_round_trip_merge_and_report_what_the_cache_lacks(tmp_path, interpreted):
    sim = Simulation(load_preset("paper-sim"), "super-twisting")
    sim.step()  # compiled here (or loaded from the cache): the loop has a signature
    path = tmp_path / "sigs"
    n = _jit.save_signatures(path)
    saved = pickle.loads(path.read_bytes())
    assert n >= 1 and saved["stviz.kernel._fly"] == list(kernel._fly.signatures)
    # merging keeps what another process listed and this one did not compile
    from numba import types

    saved["stviz.control.laws.sgn"] = [(types.complex128,)]
    path.write_bytes(pickle.dumps(saved))
    _jit.save_signatures(path, merge=True)
    merged = pickle.loads(path.read_bytes())
    assert (types.complex128,) in merged["stviz.control.laws.sgn"]
    assert merged["stviz.kernel._fly"] == saved["stviz.kernel._fly"]
    # interpreted, a signature numba has never compiled cannot be compiled (its callees are
    # Python functions then): it is named, not raised
    _jit.run_interpreted()
    _, failed = _jit.load_signatures(path)
    assert failed == ["stviz.control.laws.sgn"]


@pytest.mark.slow
def test_nothing_compiles_while_interpreted_on_an_empty_cache(tmp_path):
    """A fresh install's dashboard process: its loop, preview worker and analysis fly, and no
    compiled function gains a signature (nothing compiled, nothing loaded)."""
    code = textwrap.dedent(
        """
        from stviz import _jit
        import stviz.app.dashboard  # what serve imports
        assert _jit.kernel_cache_is_cold()
        assert _jit.run_interpreted() > 20
        from stviz.app.loop import SimLoop, analyse
        from stviz.presets import load_preset
        preset = load_preset("paper-sim")
        loop = SimLoop(preset)
        loop.compare = True
        loop._build_flights()
        for _ in range(20):
            loop.advance(wall_dt=0.01)
        loop.update_metrics()
        analyse(preset, 0.0, flown=False)
        assert loop.flights[0].sim.t > 0.15, loop.flights[0].sim.t
        compiled = [k for k, d in _jit._dispatchers().items() if d.signatures]
        print("compiled:", compiled)
        assert not compiled
        """
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "compiled: []" in r.stdout
