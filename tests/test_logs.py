"""Flight-log reading against real logs, with expected values computed here from the raw messages.

The two sample logs in tests/data (see tests/data/SOURCES.md) were not written by this project.
Every expected number below is computed in this file straight from pymavlink / pyulog,
independently of ``stviz.mavlink.logs``; the small synthetic logs exercise the paths the samples
do not reach.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import struct
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from stviz.errors import UserError
from stviz.mavlink.logs import FlightLog, LogError, load_log, monotone_time, summarize
from stviz.model import rotation_matrix
from tests.conftest import DATA
from tests.rotations import TB, T, r_zyx

os.environ.setdefault("MAVLINK20", "1")  # already set by stviz.mavlink.logs; pymavlink is imported lazily

TLOG = DATA / "vtol-sitl.tlog"
ULG = DATA / "px4-sitl-takeoff.ulg"


def assert_one_line_naming(err: pytest.ExceptionInfo[LogError], path: Path) -> None:
    text = str(err.value)
    assert "\n" not in text
    assert str(path) in text
    assert isinstance(err.value, UserError)


# --- the tlog -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tlog_raw() -> dict:
    """Everything the checks need, read straight from pymavlink."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(TLOG))
    counts: Counter[str] = Counter()
    stamps, lpn, att = [], [], []
    while (m := conn.recv_msg()) is not None:
        kind = m.get_type()
        if kind == "BAD_DATA":
            continue
        counts[kind] += 1
        stamps.append(m._timestamp)
        if kind == "LOCAL_POSITION_NED":
            lpn.append((m._timestamp, m.y, m.x, -m.z))  # ENU = (east, north, up)
        elif kind == "ATTITUDE":
            att.append((m._timestamp, m.roll, m.pitch, m.yaw))
    conn.close()
    return {"counts": dict(counts), "stamps": np.array(stamps), "lpn": np.array(lpn), "att": np.array(att)}


@pytest.fixture(scope="module")
def tlog() -> FlightLog:
    return load_log(TLOG)


def test_tlog_duration_and_counts(tlog, tlog_raw):
    stamps = tlog_raw["stamps"]
    assert np.all(np.diff(stamps) >= 0)  # this log's wall clock is monotone
    assert tlog.kind == "tlog"
    assert tlog.duration_s == pytest.approx(stamps[-1] - stamps[0], abs=1e-6)
    assert 207.0 < tlog.duration_s < 209.0  # "208 s"
    assert tlog.start_time == pytest.approx(stamps[0])
    assert tlog.message_counts == tlog_raw["counts"]
    for name in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
        assert 3.5 < tlog.message_counts[name] / tlog.duration_s < 4.5  # "≈ 4 Hz"
    assert "ATTITUDE_QUATERNION" not in tlog.message_counts


def test_tlog_positions(tlog, tlog_raw):
    lpn = tlog_raw["lpn"]
    assert tlog.position_source == "LOCAL_POSITION_NED"
    assert tlog.pos_enu.shape == (len(lpn), 3)
    np.testing.assert_allclose(tlog.pos_enu, lpn[:, 1:], atol=1e-9)
    np.testing.assert_allclose(tlog.t_pos, lpn[:, 0] - tlog_raw["stamps"][0], atol=1e-6)
    np.testing.assert_allclose(tlog.pos_enu.min(axis=0), lpn[:, 1:].min(axis=0))
    np.testing.assert_allclose(tlog.pos_enu.max(axis=0), lpn[:, 1:].max(axis=0))
    assert np.all(np.diff(tlog.t_pos) >= 0)
    assert tlog.t_pos[0] >= 0 and tlog.t_pos[-1] <= tlog.duration_s
    # a VTOL flight: it climbs (ENU z up) well above its start and flies hundreds of metres
    assert tlog.pos_enu[:, 2].max() > 50.0
    assert np.ptp(tlog.pos_enu[:, 1]) > 400.0


def test_tlog_attitude(tlog, tlog_raw):
    att = tlog_raw["att"]
    assert tlog.attitude_source == "ATTITUDE"
    assert tlog.quat_enu.shape == (len(att), 4)
    np.testing.assert_allclose(tlog.t_att, att[:, 0] - tlog_raw["stamps"][0], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(tlog.quat_enu, axis=1), 1.0, atol=1e-12)
    for i in range(0, len(att), 37):
        _, roll, pitch, yaw = att[i]
        expected = T @ r_zyx(roll, pitch, yaw) @ TB  # R_enu_flu = T R_ned_frd T_b
        np.testing.assert_allclose(rotation_matrix(tlog.quat_enu[i]), expected, atol=1e-9)


def test_tlog_summary_is_json_and_consistent(tlog_raw):
    s = summarize(TLOG)
    json.dumps(s)  # JSON-ready
    assert s["file"] == str(TLOG)
    assert s["kind"] == "tlog"
    assert s["message_counts"] == tlog_raw["counts"]
    for name, n in tlog_raw["counts"].items():
        assert s["rates_hz"][name] == pytest.approx(n / s["duration_s"])
    lpn = tlog_raw["lpn"]
    assert s["position_enu_range"]["min"] == pytest.approx(list(lpn[:, 1:].min(axis=0)))
    assert s["position_enu_range"]["max"] == pytest.approx(list(lpn[:, 1:].max(axis=0)))
    assert s["pose_samples"] == len(lpn)
    assert s["attitude_samples"] == len(tlog_raw["att"])


def test_mavlink2_is_selected():
    from pymavlink import mavutil

    assert mavutil.mavlink.WIRE_PROTOCOL_VERSION == "2.0"


# --- the ULog -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ulg_raw() -> dict:
    from pyulog import ULog

    u = ULog(str(ULG))
    counts: Counter[str] = Counter()
    for d in u.data_list:
        counts[d.name] += len(d.data["timestamp"])
    lp = u.get_dataset("vehicle_local_position").data
    va = u.get_dataset("vehicle_attitude").data
    return {
        "counts": dict(counts),
        "t0": u.start_timestamp,
        "duration": (u.last_timestamp - u.start_timestamp) / 1e6,
        "t_pos": (lp["timestamp"] - u.start_timestamp) / 1e6,
        "enu": np.column_stack([lp["y"], lp["x"], -lp["z"]]).astype(float),
        "t_att": (va["timestamp"] - u.start_timestamp) / 1e6,
        "q_ned": np.column_stack([va[f"q[{i}]"] for i in range(4)]).astype(float),
    }


@pytest.fixture(scope="module")
def ulg() -> FlightLog:
    return load_log(ULG)


def test_ulog_duration_counts_positions(ulg, ulg_raw):
    assert ulg.kind == "ulg"
    assert ulg.duration_s == pytest.approx(ulg_raw["duration"])
    assert 30.5 < ulg.duration_s < 31.5  # "31 s"
    assert ulg.message_counts == ulg_raw["counts"]
    assert ulg.position_source == "vehicle_local_position"
    np.testing.assert_allclose(ulg.pos_enu, ulg_raw["enu"], atol=1e-9)
    np.testing.assert_allclose(ulg.t_pos, ulg_raw["t_pos"], atol=1e-9)
    assert 2.0 < ulg.pos_enu[:, 2].max() < 2.4  # "take-off to about 2.2 m"
    assert np.abs(ulg.pos_enu[:, :2]).max() < 0.5  # straight up
    assert 8.0 < len(ulg.t_pos) / ulg.duration_s < 12.0  # local position ≈ 10 Hz
    assert ulg.start_time is not None and abs(ulg.start_time - ulg_raw["t0"] / 1e6) < 3600 * 24


def test_ulog_attitude(ulg, ulg_raw):
    assert ulg.attitude_source == "vehicle_attitude"
    assert len(ulg.t_att) == len(ulg_raw["q_ned"])
    assert 18.0 < len(ulg.t_att) / ulg.duration_s < 22.0  # ≈ 20 Hz
    np.testing.assert_allclose(ulg.t_att, ulg_raw["t_att"], atol=1e-9)
    for i in range(0, len(ulg.t_att), 29):
        expected = T @ rotation_matrix(ulg_raw["q_ned"][i]) @ TB
        np.testing.assert_allclose(rotation_matrix(ulg.quat_enu[i]), expected, atol=1e-6)
    # sitting level and climbing straight: the FLU up axis points up
    ups = np.array([rotation_matrix(q)[:, 2] for q in ulg.quat_enu])
    assert ups[:, 2].min() > 0.95


def test_ulog_summary(ulg_raw):
    s = summarize(ULG)
    json.dumps(s)
    assert s["kind"] == "ulg"
    assert s["message_counts"] == ulg_raw["counts"]
    assert s["rates_hz"]["vehicle_local_position"] == pytest.approx(
        ulg_raw["counts"]["vehicle_local_position"] / ulg_raw["duration"]
    )
    assert s["position_enu_range"]["max"][2] == pytest.approx(ulg_raw["enu"][:, 2].max())
    assert s["position_enu_range"]["min"] == pytest.approx(list(ulg_raw["enu"].min(axis=0)))
    assert s["pose_samples"] == len(ulg_raw["enu"])
    assert s["attitude_samples"] == len(ulg_raw["q_ned"])


def test_truncated_ulog_loads_a_prefix(tmp_path, ulg):
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(ULG.read_bytes()[:400_000])
    part = load_log(cut)
    n = len(part.t_pos)
    assert 0 < n < len(ulg.t_pos)
    np.testing.assert_allclose(part.pos_enu, ulg.pos_enu[:n])
    assert part.duration_s < ulg.duration_s


def test_ulog_without_pyulog_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyulog", None)  # makes `import pyulog` fail
    with pytest.raises(LogError, match=r"pip install pyulog") as err:
        load_log(ULG)
    assert_one_line_naming(err, ULG)


# --- damaged and unreadable files ---------------------------------------------------------------
def packet_start_near(data: bytes, start: int, t_lo: float, t_hi: float) -> int:
    """Offset of a MAVLink packet (start byte 0xFE v1 or 0xFD v2) after `start` whose 8-byte tlog
    stamp lies within the log's time span: a packet boundary, found without pymavlink."""
    for k in range(max(start, 8), len(data)):
        if data[k] in (0xFD, 0xFE):
            (usec,) = struct.unpack(">Q", data[k - 8 : k])
            if t_lo <= usec * 1e-6 <= t_hi:
                return k
    raise AssertionError("no packet found")


def assert_prefix_of(part: FlightLog, full: FlightLog) -> None:
    n = len(part.t_pos)
    assert 0 < n <= len(full.t_pos)
    np.testing.assert_allclose(part.pos_enu, full.pos_enu[:n])
    np.testing.assert_allclose(part.t_pos, full.t_pos[:n])
    m = len(part.t_att)
    np.testing.assert_allclose(part.quat_enu, full.quat_enu[:m])
    for name, count in part.message_counts.items():
        assert count <= full.message_counts[name]


def test_truncated_tlog_first_100kB(tmp_path, tlog):
    cut = tmp_path / "first100k.tlog"
    cut.write_bytes(TLOG.read_bytes()[:100_000])
    part = load_log(cut)
    assert_prefix_of(part, tlog)
    assert len(part.t_pos) < len(tlog.t_pos)
    assert part.duration_s < tlog.duration_s


@pytest.mark.parametrize("into_packet", [3, 20])
def test_tlog_cut_inside_a_packet(tmp_path, tlog, tlog_raw, into_packet):
    data = TLOG.read_bytes()
    stamps = tlog_raw["stamps"]
    k = packet_start_near(data, len(data) // 2, stamps[0], stamps[-1])
    cut = tmp_path / "midpacket.tlog"
    cut.write_bytes(data[: k + into_packet])  # header or payload cut short
    part = load_log(cut)
    assert_prefix_of(part, tlog)
    assert 0.3 * len(tlog.t_pos) < len(part.t_pos) < 0.7 * len(tlog.t_pos)
    assert summarize(cut)["pose_samples"] == len(part.t_pos)


def test_tlog_with_corrupt_middle_still_loads(tmp_path, tlog):
    data = bytearray(TLOG.read_bytes())
    data[400_000:400_500] = np.random.default_rng(0).bytes(500)
    bad = tmp_path / "corrupt.tlog"
    bad.write_bytes(bytes(data))
    log = load_log(bad)
    assert len(tlog.t_pos) - 10 <= len(log.t_pos) <= len(tlog.t_pos)
    assert np.isfinite(log.pos_enu).all() and np.isfinite(log.quat_enu).all()


@pytest.mark.parametrize("seed", [0, 3])  # seed 3 trips pymavlink 2.4.50's indexed reader
def test_garbage_tlog_is_one_line_error(tmp_path, seed):
    bad = tmp_path / f"garbage{seed}.tlog"
    bad.write_bytes(np.random.default_rng(seed).bytes(20_000))
    with pytest.raises(LogError, match="no MAVLink messages") as err:
        load_log(bad)
    assert_one_line_naming(err, bad)


@pytest.mark.parametrize("suffix", [".tlog", ".bin", ".ulg"])
def test_garbage_and_empty_files_are_one_line_errors(tmp_path, suffix):
    bad = tmp_path / f"garbage{suffix}"
    bad.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(LogError) as err:
        load_log(bad)
    assert_one_line_naming(err, bad)
    empty = tmp_path / f"empty{suffix}"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="empty file") as err:
        summarize(empty)
    assert_one_line_naming(err, empty)


def test_garbage_prints_nothing(tmp_path, capfd):
    bad = tmp_path / "garbage.bin"
    bad.write_bytes(np.random.default_rng(2).bytes(3000))
    with pytest.raises(LogError):
        load_log(bad)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_unknown_extension_and_missing_file(tmp_path):
    other = tmp_path / "flight.txt"
    shutil.copyfile(TLOG, other)
    with pytest.raises(LogError, match=r"unknown log type '\.txt'") as err:
        load_log(other)
    assert_one_line_naming(err, other)
    missing = tmp_path / "nope.tlog"
    with pytest.raises(LogError, match="no such file") as err:
        load_log(missing)
    assert_one_line_naming(err, missing)
    folder = tmp_path / "folder.tlog"
    folder.mkdir()
    with pytest.raises(LogError, match="not a regular file") as err:
        load_log(folder)
    assert_one_line_naming(err, folder)


def test_tlog_under_a_bin_directory(tmp_path, tlog, monkeypatch):
    # pymavlink's mavlink_connection() runs a path containing "/bin/" as a program; we must not
    from pymavlink import mavutil

    executed = []
    monkeypatch.setattr(mavutil, "mavchildexec", lambda *a, **k: executed.append(a) or 1 / 0)
    d = tmp_path / "bin"
    d.mkdir()
    copy = d / "flight.tlog"
    shutil.copyfile(TLOG, copy)
    log = load_log(copy)
    assert executed == []
    assert log.message_counts == tlog.message_counts
    np.testing.assert_allclose(log.pos_enu, tlog.pos_enu)


# --- synthetic logs for the paths the samples do not take ----------------------------------------
def write_tlog(path: Path, records: list[tuple[float, int, str, tuple]]) -> None:
    """records: (wall-clock s, system id, encoder name, encoder arguments)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    links = {}
    out = bytearray()
    for wall, sysid, name, args in records:
        link = links.setdefault(sysid, mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1))
        msg = getattr(link, f"{name}_encode")(*args)
        out += struct.pack(">Q", int(round(wall * 1e6))) + msg.pack(link)
    path.write_bytes(bytes(out))


HOME = (-35.363261, 149.165230, 584.0)


def test_tlog_global_position_and_quaternion_paths(tmp_path):
    r = 6378137.0
    dlat = math.degrees(1.0 / r)  # one metre north
    dlon = math.degrees(1.0 / (r * math.cos(math.radians(HOME[0]))))  # one metre east
    q_ned = (math.cos(math.radians(15)), 0.0, 0.0, math.sin(math.radians(15)))  # yaw 30° (NNE)
    recs = []
    t0 = 1.7e9
    for i in range(20):
        lat, lon, alt = HOME[0] + i * dlat, HOME[1] + 2 * i * dlon, HOME[2] + 0.5 * i
        gpi = (i * 100, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 0, 0, 0, 0, 0)
        recs.append((t0 + 0.1 * i, 1, "global_position_int", gpi))
        recs.append((t0 + 0.1 * i + 0.05, 1, "attitude_quaternion", (i * 100 + 50, *q_ned, 0, 0, 0)))
        # another system on the same link, far away: ignored
        far = (i * 100, round((lat + 1) * 1e7), round(lon * 1e7), 0, 0, 0, 0, 0, 0)
        recs.append((t0 + 0.1 * i + 0.07, 2, "global_position_int", far))
    # no fix yet (0, 0) before the first real one: skipped, and not the home
    recs.insert(0, (t0 - 0.5, 1, "global_position_int", (0, 0, 0, 0, 0, 0, 0, 0, 0)))
    path = tmp_path / "synthetic.tlog"
    write_tlog(path, recs)

    log = load_log(path)
    assert log.position_source == "GLOBAL_POSITION_INT"
    assert log.attitude_source == "ATTITUDE_QUATERNION"
    assert len(log.t_pos) == 20 and len(log.t_att) == 20
    i = np.arange(20)
    expected = np.column_stack([2.0 * i, 1.0 * i, 0.5 * i])  # east 2 m, north 1 m, up 0.5 m per step
    np.testing.assert_allclose(log.pos_enu, expected, atol=0.02)  # 1e-7 deg quantisation ≈ 1 cm
    np.testing.assert_allclose(log.t_pos, 0.5 + 0.1 * i, atol=1e-6)
    assert log.duration_s == pytest.approx(0.5 + 1.9 + 0.07, abs=1e-6)
    assert log.start_time == pytest.approx(t0 - 0.5)
    assert log.message_counts == {"GLOBAL_POSITION_INT": 41, "ATTITUDE_QUATERNION": 20}
    # NED yaw +30° (nose 30° east of north) is ENU yaw +60°
    nose = rotation_matrix(log.quat_enu[0]) @ [1.0, 0.0, 0.0]
    np.testing.assert_allclose(nose, [math.cos(math.radians(60)), math.sin(math.radians(60)), 0], atol=1e-6)


def test_tlog_without_wall_clock_uses_boot_time_across_a_reboot(tmp_path):
    recs = []
    for i in range(10):
        boot_ms = 5000 + 200 * i if i < 5 else 100 + 200 * (i - 5)  # the vehicle reboots after 5
        recs.append((1.7e9, 1, "local_position_ned", (boot_ms, float(i), 0.0, -1.0, 0, 0, 0)))
    path = tmp_path / "nowall.tlog"
    write_tlog(path, recs)
    log = load_log(path)
    assert np.all(np.diff(log.t_pos) >= 0)
    np.testing.assert_allclose(log.t_pos, [0, 0.2, 0.4, 0.6, 0.8, 0.8, 1.0, 1.2, 1.4, 1.6], atol=1e-9)
    np.testing.assert_allclose(log.pos_enu[:, 1], np.arange(10.0))  # NED x (north) is ENU y
    np.testing.assert_allclose(log.pos_enu[:, 2], 1.0)
    assert log.start_time is None
    assert log.attitude_source == "" and log.quat_enu.shape == (0, 4)


def test_tlog_without_positions_is_an_error(tmp_path):
    recs = [(1.7e9 + i, 1, "attitude", (i * 1000, 0.1, 0.2, 0.3, 0, 0, 0)) for i in range(5)]
    path = tmp_path / "attonly.tlog"
    write_tlog(path, recs)
    with pytest.raises(LogError, match="no position messages") as err:
        load_log(path)
    assert_one_line_naming(err, path)


def dataflash(records: list[tuple[str, str, str, list[tuple]]]) -> bytes:
    """A DataFlash .bin: for each (name, struct format, columns, rows) an FMT message, then all
    rows in TimeUS order (the first column). "L" is DataFlash's int32 lat/lon in 1e-7 degrees."""
    out = bytearray()
    body = []
    for type_id, (name, fmt, cols, rows) in enumerate(records, start=0x81):
        layout = "<" + fmt.replace("L", "i")
        length = 3 + struct.calcsize(layout)
        out += b"\xa3\x95\x80" + struct.pack(
            "<BB4s16s64s", type_id, length, name.encode(), fmt.encode(), cols.encode()
        )
        body += [(row[0], type_id, struct.pack(layout, *row)) for row in rows]
    for _, type_id, payload in sorted(body, key=lambda b: (b[0], b[1])):
        out += b"\xa3\x95" + bytes([type_id]) + payload
    return bytes(out)


def test_dataflash_bin(tmp_path):
    n = 10
    att = [(1_000_000 + 100_000 * i, 30.0, 10.0, 90.0) for i in range(n)]  # degrees, NED/FRD
    xkf1 = [(1_000_000 + 100_000 * i, c, 1.0 * i + 100 * c, 2.0, -3.0) for i in range(n) for c in (0, 1)]
    path = tmp_path / "synthetic.BIN"
    path.write_bytes(
        dataflash(
            [
                ("ATT", "Qfff", "TimeUS,Roll,Pitch,Yaw", att),
                ("XKF1", "QBfff", "TimeUS,C,PN,PE,PD", xkf1),
            ]
        )
    )
    log = load_log(path)
    assert log.kind == "bin"
    assert log.position_source == "XKF1" and log.attitude_source == "ATT"
    assert log.message_counts == {"FMT": 2, "ATT": n, "XKF1": 2 * n}
    assert log.duration_s == pytest.approx(0.9)
    np.testing.assert_allclose(log.t_pos, 0.1 * np.arange(n), atol=1e-9)
    # core 0 only; ENU = (PE, PN, -PD)
    np.testing.assert_allclose(log.pos_enu, np.column_stack([np.full(n, 2.0), np.arange(n), np.full(n, 3.0)]))
    expected = T @ r_zyx(math.radians(30), math.radians(10), math.radians(90)) @ TB
    np.testing.assert_allclose(rotation_matrix(log.quat_enu[0]), expected, atol=1e-6)
    assert log.start_time is None  # no GPS: no date

    # DataFlash with latitude/longitude only (POS) is made local around the first fix
    r = 6378137.0
    pos = [
        (
            1_000_000 + 100_000 * i,
            round((HOME[0] + math.degrees(i / r)) * 1e7),
            round(HOME[1] * 1e7),
            584.0 + i,
        )
        for i in range(n)
    ]
    path2 = tmp_path / "pos.bin"
    path2.write_bytes(dataflash([("POS", "QLLf", "TimeUS,Lat,Lng,Alt", pos)]))
    log2 = load_log(path2)
    assert log2.position_source == "POS"
    np.testing.assert_allclose(
        log2.pos_enu, np.column_stack([np.zeros(n), np.arange(n), np.arange(n)]), atol=0.02
    )


# --- helpers ------------------------------------------------------------------------------------
def test_monotone_time_stitches_steps_back():
    np.testing.assert_allclose(monotone_time([0, 1, 2, 0.5, 1.5]), [0, 1, 2, 2, 3])
    np.testing.assert_allclose(monotone_time([5.0, 5.0, 4.0, 10.0]), [5, 5, 5, 11])
    assert monotone_time([]).shape == (0,)
