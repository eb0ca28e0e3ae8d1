"""First frame: from ``stviz serve`` to a vehicle flying in headless Chromium, warm and fresh.

A benchmark (figures printed, not judged): the README's first-frame figures come from here.
"Fresh" gives numba an empty cache directory (as a new install has); "warm" reuses the cache.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time

import pytest

from tests.browser import free_port, launch

FLYING = re.compile(r"t = \D*(\d+\.\d+) s\D.*playing")


def port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def first_frame(env: dict[str, str]) -> dict[str, float]:
    """Seconds from starting ``stviz serve`` to the page answering, and to a vehicle flying in it."""
    from playwright.sync_api import sync_playwright

    port = free_port()
    with sync_playwright() as p:
        browser = launch(p)  # the browser is up before the clock starts: a teacher's already is
        page = browser.new_page(viewport={"width": 1920, "height": 1080})
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "stviz", "serve", "--port", str(port)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
        )  # fmt: skip
        try:
            while not port_open(port):
                assert proc.poll() is None, "stviz serve exited"
                time.sleep(0.02)
            t_port = time.perf_counter() - t0
            page.goto(f"http://127.0.0.1:{port}/", timeout=120_000)
            page.wait_for_selector("canvas", timeout=120_000)
            t_page = time.perf_counter() - t0
            end = time.monotonic() + 120
            while time.monotonic() < end:
                text = page.locator("body").inner_text()
                m = FLYING.search(" ".join(text.split()))
                if m and float(m.group(1)) > 0.0:
                    break
                time.sleep(0.05)
            else:
                raise AssertionError("no vehicle flying within 120 s")
            t_fly = time.perf_counter() - t0
        finally:
            proc.terminate()
            proc.wait(timeout=30)
            browser.close()
    return {"port_s": round(t_port, 2), "page_s": round(t_page, 2), "flying_s": round(t_fly, 2)}


@pytest.mark.benchmark
@pytest.mark.slow
def test_bench_first_frame_fresh_and_warm(tmp_path):
    env = dict(os.environ)
    warm = first_frame(env)  # the suite's earlier tests have filled numba's cache
    fresh_env = dict(env, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    fresh = first_frame(fresh_env)
    load = os.getloadavg()[0]
    print(f"\nfirst frame (1-min load {load:.1f}): warm {warm}; fresh (empty numba cache) {fresh}")
    assert warm["flying_s"] >= warm["page_s"] > 0
