"""Every corpus log (tests/data, see SOURCES.md) replays, and its summary names its sources.

Expected durations, counts and ranges are recomputed here from the raw messages (pymavlink,
pyulog), independently of ``stviz.mavlink.logs``. The fallback chains are exercised on real data
by removing the preferred messages from a copy of a real DataFlash log, byte by byte.
"""

from __future__ import annotations

import json
import math
import os
import struct
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from stviz.mavlink.logs import load_log
from tests.conftest import DATA, run_cli

os.environ.setdefault("MAVLINK20", "1")

AC33 = DATA / "arducopter-3.3-pixhawk.bin"
AC46 = DATA / "arducopter-4.6-start.bin"
PX4_NEW = DATA / "px4-sitl-takeoff.ulg"
PX4_OLD = DATA / "px4-v1.6-appended.ulg"
TLOG = DATA / "vtol-sitl.tlog"

#: (file, position source, attitude source, firmware starts with)
CORPUS = [
    (AC33, "EKF1", "ATT", "APM:Copter V3.3"),
    (AC46, "XKF1", "ATT", "ArduCopter V4.6.2"),
    (PX4_NEW, "vehicle_local_position", "vehicle_attitude", "PX4 v1.15"),
    (PX4_OLD, "vehicle_local_position", "vehicle_attitude", "PX4 v1.6"),
    (TLOG, "LOCAL_POSITION_NED", "ATTITUDE", "ArduPlane V3.10"),
]


def raw_dataflash(path: Path, pos_type: str, att_type: str) -> dict:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    counts: Counter[str] = Counter()
    stamps, pos, att = [], [], []
    while (m := conn.recv_msg()) is not None:
        t = m.get_type()
        counts[t] += 1
        names = m._fieldnames
        if "TimeUS" in names or "TimeMS" in names:
            stamps.append(m._timestamp)
        if t == pos_type and getattr(m, "C", 0) == 0:
            pos.append((m.PE, m.PN, -m.PD))
        elif t == att_type:
            att.append((m.Roll, m.Pitch, m.Yaw))
    # a step back of the clock is stitched (time goes on from where it was): the span is the sum
    # of the forward steps
    span = float(np.clip(np.diff(stamps), 0.0, None).sum())
    return {"counts": dict(counts), "span": span, "enu": np.array(pos), "att": np.array(att)}


def raw_ulog(path: Path) -> dict:
    from pyulog import ULog

    u = ULog(str(path))
    counts: Counter[str] = Counter()
    for d in u.data_list:
        counts[d.name] += len(d.data["timestamp"])
    lp = u.get_dataset("vehicle_local_position").data
    return {
        "counts": dict(counts),
        "span": (u.last_timestamp - u.start_timestamp) / 1e6,
        "enu": np.column_stack([lp["y"], lp["x"], -lp["z"]]).astype(float),
        "att": u.get_dataset("vehicle_attitude").data["timestamp"],
        "params": u.initial_parameters,
    }


@pytest.mark.parametrize("path,pos_src,att_src,firmware", CORPUS, ids=lambda v: getattr(v, "name", None))
def test_corpus_log_loads_with_named_sources(path, pos_src, att_src, firmware):
    log = load_log(path)
    assert log.position_source == pos_src
    assert log.attitude_source == att_src
    assert log.firmware.startswith(firmware)
    if path.suffix == ".bin":
        raw = raw_dataflash(path, pos_src, att_src)
        assert len(raw["att"]) == len(log.t_att)
    elif path.suffix == ".ulg":
        raw = raw_ulog(path)
        assert len(raw["att"]) == len(log.t_att)
        assert log.parameters == pytest.approx({k: float(v) for k, v in raw["params"].items()})
    else:
        return  # the tlog's raw checks are in test_logs.py
    assert log.message_counts == raw["counts"]
    assert log.duration_s == pytest.approx(raw["span"], abs=1e-6)
    np.testing.assert_allclose(log.pos_enu, raw["enu"], atol=1e-9)
    np.testing.assert_allclose(log.pos_enu.min(axis=0), raw["enu"].min(axis=0), atol=1e-9)
    np.testing.assert_allclose(log.pos_enu.max(axis=0), raw["enu"].max(axis=0), atol=1e-9)
    assert np.all(np.diff(log.t_pos) >= 0) and 0 <= log.t_pos[0] and log.t_pos[-1] <= log.duration_s + 1e-9


def test_arducopter_33_flight_facts():
    """The 3.3 log is a real Pixhawk flight: it arms about a minute in and flies some 80 m north."""
    log = load_log(AC33)
    raw = raw_dataflash(AC33, "EKF1", "ATT")
    assert 240 < log.duration_s < 245
    assert 9.5 < log.message_counts["EKF1"] / log.duration_s < 10.5  # EKF1 at 10 Hz
    assert np.ptp(raw["enu"][:, 1]) > 70.0
    assert log.t_armed is not None and 55 < log.t_armed < 65
    assert log.t_pos[np.argmax(log.pos_enu[:, 1])] > log.t_armed  # it flies after arming
    assert len(log.parameters) > 400  # 491 PARM messages: the vehicle's parameters at boot


@pytest.mark.parametrize("path,pos_src,att_src,firmware", CORPUS, ids=lambda v: getattr(v, "name", None))
def test_cli_summary_names_sources_and_firmware(path, pos_src, att_src, firmware):
    r = run_cli("replay", str(path), "--summary")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["position_source"] == pos_src and s["attitude_source"] == att_src
    assert s["firmware"].startswith(firmware)
    assert s["duration_s"] > 0 and s["pose_samples"] > 0


# --- fallback chains on real data ---------------------------------------------------------------
def dataflash_packets(data: bytes) -> tuple[dict[int, tuple[str, int]], list[tuple[int, int, int]]]:
    """FMT table {type id: (name, length)} and every packet (offset, length, type id), parsed here."""
    fmts: dict[int, tuple[str, int]] = {128: ("FMT", 89)}
    packets = []
    k = 0
    while k + 3 <= len(data):
        if data[k] != 0xA3 or data[k + 1] != 0x95 or data[k + 2] not in fmts:
            k += 1
            continue
        tid = data[k + 2]
        length = fmts[tid][1]
        if tid == 128:
            t, ln, name = struct.unpack_from("<BB4s", data, k + 3)
            fmts[t] = (name.rstrip(b"\0").decode(), ln)
        packets.append((k, length, tid))
        k += length
    return fmts, packets


def without(data: bytes, names: set[str]) -> bytes:
    fmts, packets = dataflash_packets(data)
    return b"".join(data[k : k + n] for k, n, tid in packets if fmts[tid][0] not in names)


def test_dataflash_without_ekf_falls_back_to_gps_and_ahr2(tmp_path):
    from pymavlink import mavutil

    stripped = tmp_path / "no-ekf.bin"
    stripped.write_bytes(without(AC33.read_bytes(), {"EKF1", "ATT"}))
    log = load_log(stripped)
    assert log.position_source == "GPS" and log.attitude_source == "AHR2"

    conn = mavutil.mavlink_connection(str(AC33))
    fixes, ahr2 = [], 0
    while (m := conn.recv_msg()) is not None:
        if m.get_type() == "GPS" and m.Status >= 3:
            fixes.append((m.Lat, m.Lng, m.Alt))
        ahr2 += m.get_type() == "AHR2"
    g = np.array(fixes)
    r = 6378137.0  # flat earth around the first fix: good to centimetres over 100 m
    east = np.radians(g[:, 1] - g[0, 1]) * r * math.cos(math.radians(g[0, 0]))
    north = np.radians(g[:, 0] - g[0, 0]) * r
    assert len(log.t_pos) == len(g)
    np.testing.assert_allclose(log.pos_enu, np.column_stack([east, north, g[:, 2] - g[0, 2]]), atol=0.05)
    assert len(log.t_att) == ahr2
    assert "EKF1" not in log.message_counts and log.message_counts["GPS"] > 1000


def test_dataflash_with_no_position_at_all_names_the_chain(tmp_path):
    stripped = tmp_path / "no-pos.bin"
    stripped.write_bytes(without(AC46.read_bytes(), {"XKF1", "NKF1", "POS", "GPS"}))
    r = run_cli("replay", str(stripped), "--summary")
    assert r.returncode == 2
    line = r.stderr.strip()
    assert "\n" not in line and str(stripped) in line
    assert "XKF1, NKF1, EKF1, POS, GPS" in line
