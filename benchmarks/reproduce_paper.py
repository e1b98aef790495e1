"""Reproduces the paper's section 4.1 and 4.2 experiments on this machine.

Experiments (``ORIGINAL_CODE.md`` sections 4-7):

- ``single``: one drone round the circle, drag k = 0, 1, 2. Checks: the path avoids
  the obstacle (min obstacle clearance >= 0) and the shooting validator agrees
  (max position gap below 1e-2).
- ``four``: four drones corner to corner round the circle, cost 1/2(|u|^2 + |v|^2),
  with the warm-up, 5 seeds. Reports each seed's cost, whether it reached the
  symmetric rotating solution, the symmetry of the warm-up's boundary velocities, and
  two shooting gaps: the paper's validation (one drone shot round the circle without
  the pair constraints, rotated by 90, 180, 270 degrees:
  :mod:`planners.validation.rotated`, with the final eps and, for the published max
  penalty, also with eps/4, its share in a four-way tie) and the full 32-dimensional
  attempt. ``--four-config JSON`` merges config fields over the four-agent preset
  (e.g. ``{"penalty": "sum", "penalty_cutoff": 0.1}``); such rows go under their own
  results key (``--four-key``), so the published-config rows stay as they are.
- ``room``: room swap with M = 8 and 16, 10 seeds each, TSympOCNet and PINN:
  mean and standard deviation of cost, D and runtime, beside the published table.
  ``--room-margin R`` plans every run with the drones' radius inflated by R (D is still
  measured against the true radius); such rows go under ``room_swap_margin_<R>``.

"Symmetric rotating" is measured, not eyeballed: the scenario is invariant under the
clockwise quarter turn R(x, y) = (y, -x), which maps drone i's start and goal to drone
i+1's (corners in the order of :mod:`tsymp_env.builtins`). A solution is symmetric
when w_{i+1}(t) = R w_i(t) for all i and t; the benchmark reports
``symmetry_error = max_{t,i} |w_{i+1}(t) - R w_i(t)|`` and calls the solution symmetric
rotating when it is below the drone radius C_d = 0.05 and every drone turns the same
way round the centre (the angular momenta w_i x v_i share one sign at mid-course).
The asymmetric local optima (one pair passes first, the other waits) break the
symmetry by far more than C_d.

Presets (``--preset``): ``fast`` (default) uses the planner's ``fast`` preset for the
room swap and the published per-scenario presets with the steps scaled by ``--scale``
for the circle scenarios; ``published`` uses the published presets unscaled (hours
on a CPU). ``--quick`` runs fewer seeds (2 per cell) for a smoke test.

Usage::

    .venv/bin/python benchmarks/reproduce_paper.py --quick
    .venv/bin/python benchmarks/reproduce_paper.py --parts room --seeds 10
    .venv/bin/python benchmarks/reproduce_paper.py --parts four --four-seeds 1 --seed-start 0 \
        --scale 0.05 --four-config '{"penalty": "sum", "penalty_cutoff": 0.1}' \
        --four-key four_agents_sum

Writes ``benchmarks/results/reproduce_paper.json`` (``--out``) and prints the table.
Runtimes come from this machine (2 shared CPU cores), not the paper's H100.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from typing import Any

import numpy as np

from planners.pipeline import plan_scenario
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.presets import preset
from planners.validation.shooting import validate_by_shooting
from planners.validation.symmetry import (
    min_pair_constraint,
    quarter_turn_symmetry,
    rotated_check,
    rotated_eps_scales,
    warmup_symmetry,
)
from tsymp_env.builtins import make_scenario

PUBLISHED = {  # ORIGINAL_CODE.md section 7: (runtime s, L, D) mean and std
    (8, "pinn"): ((338, 2), (0.080, 0.007), (-1e-4, 2e-4)),
    (16, "pinn"): ((338, 2), (0.175, 0.013), (-4e-4, 6e-4)),
    (8, "tsympocnet"): ((465, 2), (0.072, 0.0003), (0.0, 0.0)),
    (16, "tsympocnet"): ((504, 2), (0.152, 0.006), (0.0, 0.0)),
}
LOWER_BOUND = {8: 0.072, 16: 0.132}  # straight rest-to-rest cubics, collisions ignored
GAP_TARGET = 1e-2


def circle_config(name: str, args: argparse.Namespace) -> TSympOCNetConfig:
    """The published preset of a circle scenario; with ``--preset fast`` its steps scaled.

    Variants measured for the single drone at 1/4 of the Adam steps (k = 2, shooting
    gap 1.36e-2 with this config), neither below 1e-2: a cosine-decayed Adam (1.13e-2)
    and the published 1000 L-BFGS iterations per stage (2.24e-2, although its residual
    was lower); see ``docs/reproduction.md``.
    """
    cfg = preset(f"published-{name}")
    return cfg if args.preset == "published" else cfg.scaled(args.scale)


def four_config(args: argparse.Namespace) -> TSympOCNetConfig:
    """The four-agent preset (:func:`circle_config`) with ``--four-config`` fields over it.

    The overrides apply after the step scaling, so step counts given there are literal.
    """
    cfg = circle_config("four_agents", args)
    if not args.four_config:
        return cfg
    return TSympOCNetConfig.from_dict(args.four_config, source="--four-config", base=cfg)


def room_config(method: str, args: argparse.Namespace) -> TSympOCNetConfig:
    if args.preset == "fast":
        cfg = preset("fast")
    else:
        cfg = preset("published-room_swap")
        cfg = cfg.replace(learning_rate=1e-3) if method == "pinn" else cfg  # PINN lr published
    return cfg if args.room_scale == 1.0 else cfg.scaled(args.room_scale)


def shooting_check(plan: Any) -> dict[str, Any]:
    """Single shooting from the plan's p(0); multiple shooting from its (x, p) if that fails."""
    out: dict[str, Any] = {}
    for segments in (1, 10):
        rep = validate_by_shooting(plan, segments=segments, max_iterations=30)
        out = {"segments": segments, "converged": rep.converged,
               "residual_norm": rep.residual_norm,
               "initial_residual_norm": rep.initial_residual_norm,
               "max_position_gap": rep.max_position_gap, "max_costate_gap": rep.max_costate_gap,
               "iterations": rep.iterations, "runtime_s": rep.runtime_s, "message": rep.message,
               "eps": rep.eps, "l": rep.l}
        if rep.converged:
            break
    out["agrees"] = bool(out["converged"] and out["max_position_gap"] < GAP_TARGET)
    return out


def run_plan(scenario: Any, method: str, cfg: TSympOCNetConfig, seed: int,
             margin: float = 0.0) -> Any:
    start = time.perf_counter()
    result = plan_scenario(scenario, method=method, config=cfg, seed=seed, margin=margin)
    wall = time.perf_counter() - start
    return result.plan, wall


def metrics_row(plan: Any, wall: float) -> dict[str, Any]:
    keys = ("cost", "cost_true", "cost_costate", "min_pair_clearance", "min_obstacle_clearance",
            "min_wall_clearance", "terminal_error", "hamiltonian_residual", "runtime_s",
            "iterations")
    row = {k: plan.meta.metric(k) for k in keys}
    row["wall_s"] = wall
    return row


def part_single(args: argparse.Namespace, log: Any) -> list[dict[str, Any]]:
    cfg = circle_config("single_obstacle", args)
    rows = []
    for k in args.drags:
        plan, wall = run_plan(make_scenario("single_obstacle", drag=k), "tsympocnet", cfg, 0)
        row = {"drag": k, "seed": 0, **metrics_row(plan, wall), "shooting": shooting_check(plan)}
        row["avoids_obstacle"] = bool(row["min_obstacle_clearance"] >= 0)
        row.update(command=args.command, config=cfg.to_dict(), load_after=_uptime())
        rows.append(row)
        log(f"single k={k:g}: cost {row['cost']:.5f}  obstacle clearance "
            f"{row['min_obstacle_clearance']:.4f}  shooting gap "
            f"{row['shooting']['max_position_gap']:.2e} ({row['shooting']['segments']} seg, "
            f"converged {row['shooting']['converged']})  {wall:.0f} s")
    return rows


def part_four(args: argparse.Namespace, log: Any,
              on_row: Any = None) -> list[dict[str, Any]]:
    cfg = four_config(args)
    scales = rotated_eps_scales(cfg)
    exact = 0.25 if cfg.penalty == "max" else 1.0
    scenario = make_scenario("four_agents")
    rows = []
    for seed in range(args.seed_start, args.seed_start + args.four_seeds):
        plan, wall = run_plan(scenario, "tsympocnet", cfg, seed)
        row = {"seed": seed, "warmup": cfg.warmup, **metrics_row(plan, wall),
               **quarter_turn_symmetry(plan.positions, plan.velocities)._asdict(),
               "warmup_velocity_symmetry_error": warmup_symmetry(plan)}
        row["penalty"] = cfg.penalty
        row["min_pair_constraint"] = min_pair_constraint(plan)
        if cfg.penalty == "sum":
            row["penalty_cutoff"] = cfg.penalty_cutoff
            row["pairs_beyond_cutoff"] = bool(row["min_pair_constraint"] > cfg.penalty_cutoff)
        row["rotated_shooting"] = {f"eps_x{s:g}": rotated_check(plan, s, m, gap_target=GAP_TARGET)
                                   for s, m in scales.items()}
        row["rotated_exact_key"] = f"eps_x{exact:g}"
        row["shooting"] = shooting_check(plan) if args.shoot_four else None
        row.update(command=args.command, config=cfg.to_dict(),
                   config_overrides=args.four_config or None, load_after=_uptime())
        rows.append(row)
        if on_row is not None:
            on_row(rows)
        gap = "-" if row["shooting"] is None else f"{row['shooting']['max_position_gap']:.2e}"
        rot = ", ".join(f"{r['max_position_gap']:.2e} (eps x {r['eps_scale']:g}"
                        f"{', exact' if key == row['rotated_exact_key'] else ''})"
                        for key, r in row["rotated_shooting"].items())
        warm = row["warmup_velocity_symmetry_error"]
        log(f"four seed={seed} penalty={cfg.penalty}: cost {row['cost']:.5f}  symmetry error "
            f"{row['symmetry_error']:.4f}  symmetric rotating {row['symmetric_rotating']}  "
            f"warm-up velocity symmetry error {'-' if warm is None else f'{warm:.3f}'}  "
            f"rotated gap {rot}  D {row['min_pair_clearance']:.4f}  min pair h "
            f"{row['min_pair_constraint']:.4f}"
            + (f" (beyond the cut-off {cfg.penalty_cutoff:g}: {row['pairs_beyond_cutoff']})"
               if cfg.penalty == "sum" else "")
            + f"  shooting gap {gap}  {wall:.0f} s")
    return rows


def part_room(args: argparse.Namespace, log: Any,
              on_row: Any = None) -> list[dict[str, Any]]:
    """Room-swap runs, seed by seed over every (M, method) cell.

    The seed is the outer loop so that a run cut short leaves every cell with the same
    number of seeds; `on_row(rows)` is called after each run (the caller saves them).
    """
    rows: list[dict[str, Any]] = []
    scenarios = {m: make_scenario("room_swap", n_agents=m) for m in args.agents}
    for seed in range(args.seed_start, args.seed_start + args.seeds):
        for m in args.agents:
            for method in ("tsympocnet", "pinn"):
                plan, wall = run_plan(scenarios[m], method, room_config(method, args), seed,
                                      args.room_margin)
                row = {"n_agents": m, "method": method, "seed": seed, **metrics_row(plan, wall),
                       "margin": args.room_margin, "load_after": _uptime()}
                rows.append(row)
                log(f"room M={m} {method} seed={seed}: cost {row['cost']:.5f}  D "
                    f"{row['min_pair_clearance']:.2e}  runtime {row['runtime_s']:.0f} s")
                if on_row is not None:
                    on_row(rows)
    return rows


def summarise_room(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for (m, method) in sorted({(r["n_agents"], r["method"]) for r in rows}):
        cell = [r for r in rows if (r["n_agents"], r["method"]) == (m, method)]

        def stat(key: str, cell: list[dict[str, Any]] = cell) -> tuple[float, float]:
            values = np.array([r[key] for r in cell], dtype=float)
            return float(values.mean()), float(values.std())

        cost, d, rt = stat("cost"), stat("min_pair_clearance"), stat("runtime_s")
        # A plan that stops short of its goals can cost less than the lower bound: show it.
        reach = max(float(r.get("terminal_error") or 0.0) for r in cell)
        out.append({"n_agents": m, "method": method, "runs": len(cell), "cost": cost,
                    "D": d, "runtime_s": rt, "max_terminal_error": reach,
                    "all_D_nonnegative":
                    bool(all(r["min_pair_clearance"] >= 0 for r in cell)),
                    "published": PUBLISHED.get((m, method)),
                    # A true cost (fine-grid integral; the published 200-point figure reads
                    # ~2% low) below the straight-cubic bound means the path is not a real
                    # rest-to-rest trajectory (e.g. a boundary layer finer than the grid).
                    "runs_below_lower_bound": sum(
                        r["cost_true"] < 0.99 * LOWER_BOUND.get(m, 0.0) for r in cell),
                    "lower_bound": LOWER_BOUND.get(m)})
    for s in out:
        pub = PUBLISHED.get((s["n_agents"], "tsympocnet"))
        if s["method"] == "tsympocnet" and pub:
            s["within_2pct_of_published_or_lower"] = bool(s["cost"][0] <= 1.02 * pub[1][0])
            pinn = [p for p in out if p["n_agents"] == s["n_agents"] and p["method"] == "pinn"]
            if pinn:
                s["ahead_of_pinn_on_cost"] = bool(s["cost"][0] < pinn[0]["cost"][0])
    return out


def format_table(summary: list[dict[str, Any]]) -> str:
    def pm(v: tuple[float, float], fmt: str) -> str:
        return f"{v[0]:{fmt}} +/- {v[1]:{fmt}}"

    lines = ["| M | method | runs | runtime (s) here | L here | D here | max terminal error here "
             "| published runtime | published L | published D |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        pub = s["published"]
        pub_cols = (["-"] * 3 if pub is None else
                    [pm(pub[0], ".0f"), pm(pub[1], ".4f"), pm(pub[2], ".1e")])
        lines.append(f"| {s['n_agents']} | {s['method']} | {s['runs']} | "
                     f"{pm(s['runtime_s'], '.0f')} | {pm(s['cost'], '.4f')} | "
                     f"{pm(s['D'], '.1e')} | {s['max_terminal_error']:.1e} | "
                     + " | ".join(pub_cols) + " |")
    return "\n".join(lines)


def merge_rows(path: str, key: str, new: list[dict[str, Any]], by: str) -> list[dict[str, Any]]:
    """The rows of `key` in the results file at `path`, those with `by` equal to a new
    row's replaced by it (so drags or seeds run in separate processes add up)."""
    old: Any = []
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            old = json.load(f).get(key, [])
    old = old.get("runs", []) if isinstance(old, dict) else old
    fresh = {r[by] for r in new}
    return sorted([r for r in old if r.get(by) not in fresh] + new, key=lambda r: r[by])


def merge_results(path: str, updates: dict[str, Any], part: str,
                  rows: list[dict[str, Any]]) -> None:
    """Rereads the results file, sets `updates` and the part's commands, writes it.

    Other parts (another process may be writing them) are kept as they are on disk.
    """
    results: dict[str, Any] = {}
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            results = json.load(f)
    results.update(updates)
    commands = sorted({r.get("command") or "(command not recorded)" for r in rows})
    results.setdefault("commands", {})[part] = {
        "command": " ; ".join(commands), "note": "each row records its own command and config"}
    with open(path, "w", encoding="utf-8") as f:
        json.dump(results, f, indent=1)


def _uptime() -> str | None:
    """`uptime`'s load averages (the machine is shared), or None where unavailable."""
    try:
        with open("/proc/loadavg", encoding="utf-8") as f:
            return "load average " + " ".join(f.read().split()[:3])
    except OSError:
        return None


def room_key(args: argparse.Namespace) -> str:
    """The results key of the room-swap rows: "room_swap", or with a margin its own key."""
    return "room_swap" if args.room_margin == 0 else f"room_swap_margin_{args.room_margin:g}"


def commands_key(part: str, args: argparse.Namespace) -> str:
    """The key of `part` under the results' "commands" (four-agent rows and room rows with a
    margin under their own key)."""
    if part == "four" and args.four_key != "four_agents":
        return args.four_key
    if part == "room" and args.room_margin != 0:
        return f"room_margin_{args.room_margin:g}"
    return part


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds per cell")
    parser.add_argument("--preset", choices=("fast", "published"), default="fast")
    parser.add_argument("--scale", type=float, default=0.1,
                        help="step scale of the circle presets with --preset fast")
    parser.add_argument("--room-scale", type=float, default=1.0,
                        help="step scale of the room-swap preset (smoke tests)")
    parser.add_argument("--parts", default="single,four,room",
                        help="comma-separated subset of single,four,room")
    parser.add_argument("--seeds", type=int, default=None, help="room-swap seeds (10)")
    parser.add_argument("--four-seeds", type=int, default=None, help="four-agent seeds (5)")
    parser.add_argument("--agents", default="8,16", help="room-swap sizes")
    parser.add_argument("--room-margin", type=float, default=0.0, metavar="R",
                        help="safety margin added to the drones' radius in the room-swap "
                             "plans (default 0, as published)")
    parser.add_argument("--seed-start", type=int, default=0, help="first seed of each cell")
    parser.add_argument("--drags", default="0,1,2", help="drag values of the single-agent runs")
    parser.add_argument("--no-shoot-four", dest="shoot_four", action="store_false",
                        help="skip the 32-dimensional shooting check of the four-agent runs")
    parser.add_argument("--four-config", default=None, metavar="JSON",
                        help="config fields (a JSON object) over the four-agent preset, "
                             "e.g. '{\"penalty\": \"sum\", \"penalty_cutoff\": 0.1}'")
    parser.add_argument("--four-key", default=None,
                        help="results key of the four-agent rows (default four_agents; "
                             "required with --four-config)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results",
                                                      "reproduce_paper.json"))
    args = parser.parse_args(argv)
    parts = [p for p in args.parts.split(",") if p]
    bad = sorted(set(parts) - {"single", "four", "room"})
    if bad:
        parser.error(f"--parts must be a subset of single,four,room, got {bad}")
    args.parts = parts
    args.agents = [int(m) for m in args.agents.split(",")]
    args.drags = [float(k) for k in args.drags.split(",")]
    if not (np.isfinite(args.room_margin) and args.room_margin >= 0):
        parser.error(f"--room-margin must be a finite number >= 0, got {args.room_margin}")
    if not (args.scale > 0 and args.room_scale > 0):
        parser.error(f"--scale and --room-scale must be > 0, got {args.scale}, "
                     f"{args.room_scale}")
    if args.four_config is not None:
        try:
            args.four_config = json.loads(args.four_config)
        except json.JSONDecodeError as e:
            parser.error(f"--four-config must be a JSON object, got {args.four_config!r} ({e})")
        if not isinstance(args.four_config, dict):
            parser.error(f"--four-config must be a JSON object, got {args.four_config!r}")
        if args.four_key in (None, "four_agents"):
            parser.error("--four-config needs --four-key other than 'four_agents' (the "
                         "published-config rows), e.g. --four-key four_agents_sum")
    args.four_key = args.four_key or "four_agents"
    if args.four_key in ("commands", "machine", "gap_target") \
            or args.four_key.startswith(("single_obstacle", "room_swap")):
        parser.error(f"--four-key must not name another part's key, got {args.four_key!r}")
    args.seeds = args.seeds or (2 if args.quick else 10)
    args.four_seeds = args.four_seeds or (2 if args.quick else 5)
    return args


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - start:6.0f} s] {msg}", flush=True)

    # Parts run now replace those parts of an existing results file; the others stay.
    results: dict[str, Any] = {}
    if os.path.exists(args.out):
        with open(args.out, encoding="utf-8") as f:
            results = json.load(f)
    command = " ".join(["benchmarks/reproduce_paper.py", *(sys.argv[1:] if argv is None else argv)])
    args.command = command
    results.setdefault("commands", {})
    results.update(machine=f"{platform.machine()}, {os.cpu_count()} CPUs (shared)",
                   gap_target=GAP_TARGET)
    for part in args.parts:
        results["commands"][commands_key(part, args)] = {"command": command, "preset": args.preset,
                                     "scale": args.scale, "room_scale": args.room_scale}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)

    def save() -> None:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=1)

    if "single" in args.parts:
        rows = merge_rows(args.out, "single_obstacle", part_single(args, log), "drag")
        merge_results(args.out, {"single_obstacle": rows}, "single", rows)
    if "four" in args.parts:
        def save_four(new: list[dict[str, Any]]) -> None:
            rows = merge_rows(args.out, args.four_key, new, "seed")
            keys = sorted({k for r in rows for k in (r.get("rotated_shooting") or {})},
                          key=lambda k: -float(k[len("eps_x"):]))
            merge_results(args.out, {args.four_key: {
                "runs": rows, "symmetric_rotating": sum(r["symmetric_rotating"] for r in rows),
                "of": len(rows),
                "rotated_shooting_agrees": {key: sum(bool((r.get("rotated_shooting") or {})
                                                          .get(key, {}).get("agrees"))
                                                     for r in rows)
                                            for key in keys}}}, commands_key("four", args), rows)

        part_four(args, log, save_four)
    if {"single", "four"} & set(args.parts):
        with open(args.out, encoding="utf-8") as f:  # what merge_results wrote
            results = {**json.load(f), "machine": results["machine"], "gap_target": GAP_TARGET}
    if "room" in args.parts:
        def save_room(rows: list[dict[str, Any]]) -> None:
            # Other parts may be written by another process meanwhile: reread, replace
            # only this part's keys, write.
            # (this process's own other parts are on disk already).
            nonlocal results
            if os.path.exists(args.out):
                with open(args.out, encoding="utf-8") as f:
                    results = {**json.load(f), "machine": results["machine"],
                               "gap_target": GAP_TARGET}
            results.setdefault("commands", {})[commands_key("room", args)] = {
                "command": command, "preset": args.preset, "room_scale": args.room_scale,
                "margin": args.room_margin, "seeds": sorted({r["seed"] for r in rows})}
            results[room_key(args)] = {"runs": rows, "summary": summarise_room(rows)}
            save()

        rows = part_room(args, log, save_room)
        save_room(rows)
        print("\nRoom swap, this machine beside the published table (ORIGINAL_CODE.md s. 7):")
        print(format_table(results[room_key(args)]["summary"]))
    save()
    print(f"\nwrote {args.out} in {time.perf_counter() - start:.0f} s")
    return results


if __name__ == "__main__":
    main()
