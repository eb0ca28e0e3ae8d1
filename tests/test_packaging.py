"""A non-editable install carries the presets and runs from anywhere."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import pytest

from tests.conftest import ROOT

#: seconds or more each (a browser, a subprocess, a long flight): not in the fast subset
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    (whl,) = out.glob("stviz-*.whl")
    return whl


def test_wheel_contains_presets_and_entry_point(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert "stviz/presets/paper-sim.toml" in names
    assert "stviz/web_assets/quadrotor.json" in names
    assert "stviz/py.typed" in names
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "stviz = stviz.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_installed_copy_finds_its_presets_away_from_the_source_tree(wheel, tmp_path):
    target = tmp_path / "site"
    res = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    env = {**os.environ, "PYTHONPATH": str(target)}
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    res = subprocess.run(
        [
            sys.executable,
            "-c",
            "import stviz.presets as p; print(p.__file__); print(sorted(p.builtin_presets()))",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=elsewhere,
    )
    assert res.returncode == 0, res.stderr
    assert str(target) in res.stdout.splitlines()[0]
    assert "paper-sim" in res.stdout and "paper-outdoor" in res.stdout


def test_first_run_says_it_compiles_and_the_second_does_not(wheel, tmp_path, capsys):
    import time

    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(target), str(wheel)],
        capture_output=True,
        check=True,
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    times = []
    outs = []
    for _ in range(2):
        t0 = time.perf_counter()
        res = subprocess.run(
            [sys.executable, "-m", "stviz", "run", "--set", "sim.duration=2"],
            capture_output=True,
            text=True,
            env=env,
            cwd=tmp_path,
        )
        times.append(time.perf_counter() - t0)
        assert res.returncode == 0, res.stderr
        outs.append(res.stderr)
    assert "compiling the simulation kernel" in outs[0]
    assert "compiling" not in outs[1]
    with capsys.disabled():
        print(f"\nfirst run after install {times[0]:.1f} s (compiles), second {times[1]:.1f} s")
