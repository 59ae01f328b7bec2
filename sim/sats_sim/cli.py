"""``sats-sim``: the simulators' command line.

sats-sim fast  [--cars N] [--duration S] [--speed V] [--lookahead M] [--track T] [--json]
sats-sim sweep [--latency S] [--max-error M] [--json]
sats-sim track [--out FILE]
sats-sim run   [--cars N] [--duration S] [--out DIR] [--track T]   (software in the loop)

``--track``: ``recorded`` (the original's path.csv, the default), ``stadium`` (the generated
oval) or a path CSV.

More subcommands come from the modules of ``sats_sim.commands``: each defines
``register(subparsers)`` and adds its own parsers, so a new study is one new file.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time
from pathlib import Path
from typing import Any


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _track(args: argparse.Namespace) -> str | None:
    """``--track`` checked before anything starts (a bad one is a one-line error, exit 2)."""
    from sats_car_ros.track import set_default_track

    if args.track is None:
        return None
    try:
        return str(set_default_track(args.track))
    except ValueError as err:
        print(f"sats-sim: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def cmd_fast(args: argparse.Namespace) -> int:
    from sats_sim.fast import Scenario, run_fast

    track = _track(args)
    started = time.perf_counter()
    result = run_fast(
        Scenario(
            cars=args.cars,
            duration_s=args.duration,
            leader_speed_mps=args.speed,
            lookahead_m=args.lookahead,
            gps_latency_s=args.latency,
            seed=args.seed,
            track_file=track,
        )
    )
    wall = time.perf_counter() - started
    summary: dict[str, Any] = result.summary()
    summary["realtime_factor"] = round(args.duration / wall, 1)
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key}: {value}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from sats_sim.sweep import run_sweep

    result = run_sweep(gps_latency_s=args.latency, max_error_m=args.max_error, seed=args.seed)
    if args.json:
        print(
            json.dumps(
                {
                    "speeds_mps": result.speeds_mps,
                    "lookaheads_m": result.lookaheads_m,
                    "path_error_max_m": result.path_error_max_m,
                    "stable_band_m": [result.stable_band(i) for i in range(len(result.speeds_mps))],
                }
            )
        )
    else:
        print(result.table())
    return 0


def cmd_track(args: argparse.Namespace) -> int:
    from sats_car_ros.track import oval_latlon, stadium_track_file, write_csv

    out = Path(args.out) if args.out else stadium_track_file()
    write_csv(out, *oval_latlon())
    print(out)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from sats_sim.sil import main_job

    _track(args)  # the SIL's world, its leader's path_file and its report all load it
    return main_job(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sats-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    fast = sub.add_parser("fast", help="the platoon in fast mode (no ROS, same control core)")
    fast.add_argument("--cars", type=_positive_int, default=2)
    fast.add_argument("--duration", type=_positive_float, default=60.0, help="seconds")
    fast.add_argument("--speed", type=_positive_float, default=2.0, help="leader speed, m/s")
    fast.add_argument("--lookahead", type=float, default=8.0, help="leader lookahead, m")
    fast.add_argument("--latency", type=float, default=0.0, help="GPS latency, s")
    fast.add_argument("--seed", type=int, default=1)
    fast.add_argument(
        "--track", help="recorded (default: the original's path.csv), stadium, or a path CSV"
    )
    fast.add_argument("--json", action="store_true")
    fast.set_defaults(func=cmd_fast)

    sweep = sub.add_parser(
        "sweep",
        aliases=["lookahead-sweep"],
        help="thesis §6.3.1: path error over speed x lookahead",
    )
    sweep.add_argument("--latency", type=float, default=0.3, help="GPS latency, s")
    sweep.add_argument("--max-error", type=_positive_float, default=1.0, help="stable bound, m")
    sweep.add_argument("--seed", type=int, default=1)
    sweep.add_argument("--json", action="store_true")
    sweep.set_defaults(func=cmd_sweep)

    track = sub.add_parser(
        "track", help="regenerate the stadium's CSV (the shipped one by default)"
    )
    track.add_argument("--out", help="file to write")
    track.set_defaults(func=cmd_track)

    run = sub.add_parser("run", help="software in the loop: the real nodes on simulated cars")
    run.add_argument("--cars", type=_positive_int, default=2)
    run.add_argument("--duration", type=_positive_float, help="seconds (default: one lap)")
    run.add_argument("--out", default="sats-run", help="folder for the bag and the report")
    run.add_argument("--speed", type=_positive_float, default=2.0, help="leader speed, m/s")
    run.add_argument("--no-web", action="store_true", help="do not start the web station")
    run.add_argument(
        "--insecure",
        action="store_true",
        help="no command key (by default the run makes one for its station and cars)",
    )
    run.add_argument("--port", type=int, default=8080, help="web station port")
    run.add_argument(
        "--track", help="recorded (default: the original's path.csv), stadium, or a path CSV"
    )
    run.add_argument(
        "--realtime",
        action="store_true",
        help="simulated time at most as fast as real time (for a person watching the page); "
        "by default the lockstep runs as fast as the slowest node allows",
    )
    run.add_argument(
        "--processes",
        action="store_true",
        help="each car as three node processes (before issue 16) instead of one process",
    )
    run.add_argument(
        "--executor",
        choices=("events", "single"),
        help="the cars' rclpy executor (default single, SingleThreadedExecutor: its lower "
        "latency per event runs the lockstep twice as fast; events: rclpy's EventsExecutor, "
        "as on a car)",
    )
    run.set_defaults(func=cmd_run)

    import sats_sim.commands

    for info in sorted(pkgutil.iter_modules(sats_sim.commands.__path__), key=lambda m: m.name):
        importlib.import_module(f"sats_sim.commands.{info.name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as err:
        print(f"sats-sim: {err}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # a run that could not start (its nodes, its world)
        print(f"sats-sim: failed: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
