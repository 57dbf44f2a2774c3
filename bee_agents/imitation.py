"""The learned policy `hdrl`: PG's hierarchical network taught by imitation.

    1. the network: PGAgent (pg.py): the task-aware encoder, the coordinator over the four
       goals and the attention worker, under the same masks; it acts by the modes;
    2. the data: batched rollouts where every live bee's observation is labelled with the
       teacher's action and the goal that action serves. The teacher is greedy, or greedy
       improved by short rollouts of each alternative (RolloutTeacher, the default). Round 0
       plays the teacher's actions (behaviour cloning); later rounds the learner's own, with the
       teacher's on a share `beta` of bee-steps (DAgger: labels on the states the learner
       reaches). Orphans are claimed by the frozen retasking net, as when acting;
    3. the update: cross-entropy of the coordinator's masked goal distribution on the
       teacher's goal and of the worker's on the teacher's action under that goal, over
       all the data gathered so far, `epochs` passes after each round;
    4. the loop: a round, its epochs, an evaluation against greedy and a checkpoint, and
       the resume state; rerunning the command resumes at the next round. After the last
       round, `hdrl.finetune.updates` PPO iterations on the pollen (finetune.py), each
       checkpointed and resumable alike.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from bee_retask.net import RetaskNet, claim_scores
from bee_sim.config import Config
from bee_sim.core import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, World
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.policies import make_policy
from bee_sim.vector_env import VectorBeeEnv

from .config import LearnerConfig
from .encoders import OBS_FIELDS, ObsTensors, obs_tensors
from .finetune import finetune
from .hierarchy import (
    GOAL_NOTHING,
    GOAL_OFFLOAD,
    GOAL_RECHARGE,
    HARVEST_ASSIGNED,
    goal_mask,
    worker_mask,
)
from .loop import Progress, Run, device_of, on_device, score_stats
from .pg import PGAgent, log_softmax_masked

# ---------------------------------------------------------------------------- the teachers

class RolloutTeacher:
    """Greedy, improved by rollouts: for each bee, each action the mask allows now (its
    harvests, an offload, doing nothing) is tried in a copy of the world with every other
    bee acting as greedy, then greedy plays on for `lookahead` steps; the bee takes the
    action whose copy stored the most pollen (greedy's own on a tie).

    One step of policy iteration on greedy, so it is at least as good as greedy over the
    lookahead. Its copies hold the scenario's failure steps, so its labels know of failures
    to come, as the oracle's plans do; the learner, which cannot see them, learns the action
    that is best on the states it sees."""

    def __init__(self, world: Config, lookahead: int):
        self.base, self.lookahead = make_policy("greedy", world), lookahead

    def __call__(self, world: World) -> np.ndarray:
        obs = world.obs
        base, claims = self.base.act(obs)
        B, N = base.shape
        mask = obs.action_mask > 0
        tries = []   # (scenario, bee, action) of each deviation from greedy
        for b, i in zip(*np.nonzero(world.alive), strict=True):
            options = {*(np.flatnonzero(mask[b, i, HARVEST:]) + HARVEST).tolist()}
            options |= {a for a in (GROOM_OFFLOAD, DO_NOTHING) if mask[b, i, a]}
            tries += [(b, i, a) for a in sorted(options - {int(base[b, i])})]
        if not tries:
            return base
        rows = np.array([*range(B), *(b for b, _, _ in tries)])
        copies = world.take(rows)
        first = base[rows]
        for k, (_, i, a) in enumerate(tries):
            first[B + k, i] = a
        before = copies.stats["pollen"].copy()
        copies.step(first, None if claims is None else claims[rows])
        for _ in range(self.lookahead - 1):
            if copies.ended.any():
                break
            copies.step(*self.base.act(copies.obs))
        gain = copies.stats["pollen"] - before
        best, value = base.copy(), np.repeat(gain[:B, None], N, axis=1)
        for k, (b, i, a) in enumerate(tries):
            if gain[B + k] > value[b, i]:
                best[b, i], value[b, i] = a, gain[B + k]
        return best


def make_teacher(cfg: LearnerConfig, world: Config) -> Callable[[World], np.ndarray]:
    """`hdrl.teacher`: greedy, or greedy improved by rollouts (`hdrl.lookahead` steps)."""
    if cfg.hdrl.teacher == "rollout":
        return RolloutTeacher(world, cfg.hdrl.lookahead)
    greedy = make_policy("greedy", world)
    return lambda w: greedy.act(w.obs)[0]


def goal_of(actions: np.ndarray) -> np.ndarray:
    """The goal (eq. 12) an action serves: a harvest, an offload, a recharge, or nothing."""
    return np.select([actions >= HARVEST, actions == GROOM_OFFLOAD, actions == GROOM_RECHARGE],
                     [HARVEST_ASSIGNED, GOAL_OFFLOAD, GOAL_RECHARGE], GOAL_NOTHING)


# ---------------------------------------------------------------------------- 2. data

@torch.no_grad()
def gather(agent: PGAgent, retask: RetaskNet, cfg: LearnerConfig, rollout: int,
           follow_teacher: bool, rng: np.random.Generator) -> tuple[dict, dict]:
    """One batched rollout, every live bee-step labelled by the teacher.
    -> (data: ObsTensors fields + goal + action, the rollout's score stats)."""
    t, h = cfg.training, cfg.hdrl
    world = cfg.world.replace(**{"env.horizon": int(h.horizons[rollout % len(h.horizons)])})
    env = VectorBeeEnv(world)
    first = rollout * t.envs
    obs = env.reset(t.episode_seeds(first, t.envs))
    teacher = make_teacher(cfg, world)
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in (*OBS_FIELDS, "goal", "action")}
    done = False
    while not done:
        B, N = obs.bee.shape[:2]
        o = obs_tensors(obs)
        label = teacher(env.world).reshape(-1)
        played = label
        if not follow_teacher:
            played = agent.greedy(o)[1].numpy()
            if h.beta > 0:
                played = np.where(rng.random(played.shape) < h.beta, label, played)
        live = torch.from_numpy(obs.bee.reshape(B * N, -1)[:, Bee.TERMINATED] < 0.5)
        for k in OBS_FIELDS:
            parts[k].append(getattr(o, k)[live])
        parts["action"].append(torch.from_numpy(label)[live])
        parts["goal"].append(torch.from_numpy(goal_of(label))[live])
        claims = claim_scores(retask, obs, world, cfg.retask_net)
        obs, _, _, done, _ = env.step(played.reshape(B, N), claims)
    return {k: torch.cat(v) for k, v in parts.items()}, score_stats(env.scores())


# ---------------------------------------------------------------------------- 3. update

def imitation_loss(agent: PGAgent, batch: dict) -> tuple[torch.Tensor, dict]:
    """-(log pi(g* | s) + log pi(a* | s, g*)), the teacher's goal and action, averaged."""
    o = ObsTensors(*(batch[k] for k in OBS_FIELDS))
    e, g_logits, _ = agent.heads(o, value=False)
    goals, actions = batch["goal"], batch["action"]
    lp_g = log_softmax_masked(g_logits).gather(-1, goals[:, None])[:, 0]
    lp_a = log_softmax_masked(agent.worker_logits(e, o, goals)).gather(-1, actions[:, None])[:, 0]
    loss = -(lp_g + lp_a).mean()
    with torch.no_grad():
        hit_g = (g_logits.argmax(-1) == goals).float().mean()
    return loss, {"loss": float(loss.detach()), "goal_accuracy": float(hit_g)}


def learnable(agent: PGAgent, data: dict) -> torch.Tensor:
    """Rows whose teacher label the learner's masks allow (the rules' mask, the goal mask):
    any other would be a label no policy of this shape can give."""
    o = ObsTensors(*(data[k] for k in OBS_FIELDS))
    g, a = data["goal"], data["action"]
    rows = torch.arange(len(g))
    return (goal_mask(o, agent.resource_mask, agent.split_groom)[rows, g]
            & worker_mask(o, g, agent.split_groom)[rows, a])


def fit(agent: PGAgent, opt: torch.optim.Optimizer, data: dict, epochs: int, batch: int,
        clip: float, gen: torch.Generator, device: torch.device | str = "cpu") -> dict:
    """`epochs` passes over `data` in minibatches of `batch`, each moved to `device` (where
    the agent is)."""
    n = len(data["goal"])
    logs = []
    for _ in range(epochs):
        order = torch.randperm(n, generator=gen)
        for i in range(0, n, batch):
            idx = order[i:i + batch]
            loss, log = imitation_loss(agent, {k: v[idx].to(device) for k, v in data.items()})
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), clip)
            opt.step()
            logs.append(log)
    return {k: float(np.mean([lg[k] for lg in logs])) for k in logs[0]}


# ---------------------------------------------------------------------------- 4. training

def train(cfg: LearnerConfig, run: Run, retask: RetaskNet, resume: bool = True) -> PGAgent:
    """`hdrl.rounds` rounds of `hdrl.rollouts` batched rollouts each (their horizons cycle
    through `hdrl.horizons`: a curriculum over T), imitating the teacher; then
    `hdrl.finetune.updates` PPO iterations (finetune.py). Rollouts run on the CPU, the
    updates on `training.device`."""
    h, t = cfg.hdrl, cfg.training
    device = device_of(cfg)
    torch.manual_seed(t.seed)
    agent = PGAgent(h, cfg.world.env.grid)
    opt = torch.optim.Adam(agent.parameters(), lr=h.lr)
    gen = torch.Generator().manual_seed(t.seed)
    rng = np.random.default_rng(t.seed)
    retask.eval()
    start, elapsed, data = 0, 0.0, None
    state = run.load_resume() if resume else None
    if state is not None:
        agent.load_state_dict(state["agent"])
        with on_device(agent, device):   # the optimiser's state goes where its parameters are
            opt.load_state_dict(state["opt"])
        gen.set_state(state["gen"])
        rng.bit_generator.state = state["rng"]
        start, elapsed, data = state["round"], state["elapsed"], state["data"]

    def save(rounds: int, data: dict | None, **extra) -> None:
        run.save_resume({"agent": agent.state_dict(), "opt": opt.state_dict(),
                         "gen": gen.get_state(), "rng": rng.bit_generator.state,
                         "round": rounds, "elapsed": elapsed, "data": data, **extra})

    bar = Progress(h.rounds + h.finetune.updates, "hdrl", enabled=not run.quiet)
    bar.update(start + (state or {}).get("finetune", {}).get("iteration", 0))
    for rnd in range(start, h.rounds):
        t0 = time.monotonic()
        agent.eval()
        new, stats = [], []
        for k in range(h.rollouts):
            got, st = gather(agent, retask, cfg, rnd * h.rollouts + k, rnd == 0, rng)
            new.append(got)
            stats.append(st)
        new_data = {key: torch.cat([d[key] for d in new]) for key in new[0]}
        keep = learnable(agent, new_data)
        new_data = {key: v[keep] for key, v in new_data.items()}
        data = new_data if data is None else {k: torch.cat([data[k], new_data[k]]) for k in data}
        agent.train()
        with on_device(agent, device):
            logs = fit(agent, opt, data, h.epochs, h.batch, h.grad_clip, gen, device)
        elapsed += time.monotonic() - t0
        row = {"round": rnd, "episodes": (rnd + 1) * h.rollouts * t.envs,
               "pollen": float(np.mean([s["pollen"] for s in stats])),
               "samples": len(data["goal"]), "unlearnable": int((~keep).sum()), **logs,
               "wall_s": round(elapsed, 1)}
        agent.eval()
        run.checkpoint(agent, retask, row, {"rounds": rnd + 1, "samples": row["samples"]})
        run.log(row)
        save(rnd + 1, data)
        bar.update(rnd + 1, f"eval {row['eval_pollen']:.0f} / greedy {row['greedy_pollen']:.0f}")

    # after the rounds, their data is not needed again
    for row in finetune(agent, retask, cfg, run, h.rounds * h.rollouts,
                        (state or {}).get("finetune"), lambda extra: save(h.rounds, None, **extra),
                        device):
        bar.update(row["round"] + 1,
                   f"eval {row['eval_pollen']:.0f} / greedy {row['greedy_pollen']:.0f}")
    bar.close()
    return agent
