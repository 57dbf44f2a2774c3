"""The grid as a visualization_msgs/MarkerArray, so RViz or Foxglove can watch a run live.

Colours follow the paper's Figure 1 (and bee_sim.render): bees green, failed bees grey,
unharvested flowers purple, harvested orange, orphans red. One cell is one metre; frame "map".
The world publishes them after a step at 10 Hz at most (viewers need no more), and always at
the horizon (`Markers`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.clock import Clock
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from bee_sim.core import World

from . import topics

GREEN = ColorRGBA(r=0.13, g=0.63, b=0.25, a=1.0)
GREY = ColorRGBA(r=0.55, g=0.55, b=0.55, a=1.0)
PURPLE = ColorRGBA(r=0.55, g=0.25, b=0.75, a=1.0)
ORANGE = ColorRGBA(r=1.0, g=0.55, b=0.1, a=1.0)
RED = ColorRGBA(r=0.85, g=0.1, b=0.1, a=1.0)


def _list_marker(ns: str, kind: int, scale: float, stamp: Time, points, colors) -> Marker:
    m = Marker(ns=ns, id=0, type=kind, action=Marker.ADD)
    m.header.frame_id = "map"
    m.header.stamp = stamp
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = scale
    m.points, m.colors = points, colors
    return m


def grid_markers(world: World, stamp: Time, index: int = 0) -> MarkerArray:
    """Flowers as a cube list and bees as a sphere list, at (col, -row) so row 0 is on top."""
    b = index
    orphans = world.orphan_flags()[b]
    flower_colors = [ORANGE if h else (RED if o else PURPLE)
                     for h, o in zip(world.harvested[b], orphans, strict=True)]
    flowers = [Point(x=float(c), y=-float(r), z=0.0)
               for r, c in zip(world.flower_row[b], world.flower_col[b], strict=True)]
    bees = [Point(x=float(c), y=-float(r), z=0.5)
            for r, c in zip(world.bee_row[b], world.bee_col[b], strict=True)]
    bee_colors = [GREEN if a else GREY for a in world.alive[b]]
    out = MarkerArray()
    out.markers = [_list_marker("flowers", Marker.CUBE_LIST, 0.7, stamp, flowers, flower_colors),
                   _list_marker("bees", Marker.SPHERE_LIST, 0.8, stamp, bees, bee_colors)]
    text = Marker(ns="status", id=0, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD)
    text.header.frame_id, text.header.stamp = "map", stamp
    text.pose.position.x = world.grid / 2
    text.pose.position.y = 1.5
    text.pose.orientation.w = 1.0
    text.scale.z = 0.8
    text.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
    s = world.score(b)
    text.text = (f"t={world.t}/{world.horizon}  pollen {s.pollen:.0f}  "
                 f"failures {int(np.sum(~world.alive[b]))}")
    out.markers.append(text)
    return out


class Markers:
    """`markers(world)` after a step publishes the grid markers if `period` seconds have passed
    since the last ones, or the world has reached its horizon."""

    def __init__(self, publish: Callable[[topics.Topic, Any], None], clock: Clock,
                 period: float = 0.1):
        self.publish, self.clock, self.period = publish, clock, period
        self.sent = -np.inf  # monotonic time of the last markers

    def __call__(self, world: World) -> None:
        now = time.monotonic()
        if now - self.sent >= self.period or world.t == world.horizon:
            self.publish(topics.MARKERS, grid_markers(world, self.clock.now().to_msg()))
            self.sent = now
