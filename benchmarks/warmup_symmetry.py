"""The four-drone warm-up phase alone, per seed: is its first-order solution symmetric?

Runs the trainer's warm-up tasks alone (:func:`planners.tsympocnet.trainer.run_tasks` on
the warm-up tasks of :func:`~planners.tsympocnet.trainer.plan_tasks`: the same network
initialisation ``fold_in(key, 1000)``, task keys ``fold_in(key, task)``, (eps, l) stages,
Adam then L-BFGS per stage as :func:`~planners.tsympocnet.trainer.train` with
``warmup``) on the first-order problem w' = u of ``four_agents``, and reports per seed:

- ``symmetry_error``, ``symmetric_rotating``: the benchmark's quarter-turn criterion
  (:func:`planners.validation.symmetry.quarter_turn_symmetry`) on the first-order trajectory;
- ``velocity_symmetry_error``: max_i |u_{i+1}(0) - R u_i(0)|, the symmetry of the
  boundary velocities the warm-up hands to the Newtonian problem (the benchmark's
  ``warmup_velocity_symmetry_error`` also includes t = T);
- ``cost``: trapezoid of 1/2 sum |u|^2 on 201 uniform times.

Usage::

    .venv/bin/python benchmarks/warmup_symmetry.py --seeds 0,1,2,3,4 --scale 0.05
    .venv/bin/python benchmarks/warmup_symmetry.py --seeds 0,2 --config '{"penalty": "sum"}'
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from planners.problem import ControlProblem
from planners.tsympocnet.loss import tsympocnet_model
from planners.tsympocnet.presets import preset
from planners.tsympocnet.trainer import Trainer, plan_tasks, run_tasks, task_data, warmup_problem
from tsymp_env.builtins import make_scenario

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from planners.validation.symmetry import quarter_turn_symmetry, velocity_symmetry_error  # noqa: E402


def warmup_only(seed: int, cfg: Any) -> dict[str, Any]:
    """The warm-up phase of ``train`` for one seed, and its symmetry figures."""
    start = time.perf_counter()
    problem = ControlProblem.from_scenario(make_scenario("four_agents"), **cfg.problem_options())
    warm = warmup_problem(problem)
    tr = Trainer(tsympocnet_model(warm, cfg), warm, cfg)
    tasks = [t for t in plan_tasks(cfg, with_warmup=True) if t.phase == "warmup"]
    params, _ = run_tasks({"warmup": tr}, tasks, key=jax.random.PRNGKey(seed))
    data = task_data(tr, tasks[-1], None)
    t = jnp.linspace(0.0, warm.horizon, 201)
    x, p, _, _ = tr.model.trajectory(params, data.latent, t)
    w, u = np.asarray(x, np.float64).reshape(-1, 4, 2), np.asarray(p, np.float64).reshape(-1, 4, 2)
    u0 = u[0]
    return {"seed": seed, **quarter_turn_symmetry(w, u)._asdict(),
            "velocity_symmetry_error": velocity_symmetry_error(u0),
            "cost": float(np.trapezoid(0.5 * np.sum(u**2, axis=(1, 2)), np.asarray(t))),
            "u0": u0.tolist(), "runtime_s": time.perf_counter() - start}


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--scale", type=float, default=0.05,
                        help="step scale of the published-four_agents preset")
    parser.add_argument("--config", default="{}", help="JSON of config fields to change")
    args = parser.parse_args(argv)
    cfg = preset("published-four_agents").scaled(args.scale).replace(**json.loads(args.config))
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        row = warmup_only(seed, cfg)
        rows.append(row)
        print(f"seed {seed}: warm-up symmetry error {row['symmetry_error']:.3f}  symmetric "
              f"rotating {row['symmetric_rotating']}  velocity symmetry error "
              f"{row['velocity_symmetry_error']:.3f}  cost {row['cost']:.4f}  "
              f"{row['runtime_s']:.0f} s", flush=True)
    return rows


if __name__ == "__main__":
    main()
