"""The constraint penalties of planners.problem: the published max and the cut-off sum."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.problem import ControlProblem, cutoff_barrier_penalty, log_barrier_penalty
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.presets import preset
from tsymp_env.builtins import make_scenario


@pytest.fixture(autouse=True)
def _float64():
    with jax.enable_x64(True):
        yield


def test_published_penalty_hand_values():
    l = 0.1
    # h > l: -log h of the smallest entry (the max of -log h), floored at 0.
    assert float(log_barrier_penalty(jnp.array([0.5, 0.2, 3.0]), l)) == pytest.approx(-np.log(0.2))
    assert float(log_barrier_penalty(jnp.array([2.0, 3.0]), l)) == 0.0  # all -log h < 0
    # h <= l: the quadratic branch -log l + 1/2(((h - 2l)/l)^2 - 1).
    h = -0.05
    expected = -np.log(l) + 0.5 * (((h - 2 * l) / l) ** 2 - 1)
    assert float(log_barrier_penalty(jnp.array([h, 0.5]), l)) == pytest.approx(expected)


@pytest.mark.parametrize("fn", [
    lambda h: log_barrier_penalty(h, 0.1),
    lambda h: cutoff_barrier_penalty(h, 0.1, 0.4),
])
@pytest.mark.parametrize("point", [0.1, 0.4])
def test_penalties_are_c1_at_their_branch_points(fn, point):
    """Value and derivative agree from both sides of l (and of the cutoff a)."""
    f = lambda h: fn(jnp.array([h]))  # noqa: E731
    g = jax.grad(f)
    below, above = point - 1e-9, point + 1e-9
    assert float(f(below)) == pytest.approx(float(f(above)), abs=1e-7)
    assert float(g(below)) == pytest.approx(float(g(above)), abs=1e-6)


def test_cutoff_penalty_vanishes_from_the_cutoff_and_sums_entries():
    l, a = 0.01, 0.1
    assert float(cutoff_barrier_penalty(jnp.array([0.1, 0.5, 2.0]), l, a)) == 0.0
    h = jnp.array([0.05, -0.02, 0.3, 0.005])
    each = [float(cutoff_barrier_penalty(h[i:i + 1], l, a)) for i in range(4)]
    assert float(cutoff_barrier_penalty(h, l, a)) == pytest.approx(sum(each))
    # Above l it is -log(h/a) + h/a - 1, positive below a, and decreasing.
    assert each[0] == pytest.approx(-np.log(0.5) + 0.5 - 1)
    assert each[2] == 0.0
    assert each[1] > each[3] > each[0] > 0
    # Every entry closer than the cutoff is pushed (the max pushes only the closest).
    grad_sum = jax.grad(lambda v: cutoff_barrier_penalty(v, l, a))(h)
    grad_max = jax.grad(lambda v: log_barrier_penalty(v, l))(h)
    assert np.count_nonzero(np.asarray(grad_sum)) == 3
    assert np.count_nonzero(np.asarray(grad_max)) == 1


def test_problem_uses_the_chosen_penalty():
    s = make_scenario("room_swap", n_agents=8)
    x = np.concatenate([s.starts.ravel() * 0.1, np.zeros(16)])  # drones crowded at the centre
    h = ControlProblem.from_scenario(s).constraints(x)
    for kind, expected in (("max", log_barrier_penalty(h, 0.01)),
                           ("sum", cutoff_barrier_penalty(h, 0.01, 0.2))):
        prob = ControlProblem.from_scenario(s, penalty_kind=kind, cutoff=0.2)
        assert float(prob.penalty(x, 2.0, 0.01)) == pytest.approx(2.0 * float(expected))


def test_bad_penalty_settings_are_rejected():
    s = make_scenario("room_swap", n_agents=8)
    with pytest.raises(ValueError, match="penalty_kind.*'max', 'sum'.*'mean'"):
        ControlProblem.from_scenario(s, penalty_kind="mean")
    with pytest.raises(ValueError, match="cutoff"):
        ControlProblem.from_scenario(s, cutoff=-1.0)
    with pytest.raises(ValueError, match="penalty.*'softmax'"):
        TSympOCNetConfig(penalty="softmax")
    with pytest.raises(ValueError, match="penalty_cutoff.*exceed every stage's l"):
        TSympOCNetConfig(penalty="sum", penalty_cutoff=1e-3, l0=1e-3)
    cfg = preset("fast").replace(penalty="sum", penalty_cutoff=0.05)
    assert cfg.problem_options() == {"penalty_kind": "sum", "cutoff": 0.05}
    assert TSympOCNetConfig.from_dict(cfg.to_dict()) == cfg
