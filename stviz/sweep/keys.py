"""Grid keys: short names and dotted preset keys, and the packed gain slots they set."""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.sweep.common import (
    AXES,
    MAX_CELLS,
    SHORT_KEYS,
    SWEEPABLE_TABLES,
    SweepError,
    _cut,
)


# --- grid keys ----------------------------------------------------------------------
@functools.cache
def _gain_slots() -> dict[str, tuple[tuple[int, Callable[[float], float]], ...]]:
    """Dotted gain key -> the packed gain slots it sets and how (``stviz.kernel.pack_gains``)."""
    from stviz import kernel as K
    from stviz.control.gains import levant_gains

    def same(v: float) -> float:
        return float(v)

    slots: dict[str, tuple[tuple[int, Callable[[float], float]], ...]] = {}
    for axis, idx in (
        ("x", (K.G_STX_K1, K.G_STX_K2, K.G_STX_K3, K.G_STX_G1, K.G_STX_G2)),
        ("y", (K.G_STY_K1, K.G_STY_K2, K.G_STY_K3, K.G_STY_G1, K.G_STY_G2)),
    ):
        for name, slot in zip(("k1", "k2", "k3", "g1", "g2"), idx, strict=True):
            slots[f"super_twisting.{axis}.{name}"] = ((slot, same),)
        slots[f"super_twisting.{axis}.k0"] = ((K.G_STX_K0 if axis == "x" else K.G_STY_K0, same),)
        slots[f"super_twisting.{axis}.L"] = (
            (idx[3], lambda v: levant_gains(float(v))[0]),
            (idx[4], lambda v: levant_gains(float(v))[1]),
        )
    simple = {
        "smc.x.gain": K.G_SMCX_GAIN,
        "smc.x.eps": K.G_SMCX_EPS,
        "smc.y.gain": K.G_SMCY_GAIN,
        "smc.y.eps": K.G_SMCY_EPS,
        "pd.x.kp": K.G_PDX_KP,
        "pd.x.kd": K.G_PDX_KD,
        "pd.y.kp": K.G_PDY_KP,
        "pd.y.kd": K.G_PDY_KD,
        "pd.attitude.kp": K.G_PDA_KP,
        "pd.attitude.kd": K.G_PDA_KD,
        "altitude.kp": K.G_ALT_KP,
        "altitude.kd": K.G_ALT_KD,
        "yaw.a1": K.G_YAW_A1,
        "yaw.a2": K.G_YAW_A2,
        "pid.x.kp": K.G_PIDX_KP,
        "pid.x.ki": K.G_PIDX_KI,
        "pid.x.kd": K.G_PIDX_KD,
        "pid.y.kp": K.G_PIDY_KP,
        "pid.y.ki": K.G_PIDY_KI,
        "pid.y.kd": K.G_PIDY_KD,
        "pid.attitude.kp": K.G_PIDA_KP,
        "pid.attitude.ki": K.G_PIDA_KI,
        "pid.attitude.kd": K.G_PIDA_KD,
    }
    slots |= {key: ((slot, same),) for key, slot in simple.items()}
    slots["pd.attitude.max_tilt_deg"] = ((K.G_PDA_MAX_TILT, lambda v: math.radians(float(v))),)
    slots["pid.attitude.max_tilt_deg"] = ((K.G_PIDA_MAX_TILT, lambda v: math.radians(float(v))),)
    return slots


@functools.cache
def _leaf(key: str) -> tuple[Any, dataclasses.Field[Any]] | None:
    """(type hint, dataclass field) of a dotted preset key, or None if there is no such key."""
    from stviz.fields import param
    from stviz.presets import USER_TABLE, Preset, PresetError, _user_spec

    cls: Any = Preset
    parts = key.split(".")
    if parts[0] == USER_TABLE:  # a plug-in controller's gain: its tunables' range
        try:
            spec = _user_spec(parts, key)
        except PresetError:
            return None
        if spec is None:
            return None
        lo, hi, default, unit = spec
        return float, param(default, unit, f"{parts[1]} gain", ge=lo, le=hi)
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(cls):
            return None
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            return None
        hint = typing.get_type_hints(cls)[part]
        if i == len(parts) - 1:
            return hint, fields[part]
        cls = hint
    return None  # pragma: no cover - the loop always returns


def _number_kind(hint: Any) -> type | None:
    """float or int for a numeric field (``float | None`` counts as float), else None."""
    if hint in (float, int):
        return hint  # type: ignore[no-any-return]
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and args in (
        [float],
        [int],
    ):
        return args[0]  # type: ignore[no-any-return]
    return None


def resolve_key(name: str, axis: str = "both") -> tuple[str, ...]:
    """A grid key as given (``g1`` or ``pd.x.kp``) -> the dotted preset keys it sets."""
    if axis not in AXES:
        raise SweepError(f"--axis: {axis!r} is not one of x, y, both")
    if name in SHORT_KEYS:
        return tuple(f"super_twisting.{a}.{name}" for a in AXES[axis])
    leaf = _leaf(name)
    if leaf is None:
        raise SweepError(
            f"--grid {name}: unknown key; give {', '.join(SHORT_KEYS)} (super_twisting.<axis>.<key> on "
            "the axes of --axis) or a dotted preset key such as pd.x.kp or matched.amplitude"
        )
    hint, _ = leaf
    if dataclasses.is_dataclass(hint):
        raise SweepError(f"--grid {name}: is a table; give one of its keys")
    table = name.split(".")[0]
    if "." not in name or table not in SWEEPABLE_TABLES:
        raise SweepError(
            f"--grid {name}: only numbers under {', '.join(SWEEPABLE_TABLES)} can vary in a sweep "
            "(sim.* is shared by every vehicle of a batch; seeds come from --seeds)"
        )
    if _number_kind(hint) is None:
        raise SweepError(
            f"--grid {name}: not a single number (a grid varies one number; use --set for the rest)"
        )
    return (name,)


def parse_grid(text: str) -> tuple[str, NDArray[np.float64]]:
    """``KEY=START:STOP:COUNT`` -> (KEY, numpy.linspace(START, STOP, COUNT)); the key is not resolved here."""
    label = f"--grid {_cut(text)!r}"
    form = "expected KEY=START:STOP:COUNT, e.g. g1=10:20:11"
    if "=" not in text:
        raise SweepError(f"{label}: {form}")
    key, spec = text.split("=", 1)
    key = key.strip()
    parts = [p.strip() for p in spec.split(":")]
    if not key or len(parts) != 3:
        raise SweepError(f"{label}: {form}")
    try:
        start, stop = float(parts[0]), float(parts[1])
    except ValueError:
        raise SweepError(
            f"{label}: START and STOP must be numbers, got {_cut(parts[0])!r} and {_cut(parts[1])!r}"
        ) from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise SweepError(f"{label}: START and STOP must be finite numbers")
    try:
        count = int(parts[2])
    except ValueError:
        raise SweepError(f"{label}: COUNT must be a whole number >= 1, got {_cut(parts[2])!r}") from None
    if count < 1:
        raise SweepError(f"{label}: COUNT must be a whole number >= 1, got {_cut(str(count))}")
    if count > MAX_CELLS:
        raise SweepError(
            f"{label}: COUNT {_cut(str(count))} is more than the {MAX_CELLS} cells a sweep may have"
        )
    return key, np.linspace(start, stop, count)
