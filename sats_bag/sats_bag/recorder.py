"""``sats-record``: record every car's topics (or the ones named) to an MCAP bag.

    sats-record --out DIR [TOPIC|PATTERN ...] [--all] [--exclude REGEX]
                [--max-bag-size 100M] [--max-bag-duration 600] [--flush-interval 0.5]

A thin node around ``bagio.BagWriter``: it discovers topics (every ``--discovery-period``, so a
car that starts while recording is recorded from its first messages on), subscribes to each
with the raw (serialized) rclpy subscription and a QoS compatible with every publisher
(``qos.recording_qos``), and hands the CDR bytes to the writer. It spins rclpy's
EventsExecutor (``sats_car_ros.runtime``): a message costs its callback, where the
SingleThreadedExecutor rebuilt a wait set of every subscription around each one. The pinned
rclpy's EventsExecutor cannot call a callback that takes the message's info, so the receive
time is the callback's (``time.time_ns()``) and the publish time the same;
``SATS_EXECUTOR=single`` records the DDS receive and source timestamps as before. SIGINT and
SIGTERM stop it cleanly: what is queued is taken, the last chunk, the summary and
``metadata.yaml`` are written. SIGKILL loses at most the open chunk, at most
``--flush-interval`` of data (``sats-bag salvage DIR`` makes such a bag readable).

Log times are the receive time; with ``--ros-args -p use_sim_time:=true`` (the
software-in-the-loop) they are the node's clock, simulated time from ``/clock``, as rosbag2
records, so a report reads the bag on the run's own time axis; nothing is recorded before the
first ``/clock``. Discovery and flushing stay on the steady clock either way: simulated time
that stands still must not stop them (the flush bounds what a crash loses in real time).
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import threading
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from sats_bag.bagio import BagError, BagWriter, TopicSpec
from sats_bag.qos import Qos, recording_qos
from sats_bag.rosinit import init_with_stop_event
from sats_bag.schema import DefinitionCache, DefinitionNotFoundError
from sats_bag.topics import TopicSelection
from sats_car_ros import interfaces
from sats_car_ros.qos import profile
from sats_car_ros.runtime import SPIN_SLICE_S, is_events, make_executor

PROG = "sats-record"
STOP_POLL_S = 0.05  # how often the spin looks at a signal, the --duration and a write error


def log(text: str) -> None:
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)


def parse_size(text: str) -> int:
    """``100M`` -> 104857600; plain numbers are bytes."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([kKmMgG]?)[iI]?[bB]?\s*", text)
    if m is None:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a size such as 500K, 100M, 2G")
    scale = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30}[m.group(2).lower()]
    return int(float(m.group(1)) * scale)


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not value >= 0:  # also NaN
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number >= 0")
    return value


def _positive(text: str) -> float:
    value = _non_negative(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0")
    return value


def import_message(type_name: str) -> Any:
    """``pkg/msg/Type`` -> the generated Python class."""
    pkg, folder, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{folder}"), name)


def qos_from_rclpy(profile: Any) -> Qos:
    def word(policy: Any) -> str:
        return str(getattr(policy, "name", policy)).lower()

    return Qos(
        reliability=word(profile.reliability),
        durability=word(profile.durability),
        history=word(profile.history),
        depth=int(profile.depth),
        deadline_ns=int(profile.deadline.nanoseconds),
        lifespan_ns=int(profile.lifespan.nanoseconds),
        liveliness=word(profile.liveliness),
        liveliness_lease_ns=int(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def qos_to_rclpy(qos: Qos) -> Any:
    return profile(
        interfaces.Qos(
            "reliable" if qos.reliability == "reliable" else "best_effort",
            "transient_local" if qos.durability == "transient_local" else "volatile",
            max(1, qos.depth),
        )
    )


def _weaker(new: Qos, old: Qos) -> bool:
    """True if ``new`` accepts a publisher ``old`` would not (a weaker request)."""
    return (new.reliability == "best_effort" and old.reliability == "reliable") or (
        new.durability == "volatile" and old.durability == "transient_local"
    )


class Recorder:
    """Discovery and subscriptions of one recording; the node and the writer come from outside."""

    def __init__(
        self,
        node: Any,
        writer: BagWriter,
        selection: TopicSelection,
        definitions: DefinitionCache | None = None,
        say: Callable[[str], None] = log,
        with_info: bool = True,
    ) -> None:
        """``with_info``: take each message with its DDS timestamps (a two-argument callback,
        which the pinned rclpy's EventsExecutor cannot call: without it the receive time is
        the callback's and the publish time the same)."""
        self.node = node
        self.writer = writer
        self.selection = selection
        self.definitions = definitions or DefinitionCache()
        self.say = say
        self.subscriptions: dict[str, tuple[Any, Qos]] = {}
        self._warned: set[tuple[str, str]] = set()
        self._unusable: set[str] = set()
        self.received = 0
        self.with_info = with_info
        self.fatal: str | None = None
        self._lock = threading.Lock()
        # Simulated time: log times from the node's clock (module docstring).
        get = getattr(node, "get_parameter", None)
        sim_time = (
            get is not None
            and node.has_parameter("use_sim_time")
            and bool(get("use_sim_time").value)
        )
        self.log_clock: Any = node.get_clock() if sim_time else None

    def _warn_once(self, topic: str, text: str) -> None:
        if (topic, text) not in self._warned:
            self._warned.add((topic, text))
            self.say(f"skipping {topic}: {text}")

    def discover(self) -> list[str]:
        """Subscribe to every selected topic that has a publisher. Returns the new ones."""
        added: list[str] = []
        if self.log_clock is not None and self.log_clock.now().nanoseconds == 0:
            return added  # simulated time has not started: there is no log time yet
        try:
            names_and_types = self.node.get_topic_names_and_types()
        except Exception as err:  # the context is going away
            self.say(f"discovery failed: {err}")
            return added
        for name, types in names_and_types:
            if name in self._unusable or not self.selection.matches(name):
                continue
            if len(types) != 1:
                self._warn_once(name, f"published with several types {sorted(types)}")
                continue
            try:
                infos = self.node.get_publishers_info_by_topic(name)
            except Exception:
                continue
            if not infos:
                continue  # only subscribers so far: the QoS to ask for is not known yet
            offered = tuple(qos_from_rclpy(i.qos_profile) for i in infos)
            wanted = recording_qos(offered)
            current = self.subscriptions.get(name)
            if current is not None:
                if _weaker(wanted, current[1]):
                    self._resubscribe(name, types[0], wanted)
                continue
            if self._subscribe(name, types[0], offered, wanted, infos):
                added.append(name)
        return added

    def _subscribe(
        self, name: str, type_name: str, offered: tuple[Qos, ...], wanted: Qos, infos: Any
    ) -> bool:
        try:
            msg_class = import_message(type_name)
        except (ImportError, AttributeError, ValueError) as err:
            self._warn_once(name, f"type {type_name} not importable ({err})")
            return False
        try:
            definition = self.definitions.definition(type_name)
        except (DefinitionNotFoundError, ValueError, OSError) as err:
            self._warn_once(name, f"no message definition for {type_name} ({err})")
            return False
        type_hash = self.definitions.type_hash(type_name) or str(infos[0].topic_type_hash)
        if type_hash == "INVALID":
            type_hash = ""
        self.writer.add_topic(TopicSpec(name, type_name, definition, offered, type_hash))
        try:
            sub = self.node.create_subscription(
                msg_class, name, self._callback(name), qos_to_rclpy(wanted), raw=True
            )
        except Exception as err:
            self._unusable.add(name)
            self._warn_once(name, f"cannot subscribe ({err})")
            return False
        self.subscriptions[name] = (sub, wanted)
        self.say(f"+ {name} [{type_name}] {wanted.reliability} {wanted.durability}")
        return True

    def _resubscribe(self, name: str, type_name: str, wanted: Qos) -> None:
        sub, _ = self.subscriptions.pop(name)
        self.node.destroy_subscription(sub)
        msg_class = import_message(type_name)
        new = self.node.create_subscription(
            msg_class, name, self._callback(name), qos_to_rclpy(wanted), raw=True
        )
        self.subscriptions[name] = (new, wanted)
        self.say(f"~ {name}: a new publisher needs {wanted.reliability} {wanted.durability}")

    def _callback(self, topic: str) -> Callable[..., None]:
        writer = self.writer
        log_clock = self.log_clock

        def store(data: bytes, received: int, source: int, sequence: int) -> None:
            if log_clock is not None:
                received = log_clock.now().nanoseconds
            try:
                writer.write(topic, data, received, source, sequence)
                self.received += 1
            except (OSError, BagError) as err:
                if self.fatal is None:
                    self.fatal = f"cannot write {topic}: {err}"

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            received = int(info.get("received_timestamp") or 0) or time.time_ns()
            source = int(info.get("source_timestamp") or 0) or received
            store(data, received, source, int(info.get("publication_sequence_number") or 0))

        def on_bytes(data: bytes) -> None:
            now = time.time_ns()
            store(data, now, now, 0)

        return on_message if self.with_info else on_bytes


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Record ROS 2 topics to an MCAP bag in the rosbag2 layout "
        "(default: every car's topics, /master, /diagnostics, /station/audit).",
    )
    p.add_argument(
        "topics",
        nargs="*",
        metavar="TOPIC",
        help="topic names or shell patterns (/bb*/status); none: the default selection",
    )
    p.add_argument("-o", "--out", help="bag folder to create (default: sats_YYYYmmdd-HHMMSS)")
    p.add_argument("-a", "--all", action="store_true", help="every topic (but hidden ones)")
    p.add_argument("-x", "--exclude", metavar="REGEX", help="leave out topics matching this")
    p.add_argument(
        "--max-bag-size", type=parse_size, default=0, metavar="SIZE",
        help="start a new file after this many bytes (e.g. 100M; 0 = never)",
    )  # fmt: skip
    p.add_argument(
        "--max-bag-duration", type=_non_negative, default=0.0, metavar="S",
        help="start a new file after this many seconds of data (0 = never)",
    )  # fmt: skip
    p.add_argument(
        "--flush-interval", type=_positive, default=0.5, metavar="S",
        help="close and write the open chunk at least this often; a crash loses at most this "
        "much (default 0.5, at most 1)",
    )  # fmt: skip
    p.add_argument(
        "--chunk-size", type=parse_size, default=1 << 20, metavar="SIZE",
        help="largest chunk before compression (default 1M)",
    )  # fmt: skip
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    p.add_argument("--fsync", action="store_true", help="fsync at most once a second")
    p.add_argument(
        "--discovery-period", type=_positive, default=0.5, metavar="S",
        help="look for new topics this often (default 0.5)",
    )  # fmt: skip
    p.add_argument("--duration", type=_positive, metavar="S", help="stop after this long")
    p.add_argument("--node-name", default="sats_recorder")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(["prog", *raw])[1:])
    if args.flush_interval > 1.0:
        print(f"{PROG}: --flush-interval must be at most 1 s (crash loss bound)", file=sys.stderr)
        return 2
    try:
        selection = TopicSelection(tuple(args.topics), args.all, args.exclude)
    except re.error as err:
        print(f"{PROG}: --exclude: bad regular expression: {err}", file=sys.stderr)
        return 2
    out = Path(args.out or datetime.now().strftime("sats_%Y%m%d-%H%M%S"))
    try:
        writer = BagWriter(
            out,
            max_file_bytes=args.max_bag_size,
            max_file_duration_s=args.max_bag_duration,
            chunk_bytes=args.chunk_size,
            flush_interval_s=args.flush_interval,
            compression=args.compression,
            fsync=args.fsync,
        )
    except (BagError, OSError) as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2

    stop = init_with_stop_event(raw)
    node = rclpy.create_node(args.node_name)
    # The events executor: each message costs its callback, not a wait set rebuilt around
    # every subscription (with SingleThreadedExecutor.spin_once that was most of the cost).
    executor = make_executor()
    recorder = Recorder(node, writer, selection, with_info=not is_events(executor))
    executor.add_node(node)
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    node.create_timer(min(0.1, args.flush_interval / 4), writer.poll, clock=steady)
    node.create_timer(args.discovery_period, recorder.discover, clock=steady)
    deadline = time.monotonic() + args.duration if args.duration else None
    done = Future()

    def check_done() -> None:
        late = deadline is not None and time.monotonic() >= deadline
        if (stop.is_set() or recorder.fatal is not None or late) and not done.done():
            done.set_result(True)

    node.create_timer(STOP_POLL_S, check_done, clock=steady)
    recorder.discover()
    log(f"recording to {out}")
    code = 0
    try:
        while not done.done():
            # With a deadline: the pinned rclpy's EventsExecutor runs no timer without one
            # (sats_car_ros.runtime).
            executor.spin_until_future_complete(done, timeout_sec=SPIN_SLICE_S)
        # Take what DDS has queued for us before closing: nothing received is lost.
        drain_until = time.monotonic() + 0.5
        last = -1
        while recorder.fatal is None and time.monotonic() < drain_until:
            if recorder.received == last:
                break
            last = recorder.received
            for _ in range(50):
                executor.spin_once(timeout_sec=0.005)
    finally:
        if recorder.fatal is not None:
            log(recorder.fatal)
            code = 1
        try:
            info = writer.close()
            log(
                f"stopped: {info.message_count} messages on {len(info.topics)} topics "
                f"in {len(info.files)} file(s): {out}"
            )
        except (BagError, OSError) as err:
            log(f"closing the bag failed: {err} (run: sats-bag salvage {out})")
            code = 1
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
