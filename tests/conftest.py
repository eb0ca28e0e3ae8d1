from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from stviz.presets import Preset, load_preset

ROOT = Path(__file__).resolve().parent.parent
#: the sample flight logs (see tests/data/SOURCES.md); inside the repository, so a clone is self-contained
DATA = ROOT / "tests" / "data"
#: older name, for tests that still write ``SHARED / "data" / ...``: the same folder, inside the repository
SHARED = DATA.parent


@pytest.fixture(scope="session")
def paper_sim() -> Preset:
    return load_preset("paper-sim")


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run the installed command line as a user would (``python -m stviz``)."""
    env = dict(os.environ)
    return subprocess.run(
        [sys.executable, "-m", "stviz", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        env=env,
    )


@pytest.fixture(scope="module")
def browser():  # type: ignore[no-untyped-def]
    """Headless Chromium for a module's browser tests (``tests.browser.launch``)."""
    from playwright.sync_api import sync_playwright

    from tests.browser import launch

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()
