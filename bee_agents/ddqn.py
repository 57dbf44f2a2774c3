"""Hierarchical Double DQN (sec. 4.6, Table 4), top to bottom:

    1. the network: encoder -> coordinator Q_theta(s, g) = MLP_goal(Fusion([z; MLP_ctx(c_t)]))
       and worker Q_phi(s, a | g) (hierarchy.Worker, with the distance-aware shaping);
    2. acting: epsilon-greedy inside the goal mask, then inside action_mask & A_valid(g);
    3. the replay buffer of per-bee transitions;
    4. the update: Double-DQN targets at both levels (online argmax, target value), MSE,
       gradient clipping, hard target copies every `target_update` updates;
    5. the training loop on the batched env.
"""

from __future__ import annotations

import copy
import time

import numpy as np
import torch
from torch import nn

from bee_retask.net import RetaskNet, claim_scores
from bee_sim.core import BEE_FEATURES, FLOWER_FEATURES
from bee_sim.vector_env import VectorBeeEnv

from .config import DDQNConfig, LearnerConfig
from .encoders import OBS_FIELDS, Encoded, ObsTensors, TaskAwareEncoder, mlp, obs_tensors
from .hierarchy import N_GOALS, Worker, context, goal_mask, greedy_actions, masked, worker_mask
from .loop import Progress, Run, episode_seeds, n_rollouts, rollout_config, score_stats, total_steps

# ---------------------------------------------------------------------------- 1. network

class DDQNAgent(nn.Module):
    def __init__(self, c: DDQNConfig, grid: int):
        super().__init__()
        d = c.embed_dim
        self.resource_mask = c.resource_goal_mask
        self.split_groom = c.groom_sets == "split"
        self.encoder = TaskAwareEncoder(d, c.heads, grid, c)
        self.ctx = mlp(3, d, d)
        self.fusion = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU())
        self.goal_head = mlp(d, d, N_GOALS)
        self.worker = Worker(d, c.heads, c.distance_shaping, grid)

    def goal_params(self):
        return [*self.ctx.parameters(), *self.fusion.parameters(), *self.goal_head.parameters()]

    def goal_q(self, e, o: ObsTensors) -> torch.Tensor:
        return self.goal_head(self.fusion(torch.cat([e.z, self.ctx(context(o))], dim=-1)))

    def greedy_goals(self, o: ObsTensors) -> tuple[Encoded, torch.Tensor]:
        """The coordinator's masked argmax -> (encoded, goals (A,))."""
        e = self.encoder(o)
        return e, masked(self.goal_q(e, o), goal_mask(o, self.resource_mask,
                                                             self.split_groom)).argmax(-1)

    def greedy(self, o: ObsTensors) -> tuple[torch.Tensor, torch.Tensor]:
        """Masked argmax at both levels -> (goals (A,), actions (A,))."""
        e, goals = self.greedy_goals(o)
        return goals, greedy_actions(self.worker, e, o, goals, split=self.split_groom)


# ---------------------------------------------------------------------------- 2. acting

def random_valid(rng: np.random.Generator, mask: torch.Tensor) -> torch.Tensor:
    keys = torch.from_numpy(rng.random(tuple(mask.shape)))
    return keys.masked_fill(~mask, -1.0).argmax(-1)


@torch.no_grad()
def act_epsilon(agent: DDQNAgent, o: ObsTensors, eps: float, rng: np.random.Generator):
    e = agent.encoder(o)
    gm = goal_mask(o, agent.resource_mask, agent.split_groom)
    goals = masked(agent.goal_q(e, o), gm).argmax(-1)
    explore = torch.from_numpy(rng.random(goals.shape[0]) < eps)
    goals = torch.where(explore, random_valid(rng, gm), goals)
    wm = worker_mask(o, goals, agent.split_groom)
    actions = masked(agent.worker(e, o, goals), wm).argmax(-1)
    explore = torch.from_numpy(rng.random(goals.shape[0]) < eps)
    actions = torch.where(explore, random_valid(rng, wm), actions)
    return goals, actions


def epsilon_at(c: DDQNConfig, step: int, total: int) -> float:
    frac = min(1.0, step / max(1.0, c.epsilon_fraction * total))
    return c.epsilon_start + frac * (c.epsilon_end - c.epsilon_start)


# ---------------------------------------------------------------------------- 3. replay buffer

class Replay:
    """Ring buffer of per-bee transitions (s, g, a, r, s', done)."""

    def __init__(self, capacity: int, K: int, seed: int):
        self.cap, self.n, self.pos = capacity, 0, 0
        self.rng = np.random.default_rng(seed)
        shapes = {"bee": (len(BEE_FEATURES),), "tasks": (K, len(FLOWER_FEATURES)),
                  "task_mask": (K,), "action_mask": (3 + K,)}
        dt = {"bee": np.float32, "tasks": np.float32, "task_mask": bool, "action_mask": bool}
        self.s = {k: np.zeros((capacity, *shapes[k]), dt[k]) for k in OBS_FIELDS}
        self.s2 = {k: np.zeros((capacity, *shapes[k]), dt[k]) for k in OBS_FIELDS}
        self.goal = np.zeros(capacity, np.int64)
        self.action = np.zeros(capacity, np.int64)
        self.reward = np.zeros(capacity, np.float32)
        self.done = np.zeros(capacity, np.float32)

    def __len__(self) -> int:
        return self.n

    def add(self, o: ObsTensors, o2: ObsTensors, keep: np.ndarray, goal, action, reward, done):
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            return
        slots = (self.pos + np.arange(idx.size)) % self.cap
        for k in OBS_FIELDS:
            self.s[k][slots] = getattr(o, k).numpy()[idx]
            self.s2[k][slots] = getattr(o2, k).numpy()[idx]
        self.goal[slots], self.action[slots] = goal[idx], action[idx]
        self.reward[slots], self.done[slots] = reward[idx], done[idx]
        self.pos = (self.pos + idx.size) % self.cap
        self.n = min(self.cap, self.n + idx.size)

    def sample(self, batch: int):
        i = self.rng.integers(0, self.n, batch)
        mk = lambda s: ObsTensors(*(torch.from_numpy(s[k][i]) for k in OBS_FIELDS))
        return (mk(self.s), torch.from_numpy(self.goal[i]), torch.from_numpy(self.action[i]),
                torch.from_numpy(self.reward[i]), mk(self.s2), torch.from_numpy(self.done[i]))

    def state(self) -> dict:
        return {"s": self.s, "s2": self.s2, "goal": self.goal, "action": self.action,
                "reward": self.reward, "done": self.done, "n": self.n, "pos": self.pos,
                "rng": self.rng.bit_generator.state}

    def load(self, st: dict) -> None:
        self.s, self.s2 = st["s"], st["s2"]
        self.goal, self.action, self.reward, self.done = (st["goal"], st["action"],
                                                          st["reward"], st["done"])
        self.n, self.pos = st["n"], st["pos"]
        self.rng.bit_generator.state = st["rng"]


# ---------------------------------------------------------------------------- 4. update

def double_q_target(q_online_next: torch.Tensor, q_target_next: torch.Tensor,
                    mask_next: torch.Tensor, reward: torch.Tensor, done: torch.Tensor,
                    gamma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """y = r + gamma (1 - d) Q_target(s', argmax_a' Q_online(s', a')) over the valid a'.
    -> (y, the online argmax)."""
    best = masked(q_online_next, mask_next).argmax(-1)
    value = q_target_next.gather(-1, best[:, None])[:, 0]
    return reward + gamma * (1.0 - done) * value, best


def td_targets(online: DDQNAgent, target: DDQNAgent, o2: ObsTensors, reward, done, gamma):
    """Double-DQN targets of both levels. The next goal g' is the online coordinator's
    masked argmax; the worker target is evaluated under that g'."""
    with torch.no_grad():
        e_on, e_tg = online.encoder(o2), target.encoder(o2)
        gm = goal_mask(o2, online.resource_mask, online.split_groom)
        y_goal, g2 = double_q_target(online.goal_q(e_on, o2), target.goal_q(e_tg, o2), gm,
                                     reward, done, gamma)
        y_work, _ = double_q_target(online.worker(e_on, o2, g2), target.worker(e_tg, o2, g2),
                                    worker_mask(o2, g2, online.split_groom), reward, done,
                                    gamma)
    return y_goal, y_work


def update(online: DDQNAgent, target: DDQNAgent, opt: torch.optim.Optimizer, batch,
           c: DDQNConfig) -> float:
    o, g, a, r, o2, d = batch
    y_goal, y_work = td_targets(online, target, o2, r, d, c.gamma)
    e = online.encoder(o)
    q_goal = online.goal_q(e, o).gather(-1, g[:, None])[:, 0]
    q_work = online.worker(e, o, g).gather(-1, a[:, None])[:, 0]
    loss = nn.functional.mse_loss(q_goal, y_goal) + nn.functional.mse_loss(q_work, y_work)
    opt.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(online.parameters(), c.grad_clip)
    opt.step()
    return float(loss.detach())


def make_optimizer(agent: DDQNAgent, c: DDQNConfig) -> torch.optim.Optimizer:
    goal = {id(p) for p in agent.goal_params()}
    rest = [p for p in agent.parameters() if id(p) not in goal]
    return torch.optim.Adam([{"params": rest, "lr": c.lr_worker},
                             {"params": agent.goal_params(), "lr": c.lr_goal}])


# ---------------------------------------------------------------------------- 5. training

def train(cfg: LearnerConfig, run: Run, retask: RetaskNet, resume: bool = True) -> DDQNAgent:
    """Train on cfg.training.episodes scenarios; `retask` (frozen) supplies the claims."""
    c, t = cfg.ddqn, cfg.training
    torch.manual_seed(t.seed)
    agent = DDQNAgent(c, cfg.world.env.grid)
    target = copy.deepcopy(agent)
    opt = make_optimizer(agent, c)
    replay = Replay(c.buffer, cfg.world.env.max_tasks, t.seed)
    rng = np.random.default_rng(t.seed)
    start, step, n_updates, elapsed = 0, 0, 0, 0.0
    state = run.load_resume() if resume else None
    if state is not None:
        agent.load_state_dict(state["agent"])
        target.load_state_dict(state["target"])
        opt.load_state_dict(state["opt"])
        replay.load(state["replay"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        start, step, n_updates, elapsed = (state["rollout"], state["step"], state["updates"],
                                           state["elapsed"])
    retask.eval()
    R = n_rollouts(cfg)
    total = total_steps(cfg)
    bar = Progress(R, "ddqn", enabled=not run.quiet)
    bar.update(start)
    for rollout in range(start, R):
        t0 = time.monotonic()
        seeds = episode_seeds(cfg, rollout)
        env = VectorBeeEnv(rollout_config(cfg, rollout))
        obs = env.reset(seeds)
        o = obs_tensors(obs)
        done, losses, agent_steps = False, [], 0
        while not done:
            eps = epsilon_at(c, step, total)
            goals, actions = act_epsilon(agent, o, eps, rng)
            B, N = obs.bee.shape[:2]
            claims = claim_scores(retask, obs, cfg.world, cfg.retask_net)
            acted = env.active.reshape(-1)
            obs, reward, term, done, _ = env.step(actions.numpy().reshape(B, N), claims)
            o2 = obs_tensors(obs)
            d = (term.reshape(-1) | done).astype(np.float32)
            replay.add(o, o2, acted, goals.numpy(), actions.numpy(),
                       (reward.reshape(-1) * c.reward_scale).astype(np.float32), d)
            agent_steps += int(acted.sum())
            o, step = o2, step + 1
            if len(replay) >= c.learning_starts and step % c.update_every == 0:
                losses.append(update(agent, target, opt, replay.sample(c.batch), c))
                n_updates += 1
                if n_updates % c.target_update == 0:
                    target.load_state_dict(agent.state_dict())
        elapsed += time.monotonic() - t0
        episodes = min(t.episodes, (rollout + 1) * t.envs)
        row = {"episodes": episodes, **score_stats(env.scores()), "epsilon": round(eps, 4),
               "loss": float(np.mean(losses)) if losses else float("nan"),
               "updates": n_updates, "agent_steps_per_s": agent_steps / (time.monotonic() - t0),
               "wall_s": round(elapsed, 1)}
        last = rollout == R - 1
        if episodes // t.eval_every != (episodes - len(seeds)) // t.eval_every or last:
            run.checkpoint(agent, retask, row, {"episodes": episodes, "updates": n_updates})
        run.log(row)
        run.save_resume({"agent": agent.state_dict(), "target": target.state_dict(),
                         "opt": opt.state_dict(), "replay": replay.state(),
                         "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                         "rollout": rollout + 1, "step": step, "updates": n_updates,
                         "elapsed": elapsed})
        bar.update(rollout + 1, f"pollen {row['pollen']:.0f} eps {eps:.2f}")
    bar.close()
    return agent
