"""Fast re-planning: one compiled program, the window network, the latency delay, saved params."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from plan_helpers import CubicPlanner, RecordingCubic, cubic_plan, parallel_lanes

from planners.evaluation.rollout import rollout
from planners.plan import load_plan, load_plan_params, save_plan
from planners.policies.network_replanner import TSympOCNetReplanner, restrict_params
from planners.policies.replan_program import (
    ObstacleCapacity,
    latent_by_steps,
    pad_geometry,
    window_trajectory,
)
from planners.policies.replanning import ReplanningPolicy
from planners.problem import ControlProblem
from planners.tsympocnet import network
from planners.tsympocnet.latent import interpolate_latent, solve_latent
from planners.tsympocnet.presets import preset
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.scenario import Box, Circle

pytestmark = pytest.mark.usefixtures("jax_compile_cache")

TINY = preset("fast").replace(hidden=8, n_modules=2, n_times=20, latent_grid=64, stages=1,
                              adam_steps=5, lbfgs_steps=0, eps0=1e-4, l0=1e-3, chunk=5)


def _random_params(n: int, seed: int = 0, scale: float = 1.0) -> network.TLSympNetParams:
    params = network.init_tl_sympnet(jax.random.PRNGKey(seed), n, n_modules=2, hidden=8)
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), 3)
    K = params.K + scale * 0.3 * jax.random.normal(keys[0], params.K.shape)
    b = 0.1 * scale * jax.random.normal(keys[1], params.b.shape)
    last = params.mlp.biases[-1] + scale * jax.random.normal(keys[2], params.mlp.biases[-1].shape)
    mlp = params.mlp._replace(biases=params.mlp.biases[:-1] + (last,))
    return params._replace(K=K, b=b, mlp=mlp)


def _sub(scenario, t, **changes):
    """The scenario from the cubic plan's state at time t over the remaining horizon."""
    plan = cubic_plan(scenario, 1001)
    j = int(round(t / scenario.horizon * 1000))
    return scenario.replace(starts=plan.positions[j], start_velocities=plan.velocities[j],
                            horizon=scenario.horizon - t, **changes)


def test_latent_by_steps_equals_the_exponential_of_every_grid_point():
    with jax.enable_x64(True):
        for c in (0.0, 1.5):
            s = parallel_lanes(3).replace(velocity_cost=c,
                                          start_velocities=[[0.1, 0.0], [0.0, -0.2], [0.05, 0.1]])
            problem = ControlProblem.from_scenario(s.replace(horizon=6.3))
            a, b = solve_latent(problem, 257, jnp.float64), latent_by_steps(problem, 257,
                                                                           jnp.float64)
            np.testing.assert_allclose(np.asarray(b.z), np.asarray(a.z), atol=1e-10)
            np.testing.assert_allclose(np.asarray(b.zdot), np.asarray(a.zdot), atol=1e-10)


@pytest.mark.slow
def test_the_window_network_keeps_the_boundary_states_and_their_rates():
    """x(0), x(T_r) are the latent's boundary states, and so are x'(0), x'(T_r): the
    re-plan leaves the current state with the drones' current velocity (no kink where
    the new plan takes over), while inside the window the network bends the path."""
    s = parallel_lanes(2)
    n = s.state_dim
    params = _random_params(n, scale=30.0)
    with jax.enable_x64(True):
        params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), params)
        window_fn = jax.jit(window_trajectory, static_argnums=(5, 6))
        for t0 in (0.0, 3.7):
            sub = _sub(s, t0)
            late = solve_latent(ControlProblem.from_scenario(sub), 200, jnp.float64)
            s_ = jnp.asarray([0.0, 0.5 * sub.horizon, sub.horizon])
            x, _, xdot, _ = (np.asarray(a) for a in window_fn(
                params, late, s_, jnp.asarray(sub.horizon), jnp.asarray(t0), s.horizon,
                "swish"))
            z, zdot = (np.asarray(a) for a in interpolate_latent(late, s_, sub.horizon))
            np.testing.assert_allclose(x[[0, 2]], z[[0, 2], :n], atol=1e-12)
            np.testing.assert_allclose(xdot[[0, 2]], zdot[[0, 2], :n], atol=1e-10)
            assert np.abs(x[1] - z[1, :n]).max() > 1e-6  # bent inside


@pytest.mark.parametrize("kind", ["max", "sum"])
def test_padding_obstacles_changes_no_penalty(kind):
    s = parallel_lanes(3).replace(obstacles=(Circle(center=[0.0, 0.15], radius=0.05),))
    problem = ControlProblem.from_scenario(s, penalty_kind=kind, cutoff=0.1)
    padded = ControlProblem(**{**problem.__dict__, "geometry": pad_geometry(
        s.geometry(), ObstacleCapacity(3, 2, 2), s.dim)})
    assert padded.geometry.circle_radii.shape == (3,) and padded.geometry.box_lows.shape == (2, 2)
    rng = np.random.default_rng(0)
    x = jnp.asarray(np.concatenate([rng.uniform(-0.5, 0.5, (8, 6)), rng.normal(0, 0.1, (8, 6))],
                                   axis=1))
    for l in (1e-3, 0.05):
        got = jax.jit(jax.vmap(lambda x_, l=l: padded.penalty(x_, 1e-4, l)))(x)
        want = jax.jit(jax.vmap(lambda x_, l=l: problem.penalty(x_, 1e-4, l)))(x)
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6, atol=0)
        assert np.asarray(want).max() > 0  # some states are close enough to be penalised
    with pytest.raises(ValueError, match="holds 1 circles, more than the capacity 0"):
        pad_geometry(s.geometry(), ObstacleCapacity(0, 0, 0), s.dim)


@pytest.mark.slow  # about 15 s (one compilation of the re-plan program)
def test_the_replan_program_compiles_once_for_every_remaining_horizon():
    s = parallel_lanes(2)
    planner = TSympOCNetReplanner(s, TINY)
    params = planner.initial_params(2)
    horizons = []
    for t, changes in ((0.0, {}), (2.5, {}), (4.1, {"goals": [[0.4, -0.25], [0.3, 0.3]]}),
                       (6.35, {"obstacles": (Circle(center=[0.0, 0.1], radius=0.03),)}),
                       (8.9, {"obstacles": (Circle(center=[0.2, 0.0], radius=0.02),
                                            Circle(center=[0.2, 0.2], radius=0.02))})):
        sub = _sub(s, t, **changes)
        plan, params = planner.plan(sub, params)
        horizons.append(plan.times[-1])
        np.testing.assert_allclose(plan.positions[0], sub.starts, atol=1e-5)
        np.testing.assert_allclose(plan.positions[-1], sub.goals, atol=1e-5)
    np.testing.assert_allclose(horizons, [10.0, 7.5, 5.9, 3.65, 1.1], atol=1e-9)
    assert planner.n_traces == 1  # five horizons, new goals, new obstacles: one program


@pytest.mark.slow  # about 30 s (two compilations)
def test_a_run_of_fewer_steps_equals_a_program_of_that_many_steps():
    """The step count is a traced loop bound: 3 steps of the 5-step program are the
    3-step program's result (to float32 rounding: two programs compile differently), and
    5, 3 and 1 steps share one compilation."""
    s = parallel_lanes(2)
    sub = _sub(s, 2.5, obstacles=(Circle(center=[0.0, 0.1], radius=0.03),))
    most, three = TSympOCNetReplanner(s, TINY), TSympOCNetReplanner(
        s, TINY.replace(adam_steps=3, chunk=3))
    params = most.initial_params(2)
    got = {n: most._run(sub, params, n) for n in (3, 5, 1)}  # 3 first: the same PRNG key
    want = three._run(sub, params, 3)
    assert most.n_traces == 1 and three.n_traces == 1
    assert got[3][0].meta.metric("steps") == 3
    for a, b in zip(jax.tree_util.tree_leaves(got[3][1]), jax.tree_util.tree_leaves(want[1])):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(got[3][0].positions, want[0].positions, rtol=0, atol=1e-5)
    moved = [np.abs(np.asarray(got[n][1].K) - np.asarray(params.K)).max() for n in (1, 3, 5)]
    assert 0 < moved[0] < moved[1] < moved[2]  # more steps move the parameters further
    with pytest.raises(ValueError, match="steps"):
        most.program(2).inputs(sub, most.capacity, 1e-4, 1e-3, jax.random.PRNGKey(0), steps=6)


class _Clock:
    """A fake perf_counter that a fake re-plan advances by 50 ms + 4 ms per step."""

    def __init__(self, spike_at: int | None = None):
        self.now, self.runs, self.spike_at = 0.0, [], spike_at

    def __call__(self):
        return self.now

    def run(self, scenario, warm_start, steps):
        self.now += 0.05 + 0.004 * steps
        if len(self.runs) == self.spike_at:  # a moment of load: this call takes 1 s more
            self.now += 1.0
        self.runs.append(steps)
        return None, warm_start


@pytest.mark.parametrize("budget, steps, spike_at", [
    (0.35, 75, None), (0.01, 10, None), (10.0, 100, None),
    (0.35, 75, 1), (0.35, 75, 2), (0.35, 75, 6),  # one slow timed call changes nothing
])
def test_a_latency_budget_runs_the_steps_that_fit(monkeypatch, budget, steps, spike_at):
    import planners.policies.network_replanner as nr

    s = parallel_lanes(2)
    planner = TSympOCNetReplanner(s, TINY.replace(adam_steps=100, chunk=100),
                                  latency_budget=budget)
    clock = _Clock(spike_at)
    monkeypatch.setattr(nr.time, "perf_counter", clock)
    monkeypatch.setattr(planner, "_run", clock.run)
    planner.plan(s)  # calibrates first: a compiling run, then 3 x (100 and 25 steps) timed
    assert clock.runs == [100] + [100, 25] * 3 + [steps]
    assert planner.step_seconds == pytest.approx(0.004) and planner.fixed_seconds == (
        pytest.approx(0.05))
    assert planner.budget_steps == planner.steps == steps  # (0.35 - 0.05) / 0.004 = 75
    planner.plan(s)
    assert clock.runs[-1] == steps and len(clock.runs) == 9  # calibrated once
    assert planner.calls == 0  # the fake runs do not count; calibration keeps the counter


def test_the_command_line_latency_budget_is_none_or_positive_seconds():
    import argparse

    from planners.policies.replanners import parse_latency_budget

    assert parse_latency_budget("none") is None and parse_latency_budget("None") is None
    assert parse_latency_budget("0.25") == 0.25
    for text in ("0", "-1", "nan", "inf", "fast"):
        with pytest.raises(argparse.ArgumentTypeError, match=f"got '{text}'"):
            parse_latency_budget(text)


@pytest.mark.parametrize("budget", [0.0, -1.0, float("nan")])
def test_a_bad_latency_budget_is_refused(budget):
    with pytest.raises(ValueError, match="latency_budget"):
        TSympOCNetReplanner(parallel_lanes(2), TINY, latency_budget=budget)
    with pytest.raises(ValueError, match="calibrate needs a `latency_budget`"):
        TSympOCNetReplanner(parallel_lanes(2), TINY).calibrate(parallel_lanes(2))


@pytest.mark.slow
def test_the_obstacle_capacity_grows_with_one_compilation():
    s = parallel_lanes(2)
    planner = TSympOCNetReplanner(s, TINY)
    params = planner.initial_params(2)
    planner.plan(_sub(s, 1.0), params)
    traces = planner.n_traces
    # More circles than the capacity (2 extra) or a new kind: the capacity grows, once.
    many = tuple(Circle(center=[0.1 * i - 0.1, -0.2], radius=0.01) for i in range(3))
    planner.plan(_sub(s, 5.0, obstacles=many), params)
    planner.plan(_sub(s, 6.0, obstacles=many[:1]), params)
    assert planner.n_traces == traces + 1 and planner.capacity == ObstacleCapacity(3, 0, 0)
    planner.plan(_sub(s, 6.0, obstacles=(Box(low=[-0.1, -0.5], high=[0.1, -0.45]),)), params)
    assert planner.n_traces == traces + 2


@pytest.mark.slow
def test_prepare_compiles_the_drone_counts_ahead_and_restricts_the_warm_start():
    s = parallel_lanes(2)
    planner = TSympOCNetReplanner(s, TINY, prepare_failures=1)
    params = planner.initial_params(2)
    planner.prepare(s, params)
    assert len(planner._programs) == 2 and planner.calls == 0  # 2 drones and 1 drone
    traces = planner.n_traces
    sub = _sub(s, 3.0)
    one = sub.replace(starts=sub.starts[[1]], start_velocities=sub.start_velocities[[1]],
                      goals=sub.goals[[1]], goal_velocities=sub.goal_velocities[[1]])
    with pytest.raises(ValueError, match="restrict it with restrict_warm_start"):
        planner.plan(one, params)
    plan, _ = planner.plan(one, planner.restrict_warm_start(params, [1], 2))
    assert plan.positions.shape == (201, 1, 2)
    assert planner.n_traces == traces  # compiled ahead: no compilation after the failure


@pytest.mark.slow
def test_restricted_params_are_the_network_on_the_kept_drones():
    m, d = 3, 2
    keep = [0, 2]
    rng = np.random.default_rng(1)
    y, q = rng.normal(size=(5, 2 * m * d)), rng.normal(size=(5, 2 * m * d))
    cols = np.array([b * m * d + i * d + k for b in (0, 1) for i in keep for k in range(d)])
    gone = np.setdiff1d(np.arange(2 * m * d), cols)
    y[:, gone], q[:, gone] = 0.0, 0.0  # the removed drones' coordinates at zero
    apply = jax.jit(network.apply, static_argnums=(4,))
    params = _random_params(2 * m * d, seed=3)
    small = restrict_params(params, keep, m, d)
    t = jnp.linspace(0.5, 9.5, 5)
    x_full, p_full = apply(params, jnp.asarray(y), jnp.asarray(q), t, 10.0)
    x_small, p_small = apply(small, jnp.asarray(y[:, cols]), jnp.asarray(q[:, cols]), t, 10.0)
    # float32: the restricted products sum fewer (zero) terms, so round-off differs a little
    np.testing.assert_allclose(np.asarray(x_small), np.asarray(x_full)[:, cols], atol=1e-4)
    np.testing.assert_allclose(np.asarray(p_small), np.asarray(p_full)[:, cols], atol=1e-4)
    assert np.abs(np.asarray(x_full)[:, cols] - y[:, cols]).max() > 1e-3  # 10x the tolerance
    with pytest.raises(ValueError, match="`keep` must index drones 0..2"):
        restrict_params(params, [3], m, d)
    with pytest.raises(ValueError, match="expected 2 M dim = 8 for M = 2"):
        restrict_params(params, [0], 2, d)


class _Marked(CubicPlanner):
    """The cubic plan with a control offset along x, so the flown plan is recognisable."""

    def plan(self, scenario, warm_start=None):
        plan, warm = super().plan(scenario, warm_start)
        return plan._replace(controls=plan.controls + np.array([0.05, 0.0])), warm


@pytest.mark.parametrize("latency, delay", [(0.0, 0), (0.26, 6), (0.5, 10), (1e-4, 1)])
def test_a_replan_flies_only_after_its_latency(latency, delay):
    env = DroneSwarmEnv(parallel_lanes(2))  # dt = 0.05
    plan = cubic_plan(env.scenario, 501)
    policy = ReplanningPolicy(_Marked(), plan=plan, env=env, every=40, latency=latency,
                              q_position=0.0, q_velocity=0.0, terminal_scale=0.0)
    flown = rollout(policy, env, seed=0)
    assert policy.stats["replan_steps"][:2] == [40, 80]
    assert policy.stats["replan_delays"][:2] == [delay, delay]
    assert policy.stats["replan_latencies"][0] == latency
    assert policy.stats["replan_budgets"][0] == pytest.approx(40 * 0.05)
    # Without feedback the control is the flown plan's feed-forward: +0.05 from the switch on.
    offset = flown.controls[:, 0, 0] - cubic_plan(env.scenario, 201).controls[:, 0, 0]
    assert np.abs(offset[:40 + delay]).max() < 5e-3
    first_switch = int(np.argmax(offset[:60] > 0.025))
    assert first_switch == 40 + delay


class _SlowCubic(CubicPlanner):
    """The cubic planner, 0.12 s of wall-clock time per re-plan."""

    def plan(self, scenario, warm_start=None):
        import time

        time.sleep(0.12)
        return super().plan(scenario, warm_start)


def test_measured_latency_is_the_wall_clock_time_of_the_replan():
    env = DroneSwarmEnv(parallel_lanes(2))
    policy = ReplanningPolicy(_SlowCubic(), plan=cubic_plan(env.scenario, 501), env=env, every=80)
    rollout(policy, env, seed=0)
    latencies = policy.stats["replan_latencies"]
    assert len(latencies) == 2 and all(0.12 <= v < 2.0 for v in latencies)
    # The first re-plan expects no latency (nothing measured yet, no `prepare` to time);
    # the second expects 1.25 times the first, and flies after the longer of the two.
    ahead = policy.stats["replan_lookaheads"]
    assert ahead == [0, int(np.ceil(1.25 * latencies[0] / 0.05 - 1e-9))]
    assert policy.stats["replan_delays"] == [max(a, int(np.ceil(v / 0.05 - 1e-9)))
                                            for a, v in zip(ahead, latencies)]
    assert len(policy.latency_log) == 2
    assert [e["seconds"] for e in policy.latency_log] == latencies  # measured: the same


def test_a_fixed_latency_is_flown_and_the_wall_clock_time_still_logged():
    env = DroneSwarmEnv(parallel_lanes(2))
    policy = ReplanningPolicy(_SlowCubic(), plan=cubic_plan(env.scenario, 501), env=env, every=80,
                              latency=0.0)
    rollout(policy, env, seed=0)
    assert policy.stats["replan_latencies"] == [0.0, 0.0]
    assert policy.stats["replan_delays"] == [0, 0]  # the 0.12 s of compute do not delay it
    assert all(e["latency"] == 0.0 and e["seconds"] >= 0.12 for e in policy.latency_log)


def test_the_plan_check_compiles_once_for_every_remaining_horizon():
    """A re-plan's clearance check pads its time samples: paths over any remaining horizon
    reuse one compilation (each new length compiled anew, 0.6 s inside a re-plan's
    latency), and the padded check gives the unpadded minimum."""
    from tsymp_env.metrics import _minima, clearance_minima

    env = DroneSwarmEnv(parallel_lanes(2))
    policy = ReplanningPolicy(CubicPlanner(), plan=cubic_plan(env.scenario, 501), env=env)
    path = cubic_plan(env.scenario, 201).positions
    policy._least_clearance(env.scenario, path)
    compiled = _minima._cache_size()
    starts = (1, 37, 120, 190)
    got = [policy._least_clearance(env.scenario, path[k:]) for k in starts]
    assert _minima._cache_size() == compiled
    assert got == [clearance_minima(env.scenario, path[k:])["min_clearance"] for k in starts]


@pytest.mark.parametrize("predict", [True, False])
def test_a_replan_starts_from_the_state_where_it_will_take_over(predict):
    env = DroneSwarmEnv(parallel_lanes(2), wind=(0.01, -0.02))  # the plan does not know it
    planner = RecordingCubic()
    policy = ReplanningPolicy(planner, plan=cubic_plan(env.scenario, 501), env=env, every=40,
                              latency=0.26, predict=predict)  # 6 steps of 0.05 s
    flown = rollout(policy, env, seed=0)
    k = 40 + (6 if predict else 0)
    sub = planner.scenarios[0]
    assert policy.stats["replan_lookaheads"][0] == k - 40
    assert sub.horizon == pytest.approx(10.0 - k * 0.05)
    # Predicted by the environment's integrator under the tracker, without the wind: off
    # by the wind's drift over 6 steps (1/2 |wind| (0.3 s)^2, about 1e-3), not by the
    # 6 steps flown (about 2e-2 at this speed).
    gap = np.abs(sub.starts - flown.positions[k]).max()
    assert gap < 1.5e-3
    assert np.abs(flown.positions[46] - flown.positions[40]).max() > 10 * max(gap, 1.5e-3)


@pytest.mark.parametrize("latency, match", [(-0.1, "`latency` must be 'measured' or a finite"),
                                            ("wall", "`latency` must be 'measured'"),
                                            (float("inf"), "finite number of seconds"),
                                            (True, "`latency` must be")])
def test_bad_latency_is_refused(latency, match):
    with pytest.raises(ValueError, match=match):
        ReplanningPolicy(CubicPlanner(), plan=cubic_plan(parallel_lanes(2), 101), latency=latency)


def test_network_params_round_trip_through_plan_npz(tmp_path):
    s = parallel_lanes(2)
    plan = cubic_plan(s, 51)
    params = _random_params(s.state_dim, seed=5)
    path = tmp_path / "plan.npz"
    save_plan(plan, path, params=params)
    loaded = load_plan_params(path)
    for a, b in zip(jax.tree_util.tree_leaves(loaded), jax.tree_util.tree_leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jax.tree_util.tree_structure(loaded) == jax.tree_util.tree_structure(params)
    np.testing.assert_array_equal(load_plan(path).positions, plan.positions)
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)  # plain arrays, no pickle
        arrays = {k: data[k] for k in data.files}
    save_plan(plan, tmp_path / "bare.npz")
    assert load_plan_params(tmp_path / "bare.npz") is None
    # A plan with bad parameters is refused with the file named.
    bad = dict(arrays)
    bad["params.mlp.weights.1"] = bad["params.mlp.weights.1"][:, :3]
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(ValueError, match="bad.npz: not usable network parameters: layer 1"):
        load_plan_params(tmp_path / "bad.npz")
    del bad["params.b"]
    np.savez(tmp_path / "missing.npz", **bad)
    with pytest.raises(ValueError, match="the arrays must be"):
        load_plan_params(tmp_path / "missing.npz")
    with pytest.raises(TypeError, match="`params` must be TLSympNetParams"):
        save_plan(plan, tmp_path / "x.npz", params={"K": np.zeros(3)})


def test_a_saved_plan_warm_starts_the_replanner(tmp_path):
    from planners.policies.replanners import make_replanner

    s = parallel_lanes(2)
    plan = cubic_plan(s, 101)
    plan = plan._replace(meta=plan.meta.replace(planner="tsympocnet", config=TINY.to_dict(),
                                                eps=1e-5, l=1e-3))
    params = _random_params(s.state_dim, seed=2, scale=0.2)
    save_plan(plan, tmp_path / "plan.npz", params=params)
    options = {"steps": 5, "n_times": TINY.n_times, "eps_scale": 1.0}
    planner, warm = make_replanner("tsympocnet", load_plan(tmp_path / "plan.npz"),
                                   params=load_plan_params(tmp_path / "plan.npz"), **options)
    new, _ = planner.plan(_sub(s, 2.0), warm)
    again, _ = make_replanner("tsympocnet", plan, params=params, **options)[0].plan(
        _sub(s, 2.0), params)
    np.testing.assert_allclose(new.positions, again.positions, atol=1e-7)


@pytest.mark.slow
def test_restricted_blocked_params_are_the_network_on_the_kept_drones():
    # Per-drone blocks: a drone's output depends on its own entries only, so the restricted
    # network gives the kept drones' outputs exactly, whatever the removed drones hold.
    m, d, w = 4, 2, 3
    keep = [3, 1]
    rng = np.random.default_rng(2)
    params = network.init_tl_sympnet(jax.random.PRNGKey(5), 2 * m * d, hidden=8,
                                     drone_width=w, layout=(m, d))
    params = jax.tree_util.tree_map(  # move away from the identity
        lambda a: jnp.asarray(np.asarray(a) + rng.normal(size=a.shape), a.dtype), params)
    y, q = rng.normal(size=(5, 2 * m * d)), rng.normal(size=(5, 2 * m * d))
    cols = np.array([b * m * d + i * d + k for b in (0, 1) for i in keep for k in range(d)])
    apply = jax.jit(network.apply, static_argnums=(4,))
    small = restrict_params(params, keep, m, d)
    assert small.K.shape == (4, 2, w, 2, d)
    t = jnp.linspace(0.5, 9.5, 5)
    x_full, p_full = apply(params, jnp.asarray(y), jnp.asarray(q), t, 10.0)
    x_small, p_small = apply(small, jnp.asarray(y[:, cols]), jnp.asarray(q[:, cols]), t, 10.0)
    np.testing.assert_allclose(np.asarray(x_small), np.asarray(x_full)[:, cols], atol=1e-5)
    np.testing.assert_allclose(np.asarray(p_small), np.asarray(p_full)[:, cols], atol=1e-5)
    assert np.abs(np.asarray(x_full)[:, cols] - y[:, cols]).max() > 1e-3
    with pytest.raises(ValueError, match="`keep` must index drones 0..3"):
        restrict_params(params, [4], m, d)
    with pytest.raises(ValueError, match="expected \\(3, w, 2, 2\\)"):
        restrict_params(params, [0], 3, d)
