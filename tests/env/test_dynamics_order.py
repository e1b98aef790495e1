"""RK4 drag dynamics: exact for k = 0, 4th order for k > 0; jit, vmap, batched agree."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tsymp_env.batch import BatchedDroneSwarm
from tsymp_env.dynamics import acceleration, flatten_state, rk4_step, unflatten_state
from tsymp_env.env import DroneSwarmEnv

W0 = np.array([[0.0, 0.0], [1.0, -1.0], [-0.5, 0.25]])
V0 = np.array([[1.0, -0.5], [0.8, -1.2], [1.5, -0.3]])
U = np.array([[0.5, -1.0], [0.2, -0.4], [1.0, -0.1]])  # keeps every component's sign


def _integrate(k: float, n_steps: int, t_end: float = 1.0, n_substeps: int = 1):
    step = jax.jit(lambda w, v: rk4_step(w, v, jnp.asarray(U), t_end / n_steps, k, n_substeps))
    w, v = jnp.asarray(W0), jnp.asarray(V0)
    for _ in range(n_steps):
        w, v = step(w, v)
    return np.asarray(w), np.asarray(v)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_k0_constant_control_is_exact(seed):
    with jax.enable_x64(True):
        rng = np.random.default_rng(seed)
        w0, v0, u = (rng.normal(size=(5, 3)) for _ in range(3))
        dt, n = 0.05, 40
        step = jax.jit(lambda w, v: rk4_step(w, v, jnp.asarray(u), dt, 0.0))
        w, v = jnp.asarray(w0), jnp.asarray(v0)
        for _ in range(n):
            w, v = step(w, v)
        t = dt * n
        np.testing.assert_allclose(w, w0 + v0 * t + 0.5 * u * t**2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v, v0 + u * t, rtol=0, atol=1e-12)


@pytest.mark.parametrize("k", [1.0, 2.0])
def test_drag_converges_at_fourth_order(k):
    with jax.enable_x64(True):
        def rhs(_, x):
            v = x[6:].reshape(3, 2)
            return np.concatenate([v.ravel(), (U - k * v * np.abs(v)).ravel()])

        ref = solve_ivp(rhs, (0.0, 1.0), np.concatenate([W0.ravel(), V0.ravel()]),
                        method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
        errors = []
        for n in (16, 32, 64, 128):
            w, v = _integrate(k, n)
            errors.append(np.max(np.abs(np.concatenate([w.ravel(), v.ravel()]) - ref)))
        orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
        assert np.all(orders > 3.7) and np.all(orders < 4.4), (errors, orders)
        assert errors[-1] < 1e-8


def test_substeps_equal_smaller_steps():
    with jax.enable_x64(True):
        w1, v1 = _integrate(2.0, 5, n_substeps=4)
        w2, v2 = _integrate(2.0, 20)
        np.testing.assert_allclose(w1, w2, atol=1e-13)
        np.testing.assert_allclose(v1, v2, atol=1e-13)


def test_acceleration_is_componentwise_drag():
    v = jnp.asarray([[2.0, -3.0]])
    np.testing.assert_allclose(acceleration(v, jnp.zeros((1, 2)), 0.5), [[-2.0, 4.5]])


def test_state_layout_round_trip():
    w, v = jnp.asarray(W0), jnp.asarray(V0)
    x = flatten_state(w, v)
    np.testing.assert_allclose(x, np.concatenate([W0.ravel(), V0.ravel()]))
    w2, v2 = unflatten_state(x, 3, 2)
    np.testing.assert_array_equal(w2, w)
    np.testing.assert_array_equal(v2, v)


def test_jit_and_vmap_agree_with_single_step():
    with jax.enable_x64(True):
        rng = np.random.default_rng(3)
        w, v, u = (jnp.asarray(rng.normal(size=(4, 3, 2))) for _ in range(3))
        single = [rk4_step(w[i], v[i], u[i], 0.1, 1.5, 2) for i in range(4)]
        jitted = jax.jit(rk4_step, static_argnums=(3, 4, 5))(w[0], v[0], u[0], 0.1, 1.5, 2)
        batched = jax.jit(jax.vmap(lambda a, b, c: rk4_step(a, b, c, 0.1, 1.5, 2)))(w, v, u)
        np.testing.assert_allclose(jitted[0], single[0][0], atol=1e-14)
        for i in range(4):
            np.testing.assert_allclose(batched[0][i], single[i][0], atol=1e-14)
            np.testing.assert_allclose(batched[1][i], single[i][1], atol=1e-14)


def test_batched_core_agrees_with_env():
    """The PettingZoo env and the batched core run the same pure step."""
    n_steps = 12
    env = DroneSwarmEnv("four_agents", max_steps=n_steps, on_collision="terminate")
    rng = np.random.default_rng(0)
    controls = rng.uniform(-1, 1, (n_steps, 3, 4, 2)).astype(np.float32)
    batch = BatchedDroneSwarm("four_agents", n_envs=3, max_steps=n_steps,
                              on_collision="terminate")
    result = batch.rollout(jax.random.key(0), controls=controls)
    assert result.positions.shape == (n_steps + 1, 3, 4, 2)
    for copy in range(3):
        env.reset(seed=0)
        rewards = []
        for t in range(n_steps):
            if not env.agents:
                break
            _, r, *_ = env.step({a: controls[t, copy, env.agent_name_mapping[a]]
                                 for a in env.agents})
            rewards.append([r.get(a, 0.0) for a in env.possible_agents])
        rewards += [[0.0] * 4] * (n_steps - len(rewards))
        np.testing.assert_allclose(env.positions, result.positions[-1, copy], atol=1e-6)
        np.testing.assert_allclose(env.velocities, result.velocities[-1, copy], atol=1e-6)
        np.testing.assert_allclose(rewards, result.rewards[:, copy], rtol=1e-5, atol=1e-6)
