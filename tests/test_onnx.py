"""The ONNX policies (bee_agents.onnx_export, bee_agents.onnx_policy) act as the torch ones.

The committed checkpoints are exported to a temporary folder; on the observations of whole
episodes of the default world (failures make orphans, so claims are scored), the ONNX policy
chooses every bee's action as LearnedPolicy does (DDQN, PG by its modes, PG sampling with the
counter-based noise), batched and one bee at a time, with the same claim scores (1e-6) and the
same claims above the adopt threshold. Acting with an exported file imports no torch.

Tests marked `torch` export (or import bee_agents' torch modules); the others need only
onnxruntime (and onnx, to write a foreign model).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

from conftest import one_bee

from bee_agents.config import default_checkpoint
from bee_agents.onnx_policy import (
    OnnxPolicyError,
    default_onnx,
    make_ddqn_onnx,
    make_onnx,
    make_pg_onnx,
    read_record,
)
from bee_sim.config import load_config
from bee_sim.core import BEE_FEATURES, GROOM_OFFLOAD, World, generate

SEEDS = (101, 102, 103)   # three held-out-style scenarios, played together (B = 3)
EVERY = 8                 # one-bee slices are checked on every EVERY-th step


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The committed checkpoints, exported: {"ddqn": path, "pg": path}."""
    pytest.importorskip("torch")
    from bee_agents.onnx_export import export

    out = tmp_path_factory.mktemp("onnx")
    return {algo: export(default_checkpoint(algo), out / f"{algo}.onnx") for algo in ("ddqn", "pg")}


@pytest.fixture(scope="module")
def one_thread():
    torch = pytest.importorskip("torch")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _torch_policy(algo: str, act: str, cfg, seed: int):
    """LearnedPolicy of the committed checkpoint, acting by `act` (PG: mode or sample)."""
    from bee_agents.acting import LearnedPolicy
    from bee_agents.policy import load_checkpoint

    got, trained, agent, retask, _ = load_checkpoint(default_checkpoint(algo), algo)
    lc = dataclasses.replace(trained, world=cfg, pg=dataclasses.replace(trained.pg, act=act))
    policy = LearnedPolicy(lc, got, agent, retask, traced=True)
    policy.reset(seed)
    assert policy.sampled == (act == "sample")
    return policy



def _same(got, want, threshold: float, where: str) -> None:
    (a, c), (a_ref, c_ref) = got, want
    assert a.dtype == np.int64 and a.shape == a_ref.shape, where
    np.testing.assert_array_equal(a, a_ref, err_msg=f"{where}: actions")
    assert (c is None) == (c_ref is None), where
    if c is not None:
        assert c.shape == c_ref.shape and c.dtype == c_ref.dtype, where
        np.testing.assert_allclose(c, c_ref, rtol=0, atol=1e-6, err_msg=f"{where}: claims")
        np.testing.assert_array_equal(c > threshold, c_ref > threshold,
                                      err_msg=f"{where}: claims above the threshold")


@pytest.mark.torch
@pytest.mark.parametrize(("algo", "act"), [("ddqn", "mode"), ("pg", "mode"), ("pg", "sample")])
def test_onnx_acts_as_torch_on_recorded_episodes(cfg, exported, one_thread, algo, act):
    """Whole episodes played by the torch policy: at every step the ONNX policy's actions
    and claims on the same observation, batched (3 x 10 bees) and one bee at a time."""
    seed = 7
    ref = _torch_policy(algo, act, cfg, seed)
    onnx = make_onnx(cfg, seed, exported[algo], algo=algo, act=act)
    th = cfg.retask.adopt_threshold
    world = World(cfg, [generate(cfg, s) for s in SEEDS])
    scored = adopted = slices = 0
    while world.t < world.horizon:
        obs, t = world.obs, world.t
        want = ref.act(obs)
        _same(onnx.act(obs), want, th, f"{algo}/{act} t={t}")
        claims = want[1]
        if claims is not None:
            scored += int((claims > 0).sum())
            adopted += int((claims > th).sum())
        if t % EVERY == 0 or (claims is not None and t % 2 == 0):
            for b in range(world.B):
                for i in range(world.N):
                    one = one_bee(obs, b, i)
                    _same(onnx.act(one), ref.act(one), th, f"{algo}/{act} t={t} bee {b},{i}")
                    slices += 1
        world.step(*want)
    # the episodes exercised the claims: eligible pairs were scored, some above the threshold
    assert scored > 50 and adopted > 0, (scored, adopted)
    assert slices > 1000


@pytest.mark.torch
def test_acting_with_onnx_imports_no_torch(exported):
    code = ("import sys; import bee_agents, bee_agents.onnx_policy as op; "
            "from bee_sim.config import load_config; "
            "from bee_sim.core.world import Observation; import numpy as np; "
            "cfg = load_config(); K, O = cfg.env.max_tasks, cfg.env.max_orphans; "
            "z = lambda *s, t=np.float32: np.zeros(s, t); "
            "obs = Observation(bee=z(1, 1, 7), tasks=z(1, 1, K, 9), "
            "task_mask=z(1, 1, K, t=np.int8), "
            "orphans=z(1, 1, O, 9), orphan_mask=np.ones((1, 1, O), np.int8), "
            "action_mask=np.ones((1, 1, 3 + K), np.int8), task_ids=z(1, 1, K, t=np.int64), "
            "orphan_ids=z(1, O, t=np.int64)); "
            f"p = op.make_onnx(cfg, 0, {str(exported['pg'])!r}); a, c = p.act(obs); "
            "assert a.shape == (1, 1) and c.shape == (1, 1, O); "
            "print(','.join(m for m in ('torch', 'numba') if m in sys.modules) or 'none')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "none"


@pytest.mark.torch
def test_the_file_records_what_the_policy_needs(cfg, exported):
    import onnxruntime as ort

    from bee_agents.policy import load_checkpoint

    for algo, path in exported.items():
        _, trained, *_ = load_checkpoint(default_checkpoint(algo), algo)
        rec = read_record(ort.InferenceSession(str(path)), path)
        assert rec["algo"] == algo and rec["version"] == 1
        assert rec["act"] == (trained.pg.act if algo == "pg" else "mode")
        assert rec["world"] == json.loads(json.dumps(trained.world.to_dict()))
        assert rec["retask_net"]["path_scale"] == trained.retask_net.path_scale
        assert rec["claims"]["adopt_threshold"] == trained.world.retask.adopt_threshold
        policy = make_onnx(cfg, 0, path)
        assert policy.name == f"{algo}-onnx" and policy.sampled == (rec["act"] == "sample")
        assert path.stat().st_size < 2 * default_checkpoint(algo).stat().st_size


@pytest.mark.torch
def test_a_file_for_another_algo_or_world_is_a_clear_error(cfg, tiny_cfg, exported):
    with pytest.raises(OnnxPolicyError, match="holds a pg policy, not ddqn"):
        make_ddqn_onnx(cfg, 0, exported["pg"])
    with pytest.raises(OnnxPolicyError,
                       match=r"trained with env\.grid=12, this run has env\.grid=6"):
        make_pg_onnx(tiny_cfg, 0, exported["pg"])


@pytest.mark.torch
def test_export_cli(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "bee_agents.onnx_export", *a],
                                    capture_output=True, text=True, timeout=300, check=False)
    out = run(str(tmp_path / "nope.pt"), str(tmp_path / "x.onnx"))
    assert out.returncode == 1 and len(out.stderr.strip().splitlines()) == 1
    assert "nope.pt: not found" in out.stderr
    out = run(str(default_checkpoint("pg")), str(tmp_path / "pg.onnx"), "--algo", "ddqn")
    assert out.returncode == 1 and "holds a pg policy, not ddqn" in out.stderr
    assert not (tmp_path / "pg.onnx").exists()


# ---------------------------------------------------------------------------- no torch

def test_a_missing_onnx_file_is_a_clear_error(cfg, tmp_path):
    missing = tmp_path / "ddqn.onnx"
    with pytest.raises(OnnxPolicyError, match=r"ddqn\.onnx: not found \(export one with "
                                              r"`python -m bee_agents.onnx_export"):
        make_ddqn_onnx(cfg, 0, missing)
    with pytest.raises(OnnxPolicyError, match=r"name the \.onnx file"):
        make_onnx(cfg, 0)
    assert default_onnx("pg").name == "pg.onnx"


def test_a_foreign_file_is_a_clear_error(cfg, tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(OnnxPolicyError, match=r"junk\.onnx: unreadable"):
        make_pg_onnx(cfg, 0, junk)
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    foreign = tmp_path / "foreign.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)],
                                ir_version=8), str(foreign))
    with pytest.raises(OnnxPolicyError, match=r"foreign\.onnx: not a bee_agents export"):
        make_pg_onnx(cfg, 0, foreign)


def test_entry_points_once_installed(cfg, tmp_path):
    """ddqn-onnx and pg-onnx are bee_sim.policies entry points (setup.py); an install made
    before they were added does not list them."""
    from bee_sim.policies import make_policy, policy_names

    if "pg-onnx" not in policy_names():
        pytest.skip("reinstall (colcon build or pip install -e .) to register ddqn-onnx, pg-onnx")
    with pytest.raises(OnnxPolicyError, match="not found"):
        make_policy("pg-onnx", cfg, checkpoint=str(tmp_path / "none.onnx"))


def _fresh_hdrl(tmp_path, name: str, option: str, seed: int, goal_bias=None):
    """A fresh tiny hdrl network with `option`, its checkpoint exported: (learner config,
    torch policy, ONNX policy)."""
    import torch

    from bee_agents.acting import LearnedPolicy
    from bee_agents.algos import build_agent
    from bee_agents.checkpoint import save_checkpoint
    from bee_agents.config import load_learner_config
    from bee_agents.onnx_export import export
    from bee_retask.net import build as build_retask

    lc = load_learner_config("tiny", [option, "hdrl.embed_dim=16", "hdrl.heads=2",
                                      "training.save_dtype=float32"])
    torch.manual_seed(seed)
    agent, retask = build_agent("hdrl", lc).eval(), build_retask(lc.retask_net).eval()
    if goal_bias is not None:
        with torch.no_grad():
            agent.goal_head[-1].bias.copy_(torch.tensor(goal_bias))
    path = save_checkpoint(tmp_path / f"{name}.pt", "hdrl", lc, agent, retask, {})
    onnx = make_onnx(lc.world, 0, export(path, tmp_path / f"{name}.onnx"), algo="hdrl")
    return lc, LearnedPolicy(lc, "hdrl", agent, retask), onnx


@pytest.mark.torch
def test_a_policy_that_reads_the_steps_remaining_exports_them(tmp_path, one_thread):
    """`steps_left: true` adds an embedding of STEPS_LEFT to the graph: exported, the policy
    chooses torch's actions at every step of episodes at two horizons. Without the term in
    the graph, its z would be that of another state."""
    lc, ref, onnx = _fresh_hdrl(tmp_path, "left", "hdrl.steps_left=true", 6)
    assert onnx.bee_width == len(BEE_FEATURES)
    for T in (lc.world.env.horizon, 2 * lc.world.env.horizon):
        w = lc.world.replace(**{"env.horizon": T})
        world = World(w, [generate(w, s) for s in SEEDS])
        while world.t < world.horizon:
            want = ref.act(world.obs)
            _same(onnx.act(world.obs), want, w.retask.adopt_threshold, f"T={T} t={world.t}")
            world.step(*want)


@pytest.mark.torch
def test_a_policy_with_bee_freqs_exports_them(tmp_path, one_thread):
    """`bee_freqs` widens MLP_bee's input with sinusoids of the load and energy: exported,
    the policy chooses torch's actions at every step of an episode."""
    lc, ref, onnx = _fresh_hdrl(tmp_path, "freqs", "hdrl.bee_freqs=8", 7)
    world = World(lc.world, [generate(lc.world, s) for s in SEEDS])
    while world.t < world.horizon:
        want = ref.act(world.obs)
        _same(onnx.act(world.obs), want, lc.world.retask.adopt_threshold, f"t={world.t}")
        world.step(*want)


def test_an_onnx_file_from_before_steps_left_acts_on_todays_observation(cfg):
    """The shipped pg.onnx, exported before STEPS_LEFT was observed (and before the If
    nodes), takes 6 bee features; today's observation has 7."""
    policy = make_onnx(cfg, 0, "checkpoints/pg.onnx", algo="pg")
    assert policy.bee_width == 6 < len(BEE_FEATURES)
    world = World(cfg, [generate(cfg, 3)])
    actions, _ = policy.act(world.obs)
    assert actions.shape == (1, cfg.env.bees)


@pytest.mark.torch
def test_a_split_groom_policy_exports_with_its_own_valid_sets(tmp_path, one_thread):
    """`groom_sets: split` changes the masks inside the graph: a fresh hdrl network with it,
    made to groom often, exported, chooses torch's actions at every step (with eq. 14's
    shared sets in the graph its worker could offload where torch's must recharge)."""
    lc, ref, onnx = _fresh_hdrl(tmp_path, "split", "hdrl.groom_sets=split", 5,
                                goal_bias=[0.0, 4.0, 4.0, 0.0])   # groom often
    world = World(lc.world, [generate(lc.world, s) for s in SEEDS])
    offloads = 0
    while world.t < world.horizon:
        want = ref.act(world.obs)
        _same(onnx.act(world.obs), want, lc.world.retask.adopt_threshold, f"t={world.t}")
        offloads += int((want[0] == GROOM_OFFLOAD).sum())
        world.step(*want)
    assert offloads > 0


@pytest.mark.torch
@pytest.mark.parametrize("split", [False, True])
@pytest.mark.parametrize("resource_aware", [False, True])
def test_the_graphs_goal_mask_is_the_hierarchys(split, resource_aware):
    """The export's goal mask (counts by matrix products, for fewer ONNX nodes) is
    hierarchy.goal_mask on random masks, with loads, energies and failures at their edges."""
    import torch

    from bee_agents.encoders import ObsTensors
    from bee_agents.hierarchy import goal_mask
    from bee_agents.onnx_export import _Valid, random_inputs
    from bee_sim.core.features import BeeFeature as Bee

    for seed, (A, K) in enumerate(((1, 24), (64, 5), (200, 1))):
        bee, tasks, task_mask, action_mask = random_inputs(K, A, 0, seed)[:4]
        g = torch.Generator().manual_seed(seed)
        action_mask[:, 0] = torch.rand(A, generator=g) < 0.9   # now and then not even that
        bee[:, Bee.LOAD] = torch.where(torch.rand(A, generator=g) < 0.3, 0.0, bee[:, Bee.LOAD])
        bee[:, Bee.ENERGY] = torch.where(torch.rand(A, generator=g) < 0.3, 1.0,
                                         bee[:, Bee.ENERGY])
        o = ObsTensors(bee, tasks, task_mask, action_mask)
        want = goal_mask(o, resource_aware, split)
        got = _Valid(split).goal_mask(o, resource_aware)
        assert torch.equal(got, want), f"A={A}, K={K}: {(got != want).sum().item()} goals differ"


def test_the_start_up_rehearsal_scores_a_pair(cfg):
    """An ONNX policy acts once at start on a made-up observation with a claimable orphan, so
    that its first decision with orphans (the retask features' first real call) is not a
    failure's step: the observation must hold an eligible pair, which the net scores."""
    from bee_agents.onnx_policy import _rehearsal
    from bee_retask.features import eligible_features

    policy = make_onnx(cfg, algo="hdrl")
    obs = _rehearsal(cfg)
    eligible, feats = eligible_features(obs, cfg, policy.rc)
    assert feats.shape[0] == 1 and eligible.sum() == 1, "the rehearsal claims nothing"
    actions, claims = policy.act(obs)
    assert actions.shape == (1, 1) and claims is not None and 0 < claims[eligible][0] < 1
