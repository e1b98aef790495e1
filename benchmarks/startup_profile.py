"""Where a short TSympOCNet run spends its time before and between its steps (issue 16).

For room_swap with M drones and a preset, in one fresh process (cold compilation cache):
the network's initialisation (its first call, compilation included), the latent solution
of one stage, lowering and compiling the trainer's Adam chunk, and the time per step of
the compiled chunk (median of `--repeats` calls after the first). A run's runtime is about
init + latent + lower + compile + steps x step time; the step count comes from
`benchmarks/scale.py`. Each size runs in its own subprocess, so no compilation is shared.

Usage:
    python benchmarks/startup_profile.py                     # M = 8, 16, preset fast
    python benchmarks/startup_profile.py --sizes 8,16,32,64 --preset fast-large

Prints a table and writes ``benchmarks/results/startup_profile.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join(ROOT, "benchmarks", "results", "startup_profile.json")
COLUMNS = ("init_s", "latent_s", "lower_s", "compile_s", "step_ms")


def profile(m: int, preset_name: str, chunk: int, repeats: int) -> dict[str, Any]:
    """The row of room_swap with `m` drones (run in this process)."""
    import jax
    import jax.numpy as jnp

    from planners.problem import ControlProblem
    from planners.tsympocnet.loss import tsympocnet_model
    from planners.tsympocnet.presets import preset
    from planners.tsympocnet.trainer import Trainer
    from tsymp_env.builtins import make_scenario

    cfg = preset(preset_name).replace(chunk=chunk)
    problem = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=m),
                                           **cfg.problem_options())
    model = tsympocnet_model(problem, cfg)
    trainer = Trainer(model, problem, cfg)
    row: dict[str, Any] = {"M": m, "preset": preset_name, "chunk": chunk}

    start = time.perf_counter()
    params = jax.block_until_ready(model.init(jax.random.PRNGKey(0)))
    row["init_s"] = time.perf_counter() - start
    start = time.perf_counter()
    eps, l = cfg.schedule()[0]
    data = jax.block_until_ready(trainer.stage_data(problem, eps, l))
    row["latent_s"] = time.perf_counter() - start
    state = trainer.init_state(params, "adam", jax.random.PRNGKey(1))
    n = jnp.asarray(chunk, jnp.int32)
    start = time.perf_counter()
    lowered = trainer.adam_chunk.lower(state, data, n)
    row["lower_s"] = time.perf_counter() - start
    start = time.perf_counter()
    compiled = lowered.compile()
    row["compile_s"] = time.perf_counter() - start
    state = jax.block_until_ready(compiled(state, data, n))  # the first call
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        state = jax.block_until_ready(compiled(state, data, n))
        times.append(time.perf_counter() - start)
    row["step_ms"] = 1e3 * statistics.median(times) / chunk
    row["load"] = os.getloadavg()[0]
    return row


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = ["| M | preset | init (s) | latent (s) | lower (s) | compile (s) | step (ms) | load |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['M']} | {r['preset']} | {r['init_s']:.2f} | {r['latent_s']:.2f} | "
                     f"{r['lower_s']:.2f} | {r['compile_s']:.2f} | {r['step_ms']:.2f} | "
                     f"{r['load']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="8,16", help="room-swap sizes M")
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--chunk", type=int, default=250, help="steps per compiled chunk")
    parser.add_argument("--repeats", type=int, default=3, help="timed chunk calls")
    parser.add_argument("--out", default=DEFAULT_OUT)
    parser.add_argument("--row", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.row is not None:  # one size, in a subprocess of main
        print(json.dumps(profile(args.row, args.preset, args.chunk, args.repeats)))
        return 0
    rows = []
    for m in (int(s) for s in args.sizes.split(",")):
        print(f"M = {m} ...", flush=True)
        out = subprocess.run([sys.executable, os.path.abspath(__file__), "--row", str(m),
                              "--preset", args.preset, "--chunk", str(args.chunk),
                              "--repeats", str(args.repeats)],
                             capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(format_table(rows))
    from tsymp_env.atomic_io import write_json

    write_json(args.out, {"benchmark": "startup_profile", "cpu_count": os.cpu_count(),
                          "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
