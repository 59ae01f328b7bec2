"""``sats-characterize --car``: the step programme run on a car over ROS 2 (``CarRun``).

The car must be armed by the station (``/master`` master_on false → true); this tool does not
arm it. It commands PWM mode on ``car_command``, records ``sensor_data`` and watches ``status``;
neutral, then an all-off command, are sent on every exit path. The fit of what it records is
``motor_fit``; the CLI (``characterize``) imports this module only for ``--car``, so the fit
and ``--sim`` run without ROS.
"""

from __future__ import annotations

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
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from sats_car_ros import interfaces
from sats_car_ros.auth import load_key
from sats_car_ros.car_client import CarClient, Signers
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
from sats_car_ros.qos import profile
from sats_car_ros.stop_request import StopRequest


def pwm_fields(pwm_l: float, pwm_r: float) -> dict[str, Any]:
    """A PWM-mode command's fields (high and low level off)."""
    return {
        "hl_active": False,
        "hl_atk_mode": False,
        "ll_active": False,
        "vel_mode": False,
        "pwm_mode": True,
        "pwm_l": float(pwm_l),
        "pwm_r": float(pwm_r),
    }


def idle_fields() -> dict[str, Any]:
    """The command left behind at the end: every mode off, PWM zero."""
    return {**pwm_fields(0.0, 0.0), "pwm_mode": False}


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
    """One run of the programme on one car: its ROS node and ``CarClient``, what it has
    heard, what it sent.

    Made, it has a node subscribed to the car and SIGINT/SIGTERM turned into a stop request;
    ``run()`` drives the programme once and releases both, whatever happens. With the fleet's
    command key (``--command-key-file``, ``$SATS_COMMAND_KEY_FILE``, ``$SATS_COMMAND_KEY``)
    its commands are signed in a session of its own: a keyed car takes no other.
    """

    def __init__(
        self, car: str, programme: StepProgramme, options: CarRunOptions, key: bytes | None = None
    ) -> None:
        self.car = car
        self.programme = programme
        self.options = options
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.stop = StopRequest()  # a signal raises at a safe point of the spin (stop_request)
        self._previous_int = signal.signal(signal.SIGINT, self.stop)
        self._previous_term = signal.signal(signal.SIGTERM, self.stop)
        self.node = rclpy.create_node(f"sats_characterize_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        signers = Signers.session(key) if key is not None else None
        self.client = CarClient(
            self.node,
            car,
            command_signer=signers.command if signers else None,
            status_key=key,
            executor=self.executor,
            # Best effort takes reliable and best-effort publishers alike (a stand-in car's
            # plain ones too); 50 deep: a second of samples waits for the spin.
            status_qos=profile(interfaces.SENSOR_READER_QOS.with_depth(50)),
            on_sensor=self._on_sensor,
        )
        self.stop.on_request = self.client.interrupt  # a signal ends a status wait at once
        self.receive_s: list[float] = []  # our monotonic clock at each sensor sample's arrival
        self.stamp_ns: list[int] = []  # its header stamp, the car's clock
        self.left_mps: list[float] = []
        self.right_mps: list[float] = []
        self.current_pwm = 0.0  # the command held (repeated at publish_rate_hz)
        self.sent_any = False
        # Holding a command: the car's controller takes car_command as a stream it watches.
        self._hold: Any = self.node.create_timer(
            1.0 / options.publish_rate_hz, lambda: self.publish(self.current_pwm), autostart=False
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
        self.client.send(pwm_fields(pwm, pwm))
        self.sent_any = True
        self._hold.reset()  # the next repeat a full period after this command

    def spin_for(
        self,
        seconds: float,
        until: Callable[[], bool] = lambda: False,
        *,
        interruptible: bool = True,
    ) -> bool:
        """Spin for ``seconds`` or until ``until()``.

        A SIGINT/SIGTERM ends it with ``KeyboardInterrupt`` unless ``interruptible`` is off
        (the neutral sent on the way out must not be cut short by the very signal it answers).
        """
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if interruptible:
                self.stop.check()
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))
            if until():
                return True
        return until()

    def _reason(self, status: Any) -> str:
        return str(status.stop_detail or f"stop_reason {status.stop_reason}")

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
                + (" Commands signed (a keyed car)." if self.client.command_signer else "")
            )
            if not self.spin_for(options.sensor_timeout_s, lambda: bool(self.receive_s)):
                raise CharacterisationError(
                    f"no SensorData on {self.client.sensor_topic} within "
                    f"{options.sensor_timeout_s} s: is the car's sensor hub (or the simulator) "
                    f"running in ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}?"
                )
            # From here on the car holds neutral in PWM mode, so that arming it does not resume
            # whatever the station commanded before.
            self.publish(0.0)
            if options.wait_armed:
                log(f"waiting up to {options.arm_timeout_s} s for /{car} to be armed")
                armed = self.client.wait_for_status(lambda s: s.armed, options.arm_timeout_s)
                self.stop.check()
                if armed is None:
                    last = self.client.latest_status
                    if last is None:
                        refused = (
                            f" ({self.client.refused_statuses} refused: "
                            f"{self.client.last_refusal}; is the key the fleet's?)"
                            if self.client.refused_statuses
                            else ""
                        )
                        raise CharacterisationError(
                            f"no CarStatus on {self.client.status_topic} within "
                            f"{options.arm_timeout_s} s{refused}: is the car's controller "
                            "running? (--no-wait-armed skips this check)"
                        )
                    raise CharacterisationError(
                        f"/{car} not armed within {options.arm_timeout_s} s "
                        f"({self._reason(last)}): arm it from the station (/master master_on "
                        "false -> true)"
                    )
            schedule = programme.schedule()
            del self.receive_s[:], self.stamp_ns[:], self.left_mps[:], self.right_mps[:]
            heard_before = self.client.latest_status
            t0 = time.monotonic()
            change_times: list[float] = []
            step = 0
            moved = False
            while (elapsed := time.monotonic() - t0) < programme.total_duration_s:
                if step + 1 < len(schedule) and elapsed >= schedule[step + 1][0]:
                    step += 1
                    change_times.append(elapsed)
                    self.publish(schedule[step][1])
                self.spin_for(0.005)
                status = self.client.latest_status
                if status is not None and status is not heard_before and not status.armed:
                    raise CharacterisationError(
                        f"/{car} stopped during the run ({self._reason(status)})"
                    )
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
                self._hold.cancel()  # all-off is the last word: no repeat of neutral after it
                self.client.send(idle_fields())
                self.client.wait_acked(1.0)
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


def run_on_car(
    car: str, programme: StepProgramme, options: CarRunOptions, key_file: str = ""
) -> Recording:
    """Run the programme on ``car`` over ROS 2 and return what was recorded (``CarRun``);
    signed with the fleet's key when one is configured (``auth.load_key``)."""
    try:
        key = load_key(key_file)
    except ValueError as err:
        raise CharacterisationError(str(err)) from None
    return CarRun(car, programme, options, key).run()
