"""``sats-characterize``: motor characterisation (thesis §6.2), the command line.

``--sim`` runs the step programme on the motor model, ``--car bbN`` on a real or simulated car
over ROS 2 (``characterize_car``), and ``--from-csv`` re-fits a recording saved with
``--save-csv``; the fit is ``motor_fit`` and ``--write-yaml`` is ``car_yaml``. ROS is imported
only for ``--car``: the fit and ``--sim`` run on a machine without it.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any, NoReturn

from sats_car_ros.car_yaml import update_car_yaml
from sats_car_ros.motor import MAX_VOLTAGE, MotorParams
from sats_car_ros.motor_fit import (
    DEFAULT_MIN_SPEED,
    DEFAULT_SETTLE_WINDOW_S,
    DEFAULT_STEP_DURATION_S,
    DEFAULT_STEPS,
    ORIGINAL_LEFT,
    ORIGINAL_RIGHT,
    PROG,
    YAML_KEYS,
    CharacterisationError,
    CharacterisationResult,
    Recording,
    StepProgramme,
    fit_recording,
    percent_errors,
    simulate_programme,
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{PROG}: error: {message} (see --help)\n")


def _floats(text: str, count: int | None = None) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}"
        ) from None
    if count is not None and len(values) != count:
        raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}")
    if not all(math.isfinite(x) for x in values):
        raise argparse.ArgumentTypeError(f"not finite: {text!r}")
    return values


def _motor(text: str) -> MotorParams:
    a, b, deadband = _floats(text, 3)
    try:
        return MotorParams(a, b, deadband)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _non_negative(text: str) -> float:
    value = _floats(text, 1)[0]
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _positive(text: str) -> float:
    value = _floats(text, 1)[0]
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _car(text: str) -> str:
    name = text.strip("/")
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        raise argparse.ArgumentTypeError(f"not a car namespace (like bb2): {text!r}")
    return name


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG,
        description=(
            "Characterise a sats car's motors (thesis §6.2): drive PWM steps, fit the per-wheel "
            "model dv/dt = a·v + b·36·sign(pwm)·max(|pwm|-deadband, 0) and print (or write to the "
            "car YAML) aL aR bL bR deadbandL deadbandR."
        ),
        epilog=(
            "Exit status: 0 fitted; 1 the run or the fit failed (no sensor data, car not armed, "
            "wheels still, unusable data); 2 bad arguments. With --car the car must be armed by "
            "the station's /master (master_on false -> true)."
        ),
    )
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--sim", action="store_true", help="run the programme on the motor model")
    mode.add_argument("--car", type=_car, metavar="bbN", help="run on this car over ROS 2")
    mode.add_argument("--from-csv", metavar="PATH", help="fit a recording saved by --save-csv")

    prog = p.add_argument_group("programme")
    prog.add_argument(
        "--steps",
        type=_floats,
        default=DEFAULT_STEPS,
        help="PWM steps, normalised, comma-separated (default 0.5,0.3,0.4)",
    )
    prog.add_argument(
        "--step-duration",
        type=_positive,
        default=DEFAULT_STEP_DURATION_S,
        metavar="S",
        help="seconds per step (default 4)",
    )
    prog.add_argument(
        "--lead-in",
        type=_non_negative,
        default=0.5,
        metavar="S",
        help="neutral before the first step, s (default 0.5)",
    )
    prog.add_argument(
        "--tail",
        type=_non_negative,
        default=1.0,
        metavar="S",
        help="neutral after the last step, s (default 1)",
    )

    fit = p.add_argument_group("fit")
    fit.add_argument(
        "--settle-window",
        type=_positive,
        default=DEFAULT_SETTLE_WINDOW_S,
        metavar="S",
        help="steady state = mean of each step's last S s (default 1)",
    )
    fit.add_argument(
        "--max-voltage",
        type=_positive,
        default=MAX_VOLTAGE,
        metavar="V",
        help="motor volts at PWM 1 (default 36)",
    )
    fit.add_argument(
        "--min-speed",
        type=_non_negative,
        default=DEFAULT_MIN_SPEED,
        metavar="M_PER_S",
        help="slower steady states are inside the deadband",
    )

    sim = p.add_argument_group("--sim")
    sim.add_argument(
        "--true-left",
        type=_motor,
        default=ORIGINAL_LEFT,
        metavar="A,B,DB",
        help="true left motor a,b,deadband (default the original bbX_motor.yaml)",
    )
    sim.add_argument(
        "--true-right",
        type=_motor,
        default=ORIGINAL_RIGHT,
        metavar="A,B,DB",
        help="true right motor a,b,deadband",
    )
    sim.add_argument(
        "--noise",
        type=_non_negative,
        default=0.0,
        metavar="M_PER_S",
        help="encoder speed noise, standard deviation (default 0)",
    )
    sim.add_argument(
        "--quantum",
        type=_non_negative,
        default=0.0,
        metavar="M_PER_S",
        help="encoder speed resolution (default 0: none)",
    )
    sim.add_argument(
        "--latency",
        type=_non_negative,
        default=0.0,
        metavar="S",
        help="command to motor delay (default 0)",
    )
    sim.add_argument(
        "--rate", type=_positive, default=50.0, metavar="HZ", help="sensor sample rate (default 50)"
    )
    sim.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")

    car = p.add_argument_group("--car")
    car.add_argument(
        "--sensor-timeout",
        type=_positive,
        default=5.0,
        metavar="S",
        help="give up when no sensor_data arrives within S s (default 5)",
    )
    car.add_argument(
        "--arm-timeout",
        type=_positive,
        default=30.0,
        metavar="S",
        help="wait this long for the car's status to say armed (default 30)",
    )
    car.add_argument(
        "--controller-deadband",
        type=lambda text: _floats(text, 2),
        default=(0.0, 0.0),
        metavar="L,R",
        help="the deadband the car's controller adds to PWM-mode commands, if it does "
        "(default 0,0: PWM mode passes commands to the ESCs unchanged)",
    )
    car.add_argument(
        "--no-wait-armed", action="store_true", help="start without waiting for an armed CarStatus"
    )
    car.add_argument(
        "--command-key-file",
        default="",
        metavar="PATH",
        help="the fleet's command key: commands are signed, statuses checked (default: "
        "$SATS_COMMAND_KEY_FILE, else $SATS_COMMAND_KEY, else unsigned)",
    )

    out = p.add_argument_group("output")
    out.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    out.add_argument("--write-yaml", metavar="PATH", help="write the six keys into this car YAML")
    out.add_argument("--save-csv", metavar="PATH", help="save the recording as CSV")
    return p


def _human(result: CharacterisationResult, errors: Mapping[str, float] | None) -> str:
    lines = ["wheel   a (1/s)    b (m/s²/V)  deadband  tau (s)  delay (s)  model rms (m/s)"]
    for name, fit in (("left", result.left), ("right", result.right)):
        lines.append(
            f"{name:<6} {fit.a:9.4f}  {fit.b:10.5f}  {fit.deadband:8.4f}  "
            f"{fit.time_constant_s:7.4f}  {fit.delay_s:9.4f}  {fit.model_rms_m_per_s:.4f}"
        )
    yaml_values = result.yaml_values()
    lines.append("yaml: " + " ".join(f"{k}: {v}" for k, v in yaml_values.items()))
    if errors is not None:
        lines.append("error vs true (%): " + " ".join(f"{k} {v:+.2f}" for k, v in errors.items()))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def fail(reason: str) -> int:
        print(f"{PROG}: error: {' '.join(reason.split())}", file=sys.stderr)
        return 1

    try:
        programme = StepProgramme(
            tuple(args.steps), args.step_duration, lead_in_s=args.lead_in, tail_s=args.tail
        )
    except CharacterisationError as err:
        print(f"{PROG}: error: {err} (see --help)", file=sys.stderr)
        return 2
    if args.settle_window > 0.5 * args.step_duration:
        print(
            f"{PROG}: error: --settle-window {args.settle_window} s is more than half of "
            f"--step-duration {args.step_duration} s (see --help)",
            file=sys.stderr,
        )
        return 2
    if args.write_yaml and not Path(args.write_yaml).resolve().parent.is_dir():
        print(
            f"{PROG}: error: --write-yaml: folder of {args.write_yaml} is missing", file=sys.stderr
        )
        return 2
    errors: dict[str, float] | None = None
    report: dict[str, Any] = {}
    try:
        if args.sim:
            rec = simulate_programme(
                args.true_left,
                args.true_right,
                programme,
                rate_hz=args.rate,
                noise_std=args.noise,
                quantum=args.quantum,
                latency_s=args.latency,
                seed=args.seed,
            )
            report["source"] = "sim"
        elif args.car:
            from sats_car_ros.characterize_car import CarRunOptions, run_on_car  # noqa: PLC0415

            rec = run_on_car(
                args.car,
                programme,
                CarRunOptions(
                    sensor_timeout_s=args.sensor_timeout,
                    wait_armed=not args.no_wait_armed,
                    arm_timeout_s=args.arm_timeout,
                    controller_deadband=args.controller_deadband,
                ),
                key_file=args.command_key_file,
            )
            report["source"] = "car"
            report["car"] = args.car
        else:
            rec = Recording.load_csv(args.from_csv)
            report["source"] = "csv"
        if args.save_csv:
            rec.save_csv(args.save_csv)
        result = fit_recording(
            rec,
            settle_window_s=args.settle_window,
            max_voltage=args.max_voltage,
            min_speed=args.min_speed,
        )
        if args.sim:
            errors = percent_errors(result, args.true_left, args.true_right)
            report["true"] = {
                **args.true_left.to_yaml_dict("L"),
                **args.true_right.to_yaml_dict("R"),
            }
            report["error_percent"] = errors
        if args.write_yaml:
            update_car_yaml(args.write_yaml, result.yaml_values())
    except CharacterisationError as err:
        return fail(str(err))
    except KeyboardInterrupt:
        return fail("interrupted (neutral sent)")
    except OSError as err:
        return fail(f"{err.filename or ''}: {err.strerror or err}")
    report.update(result.to_dict())
    report["programme"] = asdict(programme)
    report["samples"] = int(rec.t.size)
    report["yaml_written"] = args.write_yaml
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(_human(result, errors))
        if args.write_yaml:
            print(f"wrote {', '.join(YAML_KEYS)} to {args.write_yaml}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
