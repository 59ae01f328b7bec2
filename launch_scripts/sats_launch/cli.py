"""``sats-launch``: start one car, the station, the simulator, or a whole fleet.

    sats-launch car bbN [--fleet F | --params-file F --role R --gps-mode M] [--virtual]
                        [--processes] [--executor events|single] [--node-params F]
                        [--security] [--stop-on-eof]
                        [--key-from-stdin | --insecure] [--ros-args ...]
    sats-launch station [--fleet F] [--listen H] [--port P] [--bag-folder D | --no-record]
                        [--insecure]
    sats-launch sim [sats-sim run options]
    sats-launch fleet FLEET.yaml [--ssh-command CMD] [--cars a,b] [--no-station] [--dry-run]
                        [--insecure | --new-key]

Secure by default: ``station`` and ``fleet`` use the fleet's command key (made on first use,
``sats_launch.keys``) and ``fleet`` hands it to every car over its SSH session; ``--insecure``
runs without one.

Bad input (a fleet file, a missing parameter file, security that cannot be had) ends with one
line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from sats_car_ros.runtime import EXECUTORS
from sats_launch import keys, remote, security
from sats_launch.car import CarOptions, check_node_params, run_car
from sats_launch.car import _check_params_file as check_params_file
from sats_launch.fleet import GPS_MODES, ROLES, Fleet, FleetError, load_fleet, valid_name
from sats_launch.supervisor import Child, Supervisor

PROG = "sats-launch"
STATION_ENCLAVE = "/sats/station"


class UsageError(Exception):
    """Bad input: one line, exit 2."""


def _split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Everything from the first ``--ros-args`` on goes to the nodes untouched."""
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i + 1 :]
    return argv, []


def _security_env(flag: bool, enclave: str) -> dict[str, str]:
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    prefixes += os.environ.get("CMAKE_PREFIX_PATH", "").split(os.pathsep)
    try:
        env = security.check(flag, os.environ, prefixes, enclave)
    except security.SecurityRefusedError as err:
        raise UsageError(str(err)) from None
    return env or {}


def _add_security(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--security",
        action="store_true",
        help="require DDS-Security (SROS2 enclaves); also ROS_SECURITY_ENABLE=true. Refuses to "
        "start when it is unavailable (never starts unsecured instead)",
    )


def _add_insecure(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--insecure",
        action="store_true",
        help="no command key (the original's way): anyone on the DDS domain can arm, command "
        "and reconfigure the cars",
    )


def _fleet_key(insecure: bool, new: bool = False) -> keys.FleetKey:
    try:
        fk = keys.fleet_key(insecure, os.environ, new=new)
    except keys.KeyUnavailableError as err:
        raise UsageError(str(err)) from None
    print(f"{PROG}: {fk.note}", file=sys.stderr, flush=True)
    return fk


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Start the sats nodes: one car, the station, the simulator, or a fleet. "
        "Ctrl-C or SIGTERM stops everything in order: cars first (neutral PWM), then the "
        "station.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    car = sub.add_parser(
        "car",
        help="one car's nodes (sensor hub, camera, controller)",
        description="Start one car's sensor hub, camera and controller in its namespace /NAME: "
        "one process and one executor by default (memory), or three processes. Anything "
        "after --ros-args goes to every node.",
    )
    car.add_argument("name", help="the car, also its namespace (bb1)")
    car.add_argument("--fleet", metavar="FLEET.yaml", help="take params, role, gps_mode from here")
    car.add_argument("--params-file", default="", help="the car's ROS 2 parameter YAML")
    car.add_argument("--role", choices=ROLES, default="", help="leader: controller gps_mode on")
    car.add_argument("--gps-mode", choices=GPS_MODES, default="", help="the sensor hub's")
    car.add_argument(
        "--virtual",
        action="store_true",
        help="bench hardware: virtual Tiva C and Pixy on ptys, virtual PWM folder",
    )
    car.add_argument(
        "--virtual-dir",
        metavar="DIR",
        help="where the virtual hardware lives (implies --virtual; default: a temporary folder)",
    )
    car.add_argument("--processes", action="store_true", help="three node processes instead of one")
    car.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="",
        help="rclpy executor of every node: events (default, or $SATS_EXECUTOR) or single "
        "(SingleThreadedExecutor, more CPU per message)",
    )
    car.add_argument(
        "--node-params",
        metavar="FILE.yaml",
        default="",
        help="per-node parameter values {sensor_hub|camera|controller: {name: value}}, "
        "over the parameter file (the simulator's cars)",
    )
    car.add_argument(
        "--stop-on-eof",
        action="store_true",
        help="stop when standard input ends (how fleet stops a car over SSH)",
    )
    car.add_argument("--enclave", default="", help="SROS2 enclave (default /sats/NAME)")
    car.add_argument(
        "--key-from-stdin",
        action="store_true",
        help="the fleet's command key is the first line of standard input (how fleet hands it "
        "over SSH); kept in ~/.config/sats/command.key",
    )
    _add_insecure(car)
    _add_security(car)

    st = sub.add_parser(
        "station",
        help="master + web page (sats-station) + recorder (sats-record)",
        description="Start the station: sats-station (master node and web page) and sats-record. "
        "On a stop the web station goes first (it e-stops every car), the recorder last. "
        "The control token comes from $SATS_STATION_TOKEN (else sats-station makes one).",
    )
    st.add_argument("--fleet", metavar="FLEET.yaml", help="take listen, port, bag folder from here")
    st.add_argument("--listen", default=None, help="web address (default 127.0.0.1)")
    st.add_argument("--port", type=int, default=None, help="web port (default 8080)")
    st.add_argument("--bag-folder", default=None, help="bags go in here (default bags)")
    st.add_argument("--no-record", action="store_true", help="no recorder")
    _add_insecure(st)
    _add_security(st)

    sim = sub.add_parser(
        "sim",
        help="software in the loop (sats-sim run)",
        description="Run the SIL (`sats-sim run`); every option is passed on, see "
        "`sats-sim run --help`.",
    )
    _add_security(sim)

    fl = sub.add_parser(
        "fleet",
        help="every car over SSH, the station here",
        description="Start the station here, then every car of FLEET.yaml over SSH (batch mode: "
        "keys only, never a password prompt). A stop closes every car's session (each car stops "
        "to neutral PWM), waits for them, then stops the station. A car whose link drops stops "
        "on its own watchdog (master_timeout).",
    )
    fl.add_argument("fleet_file", metavar="FLEET.yaml")
    fl.add_argument(
        "--ssh-command",
        default="ssh",
        help="the SSH client and its own options (default: ssh), e.g. 'ssh -F lab_config'",
    )
    fl.add_argument("--cars", default="", help="only these cars (comma separated)")
    fl.add_argument(
        "--car-args",
        default="",
        help="more `sats-launch car` options for every car, {car} replaced by its name, "
        "e.g. '--virtual-dir /tmp/bench/{car}' for a bench fleet",
    )
    fl.add_argument("--no-station", action="store_true", help="cars only")
    fl.add_argument("--no-record", action="store_true", help="station without the recorder")
    fl.add_argument("--dry-run", action="store_true", help="print the commands, start nothing")
    fl.add_argument(
        "--new-key",
        action="store_true",
        help="rotate: make a new command key and hand it to every car (the old one stops "
        "working at once)",
    )
    _add_insecure(fl)
    _add_security(fl)
    return parser


def _load(path: str) -> Fleet:
    try:
        fleet = load_fleet(path)
    except FleetError as err:
        raise UsageError(str(err)) from None
    for warning in fleet.warnings:
        print(f"sats-launch: warning: {warning}", file=sys.stderr, flush=True)
    return fleet


def cmd_car(args: argparse.Namespace, ros_args: list[str]) -> int:
    params, role, gps_mode = args.params_file, args.role, args.gps_mode
    if not valid_name(args.name):
        raise UsageError(f"{args.name!r} is not a car name (a ROS name token such as bb1)")
    if args.fleet:
        fleet = _load(args.fleet)
        try:
            car = fleet.car(args.name)
        except FleetError as err:
            raise UsageError(str(err)) from None
        if not params and car.params:
            # On the car: relative to its workspace, itself relative to the home folder.
            workspace = Path.home() / Path(car.workspace).expanduser()
            params = str(workspace / car.params)
        role, gps_mode = role or car.role, gps_mode or car.gps_mode
    env = _security_env(args.security, args.enclave or f"/sats/{args.name}")
    if args.key_from_stdin and args.insecure:
        raise UsageError("--key-from-stdin and --insecure: choose one")
    problem = check_params_file(params) or check_node_params(args.node_params)
    if problem:  # one line, before anything about the key is said or read
        raise UsageError(problem)
    if args.key_from_stdin:
        try:
            fk = keys.receive_key(os.environ)
        except keys.KeyUnavailableError as err:
            raise UsageError(str(err)) from None
        env.update(fk.env)
        print(f"{PROG}: {fk.note}", file=sys.stderr, flush=True)
    elif args.insecure:
        for name in (keys.KEY_ENV, keys.KEY_FILE_ENV):
            os.environ.pop(name, None)
        print(f"{PROG}: INSECURE (--insecure): no command key, this car obeys anyone on the "
              "DDS domain", file=sys.stderr, flush=True)  # fmt: skip
    elif not (os.environ.get(keys.KEY_ENV) or os.environ.get(keys.KEY_FILE_ENV)):
        default = keys.default_key_file(os.environ)
        if default.exists():  # the key a fleet handed this car last time
            env[keys.KEY_FILE_ENV] = str(default)
        else:
            print(f"{PROG}: warning: no command key ({default} does not exist): this car obeys "
                  "anyone on the DDS domain; `sats-launch fleet` hands out the station's key",
                  file=sys.stderr, flush=True)  # fmt: skip
    virtual_dir = args.virtual_dir if args.virtual_dir else ("" if args.virtual else None)
    return run_car(
        CarOptions(
            name=args.name,
            params_file=params,
            role=role,
            gps_mode=gps_mode,
            virtual_dir=virtual_dir,
            processes=args.processes,
            executor=args.executor,
            node_params=args.node_params,
            stop_on_eof=args.stop_on_eof,
            ros_args=ros_args,
            env=env,
        )
    )


def station_children(
    listen: str,
    port: int,
    bag_folder: str | None,
    env: dict[str, str] | None,
    stage: int = 1,
    station_args: Sequence[str] = (),
) -> list[Child]:
    """sats-station, then (stopping after it, so that the bag holds the e-stop) sats-record."""
    argv = ["sats-station", "--host", listen, "--port", str(port), *station_args]
    children = [Child("station", argv, stage, env=env)]
    if bag_folder is not None:
        bag = Path(bag_folder) / time.strftime("sats_%Y%m%d-%H%M%S")
        children.append(Child("recorder", ["sats-record", "-o", str(bag)], stage + 1, env=env))
    return children


def _make_bag_folder(children: Sequence[Child]) -> None:
    for child in children:
        if child.name == "recorder":
            folder = Path(child.argv[-1]).parent
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise UsageError(f"bag folder {folder}: {err.strerror or err}") from None


def _child_env(extra: dict[str, str]) -> dict[str, str] | None:
    return {**os.environ, **extra} if extra else None


def cmd_station(args: argparse.Namespace) -> int:
    listen, port, bags = "127.0.0.1", 8080, "bags"
    station_args: list[str] = []
    if args.fleet:
        fleet = _load(args.fleet)
        listen, port, bags = fleet.station.web_listen, fleet.station.web_port, fleet.bag_folder
        station_args += ["--fleet-cars", ",".join(c.name for c in fleet.cars)]
    listen = args.listen or listen
    port = args.port if args.port is not None else port
    bags = args.bag_folder or bags
    env = _security_env(args.security, STATION_ENCLAVE)
    fk = _fleet_key(args.insecure)
    env.update(fk.env)
    if fk.key is None:
        station_args.append("--insecure")
    children = station_children(
        listen, port, None if args.no_record else bags, _child_env(env), station_args=station_args
    )
    _make_bag_folder(children)
    return Supervisor(children).run()


def cmd_sim(args: argparse.Namespace) -> int:
    env = _security_env(args.security, "/sats/sim")
    os.environ.update(env)
    argv = ["sats-sim", "run", *args.sim_args]
    try:
        os.execvp(argv[0], argv)
    except OSError as err:
        print(f"{PROG}: error: cannot run sats-sim: {err}", file=sys.stderr)
        return 1
    return 0  # not reached


def cmd_fleet(args: argparse.Namespace) -> int:
    fleet = _load(args.fleet_file)
    wanted = [c for c in args.cars.split(",") if c]
    for name in wanted:
        try:
            fleet.car(name)
        except FleetError as err:
            raise UsageError(str(err)) from None
    cars = [c for c in fleet.cars if not wanted or c.name in wanted]
    try:
        ssh = shlex.split(args.ssh_command)
    except ValueError as err:
        raise UsageError(f"--ssh-command: {err}") from None
    if not ssh:
        raise UsageError("--ssh-command: empty")
    try:
        car_args = shlex.split(args.car_args)
    except ValueError as err:
        raise UsageError(f"--car-args: {err}") from None
    secure = ["--security"] if security.requested(args.security, os.environ) else []
    if args.insecure and args.new_key:
        raise UsageError("--insecure and --new-key: choose one")
    # A dry run makes no key: it only shows that the cars would read one from their input.
    fk = (
        keys.FleetKey(None if args.insecure else b"", {}, "")
        if args.dry_run
        else _fleet_key(args.insecure, new=args.new_key)
    )
    # The key goes to each car as the first line of its session's input, never in argv.
    secure += ["--key-from-stdin"] if fk.key is not None else ["--insecure"]
    station_env: dict[str, str] = dict(fk.env)
    if not args.no_station:
        station_env.update(_security_env(args.security, STATION_ENCLAVE))
    children = [
        Child(
            name=car.name,
            argv=remote.ssh_argv(
                car, os.environ, ssh, [*secure, *(a.replace("{car}", car.name) for a in car_args)]
            ),
            stage=0,
            essential=False,
            stop_by_eof=True,
            stop_timeout_s=15.0,
            stdin_data=keys.key_line(fk.key) if fk.key is not None else b"",
        )
        for car in cars
    ]
    if not args.no_station:
        bags = None if args.no_record else fleet.bag_folder
        st = fleet.station
        # The station starts first (the cars arm on its heartbeat only) and stops last.
        station_args = ["--fleet-cars", ",".join(c.name for c in fleet.cars)]
        if fk.key is None:
            station_args.append("--insecure")
        children = [
            *station_children(
                st.web_listen, st.web_port, bags, _child_env(station_env), station_args=station_args
            ),
            *children,
        ]
    if args.dry_run:
        for child in children:
            print(f"{child.name}: {shlex.join(child.argv)}")
        return 0
    _make_bag_folder(children)
    return Supervisor(children).run()


def main(argv: Sequence[str] | None = None) -> int:
    own, ros_args = _split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, unknown = parser.parse_known_args(own)
    if args.command == "sim":
        args.sim_args = unknown  # every other option belongs to sats-sim run
    elif unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if ros_args and args.command != "car":
        parser.error("--ros-args is for `car` only")
    try:
        if args.command == "car":
            return cmd_car(args, ros_args)
        if args.command == "station":
            return cmd_station(args)
        if args.command == "sim":
            return cmd_sim(args)
        return cmd_fleet(args)
    except UsageError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
