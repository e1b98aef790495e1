"""Batched core: shapes, reproducibility from keys, policies and open-loop controls, errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsymp_env.batch import BatchedDroneSwarm


@pytest.fixture(scope="module")
def batch():
    return BatchedDroneSwarm("four_agents", n_envs=5, max_steps=8, action_noise=0.1,
                             start_jitter=0.01)


def test_rollout_shapes_and_reproducibility(batch):
    a = batch.rollout(jax.random.key(0), policy=batch.random_policy)
    b = batch.rollout(jax.random.key(0), policy=batch.random_policy)
    c = batch.rollout(jax.random.key(1), policy=batch.random_policy)
    assert a.positions.shape == (9, 5, 4, 2) and a.rewards.shape == (8, 5, 4)
    assert a.controls.shape == (8, 5, 4, 2) and a.clearance.shape == (8, 5, 4)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    assert not np.array_equal(a.positions[:, 0], a.positions[:, 1])  # copies differ
    assert np.all(np.abs(a.controls) <= batch.scenario.max_acceleration)
    assert int(a.final.step[0]) == 8


def test_reset_jitter_in_ball(batch):
    states, out = batch.reset(jax.random.key(3))
    d = np.linalg.norm(np.asarray(states.positions) - batch.scenario.starts, axis=-1)
    assert d.shape == (5, 4) and np.all(d <= 0.01 + 1e-6) and np.all(d > 0)
    assert out.obs.shape == (5, 4, batch.obs_dim)


def test_step_matches_rollout_with_open_loop_controls():
    batch = BatchedDroneSwarm("room_swap", n_envs=3, max_steps=4)
    u = jax.random.uniform(jax.random.key(0), (4, 3, 8, 2), minval=-1, maxval=1)
    result = batch.rollout(jax.random.key(9), controls=u)
    states, _ = batch.reset(jax.random.key(0))
    for t in range(4):
        states, out = batch.step(states, u[t])
    np.testing.assert_allclose(states.positions, result.positions[-1], atol=1e-6)
    np.testing.assert_allclose(out.reward, result.rewards[-1], rtol=1e-5, atol=1e-6)
    shared = batch.rollout(jax.random.key(9), controls=u[:, :1])  # broadcast to all copies
    np.testing.assert_allclose(shared.positions[:, 0], shared.positions[:, 2], atol=0)
    np.testing.assert_array_equal(batch.zero_policy(jnp.ones((3, 8, 26)), None), 0.0)


def test_errors(batch):
    with pytest.raises(ValueError, match=r"`n_envs` must be an int >= 1, got 0"):
        BatchedDroneSwarm("maze", n_envs=0)
    with pytest.raises(ValueError, match=r"`render_mode` is not supported"):
        BatchedDroneSwarm("maze", n_envs=2, render_mode="human")
    with pytest.raises(ValueError, match=r"give exactly one of `policy` or `controls`"):
        batch.rollout(jax.random.key(0))
    with pytest.raises(ValueError, match=r"`controls` must have shape \(n_steps, 5 or 1, 4, 2\)"):
        batch.rollout(jax.random.key(0), controls=jnp.zeros((8, 2, 4, 2)))
    with pytest.raises(ValueError, match=r"`n_steps` must be an int >= 1"):
        batch.rollout(jax.random.key(0), policy=batch.zero_policy, n_steps=0)
    states, _ = batch.reset(jax.random.key(0))
    with pytest.raises(ValueError, match=r"`key` is required when action_noise > 0"):
        batch.step(states, jnp.zeros((5, 4, 2)))
