"""Scoring a flight log against a preset's reference: ``stviz replay LOG --summary --score``.

The scores of the real ArduCopter flight are recomputed here from the raw positions and the cubic
written out by hand (eq 54: x0 + 3H t^2/t_f^2 - 2H t^3/t_f^3, held after t_f). The round trip
(slow) publishes a simulation as a MAVLink vehicle, records it with ``stviz serve --record``, and
checks that the recorded tlog scores as the simulation scored itself.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from stviz.errors import UserError
from stviz.mavlink.logs import load_log
from stviz.mavlink.scoring import parse_anchor, score_log
from tests.browser import free_port, wait_for
from tests.conftest import DATA, ROOT, run_cli

AC33 = DATA / "arducopter-3.3-pixhawk.bin"


def cubic(t: np.ndarray, x0: float, length: float, tf: float) -> np.ndarray:
    s = np.clip(t, 0.0, tf)
    return x0 + 3 * length * s**2 / tf**2 - 2 * length * s**3 / tf**3


def json_of(stdout: str) -> dict:
    return json.loads(stdout[stdout.index("{") :])


def test_score_of_a_real_flight_at_a_log_time(paper_sim):
    log = load_log(AC33)
    t_anchor = 100.0
    scored = score_log(log, paper_sim, t_anchor)
    # by hand: the first position at or after 100 s, then 40 s (paper-sim's duration) scored
    i = int(np.flatnonzero(log.t_pos >= t_anchor)[0])
    t0, p0 = log.t_pos[i], log.pos_enu[i]
    assert scored.anchor.t0 == t0 and scored.log_t0 == t0
    np.testing.assert_allclose([scored.anchor.x, scored.anchor.y, scored.anchor.z], p0)
    sel = (log.t_pos >= t0) & (log.t_pos <= t0 + 40.0)
    rel, p = log.t_pos[sel] - t0, log.pos_enu[sel]
    grid = np.arange(0.0, rel[-1] + 1e-9, np.median(np.diff(rel)))
    (lx, ly), tf = paper_sim.reference.lengths, paper_sim.reference.final_time
    ex = np.interp(grid, rel, p[:, 0]) - cubic(grid, p0[0], lx, tf)
    ey = np.interp(grid, rel, p[:, 1]) - cubic(grid, p0[1], ly, tf)
    ez = np.interp(grid, rel, p[:, 2]) - p0[2]
    for axis, e in (("x", ex), ("y", ey), ("z", ez)):
        m = scored.metrics[axis]
        assert m.rmse == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-6)
        assert m.max_abs == pytest.approx(np.abs(e).max(), rel=1e-6)
        assert math.isnan(m.effort)  # a real vehicle reports no control torque
    # this hand-flown vehicle did not fly the paper's 15 m x 10 m cubic: metres off, not centimetres
    assert scored.metrics["x"].rmse > 1.0
    s = scored.summary()
    assert s["anchor"]["kind"] == "time" and s["anchor"]["window_s"] == 40.0
    assert set(s) >= {"x", "y", "z", "anchor"}


def test_arm_anchor_is_where_the_log_says_it_armed(paper_sim):
    log = load_log(AC33)
    scored = score_log(log, paper_sim, "arm")
    assert log.t_armed is not None
    first = log.t_pos[log.t_pos >= log.t_armed][0]  # the first EKF1 sample after arming
    assert scored.anchor.t0 == first and 55.0 < first < 65.0


def test_anchor_errors_are_one_line(paper_sim):
    with pytest.raises(UserError, match="does not say when the vehicle armed") as err:
        score_log(load_log(DATA / "px4-v1.6-appended.ulg"), paper_sim, "arm")
    assert "px4-v1.6-appended.ulg" in str(err.value)
    with pytest.raises(UserError, match="no position at or after 900") as err:
        score_log(load_log(DATA / "arducopter-4.6-start.bin"), paper_sim, 900.0)
    for bad in ("banana", "-3", "nan"):
        with pytest.raises(ValueError):
            parse_anchor(bad)
    assert parse_anchor(" ARM ") == "arm" and parse_anchor("12.5") == 12.5


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--anchor", "banana"], "--anchor: expected origin, arm, or a log time"),
        (["--preset", "paper-sim"], "--preset: sets how --score scores the flight, so it needs --score"),
        (["--score", "--preset", "no-such-preset"], "no-such-preset"),
        (["--score", "--anchor", "arm", "--summary"], "px4-v1.6-appended.ulg: --anchor arm"),
    ],
)
def test_cli_score_input_errors(args, needle):
    if "--score" not in args and "--anchor" in args:
        args = ["--score", *args]
    r = run_cli("replay", str(DATA / "px4-v1.6-appended.ulg"), "--summary", *args)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("stviz: error") or "error" in ln]
    assert any(needle in ln for ln in lines), r.stderr


# --- the round trip -------------------------------------------------------------------------------
def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.slow
def test_round_trip_publish_record_replay_scores_as_the_simulation(tmp_path, paper_sim):
    from stviz.results import run_one

    udp, web = free_udp_port(), free_port()
    tlog = tmp_path / "flight.tlog"
    serve = subprocess.Popen(
        [sys.executable, "-m", "stviz", "serve", "--port", str(web),
         "--mavlink", f"udpin:127.0.0.1:{udp}", "--record", str(tlog)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        wait_for(lambda: port_open(web) or serve.poll() is not None, 240, "stviz serve to listen")
        assert serve.poll() is None, serve.stderr.read().decode() if serve.stderr else ""
        run = run_cli(
            "run", "--preset", "paper-sim", "--realtime", "--mavlink-out", f"udpout:127.0.0.1:{udp}"
        )
        assert run.returncode == 0, run.stderr
        time.sleep(1.0)  # the last datagrams reach the recorder
    finally:
        serve.terminate()
        serve.wait(timeout=30)
    assert tlog.stat().st_size > 10_000

    r = run_cli("replay", str(tlog), "--summary", "--score", "--preset", "paper-sim", "--anchor", "origin")
    assert r.returncode == 0, r.stderr
    s = json_of(r.stdout)
    assert s["position_source"] == "LOCAL_POSITION_NED"
    assert s["tracking"]["anchor"]["kind"] == "origin"
    own = run_one(paper_sim, paper_sim.controller).metrics  # the simulation's own score
    for axis in ("x", "y"):
        got, want = s["tracking"][axis]["rmse"], own[axis].rmse
        assert abs(got - want) <= 0.05 * want, (axis, got, want)
    # flown again from the recorded state at the anchor, the simulation scores close to itself too
    sim = s["simulated"][paper_sim.controller]
    assert sim["status"] == "finished"
    assert sim["x"]["rmse"] == pytest.approx(own["x"].rmse, rel=0.05)
