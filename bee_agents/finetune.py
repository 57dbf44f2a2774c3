"""hdrl's RL stage: PPO fine-tuning, after imitation, on the pollen each bee stores.

Imitation (imitation.py) gets the learner to its teacher; this stage lets the study's own
objective move it further, top to bottom:

    1. the rollout: a batched rollout (training.envs fresh scenarios, T = the next of
       `finetune.horizons`: a curriculum over T) where every live bee samples its goal and
       its action from the policy, under the acting masks; orphans are claimed by the frozen
       retasking net with the acting rule, as in imitation and when acting. A bee's reward
       is the pollen it stores this step (the study's score, per bee) x `reward_scale`;
    2. the advantages: GAE(gamma, lambda) per bee over its live steps, with the critic
       V(z) (PGAgent's value head on the encoder's z, detached: the critic learns from the
       policy's features but never changes them). A failed bee's episode ends at its failure;
    3. the update: PPO's clipped surrogate on the joint log-probability of (goal, action),
       `epochs` passes in minibatches of `batch`, beside the critic's squared error and an
       optional entropy bonus. The first `value_warmup` iterations fit only the critic, so
       the policy's first gradients are not from an untrained baseline;
    4. each iteration: an evaluation against greedy and a checkpoint (training.keep), as
       the imitation rounds have.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
import torch
from torch import nn

from bee_retask.net import RetaskNet, claim_scores
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.vector_env import VectorBeeEnv

from .config import FinetuneConfig, LearnerConfig
from .encoders import OBS_FIELDS, ObsTensors, obs_tensors
from .loop import Run, on_device, score_stats
from .pg import PGAgent, log_softmax_masked, sample_masked


def joint_logp(lp_goal: torch.Tensor, lp_action: torch.Tensor, goals: torch.Tensor,
               actions: torch.Tensor) -> torch.Tensor:
    """log pi(g | s) + log pi(a | s, g) from the two levels' log-softmaxes."""
    return (lp_goal.gather(-1, goals[:, None])[:, 0]
            + lp_action.gather(-1, actions[:, None])[:, 0])


# ---------------------------------------------------------------------------- 1. rollout

@torch.no_grad()
def collect(agent: PGAgent, retask: RetaskNet, cfg: LearnerConfig, rollout: int,
            gen: torch.Generator) -> tuple[dict, dict]:
    """One batched rollout, sampling both levels. -> (per-step tensors stacked on a leading
    time axis: the observation fields, goal, action, logp, value, reward, live; the
    rollout's score stats)."""
    f, t = cfg.hdrl.finetune, cfg.training
    world = cfg.world.replace(**{"env.horizon": int(f.horizons[rollout % len(f.horizons)])})
    env = VectorBeeEnv(world)
    obs = env.reset(t.episode_seeds(rollout * t.envs, t.envs))
    capacity = world.bee.capacity
    steps: dict[str, list[torch.Tensor]] = {k: [] for k in (*OBS_FIELDS, "goal", "action", "logp",
                                                            "value", "reward", "live")}
    done = False
    while not done:
        B, N = obs.bee.shape[:2]
        o = obs_tensors(obs)
        e, g_logits, _ = agent.heads(o, value=False)
        goals = sample_masked(g_logits, gen)
        w_logits = agent.worker_logits(e, o, goals)
        actions = sample_masked(w_logits, gen)
        logp = joint_logp(log_softmax_masked(g_logits), log_softmax_masked(w_logits), goals,
                          actions)
        live = torch.from_numpy(env.active.reshape(-1))
        load = obs.bee[..., Bee.LOAD].reshape(-1)
        claims = claim_scores(retask, obs, world, cfg.retask_net)
        obs, _, _, done, _ = env.step(actions.numpy().reshape(B, N), claims)
        # pollen stored this step: the rise of the bee's load (an offload empties it, and
        # never comes in the same step as a harvest)
        stored = np.maximum(obs.bee[..., Bee.LOAD].reshape(-1) - load, 0.0) * capacity
        for k in OBS_FIELDS:
            steps[k].append(getattr(o, k))
        steps["goal"].append(goals)
        steps["action"].append(actions)
        steps["logp"].append(logp)
        steps["value"].append(agent.value_head(e.z)[:, 0])
        steps["reward"].append(torch.from_numpy(stored * cfg.hdrl.reward_scale).float())
        steps["live"].append(live)
    return {k: torch.stack(v) for k, v in steps.items()}, score_stats(env.scores())


# ---------------------------------------------------------------------------- 2. advantages

def gae(reward: torch.Tensor, value: torch.Tensor, live: torch.Tensor, gamma: float,
        lam: float) -> torch.Tensor:
    """(T, A) generalised advantage estimates. A bee's episode ends at the horizon or at the
    step after its last live one (a failure): no value is bootstrapped past either."""
    T = reward.shape[0]
    adv = torch.zeros_like(reward)
    run = torch.zeros_like(reward[0])
    for s in range(T - 1, -1, -1):
        nxt = live[s + 1].float() if s + 1 < T else torch.zeros_like(run)
        v_next = value[s + 1] if s + 1 < T else torch.zeros_like(run)
        delta = reward[s] + gamma * v_next * nxt - value[s]
        run = delta + gamma * lam * nxt * run
        adv[s] = run
    return adv * live.float()


# ---------------------------------------------------------------------------- 3. update

def ppo_loss(agent: PGAgent, mb: dict, f: FinetuneConfig, policy: bool
             ) -> tuple[torch.Tensor, dict]:
    """The clipped surrogate (with `policy`), the critic's error and the entropy bonus on one
    minibatch of live bee-steps."""
    o = ObsTensors(*(mb[k] for k in OBS_FIELDS))
    e, g_logits, _ = agent.heads(o, value=False)
    value = agent.value_head(e.z.detach())[:, 0]
    v_loss = ((mb["ret"] - value) ** 2).mean()
    if not policy:
        return v_loss, {"v_loss": float(v_loss.detach())}
    lp_g_all = log_softmax_masked(g_logits)
    w_logits = agent.worker_logits(e, o, mb["goal"])
    lp_w_all = log_softmax_masked(w_logits)
    logp = joint_logp(lp_g_all, lp_w_all, mb["goal"], mb["action"])
    ratio = torch.exp(logp - mb["logp"])
    adv = mb["adv"]
    surrogate = torch.min(ratio * adv, ratio.clamp(1 - f.clip, 1 + f.clip) * adv)
    entropy = -((lp_g_all.exp() * lp_g_all).sum(-1) + (lp_w_all.exp() * lp_w_all).sum(-1))
    pg_loss = -surrogate.mean()
    loss = pg_loss + v_loss - f.entropy_coef * entropy.mean()
    with torch.no_grad():
        kl = (mb["logp"] - logp).mean()
        clipped = ((ratio - 1).abs() > f.clip).float().mean()
    return loss, {"pg_loss": float(pg_loss.detach()), "v_loss": float(v_loss.detach()),
                  "entropy": float(entropy.mean().detach()), "approx_kl": float(kl),
                  "clip_frac": float(clipped)}


def update(agent: PGAgent, opt: torch.optim.Optimizer, data: dict, cfg: LearnerConfig,
           policy: bool, gen: torch.Generator, device: torch.device) -> dict:
    """`finetune.epochs` passes over the rollout's live bee-steps (advantages normalised over
    them), in minibatches of `finetune.batch`, on `device`."""
    f = cfg.hdrl.finetune
    adv = gae(data["reward"], data["value"], data["live"], cfg.hdrl.gamma, f.gae_lambda)
    live = data["live"].reshape(-1)
    flat = {k: v.reshape(-1, *v.shape[2:])[live] for k, v in data.items()
            if k not in ("reward", "live")}
    a = adv.reshape(-1)[live]
    flat["ret"] = a + flat.pop("value")
    flat["adv"] = (a - a.mean()) / (a.std() + 1e-8)
    n, logs = len(a), []
    for _ in range(f.epochs):
        order = torch.randperm(n, generator=gen)
        for i in range(0, n, f.batch):
            idx = order[i:i + f.batch]
            loss, log = ppo_loss(agent, {k: v[idx].to(device) for k, v in flat.items()}, f,
                                 policy)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), cfg.hdrl.grad_clip)
            opt.step()
            logs.append(log)
    return {k: float(np.mean([lg[k] for lg in logs])) for k in logs[0]}


def optimiser(agent: PGAgent, f: FinetuneConfig) -> torch.optim.Optimizer:
    """Adam with the critic's own learning rate: the value head learns from nothing, the
    policy only moves from where imitation left it."""
    critic = list(agent.value_head.parameters())
    ids = {id(p) for p in critic}
    policy = [p for p in agent.parameters() if id(p) not in ids]
    return torch.optim.Adam([{"params": policy, "lr": f.lr},
                             {"params": critic, "lr": f.value_lr}])


# ---------------------------------------------------------------------------- 4. the stage

def finetune(agent: PGAgent, retask: RetaskNet, cfg: LearnerConfig, run: Run, first: int,
             state: dict | None, save: Callable[[dict], None], device: torch.device
             ) -> Iterator[dict]:
    """`finetune.updates` PPO iterations after the imitation rounds, yielding each one's log
    row once it is checkpointed. `first` is the index of the first rollout (after
    imitation's, so its scenarios are new ones); `state` this stage's resume state;
    `save(extra)` writes the run's resume state with `extra` in it."""
    f, t = cfg.hdrl.finetune, cfg.training
    opt = optimiser(agent, f)
    gen = torch.Generator().manual_seed(t.seed + 1)
    start, elapsed = 0, 0.0
    if state is not None:
        with on_device(agent, device):
            opt.load_state_dict(state["opt"])
        gen.set_state(state["gen"])
        start, elapsed = state["iteration"], state["elapsed"]
    for it in range(start, f.updates):
        t0 = time.monotonic()
        agent.eval()
        data, stats = collect(agent, retask, cfg, first + it, gen)
        agent.train()
        with on_device(agent, device):
            logs = update(agent, opt, data, cfg, it >= f.value_warmup, gen, device)
        elapsed += time.monotonic() - t0
        row = {"round": cfg.hdrl.rounds + it, "stage": "ppo",
               "episodes": (first + it + 1) * t.envs,
               "pollen": stats["pollen"], "samples": int(data["live"].sum()), **logs,
               "wall_s": round(elapsed, 1)}
        agent.eval()
        run.checkpoint(agent, retask, row, {"rounds": cfg.hdrl.rounds, "ppo": it + 1})
        run.log(row)
        save({"finetune": {"opt": opt.state_dict(), "gen": gen.get_state(),
                           "iteration": it + 1, "elapsed": elapsed}})
        yield row
