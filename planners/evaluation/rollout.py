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

With events (``EvaluationConfig(events=...)``, the scenario's own or random ones), an
episode is scored against the world as it was: the Rollout records the environment's
own per-step clearances and collisions (against the drones present, disabled ones
included, and the obstacles present at that step), so ``collision_steps`` and
``min_clearance`` are the environment's; the terminal errors are measured against the
goals current at T; a disabled drone counts as neither a success nor a collision after
it fails. Success: every drone that is not disabled within ``goal_tolerance`` of its
current goal at T, no collision, and at least one such drone.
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
from tsymp_env.events import event_from_dict
from tsymp_env.metrics import terminal_errors, trajectory_metrics
from tsymp_env.options import EnvOptions
from tsymp_env.scenario import Scenario

__all__ = ["EvaluationConfig", "Rollout", "aggregate", "evaluate_policy", "make_env", "rollout",
           "score_rollout", "step_record", "world_scores", "write_evaluation"]

VIEWS = ("parallel", "gym")
_ENV = EnvOptions()  # the environment's defaults
#: The fields of `EvaluationConfig` that are environment settings (`EnvOptions`).
_ENV_FIELDS = ("dt", "n_substeps", "action_noise", "wind", "start_jitter", "events")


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
        events: Events added to the scenario's own (:mod:`tsymp_env.events`), a tuple.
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
    events: tuple = _ENV.events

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
        clearance: The environment's clearance of each drone at each sample (to the
            drones and obstacles present then), NaN where the drone was not flying,
            shape (K, n_agents).
        collided: The environment's collisions, bool (K, n_agents).
        goals: The goals current at the end, shape (n_agents, dim).
        goal_velocities: The goal velocities current at the end, shape (n_agents, dim).
        disabled: The drones disabled by the end, bool (n_agents,).
        events: The events that fired during the episode, in order.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    running_cost: float
    policy_seconds: np.ndarray
    env_seconds: np.ndarray
    clearance: np.ndarray | None = None
    collided: np.ndarray | None = None
    goals: np.ndarray | None = None
    goal_velocities: np.ndarray | None = None
    disabled: np.ndarray | None = None
    events: tuple = ()


def step_record(info: Any, par: Any, view: str) -> tuple[np.ndarray, np.ndarray, list]:
    """(clearance with NaN where not flying, collided, fired event dicts) of one sample."""
    m = par.scenario.n_agents
    clearance, collided = np.full(m, np.nan), np.zeros(m, bool)
    if view == "gym":
        flying = np.asarray(info.get("flying", np.ones(m, bool)), bool)
        clearance = np.where(flying, np.asarray(info.get("clearance", clearance), float), np.nan)
        collided = np.asarray(info.get("collided", collided), bool) & flying
        return clearance, collided, list(info.get("events", ()))
    fired: list = []
    for agent, i in info.items():
        if not i.get("disabled") and "clearance" in i:
            k = par.agent_name_mapping[agent]
            clearance[k], collided[k] = i["clearance"], i["collided"]
        fired = list(i.get("events", fired))
    return clearance, collided, fired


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
    obs, info = env.reset(seed=seed)
    if callable(getattr(policy, "reset", None)):
        policy.reset()
    states, controls, t_policy, t_env = [par.state()], [], [], []
    records = [step_record(info, par, view)]
    recurrent, first = None, True
    while True:
        start = time.perf_counter()
        if view == "parallel":  # drones that just left (disabled, crashed) get no action
            actions = {a: u for a, u in policy(obs).items() if a in par.agent_name_mapping
                       and a in par.agents}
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
        records.append(step_record(out[4], par, view))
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
    world = par.world() if callable(getattr(par, "world", None)) else None
    return Rollout(times=x[:, -1], positions=x[:, : m * d].reshape(-1, m, d),
                   velocities=x[:, m * d: 2 * m * d].reshape(-1, m, d),
                   controls=np.array(controls), running_cost=par.running_cost,
                   policy_seconds=np.array(t_policy), env_seconds=np.array(t_env),
                   clearance=np.array([r[0] for r in records]),
                   collided=np.array([r[1] for r in records]),
                   goals=None if world is None else world.goals,
                   goal_velocities=None if world is None else world.goal_velocities,
                   disabled=None if world is None else world.disabled,
                   events=tuple(event_from_dict(e) for r in records for e in r[2]))


def score_rollout(scenario: Scenario, flown: Rollout, goal_tolerance: float) -> dict[str, Any]:
    """The shared metrics of one episode plus success and timing.

    Returns:
        :func:`trajectory_metrics` (cost, cost_true, cost_control, clearance minima,
        collision_steps, terminal errors) plus ``running_cost`` (the environment's),
        ``success``, ``policy_seconds_per_step`` and ``env_seconds_per_step``.
    """
    out = trajectory_metrics(scenario, flown.times, flown.positions, flown.velocities,
                             flown.controls)
    if flown.events:  # the world changed: score against the world as it was
        out.update(world_scores(scenario, flown))
    out["running_cost"] = float(flown.running_cost)
    out["reached_time"] = float(flown.times[-1])
    out["success"] = bool(out["collision_steps"] == 0 and out["terminal_error"] is not None
                          and out["terminal_error"] <= goal_tolerance
                          and abs(flown.times[-1] - scenario.horizon) < 1e-6)
    out["policy_seconds_per_step"] = float(np.mean(flown.policy_seconds))
    out["env_seconds_per_step"] = float(np.mean(flown.env_seconds))
    return out


def world_scores(scenario: Scenario, flown: Rollout) -> dict[str, Any]:
    """The scores an episode with events gets from the world as it was.

    ``min_clearance`` and ``collision_steps`` from the environment's own per-step
    clearances (drones and obstacles present at each step, disabled drones included,
    a disabled drone's own samples excluded after it fails); the terminal errors
    against the goals current at T over the drones not disabled; ``events_fired`` and
    ``disabled`` (counts).
    """
    c = np.where(np.isnan(flown.clearance), np.inf, flown.clearance)
    lowest = float(np.min(c)) if c.size else float("inf")
    disabled = np.zeros(flown.positions.shape[1], bool) if flown.disabled is None \
        else np.asarray(flown.disabled, bool)
    out = {"min_clearance": lowest if np.isfinite(lowest) else None,
           "collision_steps": int(np.sum(flown.collided)),
           "events_fired": len(flown.events), "disabled": int(disabled.sum())}
    out.update(terminal_errors(scenario, flown.positions[-1], flown.velocities[-1],
                               goals=flown.goals, goal_velocities=flown.goal_velocities,
                               agents=~disabled))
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
                save_trajectory_gif(scenario, flown.times, flown.positions, gif,
                                    events=flown.events)
    finally:
        env.close()
    record = asdict(config) | {"events": [e.to_dict() for e in config.events]}
    return {"config": record, "scenario": scenario.name,
            "episodes": episodes, "aggregate": aggregate(episodes)}


def write_evaluation(report: dict[str, Any], out_dir: str | os.PathLike[str],
                     **extra: Any) -> str:
    """Writes ``evaluation.json`` (atomically) into `out_dir` and returns its path."""
    os.makedirs(out_dir, exist_ok=True)
    return write_json(os.path.join(os.fspath(out_dir), "evaluation.json"), {**extra, **report})
