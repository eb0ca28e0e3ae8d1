"""The dashboard's lag figure: how late each control period is stepped against the wall clock.

A figure that cannot show failure is no evidence: these tests stall the loop (a gap in an
injected clock, then the whole ``stviz serve`` process stopped with SIGSTOP) and check the
stall shows, that pausing does not, and that the worst value forgets after 10 s of wall time.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest
from playwright.sync_api import sync_playwright

from stviz.app.loop import LAG_WINDOW_S, Pause, Play, SetSpeed, SimLoop
from tests.browser import free_port, launch, open_page, wait_for

PERIOD = 0.01  #: paper-sim's control period (s)
TICK = 0.005  #: the loop thread's tick (s)


class FakeClock:
    """Wall seconds that move only when the test says so."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def play(loop: SimLoop, clock: FakeClock, seconds: float) -> None:
    """The loop thread's life for ``seconds`` of wall time: advance every tick."""
    for _ in range(round(seconds / TICK)):
        clock.t += TICK
        loop.advance()


def started(preset) -> tuple[SimLoop, FakeClock]:  # type: ignore[no-untyped-def]
    clock = FakeClock()
    loop = SimLoop(preset, clock=clock)
    loop.advance()  # the schedule starts here
    assert loop.playing and loop.speed == 1.0
    return loop, clock


def sim_t(loop: SimLoop) -> float:
    return loop.flights[0].sim.t


def test_steady_real_time_is_late_by_less_than_one_period(paper_sim):
    loop, clock = started(paper_sim)
    play(loop, clock, 2.0)
    assert sim_t(loop) == pytest.approx(2.0, abs=1.5 * PERIOD)  # real time kept
    lags = loop.lag_history.view()[:, 0]
    assert len(lags) == loop.periods_stepped  # one figure per period
    assert lags.max() < PERIOD and loop.worst_lag_s < PERIOD
    assert loop.lag_percentiles()["max"] < PERIOD


def test_a_three_second_gap_shows_as_lag_though_the_owed_time_is_dropped(paper_sim):
    loop, clock = started(paper_sim)
    play(loop, clock, 1.0)
    t_before = sim_t(loop)
    clock.t += 3.0  # the loop thread did not run for 3 s
    loop.advance()
    assert loop.lag_s == pytest.approx(3.0, abs=1.5 * PERIOD)  # the period due 3 s ago, stepped now
    assert loop.worst_lag_s >= 2.0 and loop.snapshot().worst_lag_s >= 2.0
    assert sim_t(loop) - t_before < 0.1  # the 3 s owed were dropped, not flown in a burst
    play(loop, clock, 1.0)
    assert loop.lag_s < PERIOD  # live again, on time
    assert loop.worst_lag_s >= 2.0  # and the stall is still on the board
    assert loop.lag_percentiles()["max"] >= 2.0


def test_falling_a_little_behind_is_caught_up_and_still_shows(paper_sim):
    loop, clock = started(paper_sim)
    play(loop, clock, 1.0)
    clock.t += 0.3  # under MAX_BEHIND_S: the owed periods are flown, each as late as it is
    loop.advance()
    assert sim_t(loop) == pytest.approx(1.3, abs=1.5 * PERIOD)
    assert loop.worst_lag_s == pytest.approx(0.3, abs=1.5 * PERIOD)


def test_pausing_is_not_lag(paper_sim):
    loop, clock = started(paper_sim)
    play(loop, clock, 1.0)
    loop.post(Pause())
    play(loop, clock, 5.0)
    assert loop.snapshot().lag_s == 0.0
    loop.post(Play())
    play(loop, clock, 1.0)
    assert sim_t(loop) == pytest.approx(2.0, abs=1.5 * PERIOD)
    assert loop.lag_history.view()[:, 0].max() < PERIOD and loop.worst_lag_s < PERIOD


def test_a_speed_change_is_not_lag(paper_sim):
    loop, clock = started(paper_sim)
    play(loop, clock, 1.0)
    loop.post(SetSpeed(20.0))
    play(loop, clock, 1.0)  # 20 simulated seconds in one wall second, each period on time
    assert sim_t(loop) == pytest.approx(21.0, abs=1.5 * PERIOD)
    loop.post(SetSpeed(1.0))
    play(loop, clock, 1.0)
    assert sim_t(loop) == pytest.approx(22.0, abs=1.5 * PERIOD)
    assert loop.lag_history.view()[:, 0].max() < TICK + 1e-9 and loop.worst_lag_s < PERIOD


def test_the_worst_lag_forgets_after_ten_seconds_of_wall_time(paper_sim):
    loop, clock = started(paper_sim)
    play(loop, clock, 0.5)
    clock.t += 3.0
    loop.advance()
    play(loop, clock, LAG_WINDOW_S - 0.5)
    assert loop.worst_lag_s >= 2.0  # still inside the window
    play(loop, clock, 1.0)
    assert loop.worst_lag_s < PERIOD  # 10 s on, forgotten
    assert loop.lag_s < PERIOD


# --- the real thing: the whole server process stopped for 3 s ---------------------------

LAG_LINE = re.compile(r"lag\W*([\d.]+) (ms|s) · worst\W*([\d.]+) (ms|s)")


def seconds(number: str, unit: str) -> float:
    return float(number) * (1e-3 if unit == "ms" else 1.0)


def status_lags(page) -> tuple[float, float] | None:  # type: ignore[no-untyped-def]
    """(lag, worst) in seconds as the status line shows them, or None before it shows."""
    m = LAG_LINE.search(page.locator("p", has_text="worst").first.inner_text())
    return (seconds(m[1], m[2]), seconds(m[3], m[4])) if m else None


@pytest.mark.slow
def test_a_three_second_stall_of_the_server_process_shows_in_the_status_line(tmp_path):
    log = (tmp_path / "serve.out").open("w+")
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "stviz", "serve", "--port", str(port)],
        stdout=log,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )
    try:

        def banner() -> bool:
            assert proc.poll() is None, (tmp_path / "serve.out").read_text()
            return f"http://127.0.0.1:{port}" in (tmp_path / "serve.out").read_text()

        wait_for(banner, 90, "stviz serve to print its URL")
        with sync_playwright() as p:
            browser = launch(p)
            page = open_page(browser, f"http://127.0.0.1:{port}")
            page.get_by_text("Controller", exact=True).wait_for(timeout=60_000)
            # playing, and nothing this late yet (start-up is over): the figure can read low
            wait_for(lambda: (lags := status_lags(page)) and lags[1] < 0.5, 90, "a worst lag under 0.5 s")
            os.kill(proc.pid, signal.SIGSTOP)
            try:
                time.sleep(3.0)  # the stall itself, not a wait for a condition
            finally:
                os.kill(proc.pid, signal.SIGCONT)
            resumed = time.monotonic()
            wait_for(lambda: (lags := status_lags(page)) and lags[1] >= 2.0, 8, "a worst lag of 2 s or more")
            assert time.monotonic() - resumed < LAG_WINDOW_S
            # and the loop is live again: the current lag is back down, the worst still up
            wait_for(
                lambda: (lags := status_lags(page)) and lags[0] < 0.5 and lags[1] >= 2.0,
                8,
                "the current lag back under 0.5 s",
            )
            browser.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.kill()
            proc.wait(timeout=10)
        log.close()
