"""The graph's contract in one place: every topic's name, message type and QoS, per kind of data.

Pure Python, no ROS: importing it has no side effect, the bag tools and the README's check read
it without rclpy. ``sats_car_ros.qos`` turns the profiles into rclpy ``QoSProfile`` objects for
the nodes (and the launch-time overrides); the message constants the core copies (stop reasons,
alarm bits, range sources, the signed fields) are tied to ``sats_car_msgs`` by
``tests/test_interfaces.py``, and the root README's topic table is this module's
``readme_table()`` (the same test compares them: ``python -m sats_car_ros.interfaces`` prints
it).

A per-car topic's name is relative (``sensor_data``): a node in the car's namespace (``/bb1``)
uses it as it is, a station or tool names it for one car with ``Topic.on("bb1")``. A global
topic's name is absolute (``/master``).

The QoS of a topic is what its writers offer and what its readers ask for; a pair is compatible
when the reader asks no more than the writer offers (a reliable reader refuses a best-effort
writer, a transient-local reader a volatile one). Sensor streams are written reliable and read
best effort: ``ros2 topic echo``, rqt and a reliable recorder still match the writer, and the
car's reader never waits for a retransmission (rclpy's ``qos_profile_sensor_data``: best effort,
keep last 5).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]


@dataclass(frozen=True)
class Qos:
    """One endpoint's profile: keep last ``depth``; rmw's names for the policies."""

    reliability: Reliability
    durability: Durability
    depth: int

    def with_depth(self, depth: int) -> Qos:
        return replace(self, depth=depth)

    def describe(self) -> str:
        """``reliable, transient local, keep last 1`` (the README's words)."""
        return (
            f"{self.reliability.replace('_', ' ')}, {self.durability.replace('_', ' ')}, "
            f"keep last {self.depth}"
        )


# Profiles per kind of data.
# Sensor streams (hub, camera): written reliable, so that every reader matches (module docstring);
# depth 5 is 100 ms at 50 Hz, so a retransmission never delivers anything older than the
# freshness limit by much.
SENSOR_QOS = Qos("reliable", "volatile", 5)
# ... and read best effort (rclpy's qos_profile_sensor_data): the newest sample, no waiting.
SENSOR_READER_QOS = Qos("best_effort", "volatile", 5)
# The simulator's ground truth: written best effort, as the readers read it (only the report
# and the station's map use it; a bag records it best effort).
TRUTH_QOS = SENSOR_READER_QOS
# Commands (car_command) and /master: every message matters and a late joiner needs the last one.
COMMAND_QOS = Qos("reliable", "transient_local", 1)
# The cars' readers of those: reliable and VOLATILE, so that they match every writer, the
# station's (transient local) and a plain one at default QoS (rqt's publisher, `ros2 topic pub`,
# create_publisher(MasterCommand, '/master', 10)): a transient-local reader refuses a volatile
# writer ("incompatible QoS: DURABILITY") and the car would never hear it. A car that starts
# late gets /master from the 10 Hz heartbeat and its car_command from the station, which
# re-sends it to every new subscriber (master_node). Depth 10: an arm is published as off then
# on back to back, and a reader that kept one sample could lose the off.
COMMAND_READER_QOS = Qos("reliable", "volatile", 10)
# A car's status: the station wants the latest state even if it subscribes late.
STATUS_QOS = COMMAND_QOS
# Outputs for plots and bags: reliable, a few deep, no history for late joiners.
OUTPUT_QOS = Qos("reliable", "volatile", 10)
# heading_info: the original's queue of 3.
HEADING_INFO_QOS = Qos("reliable", "volatile", 3)
# /diagnostics: every node writes this profile, 1 Hz.
DIAGNOSTICS_QOS = Qos("reliable", "volatile", 10)
# The station's reader of /diagnostics hears every node of the fleet (three a car) on one
# topic: 50 deep so that a second's worth of a ten-car fleet waits for its callback.
DIAGNOSTICS_READER_QOS = DIAGNOSTICS_QOS.with_depth(50)
# The station's signed audit trail: a bag started late still gets the last 100 entries.
AUDIT_QOS = Qos("reliable", "transient_local", 100)
# /clock (the simulator's lockstep, the bag player): keep the newest instant. Reliable matches
# every reader (rclpy's time source reads best effort).
CLOCK_QOS = Qos("reliable", "volatile", 1)
# sim/received: the controller's receipts for the simulator's lockstep. Every field only grows,
# so the newest receipt says all; transient local hands it to a reader that matched late
# (controller_node.RECEIVED_FIELDS).
RECEIVED_QOS = Qos("reliable", "transient_local", 1)
# ROS's own /parameter_events, read by the station for the cars' parameters: a burst of a
# whole car's parameters at its start.
PARAMETER_EVENTS_READER_QOS = Qos("reliable", "volatile", 100)


@dataclass(frozen=True)
class Topic:
    """One topic of the contract (DESIGN.md, the README's topic table)."""

    name: str  # relative: per car (``sensor_data``); absolute: global (``/master``)
    type: str  # ``sats_car_msgs/msg/SensorData``
    writer: Qos
    reader: Qos  # what the nodes that read it ask for
    flow: str  # from -> to, as the README says it
    note: str = ""  # the README's remark on the QoS

    @property
    def per_car(self) -> bool:
        return not self.name.startswith("/")

    def on(self, car: str) -> str:
        """The absolute name for one car: ``/bb1/sensor_data``; a global name as it is."""
        return f"/{car.strip('/')}/{self.name}" if self.per_car else self.name

    def qos_text(self) -> str:
        if self.writer == self.reader:
            text = self.writer.describe()
        else:
            text = f"writer {self.writer.describe()}; reader {self.reader.describe()}"
        return f"{text} ({self.note})" if self.note else text


def _msg(name: str) -> str:
    return f"sats_car_msgs/msg/{name}"


SENSOR_DATA = Topic(
    "sensor_data", _msg("SensorData"), SENSOR_QOS, SENSOR_READER_QOS, "sensor hub → controller"
)
GPS = Topic(
    "gps", _msg("GpsData"), SENSOR_QOS, SENSOR_READER_QOS, "sensor hub → controller (GPS cars)"
)
CAMERA_BLOCKS = Topic(
    "camera/blocks", _msg("BlockInfo"), SENSOR_QOS, SENSOR_READER_QOS, "camera → controller"
)
CAR_COMMAND = Topic(
    "car_command",
    _msg("CarCommand"),
    COMMAND_QOS,
    COMMAND_READER_QOS,
    "station → controller",
    "the car reads volatile: any publisher; the station re-sends to a new subscriber",
)
CONTROLLER_COMMAND = Topic(
    "controller_command",
    _msg("ControllerCommand"),
    OUTPUT_QOS,
    OUTPUT_QOS,
    "controller → station, bags",
)
KALMAN_DATA = Topic(
    "kalman_data", _msg("KalmanData"), OUTPUT_QOS, OUTPUT_QOS, "controller → station, bags"
)
STATUS = Topic("status", _msg("CarStatus"), STATUS_QOS, STATUS_QOS, "controller → station")
HEADING_INFO = Topic(
    "heading_info",
    "geometry_msgs/msg/Point32",
    HEADING_INFO_QOS,
    HEADING_INFO_QOS,
    "GPS leader's controller → plots, bags",
)
SIM_TRUTH = Topic(
    "sim/truth", _msg("GpsData"), TRUTH_QOS, TRUTH_QOS, "simulator → report, map (SIL only)"
)
RECEIVED = Topic(
    "sim/received",
    "std_msgs/msg/UInt64MultiArray",
    RECEIVED_QOS,
    RECEIVED_QOS,
    "controller → simulator's lockstep (simulated time only)",
)
MASTER = Topic(
    "/master",
    _msg("MasterCommand"),
    COMMAND_QOS,
    COMMAND_READER_QOS,
    "master → every controller (10 Hz heartbeat)",
    "the cars read volatile: any publisher",
)
DIAGNOSTICS = Topic(
    "/diagnostics",
    "diagnostic_msgs/msg/DiagnosticArray",
    DIAGNOSTICS_QOS,
    DIAGNOSTICS_READER_QOS,
    "every node, 1 Hz → station",
)
AUDIT = Topic(
    "/station/audit", "std_msgs/msg/String", AUDIT_QOS, AUDIT_QOS, "master → bags", "JSON"
)
CLOCK = Topic(
    "/clock",
    "rosgraph_msgs/msg/Clock",
    CLOCK_QOS,
    SENSOR_READER_QOS.with_depth(1),
    "simulator, bag player → every node on simulated time",
    "the readers are rclpy's time source",
)
PARAMETER_EVENTS = "/parameter_events"  # ROS's own; not in the table

# The README's order.
TOPICS: tuple[Topic, ...] = (
    SENSOR_DATA,
    GPS,
    CAMERA_BLOCKS,
    CAR_COMMAND,
    CONTROLLER_COMMAND,
    KALMAN_DATA,
    STATUS,
    SIM_TRUTH,
    RECEIVED,
    MASTER,
    HEADING_INFO,
    DIAGNOSTICS,
    AUDIT,
    CLOCK,
)
BY_NAME = {t.name: t for t in TOPICS}


def readme_type(type_name: str) -> str:
    """``SensorData`` for this workspace's messages, ``std_msgs/String`` for the others."""
    package, _, name = type_name.split("/")
    return name if package == "sats_car_msgs" else f"{package}/{name}"


def readme_table() -> str:
    """The root README's topic table (markdown), one row per topic of ``TOPICS``."""
    rows = ["| topic | type | from → to | QoS |", "|---|---|---|---|"]
    rows += [f"| `{t.name}` | {readme_type(t.type)} | {t.flow} | {t.qos_text()} |" for t in TOPICS]
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print(readme_table(), end="")
