"""The ``controller`` node of one car: the 50 Hz loop, its inputs, outputs and safety.

A thin shell around ``CarRuntime`` (``car_runtime.py``: the control core, the safety
supervisor, the input order, the command checks, missed ticks and the status values, shared
with the bag replay and the fast simulator): it converts messages to the runtime's plain
values and back, owns the timer, the parameters, the QoS, the PWM output, publishing and the
status signature, and nothing else.

Time: the car's logic runs on one clock, the steady clock on a car and ROS time when the node
runs with ``use_sim_time`` (the software-in-the-loop: the world publishes ``/clock``). The
50 Hz timer, the safety timeouts, the PWM watchdog, stale data, the GPS check and the alarm
holds all read it. Measurements are judged by their own header stamps (the time the hub or
the camera read them), converted to that clock, not by when a callback happened to run.

Run: ``sats-controller --ros-args -r __ns:=/bb1 --params-file bb1.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import UInt64MultiArray

from sats_car_msgs.msg import (
    BlockInfo,
    CarCommand,
    CarStatus,
    ControllerCommand,
    GpsData,
    KalmanData,
    MasterCommand,
    SensorData,
)
from sats_car_ros import interfaces
from sats_car_ros.alarms import alarm_names
from sats_car_ros.auth import PUSH_SIGNATURE, STATUS_FIELDS, PushVerifier, StatusSigner, load_key
from sats_car_ros.car_runtime import (
    NON_FINITE,
    CameraFrame,
    CarRuntime,
    RuntimeSettings,
    measurement_time,
    seconds,
    status_fields,
)
from sats_car_ros.control import Mode
from sats_car_ros.param_files import (
    ParamFileError,
    check_node_overrides,
    load_node_params,
    split_files,
)
from sats_car_ros.params import SPEC_BY_NAME, SPECS, ControllerConfig, ParamSpec, validate
from sats_car_ros.path import GeoPath
from sats_car_ros.pwm import PwmOutput
from sats_car_ros.qos import (
    COMMAND_QOS,  # noqa: F401 (re-exported: its old home)
    COMMAND_READER_QOS,
    DIAGNOSTICS_QOS,
    HEADING_INFO_QOS,
    OUTPUT_QOS,
    OVERRIDABLE,
    RECEIVED_QOS,
    SENSOR_READER_QOS,
    STATUS_QOS,
    own_profile,
)
from sats_car_ros.runtime import one_line, run_nodes
from sats_car_ros.safety import SafetyState, StopReason

# The profiles live in sats_car_ros.interfaces (and .qos); the old names stay importable from
# here while other code still does.
COMMAND_SUB_QOS = COMMAND_READER_QOS

DIAGNOSTICS_PERIOD_S = 1.0
# On simulated time only: what the controller has received, for the simulator's lockstep
# (sats_sim.sil), after every input and every tick: message counts (camera: frames with
# blocks), the newest /master stamp and the time of the newest tick, in RECEIVED_FIELDS order.
# Every field only grows, so the newest receipt says all: one is kept, and transient local
# hands it to a reader that matched late. That matters at start-up, where simulated time
# stands still and a tick happens once: a tick announced before the simulator's reader
# matched would otherwise be lost for good, and the world would wait for it forever.
RECEIVED_TOPIC = interfaces.RECEIVED.name
RECEIVED_FIELDS = (
    "sensor_data", "gps", "camera_blocks", "master", "car_command", "master_ns", "tick_ns",
)  # fmt: skip


def stamp_s(stamp: TimeMsg) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.low is not None and spec.high is not None:
        if isinstance(spec.default, bool | str):
            pass
        elif isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high))]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))
            ]
    return d


def load_param_file(path: str | Sequence[str], node_fqn: str = "controller") -> dict[str, Any]:
    """Validated controller parameters from one or more YAML files (``params_file``): the ROS 2
    form ``{node: {ros__parameters: {...}}}`` (the sections for ``node_fqn``) or a flat mapping.
    An unknown key, or a bad value, raises ValueError naming the key and the file."""
    files = split_files(path)
    values = load_node_params(files, node_fqn, SPEC_BY_NAME)
    try:
        return validate(values)
    except ValueError as err:
        raise ParamFileError(f"{', '.join(files)}: {err}") from None


def heading_info(distance_m: float, theta_deg: float, yaw_deg: float) -> tuple[float, float, float]:
    """The original's ``heading_info`` of the GPS leader, every high-level step: x = distance
    to the goal point (m), y = the goal's bearing from north and z = theta (goal bearing minus
    heading), both in degrees as the original computed them: ``wrapTo180(angle*180/3.14)``
    (3.14, not pi: 0.05 % above true degrees, kept so that old plots and new ones agree)."""
    theta_rad = math.radians(theta_deg)
    bearing_rad = math.atan2(
        math.sin(theta_rad + math.radians(yaw_deg)), math.cos(theta_rad + math.radians(yaw_deg))
    )

    def wrap_to_180(deg: float) -> float:
        return (deg + 180.0) % 360.0 - 180.0

    return (
        distance_m,
        wrap_to_180(bearing_rad * 180.0 / 3.14),
        wrap_to_180(theta_rad * 180.0 / 3.14),
    )


# CarCommand carries the core's Mode field for field, under the same names (after its header).
MODE_FIELDS = tuple(f.name for f in dataclasses.fields(Mode))


def command_mode(msg: CarCommand) -> Mode:
    """A ``car_command`` as the core's ``Mode``."""
    return Mode(**{name: getattr(msg, name) for name in MODE_FIELDS})


def camera_frame(msg: BlockInfo) -> CameraFrame:
    """A ``camera/blocks`` frame as the runtime's ``CameraFrame``."""
    return CameraFrame(
        all_thetas_deg=list(msg.all_thetas),
        target_found=msg.target_found,
        distance_m=msg.distance,
        confidence=msg.confidence,
        theta_deg=msg.theta,
        target_height_px=float(msg.target.height),
        block_heights_px=[float(b.height) for b in msg.blocks],
    )


class ControllerNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", **kwargs)
        # One clock for the car's logic (module docstring): steady on a car, so that a step of
        # the system clock never looks like a stall; ROS time (from /clock) when simulated.
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._car_clock = self.get_clock() if self._sim_time else steady
        from_files = self._declare_params_file()
        self.declare_parameter(
            PUSH_SIGNATURE,
            "",
            ParameterDescriptor(
                description="the station's signature of the parameter change it comes with "
                "(set by a push; with a command key no change is taken without it)"
            ),
        )
        for spec in SPECS:
            self.declare_parameter(
                spec.name, from_files.get(spec.name, spec.default), _descriptor(spec)
            )
        check_node_overrides(self, sys.argv)  # a key nobody declares: refused, named
        config = ControllerConfig.from_values(self._current_values())
        # A key that is configured but unusable stops the start: never fail open.
        key = load_key(config.command_key_file)
        self._car = self.get_namespace().strip("/") or "car"
        window = float(self.get_parameter("command_window").value)
        self.runtime = CarRuntime(
            config, self._load_path(config.path_file), RuntimeSettings(self._car, key, window)
        )
        self.core = self.runtime.core
        self._setup_authentication(key, window)
        self.get_logger().info(
            "car_command, /master, parameter and status authentication: "
            + ("on (HMAC-SHA256, sessions, sequence numbers)" if key else "off (no key configured)")
        )
        self.safety = self.runtime.safety
        self.pwm = PwmOutput(config.pwm_root, init=config.pwm_init)

        # The outputs and the sensor readers take QoS overrides at launch (sats_car_ros.qos):
        # read-only parameters declared as each is created, before the car's own parameters
        # are guarded (the callback below judges the car's, a push or a file).
        over = {"qos_overriding_options": OVERRIDABLE}
        self.pub_command = self.create_publisher(
            ControllerCommand, interfaces.CONTROLLER_COMMAND.name, own_profile(OUTPUT_QOS), **over
        )
        self.pub_kalman = self.create_publisher(
            KalmanData, interfaces.KALMAN_DATA.name, own_profile(OUTPUT_QOS), **over
        )
        self.pub_heading = self.create_publisher(
            Point32, interfaces.HEADING_INFO.name, HEADING_INFO_QOS
        )
        self.pub_status = self.create_publisher(
            CarStatus, interfaces.STATUS.name, own_profile(STATUS_QOS), **over
        )
        self.pub_diag = self.create_publisher(
            DiagnosticArray, interfaces.DIAGNOSTICS.name, DIAGNOSTICS_QOS
        )
        self.create_subscription(
            SensorData,
            interfaces.SENSOR_DATA.name,
            self._on_sensor,
            own_profile(SENSOR_READER_QOS),
            **over,
        )
        self.create_subscription(
            GpsData, interfaces.GPS.name, self._on_gps, own_profile(SENSOR_READER_QOS), **over
        )
        self.create_subscription(
            BlockInfo,
            interfaces.CAMERA_BLOCKS.name,
            self._on_camera,
            own_profile(SENSOR_READER_QOS),
            **over,
        )
        self.create_subscription(
            CarCommand, interfaces.CAR_COMMAND.name, self._on_car_command, COMMAND_READER_QOS
        )
        self.create_subscription(
            MasterCommand, interfaces.MASTER.name, self._on_master, COMMAND_READER_QOS
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._unstamped = 0  # inputs without a header stamp: judged by their arrival instead
        self._received = [0] * len(RECEIVED_FIELDS)
        self.pub_received = (
            self.create_publisher(UInt64MultiArray, RECEIVED_TOPIC, RECEIVED_QOS)
            if self._sim_time
            else None
        )
        self._rejected_params = 0
        self._last_diag_s = -math.inf
        self._overrun_neutral = False

        self._timer = self.create_timer(config.dt_s, self._tick, clock=self._car_clock)
        self._stop_watchdog = threading.Event()
        self._watchdog = threading.Thread(target=self._watch_loop, name="pwm-watchdog", daemon=True)
        self._watchdog.start()

    # Authentication -----------------------------------------------------------------------

    def _setup_authentication(self, key: bytes | None, window: float) -> None:
        """With a key: the replay window on the ROS clock for commands, /master and pushes
        (the runtime judges the first two on the ROS time given with each), parameter
        changes only from the station's signed push, and a signed status."""
        # The station stamps on its ROS clock: the system clock, or simulated time. Not
        # get_clock(): on a car that returns the steady clock (rclpy keeps its clock in
        # Node._clock, which __init__ sets to the car's clock).
        wall = self._clock if self._sim_time else Clock(clock_type=ClockType.SYSTEM_TIME)

        def ros_ns() -> int:
            return int(wall.now().nanoseconds)

        self._ros_ns = ros_ns

        self.pushes = PushVerifier(key, self._car)
        self.pushes.clock_ns = ros_ns
        self.pushes.freshness.window_s = window
        self._status_signer = (
            StatusSigner(key, self._car, secrets.token_hex(4), time.time_ns()) if key else None
        )
        self._internal_set = False  # the node's own update_param re-read
        self._file_dirs = self._allowed_dirs()

    def _allowed_dirs(self) -> list[Path]:
        """The folders a running car takes file parameters from: ``file_dirs``, else the
        folders of the files it started with (path, parameter and key files)."""
        configured = split_files(str(self.get_parameter("file_dirs").value or ""))
        if configured:
            return [Path(d).expanduser().resolve() for d in configured]
        started = [
            str(self.get_parameter(n).value or "") for n in ("path_file", "command_key_file")
        ]
        value = self.get_parameter("params_file").value
        started += split_files(value) if isinstance(value, str | list | tuple) else []
        return list(dict.fromkeys(Path(f).expanduser().resolve().parent for f in started if f))

    def _file_refusal(self, changes: dict[str, Any]) -> str:
        """Why a change of ``path_file``/``params_file`` names a file outside the configured
        folders ('' when it does not). Says nothing about the file itself (not even whether it
        exists): a refusal must not become a way to read or probe the car's files."""
        for name in ("path_file", "params_file"):
            if name not in changes:
                continue
            value = changes[name]
            files = split_files(value) if isinstance(value, str | list | tuple) else [str(value)]
            for f in files:
                path = Path(f).expanduser().resolve()
                if not any(path.is_relative_to(d) for d in self._file_dirs):
                    dirs = ", ".join(str(d) for d in self._file_dirs) or "none"
                    return (
                        f"{name}: only files in the configured folders ({dirs}; file_dirs) "
                        "are taken by a running car"
                    )
        return ""

    def _push_refusal(self, signature: str, changes: dict[str, Any]) -> str:
        """With a key: why a parameter change is not the station's signed push ('' when it
        is). Without a key every change may come from anyone (the original's behaviour)."""
        if self._internal_set or not self.pushes.enabled:
            return ""
        if self.pushes.check(signature, changes, self.now_s()):
            return ""
        return (
            "refused: with a command key this car takes parameter changes only from the "
            f"station's signed push ({self.pushes.last_reason})"
        )

    # Parameters ---------------------------------------------------------------------------

    def _declare_params_file(self) -> dict[str, Any]:
        """``params_file`` (one path, several comma-separated, or a list) applied at start-up:
        its values become the defaults, so a value given on the command line (``-p``,
        ``--params-file``) still wins. An unknown key or a bad value stops the start."""
        value = self.declare_parameter(
            "params_file",
            "",
            ParameterDescriptor(
                description="YAML file(s) applied at start-up and re-read on /master "
                "update_param (comma-separated or a list; '' = none)",
                dynamic_typing=True,
            ),
        ).value
        files = split_files(value) if isinstance(value, str | list | tuple) else []
        return load_param_file(files, self.get_fully_qualified_name()) if files else {}

    def _current_values(self) -> dict[str, Any]:
        return {s.name: self.get_parameter(s.name).value for s in SPECS}

    def _load_path(self, path_file: str) -> GeoPath | None:
        return GeoPath.from_csv(path_file) if path_file else None

    def _on_set_parameters(self, params: Sequence[Parameter]) -> SetParametersResult:
        """Validate the whole change, then swap the configuration in one step (or not at all).

        With a command key only the station's signed push is taken (``push_signature``);
        file parameters only name files in the configured folders (``file_dirs``)."""
        signature = ""
        signed: dict[str, Any] = {}
        for p in params:
            if p.name == PUSH_SIGNATURE:
                signature = str(p.value or "")
            else:
                signed[p.name] = p.value
        refusal = self._push_refusal(signature, signed) or (
            "" if self._internal_set else self._file_refusal(signed)
        )
        if refusal:
            self._rejected_params += 1
            self.get_logger().error(
                f"parameter change refused: {refusal}", throttle_duration_sec=1.0
            )
            return SetParametersResult(successful=False, reason=refusal)
        changes = {k: v for k, v in signed.items() if k != "params_file"}
        try:
            validate(changes)
            values = self._current_values()
            values.update(changes)
            config = ControllerConfig.from_values(values)
            path = self._load_path(config.path_file) if "path_file" in changes else None
        except (ValueError, OSError) as err:
            self._rejected_params += 1
            return SetParametersResult(successful=False, reason=str(err))
        # The executor runs callbacks one at a time: the next tick sees all of it or none.
        self.runtime.reconfigure(config, path if "path_file" in changes else self.core.path)
        return SetParametersResult(successful=True)

    def _update_from_file(self) -> None:
        files = split_files(self.get_parameter("params_file").value or "")
        try:
            values = load_param_file(files, self.get_fully_qualified_name()) if files else {}
        except (ValueError, OSError) as err:
            self._rejected_params += 1
            self.get_logger().error(f"update_param rejected, nothing applied: {err}")
            return
        current = self._current_values()
        restart = sorted(
            k for k, v in values.items() if SPEC_BY_NAME[k].read_only and v != current[k]
        )
        if restart:
            self.get_logger().warning(
                f"update_param: {', '.join(restart)} changed in {', '.join(files)} but take "
                "effect only after a restart (read-only)"
            )
        # The car's own file (update_param comes on an authentic /master only): no push
        # signature, no folder rule for what it sets.
        self._internal_set = True
        try:
            result = self.set_parameters_atomically(
                [Parameter(k, value=v) for k, v in values.items() if not SPEC_BY_NAME[k].read_only]
            )
        finally:
            self._internal_set = False
        if not result.successful:
            self.get_logger().error(f"update_param rejected: {result.reason}")
        elif not values:
            self.runtime.reconfigure(self.core.config, self.core.path)

    # Time ---------------------------------------------------------------------------------

    def now_s(self) -> float:
        """The car's clock, seconds (steady on a car, simulated time in the simulator)."""
        return seconds(self._car_clock.now().nanoseconds)

    def _measured_s(self, stamp: TimeMsg) -> float:
        """When a stamped input was measured, on the car's clock (see ``measurement_time``)."""
        if self._sim_time:
            car_now = ros_now = self.now_s()
        else:
            # Read the steady clock on both sides of the ROS clock: a preemption between two
            # reads of different clocks would otherwise shift the result by its length.
            for _ in range(3):
                before = self.now_s()
                ros_now = seconds(self.get_clock().now().nanoseconds)
                car_now = self.now_s()
                if car_now - before < 1e-3:
                    break
        measured = measurement_time(stamp_s(stamp), ros_now, car_now)
        if measured is None:
            self._unstamped += 1
            return car_now
        return measured

    def _count(self, field: int, stamp: TimeMsg | None = None) -> None:
        """On simulated time: publish what has been received (the simulator's lockstep)."""
        if self.pub_received is None:
            return
        self._received[field] += 1
        if stamp is not None:
            ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            self._received[5] = max(self._received[5], ns)
        self.pub_received.publish(UInt64MultiArray(data=self._received))

    # Inputs -------------------------------------------------------------------------------

    # Measurements wait for the next tick, which applies them in one order (CarRuntime).

    def _on_sensor(self, msg: SensorData) -> None:
        measured = self._measured_s(msg.header.stamp)
        self.runtime.on_sensor(msg.left.velocity, msg.right.velocity, msg.front.distance, measured)
        self._count(0)

    def _on_gps(self, msg: GpsData) -> None:
        measured = self._measured_s(msg.header.stamp)
        self.runtime.on_gps(msg.gps.x, msg.gps.y, msg.ypr.x, measured)
        self._count(1)

    def _on_camera(self, msg: BlockInfo) -> None:
        self.runtime.on_camera(camera_frame(msg), self._measured_s(msg.header.stamp))
        if msg.blocks:
            self._count(2)

    def _on_car_command(self, msg: CarCommand) -> None:
        now, ros_ns = self.now_s(), self._ros_ns()
        self._count(4)
        result = self.runtime.on_command(command_mode(msg), msg.header.frame_id, now, ros_ns)
        if result.accepted:
            return
        if result.reason == NON_FINITE:
            # Rate-limited like the forgeries' line: a flood of them is counted, not logged.
            self.get_logger().error(
                "car_command with non-finite values rejected", throttle_duration_sec=1.0
            )
        else:
            self.get_logger().error(
                f"car_command rejected ({result.reason}): forged, replayed or for another car",
                throttle_duration_sec=1.0,
            )

    def _on_master(self, msg: MasterCommand) -> None:
        now, ros_ns = self.now_s(), self._ros_ns()
        self._count(3, msg.header.stamp)
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        decision = self.runtime.on_master(
            msg.header.frame_id, msg.master_on, msg.update_param, stamp_ns, now, ros_ns
        )
        if decision.reason:
            self.get_logger().error(
                f"/master {'e-stop obeyed but' if decision.heartbeat else 'ignored:'} not "
                f"authentic ({decision.reason})",
                throttle_duration_sec=1.0,
            )
        if decision.heartbeat and decision.update_param:
            self._update_from_file()

    # The loop -----------------------------------------------------------------------------

    def _tick(self) -> None:
        try:
            self._tick_body()
        except Exception as err:  # any bug must stop the car, not keep it going
            self.runtime.fault(f"controller error: {type(err).__name__}: {err}")
            self.pwm.neutral()
            self.get_logger().error(
                f"control tick failed, car stopped and latched: {err!r}", throttle_duration_sec=5
            )

    def _tick_body(self) -> None:
        started = time.perf_counter()
        now = self.now_s()
        result = self.runtime.tick(now)
        out, state = result.output, result.state
        self.pwm.write(out.pwm_out_l, out.pwm_out_r)
        self._overrun_neutral = False

        # On simulated time the stamp is the tick's own time: the simulator waits for it.
        stamp = self.get_clock().now().to_msg()
        cmd = ControllerCommand()
        cmd.header.stamp = stamp
        cmd.header.frame_id = self._car
        cmd.accel, cmd.vel, cmd.curvature = out.accel, out.vel, out.curvature
        cmd.vel_l, cmd.vel_r, cmd.pwm_l, cmd.pwm_r = out.vel_l, out.vel_r, out.pwm_l, out.pwm_r
        self.pub_command.publish(cmd)
        if out.high_level_ran and not self.core.config.gps_mode:
            self._publish_kalman(stamp)
        if out.high_level_ran and self.core.config.gps_mode:
            self._publish_heading_info()

        self.runtime.tick_took((time.perf_counter() - started) * 1e3)
        if result.status_due:
            self._publish_status(stamp, now)
        if now - self._last_diag_s >= DIAGNOSTICS_PERIOD_S:
            self._last_diag_s = now
            self._publish_diagnostics(stamp, state)
        if self.pub_received is not None:  # the tick is done: its PWM is in the folder
            self._received[6] = stamp.sec * 1_000_000_000 + stamp.nanosec
            self.pub_received.publish(UInt64MultiArray(data=self._received))

    def _publish_heading_info(self) -> None:
        hl = self.core.high_level
        yaw = self.runtime.last_yaw_deg
        if math.isfinite(hl.distance_m) and math.isfinite(yaw):
            x, y, z = heading_info(hl.distance_m, hl.theta_deg, yaw)
            self.pub_heading.publish(Point32(x=x, y=y, z=z))

    def _publish_kalman(self, stamp: Any) -> None:
        ekf = self.core.ekf
        k = KalmanData()
        k.header.stamp = stamp
        k.header.frame_id = self._car
        k.r, k.rdot = ekf.range_m, ekf.range_rate_mps
        k.theta, k.thetadot = ekf.bearing_deg, ekf.bearing_rate_degps
        k.covariance = ekf.covariance_row_major()
        self.pub_kalman.publish(k)

    def _publish_status(self, stamp: Any, now: float) -> None:
        s = CarStatus()
        s.header.stamp = stamp
        s.header.frame_id = self._car
        for name, value in status_fields(self.runtime.status(now)).items():
            setattr(s, name, value)
        if self._status_signer is not None:
            fields = {name: getattr(s, name) for name, _ in STATUS_FIELDS}
            fields["stop_detail"] = s.stop_detail
            # Stamped on the ROS clock the station judges it by (the header stamp is the
            # car's clock).
            s.header.frame_id = self._status_signer.sign(fields, self._ros_ns())
        self.pub_status.publish(s)

    def _publish_diagnostics(self, stamp: Any, state: SafetyState) -> None:
        status = DiagnosticStatus()
        status.name = f"{self._car}/controller"
        status.hardware_id = self._car
        if state.reason in (StopReason.FAULT, StopReason.LOOP_OVERRUN):
            status.level = DiagnosticStatus.ERROR
        elif not state.allowed:
            status.level = DiagnosticStatus.WARN
        else:
            status.level = DiagnosticStatus.OK
        status.message = "armed" if state.allowed else f"stopped: {state.detail}"
        durations = sorted(self.runtime.durations_ms)
        p50 = durations[len(durations) // 2] if durations else 0.0
        values = {
            "ticks": self.runtime.ticks,
            "missed_ticks": self.runtime.missed_total,
            "tick_ms_p50": round(p50, 4),
            "tick_ms_max": round(durations[-1], 4) if durations else 0.0,
            "pwm_write_failures": self.pwm.failures,
            "rejected_commands": self._rejected_params + self.runtime.non_finite_commands,
            "stop_reason": state.reason.name,
            "alarms": ",".join(alarm_names(self.core.alarms(self.now_s()))) or "none",
            "lidar_trusted": self.core.high_level.lidar_trusted,
            "command_auth": "on" if self.core.commands.enabled else "off",
            "commands_accepted": self.core.commands.accepted,
            **{f"commands_rejected_{k}": v for k, v in self.core.commands.rejected.items()},
            "master_accepted": self.core.master.accepted,
            "master_forged_stops_obeyed": self.core.master.forged_stops,
            **{f"master_rejected_{k}": v for k, v in self.core.master.rejected.items()},
            "params_accepted": self.pushes.accepted,
            **{f"params_rejected_{k}": v for k, v in self.pushes.rejected.items()},
            "blind_stop": self.core.blind.reason or "no",
            "camera_trusted": self.core.high_level.camera_trusted,
            "simulated": self.get_parameter("simulated").value,
            "clock": "simulated (use_sim_time)" if self._sim_time else "steady",
            "unstamped_inputs": self._unstamped,
            **{f"alarm_episodes_{k}": v for k, v in self.core.integrity.counts.items()},
        }
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = stamp
        array.status = [status]
        self.pub_diag.publish(array)

    # Independent path to neutral -----------------------------------------------------------

    def _watch_loop(self) -> None:
        """If the loop stops ticking (a blocked callback, a stuck executor), write neutral.

        Runs in its own thread so that it works exactly when the executor does not. It polls
        in real time but measures on the car's clock: on a car the steady clock; on simulated
        time the simulated clock, because simulated time that stands still (a paused or slow
        simulator) is no stuck loop, while simulated time that runs on without ticks is one
        (the world moves the car on the PWM held).
        """
        while not self._stop_watchdog.wait(self.core.config.dt_s):
            if self.runtime.stalled(self.now_s()) and not self._overrun_neutral:
                self.pwm.neutral()
                self._overrun_neutral = True
                self.runtime.on_stall()

    def close(self) -> None:
        """Neutral PWM before anything else goes away (``runtime.run_nodes`` calls it first)."""
        self._stop_watchdog.set()
        self.pwm.neutral()
        self.pwm.close()


def _refusal(err: BaseException) -> str | None:
    """A parameter file the car cannot use: one line, and no car that half-started."""
    return f"error: {one_line(err)}" if isinstance(err, ParamFileError) else None


def main(args: list[str] | None = None) -> int:
    return run_nodes("sats-controller", [ControllerNode], args=args, refuse=_refusal)


if __name__ == "__main__":
    sys.exit(main())
