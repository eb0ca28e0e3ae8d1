"""PNG figures like the paper's Figures 3-10 (matplotlib, the optional ``plot`` extra).

Figures are made with matplotlib's object API (``matplotlib.figure.Figure``), never through
pyplot's global state, so ``stviz run --plot`` and a notebook's ``stviz.fly(...).plot()``
draw the same figures without switching anyone's backend.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from stviz.errors import MissingDependency
from stviz.results import RunResult

COLORS = {"pd": "#d62728", "super-twisting": "#1f77b4", "smc-sign": "#ff7f0e", "smc-tanh": "#2ca02c"}


def _figure_class() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingDependency(
            "--plot needs matplotlib: pip install 'stviz[plot]' (or pip install matplotlib)"
        ) from None
    return Figure


def figures(results: list[RunResult]) -> Iterator[tuple[Path, Any]]:
    """(relative file name, Figure): per controller and axis, tracking and error; with several, a comparison."""
    figure = _figure_class()
    for r in results:
        tr = r.sim.trace
        folder = Path(r.controller) if len(results) > 1 else Path()
        color = COLORS.get(r.controller, "#1f77b4")
        for axis in ("x", "y"):
            fig = figure(figsize=(7, 3.6), dpi=110)
            ax = fig.subplots()
            ax.plot(tr["t"], tr[f"{axis}_ref"], "k--", lw=1.4, label=f"reference {axis}_d(t)")
            ax.plot(tr["t"], tr[axis], color=color, lw=1.4, label=f"{axis}(t), {r.controller}")
            ax.set(
                xlabel="t [s]", ylabel=f"{axis} [m]", title=f"{r.controller}: trajectory tracking on {axis}"
            )
            ax.grid(alpha=0.3)
            ax.legend(loc="lower right")
            fig.tight_layout()
            yield folder / f"tracking_{axis}.png", fig

            fig = figure(figsize=(7, 3.0), dpi=110)
            ax = fig.subplots()
            ax.plot(tr["t"], tr[axis] - tr[f"{axis}_ref"], color=color, lw=1.2)
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set(xlabel="t [s]", ylabel=f"e_{axis} [m]", title=f"{r.controller}: tracking error on {axis}")
            ax.grid(alpha=0.3)
            fig.tight_layout()
            yield folder / f"error_{axis}.png", fig
    if len(results) > 1:
        fig = figure(figsize=(8, 6), dpi=110)
        axes = fig.subplots(2, 1, sharex=True)
        for ax, axis in zip(axes, ("x", "y"), strict=False):
            for r in results:
                tr = r.sim.trace
                ax.plot(
                    tr["t"],
                    tr[axis] - tr[f"{axis}_ref"],
                    lw=1.1,
                    label=r.controller,
                    color=COLORS.get(r.controller),
                )
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set(ylabel=f"e_{axis} [m]")
            ax.grid(alpha=0.3)
        axes[0].legend(ncol=len(results), fontsize=8)
        axes[0].set_title("tracking error, all controllers, same disturbance")
        axes[1].set_xlabel("t [s]")
        fig.tight_layout()
        yield Path("compare_errors.png"), fig


def write_figures(results: list[RunResult], out: Path) -> list[Path]:
    """The :func:`figures` as PNG files under ``out``; the paths written."""
    written = []
    for rel, fig in figures(results):
        path = out / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        written.append(path)
    return written


def write_accuracy_figure(curves: list[Any], preset: str, metrics_from: float, path: Path) -> Path:
    """Log-log late RMS of s against the control period T, each controller's fit, and slopes 1 and 2.

    ``curves``: ``stviz.accuracy.Curve`` list; filled markers without the reference's kick at t_f,
    hollow ones with it. The reference slopes pass through the first controller's point at the
    longest period, so a measured slope reads against them at a glance.
    """
    fig = _figure_class()(figsize=(6.4, 4.4), dpi=110)
    ax = fig.subplots()
    anchor = None
    for c in curves:
        ok = np.isfinite(c.s_rms)
        color = COLORS.get(c.controller)
        label = f"{c.controller}: slope {c.slope:.2f}" if c.slope is not None else f"{c.controller}: no fit"
        ax.loglog(c.periods[ok] * 1e3, c.s_rms[ok], "o", color=color, label=label)
        kick = np.isfinite(c.s_rms_with_kick)
        ax.loglog(c.periods[kick] * 1e3, c.s_rms_with_kick[kick], "o", mfc="none", color=color, alpha=0.6,
                  label=f"{c.controller}, t_f kick left in" + (f": slope {c.slope_with_kick:.2f}" if c.slope_with_kick is not None else ""))  # fmt: skip
        if c.slope is not None:
            tt = np.geomspace(c.periods.min(), c.periods.max(), 20)
            ax.loglog(tt * 1e3, np.exp(c.intercept) * tt**c.slope, "-", color=color, lw=1.2)
        if anchor is None and np.any(ok):
            i = int(np.argmax(np.where(ok, c.periods, -np.inf)))
            anchor = (c.periods[i], c.s_rms[i])
    if anchor is not None:
        tt = np.geomspace(min(c.periods.min() for c in curves), anchor[0], 20)
        for order, dash in ((1, ":"), (2, "--")):
            ax.loglog(tt * 1e3, anchor[1] * (tt / anchor[0]) ** order, dash, color="0.5", lw=1,
                      label=f"O(T{'²' if order == 2 else ''})")  # fmt: skip
    ax.set(
        xlabel="control period T [ms]",
        ylabel=f"RMS of s, t ≥ {metrics_from:g} s [m/s³]",
        title=f"sampling accuracy on {preset} (Levant: O(T²) vs O(T))",
    )
    from matplotlib.ticker import FormatStrFormatter

    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    return path
