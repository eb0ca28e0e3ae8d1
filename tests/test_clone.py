"""A fresh clone runs its own tests with nothing beside it (issue 16).

The sample logs live in tests/data; no test reads anything outside the repository. This clones
the committed HEAD into an empty folder and runs the log tests there, importing the clone's own
``stviz`` and ``tests``, so a path that escapes the checkout fails here.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT


def in_clone(clone: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run this Python in ``clone`` with the clone first on the import path (not this checkout)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env["PYTHONPATH"] = str(clone)
    return subprocess.run(
        [sys.executable, *args], cwd=clone, env=env, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def clone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not (ROOT / ".git").exists():
        pytest.skip(f"{ROOT} is not a git checkout: nothing to clone")
    dest = tmp_path_factory.mktemp("fresh") / "stviz"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(dest)], check=True, capture_output=True)
    return dest


@pytest.mark.slow
def test_log_tests_pass_in_a_clone_with_nothing_beside_it(clone):
    assert sorted(p.name for p in clone.parent.iterdir()) == ["stviz"]  # nothing beside the clone
    where = in_clone(clone, "-c", "import stviz, tests.conftest as c; print(stviz.__file__); print(c.DATA)")
    assert where.returncode == 0, where.stderr
    module, data = (Path(line) for line in where.stdout.split())
    assert module.is_relative_to(clone), f"the clone imported {module}, not its own stviz"
    assert data == clone / "tests" / "data" and (data / "SOURCES.md").is_file()

    res = in_clone(clone, "-m", "pytest", "tests/test_logs.py", "-q", "-p", "no:cacheprovider")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert re.search(r"\b\d+ passed\b", res.stdout), res.stdout[-2000:]
    assert not re.search(r"\b(failed|error|errors|skipped)\b", res.stdout.splitlines()[-1])


def test_no_test_or_code_points_outside_the_repository():
    """The grep of issue 16: no path to a ``shared`` folder beside the checkout."""
    escapes = re.compile(r"""\.\./shared|["']shared["']|parents?\[\d\]\s*/\s*["']shared""")
    found = [
        f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
        for folder in ("stviz", "tests")
        for path in sorted((ROOT / folder).rglob("*.py"))
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1)
        if escapes.search(line)
    ]
    assert found == []
