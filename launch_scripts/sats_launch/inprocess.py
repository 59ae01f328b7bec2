"""One car's three nodes in this process, spun by one executor (see ``sats_launch.car``)."""

from __future__ import annotations

import os
import signal
from typing import Any

from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from sats_car_ros.controller_node import ControllerNode
from sats_car_ros.pwm import PwmError
from sats_car_ros.runtime import one_line, run_nodes
from sats_launch.car import CarOptions, global_ros_args, say, watch_stdin
from sats_pixy.config import ConfigError as CameraConfigError
from sats_pixy.node import CameraNode
from sats_sensor_hub.config import ConfigError as HubConfigError
from sats_sensor_hub.node import SensorHubNode


def run_in_process(opts: CarOptions, overrides: dict[str, dict[str, Any]]) -> int:
    def params(node: str) -> list[Parameter]:
        return [Parameter(k, value=v) for k, v in overrides[node].items()]

    def refuse(err: BaseException) -> str | None:
        if isinstance(err, REFUSED):
            return f"error: {opts.name}: {one_line(err)}"
        return None

    def started(executor: Any) -> None:
        if opts.stop_on_eof:
            watch_stdin(lambda: os.kill(os.getpid(), signal.SIGTERM))
        say(
            f"{opts.name}: running sensor_hub, camera, controller in one process "
            f"(pid {os.getpid()}, one {type(executor).__name__})"
        )

    made: list[str] = []

    def controller() -> ControllerNode:
        node = ControllerNode(parameter_overrides=params("controller"))
        made.append("controller")
        return node

    # The controller first: it opens the PWM and writes neutral before anything moves, and
    # its close() comes first (neutral PWM before anything else goes away).
    code = run_nodes(
        "sats-launch",
        [
            controller,
            lambda: SensorHubNode(parameter_overrides=params("sensor_hub")),
            lambda: CameraNode(parameter_overrides=params("camera")),
        ],
        args=["sats-launch", *global_ros_args(opts)],
        refuse=refuse,
        executor=opts.executor or None,
        before_spin=started,
    )
    if made:
        say(f"{opts.name}: stopped, PWM neutral")
    return code


# A configuration the car cannot run: one line, exit code 2.
REFUSED = (CameraConfigError, HubConfigError, ParameterException, PwmError, ValueError, OSError)
