"""TorchRL's own PettingZoo wrapper on DroneSwarmEnv (the recipe of docs/rl.md).

Needs ``torchrl`` (``pip install torchrl``, next to the ``rl`` or ``rllib`` extra's torch).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="needs torchrl: pip install torchrl")

import torch  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from tsymp_env.env import DroneSwarmEnv  # noqa: E402

AGENTS = [f"drone_{i}" for i in range(4)]


def _wrapped(**kwargs) -> PettingZooWrapper:
    return PettingZooWrapper(DroneSwarmEnv("four_agents", dt=0.5, **kwargs), return_state=True,
                             seed=0)


def test_pettingzoo_wrapper_passes_check_env_specs_and_groups_the_drones():
    env = _wrapped()
    check_env_specs(env)
    assert env.group_map == {"drone": AGENTS}
    assert env.full_observation_spec["drone", "observation"].shape == (4, 26)
    assert env.full_action_spec["drone", "action"].shape == (4, 2)


@pytest.mark.parametrize("seed", [0, 3])
def test_rollout_is_the_pettingzoo_env_episode(seed):
    """A TorchRL rollout with given actions is DroneSwarmEnv's episode, step by step."""
    env = _wrapped()
    ref = DroneSwarmEnv("four_agents", dt=0.5)
    n = ref.max_steps
    actions = np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 4, 2)).astype(np.float32)
    k = iter(range(n))

    def policy(td):
        td["drone", "action"] = torch.from_numpy(actions[next(k)])
        return td

    td = env.rollout(max_steps=10 * n, policy=policy, auto_reset=True)
    obs, _ = ref.reset(seed=seed)
    assert td.batch_size == torch.Size([n])  # the rollout stops where the episode ends
    np.testing.assert_allclose(td["drone", "observation"][0].numpy(),
                               np.stack([obs[a] for a in AGENTS]), atol=1e-6)
    for step in range(n):
        obs, rewards, _, truncations, _ = ref.step(
            {a: actions[step, i] for i, a in enumerate(AGENTS)})
        nxt = td["next"][step]
        np.testing.assert_allclose(nxt["drone", "observation"].numpy(),
                                   np.stack([obs[a] for a in AGENTS]), atol=1e-6)
        np.testing.assert_allclose(nxt["drone", "reward"].numpy().ravel(),
                                   [rewards[a] for a in AGENTS], rtol=1e-5)
        assert bool(nxt["done"]) is all(truncations.values()) is (step == n - 1)
