"""Command line: ``stviz presets``, ``stviz run`` (and the commands of later issues).

Exit status: 0 ok, 1 a run diverged (its outputs are still written), 2 bad input.
Every user error is one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from stviz import __version__, bench, sweep
from stviz.errors import UserError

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


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="stviz", description="Super-twisting quadrotor trajectory-tracking laboratory.")
    p.add_argument("--version", action="version", version=f"stviz {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    sub.add_parser("presets", help="list the built-in presets")

    run = sub.add_parser("run", help="run headless and print a summary table")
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
    serve = sub.add_parser("serve", help="start the live dashboard in the browser")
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

    rp = sub.add_parser("replay", help="play a flight log (.tlog, .bin, .ulg) in the dashboard")
    rp.add_argument("log", metavar="LOG", help="a MAVLink .tlog, ArduPilot .bin or PX4 .ulg file")
    rp.add_argument("--summary", action="store_true",
                    help="print a JSON summary (duration, message counts, rates, ENU range) and exit")  # fmt: skip
    rp.add_argument("--speed", type=_speed, default=1.0, help="playback speed, 0.25 to 20 (default 1)")
    rp.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1)")
    rp.add_argument("--port", type=_port, default=8080, help="port (default: 8080)")

    sweep.add_arguments(
        sub.add_parser("sweep", help="fly a grid of gains x wind seeds through the batch kernel")
    )
    bench.add_arguments(sub.add_parser("bench", help="time the compiled kernel on this machine"))
    return p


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
    from stviz.control import REGISTRY

    if args.controller is not None and args.controller not in REGISTRY:
        raise UsageError(
            f"--controller: unknown controller {args.controller!r}; expected one of {', '.join(REGISTRY)}"
        )
    for flag, path in (("--record", args.record), ("--record-csv", args.record_csv)):
        if path is not None:
            if args.mavlink is None:
                raise UsageError(f"{flag}: records the mirrored vehicle, so it needs --mavlink")
            if not path.parent.is_dir():
                raise UsageError(f"{flag}: folder {path.parent} does not exist")
    try:
        from stviz.app.dashboard import serve
    except ImportError as err:
        raise UserError(f"the dashboard needs viser: pip install viser ({err})") from None
    link = publisher = None
    if args.mavlink is not None:
        from stviz.mavlink.link import MavlinkLink

        link = MavlinkLink(args.mavlink, baud=args.baud, record_tlog=args.record, record_csv=args.record_csv)
    if args.mavlink_out is not None:
        from stviz.mavlink.publisher import SimPublisher

        publisher = SimPublisher(args.mavlink_out)
    return serve(args.preset, args.host, args.port, args.controller, mavlink=link, publisher=publisher)


def cmd_replay(args: argparse.Namespace) -> int:
    import json

    from stviz.mavlink.logs import summarize

    if args.summary:
        print(json.dumps(summarize(args.log), indent=2))
        return EXIT_OK
    from stviz.app.replay import replay

    return replay(args.log, args.host, args.port, args.speed)


def cmd_presets(args: argparse.Namespace) -> int:
    from stviz.presets import describe_presets

    rows = describe_presets()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from stviz.presets import load_preset
    from stviz.results import controller_names, format_table, run_many, write_outputs

    preset = load_preset(args.preset, args.overrides)
    try:
        names = controller_names(args.controller or preset.controller)
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.metrics_from >= preset.sim.duration:
        raise UsageError(
            f"--metrics-from: {args.metrics_from:g} s is not before the end of the run ({preset.sim.duration:g} s)"
        )
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out: {args.out} exists and is not a directory")
    if args.realtime and args.mavlink_out is None:
        raise UsageError(
            "--realtime: flies at wall-clock speed for a MAVLink peer, so it needs --mavlink-out"
        )
    if args.mavlink_out is not None:
        return _run_published(args, preset, names)
    results = run_many(preset, names, args.metrics_from)
    print(format_table(results, args.metrics_from))
    if args.out is not None:
        write_outputs(results, args.out, combined=len(names) > 1 or args.controller == "all")
        print(f"wrote {args.out}/")
    if args.plot:
        from stviz.plots import write_figures

        written = write_figures(results, args.out or Path("."))
        print(f"wrote {len(written)} figures under {args.out or Path('.')}/")
    for r in results:
        if r.sim.divergence is not None:
            print(f"stviz: {r.controller} {r.sim.divergence.describe()}", file=sys.stderr)
    return EXIT_DIVERGED if any(r.sim.divergence for r in results) else EXIT_OK


def _run_published(args: argparse.Namespace, preset: object, names: list[str]) -> int:
    """`stviz run --mavlink-out URL`: fly one controller and send it as a MAVLink vehicle."""
    from stviz.mavlink.publisher import publish_run

    if len(names) != 1:
        raise UsageError("--mavlink-out: publishes one vehicle; give one --controller")
    print(f"publishing {names[0]} on {args.mavlink_out} ({'real time' if args.realtime else 'as fast as possible'}); "
          "Ctrl-C stops", flush=True)  # fmt: skip
    res = publish_run(preset, names[0], args.mavlink_out, realtime=args.realtime)
    print(
        f"{res.status} after {res.sim_time_s:.2f} s simulated ({res.steps} steps, {res.wall_time_s:.1f} s wall)"
    )
    return EXIT_DIVERGED if res.status == "diverged" else EXIT_OK


COMMANDS = {"presets": cmd_presets, "run": cmd_run, "serve": cmd_serve, "replay": cmd_replay}
COMMANDS |= {"sweep": sweep.main, "bench": bench.main}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in ("run", "serve", "sweep", "bench"):
        from stviz._jit import announce_compile

        announce_compile()
    try:
        return COMMANDS[args.command](args)
    except UserError as err:
        print(f"stviz: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("stviz: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
