"""Disturbance envelope: several controllers over one grid of disturbances, and who wins where.

Every controller flies the same grid (e.g. matched-torque amplitude x frequency,
or wind speed) under the same wind seeds, through :func:`stviz.sweep.run_sweep`:
same cells, same seeds, same metric and window. A cell where a controller
diverged on any seed is lost for it; the winner of a cell is the controller
with the lowest mean metric (over seeds and both axes) among those that did
not diverge there, or nobody if all did.

Pure core; the heat map needs matplotlib (the ``plot`` extra).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.presets import Preset, load_preset
from stviz.sweep.common import METRIC_UNITS, SweepError
from stviz.sweep.result import SweepResult
from stviz.sweep.run import run_sweep

NOBODY = -1


@dataclass
class EnvelopeResult:
    """The per-controller sweeps of :func:`run_envelope` and the winner of each cell."""

    controllers: list[str]
    sweeps: dict[str, SweepResult]

    @property
    def first(self) -> SweepResult:
        return self.sweeps[self.controllers[0]]

    @property
    def shape(self) -> tuple[int, ...]:
        return self.first.shape

    @property
    def grid(self) -> dict[str, NDArray[np.float64]]:
        return self.first.grid

    def mean(self, controller: str) -> NDArray[np.float64]:
        """The controller's mean metric per cell (over seeds and both axes), grid-shaped."""
        return self.sweeps[controller].mean

    def diverged(self, controller: str) -> NDArray[np.bool_]:
        """Cells where the controller diverged on at least one seed, grid-shaped."""
        return (self.sweeps[controller].table["diverged"] > 0).reshape(self.shape)

    def winner(self) -> NDArray[np.int64]:
        """Index into ``controllers`` of each cell's winner (NOBODY where every one diverged)."""
        scores = np.stack(
            [
                np.where(self.diverged(c) | ~np.isfinite(self.mean(c)), np.inf, self.mean(c))
                for c in self.controllers
            ]
        )
        win = np.argmin(scores, axis=0)
        return np.where(np.isfinite(scores.min(axis=0)), win, NOBODY).astype(np.int64)

    def wins(self) -> dict[str, int]:
        w = self.winner()
        out = {c: int((w == i).sum()) for i, c in enumerate(self.controllers)}
        out["nobody"] = int((w == NOBODY).sum())
        return out

    @property
    def table(self) -> dict[str, NDArray[Any]]:
        """One row per cell: the grid values, each controller's mean and diverged seeds, the winner."""
        first = self.first
        out: dict[str, NDArray[Any]] = {name: first.table[name] for name in first.grid}
        for c in self.controllers:
            t = self.sweeps[c].table
            out[f"{first.metric}_{c}"] = t[f"{first.metric}_mean"]
            out[f"diverged_{c}"] = t["diverged"]
        w = self.winner().ravel()
        out["winner"] = np.array([self.controllers[i] if i != NOBODY else "nobody" for i in w])
        return out

    def to_csv(self, path: str | Path) -> Path:
        path = Path(path)
        cols = self.table
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(cols))
            for i in range(len(cols["winner"])):
                w.writerow([_cell(cols[n][i]) for n in cols])
        return path

    def summary(self) -> dict[str, Any]:
        first = self.first
        per = {}
        for c in self.controllers:
            m = self.mean(c)
            ok = ~self.diverged(c) & np.isfinite(m)
            per[c] = {
                "diverged_cells": int(self.diverged(c).sum()),
                "median": float(np.median(m[ok])) if ok.any() else None,
                "worst_flown": float(m[ok].max()) if ok.any() else None,
            }
        return {
            "preset": first.preset.name,
            "controllers": self.controllers,
            "metric": first.metric,
            "metric_unit": METRIC_UNITS.get(first.metric, ""),
            "metrics_from_s": first.metrics_from,
            "seeds": first.seeds,
            "grid": {
                name: {"keys": list(first.keys[name]), "values": [float(v) for v in vals]}
                for name, vals in first.grid.items()
            },
            "cells": first.cells,
            "wins": self.wins(),
            "per_controller": per,
        }

    def to_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.summary(), indent=2, allow_nan=False) + "\n")
        return path

    def format(self) -> str:
        """The text ``stviz sweep`` prints for several controllers."""
        s = self.summary()
        unit = s["metric_unit"]
        lines = [
            f"envelope on {s['preset']}: {s['metric']} ({unit}) from t = {s['metrics_from_s']:g} s, mean over "
            f"{len(s['seeds'])} seed(s) and both axes, {s['cells']} cells of "
            + " x ".join(f"{n} ({', '.join(g['keys'])})" for n, g in s["grid"].items()),
            f"{'controller':<16}{'wins':>6}{'diverged':>10}{'median':>10}{'worst':>10}",
        ]
        lines.append("-" * len(lines[-1]))
        for c in self.controllers:
            p = s["per_controller"][c]

            def f(v: float | None) -> str:
                return "-" if v is None else f"{v:.4g}"

            lines.append(
                f"{c:<16}{s['wins'][c]:>6}{p['diverged_cells']:>10}{f(p['median']):>10}{f(p['worst_flown']):>10}"
            )
        if s["wins"]["nobody"]:
            lines.append(f"{'(every one diverged)':<16}{s['wins']['nobody']:>6}")
        lines.append("wins: cells where it has the lowest mean among those that did not diverge there")
        return "\n".join(lines)

    def heatmap(self, path: str | Path, dpi: int = 110) -> Path:
        """``envelope.png``: each controller's metric (one scale, x where it diverged) and the winner map."""
        from stviz.sweep.heatmap import envelope_heatmap

        return envelope_heatmap(self, path, dpi)


def _cell(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    return v.item() if hasattr(v, "item") else v


def run_envelope(
    preset: Preset | str,
    grid: Mapping[str, NDArray[np.float64] | Sequence[float]],
    controllers: Sequence[str],
    seeds: int | Sequence[int] = 1,
    metric: str = "rmse",
    metrics_from: float = 20.0,
    client: Any = None,
    progress: Callable[[int, int], None] | None = None,
    gains_from: Mapping[str, Preset] | None = None,
    **sweep_options: Any,
) -> EnvelopeResult:
    """Fly ``grid`` (one or two dimensions) for each of ``controllers`` on the same seeds; see the module docstring.

    ``gains_from``: controller -> a preset whose gains it flies instead of ``preset``'s (e.g.
    what ``stviz tune`` wrote); everything else (vehicle, path, disturbances, seeds) is ``preset``'s.
    """
    names = list(controllers)
    if len(names) < 2:
        raise SweepError("--controller: an envelope compares at least two controllers")
    if len(set(names)) != len(names):
        raise SweepError("--controller: a controller is named twice")
    base = load_preset(preset) if isinstance(preset, str) else preset
    flown = {name: base for name in names}
    for name, other in (gains_from or {}).items():
        if name not in flown:
            raise SweepError(f"--tuned: gains for {name}, which the envelope does not fly")
        flown[name] = base.with_gains(other.gains)
    sweeps: dict[str, SweepResult] = {}
    for i, name in enumerate(names):

        def one(done: int, total: int, i: int = i) -> None:
            if progress is not None:
                progress(i * total + done, total * len(names))

        sweeps[name] = run_sweep(
            flown[name], grid, seeds, name, "both", metric, metrics_from, client, one, **sweep_options
        )
    return EnvelopeResult(names, sweeps)


__all__ = ["EnvelopeResult", "run_envelope"]
