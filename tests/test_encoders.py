"""The spatiotemporal encoders: shapes, permutation invariance, independence of task-set size."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bee_agents.config import load_learner_config
from bee_agents.encoders import (
    ObsTensors,
    SpatialEncoder,
    TaskAwareEncoder,
    TemporalEncoder,
    obs_tensors,
)
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.vector_env import VectorBeeEnv


@pytest.fixture(scope="module")
def cfg():
    return load_learner_config("tiny", ["pg.embed_dim=16", "pg.heads=4"])


@pytest.fixture(scope="module")
def obs(cfg):
    env = VectorBeeEnv(cfg.world)
    o = env.reset([1, 2])
    for _ in range(5):
        o, *_ = env.step(np.zeros((2, cfg.world.env.bees), np.int64))
    return obs_tensors(o)


def encoder(cfg):
    torch.manual_seed(0)
    return TaskAwareEncoder(cfg.pg.embed_dim, cfg.pg.heads, cfg.world.env.grid, cfg.pg).eval()


def test_shapes(cfg, obs):
    e = encoder(cfg)(obs)
    A, K, d = 2 * cfg.world.env.bees, cfg.world.env.max_tasks, cfg.pg.embed_dim
    assert e.z.shape == (A, d) and e.h_bee.shape == (A, d)
    assert e.flowers.shape == (A, K, d) and e.dist.shape == (A, K)
    assert torch.isfinite(e.z).all()


def _permute(o: ObsTensors, perm) -> ObsTensors:
    am = torch.cat([o.action_mask[:, :3], o.action_mask[:, 3:][:, perm]], dim=1)
    return ObsTensors(o.bee, o.tasks[:, perm], o.task_mask[:, perm], am)


def test_embedding_is_permutation_invariant(cfg, obs):
    enc = encoder(cfg)
    perm = torch.from_numpy(np.random.default_rng(0).permutation(cfg.world.env.max_tasks))
    with torch.no_grad():
        a, b = enc(obs), enc(_permute(obs, perm))
    torch.testing.assert_close(a.z, b.z, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(a.flowers[:, perm], b.flowers, atol=1e-5, rtol=1e-5)


def test_embedding_does_not_depend_on_empty_slots(cfg, obs):
    enc = encoder(cfg)
    pad = 7
    A = obs.bee.shape[0]
    wide = ObsTensors(obs.bee, torch.cat([obs.tasks, torch.zeros(A, pad, 9)], 1),
                      torch.cat([obs.task_mask, torch.zeros(A, pad, dtype=torch.bool)], 1),
                      torch.cat([obs.action_mask, torch.zeros(A, pad, dtype=torch.bool)], 1))
    with torch.no_grad():
        torch.testing.assert_close(enc(obs).z, enc(wide).z, atol=1e-5, rtol=1e-5)


def test_empty_task_set_is_finite(cfg, obs):
    enc = encoder(cfg)
    empty = ObsTensors(obs.bee, obs.tasks * 0, obs.task_mask & False, obs.action_mask)
    with torch.no_grad():
        assert torch.isfinite(enc(empty).z).all()


def test_spatial_encoder_parts():
    sp = SpatialEncoder(16, grid=12, n_freqs=2, harvest_range=1)
    pe = sp.position_encoding(torch.tensor([[3.0, 6.0]]))
    want = [math.sin(3 / 12), math.sin(6 / 12), math.cos(3 / 12), math.cos(6 / 12)]
    assert pe.shape == (1, 8)
    # layout: for x then y, [sin w0, sin w1, cos w0, cos w1]
    assert pe[0, 0].item() == pytest.approx(want[0], abs=1e-6)
    assert pe[0, 4].item() == pytest.approx(want[1], abs=1e-6)
    xy = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]]])
    stats = sp.distance_stats(xy, torch.ones(1, 3, dtype=torch.bool))[0, 0]
    # from entity 0: distances 1 and 3 cells -> min 1/12, mean 2/12, max 3/12, std 1/12, 1/2 near
    torch.testing.assert_close(stats, torch.tensor([1, 2, 3, 1, 6]) / torch.tensor(
        [12, 12, 12, 12, 12.0]), atol=1e-6, rtol=0)
    # columns wrap: column 11 is next to column 0 on a 12-wide grid
    xy = torch.tensor([[[0.0, 0.0], [11.0, 0.0]]])
    stats = sp.distance_stats(xy, torch.ones(1, 2, dtype=torch.bool))
    assert stats[0, 0, 0] == pytest.approx(1 / 12)


def test_temporal_frequencies_are_log_spaced():
    te = TemporalEncoder(16, time_scale=1000.0)
    nu = te.nu.numpy()
    assert nu[0] == pytest.approx(1.0)
    assert nu[1] / nu[0] == pytest.approx(nu[2] / nu[1], rel=1e-5)
    assert nu[-1] == pytest.approx(math.exp(-7 * math.log(1000) / 8), rel=1e-5)
    assert te(torch.tensor([0.0, 0.5])).shape == (2, 16)


@pytest.mark.parametrize("steps_left", [False, True])
def test_the_steps_remaining_reach_the_embedding_only_when_asked(steps_left):
    """`steps_left: false` is the paper's encoder: STEPS_LEFT changes nothing. With it on,
    two states that differ only in the steps remaining (the same t / T at another T) are
    told apart."""
    c = load_learner_config("tiny", ["pg.embed_dim=16", f"pg.steps_left={str(steps_left).lower()}"])
    env = VectorBeeEnv(c.world)
    o = obs_tensors(env.reset([1, 2]))
    enc = encoder(c)
    other = ObsTensors(o.bee.clone(), o.tasks, o.task_mask, o.action_mask)
    other.bee[:, Bee.STEPS_LEFT] *= 0.5
    with torch.no_grad():
        moved = (enc(o).z - enc(other).z).abs().amax()
    assert (moved > 1e-4) == steps_left


@pytest.mark.parametrize("freqs", [0, 8])
def test_bee_freqs_resolve_a_load_a_step_apart_only_when_asked(freqs):
    """`bee_freqs: 0` is Table 3's x_bee as it is. With 8, loads of 0.795 and 0.800 (one side
    and the other of a rule such as greedy's offload at 0.8) differ by more than 1 in MLP_bee's
    input, not by the 0.005 of the raw share, and the energy share is resolved alike."""
    c = load_learner_config("tiny", ["pg.embed_dim=16", f"pg.bee_freqs={freqs}"])
    enc = encoder(c)
    bee = torch.zeros(3, len(Bee))
    bee[:, Bee.LOAD] = torch.tensor([0.795, 0.800, 0.800])
    bee[:, Bee.ENERGY] = torch.tensor([0.5, 0.5, 0.505])
    x = enc.bee_input(bee)
    assert x.shape == (3, 5 + 4 * freqs)
    assert torch.equal(x[:, :5], bee[:, [Bee.X, Bee.Y, Bee.LOAD, Bee.TERMINATED, Bee.ENERGY]])
    load_apart, energy_apart = (x[1] - x[0]).norm(), (x[2] - x[1]).norm()
    if freqs:
        assert load_apart > 1.0 and energy_apart > 1.0
    else:
        assert load_apart == pytest.approx(0.005) and energy_apart == pytest.approx(0.005)
