"""One car's three nodes: in one process with one executor (default), or as three processes.

A bare rclpy process costs about 64 MB and a BeagleBone Black has 512 MB, so by default the
sensor hub (``sats_sensor_hub.node.SensorHubNode``), the camera (``sats_pixy.node.CameraNode``)
and the controller (``sats_car_ros.controller_node.ControllerNode``) are the packages' own
node classes, constructed here in one process and spun by one ``SingleThreadedExecutor``. The
hub and the camera read their devices in their own threads, as in their own processes; the
controller's 50 Hz timer and the camera's estimates share the executor thread.

The namespace (``/bbN``) and the car's parameter file apply to all three as global ROS
arguments, exactly as ``--ros-args -r __ns:=/bbN --params-file FILE`` does for each node
process; what the launcher itself decides (the fleet's role and gps_mode, the virtual
hardware's devices) is passed per node as ``parameter_overrides`` and wins over the file.

``--virtual`` gives bench hardware: a virtual Tiva C and a virtual Pixy on pseudo-terminals and
a virtual sysfs PWM folder (the simulator's), so the real nodes run with no car attached.

Stopping (SIGINT, SIGTERM, end of input with ``--stop-on-eof``): the controller first, which
writes neutral PWM, then the camera and the hub.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml  # type: ignore[import-untyped]

from sats_car_ros.runtime import EXECUTOR_ENV
from sats_launch.supervisor import Child, Supervisor

NODES = ("sensor_hub", "camera", "controller")
EXECUTABLES = {
    "sensor_hub": "sats-sensor-hub",
    "camera": "sats-camera",
    "controller": "sats-controller",
}


@dataclass
class CarOptions:
    """What ``sats-launch car`` was asked to do."""

    name: str
    params_file: str = ""
    role: str = ""
    """``leader``/``follower`` sets the controller's gps_mode; '' leaves the file's."""
    gps_mode: str = ""
    """The hub's gps_mode (auto/on/off); '' leaves the file's."""
    virtual_dir: str | None = None
    """Bench hardware in this folder ('' = a new temporary folder); None = the car's own."""
    processes: bool = False
    executor: str = ""
    """``events``/``single`` (``sats_car_ros.runtime``); '' = ``$SATS_EXECUTOR`` or events."""
    node_params: str = ""
    """A YAML file ``{sensor_hub|camera|controller: {name: value}}``: per-node overrides that
    win over the parameter file and the fleet's decisions (the simulator's cars use it)."""
    stop_on_eof: bool = False
    ros_args: list[str] = field(default_factory=list)
    """More ROS arguments for every node (after ``--ros-args``)."""
    env: dict[str, str] = field(default_factory=dict)
    """Extra environment (security) set before ROS starts."""


def node_overrides(opts: CarOptions) -> dict[str, dict[str, Any]]:
    """The fleet's decisions, per node; and the controller's ``params_file``: the car's file,
    applied at start-up (unknown keys named) and re-read on the station's update_param."""
    out: dict[str, dict[str, Any]] = {n: {} for n in NODES}
    if opts.params_file:
        out["controller"]["params_file"] = str(Path(opts.params_file).resolve())
    if opts.gps_mode:
        out["sensor_hub"]["gps_mode"] = opts.gps_mode
    if opts.role:
        out["controller"]["gps_mode"] = opts.role == "leader"
    return out


def _merge(*parts: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    merged: dict[str, dict[str, Any]] = {n: {} for n in NODES}
    for part in parts:
        for node, values in part.items():
            merged[node].update(values)
    return merged


def global_ros_args(opts: CarOptions) -> list[str]:
    args = ["--ros-args", "-r", f"__ns:=/{opts.name}"]
    if opts.params_file:
        args += ["--params-file", opts.params_file]
    if opts.ros_args:
        args += ["--ros-args", *opts.ros_args]
    return args


def ros_value(value: Any) -> str:
    """A value as ``-p name:=VALUE`` text, which ROS reads as YAML: a string that YAML would
    turn into something else (``on`` is a boolean there) is quoted."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        try:
            same = yaml.safe_load(value) == value
        except yaml.YAMLError:
            same = False
        if not same:
            return "'" + value.replace("'", "''") + "'"
    return str(value)


def say(text: str) -> None:
    print(f"sats-launch: {text}", flush=True)


def watch_stdin(on_eof: Any) -> None:
    def run() -> None:
        with contextlib.suppress(OSError, ValueError):
            while os.read(sys.stdin.fileno(), 4096):
                pass
        on_eof()

    threading.Thread(target=run, name="stop-on-eof", daemon=True).start()


def _check_params_file(path: str) -> str | None:
    if path and not Path(path).is_file():
        return f"--params-file {path}: no such file"
    return None


class NodeParamsError(ValueError):
    """A ``--node-params`` file that cannot be used; the message names the file."""


def check_node_params(path: str) -> str | None:
    """The one-line reason a ``--node-params`` file cannot be used, or None."""
    try:
        load_node_params(path)
    except NodeParamsError as err:
        return str(err)
    return None


def load_node_params(path: str) -> dict[str, dict[str, Any]]:
    """``--node-params FILE``: per-node parameter values (see ``CarOptions.node_params``)."""
    out: dict[str, dict[str, Any]] = {n: {} for n in NODES}
    if not path:
        return out
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as err:
        raise NodeParamsError(f"--node-params {path}: {' '.join(str(err).split())}") from None
    if not isinstance(data, dict):
        raise NodeParamsError(f"--node-params {path}: expected a mapping of node names")
    for node, values in data.items():
        if node not in NODES:
            raise NodeParamsError(
                f"--node-params {path}: {node!r} is not one of {', '.join(NODES)}"
            )
        if not isinstance(values, dict) or not all(isinstance(k, str) for k in values):
            raise NodeParamsError(f"--node-params {path}: {node}: expected name: value pairs")
        out[node].update(values)
    return out


def run_car(opts: CarOptions) -> int:
    problem = _check_params_file(opts.params_file)
    try:
        explicit = load_node_params(opts.node_params)
    except NodeParamsError as err:
        problem = problem or str(err)
    if problem:
        print(f"sats-launch: error: {problem}", file=sys.stderr)
        return 2
    os.environ.update(opts.env)
    if opts.executor:
        # Every node of the car, in this process or in the node processes it starts.
        os.environ[EXECUTOR_ENV] = opts.executor
    hardware: Any = None  # sats_launch.virtual.VirtualHardware
    try:
        if opts.virtual_dir is not None:
            # Only a bench car loads the simulator's boards.
            from sats_launch.virtual import VirtualHardware  # noqa: PLC0415

            folder = Path(opts.virtual_dir or tempfile.mkdtemp(prefix=f"sats-{opts.name}-"))
            hardware = VirtualHardware(folder, gps=opts.gps_mode != "off")
            say(f"{opts.name}: virtual hardware: {hardware.describe()}")
        overrides = _merge(node_overrides(opts), hardware.overrides() if hardware else {}, explicit)
        if opts.processes:
            return _run_processes(opts, overrides)
        # rclpy and the node classes only here: --processes and --help stay light.
        from sats_launch.inprocess import run_in_process  # noqa: PLC0415

        return run_in_process(opts, overrides)
    finally:
        if hardware is not None:
            hardware.close()


def process_children(
    opts: CarOptions, overrides: dict[str, dict[str, Any]], env: dict[str, str] | None = None
) -> list[Child]:
    """Three node processes; the controller stops first (stage 0), then the readers."""
    children = []
    for node in NODES:
        pargs = [a for k, v in overrides[node].items() for a in ("-p", f"{k}:={ros_value(v)}")]
        argv: Sequence[str] = [EXECUTABLES[node], *global_ros_args(opts), "--ros-args", *pargs]
        children.append(
            Child(
                name=f"{opts.name}/{node}",
                argv=argv,
                stage=0 if node == "controller" else 1,
                env=env,
            )
        )
    return children


def _run_processes(opts: CarOptions, overrides: dict[str, dict[str, Any]]) -> int:
    supervisor = Supervisor(process_children(opts, overrides))
    if opts.stop_on_eof:
        watch_stdin(lambda: supervisor.request_stop("end of input"))
    return supervisor.run()
