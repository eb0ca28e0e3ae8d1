"""What a sweep measured: the table per cell, the best cell and its reproduce command, CSV and JSON."""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import shlex
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.errors import UserError
from stviz.sweep.common import AXES, METRIC_UNITS, _num
from stviz.sweep.keys import _leaf, _number_kind

if typing.TYPE_CHECKING:
    from stviz.presets import Preset


# --- the result ---------------------------------------------------------------------
@dataclass(frozen=True)
class BestCell:
    """The best cell: its grid values, the preset fields they set, its figures and how to fly it."""

    index: int
    values: dict[str, float]  #: grid name -> value
    changes: dict[str, float]  #: dotted preset key -> value (``stviz.presets.with_fields`` takes it)
    mean: float  #: mean of the metric over seeds and the chosen axes
    worst: float  #: max over seeds of the metric's mean over the chosen axes
    per_axis: dict[str, dict[str, float]]  #: axis -> {"mean", "worst"} over seeds
    command: str  #: the ``stviz run`` command line that flies it (first seed)


@dataclass(eq=False)
class SweepResult:
    """What :func:`run_sweep` measured. Cells are in C order over the grid (first grid slowest).

    ``values`` (cells, seeds, 2): the metric of x then y per cell and seed
    (``settling_time`` never reached is inf); ``diverged_runs`` (cells, seeds);
    ``hurwitz`` (cells,): both axes' k1..k3 Hurwitz (``stviz run`` refuses the
    others, so they are never the best cell).
    """

    preset: Preset
    #: the --preset of the reproduce command (None: not a built-in or a file, see :meth:`command`)
    source: str | None
    #: the --set items that make ``source`` into ``preset`` (None: no such list was found)
    base_overrides: tuple[str, ...] | None
    controller: str
    axis: str
    metric: str
    metrics_from: float
    seeds: list[int]
    grid: dict[str, NDArray[np.float64]]
    keys: dict[str, tuple[str, ...]]
    values: NDArray[np.float64]
    diverged_runs: NDArray[np.bool_]
    hurwitz: NDArray[np.bool_]
    flights: int
    timing: dict[str, Any]
    warnings: list[str] = field(default_factory=list)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.grid.values())

    @property
    def cells(self) -> int:
        return int(np.prod(self.shape))

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[self.axis]

    def _scores(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        sel = [("x", "y").index(a) for a in self.axes]
        per_seed = self.values[:, :, sel].mean(axis=2)  # (cells, seeds)
        return per_seed.mean(axis=1), per_seed.max(axis=1)

    @functools.cached_property
    def table(self) -> dict[str, NDArray[Any]]:
        """One array per column, one row per cell: grid values, ``{metric}_{axis}_mean|worst``,
        ``{metric}_mean|worst`` (over the chosen axes), ``diverged`` (seeds), ``hurwitz``."""
        idx = np.unravel_index(np.arange(self.cells), self.shape)
        out: dict[str, NDArray[Any]] = {}
        for d, (name, vals) in enumerate(self.grid.items()):
            out[name] = vals[idx[d]]
        m = self.metric
        for a, axis in enumerate(("x", "y")):
            out[f"{m}_{axis}_mean"] = self.values[:, :, a].mean(axis=1)
            out[f"{m}_{axis}_worst"] = self.values[:, :, a].max(axis=1)
        mean, worst = self._scores()
        out[f"{m}_mean"], out[f"{m}_worst"] = mean, worst
        out["diverged"] = self.diverged_runs.sum(axis=1).astype(np.int64)
        out["hurwitz"] = self.hurwitz.astype(np.int64)
        return out

    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean of the metric over seeds and chosen axes, shaped as the grid."""
        return self.table[f"{self.metric}_mean"].reshape(self.shape)

    @property
    def worst(self) -> NDArray[np.float64]:
        """Worst case over seeds (of the chosen axes' mean), shaped as the grid."""
        return self.table[f"{self.metric}_worst"].reshape(self.shape)

    def eligible(self) -> NDArray[np.bool_]:
        """Cells that may be the best: never diverged, Hurwitz, finite mean."""
        mean = self.table[f"{self.metric}_mean"]
        return (self.table["diverged"] == 0) & self.hurwitz & np.isfinite(mean)

    def cell_values(self, i: int) -> dict[str, float]:
        idx = np.unravel_index(i, self.shape)
        return {name: float(vals[idx[d]]) for d, (name, vals) in enumerate(self.grid.items())}

    def cell_changes(self, i: int) -> dict[str, float]:
        out: dict[str, float] = {}
        for name, v in self.cell_values(i).items():
            for key in self.keys[name]:
                out[key] = int(v) if _number_kind(_leaf(key)[0]) is int else v  # type: ignore[index]
        return out

    def command(self, i: int) -> str:
        """``stviz run`` command line that flies cell ``i`` on the first seed.

        When the base preset is neither a built-in nor a file plus ``--set`` items
        (an edited preset), ``--preset`` reads ``PRESET.toml``: the base preset
        written by ``stviz.presets.to_toml``.
        """
        reproducible = self.source is not None and self.base_overrides is not None
        where = self.source if reproducible else "PRESET.toml"
        parts = [
            "stviz",
            "run",
            "--preset",
            shlex.quote(str(where)),
            "--controller",
            self.controller,
        ]
        sets = list(self.base_overrides or ()) if reproducible else []
        if self.seeds[0] != self.preset.sim.seed:
            sets.append(f"sim.seed={self.seeds[0]}")
        sets += [f"{k}={_num(v)}" for k, v in self.cell_changes(i).items()]
        for s in sets:
            parts += ["--set", shlex.quote(s)]
        parts += ["--metrics-from", _num(self.metrics_from)]
        return " ".join(parts)

    def preset_of(self, i: int) -> Preset:
        """The base preset with cell ``i``'s values (validated as a file is)."""
        from stviz.presets import with_fields

        return with_fields(self.preset, dict(self.cell_changes(i)), source=f"sweep cell {i}")

    @functools.cached_property
    def best(self) -> BestCell | None:
        """The lowest mean over the chosen axes among eligible cells (first on ties), or None."""
        ok = self.eligible()
        if not ok.any():
            return None
        mean, worst = self._scores()
        i = int(np.argmin(np.where(ok, mean, np.inf)))
        t = self.table
        return BestCell(
            index=i,
            values=self.cell_values(i),
            changes=self.cell_changes(i),
            mean=float(mean[i]),
            worst=float(worst[i]),
            per_axis={
                a: {
                    "mean": float(t[f"{self.metric}_{a}_mean"][i]),
                    "worst": float(t[f"{self.metric}_{a}_worst"][i]),
                }
                for a in ("x", "y")
            },
            command=self.command(i),
        )

    # --- outputs ----------------------------------------------------------------
    def to_csv(self, path: str | Path) -> Path:
        """``sweep.csv``: a header row and one row per cell (the columns of :attr:`table`)."""
        path = Path(path)
        cols = self.table
        names = list(cols)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for i in range(self.cells):
                w.writerow([_csv_value(cols[n][i]) for n in names])
        return path

    def summary(self) -> dict[str, Any]:
        """The ``sweep.json`` object: best cell, grid, metric, seeds, timing."""
        best = self.best
        return _finite(
            {
                "preset": self.preset.name,
                "source": self.source,
                "set": None if self.base_overrides is None else list(self.base_overrides),
                "controller": self.controller,
                "axis": self.axis,
                "metric": self.metric,
                "metric_unit": METRIC_UNITS.get(self.metric, ""),
                "metrics_from_s": self.metrics_from,
                "seeds": self.seeds,
                "grid": {
                    name: {
                        "keys": list(self.keys[name]),
                        "values": [float(v) for v in vals],
                    }
                    for name, vals in self.grid.items()
                },
                "cells": self.cells,
                "vehicles": self.cells * len(self.seeds),
                "flights": self.flights,
                "diverged_cells": int((self.table["diverged"] > 0).sum()),
                "not_hurwitz_cells": int((~self.hurwitz).sum()),
                "best": None if best is None else dataclasses.asdict(best),
                "timing": self.timing,
                "warnings": self.warnings,
            }
        )

    def to_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.summary(), indent=2, allow_nan=False) + "\n")
        return path

    def heatmap(self, path: str | Path, dpi: int = 110) -> Path:
        """``heatmap.png``: mean and worst case side by side (2-D grid), or both as lines (1-D)."""
        from stviz.sweep.heatmap import sweep_heatmap

        return sweep_heatmap(self, path, dpi)


def _csv_value(v: Any) -> str:
    if isinstance(v, (np.integer, int)):
        return str(int(v))
    return repr(float(v))


def _finite(obj: Any) -> Any:
    """JSON-safe copy: NaN and inf become None."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _toml_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return _num(v) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_text(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as a --set value")  # pragma: no cover - presets hold no other types


def _sets_between(source: str, target: Preset) -> list[str] | None:
    """``--set`` items that turn preset ``source`` into ``target`` (name, description and controller
    aside), checked by loading them; None if there are none that do."""
    from stviz.presets import load_preset, preset_table

    try:
        base = load_preset(source)
    except UserError:
        return None
    sets: list[str] = []

    def walk(b: dict[str, Any], t: dict[str, Any], prefix: str) -> None:
        for k, v in t.items():
            if not prefix and k in ("name", "description", "controller"):
                continue
            if isinstance(v, dict):
                sub = b.get(k)
                walk(sub if isinstance(sub, dict) else {}, v, f"{prefix}{k}.")
            elif k not in b or b[k] != v or type(b[k]) is not type(v):
                sets.append(f"{prefix}{k}={_toml_text(v)}")

    walk(preset_table(base), preset_table(target), "")
    try:
        again = load_preset(source, sets or None)
    except UserError:
        return None
    fixed = dataclasses.replace(
        again,
        name=target.name,
        description=target.description,
        controller=target.controller,
    )
    return sets if fixed == target else None
