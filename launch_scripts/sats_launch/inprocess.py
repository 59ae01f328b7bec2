"""One car's three nodes in this process, spun by one executor (see ``sats_launch.car``)."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter

from sats_car_ros import stop_request
from sats_car_ros.controller_node import ControllerNode
from sats_car_ros.pwm import PwmError
from sats_car_ros.runtime import make_executor, spin
from sats_launch.car import CarOptions, global_ros_args, say, watch_stdin
from sats_pixy.config import ConfigError as CameraConfigError
from sats_pixy.node import CameraNode
from sats_sensor_hub.config import ConfigError as HubConfigError
from sats_sensor_hub.node import SensorHubNode


def run_in_process(opts: CarOptions, overrides: dict[str, dict[str, Any]]) -> int:
    def params(node: str) -> list[Parameter]:
        return [Parameter(k, value=v) for k, v in overrides[node].items()]

    # A signal ends the spin at a safe point (sats_car_ros.stop_request), never mid-callback.
    stop = stop_request.init(["sats-launch", *global_ros_args(opts)])
    controller: ControllerNode | None = None
    hub: SensorHubNode | None = None
    camera: CameraNode | None = None
    executor: Any = None
    code = 0
    try:
        try:
            # The controller first: it opens the PWM and writes neutral before anything moves.
            controller = ControllerNode(parameter_overrides=params("controller"))
            hub = SensorHubNode(parameter_overrides=params("sensor_hub"))
            camera = CameraNode(parameter_overrides=params("camera"))
        except (
            CameraConfigError,
            HubConfigError,
            ParameterException,
            PwmError,
            ValueError,
            OSError,
        ) as err:
            reason = " ".join(str(err).split()) or type(err).__name__
            print(f"sats-launch: error: {opts.name}: {reason}", file=sys.stderr)
            return 2
        executor = make_executor(opts.executor or None)
        for node in (controller, hub, camera):
            executor.add_node(node)
        if opts.stop_on_eof:
            watch_stdin(lambda: os.kill(os.getpid(), signal.SIGTERM))
        say(
            f"{opts.name}: running sensor_hub, camera, controller in one process "
            f"(pid {os.getpid()}, one {type(executor).__name__})"
        )
        spin(executor, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as err:
        # A signal's shutdown can race the executor's wait (rclpy raises RCLError then, not
        # ExternalShutdownException): a normal stop. Otherwise a node's callback raised.
        if rclpy.ok():
            print(f"sats-launch: error: {opts.name}: {type(err).__name__}: {err}", file=sys.stderr)
            code = 1
    finally:
        # Neutral PWM before anything else goes away; then the readers.
        if controller is not None:
            controller.shutdown()
        if camera is not None:
            camera.close()
        if executor is not None:  # its callbacks go before the nodes' entities
            executor.shutdown(timeout_sec=1.0)
        for node in (camera, hub, controller):
            if node is not None:
                with contextlib.suppress(Exception):
                    node.destroy_node()
        rclpy.try_shutdown()
        if controller is not None:
            say(f"{opts.name}: stopped, PWM neutral")
    return code
