"""How long `stviz replay LOG --summary` takes on the 3 MB ArduCopter log (prints; asserts no time).

Wall time includes Python's start and stviz's imports, as a user sees it; CPU time (user + system
of the child) is printed too, since wall time on a shared machine also counts other processes.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

import pytest

from tests.conftest import DATA, ROOT

LOG = DATA / "arducopter-3.3-pixhawk.bin"


@pytest.mark.benchmark
def test_summary_of_a_3_mb_log(capsys):
    walls, cpus = [], []
    for _ in range(3):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "stviz", "replay", str(LOG), "--summary"],
            capture_output=True, text=True, cwd=ROOT, timeout=300,
        )  # fmt: skip
        walls.append(time.perf_counter() - t)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["position_source"] == "EKF1"
    with capsys.disabled():
        print(
            f"\nstviz replay {LOG.name} ({LOG.stat().st_size / 1e6:.2f} MB) --summary: "
            f"wall {min(walls):.2f} s best of 3 (all: {', '.join(f'{w:.2f}' for w in walls)}), "
            f"CPU {min(cpus):.2f} s"
        )
