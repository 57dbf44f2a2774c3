"""The topic and QoS contract of the service, in one place (docs/ros.md explains it).

Every node and the recorder take names, types and QoS from here, so the contract cannot drift
between publisher and subscriber.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from functools import cache
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

PREFIX = "/bee_sim"  # the contract's names; nodes use them relative (`Topic.relative`)
LEASE = Duration(seconds=1.0)  # a silent peer is reported within a second

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
# a reader's history holds every writer's samples: deep enough that a flood of forged ones
# (thousands a second, tests/test_service_trust.py) does not push the world's out before it
# is taken (Faults, "Other writers on a shared topic")
LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE,
                      liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=LEASE)
SIGNALS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE,
                    liveliness=LivelinessPolicy.AUTOMATIC,
                    liveliness_lease_duration=LEASE)
VIEW = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                  reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)


@cache
def msg_class(ros_type: str) -> Any:
    """The message class of a ROS type name ("pkg/msg/Type"), from its generated package: the
    contract names types as text, as the recordings and `ros2 topic` do."""
    package, _, name = ros_type.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


@dataclass(frozen=True)
class Topic:
    name: str
    type: str          # ROS type name, e.g. "bee_interfaces/msg/Scenario"
    qos: QoSProfile
    publisher: str
    subscribers: str

    def msg_class(self) -> Any:
        return msg_class(self.type)

    @property
    def relative(self) -> str:
        """The name as nodes use it: relative, so a namespace (`--ros-args -r __ns:=/run_a`)
        moves a whole run. Recordings keep the contract's name, whatever the namespace."""
        return self.name.lstrip("/")


SCENARIO = Topic(f"{PREFIX}/scenario", "bee_interfaces/msg/Scenario", LATCHED,
                 "world", "retask, recorders")
HELLO = Topic(f"{PREFIX}/hello", "bee_interfaces/msg/AgentHello", SIGNALS, "agents", "world")
FAILURES = Topic(f"{PREFIX}/failures", "bee_interfaces/msg/FailureEvent", EVENTS,
                 "world", "recorders, observers")
# Deep, not latched at depth 1: a reader's history holds `depth` samples of a topic across
# all its writers, and other runs (or anyone) may publish on this one. At depth 1 another
# writer's list could take the place of the world's before an agent read it, and the agent
# then waited for that list until its bee was lost (docs/ros.md, Faults).
ORPHANS = Topic(f"{PREFIX}/orphans", "bee_interfaces/msg/OrphanList", EVENTS,
                "world", "agents, recorders")
CLAIMS = Topic(f"{PREFIX}/claims", "bee_interfaces/msg/OrphanClaim", SIGNALS,
               "agents", "retask")
CLAIM_WINDOW = Topic(f"{PREFIX}/claim_window", "bee_interfaces/msg/ClaimWindow", SIGNALS,
                     "world", "retask")
ASSIGNMENTS = Topic(f"{PREFIX}/assignments", "bee_interfaces/msg/OrphanAssignment", SIGNALS,
                    "retask", "world")
SUMMARY = Topic(f"{PREFIX}/summary", "bee_interfaces/msg/EpisodeSummary", LATCHED,
                "world", "anyone")
STEPS = Topic(f"{PREFIX}/steps", "bee_interfaces/msg/StepRecord", STREAM,
              "world", "retask, recorders, replay")
MARKERS = Topic(f"{PREFIX}/markers", "visualization_msgs/msg/MarkerArray", VIEW,
                "world", "RViz, Foxglove")


def brief(bee: int) -> Topic:
    return Topic(f"{PREFIX}/bee_{bee}/brief", "bee_interfaces/msg/BeeBrief", LATCHED,
                 "world", f"agent {bee}")


def observation(bee: int) -> Topic:
    return Topic(f"{PREFIX}/bee_{bee}/observation", "bee_interfaces/msg/BeeObservation",
                 LOCKSTEP, "world", f"agent {bee}")


def action(bee: int) -> Topic:
    return Topic(f"{PREFIX}/bee_{bee}/action", "bee_interfaces/msg/BeeAction", LOCKSTEP,
                 f"agent {bee}", "world")


def per_bee(bee: int) -> tuple[Topic, ...]:
    """The topics of one bee: its brief, its observations, its actions."""
    return brief(bee), observation(bee), action(bee)


def all_topics(n_bees: int) -> list[Topic]:
    """Every topic of an episode with n_bees bees, as the recorder writes them."""
    shared = [SCENARIO, HELLO, FAILURES, ORPHANS, CLAIMS, CLAIM_WINDOW, ASSIGNMENTS, STEPS,
              SUMMARY, MARKERS]
    return shared + [t for i in range(n_bees) for t in per_bee(i)]
