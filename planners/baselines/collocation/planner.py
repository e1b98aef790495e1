"""The IPOPT baseline as a planner: `solve_collocation` and `CollocationPlanner`."""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from planners.baselines.collocation.config import CollocationConfig, CollocationWarmStart
from planners.baselines.collocation.constraints import _casadi
from planners.baselines.collocation.transcription import _Transcription
from planners.baselines.collocation.warm_start import (
    _adapt_warm_start,
    _held_control_states,
    grid_path_guess,
    roundabout_guess,
    slots_guess,
)
from planners.plan import Plan, PlanMeta
from tsymp_env.geometry import (
    obstacle_clearances,
)
from tsymp_env.metrics import trajectory_metrics
from tsymp_env.scenario import Scenario

__all__ = ["CollocationPlanner", "solve_collocation"]


def _solve(scenario: Scenario, config: CollocationConfig,
           warm_start: CollocationWarmStart | Plan | None
           ) -> tuple[Plan, CollocationWarmStart]:
    if not isinstance(scenario, Scenario):
        raise TypeError(f"`scenario` must be a Scenario, got {type(scenario).__name__}")
    started = time.perf_counter()
    N, T = config.n_intervals, scenario.horizon
    guess = (_initial_guess(scenario, config) if warm_start is None
             else _adapt_warm_start(warm_start, scenario, N))
    tr = _Transcription(scenario, config)
    times = np.linspace(0.0, T, config.n_output)
    X, U = guess.states, guess.controls
    tr.detect(X, U, times, between=False)
    # Pairs that conflict on the straight (Hermite) paths are those the optimiser will
    # bring together when it straightens the guess: constrain them from the first round.
    straight = roundabout_guess(scenario, N, 0.0)
    tr.detect(straight.states, straight.controls, times, between=False)
    z = np.concatenate([X.ravel(), U.ravel()])
    lam, status, iterations, rounds, success = None, "not_run", 0, [], False
    for _ in range(config.max_rounds):
        remaining = (None if config.time_limit is None
                     else config.time_limit - (time.perf_counter() - started))
        if remaining is not None and remaining <= 0:
            status = "Maximum_WallTime_Exceeded"
            break
        # A warm start is close to a solution: a small barrier parameter keeps it there.
        mu = 1e-4 if warm_start is not None and lam is None else None
        deadline = None if remaining is None else time.perf_counter() + remaining
        z, lam, stats = tr.solve(z, lam, deadline, mu)
        X, U = tr.split(z)
        status, success = str(stats["return_status"]), bool(stats["success"])
        iterations += int(stats["iter_count"])
        added, _ = tr.detect(X, U, times, between=True)
        rounds.append({"iterations": int(stats["iter_count"]), "status": status,
                       "constraints_added": added, "lazy_constraints": len(tr.lazy)})
        if config.verbose:
            print(f"collocation round {len(rounds)}: {rounds[-1]}", flush=True)
        if not success or added == 0:
            break
    runtime = time.perf_counter() - started
    plan = _make_plan(scenario, config, tr, X, U, lam, times)
    metrics = {**plan.meta.metrics, "runtime_s": runtime, "iterations": iterations,
               "status": status,
               "converged": success and bool(rounds) and rounds[-1]["constraints_added"] == 0,
               "rounds": len(rounds), "lazy_constraints": len(tr.lazy)}
    plan = plan._replace(meta=plan.meta.replace(metrics=metrics, rounds=rounds))
    warm = CollocationWarmStart(times=np.linspace(0.0, T, N + 1), states=X, controls=U)
    return plan, warm


def _initial_guess(scenario: Scenario, config: CollocationConfig) -> CollocationWarmStart:
    N, m, d = config.n_intervals, scenario.n_agents, scenario.dim
    if config.guess == "slots":
        return slots_guess(scenario, N, config.margin)
    guess = roundabout_guess(scenario, N, config.roundabout, config.seed)
    if config.guess == "roundabout" or not scenario.obstacles:
        return guess
    if config.guess == "auto":
        times = np.linspace(0.0, scenario.horizon, config.n_output)
        pos = _held_control_states(scenario, guess.states, guess.controls, times, 1)[:, : m * d]
        g = scenario.geometry()
        clear = np.asarray(jax.vmap(lambda w: obstacle_clearances(w, g, scenario.radius))(
            jnp.asarray(pos.reshape(len(times), m, d))))
        hit = np.flatnonzero(np.any(clear < 0, axis=(0, 2)))
    else:
        hit = np.arange(m)
    if not hit.size:
        return guess
    grid = grid_path_guess(scenario, N, config.seed)
    x, u = guess.states.copy(), guess.controls.copy()
    for i in hit:
        cols = np.r_[i * d:(i + 1) * d, m * d + i * d:m * d + (i + 1) * d]
        x[:, cols] = grid.states[:, cols]
        u[:, i * d:(i + 1) * d] = grid.controls[:, i * d:(i + 1) * d]
    return guess._replace(states=x, controls=u)


def _make_plan(scenario: Scenario, config: CollocationConfig, tr: _Transcription,
               X: np.ndarray, U: np.ndarray, lam: np.ndarray | None, times: np.ndarray) -> Plan:
    m, d, N, n = scenario.n_agents, scenario.dim, config.n_intervals, scenario.state_dim
    K = len(times)
    states = _held_control_states(scenario, X, U, times, config.rk4_substeps)
    pos = states[:, : m * d].reshape(K, m, d)
    vel = states[:, m * d:].reshape(K, m, d)
    k = np.clip(np.floor(times / tr.dt + 1e-9).astype(int), 0, N - 1)
    controls = U[k].reshape(K, m, d)
    if lam is None:
        p_nodes = np.zeros((N + 1, n))
    else:
        p_nodes = lam[: n * (N + 1)].reshape(N + 1, n)  # init, then continuity k -> node k+1
    frac = ((times - k * tr.dt) / tr.dt)[:, None]
    p = p_nodes[k] + frac * (p_nodes[k + 1] - p_nodes[k])
    costates = np.concatenate([p[:, : m * d].reshape(K, m, d), p[:, m * d:].reshape(K, m, d)],
                              axis=-1)
    metrics = trajectory_metrics(scenario, times, pos, vel, controls)
    meta = PlanMeta(scenario=scenario.to_dict(), planner="ipopt", config=asdict(config),
                    metrics=metrics, margin=config.margin)
    return Plan(times=times, positions=pos, velocities=vel, controls=controls,
                costates=costates, meta=meta)


class CollocationPlanner:
    """The IPOPT baseline behind the planner protocol of a re-planning policy.

    Args:
        config: A `CollocationConfig`, or None to build one from `**options`.
        **options: Fields of `CollocationConfig` (e.g. ``n_intervals=50, time_limit=5``).

    Example:
        >>> planner = CollocationPlanner(n_intervals=50)
        >>> plan, warm = planner.plan(make_scenario("room_swap", n_agents=8))
        >>> plan2, warm = planner.plan(scenario_from_current_state, warm_start=warm)
    """

    def __init__(self, config: CollocationConfig | None = None, **options: Any) -> None:
        if config is not None and options:
            raise ValueError(f"pass either `config` or options, got both (options "
                             f"{sorted(options)})")
        if config is not None and not isinstance(config, CollocationConfig):
            raise TypeError(f"`config` must be a CollocationConfig, got {type(config).__name__}")
        self.config = config if config is not None else CollocationConfig(**options)
        _casadi()

    def plan(self, scenario: Scenario, warm_start: CollocationWarmStart | Plan | None = None
             ) -> tuple[Plan, CollocationWarmStart]:
        """Solves `scenario`, from `warm_start` (a previous solution) if given.

        Returns:
            (plan, warm_start for the next call).
        """
        return _solve(scenario, self.config, warm_start)


def solve_collocation(scenario: Scenario, *, n_intervals: int = 100, margin: float = 0.0,
                      time_limit: float | None = None, seed: int = 0,
                      warm_start: CollocationWarmStart | Plan | None = None,
                      **options: Any) -> Plan:
    """Plans `scenario` with the IPOPT baseline (see the module docstring).

    Args:
        scenario: The scenario.
        n_intervals: Shooting intervals N.
        margin: Radius inflation for the constraints.
        time_limit: Wall-clock limit in seconds (all rounds), or None.
        seed: 0 for the plain roundabout guess, > 0 for randomised bump sizes.
        warm_start: A previous solution (`CollocationWarmStart` or `Plan`) to start from.
        **options: Other `CollocationConfig` fields.

    Returns:
        The plan on `n_output` (1001) times, with meta metrics from
        `tsymp_env.metrics.trajectory_metrics` plus ``runtime_s``, ``iterations``,
        ``status`` (IPOPT's return status of the last round) and ``converged``.

    Raises:
        ImportError: If CasADi (the `ipopt` extra) is missing.
        ValueError: On invalid options.
    """
    config = CollocationConfig(n_intervals=n_intervals, margin=margin, time_limit=time_limit,
                               seed=seed, **options)
    _casadi()
    return _solve(scenario, config, warm_start)[0]
