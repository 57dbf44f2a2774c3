"""A learned policy without torch: the ONNX export of a checkpoint (bee_agents.onnx_export) run
with ONNX Runtime, behind the shared Policy protocol.

    make_policy("ddqn-onnx", cfg, seed, checkpoint="checkpoints/ddqn.onnx")

`OnnxPolicy.act(obs)` is `LearnedPolicy.act(obs)` of the checkpoint it was exported from: the
same actions (B, N) and the same claim scores (B, N, O) (p_adopt of the retasking network on
the eligible pairs, 0 elsewhere, None without orphans; the world adopts above its
retask.adopt_threshold). DDQN (like every algo but PG) takes both argmaxes; PG acts as its
checkpoint's `pg.act` says: by the modes, or by sampling with the counter-based noise of
bee_agents.noise (numpy; bee_agents.sampling draws with the same in torch), so a PG bee
draws what LearnedPolicy draws for it. The retask pair features are
bee_retask.features', in numpy.

Nothing here imports torch (nor does importing bee_agents), and a bee's decision is one
ONNX Runtime call (one intra-op thread, sequential execution). For a batch, the empty task
slots are dropped before the call (onnx_export's docstring says why that changes no action)
and a harvest action is mapped back to its slot. One bee at a time (an agent process) goes to
a second session whose free dimensions are fixed (A = 1, the world's K): ONNX Runtime then
folds the graph's shape arithmetic away, and every slot is fed, which together halve a
decision (issue 12: about 0.9 ms to 0.45 ms here).

The .onnx file carries what the policy needs (its metadata_props "bee_sim" record: the algo,
how it acts, the world it was trained in, the retask_net pair-feature settings). The default
file of `ddqn-onnx` / `pg-onnx` is checkpoints/<algo>.onnx beside the shipped checkpoints/<algo>.pt
(in the checkout, else in the installed share/bee_sim/checkpoints); make one with
`python -m bee_agents.onnx_export checkpoints/<algo>.pt checkpoints/<algo>.onnx`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from bee_retask.config import RetaskNetConfig
from bee_retask.features import DIM, eligible_features, warm_tables
from bee_sim.config import Config, shipped_dirs
from bee_sim.config import from_record as world_from_record
from bee_sim.core import HARVEST, Observation
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.core.features import FlowerFeature as Fl
from bee_sim.schema import build

from .noise import GOAL_STAGE, WORKER_STAGE, counters, gumbel, seed_key, stage_uniforms

__all__ = ["OnnxPolicy", "OnnxPolicyError", "default_onnx", "make_ddqn_onnx", "make_hdrl",
           "make_onnx", "make_pg_onnx"]

FORMAT, VERSIONS, META_KEY = "bee_agents.onnx", (1,), "bee_sim"   # the file (onnx_export)
INPUTS = ("bee", "tasks", "task_mask", "action_mask", "goal_noise", "action_noise", "pairs")
OUTPUTS = ("actions", "goals", "p_adopt")
N_GOALS = 4
_FIXED = np.arange(HARVEST)   # the fixed actions' columns, before the harvest slots


class OnnxPolicyError(ValueError):
    """An ONNX policy file that cannot be used, phrased as one line."""


# ---------------------------------------------------------------------------- the file

def default_onnx(algo: str) -> Path:
    """checkpoints/<algo>.onnx where the shipped checkpoints are (the first existing one, else
    the checkout's)."""
    candidates = [d / f"{algo}.onnx" for d in shipped_dirs("checkpoints")]
    return next((c for c in candidates if c.is_file()), candidates[0])


def _session(path: Path, threads: int, fixed: dict[str, int] | None = None):
    """An ONNX Runtime session of the file; `fixed` sizes its free dimensions (A, K,
    n_actions), which lets ONNX Runtime fold the graph's shape arithmetic away."""
    try:
        import onnxruntime as ort
    except ModuleNotFoundError:
        raise OnnxPolicyError("ONNX policies need onnxruntime: pip install "
                              "'bee_sim[onnx]'") from None
    so = ort.SessionOptions()
    so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3   # no warnings on stderr
    for name, size in (fixed or {}).items():
        so.add_free_dimension_override_by_name(name, size)
    try:
        return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # noqa: BLE001 - any file ONNX Runtime cannot load is one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise OnnxPolicyError(f"ONNX policy {path}: unreadable ({first[:200]})") from None


_DTYPES = {"tensor(float)": np.float32, "tensor(double)": np.float64, "tensor(bool)": np.bool_}


def _warmed(sess):
    """A session of fixed sizes, run once without pairs and once with one. ONNX Runtime's
    first run of a graph, and of its retasking branch, allocates and costs about 1 ms more
    than the next: warmed, that is an agent's start-up, not its first step's or its first
    failure's (where every agent meets it at once, docs/ros.md)."""
    feeds = {}
    for i in sess.get_inputs():
        shape = [d if isinstance(d, int) else 0 for d in i.shape]   # the free P: no pairs
        feeds[i.name] = np.zeros(shape, _DTYPES[i.type])
    outputs = [o.name for o in sess.get_outputs()]
    sess.run(outputs, feeds)
    feeds["pairs"] = np.zeros((1, *feeds["pairs"].shape[1:]), np.float32)
    sess.run(outputs, feeds)
    return sess


def read_record(sess, path: Path) -> dict[str, Any]:
    """The export's "bee_sim" metadata record; raises OnnxPolicyError."""
    text = sess.get_modelmeta().custom_metadata_map.get(META_KEY)
    try:
        rec = json.loads(text) if text else None
    except ValueError:
        rec = None
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise OnnxPolicyError(f"ONNX policy {path}: not a bee_agents export (make one with "
                              f"`python -m bee_agents.onnx_export CHECKPOINT OUT`)")
    if rec.get("version") not in VERSIONS:
        raise OnnxPolicyError(f"ONNX policy {path}: version {rec.get('version')}, this code "
                              f"reads versions {', '.join(map(str, VERSIONS))}")
    return rec


def _rehearsal(world: Config) -> Observation:
    """One bee's observation with a task and a listed orphan it may claim. An agent acts on
    it once at start: its first decision with orphans (the retask features' first real call,
    about 0.2 ms more than the next in process) then comes before the episode, not in a
    failure's step, which every agent meets at once."""
    K, O = world.env.max_tasks, world.env.max_orphans
    bee = np.zeros((1, 1, len(Bee)), np.float32)
    bee[..., [Bee.X, Bee.Y, Bee.LOAD, Bee.ENERGY, Bee.TIME, Bee.STEPS_LEFT]] = (
        0.5, 0.5, 0.2, 0.8, 0.5, 0.5)
    flower = np.zeros(len(Fl), np.float32)
    flower[[Fl.X, Fl.Y, Fl.T_MIN, Fl.T_MAX, Fl.PRIORITY, Fl.URGENCY, Fl.IN_REACH]] = (
        0.6, 0.4, 0.4, 0.7, 1.0, 0.5, 1.0)
    tasks, orphans = np.zeros((1, 1, K, len(Fl)), np.float32), np.zeros((1, 1, O, len(Fl)),
                                                                        np.float32)
    tasks[0, 0, 0] = orphans[0, 0, 0] = flower
    task_mask, orphan_mask = np.zeros((1, 1, K), np.int8), np.zeros((1, 1, O), np.int8)
    task_mask[0, 0, 0] = orphan_mask[0, 0, 0] = 1
    action_mask = np.zeros((1, 1, HARVEST + K), np.int8)
    action_mask[0, 0, [0, HARVEST]] = 1
    ids = np.full((1, 1, K), -1, np.int64)
    ids[0, 0, 0] = 0
    orphan_ids = np.full((1, O), -1, np.int64)
    orphan_ids[0, 0] = 1
    return Observation(bee=bee, tasks=tasks, task_mask=task_mask, orphans=orphans,
                       orphan_mask=orphan_mask, action_mask=action_mask, task_ids=ids,
                       orphan_ids=orphan_ids)


# ---------------------------------------------------------------------------- the policy

class OnnxPolicy:
    """A learned policy from its ONNX export (see the module's docstring). `world` is the world
    it acts in (the run's; it must have the grid and the task slots of the one it was trained
    in). `act` overrides how a PG acts ("mode" or "sample"; default: as its checkpoint)."""

    def __init__(self, path: str | os.PathLike, world: Config, algo: str | None = None,
                 act: str | None = None, threads: int = 1):
        path = Path(path)
        if not path.is_file():
            src = f"checkpoints/{algo}.pt" if algo else "CHECKPOINT.pt"
            raise OnnxPolicyError(f"ONNX policy {path}: not found (export one with "
                                  f"`python -m bee_agents.onnx_export {src} {path}`)")
        self.path, self.sess = path, _session(path, threads)
        rec = read_record(self.sess, path)
        if algo is not None and rec["algo"] != algo:
            raise OnnxPolicyError(f"ONNX policy {path}: holds a {rec['algo']} policy, not {algo}")
        try:
            self.trained = world_from_record(rec["world"], f"{path}:world")
            self.rc = build(RetaskNetConfig, rec["retask_net"], f"{path}:retask_net",
                            prefix="retask_net.")
        except (ValueError, KeyError, TypeError) as exc:
            raise OnnxPolicyError(f"ONNX policy {path}: does not match this code "
                                  f"({str(exc).splitlines()[0] if str(exc) else exc!r})") from None
        for key in ("grid", "max_tasks"):
            a, b = getattr(self.trained.env, key), getattr(world.env, key)
            if a != b:
                raise OnnxPolicyError(f"ONNX policy {path}: trained with env.{key}={a}, "
                                      f"this run has env.{key}={b}")
        self.algo, self.world, self.record = rec["algo"], world, rec
        self.name = f"{self.algo}-onnx"
        mode = act or rec.get("act", "mode")
        if mode not in ("mode", "sample"):
            raise ValueError(f"act: expected mode or sample, got {mode!r}")
        self.sampled = self.algo == "pg" and mode == "sample"
        names = (tuple(i.name for i in self.sess.get_inputs()),
                 tuple(o.name for o in self.sess.get_outputs()))
        if names != (INPUTS, OUTPUTS):
            raise OnnxPolicyError(f"ONNX policy {path}: its graph's inputs and outputs are not "
                                  f"those this code feeds ({', '.join(INPUTS)} -> "
                                  f"{', '.join(OUTPUTS)})")
        self.outputs = list(OUTPUTS)
        # a graph exported before STEPS_LEFT was observed takes the first 6 bee features
        self.bee_width = int(self.sess.get_inputs()[0].shape[1])
        self.threads = threads
        self._one: Any = None  # the session for one bee (an agent's), its sizes fixed
        self._one_bee(world.env.max_tasks)
        warm_tables(world, self.rc)
        self.reset(0)
        self._count = counters(N_GOALS)
        self._no_pairs = np.zeros((0, DIM), np.float32)
        self._zero_noise: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self.act(_rehearsal(world))

    def reset(self, seed: int | None = None) -> None:
        self.seed = 0 if seed is None else int(seed)
        self._seed_key = seed_key(self.seed)

    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        B, N, K = obs.tasks.shape[:3]
        A = B * N
        bee = np.ascontiguousarray(obs.bee.reshape(A, -1)[:, :self.bee_width], dtype=np.float32)
        tasks = obs.tasks.reshape(A, K, -1)
        task_mask = obs.task_mask.reshape(A, K) > 0
        action_mask = obs.action_mask.reshape(A, HARVEST + K) > 0
        # one bee (an agent process): every slot, to a session of fixed sizes, which is
        # quicker than dropping the empty ones; a batch: the filled slots only
        slots = None if A == 1 else self._filled(task_mask)   # (A, k), or None for all
        if slots is None:
            cols, k = None, K
        else:
            k = slots.shape[1]
            cols = np.concatenate([np.broadcast_to(_FIXED, (A, HARVEST)), HARVEST + slots], 1)
            tasks = np.take_along_axis(tasks, slots[..., None], 1)
            task_mask = np.take_along_axis(task_mask, slots, 1)
            action_mask = np.take_along_axis(action_mask, cols, 1)
        tasks = np.ascontiguousarray(tasks, dtype=np.float32)
        if self.sampled:
            goal_noise, action_noise = self._gumbel(bee, K, cols)
        else:
            goal_noise, action_noise = self._zeros(A, k)
        claims, eligible, pairs = None, None, self._no_pairs
        if obs.orphan_mask.any():
            eligible, pairs = eligible_features(obs, self.world, self.rc)
            claims = np.zeros(eligible.shape, dtype=np.float64)
        sess = self.sess if A > 1 else self._one_bee(K)
        actions, _, p = sess.run(self.outputs, {
            "bee": bee, "tasks": tasks, "task_mask": task_mask, "action_mask": action_mask,
            "goal_noise": goal_noise, "action_noise": action_noise, "pairs": pairs})
        if cols is not None:   # back to the observation's action index
            actions = cols[np.arange(A), actions]
        if eligible is not None and pairs.shape[0]:
            claims[eligible] = p
        return actions.reshape(B, N).astype(np.int64, copy=False), claims

    def _one_bee(self, K: int):
        if self._one is None or self._one[0] != K:
            fixed = {"A": 1, "K": K, "n_actions": HARVEST + K}
            self._one = (K, _warmed(_session(self.path, self.threads, fixed)))
        return self._one[1]

    def _filled(self, task_mask: np.ndarray) -> np.ndarray | None:
        """(A, k) the filled slots of each bee in slot order, padded with empty ones to the
        fullest bee's count (at least 1); None where that is every slot."""
        A, K = task_mask.shape
        if A == 1:
            slots = np.flatnonzero(task_mask[0])
            if slots.size == K:
                return None
            return slots[None] if slots.size else np.flatnonzero(~task_mask[0])[None, :1]
        k = max(1, int(task_mask.sum(1).max()))
        return None if k == K else np.argsort(~task_mask, axis=1, kind="stable")[:, :k]

    def _zeros(self, A: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The noise of the modes (read only, kept per shape)."""
        z = self._zero_noise.get((A, k))
        if z is None:
            z = self._zero_noise[(A, k)] = (np.zeros((A, N_GOALS)), np.zeros((A, HARVEST + k)))
        return z

    def _gumbel(self, bee: np.ndarray, K: int,
                cols: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The Gumbel noise of LearnedPolicy._sample, keyed by (seed, the bee's row, the step),
        over the full action axis, then cut as the slots are."""
        env = self.world.env
        row = np.rint(bee[:, Bee.Y] * (env.grid - 1)).astype(np.int64)
        step = np.rint(bee[:, Bee.TIME] * env.horizon).astype(np.int64)
        n = HARVEST + K
        if self._count.shape[0] != max(n, N_GOALS):
            self._count = counters(max(n, N_GOALS))
        g = gumbel(stage_uniforms(self._seed_key, row, step, (GOAL_STAGE, WORKER_STAGE),
                                  self._count))
        goal, action = g[0, :, :N_GOALS], g[1, :, :n]
        return goal, action if cols is None else np.take_along_axis(action, cols, 1)


# ---------------------------------------------------------------------------- factories

def make_onnx(cfg: Config, seed: int | None = 0, checkpoint: str | os.PathLike | None = None,
              algo: str | None = None, act: str | None = None) -> OnnxPolicy:
    """An ONNX policy acting in the world `cfg`, from `checkpoint` (the .onnx file; default
    checkpoints/<algo>.onnx, see default_onnx), holding an `algo` policy if given."""
    if checkpoint is None:
        if algo is None:
            raise OnnxPolicyError("make_onnx: name the .onnx file (checkpoint) or the algo")
        checkpoint = default_onnx(algo)
    policy = OnnxPolicy(checkpoint, cfg, algo=algo, act=act)
    policy.reset(seed)
    return policy


def make_ddqn_onnx(cfg: Config, seed: int | None = 0,
                   checkpoint: str | os.PathLike | None = None) -> OnnxPolicy:
    """The `ddqn-onnx` entry point of bee_sim.policies."""
    return make_onnx(cfg, seed, checkpoint, algo="ddqn")


def make_pg_onnx(cfg: Config, seed: int | None = 0,
                 checkpoint: str | os.PathLike | None = None) -> OnnxPolicy:
    """The `pg-onnx` entry point of bee_sim.policies."""
    return make_onnx(cfg, seed, checkpoint, algo="pg")


def make_hdrl(cfg: Config, seed: int | None = 0, checkpoint: str | os.PathLike | None = None):
    """The `hdrl` entry point of bee_sim.policies: PG's network taught by imitation
    (bee_agents.imitation), acted with ONNX Runtime from checkpoints/hdrl.onnx, so an agent
    process needs no torch. A `.pt` checkpoint (a training run's) is acted with torch."""
    if checkpoint is not None and Path(checkpoint).suffix == ".pt":
        from .policy import make_learned  # torch, only when a torch checkpoint is named
        return make_learned("hdrl", cfg, seed, checkpoint)
    return make_onnx(cfg, seed, checkpoint, algo="hdrl")
