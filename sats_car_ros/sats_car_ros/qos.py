"""The contract's QoS profiles (``sats_car_ros.interfaces``) as rclpy ``QoSProfile`` objects.

The node layer's half of the interface module: the nodes, the station, the recorder's and the
simulator's nodes and the tests import their profiles from here, the pure code and the README
check read ``interfaces``. ``OVERRIDABLE`` is what the car's main publishers and the
controller's sensor readers pass as ``qos_overriding_options``, as ros2/demos does: their
reliability, durability, history and depth can then be changed at launch, e.g.

    sats-sensor-hub --ros-args -r __ns:=/bb1 \\
        -p 'qos_overrides./bb1/sensor_data.publisher.reliability:=best_effort'

(the parameter names the topic's fully qualified name; ``.subscription.`` for a reader). The
overrides are read-only parameters of the node, declared when the entity is created. rclpy
writes them into the profile object it is given: an overridable entity gets its own copy
(``own_profile``), never one of the shared profiles below (three nodes share them in one
process).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

from sats_car_ros import interfaces
from sats_car_ros.interfaces import Qos

# The policies a launch may override (ros2/demos' quality_of_service_demo: with_default_policies).
OVERRIDABLE = QoSOverridingOptions.with_default_policies()


def profile(qos: Qos) -> QoSProfile:
    """The rclpy profile of ``qos`` (keep last, the rest at rmw's defaults)."""
    return QoSProfile(  # type: ignore[no-untyped-call]
        history=HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if qos.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if qos.durability == "transient_local"
            else DurabilityPolicy.VOLATILE
        ),
    )


def own_profile(qos: QoSProfile) -> QoSProfile:
    """A copy of ``qos`` for an entity that takes overrides (module docstring)."""
    return QoSProfile(  # type: ignore[no-untyped-call]
        history=qos.history,
        depth=qos.depth,
        reliability=qos.reliability,
        durability=qos.durability,
        lifespan=qos.lifespan,
        deadline=qos.deadline,
        liveliness=qos.liveliness,
        liveliness_lease_duration=qos.liveliness_lease_duration,
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions,
    )


SENSOR_QOS = profile(interfaces.SENSOR_QOS)
SENSOR_READER_QOS = profile(interfaces.SENSOR_READER_QOS)
TRUTH_QOS = profile(interfaces.TRUTH_QOS)
COMMAND_QOS = profile(interfaces.COMMAND_QOS)
COMMAND_READER_QOS = profile(interfaces.COMMAND_READER_QOS)
STATUS_QOS = profile(interfaces.STATUS_QOS)
OUTPUT_QOS = profile(interfaces.OUTPUT_QOS)
HEADING_INFO_QOS = profile(interfaces.HEADING_INFO_QOS)
DIAGNOSTICS_QOS = profile(interfaces.DIAGNOSTICS_QOS)
DIAGNOSTICS_READER_QOS = profile(interfaces.DIAGNOSTICS_READER_QOS)
AUDIT_QOS = profile(interfaces.AUDIT_QOS)
CLOCK_QOS = profile(interfaces.CLOCK_QOS)
RECEIVED_QOS = profile(interfaces.RECEIVED_QOS)
PARAMETER_EVENTS_READER_QOS = profile(interfaces.PARAMETER_EVENTS_READER_QOS)
