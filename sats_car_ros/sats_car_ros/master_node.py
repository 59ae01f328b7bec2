"""The ``master`` node of the ground station: ``/master`` heartbeat, e-stop, arming, fleet
status, and configuration pushes to chosen cars.

It publishes ``/master`` (MasterCommand) reliably and latched, repeated at 10 Hz as the
heartbeat every controller watches; an e-stop or an arm is published at once, not at the next
beat. It discovers cars as the namespaces that run a node named ``controller``, subscribes to
their ``status`` and to ``/diagnostics``, and pushes configurations through each car's
parameter services and ``car_command``. Every control operation is logged and published on
``/station/audit`` (std_msgs/String, one JSON object) so that bags record who did what; the
log, that topic and the pages get them from a timer of their own, at a bounded rate (refusals
and e-stops beyond 20 a second are counted in one summary entry: ``sats_car_ros.audit``).

The e-stop has a path of its own (``stop_now``): it takes only the lock that orders the
``/master`` messages, publishes, and returns; who asked is recorded afterwards. No other
lock, log line or executor callback stands in front of it.

The public methods are thread-safe: the web server calls them from its own thread while an
executor spins this node in another (see ``start_in_thread``).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import json
import secrets
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import (
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sats_car_msgs.msg import CarStatus, MasterCommand
from sats_car_ros import interfaces, stop_request
from sats_car_ros.audit import AuditLog, printable
from sats_car_ros.auth import (
    AuditSigner,
    AuditVerifier,
    CommandSigner,
    MasterSigner,
    PushSigner,
    StatusVerifier,
    key_fingerprint,
    load_key,
)
from sats_car_ros.car_client import CarClient
from sats_car_ros.fleet_watch import FleetWatch, StatusListener
from sats_car_ros.qos import (
    AUDIT_QOS,
    COMMAND_QOS,
    DIAGNOSTICS_READER_QOS,
    OVERRIDABLE,
    STATUS_QOS,
    own_profile,
)
from sats_car_ros.station import (
    AuditEntry,
    Fleet,
    MasterState,
    MonitorParams,
    StringMonitor,
    natural_order,
    plan_push,
    select_cars,
)

HEARTBEAT_PERIOD_S = 0.1
DISCOVERY_PERIOD_S = 0.5
PUSH_TIMEOUT_S = 3.0
CAR_READER_TIMEOUT_S = 2.0  # a car's controller matching the station's car_command
AUDIT_PERIOD_S = 0.2  # how often the audit is published, logged and pushed to the pages
MONITOR_PERIOD_S = 0.5  # the string-stability verdict at 2 Hz

STATUS_FIELDS = (
    "armed",
    "stopped",
    "latched",
    "stop_reason",
    "stop_detail",
    "alarms",
    "range_source",
    "speed",
    "distance",
    "path_error",
    "command_velocity",
    "tick_duration_ms",
    "tick_duration_max_ms",
    "missed_ticks",
    "master_age",
    "sensor_age",
    "camera_age",
    "command_age",
)


class MasterNode(Node):
    """See the module docstring."""

    def __init__(
        self,
        command_key_file: str = "",
        insecure: bool = False,
        fleet_cars: Iterable[str] | None = None,
        **kwargs: Any,
    ) -> None:
        """``command_key_file``: the fleet's key (else ``$SATS_COMMAND_KEY_FILE`` /
        ``$SATS_COMMAND_KEY``); ``insecure``: no key at all, whatever the environment says;
        ``fleet_cars``: the fleet file's cars (no other is shown as a car)."""
        super().__init__("master", **kwargs)
        self._lock = threading.RLock()
        self.state = MasterState()
        self.fleet = Fleet()
        # A run that judges itself (sats-sim run) puts its verdict here for the page:
        # {"ok": bool, "problems": [str], ...}; None when nobody judges.
        self.run_verdict: dict[str, Any] | None = None
        # The string-stability monitor's window and alarm hold are node parameters (a bench
        # test wants seconds, a lab run the defaults: two periods of the 8 s disturbance).
        defaults = MonitorParams()
        window = self.declare_parameter("monitor_window", defaults.window_s).value
        hold = self.declare_parameter("monitor_hold", defaults.hold_s).value
        tolerance = self.declare_parameter("monitor_tolerance", defaults.tolerance).value
        self.monitor = StringMonitor(
            dataclasses.replace(
                defaults, window_s=float(window), hold_s=float(hold), tolerance=float(tolerance)
            )
        )
        self._monitor_alarm = False
        self._audit = AuditLog()
        self._audit_listeners: list[Callable[[list[AuditEntry]], None]] = []
        self._status_subs: dict[str, Any] = {}
        self._car_clients: dict[str, CarClient] = {}  # the cars pushed to
        self._last_command: dict[str, dict[str, Any]] = {}
        self._heard = threading.Condition(self._lock)  # a car's status was taken
        # Pushes run one at a time, in order; each fans out to its cars on a second pool. One
        # pool for both would deadlock once every worker held a push waiting for its cars.
        self._push_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="push")
        self._car_pool = concurrent.futures.ThreadPoolExecutor(8, thread_name_prefix="push-car")

        # car_command signing: the key of $SATS_COMMAND_KEY_FILE / $SATS_COMMAND_KEY (none:
        # unsigned, as before). A fresh session per start, named by a random id and by its
        # start time (wall clock, ns): a car refuses every message of a session older than
        # the newest it has seen, so a recording of this station is refused after any later
        # start, and a restarted station's sequence numbers start again.
        key = None if insecure else load_key(command_key_file)
        self._key = key
        self.command_key = key is not None
        self.key_fingerprint = key_fingerprint(key) if key else ""
        self.fleet.authenticated = key is not None
        self.fleet.members = frozenset(fleet_cars) if fleet_cars is not None else None
        session = secrets.token_hex(4)
        self._session = session
        epoch_ns = time.time_ns()
        self._signer = CommandSigner(key, session, epoch_ns) if key else None
        # Parameter pushes are signed too (integrity.PushSigner): with a key a car takes
        # parameter changes from this station's pushes only.
        self._push_signer = PushSigner(key, session, epoch_ns) if key else None
        # /master is signed with the same key (integrity.MasterSigner): with a key on the cars,
        # only this station can arm them; an e-stop from anywhere is still obeyed.
        self._master_signer = MasterSigner(key, session, epoch_ns) if key else None
        # Audit entries are signed, and the station checks what arrives on its audit topic:
        # an entry it did not publish is forged, and said so in its own audit.
        self._audit_signer = AuditSigner(key, session, epoch_ns) if key else None
        self._audit_verifier = AuditVerifier(key, session)
        self.forged_audit = 0
        # Orders the /master messages, and is the one lock an e-stop takes (re-entrant: an arm
        # holds it from its decision to its publications, so an e-stop cannot fall between).
        self._master_lock = threading.RLock()
        # The cars read /master volatile (a plain publisher must reach them): a controller that
        # starts late gets no history, so it gets the current state at once on matching, not
        # only at the next beat (on simulated time, held at one instant while a simulator
        # waits for its nodes, there is no next beat).
        # Both overridable at launch, as the car's own writers (sats_car_ros.qos):
        # -p qos_overrides./master.publisher.depth:=5
        self.pub_master = self.create_publisher(
            MasterCommand,
            interfaces.MASTER.name,
            own_profile(COMMAND_QOS),
            event_callbacks=PublisherEventCallbacks(matched=self._master_matched),
            qos_overriding_options=OVERRIDABLE,
        )
        self.pub_audit = self.create_publisher(
            String, interfaces.AUDIT.name, own_profile(AUDIT_QOS),
            qos_overriding_options=OVERRIDABLE,
        )  # fmt: skip
        self.create_subscription(
            DiagnosticArray, interfaces.DIAGNOSTICS.name, self._on_diagnostics,
            DIAGNOSTICS_READER_QOS,
        )  # fmt: skip
        if key is not None:
            self.create_subscription(
                String, interfaces.AUDIT.name, self._on_audit, AUDIT_QOS,
                callback_group=MutuallyExclusiveCallbackGroup(),
            )  # fmt: skip
        self.create_timer(HEARTBEAT_PERIOD_S, self._beat)
        self.create_timer(DISCOVERY_PERIOD_S, self.discover)
        self.create_timer(MONITOR_PERIOD_S, self._evaluate_monitor)
        # Groups of their own: the executor's second thread takes an e-stop service call or
        # an audit flush beside the status callbacks, never behind them.
        self._estop_group = MutuallyExclusiveCallbackGroup()
        self._audit_group = MutuallyExclusiveCallbackGroup()
        self.create_timer(AUDIT_PERIOD_S, self._publish_audit, callback_group=self._audit_group)
        self.create_service(
            Trigger, "/station/estop", self._srv_estop, callback_group=self._estop_group
        )
        self._publish_master(self.state.master_on)
        # Where each car is and what it runs (the page's map and form): its own callback group,
        # pool and lock, never the e-stop's. Before the
        # refusal below: declaring its parameter runs the set-parameters callbacks.
        self.watch = FleetWatch(self, self._car_names)
        # The station's own parameters (use_sim_time, the monitor's) are set when it starts
        # and never from outside: a use_sim_time set by anyone would stop the heartbeat's
        # clock and with it the fleet, while the page still said armed. This callback runs
        # before rclpy's own use_sim_time handler (callbacks added later run first).
        self.add_on_set_parameters_callback(self._refuse_parameters)

    @staticmethod
    def _refuse_parameters(params: list[Parameter]) -> SetParametersResult:
        names = ", ".join(p.name for p in params)
        return SetParametersResult(
            successful=False,
            reason=f"{names}: the station's parameters are fixed when it starts "
            "(sats-station --ros-args -p NAME:=VALUE)",
        )

    # /master --------------------------------------------------------------------------------

    def _publish_master(self, on: bool, update_param: bool = False) -> None:
        msg = MasterCommand()
        msg.update_param = update_param
        with self._master_lock:  # sequence numbers go out in order
            # A caller read the state before taking this lock: an e-stop since then wins (a
            # stale "on" after an e-stop's "off" would be the off -> on that re-arms the cars).
            on = on and self.state.master_on
            msg.master_on = on
            now = self.get_clock().now()
            msg.header.stamp = now.to_msg()
            if self._master_signer is not None:
                stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                msg.header.frame_id = self._master_signer.sign(on, update_param, stamp_ns)
            self.pub_master.publish(msg)

    def _beat(self) -> None:
        with self._lock:
            on = self.state.master_on
        self._publish_master(on)

    def _master_matched(self, info: Any) -> None:
        if info.current_count_change > 0:
            self._beat()  # never an arm: a car arms only on off -> on

    def estop(self, who: str, detail: str = "all cars") -> AuditEntry:
        """Stop every car now (latched on each car until re-armed), then record ``who``."""
        self.stop_now()
        return self._log(who, "estop", detail, True)

    def stop_now(self) -> float:
        """The e-stop's own path: ``master_on = false`` on ``/master`` at once, nothing else.

        Needs no token and records nothing (the caller logs who asked, with ``log``, once it
        has read the request). Takes only ``_master_lock``, never the fleet's lock, which the
        status callbacks and snapshots hold. Returns the wall-clock time of the publication.
        """
        with self._master_lock:
            self.state.estop()
            self._publish_master(False)
        return time.time()

    def request_arm(self, who: str) -> str:
        with self._lock:
            challenge = self.state.request_arm(time.monotonic())
        self._log(who, "arm-request", "", True)
        return challenge

    def confirm_arm(self, challenge: str, who: str) -> bool:
        """Arm: publish off then on, so every controller sees the off -> on it re-arms on."""
        with self._lock, self._master_lock:  # an e-stop comes before or after, not between
            ok = self.state.confirm_arm(challenge, time.monotonic())
            if ok:
                self._publish_master(False)
                self._publish_master(True)
        self._log(who, "arm", "all cars" if ok else "challenge wrong or lapsed", ok)
        return ok

    def update_param(self, who: str) -> None:
        """Ask every car to re-read its parameter file (the original's update_param)."""
        with self._lock:
            self._publish_master(self.state.master_on, update_param=True)
        self._log(who, "update-param", "all cars", True)

    def _srv_estop(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        self.estop("service /station/estop")
        response.success = True
        response.message = "e-stop published"
        return response

    # Fleet ----------------------------------------------------------------------------------

    def discover(self) -> list[str]:
        """Cars are namespaces running a ``controller`` node; subscribe to each one's status."""
        cars = sorted(
            ns.strip("/")
            for name, ns in self.get_node_names_and_namespaces()
            if name == "controller" and ns.strip("/")
        )
        with self._lock:
            for car in cars:
                if car not in self._status_subs:
                    self._status_subs[car] = self.create_subscription(
                        CarStatus,
                        interfaces.STATUS.on(car),
                        self._status_callback(car),
                        STATUS_QOS,
                    )
                    self.fleet.car(car)
                    self._heard.notify_all()  # without a key, found is a car of the fleet
        return cars

    def _status_callback(self, car: str) -> Callable[[CarStatus], None]:
        # With a key a car's status counts only when signed by it (integrity.StatusSigner):
        # a fake /bbN/status is refused and counted, never shown in place of the car's own.
        verifier = StatusVerifier(self._key, car)
        verifier.clock_ns = lambda: int(self.get_clock().now().nanoseconds)

        def on_status(msg: CarStatus) -> None:
            fields = {f: getattr(msg, f) for f in STATUS_FIELDS}
            now = time.monotonic()
            with self._lock:
                if not verifier.check(msg.header.frame_id, fields, now):
                    self.fleet.refuse_status(car, verifier.last_reason, now)
                    return
                self.fleet.update_status(car, fields, now)
                real = self.fleet.real(car)
                self._heard.notify_all()
                if real:
                    self.monitor.add(car, now, msg.speed, msg.distance)
            # The map and the history from this same reader, after the check: they hold
            # every status the page was shown, from the first, and none that was refused.
            if real:
                self.watch.on_status(car, msg)

        return on_status

    def _on_audit(self, msg: String) -> None:
        """What arrives on /station/audit: this station's own signed entries, or forged."""
        try:
            entry = json.loads(msg.data)
        except (ValueError, RecursionError):  # not JSON, or nested deeper than Python goes
            entry = None
        if isinstance(entry, dict) and self._audit_verifier.check_entry(entry, time.monotonic()):
            return
        self.forged_audit += 1
        why = self._audit_verifier.last_reason if isinstance(entry, dict) else "not an object"
        claimed = json.dumps(entry) if isinstance(entry, dict) else msg.data
        self._log(
            "station audit check",
            "forged-audit",
            f"an entry this station did not publish ({why}): {printable(claimed, 300)}",
            False,
            refusal=True,
        )

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        with self._lock:
            for status in msg.status:
                # Names look like "/bb1/sensor_hub: Tiva C link" or "bb1/controller".
                car, _, component = status.name.lstrip("/").partition("/")
                component = component.split(":", 1)[0].strip()
                if car in self.fleet.cars or car == status.hardware_id:
                    values = {kv.key: kv.value for kv in status.values}
                    values["_level"] = str(int.from_bytes(status.level, "little"))
                    values["_message"] = status.message
                    self.fleet.update_diagnostics(car, component or "node", values, now)

    def _evaluate_monitor(self) -> None:
        with self._lock:
            verdict = self.monitor.evaluate(time.monotonic(), natural_order(self.fleet.real_cars()))
            raised = verdict.alarm and not self._monitor_alarm
            cleared = self._monitor_alarm and not verdict.alarm
            self._monitor_alarm = verdict.alarm
        # On /station/audit, so a bag records when the station saw the platoon amplify.
        if raised:
            self._log("string-monitor", "string-unstable", verdict.detail, False)
        elif cleared:
            self._log("string-monitor", "string-stable-again", verdict.detail, True)

    def car_statuses(self) -> dict[str, dict[str, Any]]:
        """The latest raw ``status`` fields of every car (copies), by car name."""
        with self._lock:
            return {name: dict(rec.status) for name, rec in self.fleet.real_cars().items()}

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return {
                "master_on": self.state.master_on,
                "cars": self.fleet.snapshot(time.monotonic()),
                "monitor": {
                    **self.monitor.last.as_dict(),
                    "window_s": self.monitor.params.window_s,
                    "tolerance": self.monitor.params.tolerance,
                },
                "audit": [e.as_dict() for e in self._audit.recent(20)],
                "audit_counts": self._audit.counts(),
                "verdict": self.run_verdict,
                "security": self.security_snapshot(),
            }

    def security_snapshot(self) -> dict[str, Any]:
        """What the page's security banner shows (call with ``_lock`` held or not)."""
        with self._lock:
            return {
                "command_key": self.command_key,
                "key_fingerprint": self.key_fingerprint,
                "fleet_file": self.fleet.members is not None,
                "untrusted": self.fleet.untrusted(time.monotonic()),
                "forged_audit": self.forged_audit,
            }

    # The map, the cars' values, the status stream (FleetWatch) -----------------------------

    def _car_names(self) -> list[str]:
        with self._lock:
            return natural_order(self.fleet.cars)

    def map_view(self) -> dict[str, Any]:
        """Every car placed on the track map (``track_map``), JSON-ready."""
        return self.watch.view()

    def track(self) -> dict[str, Any] | None:
        """The map's track outline (metres in the map's frame), or None."""
        return self.watch.track()

    def add_status_listener(self, listener: StatusListener) -> None:
        """``listener(car, wall_time_s, fields)`` for every status of every car."""
        self.watch.add_status_listener(listener)

    def read_cars(
        self, cars: Iterable[str], timeout_s: float = 3.0
    ) -> concurrent.futures.Future[dict[str, dict[str, Any]]]:
        """Each car's controller parameters, read from the car now (at most ``timeout_s``
        each), with the command this station last sent it (``command``: None when it never
        sent one; the car then runs the message's defaults or another client's command)."""
        names = list(cars)
        with self._lock:
            commands = {c: dict(self._last_command[c]) if c in self._last_command else None
                        for c in names}  # fmt: skip
        read = self.watch.read(names, timeout_s)
        out: concurrent.futures.Future[dict[str, dict[str, Any]]] = concurrent.futures.Future()

        def done(future: concurrent.futures.Future[dict[str, dict[str, Any]]]) -> None:
            try:
                results = future.result()
            except Exception as err:  # say so rather than leave the page waiting
                results = {c: {"error": f"{type(err).__name__}: {err}"} for c in names}
            out.set_result({c: {**results.get(c, {}), "command": commands[c]} for c in names})

        read.add_done_callback(done)
        return out

    # Pushes ---------------------------------------------------------------------------------

    def push(
        self, config: Mapping[str, Any], cars: Iterable[str] | None, who: str
    ) -> concurrent.futures.Future[dict[str, dict[str, str]]]:
        """Apply one configuration to the chosen cars (all known cars when ``cars`` is None).

        Validation happens first, for all of it: a bad value raises ValueError and nothing is
        sent anywhere. The future resolves to ``{car: {"result": applied|rejected|unreachable,
        "reason": ...}}``.
        """
        try:
            param_values, command = plan_push(config)
        except ValueError as err:
            self._log(who, "push", f"rejected before sending: {err}", False)
            raise
        with self._lock:
            targets = select_cars(cars, self.fleet.real_cars())
        return self._push_pool.submit(self._push_all, param_values, command, targets, who)

    def _push_all(
        self, param_values: dict[str, Any], command: dict[str, Any], cars: list[str], who: str
    ) -> dict[str, dict[str, str]]:
        futures = {car: self._car_pool.submit(self._push_one, car, param_values, command)
                   for car in cars}  # fmt: skip
        results = {car: f.result() for car, f in futures.items()}
        summary = ", ".join(f"{c}: {r['result']}" for c, r in results.items())
        detail = json.dumps({"config": {**param_values, **command}, "results": summary})
        self._log(who, "push", detail, all(r["result"] == "applied" for r in results.values()))
        return results

    def _push_one(
        self, car: str, param_values: dict[str, Any], command: dict[str, Any]
    ) -> dict[str, str]:
        # Only to a car of the fleet (a name nobody runs, or a node with no signed status,
        # gets no publisher or client that would stay behind forever).
        if not self._wait_real(car, 1.0):
            why = "no signed status from it" if self.command_key else "never discovered"
            return {"result": "unreachable", "reason": f"not a car of this fleet ({why})"}
        client = self._client(car)
        if param_values:
            result = client.set_parameters(param_values, PUSH_TIMEOUT_S)
            if not result.ok:
                return result.as_dict()
        if command:
            with self._lock:
                merged = {**self._last_command.get(car, {}), **command}
                self._last_command[car] = merged
            # The car's own controller, not just any reader (a recorder, another station):
            # "applied" says the car has the command.
            if not client.wait_for_car_reader(CAR_READER_TIMEOUT_S):
                self._drop_client(car)
                return {"result": "unreachable", "reason": "no controller on car_command"}
            client.send(merged)
        return {"result": "applied", "reason": ""}

    def _client(self, car: str) -> CarClient:
        """``car``'s client: this station's signers, no status readers of its own (the
        fleet's are the station's), and a controller that starts later gets the current
        command again (it reads car_command volatile, so no history reaches it)."""
        with self._lock:
            client = self._car_clients.get(car)
            if client is None:
                client = CarClient(
                    self, car, command_signer=self._signer, push_signer=self._push_signer,
                    watch=False, resend_to_new_car=True,
                )  # fmt: skip
                self._car_clients[car] = client
            return client

    def _wait_real(self, car: str, timeout_s: float) -> bool:
        """Whether ``car`` is a car of the fleet, waiting a little for one not discovered yet
        (discovery runs every 0.5 s, a car's first signed status comes within 0.1 s): woken
        by each status the fleet takes."""
        deadline = time.monotonic() + timeout_s
        with self._heard:
            while not self.fleet.real(car):
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                self._heard.wait(remaining)
        return True

    def _drop_client(self, car: str) -> None:
        """Forget a car's client that found no controller."""
        with self._lock:
            client = self._car_clients.pop(car, None)
            self._last_command.pop(car, None)
        if client is not None:
            with contextlib.suppress(Exception):
                client.close()

    # Audit ----------------------------------------------------------------------------------

    def record_refused(self, who: str, operation: str, reason: str) -> AuditEntry:
        """Log a refused attempt (a wrong token, a foreign origin): counted at once, listed
        one by one up to the audit's budget, then summarised (``sats_car_ros.audit``)."""
        return self._log(who, operation, f"refused: {reason}", False, refusal=True)

    def log(self, who: str, operation: str, detail: str, ok: bool) -> AuditEntry:
        """Log an operation decided outside this node (the web server's own checks)."""
        return self._log(who, operation, detail, ok)

    def add_audit_listener(self, listener: Callable[[list[AuditEntry]], None]) -> None:
        """``listener`` gets each batch of published entries (from the audit timer's thread)."""
        self._audit_listeners.append(listener)

    def _log(
        self, who: str, operation: str, detail: str, ok: bool, refusal: bool = False
    ) -> AuditEntry:
        # Only counted here, on the caller's thread (the web server's event loop, which serves
        # the next e-stop): the publication, the log line and the pages come from the timer.
        entry = AuditEntry(time.time(), printable(who), printable(operation, 60),
                           printable(detail, 8000), ok)  # fmt: skip
        self._audit.add(entry, time.monotonic(), refusal=refusal)
        return entry

    def _publish_audit(self, entries: list[AuditEntry] | None = None) -> None:
        """Publish, log and hand to the listeners what the audit has due (timer callback)."""
        due = self._audit.take(time.monotonic()) if entries is None else entries
        if not due:
            return
        for entry in due:
            data = entry.as_dict()
            text = (
                self._audit_signer.sign(data, self.get_clock().now().nanoseconds)
                if self._audit_signer is not None
                else json.dumps(data)
            )
            self.pub_audit.publish(String(data=text))
            self.get_logger().info(
                f"{entry.operation} by {entry.who}: {'ok' if entry.ok else 'refused'} "
                f"{entry.detail}"
            )
        for listener in list(self._audit_listeners):
            listener(due)

    def flush_audit(self) -> None:
        """Publish everything still due now (the node is about to stop)."""
        self._publish_audit(self._audit.flush())

    def destroy_node(self) -> None:
        with contextlib.suppress(Exception):  # the last e-stop's entry goes into the bag
            self.flush_audit()
        self._push_pool.shutdown(wait=False, cancel_futures=True)
        self._car_pool.shutdown(wait=False, cancel_futures=True)
        self.watch.close()
        super().destroy_node()


def start_in_thread(
    node: Node, context: Any = None
) -> tuple[MultiThreadedExecutor, threading.Thread]:
    """Spin ``node`` in a background thread (the web server owns the main thread).

    A callback that raises is logged and counted (``executor.callback_errors``), and the spin
    goes on: an exception out of ``spin()`` would end this thread, and with it the heartbeat,
    the e-stop service and every push, while the page still looked alive. (Seen: a timer that
    another thread cancelled while the executor took it, "timer is canceled".)
    """
    executor = MultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(node)
    executor.callback_errors = 0  # type: ignore[attr-defined]

    def spin() -> None:
        while True:
            try:
                executor.spin()
                return  # shut down by its owner, or the context is
            except ExternalShutdownException:
                return
            except Exception as err:  # any callback's: logged, and the spin goes on
                executor.callback_errors += 1  # type: ignore[attr-defined]
                node.get_logger().error(
                    f"a callback failed ({executor.callback_errors} so far), spinning on: "  # type: ignore[attr-defined]
                    f"{type(err).__name__}: {err}",
                    throttle_duration_sec=5.0,
                )

    thread = threading.Thread(target=spin, name="master-executor", daemon=True)
    thread.start()
    return executor, thread


def main(args: list[str] | None = None) -> None:
    """Run the master node alone (no web page): e-stopped, e-stop service on /station/estop."""
    stop = stop_request.init(args)  # a signal ends the spin at a safe point (no traceback)
    node = MasterNode()
    try:
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        stop_request.spin(executor, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
