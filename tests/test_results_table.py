"""The summary table of ``stviz run``: what its cells say."""

from __future__ import annotations

from stviz.results import format_table, run_many


def _settle_cells(table: str, controller: str) -> list[str]:
    rows = [line for line in table.splitlines() if line.startswith(controller)]
    return [row[5 + 16 + 10 * 5 : 5 + 16 + 10 * 6].strip() for row in rows]  # the settle column


def test_a_settling_time_inside_the_band_from_the_window_start_says_so(paper_sim):
    # super-twisting is inside the 30 cm / 20 cm band from t = 20 s on: "in band", not "20.0000"
    late = format_table(run_many(paper_sim, ["super-twisting", "pd"], 20.0, analysis=False), 20.0)
    assert _settle_cells(late, "super-twisting") == ["in band", "in band"]
    assert "20.0000" not in late
    assert _settle_cells(late, "pd")[1] == "-"  # PD never settles on y
    # from t = 0 it starts outside (5, 2) m off: a real settling time
    early = format_table(run_many(paper_sim, ["super-twisting"], 0.0, analysis=False), 0.0)
    assert all(float(c) > 1.0 for c in _settle_cells(early, "super-twisting"))
