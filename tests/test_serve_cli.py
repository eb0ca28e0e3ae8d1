"""`stviz serve` and `stviz replay` as processes: start, answer, stop on a signal, free the port."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator

import pytest

from tests.browser import free_port
from tests.conftest import SHARED, run_cli

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


def start(*args: str, sigint_ignored: bool = False) -> tuple[subprocess.Popen[str], str]:
    """``stviz ARGS`` as a process, once its banner says it is ready; ``sigint_ignored``: started
    as a non-interactive shell's ``cmd &`` starts it, with SIGINT ignored."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "stviz", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if sigint_ignored else None,
    )
    end = time.monotonic() + 90
    assert proc.stdout is not None
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.startswith("stviz ") and "http://" in line:  # our banner: ready, signals handled
            return proc, line[line.index("http://") :].split()[0]
        if proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode}: {proc.stderr.read() if proc.stderr else ''}")
    proc.kill()
    raise AssertionError("no URL printed")


def port_is_free(port: int) -> bool:
    """A new server could listen there (as servers do, with SO_REUSEADDR: TIME_WAIT is not "in use")."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_serve_binds_loopback_answers_and_stops_cleanly(sig):
    port = free_port()
    proc, url = start("serve", "--port", str(port))
    try:
        assert url == f"http://127.0.0.1:{port}"
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
        proc.send_signal(sig)
        assert proc.wait(timeout=20) == 0
        assert "stopping" in proc.stdout.read()
        assert "Traceback" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert port_is_free(port)


def test_second_serve_on_a_busy_port_says_so_plainly():
    port = free_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        res = run_cli("serve", "--port", str(port), timeout=60)
    assert res.returncode == 2
    assert f"127.0.0.1:{port} is not available" in res.stderr and "Traceback" not in res.stderr


def test_serve_rejects_bad_arguments():
    for args, words in (
        (["serve", "--port", "99999"], "--port"),
        (["serve", "--controller", "lqr"], "unknown controller"),
        (["serve", "--preset", "nope"], "unknown preset"),
    ):
        res = run_cli(*args, timeout=60)
        assert res.returncode == 2 and words in res.stderr and "Traceback" not in res.stderr


def test_replay_summary_prints_json_without_a_server():
    res = run_cli("replay", str(SHARED / "data" / "px4-sitl-takeoff.ulg"), "--summary")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["kind"] == "ulg" and 30 < s["duration_s"] < 32
    assert s["position_enu_range"]["max"][2] > 2.0  # took off to ~2.2 m
    bad = run_cli("replay", "/nonexistent.tlog", "--summary")
    assert bad.returncode == 2 and "/nonexistent.tlog" in bad.stderr


@contextlib.contextmanager
def stopped_by_sigint(proc: subprocess.Popen[str]) -> Iterator[None]:
    """Run the body, then send ``proc`` SIGINT and require a clean exit (status 0); kill it if either failed."""
    try:
        yield
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_replay_serves_the_log_and_stops():
    port = free_port()
    proc, url = start("replay", str(SHARED / "data" / "vtol-sitl.tlog"), "--port", str(port), "--speed", "5")
    with stopped_by_sigint(proc):
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200
    assert port_is_free(port)


def test_serve_with_a_vehicle_flushes_its_recordings_on_sigterm(tmp_path):
    from stviz.mavlink.logs import load_log
    from tests.test_mavlink_link import VEHICLE, free_udp_port

    udp = free_udp_port()
    tlog, csv = tmp_path / "flight.tlog", tmp_path / "pose.csv"
    proc, _ = start("serve", "--port", str(free_port()), "--mavlink", f"udpin:127.0.0.1:{udp}",
                    "--record", str(tlog), "--record-csv", str(csv))  # fmt: skip
    vehicle = subprocess.Popen(
        [sys.executable, str(VEHICLE), "--url", f"udpout:127.0.0.1:{udp}", "--duration", "30"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(4.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        vehicle.kill()
        if proc.poll() is None:
            proc.kill()
    log = load_log(tlog)
    assert len(log.t_pos) > 20 and log.message_counts.get("HEARTBEAT", 0) >= 2
    assert len(csv.read_text().splitlines()) == len(log.t_pos) + 1  # header + one row per position


def test_serve_keeps_running_when_the_serial_device_is_missing():
    proc, url = start("serve", "--port", str(free_port()), "--mavlink", "/dev/ttyNOPE0", "--baud", "57600")
    with stopped_by_sigint(proc):
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200  # the dashboard serves; the link error is a notice, retried
    assert "Traceback" not in proc.stderr.read()


def test_public_bind_warns():
    import contextlib
    import io

    from stviz.app.dashboard import warn_if_public

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        warn_if_public("0.0.0.0")
        warn_if_public("127.0.0.1")
    assert buf.getvalue().count("warning") == 1 and "0.0.0.0" in buf.getvalue()


def test_serve_stops_on_sigint_even_when_started_with_sigint_ignored():
    """A non-interactive shell's ``stviz serve &`` starts it with SIGINT ignored: kill -INT still stops it."""
    port = free_port()
    proc, _ = start("serve", "--port", str(port), sigint_ignored=True)
    with stopped_by_sigint(proc):
        pass
    assert port_is_free(port)
