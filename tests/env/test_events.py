"""Events: they fire at the right step in all three views, change what the drones see and
how they are rewarded, random events are seeded, and every bad event is refused."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from tsymp_env import (
    AddObstacle,
    BatchedDroneSwarm,
    Box,
    Circle,
    Disable,
    DroneSwarmEnv,
    DroneSwarmGymEnv,
    EnvOptions,
    Scenario,
    Segment,
    SetGoal,
    event_from_dict,
    load_events,
    load_scenario,
    save_scenario,
)
from tsymp_env.events import check_events
from tsymp_env.schedule import fire_step

DT = 0.1  # 20 steps over T = 2


def small(**changes) -> Scenario:
    """Three drones in a 2 x 2 room: 0 and 1 swap along y = 0, 2 flies down the middle."""
    s = Scenario(name="small", dim=2, horizon=2.0, radius=0.02, room=[[-1, 1], [-1, 1]],
                 starts=[[-0.5, 0.0], [0.5, 0.0], [0.0, 0.5]],
                 goals=[[0.5, 0.0], [-0.5, 0.0], [0.0, -0.5]])
    return s.replace(**changes) if changes else s


ALL_THREE = (AddObstacle(time=0.5, obstacle=Circle(center=[0.0, 0.25], radius=0.05)),
             SetGoal(time=1.0, agent=1, goal=[-0.3, 0.3]),
             Disable(time=1.5, agent=2))


def controls(n_steps=20, m=3, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n_steps, m, 2)).astype(np.float32)


def expected_version(step):
    return sum(step >= fire_step(e.time, DT) for e in ALL_THREE)


# --------------------------------------------------------------- firing rule
@pytest.mark.parametrize(("time", "dt", "step"), [
    (0.0, 0.1, 0), (0.5, 0.1, 5), (0.5 + 1e-10, 0.1, 5), (0.5 + 1e-6, 0.1, 6),
    (0.3, 0.1, 3), (0.05, 0.1, 1), (2.0, 0.1, 20), (1 / 3, 0.05, 7)])
def test_fire_step_is_the_first_step_reaching_the_time(time, dt, step):
    k = fire_step(time, dt)
    assert k == step
    assert k * dt >= time - 1e-9 and (k == 0 or (k - 1) * dt < time - 1e-9)


def test_the_three_views_fire_events_at_the_same_step_with_the_same_states_and_rewards():
    u = controls()
    env = DroneSwarmEnv(small(), dt=DT, events=ALL_THREE)
    env.reset(seed=0)
    pz_w, pz_r, pz_v = [], [], []
    for k in range(20):
        _, rewards, _, _, infos = env.step({a: u[k, env.agent_name_mapping[a]]
                                            for a in env.agents})
        pz_w.append(env.positions)
        pz_r.append([rewards.get(f"drone_{i}", 0.0) for i in range(3)])
        pz_v.append(next(iter(infos.values()))["world_version"])
        if k + 1 == 15:  # drone 2 is disabled at t = 1.5: its last info says so
            assert infos["drone_2"]["disabled"] and "drone_2" not in env.agents
    gym = DroneSwarmGymEnv(small(), dt=DT, events=ALL_THREE)
    gym.reset(seed=0)
    gym_w, gym_r, gym_v = [], [], []
    for k in range(20):
        _, reward, _, _, info = gym.step(u[k].reshape(-1))  # max_acceleration is 1
        gym_w.append(gym.env.positions)
        gym_r.append(reward)
        gym_v.append(info["world_version"])
    batch = BatchedDroneSwarm(small(), n_envs=1, dt=DT, events=ALL_THREE)
    states, _ = batch.reset(jax.random.key(0))
    b_w, b_r, b_v = [], [], []
    for k in range(20):
        states, out = batch.step(states, u[k][None])
        b_w.append(np.asarray(states.positions[0], np.float64))
        b_r.append(np.asarray(out.reward[0], np.float64))
        b_v.append(int(states.version[0]))
    expected = [expected_version(k + 1) for k in range(20)]
    assert pz_v == gym_v == b_v == expected
    np.testing.assert_array_equal(np.array(pz_w), np.array(gym_w))
    np.testing.assert_allclose(np.array(b_w), np.array(pz_w), atol=1e-6)
    np.testing.assert_allclose(np.sum(pz_r, axis=1), gym_r, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.array(b_r), np.array(pz_r), rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------- what the drones see
def test_an_obstacle_event_enters_the_observation_and_the_world():
    circle = Circle(center=[-0.3, 0.0], radius=0.05)  # ahead of drone 0 (at rest at -0.5)
    env = DroneSwarmEnv(small(), dt=DT, events=[AddObstacle(time=0.3, obstacle=circle)])
    plain = DroneSwarmEnv(small(), dt=DT)
    obs, _ = env.reset(seed=0)
    ref, _ = plain.reset(seed=0)
    od = env._core.obs_dim
    col = 3 * 2 + 1 + 2 * 2 * env.options.neighbours  # the nearest-obstacle clearance
    assert od == col + 3
    for k in range(1, 6):
        obs, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        ref, *_ = plain.step({a: np.zeros(2, np.float32) for a in plain.agents})
        world = env.world()
        if k < 3:
            np.testing.assert_array_equal(obs["drone_0"], ref["drone_0"])
            assert world.obstacles == () and world.version == 0
        else:
            expected = 0.2 - 0.05 - 0.02  # |w - c| - R - r, less than the wall's 0.48
            assert obs["drone_0"][col] == pytest.approx(expected, abs=1e-6)
            np.testing.assert_allclose(obs["drone_0"][col + 1:col + 3], [1.0, 0.0], atol=1e-6)
            assert world.obstacles == (circle,) and world.version == 1
            assert ref["drone_0"][col] > 0.4  # without the event: the wall


def test_a_goal_change_moves_the_goal_features_and_the_terminal_reward():
    new = np.array([-0.3, 0.3])
    env = DroneSwarmEnv(small(), dt=DT, events=[SetGoal(time=1.0, agent=1, goal=new)])
    env.reset(seed=0)
    w1 = small().starts[1]  # zero controls, no wind: every drone stays at its start
    while env.agents:
        obs, rewards, _, truncations, infos = env.step(
            {a: np.zeros(2, np.float32) for a in env.agents})
        goal = new if env.time >= 1.0 - 1e-9 else small().goals[1]
        np.testing.assert_allclose(obs["drone_1"][4:6], goal - w1, atol=1e-6)
        assert infos["drone_1"]["goal_distance"] == pytest.approx(np.linalg.norm(goal - w1),
                                                                  abs=1e-6)
    assert truncations["drone_1"]
    # Terminal penalty: 10 |w - g|^2 + 1 |v - v_g|^2 with the goal current at T.
    assert rewards["drone_1"] == pytest.approx(-10.0 * np.sum((w1 - new) ** 2), rel=1e-6)
    assert rewards["drone_0"] == pytest.approx(-10.0 * 1.0**2, rel=1e-6)
    np.testing.assert_array_equal(env.world().goals[1], new)


def test_a_goal_change_to_the_same_goal_changes_nothing_but_the_version():
    same = SetGoal(time=0.7, agent=0, goal=small().goals[0])
    u = controls()
    runs = []
    for events in ((), (same,)):
        env = DroneSwarmEnv(small(), dt=DT, events=events)
        obs, _ = env.reset(seed=0)
        rows = []
        for k in range(20):
            obs, r, *_ = env.step({a: u[k, i] for i, a in enumerate(env.agents)})
            rows.append(np.concatenate([np.ravel(list(obs.values())), list(r.values())]))
        runs.append((np.array(rows), env.world().version))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert (runs[0][1], runs[1][1]) == (0, 1)


def test_a_disabled_drone_stops_leaves_and_blocks():
    s = small(starts=[[-0.2, 0.0], [0.5, 0.0], [0.0, 0.5]])
    env = DroneSwarmEnv(s, dt=DT, events=[Disable(time=0.2, agent=1)])
    env.reset(seed=0)
    push = {"drone_0": np.array([1.0, 0.0], np.float32)}  # drone 0 accelerates at drone 1
    collided_at = None
    for k in range(1, 21):
        actions = {a: push.get(a, np.array([0.0, 0.3], np.float32)) for a in env.agents}
        _, rewards, terminations, _, infos = env.step(actions)
        if k == 2:
            assert terminations["drone_1"] and infos["drone_1"]["disabled"]
            assert rewards["drone_1"] == 0.0  # no terminal penalty
            stopped = env.positions[1]
            assert np.all(env.velocities[1] == 0.0)
        if k > 2:
            assert "drone_1" not in env.agents and "drone_1" not in infos
            np.testing.assert_array_equal(env.positions[1], stopped)  # it does not move
            if infos["drone_0"]["collided"] and collided_at is None:
                collided_at = k
    # Drone 0 (x = -0.2 + t^2 / 2, y = 0) touches drone 1 when |w_0 - w_1| = 2 r.
    x_hit = stopped[0] - np.sqrt(0.04**2 - stopped[1] ** 2)
    t_hit = np.sqrt(2 * (x_hit + 0.2))
    assert collided_at == int(np.ceil(t_hit / DT))
    world = env.world()
    assert world.disabled.tolist() == [False, True, False] and world.live_agents.tolist() == [0, 2]


def test_a_disabled_drone_is_a_neighbour_with_zero_velocity():
    env = DroneSwarmEnv(small(), dt=DT, neighbours=2, events=[Disable(time=0.1, agent=2)])
    env.reset(seed=0)
    obs, *_ = env.step({a: np.array([0.3, -0.2], np.float32) for a in env.agents})
    w = env.positions
    o = obs["drone_0"]  # neighbours of drone 0: drone 2 (nearer) then drone 1
    np.testing.assert_allclose(o[7:9], w[2] - w[0], atol=1e-6)
    np.testing.assert_allclose(o[9:11], -env.velocities[0], atol=1e-6)  # v_2 = 0


def test_world_from_now_is_the_remaining_problem():
    env = DroneSwarmEnv(small(), dt=DT, events=[Disable(time=0.5, agent=2), *ALL_THREE[:2]])
    env.reset(seed=0)
    for _ in range(10):
        env.step({a: np.array([0.1, 0.0], np.float32) for a in env.agents})
    world = env.world()
    problem = world.from_now()
    assert problem.horizon == pytest.approx(1.0) and problem.n_agents == 2
    np.testing.assert_array_equal(problem.starts, world.positions[[0, 1]])
    np.testing.assert_array_equal(problem.goals[1], [-0.3, 0.3])
    wreck = problem.obstacles[-1]
    assert isinstance(wreck, Circle) and wreck.radius == 0.02
    np.testing.assert_array_equal(wreck.center, world.positions[2])
    assert len(problem.obstacles) == 2 and problem.events == ()


def test_world_from_now_refuses_when_no_time_remains():
    env = DroneSwarmEnv(small(), dt=DT)
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    with pytest.raises(ValueError, match="no time remains"):
        env.world().from_now()
    env = DroneSwarmEnv(small(), dt=DT, events=[Disable(time=0, agent=i) for i in range(3)])
    env.reset(seed=0)
    assert env.agents == [] and env.world().version == 3
    with pytest.raises(ValueError, match="no live drone"):
        env.world().from_now()


# --------------------------------------------------------------- random events
RANDOM = {"random_obstacles": 2, "random_goal_changes": 2, "random_failures": 1}


def drawn(seed, **kwargs):
    env = DroneSwarmEnv(small(), dt=DT, **(RANDOM | kwargs))
    env.reset(seed=seed)
    return [e.to_dict() for e in env.world().events], env


@pytest.mark.parametrize("seed", [0, 1])
def test_random_events_are_seeded(seed):
    first, env = drawn(seed)
    again, _ = drawn(seed)
    other, _ = drawn(seed + 10)
    assert first == again and first != other
    env.reset(seed=seed)
    assert [e.to_dict() for e in env.world().events] == first
    kinds = sorted(e["type"] for e in first)
    assert kinds.count("disable") == 1 and len(first) <= 5
    lo, hi = RANDOM and (0.25 * 2.0, 0.75 * 2.0)
    assert all(lo - 1e-9 <= e["time"] <= hi + 1e-9 for e in first)


def test_envs_of_one_scenario_share_one_compiled_draw():
    _, a = drawn(0)
    _, b = drawn(0)
    assert a._draw is b._draw  # a new env compiles no new draw (it took seconds per env)
    _, c = drawn(0, random_obstacles=1)
    assert c._draw is not a._draw  # other settings: another program


def test_random_goals_are_free_and_random_obstacles_appear_clear_of_the_drones():
    for seed in range(4):
        _, env = drawn(seed, random_failures=0)
        events = env.world().events
        for e in events:
            if isinstance(e, SetGoal):
                assert np.all(np.abs(e.goal) <= 1 - 0.04)
        fires = {fire_step(e.time, DT): e for e in events if isinstance(e, AddObstacle)}
        while env.agents:
            env.step({a: np.zeros(2, np.float32) for a in env.agents})
            e = fires.get(env.world().step)
            if e is not None and e.obstacle in env.world().obstacles:
                gap = np.linalg.norm(env.positions - e.obstacle.center, axis=-1)
                assert np.all(gap - e.obstacle.radius - 0.02 >= 0)


def test_random_events_in_the_batched_core_follow_the_key():
    batch = BatchedDroneSwarm(small(), n_envs=4, dt=DT, **RANDOM)
    a = batch.rollout(jax.random.key(0), policy=batch.zero_policy)
    b = batch.rollout(jax.random.key(0), policy=batch.zero_policy)
    c = batch.rollout(jax.random.key(1), policy=batch.zero_policy)
    ev = [np.asarray(r.final.events.circle_steps) for r in (a, b, c)]
    np.testing.assert_array_equal(ev[0], ev[1])
    assert not np.array_equal(ev[0], ev[2])
    assert len({tuple(row) for row in ev[0]}) > 1  # the copies draw different events
    assert np.all(np.asarray(a.final.disabled).sum(-1) == 1)  # one failure per copy


# --------------------------------------------------------------- files and checkers
def test_scenario_file_round_trip_with_events(tmp_path):
    s = small(events=(*ALL_THREE, AddObstacle(time=1.2, obstacle=Box(low=[0.6, 0.6],
                                                                        high=[0.7, 0.8]))))
    path = tmp_path / "s.json"
    save_scenario(s, path)
    data = json.loads(path.read_text())
    assert [e["type"] for e in data["events"]] == ["add_obstacle", "set_goal", "add_obstacle",
                                                   "disable"]  # ordered by time
    back = load_scenario(path)
    assert back.to_dict() == s.to_dict()
    assert "events" not in small().to_dict()  # files without events are unchanged
    (tmp_path / "e.json").write_text(json.dumps(data["events"]))
    assert [e.to_dict() for e in load_events(tmp_path / "e.json")] == data["events"]


def test_scenario_events_and_option_events_add_up():
    env = DroneSwarmEnv(small(events=ALL_THREE[:1]), dt=DT, events=ALL_THREE[1:])
    env.reset(seed=0)
    assert [type(e).__name__ for e in env.world().events] == ["AddObstacle", "SetGoal",
                                                             "Disable"]


@pytest.mark.parametrize("kwargs", [{"events": ALL_THREE}, RANDOM])
def test_ecosystem_checkers_pass_with_events(kwargs):
    parallel_api_test(DroneSwarmEnv(small(), dt=DT, **kwargs), num_cycles=25)
    check_env(DroneSwarmGymEnv(small(), dt=DT, **kwargs), skip_render_check=True)


# --------------------------------------------------------------- bad events
def obstacle_dict(center=(0.0, 0.0)):
    return {"type": "circle", "center": list(center), "radius": 0.05}


@pytest.mark.parametrize(("data", "error", "match"), [
    ({"time": 1, "type": "teleport"}, ValueError, r"`event.type` must be one of .*teleport"),
    ([1, 2], ValueError, "must be an object with a `type`"),
    ({"time": 1, "type": "disable"}, ValueError, r"must have the keys \['agent', 'time'\]"),
    ({"time": 1, "type": "disable", "agent": 0, "x": 1}, ValueError, "got \\['agent', 'time', 'x'"),
    ({"time": -1, "type": "disable", "agent": 0}, ValueError, r"`disable.time` must be .*>= 0"),
    ({"time": "a", "type": "disable", "agent": 0}, TypeError, "`disable.time` must be a number"),
    ({"time": 1, "type": "disable", "agent": -1}, ValueError, "`disable.agent` must be an int"),
    ({"time": 1, "type": "set_goal", "agent": 0, "goal": [1, 2, 3, 4]}, ValueError,
     "2 or 3 components"),
    ({"time": 1, "type": "set_goal", "agent": 0, "goal": [0, 0], "goal_velocity": [1]},
     ValueError, r"goal_velocity` must have shape \(2\)"),
    ({"time": 1, "type": "add_obstacle", "obstacle": {"type": "blob"}}, ValueError,
     "obstacle.type` must be one of"),
])
def test_bad_event_objects_are_refused(data, error, match):
    with pytest.raises(error, match=match):
        event_from_dict(data)


def test_bad_event_types_are_refused():
    with pytest.raises(TypeError, match="`add_obstacle.obstacle` must be a Circle"):
        AddObstacle(time=0.0, obstacle="circle")
    with pytest.raises(TypeError, match=r"`events\[1\]` must be an AddObstacle"):
        EnvOptions(events=[ALL_THREE[0], 5])
    with pytest.raises(TypeError, match="`events` must be a sequence of events"):
        EnvOptions(events="disable")
    with pytest.raises(TypeError, match="`events` must be a sequence"):
        check_events(ALL_THREE[0], small())


@pytest.mark.parametrize(("event", "match"), [
    (Disable(time=2.5, agent=0), r"`events\[0\].time` \(Disable\) must lie in \[0, T\] = "
                                 r"\[0, 2\], got 2.5"),
    (Disable(time=1.0, agent=3), r"`events\[0\].agent` \(Disable\) must be a drone index in "
                                 r"\[0, 2\], got 3"),
    (SetGoal(time=1.0, agent=5, goal=[0, 0]), r"`events\[0\].agent` \(SetGoal\)"),
    (SetGoal(time=1.0, agent=0, goal=[0, 0, 0]), r"`events\[0\].goal` must have shape \(2,\)"),
    (SetGoal(time=1.0, agent=0, goal=[0.99, 0]), r"`events\[0\].goal` = \[0.99, 0.0\] of "
                                                 r"drone 0 overlaps a wall"),
    (AddObstacle(time=0.0, obstacle=Circle(center=[0.5, 0.02], radius=0.05)),
     r"`events\[0\].obstacle` appears at t = 0 on top of drone 1: it overlaps `starts\[1\]`"),
    (AddObstacle(time=0.0, obstacle=Circle(center=[0.0, -0.5], radius=0.05)),
     r"overlaps `goals\[2\]`"),
    (AddObstacle(time=1.0, obstacle=Segment(start=[0, 0, 0], end=[1, 1, 1], half_width=0.1)),
     r"`events\[0\].obstacle` must be 2-D like the scenario, got 3-D"),
])
def test_events_that_do_not_fit_the_scenario_are_refused(event, match):
    with pytest.raises(ValueError, match=match):
        small(events=(event,))
    with pytest.raises(ValueError, match=match):  # also as the env option
        DroneSwarmEnv(small(), dt=DT, events=(event,))


def test_a_goal_inside_a_static_obstacle_and_a_double_failure_are_refused():
    s = small(obstacles=(Circle(center=[0.3, 0.5], radius=0.1),))
    with pytest.raises(ValueError, match=r"`events\[0\].goal` = .* overlaps a static obstacle"):
        s.replace(events=(SetGoal(time=1, agent=0, goal=[0.3, 0.45]),))
    with pytest.raises(ValueError, match=r"`events\[1\]` disables drone 0 again .*events\[0\]"):
        small(events=(Disable(time=1, agent=0), Disable(time=1.5, agent=0)))


def test_an_obstacle_appearing_on_a_live_drone_is_refused_at_its_step():
    on_drone_2 = AddObstacle(time=0.3, obstacle=Circle(center=[0.0, 0.5], radius=0.05))
    env = DroneSwarmEnv(small(), dt=DT, events=[ALL_THREE[1], on_drone_2])
    env.reset(seed=0)
    zeros = {a: np.zeros(2, np.float32) for a in env.agents}
    env.step(zeros)
    env.step(zeros)
    with pytest.raises(ValueError, match=r"events\[0\] \(circle obstacle at t = 0.3\) would "
                                         r"appear on top of drone_2 at t = 0.3"):
        env.step(zeros)


def test_bad_files_and_random_options_are_refused(tmp_path):
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="bad.json: not valid JSON"):
        load_events(tmp_path / "bad.json")
    (tmp_path / "obj.json").write_text('{"time": 1}')
    with pytest.raises(ValueError, match="must be a JSON list of events"):
        load_events(tmp_path / "obj.json")
    (tmp_path / "one.json").write_text('[{"time": 1, "type": "x"}]')
    with pytest.raises(ValueError, match=r"one.json: .*`events\[0\].type` must be one of"):
        load_events(tmp_path / "one.json")
    with pytest.raises(ValueError, match="`random_event_window` must satisfy"):
        EnvOptions(random_event_window=(0.8, 0.2))
    with pytest.raises(ValueError, match="`random_event_window` must be two fractions"):
        EnvOptions(random_event_window=0.5)
    with pytest.raises(ValueError, match="`random_obstacles` must be an int >= 0"):
        EnvOptions(random_obstacles=-1)
    with pytest.raises(ValueError, match="`random_obstacle_radius` must be"):
        EnvOptions(random_obstacle_radius=0.0)
    with pytest.raises(ValueError, match=r"`random_failures` must be at most the number of "
                                         r"drones \(3\), got 4"):
        DroneSwarmEnv(small(), random_failures=4)
