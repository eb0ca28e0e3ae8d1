"""PNG figures like the paper's Figures 3-10 (matplotlib, the optional ``plot`` extra)."""

from __future__ import annotations

from pathlib import Path

from stviz.errors import MissingDependency
from stviz.results import RunResult

COLORS = {"pd": "#d62728", "super-twisting": "#1f77b4", "smc-sign": "#ff7f0e", "smc-tanh": "#2ca02c"}


def _pyplot():  # type: ignore[no-untyped-def]
    try:
        import matplotlib
    except ImportError:
        raise MissingDependency(
            "--plot needs matplotlib: pip install 'stviz[plot]' (or pip install matplotlib)"
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_figures(results: list[RunResult], out: Path) -> list[Path]:
    """Per controller and axis: tracking (position vs reference) and error figures; plus a comparison."""
    plt = _pyplot()
    written = []
    for r in results:
        tr = r.sim.trace
        folder = out / r.controller if len(results) > 1 else out
        folder.mkdir(parents=True, exist_ok=True)
        color = COLORS.get(r.controller, "#1f77b4")
        for axis in ("x", "y"):
            fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
            ax.plot(tr["t"], tr[f"{axis}_ref"], "k--", lw=1.4, label=f"reference {axis}_d(t)")
            ax.plot(tr["t"], tr[axis], color=color, lw=1.4, label=f"{axis}(t), {r.controller}")
            ax.set(
                xlabel="t [s]", ylabel=f"{axis} [m]", title=f"{r.controller}: trajectory tracking on {axis}"
            )
            ax.grid(alpha=0.3)
            ax.legend(loc="lower right")
            fig.tight_layout()
            path = folder / f"tracking_{axis}.png"
            fig.savefig(path)
            plt.close(fig)
            written.append(path)

            fig, ax = plt.subplots(figsize=(7, 3.0), dpi=110)
            ax.plot(tr["t"], tr[axis] - tr[f"{axis}_ref"], color=color, lw=1.2)
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set(xlabel="t [s]", ylabel=f"e_{axis} [m]", title=f"{r.controller}: tracking error on {axis}")
            ax.grid(alpha=0.3)
            fig.tight_layout()
            path = folder / f"error_{axis}.png"
            fig.savefig(path)
            plt.close(fig)
            written.append(path)
    if len(results) > 1:
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), dpi=110, sharex=True)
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
        path = out / "compare_errors.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written
