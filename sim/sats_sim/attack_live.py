"""``sats-attack``: a scenario's network-level attacks on a live ROS graph (SIL or cars).

The attacks a rogue machine on the lab network can mount without touching a car, run from a
real rclpy node exactly as an attacker would:

* ``rogue_command``: forged ``car_command`` to the target (``unsigned``: the car's name as
  ``frame_id``, what ``ros2 topic pub`` or an unmodified station sends; ``wrong_key``: a
  signature under a guessed key), every ``period_s``;
* ``rogue_master``: a forged ``/master`` arm (off -> on), then ``on`` heartbeats every
  ``period_s`` (``replay`` needs a recording and is fast-mode only);
* ``gains``: a malicious gain push through the target's **parameter service** (Table 5.1's
  row as the nominal ``kp``/``kd``/``h``): ROS 2 parameter services are unauthenticated, so it
  is applied; the original values are pushed back when the attack ends (or on Ctrl-C).

Sensor-level attacks (lidar, camera, GPS) need the hardware edge: they run in the simulators
(``sats-sim attack``, ``sats-sim run --attack``), not here. Times count from the start of the
command; the station is not touched (``station_estop_s`` of a ``rogue_master`` is the
operator's to do).

Safety: every controller says whether it drives a simulated car (its read-only parameter
``simulated``, set by the SIL). Unless each target answers ``true``, ``sats-attack`` refuses
to run; ``--real-cars`` is the explicit, logged decision to attack real cars.

The SIL (``sats-sim run --attack``) runs the same ``LiveAttacker`` in its own process.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from sats_car_ros import interfaces
from sats_sim.attacks import Attack, load_scenario

NETWORK_KINDS = frozenset({"rogue_command", "rogue_master", "gains"})
TICK_S = 0.02
PARAM_TIMEOUT_S = 5.0
GAIN_NAMES = ("kp", "kd", "h")
WRONG_KEY = b"attacker-guess-of-the-key"


def network_attacks(attacks: Iterable[Attack]) -> tuple[Attack, ...]:
    return tuple(a for a in attacks if a.kind in NETWORK_KINDS)


def attack_gains(a: Attack) -> dict[str, float]:
    """The nominal-gain values a ``gains`` attack pushes (its Table 5.1 row)."""
    from sats_sim.research.gains import TABLE_5_1  # noqa: PLC0415

    g = TABLE_5_1[a.param("gains")]
    return {"kp": float(g.kp), "kd": float(g.kd), "h": float(g.h)}


class LiveAttacker:
    """The network attacks of one scenario, driven by a timer of ``node`` (spun elsewhere).

    ``t0`` is the time the attack times count from, seconds on ``node``'s clock (simulated
    time in the SIL, so a slow machine stretches the attack with the run). ``report()`` says
    what was sent and what the cars answered (a parameter service's result is the car's own).
    """

    def __init__(self, node: Any, attacks: Iterable[Attack], t0: float | None = None) -> None:
        self.node = node
        self.attacks = network_attacks(attacks)
        self.t0 = self.now_s() if t0 is None else t0
        self._lock = threading.Lock()
        self._pubs: dict[str, Any] = {}
        self._cars: dict[tuple[str, str], Any] = {}  # (car, forgery): its CarClient
        self._next: dict[int, float] = {}
        self._started: set[int] = set()
        self._ended: set[int] = set()
        self._saved: dict[int, dict[str, float]] = {}
        self.sent: dict[str, int] = {"car_command": 0, "master": 0}
        self.param_results: list[dict[str, Any]] = []
        # The parameter calls wait for the car's answers: on a thread of their own, in order
        # (a restore after its push), never on the executor's that must deliver the answers.
        self._calls = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="attack-params")
        self._pending: list[concurrent.futures.Future[None]] = []
        self._closed = False
        self._timer = node.create_timer(TICK_S, self._tick)

    @property
    def end_s(self) -> float:
        """When the last attack ends, seconds from ``t0`` (inf: one runs to the end)."""
        return max((a.start_s + a.duration_s for a in self.attacks), default=0.0)

    def _publisher(self, msg_type: Any, topic: str) -> Any:
        from sats_car_ros.qos import COMMAND_QOS  # noqa: PLC0415

        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(msg_type, topic, COMMAND_QOS)
        return self._pubs[topic]

    def _car(self, car: str, forgery: str = "unsigned") -> Any:
        """The client of ``car`` (``wrong_key``: it signs under the attacker's guessed key)."""
        from sats_car_ros.car_client import CarClient  # noqa: PLC0415
        from sats_car_ros.integrity import CommandSigner  # noqa: PLC0415

        if (car, forgery) not in self._cars:
            signer = CommandSigner(WRONG_KEY, "rogue") if forgery == "wrong_key" else None
            self._cars[car, forgery] = CarClient(self.node, car, command_signer=signer, watch=False)
        return self._cars[car, forgery]

    def now_s(self) -> float:
        return float(self.node.get_clock().now().nanoseconds) * 1e-9

    def _tick(self) -> None:
        if self._closed:
            # Cancelled here, on the executor's thread: a cancel from another thread while the
            # executor takes the timer raises there ("timer is canceled") and ends its spin.
            self._timer.cancel()
            return
        t = self.now_s() - self.t0
        with self._lock:
            for i, a in enumerate(self.attacks):
                if a.kind == "gains":
                    self._gains(i, a, t)
                elif a.active(t) and t >= self._next.get(i, -math.inf):
                    self._next[i] = t + a.param("period_s")
                    if a.kind == "rogue_command":
                        self._rogue_command(a)
                    else:
                        self._rogue_master(i, a)

    def _rogue_command(self, a: Attack) -> None:
        self._car(a.target, a.param("forgery")).send(a.param("fields"))
        self.sent["car_command"] += 1

    def _rogue_master(self, i: int, a: Attack) -> None:
        from sats_car_msgs.msg import MasterCommand  # noqa: PLC0415
        from sats_car_ros.integrity import MasterSigner  # noqa: PLC0415

        pub = self._publisher(MasterCommand, interfaces.MASTER.name)
        values = (True,) if i in self._started else (False, True)  # the first: an arm pulse
        self._started.add(i)
        signer = MasterSigner(WRONG_KEY, "rogue") if a.param("forgery") == "wrong_key" else None
        for on in values:
            msg = MasterCommand(master_on=on)
            msg.header.stamp = self.node.get_clock().now().to_msg()
            if signer is not None:
                stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                msg.header.frame_id = signer.sign(on, False, stamp_ns)
            pub.publish(msg)
            self.sent["master"] += 1

    def _gains(self, i: int, a: Attack, t: float) -> None:
        if a.active(t) and i not in self._started:
            self._started.add(i)
            self._push(i, a, attack_gains(a), save=True)
        elif i in self._started and not a.active(t) and i not in self._ended:
            self._ended.add(i)
            self.restore_one(i, a)

    def _push(self, i: int, a: Attack, values: dict[str, float] | None, save: bool) -> None:
        """Push ``values`` (None: the originals saved by the attack's push, once it is done)
        to the target's parameter service, from the parameter thread."""
        client = self._car(a.target)

        def call() -> None:
            note = ""
            if save:
                # The originals first, and the push once they are in: the car serves its get
                # and set services in any order, and a set served first would be "restored"
                # to itself.
                got = client.get_parameters(GAIN_NAMES, PARAM_TIMEOUT_S)
                if got.ok:
                    self._saved[i] = {n: float(got.values[n]) for n in GAIN_NAMES}
                else:  # the car went away: nothing to restore to
                    note = f"originals unknown: {got.reason}"
            pushed = self._saved.get(i) if values is None else values
            if not pushed:
                return
            entry: dict[str, Any] = {"car": a.target, "values": pushed, "result": "pending"}
            if note:
                entry["restore"] = note
            self.param_results.append(entry)
            result = client.set_parameters({k: float(v) for k, v in pushed.items()},
                                           PARAM_TIMEOUT_S)  # fmt: skip
            entry["result"], entry["reason"] = result.result, result.reason

        self._pending.append(self._calls.submit(call))

    def restore_one(self, i: int, a: Attack) -> None:
        self._push(i, a, None, save=False)

    def restore(self) -> None:
        """Push every attacked car's original gains back (the end, or an interruption)."""
        with self._lock:
            for i, a in enumerate(self.attacks):
                if a.kind == "gains" and i in self._started and i not in self._ended:
                    self._ended.add(i)
                    self.restore_one(i, a)

    def wait_pushes(self, timeout_s: float) -> bool:
        """Wait until every parameter push has its answer (the node is spun elsewhere)."""
        with self._lock:
            pending = list(self._pending)
        _, not_done = concurrent.futures.wait(pending, timeout=timeout_s)
        return not not_done

    def close(self) -> None:
        """No more attacks: the timer's next call cancels it (see ``_tick``)."""
        self._closed = True
        self._calls.shutdown(wait=False, cancel_futures=True)

    def report(self) -> dict[str, Any]:
        with self._lock:
            return {
                "attacks": [a.kind for a in self.attacks],
                "sent": dict(self.sent),
                "parameter_pushes": [dict(e) for e in self.param_results],
            }


# The SIL check ----------------------------------------------------------------------------


def discover_cars(node: Any) -> list[str]:
    """Namespaces running a node named ``controller``, as the station finds cars."""
    from sats_car_ros.station import natural_order  # noqa: PLC0415

    return natural_order(
        {ns.strip("/") for name, ns in node.get_node_names_and_namespaces()
         if name == "controller" and ns.strip("/")}
    )  # fmt: skip


def simulated_flags(
    node: Any, cars: Iterable[str], timeout_s: float = PARAM_TIMEOUT_S
) -> dict[str, bool | None]:
    """Each car's ``simulated`` parameter (None: no answer, or a controller without it)."""
    from sats_car_ros.car_client import CarClient  # noqa: PLC0415

    out: dict[str, bool | None] = {}
    for car in cars:
        client = CarClient(node, car, watch=False)
        try:
            read = client.get_parameters(["simulated"], timeout_s)
        finally:
            client.close()
        value = read.values.get("simulated")
        # An undeclared parameter comes back as NOT_SET (None); only a bool counts.
        out[car] = value if read.ok and isinstance(value, bool) else None
    return out


def refusal(flags: dict[str, bool | None], real_cars: bool) -> str:
    """The one-line reason to refuse, or '' when the attack may run."""
    if real_cars:
        return ""
    unsafe = [c for c, v in flags.items() if v is not True]
    if not flags:
        return "no car (controller node) found on this ROS graph"
    if unsafe:
        what = ", ".join(f"{c} ({'no answer' if flags[c] is None else 'simulated=false'})"
                         for c in unsafe)  # fmt: skip
        return (
            f"refusing: not marked simulated: {what}. These may be real cars; pass "
            "--real-cars to attack them on purpose"
        )
    return ""


# The command ------------------------------------------------------------------------------


def _spin_in_thread(node: Any) -> tuple[Any, threading.Thread]:
    from rclpy.executors import MultiThreadedExecutor  # noqa: PLC0415

    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    return executor, thread


def run(args: argparse.Namespace, out: Callable[[str], None] = print) -> int:
    import rclpy  # noqa: PLC0415

    scenario = load_scenario(args.scenario)
    attacks = network_attacks(scenario.attacks)
    skipped = sorted({a.kind for a in scenario.attacks} - NETWORK_KINDS)
    replays = [a for a in attacks if a.kind == "rogue_master" and a.param("forgery") == "replay"]
    if replays:
        raise ValueError("rogue_master forgery 'replay' needs a recording: fast mode only")
    if not attacks:
        raise ValueError(f"{scenario.name}: no network-level attack in it (kinds: "
                         f"{', '.join(skipped)}: simulators only)")  # fmt: skip
    rclpy.init(args=args.ros_args)
    node = rclpy.create_node("sats_attack")
    executor, spin_thread = _spin_in_thread(node)
    attacker: LiveAttacker | None = None
    try:
        deadline = time.monotonic() + args.discover_s
        cars = discover_cars(node)
        targets = {a.target for a in attacks if a.kind != "rogue_master"}
        while time.monotonic() < deadline and not (cars and targets <= set(cars)):
            time.sleep(0.2)
            cars = discover_cars(node)
        flags = simulated_flags(node, cars)
        reason = refusal(flags, args.real_cars)
        if reason:
            out(f"sats-attack: {reason}")
            return 2
        missing = sorted(targets - set(cars))
        if missing:
            out(f"sats-attack: target car(s) not on the graph: {', '.join(missing)}")
            return 2
        if args.real_cars:
            real = [c for c, v in flags.items() if v is not True]
            node.get_logger().warning(
                f"--real-cars: attacking {', '.join(real) or 'no'} real car(s)"
            )
        if skipped:
            out(f"sats-attack: skipped (simulators only): {', '.join(skipped)}")
        attacker = LiveAttacker(node, attacks)
        end = attacker.end_s
        limit = (
            args.duration if args.duration else (end if math.isfinite(end) else scenario.duration_s)
        )
        out(f"sats-attack: {scenario.name} on {', '.join(cars)} for {limit:.0f} s "
            f"({', '.join(sorted({a.kind for a in attacks}))})")  # fmt: skip
        time.sleep(limit)
    except KeyboardInterrupt:
        out("sats-attack: interrupted")
    finally:
        report: dict[str, Any] = {}
        if attacker is not None:
            attacker.restore()
            attacker.wait_pushes(PARAM_TIMEOUT_S)
            attacker.close()
            report = attacker.report()
        executor.shutdown()
        # The spin thread must be out of rclpy's C++ code before the interpreter exits, or the
        # process aborts ("terminate called without an active exception", exit -6).
        spin_thread.join(timeout=5.0)
        node.destroy_node()
        rclpy.try_shutdown()
        if report:
            out(json.dumps({"scenario": scenario.name, **report}))
    return 0


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args  # noqa: PLC0415

    raw = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="sats-attack", description=__doc__.split("\n\n")[0])
    p.add_argument("scenario", help="a shipped scenario's name or a YAML file")
    p.add_argument(
        "--real-cars",
        action="store_true",
        help="attack controllers that are not marked simulated (real cars), on purpose",
    )
    p.add_argument("--duration", type=float, default=0.0, help="seconds (default: the scenario's)")
    p.add_argument("--discover-s", type=float, default=5.0, help="wait this long for the cars")
    args = p.parse_args(remove_ros_args(["sats-attack", *raw])[1:])
    args.ros_args = ["sats-attack", *raw]
    try:
        return run(args)
    except ValueError as err:
        print(f"sats-attack: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
