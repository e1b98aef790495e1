"""Scale benchmark of issue 4: TSympOCNet, PINN and the IPOPT baseline on the room swap
(M = 8 ... 128), the maze and the 3-D swarm.

Every run is scored by `tsymp_env.metrics.trajectory_metrics` (``cost`` as the published
table computed it, ``cost_true`` the accurate integral, clearances on the plan's K = 1001
grid) and runs in its own subprocess under a wall-clock limit, so a run that hangs or runs
out of time is reported as such. Results are merged into the JSON file (keyed by method,
scenario and seed), so the columns can be filled by separate invocations.

Usage:
    python benchmarks/scale.py --quick
    python benchmarks/scale.py --methods ipopt --scenarios room_swap_8,room_swap_16,maze
    python benchmarks/scale.py --methods tsympocnet,pinn --scenarios room_swap_8 --seeds 0,1,2
    python benchmarks/scale.py --table            # print the stored table only
    python benchmarks/scale.py --methods tsympocnet --scenarios room_swap_64 --polish 900
    python benchmarks/scale.py --methods tsympocnet --scenarios room_swap_64 --neighbours 8
    python benchmarks/scale.py --methods tsympocnet --scenarios room_swap_64 \
        --set '{"drone_width": 4, "neighbours": 8}'
    python benchmarks/scale.py --methods tsympocnet --scenarios room_swap_64 --device gpu

``--neighbours K`` runs the network methods with the pair penalty on each drone's K nearest
drones (``TSympOCNetConfig.neighbours``; the preset's other settings unchanged); ``--set
JSON`` sets any config fields over the preset the same way (``--neighbours K`` is ``--set
'{"neighbours": K}'``); ``--device gpu`` runs every plan on the GPU (JAX with CUDA, ``pip
install "jax[cuda12]"``), ``cpu`` (the default) on the CPU. Rows are keyed by method,
scenario, seed, preset, the fields set and device.

Columns: cost (published-style), cost_true, ratio = cost_true / straight-line bound
(sum over drones of 6|w_T - w_0|^2 / T^3, a true integral: 0.072, 0.132, 0.1997, 0.4267
for M = 8 ... 64), D (least pair clearance), least obstacle and wall clearance, runtime,
steps (IPOPT iterations or training steps), status and the verdict
(:func:`planners.verdict.judge_plan`, outside the runtime: "feasible", or the least
clearance of the plan flown in the environment where that flight fails).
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

from planners.registry import PLANNERS
from tsymp_env.atomic_io import write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join(ROOT, "benchmarks", "results", "scale.json")
SCENARIOS = ("room_swap_8", "room_swap_16", "room_swap_32", "room_swap_64", "room_swap_128",
             "room_swap_256", "maze", "swarm3d")
NETWORK_METHODS = ("tsympocnet", "pinn")  # the methods `--neighbours` / `--set` apply to
DEVICES = {"cpu": "cpu", "gpu": "cuda"}  # --device -> JAX_PLATFORMS
# Variants of a registered method: (registry name, its options).
VARIANTS = {"ipopt-slots": ("ipopt", {"guess": "slots"})}  # IPOPT from the slot guess
# The registry's methods, each followed by its variants, the IPOPT baseline first.
METHODS = tuple(n for base in sorted(PLANNERS, key=lambda name: name != "ipopt")
                for n in (base, *(v for v, (b, _) in VARIANTS.items() if b == base)))
# Targets of issue 4 (published-style cost L, runtime in s on this machine).
TARGETS = {"room_swap_8": (0.072, 120), "room_swap_16": (0.145, 150),
           "room_swap_32": (0.25, 300), "room_swap_64": (0.95, 600), "maze": (0.104, None)}


def planner_of(method: str, seed: int, time_limit: float, preset: str | None,
               overrides: dict[str, Any] | None = None, scenario: Any = None) -> Any:
    """The registry's planner behind a benchmark method name (a registered name or variant).

    With `overrides` (config fields; network methods only), the config is `preset` (else
    the scenario's default preset) with those fields set.
    """
    from planners.registry import make_planner

    base, options = VARIANTS.get(method, (method, {}))
    if base == "ipopt":
        return make_planner(base, seed=seed, time_limit=time_limit, **options)
    if overrides:
        config = _preset_config(preset_name(preset, scenario), overrides)
        return make_planner(base, config=config, seed=seed, **options)
    return make_planner(base, preset=preset, seed=seed, **options)


def polish_row(plan: Any, scenario: Any, seed: int, seconds: float) -> dict[str, Any]:
    """IPOPT warm-started from `plan` for at most `seconds`: its cost and clearance."""
    from planners.registry import make_planner

    started = time.perf_counter()
    polished, _ = make_planner("ipopt", seed=seed, time_limit=seconds).plan(scenario, plan)
    meta = polished.meta
    return {"polish_cost_true": meta.metric("cost_true"),
            "polish_min_pair_clearance": meta.metric("min_pair_clearance"),
            "polish_status": str(meta.metric("status", "-")),
            "polish_s": time.perf_counter() - started, "polish_limit_s": seconds}


def format_polish(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the rows that were polished (``--polish``)."""
    lines = ["| scenario | method (preset) | seed | cost_true | IPOPT polish: cost_true | "
             "polish / plan | polish D | polish status | polish (s) |", "|" + "---|" * 9]
    for r in rows:
        if "polish_status" not in r:  # not polished
            continue
        ratio = (r["polish_cost_true"] / r["cost_true"]) if r.get("polish_cost_true") \
            and r.get("cost_true") else None
        lines.append(f"| {r['scenario']} | {r['method']} ({r.get('preset')}) | {r['seed']} | "
                     f"{_fmt(r.get('cost_true'), '.4f')} | "
                     f"{_fmt(r.get('polish_cost_true'), '.4f')} | {_fmt(ratio, '.3f')} | "
                     f"{_fmt(r.get('polish_min_pair_clearance'), '.2e')} | "
                     f"{r.get('polish_status', '-')} | {_fmt(r.get('polish_s'), '.0f')} |")
    return "\n".join(lines)


def preset_name(preset: str | None, scenario: Any) -> str:
    """`preset`, or the default preset of `scenario` without one."""
    from planners.tsympocnet.presets import default_preset

    return preset if preset is not None else default_preset(scenario)


def _preset_config(name: str, overrides: dict[str, Any]) -> Any:
    from planners.tsympocnet.config import TSympOCNetConfig
    from planners.tsympocnet.presets import preset

    return TSympOCNetConfig.from_dict(overrides, source="--set", base=preset(name))


def overrides_of(row: dict[str, Any]) -> dict[str, Any]:
    """The config fields a row's run set (older rows only name ``neighbours``)."""
    if row.get("overrides") is not None:
        return row["overrides"]
    return {} if row.get("neighbours") is None else {"neighbours": row["neighbours"]}


def _suffix(overrides: dict[str, Any]) -> str:
    """A file-name suffix of the fields set: ``_k8`` for neighbours 8, ``_drone_width4``."""
    return "".join(f"_k{v}" if k == "neighbours" else f"_{k}{v}"
                   for k, v in sorted(overrides.items()))


def make(name: str) -> Any:
    """A benchmark scenario by name (``room_swap_<M>``, ``maze``, ``swarm3d``, ...)."""
    from tsymp_env.builtins import make_scenario

    if name.startswith("room_swap_"):
        return make_scenario("room_swap", n_agents=int(name.removeprefix("room_swap_")))
    return make_scenario(name)


def straight_line_bound(scenario: Any) -> float:
    """sum_i 6|w_T - w_0|^2 / T^3: the rest-to-rest cubic cost with collisions ignored."""
    d2 = np.sum((scenario.goals - scenario.starts) ** 2)
    return float(6.0 * d2 / scenario.horizon**3)


def run_one(method: str, scenario_name: str, seed: int, time_limit: float,
            preset: str | None, plans_dir: str | None = None,
            overrides: dict[str, Any] | None = None, polish_s: float = 0.0) -> dict[str, Any]:
    """Runs one plan in this process and returns its row (called in the subprocess).

    With `plans_dir`, the plan is saved there as ``<method>_<scenario>_<seed>.npz`` with
    an animation beside it (``.gif``). With `polish_s` > 0 (not for IPOPT itself), IPOPT
    is then warm-started from the plan for at most that many seconds: the nearby local
    optimum's cost, the row's ``polish_*`` fields.
    """
    import jax

    scenario = make(scenario_name)
    overrides = overrides or {}
    if overrides:
        preset = preset_name(preset, scenario)
    started = time.perf_counter()
    plan, _ = planner_of(method, seed, time_limit, preset, overrides, scenario).plan(scenario)
    wall = time.perf_counter() - started
    if plans_dir:
        from planners.plan import save_plan
        from tsymp_env.render import save_trajectory_gif

        os.makedirs(plans_dir, exist_ok=True)
        stem = os.path.join(plans_dir, f"{method}_{scenario_name}_{seed}{_suffix(overrides)}")
        save_plan(plan, stem + ".npz")
        save_trajectory_gif(scenario, plan.times, plan.positions, stem + ".gif", fps=15,
                            max_frames=60, size=320)
    if plan.meta.metric("feasible") is None:  # planners that do not judge their plans
        from planners.verdict import judge_plan

        plan = judge_plan(plan, scenario).plan
    meta = plan.meta
    flight = meta.metric("flight") or {}
    polish = polish_row(plan, scenario, seed, polish_s) if polish_s > 0 and method != "ipopt" \
        else {}
    return {**polish, "method": method, "scenario": scenario_name, "seed": seed,
            "preset": preset if meta.preset is None else meta.preset,
            "n_agents": scenario.n_agents, "cost": meta.metric("cost"),
            "cost_true": meta.metric("cost_true"), "bound": straight_line_bound(scenario),
            "min_pair_clearance": meta.metric("min_pair_clearance"),
            "min_obstacle_clearance": meta.metric("min_obstacle_clearance"),
            "min_wall_clearance": meta.metric("min_wall_clearance"),
            "runtime_s": float(meta.metric("runtime_s", wall)), "wall_s": wall,
            "steps": meta.metric("iterations", meta.metric("steps")),
            "status": str(meta.metric("status", "done")), "converged": meta.metric("converged"),
            "feasible": bool(meta.metric("feasible")), "flight_success": flight.get("success"),
            "flight_min_clearance": flight.get("min_clearance"),
            "flight_collision_steps": flight.get("collision_steps"),
            "neighbours": overrides.get("neighbours"), "overrides": overrides,
            "device": jax.devices()[0].platform,
            "device_kind": jax.devices()[0].device_kind}


def _key(row: dict[str, Any]) -> tuple[Any, ...]:
    """A row's key: method, scenario, seed, preset, fields set and device (older rows: cpu)."""
    return (row["method"], row["scenario"], row["seed"], row.get("preset"),
            json.dumps(overrides_of(row), sort_keys=True), row.get("device", "cpu"))


def _env(device: str) -> dict[str, str]:
    """The environment of a run on `device` ("cpu" or "gpu")."""
    return {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
            "JAX_PLATFORMS": DEVICES[device]}


def check_device(device: str) -> None:
    """Exits with a message naming the fix unless JAX sees `device` (in a subprocess)."""
    if device == "cpu":
        return
    probe = subprocess.run([sys.executable, "-c", "import jax; print(jax.devices()[0])"],
                           env=_env(device), capture_output=True, text=True)
    if probe.returncode != 0:
        tail = (probe.stderr or probe.stdout).strip().splitlines()[-1:]
        raise SystemExit(f"--device {device}: JAX sees no GPU ({' | '.join(tail)}); install "
                         f"JAX with CUDA (pip install \"jax[cuda12]\") or use --device cpu")


def run_isolated(method: str, scenario_name: str, seed: int, time_limit: float,
                 preset: str | None, slack: float, plans_dir: str | None = None,
                 overrides: dict[str, Any] | None = None, device: str = "cpu",
                 polish_s: float = 0.0) -> dict[str, Any]:
    """`run_one` in a subprocess on `device`, killed after `time_limit` + `polish_s` +
    `slack` seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "row.json")
        cmd = [sys.executable, os.path.abspath(__file__), "--_worker", out, method,
               scenario_name, str(seed), str(time_limit), preset or "", plans_dir or "",
               json.dumps(overrides or {}), str(polish_s)]
        failed = {"method": method, "scenario": scenario_name, "seed": seed,
                  "preset": preset, "neighbours": (overrides or {}).get("neighbours"),
                  "overrides": overrides or {}, "device": device}
        started, limit = time.perf_counter(), time_limit + polish_s + slack
        try:
            proc = subprocess.run(cmd, env=_env(device), timeout=limit, cwd=ROOT,
                                  capture_output=True, text=True)
        except subprocess.TimeoutExpired:
            return {**failed, "runtime_s": time.perf_counter() - started,
                    "status": f"killed after {limit:.0f} s (time limit)"}
        if proc.returncode != 0 or not os.path.exists(out):
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            return {**failed, "runtime_s": time.perf_counter() - started,
                    "status": "error: " + " | ".join(tail)}
        with open(out, encoding="utf-8") as f:
            return json.load(f)


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of `rows`."""
    head = ("| scenario | method (preset) | seed | cost | cost_true | cost_true / bound | D | "
            "min obstacle / wall | runtime (s) | steps | status | verdict |")
    lines = [head, "|" + "---|" * 12]
    order = {name: i for i, name in enumerate(SCENARIOS)}
    for r in sorted(rows, key=lambda r: (order.get(r["scenario"], 99), r["scenario"],
                                         METHODS.index(r["method"]) if r["method"] in METHODS
                                         else 9, r["seed"])):
        ratio = (r["cost_true"] / r["bound"]) if r.get("cost_true") is not None \
            and r.get("bound") else None
        obst = r.get("min_obstacle_clearance")
        wall = r.get("min_wall_clearance")
        notes = [r.get("preset")] + [
            f"k = {v}" if k == "neighbours" else f"{k} = {v}"
            for k, v in sorted(overrides_of(r).items())]
        notes = [n for n in notes + [None if r.get("device", "cpu") == "cpu" else r["device"]]
                 if n]
        method = f"{r['method']} ({', '.join(notes)})" if notes else r["method"]
        lines.append(
            f"| {r['scenario']} | {method} | {r['seed']} | {_fmt(r.get('cost'), '.4f')} | "
            f"{_fmt(r.get('cost_true'), '.4f')} | {_fmt(ratio, '.3f')} | "
            f"{_fmt(r.get('min_pair_clearance'), '.2e')} | {_fmt(obst, '.2e')} / "
            f"{_fmt(wall, '.2e')} | {_fmt(r.get('runtime_s'), '.1f')} | "
            f"{_fmt(r.get('steps'), 'd')} | {r.get('status', '-')} | {_verdict(r)} |")
    return "\n".join(lines)


def _verdict(row: dict[str, Any]) -> str:
    """"feasible", "flight D = ..." where the flown plan touched, "infeasible", or "-"."""
    if row.get("feasible") is None:
        return "-"  # rows from before the verdict was recorded
    if row["feasible"]:
        return "feasible"
    if row.get("flight_success") is False and row.get("flight_min_clearance") is not None:
        return f"infeasible (flight D = {row['flight_min_clearance']:.1e})"
    return "infeasible"


def _load(path: str) -> list[dict[str, Any]]:
    if not os.path.exists(path):
        return []
    with open(path, encoding="utf-8") as f:
        return json.load(f)["runs"]


def _save(path: str, rows: list[dict[str, Any]]) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_json(path, {"benchmark": "scale", "machine": f"{os.cpu_count()} CPU cores",
                      "runs": rows})


def _csv(text: str, allowed: tuple[str, ...] | None, key: str) -> list[str]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    if allowed is not None:
        bad = [s for s in items if s not in allowed and not s.startswith("room_swap_")]
        if bad:
            raise SystemExit(f"--{key}: unknown {bad}; allowed are {list(allowed)}")
    return items


def parse_overrides(text: str | None, neighbours: int | None) -> dict[str, Any]:
    """The config fields of ``--set`` (a JSON object) and ``--neighbours``, checked.

    Raises:
        SystemExit: On JSON that is not an object, an unknown field or a bad value (the
            message names it), or --neighbours < 1.
    """
    from planners.tsympocnet.config import TSympOCNetConfig

    overrides: dict[str, Any] = {}
    if text is not None:
        try:
            overrides = json.loads(text)
        except json.JSONDecodeError as err:
            raise SystemExit(f"--set must be a JSON object of config fields, got {text!r}: "
                             f"{err}") from err
        if not isinstance(overrides, dict):
            raise SystemExit(f"--set must be a JSON object of config fields, got {text!r}")
    if neighbours is not None:
        if neighbours < 1:
            raise SystemExit(f"--neighbours must be an int >= 1, got {neighbours}")
        overrides["neighbours"] = neighbours
    try:
        TSympOCNetConfig.from_dict(overrides, source="--set")
    except (TypeError, ValueError) as err:
        raise SystemExit(str(err)) from err
    return overrides


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--_worker":
        out, method, scenario, seed, limit, preset, plans_dir, overrides, polish = argv[1:10]
        row = run_one(method, scenario, int(seed), float(limit), preset or None,
                      plans_dir or None, json.loads(overrides), float(polish))
        with open(out, "w", encoding="utf-8") as f:
            json.dump(row, f)
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="room_swap_8 with IPOPT only, 60 s limit (a smoke run)")
    parser.add_argument("--methods", default="ipopt,tsympocnet,pinn")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS[:4]) + ",maze")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--preset", default=None, help="preset of tsympocnet/pinn")
    parser.add_argument("--time-limit", type=float, default=600.0,
                        help="seconds per run (IPOPT's own limit; others are killed)")
    parser.add_argument("--slack", type=float, default=120.0,
                        help="extra seconds before a run is killed (set-up, scoring)")
    parser.add_argument("--out", default=DEFAULT_OUT)
    parser.add_argument("--plans-dir", default=None,
                        help="save every plan (.npz) and its animation (.gif) there")
    parser.add_argument("--neighbours", type=int, default=None, metavar="K",
                        help="network methods: the pair penalty on each drone's K nearest "
                             "drones (default: every pair); same as --set '{\"neighbours\": K}'")
    parser.add_argument("--set", default=None, metavar="JSON", dest="overrides",
                        help="network methods: config fields over the preset, e.g. "
                             "'{\"drone_width\": 4, \"neighbours\": 8}'")
    parser.add_argument("--device", choices=sorted(DEVICES), default="cpu",
                        help="where JAX runs the plans (gpu needs JAX with CUDA)")
    parser.add_argument("--polish", type=float, default=0.0, metavar="S",
                        help="network methods: then warm-start IPOPT from each plan for at "
                             "most S seconds (the nearby local optimum, columns polish_*)")
    parser.add_argument("--table", action="store_true", help="print the stored table only")
    args = parser.parse_args(argv)
    if args.table:
        rows = _load(args.out)
        print(format_table(rows))
        if any("polish_status" in r for r in rows):
            print("\n" + format_polish(rows))
        return 0
    if args.polish < 0:
        raise SystemExit(f"--polish must be a number of seconds >= 0, got {args.polish}")
    if args.quick:
        methods, scenarios, seeds, limit = ["ipopt"], ["room_swap_8"], [0], 60.0
    else:
        methods = _csv(args.methods, METHODS, "methods")
        scenarios = _csv(args.scenarios, SCENARIOS, "scenarios")
        seeds = [int(s) for s in _csv(args.seeds, None, "seeds")]
        limit = args.time_limit
    overrides = parse_overrides(args.overrides, args.neighbours)
    if overrides:
        other = [m for m in methods if m not in NETWORK_METHODS]
        if other:
            raise SystemExit(f"--neighbours and --set apply to {list(NETWORK_METHODS)} only, "
                             f"got {other}")
    check_device(args.device)
    rows = _load(args.out)
    for scenario in scenarios:
        for method in methods:
            for seed in seeds:
                load = os.getloadavg()[0]
                print(f"running {method} on {scenario} (seed {seed}, limit {limit:.0f} s, "
                      f"{args.device}, load {load:.1f}) ...", flush=True)
                row = run_isolated(method, scenario, seed, limit, args.preset, args.slack,
                                   args.plans_dir, overrides, args.device, args.polish)
                row["load_before"], row["load_after"] = load, os.getloadavg()[0]
                rows = [r for r in _load(args.out) if _key(r) != _key(row)] + [row]
                _save(args.out, rows)
                print(format_table([row]).splitlines()[-1], flush=True)
    shown = [r for r in rows if r["scenario"] in scenarios and r["method"] in methods
             and overrides_of(r) == overrides and r.get("device", "cpu") == args.device]
    print(format_table(shown))
    if args.polish > 0:
        print("\n" + format_polish(shown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
