"""``stviz sweep``: arguments, the progress bar, the printed summary and the files."""

from __future__ import annotations

import argparse
import math
import sys
import typing
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz import plugins
from stviz.analysis import METRIC_NAMES
from stviz.control import REGISTRY
from stviz.sweep.cluster import connect
from stviz.sweep.common import AXES, MAX_SEEDS, METRIC_UNITS, ProgressBar, SweepError, _fmt, _num
from stviz.sweep.keys import parse_grid
from stviz.sweep.run import _dims, run_sweep

if typing.TYPE_CHECKING:
    from stviz.presets import Preset


# --- command line -------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``stviz sweep``."""
    parser.add_argument("--preset", default="paper-sim", metavar="NAME|FILE.toml",
                        help="built-in preset name or a TOML file (default: paper-sim)")  # fmt: skip
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=START:STOP:COUNT",
        help="a grid axis, numpy.linspace(START, STOP, COUNT); KEY is k1, k2, k3, g1, g2 or L "
        "(super_twisting.<axis>.KEY on --axis) or a dotted preset key (pd.x.kp, matched.amplitude); "
        "give it once or twice",
    )
    parser.add_argument("--axis", default="both", metavar="x|y|both",
                        help="axes the short keys set and the metric is averaged over (default: both)")  # fmt: skip
    parser.add_argument("--controller", default="super-twisting", metavar="NAME|NAMES|all",
                        help="controller flown: pd, pid, super-twisting, smc-sign or smc-tanh (default: super-twisting); "
                        "a comma list or all flies each on the same grid and seeds: the envelope of who wins where")  # fmt: skip
    parser.add_argument("--tuned", type=Path, default=None, metavar="DIR",
                        help="with several controllers: each flies the gains of DIR/NAME.toml where there is "
                        "one (what stviz tune --out wrote), on --preset's vehicle, path and disturbances")  # fmt: skip
    parser.add_argument("--seeds", default="1", metavar="K",
                        help="wind seeds per cell: the preset's seed, seed + 1, ... (default: 1)")  # fmt: skip
    parser.add_argument("--metric", default="rmse", metavar="NAME",
                        help=f"metric to minimise: {', '.join(METRIC_NAMES)} (default: rmse)")  # fmt: skip
    parser.add_argument("--metrics-from", default="20", metavar="SECONDS",
                        help="compute the metric from this time on (default: 20)")  # fmt: skip
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the base preset, as stviz run --set (repeatable)")  # fmt: skip
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write sweep.csv, heatmap.png and sweep.json here",
    )
    parser.add_argument("--dask", default=None, metavar="ADDRESS",
                        help="fly the chunks on this dask.distributed scheduler (e.g. tcp://127.0.0.1:8786)")  # fmt: skip
    plugins.add_argument(parser)


def _int_arg(text: str, name: str, lo: int, hi: int) -> int:
    try:
        v = int(str(text).strip())
    except ValueError:
        raise SweepError(f"{name}: expected a whole number from {lo} to {hi}, got {text!r}") from None
    if not lo <= v <= hi:
        raise SweepError(f"{name}: expected a whole number from {lo} to {hi}, got {v}")
    return v


def _float_arg(text: str, name: str) -> float:
    try:
        v = float(str(text).strip())
    except ValueError:
        raise SweepError(f"{name}: expected seconds, got {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise SweepError(f"{name}: must be a finite number >= 0, got {text!r}")
    return v


def main(args: argparse.Namespace) -> int:
    """``stviz sweep``: 0 with a best cell, 1 if every cell diverged (outputs still written)."""
    from stviz._jit import announce_compile
    from stviz.presets import load_preset

    seeds = _int_arg(args.seeds, "--seeds", 1, MAX_SEEDS)
    metrics_from = _float_arg(args.metrics_from, "--metrics-from")
    if args.axis not in AXES:
        raise SweepError(f"--axis: {args.axis!r} is not one of x, y, both")
    if args.metric not in METRIC_NAMES:
        raise SweepError(
            f"--metric: unknown metric {args.metric!r}; expected one of {', '.join(METRIC_NAMES)}"
        )
    names = [n.strip() for n in args.controller.split(",")] if args.controller != "all" else list(REGISTRY)
    for name in names:
        if name not in REGISTRY:
            raise SweepError(
                f"--controller: unknown controller {name!r}; expected all or one of {', '.join(REGISTRY)}"
            )
    if args.tuned is not None and len(names) < 2:
        raise SweepError(
            "--tuned: gives tuned gains to an envelope of several controllers (--controller a,b)"
        )
    grid: dict[str, NDArray[np.float64]] = {}
    for text in args.grid:
        key, values = parse_grid(text)
        if key in grid:
            raise SweepError(f"--grid {key}: given twice")
        grid[key] = values
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise SweepError(f"--out: {args.out} exists and is not a directory")
    preset = load_preset(args.preset, list(args.overrides))
    dims = _dims(preset, grid, args.axis)  # check the grid before connecting anywhere
    if len(names) > 1:
        return _envelope_main(args, preset, grid, names, seeds, metrics_from)

    client = connect(args.dask) if args.dask else None
    # run_sweep reports 0 once it has checked everything and starts flying: a typo got one line, not two
    bar = ProgressBar("sweep", "vehicle", on_start=announce_compile)

    try:
        result = run_sweep(
            preset, grid, seeds, args.controller, args.axis, args.metric, metrics_from,
            client=client, progress=bar, source=args.preset, base_overrides=list(args.overrides),
        )  # fmt: skip
    finally:
        bar.close()
        if client is not None:
            client.close()
    t = result.timing
    vehicles = result.cells * len(result.seeds)
    shared = (
        f" ({result.flights} flown: the winds of the seeds are identical)"
        if result.flights < vehicles
        else ""
    )
    print(
        f"sweep: {vehicles} vehicles{shared} in {t['fly_s']:.2f} s on {t['backend']}, "
        f"{t['vehicle_seconds_per_s'] or 0:.0f} vehicle-seconds/s",
        file=sys.stderr,
    )
    for w in result.warnings:
        print(f"stviz: warning: {w}", file=sys.stderr)

    k = len(result.seeds)
    shape = f"{' x '.join(map(str, result.shape))} = " if len(result.shape) > 1 else ""
    seeds_txt = f"seed {result.seeds[0]}" if k == 1 else f"seeds {result.seeds[0]}..{result.seeds[-1]}"
    print(
        f"sweep {result.preset.name}, {result.controller}: {shape}{result.cells} "
        f"cells x {k} {seeds_txt}, {result.metric} on {' and '.join(result.axes)} from t = {_num(metrics_from)} s"
    )
    for d in dims:
        vals = d.values
        span = _num(vals[0]) if vals.size == 1 else f"{_num(vals[0])} .. {_num(vals[-1])}, {vals.size} values"
        keys = "" if d.keys == (d.name,) else f" = {', '.join(d.keys)}"
        print(f"  {d.name}{keys}: {span}")
    diverged = int((result.table["diverged"] > 0).sum())
    not_hurwitz = int((~result.hurwitz).sum())
    print(f"  diverged on some seed: {diverged} of {result.cells} cells; not Hurwitz: {not_hurwitz}")
    best = result.best
    unit = METRIC_UNITS.get(result.metric, "")
    status = 0
    if best is None:
        print("no best cell: every cell diverged (or is not Hurwitz)")
        status = 1
    else:
        cell = ", ".join(f"{k} = {v:.6g}" for k, v in best.values.items())
        print(f"best cell (lowest mean {result.metric}, diverged cells excluded): {cell}")
        per = "; ".join(
            f"{a}: mean {_fmt(best.per_axis[a]['mean'])}, worst {_fmt(best.per_axis[a]['worst'])}"
            for a in ("x", "y")
        )
        print(f"  {result.metric} ({unit}): mean {_fmt(best.mean)}, worst {_fmt(best.worst)} ({per})")
        more = f" (the figures above are over {seeds_txt})" if len(result.seeds) > 1 else ""
        print(f"reproduce{more}:")
        print(f"  {best.command}")
    _write_outputs(args.out, result, "sweep", "heatmap")
    return status


def _write_outputs(out: Path | None, result: Any, stem: str, figure: str) -> None:
    """``STEM.csv``, ``STEM.json`` and ``FIGURE.png`` of a sweep or an envelope into ``out`` (if given)."""
    names = f"{stem}.csv, {figure}.png and {stem}.json"
    if out is None:
        print(f"add --out DIR to write {names}")
        return
    try:
        out.mkdir(parents=True, exist_ok=True)
        result.to_csv(out / f"{stem}.csv")
        result.to_json(out / f"{stem}.json")
        result.heatmap(out / f"{figure}.png")  # last: without matplotlib the numbers are kept
    except OSError as err:
        raise SweepError(f"--out: cannot write in {out}: {err.strerror or err}") from None
    print(f"wrote {out}/ ({stem}.csv, {figure}.png, {stem}.json)")


def _envelope_main(
    args: argparse.Namespace,
    preset: Preset,
    grid: dict[str, NDArray[np.float64]],
    names: list[str],
    seeds: int,
    metrics_from: float,
) -> int:
    """``stviz sweep`` with several controllers: the disturbance envelope (``stviz.sweep.envelope``)."""
    from stviz._jit import announce_compile
    from stviz.presets import load_preset
    from stviz.sweep.envelope import run_envelope

    if args.axis != "both":
        raise SweepError("--axis: an envelope scores both axes; leave --axis out")
    gains_from: dict[str, Preset] = {}
    if args.tuned is not None:
        if not args.tuned.is_dir():
            raise SweepError(f"--tuned: {args.tuned} is not a folder (give the --out DIR of stviz tune)")
        for name in names:
            f = args.tuned / f"{name}.toml"
            if f.is_file():
                gains_from[name] = load_preset(str(f))
        if not gains_from:
            raise SweepError(f"--tuned: {args.tuned} holds none of {', '.join(n + '.toml' for n in names)}")
    client = connect(args.dask) if args.dask else None
    bar = ProgressBar("sweep", "vehicle", on_start=announce_compile)

    try:
        env = run_envelope(
            preset, grid, names, seeds, args.metric, metrics_from, client, bar, gains_from,
            source=args.preset, base_overrides=list(args.overrides),
        )  # fmt: skip
    finally:
        bar.close()
        if client is not None:
            client.close()
    tuned = f"; tuned gains for {', '.join(gains_from)} from {args.tuned}" if gains_from else ""
    print(env.format())
    print(f"gains: {preset.name}'s{tuned}")
    _write_outputs(args.out, env, "envelope", "envelope")
    return 0
