"""Drone-steps per second of RL training: SB3, RLlib (1 and 2 env runners) and the core alone.

Run (both backends need one venv with the ``rl`` and ``rllib`` extras)::

    python benchmarks/rl_throughput.py            # four_agents, 30 s of training per row
    python benchmarks/rl_throughput.py --quick    # a few seconds per row, to check it runs

Rows, all on one scenario with the training settings of ``planners.rl.train.RLConfig``
(dt = T / 50, the same copies per sampler):

- ``batched core``: ``jax.jit(jax.vmap(core.step))`` of the copies, random actions; the
  ceiling for any sampler on this machine;
- ``SB3 adapter, sampling``: ``SharedSwarmVecEnv.step`` alone, random actions;
- ``SB3 PPO training``: ``train_rl`` end to end (sampling and learning), after a
  one-step warm-up run that compiles the batched step;
- ``RLlib env, sampling``: ``SwarmMultiAgentEnv.step`` alone, and RLlib's own
  ``ParallelPettingZooEnv`` around ``DroneSwarmEnv``, random actions;
- ``RLlib PPO training, N env runners``: ``train_rllib`` with N = 1 and 2 remote samplers
  and a local learner; drone-steps over the time spent in ``algo.train()`` (the
  build of the actors, reported apart, excluded).

A drone-step is one drone's step (the unit of ``--timesteps``). Rows whose backend is not
installed are reported as skipped. Prints a table and writes
``benchmarks/results/rl_throughput.json`` (``--out``). The numbers depend on the load of
the machine: the JSON records the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from typing import Any

import numpy as np

from tsymp_env.atomic_io import write_json
from tsymp_env.builtins import make_scenario

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                       "rl_throughput.json")


def _core_rate(scenario: Any, kwargs: dict, copies: int, steps: int) -> float:
    import jax
    import jax.numpy as jnp

    from planners.rl.envs import SharedSwarmVecEnv

    venv = SharedSwarmVecEnv(scenario, n_copies=copies, **kwargs)
    venv.reset()
    m, d = scenario.n_agents, scenario.dim
    u = jnp.zeros((copies, m, d), venv._dtype)
    state = venv._state
    state, out = venv._step_fn(state, u, u)  # compiled outside the timing
    jax.block_until_ready(out.obs)
    start = time.perf_counter()
    for _ in range(steps):
        state, out = venv._step_fn(state, u, u)
    jax.block_until_ready(out.obs)
    return copies * m * steps / (time.perf_counter() - start)


def _sb3_sampling_rate(scenario: Any, kwargs: dict, copies: int, steps: int) -> float:
    from planners.rl.envs import SharedSwarmVecEnv

    venv = SharedSwarmVecEnv(scenario, n_copies=copies, **kwargs)
    venv.seed(0)
    venv.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, venv.num_envs, scenario.dim))
    venv.step(actions[0])
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    return venv.num_envs * steps / (time.perf_counter() - start)


def _multi_agent_rate(env: Any, steps: int, scale: float) -> float:
    obs, _ = env.reset(seed=0)
    agents = sorted(obs)
    rng = np.random.default_rng(0)
    actions = [{a: (scale * rng.uniform(-1, 1, 2)).astype(np.float32) for a in agents}
               for _ in range(steps)]
    env.step(actions[0])  # compiles the step outside the timing
    start = time.perf_counter()
    for a in actions:
        _, _, terminateds, truncateds, _ = env.step(a)
        if terminateds["__all__"] or truncateds["__all__"]:
            env.reset()
    return len(agents) * steps / (time.perf_counter() - start)


def _sb3_training(scenario: Any, seconds: float) -> dict[str, Any]:
    from planners.rl.train import train_rl

    with tempfile.TemporaryDirectory() as out:  # compiles the batched step and warms torch
        train_rl(scenario, algo="ppo", timesteps=1, seed=0, out_dir=out, progress=False)
    with tempfile.TemporaryDirectory() as out:
        run = train_rl(scenario, algo="ppo", timesteps=10**9, seed=0, out_dir=out,
                       time_budget_s=seconds, progress=False)
    seg = run["segments"][-1]
    return {"rate": seg["timesteps"] / seg["seconds"], "timesteps": seg["timesteps"],
            "seconds": seg["seconds"]}


def _rllib_training(scenario: Any, seconds: float, runners: int) -> dict[str, Any]:
    from planners.rl.rllib import train_rllib

    with tempfile.TemporaryDirectory() as out:
        run = train_rllib(scenario, algo="ppo", timesteps=10**9, seed=0, out_dir=out,
                          time_budget_s=seconds, num_env_runners=runners, progress=False)
    seg = run["segments"][-1]
    return {"rate": seg["timesteps"] / seg["train_seconds"], "timesteps": seg["timesteps"],
            "seconds": seg["train_seconds"], "build_seconds": seg["build_seconds"],
            "iterations": seg["iterations"]}


def _available(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="four_agents")
    parser.add_argument("--train-seconds", type=float, default=30.0,
                        help="training wall time per training row (default 30)")
    parser.add_argument("--steps", type=int, default=2000, help="steps of the sampling rows")
    parser.add_argument("--quick", action="store_true",
                        help="10 s of training per row, 200 sampling steps")
    parser.add_argument("--out", default=RESULTS)
    args = parser.parse_args(argv)
    if args.quick:
        args.train_seconds, args.steps = 10.0, 200

    from planners.rl.train import RLConfig

    scenario = make_scenario(args.scenario)
    cfg = RLConfig()
    kwargs = cfg.env_kwargs(scenario)
    copies = cfg.copies("ppo")
    load_before = os.getloadavg()
    rows: list[dict[str, Any]] = []

    def add(name: str, fn: Any, needs: str) -> None:
        if not _available(needs):
            rows.append({"row": name, "skipped": f"needs {needs}"})
            print(f"{name:<42} skipped ({needs} not installed)", flush=True)
            return
        value = fn()
        row = {"row": name, **(value if isinstance(value, dict) else {"rate": value})}
        rows.append(row)
        print(f"{name:<42} {row['rate']:>12,.0f} drone-steps/s", flush=True)

    add(f"batched core ({copies} copies)",
        lambda: _core_rate(scenario, kwargs, copies, args.steps * 5), "jax")
    add(f"SB3 adapter, sampling ({copies} copies)",
        lambda: _sb3_sampling_rate(scenario, kwargs, copies, args.steps), "stable_baselines3")
    add("SB3 PPO training (shared adapter)",
        lambda: _sb3_training(scenario, args.train_seconds), "stable_baselines3")

    def rllib_env(native: bool) -> float:
        from planners.rl.multiagent import env_creator, make_pettingzoo_env

        config = {"scenario": scenario.to_dict(), "env_kwargs": kwargs}
        env = env_creator(config) if native else make_pettingzoo_env(config)
        return _multi_agent_rate(env, args.steps, 1.0 if native else
                                 scenario.max_acceleration)

    add("RLlib env, sampling (SwarmMultiAgentEnv)", lambda: rllib_env(True), "ray")
    add("RLlib env, sampling (ParallelPettingZooEnv)", lambda: rllib_env(False), "ray")
    for runners in (1, 2):
        add(f"RLlib PPO training, {runners} env runner(s)",
            lambda r=runners: _rllib_training(scenario, args.train_seconds, r), "ray")
    record = {"benchmark": "rl_throughput", "scenario": scenario.name,
              "n_agents": scenario.n_agents, "copies": copies, "quick": args.quick,
              "train_seconds": args.train_seconds, "sampling_steps": args.steps,
              "command": " ".join(["benchmarks/rl_throughput.py", *(argv or sys.argv[1:])]),
              "load_average_before": load_before, "load_average_after": os.getloadavg(),
              "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
              "rows": rows}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_json(args.out, record, indent=1)
    print(f"wrote {os.path.relpath(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
