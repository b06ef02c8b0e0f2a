"""QoS profiles as rosbag2 stores them (rosbags' Qos), from rclpy's, and in one short word."""

from __future__ import annotations

from typing import Any

from rosbags.interfaces import Qos, QosTime
from rosbags.interfaces import QosDurability as Durability
from rosbags.interfaces import QosHistory as History
from rosbags.interfaces import QosLiveliness as Liveliness
from rosbags.interfaces import QosReliability as Reliability


def _qos_time(duration: Any) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def qos_from_profile(profile: Any) -> Qos:
    """rosbags Qos of an rclpy QoSProfile (duck-typed: rclpy's enums are rmw's integers)."""
    return Qos(
        History(int(profile.history)), int(profile.depth),
        Reliability(int(profile.reliability)), Durability(int(profile.durability)),
        _qos_time(profile.deadline), _qos_time(profile.lifespan),
        Liveliness(int(profile.liveliness)), _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


def describe_qos(qos: Qos) -> str:
    """``reliability/durability``, e.g. ``reliable/transient_local``."""
    return f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}"
