"""``stviz tune``: the command line of ``stviz.sweep.tune`` (arguments, progress bar, files)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from stviz import plugins
from stviz.errors import UserError
from stviz.sweep.common import ProgressBar


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="paper-sim", metavar="NAME|FILE.toml",
                   help="built-in preset name or a TOML file (default: paper-sim)")  # fmt: skip
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a preset field before tuning, as stviz run --set")  # fmt: skip
    p.add_argument("--controller", default="all", metavar="NAMES|all",
                   help="the controllers to tune, a comma list or all (default: all)")  # fmt: skip
    p.add_argument("--budget", default="120", metavar="N",
                   help="flights per controller, the same for every one (default: 120)")  # fmt: skip
    p.add_argument("--seeds", default="1", metavar="K", help="wind seeds each candidate flies (default: 1)")
    p.add_argument(
        "--seed", default="0", metavar="S", help="seed of the search: same seed, same gains (default: 0)"
    )
    p.add_argument(
        "--metric", default="rmse", help="cost: this metric, mean over seeds and axes (default: rmse)"
    )
    p.add_argument("--metrics-from", default="20", metavar="SECONDS",
                   help="the cost's window starts here (default: 20)")  # fmt: skip
    p.add_argument("--max-chatter", default=None, metavar="X",
                   help="limit: chattering (N m/s) on every seed and axis")  # fmt: skip
    p.add_argument(
        "--max-tilt-deg", default=None, metavar="D", help="limit: tilt (deg) on every seed and axis"
    )
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write DIR/NAME.toml per controller and DIR/tune.json")  # fmt: skip
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="fly the generations on this Dask scheduler (pip install '.[dask]')")  # fmt: skip
    plugins.add_argument(p)


class _Usage(UserError):
    """A bad ``stviz tune`` argument: one line, exit status 2."""


def _int(text: str, flag: str, lo: int, hi: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise _Usage(f"{flag}: expected a whole number, got {text!r}") from None
    if not lo <= v <= hi:
        raise _Usage(f"{flag}: must be between {lo} and {hi}, got {v}")
    return v


def _positive(text: str | None, flag: str) -> float | None:
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        raise _Usage(f"{flag}: expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise _Usage(f"{flag}: must be a finite number > 0, got {text!r}")
    return v


class _Bar:
    """One progress bar per controller (``ProgressBar`` on a terminal's stderr; silent otherwise)."""

    def __init__(self) -> None:
        self.bars: dict[str, ProgressBar] = {}

    def __call__(self, name: str, done: int, total: int) -> None:
        if name not in self.bars:
            self.bars[name] = ProgressBar(f"tune {name}", "flight")
        self.bars[name](done, total)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def main(args: argparse.Namespace) -> int:
    from stviz.cli import _announce_compile, _controller_list, check_out_dir
    from stviz.presets import load_preset, to_toml
    from stviz.results import write_json
    from stviz.sweep.tune import Limits, format_report, tune

    preset = load_preset(args.preset, args.overrides)
    names = _controller_list(args.controller, preset.controller)
    budget = _int(args.budget, "--budget", 10, 10_000_000)
    n_seeds = _int(args.seeds, "--seeds", 1, 1000)
    seed = _int(args.seed, "--seed", 0, 2**32 - 1)
    try:
        metrics_from = float(args.metrics_from)
    except ValueError:
        raise _Usage(f"--metrics-from: expected seconds, got {args.metrics_from!r}") from None
    limits = Limits(
        _positive(args.max_chatter, "--max-chatter"), _positive(args.max_tilt_deg, "--max-tilt-deg")
    )
    if args.out is not None:
        check_out_dir(args.out)
    client = None
    if args.dask is not None:
        from stviz.sweep.cluster import connect

        client = connect(args.dask)
    _announce_compile()
    bar = _Bar()
    try:
        report = tune(preset, names, budget, n_seeds, seed, args.metric, metrics_from, limits, client, bar)
    finally:
        bar.close()
        if client is not None:
            client.close()
    print(format_report(report))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        for name, r in report.results.items():
            header = (
                f"stviz tune: {name} on {preset.name}, {report.metric} from t = {report.metrics_from:g} s over "
                f"{n_seeds} seed(s), budget {budget}, search seed {seed}\n"
                f"cost {r.before.cost:.6g} -> {r.after.cost:.6g}; limits {'met' if r.after.feasible else 'NOT met'}\n"
                f"fly it: stviz run --preset {args.out / (name + '.toml')} --controller {name} "
                f"--metrics-from {report.metrics_from:g}"
            )
            (args.out / f"{name}.toml").write_text(to_toml(r.preset, header))
        write_json(report.as_dict(), args.out / "tune.json")
        print(f"wrote {args.out}/ ({', '.join(n + '.toml' for n in report.results)}, tune.json)")
    return 0


__all__ = ["add_arguments", "main"]
