"""Bad input on the command line, tried as a new user would (issue 10).

Each case runs the real command line and holds it to the project's rule: one line on stderr that
names the argument (or file, or key), exit status 2, no traceback, and nothing flown or written.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import run_cli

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
