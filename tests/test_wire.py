"""The lockstep's messages as bytes (bee_sim.ros.wire) against rclpy's own serialization.

The world sends observations, and agents send actions, as bytes filled in place; the other
side reads them in place. That is only sound if the bytes are what rclpy would serialize for
the same message, if what is read is what was written, if the MAC is auth's over the fields,
and if anything that does not fit goes the slow way instead of being misread.
"""

from __future__ import annotations

import array

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from bee_interfaces.msg import BeeAction, BeeObservation, OrphanList
from bee_sim.config import load_config
from bee_sim.core import World, generate
from bee_sim.policies import make_policy
from bee_sim.ros.auth import mac_input, sign, verify
from bee_sim.ros.convert import (
    ObservationsOut,
    action_layout,
    action_reader,
    observation_reader,
    observation_to_msg,
)
from bee_sim.ros.wire import Layout, LayoutError, Wire

RUN = "0123456789abcdef"
KEY = bytes(range(32))
FIELDS = ("step", "bee", "row", "col", "bee_state", "task_ids", "tasks", "task_mask",
          "action_mask", "resend", "orphans_step", "ended", "run", "mac")


def same(a, b, fields=FIELDS) -> None:
    for f in fields:
        assert np.array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f))), f


def played_world(steps: int = 40, seed: int = 3) -> World:
    cfg = load_config("tiny").replace(**{"failures.fraction": 0.5})
    world = World(cfg, [generate(cfg, seed)])
    policy = make_policy("greedy", cfg, seed=seed)
    for _ in range(steps):
        world.step(policy.act(world.obs)[0])
    return world


def test_the_worlds_observation_bytes_are_the_signed_messages():
    world = played_world()
    out = ObservationsOut(world.obs, RUN)
    out.fill(world.obs, world.t, world.bee_row[0], world.bee_col[0], orphans_step=7)
    for i in range(world.N):
        for resend in (False, True):
            cell = (world.bee_row[0, i], world.bee_col[0, i])
            want = sign(observation_to_msg(world.obs, i, world.t, cell, 7, resend), RUN, KEY)
            buf = out.signed(i, KEY, resend)
            got = deserialize_message(buf, BeeObservation)
            same(got, want)
            assert verify(got, KEY)


def test_read_in_place_is_what_rclpy_serialized():
    world = played_world()
    K = world.obs.tasks.shape[2]
    read = observation_reader(RUN, K)
    for i in range(world.N):
        cell = (world.bee_row[0, i], world.bee_col[0, i])
        msg = sign(observation_to_msg(world.obs, i, world.t, cell, 3), RUN, KEY)
        wire = read(serialize_message(msg))
        assert isinstance(wire, Wire), "a message of the run's shape is read in place"
        same(wire, msg)
        assert isinstance(wire.step, int) and isinstance(wire.resend, bool)
        assert wire.mac_ok(KEY) and verify(wire, KEY)
        assert not wire.mac_ok(bytes(32)) and not wire.mac_ok(b"")


def test_the_mac_input_is_auths_for_any_values():
    rng = np.random.default_rng(0)
    layout = action_layout(RUN)
    for _ in range(50):
        msg = BeeAction(step=int(rng.integers(0, 2**32)), bee=int(rng.integers(0, 2**32)),
                        action=int(rng.integers(-2**31, 2**31)),
                        flower=int(rng.integers(-2**31, 2**31)), claimed=bool(rng.random() < .5),
                        rejected=int(rng.integers(0, 2**32)), run=RUN,
                        mac=array.array("B", rng.integers(0, 256, 32, dtype=np.uint8).tobytes()))
        buf = serialize_message(msg)
        assert layout.mac_input(buf) == mac_input(msg)
        rec = layout.records(1)
        for f in ("step", "bee", "action", "flower", "claimed", "rejected"):
            rec[f] = getattr(msg, f)
        signed = deserialize_message(layout.signed(rec[0], KEY), BeeAction)
        assert verify(signed, KEY)
        same(signed, sign(msg, RUN, KEY), ("step", "bee", "action", "flower", "claimed",
                                           "rejected", "run", "mac"))


def test_a_changed_byte_fails_the_mac():
    layout = action_layout(RUN)
    rec = layout.records(1)
    rec["step"], rec["action"], rec["flower"] = 5, 3, 12
    buf = layout.signed(rec[0], KEY)
    fields = ("step", "bee", "action", "flower", "claimed", "rejected", "run")
    sent = deserialize_message(buf, BeeAction)
    for at in range(len(buf)):  # every byte: a field, a length, a string, padding, the MAC
        changed = bytearray(buf)
        changed[at] ^= 0x01
        wire = layout.decode(bytes(changed))
        if wire is None or not wire.mac_ok(KEY):
            continue
        # padding: no field changed, as rclpy reads it too
        heard = deserialize_message(bytes(changed), BeeAction)
        same(heard, sent, fields)
        same(wire, sent, fields)


@pytest.mark.parametrize("change", ["another run", "ended", "more tasks", "cut short"])
def test_bytes_of_another_shape_go_the_slow_way(change):
    world = played_world(steps=5)
    K = world.obs.tasks.shape[2]
    msg = observation_to_msg(world.obs, 1, world.t, (2, 3))
    if change == "another run":
        msg = sign(msg, "fedcba9876543210", KEY)
    elif change == "ended":
        msg.ended = "stochastic"
        msg = sign(msg, RUN, KEY)
    elif change == "more tasks":
        msg.task_ids = array.array("i", [*msg.task_ids, -1])
        msg = sign(msg, RUN, KEY)
    else:
        msg = sign(msg, RUN, KEY)
    buf = serialize_message(msg)
    read = observation_reader(RUN, K)
    if change == "cut short":
        assert read(buf[:-5]) is None, "bytes that are no message are refused, not misread"
        return
    got = read(buf)
    assert isinstance(got, BeeObservation), "a message that does not fit is deserialized"
    same(got, msg)


def test_a_reader_refuses_bytes_that_are_no_message():
    read = action_reader(RUN)
    for junk in (b"", b"\x00\x01\x00\x00", bytes(7), b"\xff" * 200):
        assert read(junk) is None


def test_layouts_are_only_for_flat_messages():
    with pytest.raises(LayoutError, match="no fixed layout"):
        Layout(OrphanList, OrphanList(mac=array.array("B", bytes(32))))
    with pytest.raises(LayoutError, match="mac"):
        Layout(BeeAction, BeeAction(run=RUN))
