"""``sats-play``: publish a bag again, at its own pace (or faster, slower, looped).

    sats-play BAG [--rate 1.0] [--loop] [--topics T ...] [--remap /bb1=/bb7 ...]
                  [--clock [HZ]] [--delay S] [--wait-for-subscribers S]

Each topic is published with the type and the reliability/durability recorded in the bag (a
latched topic is latched again), from the recorded CDR bytes unchanged. ``--remap OLD=NEW``
renames a topic or a whole namespace (``/bb1=/bb7`` plays car bb1 as bb7); ``--clock``
publishes ``/clock`` (rosgraph_msgs/Clock) with the bag time, for nodes run with
``use_sim_time``. Message times are the recorded receive times (MCAP log time).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from sats_bag.bagio import BagError, iter_raw, read_info
from sats_bag.qos import playback_qos
from sats_bag.recorder import import_message, qos_to_rclpy
from sats_bag.rosinit import init_with_stop_event
from sats_bag.topics import TopicSelection, parse_remap, remap
from sats_car_ros import interfaces
from sats_car_ros.qos import CLOCK_QOS

PROG = "sats-play"


def log(text: str) -> None:
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)


@dataclass
class PlayStats:
    published: dict[str, int] = field(default_factory=dict)
    loops: int = 0
    clock_messages: int = 0
    skipped_topics: list[str] = field(default_factory=list)
    bag_duration_s: float = 0.0
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "published": dict(sorted(self.published.items())),
            "message_count": sum(self.published.values()),
            "loops": self.loops,
            "clock_messages": self.clock_messages,
            "skipped_topics": self.skipped_topics,
            "bag_duration_s": self.bag_duration_s,
            "wall_s": self.wall_s,
        }


class Player:
    """Publishes one bag through ``node``; ``run`` blocks until done or ``stop`` is set."""

    def __init__(
        self,
        node: Any,
        bag: str | Path,
        *,
        rate: float = 1.0,
        loop: bool = False,
        selection: TopicSelection | None = None,
        remaps: Sequence[tuple[str, str]] = (),
        clock_hz: float = 0.0,
        say: Callable[[str], None] = log,
    ) -> None:
        if not rate > 0:
            raise ValueError("rate must be > 0")
        self.node = node
        self.bag = Path(bag)
        self.rate = rate
        self.loop = loop
        self.remaps = list(remaps)
        self.clock_hz = clock_hz
        self.say = say
        self.info = read_info(bag)
        selection = selection or TopicSelection(all_topics=True)
        self.stats = PlayStats()
        self.publishers: dict[str, tuple[Any, str]] = {}  # bag topic -> (publisher, out name)
        for name, topic in sorted(self.info.topics.items()):
            if not selection.matches(name) or topic.count == 0:
                continue
            try:
                msg_class = import_message(topic.type)
            except (ImportError, AttributeError, ValueError) as err:
                self.stats.skipped_topics.append(name)
                say(f"skipping {name}: type {topic.type} not importable ({err})")
                continue
            out = remap(name, self.remaps)
            qos = qos_to_rclpy(playback_qos(topic.offered_qos))
            self.publishers[name] = (node.create_publisher(msg_class, out, qos), out)
        self._clock_pub: Any = None
        if clock_hz > 0:
            self._clock_pub = node.create_publisher(Clock, interfaces.CLOCK.name, CLOCK_QOS)

    def wait_for_subscribers(self, timeout_s: float, stop: threading.Event) -> bool:
        """Wait until every output topic has a subscriber (or the timeout passes)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not stop.is_set():
            if all(p.get_subscription_count() > 0 for p, _ in self.publishers.values()):
                return True
            time.sleep(0.02)
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        msg = Clock()
        msg.clock.sec = bag_ns // 1_000_000_000
        msg.clock.nanosec = bag_ns % 1_000_000_000
        self._clock_pub.publish(msg)
        self.stats.clock_messages += 1

    def _sleep_until(self, due: float, origin: float, bag0: int, stop: threading.Event) -> None:
        """Sleep to ``due`` (monotonic s), publishing /clock on its period meanwhile."""
        while not stop.is_set():
            now = time.monotonic()
            if self._clock_pub is not None and now >= self._next_clock:
                self._publish_clock(bag0 + int((now - origin) * self.rate * 1e9))
                self._next_clock = max(self._next_clock + 1.0 / self.clock_hz, now)
            if now >= due:
                return
            wake = due if self._clock_pub is None else min(due, self._next_clock)
            time.sleep(min(max(wake - now, 0.0), 0.05))

    def run(self, stop: threading.Event) -> PlayStats:
        topics = sorted(self.publishers)
        if not topics:
            self.say("nothing to play (no selected topic with messages)")
            return self.stats
        started = time.monotonic()
        self._next_clock = started
        while not stop.is_set():
            origin = time.monotonic()
            bag0: int | None = None
            last = 0
            for raw in iter_raw(self.bag, topics):
                if bag0 is None:
                    bag0 = raw.log_time_ns
                due = origin + (raw.log_time_ns - bag0) / 1e9 / self.rate
                self._sleep_until(due, origin, bag0, stop)
                if stop.is_set():
                    break
                pub, out = self.publishers[raw.topic]
                pub.publish(raw.data)
                self.stats.published[out] = self.stats.published.get(out, 0) + 1
                last = raw.log_time_ns
            if bag0 is not None:
                self.stats.bag_duration_s = (last - bag0) / 1e9
            self.stats.loops += 1
            if not self.loop:
                break
        self.stats.wall_s = time.monotonic() - started
        return self.stats


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Publish a bag's messages again.")
    p.add_argument("bag", help="bag folder or .mcap file")
    p.add_argument("-r", "--rate", type=_rate, default=1.0, help="speed factor (default 1)")
    p.add_argument("-l", "--loop", action="store_true", help="start again at the end")
    p.add_argument(
        "--topics", nargs="+", default=[], metavar="TOPIC",
        help="only these topics (names or shell patterns, as recorded)",
    )  # fmt: skip
    p.add_argument("-x", "--exclude", metavar="REGEX", help="leave out topics matching this")
    p.add_argument(
        "--remap", action="append", default=[], metavar="OLD=NEW",
        help="rename a topic or a namespace, e.g. /bb1=/bb7 (repeatable)",
    )  # fmt: skip
    p.add_argument(
        "--clock", nargs="?", type=_rate, const=100.0, default=0.0, metavar="HZ",
        help="publish /clock with the bag time (default 100 Hz)",
    )  # fmt: skip
    p.add_argument("--delay", type=float, default=0.5, metavar="S", help="wait before playing")
    p.add_argument(
        "--wait-for-subscribers", type=float, default=0.0, metavar="S",
        help="first wait up to S seconds until every played topic has a subscriber",
    )  # fmt: skip
    p.add_argument(
        "--linger", type=float, default=0.5, metavar="S",
        help="keep the publishers this long after the end (reliable delivery)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print what was published as JSON")
    p.add_argument("--node-name", default="sats_player")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(["prog", *raw])[1:])
    try:
        remaps = [parse_remap(r) for r in args.remap]
        selection = TopicSelection(tuple(args.topics), not args.topics, args.exclude)
    except (ValueError, re.error) as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2
    for value, name in ((args.delay, "--delay"), (args.wait_for_subscribers, "--wait-for-…"),
                        (args.linger, "--linger")):  # fmt: skip
        if not value >= 0:
            print(f"{PROG}: {name} must be >= 0", file=sys.stderr)
            return 2
    stop = init_with_stop_event(raw)
    node = rclpy.create_node(args.node_name)
    try:
        try:
            player = Player(
                node,
                args.bag,
                rate=args.rate,
                loop=args.loop,
                selection=selection,
                remaps=remaps,
                clock_hz=args.clock,
            )
        except (BagError, ValueError, OSError) as err:
            print(f"{PROG}: {err}", file=sys.stderr)
            return 2
        if args.wait_for_subscribers > 0:
            player.wait_for_subscribers(args.wait_for_subscribers, stop)
        stop.wait(args.delay)
        log(f"playing {args.bag} ({len(player.publishers)} topics, rate {args.rate:g})")
        try:
            stats = player.run(stop)
        except BagError as err:
            print(f"{PROG}: {err}", file=sys.stderr)
            return 2
        stop.wait(args.linger)
        if args.json:
            print(json.dumps(stats.as_dict()), flush=True)
        log(
            f"published {sum(stats.published.values())} messages on "
            f"{len(stats.published)} topics in {stats.wall_s:.2f} s"
        )
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
