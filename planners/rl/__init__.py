"""Reinforcement learning on the drone environment (stable-baselines3; extra ``rl``).

- :mod:`planners.rl.envs`: the vectorised views SB3 trains on (one slot per drone with a
  shared policy, or one central policy);
- :mod:`planners.rl.train`: :func:`~planners.rl.train.train_rl` and its run directory;
- :mod:`planners.rl.policy`: a trained run as a policy of the shared evaluation;
- :mod:`planners.rl.curve`: the training curve from SB3's monitor file.

The submodules import stable-baselines3 and torch; import them directly.
"""

__all__: list[str] = []
