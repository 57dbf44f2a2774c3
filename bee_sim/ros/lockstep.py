"""The step protocol of the world node: one episode in lockstep (docs/ros.md).

Each step:
  1. collect: publish the orphan list if it changed (stamped with the step), then each active
     bee's observation on that bee's topic (naming the list's stamp), and wait until every
     active bee has answered or the step's deadline passes (a bee that misses it does nothing
     that step, counted late; in real time, `--rate`, the observations go out on the step's
     tick and the deadline is one period later);
  2. apply: the actions through the core; if bees claimed orphans, the claims are settled
     (bee_sim.ros.settlement) and applied; the failure events go out, and the step record
     with the next step's observations (the bees never wait for it);
  3. after: bees whose agents went silent are failed as "lost"; markers; progress.

Every message goes out signed (bee_sim.ros.auth): an observation with its bee's key, the
orphan list and the step record with the run key, the claim window with the retask node's.
The observations, ten or more a step, go as bytes filled for every bee at once
(bee_sim.ros.wire); the rest as messages.
A bee that fails gets one last observation saying why (`ended`), and its agent exits.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bee_interfaces.msg import BeeObservation, FailureEvent, StepRecord
from bee_sim.core import CAUSES, DO_NOTHING, StepResult, World
from bee_sim.core.claims import adoptions
from bee_sim.policies import make_policy

from . import topics
from .auth import Signer
from .convert import ObservationsOut, orphan_list_msg
from .markers import Markers
from .node_util import held_interrupts, log, spin_until
from .peers import Peers
from .settlement import ClaimSettlement
from .validation import Inbox


def when_late(late_at: list[tuple[int, int]], most: int = 6) -> str:
    """The steps of the late actions, for the summary line: "" when there were none."""
    steps = sorted({t for t, _ in late_at})
    if not steps:
        return ""
    shown = ", ".join(map(str, steps[:most]))
    more = f" and {len(steps) - most} more" if len(steps) > most else ""
    return f" (at step{'s' if len(steps) > 1 else ''} {shown}{more})"


class Lockstep:
    """Plays the world's episode with the agents; keeps what the summary JSON reports."""

    def __init__(self, world: World, inbox: Inbox, peers: Peers, settlement: ClaimSettlement,
                 publish: Callable[[topics.Topic, Any], None], markers: Markers,
                 step_timeout: float, signer: Signer,
                 republish: Callable[[topics.Topic, Any], None]):
        self.world, self.inbox, self.peers, self.settlement = world, inbox, peers, settlement
        self.publish, self.markers, self.step_timeout = publish, markers, step_timeout
        self.republish = republish  # a message sent again: not recorded twice
        self.signer = signer
        self.observations = ObservationsOut(world.obs, signer.c.run)  # as bytes (wire)
        self.late_at: list[tuple[int, int]] = []  # (step, bee) of every late action
        self.lost: list[int] = []  # bees lost to a silent agent: the episode is not complete
        self.orphans_step = -1     # the stamp of the orphan list last published
        self._listed: list[int] | None = None
        self._orphans_msg: Any = None
        self.applied: list[list[int]] = []  # the action of every bee at every step
        self.adopted: list[tuple[int, int, int]] = []  # (step, bee, flower)
        self.unsent: StepRecord | None = None  # the last step's record, out with the next step
        self.step_seconds: list[float] = []  # observations out to step applied, per step

    @property
    def late(self) -> int:
        return len(self.late_at)

    def rehearse(self) -> None:
        """Play a copy of the scenario in process, greedy acting, through its first adoption,
        before the episode. A process loads the core's compiled kernels on its world's first
        step (about 10 ms) and on its first failure with orphans (about 4 ms); rehearsed,
        that is start-up time, while the agents start, not the time of the episode's first
        steps. It steps as `apply_step` does (begin, then end), since `World.step` takes
        another path while no orphan is listed."""
        w = self.world
        copy, greedy = World(w.cfg, w.scenarios), make_policy("greedy", w.cfg)
        while not copy.ended.all() and not copy.stats["orphans_adopted"].any():
            actions, claims = greedy.act(copy.obs)
            copy.end_step(copy.begin_step(actions), claims)

    def run(self, executor, rate: float | None, progress: bool,
            frame_hook: Callable[[World], None] | None = None) -> None:
        """Play the episode to the horizon, or until every bee has failed."""
        w = self.world
        tick = time.monotonic()   # in real time: when the next step's observations go out
        if frame_hook:
            frame_hook(w)
        try:
            while w.t < w.horizon and w.alive[0].any():
                step_start = time.perf_counter()
                if rate:
                    deadline, tick = self.wait_for_tick(executor, tick, 1.0 / rate)
                else:
                    deadline = time.monotonic() + self.step_timeout
                acts, claimers = self.collect_actions(executor, deadline)
                res = self.apply_step(executor, acts, claimers)
                self.step_seconds.append(time.perf_counter() - step_start)
                self.after_step(res, progress)
                if frame_hook:
                    frame_hook(w)
        finally:   # also when interrupted: the recording keeps every applied step
            self.send_record()

    @staticmethod
    def wait_for_tick(executor, tick: float, period: float) -> tuple[float, float]:
        """Real time: hold until the step's tick, then -> (its deadline, the next tick).

        Observations go out on the tick, or at once when the world is behind it; the actions
        are due one period after they went out, so the world's own work (applying a step,
        settling claims) never shortens the bees' time. The ticks keep their phase while the
        world catches up, and restart from now once it is a whole period behind."""
        now = time.monotonic()
        if tick > now:   # one wait, which any callback ends early: no polling while idle
            spin_until(executor, lambda: False, tick - now, tick=tick - now)
        sent = max(tick, time.monotonic())
        if sent - tick >= period:
            tick = sent
        return sent + period, tick + period

    def collect_actions(self, executor, deadline: float) -> tuple[np.ndarray, list[int]]:
        """Send this step's observations; wait for every active bee (re-sending to the
        silent ones) until the deadline."""
        w, inbox = self.world, self.inbox
        t = w.t
        inbox.open_step(t)
        self.publish_orphans()
        active = [int(i) for i in np.flatnonzero(w.alive[0])]
        out, keys = self.observations, self.signer.c.bee_keys
        out.fill(w.obs, t, w.bee_row[0], w.bee_col[0], self.orphans_step)

        def observation(i: int, resend: bool = False) -> bytes:
            return out.signed(i, keys[i], resend)

        for i in active:
            self.publish(topics.observation(i), observation(i))
        self.send_record()  # while the bees decide, not before
        resend_every = min(0.25, self.step_timeout / 4)
        last_send = time.monotonic()

        def resend() -> None:
            nonlocal last_send
            if time.monotonic() - last_send > resend_every:
                silent = [i for i in active if i not in inbox.actions]
                if silent:  # its list may be what a silent agent waits for: it comes first
                    self.republish(topics.ORPHANS, self._orphans_msg)
                for i in silent:
                    self.publish(topics.observation(i), observation(i, resend=True))
                last_send = time.monotonic()

        def all_in() -> bool:  # every active bee answered, or is gone
            if len(inbox.actions) == len(active):
                return True
            return all(i in inbox.actions or self.peers.is_lost(i) for i in active)

        # every answer wakes the executor: the tick only paces the resends and the lost checks
        spin_until(executor, all_in, max(0.0, deadline - time.monotonic()), tick=0.05,
                   on_tick=resend)
        acts = np.full((1, w.N), DO_NOTHING, dtype=np.int64)
        claimers = []
        for i in active:
            if i in inbox.actions:
                acts[0, i], claimed = inbox.actions[i]
                if claimed:
                    claimers.append(i)
            else:
                self.late_at.append((t, i))  # missed the deadline: does nothing this step
        return acts, claimers

    def apply_step(self, executor, acts: np.ndarray, claimers: list[int]) -> StepResult:
        """Apply the actions through the core, with the settled claims if bees claimed."""
        w, t = self.world, self.inbox.step
        pending = w.begin_step(acts)
        winners = None
        if claimers and w.obs.orphan_mask.any():
            winners = self.settlement.settle(executor, t, claimers)
        assigned = [] if winners is None else adoptions(w.obs.orphan_ids[0], winners[0])
        owner_before = w.owner[0].copy()
        with held_interrupts():  # a step applied has its record, and its failures go out
            res = w.end_step(pending, winners=winners)
            self.applied.append(acts[0].tolist())
            self.adopted += [(t, int(w.owner[0, j]), int(j))
                             for j in np.flatnonzero(w.owner[0] != owner_before)]
            self.unsent = StepRecord(
                step=t, actions=acts[0].tolist(), acted=res.acted[0].tolist(),
                adopted_flowers=[f for f, _ in assigned], adopted_bees=[b for _, b in assigned],
                rewards=res.reward[0].tolist())
            for i in np.flatnonzero(res.failed[0]):
                self.announce_failure(int(i))
        return res

    def send_record(self) -> None:
        """The last applied step's StepRecord. It goes out after the next step's observations
        (or after the last step), so signing and sending it is off the step's critical path;
        nothing the bees do waits for it."""
        with held_interrupts():  # taken from `unsent` is sent and recorded
            if self.unsent is not None:
                record, self.unsent = self.unsent, None
                self.publish(topics.STEPS, self.signer.run(record))

    def after_step(self, res: StepResult, progress: bool) -> None:
        """Fail the bees whose agents went silent; markers; progress."""
        w = self.world
        lost = [int(i) for i in np.flatnonzero(w.alive[0]) if self.peers.is_lost(int(i))]
        if lost and not res.done:
            w.lose(0, lost)
            self.lost += lost
            for i in lost:
                log("world", f"bee {i} is lost (its agent stopped answering): its tasks "
                             f"are orphans now")
                self.announce_failure(i)
        self.markers(w)
        if progress and (w.t % max(1, w.horizon // 10) == 0 or w.t == w.horizon):
            s = w.score(0)
            log("world", f"step {w.t}/{w.horizon}  pollen {s.pollen:.0f}  flowers {s.flowers}  "
                         f"failures {s.failures}  adopted {s.orphans_adopted}  late {self.late}")

    def publish_orphans(self) -> Any:
        """The orphan list on its shared topic, when it changed (and once before the start);
        returns the last one published."""
        w = self.world
        listed = [int(j) for j in w.obs.orphan_ids[0] if j >= 0]
        if listed != self._listed:
            self._listed, self.orphans_step = listed, w.t
            self._orphans_msg = self.signer.run(orphan_list_msg(
                w.scenarios[0], w.obs.orphan_ids[0], w.owner[0], w.t))
            self.publish(topics.ORPHANS, self._orphans_msg)
        return self._orphans_msg

    def announce_failure(self, bee: int) -> None:
        """The failure event for everyone, and the bee's last observation for its agent."""
        w = self.world
        orphaned = np.flatnonzero((w.owner[0] == bee) & ~w.harvested[0])
        cause = CAUSES[int(w.cause[0, bee])]
        self.publish(topics.FAILURES, self.signer.run(FailureEvent(
            step=w.t, bee=bee, cause=cause, orphaned=[int(j) for j in orphaned])))
        self.tell_ended(bee, cause)

    def tell_ended(self, bee: int, why: str) -> None:
        """One last observation for the bee's agent: it exits on it, saying why."""
        self.publish(topics.observation(bee), self.signer.to_bee(
            BeeObservation(step=self.world.t, bee=bee, ended=why,
                           orphans_step=max(self.orphans_step, 0)), bee))

    def played(self) -> dict[str, Any]:
        """What was played: every bee's action per step, the adoptions, the step times, and
        which bees were late at which steps."""
        return {"actions": self.applied, "adoptions": self.adopted,
                "step_seconds": self.step_seconds, "late_at": self.late_at}
