"""Command line: ``stviz presets``, ``stviz run`` (and the commands of later issues).

Exit status: 0 ok, 1 a run diverged (its outputs are still written), 2 bad input,
130 interrupted, 141 stdout closed early (``| head``). Every user error is one line on
stderr, never a traceback, and is found before anything flies.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stviz import __version__
from stviz.errors import UserError

# Each command imports what it needs when it runs (the compiled laws pull numba, ~0.5 s): `stviz
# presets`, `stviz lessons` and a mistyped argument stay quick.

EXIT_OK, EXIT_DIVERGED, EXIT_USAGE = 0, 1, 2


class UsageError(UserError):
    """Bad command-line input: printed as one line, exit status 2."""


def _nonneg_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or, given ``command``, of that one: the others are still listed
    (and ``stviz --help`` unchanged), without the options whose modules take long to import."""
    p = _Parser(prog="stviz", description="Super-twisting quadrotor trajectory-tracking laboratory.")
    p.add_argument("--version", action="version", version=f"stviz {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, text, add_options in _SUBCOMMANDS:
        parser = sub.add_parser(name, help=text)
        if add_options is not None and command in (None, name):
            add_options(parser)
    return p


def _command_in(argv: Sequence[str]) -> str:
    """The command ``argv`` names: its first word that is not an option (stviz's own are flags)."""
    return next((a for a in argv if not a.startswith("-")), "")


def _plugin_option(parser: argparse.ArgumentParser) -> None:
    from stviz import plugins

    plugins.add_argument(parser)


def _run_options(run: argparse.ArgumentParser) -> None:
    run.add_argument(
        "--preset",
        default="paper-sim",
        metavar="NAME|FILE.toml",
        help="built-in preset name or a TOML file (default: paper-sim)",
    )
    run.add_argument(
        "--controller",
        default=None,
        metavar="NAME|all",
        help="pd, super-twisting, smc-sign, smc-tanh, a comma list, or all "
        "(default: the preset's own, super-twisting unless it says otherwise)",
    )
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a preset field, e.g. --set vehicle.mass=1.2 (repeatable)",
    )
    run.add_argument(
        "--metrics-from",
        type=_nonneg_seconds,
        default=0.0,
        metavar="SECONDS",
        help="compute metrics from this time on (default: 0)",
    )
    run.add_argument("--out", type=Path, metavar="DIR", help="write trace.csv and summary.json here")
    run.add_argument("--plot", action="store_true", help="also write PNG figures (needs matplotlib)")
    run.add_argument("--realtime", action="store_true", help="fly at wall-clock speed (with --mavlink-out)")
    run.add_argument("--mavlink-out", default=None, metavar="URL",
                     help="publish the run as a MAVLink 2 vehicle, e.g. udpout:127.0.0.1:14550")  # fmt: skip
    _plugin_option(run)


def _serve_options(serve: argparse.ArgumentParser) -> None:
    _plugin_option(serve)
    serve.add_argument(
        "--preset",
        default="paper-sim",
        metavar="NAME|FILE.toml",
        help="preset to start with (default: paper-sim)",
    )
    serve.add_argument(
        "--controller", default=None, metavar="NAME", help="controller to fly first (default: the preset's)"
    )
    serve.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1, this machine only)"
    )
    serve.add_argument("--port", type=_port, default=8080, help="port (default: 8080)")
    serve.add_argument("--lesson", default=None, metavar="NAME|FILE.toml",
                       help="step through a lesson (stviz lessons lists them); its first step's preset")  # fmt: skip
    serve.add_argument("--present", action="store_true",
                       help="big-screen layout: the plots in a wide panel beside the scene")  # fmt: skip
    serve.add_argument("--classroom", action="store_true",
                       help="only the teacher's URL (printed with a secret token) steers; the class URL watches")  # fmt: skip
    serve.add_argument("--mavlink", nargs="?", const="udpin:127.0.0.1:14550", default=None, metavar="URL",
                       help="mirror a live vehicle, read-only: udpin:HOST:PORT (default udpin:127.0.0.1:14550), "
                       "udpout:, tcp:, or a serial device such as /dev/ttyACM0")  # fmt: skip
    serve.add_argument(
        "--baud", type=int, default=None, help="serial baud rate (default 57600; USB ignores it)"
    )
    serve.add_argument("--record", type=Path, default=None, metavar="FILE.tlog",
                       help="keep the mirrored MAVLink stream as a tlog")  # fmt: skip
    serve.add_argument("--record-csv", type=Path, default=None, metavar="FILE",
                       help="keep the mirrored vehicle's ENU pose history as CSV")  # fmt: skip
    serve.add_argument("--mavlink-out", default=None, metavar="URL",
                       help="publish the simulation as a MAVLink 2 vehicle, e.g. udpout:127.0.0.1:14550")  # fmt: skip


def _replay_options(rp: argparse.ArgumentParser) -> None:
    rp.add_argument("log", metavar="LOG", help="a MAVLink .tlog, ArduPilot .bin or PX4 .ulg file")
    rp.add_argument("--summary", action="store_true",
                    help="print a JSON summary (duration, message counts, rates, ENU range) and exit")  # fmt: skip
    rp.add_argument("--score", action="store_true",
                    help="score the flight against a preset's cubic reference; fly it in simulation too")  # fmt: skip
    rp.add_argument(
        "--preset",
        default=None,
        metavar="NAME|FILE.toml",
        help="reference to score against (default: paper-sim)",
    )
    rp.add_argument("--anchor", default=None, metavar="origin|arm|SECONDS",
                    help="where the reference starts: the log's own frame and clock (origin, default), "
                    "the vehicle when it armed, or at a log time")  # fmt: skip
    rp.add_argument("--controller", default=None, metavar="NAME|all",
                    help="controllers to fly from the logged state (default: the preset's)")  # fmt: skip
    rp.add_argument("--speed", type=_speed, default=1.0, help="playback speed, 0.25 to 20 (default 1)")
    rp.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1)")
    rp.add_argument("--port", type=_port, default=8080, help="port (default: 8080)")


def _sweep_options(parser: argparse.ArgumentParser) -> None:
    from stviz import sweep

    sweep.add_arguments(parser)


def _bench_options(parser: argparse.ArgumentParser) -> None:
    from stviz import bench

    bench.add_arguments(parser)


def _tune_options(parser: argparse.ArgumentParser) -> None:
    from stviz.sweep import tune_cli

    tune_cli.add_arguments(parser)


def _accuracy_options(parser: argparse.ArgumentParser) -> None:
    from stviz import accuracy

    accuracy.add_arguments(parser)


def _speed(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and 0.25 <= v <= 20.0):
        raise argparse.ArgumentTypeError(f"must be between 0.25 and 20, got {text!r}")
    return v


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 < v < 65536:
        raise argparse.ArgumentTypeError(f"must be 1-65535, got {v}")
    return v


def cmd_serve(args: argparse.Namespace) -> int:
    from stviz.presets import load_preset

    if args.controller is not None:
        _one_controller(args.controller, "serve")
    if args.baud is not None and args.mavlink is None:
        raise UsageError("--baud: sets the serial speed of the --mavlink link, so it needs --mavlink")
    for flag, path in (("--record", args.record), ("--record-csv", args.record_csv)):
        if path is not None:
            if args.mavlink is None:
                raise UsageError(f"{flag}: records the mirrored vehicle, so it needs --mavlink")
            if path.is_dir():
                raise UsageError(f"{flag}: {path} is a folder; give a file name in it")
            if path.parent.exists() and not path.parent.is_dir():
                raise UsageError(f"{flag}: cannot write {path}: {path.parent} is a file, not a folder")
            if not path.parent.is_dir():
                raise UsageError(f"{flag}: folder {path.parent} does not exist")
    load_preset(args.preset)  # a bad preset is one line here, before the kernel compiles
    if args.lesson is not None:
        from stviz.lessons import load_lesson

        load_lesson(args.lesson)  # likewise a bad lesson
    try:
        from stviz.app.dashboard import serve
    except ImportError as err:
        raise UserError(f"the dashboard needs viser: pip install viser ({err})") from None
    from stviz.mavlink.link import LinkError

    link = publisher = None
    if args.mavlink is not None:
        from stviz.mavlink.link import MavlinkLink

        try:
            link = MavlinkLink(
                args.mavlink, baud=args.baud, record_tlog=args.record, record_csv=args.record_csv
            )
        except LinkError as err:
            raise UsageError(f"--mavlink: {err}") from None
    if args.mavlink_out is not None:
        from stviz.mavlink.publisher import SimPublisher

        _check_link_url(args.mavlink_out)
        try:
            publisher = SimPublisher(args.mavlink_out)
        except LinkError as err:
            raise UsageError(f"--mavlink-out: {err}") from None
    return serve(  # on a fresh install it flies interpreted while the kernel compiles (stviz.app.warmup)
        args.preset, args.host, args.port, args.controller, mavlink=link, publisher=publisher,
        classroom=args.classroom, lesson_name=args.lesson, present=args.present,
    )  # fmt: skip


def cmd_replay(args: argparse.Namespace) -> int:
    import json

    from stviz.mavlink.logs import summarize

    if Path(args.log).is_dir():
        raise UsageError(f"{args.log}: is a folder, not a flight log (give a .tlog, .bin or .ulg file)")
    score = _replay_score(args)
    if args.summary:
        if score is None:
            print(json.dumps(summarize(args.log), indent=2))
        else:
            from stviz.mavlink.scoring import replay_summary

            _announce_compile()
            print(json.dumps(replay_summary(args.log, *score), indent=2))
        return EXIT_OK
    from stviz.app.replay import replay

    return replay(args.log, args.host, args.port, args.speed, score)


def _replay_score(args: argparse.Namespace) -> tuple[Any, Any, list[str]] | None:
    """(preset, anchor, controllers) of ``stviz replay --score``, or None without --score."""
    if not args.score:
        for flag in ("preset", "anchor", "controller"):
            if getattr(args, flag) is not None:
                raise UsageError(f"--{flag}: sets how --score scores the flight, so it needs --score")
        return None
    from stviz.mavlink.scoring import parse_anchor
    from stviz.presets import load_preset

    preset = load_preset(args.preset or "paper-sim")
    try:
        anchor = parse_anchor(args.anchor or "origin")
    except ValueError as err:
        raise UsageError(f"--anchor: {err}") from None
    return preset, anchor, _controller_list(args.controller, preset.controller)


def cmd_presets(args: argparse.Namespace) -> int:
    from stviz.presets import describe_presets

    rows = describe_presets()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from stviz.presets import load_preset
    from stviz.results import format_table, run_many

    preset = load_preset(args.preset, args.overrides)
    names = _controller_list(args.controller, preset.controller)
    if args.metrics_from >= preset.sim.duration:
        raise UsageError(
            f"--metrics-from: {args.metrics_from:g} s is not before the end of the run ({preset.sim.duration:g} s)"
        )
    if args.realtime and args.mavlink_out is None:
        raise UsageError(
            "--realtime: flies at wall-clock speed for a MAVLink peer, so it needs --mavlink-out"
        )
    if args.mavlink_out is not None:
        _check_link_url(args.mavlink_out)
        if len(names) != 1:
            raise UsageError("--mavlink-out: publishes one vehicle; give one --controller")
    if args.out is not None:
        check_out_dir(args.out)
    if args.plot and args.out is None:
        check_out_dir(Path("."), "--plot")  # figures go to the current folder
    if args.mavlink_out is not None:
        results = _fly_published(args, preset, names[0])
    else:
        _announce_compile()
        results = run_many(preset, names, args.metrics_from)
    print(format_table(results, args.metrics_from))
    if args.out is not None:
        from stviz.results import write_outputs

        try:
            write_outputs(results, args.out, combined=len(names) > 1 or args.controller == "all")
        except OSError as err:
            raise UsageError(f"--out: cannot write in {args.out}: {err.strerror or err}") from None
        print(f"wrote {args.out}/")
    if args.plot:
        from stviz.plots import write_figures

        where = args.out or Path(".")
        try:
            written = write_figures(results, where)
        except OSError as err:
            raise UsageError(f"--plot: cannot write figures in {where}: {err.strerror or err}") from None
        print(f"wrote {len(written)} figures under {where}/")
    for r in results:
        if r.sim.divergence is not None:
            print(f"stviz: {r.controller} {r.sim.divergence.describe()}", file=sys.stderr)
    return EXIT_DIVERGED if any(r.sim.divergence for r in results) else EXIT_OK


def _fly_published(args: argparse.Namespace, preset: Any, name: str) -> list[Any]:
    """`stviz run --mavlink-out URL`: fly one controller, send it as a MAVLink vehicle, and report it.

    The published Simulation keeps no trace, so the table, --out and --plot come from the same
    preset flown again headless: one seed, one stepper, so the same run bit for bit, which is
    checked on the last published state.
    """
    import numpy as np

    from stviz.mavlink.link import LinkError
    from stviz.mavlink.publisher import SimPublisher, publish_run
    from stviz.results import run_many

    try:
        pub = SimPublisher(args.mavlink_out)  # opened here, so a refused link is one line before flying
    except LinkError as err:
        raise UsageError(f"--mavlink-out: {err}") from None
    last: list[Any] = [None]

    def keep_last(t: float, x: Any) -> None:
        last[0] = (t, x.copy())

    _announce_compile()
    print(f"publishing {name} on {args.mavlink_out} ({'real time' if args.realtime else 'as fast as possible'}); "
          "Ctrl-C stops", flush=True)  # fmt: skip
    try:
        res = publish_run(preset, name, realtime=args.realtime, publisher=pub, on_step=keep_last)
    except LinkError as err:
        raise UsageError(f"--mavlink-out: {err}") from None
    finally:
        pub.close()
    print(
        f"{res.status} after {res.sim_time_s:.2f} s simulated ({res.steps} steps, {res.wall_time_s:.1f} s wall)"
    )
    results = run_many(preset, [name], args.metrics_from)
    sim = results[0].sim
    if last[0] is not None and (sim.t != last[0][0] or not np.array_equal(sim.x, last[0][1], equal_nan=True)):
        # a bug, not bad input: say so rather than write the trace of another flight
        raise RuntimeError(f"the headless run ended at t = {sim.t:g} s apart from the published one")
    return results


def _controller_list(text: str | None, default: str) -> list[str]:
    """``--controller`` of ``stviz run`` -> names; an empty list or an empty name is an error."""
    from stviz.results import controller_names

    if text is None:
        return [default]
    names = [n.strip() for n in text.split(",")]
    if not any(names):
        raise UsageError(f"--controller: {text!r} names no controller; {_CONTROLLER_HINT}")
    if not all(names):
        raise UsageError(f"--controller: {text!r} has an empty name in its list; {_CONTROLLER_HINT}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise UsageError(f"--controller: {twice[0]} is given twice in {text!r}")
    try:
        return controller_names(",".join(names))
    except ValueError as err:
        raise UsageError(str(err)) from None


_CONTROLLER_HINT = "give a name, a comma list such as pd,super-twisting, or all"


def _one_controller(text: str, command: str) -> str:
    """``--controller`` of ``stviz serve``/``sweep``: exactly one registered name."""
    from stviz.control import REGISTRY

    expected = f"expected one of {', '.join(REGISTRY)}"
    if not text.replace(",", "").strip():
        raise UsageError(f"--controller: {text!r} names no controller; {expected}")
    if "," in text or text == "all":
        what = {"serve": "starts with one controller (tick Compare mode in the page for more)"}
        raise UsageError(
            f"--controller: stviz {command} {what.get(command, 'flies one controller')}, got {text!r}; {expected}"
        )
    if text not in REGISTRY:
        raise UsageError(f"--controller: unknown controller {text!r}; {expected}")
    return text


def _check_link_url(url: str) -> None:
    """``--mavlink-out URL`` parsed before flying, its error naming the argument."""
    from stviz.mavlink.link import LinkError, parse_url

    if not url.strip():
        raise UsageError("--mavlink-out: is empty; give a URL such as udpout:127.0.0.1:14550")
    try:
        parse_url(url)
    except LinkError as err:
        raise UsageError(f"--mavlink-out: {err}") from None


def check_out_dir(path: Path, flag: str = "--out") -> None:
    """Make sure ``path`` can be created and written to, before anything flies.

    Folders made for the check are removed again, so a run that then stops (Ctrl-C, a
    later error) leaves nothing behind; the writers make them for real.
    """
    import tempfile

    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag}: {path} exists and is not a directory")
    missing = []
    here = path
    while not here.exists() and here != here.parent:
        missing.append(here)
        here = here.parent
    if not here.is_dir():
        raise UsageError(f"{flag}: cannot create {path}: {here} is a file, not a directory")
    made: list[Path] = []
    try:
        for d in reversed(missing):
            try:
                d.mkdir()
            except OSError as err:
                raise UsageError(f"{flag}: cannot create {path}: {err.strerror or err}") from None
            made.append(d)
        try:
            with tempfile.TemporaryFile(dir=path):
                pass
        except OSError as err:
            raise UsageError(f"{flag}: cannot write in {path}: {err.strerror or err}") from None
    finally:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass


def _announce_compile() -> None:
    """Say the kernel compiles now, after the arguments are checked: a typo gets one line, not two."""
    from stviz._jit import announce_compile

    announce_compile()


def cmd_sweep(args: argparse.Namespace) -> int:
    names = _controller_list(args.controller, "super-twisting")  # several: the disturbance envelope
    args.controller = ",".join(names)
    if args.out is not None:
        check_out_dir(args.out)
    from stviz import sweep

    return sweep.main(args)


def cmd_bench(args: argparse.Namespace) -> int:
    from stviz import bench

    _announce_compile()
    return bench.main(args)


def cmd_tune(args: argparse.Namespace) -> int:
    from stviz.sweep import tune_cli

    return tune_cli.main(args)


def cmd_lessons(args: argparse.Namespace) -> int:
    from stviz.lessons import describe_lessons

    for name, text, n in describe_lessons():
        print(f"{name:24s} {n} steps  {text}")
    return 0


def cmd_accuracy(args: argparse.Namespace) -> int:
    names = _controller_list(args.controller, "super-twisting")
    if args.out is not None:
        check_out_dir(args.out)
    from stviz import accuracy

    return accuracy.main(args, names)


#: (command, its help line, what adds its options), in the order ``stviz --help`` lists them
_SUBCOMMANDS: tuple[tuple[str, str, Any], ...] = (
    ("presets", "list the built-in presets", None),
    ("run", "run headless and print a summary table", _run_options),
    ("serve", "start the live dashboard in the browser", _serve_options),
    ("lessons", "list the built-in lessons (stviz serve --lesson NAME opens one)", None),
    ("replay", "play a flight log (.tlog, .bin, .ulg) in the dashboard", _replay_options),
    ("sweep", "fly a grid of gains x wind seeds through the batch kernel", _sweep_options),
    ("bench", "time the compiled kernel on this machine", _bench_options),
    ("tune", "tune controllers fairly: one optimizer, budget, cost and limits for all", _tune_options),
    ("accuracy", "sampling accuracy: late RMS of s against the control period", _accuracy_options),
)

COMMANDS = {"presets": cmd_presets, "run": cmd_run, "serve": cmd_serve, "replay": cmd_replay}
COMMANDS |= {"sweep": cmd_sweep, "bench": cmd_bench, "tune": cmd_tune, "accuracy": cmd_accuracy}
COMMANDS["lessons"] = cmd_lessons


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_command_in(argv)).parse_args(argv)
    try:
        if hasattr(args, "controller_files"):  # run, serve, sweep, tune: plug-in controllers first
            from stviz import plugins

            plugins.load_files(args.controller_files)
        return COMMANDS[args.command](args)
    except UserError as err:
        print(f"stviz: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("stviz: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # whoever read stdout has gone (`stviz presets | head -1`): stop quietly, as cat does
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so the exit flush is quiet too
        return 128 + 13  # as if SIGPIPE had stopped it


if __name__ == "__main__":
    sys.exit(main())
