"""Bad input on the command line, tried as a new user would (issue 10).

Each case runs the real command line and holds it to the project's rule: one line on stderr that
names the argument (or file, or key), exit status 2, no traceback, and nothing flown or written.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import run_cli

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow

HUGE = "9" * 400  # an integer literal no float holds (floats end near 1.8e308)


def assert_one_line_error(res, *names: str) -> str:
    """Exit 2, exactly one line on stderr naming each of ``names``, no traceback anywhere."""
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    lines = res.stderr.splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1, res.stderr
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


# --- integers too large for a float -----------------------------------------------------------
@pytest.mark.parametrize(
    ("setting", "key"),
    [
        (f"vehicle.mass={HUGE}", "vehicle.mass"),
        (f"vehicle.mass=-{HUGE}", "vehicle.mass"),
        (f"initial.position=[1,2,{HUGE}]", "initial.position[2]"),
        (f"sim.seed={HUGE}", "sim.seed"),
    ],
    ids=["mass", "negative mass", "in an array", "seed"],
)
def test_run_set_huge_integer_names_the_key(setting: str, key: str) -> None:
    line = assert_one_line_error(run_cli("run", "--set", setting), "--set", key)
    assert "integer of 400 digits" in line and HUGE not in line  # said, not echoed


def test_run_set_integer_beyond_what_python_reads_names_the_argument() -> None:
    line = assert_one_line_error(
        run_cli("run", "--set", "vehicle.mass=" + "9" * 5000), "--set", "4300 digits"
    )
    assert len(line) < 300


@pytest.mark.parametrize(
    ("body", "key"),
    [
        (f"[vehicle]\nmass = {HUGE}\n", "vehicle.mass"),
        (f"[initial]\nposition = [0, {HUGE}, 0]\n", "initial.position[1]"),
        (f"[sim]\nseed = {HUGE}\n", "sim.seed"),
        ("[vehicle]\nmass = " + "9" * 5000 + "\n", "4300 digits"),
    ],
    ids=["mass", "in an array", "seed", "5000 digits"],
)
def test_preset_file_with_huge_integer_names_file_and_key(tmp_path: Path, body: str, key: str) -> None:
    f = tmp_path / "huge.toml"
    f.write_text(body)
    assert_one_line_error(run_cli("run", "--preset", str(f)), str(f), key)


def test_largest_seed_is_accepted() -> None:
    """2**63 - 1 is inside the seed's bound; through a float it used to round past it."""
    res = run_cli("run", "--set", f"sim.seed={2**63 - 1}", "--set", "sim.duration=0.2", "--controller", "pd")
    assert res.returncode == 0, res.stderr
    line = assert_one_line_error(run_cli("run", "--set", f"sim.seed={2**63}"), "sim.seed")
    assert "must be <= 9223372036854775807" in line


def test_sweep_set_and_grid_with_huge_integers_name_the_argument() -> None:
    assert_one_line_error(
        run_cli("sweep", "--grid", "g1=10:20:2", "--set", f"vehicle.mass={HUGE}"), "--set", "vehicle.mass"
    )
    line = assert_one_line_error(run_cli("sweep", "--grid", f"g1=1:{HUGE}:3"), "--grid", "finite")
    assert HUGE not in line
    line = assert_one_line_error(run_cli("sweep", "--grid", f"g1=1:2:{HUGE}"), "--grid", "COUNT")
    assert HUGE not in line


# --- empty controller lists -------------------------------------------------------------------
@pytest.mark.parametrize("given", ["", ",", " , ", "pd,,", ",pd"])
def test_run_empty_controller_list_names_the_argument(given: str) -> None:
    res = run_cli("run", "--controller", given)
    assert_one_line_error(res, "--controller")
    assert res.stdout == ""  # nothing flown: it used to fly the preset's controller, or crash


def test_run_controller_given_twice_names_it() -> None:
    line = assert_one_line_error(run_cli("run", "--controller", "pd,pd"), "--controller", "pd")
    assert "twice" in line


@pytest.mark.parametrize("given", ["", ",", "pd,,", "pd,super-twisting", "all"])
def test_serve_takes_one_controller(given: str) -> None:
    res = run_cli("serve", "--port", "1", "--controller", given, timeout=60)  # never gets to bind
    assert_one_line_error(res, "--controller")
    assert res.stdout == ""


@pytest.mark.parametrize("given", ["", ",", "pd,,", "pd,pd", "pd,lqr"])
def test_sweep_controller_list_must_name_each_once(given: str) -> None:
    # several controllers make an envelope (tests/test_envelope.py); an empty or repeated name is an error
    res = run_cli("sweep", "--grid", "matched.amplitude=0:0.1:2", "--controller", given, timeout=60)
    assert_one_line_error(res, "--controller")
    assert res.stdout == ""


# --- an --out that cannot be made, found before flying ---------------------------------------
def _uncreatable(tmp_path: Path) -> list[str]:
    afile = tmp_path / "afile"
    afile.write_text("a regular file\n")
    paths = [str(afile / "sub"), str(afile / "sub" / "deeper"), str(afile)]
    if Path("/proc/self").is_dir():
        paths.append("/proc/stviz-test-out")  # even root cannot make folders there
    return paths


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_out_that_cannot_be_created_is_refused_before_flying(tmp_path: Path, command: str) -> None:
    extra = ["--grid", "g1=10:20:2"] if command == "sweep" else ["--controller", "all"]
    for out in _uncreatable(tmp_path):
        res = run_cli(command, *extra, "--out", out)
        assert_one_line_error(res, "--out", out)
        assert res.stdout == "", res.stdout  # the table (printed after flying) never came
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_plot_into_an_unwritable_folder_is_refused_before_flying() -> None:
    if not Path("/proc/self").is_dir():
        pytest.skip("needs /proc")
    res = run_cli("run", "--plot", cwd=Path("/proc"))  # figures go to the current folder
    assert_one_line_error(res, "--plot")
    assert res.stdout == ""


def test_out_check_leaves_nothing_behind(tmp_path: Path) -> None:
    """The check makes the missing folders and removes them: a later error leaves no trace."""
    out = tmp_path / "new" / "deep"
    res = run_cli("sweep", "--grid", "bogus=1:2:3", "--out", str(out))
    assert_one_line_error(res, "--grid", "bogus")
    assert list(tmp_path.iterdir()) == []


def test_out_that_can_be_created_still_works(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "deep"
    res = run_cli("run", "--controller", "pd", "--set", "sim.duration=0.5", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert (out / "trace.csv").is_file() and (out / "summary.json").is_file()


# --- --out with --mavlink-out: the published run is written ----------------------------------
def _udp_sink() -> socket.socket:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    return sink


def _datagrams(sink: socket.socket) -> int:
    n = 0
    while True:
        try:
            sink.recv(65536)
        except BlockingIOError:
            return n
        n += 1


def test_realtime_mavlink_out_writes_the_published_run(tmp_path: Path) -> None:
    sink = _udp_sink()
    url = f"udpout:127.0.0.1:{sink.getsockname()[1]}"
    try:
        common = ["--set", "sim.duration=1.5", "--controller", "pd", "--metrics-from", "0.5"]
        pub = run_cli("run", *common, "--realtime", "--mavlink-out", url, "--out", str(tmp_path / "pub"))
        assert pub.returncode == 0, pub.stderr
        assert "finished after 1.50 s simulated" in pub.stdout
        assert _datagrams(sink) > 0  # it did publish
    finally:
        sink.close()
    alone = run_cli("run", *common, "--out", str(tmp_path / "alone"))
    assert alone.returncode == 0, alone.stderr
    for name in ("trace.csv", "summary.json"):  # the same run, bit for bit
        assert (tmp_path / "pub" / name).read_bytes() == (tmp_path / "alone" / name).read_bytes()
    summary = json.loads((tmp_path / "pub" / "summary.json").read_text())
    assert summary["controller"] == "pd" and summary["duration_s"] == 1.5


def test_mavlink_out_with_an_uncreatable_out_publishes_nothing(tmp_path: Path) -> None:
    sink = _udp_sink()
    url = f"udpout:127.0.0.1:{sink.getsockname()[1]}"
    try:
        for out in _uncreatable(tmp_path):
            res = run_cli("run", "--realtime", "--mavlink-out", url, "--out", out)
            assert_one_line_error(res, "--out", out)
            assert res.stdout == ""
        assert _datagrams(sink) == 0
    finally:
        sink.close()


@pytest.mark.parametrize(
    "url", ["", "  ", "foo:bar", "udpout:127.0.0.1:99999", "flight.tlog", "tcp:127.0.0.1:1"]
)
def test_bad_mavlink_out_is_refused_before_flying(url: str) -> None:
    res = run_cli("run", "--mavlink-out", url)
    assert_one_line_error(res, "--mavlink-out")
    assert res.stdout == ""


# --- more of what a new user types --------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--set", "vehicle.mass"], ["--set", "key=value"]),
        (["--set", "=3"], ["--set", "no key"]),
        (["--set", "vehicle.masss=1"], ["--set", "masss"]),
        (["--set", "vehicel.mass=1"], ["--set", "vehicel"]),
        (["--set", "vehicle=1"], ["--set", "vehicle"]),
        (["--set", "vehicle.mass.x=1"], ["--set", "vehicle.mass"]),
        (["--set", "vehicle.mass="], ["vehicle.mass"]),
        (["--set", "vehicle.mass=heavy"], ["vehicle.mass"]),
        (["--set", "initial.position=[1,2]"], ["initial.position"]),
        (["--metrics-from", "nan"], ["--metrics-from"]),
        (["--metrics-from", "-1"], ["--metrics-from"]),
        (["--metrics-from", "1e400"], ["--metrics-from"]),
        (["--metrics-from", "soon"], ["--metrics-from"]),
        (["--metrics-from", "40"], ["--metrics-from", "40 s"]),  # paper-sim ends at 40 s
        (["--preset", "no-such-preset"], ["--preset"]),
        (["--preset", "missing.toml"], ["missing.toml"]),
        (["--realtime"], ["--realtime", "--mavlink-out"]),
    ],
    ids=" ".join,
)
def test_run_bad_arguments(args: list[str], names: list[str]) -> None:
    res = run_cli("run", *args)
    assert_one_line_error(res, *names)
    assert res.stdout == ""


@pytest.mark.parametrize("command", ["run", "sweep", "serve"])
def test_preset_that_is_a_folder_names_it(tmp_path: Path, command: str) -> None:
    folder = tmp_path / "presets.toml"
    folder.mkdir()
    extra = {"run": [], "sweep": ["--grid", "g1=10:20:2"], "serve": ["--port", "1"]}[command]
    assert_one_line_error(run_cli(command, *extra, "--preset", str(folder), timeout=60), str(folder))


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--metrics-from", "nan"], ["--metrics-from"]),
        (["--metrics-from", "40"], ["--metrics-from"]),
        (["--seeds", "0"], ["--seeds"]),
        (["--set", "vehicle.mass"], ["--set"]),
        (["--grid", "g1"], ["--grid"]),
        (["--grid", "g1=1:2:0"], ["--grid", "COUNT"]),
        (["--grid", "sim.seed=1:2:3"], ["--grid", "sim.seed"]),
    ],
    ids=" ".join,
)
def test_sweep_bad_arguments(args: list[str], names: list[str]) -> None:
    grid = [] if "--grid" in args else ["--grid", "g1=10:20:2"]
    res = run_cli("sweep", *grid, *args)
    assert_one_line_error(res, *names)
    assert res.stdout == ""


@pytest.mark.parametrize("summary", [True, False], ids=["summary", "dashboard"])
def test_replay_on_a_folder_names_it(tmp_path: Path, summary: bool) -> None:
    folder = tmp_path / "logs.tlog"
    folder.mkdir()
    args = ["replay", str(folder), *(["--summary"] if summary else ["--port", "1"])]
    line = assert_one_line_error(run_cli(*args, timeout=60), str(folder))
    assert "folder" in line


def test_serve_refuses_what_it_would_ignore_or_fail_on_later(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("")
    cases = [
        (["--baud", "57600"], ["--baud", "--mavlink"]),  # was silently ignored without --mavlink
        (
            ["--mavlink", "--record", str(tmp_path)],
            ["--record", str(tmp_path)],
        ),  # a folder: served on, recorded nothing
        (["--mavlink", "--record", str(afile / "x.tlog")], ["--record", str(afile)]),
        (["--mavlink", "foo:bar"], ["--mavlink", "foo:bar"]),
        (["--mavlink-out", "foo:bar"], ["--mavlink-out", "foo:bar"]),
        (["--mavlink-out", ""], ["--mavlink-out"]),
    ]
    for args, names in cases:
        res = run_cli("serve", "--port", "1", *args, timeout=60)
        assert_one_line_error(res, *names)
        assert res.stdout == ""


def test_a_reader_that_goes_away_is_no_traceback() -> None:
    """`stviz presets | head -1`: the pipe closes early; stviz stops quietly, as cat does."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "stviz", "presets"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before stviz has written a byte: its first write meets a closed pipe
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 141, err
    assert err == ""
