"""Train stable-baselines3 agents (PPO, SAC) on a scenario and load them back as policies.

:func:`train_rl` trains on one of the two views of :mod:`planners.rl.envs` (``mode
"shared"``: one policy for every drone, parameter sharing; ``"central"``: one agent
for the joint observation and action) and writes a run directory:

==========================  ===========================================================
file                        content
==========================  ===========================================================
``model.zip``               the SB3 model (cloudpickle inside: load only trusted files)
``vecnormalize.pkl``        ``VecNormalize`` statistics (observations and returns)
``run.json``                scenario, algorithm, mode, :class:`RLConfig`, environment
                            keyword arguments (the reward weights), seeds, timesteps
                            and wall time of every training segment, versions
``scenario.json``           the scenario in the scenario-file format
``monitor.csv``             one row per episode (per drone in mode "shared"): return,
                            length, time, final goal distance, collision steps
``training_curve.png``      episode return and final goal distance over timesteps
==========================  ===========================================================

:func:`load_policy` (:mod:`planners.rl.policy`) reads a run back as an
:class:`SB3Policy` with SB3's ``predict`` on the Gymnasium view's joint observation, so
:func:`planners.evaluation.evaluate_policy` scores it exactly as it scores the planners.

Rewards are the environment's and nothing else: the only change from its defaults is
the documented weight ``terminal_position_weight`` (100 instead of 10, so that the
last few centimetres to the goal matter against the running cost).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from typing import Any

from planners.extras import require_extra
from planners.rl.curve import plot_training_curve
from planners.rl.policy import RUN_FORMAT, SB3Policy, load_policy
from tsymp_env.atomic_io import write_json
from tsymp_env.builtins import make_scenario
from tsymp_env.checks import check_choice, check_float, check_int
from tsymp_env.options import EnvOptions
from tsymp_env.scenario import Scenario, save_scenario

__all__ = ["ALGOS", "MODES", "RLConfig", "SB3Policy", "StepProgress", "load_policy", "train_rl"]

ALGOS = ("ppo", "sac")
MODES = ("shared", "central")
#: The `RLConfig` fields that are environment settings (`tsymp_env.options.EnvOptions`).
_ENV_KEYS = ("control_weight", "collision_penalty", "terminal_position_weight",
             "terminal_velocity_weight", "action_noise", "start_jitter", "random_obstacles",
             "random_goal_changes", "random_failures")


@dataclass(frozen=True, kw_only=True)
class RLConfig:
    """Training settings (defaults tuned for small scenarios on 2 CPU cores).

    Args:
        train_steps_per_horizon: Environment steps per horizon while training (dt =
            T / this); the agent is evaluated at the evaluation's dt (default T / 200)
            with the same observation, a feedback law u(obs). 50 steps make the
            terminal reward 4x closer in steps than 200 and train 4x more episodes.
        n_copies: Copies of the swarm stepped together (None: 16 for PPO, 8 for SAC;
            SAC takes one gradient step per step of all copies).
        gamma: Discount factor.
        learning_rate: Adam step size.
        net_arch: Hidden layer widths of the policy and value networks.
        control_weight: ``DroneSwarmEnv`` reward weight of the running cost.
        collision_penalty: ``DroneSwarmEnv`` penalty per step in collision.
        terminal_position_weight: ``DroneSwarmEnv`` weight of |w - g|^2 at the end.
        terminal_velocity_weight: ``DroneSwarmEnv`` weight of |v - v_g|^2 at the end.
        action_noise: Training disturbance (``DroneSwarmEnv`` argument), default 0.
        start_jitter: Training start perturbation (``DroneSwarmEnv`` argument).
        random_obstacles: Pop-up circles drawn at every training reset (``DroneSwarmEnv``
            argument), default 0; with the two below, an agent trained for a changing
            world (seeded by the reset, like every other draw).
        random_goal_changes: Goal changes drawn at every training reset, default 0.
        random_failures: Drones disabled at random times at every training reset,
            default 0.
        normalize: Normalise observations and returns with ``VecNormalize``.
        ppo_n_steps: PPO rollout length per slot.
        ppo_batch_size: PPO minibatch size.
        ppo_epochs: PPO epochs per rollout.
        ppo_log_std_init: Initial log standard deviation of PPO's Gaussian actions.
        ppo_ent_coef: PPO's entropy bonus coefficient (SB3's ``ent_coef``, RLlib's
            ``entropy_coeff``); 0, both libraries' default, adds none.
        sac_buffer_size: SAC replay buffer size.
        sac_batch_size: SAC minibatch size.
        sac_learning_starts: SAC steps of random actions before learning.
        sac_gradient_steps: SAC gradient steps per step of all copies (1, the default:
            one per ``copies x drones`` transitions in mode "shared"); -1: one per
            transition (SB3's ``gradient_steps=-1``), the usual replay ratio of SAC.
    """

    train_steps_per_horizon: int = 50
    n_copies: int | None = None
    gamma: float = 0.99
    learning_rate: float = 3e-4
    net_arch: tuple[int, ...] = (64, 64)
    control_weight: float = 1.0
    collision_penalty: float = 1.0
    terminal_position_weight: float = 100.0
    terminal_velocity_weight: float = 1.0
    action_noise: float = 0.0
    start_jitter: float = 0.0
    random_obstacles: int = 0
    random_goal_changes: int = 0
    random_failures: int = 0
    normalize: bool = True
    ppo_n_steps: int = 256
    ppo_batch_size: int = 512
    ppo_epochs: int = 5
    ppo_log_std_init: float = -1.0
    ppo_ent_coef: float = 0.0
    sac_buffer_size: int = 200_000
    sac_batch_size: int = 256
    sac_learning_starts: int = 1000
    sac_gradient_steps: int = 1

    def __post_init__(self) -> None:
        for key in ("train_steps_per_horizon", "ppo_n_steps", "ppo_batch_size", "ppo_epochs",
                    "sac_buffer_size", "sac_batch_size"):
            check_int(key, getattr(self, key), minimum=1)
        if self.n_copies is not None and (not isinstance(self.n_copies, int)
                                          or self.n_copies < 1):
            raise ValueError(f"`n_copies` must be None or an int >= 1, got {self.n_copies!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"`gamma` must be in (0, 1], got {self.gamma!r}")
        for key in ("learning_rate", "sac_learning_starts", "ppo_ent_coef"):
            check_float(key, getattr(self, key), minimum=0)
        g = self.sac_gradient_steps
        if isinstance(g, bool) or not isinstance(g, int) or not (g == -1 or g >= 1):
            raise ValueError(f"`sac_gradient_steps` must be -1 or an int >= 1, got {g!r}")
        EnvOptions(**{key: getattr(self, key) for key in _ENV_KEYS})  # the env's own checks
        object.__setattr__(self, "net_arch", tuple(int(w) for w in self.net_arch))

    def copies(self, algo: str) -> int:
        """Swarm copies per training step for `algo`."""
        return self.n_copies or (16 if algo == "ppo" else 8)

    def env_kwargs(self, scenario: Scenario) -> dict[str, Any]:
        """``DroneSwarmEnv`` keyword arguments of training (the reward settings)."""
        return {"dt": scenario.horizon / self.train_steps_per_horizon,
                **{key: getattr(self, key) for key in _ENV_KEYS}}


def _make_vec_env(scenario: Scenario, algo: str, mode: str, config: RLConfig) -> Any:
    from planners.rl.envs import SharedSwarmVecEnv, make_central_vec_env

    kwargs = config.env_kwargs(scenario)
    if mode == "shared":
        return SharedSwarmVecEnv(scenario, n_copies=config.copies(algo), **kwargs)
    return make_central_vec_env(scenario, config.copies(algo), **kwargs)


def _new_model(algo: str, venv: Any, config: RLConfig, seed: int) -> Any:
    from stable_baselines3 import PPO, SAC

    arch = list(config.net_arch)
    if algo == "ppo":
        rollout = config.ppo_n_steps * venv.num_envs  # a minibatch no larger than a rollout
        return PPO("MlpPolicy", venv, n_steps=config.ppo_n_steps,
                   batch_size=min(config.ppo_batch_size, rollout), n_epochs=config.ppo_epochs,
                   ent_coef=config.ppo_ent_coef, gamma=config.gamma,
                   learning_rate=config.learning_rate, seed=seed,
                   device="cpu", policy_kwargs={"net_arch": arch,
                                                "log_std_init": config.ppo_log_std_init})
    return SAC("MlpPolicy", venv, buffer_size=config.sac_buffer_size,
               batch_size=config.sac_batch_size, learning_starts=config.sac_learning_starts,
               gradient_steps=config.sac_gradient_steps,
               gamma=config.gamma, learning_rate=config.learning_rate, seed=seed, device="cpu",
               policy_kwargs={"net_arch": arch})


class StepProgress:
    """A tqdm bar over a segment's timesteps (an observer: start / on_chunk / close).

    Args:
        total: The segment's requested timesteps.
        enabled: Draw the bar (False: a disabled tqdm, no output).
    """

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.enabled = total, enabled
        self.bar: Any = None

    def start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, unit="step", disable=not self.enabled, smoothing=0.1)

    def on_chunk(self, steps: int) -> None:
        self.bar.update(steps)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _callback(observers: list[Any], time_budget_s: float | None) -> Any:
    """The SB3 callback: tells `observers` of every vectorised step; stops on the budget."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Observed(BaseCallback):
        def _on_training_start(self) -> None:
            self.start = time.perf_counter()
            for obs in observers:
                obs.start()

        def _on_step(self) -> bool:
            for obs in observers:
                obs.on_chunk(self.training_env.num_envs)
            return time_budget_s is None or time.perf_counter() - self.start < time_budget_s

        def _on_training_end(self) -> None:
            for obs in observers:
                obs.close()

    return _Observed()


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__}


def _check_arguments(algo: str, mode: str, timesteps: int, seed: int,
                     time_budget_s: float | None) -> None:
    check_choice("algo", algo, ALGOS)
    check_choice("mode", mode, MODES)
    check_int("timesteps", timesteps, minimum=1)
    check_int("seed", seed, minimum=0)
    if time_budget_s is not None and not time_budget_s > 0:
        raise ValueError(f"`time_budget_s` must be None or > 0, got {time_budget_s!r}")


def _resumed_run(out: str, scenario: Scenario, algo: str,
                 mode: str) -> tuple[dict[str, Any], RLConfig, int]:
    """The record of the run in `out`, its config and the next segment's seed."""
    run_path = os.path.join(out, "run.json")
    if not os.path.exists(run_path):
        raise FileNotFoundError(f"--resume: no run.json in {out!r}; train without --resume "
                                f"first")
    with open(run_path, encoding="utf-8") as f:
        run = json.load(f)
    for key, value in (("algo", algo), ("mode", mode)):
        if run[key] != value:
            raise ValueError(f"--resume: the run in {out!r} has {key} {run[key]!r}, got "
                             f"{value!r}")
    if Scenario.from_dict(run["scenario"]).to_dict() != scenario.to_dict():
        raise ValueError(f"--resume: the run in {out!r} was trained on scenario "
                         f"{run['scenario']['name']!r}, got {scenario.name!r}")
    cfg = RLConfig(**{**run["config"], "net_arch": tuple(run["config"]["net_arch"])})
    return run, cfg, run["seed"] + len(run["segments"])


def _new_run(scenario: Scenario, algo: str, mode: str, seed: int,
             cfg: RLConfig) -> dict[str, Any]:
    """The record of a new run (no segment yet)."""
    return {"format": RUN_FORMAT, "schema_version": 1, "scenario": scenario.to_dict(),
            "algo": algo, "mode": mode, "seed": seed, "config": asdict(cfg),
            "env_kwargs": cfg.env_kwargs(scenario), "segments": [],
            "total_timesteps": 0, "training_seconds": 0.0, "versions": _versions()}


def _monitored_env(scenario: Scenario, algo: str, mode: str, cfg: RLConfig, out: str,
                   resume: bool) -> Any:
    """The training environment: VecMonitor writing ``monitor.csv``, then VecNormalize."""
    from stable_baselines3.common.monitor import ResultsWriter
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VecMonitor(_make_vec_env(scenario, algo, mode, cfg))
    venv.results_writer = ResultsWriter(os.path.join(out, "monitor.csv"),
                                        header={"scenario": scenario.name, "algo": algo,
                                                "mode": mode},
                                        extra_keys=("final_goal_distance", "collision_steps"),
                                        override_existing=not resume)
    venv.info_keywords = ("final_goal_distance", "collision_steps")
    if resume and cfg.normalize:
        venv = VecNormalize.load(os.path.join(out, "vecnormalize.pkl"), venv)
        venv.training = True
    elif cfg.normalize:
        venv = VecNormalize(venv, gamma=cfg.gamma)
    return venv


def _model(algo: str, venv: Any, cfg: RLConfig, seed: int, out: str, resume: bool) -> Any:
    """The run's saved model on `venv` (reseeded) on resume, else a new one."""
    from stable_baselines3 import PPO, SAC

    if not resume:
        return _new_model(algo, venv, cfg, seed)
    model = (PPO if algo == "ppo" else SAC).load(os.path.join(out, "model.zip"), env=venv,
                                                 device="cpu")
    model.set_random_seed(seed)
    return model


def _learn(model: Any, timesteps: int, callback: Any, resume: bool,
           torch_threads: int | None) -> float:
    """Runs ``model.learn`` with `torch_threads` intra-op threads; returns its wall time."""
    import torch

    threads = torch.get_num_threads()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    start = time.perf_counter()
    try:
        model.learn(timesteps, callback=callback, reset_num_timesteps=not resume)
    finally:
        torch.set_num_threads(threads)
    return time.perf_counter() - start


def _save_segment(model: Any, venv: Any, cfg: RLConfig, out: str, run: dict[str, Any],
                  segment: dict[str, Any]) -> None:
    """Saves the model and statistics and appends `segment` to ``run.json``."""
    model.save(os.path.join(out, "model.zip"))
    if cfg.normalize:
        venv.save(os.path.join(out, "vecnormalize.pkl"))
    venv.close()
    run["segments"].append(segment)
    run["total_timesteps"] = int(model.num_timesteps)
    run["training_seconds"] = float(sum(s["seconds"] for s in run["segments"]))
    write_json(os.path.join(out, "run.json"), run, indent=1)


def train_rl(scenario: Scenario | str, *, algo: str = "ppo", timesteps: int = 300_000,
             mode: str = "shared", seed: int = 0, out_dir: str | os.PathLike[str] = "runs/rl",
             resume: bool = False, config: RLConfig | None = None,
             time_budget_s: float | None = None, progress: bool = True,
             torch_threads: int | None = 1) -> dict[str, Any]:
    """Trains PPO or SAC on `scenario` and writes the run directory (see the module).

    One call is one training segment: open (or resume) the run, build the monitored
    environment and the model, learn with the observers (a progress bar) and the
    time budget, save the segment, draw the curve.

    Args:
        scenario: A Scenario, a built-in name or a scenario JSON path.
        algo: "ppo" or "sac".
        timesteps: Training timesteps of this call (slot-steps: in mode "shared" each
            drone's step counts).
        mode: "shared" (one policy per drone, parameter sharing) or "central".
        seed: Seed of the networks, the action sampling and the environment; a resumed
            segment uses ``seed + segment index`` (recorded in ``run.json``).
        out_dir: The run directory.
        resume: Continue the run in `out_dir` (same scenario, algorithm and mode; its
            recorded config is used).
        config: Training settings (default :class:`RLConfig`); ignored on resume.
        time_budget_s: Stop this segment after this many seconds of wall time.
        progress: Show a progress bar.
        torch_threads: Torch intra-op threads while training (restored afterwards); one
            thread is several times faster for these small networks on a loaded machine
            (SAC on single_obstacle, 2 cores under load: 17 steps per second with
            torch's default threads, 69 with one). None: leave as is.

    Returns:
        The contents of ``run.json``.

    Raises:
        ValueError: On a bad algorithm, mode, timesteps or seed, or a resume that does
            not match the run in `out_dir`.
        FileNotFoundError: On resume without a run in `out_dir`.
    """
    # Checked before training: the curve (matplotlib) is drawn only once training ends.
    require_extra("rl", "stable_baselines3", "torch", feature="train_rl")
    require_extra("render", "matplotlib", feature="train_rl's training curve")
    _check_arguments(algo, mode, timesteps, seed, time_budget_s)
    if not isinstance(scenario, Scenario):
        scenario = make_scenario(scenario)
    out = os.fspath(out_dir)
    if resume:
        run, cfg, seed = _resumed_run(out, scenario, algo, mode)
    else:
        cfg = config or RLConfig()
        run = _new_run(scenario, algo, mode, seed, cfg)
    os.makedirs(out, exist_ok=True)
    save_scenario(scenario, os.path.join(out, "scenario.json"))
    venv = _monitored_env(scenario, algo, mode, cfg, out, resume)
    model = _model(algo, venv, cfg, seed, out, resume)
    before = model.num_timesteps
    seconds = _learn(model, timesteps, _callback([StepProgress(timesteps, progress)],
                                                 time_budget_s), resume, torch_threads)
    _save_segment(model, venv, cfg, out, run, {
        "seed": seed, "timesteps": int(model.num_timesteps - before),
        "torch_threads": torch_threads, "requested_timesteps": timesteps, "seconds": seconds,
        "time_budget_s": time_budget_s, "resumed": bool(resume)})
    plot_training_curve(os.path.join(out, "monitor.csv"), os.path.join(out, "training_curve.png"),
                        title=f"{algo.upper()} ({mode}) on {scenario.name}")
    return run
