"""The hierarchical learners: their config, exact masking, the Double-DQN target, learning on a
toy world, checkpoints (save -> load gives identical actions; the shipped files of the first
layout load; bad files are one-line errors)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import one_bee

from bee_agents import ddqn, pg
from bee_agents.acting import LearnedPolicy
from bee_agents.algos import REGISTRY, build_agent
from bee_agents.checkpoint import VERSION, CheckpointError, save_checkpoint
from bee_agents.config import (
    ALGOS,
    ConfigError,
    LearnerConfig,
    default_checkpoint,
    from_record,
    load_learner_config,
)
from bee_agents.encoders import obs_tensors
from bee_agents.hierarchy import (
    GOAL_NOTHING,
    GOAL_OFFLOAD,
    GOAL_RECHARGE,
    HARVEST_ASSIGNED,
    goal_mask,
    valid_sets,
    worker_mask,
)
from bee_agents.loop import evaluate
from bee_agents.policy import load_checkpoint
from bee_agents.train import run_training
from bee_retask.net import build as build_retask
from bee_sim.config import load_config, world_tree
from bee_sim.core import GROOM_OFFLOAD, GROOM_RECHARGE
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy
from bee_sim.vector_env import VectorBeeEnv

SMALL = ["ddqn.embed_dim=16", "ddqn.heads=2", "pg.embed_dim=16", "pg.heads=2",
         "retask_net.embed_dim=8", "retask_net.heads=2"]
LEARNER_SECTIONS = ("ddqn", "pg", "training", "retask_net")   # those of the first layout


@pytest.fixture(scope="module")
def cfg():
    return load_learner_config("tiny", SMALL)


# ---------------------------------------------------------------------------- config

def test_overrides_go_to_the_world_or_the_learners_by_their_first_key():
    c = load_learner_config("tiny", ["env.horizon=30", "pg.embed_dim=16", "pg.heads=2",
                                     "training.horizons=[40]"])
    assert isinstance(c, LearnerConfig)
    assert c.world == load_config("tiny", ["env.horizon=30"])
    assert (c.pg.embed_dim, c.pg.heads, c.training.horizons) == (16, 2, (40,))
    assert c.ddqn.embed_dim == 256 and c.agent("pg") is c.pg
    assert c.replace(**{"env.grid": 8, "ddqn.batch": 7}).world.env.grid == 8
    # the tiny learners' preset trains at the tiny world's horizon
    assert load_learner_config("tiny", learners="learners_tiny").training.horizons == (40,)


@pytest.mark.parametrize("override,message", [
    ("nosuch.key=1", "--set: nosuch: unknown section"),
    ("pg.nosuch=1", "--set: pg.nosuch: unknown key"),
    ("pg.heads=5", "--set: pg.heads: must divide pg.embed_dim=64"),
    ("ddqn.heads=3", "--set: ddqn.heads: must divide ddqn.embed_dim=256"),
    ("retask_net.heads=3", "--set: retask_net.heads: must divide retask_net.embed_dim=32"),
    ("ddqn.epsilon_end=1.0", "--set: ddqn.epsilon_end: expected <= ddqn.epsilon_start"),
    ("training.keep=worst", "--set: training.keep: expected one of best, last"),
    ("env.grid=2", "--set: env.grid: expected a value >= 3"),
])
def test_learner_config_mistakes_are_one_line_errors(override, message):
    extra = ["ddqn.epsilon_start=0.5"] if override.startswith("ddqn.epsilon") else []
    with pytest.raises(ConfigError) as err:
        load_learner_config("tiny", [*extra, override])
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_a_learners_file_error_names_the_file(tmp_path):
    bad = tmp_path / "learners_bad.yaml"
    bad.write_text(f"extends: {load_learner_config().source}\npg:\n  gamma: 2\n")
    with pytest.raises(ConfigError, match=f"^{bad.resolve()}: pg.gamma: expected a value <= 1"):
        load_learner_config(learners=bad)
    world_only = tmp_path / "learners_world.yaml"
    world_only.write_text("env:\n  grid: 8\n")
    with pytest.raises(ConfigError, match="env: unknown section"):
        load_learner_config(learners=world_only)


def test_the_config_record_round_trips_and_reads_the_first_layout(cfg):
    assert from_record(cfg.to_dict()) == cfg
    first = {k: v for k, v in cfg.learners_tree().items() if k in LEARNER_SECTIONS}
    old = {**cfg.world.to_dict(), **first,                      # the one tree of version 1
           "evaluation": {"horizons": [100], "scenarios": 1, "runs": 1, "seed": 0}}
    del old["pg"]["act"]                                         # before pg.act existed
    assert from_record(old) == cfg.replace(**{"pg.act": load_learner_config().pg.act})


def test_every_learned_algorithm_has_its_section_and_its_network():
    assert tuple(REGISTRY) == ALGOS == ("ddqn", "pg", "hdrl")


def _wild(agent, seed):
    """Large random weights: whatever the values, the masks must hold."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in agent.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 3)
    return agent


def _explore(agent, algo: str, o, eps: float, rng, gen):
    """(goals, actions) as training explores: DDQN epsilon-greedy, PG sampled."""
    with torch.no_grad():
        if algo == "ddqn":
            return ddqn.act_epsilon(agent, o, eps, rng)
        e, gl, _ = agent.heads(o)
        goals = pg.sample_masked(gl, gen)
        return goals, pg.sample_masked(agent.worker_logits(e, o, goals), gen)


@pytest.mark.parametrize("algo", ["ddqn", "pg"])
def test_masks_are_never_violated(cfg, algo):
    agent = _wild(build_agent(algo, cfg), 1)
    env = VectorBeeEnv(cfg.world)
    obs = env.reset([3, 4, 5])
    rng, gen = np.random.default_rng(0), torch.Generator().manual_seed(0)
    done = False
    while not done:
        o = obs_tensors(obs)
        goals, actions = _explore(agent, algo, o, 0.3, rng, gen)
        with torch.no_grad():
            g2, a2 = agent.greedy(o)
        for g, a in ((goals, actions), (g2, a2)):
            gm = goal_mask(o, agent.resource_mask)
            assert gm[torch.arange(len(g)), g].all()
            assert worker_mask(o, g)[torch.arange(len(a)), a].all()
            assert o.action_mask[torch.arange(len(a)), a].all()
        obs, _, _, done, info = env.step(actions.numpy().reshape(3, -1))
        assert not info["invalid"].any()


def test_harvest_goal_is_masked_when_nothing_is_in_reach(cfg):
    env = VectorBeeEnv(cfg.world)
    o = obs_tensors(env.reset([0]))
    o.action_mask[:, 3:] = False
    gm = goal_mask(o, resource_aware=False)
    assert not gm[:, HARVEST_ASSIGNED].any() and gm[:, GOAL_NOTHING].all()
    v = valid_sets(o.action_mask.shape[1])
    assert v[HARVEST_ASSIGNED, :3].sum() == 0 and v[GOAL_NOTHING].sum() == 1


def test_split_groom_sets_give_each_groom_goal_the_one_action_it_names(cfg):
    """`groom_sets: split`: GROOM_OFFLOAD -> {offload}, GROOM_RECHARGE -> {recharge}; eq. 14
    as written (shared) lets either goal do either. A bee that may recharge but not offload
    has no GROOM_OFFLOAD goal under split."""
    shared, split = valid_sets(5), valid_sets(5, split=True)
    assert shared[GOAL_OFFLOAD, :3].tolist() == shared[GOAL_RECHARGE, :3].tolist() == [
        False, True, True]
    assert split[GOAL_OFFLOAD, :3].tolist() == [False, True, False]
    assert split[GOAL_RECHARGE, :3].tolist() == [False, False, True]
    assert torch.equal(shared[[HARVEST_ASSIGNED, GOAL_NOTHING]],
                       split[[HARVEST_ASSIGNED, GOAL_NOTHING]])
    o = obs_tensors(VectorBeeEnv(cfg.world).reset([0]))
    o.action_mask[:, GROOM_OFFLOAD] = False
    o.action_mask[:, GROOM_RECHARGE] = True
    assert goal_mask(o, False)[:, GOAL_OFFLOAD].all()
    gm = goal_mask(o, False, split=True)
    assert not gm[:, GOAL_OFFLOAD].any() and gm[:, GOAL_RECHARGE].all()


@pytest.mark.parametrize("algo", ["ddqn", "pg"])
def test_under_split_groom_sets_each_groom_goal_takes_its_action(cfg, algo):
    """Wild weights, sampled (PG) or epsilon-greedy (DDQN) goals: whenever a bee's goal is
    GROOM_RECHARGE it recharges, and whenever it is GROOM_OFFLOAD it offloads."""
    c = cfg.replace(**{f"{algo}.groom_sets": "split"})
    agent = _wild(build_agent(algo, c), 2)
    env = VectorBeeEnv(c.world)
    obs = env.reset([3, 4, 5])
    rng, gen = np.random.default_rng(0), torch.Generator().manual_seed(0)
    seen, done = set(), False
    while not done:
        o = obs_tensors(obs)
        goals, actions = _explore(agent, algo, o, 0.5, rng, gen)
        for g, a in ((GOAL_OFFLOAD, GROOM_OFFLOAD), (GOAL_RECHARGE, GROOM_RECHARGE)):
            assert (actions[goals == g] == a).all()
            seen |= {g} if (goals == g).any() else set()
        obs, _, _, done, info = env.step(actions.numpy().reshape(3, -1))
        assert not info["invalid"].any()
    assert seen == {GOAL_OFFLOAD, GOAL_RECHARGE}


def test_double_dqn_target_uses_online_argmax_and_target_value():
    q_online = torch.tensor([[1.0, 5.0, 2.0], [3.0, 0.0, 9.0]])
    q_target = torch.tensor([[7.0, -1.0, 4.0], [2.0, 8.0, 6.0]])
    mask = torch.tensor([[True, True, True], [True, True, False]])
    r, d = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 1.0])
    y, best = ddqn.double_q_target(q_online, q_target, mask, r, d, 0.5)
    assert best.tolist() == [1, 0]            # online argmax (masked), not the target's (0, 1)
    assert y.tolist() == [1.0 + 0.5 * -1.0, 2.0]  # target's value there; done stops bootstrap


def test_td_targets_wire_online_and_target_networks(cfg):
    torch.manual_seed(0)
    online, target = build_agent("ddqn", cfg), build_agent("ddqn", cfg)
    o = obs_tensors(VectorBeeEnv(cfg.world).reset([2]))
    r, d = torch.ones(o.bee.shape[0]), torch.zeros(o.bee.shape[0])
    y_goal, y_work = ddqn.td_targets(online, target, o, r, d, 0.9)
    with torch.no_grad():
        e_on, e_tg = online.encoder(o), target.encoder(o)
        gm = goal_mask(o, online.resource_mask)
        g = online.goal_q(e_on, o).masked_fill(~gm, -1e9).argmax(-1)
        want = r + 0.9 * target.goal_q(e_tg, o).gather(1, g[:, None])[:, 0]
        wm = worker_mask(o, g)
        a = online.worker(e_on, o, g).masked_fill(~wm, -1e9).argmax(-1)
        want_w = r + 0.9 * target.worker(e_tg, o, g).gather(1, a[:, None])[:, 0]
    torch.testing.assert_close(y_goal, want)
    torch.testing.assert_close(y_work, want_w)


def test_tiny_pg_training_beats_random(tmp_path):
    """A clearly learnable toy: no failures, few flowers, short horizon. A few seconds of
    REINFORCE must beat the uniform random policy on held-out scenarios."""
    cfg = load_learner_config("tiny", [
        *SMALL, "failures.fraction=0", "env.horizon=24", "training.horizons=[24]",
        "training.episodes=48", "training.envs=8", "training.eval_every=16",
        "training.eval_scenarios=4", "retask_net.label_scenarios=1", "retask_net.epochs=1",
        "pg.lr=0.01", "training.save_dtype=float32"])
    path = run_training("pg", cfg, out=tmp_path / "run", quiet=True)
    _, _, agent, retask, _ = load_checkpoint(path, "pg")
    seeds = list(range(9000, 9008))
    learned = evaluate(cfg.world, LearnedPolicy(cfg, "pg", agent, retask), seeds)
    rand = evaluate(cfg.world, make_policy("random", cfg.world, seed=0), seeds)
    assert learned["reward"] > rand["reward"]
    assert learned["pollen"] > rand["pollen"]
    assert (tmp_path / "run" / "log.csv").is_file() and (tmp_path / "run" / "curve.png").is_file()
    # training.keep = best: the checkpoint is the evaluation with the best validation pollen
    rows = [r for r in json.loads((tmp_path / "run" / "log.json").read_text())["rows"]
            if "eval_pollen" in r]
    assert len(rows) == 3
    meta = torch.load(path, weights_only=True)["meta"]
    assert meta["eval_pollen"] == max(r["eval_pollen"] for r in rows)
    last = torch.load(tmp_path / "run" / "last.pt", weights_only=True)["meta"]
    assert last["episodes"] == 48 and last["eval_pollen"] == rows[-1]["eval_pollen"]


def test_tiny_ddqn_training_fills_its_replay_and_checkpoints(tmp_path):
    """DDQN's whole loop on a tiny budget: rollouts into the replay buffer (which holds the
    whole observation), TD updates, an evaluation and a checkpoint that loads."""
    cfg = load_learner_config("tiny", [
        *SMALL, "env.horizon=16", "training.horizons=[16]", "training.episodes=8",
        "training.envs=4", "training.eval_every=8", "training.eval_scenarios=2",
        "retask_net.label_scenarios=1", "retask_net.epochs=1", "ddqn.batch=16",
        "ddqn.learning_starts=100", "ddqn.update_every=1",
        "training.save_dtype=float32"])
    path = run_training("ddqn", cfg, out=tmp_path / "run", quiet=True)
    _, _, agent, _, meta = load_checkpoint(path, "ddqn")
    assert meta["episodes"] == 8 and meta["updates"] > 0
    assert isinstance(agent, ddqn.DDQNAgent)


@pytest.mark.parametrize("algo,dtype", [("ddqn", "float32"), ("pg", "float16")])
def test_save_load_gives_identical_actions(cfg, tmp_path, algo, dtype):
    cfg = cfg.replace(**{"training.save_dtype": dtype})
    torch.manual_seed(3)
    agent = build_agent(algo, cfg).eval()
    retask = build_retask(cfg.retask_net).eval()
    path = save_checkpoint(tmp_path / f"{algo}.pt", algo, cfg, agent, retask, {"episodes": 0})
    env = VectorBeeEnv(cfg.world)
    obs = env.reset([11, 12])
    p1 = make_policy(algo, cfg.world, seed=0, checkpoint=str(path))
    p2 = make_policy(algo, cfg.world, seed=0, checkpoint=str(path))
    other_seed = make_policy(algo, cfg.world, seed=5, checkpoint=str(path))
    live = LearnedPolicy(cfg, algo, agent, retask)
    differs = False
    for _ in range(cfg.world.env.horizon):
        a1, c1 = p1.act(obs)
        a2, c2 = p2.act(obs)
        assert np.array_equal(a1, a2) and (c1 is None) == (c2 is None)
        if c1 is not None:
            assert np.array_equal(c1, c2)
        differs |= not np.array_equal(other_seed.act(obs)[0], a1)
        if dtype == "float32":
            assert np.array_equal(live.act(obs)[0], a1)
        # each bee's own slice gives that bee's action (the ROS 2 agent process)
        for b, i in ((0, 2), (1, 0), (1, cfg.world.env.bees - 1)):
            one = one_bee(obs, b, i)
            assert p1.act(one)[0][0, 0] == a1[b, i]
        obs, *_ = env.step(a1, c1)
    # DDQN acts by its argmax whatever the seed; PG samples, and the seed picks the draws
    assert differs == (algo == "pg")


def test_a_checkpoint_from_before_a_new_config_key_still_loads(cfg, tmp_path):
    agent, retask = build_agent("pg", cfg).eval(), build_retask(cfg.retask_net).eval()
    path = save_checkpoint(tmp_path / "pg.pt", "pg", cfg, agent, retask, {})
    ck = torch.load(path, weights_only=True)
    del ck["learners"]["pg"]["act"]               # written before pg.act existed
    torch.save(ck, path)
    make_policy("pg", cfg.world, checkpoint=str(path))
    ck["learners"]["pg"]["no_such_key"] = 1        # but a key this code does not know is not
    torch.save(ck, path)
    with pytest.raises(CheckpointError, match="no_such_key"):
        make_policy("pg", cfg.world, checkpoint=str(path))


@pytest.mark.parametrize("algo", ["ddqn", "pg"])
def test_a_fresh_checkpoint_round_trips_in_the_new_layout(cfg, tmp_path, algo):
    cfg = cfg.replace(**{"training.save_dtype": "float32"})
    torch.manual_seed(4)
    agent, retask = build_agent(algo, cfg).eval(), build_retask(cfg.retask_net).eval()
    path = save_checkpoint(tmp_path / f"{algo}.pt", algo, cfg, agent, retask, {"episodes": 3})
    ck = torch.load(path, weights_only=True)
    assert ck["version"] == VERSION == 2 and "config" not in ck
    assert ck["world"] == cfg.world.to_dict() and ck["learners"] == cfg.learners_tree()
    got, loaded, agent2, retask2, meta = load_checkpoint(path, algo)
    assert (got, loaded, meta) == (algo, cfg, {"episodes": 3})
    for a, b in ((agent, agent2), (retask, retask2)):
        sa, sb = a.state_dict(), b.state_dict()
        assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize("algo", ["ddqn"])
def test_a_shipped_checkpoint_of_the_first_layout_loads(algo):
    """checkpoints/ddqn_h800.pt is of version 1: the whole config in one tree. It loads, with
    its world and its learner sections split, and acts in the default world."""
    path = default_checkpoint(algo).with_name("ddqn_h800.pt")
    raw = torch.load(path, weights_only=True)
    assert raw["version"] == 1 and "config" in raw and "world" not in raw
    got, trained, _, _, meta = load_checkpoint(path, algo)
    assert got == algo and meta["episodes"] > 0
    world_now = trained.world.to_dict()   # keys added since take today's defaults
    for section, keys in world_tree(raw["config"]).items():
        assert {k: world_now[section][k] for k in keys} == keys, section
    tree = trained.learners_tree()
    for section in LEARNER_SECTIONS:   # every key it holds is read as written
        assert {k: tree[section][k] for k in raw["config"][section]} == raw["config"][section]
    assert trained.agent(algo).embed_dim == {"ddqn": 256, "pg": 64}[algo]
    world = load_config(None, ["env.horizon=5"])
    policy = make_policy(algo, world, seed=0, checkpoint=str(path))
    assert policy.cfg.retask_net == trained.retask_net and policy.cfg.world == world
    env = VectorBeeEnv(world)
    obs, done = env.reset([1000001]), False
    while not done:
        obs, _, _, done, info = env.step(*policy.act(obs))
        assert not info["invalid"].any()


@pytest.mark.parametrize("algo,pollen,reward,hard", [("ddqn", 1180.5, 795.2000000000005, 21),
                                                     ("pg", 1187.0, 798.4500000000005, 21)])
def test_the_shipped_checkpoints_score_what_they_always_scored(algo, pollen, reward, hard):
    """`bee-sim episode --policy <algo> --seed 7 --horizon 100`, as the checkpoints scored it
    when they were trained (exactly: the same actions and claims at every step)."""
    world = load_config(None, ["env.horizon=100"])
    score = run_episode(world, make_policy(algo, world, seed=7), 7).score
    assert (score.pollen, score.reward, score.hard_in_window) == (pollen, reward, hard)


def test_bad_checkpoints_are_one_line_errors(cfg, tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        make_policy("pg", cfg.world, checkpoint=str(tmp_path / "none.pt"))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError) as err:
        make_policy("ddqn", cfg.world, checkpoint=str(junk))
    assert "\n" not in str(err.value)
    agent, retask = build_agent("pg", cfg), build_retask(cfg.retask_net)
    path = save_checkpoint(tmp_path / "pg.pt", "pg", cfg, agent, retask, {})
    with pytest.raises(CheckpointError, match="holds a pg policy"):
        make_policy("ddqn", cfg.world, checkpoint=str(path))
    other = cfg.world.replace(**{"env.max_tasks": cfg.world.env.max_tasks + 1})
    with pytest.raises(CheckpointError, match="max_tasks"):
        make_policy("pg", other, checkpoint=str(path))
    with pytest.raises(ValueError, match="learned"):
        make_policy("greedy", cfg.world, checkpoint=str(path))
    ck = torch.load(path, weights_only=True)
    ck["version"] = 99
    torch.save(ck, path)
    with pytest.raises(CheckpointError, match="version 99, this code reads versions 1, 2"):
        make_policy("pg", cfg.world, checkpoint=str(path))


def test_greedy_and_random_do_not_import_torch():
    code = ("import sys; from bee_sim.config import load_config; "
            "from bee_sim.policies import make_policy; c = load_config('tiny'); "
            "make_policy('greedy', c); make_policy('random', c); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
