"""`stviz serve --classroom` as a process: two URLs on their own lines, the token only there."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request

import pytest

from tests.browser import free_port


@pytest.mark.slow
def test_classroom_prints_the_teacher_and_class_urls_and_the_token_nowhere_else():
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "stviz", "serve", "--classroom", "--host", "0.0.0.0", "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ),
    )  # fmt: skip
    assert proc.stdout is not None
    lines: list[str] = []
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end and not any(ln.startswith("class: ") for ln in lines):
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line.rstrip("\n"))
        teacher = next(ln for ln in lines if ln.startswith("teacher: "))[len("teacher: ") :]
        room = next(ln for ln in lines if ln.startswith("class: "))[len("class: ") :]
        base, _, token = teacher.partition("?token=")
        assert base == room and room.startswith("http://") and room.endswith(f":{port}/")
        assert "0.0.0.0" not in room  # a room's address, not the wildcard
        assert len(token) >= 22 and token.replace("-", "").replace("_", "").isalnum()  # >= 128 bits
        local = f"http://127.0.0.1:{port}/"
        with urllib.request.urlopen(f"{local}?token={token}", timeout=20) as r:
            assert token in r.headers["Set-Cookie"]
        with urllib.request.urlopen(local, timeout=20) as r:
            assert r.headers.get("Set-Cookie") is None
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    text = "\n".join(lines) + out + err
    assert text.count(token) == 1, "the token is printed in the teacher's line only"
    assert "warning: binding to 0.0.0.0" in text
