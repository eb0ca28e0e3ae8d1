"""Dataclass fields that carry their unit, a hint and their valid range.

Presets validate against this metadata, and the dashboard builds its inputs
from it, so a bound or a unit is written once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Bounds:
    """Valid range of a number: ``gt``/``ge`` below, ``lt``/``le`` above (None = open)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def violation(self, value: float) -> str | None:
        """A phrase saying how ``value`` is out of range, or None if it is inside."""
        if not math.isfinite(value):
            return "must be a finite number"
        if self.gt is not None and not value > self.gt:
            return f"must be > {self.gt:g}"
        if self.ge is not None and not value >= self.ge:
            return f"must be >= {self.ge:g}"
        if self.lt is not None and not value < self.lt:
            return f"must be < {self.lt:g}"
        if self.le is not None and not value <= self.le:
            return f"must be <= {self.le:g}"
        return None

    def clamp(self, value: float, margin: float = 1e-9) -> float:
        """Nearest valid value (used by GUI inputs that clamp rather than reject)."""
        lo = self.ge if self.ge is not None else (self.gt + margin if self.gt is not None else None)
        hi = self.le if self.le is not None else (self.lt - margin if self.lt is not None else None)
        if lo is not None:
            value = max(lo, value)
        if hi is not None:
            value = min(hi, value)
        return value


def param(
    default: Any,
    unit: str = "",
    help: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with unit, hint, bounds and (for strings) allowed choices."""
    meta = {"unit": unit, "help": help, "bounds": Bounds(gt, ge, lt, le), "choices": choices}
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for sequence defaults")
    return dataclasses.field(default=default, metadata=meta)


def meta(field: dataclasses.Field[Any]) -> dict[str, Any]:
    """Metadata of a field made by :func:`param` (empty defaults otherwise)."""
    return {
        "unit": field.metadata.get("unit", ""),
        "help": field.metadata.get("help", ""),
        "bounds": field.metadata.get("bounds", Bounds()),
        "choices": field.metadata.get("choices"),
    }
