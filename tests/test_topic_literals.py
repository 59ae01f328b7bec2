"""Every car topic a test names is a topic of the contract (``sats_car_ros.interfaces``).

The tests spell topics the way a lab types them (``/bb1/status``, ``f"{NS}/car_command"``, a
bag's recorded names): that is the point of a test of the wire. This test ties those
spellings to the one interface module, so that a topic renamed in the module (or misspelt in a
test, which would then wait on a topic nobody writes) fails here by name, not as a timeout
somewhere else.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from sats_car_ros import interfaces

TESTS = Path(__file__).resolve().parent
CAR_LITERAL = re.compile(r"^/bb[0-9a-z_]*/([a-z_][a-z_/]*)$")  # "/bb1/status"
SUFFIX = re.compile(r"^/([a-z_][a-z_/]*)$")  # the "/status" of f"{NS}/status"
# A car's nodes (their names: parameter files and launch arguments say /bb1/controller).
NODES = {"controller", "camera", "sensor_hub"}
# Names that are deliberately outside the contract, each for its test.
NOT_TOPICS = {
    "not_a_car_topic": "test_bag_record: a topic outside the recorder's selection",
    "other": "test_bag_schema: a name the bag tools do not know",
    "status/x": "test_bag_schema: a name that only starts like a car topic",
    "sim/truth/fix": "test_bag_foxglove: the bridge's LocationFix channel derived from sim/truth",
}


def names_in(source: str) -> list[tuple[int, str]]:
    """(line, car-relative name) of every per-car name a module spells."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if m := CAR_LITERAL.match(node.value):
                out.append((node.lineno, m.group(1)))
        elif isinstance(node, ast.JoinedStr) and len(node.values) == 2:
            head, tail = node.values
            if (
                isinstance(head, ast.FormattedValue)
                and isinstance(tail, ast.Constant)
                and isinstance(tail.value, str)
                and (m := SUFFIX.match(tail.value))
            ):
                out.append((node.lineno, m.group(1)))
    return out


def test_the_scan_finds_both_spellings() -> None:
    """The scan itself: a literal and an f-string, not a global topic or a file path."""
    got = names_in('a = "/bb2/status"\nb = f"{NS}/car_command"\nc = "/master"\nd = "/tmp/x.y"\n')
    assert got == [(1, "status"), (2, "car_command")]


def test_every_car_topic_a_test_names_is_in_the_contract() -> None:
    topics = {t.name for t in interfaces.TOPICS if t.per_car}
    unknown = []
    seen: set[str] = set()
    for path in sorted(TESTS.rglob("*.py")):
        for line, name in names_in(path.read_text(encoding="utf-8")):
            seen.add(name)
            if name not in topics and name not in NODES and name not in NOT_TOPICS:
                unknown.append(f"{path.relative_to(TESTS)}:{line}: {name}")
    assert not unknown, "names no topic of sats_car_ros.interfaces has:\n" + "\n".join(unknown)
    # The exceptions stay true: each is still used (a stale entry would hide a real name).
    assert set(NOT_TOPICS) <= seen, set(NOT_TOPICS) - seen
    assert topics & seen, "the scan found no car topic at all"
