"""Export a trained policy to ONNX, for agents that act without torch (bee_agents.onnx_policy).

    python -m bee_agents.onnx_export checkpoints/ddqn.pt checkpoints/ddqn.onnx

`export(checkpoint, out)` loads any checkpoint (load_checkpoint: DDQN or PG, version 1 or 2)
and writes ONE ONNX file holding both networks of its deterministic acting, one graph:

    inputs   bee           (A, 7) float32     the bees' features, A = B * N (6 in older files)
             tasks         (A, K, 9) float32  their task slots; K may be any size (see below)
             task_mask     (A, K) bool
             action_mask   (A, 3 + K) bool
             goal_noise    (A, 4) float64     added to the masked goal scores before the argmax
             action_noise  (A, 3 + K) float64 added to the masked worker scores
             pairs         (P, 22) float32    retask pair features (bee_retask.features), P >= 0
    outputs  actions       (A,) int64         argmax(action scores + action_noise)
             goals         (A,) int64         argmax(goal scores + goal_noise)
             p_adopt       (P,) float32       the retasking network's p_adopt

With zero noise the graph is `agent.greedy(o)`: the coordinator's masked argmax, then the
worker's masked argmax under that goal (DDQN's Q-values, PG's modes). With Gumbel noise
-log(-log(u)) of bee_agents.sampling's counter-based uniforms it is PG's `pg.act: sample`
(gumbel_max adds the noise to the masked logits in float64, as here). The worker computes every
score block (the traced torch path skips the blocks the argmax cannot pick; the scores it
computes are the same numbers).

The slot axis K is dynamic. Nothing a bee computes for a filled slot depends on an empty one
(task_mask False: zero features, never a key of the attention, never "another entity" of the
distance statistics, never allowed by the action mask), so onnx_policy drops the empty slots
before the call: the same actions for about K_filled / K of the work (harvest actions then
index the filled slots, which onnx_policy maps back).

The worker and the retasking net sit in If nodes (`_only_when_needed`): the worker runs when
some bee's goal is not DO_NOTHING (under DO_NOTHING's mask the worker's argmax is DO_NOTHING,
whatever its scores), the retasking net when there are pairs. Nine decisions in ten are
DO_NOTHING in a default episode, so one bee's call takes about half the time (issue 12).

Everything the policy needs to rebuild its inputs is in the model's metadata_props, under the
key "bee_sim", as JSON (no sidecar file):

    format, version   "bee_agents.onnx", 1
    algo              the learned algorithm (bee_agents.config.ALGOS: ddqn, pg, ...)
    act               "mode" or "sample": how LearnedPolicy acts it (pg's pg.act; others: mode)
    world             the world config record the checkpoint was trained in (Config.to_dict())
    retask_net        the retask_net section (its pair-feature settings: path_scale,
                      unreachable_detour, urgent_above)
    claims            the claim rule: the claim score is p_adopt on eligible pairs, 0 elsewhere,
                      none without orphans; the world adopts above its retask.adopt_threshold
                      (the trained world's value is kept as `adopt_threshold`, for reference)
    inputs, outputs   the names above; sampling: bee_agents.sampling's stages and key
    checkpoint        the source file's name, sha256 and meta

Weights that float16 holds exactly (the checkpoints are saved as float16) are stored as float16
and cast back to float32 when ONNX Runtime loads the model (constant folding): half the file,
the same float32 weights.

The graph is the networks' own modules (nn.Linear, MHA, the MLPs) with the acting glue
rewritten where torch code would not export or would fix K: the in-place goal mask (here small
matrix products of booleans, in half the nodes), the memoised off-diagonal and valid-set
constants (hierarchy, encoders). `export` checks the rewritten torch
module against `agent.greedy` bit for bit, and the ONNX file against it in ONNX Runtime, before
it writes the file.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from bee_retask.features import DIM
from bee_sim.core import DO_NOTHING, HARVEST
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.core.features import FlowerFeature as Fl
from bee_sim.schema import to_tree

from .config import ALGOS
from .ddqn import DDQNAgent
from .encoders import BEE_XY, FL_XY, Encoded, ObsTensors
from .hierarchy import (
    GOAL_NOTHING,
    GOAL_OFFLOAD,
    GOAL_RECHARGE,
    N_GOALS,
    masked,
    valid_sets,
)
from .onnx_policy import FORMAT, INPUTS, META_KEY, OUTPUTS, VERSIONS
from .pg import PGAgent
from .policy import load_checkpoint
from .sampling import GOAL_STAGE, WORKER_STAGE

__all__ = ["FORMAT", "INPUTS", "META_KEY", "OUTPUTS", "VERSION", "ExportError", "export", "main"]

VERSION = VERSIONS[-1]   # the file's names and version are the reader's (onnx_policy)
OPSET = 17
N_FIXED = HARVEST   # the fixed actions DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE come first


class ExportError(ValueError):
    """An export that cannot be done or does not reproduce torch, as one line."""


# ---------------------------------------------------------------------------- the graph
# The acting glue of encoders.TaskAwareEncoder, hierarchy.goal_mask / worker_mask, as torch
# code that exports with dynamic A and K: the encoder's arithmetic op for op as the original
# runs it; the masks (booleans, so exactly) without in-place writes or K-sized constants.

def _off_diagonal(valid: torch.Tensor) -> torch.Tensor:
    """(n, n) bool, False on the diagonal, for valid (A, n) of any n (encoders.off_diagonal)."""
    i = torch.ones_like(valid[0], dtype=torch.int64).cumsum(0)
    return i[:, None] != i[None, :]


_NO_WRAP = 1e6   # the rows' "grid": min(dy, 1e6 - dy) is dy itself


def _pairwise_distance(xy: torch.Tensor, grid: int) -> torch.Tensor:
    """encoders.SpatialEncoder.pairwise_distance with both coordinates in one (A, n, n, 2)
    difference: a third of the ONNX nodes of a coordinate at a time (torch itself is quicker
    the other way, so the encoder keeps it). The columns wrap, min(dx, g - dx); the rows'
    min(dy, 1e6 - dy) is dy; the sum of the two is dx + dy: the same float32 values."""
    diff = (xy[:, :, None, :] - xy[:, None, :, :]).abs()
    wrap = diff.new_tensor([float(grid), _NO_WRAP])
    return torch.minimum(diff, wrap - diff).sum(-1)


def _spatial(sp: nn.Module, xy: torch.Tensor, valid: torch.Tensor,
             d: torch.Tensor) -> torch.Tensor:
    """encoders.SpatialEncoder.forward."""
    h_pos = sp.pos(sp.position_encoding(xy))
    h_dist = sp.dist(sp.distance_stats(xy, valid, d, off=_off_diagonal(valid)))
    alpha = torch.sigmoid(sp.gate(torch.cat([h_pos, h_dist], dim=-1)))
    return alpha * h_pos + (1 - alpha) * h_dist


def _encode(enc: nn.Module, o: ObsTensors) -> Encoded:
    """encoders.TaskAwareEncoder.forward."""
    g1 = enc.grid - 1
    bee_xy = o.bee[:, BEE_XY] * g1
    fl_xy = o.tasks[..., FL_XY] * g1
    live = o.task_mask & (o.tasks[..., Fl.HARVESTED] < 0.5)
    xy = torch.cat([bee_xy[:, None], fl_xy], dim=1)
    valid = torch.cat([torch.ones_like(live[:, :1]), live], dim=1)
    d = _pairwise_distance(xy, enc.spatial.grid)
    s = _spatial(enc.spatial, xy, valid, d)
    s_bee, s_fl = s[:, 0], s[:, 1:]
    h_bee = enc.bee_mlp(enc.bee_input(o.bee)) + s_bee + enc.time_embedding(o.bee)
    flowers = enc.task_mlp(o.tasks) + s_fl
    h_tasks = enc.pool(flowers, o.task_mask)
    z = enc.z_mlp(torch.cat([h_bee, h_tasks], dim=-1))
    return Encoded(z=z, h_bee=h_bee, flowers=flowers, dist=d[:, 0, 1:],
                   in_reach=o.tasks[..., Fl.IN_REACH])


class _Valid(nn.Module):
    """A_valid(g) of eq. 14 in two parts that fit any K: the fixed actions (4, 3) and whether
    the harvest actions are valid (4, 1)."""

    def __init__(self, split: bool):
        super().__init__()
        v = valid_sets(N_FIXED + 1, split)
        self.register_buffer("fixed", v[:, :N_FIXED].clone(), persistent=False)
        self.register_buffer("harvest", v[:, N_FIXED:].clone(), persistent=False)
        always = torch.zeros(N_GOALS)   # DO_NOTHING is always open
        always[GOAL_NOTHING] = 1.0
        self.register_buffer("always", always, persistent=False)
        # sec. 4.7's resource terms, [load > 0, energy < 1, alive], and the goals needing them
        self.register_buffer("res_cols", torch.tensor([Bee.LOAD, Bee.ENERGY, Bee.TERMINATED]),
                             persistent=False)
        self.register_buffer("res_lo", torch.tensor([0.0, -np.inf, -np.inf]), persistent=False)
        self.register_buffer("res_hi", torch.tensor([np.inf, 1.0, 0.5]), persistent=False)
        needs = torch.zeros(3, N_GOALS)
        needs[[0, 2], GOAL_OFFLOAD] = needs[[1, 2], GOAL_RECHARGE] = 1.0
        self.register_buffer("res_needs", needs, persistent=False)

    def goal_mask(self, o: ObsTensors, resource_aware: bool) -> torch.Tensor:
        """hierarchy.goal_mask, without its in-place writes, as small matrix products of
        booleans (exact: counts of a few), about half the nodes of a column at a time: a goal
        is open where its valid set holds an allowed action, DO_NOTHING always, and with
        `resource_aware` where it has every resource term it needs. (The products of the
        constants are folded by the exporter.)"""
        am = o.action_mask.to(torch.float32)
        counts = (am[:, :N_FIXED] @ self.fixed.T.to(torch.float32)
                  + am[:, N_FIXED:].sum(-1, keepdim=True) * self.harvest.T.to(torch.float32)
                  + self.always)
        m = counts > 0
        if resource_aware:
            x = o.bee[:, self.res_cols]
            have = ((x > self.res_lo) & (x < self.res_hi)).to(torch.float32)
            m = m & (have @ self.res_needs > self.res_needs.sum(0) - 0.5)
        return m

    def worker_mask(self, o: ObsTensors, goal: torch.Tensor) -> torch.Tensor:
        """hierarchy.worker_mask."""
        am = o.action_mask
        return torch.cat([am[:, :N_FIXED] & self.fixed[goal],
                          am[:, N_FIXED:] & self.harvest[goal]], dim=1)


class Acting(nn.Module):
    """The exported graph (see the module's docstring) as a torch module."""

    def __init__(self, algo: str, agent: nn.Module, retask: nn.Module):
        super().__init__()
        self.algo, self.agent, self.retask = algo, agent, retask
        self.valid = _Valid(agent.split_groom)

    def goal_scores(self, e: Encoded, o: ObsTensors) -> torch.Tensor:
        """The coordinator's scores before its mask: DDQN's Q(s, g), PG's logits."""
        if isinstance(self.agent, DDQNAgent):
            return self.agent.goal_q(e, o)
        if isinstance(self.agent, PGAgent):
            return self.agent.goal_head(e.z)
        raise ExportError(f"no ONNX export for a {type(self.agent).__name__} ({self.algo})")

    def forward(self, bee, tasks, task_mask, action_mask, goal_noise, action_noise, pairs):
        o = ObsTensors(bee, tasks, task_mask, action_mask)
        e = _encode(self.agent.encoder, o)
        g_scores = masked(self.goal_scores(e, o), self.valid.goal_mask(o, self.agent.resource_mask))
        goals = (g_scores.double() + goal_noise).argmax(-1)
        w = self.agent.worker(e, o, goals, (True, True))
        w = masked(w, self.valid.worker_mask(o, goals))
        actions = (w.double() + action_noise).argmax(-1)
        return actions, goals, self.retask.p_adopt(pairs)


# ---------------------------------------------------------------------------- checks

def random_inputs(K: int, A: int, P: int, seed: int) -> tuple[torch.Tensor, ...]:
    """Random acting inputs in the observation's ranges: ~half the slots filled, some
    harvested, every action allowed at random (DO_NOTHING always), some bees failed."""
    g = torch.Generator().manual_seed(seed)
    bee = torch.rand(A, len(Bee), generator=g)
    bee[:, Bee.TERMINATED] = (torch.rand(A, generator=g) < 0.2).float()
    task_mask = torch.rand(A, K, generator=g) < 0.5
    tasks = torch.rand(A, K, len(Fl), generator=g)
    tasks[..., Fl.HARVESTED] = (torch.rand(A, K, generator=g) < 0.3).float()
    tasks[..., Fl.IN_REACH] = (torch.rand(A, K, generator=g) < 0.5).float()
    tasks = tasks * task_mask[..., None]
    action_mask = torch.rand(A, N_FIXED + K, generator=g) < 0.6
    action_mask[:, N_FIXED:] &= task_mask
    action_mask[:, 0] = True
    return (bee, tasks, task_mask, action_mask,
            torch.zeros(A, N_GOALS, dtype=torch.float64),
            torch.zeros(A, N_FIXED + K, dtype=torch.float64), torch.rand(P, DIM, generator=g))


def _check_torch(acting: Acting, K: int) -> None:
    """The rewritten module is agent.greedy and p_adopt, bit for bit."""
    for seed, A in enumerate((1, 7, 64)):
        x = random_inputs(K, A, 5, seed)
        with torch.inference_mode():
            actions, goals, p = acting(*x)
            want_g, want_a = acting.agent.greedy(ObsTensors(*x[:4]))
            want_p = acting.retask.p_adopt(x[-1])
        if not (torch.equal(goals, want_g) and torch.equal(actions, want_a)
                and torch.equal(p, want_p)):
            raise ExportError("the export's acting module does not reproduce agent.greedy "
                              "(bee_agents/onnx_export.py must follow the networks' code)")


def _check_onnx(path: Path, acting: Acting, K: int) -> None:
    """ONNX Runtime's actions and goals are torch's on random inputs of several A, with the
    slot axis cut (as onnx_policy calls it), without pairs, and with every goal DO_NOTHING
    (the worker's If takes its other branch); p_adopt within 1e-5. Float32 sums in another
    order may split a near-tie of random scores the other way: one choice of the 172 may
    differ."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    bad = 0
    for seed, (A, k, P) in enumerate(((1, K, 0), (5, K, 3), (64, K, 16), (9, K // 2, 1),
                                      (3, 1, 0), (4, K, 0))):
        x = random_inputs(k, A, P, 100 + seed)
        if seed == 5:   # nothing but DO_NOTHING allowed: every goal is DO_NOTHING, no worker
            x[3][:, N_FIXED:] = x[3][:, 1:N_FIXED] = False
        with torch.inference_mode():
            want = [t.numpy() for t in acting(*x)]
        got = sess.run(list(OUTPUTS), {n: t.numpy() for n, t in zip(INPUTS, x, strict=True)})
        bad += sum(int((g != w).sum()) for g, w in zip(got[:2], want[:2], strict=True))
        if bad > 1 or not np.allclose(got[2], want[2], atol=1e-5, rtol=0):
            raise ExportError(f"ONNX Runtime does not reproduce torch on random inputs "
                              f"(A={A}, K={k}: {bad} choices differ)")


# ---------------------------------------------------------------------------- the file

def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def metadata(algo: str, cfg, meta: dict[str, Any], checkpoint: Path) -> dict[str, Any]:
    """The "bee_sim" record of the model's metadata_props."""
    act = cfg.pg.act if algo == "pg" else "mode"   # as LearnedPolicy: only PG samples
    return {"format": FORMAT, "version": VERSION, "algo": algo, "act": act,
            "world": cfg.world.to_dict(), "retask_net": to_tree(cfg.retask_net),
            "claims": {"score": "p_adopt on eligible pairs, 0 elsewhere; none without orphans",
                       "adopt_threshold": cfg.world.retask.adopt_threshold},
            "inputs": list(INPUTS), "outputs": list(OUTPUTS),
            "sampling": {"goal_stage": GOAL_STAGE, "worker_stage": WORKER_STAGE,
                         "key": "bee_agents.sampling.uniforms(seed, row, step, stage, n)"},
            "checkpoint": {"name": checkpoint.name, "sha256": _sha256(checkpoint),
                           "meta": json.loads(json.dumps(meta, default=str))}}


def _float16_initializers(model) -> int:
    """Store every float32 initializer that float16 holds exactly as float16, cast back to
    float32 by a Cast node (folded when the model is loaded). -> bytes saved."""
    from onnx import TensorProto, helper, numpy_helper

    casts, saved = [], 0
    for init in model.graph.initializer:
        if init.data_type != TensorProto.FLOAT:
            continue
        w = numpy_helper.to_array(init)
        if w.size < 64:
            continue
        with np.errstate(over="ignore"):
            h = w.astype(np.float16)
        if not np.array_equal(h.astype(np.float32), w):
            continue
        name = init.name
        init.CopyFrom(numpy_helper.from_array(h, f"{name}__f16"))
        casts.append(helper.make_node("Cast", [f"{name}__f16"], [name], to=TensorProto.FLOAT,
                                      name=f"{name}__cast"))
        saved += 2 * w.size
    nodes = [*casts, *model.graph.node]
    del model.graph.node[:]
    model.graph.node.extend(nodes)
    return saved


_SIZE_OPS = {"Unsqueeze", "Squeeze", "Concat", "Div", "Mul", "Add", "Sub", "Gather", "Slice"}


def _static_dims(model) -> int:
    """Put the sizes the graph reads from a shape (`Gather` or `Slice` of a `Shape`) as
    constants where shape inference knows them: the attention's token count, width and
    scale, read from tensors whose first axis (the pairs P, the bees A) is free. ONNX Runtime
    folds what then depends on constants only, when it loads the model; it does not fold a
    shape's known entries itself, so the retasking net's branch (its P is free even in an
    agent's fixed-size session) ran that arithmetic on every call. Repeated until nothing
    more is known (a reshape to constant sizes makes its output's shape known), then the
    nodes nothing uses are dropped. Integers only: a size cast to a float (the attention's
    scale) stays computed, since as a constant ONNX Runtime would fuse it into the product
    and p_adopt would move in its last bits. -> nodes replaced."""
    from onnx import helper, numpy_helper, shape_inference
    from onnx.reference import ReferenceEvaluator

    g = model.graph
    replaced = 0
    while True:
        known = {vi.name: [d.dim_value if d.HasField("dim_value") else None
                           for d in vi.type.tensor_type.shape.dim]
                 for vi in (*shape_inference.infer_shapes(model, data_prop=True).graph.value_info,
                            *g.input)}
        consts = {i.name: numpy_helper.to_array(i) for i in g.initializer}
        for n in g.node:
            if n.op_type == "Constant" and n.attribute[0].name == "value":
                consts[n.output[0]] = numpy_helper.to_array(n.attribute[0].t)
        shapes = {n.output[0]: known.get(n.input[0]) for n in g.node
                  if n.op_type == "Shape" and not n.attribute}
        to_float = {x for n in g.node if n.op_type == "Cast" for x in n.input}
        before = replaced
        for i, n in enumerate(g.node):
            dims = shapes.get(n.input[0]) if n.input else None
            if (dims is None or not all(x in consts for x in n.input[1:])
                    or n.output[0] in to_float):   # a size made a float stays computed
                continue
            if n.op_type == "Gather":
                picked = np.asarray(dims, dtype=object)[consts[n.input[1]]]
            elif n.op_type == "Slice":
                starts, ends, *rest = (consts[x].tolist() for x in n.input[1:])
                step = rest[1][0] if len(rest) > 1 else 1
                picked = np.asarray(dims[starts[0]:ends[0]:step], dtype=object)
            else:
                continue
            if any(x is None for x in np.ravel(picked)):
                continue
            value = numpy_helper.from_array(np.asarray(picked, dtype=np.int64),
                                            f"{n.output[0]}_v")
            g.node[i].CopyFrom(helper.make_node("Constant", [], [n.output[0]], value=value,
                                                name=f"{n.name or n.output[0]}__static"))
            consts[n.output[0]] = numpy_helper.to_array(value)
            replaced += 1
        for i, n in enumerate(g.node):   # integer arithmetic on sizes now known (d // h)
            if not (n.op_type in _SIZE_OPS and n.input and all(x in consts for x in n.input)
                    and consts[n.input[0]].dtype == np.int64):
                continue
            out = ReferenceEvaluator(n).run(None, {x: consts[x] for x in n.input})[0]
            if out.dtype == np.int64:   # sizes only: float constants stay ONNX Runtime's
                value = numpy_helper.from_array(out, f"{n.output[0]}_v")
                g.node[i].CopyFrom(helper.make_node("Constant", [], [n.output[0]],
                                                    value=value,
                                                    name=f"{n.name or n.output[0]}__static"))
                consts[n.output[0]] = out
                replaced += 1
        if replaced == before:
            break
    while True:   # drop what nothing uses any more (the shapes read, their indices)
        used = {x for n in g.node for x in n.input} | {o.name for o in g.output}
        kept = [n for n in g.node if any(o in used for o in n.output)]
        if len(kept) == len(g.node):
            return replaced
        del g.node[:]
        g.node.extend(kept)


def _only_when_needed(model) -> None:
    """Wrap the worker and the retasking net in If nodes, so that a call computes them only
    where their answer is needed. Most of a bee's decisions are the coordinator's DO_NOTHING
    (about nine in ten in a default episode), and then the worker's argmax, under that goal's
    mask, is DO_NOTHING whatever its scores: the worker runs when some bee's goal is another
    one, else every action is DO_NOTHING. The retasking net runs when there are pairs. The
    outputs are the same numbers either way (_check_onnx tries both branches)."""
    from onnx import TensorProto, helper

    g = model.graph
    producer = {out: n for n in g.node for out in n.output}
    constant = {i.name for i in g.initializer}
    for n in g.node:   # in graph order: nodes of constants only stay (folded at load)
        if all(not i or i in constant for i in n.input):
            constant.update(n.output)

    def needs(name: str) -> set[int]:
        seen: set[int] = set()
        stack = [name]
        while stack:
            n = producer.get(stack.pop())
            if n is not None and id(n) not in seen and n.output[0] not in constant:
                seen.add(id(n))
                stack.extend(n.input)
        return seen

    goals, actions, pairs = needs("goals"), needs("actions"), needs("p_adopt")
    parts = {"actions": actions - goals - pairs, "p_adopt": pairs - goals - actions}
    users: dict[str, set[int]] = {}
    for n in g.node:
        for i in n.input:
            users.setdefault(i, set()).add(id(n))
    for ids in parts.values():   # the constants only a branch uses go into it (an outer
        for n in reversed(g.node):  # value is an implicit input, passed on every call)
            used_by = set().union(*(users.get(o, set()) for o in n.output))
            if n.output[0] in constant and used_by and used_by <= ids:
                ids.add(id(n))
    inits = {key: [i for i in g.initializer if users.get(i.name, {0}) <= ids]
             for key, ids in parts.items()}
    moved = parts["actions"] | parts["p_adopt"]
    moved_inits = {i.name for branch_inits in inits.values() for i in branch_inits}
    branch = {key: [n for n in g.node if id(n) in ids] for key, ids in parts.items()}
    kept = [n for n in g.node if id(n) not in moved]
    kept_inits = [i for i in g.initializer if i.name not in moved_inits]
    for key, nodes in branch.items():   # the branch's own name for what it computes
        for n in nodes:
            n.output[:] = [f"{key}__computed" if o == key else o for o in n.output]

    def graph(name: str, nodes: list, out: str, elem: int, key: str = ""):
        return helper.make_graph(nodes, name, [], [helper.make_tensor_value_info(out, elem,
                                                                                 None)],
                                 initializer=inits.get(key, []))

    int64, f32 = TensorProto.INT64, TensorProto.FLOAT
    nothing = helper.make_tensor("goal_nothing", int64, [], [GOAL_NOTHING])
    zero = helper.make_tensor("do_nothing", int64, [1], [DO_NOTHING])
    kept += [
        helper.make_node("Constant", [], ["goal_nothing"], value=nothing),
        helper.make_node("Equal", ["goals", "goal_nothing"], ["idle"]),
        helper.make_node("Not", ["idle"], ["busy"]),
        helper.make_node("Cast", ["busy"], ["busy_i"], to=int64),
        helper.make_node("ReduceMax", ["busy_i"], ["any_busy_i"], keepdims=0),
        helper.make_node("Cast", ["any_busy_i"], ["any_busy"], to=TensorProto.BOOL),
        helper.make_node("If", ["any_busy"], ["actions"], name="worker_if_a_goal_needs_it",
                         then_branch=graph("worker", branch["actions"], "actions__computed",
                                           int64, "actions"),
                         else_branch=graph("all_do_nothing", [
                             helper.make_node("Shape", ["goals"], ["a_shape"]),
                             helper.make_node("ConstantOfShape", ["a_shape"],
                                              ["actions__none"], value=zero)],
                             "actions__none", int64)),
        helper.make_node("Size", ["pairs"], ["n_pairs"]),
        helper.make_node("Constant", [], ["no_pairs"],
                         value=helper.make_tensor("no_pairs_v", int64, [], [0])),
        helper.make_node("Greater", ["n_pairs", "no_pairs"], ["has_pairs"]),
        helper.make_node("If", ["has_pairs"], ["p_adopt"], name="retask_if_pairs",
                         then_branch=graph("retask", branch["p_adopt"], "p_adopt__computed",
                                           f32, "p_adopt"),
                         else_branch=graph("no_pairs", [helper.make_node(
                             "Constant", [], ["p_adopt__none"],
                             value=helper.make_tensor("empty", f32, [0], []))],
                             "p_adopt__none", f32))]
    del g.node[:]
    g.node.extend(kept)
    del g.initializer[:]
    g.initializer.extend(kept_inits)


def export(checkpoint: str | os.PathLike, out: str | os.PathLike, algo: str | None = None,
           verify: bool = True) -> Path:
    """Write the ONNX acting graph of `checkpoint` to `out` (see the module's docstring).
    Raises CheckpointError for a bad checkpoint, ExportError where the export fails its
    checks. -> the path written."""
    import onnx

    checkpoint, out = Path(checkpoint), Path(out)
    got, cfg, agent, retask, meta = load_checkpoint(checkpoint, algo)
    K = cfg.world.env.max_tasks
    acting = Acting(got, agent, retask).eval()
    if verify:
        _check_torch(acting, K)
    x = random_inputs(K, 3, 2, 0)
    dims = {"bee": {0: "A"}, "tasks": {0: "A", 1: "K"}, "task_mask": {0: "A", 1: "K"},
            "action_mask": {0: "A", 1: "n_actions"}, "goal_noise": {0: "A"},
            "action_noise": {0: "A", 1: "n_actions"}, "pairs": {0: "P"},
            "actions": {0: "A"}, "goals": {0: "A"}, "p_adopt": {0: "P"}}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    try:
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore")
            try:
                torch.onnx.export(acting, x, str(tmp), dynamo=False, input_names=list(INPUTS),
                                  output_names=list(OUTPUTS), dynamic_axes=dims,
                                  opset_version=OPSET, do_constant_folding=True)
            except Exception as exc:   # the exporter's errors, as one line
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise ExportError(f"checkpoint {checkpoint}: torch.onnx.export failed "
                                  f"({first[:200]})") from exc
        model = onnx.load(str(tmp))
        _static_dims(model)
        _float16_initializers(model)
        _only_when_needed(model)
        model.producer_name, model.doc_string = "bee_agents.onnx_export", (
            f"bee_sim {got} policy from {checkpoint.name}: see bee_agents/onnx_export.py")
        entry = model.metadata_props.add()
        entry.key, entry.value = META_KEY, json.dumps(metadata(got, cfg, meta, checkpoint))
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))
        if verify:
            _check_onnx(tmp, acting, K)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bee_agents.onnx_export",
                                 description="Export a trained policy (checkpoint) to ONNX, "
                                             "for bee_agents.onnx_policy.")
    ap.add_argument("checkpoint", help="the checkpoint (.pt) of a learned policy")
    ap.add_argument("out", help="the ONNX file to write (e.g. checkpoints/ddqn.onnx)")
    ap.add_argument("--algo", choices=ALGOS, default=None,
                    help="require the checkpoint to hold this algorithm")
    args = ap.parse_args(argv)
    try:
        path = export(args.checkpoint, args.out, args.algo)
    except (ValueError, OSError) as exc:   # CheckpointError, ExportError, ConfigError, I/O
        print(f"onnx_export: error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
