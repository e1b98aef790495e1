"""Roll any policy out in the drone-swarm environment and score it with the shared metrics.

One loop for every kind of policy, so planners and RL agents compare like with like:

- ``view="parallel"``: the policy is called on ``DroneSwarmEnv``'s observation dict
  and returns the action dict (the plan policies of :mod:`planners.policies`, or any
  callable with that convention);
- ``view="gym"``: the policy's ``predict(observation, state, episode_start,
  deterministic)`` (stable-baselines3's signature) is called on the centralised
  ``DroneSwarmGymEnv`` view; an SB3 model, or a plan policy, goes through here.

The rolled-out trajectory is read from the environment's true state
(``DroneSwarmEnv.state()`` after every step) and scored by
:func:`tsymp_env.metrics.trajectory_metrics` against the scenario's true drone
radius, whatever margin the plan was made with. Disturbances (Gaussian action
noise, constant wind, start jitter) are the environment's, seeded by
``reset(seed=seed + episode)``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np

from tsymp_env.atomic_io import write_json
from tsymp_env.checks import check_choice, check_float, check_int
from tsymp_env.metrics import trajectory_metrics
from tsymp_env.options import EnvOptions
from tsymp_env.scenario import Scenario

__all__ = ["EvaluationConfig", "Rollout", "aggregate", "evaluate_policy", "make_env", "rollout",
           "score_rollout", "write_evaluation"]

VIEWS = ("parallel", "gym")
_ENV = EnvOptions()  # the environment's defaults
#: The fields of `EvaluationConfig` that are environment settings (`EnvOptions`).
_ENV_FIELDS = ("dt", "n_substeps", "action_noise", "wind", "start_jitter")


@dataclass(frozen=True, kw_only=True)
class EvaluationConfig:
    """How policies are evaluated.

    Args:
        episodes: Number of seeded episodes, >= 1.
        seed: Episode i is reset with seed `seed + i`.
        action_noise: Std of the Gaussian noise on each acceleration component per step.
        wind: Constant wind acceleration, shape (dim,), or None.
        start_jitter: Radius of the uniform start perturbation.
        goal_tolerance: Success needs every drone within this distance of its goal at T.
        view: "parallel" (``policy(obs_dict)``) or "gym" (``policy.predict(obs)``).
        dt: Environment step (None: the environment's default T / 200).
        n_substeps: RK4 substeps per step.
    """

    episodes: int = 20
    seed: int = 0
    action_noise: float = _ENV.action_noise
    wind: tuple[float, ...] | None = _ENV.wind
    start_jitter: float = _ENV.start_jitter
    goal_tolerance: float = 0.02
    view: str = "parallel"
    dt: float | None = _ENV.dt
    n_substeps: int = _ENV.n_substeps

    def __post_init__(self) -> None:
        object.__setattr__(self, "episodes", check_int("episodes", self.episodes, minimum=1))
        object.__setattr__(self, "seed", check_int("seed", self.seed, minimum=0))
        check_float("goal_tolerance", self.goal_tolerance, minimum=0, exclusive=True,
                    finite=False)
        check_choice("view", self.view, VIEWS)
        options = self.env_options()  # validates the environment's settings, in one place
        for name in _ENV_FIELDS:
            object.__setattr__(self, name, getattr(options, name))

    def env_options(self, render_mode: str | None = None) -> EnvOptions:
        """The environment's settings of this evaluation."""
        return EnvOptions(render_mode=render_mode,
                          **{name: getattr(self, name) for name in _ENV_FIELDS})


def make_env(scenario: Scenario, config: EvaluationConfig,
             render_mode: str | None = None) -> Any:
    """The environment of `config.view` with the configured disturbances."""
    options = config.env_options(render_mode)
    if config.view == "gym":
        from tsymp_env.gym_env import DroneSwarmGymEnv

        return DroneSwarmGymEnv(scenario, options=options)
    from tsymp_env.env import DroneSwarmEnv

    return DroneSwarmEnv(scenario, options=options)


def parallel_env_of(env: Any) -> Any:
    """The ``DroneSwarmEnv`` inside `env` (itself, or the one a Gymnasium view wraps)."""
    for _ in range(8):
        if hasattr(env, "state") and hasattr(env, "possible_agents"):
            return env
        inner = next((getattr(env, a) for a in ("par_env", "parallel_env", "env", "unwrapped")
                      if getattr(env, a, None) not in (None, env)), None)
        if inner is None:
            break
        env = inner
    raise TypeError(f"cannot find the DroneSwarmEnv inside {type(env).__name__}")


class Rollout(NamedTuple):
    """One episode as flown.

    Attributes:
        times: Step times, shape (K,).
        positions: True positions, shape (K, n_agents, dim).
        velocities: True velocities, shape (K, n_agents, dim).
        controls: Commanded (clipped) accelerations held over each step, padded with the
            last one at T, shape (K, n_agents, dim).
        running_cost: The environment's running cost of the episode.
        policy_seconds: Wall time of the policy's calls, per step, shape (K - 1,).
        env_seconds: Wall time of ``env.step``, per step, shape (K - 1,).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    running_cost: float
    policy_seconds: np.ndarray
    env_seconds: np.ndarray


def rollout(policy: Any, env: Any, *, seed: int, view: str = "parallel") -> Rollout:
    """Flies one episode of `policy` in `env` (reset with `seed`).

    Args:
        policy: For ``view="parallel"`` a callable on the observation dict returning the
            action dict; for ``view="gym"`` anything with SB3's ``predict``.
        env: A ``DroneSwarmEnv`` (parallel) or ``DroneSwarmGymEnv`` (gym).
        seed: Reset seed (jitter and noise).
        view: "parallel" or "gym".
    """
    check_choice("view", view, VIEWS)
    if view == "parallel" and not callable(policy):
        raise TypeError(f"with view='parallel' the policy must be callable on the observation "
                        f"dict, got {type(policy).__name__}; use view='gym' for SB3 models")
    if view == "gym" and not callable(getattr(policy, "predict", None)):
        raise TypeError(f"with view='gym' the policy needs predict(observation, ...), got "
                        f"{type(policy).__name__}")
    par = parallel_env_of(env)
    a_max = par.scenario.max_acceleration
    obs, _ = env.reset(seed=seed)
    if callable(getattr(policy, "reset", None)):
        policy.reset()
    states, controls, t_policy, t_env = [par.state()], [], [], []
    recurrent, first = None, True
    while True:
        start = time.perf_counter()
        if view == "parallel":
            actions = policy(obs)
            u = np.array([np.asarray(actions[a], np.float64) for a in par.agents])
        else:
            action, recurrent = policy.predict(obs, state=recurrent,
                                               episode_start=np.array([first]),
                                               deterministic=True)
            actions = action
            u = np.clip(np.asarray(action, np.float64), -1.0, 1.0).reshape(-1, par.scenario.dim)
            u = u * a_max
        t_policy.append(time.perf_counter() - start)
        full = np.zeros_like(par.scenario.starts)
        full[[par.agent_name_mapping[a] for a in par.agents]] = np.clip(u, -a_max, a_max)
        controls.append(full)
        start = time.perf_counter()
        out = env.step(actions)
        t_env.append(time.perf_counter() - start)
        states.append(par.state())
        first = False
        if view == "parallel":
            obs = out[0]
            if not par.agents:
                break
        else:
            obs = out[0]
            if out[2] or out[3]:
                break
    x = np.array(states)
    m, d = par.scenario.n_agents, par.scenario.dim
    controls.append(controls[-1])
    return Rollout(times=x[:, -1], positions=x[:, : m * d].reshape(-1, m, d),
                   velocities=x[:, m * d: 2 * m * d].reshape(-1, m, d),
                   controls=np.array(controls), running_cost=par.running_cost,
                   policy_seconds=np.array(t_policy), env_seconds=np.array(t_env))


def score_rollout(scenario: Scenario, flown: Rollout, goal_tolerance: float) -> dict[str, Any]:
    """The shared metrics of one episode plus success and timing.

    Returns:
        :func:`trajectory_metrics` (cost, cost_true, cost_control, clearance minima,
        collision_steps, terminal errors) plus ``running_cost`` (the environment's),
        ``success``, ``policy_seconds_per_step`` and ``env_seconds_per_step``.
    """
    out = trajectory_metrics(scenario, flown.times, flown.positions, flown.velocities,
                             flown.controls)
    out["running_cost"] = float(flown.running_cost)
    out["reached_time"] = float(flown.times[-1])
    out["success"] = bool(out["collision_steps"] == 0 and out["terminal_error"] <= goal_tolerance
                          and abs(flown.times[-1] - scenario.horizon) < 1e-6)
    out["policy_seconds_per_step"] = float(np.mean(flown.policy_seconds))
    out["env_seconds_per_step"] = float(np.mean(flown.env_seconds))
    return out


def aggregate(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std (population) of every numeric metric over episodes, plus totals."""
    out: dict[str, Any] = {"episodes": len(episodes)}
    keys = [k for k, v in episodes[0].items() if isinstance(v, bool | int | float) or v is None]
    for key in keys:
        values = [float(e[key]) for e in episodes if e.get(key) is not None]
        if values:
            out[key] = {"mean": float(np.mean(values)), "std": float(np.std(values)),
                        "min": float(np.min(values)), "max": float(np.max(values))}
    out["success_rate"] = float(np.mean([e["success"] for e in episodes]))
    out["collision_steps_total"] = int(sum(e["collision_steps"] for e in episodes))
    out["episodes_with_collision"] = int(sum(e["collision_steps"] > 0 for e in episodes))
    return out


def evaluate_policy(policy: Any, scenario: Scenario, config: EvaluationConfig, *,
                    gif: str | os.PathLike[str] | None = None,
                    env_factory: Callable[[Scenario, EvaluationConfig, str | None], Any]
                    | None = None) -> dict[str, Any]:
    """Rolls `policy` out for `config.episodes` seeded episodes and scores each.

    Args:
        policy: A plan policy, an SB3 model (with ``view="gym"``) or any policy with
            the view's call convention. A policy with ``bind(env)`` is bound first,
            which refuses a plan that does not match the environment.
        scenario: The environment's scenario (the true geometry and radius).
        config: Episodes, seeds, disturbances, tolerance, view.
        gif: Write the first episode's flown trajectory as an animated GIF here.
        env_factory: Builds the environment ``(scenario, config, render_mode)``
            (default :func:`make_env`).

    Returns:
        ``{"config", "scenario", "episodes": [per-episode metrics], "aggregate"}``.
    """
    factory = env_factory or make_env
    env = factory(scenario, config, None)
    if callable(getattr(policy, "bind", None)):
        policy.bind(env)
    episodes = []
    try:
        for i in range(config.episodes):
            flown = rollout(policy, env, seed=config.seed + i, view=config.view)
            record = {"episode": i, "seed": config.seed + i,
                      **score_rollout(scenario, flown, config.goal_tolerance)}
            stats = getattr(policy, "stats", None)
            if isinstance(stats, dict):
                record.update({f"policy_{k}": v for k, v in stats.items()
                               if isinstance(v, int | float)})
            episodes.append(record)
            if gif is not None and i == 0:
                from tsymp_env.render import save_trajectory_gif

                os.makedirs(os.path.dirname(os.path.abspath(gif)), exist_ok=True)
                save_trajectory_gif(scenario, flown.times, flown.positions, gif)
    finally:
        env.close()
    return {"config": asdict(config), "scenario": scenario.name,
            "episodes": episodes, "aggregate": aggregate(episodes)}


def write_evaluation(report: dict[str, Any], out_dir: str | os.PathLike[str],
                     **extra: Any) -> str:
    """Writes ``evaluation.json`` (atomically) into `out_dir` and returns its path."""
    os.makedirs(out_dir, exist_ok=True)
    return write_json(os.path.join(os.fspath(out_dir), "evaluation.json"), {**extra, **report})
