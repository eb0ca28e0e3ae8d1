"""Presets: every built-in loads, round-trips, and bad input is one clear line."""

from __future__ import annotations

import dataclasses

import pytest

from stviz.presets import (
    PresetError,
    apply_overrides,
    builtin_presets,
    load_preset,
    parse_toml,
    preset_from_dict,
    read_preset_file,
    to_toml,
)
from tests.conftest import run_cli

REQUIRED = {"paper-sim", "paper-sim-eq52", "paper-outdoor"}


def test_builtin_presets_exist_and_load():
    names = set(builtin_presets())
    assert REQUIRED <= names
    assert len(names - REQUIRED) >= 2  # teaching presets
    for name in names:
        p = load_preset(name)
        assert p.name == name
        assert p.description


def test_builtin_files_say_where_numbers_come_from():
    for name, path in builtin_presets().items():
        comments = [line for line in path.read_text().splitlines() if line.startswith("#")]
        assert len(comments) >= 4, f"{name}: explain the sources in comments"


def test_paper_sim_matches_tables_1_and_2():
    p = load_preset("paper-sim")
    x, y = p.super_twisting.x, p.super_twisting.y
    assert (x.k1, x.k2, x.k3, x.g1, x.g2) == (0.9, 1.5, 1.5, 15.37, 12.75)
    assert (y.k1, y.k2, y.k3, y.g1, y.g2) == (0.7, 1.5, 1.6, 15.37, 12.45)
    assert p.reference.final_time == 35.0 and p.reference.lengths == (15.0, 10.0)
    assert p.initial.position[:2] == (5.0, 2.0) and p.initial.velocity[:2] == (2.0, 2.0)
    assert p.matched.amplitude > 0
    assert p.sim.dt == 0.001 and p.sim.control_period == 0.01


def test_paper_outdoor_matches_tables_3_and_4():
    p = load_preset("paper-outdoor")
    x, y = p.super_twisting.x, p.super_twisting.y
    assert (x.k1, x.k2, x.k3, x.g1, x.g2) == (3.5, 4.5, 4.6, 3.2, 4.7)
    assert (y.k1, y.k2, y.k3, y.g1, y.g2) == (3.1, 4.3, 4.5, 3.5, 4.8)
    assert p.vehicle.mass == 1.1 and p.wind.speed == pytest.approx(3.0)
    assert p.initial.position[:2] == (0.0, 0.0) and p.initial.velocity == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("name", sorted(builtin_presets()))
def test_toml_round_trip_is_exact(name):
    p = load_preset(name)
    again = preset_from_dict(parse_toml(to_toml(p), "round-trip"), "round-trip")
    assert again == p


def test_L_derives_g1_g2_and_excludes_typed_gains():
    p = load_preset("paper-sim", ["super_twisting.x.L=4.0"])
    assert p.super_twisting.x.g1 == pytest.approx(3.0) and p.super_twisting.x.g2 == pytest.approx(4.4)
    q = load_preset("st-undertuned", ["super_twisting.x.g1=5.0"])  # typed g1 replaces L, g2 kept
    assert q.super_twisting.x.L is None and q.super_twisting.x.g1 == 5.0
    assert q.super_twisting.x.g2 == pytest.approx(1.1 * 6.0)
    with pytest.raises(PresetError, match=r"super_twisting\.y\.g1: give either L"):
        preset_from_dict({"super_twisting": {"y": {"L": 2.0, "g1": 1.0}}}, "f.toml")


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ({"vehicle": {"masss": 1.0}}, "vehicle.masss", "unknown key"),
        ({"bogus": 1}, "bogus", "unknown key"),
        ({"vehicle": {"mass": "heavy"}}, "vehicle.mass", "expected a number"),
        ({"vehicle": {"mass": True}}, "vehicle.mass", "expected a number"),
        ({"vehicle": {"mass": -1.1}}, "vehicle.mass", "must be > 0"),
        ({"vehicle": {"mass": float("nan")}}, "vehicle.mass", "finite"),
        ({"vehicle": {"inertia": [0.01, 0.01]}}, "vehicle.inertia", "expected 3 numbers"),
        ({"vehicle": {"inertia": [0.01, float("inf"), 0.01]}}, "vehicle.inertia[1]", "finite"),
        ({"sim": {"seed": 1.5}}, "sim.seed", "integer"),
        ({"wind": {"model": "hurricane"}}, "wind.model", "not one of"),
        ({"sim": "fast"}, "sim", "expected a table"),
        ({"super_twisting": {"x": {"k1": 3.0, "k2": 1.0, "k3": 1.0}}}, "super_twisting.x", "not Hurwitz"),
        ({"sim": {"dt": 0.003}}, "sim.control_period", "whole multiple"),
        ({"reference": {"a2": [0.01, 0.01]}}, "reference.a2", "both a2 and a3"),
    ],
)
def test_bad_fields_name_source_and_key(table, key, words):
    with pytest.raises(PresetError) as err:
        preset_from_dict(table, "my.toml")
    msg = str(err.value)
    assert msg.startswith(f"my.toml: {key}"), msg
    assert words in msg and "\n" not in msg


def test_file_level_problems(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(PresetError, match="no such file"):
        read_preset_file(missing)
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (10 * 1024 * 1024))
    with pytest.raises(PresetError, match="larger than"):
        read_preset_file(big)
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(PresetError, match="not UTF-8"):
        read_preset_file(latin)
    broken = tmp_path / "broken.toml"
    broken.write_text("[vehicle\nmass = 1\n")
    with pytest.raises(PresetError, match="not valid TOML"):
        read_preset_file(broken)


def test_overrides_parse_values_and_reject_unknown_keys():
    t = apply_overrides({}, ["vehicle.mass=1.5", "wind.model=dryden", "initial.position=[1, 2, 3]"])
    assert t == {"vehicle": {"mass": 1.5}, "wind": {"model": "dryden"}, "initial": {"position": [1, 2, 3]}}
    with pytest.raises(PresetError, match="unknown key 'mas'"):
        apply_overrides({}, ["vehicle.mas=1"])
    with pytest.raises(PresetError, match="expected key=value"):
        apply_overrides({}, ["vehicle.mass"])
    with pytest.raises(PresetError, match="is a table"):
        apply_overrides({}, ["vehicle=1"])


def test_preset_dataclasses_are_frozen():
    p = load_preset("paper-sim")
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.vehicle.mass = 2.0  # type: ignore[misc]


# --- the same through the command line: one line, exit 2, no traceback -------------------------
BAD_FILES = {
    "unknown key": ("[vehicle]\nmasss = 1.0\n", "vehicle.masss"),
    "wrong type": ('[vehicle]\nmass = "heavy"\n', "vehicle.mass"),
    "negative mass": ("[vehicle]\nmass = -1.1\n", "vehicle.mass"),
    "non-Hurwitz": ("[super_twisting.x]\nk1 = 5.0\nk2 = 1.0\nk3 = 1.0\n", "super_twisting.x"),
    "NaN": ("[matched]\namplitude = nan\n", "matched.amplitude"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_cli_bad_preset_file_is_one_line_exit_2(tmp_path, case):
    text, key = BAD_FILES[case]
    f = tmp_path / "bad.toml"
    f.write_text(text)
    res = run_cli("run", "--preset", str(f))
    assert res.returncode == 2, res
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert str(f) in lines[0] and key in lines[0]
    assert "Traceback" not in res.stderr and res.stdout == ""


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["run", "--preset", "no-such-preset"], "unknown preset"),
        (["run", "--set", "vehicle.mass=-3"], "vehicle.mass"),
        (["run", "--set", "vehicle.mas=3"], "unknown key"),
        (["run", "--controller", "lqr"], "unknown controller"),
        (["run", "--metrics-from", "-1"], "--metrics-from"),
        (["run", "--metrics-from", "500"], "--metrics-from"),
        (["run", "--preset", "/nonexistent/x.toml"], "no such file"),
        (["fly"], "invalid choice"),
    ],
)
def test_cli_bad_arguments_are_one_line_exit_2(args, words):
    res = run_cli(*args)
    assert res.returncode == 2, res
    assert words in res.stderr and "Traceback" not in res.stderr
    assert len([ln for ln in res.stderr.splitlines() if ln.startswith("stviz")]) == 1


def test_preset_controller_choices_are_the_registry():
    from stviz.control import REGISTRY
    from stviz.fields import meta
    from stviz.presets import Preset

    field = next(f for f in dataclasses.fields(Preset) if f.name == "controller")
    assert meta(field)["choices"] == tuple(REGISTRY)
