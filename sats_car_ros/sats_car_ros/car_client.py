"""``CarClient``: one car namespace (``/bbN``) from a client's side, on a node it is given.

It sends modes on ``car_command`` (signed when it has a ``CommandSigner``, the only kind a
keyed car takes), reads and sets the controller's parameters through its parameter services,
keeps the latest ``status`` (checked against the car's signature when it has the key) and
``sensor_data``, and waits for a status that matches a predicate. Every wait has a timeout and
ends on an event (a future's completion, a reader's match), not on a sleep loop.

Waiting, two ways (as nav2_simple_commander's ``BasicNavigator`` spins until a future is
done): given an ``executor``, the client spins it itself until the future completes or the
time is up (a tool with a node of its own, ``sats-characterize --car``); without one, the
node is spun by another thread (the station's executor) and the client waits on the future's
done callback. The blocking calls must then not run on that executor's own thread: its
callbacks could not run while it waits.

Topic names and QoS come from ``interfaces`` / ``qos``, as everywhere.
"""

from __future__ import annotations

import importlib
import secrets
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rclpy import parameter as _parameter
from rclpy import task as _task
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.parameter_client import AsyncParameterClient

from sats_car_ros import interfaces
from sats_car_ros.auth import (
    COMMAND_FIELDS,
    PUSH_SIGNATURE,
    STATUS_FIELDS,
    CommandSigner,
    PushSigner,
    StatusVerifier,
)
from sats_car_ros.qos import COMMAND_QOS, STATUS_QOS, profile

# Untyped to mypy (rclpy's futures and parameters, the generated messages carry no stubs).
_MSGS: Any = importlib.import_module("sats_car_msgs.msg")
CarCommand: Any = _MSGS.CarCommand
CarStatus: Any = _MSGS.CarStatus
SensorData: Any = _MSGS.SensorData
Future: Any = _task.Future
Parameter: Any = _parameter.Parameter
parameter_value_to_python: Any = _parameter.parameter_value_to_python

CONTROLLER = "controller"  # the node name that makes a namespace a car (as the station finds cars)
# rclpy has no graph event (ros2/rclpy#929): a reader's node name can reach the graph after
# its match, so a match that the graph does not explain yet is looked at again this often.
GRAPH_RECHECK_S = 0.05
GRAPH_PATIENCE_S = 3.0
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
STATUS_NAMES = (*(name for name, _ in STATUS_FIELDS), "stop_detail")


@dataclass(frozen=True)
class ParamResult:
    """What a parameter call came to: ``applied`` (a read: ``read``), ``rejected`` by the car
    (its ``reason``), or ``unreachable`` (no service, or no answer in time)."""

    result: str
    reason: str = ""
    values: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.result in ("applied", "read")

    def as_dict(self) -> dict[str, str]:
        return {"result": self.result, "reason": self.reason}


@dataclass(frozen=True)
class Signers:
    """One signing session (a random id, its start time): a keyed car takes commands and
    pushes from the newest session it has heard, so each start of a client is a new one."""

    command: CommandSigner
    push: PushSigner

    @classmethod
    def session(cls, key: bytes) -> Signers:
        session, epoch_ns = secrets.token_hex(4), time.time_ns()
        return cls(CommandSigner(key, session, epoch_ns), PushSigner(key, session, epoch_ns))


def command_fields(msg: CarCommand) -> dict[str, Any]:
    """Every signed field of ``msg``, as the signature covers them."""
    return {name: getattr(msg, name) for name, _ in COMMAND_FIELDS}


class CarClient:
    """One car: commands, parameters, status and sensor data (see the module docstring).

    ``command_signer``/``push_signer``: sign what goes to a keyed car (``Signers.session``).
    ``status_key``: take only statuses the car signed with it (the others are counted in
    ``refused_statuses``). ``watch``: subscribe to status and sensor data (the station has
    its own status readers); ``sensor``: sensor data too (a 50 Hz reader more on the car's
    hub: not for a client that only waits for a status). ``status_qos``: the contract's
    latched reader by default (the car's last status at once), a volatile one to hear a
    stand-in's plain publisher too. ``resend_to_new_car``: a controller of this car that
    starts after the last command gets it again (it reads car_command volatile: no history
    reaches it).
    """

    def __init__(
        self,
        node: Any,
        car: str,
        *,
        command_signer: CommandSigner | None = None,
        push_signer: PushSigner | None = None,
        status_key: bytes | None = None,
        executor: Any = None,
        watch: bool = True,
        sensor: bool = True,
        sensor_depth: int = 50,
        status_qos: Any = STATUS_QOS,
        on_sensor: Callable[[SensorData], None] | None = None,
        resend_to_new_car: bool = False,
    ) -> None:
        self.node = node
        self.car = car.strip("/")
        self.command_signer = command_signer
        self.push_signer = push_signer
        self._executor = executor
        self._lock = threading.RLock()
        self._on_sensor_cb = on_sensor
        self.latest_status: CarStatus | None = None
        self.latest_sensor: SensorData | None = None
        self.refused_statuses = 0
        self.sent = 0
        self._waiters: list[tuple[Callable[[Any], bool], Any]] = []
        self._matched = threading.Condition(self._lock)
        self._resend = resend_to_new_car
        self._held: dict[str, Any] | None = None  # the command a new controller is owed
        self._served: set[bytes] = set()  # the car's readers that have it
        self._recheck: Any = None
        self._recheck_until = 0.0
        self._params: AsyncParameterClient | None = None
        self._publisher: Any = None  # made by the first command: a client that only reads
        # (a readiness wait, a parameter read) adds no writer to the car's car_command
        self._subs: list[Any] = []
        self._verifier = StatusVerifier(status_key, self.car) if status_key else None
        if self._verifier is not None:
            self._verifier.clock_ns = lambda: int(node.get_clock().now().nanoseconds)
        if watch:
            self._subs.append(
                node.create_subscription(CarStatus, self.status_topic, self._on_status, status_qos)
            )
        if watch and sensor:
            # Best effort takes reliable and best-effort publishers alike; deep enough that a
            # second of samples waits for a slow spin.
            sensor_qos = profile(interfaces.SENSOR_READER_QOS.with_depth(sensor_depth))
            self._subs.append(
                node.create_subscription(SensorData, self.sensor_topic, self._on_sensor, sensor_qos)
            )

    # Names ----------------------------------------------------------------------------------

    @property
    def command_topic(self) -> str:
        return interfaces.CAR_COMMAND.on(self.car)

    @property
    def status_topic(self) -> str:
        return interfaces.STATUS.on(self.car)

    @property
    def sensor_topic(self) -> str:
        return interfaces.SENSOR_DATA.on(self.car)

    @property
    def publisher(self) -> Any:
        """car_command's publisher (made on first use)."""
        with self._lock:
            if self._publisher is None:
                self._publisher = self.node.create_publisher(
                    CarCommand,
                    self.command_topic,
                    COMMAND_QOS,
                    event_callbacks=PublisherEventCallbacks(matched=self._on_matched),
                )
            return self._publisher

    @property
    def controller_name(self) -> str:
        return f"/{self.car}/{CONTROLLER}"

    # Waiting ---------------------------------------------------------------------------------

    def wait(self, future: Any, timeout_s: float) -> bool:
        """Whether ``future`` completed within ``timeout_s`` (see the module docstring)."""
        if future.done():
            return True
        if self._executor is not None:
            self._executor.spin_until_future_complete(future, timeout_sec=max(0.0, timeout_s))
            return bool(future.done())
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        return done.wait(max(0.0, timeout_s)) or bool(future.done())

    # Status and sensor data -----------------------------------------------------------------

    def _on_status(self, msg: CarStatus) -> None:
        if self._verifier is not None:
            fields = {name: getattr(msg, name) for name in STATUS_NAMES}
            if not self._verifier.check(msg.header.frame_id, fields, time.monotonic()):
                self.refused_statuses += 1
                return
        with self._lock:
            self.latest_status = msg
            waiters, self._waiters = self._waiters, []
        for predicate, future in waiters:
            if future.done():
                continue
            if predicate(msg):
                future.set_result(msg)
            else:
                with self._lock:
                    self._waiters.append((predicate, future))

    def _on_sensor(self, msg: SensorData) -> None:
        self.latest_sensor = msg
        if self._on_sensor_cb is not None:
            self._on_sensor_cb(msg)

    @property
    def last_refusal(self) -> str:
        """Why the last status was refused ('' when none was)."""
        return self._verifier.last_reason if self._verifier is not None else ""

    def wait_for_status(
        self, predicate: Callable[[CarStatus], bool], timeout_s: float
    ) -> CarStatus | None:
        """The first status (the latest one included) for which ``predicate`` holds, or None
        after ``timeout_s``."""
        future: Future = Future()
        with self._lock:
            latest = self.latest_status
            if latest is not None and predicate(latest):
                return latest
            self._waiters.append((predicate, future))
        try:
            return future.result() if self.wait(future, timeout_s) else None
        finally:
            with self._lock:
                self._waiters = [(p, f) for p, f in self._waiters if f is not future]

    def interrupt(self) -> None:
        """End every ``wait_for_status`` now, with None (a signal handler's way out)."""
        with self._lock:
            waiters, self._waiters = self._waiters, []
        for _, future in waiters:
            if not future.done():
                future.set_result(None)

    # Commands --------------------------------------------------------------------------------

    def command(self, fields: Mapping[str, Any], stamp: Any = None) -> CarCommand:
        """The ``CarCommand`` of ``fields`` (the others at the message's defaults), stamped
        now on the node's clock (or ``stamp``, a Time message), unsigned."""
        msg = CarCommand()
        msg.header.stamp = self.node.get_clock().now().to_msg() if stamp is None else stamp
        msg.header.frame_id = self.car
        for key, value in fields.items():
            setattr(msg, key, value)
        return msg

    def send(self, fields: Mapping[str, Any], stamp: Any = None) -> CarCommand:
        """Publish the command of ``fields``, signed with the next sequence number when the
        client has a signer; returns what went out."""
        msg = self.command(fields, stamp)
        with self._lock:  # in signing order: a later sequence number never goes out first
            if self.command_signer is not None:
                stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                msg.header.frame_id = self.command_signer.sign(
                    self.car, command_fields(msg), stamp_ns
                )
            self.publisher.publish(msg)
            self.sent += 1
            if self._resend:
                self._held = dict(fields)
                # Only when the graph and the matching agree: a controller listed and not yet
                # matched has not had it, and must still get the re-send on its match.
                self._served = self._car_readers() if self._graph_agrees() else set()
        return msg

    def wait_acked(self, timeout_s: float) -> bool:
        """Whether every matched reader acknowledged what was sent (reliable QoS)."""
        from rclpy.duration import Duration  # noqa: PLC0415

        return bool(self.publisher.wait_for_all_acked(Duration(seconds=timeout_s)))

    def _readers(self) -> list[Any]:
        return list(self.node.get_subscriptions_info_by_topic(self.command_topic))

    def _car_readers(self) -> set[bytes]:
        """The endpoints of this car's controller among car_command's readers."""
        ns = f"/{self.car}"
        return {bytes(i.endpoint_gid) for i in self._readers()
                if i.node_name == CONTROLLER and i.node_namespace == ns}  # fmt: skip

    def _graph_agrees(self) -> bool:
        """Whether the graph lists, with its node, exactly the readers the publisher matched
        (every reader of car_command matches this writer's QoS). The two come from separate
        discovery traffic: now and then one is ahead of the other for a moment."""
        readers = self._readers()
        known = all(i.node_name != _UNKNOWN_NODE for i in readers)
        return known and self.publisher.get_subscription_count() == len(readers)

    def car_reader_matched(self) -> bool:
        """Whether this car's own controller reads car_command from this client now (any
        other reader, a recorder or a second station, is not the car)."""
        readers = self._readers()
        ns = f"/{self.car}"
        car = any(i.node_name == CONTROLLER and i.node_namespace == ns for i in readers)
        return car and self.publisher.get_subscription_count() >= len(readers)

    def wait_for_car_reader(self, timeout_s: float) -> bool:
        """Until the car's controller has matched car_command (``car_reader_matched``), at
        most ``timeout_s``: woken by each match, and every ``GRAPH_RECHECK_S`` for the graph,
        which has no event of its own in rclpy."""
        deadline = time.monotonic() + timeout_s
        with self._matched:
            while not self.car_reader_matched():
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                self._matched.wait(min(remaining, GRAPH_RECHECK_S))
        return True

    def _on_matched(self, info: Any) -> None:
        with self._matched:
            self._matched.notify_all()
        if info.current_count_change > 0 and self._resend:
            self._recheck_until = time.monotonic() + GRAPH_PATIENCE_S
            self._resend_to_new_car()

    def _resend_to_new_car(self) -> None:
        """A reader matched: re-send the held command if it is a controller of this car that
        does not have it yet. A re-send reaches every reader (DDS has no other way), so it
        goes out only for the car, never for a recorder or another tool that joined; a match
        the graph cannot name yet is looked at again until it can. Where the graph and the
        matching disagreed at the last send, the next match re-sends: a copy too many at
        worst, never a controller left without its command."""
        with self._lock:
            if self._held is None:
                return
            new = self._car_readers() - self._served
            agrees = self._graph_agrees()
            held = self._held
        if new:
            self.send(held)
        elif not agrees and time.monotonic() < self._recheck_until:
            self._start_recheck()
            return
        self._stop_recheck()

    def _start_recheck(self) -> None:
        with self._lock:
            if self._recheck is None:
                # The steady clock: a simulator holding ROS time still must not hold this.
                self._recheck = self.node.create_timer(
                    GRAPH_RECHECK_S, self._on_recheck, clock=Clock(clock_type=ClockType.STEADY_TIME)
                )

    def _on_recheck(self) -> None:
        self._resend_to_new_car()

    def _stop_recheck(self) -> None:
        with self._lock:
            timer, self._recheck = self._recheck, None
        if timer is not None:
            timer.cancel()  # from its own callback or a match's: the executor's thread
            self.node.destroy_timer(timer)

    # Parameters ------------------------------------------------------------------------------

    def _param_client(self) -> AsyncParameterClient:
        with self._lock:
            if self._params is None:
                self._params = AsyncParameterClient(self.node, self.controller_name)
            return self._params

    def wait_for_parameter_services(self, timeout_s: float) -> bool:
        """Whether the controller's parameter services are found within ``timeout_s``.

        Discovery has no future in rclpy: its own wait (a poll of the graph) is the one way.
        """
        return bool(self._param_client().wait_for_services(timeout_sec=timeout_s))

    def _services(self, timeout_s: float) -> AsyncParameterClient | None:
        return self._param_client() if self.wait_for_parameter_services(timeout_s) else None

    def get_parameters(self, names: Sequence[str], timeout_s: float) -> ParamResult:
        """The controller's values of ``names`` (``values``, None for one that is declared
        and not set), result ``read``; ``rejected`` when one of them is not declared (the car
        then answers none); ``unreachable`` without an answer within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        client = self._services(timeout_s)
        if client is None:
            return ParamResult("unreachable", "no parameter service")
        future: Any = client.get_parameters(list(names))
        if not self.wait(future, deadline - time.monotonic()):
            future.cancel()
            return ParamResult("unreachable", "parameter service timed out")
        values = future.result().values
        if len(values) != len(names):  # rclpy answers nothing when one name is undeclared
            return ParamResult(
                "rejected", f"{self.controller_name} does not declare all of {', '.join(names)}"
            )
        read = {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}
        return ParamResult("read", "", read)

    def set_parameters(self, values: Mapping[str, Any], timeout_s: float) -> ParamResult:
        """Set ``values`` on the controller at once (all or none), signed when the client has
        a push signer; ``applied``, ``rejected`` (the car's reason) or ``unreachable``."""
        deadline = time.monotonic() + timeout_s
        client = self._services(timeout_s)
        if client is None:
            return ParamResult("unreachable", "no parameter service")
        params = [Parameter(k, value=v) for k, v in values.items()]
        if self.push_signer is not None:
            stamp_ns = int(self.node.get_clock().now().nanoseconds)
            tag = self.push_signer.sign(self.car, dict(values), stamp_ns)
            params.append(Parameter(PUSH_SIGNATURE, value=tag))
        future: Any = client.set_parameters_atomically(params)
        if not self.wait(future, deadline - time.monotonic()):
            future.cancel()
            return ParamResult("unreachable", "parameter service timed out")
        result = future.result().result
        if not result.successful:
            return ParamResult("rejected", str(result.reason))
        return ParamResult("applied")

    # The end ---------------------------------------------------------------------------------

    def close(self) -> None:
        """Drop what this client made on the node (the node stays the caller's)."""
        self._stop_recheck()
        with self._lock:
            self._held = None
            for future in (f for _, f in self._waiters):
                future.cancel()
            self._waiters = []
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
        if self._publisher is not None:
            self.node.destroy_publisher(self._publisher)
            self._publisher = None
        if self._params is not None:
            # AsyncParameterClient has no destroy of its own: its six service clients.
            for name in ("get_parameter", "list_parameter", "set_parameter",
                         "get_parameter_types", "describe_parameters",
                         "set_parameters_atomically"):  # fmt: skip
                self.node.destroy_client(getattr(self._params, f"_{name}_client"))
            self._params = None
