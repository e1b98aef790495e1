"""The prioritised slot guess (planners.guesses.slot_offsets) and the costate fitted with it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.guesses.paths import bump_paths
from planners.guesses.slots import slot_offsets
from planners.problem import ControlProblem
from planners.tsympocnet.init_fit import initial_params, path_costates
from planners.tsympocnet.latent import solve_latent
from planners.tsympocnet.loss import tsympocnet_model
from planners.tsympocnet.presets import preset
from tsymp_env.builtins import make_scenario
from tsymp_env.geometry import clearances_numpy
from tsymp_env.scenario import Scenario


def _ends(s):
    return s.starts, s.goals, s.start_velocities, s.goal_velocities


def _paths(s, offsets, tau):
    return bump_paths(*_ends(s), s.horizon, tau, offsets)[0]


def _least(s, w):
    g = s.geometry()
    c = [clearances_numpy(wk, g, s.radius) for wk in w]
    return (min(x["pairs"].min() for x in c),
            min(min(x["obstacles"].min(initial=np.inf), x["walls"].min(initial=np.inf))
                for x in c))


def test_slots_route_a_3d_column_of_drones_past_a_box_with_the_margins():
    swarm = make_scenario("swarm3d")
    # The seven drones of the column x = 0: their straight lines all meet at (0, 0, 5)
    # at t = T/2, inside the inflated box.
    column = np.where(swarm.starts[:, 0] == 0.0)[0]
    s = Scenario(name="column", dim=3, horizon=10.0, radius=0.2, starts=swarm.starts[column],
                 goals=swarm.goals[column], obstacles=swarm.obstacles)
    tau = np.linspace(0.0, 1.0, 201)
    pair, obstacle = _least(s, _paths(s, np.zeros((len(column), 3)), tau))
    assert pair < -0.39 and obstacle < -0.4  # the straight lines collide and hit the box
    offsets, misses = slot_offsets(*_ends(s), s.horizon, s.geometry(), s.radius, n_times=201)
    assert misses == 0
    pair, obstacle = _least(s, _paths(s, offsets, tau))
    assert pair >= 0.25 * 0.2 - 1e-5 and obstacle >= 0.5 * 0.2 - 1e-5
    # Offsets are lattice points (spacing = radius) within the default reach.
    np.testing.assert_allclose(offsets / 0.2, np.round(offsets / 0.2), atol=1e-9)
    reach = 0.25 * np.linalg.norm(s.goals - s.starts, axis=-1).max()
    assert np.linalg.norm(offsets, axis=-1).max() <= reach + 1e-9


@pytest.mark.parametrize("near", [2, 5])
def test_scoring_against_nearby_drones_only_chooses_the_same_offsets(near):
    """The pre-filter (placed drones that can reach a candidate) changes no choice: the
    offsets equal those scored against every placed drone, both when the nearby drones
    fit in `near` slots and when they do not (the fallback to all)."""
    swarm = make_scenario("swarm3d")
    s = Scenario(name="part", dim=3, horizon=10.0, radius=0.2, starts=swarm.starts[:24],
                 goals=swarm.goals[:24], obstacles=swarm.obstacles)
    args = (*_ends(s), s.horizon, s.geometry(), s.radius)
    full, misses_full = slot_offsets(*args, near=None)
    part, misses = slot_offsets(*args, near=near)
    np.testing.assert_array_equal(part, full)
    assert misses == misses_full
    assert np.abs(full).sum() > 0, "every drone kept its straight line: nothing was scored"


def test_slots_leave_free_drones_on_their_straight_lines():
    s = make_scenario("room_swap", n_agents=8)
    far = Scenario(name="two", dim=2, horizon=10.0, radius=0.02, room=s.room,
                   starts=np.array([[-0.4, -0.4], [-0.4, 0.4]]),
                   goals=np.array([[0.4, -0.4], [0.4, 0.4]]))
    offsets, misses = slot_offsets(*_ends(far), far.horizon, far.geometry(), far.radius)
    assert misses == 0
    np.testing.assert_array_equal(offsets, 0.0)


def test_slots_report_drones_they_cannot_place():
    # Two drones swapping through a corridor too narrow for both: a reach of one lattice
    # step cannot separate them, and the miss is counted, not hidden.
    s = Scenario(name="swap", dim=2, horizon=10.0, radius=0.02,
                 starts=np.array([[-0.4, 0.0], [0.4, 0.0]]),
                 goals=np.array([[0.4, 0.0], [-0.4, 0.0]]))
    offsets, misses = slot_offsets(*_ends(s), s.horizon, s.geometry(), s.radius,
                                   spacing=0.01, reach=0.01)
    assert misses == 1 and offsets.shape == (2, 2)


@pytest.mark.parametrize("kwargs", [{"spacing": 0.0}, {"reach": -1.0}, {"spacing": np.nan},
                                    {"near": 0}, {"near": 1.5}])
def test_bad_lattice_is_rejected(kwargs):
    s = make_scenario("room_swap", n_agents=8)
    with pytest.raises((TypeError, ValueError), match="spacing|reach|near"):
        slot_offsets(*_ends(s), s.horizon, s.geometry(), s.radius, **kwargs)


def test_path_costates_satisfy_the_hamiltonian_equations_without_the_penalty():
    with jax.enable_x64(True):
        base = make_scenario("room_swap", n_agents=8)
        for drag, c in ((0.0, 0.0), (1.0, 0.5)):
            s = Scenario(name="s", dim=2, horizon=10.0, radius=0.02, drag=drag, velocity_cost=c,
                         starts=base.starts, goals=base.goals)
            problem = ControlProblem.from_scenario(s)
            times = np.linspace(0.0, 10.0, 4001)
            offsets = 0.05 * np.random.default_rng(1).normal(size=base.starts.shape)
            w, v = bump_paths(*_ends(s), s.horizon, times / s.horizon, offsets)
            x = np.concatenate([w.reshape(len(times), -1), v.reshape(len(times), -1)], -1)
            p = path_costates(problem, times, w, v)
            field = jax.jit(jax.vmap(problem.hamiltonian_vector_field,
                                     in_axes=(0, 0, None, None)))  # one compilation
            dx, dp = (np.asarray(a) for a in field(jnp.asarray(x), jnp.asarray(p), 0.0, 1e-3))
            inner = slice(10, -10)
            np.testing.assert_allclose(np.gradient(x, times, axis=0)[inner], dx[inner], atol=1e-5)
            half = x.shape[1] // 2  # p_v' = -dH/dv holds by construction for any path
            np.testing.assert_allclose(np.gradient(p, times, axis=0)[inner, half:],
                                       dp[inner, half:], atol=1e-5)
        # The straight cubic is optimal without constraints (k = c = 0): p_w' = 0 too.
        s = Scenario(name="s", dim=2, horizon=10.0, radius=0.02, starts=base.starts,
                     goals=base.goals)
        w, v = bump_paths(*_ends(s), 10.0, times / 10.0, np.zeros_like(base.starts))
        p = path_costates(ControlProblem.from_scenario(s), times, w, v)
        np.testing.assert_allclose(p[inner, :half], np.tile(12 * (s.goals - s.starts).ravel()
                                                              / 10.0**3, (len(times), 1))[inner],
                                   atol=1e-6)


@pytest.mark.slow  # about 30 s: fits the network to the swarm's guess
@pytest.mark.slow_ci
def test_slots_start_the_network_on_a_collision_free_plan():
    swarm = make_scenario("swarm3d")
    column = np.where(swarm.starts[:, 0] == 0.0)[0]
    s = Scenario(name="column", dim=3, horizon=10.0, radius=0.2, starts=swarm.starts[column],
                 goals=swarm.goals[column], obstacles=swarm.obstacles)
    config = preset("fast-swarm3d")
    problem = ControlProblem.from_scenario(s, **config.problem_options())
    model = tsympocnet_model(problem, config)
    params = initial_params(problem, config, model, key=jax.random.PRNGKey(0))
    times = np.linspace(0.0, 10.0, 501)
    x, p = model.trajectory(params, solve_latent(problem, config.latent_grid),
                            jnp.asarray(times, jnp.float32))[:2]
    m = len(column)
    w = np.asarray(x)[:, : 3 * m].reshape(len(times), m, 3)
    pair, obstacle = _least(s, w)
    assert pair > 0 and obstacle > 0  # the straight lines: -0.4 and -0.5
    # The fitted costate's control p_v matches the guess's acceleration.
    guess, _ = slot_offsets(*_ends(s), s.horizon, s.geometry(), s.radius)
    wg, vg = bump_paths(*_ends(s), s.horizon, times / s.horizon, guess)
    u = path_costates(problem, times, wg, vg)[:, 3 * m:]
    assert np.abs(np.asarray(p)[:, 3 * m:] - u).max() < 0.1 * np.abs(u).max()
