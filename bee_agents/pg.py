"""Hierarchical REINFORCE with a value baseline (sec. 4.7, Table 4), top to bottom:

    1. the network: encoder -> coordinator pi_psi(g | s) = Softmax(MLP_goal(z)) under the
       resource-aware goal mask m_t, value head V_psi(s) = MLP_value(z), and the worker
       pi_omega(a | s, g) = Softmax(l_t) over action_mask & A_valid(g) (hierarchy.Worker);
    2. the rollout: a batch of full episodes, sampling goals, actions and orphan adoptions
       (Bernoulli(p_adopt) from the retasking network) with a seeded generator;
    3. the update (eq. 16, with eq. 18's retask term): Monte-Carlo returns R_t to the
       horizon, A_t = R_t - V(s_t); then one gradient step per `update_interval` timesteps of
       the rollout, in time order, on
       -A_t (log pi_psi(g_t) + log pi_omega(a_t)) + alpha (R_t - V)^2 - beta H(pi_omega)
       - retask_coef * A_t log p(adoption decision);
    4. the training loop.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from bee_retask.features import pair_features
from bee_retask.net import RetaskNet
from bee_sim.vector_env import VectorBeeEnv

from .config import LearnerConfig, PGConfig
from .encoders import Encoded, ObsTensors, TaskAwareEncoder, mlp, obs_tensors
from .hierarchy import N_GOALS, Worker, goal_mask, greedy_actions, masked, worker_mask
from .loop import Progress, Run, episode_seeds, n_rollouts, rollout_config, score_stats
from .sampling import gumbel_max

# ---------------------------------------------------------------------------- 1. network

class PGAgent(nn.Module):
    def __init__(self, c: PGConfig, grid: int):
        super().__init__()
        d = c.embed_dim
        self.resource_mask = c.resource_goal_mask
        self.split_groom = c.groom_sets == "split"
        self.encoder = TaskAwareEncoder(d, c.heads, grid, c)
        self.goal_head = mlp(d, d, N_GOALS)
        self.value_head = mlp(d, d, 1)
        self.worker = Worker(d, c.heads, c.distance_shaping, grid)

    def heads(self, o: ObsTensors, value: bool = True):
        """-> (encoded, masked goal logits, V(s) or None without `value`)."""
        e = self.encoder(o)
        g_logits = masked(self.goal_head(e.z), goal_mask(o, self.resource_mask, self.split_groom))
        return e, g_logits, self.value_head(e.z)[:, 0] if value else None

    def worker_logits(self, e, o: ObsTensors, goals: torch.Tensor) -> torch.Tensor:
        return masked(self.worker(e, o, goals), worker_mask(o, goals, self.split_groom))

    def greedy_goals(self, o: ObsTensors) -> tuple[Encoded, torch.Tensor]:
        """The coordinator's mode -> (encoded, goals (A,))."""
        e, g_logits, _ = self.heads(o, value=False)
        return e, g_logits.argmax(-1)

    def greedy(self, o: ObsTensors) -> tuple[torch.Tensor, torch.Tensor]:
        """The modes of both distributions (evaluation is deterministic)."""
        e, goals = self.greedy_goals(o)
        return goals, greedy_actions(self.worker, e, o, goals, split=self.split_groom)


def sample_masked(logits: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Sample from Softmax(logits) with -inf entries never drawn (Gumbel-max)."""
    return gumbel_max(logits, torch.rand(logits.shape, generator=gen).clamp_(1e-12, 1 - 1e-7))


def log_softmax_masked(logits: torch.Tensor) -> torch.Tensor:
    lp = torch.log_softmax(logits, dim=-1)
    return torch.where(torch.isfinite(logits), lp, torch.zeros_like(lp))


# ---------------------------------------------------------------------------- 2. rollout

@torch.no_grad()
def rollout(agent: PGAgent, retask: RetaskNet, env: VectorBeeEnv, seeds, cfg: LearnerConfig,
            gen: torch.Generator) -> list[dict]:
    """Play one batch of episodes to the horizon. -> list of per-step records."""
    th = cfg.world.retask.adopt_threshold
    obs = env.reset(seeds)
    steps, done = [], False
    while not done:
        B, N = obs.bee.shape[:2]
        o = obs_tensors(obs)
        e, g_logits, _ = agent.heads(o)
        goals = sample_masked(g_logits, gen)
        actions = sample_masked(agent.worker_logits(e, o, goals), gen)
        claims, pairs = None, None
        if obs.orphan_mask.any():
            feats, elig = pair_features(obs, cfg.world, cfg.retask_net)
            claims = np.zeros(elig.shape)
            if elig.any():
                x = torch.from_numpy(feats[elig])
                p = retask.p_adopt(x)
                adopt = torch.rand(p.shape, generator=gen) < p
                # an adoption is a claim above the threshold, ranked by p_adopt
                claims[elig] = np.where(adopt.numpy(), th + (1 - th) * p.double().numpy(), 0.0)
                flat = np.nonzero(elig.reshape(B * N, -1))[0]
                pairs = (x, adopt.float(), torch.from_numpy(flat))
        acted = env.active.reshape(-1)
        obs, reward, _, done, _ = env.step(actions.numpy().reshape(B, N), claims)
        steps.append({"o": o, "goal": goals, "action": actions, "pairs": pairs,
                      "reward": torch.from_numpy(reward.reshape(-1) * cfg.pg.reward_scale).float(),
                      "acted": torch.from_numpy(acted)})
    return steps


def discounted_returns(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """R_t = sum_{k >= t} gamma^(k-t) r_k along axis 0 (T, A)."""
    out = torch.zeros_like(rewards)
    run = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        run = rewards[t] + gamma * run
        out[t] = run
    return out


# ---------------------------------------------------------------------------- 3. update

def update(agent: PGAgent, retask: RetaskNet, opt: torch.optim.Optimizer, chunk: list[dict],
           returns: torch.Tensor, c: PGConfig) -> dict:
    cat = lambda f: torch.cat([s[f] for s in chunk])
    o = ObsTensors(*(torch.cat([getattr(s["o"], k) for s in chunk])
                     for k in ("bee", "tasks", "task_mask", "action_mask")))
    keep = cat("acted")
    e, g_logits, value = agent.heads(o)
    goals, actions = cat("goal"), cat("action")
    w_logits = agent.worker_logits(e, o, goals)
    lp_g = log_softmax_masked(g_logits).gather(-1, goals[:, None])[:, 0]
    lp_w_all = log_softmax_masked(w_logits)
    lp_w = lp_w_all.gather(-1, actions[:, None])[:, 0]
    entropy = -(lp_w_all.exp() * lp_w_all).sum(-1)
    R = returns
    adv = (R - value).detach()
    if c.normalize_advantage and keep.sum() > 1:
        a = adv[keep]
        adv = (adv - a.mean()) / (a.std() + 1e-8)
    kf = keep.float()
    n = kf.sum().clamp(min=1)
    pg_loss = -(adv * (lp_g + lp_w) * kf).sum() / n
    v_loss = (((R - value) ** 2) * kf).sum() / n
    ent = (entropy * kf).sum() / n
    loss = pg_loss + c.value_coef * v_loss - c.entropy_coef * ent
    # eq. 18: the adoption decisions join the policy gradient with their bee's advantage
    r_loss = torch.zeros(())
    if c.retask_coef > 0:
        offset, terms = 0, []
        for s in chunk:
            A = s["o"].bee.shape[0]
            if s["pairs"] is not None:
                x, adopt, who = s["pairs"]
                p = retask.p_adopt(x).clamp(1e-6, 1 - 1e-6)
                lp = adopt * p.log() + (1 - adopt) * (1 - p).log()
                terms.append(adv[offset + who] * lp)
            offset += A
        if terms:
            r_loss = -torch.cat(terms).mean()
            loss = loss + c.retask_coef * r_loss
    opt.zero_grad()
    loss.backward()
    params = [p for g in opt.param_groups for p in g["params"]]
    nn.utils.clip_grad_norm_(params, c.grad_clip)
    opt.step()
    return {"pg_loss": float(pg_loss.detach()), "v_loss": float(v_loss.detach()),
            "entropy": float(ent.detach()), "retask_loss": float(r_loss.detach())}


# ---------------------------------------------------------------------------- 4. training

def train(cfg: LearnerConfig, run: Run, retask: RetaskNet, resume: bool = True) -> PGAgent:
    """Train on cfg.training.episodes scenarios, fine-tuning `retask` (eq. 18)."""
    c, t = cfg.pg, cfg.training
    torch.manual_seed(t.seed)
    agent = PGAgent(c, cfg.world.env.grid)
    params = list(agent.parameters()) + (list(retask.parameters()) if c.retask_coef > 0 else [])
    opt = torch.optim.Adam(params, lr=c.lr)
    gen = torch.Generator().manual_seed(t.seed)
    start, n_updates, elapsed = 0, 0, 0.0
    state = run.load_resume() if resume else None
    if state is not None:
        agent.load_state_dict(state["agent"])
        retask.load_state_dict(state["retask"])
        opt.load_state_dict(state["opt"])
        gen.set_state(state["gen"])
        start, n_updates, elapsed = state["rollout"], state["updates"], state["elapsed"]
    R = n_rollouts(cfg)
    bar = Progress(R, "pg", enabled=not run.quiet)
    bar.update(start)
    for ro in range(start, R):
        t0 = time.monotonic()
        seeds = episode_seeds(cfg, ro)
        env = VectorBeeEnv(rollout_config(cfg, ro))
        agent.eval()
        retask.eval()
        steps = rollout(agent, retask, env, seeds, cfg, gen)
        stats = score_stats(env.scores())
        agent.train()
        retask.train()
        returns = discounted_returns(torch.stack([s["reward"] for s in steps]), c.gamma)
        logs = []
        for i in range(0, len(steps), c.update_interval):
            chunk = steps[i:i + c.update_interval]
            logs.append(update(agent, retask, opt, chunk,
                               returns[i:i + c.update_interval].reshape(-1), c))
            n_updates += 1
        elapsed += time.monotonic() - t0
        agent_steps = int(sum(s["acted"].sum() for s in steps))
        episodes = min(t.episodes, (ro + 1) * t.envs)
        row = {"episodes": episodes, **stats,
               **{k: float(np.mean([lg[k] for lg in logs])) for k in logs[0]},
               "updates": n_updates, "agent_steps_per_s": agent_steps / (time.monotonic() - t0),
               "wall_s": round(elapsed, 1)}
        last = ro == R - 1
        if episodes // t.eval_every != (episodes - len(seeds)) // t.eval_every or last:
            retask.eval()
            run.checkpoint(agent, retask, row, {"episodes": episodes, "updates": n_updates})
        run.log(row)
        run.save_resume({"agent": agent.state_dict(), "retask": retask.state_dict(),
                         "opt": opt.state_dict(), "gen": gen.get_state(), "rollout": ro + 1,
                         "updates": n_updates, "elapsed": elapsed})
        bar.update(ro + 1, f"pollen {row['pollen']:.0f}")
    bar.close()
    return agent
