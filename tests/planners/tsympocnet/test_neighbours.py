"""The neighbour-restricted pair penalty against all pairs (issue 16)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.problem import ControlProblem
from planners.tsympocnet import network
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.latent import solve_latent
from planners.tsympocnet.loss import physics_loss, sample_times, tsympocnet_model
from planners.tsympocnet.neighbours import (
    listed_below,
    nearest_neighbours,
    neighbour_penalty,
    neighbour_vector_field,
    pair_mask,
    time_neighbours,
)
from planners.tsympocnet.trainer import Trainer
from tsymp_env.builtins import make_scenario


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def _problem(m, kind, cutoff=0.05):
    return ControlProblem.from_scenario(make_scenario("room_swap", n_agents=m),
                                        penalty_kind=kind, cutoff=cutoff)


def _state(problem, positions, seed):
    """A second-order state with `positions` and random velocities."""
    v = np.random.default_rng(seed + 100).normal(0.0, 0.1, positions.shape)
    return jnp.asarray(np.concatenate([positions.ravel(), v.ravel()]))


def _centre_positions(m, seed):
    """A jittered 4 x (m / 4) lattice in the middle of the room: no two drones overlap
    (clearances >= 0.01), and pairs are closer than the walls."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(4), np.arange(m // 4)), -1).reshape(-1, 2)
    return 0.15 * (g - g.mean(0)) + rng.uniform(-0.05, 0.05, (m, 2))


def _compare(problem, x, nbr, eps, l):
    """Penalty and vector field with all pairs and with the list `nbr` (one jit)."""
    p = jnp.asarray(np.random.default_rng(7).normal(size=x.shape))

    @jax.jit
    def both(x, p, nbr):
        return ((problem.penalty(x, eps, l), problem.hamiltonian_vector_field(x, p, eps, l)),
                (neighbour_penalty(problem, x, nbr, eps, l),
                 neighbour_vector_field(problem, x, p, nbr, eps, l)))

    return both(x, p, nbr)


@pytest.mark.parametrize("seed", [0, 1])
def test_nearest_neighbours_are_the_k_nearest(seed):
    w = np.random.default_rng(seed).uniform(-0.5, 0.5, (20, 2))
    got = np.asarray(jax.jit(nearest_neighbours, static_argnums=1)(jnp.asarray(w), 4))
    d = np.linalg.norm(w[:, None] - w[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_array_equal(got, np.argsort(d, axis=1)[:, :4])


@pytest.mark.parametrize("m,k", [(8, 7), (16, 3)])
def test_pair_mask_keeps_every_listed_pair_once(m, k):
    w = jnp.asarray(_centre_positions(m, m))
    nbr = np.asarray(jax.jit(nearest_neighbours, static_argnums=1)(w, k))
    keep = np.asarray(jax.jit(pair_mask)(jnp.asarray(nbr)))
    kept = [frozenset((i, int(nbr[i, a]))) for i in range(m) for a in range(k) if keep[i, a]]
    listed = {frozenset((i, int(j))) for i in range(m) for j in nbr[i]}
    assert len(kept) == len(set(kept)) == len(listed)
    if k == m - 1:
        assert set(kept) == {frozenset(p) for p in itertools.combinations(range(m), 2)}


@pytest.mark.parametrize("seed,k", [(0, 2), (1, 4), (2, 15)])
def test_sum_penalty_and_field_equal_all_pairs_when_the_list_covers_the_cutoff(seed, k):
    m = 16
    w = jnp.asarray(_centre_positions(m, seed))
    nbr = nearest_neighbours(w, k)
    covered = float(listed_below(w, nbr, 0.02))
    # the cut-off at the list's coverage (or a wide one when the list is complete)
    cutoff = min(covered, 0.3) * 0.999
    prob = _problem(m, "sum", cutoff)
    x = _state(prob, np.asarray(w), seed)
    (want, (want_dx, want_dp)), (got, (dx, dp)) = _compare(prob, x, nbr, 1e-4, 1e-3)
    assert float(want) > 0  # some pairs are inside the cut-off: not a vacuous comparison
    np.testing.assert_allclose(float(got), float(want), rtol=1e-12)
    np.testing.assert_allclose(dx, want_dx, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dp, want_dp, rtol=1e-12, atol=1e-15)


def test_windowed_search_above_65_drones_is_covered_by_its_certificate():
    # 96 drones, k = 4: each drone's candidates are the 64 next to it along one axis
    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2)
    w = (0.1 * (g - 4.5) + rng.uniform(-0.025, 0.025, (100, 2)))[:96]
    nbr = jax.jit(nearest_neighbours, static_argnums=1)(jnp.asarray(w), 4)
    covered = float(listed_below(jnp.asarray(w), nbr, 0.02))
    d = np.linalg.norm(w[:, None] - w[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    listed = np.zeros((96, 96), bool)
    listed[np.repeat(np.arange(96), 4), np.asarray(nbr).ravel()] = True
    close = d - 0.04 < covered
    assert close.any() and np.all((listed | listed.T)[close])  # every closer pair listed
    exact = np.isclose(np.sort(np.take_along_axis(d, np.asarray(nbr), 1), 1),
                       np.sort(d, 1)[:, :4]).all(axis=1)
    assert exact.mean() > 0.5  # most drones get their true 4 nearest
    prob = _problem(96, "sum", 0.999 * covered)
    x = _state(prob, w, 5)
    (want, (want_dx, want_dp)), (got, (dx, dp)) = _compare(prob, x, nbr, 1e-4, 1e-3)
    assert float(want) > 0
    np.testing.assert_allclose(float(got), float(want), rtol=1e-12)
    np.testing.assert_allclose(dx, want_dx, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dp, want_dp, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1])
def test_windowed_certificate_holds_where_the_window_misses_neighbours(seed):
    # 256 random drones, k = 8: some drones' true 8 nearest lie outside their window of 64;
    # the certificate (8th listed neighbour or window gap) still holds
    m, k = 256, 8
    w = np.random.default_rng(seed).uniform(-0.5, 0.5, (m, 2))
    nbr = np.asarray(jax.jit(nearest_neighbours, static_argnums=1)(jnp.asarray(w), k))
    covered = float(listed_below(jnp.asarray(w), jnp.asarray(nbr), 0.0))
    d = np.linalg.norm(w[:, None] - w[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    exact = np.isclose(np.sort(np.take_along_axis(d, nbr, 1), 1), np.sort(d, 1)[:, :k])
    assert not exact.all(axis=1).all()  # the window does miss true neighbours
    listed = np.zeros((m, m), bool)
    listed[np.repeat(np.arange(m), k), nbr.ravel()] = True
    close = d < covered
    assert close.any() and np.all((listed | listed.T)[close])


def test_left_out_close_pair_changes_the_sum_penalty():
    # five drones on a small circle (every pair of them inside the cut-off) and eleven on
    # a wide one: with 2 neighbours each of the five lists its two adjacent ones only, the
    # diagonal pairs are left out, and the comparison above sees it
    def circle(n, r):
        a = np.arange(n) * 2 * np.pi / n
        return r * np.stack([np.cos(a), np.sin(a)], axis=1)

    w = np.concatenate([circle(5, 0.05), circle(11, 0.35)])
    prob = _problem(16, "sum", 0.1)
    x = _state(prob, w, 0)
    nbr = nearest_neighbours(jnp.asarray(w), 2)
    assert float(listed_below(jnp.asarray(w), nbr, prob.radius)) < prob.cutoff
    (want, _), (got, _) = _compare(prob, x, nbr, 1e-4, 1e-3)
    assert float(got) < float(want) * (1 - 1e-3)  # the left-out pairs' share is missing
    (_, _), (full, _) = _compare(prob, x, nearest_neighbours(jnp.asarray(w), 15), 1e-4, 1e-3)
    np.testing.assert_allclose(float(full), float(want), rtol=1e-12)


@pytest.mark.parametrize("seed,k", [(0, 1), (1, 3)])
def test_max_penalty_and_field_equal_all_pairs_for_any_k(seed, k):
    m = 16
    w = _centre_positions(m, seed)
    prob = _problem(m, "max")
    x = _state(prob, w, seed)
    h = np.asarray(prob.constraints(x))
    assert np.argmin(h) >= 4 * m  # the closest constraint is a pair, not a wall
    nbr = nearest_neighbours(jnp.asarray(w), k)
    (want, (want_dx, want_dp)), (got, (dx, dp)) = _compare(prob, x, nbr, 1e-4, 1e-3)
    np.testing.assert_allclose(float(got), float(want), rtol=1e-12)
    np.testing.assert_allclose(dx, want_dx, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dp, want_dp, rtol=1e-12, atol=1e-15)


def _random_params(seed, n, scale=0.3):
    rng = np.random.default_rng(seed)
    r = lambda *shape: jnp.asarray(scale * rng.standard_normal(shape))  # noqa: E731
    m, width, h = 4, n, 8
    mlp = network.MLPParams(weights=(r(m, 1, h), r(m, h, h), r(m, h, width)),
                            biases=(r(m, h), r(m, h), r(m, width)))
    return network.TLSympNetParams(K=r(m, width, n), b=r(m, width), mlp=mlp)


def _loss_setup(kind, cutoff):
    """Room swap M = 8 with a random network, 24 sampled times."""
    prob = _problem(8, kind, cutoff)
    cfg = TSympOCNetConfig(dtype="float64", hidden=8, n_times=24, latent_grid=11)
    model = tsympocnet_model(prob, cfg)
    lat = solve_latent(prob, cfg.latent_grid, jnp.float64)
    t = sample_times(jax.random.PRNGKey(0), cfg.n_times, prob.horizon, jnp.float64)
    return prob, model, lat, t, _random_params(1, prob.state_dim)


@pytest.mark.slow
@pytest.mark.parametrize("kind,k", [("sum", 3), ("max", 1)])
def test_physics_loss_and_gradient_equal_all_pairs(kind, k):
    prob, model, lat, t, params = _loss_setup(kind, 0.05)

    @jax.jit
    def coverage(params):
        x = model.trajectory(params, lat, t)[0]
        lists = time_neighbours(prob, x, k)
        return x, jax.vmap(lambda xi, ni: listed_below(prob.positions(xi), ni,
                                                       prob.radius))(x, lists)

    x, covered = coverage(params)
    if kind == "sum":  # the cut-off at the lists' coverage over every time sample
        prob = ControlProblem(**{**prob.__dict__, "cutoff": 0.999 * float(jnp.min(covered))})
        h = jax.vmap(prob.constraints)(x)[:, -28:]
        assert float(jnp.min(h)) < prob.cutoff  # some pairs are inside it: not vacuous

    def loss(pr, neighbours):
        return physics_loss(model, prob, pr, lat, t, 1e-3, 1e-3, 600.0, neighbours)

    grad = jax.jit(jax.value_and_grad(loss, has_aux=True), static_argnums=1)
    (want, want_h), want_g = grad(params, None)
    (got, got_h), got_g = grad(params, k)
    np.testing.assert_allclose(float(got), float(want), rtol=1e-11)
    assert float(got_h) == float(want_h)
    for a, b in zip(jax.tree_util.tree_leaves(got_g), jax.tree_util.tree_leaves(want_g)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def _refresh_setup():
    prob = _problem(4, "sum", 0.5)
    cfg = TSympOCNetConfig(dtype="float64", hidden=8, n_times=16, latent_grid=11, stages=1,
                           adam_steps=4, chunk=2, lbfgs_steps=0, penalty="sum",
                           penalty_cutoff=0.5, neighbours=1)
    model = tsympocnet_model(prob, cfg)
    n = prob.state_dim
    return prob, cfg, model, (_random_params(2, n, 0.05), _random_params(3, n, 0.5))


def test_the_list_is_refreshed_without_recompiling():
    prob, cfg, model, params = _refresh_setup()
    lat = solve_latent(prob, cfg.latent_grid, jnp.float64)
    t = sample_times(jax.random.PRNGKey(0), cfg.n_times, prob.horizon, jnp.float64)

    @jax.jit
    def step(pr):
        lists = time_neighbours(prob, model.trajectory(pr, lat, t)[0], 1)
        loss = jax.value_and_grad(physics_loss, argnums=2, has_aux=True)
        return lists, loss(model, prob, pr, lat, t, 1e-3, 1e-3, 600.0, 1)

    (l0, _), (l1, _) = step(params[0]), step(params[1])
    assert l0.shape == l1.shape and not np.array_equal(l0, l1)
    assert step._cache_size() == 1  # another list, the same program


@pytest.mark.slow
def test_trainer_runs_the_neighbour_loss_without_recompiling():
    prob, cfg, model, (p0, p1) = _refresh_setup()
    tr = Trainer(model, prob, cfg)
    data = tr.stage_data(prob, 1e-3, 1e-3)

    @jax.jit
    def losses(params):
        args = (tr.model, prob, params, data.latent, tr.eval_times, data.eps, data.l, 600.0)
        return physics_loss(*args, 1)[0], physics_loss(*args)[0]

    nb0, all0 = losses(p0)
    got = [tr.evaluate(p, data)[0] for p in (p0, p1)]
    assert tr.evaluate._cache_size() == 1
    # the trainer's loss is the neighbour loss (with 1 neighbour and a wide cut-off it is
    # not the all-pairs one)
    np.testing.assert_allclose(float(got[0]), float(nb0), rtol=1e-12)
    assert abs(float(all0) - float(nb0)) > 1e-9 * abs(float(nb0))
    state = tr.init_state(p1, "adam", jax.random.PRNGKey(0))
    for _ in range(2):
        state = tr.adam_chunk(state, data, jnp.asarray(2, jnp.int32))
    assert int(state.step) == 4 and bool(state.finite)
    assert tr.adam_chunk._cache_size() == 1


def test_bad_neighbours_are_rejected():
    with pytest.raises(ValueError, match="`neighbours` must be an int >= 1, got 0"):
        TSympOCNetConfig(neighbours=0)
    with pytest.raises(TypeError, match="`neighbours` must be an int >= 1, got 2.5"):
        TSympOCNetConfig(neighbours=2.5)
    with pytest.raises(ValueError, match="`neighbours` must be an int >= 1, got -1"):
        nearest_neighbours(jnp.zeros((4, 2)), -1)
    assert TSympOCNetConfig().neighbours is None  # the default keeps every pair
    assert TSympOCNetConfig.from_dict({"neighbours": 8}).neighbours == 8
