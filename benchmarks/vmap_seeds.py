"""Does ``jax.vmap`` over seeds train the multi-seed tables faster (issue #4's lever)?

Times one compiled Adam chunk (``Trainer.adam_chunk``, a ``lax.scan`` of ``--chunk``
steps) for one seed, then the same chunk under ``jax.vmap`` over S stacked
``TrainState``s (same ``StageData``) and prints the per-seed throughput ratio
``S * t_single / t_batch``; above 1 the batch is faster per seed. Compilation is
excluded (one warm-up call each).

Usage::

    .venv/bin/python benchmarks/vmap_seeds.py --agents 8 --method tsympocnet --sizes 5,10

Measured numbers and the machine load while they ran: ``docs/reproduction.md``.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import jax
import jax.numpy as jnp

from planners.baselines.pinn import pinn_model
from planners.problem import ControlProblem
from planners.tsympocnet.loss import tsympocnet_model
from planners.tsympocnet.presets import preset
from planners.tsympocnet.trainer import Trainer
from tsymp_env.builtins import make_scenario


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=int, default=8, help="room_swap drones M")
    parser.add_argument("--method", choices=("tsympocnet", "pinn"), default="tsympocnet")
    parser.add_argument("--sizes", default="5,10", help="comma-separated seed batch sizes S")
    parser.add_argument("--chunk", type=int, default=100, help="Adam steps per timed chunk")
    parser.add_argument("--reps", type=int, default=2, help="timed chunks per measurement")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]

    cfg = preset("fast").replace(chunk=args.chunk)
    problem = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=args.agents))
    model = (tsympocnet_model if args.method == "tsympocnet" else pinn_model)(problem, cfg)
    tr = Trainer(model, problem, cfg)
    data = tr.stage_data(problem, *cfg.schedule()[0])
    n = jnp.asarray(cfg.chunk, jnp.int32)

    def state_for(seed: int) -> Any:
        k = jax.random.PRNGKey(seed)
        return tr.init_state(model.init(jax.random.fold_in(k, 1000)), "adam",
                             jax.random.fold_in(k, 0))

    def bench(fn: Any, state: Any) -> float:
        out = jax.block_until_ready(fn(state, data, n))  # compile and first run
        t0 = time.perf_counter()
        for _ in range(args.reps):
            out = fn(out, data, n)
        jax.block_until_ready(out)
        return (time.perf_counter() - t0) / args.reps

    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    head = f"M={args.agents} {args.method} chunk={cfg.chunk}"
    t1 = bench(tr.adam_chunk, state_for(0))
    print(f"{head}: single seed {t1:.3f} s/chunk ({t1 / cfg.chunk * 1e3:.2f} ms/step); "
          f"load average at start {load}", flush=True)
    batched = jax.jit(jax.vmap(tr._adam_chunk, in_axes=(0, None, None)))
    for s in sizes:
        states = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[state_for(i)
                                                                    for i in range(s)])
        ts = bench(batched, states)
        print(f"{head} S={s}: {ts:.3f} s/chunk, per seed {ts / s:.3f} s; per-seed "
              f"throughput ratio vs single {t1 * s / ts:.2f}x", flush=True)


if __name__ == "__main__":
    main()
