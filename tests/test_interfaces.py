"""The interface module (``sats_car_ros.interfaces`` and ``.qos``) against everything that
restates it: the READMEs' topic tables, the messages' constants and fields, the nodes' topic
names, and the graph itself (a real controller over DDS, with a QoS override at launch)."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path
from typing import Any

import pytest

from sats_car_ros import interfaces
from sats_car_ros.interfaces import BY_NAME, TOPICS, Qos

ROOT = Path(__file__).resolve().parent.parent


def msg_class(type_name: str) -> Any:
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


# -- READMEs ---------------------------------------------------------------------------------


def test_root_readme_topic_table_is_the_modules() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert interfaces.readme_table() in text, (
        "README.md's topic table differs from sats_car_ros.interfaces: paste the output of "
        "`python -m sats_car_ros.interfaces` over it (or fix the module)"
    )


def table_rows(path: Path, header: str) -> list[list[str]]:
    """The rows of the markdown table whose header line starts with ``header``."""
    lines = path.read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def topic_of(cell: str) -> str:
    """```sensor_data` (was `tm4c`)`` -> ``sensor_data``."""
    m = re.match(r"`([^`]+)`", cell)
    assert m, cell
    return m.group(1)


# (README, its table's header, the column of the QoS, which end of the topic the package is)
PACKAGE_TABLES = [
    ("sats_sensor_hub/README.md", "| topic | type | QoS |", 2, "writer"),
    ("sats_pixy/README.md", "| topic | type | QoS |", 2, "writer"),
    ("sats_car_ros/README.md", "| topic | type | direction | QoS |", 3, "direction"),
]


@pytest.mark.parametrize(("readme", "header", "column", "end"), PACKAGE_TABLES)
def test_package_readme_topic_tables_agree(readme: str, header: str, column: int, end: str) -> None:
    wrong = []
    rows = table_rows(ROOT / readme, header)
    assert rows, f"{readme}: no topic table"
    for row in rows:
        topic = BY_NAME[topic_of(row[0])]
        side = end if end != "direction" else ("reader" if row[2] == "in" else "writer")
        qos: Qos = getattr(topic, side)
        if not row[column].startswith(qos.describe()):
            wrong.append(f"{readme} {topic.name}: {row[column]!r}, the {side} is {qos.describe()}")
        if readme == "sats_car_ros/README.md" and interfaces.readme_type(topic.type) not in row[1]:
            wrong.append(f"{readme} {topic.name}: type {row[1]}, not {topic.type}")
    assert not wrong, "\n".join(wrong)


# -- the profiles and the messages -----------------------------------------------------------


def test_rclpy_profiles_are_the_modules() -> None:
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        ReliabilityPolicy,
        qos_profile_sensor_data,
    )

    from sats_car_ros import qos

    names = [n for n in dir(interfaces) if n.endswith("_QOS")]
    assert len(names) >= 12
    for name in names:
        spec, profile = getattr(interfaces, name), getattr(qos, name)
        assert profile.history == HistoryPolicy.KEEP_LAST, name
        assert profile.depth == spec.depth, name
        assert profile.reliability.name.lower() == spec.reliability, name
        assert profile.durability.name.lower() == spec.durability, name
    # The car's sensor readers are rclpy's sensor-data profile, as before the module.
    assert qos_profile_sensor_data == qos.SENSOR_READER_QOS
    # A copy for an overridable entity: equal, not the same object (rclpy writes into it).
    own = qos.own_profile(qos.OUTPUT_QOS)
    assert own == qos.OUTPUT_QOS and own is not qos.OUTPUT_QOS
    own.reliability = ReliabilityPolicy.BEST_EFFORT
    own.durability = DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.OUTPUT_QOS.reliability == ReliabilityPolicy.RELIABLE


def test_every_topic_type_is_a_message_and_every_writer_serves_its_readers() -> None:
    for topic in TOPICS:
        assert msg_class(topic.type).__name__ == topic.type.rsplit("/", 1)[1]
        # A reader asks no more than the writer offers, or it never hears it.
        assert topic.writer.reliability == "reliable" or topic.reader.reliability == "best_effort"
        assert topic.writer.durability == "transient_local" or (
            topic.reader.durability == "volatile"
        )
    assert len({t.name for t in TOPICS}) == len(TOPICS)
    assert interfaces.STATUS.on("bb1") == "/bb1/status" == interfaces.STATUS.on("/bb1")
    assert interfaces.MASTER.on("bb1") == "/master"


def constants(msg: Any, prefix: str) -> dict[str, int]:
    return {k[len(prefix) :]: getattr(msg, k) for k in dir(msg) if k.startswith(prefix)}


def test_stop_reasons_and_their_names_are_the_messages() -> None:
    from sats_bag import report
    from sats_car_msgs.msg import CarStatus
    from sats_car_ros.safety import StopReason
    from sats_car_ros.station import REASON_NAMES

    reasons = constants(CarStatus, "REASON_")
    assert {r.name: int(r) for r in StopReason} == reasons
    assert set(REASON_NAMES) == set(reasons.values())
    assert len(set(REASON_NAMES.values())) == len(REASON_NAMES)
    assert report.REASON_MASTER_TIMEOUT == CarStatus.REASON_MASTER_TIMEOUT


def test_alarm_bits_and_range_sources_are_the_messages() -> None:
    from sats_bag import report
    from sats_car_msgs.msg import CarStatus
    from sats_car_ros import alarms
    from sats_car_ros.controller import RangeSource
    from sats_sim import verdict

    bits = constants(CarStatus, "ALARM_")
    assert {n: getattr(alarms, f"ALARM_{n}") for n in bits} == bits
    assert {n for n in dir(alarms) if n.startswith("ALARM_") and n != "ALARM_NAMES"} == {
        f"ALARM_{n}" for n in bits
    }
    assert set(alarms.ALARM_NAMES) == set(bits.values())
    assert {bit: name.upper() for bit, name in alarms.ALARM_NAMES.items()} == {
        v: k for k, v in bits.items()
    }
    assert {r.name: int(r) for r in RangeSource} == constants(CarStatus, "RANGE_")
    assert report.RANGE_GPS == CarStatus.RANGE_GPS
    assert verdict.RANGE_NONE == CarStatus.RANGE_NONE


# The wire types of the signed fields (auth's struct codes) per ROS field type.
STRUCT_CODES = {"boolean": "?", "float": "f", "uint8": "B", "uint32": "I"}


def signed_fields(msg: Any, skip: tuple[str, ...]) -> list[tuple[str, str]]:
    return [
        (name, STRUCT_CODES[kind])
        for name, kind in msg.get_fields_and_field_types().items()
        if name not in skip
    ]


def test_signed_and_pushed_fields_are_the_messages() -> None:
    from sats_car_msgs.msg import CarCommand, CarStatus
    from sats_car_ros import auth
    from sats_car_ros.station import CAR_COMMAND_FIELDS

    assert list(auth.COMMAND_FIELDS) == signed_fields(CarCommand, ("header",))
    # stop_detail, the one string, is signed after the others (auth.STATUS_FIELDS).
    assert list(auth.STATUS_FIELDS) == signed_fields(CarStatus, ("header", "stop_detail"))
    assert CarStatus.get_fields_and_field_types()["stop_detail"] == "string"
    kinds = {"boolean": bool, "float": float}
    assert {
        n: kinds[t] for n, t in CarCommand.get_fields_and_field_types().items() if n != "header"
    } == {n: spec[0] for n, spec in CAR_COMMAND_FIELDS.items()}


def test_a_qos_override_in_a_params_file_is_no_unknown_key(tmp_path: Path) -> None:
    from sats_car_ros.param_files import ParamFileError, check_overrides

    f = tmp_path / "bb1.yaml"
    f.write_text(
        "/bb1/controller:\n  ros__parameters:\n"
        "    qos_overrides./bb1/status.publisher.depth: 5\n    kpp: 1.0\n"
    )
    argv = ["--ros-args", "--params-file", str(f)]
    overrides = ["qos_overrides./bb1/status.publisher.depth"]
    check_overrides(["kp"], overrides, "/bb1/controller", argv)
    with pytest.raises(ParamFileError, match="kpp"):
        check_overrides(["kp"], [*overrides, "kpp"], "/bb1/controller", argv)


# -- the nodes' topic names ------------------------------------------------------------------

# Where a topic's name goes: the calls that create or look up an endpoint.
NAME_CALLS = frozenset(
    {
        "create_publisher",
        "create_subscription",
        "count_publishers",
        "count_subscribers",
        "get_publishers_info_by_topic",
        "get_subscriptions_info_by_topic",
        "_publisher",
    }
)
USERS = [
    "sats_car_ros/sats_car_ros/controller_node.py",
    "sats_car_ros/sats_car_ros/master_node.py",
    "sats_car_ros/sats_car_ros/fleet_watch.py",
    "sats_car_ros/sats_car_ros/characterize_car.py",
    "sats_sensor_hub/sats_sensor_hub/node.py",
    "sats_pixy/sats_pixy/node.py",
    "sats_bag/sats_bag/recorder.py",
    "sats_bag/sats_bag/player.py",
    "sats_web/sats_web/node.py",
    "sim/sats_sim/sil.py",
    "sim/sats_sim/attack_live.py",
]


def literal_topics(path: Path) -> list[str]:
    """Literal topic names in the name argument of an endpoint call, f-strings too."""
    names = {t.name.strip("/") for t in TOPICS} | {interfaces.PARAMETER_EVENTS.strip("/")}
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not (isinstance(node, ast.Call) and node.args):
            continue
        func = node.func
        called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
        if called not in NAME_CALLS:
            continue
        for arg in node.args[:2]:
            parts = arg.values if isinstance(arg, ast.JoinedStr) else [arg]
            for part in parts:
                if isinstance(part, ast.Constant) and isinstance(part.value, str):
                    text = part.value.strip("/")
                    if any(text == n or text.endswith("/" + n) for n in names):
                        found.append(f"{path}:{node.lineno} {part.value!r}")
    return found


def test_the_nodes_name_their_topics_from_the_module() -> None:
    found = [hit for rel in USERS for hit in literal_topics(ROOT / rel)]
    assert not found, "topic names written out (use sats_car_ros.interfaces):\n" + "\n".join(found)


def test_the_literal_finder_finds_literals(tmp_path: Path) -> None:
    f = tmp_path / "probe.py"
    f.write_text(
        "node.create_publisher(T, 'status', q)\n"
        "node.create_subscription(T, f'/{car}/sim/truth', cb, q)\n"
        "node.create_publisher(T, interfaces.STATUS.name, q)\n"
    )
    assert len(literal_topics(f)) == 2


# -- the graph --------------------------------------------------------------------------------


@pytest.mark.dds
def test_a_controller_offers_the_modules_qos_and_takes_an_override(
    ros_context: Any, tmp_path: Path
) -> None:
    """A real controller process: every endpoint's reliability and durability as the module
    says, except the two overridden at launch (``-p qos_overrides...``); the override of
    ``controller_command`` leaves ``kalman_data``, which has the same default profile, alone."""
    from helpers.ros import SpinningNode, driving_args, start_process, stop_process, wait_for
    from sats_car_ros.pwm import VirtualPwm

    ns = "/bbqos"
    VirtualPwm(tmp_path / "pwm")
    args = ["sats-controller", "--ros-args", "-r", f"__ns:={ns}"]
    args += ["-p", f"pwm_root:={tmp_path / 'pwm'}", *driving_args()]
    args += ["-p", f"qos_overrides.{ns}/controller_command.publisher.reliability:=best_effort"]
    args += ["-p", f"qos_overrides.{ns}/sensor_data.subscription.reliability:=reliable"]
    proc = start_process(args)
    side = SpinningNode(ros_context, "sats_test_qos")
    try:
        node = side.node

        def endpoints(topic: interfaces.Topic, writer: bool) -> list[Any]:
            name = topic.on(ns)
            infos = (
                node.get_publishers_info_by_topic(name)
                if writer
                else node.get_subscriptions_info_by_topic(name)
            )
            return [i for i in infos if i.node_name == "controller"]

        written = [
            interfaces.CONTROLLER_COMMAND,
            interfaces.KALMAN_DATA,
            interfaces.STATUS,
            interfaces.HEADING_INFO,
        ]
        read = [
            interfaces.SENSOR_DATA,
            interfaces.GPS,
            interfaces.CAMERA_BLOCKS,
            interfaces.CAR_COMMAND,
            interfaces.MASTER,
        ]
        assert wait_for(
            lambda: (
                all(endpoints(t, True) for t in written) and all(endpoints(t, False) for t in read)
            ),
            30.0,
        ), proc.poll()
        overridden = {
            (interfaces.CONTROLLER_COMMAND.name, True): "best_effort",
            (interfaces.SENSOR_DATA.name, False): "reliable",
        }
        seen = {}
        for topic, writer in [(t, True) for t in written] + [(t, False) for t in read]:
            (info,) = endpoints(topic, writer)
            qos = info.qos_profile
            seen[(topic.name, writer)] = (
                qos.reliability.name.lower(),
                qos.durability.name.lower(),
            )
            spec = topic.writer if writer else topic.reader
            want = overridden.get((topic.name, writer), spec.reliability)
            assert seen[(topic.name, writer)] == (want, spec.durability), (topic.name, writer)
        diag = [i for i in node.get_publishers_info_by_topic("/diagnostics") if
                i.node_namespace == ns]  # fmt: skip
        assert diag and diag[0].qos_profile.reliability.name.lower() == "reliable"
        assert proc.poll() is None
    finally:
        side.close()
        stop_process(proc)


@pytest.mark.dds
def test_the_stations_writers_take_an_override_at_launch(ros_context: Any) -> None:
    """The master's ``/master`` and audit writers are overridable as the car's are: an
    override of one (``-p qos_overrides./master.publisher.reliability:=best_effort``, here as
    the node's parameter) changes it alone."""
    from rclpy.parameter import Parameter

    from helpers.ros import SpinningNode, wait_for
    from sats_car_ros.master_node import MasterNode

    name = f"qos_overrides.{interfaces.MASTER.name}.publisher.reliability"
    master = MasterNode(
        context=ros_context, parameter_overrides=[Parameter(name, value="best_effort")]
    )
    side = SpinningNode(ros_context, "sats_test_station_qos")
    try:

        def mine(topic: interfaces.Topic) -> list[Any]:
            infos = side.node.get_publishers_info_by_topic(topic.name)
            return [i for i in infos if i.node_name == "master"]

        assert wait_for(lambda: mine(interfaces.MASTER) and mine(interfaces.AUDIT), 10.0)
        (beat,) = mine(interfaces.MASTER)
        (audit,) = mine(interfaces.AUDIT)
        assert beat.qos_profile.reliability.name.lower() == "best_effort"
        assert beat.qos_profile.durability.name.lower() == interfaces.MASTER.writer.durability
        assert audit.qos_profile.reliability.name.lower() == interfaces.AUDIT.writer.reliability
        assert audit.qos_profile.durability.name.lower() == interfaces.AUDIT.writer.durability
    finally:
        side.close()
        master.destroy_node()
