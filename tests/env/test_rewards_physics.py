"""DroneSwarmEnv's rewards and physics against an independent reference written here.

The reference is a plain-numpy classical RK4 of w' = v, v' = u + wind - k v|v| and the
documented reward: -control_weight (1/2|u|^2 + 1/4 c (|v_k|^2 + |v_k+1|^2)) dt, minus
collision_penalty on a step whose clearance is negative, minus the terminal term on the
last step. Weights are neither 0 nor 1 (so w and w^2 differ), and only the commanded
control u (clipped) counts, never the wind or the noise that are added to it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tsymp_env import DroneSwarmEnv, Scenario, make_scenario


def rk4(w, v, a, dt, drag, n_sub=1):
    """Independent RK4 of one zero-order-hold step (numpy, float64)."""
    h = dt / n_sub
    for _ in range(n_sub):
        def f(w_, v_):
            return v_, a - drag * v_ * np.abs(v_)
        k1 = f(w, v)
        k2 = f(w + h / 2 * k1[0], v + h / 2 * k1[1])
        k3 = f(w + h / 2 * k2[0], v + h / 2 * k2[1])
        k4 = f(w + h * k3[0], v + h * k3[1])
        w = w + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return w, v


WEIGHTS = {"control_weight": 0.3, "terminal_position_weight": 2.0,
           "terminal_velocity_weight": 3.0, "collision_penalty": 0.0}


@pytest.mark.parametrize(("drag", "wind"), [(1.5, [0.0, 0.0]), (0.0, [0.3, -0.2]),
                                            (2.0, [-0.1, 0.25])])
def test_rewards_and_states_under_drag_and_wind_match_an_independent_rk4(drag, wind):
    scenario = make_scenario("four_agents", drag=drag, velocity_cost=0.7, max_acceleration=2.0)
    n = 6
    env = DroneSwarmEnv(scenario, max_steps=n, dt=0.25, wind=wind, **WEIGHTS)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    w, v = scenario.starts.astype(float), np.zeros((4, 2))
    total = np.zeros(4)
    for k in range(n):
        u = rng.uniform(-2.6, 2.6, (4, 2))  # partly beyond the bound of 2: clipped
        _, r, _, trunc, infos = env.step({a: u[i] for i, a in enumerate(env.possible_agents)})
        uc = np.clip(u, -2.0, 2.0)
        w1, v1 = rk4(w, v, uc + np.asarray(wind), 0.25, drag)
        cost = (0.5 * np.sum(uc**2, -1)
                + 0.25 * 0.7 * (np.sum(v**2, -1) + np.sum(v1**2, -1))) * 0.25
        expected = -0.3 * cost
        if k == n - 1:
            expected -= (2.0 * np.sum((w1 - scenario.goals) ** 2, -1)
                         + 3.0 * np.sum(v1**2, -1))
        total += cost
        w, v = w1, v1
        np.testing.assert_allclose(env.positions, w, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(env.velocities, v, rtol=1e-5, atol=1e-6)
        got = np.array([r[a] for a in env.possible_agents])
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose([infos[a]["running_cost"] for a in env.possible_agents],
                                   total, rtol=1e-5)
    assert all(trunc.values())


def test_noise_moves_the_drones_but_only_the_commanded_control_is_charged():
    """velocity_cost 0: the running reward is -w 1/2|u|^2 dt for the commanded u, noise or
    not; the terminal term reads the noisy final state."""
    scenario = make_scenario("single_obstacle", max_acceleration=1.5)
    u = np.array([0.9, -1.2])
    rewards, states = {}, {}
    for noise in (0.0, 0.4):
        env = DroneSwarmEnv(scenario, max_steps=8, action_noise=noise, **WEIGHTS)
        env.reset(seed=4)
        out = [env.step({"drone_0": u})[1]["drone_0"] for _ in range(8)]
        rewards[noise], states[noise] = np.array(out), env.state()
        dt = env.dt
    running = -0.3 * 0.5 * np.sum(u**2) * dt
    for noise in (0.0, 0.4):
        np.testing.assert_allclose(rewards[noise][:-1], running, rtol=1e-6)
        w, v = states[noise][:2], states[noise][2:4]
        terminal = 2.0 * np.sum((w - scenario.goals[0]) ** 2) + 3.0 * np.sum(v**2)
        assert rewards[noise][-1] == pytest.approx(running - terminal, rel=1e-5)
    assert np.abs(states[0.4] - states[0.0]).max() > 1e-3  # the noise did act


def test_a_collision_penalty_from_an_obstacle():
    """single_obstacle: circle of radius 0.15 at the origin, drone radius 0.05."""
    scenario = make_scenario("single_obstacle")
    env = DroneSwarmEnv(scenario, collision_penalty=2.5, control_weight=0.0,
                        terminal_position_weight=0.0, terminal_velocity_weight=0.0)
    env.reset(seed=0)
    hits = 0
    for _ in range(120):  # along the diagonal through the circle, then beyond
        _, r, term, _, infos = env.step({"drone_0": np.array([0.5, -0.5])})
        clearance = np.linalg.norm(env.positions[0]) - 0.15 - 0.05
        walls = 0.525 - np.abs(env.positions[0]).max()  # the walls' clearance: 0.525 - |w|
        inside = min(clearance, walls) < 0
        hits += inside
        assert r["drone_0"] == (-2.5 if inside else 0.0)
        assert infos["drone_0"]["collided"] == inside
        assert not term["drone_0"]  # "continue" mode
    assert hits > 0


def test_a_collision_penalty_from_a_pair():
    """Two drones of radius 0.1 fly head on at 1 and -1 without a room: they touch when
    their centres are 0.2 apart, at t = (1.0 - 0.2) / 2 = 0.4, and part at t = 0.6."""
    s = Scenario(name="pair", dim=2, horizon=2.0, radius=0.1, room=None,
                 starts=[[-0.5, 0.0], [0.5, 0.0], [0.0, 3.0]],
                 goals=[[0.5, 0.0], [-0.5, 0.0], [0.0, 3.0]],
                 start_velocities=[[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    env = DroneSwarmEnv(s, dt=0.05, collision_penalty=1.7, control_weight=0.0,
                        terminal_position_weight=0.0, terminal_velocity_weight=0.0)
    env.reset(seed=0)
    for k in range(1, 40):
        _, r, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
        t = k * 0.05
        gap = abs(1.0 - 2 * t) - 0.2  # centres 1 - 2t apart, less two radii
        if abs(gap) < 1e-9:
            continue  # touching exactly: either reading is right
        expected = -1.7 if gap < 0 else 0.0
        assert r["drone_0"] == pytest.approx(expected) and r["drone_1"] == pytest.approx(expected)
        assert r["drone_2"] == 0.0 and not infos["drone_2"]["collided"]
        assert infos["drone_0"]["clearance"] == pytest.approx(gap, abs=1e-5)


def test_max_steps_beyond_the_horizon():
    """The episode runs max_steps steps past T: the time-left entry goes below zero, the
    terminal term comes only on the last step, and observations stay in their space."""
    scenario = make_scenario("single_obstacle")
    env = DroneSwarmEnv(scenario, dt=0.5, max_steps=30, control_weight=0.0,
                        collision_penalty=0.0, terminal_position_weight=2.0,
                        terminal_velocity_weight=0.0)
    assert env.n_steps == 20 and env.max_steps == 30
    obs, _ = env.reset(seed=0)
    space = env.observation_space("drone_0")
    for k in range(1, 31):
        obs, r, term, trunc, _ = env.step({"drone_0": np.array([0.01, -0.01])})
        assert obs["drone_0"][6] == pytest.approx((10.0 - 0.5 * k) / 10.0, abs=1e-6)
        assert space.contains(obs["drone_0"])
        assert trunc["drone_0"] == (k == 30) and not term["drone_0"]
        if k < 30:
            assert r["drone_0"] == 0.0
    d2 = np.sum((env.positions[0] - scenario.goals[0]) ** 2)
    assert r["drone_0"] == pytest.approx(-2.0 * d2, rel=1e-6)
    assert env.time == pytest.approx(15.0) and env.agents == []


def test_substeps_integrate_more_accurately_at_the_same_step():
    """With drag, n_substeps = 4 RK4 substeps of dt / 4: equal to the independent RK4 with
    four substeps, and much closer to the exact flow (scipy, tight tolerance) than one."""
    scenario = make_scenario("single_obstacle", drag=1.5)
    u = np.array([0.8, -0.6])
    w0, v0 = scenario.starts[0].astype(float), np.zeros(2)

    def exact(t_end):
        def f(_t, y):
            return np.r_[y[2:], u - 1.5 * y[2:] * np.abs(y[2:])]
        sol = solve_ivp(f, (0.0, t_end), np.r_[w0, v0], rtol=1e-12, atol=1e-12)
        return sol.y[:, -1]

    errors = {}
    for n_sub in (1, 4):
        env = DroneSwarmEnv(scenario, dt=1.0, n_substeps=n_sub, max_steps=3)
        env.reset(seed=0)
        w, v = w0, v0
        for _ in range(3):
            env.step({"drone_0": u})
            w, v = rk4(w, v, u, 1.0, 1.5, n_sub)
        np.testing.assert_allclose(env.state()[:4], np.r_[w, v], rtol=1e-5, atol=1e-6)
        errors[n_sub] = np.abs(env.state()[:4] - exact(3.0)).max()
    assert errors[4] < errors[1] / 20, errors
