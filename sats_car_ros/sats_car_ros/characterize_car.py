"""``sats-characterize --car``: the step programme run on a car over ROS 2 (``CarRun``).

The car must be armed by the station (``/master`` master_on false → true); this tool does not
arm it. It commands PWM mode on ``car_command``, records ``sensor_data`` and watches ``status``;
neutral, then an all-off command, are sent on every exit path. The fit of what it records is
``motor_fit``; the CLI (``characterize``) imports this module only for ``--car``, so the fit
and ``--sim`` run without ROS.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from sats_car_ros import interfaces
from sats_car_ros.motor_fit import (
    DEFAULT_MIN_SPEED,
    PROG,
    CharacterisationError,
    Recording,
    StepProgramme,
    esc_pwm,
    sample_times,
    stamps_unusable,
)
from sats_car_ros.qos import COMMAND_QOS, profile
from sats_car_ros.stop_request import StopRequest


def command_topic(car: str) -> str:
    return interfaces.CAR_COMMAND.on(car)


def sensor_topic(car: str) -> str:
    return interfaces.SENSOR_DATA.on(car)


def status_topic(car: str) -> str:
    return interfaces.STATUS.on(car)


def _msgs() -> Any:
    """``sats_car_msgs.msg``, untyped to mypy (the generated modules carry no stubs)."""
    return importlib.import_module("sats_car_msgs.msg")


def make_pwm_command(pwm_l: float, pwm_r: float, *, car: str, stamp: Any = None) -> Any:
    """A PWM-mode ``CarCommand`` (high and low level off) for ``car``; ``stamp`` a Time msg."""
    msg = _msgs().CarCommand()
    msg.header.frame_id = car
    if stamp is not None:
        msg.header.stamp = stamp
    msg.hl_active = False
    msg.hl_atk_mode = False
    msg.ll_active = False
    msg.vel_mode = False
    msg.pwm_mode = True
    msg.pwm_l = float(pwm_l)
    msg.pwm_r = float(pwm_r)
    return msg


def make_idle_command(*, car: str, stamp: Any = None) -> Any:
    """The command left behind at the end: every mode off, PWM zero."""
    msg = make_pwm_command(0.0, 0.0, car=car, stamp=stamp)
    msg.pwm_mode = False
    return msg


@dataclass
class CarRunOptions:
    sensor_timeout_s: float = 5.0
    wait_armed: bool = True
    arm_timeout_s: float = 30.0
    publish_rate_hz: float = 20.0
    still_after_s: float = 2.0
    """Abort when the wheels have not moved this long into the first step."""
    controller_deadband: tuple[float, float] = (0.0, 0.0)
    """The deadband (left, right) the car's controller adds to PWM-mode commands, if it does;
    the recording then holds the PWM the ESCs were sent (``esc_pwm``)."""
    log: Callable[[str], None] = field(
        default=lambda line: print(f"{PROG}: {line}", file=sys.stderr)
    )


class CarRun:
    """One run of the programme on one car: its ROS node, what it has heard, what it sent.

    Made, it has a node subscribed to the car and SIGINT/SIGTERM turned into a stop request;
    ``run()`` drives the programme once and releases both, whatever happens.
    """

    def __init__(self, car: str, programme: StepProgramme, options: CarRunOptions) -> None:
        self.car = car
        self.programme = programme
        self.options = options
        msgs = _msgs()
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.stop = StopRequest()  # a signal raises at a safe point of the spin (stop_request)
        self._previous_int = signal.signal(signal.SIGINT, self.stop)
        self._previous_term = signal.signal(signal.SIGTERM, self.stop)
        self.node = rclpy.create_node(f"sats_characterize_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        command_qos = COMMAND_QOS
        # Best effort accepts both reliable and best-effort publishers; 50 deep: a second of
        # samples waits for the spin.
        sensor_qos = profile(interfaces.SENSOR_READER_QOS.with_depth(50))
        self.publisher = self.node.create_publisher(
            msgs.CarCommand, command_topic(car), command_qos
        )
        self.receive_s: list[float] = []  # our monotonic clock at each sensor sample's arrival
        self.stamp_ns: list[int] = []  # its header stamp, the car's clock
        self.left_mps: list[float] = []
        self.right_mps: list[float] = []
        self.status: list[Any] = []  # every CarStatus heard
        self.current_pwm = 0.0  # the command held (repeated at publish_rate_hz)
        self.sent_any = False
        self.next_publish_s = 0.0
        self.node.create_subscription(
            msgs.SensorData, sensor_topic(car), self._on_sensor, sensor_qos
        )
        self.node.create_subscription(
            msgs.CarStatus, status_topic(car), self.status.append, sensor_qos
        )

    def _on_sensor(self, msg: Any) -> None:
        self.receive_s.append(time.monotonic())
        self.stamp_ns.append(
            int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        )
        self.left_mps.append(float(msg.left.velocity))
        self.right_mps.append(float(msg.right.velocity))

    def publish(self, pwm: float) -> None:
        self.current_pwm = pwm
        stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(make_pwm_command(pwm, pwm, car=self.car, stamp=stamp))
        self.sent_any = True
        self.next_publish_s = time.monotonic() + 1.0 / self.options.publish_rate_hz

    def spin_for(
        self,
        seconds: float,
        until: Callable[[], bool] = lambda: False,
        *,
        hold: bool = False,
        interruptible: bool = True,
    ) -> bool:
        """Spin for ``seconds`` or until ``until()``; with ``hold``, repeat the current command.

        A SIGINT/SIGTERM ends it with ``KeyboardInterrupt`` unless ``interruptible`` is off
        (the neutral sent on the way out must not be cut short by the very signal it answers).
        """
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if interruptible:
                self.stop.check()
            if hold and time.monotonic() >= self.next_publish_s:
                self.publish(self.current_pwm)
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))
            if until():
                return True
        return until()

    def _reason(self) -> str:
        last = self.status[-1]
        return str(last.stop_detail or f"stop_reason {last.stop_reason}")

    def run(self) -> Recording:
        """Drive the programme and return what was recorded (see the module docstring)."""
        car, programme, options = self.car, self.programme, self.options
        log = options.log
        try:
            log(
                f"driving /{car} in PWM mode ({', '.join(str(p) for p in programme.steps)} for "
                f"{programme.step_duration_s} s each): the car must be armed by the station's "
                "/master (master_on false -> true); this tool does not arm it. Wheels free or a "
                "clear straight."
            )
            if not self.spin_for(options.sensor_timeout_s, lambda: bool(self.receive_s)):
                raise CharacterisationError(
                    f"no SensorData on {sensor_topic(car)} within {options.sensor_timeout_s} s: "
                    f"is the car's sensor hub (or the simulator) running in ROS_DOMAIN_ID "
                    f"{os.environ.get('ROS_DOMAIN_ID', '0')}?"
                )
            # From here on the car holds neutral in PWM mode, so that arming it does not resume
            # whatever the station commanded before.
            self.publish(0.0)
            if options.wait_armed:
                log(f"waiting up to {options.arm_timeout_s} s for /{car} to be armed")
                armed = self.spin_for(
                    options.arm_timeout_s,
                    lambda: bool(self.status) and bool(self.status[-1].armed),
                    hold=True,
                )
                if not armed:
                    if not self.status:
                        raise CharacterisationError(
                            f"no CarStatus on {status_topic(car)} within {options.arm_timeout_s}"
                            " s: is the car's controller running? (--no-wait-armed skips this "
                            "check)"
                        )
                    raise CharacterisationError(
                        f"/{car} not armed within {options.arm_timeout_s} s ({self._reason()}): "
                        "arm it from the station (/master master_on false -> true)"
                    )
            schedule = programme.schedule()
            del self.receive_s[:], self.stamp_ns[:], self.left_mps[:], self.right_mps[:]
            self.status.clear()
            t0 = time.monotonic()
            change_times: list[float] = []
            step = 0
            moved = False
            while (elapsed := time.monotonic() - t0) < programme.total_duration_s:
                if step + 1 < len(schedule) and elapsed >= schedule[step + 1][0]:
                    step += 1
                    change_times.append(elapsed)
                    self.publish(schedule[step][1])
                self.spin_for(0.005, hold=True)
                if self.status and not self.status[-1].armed:
                    raise CharacterisationError(f"/{car} stopped during the run ({self._reason()})")
                if not moved and step >= 1:
                    recent = self.left_mps[-5:] + self.right_mps[-5:]
                    moved = any(abs(v) > DEFAULT_MIN_SPEED for v in recent)
                    still_s = elapsed - programme.lead_in_s
                    patience_s = min(options.still_after_s, programme.step_duration_s)
                    if not moved and still_s > patience_s:
                        raise CharacterisationError(
                            f"the wheels of /{car} did not move within {still_s:.1f} s at PWM "
                            f"{programme.steps[0]}: is it armed and its controller in PWM mode?"
                        )
            log(f"programme done: {len(self.receive_s)} sensor samples")
        finally:
            self._close()
        return self._recording(t0, change_times)

    def _close(self) -> None:
        """Neutral, then all-off, if anything was sent; then give the signals and ROS back."""
        try:
            if self.sent_any:
                self.publish(0.0)
                self.spin_for(0.3, interruptible=False)
                stamp = self.node.get_clock().now().to_msg()
                self.publisher.publish(make_idle_command(car=self.car, stamp=stamp))
                self.publisher.wait_for_all_acked(Duration(seconds=1.0))
        finally:
            signal.signal(signal.SIGTERM, self._previous_term)
            signal.signal(signal.SIGINT, self._previous_int)
            self.executor.shutdown()
            self.node.destroy_node()  # type: ignore[no-untyped-call]
            self.context.try_shutdown()

    def _recording(self, t0: float, change_times: list[float]) -> Recording:
        if len(self.receive_s) < 10:
            raise CharacterisationError(
                f"only {len(self.receive_s)} sensor samples arrived during the run"
            )
        receive, stamps = np.asarray(self.receive_s), np.asarray(self.stamp_ns, dtype=np.int64)
        unusable = stamps_unusable(receive, stamps)
        self.options.log(
            f"sample times: arrival on this machine ({unusable})"
            if unusable
            else "sample times: the car's header stamps"
        )
        times = sample_times(receive, stamps)
        times = times - t0
        # Each sample gets the command in effect at its (mapped) time, not at its arrival.
        programme = self.programme
        after_change = np.asarray([*programme.steps, 0.0][: len(change_times)], dtype=np.float64)
        k = np.searchsorted(np.asarray(change_times), times, side="right") - 1
        pwm = np.where(k >= 0, after_change[np.clip(k, 0, None)], 0.0)
        db_l, db_r = self.options.controller_deadband
        return Recording(
            times,
            esc_pwm(pwm, db_l),
            esc_pwm(pwm, db_r),
            np.asarray(self.left_mps),
            np.asarray(self.right_mps),
            tuple(change_times),
        )


def run_on_car(car: str, programme: StepProgramme, options: CarRunOptions) -> Recording:
    """Run the programme on ``car`` over ROS 2 and return what was recorded (``CarRun``)."""
    return CarRun(car, programme, options).run()
