"""The Python API for notebooks: ``stviz.fly`` and ``stviz.compare``.

The same core as ``stviz run``: a preset (a built-in name, a TOML path or a
``Preset``), ``set`` as ``--set`` takes it (dotted key -> value, validated like a
file), the same metrics from ``metrics_from`` s and the same ``summary.json``
objects. Plug-in controllers come from ``controller_file`` (one path or several)
or from installed packages (the ``stviz.controllers`` entry points).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz import plugins
from stviz.errors import MissingDependency, UserError
from stviz.presets import Preset, PresetError, load_preset, with_fields
from stviz.results import RunResult, controller_names, format_table, run_many
from stviz.sim import TRACE_COLUMNS, TRACE_UNITS


class Trace(Mapping[str, NDArray[np.float64]]):
    """A flight's trace: one row per control step, columns by name (``stviz.sim.TRACE_COLUMNS``,
    units in ``units``), each a numpy array."""

    def __init__(self, data: NDArray[np.float64]) -> None:
        self.data = data  #: (n, len(TRACE_COLUMNS)), what trace.csv holds
        self.units = dict(TRACE_UNITS)

    def __getitem__(self, column: str) -> NDArray[np.float64]:
        try:
            return self.data[:, TRACE_COLUMNS.index(column)]
        except ValueError:
            raise KeyError(f"no trace column {column!r}; columns are {', '.join(TRACE_COLUMNS)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(TRACE_COLUMNS)

    def __len__(self) -> int:
        return len(TRACE_COLUMNS)

    def __repr__(self) -> str:
        return f"<stviz Trace: {self.data.shape[0]} rows x {len(TRACE_COLUMNS)} columns ({', '.join(TRACE_COLUMNS[:6])}, ...)>"


class Flight:
    """One controller flown on one preset (what ``stviz.fly`` returns)."""

    def __init__(self, result: RunResult) -> None:
        self.result = result
        self.controller = result.controller
        self.trace = Trace(result.sim.trace.data.copy())

    @property
    def metrics(self) -> dict[str, dict[str, float | None]]:
        """Per axis (x, y): rmse, iae, ise, max_abs, final_abs, settling_time, effort, chattering, max_angle_deg."""
        return {axis: m.as_dict() for axis, m in self.result.metrics.items()}

    @property
    def diverged(self) -> bool:
        return self.result.sim.divergence is not None

    def summary(self) -> dict[str, Any]:
        """The dict ``stviz run --out DIR`` writes as DIR/summary.json for this run."""
        return self.result.summary()

    def to_pandas(self) -> Any:
        """The trace as a pandas DataFrame (needs pandas)."""
        return _data_frame(self.trace.data)

    def plot(self, out: str | Path | None = None) -> list[Any]:
        """The figures of ``stviz run --plot`` (matplotlib Figures); with ``out``, also written there as PNG."""
        return _plot([self.result], out)

    def __repr__(self) -> str:
        sim = self.result.sim
        if sim.divergence is not None:
            return f"<stviz Flight {self.controller} on {sim.preset.name}: {sim.divergence.describe()}>"
        m = self.metrics
        return (
            f"<stviz Flight {self.controller} on {sim.preset.name}: finished, "
            f"rmse x {m['x']['rmse']:.4g} m, y {m['y']['rmse']:.4g} m>"
        )


class Comparison(Mapping[str, Flight]):
    """Several controllers flown on one preset and one disturbance realisation (``stviz.compare``)."""

    def __init__(self, results: list[RunResult], metrics_from: float) -> None:
        self.results = results
        self.metrics_from = metrics_from
        self.flights = {r.controller: Flight(r) for r in results}

    def __getitem__(self, name: str) -> Flight:
        return self.flights[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.flights)

    def __len__(self) -> int:
        return len(self.flights)

    @property
    def metrics(self) -> dict[str, dict[str, dict[str, float | None]]]:
        """controller -> axis -> metric."""
        return {name: f.metrics for name, f in self.flights.items()}

    def summary(self) -> dict[str, Any]:
        """The dict ``stviz run --controller A,B --out DIR`` writes as DIR/summary.json."""
        return {"runs": {r.controller: r.summary() for r in self.results}}

    def table(self) -> str:
        """The table ``stviz run`` prints."""
        return format_table(self.results, self.metrics_from)

    def to_pandas(self) -> Any:
        """Every trace in one DataFrame, with a ``controller`` column (needs pandas)."""
        frames = []
        for name, f in self.flights.items():
            df = _data_frame(f.trace.data)
            df.insert(0, "controller", name)
            frames.append(df)
        import pandas as pd

        return pd.concat(frames, ignore_index=True)

    def plot(self, out: str | Path | None = None) -> list[Any]:
        """The figures of ``stviz run --plot`` for every controller and the comparison of their errors."""
        return _plot(self.results, out)


def fly(
    preset: str | Path | Preset = "paper-sim",
    controller: str | None = None,
    set: Mapping[str, Any] | None = None,
    metrics_from: float = 0.0,
    controller_file: str | Path | Sequence[str | Path] | None = None,
) -> Flight:
    """Fly ``controller`` (default: the preset's own) on ``preset`` with fields ``set``; see the module docstring."""
    p = _preset(preset, set, controller_file)
    name = controller if controller is not None else p.controller
    return Flight(_run(p, [name], metrics_from)[0])


def compare(
    preset: str | Path | Preset = "paper-sim",
    controllers: str | Sequence[str] = ("pd", "pid", "super-twisting"),
    set: Mapping[str, Any] | None = None,
    metrics_from: float = 0.0,
    controller_file: str | Path | Sequence[str | Path] | None = None,
) -> Comparison:
    """Fly several ``controllers`` (a sequence, a comma list or ``"all"``) on one disturbance realisation."""
    p = _preset(preset, set, controller_file)
    if isinstance(controllers, str):
        names = controller_names(controllers) if controllers == "all" else controllers.split(",")
    else:
        names = list(controllers)
    return Comparison(_run(p, names, metrics_from), float(metrics_from))


def _preset(preset: str | Path | Preset, changes: Mapping[str, Any] | None, files: Any) -> Preset:
    if files is not None:
        plugins.load_files([files] if isinstance(files, str | Path) else list(files))
    else:
        plugins.load_entry_points()
    p = preset if isinstance(preset, Preset) else load_preset(str(preset))
    if changes:
        p = with_fields(p, dict(changes), source="stviz.fly(set=...)")
    return p


def _run(preset: Preset, names: Sequence[str], metrics_from: float) -> list[RunResult]:
    if not names:
        raise UserError("controllers: name at least one controller")
    try:
        controller_names(",".join(names))
    except ValueError as err:
        raise UserError(str(err).replace("--controller: ", "controller: ")) from None
    if not 0.0 <= float(metrics_from) < preset.sim.duration:
        raise PresetError(
            f"metrics_from: must be >= 0 and before the end of the run ({preset.sim.duration:g} s), got {metrics_from!r}"
        )
    return run_many(preset, list(names), float(metrics_from))


def _data_frame(data: NDArray[np.float64]) -> Any:
    try:
        import pandas as pd
    except ImportError:
        raise MissingDependency("to_pandas() needs pandas: pip install pandas") from None
    return pd.DataFrame(data, columns=list(TRACE_COLUMNS))


def _plot(results: list[RunResult], out: str | Path | None) -> list[Any]:
    from stviz.plots import figures, write_figures

    if out is not None:
        write_figures(results, Path(out))
    return [fig for _, fig in figures(results)]


__all__ = ["Comparison", "Flight", "Trace", "compare", "fly"]
