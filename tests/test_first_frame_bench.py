"""First frame: from ``stviz serve`` to a vehicle flying in headless Chromium, warm and fresh.

A benchmark (figures printed, not judged): the README's first-frame figures come from here.
"Fresh" gives numba an empty cache directory (as a new install has); "warm" is the next
``stviz serve`` on the cache that first one filled. What is judged is how: on the fresh cache
the vehicle flies interpreted before the kernel has compiled (``stviz.app.warmup``), and the
compiled kernel then arrives without a problem.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.browser import free_port, launch

FLYING = re.compile(r"t = \D*(\d+\.\d+) s\D.*playing")


def port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


COMPILED = re.compile(r"kernel compiled and loaded after (\d+\.\d+) s(.*)")


def first_frame(env: dict[str, str], log: Path, compile_wait_s: float = 0.0) -> dict[str, Any]:
    """Seconds from starting ``stviz serve`` to the page answering, and to a vehicle flying in it.

    With ``compile_wait_s``, also waits that long at most for the warm-up's "kernel compiled"
    line and says whether the vehicle flew before it.
    """
    from playwright.sync_api import sync_playwright

    port = free_port()
    with sync_playwright() as p:
        browser = launch(p)  # the browser is up before the clock starts: a teacher's already is
        page = browser.new_page(viewport={"width": 1920, "height": 1080})
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "stviz", "serve", "--port", str(port)],
            stdout=subprocess.DEVNULL, stderr=log.open("w"), env=env,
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
            out: dict[str, Any] = {"compiled_before_flying": bool(COMPILED.search(log.read_text()))}
            end = time.monotonic() + compile_wait_s
            while compile_wait_s and not COMPILED.search(log.read_text()):
                assert proc.poll() is None, log.read_text()
                assert time.monotonic() < end, (
                    f"no compiled kernel within {compile_wait_s:g} s: {log.read_text()}"
                )
                time.sleep(0.2)
            if compile_wait_s:
                m = COMPILED.search(log.read_text())
                assert m is not None
                out["compiled_s"], out["problem"] = float(m.group(1)), m.group(2).strip()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
            browser.close()
    return {"port_s": round(t_port, 2), "page_s": round(t_page, 2), "flying_s": round(t_fly, 2), **out}


@pytest.mark.benchmark
@pytest.mark.slow
def test_bench_first_frame_fresh_and_warm(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))  # a fresh install's
    fresh = first_frame(env, tmp_path / "fresh.err", compile_wait_s=600)
    fresh_log = (tmp_path / "fresh.err").read_text()
    warm = first_frame(env, tmp_path / "warm.err")  # the next serve, on the cache the first filled
    load = os.getloadavg()[0]
    print(f"\nfirst frame (1-min load {load:.1f}): fresh (empty numba cache) {fresh}; warm {warm}")
    assert "flying interpreted while the kernel compiles" in fresh_log
    assert not fresh["compiled_before_flying"], "the first frame waited for the compile"
    assert fresh["problem"] == "", fresh_log
    assert (tmp_path / "numba-cache" / "dashboard.signatures").is_file()
    assert "compiles in the background" not in (tmp_path / "warm.err").read_text()
    assert warm["flying_s"] >= warm["page_s"] > 0
