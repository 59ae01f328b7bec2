"""Which topics a bag holds, which car each belongs to, and topic remapping. No ROS.

The default selection is every car's topics (``/<car>/<topic>`` for the per-car topics of the
design's topic table and the simulator's ``sim/truth``) and the global ``/master``,
``/diagnostics`` and ``/station/audit``. A car is any first-level namespace that has one of the
per-car topics, so a car that appears while recording is picked up by the same rule.
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from sats_car_ros import interfaces

# The contract's topics (sats_car_ros.interfaces) a bag holds by default.
CAR_TOPICS = tuple(
    t.name
    for t in (
        interfaces.SENSOR_DATA,
        interfaces.GPS,
        interfaces.CAMERA_BLOCKS,
        interfaces.CAR_COMMAND,
        interfaces.CONTROLLER_COMMAND,
        interfaces.KALMAN_DATA,
        interfaces.STATUS,
        interfaces.SIM_TRUTH,
    )
)
GLOBAL_TOPICS = (interfaces.MASTER.name, interfaces.DIAGNOSTICS.name, interfaces.AUDIT.name)

_CAR_TOPIC = re.compile(
    r"^/([A-Za-z][A-Za-z0-9_]*)/(" + "|".join(re.escape(t) for t in CAR_TOPICS) + r")$"
)


def normalise(topic: str) -> str:
    """An absolute topic name: ``bb1/status`` -> ``/bb1/status``; no trailing slash."""
    topic = topic.strip()
    if not topic.startswith("/"):
        topic = "/" + topic
    return topic.rstrip("/") or "/"


def car_of(topic: str) -> str | None:
    """``/bb1/status`` -> ``bb1``; None for a topic that is not a per-car topic."""
    m = _CAR_TOPIC.match(topic)
    return m.group(1) if m else None


def car_topic(topic: str) -> tuple[str, str] | None:
    """``/bb1/camera/blocks`` -> (``bb1``, ``camera/blocks``)."""
    m = _CAR_TOPIC.match(topic)
    return (m.group(1), m.group(2)) if m else None


def is_hidden(topic: str) -> bool:
    """ROS hides names with a component starting with an underscore."""
    return any(part.startswith("_") for part in topic.split("/") if part)


@dataclass(frozen=True)
class TopicSelection:
    """What to record. ``patterns``: exact names or shell patterns (``/bb*/status``)."""

    patterns: tuple[str, ...] = ()
    all_topics: bool = False
    exclude: str | None = None  # a regular expression searched in the topic name

    def __post_init__(self) -> None:
        if self.exclude is not None:
            re.compile(self.exclude)  # a bad expression fails at once, not per topic

    def matches(self, topic: str) -> bool:
        if self.exclude is not None and re.search(self.exclude, topic):
            return False
        if self.all_topics:
            return not is_hidden(topic) and topic not in ("/rosout", "/parameter_events")
        if self.patterns:
            return any(fnmatch.fnmatchcase(topic, normalise(p)) for p in self.patterns)
        return car_of(topic) is not None or topic in GLOBAL_TOPICS

    def select(self, topics: Iterable[str]) -> list[str]:
        return sorted(t for t in topics if self.matches(t))


def parse_remap(rule: str) -> tuple[str, str]:
    """``/bb1=/bb7`` -> (``/bb1``, ``/bb7``). Raises ValueError on a malformed rule."""
    old, sep, new = rule.partition("=")
    if not sep or not old.strip() or not new.strip():
        raise ValueError(f"remap rule {rule!r}: expected OLD=NEW, e.g. /bb1=/bb7")
    return normalise(old), normalise(new)


def remap(topic: str, rules: Sequence[tuple[str, str]]) -> str:
    """Apply the first matching rule: a whole name, or a namespace prefix (``/bb1`` -> ``/bb7``
    turns ``/bb1/status`` into ``/bb7/status`` but leaves ``/bb10/status`` alone)."""
    for old, new in rules:
        if topic == old:
            return new
        if old == "/":
            return new.rstrip("/") + topic
        if topic.startswith(old + "/"):
            return new.rstrip("/") + topic[len(old) :]
    return topic
