"""Signed clearances against hand-computed cases; finite gradients at zero distance."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsymp_env import Box, Circle, Segment
from tsymp_env.geometry import (
    Geometry,
    agent_clearances,
    all_clearances,
    box_clearances,
    circle_clearances,
    nearest_obstacle,
    obstacle_clearances,
    pair_clearance_matrix,
    pair_clearances,
    segment_clearances,
    static_clearances,
    wall_clearances,
)


@pytest.fixture(autouse=True)
def _float64():
    with jax.enable_x64(True):
        yield


def a(x):
    return jnp.asarray(np.asarray(x, dtype=np.float64))


def test_pairs():
    w = a([[0.0, 0.0], [1.0, 0.0], [0.1, 0.0]])
    np.testing.assert_allclose(pair_clearances(w, 0.1), [0.8, -0.1, 0.7], atol=1e-12)
    mat = pair_clearance_matrix(w, 0.1)
    assert np.all(np.isinf(np.diag(mat)))
    np.testing.assert_allclose(mat, mat.T)
    np.testing.assert_allclose(mat[0, 1], 0.8, atol=1e-12)
    np.testing.assert_allclose(pair_clearances(a([[0, 0], [0, 0]]), 0.1), [-0.2])  # coincident


@pytest.mark.parametrize(("point", "expected"), [
    ([1.0, 0.0], 0.4),     # outside
    ([0.2, 0.0], -0.4),    # inside
    ([0.0, 0.0], -0.6),    # at the centre
    ([0.6, 0.0], 0.0),     # touching
    ([0.3, 0.4], -0.1),    # inside, off axis
])
def test_circle(point, expected):
    c = circle_clearances(a([point]), a([[0.0, 0.0]]), a([0.5]), 0.1)
    np.testing.assert_allclose(c, [[expected]], atol=1e-12)


def test_sphere_3d():
    c = circle_clearances(a([[0.0, 3.0, 4.0]]), a([[0.0, 0.0, 0.0]]), a([1.0]), 0.5)
    np.testing.assert_allclose(c, [[3.5]], atol=1e-12)


@pytest.mark.parametrize(("point", "expected"), [
    ([0.5, 1.0], 0.85),             # beside the middle
    ([0.5, -0.15], 0.0),            # touching from below
    ([2.0, 0.0], 0.85),             # past the end, on the axis (end cap)
    ([1.3, 0.4], 0.35),             # past the end, off axis: round cap, distance 0.5
    ([-0.3, -0.4], 0.35),           # before the start: round cap
    ([0.5, 0.0], -0.15),            # on the centre line
    ([1.0, 0.1], -0.05),            # at the end point, inside the cap
])
def test_segment(point, expected):
    c = segment_clearances(a([point]), a([[0.0, 0.0]]), a([[1.0, 0.0]]), a([0.1]), 0.05)
    np.testing.assert_allclose(c, [[expected]], atol=1e-12)


def test_degenerate_segment_is_a_point():
    c = segment_clearances(a([[3.0, 4.0]]), a([[0.0, 0.0]]), a([[0.0, 0.0]]), a([0.5]), 0.5)
    np.testing.assert_allclose(c, [[4.0]], atol=1e-12)


@pytest.mark.parametrize(("point", "expected"), [
    ([1.5, 1.0], 0.4),                      # outside a face
    ([0.5, -1.0], 0.9),                     # outside the bottom face
    ([2.0, 3.0], math.sqrt(2.0) - 0.1),     # outside a corner
    ([1.0, 2.0], -0.1),                     # on a corner
    ([1.0, 1.0], -0.1),                     # on a face
    ([0.5, 1.0], -0.6),                     # centre: nearest face 0.5 away
    ([0.9, 1.0], -0.2),                     # inside near the right face
])
def test_box_2d(point, expected):
    c = box_clearances(a([point]), a([[0.0, 0.0]]), a([[1.0, 2.0]]), 0.1)
    np.testing.assert_allclose(c, [[expected]], atol=1e-12)


@pytest.mark.parametrize(("point", "expected"), [
    ([2.0, 3.0, 0.5], math.sqrt(5.0)),  # beside an edge (x and y out, z within)
    ([2.0, 2.0, 2.0], math.sqrt(3.0)),  # beside a corner
    ([0.5, 0.5, 1.25], 0.25),           # above the top face
    ([0.5, 0.5, 0.5], -0.5),            # centre
])
def test_box_3d(point, expected):
    c = box_clearances(a([point]), a([[0.0, 0.0, 0.0]]), a([[1.0, 1.0, 1.0]]), 0.0)
    np.testing.assert_allclose(c, [[expected]], atol=1e-12)


def test_walls():
    room = a([[-1.0, 1.0], [-2.0, 2.0]])
    c = wall_clearances(a([[0.5, 1.5]]), room, 0.1)
    np.testing.assert_allclose(c, [[1.4, 3.4, 0.4, 0.4]], atol=1e-12)
    c = wall_clearances(a([[1.5, 0.0]]), room, 0.1)  # outside the room
    np.testing.assert_allclose(c[0, 2], -0.6, atol=1e-12)
    assert wall_clearances(a([[0.0, 0.0]] * 3), None, 0.1).shape == (3, 0)


def _geometry(room=((-1.0, 1.0), (-1.0, 1.0))):
    obstacles = [Circle(center=[0.0, 0.0], radius=0.2),
                 Segment(start=[0.5, -0.5], end=[0.5, 0.5], half_width=0.05),
                 Box(low=[-0.8, -0.8], high=[-0.6, -0.6])]
    return Geometry.from_obstacles(obstacles, room, 2)


def test_obstacle_columns_are_circles_segments_boxes():
    g = _geometry()
    c = obstacle_clearances(a([[0.0, 0.7]]), g, 0.1)
    np.testing.assert_allclose(c, [[0.4, math.hypot(0.5, 0.2) - 0.15,
                                    math.hypot(0.6, 1.3) - 0.1]], atol=1e-12)
    assert g.n_obstacles == 3


def test_agent_clearances_and_all():
    g = _geometry()
    w = a([[0.0, 0.7], [0.0, 0.95], [0.3, 0.0]])
    c = jax.jit(all_clearances)(w, g, 0.1)
    assert c.pairs.shape == (3,) and c.obstacles.shape == (3, 3) and c.walls.shape == (3, 4)
    per_agent = jax.jit(agent_clearances)(w, g, 0.1)
    np.testing.assert_allclose(per_agent[0], 0.05, atol=1e-12)  # the pair (0, 1)
    np.testing.assert_allclose(per_agent[1], -0.05, atol=1e-12)  # the top wall
    np.testing.assert_allclose(per_agent[2], 0.0, atol=1e-12)  # circle 0.3 - 0.2 - 0.1
    empty = Geometry.from_obstacles([], None, 2)
    assert np.isinf(agent_clearances(a([[0.0, 0.0]]), empty, 0.1)[0])
    # Without the pairs drone 0 is 0.2 from the top wall, not 0.05 from drone 1.
    static = jax.jit(static_clearances)(w, g, 0.1)
    np.testing.assert_allclose(static, np.minimum(c.obstacles.min(-1), c.walls.min(-1)),
                               atol=1e-12)
    np.testing.assert_allclose(static, [0.2, -0.05, 0.0], atol=1e-12)
    assert np.isinf(static_clearances(a([[0.0, 0.0]]), empty, 0.1)[0])


def test_nearest_obstacle_direction_points_at_it():
    g = _geometry(room=None)
    clearance, direction = jax.jit(nearest_obstacle)(a([[0.0, -0.5], [0.8, 0.0]]), g, 0.1)
    np.testing.assert_allclose(clearance, [0.2, 0.15], atol=1e-12)
    np.testing.assert_allclose(direction, [[0.0, 1.0], [-1.0, 0.0]], atol=1e-12)
    empty = Geometry.from_obstacles([], None, 2)
    clearance, direction = nearest_obstacle(a([[0.0, 0.0]]), empty, 0.1)
    assert np.isinf(clearance[0]) and np.all(direction == 0)


@pytest.mark.parametrize("fn", [
    lambda w: jnp.sum(pair_clearances(w, 0.1)),
    lambda w: jnp.sum(circle_clearances(w, w[:1] * 0, a([0.2]), 0.1)),
    lambda w: jnp.sum(segment_clearances(w, a([[0.0, 0.0]]), a([[1.0, 0.0]]), a([0.1]), 0.1)),
    lambda w: jnp.sum(segment_clearances(w, a([[0.0, 0.0]]), a([[0.0, 0.0]]), a([0.1]), 0.1)),
    lambda w: jnp.sum(box_clearances(w, a([[0.0, -1.0]]), a([[1.0, 0.0]]), 0.1)),
    lambda w: jnp.sum(agent_clearances(w, _geometry(), 0.1)),
])
def test_gradients_finite_at_zero_distance(fn):
    w = a([[0.0, 0.0], [0.0, 0.0]])  # coincident drones, on the centre, segment and corner
    g = jax.jit(jax.grad(fn))(w)
    assert np.all(np.isfinite(g))


def test_pairs_vectorised_at_m100():
    rng = np.random.default_rng(0)
    w = rng.uniform(-1, 1, (100, 3))
    got = np.asarray(jax.jit(pair_clearances, static_argnums=1)(a(w), 0.05))
    i, j = np.triu_indices(100, 1)
    assert got.shape == (4950,)
    brute = np.array([np.linalg.norm(w[p] - w[q]) - 0.1 for p, q in zip(i, j)])
    np.testing.assert_allclose(got, brute, atol=1e-12)
    mat = np.asarray(jax.jit(pair_clearance_matrix)(a(w), 0.05))
    np.testing.assert_allclose(mat[i, j], brute, atol=1e-12)
    vmapped = jax.jit(jax.vmap(lambda x: pair_clearances(x, 0.05)))(a(np.stack([w, -w])))
    np.testing.assert_allclose(vmapped[1], brute, atol=1e-12)
