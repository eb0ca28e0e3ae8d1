"""Every preset field, checked one by one: wrong type, out of range, NaN, unknown key."""

from __future__ import annotations

import dataclasses
import math
import typing

import pytest

from stviz.fields import meta
from stviz.presets import Preset, PresetError, preset_from_dict


def leaves(cls: type, prefix: str = "") -> list[tuple[str, typing.Any, dict]]:
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if cls is Preset and f.name == "events":
            continue  # an array of tables, not a field: tests/test_events.py checks it
        if cls is Preset and f.name == "controllers":
            continue  # plug-in controllers' tables, keyed by their tunables: tests/test_plugins.py checks them
        key = f"{prefix}{f.name}"
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out += leaves(hint, key + ".")
        else:
            out.append((key, hint, meta(f)))
    return out


FIELDS = leaves(Preset)


def nest(key: str, value: typing.Any) -> dict:
    table: dict = {}
    node = table
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return table


def base_kind(hint: typing.Any) -> typing.Any:
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, __import__("types").UnionType):
        return base_kind(args[0])
    return hint


def expect_error(key: str, value: typing.Any) -> str:
    with pytest.raises(PresetError) as err:
        preset_from_dict(nest(key, value), "f.toml")
    msg = str(err.value)
    assert msg.startswith(f"f.toml: {key}") and "\n" not in msg, msg
    return msg


def test_the_schema_is_covered():
    assert len(FIELDS) > 50


@pytest.mark.parametrize(("key", "hint", "m"), FIELDS, ids=[k for k, _, _ in FIELDS])
def test_wrong_type_is_refused_naming_the_key(key, hint, m):
    kind = base_kind(hint)
    wrong = 3.5 if kind is str else "text"
    expect_error(key, wrong)


@pytest.mark.parametrize(("key", "hint", "m"), FIELDS, ids=[k for k, _, _ in FIELDS])
def test_nan_and_out_of_range_are_refused(key, hint, m):
    kind = base_kind(hint)
    if kind is bool:  # a switch has no range: a number, even 1 or NaN, is refused
        assert "expected true or false" in expect_error(key, 1)
        assert "expected true or false" in expect_error(key, math.nan)
        return
    if kind is str:
        if m["choices"]:
            assert "not one of" in expect_error(key, "no-such-choice")
        return
    origin = typing.get_origin(kind)
    n = len(typing.get_args(kind)) if origin is tuple else 0

    def shaped(v):
        return [v] * n if n else v

    if kind is not int and typing.get_args(kind) != (int,):
        assert "finite" in expect_error(key, shaped(math.nan))
    b = m["bounds"]
    high = b.le if b.le is not None else b.lt
    low = b.ge if b.ge is not None else b.gt
    assert high is not None or low is not None, f"{key} has no range"
    if high is not None:
        expect_error(key, shaped(high * 10 + 1 if high > 0 else high + 1))
    if low is not None:
        expect_error(key, shaped(low - abs(low) - 1))


@pytest.mark.parametrize("table", sorted({k.split(".")[0] for k, _, _ in FIELDS if "." in k}))
def test_unknown_key_in_every_table(table):
    msg = expect_error(f"{table}.no_such_key", 1.0)
    assert "unknown key" in msg
