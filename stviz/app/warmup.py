"""A first frame in seconds on a fresh install: fly interpreted while a second process compiles.

The first ``stviz serve`` after install has no compiled kernel in numba's cache, and compiling
it takes longer than a class waits. So the dashboard swaps every compiled function for its
Python body (``stviz._jit.run_interpreted``: the same source, bit for bit the same arithmetic,
about a millisecond per control period; tests/test_warmup.py), opens its page and flies at
once, and, a few seconds after the first page connected, starts ``python -m stviz.app.warmup``
at the lowest priority. That process flies what the dashboard flies
(every controller on both engines, a preview, the gain-condition analysis) compiled, which
fills numba's cache, and writes the signatures it compiled. The dashboard then loads them from
the cache in a background thread and swaps the compiled functions back
(``stviz._jit.run_compiled``): the flights go on from where they are, faster. Until then the
preview path and the flown estimate of l2 wait, and the batch panels say to try again soon.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from stviz import _jit

#: the warm-up (the compiling process, or loading what is cached) waits this long at most
#: for a first page to connect, then starts ...
PAGE_WAIT_S = 10.0
#: ... this long after it: the two cores are the page's while it draws its first frame
PAGE_SETTLE_S = 3.0


def needed() -> bool:
    """Whether to start interpreted: the kernel would compile on first use (an empty or stale
    cache), or it is cached and the signatures to load from there are known (loading takes
    about a second, which the first frame need not wait for)."""
    if not _jit.JIT_ACTIVE:
        return False
    return _jit.kernel_cache_is_cold() or _jit.signatures_path().is_file()


class KernelWarmup:
    """Interpreted now; compiled once the warm-up process has filled the cache.

    ``on_ready(seconds, problem)`` is called from a background thread when the compiled
    functions are back: ``problem`` is None, or says what could not be loaded (those
    functions then compile on first use in this process, as before this module existed).
    """

    def __init__(self, source: Sequence[str], on_ready: Callable[[float, str | None], None]) -> None:
        self._source = list(source)
        self._on_ready = on_ready
        self._proc: subprocess.Popen[bytes] | None = None
        self._dir = Path(tempfile.mkdtemp(prefix="stviz-warmup-"))
        self._stopped = threading.Event()
        self.started_at = 0.0
        self.compiling = False  #: a warm-up process fills the cache (else it is only loaded)
        #: set when a page connects: the warm-up process starts a moment after (``PAGE_SETTLE_S``)
        self.page_seen = threading.Event()

    def start(self) -> None:
        self.started_at = time.perf_counter()
        self.compiling = _jit.kernel_cache_is_cold()
        _jit.run_interpreted()
        sigs = self._dir / "signatures.pkl"
        if not self.compiling:  # cached: only the loading is left, done here in the background
            sigs = _jit.signatures_path()
        threading.Thread(target=self._wait, args=(sigs,), daemon=True, name="stviz-warmup").start()

    def _compile_elsewhere(self, sigs: Path) -> None:
        cmd = [sys.executable, "-m", "stviz.app.warmup", str(sigs), *self._source]
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        if self._stopped.is_set():  # stop() ran while it was starting
            self.stop()

    def _wait(self, sigs: Path) -> None:
        problem = None
        # compiling, or loading (a second of this process's interpreter), once the first page
        # has had time to draw its first frame (or no page came)
        self.page_seen.wait(PAGE_WAIT_S)
        if self._stopped.wait(PAGE_SETTLE_S):
            shutil.rmtree(self._dir, ignore_errors=True)
            return
        if self.compiling:
            self._compile_elsewhere(sigs)
            assert self._proc is not None
            _, err = self._proc.communicate()
            if self._stopped.is_set():
                shutil.rmtree(self._dir, ignore_errors=True)
                return
            if self._proc.returncode != 0 or not sigs.is_file():
                last = err.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
                problem = f"the warm-up process failed ({last[0]}); compiling here on first use"
        if problem is None:
            try:
                _, failed = _jit.load_signatures(sigs)
            except Exception as err:  # an unreadable file: compile on first use, as without it
                failed = [f"{sigs} ({err})"]
            if failed:
                problem = f"not in numba's cache: {', '.join(sorted(set(failed)))}; compiled on first use"
        _jit.run_compiled()
        if problem is None and self._proc is not None:
            remember_signatures()  # the next start loads these at once
        shutil.rmtree(self._dir, ignore_errors=True)
        self._on_ready(time.perf_counter() - self.started_at, problem)

    def stop(self) -> None:
        self._stopped.set()
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()


def remember_signatures() -> None:
    """Keep what this process has compiled, so the next dashboard loads it in the background."""
    if _jit.JIT_ACTIVE and not _jit.interpreted_active() and not _jit.kernel_cache_is_cold():
        with contextlib.suppress(OSError):
            _jit.save_signatures(_jit.signatures_path(), merge=True)


def exercise(preset_ref: str | None, lesson: str | None) -> None:
    """Fly, compiled, every path the dashboard flies for that preset (or lesson) and the default."""
    from stviz.app.loop import SimLoop, analyse
    from stviz.control import BUILTINS
    from stviz.lessons import load_lesson
    from stviz.presets import load_preset
    from stviz.sim import ENGINES, Simulation

    presets = [load_preset("paper-sim")]
    if lesson:
        presets += [step.preset for step in load_lesson(lesson).steps]
    elif preset_ref:
        presets.append(load_preset(preset_ref))
    for preset in presets:
        for name in BUILTINS:
            for engine in ENGINES:
                sim = Simulation(preset, name, engine=engine)
                for _ in range(3):
                    sim.step()
        loop = SimLoop(preset)
        loop.compare = True
        loop.compare_names = tuple(BUILTINS)
        loop._build_flights()
        for _ in range(3):
            loop.advance(wall_dt=0.05)
        loop.update_metrics()
        loop.compute_preview()
        analyse(preset, 0.0)


def main(argv: Sequence[str]) -> int:
    """``python -m stviz.app.warmup SIGNATURES [--preset P | --lesson L]``: fill the cache, write what compiled."""
    if not argv:
        print("usage: python -m stviz.app.warmup SIGNATURES [--preset P | --lesson L]", file=sys.stderr)
        return 2
    if hasattr(os, "nice"):
        os.nice(19)  # after the browser and the interpreted dashboard, which fly meanwhile
    out, rest = argv[0], list(argv[1:])
    preset = rest[rest.index("--preset") + 1] if "--preset" in rest else None
    lesson = rest[rest.index("--lesson") + 1] if "--lesson" in rest else None
    exercise(preset, lesson)
    _jit.save_signatures(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
