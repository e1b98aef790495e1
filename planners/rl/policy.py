"""A trained run of ``tsymp train-rl`` as a policy of the shared evaluation (SB3; RLlib in
:mod:`planners.rl.rllib_policy`)."""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from tsymp_env.scenario import Scenario

__all__ = ["BACKEND_EXTRAS", "RUN_FORMAT", "SB3Policy", "load_policy", "require_run_extra",
           "run_backend"]

RUN_FORMAT = "tsymp-rl-run"
#: backend of a run -> (extra, modules it needs to load the run).
BACKEND_EXTRAS: dict[str, tuple[str, ...]] = {"sb3": ("rl", "stable_baselines3", "torch"),
                                              "rllib": ("rllib", "ray", "torch")}


class SB3Policy:
    """A trained SB3 run as a policy of the shared evaluation.

    ``predict`` takes the Gymnasium view's flat joint observation (shape
    (M * obs_dim,), or a batch of them) and returns the joint action in [-1, 1] (shape
    (M * dim,)). In mode "shared" the one network acts for each drone on that drone's
    slice of the joint observation; in mode "central" on the whole vector. Observations
    are normalised with the run's frozen ``VecNormalize`` statistics. Calling the
    policy on a ``DroneSwarmEnv`` observation dict returns the action dict in physical
    units.

    Attributes:
        run: The run's ``run.json``.
        scenario: The scenario it was trained on.
        model: The SB3 model.
    """

    def __init__(self, run_dir: str | os.PathLike[str]):
        from stable_baselines3 import PPO, SAC

        self.run_dir = os.fspath(run_dir)
        path = os.path.join(self.run_dir, "run.json")
        if not os.path.exists(path):
            raise FileNotFoundError(f"--model: no run.json in {self.run_dir!r}; give a "
                                    f"directory written by `tsymp train-rl`")
        with open(path, encoding="utf-8") as f:
            self.run = json.load(f)
        if self.run.get("format") != RUN_FORMAT:
            raise ValueError(f"{path}: `format` must be {RUN_FORMAT!r}, got "
                             f"{self.run.get('format')!r}")
        self.scenario = Scenario.from_dict(self.run["scenario"], source=path)
        self.algo, self.mode = self.run["algo"], self.run["mode"]
        cls = PPO if self.algo == "ppo" else SAC
        self.model = cls.load(os.path.join(self.run_dir, "model.zip"), device="cpu")
        self._norm = None
        norm_path = os.path.join(self.run_dir, "vecnormalize.pkl")
        if os.path.exists(norm_path):
            import pickle

            with open(norm_path, "rb") as f:  # trusted run directories only, as model.zip
                self._norm = pickle.load(f)
            self._norm.training = False

    @property
    def training_seconds(self) -> float:
        return float(self.run["training_seconds"])

    def bind(self, env: Any) -> SB3Policy:
        """Refuses an environment of another scenario than the one trained on."""
        from planners.policies.observation import env_spec
        from planners.policies.reference import check_plan_matches

        try:
            check_plan_matches(self.scenario, env_spec(env).scenario)
        except ValueError as err:
            raise ValueError(f"the SB3 run {self.run_dir!r} does not match the environment: "
                             f"{err}") from err
        return self

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        m, d = self.scenario.n_agents, self.scenario.dim
        obs = np.asarray(observation, np.float32)
        size = self._input_size * (m if self.mode == "shared" else 1)
        if obs.ndim not in (1, 2) or obs.shape[-1] != size:
            raise ValueError(f"`observation` must be the joint observation of shape ({size},) "
                             f"or (batch, {size}) for {self.scenario.name!r}, got {obs.shape}")
        joint = obs.reshape(-1, size)
        rows = joint.reshape(-1, size // m) if self.mode == "shared" else joint
        action = np.asarray(self._act(rows, deterministic), np.float32)
        action = action.reshape(joint.shape[0], m * d)
        return (action[0] if obs.ndim == 1 else action), state

    @property
    def _input_size(self) -> int:
        """Length of one network input (a drone's observation, or the joint one)."""
        return self.model.observation_space.shape[0]

    @property
    def label(self) -> str:
        """The method's name in comparison tables, e.g. "PPO (shared)"."""
        return f"{self.algo.upper()} ({self.mode})"

    def _act(self, rows: np.ndarray, deterministic: bool) -> np.ndarray:
        """The network's actions in [-1, 1] for `rows` of network inputs."""
        if self._norm is not None:
            rows = self._norm.normalize_obs(rows)
        return self.model.predict(rows, deterministic=deterministic)[0]

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        a_max = self.scenario.max_acceleration
        agents = [f"drone_{i}" for i in range(self.scenario.n_agents)]
        missing = [a for a in agents if a not in observations]
        if missing:
            raise KeyError(f"SB3Policy needs every drone's observation, missing {missing[:5]}")
        joint = np.concatenate([np.asarray(observations[a], np.float32) for a in agents])
        u = np.clip(self.predict(joint)[0], -1.0, 1.0).reshape(len(agents), -1) * a_max
        return {a: u[i].astype(np.float32) for i, a in enumerate(agents)}


def run_backend(run_dir: str | os.PathLike[str]) -> str:
    """The backend that wrote the run in `run_dir`: "sb3" or "rllib" (``run.json``'s
    ``backend``; runs written before RLlib existed have none and are SB3's).

    Raises:
        FileNotFoundError: Without ``run.json`` in `run_dir`.
        ValueError: On an unknown backend.
    """
    path = os.path.join(os.fspath(run_dir), "run.json")
    if not os.path.exists(path):
        raise FileNotFoundError(f"--model: no run.json in {os.fspath(run_dir)!r}; give a "
                                f"directory written by `tsymp train-rl`")
    with open(path, encoding="utf-8") as f:
        backend = json.load(f).get("backend", "sb3")
    if backend not in BACKEND_EXTRAS:
        raise ValueError(f"{path}: `backend` must be one of {sorted(BACKEND_EXTRAS)}, got "
                         f"{backend!r}")
    return backend


def require_run_extra(run_dir: str | os.PathLike[str], feature: str = "--model") -> str:
    """Checks that the extra of the run's backend is installed; returns the backend.

    A directory without ``run.json`` is checked as an SB3 run (the loader then says the
    run is missing), so a missing extra is reported first, as before RLlib runs existed.

    Raises:
        planners.extras.MissingExtraError: When it is not.
    """
    from planners.extras import require_extra

    has_run = os.path.exists(os.path.join(os.fspath(run_dir), "run.json"))
    backend = run_backend(run_dir) if has_run else "sb3"
    require_extra(*BACKEND_EXTRAS[backend], feature=feature)
    return backend


def load_policy(run_dir: str | os.PathLike[str]) -> SB3Policy:
    """The run in `run_dir` (written by ``tsymp train-rl``, either backend) as a policy
    of the shared evaluation: an :class:`SB3Policy` or a
    :class:`planners.rl.rllib_policy.RLlibPolicy`, whichever ``run.json`` names."""
    if run_backend(run_dir) == "rllib":
        from planners.rl.rllib_policy import RLlibPolicy

        return RLlibPolicy(run_dir)
    return SB3Policy(run_dir)
