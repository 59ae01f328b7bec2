"""The ``camera`` node: camera blocks → ``camera/blocks`` (BlockInfo), counters → ``/diagnostics``.

A reader thread waits on the source (Pixy serial or OpenCV), estimates bearing and distance
(:class:`~sats_pixy.estimators.FrameEstimator`) and publishes one BlockInfo per frame itself,
as the sensor hub's reader does: a hand-over to the executor costs a wake-up per frame, and
the events executor the car runs on (``sats_car_ros.runtime``) takes no guard conditions.
When no frame has come for 1.5 camera periods (a Pixy that sees nothing sends nothing), it
publishes an empty BlockInfo every period instead, so the topic runs at the camera rate while
the source works. While the source is down it publishes nothing (the controller sees the
camera go stale), reports ERROR on ``/diagnostics`` and reopens it every second.

Stamps: a frame is stamped with the node's clock (ROS time; simulated time with
``use_sim_time``) once, when the reader thread takes it from the source, and the empty
messages (the executor's timer) with the same clock; each is stamped, estimated and published
under one lock, so the stamps never go back, whatever the load. (Stamping at publication with
that clock minus an age on the monotonic clock put two clocks' readings in one stamp: a
preemption between them moved the stamp by its length, out of order with the next frame's.)

On simulated time a frame taken while the clock still shows the previous frame's stamp waits
for the clock to move on (at most ``SIM_INSTANT_WAIT_S`` of real time), as the sensor hub's
reads do: a simulator writes a step's frame after publishing its ``/clock``, which this
process may not have applied yet. The first frame after a gap cannot tell a late clock from
a step without a frame, so its stamp may be a period early: on simulated time an empty
message comes after 2.5 periods without a frame (1.5 on a car), so that one early stamp never
makes an empty message appear between two frames.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.time import Time

from sats_car_msgs.msg import Block as BlockMsg
from sats_car_msgs.msg import BlockInfo
from sats_car_ros import interfaces
from sats_car_ros.param_files import ParamFileError, check_node_overrides
from sats_car_ros.qos import DIAGNOSTICS_QOS, OVERRIDABLE, own_profile
from sats_car_ros.qos import SENSOR_QOS as BLOCKS_QOS
from sats_car_ros.runtime import run_nodes

from .config import PARAMETERS, CameraConfig, ConfigError, ParameterSpec, load_config
from .estimators import FrameEstimate, FrameEstimator
from .sources import BlockSource, Frame, OpenCvSource, PixySerialSource, SourceError

DIAGNOSTICS_PERIOD_S = 1.0
REOPEN_PERIOD_S = 1.0
SIM_INSTANT_WAIT_S = 1.0
EMPTY_AFTER_PERIODS = 1.5  # no frame this long: an empty message (SIM_EMPTY_AFTER_PERIODS on sim)
SIM_EMPTY_AFTER_PERIODS = 2.5


def _descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    d = spec.default
    # Read once at start: refusing `ros2 param set` beats silently ignoring it.
    desc = ParameterDescriptor(description=spec.description, read_only=True)
    if isinstance(d, bool):
        desc.type = ParameterType.PARAMETER_BOOL
    elif isinstance(d, int):
        desc.type = ParameterType.PARAMETER_INTEGER
        if spec.low is not None and spec.high is not None:
            desc.integer_range = [
                IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)
            ]
    elif isinstance(d, float):
        desc.type = ParameterType.PARAMETER_DOUBLE
        if spec.low is not None and spec.high is not None:
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
            ]
    else:
        desc.type = ParameterType.PARAMETER_STRING
        if spec.choices:
            desc.additional_constraints = "one of: " + ", ".join(spec.choices)
    return desc


class NotInstalledError(ConfigError):
    """The configuration needs a package this Python does not have (OpenCV)."""


def make_source(config: CameraConfig) -> BlockSource:
    if config.source == "pixy":
        return PixySerialSource(config.pixy_port, config.pixy_baud, config.pixy_frame_gap)
    # A Pixy car need not load the detectors, nor have OpenCV (a car-role set-up has none).
    try:
        from .kcf import KcfPlateDetector  # noqa: PLC0415
        from .vision import ColorCodeDetector, VerticalEdgePlateDetector  # noqa: PLC0415
    except ImportError as err:
        raise NotInstalledError(
            f"source:=opencv needs OpenCV, which this Python cannot import ({err}); install "
            "it (.venv/bin/pip install -c requirements/constraints.txt "
            "opencv-python-headless) or use source:=pixy"
        ) from None

    detector: Any
    if config.opencv_detector == "vertical_edge":
        detector = VerticalEdgePlateDetector(signature=config.plate_signature)
    elif config.opencv_detector == "kcf":
        detector = KcfPlateDetector(signature=config.plate_signature)
    else:
        detector = ColorCodeDetector()
    return OpenCvSource(
        config.opencv_device, config.opencv_width, config.opencv_height, config.rate, detector
    )


def to_msg(estimate: FrameEstimate) -> BlockInfo:
    """A BlockInfo without its header."""
    msg = BlockInfo()
    msg.blocks = [
        BlockMsg(
            type=b.type,
            signature=b.signature,
            x=b.x,
            y=b.y,
            width=b.width,
            height=b.height,
            angle=b.angle,
        )
        for b in estimate.blocks
    ]
    msg.all_thetas = [float(t) for t in estimate.all_thetas]
    msg.target_found = estimate.target_found
    msg.target_index = estimate.target_index
    if estimate.target_found:
        msg.target = msg.blocks[estimate.target_index]
    msg.theta = float(estimate.theta)
    msg.distance = float(estimate.distance)
    msg.model = estimate.model if estimate.target_found else BlockInfo.MODEL_NONE
    msg.confidence = float(estimate.confidence)
    return msg


class CameraNode(Node):
    """See the module docstring. ``source`` replaces the configured one (tests, simulator)."""

    def __init__(self, source: BlockSource | None = None, **kwargs: Any) -> None:
        super().__init__("camera", **kwargs)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, _descriptor(spec))
        try:  # a key this node does not take (a typo, another node's): refused, named
            check_node_overrides(self, sys.argv)
        except ParamFileError as err:
            raise ConfigError(str(err)) from None
        self.config = load_config(
            {spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS}
        )
        self.estimator = FrameEstimator(self.config.estimator_settings())
        self.source = source or make_source(self.config)
        self._period = 1.0 / self.config.rate
        # camera/blocks takes QoS overrides at launch (sats_car_ros.qos).
        self._pub = self.create_publisher(
            BlockInfo,
            interfaces.CAMERA_BLOCKS.name,
            own_profile(BLOCKS_QOS),
            qos_overriding_options=OVERRIDABLE,
        )
        self._diag_pub = self.create_publisher(
            DiagnosticArray, interfaces.DIAGNOSTICS.name, DIAGNOSTICS_QOS
        )
        # Held while a message is stamped, estimated and published (module docstring).
        self._lock = threading.Lock()
        self._open = False
        self._error = ""
        self._stop = threading.Event()
        now = self._now_ns()
        self._last_frame_ns = now
        self._last_publish_ns = now
        self._published = {"published": 0, "published_empty": 0, "with_target": 0}
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._last_taken_ns = -1  # the stamp of the last frame taken
        self._publish_error = ""
        self._empty_after = SIM_EMPTY_AFTER_PERIODS if self._sim_time else EMPTY_AFTER_PERIODS
        self._last_counters: dict[str, int] = {}
        self._last_published_total = 0
        self.create_timer(self._period, self._watchdog)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self._reader = threading.Thread(target=self._read_loop, name="camera-reader", daemon=True)
        self._reader.start()

    # The reader thread: everything that may block on the device.
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            if not self._open:
                try:
                    self.source.open()
                except SourceError as exc:
                    with self._lock:
                        repeated = self._error == str(exc)
                    if not repeated:  # once per new reason, not every second
                        self.get_logger().error(f"{exc}; retrying every {REOPEN_PERIOD_S:g} s")
                    self._set_state(False, str(exc))
                    self._stop.wait(REOPEN_PERIOD_S)
                    continue
                self._set_state(True, "")
                self.get_logger().info(f"reading {self.source.description}")
            try:
                frame = self.source.read_frame(timeout=0.1)
            except SourceError as exc:
                self.get_logger().error(str(exc))
                self._close_source(str(exc))
                continue
            if frame is not None:
                self._wait_new_instant()
                self._take(frame)
        self._close_source("stopped")

    def _take(self, frame: Frame) -> None:
        """Stamp, estimate and publish one frame (reader thread)."""
        with self._lock:
            stamp = self.get_clock().now()
            self._last_taken_ns = stamp.nanoseconds
            try:
                self._publish(self.estimator.estimate(frame.blocks), stamp)
            except Exception as exc:  # shutting down, or a bug: reported once, reading goes on
                if not (self._stop.is_set() or not self.context.ok()) and (
                    self._publish_error != repr(exc)
                ):
                    self._publish_error = repr(exc)
                    self.get_logger().error(f"frame publication failed: {exc!r}")
                return
            self._last_frame_ns = stamp.nanoseconds

    def _set_state(self, is_open: bool, error: str) -> None:
        with self._lock:
            self._open = is_open
            self._error = error

    def _close_source(self, reason: str) -> None:
        self._set_state(False, reason)
        try:
            self.source.close()
        except Exception as exc:
            self.get_logger().warning(f"closing the source failed: {exc}")

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _wait_new_instant(self) -> None:
        """On simulated time: until the clock has moved past the last frame's (bounded)."""
        if not self._sim_time:
            return
        deadline = time.monotonic() + SIM_INSTANT_WAIT_S
        while self._now_ns() <= self._last_taken_ns and time.monotonic() < deadline:
            if self._stop.wait(0.0005):
                return

    # The executor's timer; it and the reader thread take turns under the lock.
    def _watchdog(self) -> None:
        period_ns = self._period * 1e9
        with self._lock:
            if not self._open:
                return
            now = self.get_clock().now()
            last_frame = max(self._last_frame_ns, self._last_taken_ns)
            if (
                now.nanoseconds - last_frame >= self._empty_after * period_ns
                and now.nanoseconds - self._last_publish_ns >= 0.9 * period_ns
            ):
                self._publish(self.estimator.estimate(()), now)
                self._published["published_empty"] += 1

    def _publish(self, estimate: FrameEstimate, stamp: Time) -> None:
        msg = to_msg(estimate)
        msg.header.stamp = stamp.to_msg()
        msg.header.frame_id = self.config.frame_id
        self._pub.publish(msg)
        self._last_publish_ns = max(self._last_publish_ns, stamp.nanoseconds)
        self._published["published"] += 1
        if estimate.target_found:
            self._published["with_target"] += 1

    def _publish_diagnostics(self) -> None:
        with self._lock:
            is_open, error = self._open, self._error
        counters = self.source.counters()
        previous, self._last_counters = self._last_counters, dict(counters)
        status = DiagnosticStatus()
        status.name = f"{self.get_fully_qualified_name()}: {self.config.source}"
        status.hardware_id = (
            self.config.pixy_port if self.config.source == "pixy" else self.config.opencv_device
        )

        def delta(key: str) -> int:
            return counters.get(key, 0) - previous.get(key, 0)

        if not is_open:
            status.level = DiagnosticStatus.ERROR
            status.message = error or "source not open"
        elif self.config.source == "pixy" and delta("bytes_received") and not delta("frames"):
            status.level = DiagnosticStatus.ERROR
            status.message = "bytes arrive but no valid frame: check pixy.baud and the wiring"
        elif delta("checksum_errors") or delta("resyncs"):
            status.level = DiagnosticStatus.WARN
            status.message = (
                f"{delta('checksum_errors')} checksum errors, {delta('resyncs')} resyncs "
                f"in the last {DIAGNOSTICS_PERIOD_S:g} s"
            )
        elif not delta("frames"):
            status.level = DiagnosticStatus.WARN
            status.message = "no frame in the last second (nothing in view?)"
        else:
            status.level = DiagnosticStatus.OK
            status.message = f"{delta('frames')} frames in the last {DIAGNOSTICS_PERIOD_S:g} s"
        values = {
            "source": self.source.description,
            "open": str(is_open).lower(),
            **{k: str(v) for k, v in counters.items()},
            **{k: str(v) for k, v in self._published.items()},
            "last_frame_age_s": f"{(self._now_ns() - self._last_frame_ns) * 1e-9:.3f}",
        }
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self._diag_pub.publish(array)

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=5.0)


def _refusal(err: BaseException) -> str | None:
    """What ``sats-camera`` says of a configuration it cannot run (``runtime.run_nodes``)."""
    if isinstance(err, NotInstalledError):
        return f"error: {err}"
    if isinstance(err, (ConfigError, ParameterException)):
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        return f"bad parameter: {reason}"
    return None


def main(args: list[str] | None = None) -> int:
    return run_nodes("sats-camera", [CameraNode], args=args, refuse=_refusal)


if __name__ == "__main__":
    sys.exit(main())
