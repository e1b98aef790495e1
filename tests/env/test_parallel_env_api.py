"""DroneSwarmEnv: PettingZoo's checkers, every bad-input branch, determinism, layouts."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec

from tsymp_env import ENV_ID, DroneSwarmEnv, Scenario, make_scenario


@pytest.fixture(autouse=True)
def _warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def small_3d() -> Scenario:
    """Six drones in 3-D past a box, no walls (a small swarm3d)."""
    s = make_scenario("swarm3d")
    return Scenario(name="small3d", dim=3, horizon=10.0, radius=0.2, starts=s.starts[:6],
                    goals=s.goals[:6], obstacles=s.obstacles, max_acceleration=2.0)


def zeros(env):
    return {a: np.zeros(env.scenario.dim, np.float32) for a in env.agents}


# --------------------------------------------------------------- ecosystem checkers
@pytest.mark.parametrize(("scenario", "kwargs"), [
    ("room_swap", {"on_collision": "terminate", "action_noise": 0.1, "start_jitter": 0.01}),
    ("maze", {"neighbours": 6}),
    ("swarm3d", {"on_collision": "terminate"}),
    ("single_obstacle", {"drag": None, "wind": [0.1, 0.0]}),
])
def test_parallel_api(scenario, kwargs):
    kwargs = {k: v for k, v in kwargs.items() if k != "drag"}
    env = DroneSwarmEnv(scenario, max_steps=40, **kwargs)
    parallel_api_test(env, num_cycles=100)


@pytest.mark.parametrize("scenario", ["room_swap", "swarm3d"])
def test_parallel_seed(scenario):
    parallel_seed_test(lambda: DroneSwarmEnv(scenario, max_steps=30, action_noise=0.2,
                                             start_jitter=0.02))


@pytest.mark.parametrize("scenario", ["maze", small_3d()])
def test_aec_api_and_seed(scenario):
    api_test(parallel_to_aec(DroneSwarmEnv(scenario, max_steps=25, on_collision="terminate")),
             num_cycles=60)
    seed_test(lambda: parallel_to_aec(DroneSwarmEnv(scenario, max_steps=25, action_noise=0.1,
                                                    start_jitter=0.01)), num_cycles=60)


@pytest.mark.parametrize("scenario", ["four_agents", small_3d()])
def test_render(scenario):
    render_test(lambda render_mode=None: parallel_to_aec(
        DroneSwarmEnv(scenario, max_steps=25, render_mode=render_mode)))


def test_registered_with_pettingzoo():
    env = pettingzoo.make("parallel", ENV_ID, scenario="maze")
    assert isinstance(env, DroneSwarmEnv) and env.scenario.name == "maze"


# ------------------------------------------------------------------ bad input
@pytest.fixture
def env():
    e = DroneSwarmEnv("room_swap", max_steps=5, on_collision="terminate")
    e.reset(seed=0)
    return e


def test_step_before_reset():
    e = DroneSwarmEnv("room_swap")
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        e.step({})
    with pytest.raises(RuntimeError, match=r"state\(\) needs the environment to be reset"):
        e.state()
    with pytest.raises(RuntimeError, match=r"positions needs the environment to be reset"):
        _ = e.positions


def test_step_after_end(env):
    while env.agents:
        env.step(zeros(env))
    with pytest.raises(RuntimeError, match=r"after the episode ended .* call reset\(\)"):
        env.step({})


def test_unknown_agent(env):
    actions = zeros(env) | {"drone_99": np.zeros(2)}
    with pytest.raises(KeyError, match=r"unknown agent 'drone_99'"):
        env.step(actions)


def test_missing_agent(env):
    actions = zeros(env)
    del actions["drone_3"]
    with pytest.raises(KeyError, match=r"missing action for live agent\(s\) \['drone_3'\]"):
        env.step(actions)


def test_departed_agent():
    s = Scenario(name="crash", dim=2, horizon=1.0, radius=0.1, starts=[[-0.3, 0], [0.3, 0],
                                                                        [0.0, 0.8]],
                 goals=[[0.3, 0], [-0.3, 0], [0.0, -0.8]], start_velocities=[[2, 0], [0, 0],
                                                                             [0, 0]])
    e = DroneSwarmEnv(s, on_collision="terminate", dt=0.05)
    e.reset(seed=0)
    _, _, term, _, _ = e.step(zeros(e))
    while not any(term.values()):
        _, _, term, _, _ = e.step(zeros(e))
    assert term == {"drone_0": True, "drone_1": True, "drone_2": False}
    assert e.agents == ["drone_2"]
    with pytest.raises(KeyError, match=r"agent 'drone_0' has left the episode"):
        e.step({"drone_0": np.zeros(2), "drone_2": np.zeros(2)})


@pytest.mark.parametrize(("value", "match"), [
    (np.array([np.nan, 0.0]), r"action of 'drone_1' must be finite, got \[nan, 0.0\]"),
    (np.array([0.0, np.inf]), r"action of 'drone_1' must be finite, got \[0.0, inf\]"),
    (np.zeros(3), r"action of 'drone_1' must have shape \(2,\), got shape \(3,\)"),
    (np.zeros((1, 2)), r"action of 'drone_1' must have shape \(2,\), got shape \(1, 2\)"),
    ("fast", r"action of 'drone_1' must be a numeric array of shape \(2,\), got 'fast'"),
])
def test_bad_actions(env, value, match):
    actions = zeros(env) | {"drone_1": value}
    with pytest.raises(ValueError, match=match):
        env.step(actions)


def test_actions_not_a_dict(env):
    with pytest.raises(TypeError, match=r"`actions` must be a dict"):
        env.step([np.zeros(2)] * 8)


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"dt": -0.1}, ValueError, r"`dt` must be a finite number > 0.0, got -0.1"),
    ({"dt": 0.3}, ValueError, r"`dt` must divide the horizon T = 10.0"),
    ({"dt": "1"}, TypeError, r"`dt` must be a number, got '1'"),
    ({"n_substeps": 0}, ValueError, r"`n_substeps` must be an int >= 1, got 0"),
    ({"render_mode": "ansi"}, ValueError, r"`render_mode` must be None or one of"),
    ({"on_collision": "bounce"}, ValueError, r"`on_collision` must be one of \['continue', "
                                             r"'terminate'\], got 'bounce'"),
    ({"action_noise": -1.0}, ValueError, r"`action_noise` must be a finite number >= 0.0"),
    ({"action_noise": float("nan")}, ValueError, r"`action_noise` must be a finite number"),
    ({"wind": [1.0, 2.0, 3.0]}, ValueError, r"`wind` must be a finite vector of shape \(2,\)"),
    ({"wind": [1.0, float("inf")]}, ValueError, r"`wind` must be a finite vector"),
    ({"wind": ["a", "b"]}, ValueError, r"`wind` must be a numeric vector of shape \(dim,\)"),
    ({"start_jitter": -0.1}, ValueError, r"`start_jitter` must be a finite number >= 0.0"),
    ({"neighbours": -1}, ValueError, r"`neighbours` must be an int >= 0, got -1"),
    ({"neighbours": 1.5}, ValueError, r"`neighbours` must be an int >= 0, got 1.5"),
    ({"max_steps": 0}, ValueError, r"`max_steps` must be an int >= 1, got 0"),
    ({"control_weight": -1}, ValueError, r"`control_weight` must be a finite number >= 0.0"),
    ({"collision_penalty": -1}, ValueError, r"`collision_penalty` must be a finite number"),
    ({"terminal_position_weight": -1}, ValueError, r"`terminal_position_weight` must be"),
    ({"terminal_velocity_weight": True}, TypeError, r"`terminal_velocity_weight` must be a "),
])
def test_bad_constructor_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        DroneSwarmEnv("room_swap", **kwargs)


def test_bad_scenario_argument():
    with pytest.raises(TypeError, match=r"`scenario` must be a Scenario, a built-in name or a "):
        DroneSwarmEnv(42)
    with pytest.raises(ValueError, match=r"scenario must be a built-in name"):
        DroneSwarmEnv("no_such_scenario")


# ----------------------------------------------------------------- semantics
def test_out_of_range_actions_are_clipped():
    e1, e2 = DroneSwarmEnv("single_obstacle"), DroneSwarmEnv("single_obstacle")
    e1.reset(seed=0)
    e2.reset(seed=0)
    r1 = e1.step({"drone_0": np.array([5.0, -1e30])})[1]
    r2 = e2.step({"drone_0": np.array([1.0, -1.0], np.float32)})[1]
    np.testing.assert_array_equal(e1.state(), e2.state())
    assert r1 == r2


def test_equal_seeds_give_equal_rollouts_and_other_seeds_differ():
    def run(seed):
        e = DroneSwarmEnv("room_swap", action_noise=0.3, start_jitter=0.02, max_steps=20)
        obs, _ = e.reset(seed=seed)
        trace = [np.concatenate(list(obs.values()))]
        while e.agents:
            obs, r, *_ = e.step(zeros(e))
            trace.append(np.concatenate(list(obs.values()) + [np.array(list(r.values()))]))
        return np.concatenate(trace), e.state()

    (a1, s1), (a2, s2), (b1, sb) = run(7), run(7), run(8)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(s1, s2)
    assert not np.array_equal(s1, sb) and not np.array_equal(a1, b1)


def test_reset_without_seed_continues_the_generator():
    e = DroneSwarmEnv("room_swap", start_jitter=0.02)
    e.reset(seed=1)
    first = e.state()
    e.reset()
    assert not np.array_equal(first, e.state())
    e.reset(seed=1)
    np.testing.assert_array_equal(first, e.state())


def test_start_jitter_stays_in_ball():
    e = DroneSwarmEnv("room_swap", n_substeps=1, start_jitter=0.01)
    e.reset(seed=3)
    d = np.linalg.norm(e.positions - e.scenario.starts, axis=-1)
    assert np.all(d <= 0.01 + 1e-7) and np.all(d > 0)


def test_state_layout_time_and_dt():
    e = DroneSwarmEnv("four_agents")
    assert e.dt == pytest.approx(10.0 / 200) and e.n_steps == 200 and e.max_steps == 200
    e.reset(seed=0)
    u = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8]], np.float32)
    for _ in range(3):
        e.step({a: u[i] for i, a in enumerate(e.agents)})
    x = e.state()
    assert x.shape == (2 * 4 * 2 + 1,) and x.dtype == np.float64
    np.testing.assert_allclose(x[:8], e.positions.ravel())
    np.testing.assert_allclose(x[8:16], e.velocities.ravel())
    assert x[-1] == pytest.approx(3 * e.dt) and e.time == pytest.approx(0.15)
    np.testing.assert_allclose(e.velocities, 3 * e.dt * u, rtol=1e-5)  # k = 0: v = u t
    assert e.state_space.shape == x.shape
    copy = e.positions
    copy[:] = 99.0
    assert not np.any(e.positions == 99.0)  # positions are copies


def test_observation_layout():
    e = DroneSwarmEnv("room_swap", neighbours=3)  # M = 8, obs_dim = 4*2 + 2 + 2*2*3 = 22
    obs, _ = e.reset(seed=0)
    s = e.scenario
    assert e.observation_space("drone_0").shape == (22,)
    o = obs["drone_0"]
    assert o.dtype == np.float32
    np.testing.assert_allclose(o[0:2], s.starts[0], atol=1e-7)
    np.testing.assert_allclose(o[2:4], 0.0)
    np.testing.assert_allclose(o[4:6], s.goals[0] - s.starts[0], atol=1e-6)
    assert o[6] == 1.0  # time remaining / T
    rel = o[7:19].reshape(3, 4)[:, :2]
    offsets = s.starts - s.starts[0]
    dist = np.sort(np.linalg.norm(offsets, axis=-1))[1:4]
    np.testing.assert_allclose(np.linalg.norm(rel, axis=-1), dist, atol=1e-6)  # nearest first
    for r in rel:  # each is a real drone's offset (ties may come in either order)
        assert np.min(np.linalg.norm(offsets - r, axis=-1)) < 1e-6
    np.testing.assert_array_equal(o[7:19].reshape(3, 4)[:, 2:], 0.0)  # all at rest
    # Drone 0 starts at (-0.5, y): the nearest wall is the left one, 0.525 - 0.5 away.
    assert o[19] == pytest.approx(0.025, abs=1e-6)
    np.testing.assert_allclose(o[20:22], [-1.0, 0.0], atol=1e-6)
    obs, *_ = e.step(zeros(e))
    assert obs["drone_0"][6] == pytest.approx(1 - 1 / 200)
    assert not np.shares_memory(obs["drone_0"], o)  # fresh arrays each step


def test_neighbours_zero_padded_for_small_swarms():
    e = DroneSwarmEnv("single_obstacle", neighbours=2)
    obs, _ = e.reset(seed=0)
    np.testing.assert_array_equal(obs["drone_0"][7:15], 0.0)
    # At (-0.5, 0.5) the left and top walls (0.025 away) are nearer than the circle.
    assert obs["drone_0"][15] == pytest.approx(0.025, abs=1e-6)
    assert tuple(obs["drone_0"][16:18].round(6)) in {(-1.0, 0.0), (0.0, 1.0)}
    for k in range(15):  # towards the circle along the diagonal, to about (-0.25, 0.25)
        obs, *_ = e.step({"drone_0": np.array([1.0, -1.0]) if k < 10 else np.zeros(2)})
    w = e.positions[0]
    assert obs["drone_0"][15] == pytest.approx(np.linalg.norm(w) - 0.2, abs=1e-5)
    np.testing.assert_allclose(obs["drone_0"][16:18], -w / np.linalg.norm(w), atol=1e-5)


def test_unbounded_clearance_reads_as_the_upper_bound():
    s = Scenario(name="free", dim=2, horizon=1.0, radius=0.1, starts=[[0.0, 0.0]],
                 goals=[[1.0, 0.0]])
    e = DroneSwarmEnv(s, neighbours=0)
    obs, infos = e.reset(seed=0)
    space = e.observation_space("drone_0")
    assert obs["drone_0"][7] == space.high[7] and np.all(obs["drone_0"][8:] == 0)
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    assert infos["drone_0"]["clearance"] == np.inf


def test_rewards_running_cost_and_terminal_penalty():
    e = DroneSwarmEnv("four_agents", max_steps=4, terminal_position_weight=2.0,
                      terminal_velocity_weight=3.0, collision_penalty=0.0)
    e.reset(seed=0)
    u = np.array([0.6, -0.8], np.float32)  # |u|^2 = 1
    c, dt = e.scenario.velocity_cost, e.dt
    v_prev, total = 0.0, 0.0
    for k in range(4):
        _, r, _, trunc, infos = e.step({a: u for a in e.agents})
        v = (k + 1) * dt  # speed along u (k = 0)
        cost = (0.5 + 0.25 * c * (v_prev**2 + v**2)) * dt
        total += cost
        expected = -cost
        if k == 3:
            g = e.scenario.goals[0]
            expected -= 2.0 * np.sum((e.positions[0] - g) ** 2) + 3.0 * v**2
        assert r["drone_0"] == pytest.approx(expected, rel=1e-5)
        assert infos["drone_0"]["running_cost"] == pytest.approx(total, rel=1e-5)
        assert infos["drone_0"]["episode_running_cost"] == pytest.approx(4 * total, rel=1e-5)
        v_prev = v
    assert all(trunc.values()) and e.agents == []
    assert e.running_cost == pytest.approx(4 * total, rel=1e-5)


def test_collision_penalty_and_infos():
    e = DroneSwarmEnv("four_agents", collision_penalty=5.0, control_weight=0.0,
                      terminal_position_weight=0.0, terminal_velocity_weight=0.0)
    e.reset(seed=0)
    push = {"drone_0": np.array([-1.0, 0.0]), "drone_1": np.zeros(2), "drone_2": np.zeros(2),
            "drone_3": np.zeros(2)}  # drone 0 starts at (-0.5, 0.5), the wall at -0.525
    for _ in range(20):
        _, r, term, _, infos = e.step(push)
    assert infos["drone_0"]["collided"] and infos["drone_0"]["clearance"] < 0
    assert r["drone_0"] == -5.0 and r["drone_1"] == 0.0 and not infos["drone_1"]["collided"]
    assert not any(term.values())  # "continue" mode keeps everyone
    assert infos["drone_1"]["goal_distance"] == pytest.approx(np.sqrt(2.0), rel=1e-6)


def test_terminate_mode_freezes_and_removes_the_drone():
    s = Scenario(name="crash", dim=2, horizon=2.0, radius=0.05, room=[[-1, 1], [-1, 1]],
                 starts=[[0.8, 0.0], [-0.5, 0.0], [-0.2, 0.0]],
                 goals=[[0.0, 0.5], [0.0, -0.5], [0.5, 0.5]],
                 start_velocities=[[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    e = DroneSwarmEnv(s, on_collision="terminate", neighbours=2, collision_penalty=7.0,
                      terminal_position_weight=1.0, terminal_velocity_weight=0.0,
                      control_weight=0.0)
    e.reset(seed=0)
    for _ in range(40):
        obs, r, term, trunc, infos = e.step(zeros(e))
        if term["drone_0"]:
            break
    assert infos["drone_0"]["collided"] and e.agents == ["drone_1", "drone_2"]
    dist2 = np.sum((e.positions[0] - s.goals[0]) ** 2)
    assert r["drone_0"] == pytest.approx(-7.0 - dist2, rel=1e-5)  # the terminal term, too
    frozen = e.positions[0]
    np.testing.assert_array_equal(e.velocities[0], 0.0)
    obs, r, term, trunc, infos = e.step(zeros(e))
    assert set(obs) == {"drone_1", "drone_2"}
    np.testing.assert_array_equal(e.positions[0], frozen)
    # drone_2's neighbours: only drone_1 is left; the second slot is zero padding.
    np.testing.assert_allclose(obs["drone_2"][7:9], s.starts[1] - s.starts[2], atol=1e-6)
    np.testing.assert_array_equal(obs["drone_2"][11:15], 0.0)


def test_wind_pushes_every_drone():
    e = DroneSwarmEnv("four_agents", wind=[0.2, -0.1])
    e.reset(seed=0)
    for _ in range(10):
        e.step(zeros(e))
    np.testing.assert_allclose(e.velocities, np.tile([0.2, -0.1], (4, 1)) * 10 * e.dt,
                               rtol=1e-5)


def test_envs_differing_in_numbers_share_one_compilation():
    a = DroneSwarmEnv("maze", max_steps=7, neighbours=3)
    b = DroneSwarmEnv(make_scenario("maze", drag=1.0), max_steps=9, neighbours=3,
                      wind=[0.1, 0.0], collision_penalty=3.0, dt=0.1)
    assert a._step_fn is b._step_fn
    for env in (a, b, a):
        env.reset(seed=0)
        env.step(zeros(env))
    assert a._step_fn._cache_size() == 1  # numbers are traced: no recompilation
    assert DroneSwarmEnv("maze", neighbours=2)._step_fn is not a._step_fn
    # ... and they still behave differently: b has drag, wind and a coarser step.
    assert not np.array_equal(a.state(), b.state())


def test_pickle_round_trip(env):
    """A clone of a stepped env has its settings and, reset, flies as the original does."""
    env.step({a: np.full(2, 0.5, np.float32) for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    assert clone.scenario.to_dict() == env.scenario.to_dict() and clone.max_steps == 5
    assert clone.options == env.options
    traces = []
    for e in (env, clone):
        e.reset(seed=3)
        rewards = [e.step({a: np.full(2, 0.3, np.float32) for a in e.agents})[1]
                   for _ in range(3)]
        traces.append((e.state(), [sorted(r.items()) for r in rewards]))
    np.testing.assert_array_equal(traces[0][0], traces[1][0])
    assert traces[0][1] == traces[1][1]
    assert traces[0][0][-1] == pytest.approx(3 * env.dt)  # it did step
