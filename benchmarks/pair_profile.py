"""Per-step profile against the number of drones: all pairs against a neighbour list (issue 16).

For room_swap with M drones it times, after compilation, one jitted evaluation of the
training loss and its gradient at ``n_times`` sampled times, and one whole Adam step of the
trainer (``Trainer.step``: the sampling of the times, the loss, its gradient and the
update), once with the pair penalty over all M(M-1)/2 pairs (the default), once with
each drone's k nearest neighbours (``TSympOCNetConfig(neighbours=k)``,
:mod:`planners.tsympocnet.neighbours`) and once with the neighbour list and a network of
per-drone blocks (``TSympOCNetConfig(drone_width=w)``, ``--drone-width``, default 4). It
also times the neighbour search alone, and on
the roundabout guess that ``fast-large-roundabout`` fits first (at the ``n_times`` uniform times) it
reports the list's coverage (the least clearance below which every pair is listed, the
smallest over the times; the "sum" penalty is exact where it is >= the cut-off) and the
most drones any drone has closer than the cut-off (the k that the exact search needs).
The log-log exponent of each column is fitted from M = 32 on (a least-squares line
through log M, log time).

Usage:
    python benchmarks/pair_profile.py --quick          # M = 8, 16, 32, 64; a smoke run
    python benchmarks/pair_profile.py                  # M = 8 ... 256
    python benchmarks/pair_profile.py --device gpu --sizes 64,128,256
    python benchmarks/pair_profile.py --table          # print the stored table only
    python benchmarks/pair_profile.py --plot docs/scale_loglog.png   # the log-log plot only

Writes ``benchmarks/results/pair_profile.json`` (``pair_profile_quick.json`` with --quick).
``--plot PNG`` draws, from that file and ``benchmarks/results/scale.json``, the time of one
Adam step and the total runtime of a whole plan (TSympOCNet, room swap, seed 0, each size's
newest row of each series of ``PLOTTED_PRESETS``: the default presets and the previous
large-swarm default) against M on log-log axes, each with its fitted exponent.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
SCALE_JSON = os.path.join(RESULTS, "scale.json")
SIZES = (8, 16, 32, 64, 128, 256)
QUICK_SIZES = (8, 16, 32, 64)
COLUMNS = ("loss_grad_all", "loss_grad_nb", "loss_grad_blocked", "adam_all", "adam_nb",
           "adam_blocked", "search")
# The whole plans of scale.json the plot draws: label -> their presets (no --set fields).
PLOTTED_PRESETS = {"default presets": ("fast", "fast-large"),
                   "previous large-swarm default": ("fast-large-roundabout",)}


def _timed(fn: Any, *args: Any, repeats: int) -> tuple[float, float]:
    """(first call in s, median of `repeats` further calls in s), outputs blocked on."""
    import jax

    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return first, statistics.median(times)


def profile_size(m: int, preset_name: str, k: int, repeats: int,
                 drone_width: int) -> dict[str, Any]:
    """The row of room_swap with `m` drones (times in seconds)."""
    import jax
    import jax.numpy as jnp

    from planners.problem import ControlProblem
    from planners.tsympocnet.loss import physics_loss, sample_times, tsympocnet_model
    from planners.tsympocnet.neighbours import listed_below, nearest_neighbours, time_neighbours
    from planners.tsympocnet.presets import preset
    from planners.tsympocnet.trainer import Trainer
    from tsymp_env.builtins import make_scenario

    cfg = preset(preset_name)
    scenario = make_scenario("room_swap", n_agents=m)
    problem = ControlProblem.from_scenario(scenario, **cfg.problem_options())
    row: dict[str, Any] = {"n_agents": m, "pairs": m * (m - 1) // 2,
                           "listed_pairs_max": m * min(k, m - 1)}
    for label, neighbours, blocks in (("all", None, None), ("nb", k, None),
                                      ("blocked", k, drone_width)):
        model = tsympocnet_model(problem, cfg.replace(drone_width=blocks))
        params = model.init(jax.random.PRNGKey(0))
        tr = Trainer(model, problem, cfg.replace(neighbours=neighbours, drone_width=blocks))
        eps, l = cfg.schedule()[0]
        data = tr.stage_data(problem, eps, l)
        t = sample_times(jax.random.PRNGKey(1), cfg.n_times, problem.horizon, tr.dtype)

        def loss(p: Any, data: Any = data, t: Any = t, nb: int | None = neighbours,
                 model: Any = model) -> Any:
            return physics_loss(model, problem, p, data.latent, t, data.eps, data.l,
                                cfg.boundary_weight, nb)

        compile_s, row[f"loss_grad_{label}"] = _timed(
            jax.jit(jax.value_and_grad(loss, has_aux=True)), params, repeats=repeats)
        row[f"loss_grad_{label}_first"] = compile_s
        state = tr.init_state(params, "adam", jax.random.PRNGKey(2))
        compile_s, row[f"adam_{label}"] = _timed(tr.step, state, data, repeats=repeats)
        row[f"adam_{label}_first"] = compile_s
    x = model.trajectory(params, data.latent, t)[0]
    search = jax.jit(lambda x: time_neighbours(problem, x, k))
    _, row["search"] = _timed(search, x, repeats=repeats)
    w = jnp.asarray(_roundabout(scenario, cfg.n_times), tr.dtype)
    covered = jax.jit(jax.vmap(lambda wi: listed_below(wi, nearest_neighbours(wi, k),
                                                       problem.radius)))(w)
    row["coverage_guess"] = float(jnp.min(covered))
    row["cutoff"] = problem.cutoff if problem.penalty_kind == "sum" else None
    row["k_needed_guess"] = _k_needed(np.asarray(w), problem.radius, problem.cutoff)
    return row


def _roundabout(scenario: Any, n: int) -> np.ndarray:
    """Positions of the roundabout guess at `n` uniform times, shape (n, M, dim)."""
    from planners.guesses import roundabout_paths

    tau = np.linspace(0.0, 1.0, n)
    return roundabout_paths(scenario.starts, scenario.goals, scenario.start_velocities,
                            scenario.goal_velocities, scenario.horizon, tau)[0]


def _k_needed(w: np.ndarray, radius: float, cutoff: float) -> int:
    """The most other drones any drone has closer than `cutoff`, over the times of `w`."""
    most = 0
    for wi in w:
        d = np.linalg.norm(wi[:, None] - wi[None], axis=-1) - 2.0 * radius
        np.fill_diagonal(d, np.inf)
        most = max(most, int(np.max(np.sum(d < cutoff, axis=1))))
    return most


def fit_exponent(rows: list[dict[str, Any]], column: str, from_m: int) -> float | None:
    """Slope of log(time) against log(M) over the rows with M >= `from_m` (None if < 2)."""
    pts = [(r["n_agents"], r[column]) for r in rows
           if r["n_agents"] >= from_m and r.get(column)]
    if len(pts) < 2:
        return None
    m, t = np.log(np.asarray(pts, dtype=float)).T
    return float(np.polyfit(m, t, 1)[0])


def scale_points(runs: list[dict[str, Any]], method: str = "tsympocnet", seed: int = 0,
                 overrides: dict[str, Any] | None = None,
                 presets: tuple[str, ...] | None = None) -> list[dict[str, Any]]:
    """The room-swap rows of ``scale.json`` for `method`, `seed`, the config fields set
    (`overrides`, none by default) and `presets` (None: any): the newest per M, by M.

    Rows without a plan (killed runs) are left out; each point keeps M, the runtime, the
    training steps and the preset.
    """
    newest: dict[int, dict[str, Any]] = {}
    for run in runs:  # scale.json appends, so a later row of the same M is newer
        set_ = run.get("overrides") or ({} if run.get("neighbours") is None
                                        else {"neighbours": run["neighbours"]})
        if (run.get("method") == method and run.get("seed") == seed
                and set_ == (overrides or {}) and run.get("status", "done") == "done"
                and (presets is None or run.get("preset") in presets)
                and str(run.get("scenario", "")).startswith("room_swap_")
                and run.get("n_agents") and run.get("steps")):
            newest[int(run["n_agents"])] = {
                "n_agents": int(run["n_agents"]), "runtime_s": float(run["runtime_s"]),
                "steps": int(run["steps"]), "preset": run.get("preset")}
    return [newest[m] for m in sorted(newest)]


def plot_loglog(result: dict[str, Any], series: dict[str, list[dict[str, Any]]],
                path: str) -> str:
    """The log-log plot of the step time (`result`) and the total runtime (`series`: the
    points of :func:`scale_points` under their labels)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, start = result["rows"], result["fit_from"]

    def label(text: str, of: list[dict[str, Any]], column: str) -> str:
        exponent = fit_exponent(of, column, start)
        return text + ("" if exponent is None else f", exponent {exponent:.2f} (M >= {start})")

    fig, (left, right) = plt.subplots(1, 2, figsize=(10.0, 4.0))
    for column, text in (("adam_all", "all pairs"),
                         ("adam_nb", f"k = {result['neighbours']} neighbours"),
                         ("adam_blocked", f"k = {result['neighbours']} neighbours, per-drone "
                                          f"blocks w = {result.get('drone_width')}")):
        if any(column not in r for r in rows):
            continue
        left.loglog([r["n_agents"] for r in rows], [1e3 * r[column] for r in rows], "o-",
                    label=label(text, rows, column))
    left.set(xlabel="drones M", ylabel="one Adam step (ms)",
             title=f"step time, {result['n_times']} time samples, {result['device']}")
    for color, (text, points) in zip(("C2", "C3", "C4"), series.items()):
        if not points:
            continue
        right.loglog([p["n_agents"] for p in points], [p["runtime_s"] for p in points], "o-",
                     color=color, label=label(f"TSympOCNet, {text}", points, "runtime_s"))
        for p in points:
            right.annotate(f"{p['preset']}\n{p['steps']} steps",
                           (p["n_agents"], p["runtime_s"]), textcoords="offset points",
                           xytext=(4, -18), fontsize=7, color=color)
    right.set(xlabel="drones M", ylabel="whole plan (s)",
              title="total runtime, room swap, seed 0 (scale.json)")
    for ax in (left, right):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def format_table(result: dict[str, Any]) -> str:
    """The markdown table of a stored result (times in ms)."""
    rows = result["rows"]
    lines = [f"room_swap, preset {result['preset']}, {result['n_times']} time samples, "
             f"k = {result['neighbours']} neighbours, {result['device']}; median of "
             f"{result['repeats']} calls after compilation, ms",
             "| M | pairs | loss+grad, all pairs | loss+grad, neighbours | loss+grad, "
             "neighbours + blocks | Adam step, all pairs | Adam step, neighbours | Adam step, "
             "neighbours + blocks | search | speed-up (Adam) | guess: coverage | "
             "guess: k needed |",
             "|" + "---|" * 12]
    for r in rows:
        ms = [f"{1e3 * r[c]:.1f}" if c in r else "-" for c in COLUMNS]
        lines.append(f"| {r['n_agents']} | {r['pairs']} | {' | '.join(ms)} | "
                     f"{r['adam_all'] / r['adam_nb']:.2f} | {r['coverage_guess']:.3g} | "
                     f"{r['k_needed_guess']} |")
    fits = result["exponents"]
    lines.append(f"| exponent (M >= {result['fit_from']}) | | "
                 + " | ".join("-" if fits.get(c) is None else f"{fits[c]:.2f}"
                              for c in COLUMNS)
                 + " | | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"M = {', '.join(map(str, QUICK_SIZES))}, 2 calls each")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)),
                        help="numbers of drones (room_swap sizes)")
    parser.add_argument("--neighbours", type=int, default=8, help="k of the neighbour list")
    parser.add_argument("--drone-width", type=int, default=4,
                        help="rows per drone of the per-drone blocks (TSympOCNetConfig."
                             "drone_width) of the third variant")
    parser.add_argument("--preset", default="fast-large-roundabout",
                        help="base config; each variant sets its own neighbours and "
                             "drone_width")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per column")
    parser.add_argument("--fit-from", type=int, default=32, help="smallest M of the fit")
    parser.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    parser.add_argument("--out", default=None, help="results JSON")
    parser.add_argument("--table", action="store_true", help="print the stored table only")
    parser.add_argument("--plot", default=None, metavar="PNG",
                        help="draw the log-log plot from the stored results only")
    args = parser.parse_args(argv)
    out = args.out or os.path.join(
        RESULTS, "pair_profile_quick.json" if args.quick else "pair_profile.json")
    if args.table or args.plot:
        import json

        with open(out, encoding="utf-8") as f:
            result = json.load(f)
        print(format_table(result))
        if args.plot:
            with open(SCALE_JSON, encoding="utf-8") as f:
                runs = json.load(f)["runs"]
            series = {text: scale_points(runs, presets=presets)
                      for text, presets in PLOTTED_PRESETS.items()}
            print(f"wrote {plot_loglog(result, series, args.plot)}")
        return 0
    if min(args.neighbours, args.repeats, args.drone_width) < 1:
        raise SystemExit(f"--neighbours, --repeats and --drone-width must be >= 1, got "
                         f"{args.neighbours}, {args.repeats} and {args.drone_width}")
    sizes = list(QUICK_SIZES) if args.quick else [int(s) for s in args.sizes.split(",")]
    repeats = 2 if args.quick else args.repeats
    os.environ["JAX_PLATFORMS"] = "cuda" if args.device == "gpu" else "cpu"
    import jax

    from planners.tsympocnet.presets import preset
    from tsymp_env.atomic_io import write_json

    device = jax.devices()[0]
    result: dict[str, Any] = {
        "benchmark": "pair_profile", "preset": args.preset, "neighbours": args.neighbours,
        "drone_width": args.drone_width,
        "n_times": preset(args.preset).n_times, "repeats": repeats,
        "fit_from": args.fit_from, "jax": jax.__version__,
        "device": f"{device.platform} ({device.device_kind}), {os.cpu_count()} CPU cores",
        "rows": []}
    for m in sizes:
        load = os.getloadavg()[0]
        print(f"M = {m} (load {load:.1f}) ...", flush=True)
        row = profile_size(m, args.preset, args.neighbours, repeats, args.drone_width)
        row["load_before"], row["load_after"] = load, os.getloadavg()[0]
        result["rows"].append(row)
        result["exponents"] = {c: fit_exponent(result["rows"], c, args.fit_from)
                               for c in COLUMNS}
        os.makedirs(os.path.dirname(out), exist_ok=True)
        write_json(out, result)
    print(format_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
