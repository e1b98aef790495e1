"""Agent-steps per second of the drone-swarm env, its batched core and MPE2's simple_spread.

Run:  .venv/bin/python benchmarks/env_throughput.py [--quick]

Measures, in one run on the same machine:

- ``DroneSwarmEnv`` (PettingZoo parallel API, one jitted call per step) on room_swap
  with M = 8 and M = 64, random actions given as the per-agent dicts of the API;
- the batched core (``tsymp_env.batch``): 1024 copies of room_swap M = 8, whole
  episodes inside one ``lax.scan`` (random policy drawn inside the scan);
- MPE2's simple_spread parallel env with N = 10 and N = 30, continuous actions, when
  ``mpe2`` is installed (``pip install -r benchmarks/requirements.txt``): the module
  ``simple_spread_v4`` of mpe2 1.2 or, under its old name, ``simple_spread_v3`` of
  mpe2 1.1 (the same parallel_env arguments). The JSON records which one ran.

Random actions for the PettingZoo envs are drawn before the timed loop, so both sides
time only ``step`` and the dict building. Compilation is excluded (one warm-up
episode). Prints a table and writes ``benchmarks/results/env_throughput.json``.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "env_throughput.json"


def _time_parallel_env(env: Any, n_steps: int, episode_steps: int, seed: int = 0) -> float:
    """Agent-steps per second of `env.step` with pre-drawn random actions."""
    agents = list(env.possible_agents)
    space = env.action_space(agents[0])
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high,
                          (episode_steps, len(agents), *space.shape)).astype(np.float32)
    env.reset(seed=seed)
    for k in range(min(episode_steps, 5)):  # warm-up (compiles the jitted step)
        env.step(dict(zip(agents, actions[k])))
    done, agent_steps, t = 0, 0, 0
    elapsed = 0.0
    while done < n_steps:
        env.reset(seed=seed)
        t = 0
        start = time.perf_counter()
        while env.agents and t < episode_steps and done < n_steps:
            live = env.agents
            env.step({a: actions[t, i] for i, a in enumerate(live)})
            agent_steps += len(live)
            t += 1
            done += 1
        elapsed += time.perf_counter() - start
    return agent_steps / elapsed


def bench_drone_env(m: int, n_steps: int) -> dict[str, Any]:
    from tsymp_env import DroneSwarmEnv, make_scenario

    env = DroneSwarmEnv(make_scenario("room_swap", n_agents=m))
    rate = _time_parallel_env(env, n_steps, env.max_steps)
    return {"name": f"DroneSwarmEnv room_swap M={m}", "agents": m, "copies": 1,
            "agent_steps_per_s": rate}


def bench_batched(m: int, n_envs: int, repeats: int) -> dict[str, Any]:
    import jax

    from tsymp_env import make_scenario
    from tsymp_env.batch import BatchedDroneSwarm

    batch = BatchedDroneSwarm(make_scenario("room_swap", n_agents=m), n_envs=n_envs)
    jax.block_until_ready(batch.rollout(jax.random.key(0), policy=batch.random_policy))
    best = np.inf
    for r in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(batch.rollout(jax.random.key(r + 1), policy=batch.random_policy))
        best = min(best, time.perf_counter() - start)
    agent_steps = batch.max_steps * n_envs * m
    return {"name": f"batched core (lax.scan) {n_envs} x room_swap M={m}", "agents": m,
            "copies": n_envs, "agent_steps_per_s": agent_steps / best}


# mpe2 1.2 renamed simple_spread_v3 to simple_spread_v4; newest first.
SIMPLE_SPREAD_MODULES = ("mpe2.simple_spread_v4", "mpe2.simple_spread_v3")


def simple_spread() -> Any | None:
    """MPE2's simple_spread module (the first of `SIMPLE_SPREAD_MODULES` found), else None."""
    for name in SIMPLE_SPREAD_MODULES:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    return None


def bench_mpe(n: int, n_steps: int) -> dict[str, Any] | None:
    module = simple_spread()
    if module is None:
        return None
    env = module.parallel_env(N=n, continuous_actions=True, max_cycles=25)
    rate = _time_parallel_env(env, n_steps, 25)
    return {"name": f"MPE2 simple_spread N={n} (continuous)", "agents": n, "copies": 1,
            "agent_steps_per_s": rate, "module": module.__name__}


def _version(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test)")
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"JSON file ({RESULTS})")
    args = parser.parse_args(argv)
    steps = 60 if args.quick else 1000
    rows = [bench_drone_env(8, steps), bench_drone_env(64, steps),
            bench_batched(8, 64 if args.quick else 1024, 1 if args.quick else 3)]
    for n in (10, 30):
        row = bench_mpe(n, 30 if args.quick else 400)
        if row is not None:
            rows.append(row)
    mpe30 = next((r["agent_steps_per_s"] for r in rows if "N=30" in r["name"]), None)
    print(f"{'benchmark':<48} {'agent-steps/s':>14} {'x MPE2 N=30':>12}")
    for r in rows:
        ratio = "" if mpe30 is None else f"{r['agent_steps_per_s'] / mpe30:.1f}"
        print(f"{r['name']:<48} {r['agent_steps_per_s']:>14,.0f} {ratio:>12}")
    import jax

    meta = {"command": "python benchmarks/env_throughput.py" + (" --quick" * args.quick),
            "quick": args.quick, "python": platform.python_version(),
            "machine": platform.machine(), "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0], "jax": jax.__version__,
            "mpe2": _version("mpe2"),
            "time": time.strftime("%Y-%m-%d %H:%M:%S")}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from tsymp_env.atomic_io import write_json

    write_json(args.out, {"meta": meta, "results": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
