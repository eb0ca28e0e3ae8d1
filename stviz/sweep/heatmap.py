"""The figures of a sweep (``heatmap.png``) and of a disturbance envelope (``envelope.png``), with matplotlib."""

from __future__ import annotations

import typing
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.errors import MissingDependency
from stviz.sweep.common import MAX_HATCHED, METRIC_UNITS, _num

if typing.TYPE_CHECKING:
    from stviz.sweep.envelope import EnvelopeResult
    from stviz.sweep.result import SweepResult


#: colours of the controllers in the winner map, by registry name: the dashboard's (stviz.app.scene.COLORS)
COLOURS = {
    "pd": "#d62728",
    "super-twisting": "#1f77b4",
    "smc-sign": "#ff7f0e",
    "smc-tanh": "#2ca02c",
    "pid": "#9467bd",
}


def _axis_label(name: str, keys: tuple[str, ...]) -> str:
    return name if keys == (name,) else f"{name} ({', '.join(keys)})"


def _edges(c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cell edges around centres ``c`` (a single centre gets a unit-ish cell)."""
    c = np.asarray(c, dtype=float)
    if c.size == 1:
        h = max(abs(c[0]) * 0.05, 0.5)
        return np.array([c[0] - h, c[0] + h])
    mid = (c[1:] + c[:-1]) / 2.0
    return np.concatenate(([c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]))


def sweep_heatmap(result: SweepResult, path: str | Path, dpi: int = 110) -> Path:
    """``heatmap.png``: mean and worst case side by side (2-D grid), or both as lines (1-D)."""
    try:
        import matplotlib
        from matplotlib.colors import LogNorm, Normalize
        from matplotlib.figure import Figure
        from matplotlib.patches import Rectangle
    except ImportError:
        raise MissingDependency(
            "the sweep heat map needs matplotlib: pip install 'stviz[plot]' (or pip install matplotlib)"
        ) from None
    path = Path(path)
    names = list(result.grid)
    unit = METRIC_UNITS.get(result.metric, "")
    label = f"{result.metric} [{unit}]" if unit else result.metric
    axes_txt = " and ".join(result.axes)
    k = len(result.seeds)
    bad = result.table["diverged"] > 0
    mean = np.where(bad, np.nan, result.table[f"{result.metric}_mean"])
    worst = np.where(bad, np.nan, result.table[f"{result.metric}_worst"])
    best = result.best
    title = f"{result.preset.name}, {result.controller}: {result.metric} on {axes_txt} from t = {_num(result.metrics_from)} s"
    if len(names) == 1:
        fig = Figure(figsize=(7.5, 4.2), dpi=dpi)
        ax = fig.add_subplot()
        x = result.grid[names[0]]
        ax.plot(x, mean, "o-", ms=3, lw=1.4, label=f"mean over {k} seed{'s' * (k > 1)}")
        ax.plot(x, worst, "s--", ms=3, lw=1.2, label="worst case (max over seeds)")
        if bad.any():
            ax.plot(x[bad], np.zeros(int(bad.sum())), "x", color="#d62728", ms=7,
                    transform=ax.get_xaxis_transform(), clip_on=False, label="diverged")  # fmt: skip
        if (~result.hurwitz).any():
            nh = ~result.hurwitz & ~bad
            ax.plot(
                x[nh],
                mean[nh],
                "o",
                mfc="none",
                mec="#7f7f7f",
                ms=9,
                label="not Hurwitz (never best)",
            )
        if best is not None:
            ax.plot(
                [x[best.index]],
                [best.mean],
                "*",
                color="#d62728",
                ms=14,
                label="best",
            )
        ax.set(
            xlabel=_axis_label(names[0], result.keys[names[0]]),
            ylabel=label,
            title=title,
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    else:
        fig = Figure(figsize=(12.0, 4.8), dpi=dpi, layout="constrained")
        xs, ys = result.grid[names[0]], result.grid[names[1]]
        finite = np.concatenate([mean[np.isfinite(mean)], worst[np.isfinite(worst)]])
        if finite.size and finite.min() > 0 and finite.max() / finite.min() > 50:
            norm: Any = LogNorm(finite.min(), finite.max())
        elif finite.size:
            norm = Normalize(
                finite.min(),
                finite.max() if finite.max() > finite.min() else finite.min() + 1e-12,
            )
        else:
            norm = Normalize(0.0, 1.0)
        axs = fig.subplots(1, 2, sharey=True)
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="#d9d9d9")
        panels = (
            (mean, f"mean over {k} seed{'s' * (k > 1)}"),
            (worst, "worst case (max over seeds)"),
        )
        for ax, (z, sub) in zip(axs, panels, strict=True):
            grid = np.ma.masked_invalid(z.reshape(result.shape).T)  # rows = second grid
            mesh = ax.pcolormesh(_edges(xs), _edges(ys), grid, norm=norm, cmap=cmap, shading="flat")
            if result.cells <= 64:  # small grids: the numbers too
                for i0, x in enumerate(xs):
                    for i1, y in enumerate(ys):
                        if not np.ma.is_masked(grid[i1, i0]):
                            v = float(grid[i1, i0])
                            light = norm(v) < 0.6
                            ax.text(x, y, f"{v:.3g}", ha="center", va="center", fontsize=7,
                                    color="white" if light else "black")  # fmt: skip
            ex, ey = _edges(xs), _edges(ys)
            not_h = np.argwhere(~result.hurwitz.reshape(result.shape))
            for i0, i1 in not_h[:MAX_HATCHED]:  # hatched: flown, but stviz run would refuse them
                ax.add_patch(Rectangle((ex[i0], ey[i1]), ex[i0 + 1] - ex[i0], ey[i1 + 1] - ey[i1],
                                       fill=False, hatch="//", ec="white", lw=0.0, alpha=0.6))  # fmt: skip
            if best is not None:
                i0, i1 = np.unravel_index(best.index, result.shape)
                ax.add_patch(Rectangle((ex[i0], ey[i1]), ex[i0 + 1] - ex[i0], ey[i1 + 1] - ey[i1],
                                       fill=False, ec="#d62728", lw=2.2, label="best"))  # fmt: skip
                if result.cells > 64:
                    ax.plot([xs[i0]], [ys[i1]], "*", color="#d62728", mec="white", ms=12)
            ax.set(xlabel=_axis_label(names[0], result.keys[names[0]]), title=sub)
        axs[0].set_ylabel(_axis_label(names[1], result.keys[names[1]]))
        fig.colorbar(mesh, ax=list(axs), label=label)
        note = "; red: best cell" + ("; grey: diverged on a seed" if bad.any() else "")
        note += "; hatched: not Hurwitz" if (~result.hurwitz).any() else ""
        fig.suptitle(title + note, fontsize=10)
    fig.savefig(path, format="png")
    return path


def envelope_heatmap(env: EnvelopeResult, path: str | Path, dpi: int = 110) -> Path:
    """``envelope.png``: each controller's metric (shared log scale, diverged cells marked ×) and the winner map."""
    try:
        import matplotlib
        from matplotlib.colors import ListedColormap, LogNorm, Normalize
        from matplotlib.figure import Figure
        from matplotlib.patches import Patch
    except ImportError:
        raise MissingDependency(
            "the envelope heat map needs matplotlib: pip install 'stviz[plot]' (or pip install matplotlib)"
        ) from None
    path = Path(path)
    first = env.first
    names = list(env.grid)
    xs = env.grid[names[0]]
    ys = env.grid[names[1]] if len(names) > 1 else np.array([0.0])
    shape2 = (xs.size, ys.size)
    n = len(env.controllers)
    fig = Figure(figsize=(3.3 * (n + 1) + 1.0, 3.8), dpi=dpi, layout="constrained")
    axs = fig.subplots(1, n + 1, sharey=True)
    vals = np.concatenate(
        [env.mean(c)[~env.diverged(c) & np.isfinite(env.mean(c))].ravel() for c in env.controllers]
    )
    vals = vals[vals > 0]
    if vals.size and vals.max() / vals.min() > 20:
        norm: Any = LogNorm(vals.min(), vals.max())
    elif vals.size:
        norm = Normalize(vals.min(), max(vals.max(), vals.min() + 1e-12))
    else:
        norm = Normalize(0.0, 1.0)
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="#d9d9d9")
    ex, ey = _edges(xs), _edges(ys) if len(names) > 1 else np.array([-0.5, 0.5])
    unit = METRIC_UNITS.get(first.metric, "")
    mesh = None
    for ax, c in zip(axs, env.controllers, strict=False):
        z = np.where(env.diverged(c), np.nan, env.mean(c)).reshape(shape2).T
        mesh = ax.pcolormesh(ex, ey, np.ma.masked_invalid(z), norm=norm, cmap=cmap, shading="flat")
        div = env.diverged(c).reshape(shape2)
        for i0, i1 in np.argwhere(div):
            ax.text(xs[i0], ys[i1], "×", ha="center", va="center", color="#d62728", fontsize=10)
        ax.set(title=c, xlabel=_axis_label(names[0], first.keys[names[0]]))
    win = env.winner().reshape(shape2).T
    colours = ["#ffffff"] + [COLOURS.get(c, "#7f7f7f") for c in env.controllers]
    axs[-1].pcolormesh(ex, ey, win + 1, cmap=ListedColormap(colours), vmin=-0.5, vmax=n + 0.5, shading="flat")
    axs[-1].set(title="winner", xlabel=_axis_label(names[0], first.keys[names[0]]))
    handles = [Patch(color=COLOURS.get(c, "#7f7f7f"), label=c) for c in env.controllers]
    handles.append(Patch(facecolor="#ffffff", edgecolor="#999999", label="every one diverged"))
    axs[-1].legend(handles=handles, fontsize=7, loc="upper left", framealpha=0.85)
    if len(names) > 1:
        axs[0].set_ylabel(_axis_label(names[1], first.keys[names[1]]))
    else:
        axs[0].set_yticks([])
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axs[:-1]), label=f"{first.metric} [{unit}]" if unit else first.metric)
    fig.suptitle(
        f"{first.preset.name}: {first.metric} from t = {first.metrics_from:g} s, mean over "
        f"{len(first.seeds)} seed(s); grey ×: diverged on a seed",
        fontsize=10,
    )
    fig.savefig(path, format="png")
    return path
