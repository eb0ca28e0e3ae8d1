"""Fuzzed logs: every corpus log truncated and corrupted at many random offsets.

Each case must give a partial load (finite positions and attitudes, counts no larger than the
whole log's) or a `LogError` whose message is one line naming the file; any other exception, a
traceback or anything printed fails. To stay fast, each log is first cut to its first 80 kB (600 kB of a ULog) (the
cut is itself a truncation case): what is fuzzed is the parser's handling of damage, not the
length of the log.
"""

from __future__ import annotations

import numpy as np
import pytest

from stviz.mavlink.logs import LogError, load_log
from tests.conftest import DATA

LOGS = sorted(p for p in DATA.iterdir() if p.suffix in (".bin", ".ulg", ".tlog"))
#: bytes kept of each log before damaging it: a ULog's definitions alone can take 100 kB
HEAD = {".bin": 80_000, ".tlog": 80_000, ".ulg": 600_000}
#: (first case, cases) per log, x 2 (truncated, corrupted) x 5 logs: 120 fast + 400 slow damaged files
BATCHES = [pytest.param(0, 12, id="fast"), pytest.param(12, 40, id="more", marks=pytest.mark.slow)]


def check_case(path, full_counts: dict[str, int], fields: bool) -> str:
    try:
        log = load_log(path, fields=fields)
    except LogError as e:
        text = str(e)
        assert "\n" not in text and str(path) in text, text
        return "error"
    assert len(log.t_pos) == len(log.pos_enu) > 0
    assert np.isfinite(log.pos_enu).all() and np.isfinite(log.t_pos).all()
    assert np.isfinite(log.quat_enu).all() and len(log.t_att) == len(log.quat_enu)
    assert np.all(np.diff(log.t_pos) >= 0)
    if full_counts and path.stem.startswith("cut"):  # a prefix holds no more than the whole
        assert all(n <= full_counts.get(k, n) for k, n in log.message_counts.items())
    for series in log.series.values():
        assert all(len(v) == len(series.t) for v in series.fields.values())
    return "partial"


@pytest.mark.parametrize("first,cases", BATCHES)
@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_fuzzed_copies_load_partly_or_fail_in_one_line(path, first, cases, tmp_path, capfd):
    data = path.read_bytes()[: HEAD[path.suffix]]
    rng = np.random.default_rng([sum(path.name.encode()), first])
    head = tmp_path / f"head{path.suffix}"
    head.write_bytes(data)
    try:
        full = load_log(head).message_counts
    except LogError:
        full = {}
    outcomes: dict[str, int] = {"partial": 0, "error": 0}
    for i in range(cases):
        cut = tmp_path / f"cut{i}{path.suffix}"
        cut.write_bytes(data[: int(rng.integers(1, len(data)))])
        outcomes[check_case(cut, full, fields=False)] += 1

        bad = bytearray(data)
        for _ in range(int(rng.integers(1, 6))):  # 1-5 damaged stretches of 1-300 bytes
            at = int(rng.integers(0, len(bad)))
            n = int(rng.integers(1, 300))
            bad[at : at + n] = rng.bytes(min(n, len(bad) - at))
        corrupt = tmp_path / f"bad{i}{path.suffix}"
        corrupt.write_bytes(bytes(bad))
        outcomes[check_case(corrupt, full, fields=True)] += 1
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # nothing printed: no traceback, no parser chatter
    # most damage leaves a readable part: a fuzzer that only produced errors would test little
    assert outcomes["partial"] > cases, outcomes
