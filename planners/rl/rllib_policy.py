"""A trained RLlib run (``tsymp train-rl --backend rllib``) as a policy of the shared evaluation.

Only the trained ``RLModule`` is loaded (``RLModule.from_checkpoint`` on the run's
``checkpoint/learner_group/learner/rl_module/shared``): no Ray cluster is started to
evaluate. Its deterministic action (the mean of its action distribution) for each
drone's own observation is the drone's acceleration over ``max_acceleration``, clipped
to [-1, 1], exactly as :class:`~planners.rl.multiagent.SwarmMultiAgentEnv` applied it in
training.
"""

from __future__ import annotations

import json
import os

import numpy as np

from planners.rl.policy import RUN_FORMAT, SB3Policy
from tsymp_env.scenario import Scenario

__all__ = ["RLlibPolicy"]


class RLlibPolicy(SB3Policy):
    """An RLlib run as a policy: ``predict`` on the joint observation, as :class:`SB3Policy`.

    Attributes:
        run: The run's ``run.json``.
        scenario: The scenario it was trained on.
        module: The trained ``RLModule`` (torch).
    """

    def __init__(self, run_dir: str | os.PathLike[str]):
        from ray.rllib.core.rl_module.rl_module import RLModule

        from planners.rl.rllib import module_checkpoint

        self.run_dir = os.fspath(run_dir)
        path = os.path.join(self.run_dir, "run.json")
        if not os.path.exists(path):
            raise FileNotFoundError(f"--model: no run.json in {self.run_dir!r}; give a "
                                    f"directory written by `tsymp train-rl`")
        with open(path, encoding="utf-8") as f:
            self.run = json.load(f)
        if self.run.get("format") != RUN_FORMAT or self.run.get("backend") != "rllib":
            raise ValueError(f"{path}: not an RLlib run of `tsymp train-rl` (format "
                             f"{self.run.get('format')!r}, backend "
                             f"{self.run.get('backend')!r})")
        self.scenario = Scenario.from_dict(self.run["scenario"], source=path)
        self.algo, self.mode = self.run["algo"], self.run["mode"]
        checkpoint = module_checkpoint(self.run_dir)
        if not os.path.isdir(checkpoint):
            raise FileNotFoundError(f"--model: no RLModule checkpoint at {checkpoint!r}")
        # RLlib (pyarrow) reads a checkpoint by URI: a relative path has no scheme.
        self.module = RLModule.from_checkpoint(os.path.abspath(checkpoint))
        self.module.eval()
        self._dist = self.module.get_inference_action_dist_cls()
        self._norm = None

    @property
    def _input_size(self) -> int:
        return self.module.observation_space.shape[0]

    @property
    def label(self) -> str:
        return f"{self.algo.upper()} (RLlib, {self.mode})"

    def _act(self, rows: np.ndarray, deterministic: bool) -> np.ndarray:
        import torch
        from ray.rllib.core import Columns

        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: torch.from_numpy(rows)})
            dist = self._dist.from_logits(out[Columns.ACTION_DIST_INPUTS])
            action = (dist.to_deterministic() if deterministic else dist).sample()
        return np.clip(action.numpy(), -1.0, 1.0)
