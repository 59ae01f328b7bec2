"""The ``sensor_hub`` node: Tiva C serial frames in, ``sensor_data``/``gps`` out, per car.

A reader thread blocks on the port, decodes what arrives and publishes each fresh frame at
once, stamped with the time of the read that completed it; the executor only runs the 1 Hz
diagnostics timer. A port that fails to open or vanishes is reported and retried every
``retry_period_s`` without the node dying; a frame older than ``max_age_s`` when it would be
published is dropped and counted, never published late, and nothing is ever published twice.

GPS: a GPS frame's fix goes out on ``gps`` at most every ``gps_period_s`` (0.1 s: the
original hub published every fifth GPS frame, 10 Hz at the Tiva C's 50 Hz; the controller's
high level and its GPS check run at 10 Hz), judged by the frames' stamps; ``sensor_data`` still
carries every frame. ``gps_period_s: 0`` publishes every GPS frame.

Clocks: stamps are ROS time (the node's clock); freshness and the link's rates are judged on
the steady clock on a car, on simulated time with ``use_sim_time`` (a simulated board sends on
simulated time, so a slow machine delays its frames in real time, never in simulated time).
On simulated time each read is a new instant: a read while the clock still shows the previous
read's stamp (a simulator wrote the step's frame after publishing its ``/clock``, which this
process has not applied yet) waits for the clock to move on, so every frame carries the time
of its step. The wait is bounded (``SIM_INSTANT_WAIT_S`` of real time): a previous stamp that
was late (a frame read after the clock had already moved past its step, as while a simulator
does not wait for this node) must not hold every later frame back by one step. Before the
first ``/clock`` there is no time at all: a frame read then waits for it (as long, at most),
and without it has no stamp and no age and is dropped (counted as stale, logged once); the
simulator sends again (``sats_sim.sil``: the first frame, with its ``/clock``, until every
controller has it). No simulated time passes before the first ``/clock``: a read's marks
taken before it count as taken at it.

Run: ``sats-sensor-hub --ros-args -r __ns:=/bb1 -p port:=/dev/ttyS5 -p gps_mode:=off``.
"""

from __future__ import annotations

import contextlib
import os
import select
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.time import Time

from sats_car_msgs.msg import GpsData, SensorData
from sats_car_ros import interfaces
from sats_car_ros.param_files import ParamFileError, check_node_overrides
from sats_car_ros.qos import DIAGNOSTICS_QOS, OVERRIDABLE, SENSOR_QOS, own_profile
from sats_car_ros.runtime import one_line, run_nodes
from sats_sensor_hub.config import (
    MAX_AGE_RANGE_S,
    PERFORMANCE_CAR_RANGE,
    RETRY_PERIOD_RANGE_S,
    STANDARD_BAUDS,
    ConfigError,
    HubConfig,
    gps_values,
    sensor_values,
)
from sats_sensor_hub.protocol import LAYOUTS, Frame, GpsMode, StreamDecoder
from sats_sensor_hub.reception import LinkMonitor, Read
from sats_sensor_hub.serial_port import OPEN_ERRORS, describe, open_port

NODE_NAME = "sensor_hub"

DIAGNOSTICS_PERIOD_S = 1.0
SIM_INSTANT_WAIT_S = 1.0
READ_CHUNK = 65536
GPS_PERIOD_S = 0.1  # the original's every fifth frame at 50 Hz
GPS_PERIOD_RANGE_S = (0.0, 10.0)
GPS_PERIOD_SLACK = 0.9  # a fix is due 90 % of a period after the last: a late frame is no skip


def _descriptor(description: str, **kwargs: Any) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=True, **kwargs)


def _float_range(bounds: tuple[float, float]) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)]


def declare_config(node: Node) -> HubConfig:
    """Declare every parameter (defaults, ranges, descriptions) and validate them together."""
    d = HubConfig()
    declared = {
        "port": (d.port, _descriptor("serial device of the Tiva C")),
        "baud": (
            d.baud,
            _descriptor(
                "UART rate, bits/s",
                additional_constraints="a standard rate: " + ", ".join(map(str, STANDARD_BAUDS)),
                integer_range=[IntegerRange(from_value=9600, to_value=4000000, step=0)],
            ),
        ),
        "gps_mode": (
            d.gps_mode.value,
            _descriptor(
                "frames accepted: auto (both, told apart by CRC), on (GPS only), off (no GPS)",
                additional_constraints="one of: auto, on, off (or true/false, as the original)",
                # YAML reads a bare on/off as a boolean; the 2016 files hold True/False.
                dynamic_typing=True,
            ),
        ),
        "layout": (
            d.layout,
            _descriptor("frame layout", additional_constraints="one of: " + ", ".join(LAYOUTS)),
        ),
        "performance_car": (
            d.performance_car,
            _descriptor(
                "factor on the wheel channels (0.8602 on the performance cars)",
                floating_point_range=_float_range(PERFORMANCE_CAR_RANGE),
            ),
        ),
        "wheel_sign": (
            d.wheel_sign,
            _descriptor(
                "sign on the wheel channels (-1: the encoders count backwards)",
                integer_range=[IntegerRange(from_value=-1, to_value=1, step=2)],
            ),
        ),
        "max_age_s": (
            d.max_age_s,
            _descriptor(
                "frames older than this are dropped, never published, s",
                floating_point_range=_float_range(MAX_AGE_RANGE_S),
            ),
        ),
        "retry_period_s": (
            d.retry_period_s,
            _descriptor(
                "wait between attempts to open a missing port, s",
                floating_point_range=_float_range(RETRY_PERIOD_RANGE_S),
            ),
        ),
        "frame_id": (d.frame_id, _descriptor("header.frame_id of the messages")),
    }
    for name, (default, descriptor) in declared.items():
        node.declare_parameter(name, default, descriptor)
    return HubConfig.from_mapping({name: node.get_parameter(name).value for name in declared})


def _read_available(ser: Any) -> bytes:
    """What the port holds, waiting up to its read timeout for the first byte (b"": none).

    One ``select`` and one ``os.read`` on the port's descriptor: pyserial's ``read(1)``,
    ``in_waiting`` and ``read(n)`` cost several times that in Python per frame, at 50 frames
    a second on the car's one core. A port without a descriptor is read through pyserial.
    """
    fileno = getattr(ser, "fileno", None)
    if fileno is None:
        data = ser.read(1)
        waiting = ser.in_waiting if data else 0
        return bytes(data + ser.read(waiting)) if waiting else bytes(data)
    fd = fileno()
    if not select.select([fd], [], [], ser.timeout)[0]:
        return b""
    data = os.read(fd, READ_CHUNK)
    if not data:  # readable but empty: the device went away (as pyserial reports it)
        raise OSError("device reports readiness to read but returned no data")
    return data


class SensorHubNode(Node):
    """One car's sensor hub: serial reader thread, publishers, 1 Hz diagnostics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config = declare_config(self)
        gps_period = self.declare_parameter(
            "gps_period_s",
            GPS_PERIOD_S,
            _descriptor(
                "a gps message at most this often, s (the original: every 5th frame, 10 Hz at "
                "50 Hz); 0 = every GPS frame",
                floating_point_range=_float_range(GPS_PERIOD_RANGE_S),
            ),
        ).value
        try:  # a key this node does not take (a typo, another node's): refused, named
            check_node_overrides(self, sys.argv)
        except ParamFileError as err:
            raise ConfigError(str(err)) from None
        cfg = self.config
        self.decoder = StreamDecoder(cfg.frame_layout, cfg.gps_mode)
        self.monitor = LinkMonitor(
            port=cfg.port,
            baud=cfg.baud,
            layout=cfg.layout,
            gps_mode=cfg.gps_mode.value,
            retry_period_s=cfg.retry_period_s,
        )
        # sensor_data and gps take QoS overrides at launch (sats_car_ros.qos).
        self._sensor_pub = self.create_publisher(
            SensorData,
            interfaces.SENSOR_DATA.name,
            own_profile(SENSOR_QOS),
            qos_overriding_options=OVERRIDABLE,
        )
        has_gps = cfg.frame_layout.gps is not None and cfg.gps_mode is not GpsMode.OFF
        self._gps_pub = (
            self.create_publisher(
                GpsData,
                interfaces.GPS.name,
                own_profile(SENSOR_QOS),
                qos_overriding_options=OVERRIDABLE,
            )
            if has_gps
            else None
        )
        self._diag_pub = self.create_publisher(
            DiagnosticArray, interfaces.DIAGNOSTICS.name, DIAGNOSTICS_QOS
        )
        # One message object each, refilled per frame: publish() serialises synchronously.
        self._sensor_msg = SensorData()
        self._sensor_msg.header.frame_id = cfg.frame_id
        self._gps_msg = GpsData()
        self._gps_msg.header.frame_id = cfg.frame_id
        self._wheel_scale = cfg.wheel_scale
        self._diag_name = f"{self.get_fully_qualified_name()}: Tiva C link"
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._last_stamp_ns = -1
        self._warned_no_clock = False
        self._gps_due_after_ns = round(float(gps_period) * GPS_PERIOD_SLACK * 1e9)
        self._last_gps_ns: int | None = None
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)
        self._stop = threading.Event()
        self._reader = threading.Thread(
            target=self._read_loop, name="sensor_hub-serial", daemon=True
        )
        self._reader.start()

    def now_s(self) -> float:
        """Seconds on the clock that judges freshness (see the module docstring)."""
        if self._sim_time:
            return self.get_clock().now().nanoseconds * 1e-9
        return time.monotonic()

    def _read_stamp(self) -> Time:
        """The stamp of a read: now, and on simulated time a new instant (module docstring)."""
        now = self.get_clock().now()
        deadline = time.monotonic() + SIM_INSTANT_WAIT_S
        while self._sim_time and now.nanoseconds <= self._last_stamp_ns:
            if self._stop.wait(0.0005) or not self.context.ok() or time.monotonic() > deadline:
                break
            now = self.get_clock().now()
        self._last_stamp_ns = now.nanoseconds
        return now

    def _wait_first_clock(self) -> int:
        """On simulated time: the clock now, waiting (``SIM_INSTANT_WAIT_S`` at most) for the
        first ``/clock`` if none has come (a simulator's frame may beat its time here)."""
        now = self.get_clock().now().nanoseconds
        deadline = time.monotonic() + SIM_INSTANT_WAIT_S
        while now == 0 and time.monotonic() < deadline:
            if self._stop.wait(0.001) or not self.context.ok():
                break
            now = self.get_clock().now().nanoseconds
        return now

    def destroy_node(self) -> None:
        self._stop.set()
        if self._reader.is_alive():
            self._reader.join(timeout=5.0)  # a read returns within its timeout, even loaded
        super().destroy_node()

    # -- serial side (reader thread) ---------------------------------------------------------

    def _read_loop(self) -> None:
        try:
            self._read_until_stopped()
        except Exception:
            # On SIGINT rclpy shuts the context down and destroy_node() takes the clock and
            # the publishers away while this thread may still be between two reads: what it
            # calls then fails, and that is the end of the node, not an error to report.
            if self._stop.is_set() or not self.context.ok():
                return
            raise

    def _read_until_stopped(self) -> None:
        cfg = self.config
        log = self.get_logger()
        ser: Any = None
        mark = self.now_s()  # every byte not yet read arrived after this
        while not self._stop.is_set():
            if ser is None:
                try:
                    ser = open_port(cfg.port, cfg.baud)
                except OPEN_ERRORS as exc:
                    reason = describe(exc)
                    if self.monitor.is_open or reason != self.monitor.last_error:
                        log.warning(
                            f"{cfg.port}: {reason}; retrying every {cfg.retry_period_s:g} s"
                        )
                    self.monitor.failed_open(reason)
                    self._stop.wait(cfg.retry_period_s)
                    continue
                # Bytes from before the loss belong to no frame of the new connection.
                self.decoder.reset()
                mark = self.now_s()
                self.monitor.opened(mark)
                log.info(f"{cfg.port} open at {cfg.baud} baud, gps_mode {cfg.gps_mode.value}")
            try:
                data = _read_available(ser)
                if not data:
                    mark = self.now_s()  # the read timed out: the port was drained
                    continue
                next_mark = self.now_s()
            except OPEN_ERRORS as exc:
                with_reason = describe(exc)
                log.warning(
                    f"{cfg.port} lost: {with_reason}; retrying every {cfg.retry_period_s:g} s"
                )
                self.monitor.lost(with_reason)
                ser = self._close(ser)
                self._stop.wait(cfg.retry_period_s)
                continue
            try:
                self._handle(data, mark, self.now_s())
            except Exception as exc:  # a bug here must not end the reading; it is reported
                if self._stop.is_set() or not self.context.ok():
                    break  # shutting down: the publishers are going away
                log.error(f"frame handling failed: {exc!r}")
                self.monitor.lost(f"internal error: {exc!r}")
                ser = self._close(ser)
                self._stop.wait(cfg.retry_period_s)
                continue
            mark = next_mark
        self._close(ser)

    @staticmethod
    def _close(ser: Any) -> None:
        if ser is not None:
            with contextlib.suppress(*OPEN_ERRORS):
                ser.close()

    def _handle(self, data: bytes, after_s: float, at_s: float) -> None:
        start = self.decoder.counters.bytes_received
        frames = self.decoder.feed(data)
        if not frames:
            return
        if self._sim_time:
            first_ns = self._wait_first_clock()
            if first_ns == 0:  # no time yet (module docstring): no stamp, no age
                for frame in frames:
                    self.monitor.frame(frame.values, 0.0, False)
                if not self._warned_no_clock:
                    self._warned_no_clock = True
                    self.get_logger().warning(
                        "simulated time and no /clock yet: frames are dropped until it comes"
                    )
                return
            # No simulated time passed before the first /clock: marks read before it (0)
            # stand for it. Left at 0, they would make a frame read just after the clock came
            # look a whole clock jump old, and drop it.
            after_s = after_s or first_ns * 1e-9
            at_s = at_s or first_ns * 1e-9
        stamp = self._read_stamp().to_msg()
        read = Read(start, start + len(data), after_s, at_s)
        max_age = self.config.max_age_s
        monitor = self.monitor
        for frame in frames:
            now = self.now_s()
            fresh = read.is_fresh(frame.end, now, max_age)
            monitor.frame(frame.values, now, fresh)
            if fresh:
                self._publish(frame, stamp)

    def _publish(self, frame: Frame, stamp: Any) -> None:
        (fd, fv, rd, rv, ld, lv, rgd, rgv) = sensor_values(frame, self._wheel_scale)
        msg = self._sensor_msg
        msg.header.stamp = stamp
        msg.front.distance = fd
        msg.front.velocity = fv
        msg.rear.distance = rd
        msg.rear.velocity = rv
        msg.left.distance = ld
        msg.left.velocity = lv
        msg.right.distance = rgd
        msg.right.velocity = rgv
        self._sensor_pub.publish(msg)
        if frame.gps and self._gps_pub is not None and self._gps_due(stamp):
            g = gps_values(frame)
            gps = self._gps_msg
            gps.header.stamp = stamp
            gps.ypr.x, gps.ypr.y, gps.ypr.z = g[0], g[1], g[2]
            gps.angular.x, gps.angular.y, gps.angular.z = g[3], g[4], g[5]
            gps.gps.x, gps.gps.y, gps.gps.z = g[6], g[7], g[8]
            gps.ned.x, gps.ned.y, gps.ned.z = g[9], g[10], g[11]
            gps.accel.x, gps.accel.y, gps.accel.z = g[12], g[13], g[14]
            self._gps_pub.publish(gps)

    def _gps_due(self, stamp: Any) -> bool:
        """Whether this GPS frame's fix goes out (``gps_period_s``, by the frames' stamps)."""
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        last = self._last_gps_ns
        if last is not None and ns - last < self._gps_due_after_ns:
            return False
        self._last_gps_ns = ns
        return True

    # -- diagnostics (executor) --------------------------------------------------------------

    def publish_diagnostics(self) -> None:
        report = self.monitor.status(self.decoder.counters.copy(), self.now_s())
        status = DiagnosticStatus(
            level=bytes((report.level,)),
            name=self._diag_name,
            message=report.message,
            hardware_id=self.config.port,
            values=[KeyValue(key=k, value=v) for k, v in report.values],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)


def _refusal(err: BaseException) -> str | None:
    """What ``sats-sensor-hub`` says of a configuration it cannot run (``runtime.run_nodes``)."""
    return f"error: {one_line(err)}" if isinstance(err, (ConfigError, ParameterException)) else None


def main(args: list[str] | None = None) -> int:
    return run_nodes("sats-sensor-hub", [SensorHubNode], args=args, refuse=_refusal)


if __name__ == "__main__":
    sys.exit(main())
