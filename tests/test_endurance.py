"""Hardening: many viewers at once (STVIZ_VIEW_S=60: the README's minute), and a long flight at 20x
(STVIZ_SOAK_MIN=60: a classroom hour).

These run for minutes and print their figures (the README quotes them). They
assert what must hold on any machine: every viewer keeps receiving, the run
keeps going, memory and per-step time stay flat. Lag is reported, not judged.
"""

from __future__ import annotations

import asyncio
import json
import os
import time

import numpy as np
import pytest
import websockets

from stviz.app.dashboard import Dashboard
from stviz.app.loop import SetCompare, SetLoop, SetSpeed
from stviz.presets import load_preset
from tests.browser import free_port, wait_for

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow

VIEWERS = 40
#: seconds the class watches: 30 in the suite (three 10 s windows, every assert the same);
#: STVIZ_VIEW_S=60 is the minute the README's "A class of 40" measured
VIEW_S = float(os.environ.get("STVIZ_VIEW_S", "30"))


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


def make_dash(speed: float) -> Dashboard:
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port())
    for intent in (SetCompare(True, ("pd", "super-twisting")), SetLoop(True), SetSpeed(speed)):
        dash.loop.post(intent)
    dash.start()
    wait_for(lambda: len(dash.loop.flights) == 2, 30, "compare mode")
    return dash


async def viewer(port: int, seconds: float, buckets: list[int]) -> None:
    """A websocket client of viser's own protocol, counting bytes per 10 s bucket."""
    async with websockets.connect(
        f"ws://127.0.0.1:{port}", subprotocols=["viser-v1.1.1"], max_size=None
    ) as ws:
        start = time.monotonic()
        while (elapsed := time.monotonic() - start) < seconds:
            try:
                msg = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            buckets[min(int(elapsed // 10), len(buckets) - 1)] += len(msg)


@pytest.mark.benchmark
def test_a_class_of_forty_for_a_minute_in_compare_mode(capsys):
    """Issue 13's class of 40 (it replaced the 20-viewer test: the same asserts, twice the viewers;
    its figures are printed for the README, which quotes the minute of STVIZ_VIEW_S=60)."""
    many_viewers(VIEWERS, capsys)


def many_viewers(viewers: int, capsys) -> None:  # type: ignore[no-untyped-def]
    dash = make_dash(1.0)
    try:
        n_buckets = int(VIEW_S // 10)
        buckets = [[0] * n_buckets for _ in range(viewers)]
        dash.loop.lag_history.clear()
        sim0 = dash.loop.periods_stepped
        mem0 = None

        async def main() -> None:
            nonlocal mem0
            tasks = [asyncio.create_task(viewer(dash.port, VIEW_S, b)) for b in buckets]
            await asyncio.sleep(10.0)
            mem0 = rss_mb()
            await asyncio.gather(*tasks)

        wall0 = time.perf_counter()
        asyncio.run(main())
        wall = time.perf_counter() - wall0
        mem1 = rss_mb()
        simulated = (dash.loop.periods_stepped - sim0) * 0.01
        lag = dash.loop.lag_percentiles()
        figures = {
            "viewers": viewers,
            "wall_s": round(wall, 1),
            "simulated_s": round(simulated, 1),
            "lag_ms": {k: round(v * 1e3, 1) for k, v in lag.items()},
            "rss_mb_at_10s": round(mem0 or 0.0, 1),
            "rss_mb_at_end": round(mem1, 1),
            "kb_per_viewer_per_s": round(float(np.mean([sum(b) for b in buckets])) / wall / 1024, 1),
        }
        with capsys.disabled():
            print("\nmany viewers:", json.dumps(figures))
        for b in buckets:
            assert all(x > 0 for x in b), f"a viewer stopped receiving: {b}"
        assert simulated > 0.5 * VIEW_S  # the simulation kept flying (real time is reported above)
        assert mem1 < (mem0 or mem1) * 1.10 + 20.0  # flat: no per-frame or per-viewer growth
    finally:
        dash.stop()


#: simulated minutes of the soak: 5 in the suite (15 s of wall time at 20x); STVIZ_SOAK_MIN=60 is the
#: hour the README's hardening row measured
SOAK_MIN = int(os.environ.get("STVIZ_SOAK_MIN", "5"))


def test_a_long_flight_at_20x_keeps_memory_and_step_time_flat(capsys):
    dash = make_dash(20.0)
    try:

        async def one_viewer() -> None:
            buckets = [0] * 20
            await viewer(dash.port, 5.0, buckets)

        asyncio.run(one_viewer())
        wait_for(lambda: dash.loop.periods_stepped >= 6000, 120, "the first simulated minute")
        step1 = float(np.median(dash.loop.step_times.view()))
        mem1 = rss_mb()
        wait_for(lambda: dash.loop.periods_stepped >= SOAK_MIN * 6000, 7 * SOAK_MIN + 60, "the soak's flight")
        step60 = float(np.median(dash.loop.step_times.view()))
        mem60 = rss_mb()
        figures = {
            "simulated_s": dash.loop.periods_stepped * 0.01,
            "step_ms_first_minute": round(step1 * 1e3, 3),
            "step_ms_last_minute": round(step60 * 1e3, 3),
            "rss_mb_first_minute": round(mem1, 1),
            "rss_mb_at_the_end": round(mem60, 1),
            "frames_rendered": dash.frames_rendered,
        }
        with capsys.disabled():
            print("\nsoak:", json.dumps(figures))
        assert mem60 <= 1.10 * mem1, figures
        assert step60 <= 1.10 * step1 + 0.05e-3, figures  # +50 us slack for timer noise
    finally:
        dash.stop()
