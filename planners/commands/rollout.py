"""``tsymp rollout``: roll out a random or zero-action policy and print its metrics."""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

from planners.commands import (
    add_scenario_arguments,
    gif_path,
    require_gif_writer,
    scenario_from_args,
)
from planners.evaluation.rollout import Rollout, step_record, world_scores
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.events import event_from_dict, load_events
from tsymp_env.metrics import trajectory_metrics

__all__ = ["register", "rollout", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "rollout", help="roll out a random or zero-action policy in the environment",
        description="Run one episode of DroneSwarmEnv with random or zero actions and print "
                    "the summary metrics of tsymp_env.metrics (cost, clearances, terminal "
                    "error), the summed reward and the env's running cost.")
    add_scenario_arguments(parser)
    parser.add_argument("--steps", type=int, default=None, metavar="N",
                        help="steps to run (default: T / dt = 200)")
    parser.add_argument("--policy", choices=("random", "zero"), default="random",
                        help="uniform random accelerations or zero (default random)")
    parser.add_argument("--seed", type=int, default=0, help="seed of env and policy (0)")
    parser.add_argument("--gif", type=gif_path, default=None, metavar="OUT.gif",
                        help="also write an animated GIF of the rollout (`render` extra)")
    parser.add_argument("--events", default=None, metavar="FILE.json",
                        help="a JSON list of events (obstacles appearing, goal changes, "
                             "failures) added to the scenario's own")
    parser.set_defaults(func=run)


def rollout(scenario: Any, *, steps: int | None = None, policy: str = "random",
            seed: int = 0, events: tuple = ()) -> dict[str, Any]:
    """One episode; returns times, positions, velocities, controls, reward, env cost and
    the flown `Rollout` (with the environment's clearances and the fired events)."""
    env = DroneSwarmEnv(scenario, max_steps=steps, events=events)
    if env.max_steps < 2:
        raise ValueError(f"`--steps` must be >= 2 for the metrics, got {steps!r}")
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    records = [step_record(infos, env, "parallel")]
    s = env.scenario
    a_max = s.max_acceleration
    times, positions, velocities, controls = [0.0], [env.positions], [env.velocities], []
    total_reward = 0.0
    while env.agents:
        u = (rng.uniform(-a_max, a_max, (s.n_agents, s.dim)) if policy == "random"
             else np.zeros((s.n_agents, s.dim)))
        actions = {a: u[env.agent_name_mapping[a]].astype(np.float32) for a in env.agents}
        _, rewards, _, _, infos = env.step(actions)
        records.append(step_record(infos, env, "parallel"))
        total_reward += sum(rewards.values())
        times.append(env.time)
        positions.append(env.positions)
        velocities.append(env.velocities)
        controls.append(u)
    controls.append(controls[-1])  # zero-order hold: the last control holds to the end
    world = env.world()
    flown = Rollout(times=np.array(times), positions=np.array(positions),
                    velocities=np.array(velocities), controls=np.array(controls),
                    running_cost=env.running_cost, policy_seconds=np.zeros(0),
                    env_seconds=np.zeros(0), clearance=np.array([r[0] for r in records]),
                    collided=np.array([r[1] for r in records]), goals=world.goals,
                    goal_velocities=world.goal_velocities, disabled=world.disabled,
                    events=tuple(event_from_dict(e) for r in records for e in r[2]))
    return {"env": env, "times": flown.times, "positions": flown.positions,
            "velocities": flown.velocities, "controls": flown.controls,
            "total_reward": total_reward, "running_cost": env.running_cost, "flown": flown}


def run(args: argparse.Namespace) -> int:
    if args.gif:
        require_gif_writer()
    scenario = scenario_from_args(args)
    events = load_events(args.events) if args.events else ()
    out = rollout(scenario, steps=args.steps, policy=args.policy, seed=args.seed,
                  events=events)
    metrics = trajectory_metrics(scenario, out["times"], out["positions"], out["velocities"],
                                 out["controls"])
    if out["flown"].events:  # the world changed: scored against the world as it was
        metrics.update(world_scores(scenario, out["flown"]))
    metrics["total_reward"] = out["total_reward"]
    metrics["env_running_cost"] = out["running_cost"]
    print(f"scenario {scenario.name}: M = {scenario.n_agents}, dim = {scenario.dim}, "
          f"policy = {args.policy}, steps = {len(out['times']) - 1}, "
          f"t_end = {out['times'][-1]:g}, seed = {args.seed}")
    for key, value in metrics.items():
        text = "none" if value is None else (f"{value:.6g}" if isinstance(value, float)
                                            else str(value))
        print(f"  {key:<24} {text}")
    if args.gif:
        from tsymp_env.render import save_trajectory_gif

        os.makedirs(os.path.dirname(os.path.abspath(args.gif)), exist_ok=True)
        path = save_trajectory_gif(scenario, out["times"], out["positions"], args.gif,
                                   events=out["flown"].events)
        print(f"wrote {path}")
    return 0
