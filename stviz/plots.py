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
        yield folder / "diagnostics.png", diagnostics_figure(r)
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


def diagnostics_figure(r: RunResult) -> Any:
    """Sliding-mode diagnostics of one run: the phase portrait (s, s') per axis, and for
    super-twisting the integral w against the matched perturbation -kappa tau_d it estimates,
    with the measured reaching time and Moreno–Osorio's bound in the titles."""
    from stviz.diagnostics import REACH_BAND, estimator, phase_portrait, reaching_time

    tr, preset = r.sim.trace, r.sim.start
    st = r.controller == "super-twisting"
    fig = _figure_class()(figsize=(10, 7.6 if st else 4.0), dpi=100)
    axes = fig.subplots(2 if st else 1, 2, squeeze=False)
    color = COLORS.get(r.controller, "#1f77b4")
    for col, axis in enumerate(("x", "y")):
        ax = axes[0][col]
        s, ds = phase_portrait(tr[f"s_{axis}"], r.sim.period)
        ax.plot(s, ds, color=color, lw=0.6)
        ax.plot(s[:1], ds[:1], "o", color="k", ms=4, label="t = 0")
        ax.axvspan(-REACH_BAND, REACH_BAND, color="0.85", label=f"|s| ≤ {REACH_BAND:g} (reached)")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.axvline(0.0, color="k", lw=0.6)
        reach = reaching_time(tr["t"], tr[f"s_{axis}"])
        title = (
            f"phase portrait, {axis}: reached at {reach:.2f} s"
            if reach is not None
            else f"phase portrait, {axis}: never reached"
        )
        bound = ((r.diagnostics or {}).get(axis) or {}).get("reach_bound_s", {})
        if bound:
            texts = [f"{k} ℓ₂: {v:.3g} s" if v is not None else f"{k} ℓ₂: none" for k, v in bound.items()]
            title += "\nMoreno–Osorio bound " + ", ".join(texts)
        ax.set(xlabel=f"s_{axis} [m/s³]", ylabel=f"ṡ_{axis} [m/s⁴]", title=title)
        ax.set_xscale("symlog", linthresh=REACH_BAND)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
        if st:
            ax = axes[1][col]
            w, target = estimator(tr, preset, axis)
            ax.plot(tr["t"], target, "k--", lw=1.4, label="−κ τ_d (matched perturbation)")
            ax.plot(tr["t"], w, color=color, lw=1.0, label="w (super-twisting integral)")
            err = ((r.diagnostics or {}).get(axis) or {}).get("estimator_error")
            extra = f": error {100 * err:.1f} % RMS" if err is not None else ""
            ax.set(xlabel="t [s]", ylabel="m/s⁴", title=f"the integral as estimator, {axis}{extra}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle(f"{r.controller} on {preset.name}: sliding-mode diagnostics", fontsize=10)
    fig.tight_layout()
    return fig
