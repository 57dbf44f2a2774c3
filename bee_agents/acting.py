"""Acting with a trained agent: `LearnedPolicy`, the learned policies behind the shared
`Policy` interface, and its fast path.

`LearnedPolicy.act(obs)` maps any (B, N) batch of local observations to actions and claim
scores, deterministically for a given `reset(seed)`. DDQN takes the coordinator's and the
worker's argmax over their masks; PG samples its two masked distributions (`pg.act`) with
noise keyed by (seed, the bee's row, the step) (`sampling.py`). The claim score is the
retasking network's p_adopt. Each bee's row is computed from its own slice only, so one bee
in its own ROS 2 process acts exactly as it does in the batched evaluator.

The trainers evaluate their live agents through it (loop.py); bee_agents.policy loads one
from a checkpoint.
"""

from __future__ import annotations

import warnings
from dataclasses import fields

import numpy as np
import torch
from torch import nn

from bee_retask.features import DIM
from bee_retask.net import RetaskNet, claim_scores
from bee_sim.config import Config
from bee_sim.core import Observation
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.core.features import FlowerFeature as Fl

from .config import LearnerConfig
from .encoders import Encoded, ObsTensors, obs_tensors
from .hierarchy import greedy_actions, worker_blocks
from .sampling import GOAL_STAGE, WORKER_STAGE, sample

# ---------------------------------------------------------------------------- traced acting
# The acting fast path: the same module code, run through torch.jit.trace so that its ~300
# small ops go from aten kernel to aten kernel without the Python interpreter in between.
# A trace replays the aten calls eager mode made (no JIT passes are run on the graphs), and
# is compared bit for bit with the eager call before it is used for a new input signature.

class _GoalStage(nn.Module):
    """agent.greedy_goals as a module of tensors: obs -> (*Encoded, goals)."""

    def __init__(self, agent: nn.Module):
        super().__init__()
        self.agent = agent

    def forward(self, *obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        e, goals = self.agent.greedy_goals(ObsTensors(*obs))
        return (*(getattr(e, f.name) for f in fields(Encoded)), goals)


class _ActionStage(nn.Module):
    """greedy_actions for one choice of worker score blocks: (*obs, *Encoded, goals) ->
    actions."""

    def __init__(self, worker: nn.Module, blocks: tuple[bool, bool], split: bool):
        super().__init__()
        self.worker, self.blocks, self.split = worker, blocks, split

    def forward(self, *x: torch.Tensor) -> torch.Tensor:
        n = len(fields(ObsTensors))
        o, e = ObsTensors(*x[:n]), Encoded(*x[n:-1])
        return greedy_actions(self.worker, e, o, x[-1], self.blocks, self.split)


class _PAdopt(nn.Module):
    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net.p_adopt(x)


class TraceCache:
    """One torch.jit.trace per kind of call, used for an input signature (shapes, dtypes)
    only once it has reproduced the eager module's outputs bit for bit on such an input (the
    first call of each signature runs eagerly and checks). A kind whose tracing fails, and a
    signature whose check fails, run eagerly. The modules traced here have no branches on
    tensor values, so what one input of a signature shows holds for all of them. Traces
    share the modules' parameter tensors (in-place updates reach them)."""

    def __init__(self):
        self.traces, self.checked = {}, {}

    def __call__(self, kind, sig, make, args: tuple):
        if kind not in self.traces:
            module = make()
            self.traces[kind] = (module, _trace(module, args))
        eager, traced = self.traces[kind]
        ok = self.checked.get((kind, sig))
        with torch.jit.optimized_execution(False):   # the graphs as traced: no JIT passes
            if ok is None:
                want = eager(*args)
                self.checked[(kind, sig)] = traced is not None and _reproduces(traced, args, want)
                return want
            return traced(*args) if ok else eager(*args)


def _trace(module: nn.Module, args: tuple):
    """torch.jit.trace(module, args), or None where it fails (or TorchScript is missing)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return torch.jit.trace(module, args, check_trace=False)
    except Exception:  # noqa: BLE001 - any failure: no trace, the eager module
        return None


def _reproduces(traced, args: tuple, want) -> bool:
    try:
        got = traced(*args)
    except Exception:  # noqa: BLE001 - a trace that cannot take these shapes
        return False
    got, want = ((x if isinstance(x, tuple) else (x,)) for x in (got, want))
    return len(got) == len(want) and all(torch.equal(a, b) for a, b in zip(got, want, strict=True))


class TracedGreedy:
    """agent.greedy(o) through traced stages: the coordinator, then the worker (one trace
    per worker_blocks)."""

    def __init__(self, agent: nn.Module, cache: TraceCache | None = None):
        self.agent, self.cache = agent, cache or TraceCache()

    def __call__(self, o: ObsTensors, blocks: tuple[bool, bool] | None = None):
        """-> (goals, actions); `blocks` forces the worker stage's (for warm-up)."""
        obs = tuple(getattr(o, f.name) for f in fields(ObsTensors))
        sig = tuple((a.shape, a.dtype) for a in obs)
        out = self.cache("goals", sig, lambda: _GoalStage(self.agent), obs)
        blocks = blocks or worker_blocks(out[-1])
        actions = self.cache(("actions", blocks), sig,
                             lambda: _ActionStage(self.agent.worker, blocks,
                                                  self.agent.split_groom),
                             obs + out)
        return out[-1], actions


class TracedRetask:
    """The retasking network's p_adopt through its trace."""

    def __init__(self, net: nn.Module, cache: TraceCache | None = None):
        self.net, self.cache = net, cache or TraceCache()

    def p_adopt(self, x: torch.Tensor) -> torch.Tensor:
        return self.cache("p_adopt", (x.shape, x.dtype), lambda: _PAdopt(self.net), (x,))


def _warm(greedy: TracedGreedy | None, retask: TracedRetask, world: Config,
          seed: int = 0) -> None:
    """Trace and check, on random inputs, all that one bee's (1, 1) slice can need, so that
    no decision waits for a trace or a check: the coordinator and both worker blocks (unless
    `greedy` is None), p_adopt for 1..max_orphans pairs."""
    g = torch.Generator().manual_seed(seed)
    K = world.env.max_tasks
    o = ObsTensors(bee=torch.rand(1, len(Bee), generator=g),
                   tasks=torch.rand(1, K, len(Fl), generator=g),
                   task_mask=torch.rand(1, K, generator=g) < 0.5,
                   action_mask=torch.ones(1, 3 + K, dtype=torch.bool))
    with torch.inference_mode():
        for blocks in ((True, False), (False, True)) if greedy is not None else ():
            greedy(o, blocks)
        for n in range(1, world.env.max_orphans + 1):
            retask.p_adopt(torch.rand(n, DIM, generator=g))


class LearnedPolicy:
    """A trained DDQN or PG agent with its retasking network, behind the Policy protocol.
    `cfg` is the world it acts in with the learners' settings it was trained with (pg.act,
    retask_net). With `traced` (the policies make_ddqn and make_pg load), both networks run
    through their traces, warmed for one bee's slice: the same actions and claim scores,
    sooner."""

    def __init__(self, cfg: LearnerConfig, algo: str, agent: nn.Module, retask: RetaskNet,
                 threads: int | None = None, traced: bool = False):
        self.cfg, self.name, self.agent, self.retask = cfg, algo, agent, retask
        self.sampled = algo == "pg" and cfg.pg.act == "sample"   # no argmax path to trace
        self.seed = 0
        self.greedy, self.claim_net = agent.greedy, retask
        if traced:
            cache = TraceCache()
            self.claim_net = TracedRetask(retask, cache)
            if not self.sampled:
                self.greedy = TracedGreedy(agent, cache)
            _warm(None if self.sampled else self.greedy, self.claim_net, cfg.world)
        if threads is not None:
            torch.set_num_threads(threads)

    def reset(self, seed: int | None = None) -> None:
        self.seed = 0 if seed is None else int(seed)

    @torch.inference_mode()
    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        B, N = obs.bee.shape[:2]
        o = obs_tensors(obs)
        actions = self._sample(o, obs) if self.sampled else self.greedy(o)[1]
        claims = claim_scores(self.claim_net, obs, self.cfg.world, self.cfg.retask_net)
        return actions.numpy().reshape(B, N).astype(np.int64), claims

    def _sample(self, o: ObsTensors, obs: Observation) -> torch.Tensor:
        """A PG's goal, then its action under that goal, each drawn from its masked
        distribution with noise keyed by (seed, the bee's row, the step): identical for a bee
        in its own process and in the batched evaluator."""
        env = self.cfg.world.env
        bee = obs.bee.reshape(-1, obs.bee.shape[-1])
        row = np.rint(bee[:, Bee.Y] * (env.grid - 1)).astype(np.int64)
        step = np.rint(bee[:, Bee.TIME] * env.horizon).astype(np.int64)
        e, g_logits, _ = self.agent.heads(o, value=False)
        goals = sample(g_logits, self.seed, row, step, GOAL_STAGE)
        return sample(self.agent.worker_logits(e, o, goals), self.seed, row, step, WORKER_STAGE)
