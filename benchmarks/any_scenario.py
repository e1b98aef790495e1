"""Any-scenario benchmark: a seeded corpus of scenario files, planned by each method.

The corpus (``benchmarks/scenarios/any_scenario_corpus.json``, one file) holds 48
scenarios in the scenario-file format of ``tsymp_env.scenario``, 2-D and 3-D, drawn by
:func:`generate_corpus` from one seed: 2 to 32 drones, drag 0 to 2, velocity cost zero or
not, circles/spheres, wall segments with gaps, boxes (gates, pillars, windows), rooms or
none, non-zero start velocities in some, horizons 5 to 15 s, starts and goals at least
4 radii apart and 2 radii clear of every obstacle and wall. Two scenarios have no
solution (a goal enclosed by walls; a window a fifth of a drone wide) and are marked
``"expect_infeasible": true``; every other one passes the cheap infeasibility proofs of
``planners.selection.prove_infeasible``. The file::

    {"format": "tsymp-scenario-corpus", "version": 1, "seed": 0,
     "scenarios": [{"family": "wall_gap", "expect_infeasible": false,
                    "scenario": {... scenario file ...}}, ...]}

Every plan is scored by ``planners.validation.verify.verify_plan`` (feasible or not, on
the true radius) and ``tsymp_env.metrics.trajectory_metrics`` (``cost_true``), each in its
own subprocess under a wall-clock limit.

Usage:
    python benchmarks/any_scenario.py --generate          # (re)write the corpus
    python benchmarks/any_scenario.py                     # plan with auto and ipopt
    python benchmarks/any_scenario.py --methods ipopt --scenarios 0,1,2 --time-limit 120
    python benchmarks/any_scenario.py --table             # print the stored table only
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CORPUS = os.path.join(ROOT, "benchmarks", "scenarios", "any_scenario_corpus.json")
DEFAULT_OUT = os.path.join(ROOT, "benchmarks", "results", "any_scenario.json")
CORPUS_FORMAT = "tsymp-scenario-corpus"
N_SCENARIOS = 48
FAMILIES_2D = ("circles", "wall_gap", "corridor", "gate_boxes", "open_mixed")
FAMILIES_3D = ("pillar", "spheres", "window", "open_swap")
INFEASIBLE = ("enclosed_goal", "narrow_window")
_ROOM2 = [[-0.545, 0.545], [-0.545, 0.545]]
_ROOM3 = [[-1.0, 1.0]] * 3
_STATIC = None  # static_clearances, jitted on first use (JAX loads only when generating)


def _r(x: Any, digits: int = 4) -> Any:
    return np.round(np.asarray(x, np.float64), digits)


def _free(points: np.ndarray, obstacles: list[Any], room: Any, dim: int,
          radius: float) -> np.ndarray:
    """Points whose clearance to every obstacle and wall is >= 2 radii (drone + 1 radius)."""
    import jax
    import jax.numpy as jnp

    from tsymp_env.geometry import Geometry, static_clearances

    global _STATIC
    if _STATIC is None:
        _STATIC = jax.jit(static_clearances)
    geometry = Geometry.from_obstacles(obstacles, room, dim)
    with jax.enable_x64(True):
        h = np.asarray(_STATIC(jnp.asarray(points), geometry, 3.0 * radius))
    return h >= 0


def _place(rng: np.random.Generator, n: int, low: Any, high: Any, obstacles: list[Any],
           room: Any, radius: float, pair: Any = None) -> np.ndarray:
    """`n` points in the box [low, high], free and >= 4 radii apart; with `pair`, a map
    whose images (the goals) must be free and apart as well."""
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    dim, sep, chosen = low.shape[0], 4.0 * radius, []
    for _ in range(200):
        cand = _r(rng.uniform(low, high, (256, dim)))
        ok = _free(cand, obstacles, room, dim, radius)
        if pair is not None:
            ok &= _free(_r(pair(cand)), obstacles, room, dim, radius)
        for c in cand[ok]:
            if chosen:
                taken = np.array(chosen)
                if np.min(np.linalg.norm(taken - c, axis=-1)) < sep:
                    continue
                if pair is not None and np.min(np.linalg.norm(
                        _r(pair(taken)) - _r(pair(c[None]))[0], axis=-1)) < sep:
                    continue
            chosen.append(c)
            if len(chosen) == n:
                return np.array(chosen)
    raise RuntimeError(f"could not place {n} drones (radius {radius}) in [{low}, {high}]")


def _circle(c: Any, r: float):
    from tsymp_env.scenario import Circle
    return Circle(center=_r(c).tolist(), radius=float(_r(r)))


def _segment(a: Any, b: Any, hw: float):
    from tsymp_env.scenario import Segment
    return Segment(start=_r(a).tolist(), end=_r(b).tolist(), half_width=float(hw))


def _box(lo: Any, hi: Any):
    from tsymp_env.scenario import Box
    return Box(low=_r(lo).tolist(), high=_r(hi).tolist())


def _gap_wall(x: float, y0: float, gap: float, hw: float) -> list[Any]:
    """A vertical wall at x across the 2-D room with a gap of `gap` (surface to surface)."""
    return [_segment([x, -0.6], [x, y0 - gap / 2 - hw], hw),
            _segment([x, y0 + gap / 2 + hw], [x, 0.6], hw)]


def _window_wall(x: float, centre: Any, side: float, t: float = 0.05) -> list[Any]:
    """A 3-D wall of four boxes at x across the room with a square window of `side`."""
    (yc, zc), h = centre, side / 2
    return [_box([x - t, -1.2, -1.2], [x + t, 1.2, zc - h]),
            _box([x - t, -1.2, zc + h], [x + t, 1.2, 1.2]),
            _box([x - t, -1.2, zc - h], [x + t, yc - h, zc + h]),
            _box([x - t, yc + h, zc - h], [x + t, 1.2, zc + h])]


def _sides(rng: np.random.Generator, starts: np.ndarray, goals: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Swaps the start and goal of a random half of the drones (both directions of flow)."""
    flip = rng.random(len(starts)) < 0.5
    return np.where(flip[:, None], goals, starts), np.where(flip[:, None], starts, goals)


def _family(rng: np.random.Generator, family: str, m: int) -> dict[str, Any]:
    """Obstacles, room, radius, starts and goals of one scenario of `family`."""
    if family in FAMILIES_2D or family == "enclosed_goal":
        radius = float(rng.choice([0.02, 0.025]))
        room = None if family == "open_mixed" else _ROOM2
        lo, hi = [-0.5, -0.5], [0.5, 0.5]
        side = ([-0.5, -0.5], [-0.25, 0.5]), ([0.25, -0.5], [0.5, 0.5])
    else:
        radius = 0.05 if family == "narrow_window" else float(rng.choice([0.04, 0.05]))
        room = _ROOM3 if family == "window" or rng.random() < 0.5 else None
        lo, hi = [-0.9] * 3, [0.9] * 3
        side = ([-0.9, -0.9, -0.9], [-0.35, 0.9, 0.9]), ([0.35, -0.9, -0.9], [0.9, 0.9, 0.9])
    obstacles: list[Any] = []
    swap = None
    if family == "circles":
        obstacles = [_circle(rng.uniform(-0.3, 0.3, 2), rng.uniform(0.05, 0.12))
                     for _ in range(rng.integers(1, 5))]
        swap = (lambda w: -w) if rng.random() < 0.5 else None
    elif family == "wall_gap":
        obstacles = _gap_wall(rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3),
                              rng.uniform(0.12, 0.25), 0.015)
    elif family == "corridor":
        obstacles = (_gap_wall(-0.15, rng.uniform(0.1, 0.35), rng.uniform(0.12, 0.2), 0.015)
                     + _gap_wall(0.15, rng.uniform(-0.35, -0.1), rng.uniform(0.12, 0.2), 0.015))
    elif family == "gate_boxes":
        y0, gap = rng.uniform(-0.2, 0.2), rng.uniform(0.12, 0.22)
        obstacles = [_box([-0.08, -0.6], [0.08, y0 - gap / 2]),
                     _box([-0.08, y0 + gap / 2], [0.08, 0.6])]
    elif family == "open_mixed":
        obstacles = [_circle(rng.uniform(-0.35, 0.35, 2), rng.uniform(0.05, 0.1))
                     for _ in range(rng.integers(1, 3))]
        for _ in range(rng.integers(1, 3)):
            c, h = rng.uniform(-0.35, 0.35, 2), rng.uniform(0.03, 0.1, 2)
            obstacles.append(_box(c - h, c + h))
        swap = lambda w: -w  # noqa: E731 (a one-line map)
    elif family == "pillar":
        obstacles = [_box([-0.15, -0.15, -1.2], [0.15, 0.15, 1.2])]
        swap = lambda w: w * np.array([-1.0, -1.0, 1.0])  # noqa: E731 (half a turn round z)
    elif family == "spheres":
        obstacles = [_circle(rng.uniform(-0.5, 0.5, 3), rng.uniform(0.12, 0.3))
                     for _ in range(rng.integers(2, 6))]
        swap = (lambda w: -w) if rng.random() < 0.5 else None
    elif family == "window":
        obstacles = _window_wall(0.0, rng.uniform(-0.4, 0.4, 2), rng.uniform(0.4, 0.6))
    elif family == "open_swap":
        swap = lambda w: -w  # noqa: E731
    elif family == "enclosed_goal":
        walls = [([0.2, -0.1], [0.4, -0.1]), ([0.4, -0.1], [0.4, 0.1]),
                 ([0.4, 0.1], [0.2, 0.1]), ([0.2, 0.1], [0.2, -0.1])]
        obstacles = [_segment(a, b, 0.01) for a, b in walls]
    elif family == "narrow_window":
        obstacles = _window_wall(0.0, [0.0, 0.0], 0.2 * radius)  # a fifth of a drone wide
    if family in ("wall_gap", "corridor", "gate_boxes", "window", "narrow_window"):
        starts = _place(rng, m, *side[0], obstacles, room, radius)
        goals = _place(rng, m, *side[1], obstacles, room, radius)
        starts, goals = _sides(rng, starts, goals)
    elif family == "enclosed_goal":
        starts = _place(rng, m, [-0.5, -0.5], [-0.2, 0.5], obstacles, room, radius)
        goals = _place(rng, m, [-0.1, 0.2], [0.5, 0.5], obstacles, room, radius)
        goals[0] = [0.3, 0.0]  # inside the square of walls
    elif swap is not None:
        starts = _place(rng, m, lo, hi, obstacles, room, radius, pair=swap)
        goals = _r(swap(starts))
    else:
        starts = _place(rng, m, lo, hi, obstacles, room, radius)
        goals = _place(rng, m, lo, hi, obstacles, room, radius)
    return {"radius": radius, "room": room, "obstacles": obstacles, "starts": starts,
            "goals": goals}


def corpus_family(k: int, n: int = N_SCENARIOS) -> str:
    """The family of scenario `k` of an `n`-scenario corpus (the last ones unsolvable)."""
    if not 0 <= k < n:
        raise ValueError(f"`k` must be in [0, {n}), got {k!r}")
    return (INFEASIBLE[k - n + len(INFEASIBLE)] if k >= n - len(INFEASIBLE)
            else (FAMILIES_2D + FAMILIES_3D)[k % (len(FAMILIES_2D) + len(FAMILIES_3D))])


def generate_entry(seed: int, k: int, family: str) -> dict[str, Any]:
    """Corpus entry `k` of `family`, drawn from ``numpy.random.default_rng([seed, k])`` alone."""
    from tsymp_env.scenario import Scenario

    rng = np.random.default_rng([seed, k])
    dim = 2 if family in FAMILIES_2D or family == "enclosed_goal" else 3
    cap = 12 if family in ("wall_gap", "corridor", "gate_boxes", "window") else 32
    m = int(rng.choice([n_ for n_ in (2, 3, 4, 6, 8, 12, 16, 24, 32) if n_ <= cap]))
    m = min(m, 4) if family in INFEASIBLE else m
    parts = _family(rng, family, m)
    moving = family == "gate_boxes" or rng.random() < 0.25
    v0 = _r(rng.normal(0.0, 0.03, (m, dim)), 3) if moving else np.zeros((m, dim))
    velocity_cost = 0.0 if rng.random() < 0.6 else float(rng.choice([0.1, 0.5, 1.0]))
    scenario = Scenario(
        name=f"any_{k:02d}_{family}_{dim}d_{m}", dim=dim,
        horizon=float(rng.choice(np.arange(5.0, 15.5, 0.5))),
        drag=float(rng.choice([0.0, 0.0, 0.1, 0.3, 0.5, 1.0, 2.0])),
        radius=parts["radius"], room=parts["room"], starts=parts["starts"],
        goals=parts["goals"], start_velocities=v0, obstacles=tuple(parts["obstacles"]),
        velocity_cost=velocity_cost, max_acceleration=1.0 if dim == 2 else 2.0)
    return {"family": family, "expect_infeasible": family in INFEASIBLE,
            "scenario": scenario.to_dict()}


def generate_corpus(seed: int = 0, n: int = N_SCENARIOS) -> dict[str, Any]:
    """The corpus drawn from `seed`: `n` - 2 solvable scenarios, then the 2 unsolvable ones.

    Entry k depends on `seed`, k and its family only, so the corpus is the same on every
    run and every machine.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < len(INFEASIBLE) + 1:
        raise ValueError(f"`n` must be an int >= {len(INFEASIBLE) + 1}, got {n!r}")
    entries = [generate_entry(seed, k, corpus_family(k, n)) for k in range(n)]
    return {"format": CORPUS_FORMAT, "version": 1, "seed": int(seed), "scenarios": entries}


def corpus_json(corpus: dict[str, Any]) -> str:
    """The corpus as the file's text (stable: same corpus, same bytes)."""
    return json.dumps(corpus, indent=1) + "\n"


def load_corpus(path: str = CORPUS) -> list[tuple[dict[str, Any], Any]]:
    """(entry, Scenario) of every corpus scenario, each validated by ``Scenario.from_dict``."""
    from tsymp_env.scenario import Scenario

    with open(path, encoding="utf-8") as f:
        corpus = json.load(f)
    if corpus.get("format") != CORPUS_FORMAT:
        raise ValueError(f"{path}: `format` must be {CORPUS_FORMAT!r}, got "
                         f"{corpus.get('format')!r}")
    return [(e, Scenario.from_dict(e["scenario"], source=f"{path}: scenarios[{k}]"))
            for k, e in enumerate(corpus["scenarios"])]


def run_one(method: str, scenario: Any, time_limit: float) -> dict[str, Any]:
    """Plans `scenario` with `method` in this process; its verified row."""
    from planners.auto import InfeasibleScenarioError
    from planners.registry import make_planner  # the planners load only to plan
    from planners.validation.verify import verify_plan
    from tsymp_env.metrics import trajectory_metrics

    options = {"time_limit": time_limit} if method in ("ipopt", "auto") else {}
    started = time.perf_counter()
    try:
        plan, _ = make_planner(method, **options).plan(scenario)
    except InfeasibleScenarioError as err:  # auto's proof before training
        return {"method": method, "scenario": scenario.name, "feasible": False,
                "proven_infeasible": True, "runtime_s": time.perf_counter() - started,
                "attempts": 0, "failures": str(err), "status": "proven infeasible"}
    wall = time.perf_counter() - started
    report = verify_plan(plan, scenario)
    scores = trajectory_metrics(scenario, plan.times, plan.positions, plan.velocities)
    attempts = plan.meta.metric("attempts")  # the escalation ladder's, where it ran
    feasible = plan.meta.metric("feasible")  # the pipeline's own verdict (flight included)
    return {"method": method, "scenario": scenario.name,
            "feasible": report.feasible if feasible is None else bool(feasible),
            "cost_true": scores["cost_true"], "cost": scores["cost"], "runtime_s": wall,
            "attempts": len(attempts) if isinstance(attempts, list) else 1,
            "converged": plan.meta.metric("converged"),
            "failures": (plan.meta.metric("verification") or {}).get("verdict",
                                                                     report.message(3)),
            "status": "done"}


def run_isolated(method: str, index: int, time_limit: float, slack: float,
                 corpus: str) -> dict[str, Any]:
    """`run_one` of corpus scenario `index` in a subprocess killed after the limit + slack."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "row.json")
        cmd = [sys.executable, os.path.abspath(__file__), "--_worker", out, method, str(index),
               str(time_limit), corpus]
        started = time.perf_counter()
        try:
            proc = subprocess.run(cmd, timeout=time_limit + slack, cwd=ROOT,
                                  capture_output=True, text=True)
        except subprocess.TimeoutExpired:
            return {"method": method, "feasible": False, "runtime_s": time.perf_counter()
                    - started, "status": f"killed after {time_limit + slack:.0f} s"}
        if proc.returncode != 0 or not os.path.exists(out):
            text = (proc.stderr or proc.stdout).replace(ROOT + os.sep, "")  # no machine paths
            tail = text.strip().splitlines()[-3:]
            return {"method": method, "feasible": False, "runtime_s": time.perf_counter()
                    - started, "status": "error: " + " | ".join(tail)}
        with open(out, encoding="utf-8") as f:
            return json.load(f)


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table: one row per scenario and method, cost over IPOPT's where it converged."""
    ipopt = {r["scenario"]: r for r in rows if r["method"] == "ipopt" and r.get("feasible")}
    lines = ["| scenario | dim | drones | method | feasible | cost_true | / IPOPT | runtime s "
             "| attempts | status |", "|" + "---|" * 10]
    for r in rows:
        ref = ipopt.get(r["scenario"])
        ratio = (r["cost_true"] / ref["cost_true"] if ref and r.get("cost_true") is not None
                 and r["method"] != "ipopt" else None)
        lines.append(f"| {r['scenario']} | {r['dim']} | {r['n_agents']} | {r['method']} | "
                     f"{'yes' if r.get('feasible') else 'no'} | "
                     f"{_fmt(r.get('cost_true'), '.4g')} | {_fmt(ratio, '.3f')} | "
                     f"{_fmt(r.get('runtime_s'), '.1f')} | {_fmt(r.get('attempts'), 'd')} | "
                     f"{r.get('status', '')} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--_worker":
        out, method, index, time_limit, corpus = argv[1:]
        entry, scenario = load_corpus(corpus)[int(index)]
        row = run_one(method, scenario, float(time_limit))
        with open(out, "w", encoding="utf-8") as f:
            json.dump(row, f)
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generate", action="store_true", help="(re)write the corpus file")
    parser.add_argument("--seed", type=int, default=0, help="corpus seed (with --generate)")
    parser.add_argument("--corpus", default=CORPUS, help="corpus file")
    parser.add_argument("--methods", default="auto,ipopt",
                        help="comma-separated names of planners.registry.make_planner")
    parser.add_argument("--scenarios", default=None,
                        help="comma-separated corpus indices or names (default all)")
    parser.add_argument("--time-limit", type=float, default=300.0,
                        help="seconds per scenario and method")
    parser.add_argument("--slack", type=float, default=60.0,
                        help="extra seconds before a run is killed")
    parser.add_argument("--out", default=DEFAULT_OUT, help="results JSON")
    parser.add_argument("--table", action="store_true", help="print the stored table only")
    args = parser.parse_args(argv)
    if args.generate:
        os.makedirs(os.path.dirname(args.corpus), exist_ok=True)
        with open(args.corpus, "w", encoding="utf-8") as f:
            f.write(corpus_json(generate_corpus(args.seed)))
        print(f"wrote {len(load_corpus(args.corpus))} scenarios to "
              f"{os.path.relpath(args.corpus, ROOT)}")
        return
    if args.table:
        with open(args.out, encoding="utf-8") as f:
            print(format_table(json.load(f)["rows"]))
        return
    from tsymp_env.atomic_io import write_json

    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    corpus = load_corpus(args.corpus)
    wanted = None if args.scenarios is None else args.scenarios.split(",")
    rows = []
    for index, (entry, scenario) in enumerate(corpus):
        if wanted is not None and str(index) not in wanted and scenario.name not in wanted:
            continue
        for method in args.methods.split(","):
            row = run_isolated(method, index, args.time_limit, args.slack, args.corpus)
            row.update(scenario=scenario.name, dim=scenario.dim, n_agents=scenario.n_agents,
                       expect_infeasible=entry["expect_infeasible"])
            rows.append(row)
            print(format_table([row]).splitlines()[-1], flush=True)
            # Written after every row: an interrupted run keeps what it measured.
            write_json(args.out, {"corpus": os.path.relpath(args.corpus, ROOT),
                                  "methods": args.methods, "time_limit_s": args.time_limit,
                                  "rows": rows}, indent=1)
    print(format_table(rows))


if __name__ == "__main__":
    main()
