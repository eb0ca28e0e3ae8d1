"""Gain conditions (DESIGN §6): the formulas by hand, the flown estimate, and agreement with the flights.

Every built-in preset's comment states its verdict per axis in one line,
``Conditions: x <verdict>, y <verdict>``, and the README's preset table says the
same. The test holds the comment, the README and ``stviz.conditions`` (which the
dashboard's panel and summary.json show) to each other, and all three to how the
preset flies: where a sufficient condition holds, super-twisting keeps s near 0;
where a necessary one fails, it does not.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from stviz import kernel
from stviz.conditions import NECESSARY, SUFFICIENT, axis_report, flown_l2, preset_l2, preset_report
from stviz.presets import builtin_presets, load_preset
from stviz.results import run_many

from .conftest import ROOT, run_cli

LATE = 20.0
#: late RMS of s (m/s^3) below which super-twisting holds the surface; paper-sim measures 0.005
HELD = 0.01


def by_name(report, name):  # type: ignore[no-untyped-def]
    return next(c for c in report.conditions if c.name == name)


def test_necessary_condition_is_g2_above_l2(paper_sim):
    # paper-sim: kappa = 9.81 / 0.0121 = 810.7; l2 = kappa * 0.05 * 0.2 = 8.107 m/s^5 < g2 = 12.75
    assert preset_l2(paper_sim, "x") == pytest.approx(9.81 / 0.0121 * 0.05 * 0.2, rel=1e-12)
    r = axis_report(paper_sim, "x")
    assert by_name(r, "g2 > ℓ2 (preset)").holds and by_name(r, "g2 > ℓ2 (preset)").kind == NECESSARY
    weak = load_preset("paper-sim", ["super_twisting.x.g2=8.0"])
    assert not by_name(axis_report(weak, "x"), "g2 > ℓ2 (preset)").holds


def test_kappa_is_gravity_over_the_inertia_of_the_axis_tilt():
    # x tilts in pitch (I_yy), y in roll (I_xx): with I_yy = 2 I_xx, x's l2 is half y's
    p = load_preset("paper-sim", ["vehicle.inertia=[0.0121, 0.0242, 0.0223]"])
    assert preset_l2(p, "x") == pytest.approx(9.81 / 0.0242 * 0.05 * 0.2, rel=1e-12)
    assert preset_l2(p, "y") == pytest.approx(9.81 / 0.0121 * 0.05 * 0.2, rel=1e-12)


def test_levant_condition_by_hand(paper_sim):
    # g1^2 >= 4 l2 (g2 + l2) / (g2 - l2): l2 = 8.107, g2 = 12.75: 4 * 8.107 * 20.857 / 4.643 = 145.7,
    # sqrt = 12.07 < g1 = 15.37: holds; g1 = 12.0 fails
    l2 = 9.81 / 0.0121 * 0.01
    bound = math.sqrt(4 * l2 * (12.75 + l2) / (12.75 - l2))
    assert bound == pytest.approx(12.07, abs=0.01)
    r = by_name(axis_report(paper_sim, "x"), "Levant (preset)")
    assert r.holds and r.kind == SUFFICIENT and f"{bound:.3g}" in r.detail
    low = load_preset("paper-sim", ["super_twisting.x.g1=12.0"])
    assert not by_name(axis_report(low, "x"), "Levant (preset)").holds
    assert by_name(axis_report(low, "x"), "g2 > ℓ2 (preset)").holds  # g1 plays no part in the necessary one


def test_moreno_osorio_is_the_conservative_bound(paper_sim):
    # l1 = 0: g2 > g1 (6 l2 + 4 (l2/g1)^2) / (2 g1) = 3 l2 + 2 l2^2 / g1^2 = 24.32 + 0.556 = 24.9 > 12.75
    r = by_name(axis_report(paper_sim, "x"), "Moreno–Osorio, conservative Lyapunov bound (preset)")
    assert not r.holds and r.kind == SUFFICIENT and "24.9" in r.detail


def test_bias_absorption_time(paper_sim):
    # d0 = kappa * 0.01 N m = 8.107 m/s^4, absorbed by g2 = 12.75 m/s^5 in 0.636 s
    r = axis_report(paper_sim, "x")
    assert r.bias_absorption_s == pytest.approx(9.81 / 0.0121 * 0.01 / 12.75, rel=1e-12)


def test_tanh_boundary_layer_condition_in_discrete_time(paper_sim):
    # K T / eps = 80 * 0.01 / 0.5 = 1.6 < 2 holds; eps = 0.25 gives 3.2
    r = by_name(axis_report(paper_sim, "y"), "K·T/ε < 2 (boundary layer stable in discrete time)")
    assert r.holds and r.controller == "smc-tanh" and "1.6" in r.detail
    thin = load_preset("paper-sim", ["smc.y.eps=0.25"])
    assert not by_name(axis_report(thin, "y"), r.name).holds


def test_flown_l2_recovers_a_known_perturbation_rate():
    """A discrete super-twisting loop driven by d(t) = 0.5 sin(4 t): the estimate is max|d'| = 2 m/s^5."""
    T, g1, g2 = 0.01, 6.0, 5.0
    t = np.arange(0, 40, T)
    s = np.empty_like(t)
    s[0], w = 0.3, 0.0
    for k in range(t.size - 1):
        nu = -g1 * math.sqrt(abs(s[k])) * np.sign(s[k]) + w
        w -= g2 * np.sign(s[k]) * T
        s[k + 1] = s[k] + T * (nu + 0.5 * math.sin(4 * t[k]))
    est = flown_l2(t, s, g1, g2, T)
    assert est == pytest.approx(2.0, rel=0.05)
    # and the start of the window is respected: nothing left after the end
    assert flown_l2(t, s, g1, g2, T, start=50.0) is None


def _comment_verdicts(text: str) -> dict[str, str]:
    verdict = r"(necessary fails|sufficient holds|only necessary holds)"
    m = re.search(rf"Conditions:\s+x {verdict},\s+y {verdict}", re.sub(r"\n#\s*", " ", text))
    assert m, "no 'Conditions: x ..., y ...' line"
    return {"x": m.group(1).strip(), "y": m.group(2).strip()}


def _late_rms_s(preset):  # type: ignore[no-untyped-def]
    run = kernel.run_preset(preset, "super-twisting")
    late = run["t"] >= LATE
    return {axis: float(np.sqrt(np.mean(run[f"s_{axis}"][late] ** 2))) for axis in ("x", "y")}


@pytest.mark.parametrize("name", sorted(builtin_presets()))
def test_comment_readme_and_analysis_agree_with_the_flight(name):
    path = builtin_presets()[name]
    preset = load_preset(name)
    report = preset_report(preset, start=LATE)
    verdict = {axis: r.verdict() for axis, r in report.items()}
    assert _comment_verdicts(path.read_text()) == verdict, name
    readme = (ROOT / "README.md").read_text()
    row = next((line for line in readme.splitlines() if line.startswith(f"| `{name}` |")), None)
    assert row is not None, f"README has no row for {name}"
    assert f"x {verdict['x']}, y {verdict['y']}" in row, (name, row)
    rms = _late_rms_s(preset)
    for axis in ("x", "y"):
        if verdict[axis] == "sufficient holds":
            assert rms[axis] <= HELD, (name, axis, rms)
        elif verdict[axis] == "necessary fails":
            assert rms[axis] > HELD, (name, axis, rms)


def test_paper_sim_holds_a_sufficient_condition_and_st_undertuned_fails_a_necessary_one(paper_sim):
    for axis, r in preset_report(paper_sim).items():
        assert r.verdict() == "sufficient holds", axis
    for axis, r in preset_report(load_preset("st-undertuned")).items():
        assert any(c.kind == NECESSARY and not c.holds for c in r.conditions), axis


def test_chattering_demo_tanh_really_smooths():
    preset = load_preset("chattering-demo")
    res = {r.controller: r.metrics for r in run_many(preset, ["smc-sign", "smc-tanh"], LATE, analysis=False)}
    for axis in ("x", "y"):
        assert res["smc-tanh"][axis].chattering <= res["smc-sign"][axis].chattering / 5.0, axis


def test_run_summary_carries_the_analysis(tmp_path):
    out = tmp_path / "run"
    r = run_cli(
        "run", "--preset", "st-undertuned", "--controller", "pd", "--metrics-from", "20", "--out", str(out)
    )
    assert r.returncode == 0, r.stderr
    a = json.loads((out / "summary.json").read_text())["analysis"]
    for axis in ("x", "y"):
        assert a[axis]["hurwitz"] is True
        conds = a[axis]["conditions"]
        assert {c["kind"] for c in conds} == {NECESSARY, SUFFICIENT}
        assert all(set(c) >= {"name", "kind", "holds", "detail"} for c in conds)
        assert any(c["kind"] == NECESSARY and not c["holds"] for c in conds)
        assert a[axis]["l2"]["flown"] is not None  # flown for the estimate though pd was asked for
