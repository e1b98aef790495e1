"""Train PPO or SAC with RLlib (extra ``rllib``): one shared policy over the multi-agent API.

:func:`train_rllib` is the RLlib backend of ``tsymp train-rl --backend rllib``. Every drone
of :class:`~planners.rl.multiagent.SwarmMultiAgentEnv` maps to one module, ``"shared"``
(parameter sharing, as the SB3 backend's mode "shared"), and RLlib's new API stack
(``EnvRunner``, ``Learner``, ``RLModule``) trains it: ``num_env_runners`` sampling actors,
``num_learners`` learner actors, on a local Ray or on the cluster at ``address``. The run
directory has the SB3 run's layout where it can:

==========================  ===========================================================
file                        content
==========================  ===========================================================
``checkpoint/``             the algorithm in RLlib's own format (``Algorithm.save_to_path``;
                            ``Algorithm.from_checkpoint`` restores it); the policy is the
                            RLModule in ``checkpoint/learner_group/learner/rl_module/shared``
``run.json``                as the SB3 run's, with ``backend: "rllib"``, the resources
                            (env runners, learners, cluster address) and one segment
``scenario.json``           the scenario in the scenario-file format
``progress.csv``            one row per training iteration: drone-steps, wall time,
                            mean episode return (summed over the drones)
==========================  ===========================================================

Training settings are :class:`~planners.rl.train.RLConfig`'s (the same reward weights,
training dt, gamma, learning rate, network widths, rollout and batch sizes), mapped onto
RLlib's names in :func:`algorithm_config`. Not mapped: SB3's ``VecNormalize`` (RLlib
trains on the raw observations and rewards) and PPO's initial log standard deviation.
Timesteps count drone-steps, as the SB3 backend's mode "shared" does.
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import asdict
from typing import Any

from planners.extras import require_extra
from planners.rl.policy import RUN_FORMAT
from planners.rl.train import RLConfig, StepProgress
from tsymp_env.atomic_io import write_json
from tsymp_env.builtins import make_scenario
from tsymp_env.checks import check_choice, check_int
from tsymp_env.scenario import Scenario, save_scenario

__all__ = ["ENV_NAME", "MODULE_ID", "algorithm_config", "module_checkpoint", "train_rllib"]

#: The name the environment is registered under (``ray.tune.registry.register_env``).
ENV_NAME = "tsymp_swarm"
#: The one module every drone maps to.
MODULE_ID = "shared"


def module_checkpoint(run_dir: str | os.PathLike[str]) -> str:
    """The directory of the trained RLModule inside a run directory."""
    return os.path.join(os.fspath(run_dir), "checkpoint", "learner_group", "learner",
                        "rl_module", MODULE_ID)


def _map_to_shared(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    return MODULE_ID


def algorithm_config(scenario: Scenario, algo: str, config: RLConfig, *, seed: int,
                     num_env_runners: int = 0, num_learners: int = 0,
                     env: str = ENV_NAME) -> Any:
    """The RLlib ``AlgorithmConfig`` of a run (new API stack).

    Args:
        scenario: The scenario.
        algo: "ppo" or "sac".
        config: The training settings (:class:`~planners.rl.train.RLConfig`).
        seed: RLlib's seed (``debugging(seed=...)``).
        num_env_runners: Remote sampling actors (0: sample in the driver).
        num_learners: Remote learner actors (0: learn in the driver).
        env: The registered environment's name.

    Returns:
        A ``PPOConfig`` or ``SACConfig``; ``.build_algo()`` makes the algorithm.
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.algorithms.sac import SACConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    check_choice("algo", algo, ("ppo", "sac"))
    check_int("num_env_runners", num_env_runners, minimum=0)
    check_int("num_learners", num_learners, minimum=0)
    copies = config.copies(algo)
    env_config = {"scenario": scenario.to_dict(), "env_kwargs": config.env_kwargs(scenario)}
    model = DefaultModelConfig(fcnet_hiddens=list(config.net_arch))
    base = PPOConfig() if algo == "ppo" else SACConfig()
    cfg = (base.environment(env, env_config=env_config)
           # The first sample of a remote runner compiles the env's step (tens of seconds
           # on a loaded machine): past RLlib's 60 s default, the iteration has no samples.
           .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=copies,
                        sample_timeout_s=600.0)
           .learners(num_learners=num_learners)
           .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_map_to_shared)
           .rl_module(rl_module_spec=MultiRLModuleSpec(
               rl_module_specs={MODULE_ID: RLModuleSpec(model_config=model)}))
           .debugging(seed=seed))
    if algo == "ppo":
        # One SB3 rollout: n_steps per slot of every copy; in env steps (M drone-steps each).
        return cfg.training(gamma=config.gamma, lr=config.learning_rate,
                            train_batch_size_per_learner=config.ppo_n_steps * copies,
                            minibatch_size=config.ppo_batch_size, num_epochs=config.ppo_epochs,
                            entropy_coeff=config.ppo_ent_coef)
    return cfg.training(gamma=config.gamma, actor_lr=config.learning_rate,
                        critic_lr=config.learning_rate, alpha_lr=config.learning_rate,
                        train_batch_size_per_learner=config.sac_batch_size,
                        num_steps_sampled_before_learning_starts=config.sac_learning_starts,
                        replay_buffer_config={"type": "MultiAgentEpisodeReplayBuffer",
                                              "capacity": config.sac_buffer_size})


def _agent_steps(result: dict[str, Any]) -> int:
    """Drone-steps sampled so far, from an iteration's result."""
    lifetime = result.get("env_runners", {}).get("num_agent_steps_sampled_lifetime", {})
    return int(sum(float(v) for v in lifetime.values()))


def _versions() -> dict[str, str]:
    import gymnasium
    import ray
    import torch

    return {"ray": ray.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__}


def _start_ray(address: str | None, num_cpus: int | None) -> bool:
    """Connects to the cluster at `address` or starts a local Ray; True if this call
    started (and so must stop) it."""
    import ray

    if ray.is_initialized():
        return False
    # The driver's working directory travels to the workers only if asked; the package
    # itself must be installed on every node (see docs/rl.md).
    if address is not None:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    return True


def _write_progress(path: str, rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["iteration"])
        writer.writeheader()
        writer.writerows(rows)


def train_rllib(scenario: Scenario | str, *, algo: str = "ppo", timesteps: int = 300_000,
                seed: int = 0, out_dir: str | os.PathLike[str] = "runs/rl",
                config: RLConfig | None = None, time_budget_s: float | None = None,
                num_env_runners: int = 0, num_learners: int = 0,
                address: str | None = None, num_cpus: int | None = None,
                progress: bool = True) -> dict[str, Any]:
    """Trains PPO or SAC with RLlib on `scenario` and writes the run directory.

    Iterates ``algo.train()`` until `timesteps` drone-steps are sampled or the time
    budget (counted from the build of the algorithm) is spent, checked between
    iterations and after at least one, then saves the checkpoint.

    Args:
        scenario: A Scenario, a built-in name or a scenario JSON path.
        algo: "ppo" or "sac".
        timesteps: Drone-steps to sample (at least one iteration runs).
        seed: RLlib's seed.
        out_dir: The run directory.
        config: Training settings (default :class:`~planners.rl.train.RLConfig`).
        time_budget_s: Stop after the iteration that passes this much wall time.
        num_env_runners: Remote sampling actors (0: the driver samples).
        num_learners: Remote learner actors (0: the driver learns).
        address: A running Ray cluster's address (``ray start --head`` prints it), or
            None for a local Ray.
        num_cpus: CPUs of the local Ray (None: all); ignored with `address`.
        progress: Show a progress bar.

    Returns:
        The contents of ``run.json``.

    Raises:
        planners.extras.MissingExtraError: Without the ``rllib`` extra.
        ValueError: On a bad algorithm, timesteps, seed, budget or resource count.
    """
    require_extra("rllib", "ray", "torch", feature="train-rl --backend rllib")
    check_choice("algo", algo, ("ppo", "sac"))
    check_int("timesteps", timesteps, minimum=1)
    check_int("seed", seed, minimum=0)
    if time_budget_s is not None and not time_budget_s > 0:
        raise ValueError(f"`time_budget_s` must be None or > 0, got {time_budget_s!r}")
    if num_cpus is not None:
        check_int("num_cpus", num_cpus, minimum=1)
    if not isinstance(scenario, Scenario):
        scenario = make_scenario(scenario)
    cfg = config or RLConfig()
    rllib_config = algorithm_config(scenario, algo, cfg, seed=seed,
                                    num_env_runners=num_env_runners, num_learners=num_learners)
    out = os.path.abspath(os.fspath(out_dir))  # RLlib's checkpoints want absolute paths
    os.makedirs(out, exist_ok=True)
    save_scenario(scenario, os.path.join(out, "scenario.json"))

    from ray.tune.registry import register_env

    from planners.rl.multiagent import env_creator

    started = _start_ray(address, num_cpus)
    try:
        register_env(ENV_NAME, env_creator)
        start = time.perf_counter()
        algorithm = rllib_config.build_algo()
        build_seconds = time.perf_counter() - start
        rows, steps = [], 0
        bar = StepProgress(timesteps, progress)
        bar.start()
        train_start = time.perf_counter()
        try:
            while not rows or (steps < timesteps and (
                    time_budget_s is None or time.perf_counter() - start < time_budget_s)):
                result = algorithm.train()
                new = _agent_steps(result)
                bar.on_chunk(new - steps)
                steps = new
                rows.append({"iteration": int(result["training_iteration"]),
                             "timesteps": steps,
                             "seconds": time.perf_counter() - start,
                             "episode_return_mean": float(result.get("env_runners", {}).get(
                                 "episode_return_mean", float("nan")))})
        finally:
            bar.close()
        seconds = time.perf_counter() - start
        train_seconds = time.perf_counter() - train_start
        algorithm.save_to_path(os.path.join(out, "checkpoint"))
        algorithm.stop()
    finally:
        if started:
            import ray

            ray.shutdown()
    _write_progress(os.path.join(out, "progress.csv"), rows)
    run = {"format": RUN_FORMAT, "schema_version": 1, "backend": "rllib",
           "scenario": scenario.to_dict(), "algo": algo, "mode": "shared", "seed": seed,
           "config": asdict(cfg), "env_kwargs": cfg.env_kwargs(scenario),
           "resources": {"num_env_runners": num_env_runners, "num_learners": num_learners,
                         "address": address, "num_cpus": num_cpus},
           "segments": [{"seed": seed, "timesteps": steps, "requested_timesteps": timesteps,
                         "iterations": len(rows), "seconds": seconds,
                         "build_seconds": build_seconds, "train_seconds": train_seconds,
                         "time_budget_s": time_budget_s, "resumed": False}],
           "total_timesteps": steps, "training_seconds": seconds, "versions": _versions()}
    write_json(os.path.join(out, "run.json"), run, indent=1)
    return run
