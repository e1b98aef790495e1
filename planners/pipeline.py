"""The public API of the planner: `plan_scenario`, `TSympOCNetPlanner`, `plan_metrics`.

``plan_scenario`` builds the control problem of a scenario (the drones' radius
inflated by ``margin``), trains TSympOCNet or the PINN baseline, evaluates it on
``n_times`` uniform times from 0 to T and returns a validated :class:`Plan`
(positions, velocities, controls u = B^T p, costates) whose ``meta`` records the
scenario, planner, config, metrics, margin and the final (eps, l) of the schedule
(so a shooting validator can rebuild H_{eps,l}), and the verdict of
:func:`planners.verdict.judge_plan` (``metrics["feasible"]``, ``verification``,
``flight``): a caller cannot mistake an infeasible plan for a feasible one.
"""

from __future__ import annotations

import contextlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from planners.plan import Plan, PlanMeta, validate_plan
from planners.problem import ControlProblem
from planners.registry import PLANNERS, TSympOCNetOptions, make_options
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.loss import hamiltonian_residuals, uniform_times
from planners.tsympocnet.presets import default_preset
from planners.tsympocnet.presets import preset as get_preset
from planners.tsympocnet.trainer import TrainResult, train
from planners.verdict import Verdict, judge_plan
from tsymp_env.builtins import make_scenario
from tsymp_env.checks import check_choice
from tsymp_env.metrics import trajectory_metrics
from tsymp_env.scenario import Scenario

__all__ = ["DEFAULT_PRESET", "METHODS", "PlanResult", "TSympOCNetPlanner", "plan_metrics",
           "plan_scenario", "resolve_config"]

# The registry's methods that this pipeline trains, with their network models.
METHODS = {name: spec.model for name, spec in PLANNERS.items() if spec.model is not None}
DEFAULT_PRESET = "fast"


class PlanResult(NamedTuple):
    """Outcome of :func:`plan_scenario`.

    Attributes:
        plan: The validated plan on `n_times` uniform times.
        params: Trained parameters (pass as `init_params` to warm-start a later solve).
        history: One dict per chunk of steps (phase, stage, kind, step, loss, ...).
        verdict: The plan's verification (and flight), also in its metrics.
    """

    plan: Plan
    params: Any
    history: list[dict[str, Any]]
    verdict: Verdict | None = None


def resolve_config(config: TSympOCNetConfig | None = None, preset: str | None = None
                   ) -> TSympOCNetConfig:
    """`config` if given, else the named `preset`, else the default preset."""
    if config is not None:
        if not isinstance(config, TSympOCNetConfig):
            raise TypeError(f"`config` must be a TSympOCNetConfig, got {type(config).__name__}")
        return config
    return get_preset(preset or DEFAULT_PRESET)


def plan_metrics(scenario: Scenario, times: np.ndarray, positions: np.ndarray,
                 velocities: np.ndarray, controls: np.ndarray, *,
                 hamiltonian_residual: float, runtime_s: float, iterations: int,
                 seed: int) -> dict[str, Any]:
    """The metrics of a plan: :func:`tsymp_env.metrics.trajectory_metrics` plus run data.

    ``cost_costate`` is trajectory_metrics' ``cost_control`` (trapezoid of
    1/2|u|^2 + 1/2 c|v|^2 with the saved u = B^T p), renamed. ``start_error`` and
    ``start_velocity_error`` mirror ``terminal_error`` at t = 0 (zero for TSympOCNet by
    construction, a penalty residue for the PINN). ``kinematic_error`` is the largest
    |dw/dt - v| over drones and times (dw/dt by second-order finite differences of the
    saved positions): a model that fits x(t) = (w, v) without w' = v (the PINN when
    under-trained) moves its positions at a speed its velocities and controls do not
    show, so its position-based ``cost`` can read below any feasible plan's.
    """
    m = trajectory_metrics(scenario, times, positions, velocities, controls)
    m["cost_costate"] = m.pop("cost_control")
    positions, velocities = np.asarray(positions, np.float64), np.asarray(velocities, np.float64)
    m["start_error"] = float(np.linalg.norm(positions[0] - scenario.starts, axis=-1).max())
    m["start_velocity_error"] = float(
        np.linalg.norm(velocities[0] - scenario.start_velocities, axis=-1).max())
    speed = np.gradient(positions, np.asarray(times, np.float64), axis=0, edge_order=2)
    m["kinematic_error"] = float(np.linalg.norm(speed - velocities, axis=-1).max())
    m.update(hamiltonian_residual=float(hamiltonian_residual), runtime_s=float(runtime_s),
             iterations=int(iterations), seed=int(seed))
    return m


def _precision(config: TSympOCNetConfig) -> contextlib.AbstractContextManager[Any]:
    return jax.enable_x64(True) if config.dtype == "float64" else contextlib.nullcontext()


def _evaluate_plan(result: TrainResult, n_times: int) -> tuple[np.ndarray, ...]:
    problem, data = result.problem, result.data

    @jax.jit
    def evaluate(params: Any, data: Any) -> tuple[jax.Array, ...]:
        t = uniform_times(n_times, problem.horizon, data.latent.z.dtype)
        x, p, xdot, pdot = result.model.trajectory(params, data.latent, t)
        rx, rp = hamiltonian_residuals(problem, x, p, xdot, pdot, data.eps, data.l)
        return x, p, jnp.mean(rx**2) + jnp.mean(rp**2)

    x, p, residual = evaluate(result.params, data)
    residual = float(residual)
    x, p = np.asarray(x, np.float64), np.asarray(p, np.float64)
    k, m, d = n_times, problem.n_agents, problem.dim
    positions = x[:, : m * d].reshape(k, m, d)
    velocities = x[:, m * d:].reshape(k, m, d)
    controls = p[:, m * d:].reshape(k, m, d)
    costates = np.concatenate([p[:, : m * d].reshape(k, m, d), controls], axis=-1)
    times = np.linspace(0.0, problem.horizon, n_times)
    return times, positions, velocities, controls, costates, residual


def plan_scenario(scenario: Scenario | str, *, method: str = "tsympocnet",
                  config: TSympOCNetConfig | None = None, preset: str | None = None,
                  seed: int = 0, margin: float = 0.0, init_params: Any = None,
                  n_times: int = 1001, progress: bool = False, checkpoint_dir: str | None = None,
                  resume: bool = False, fly: bool = True) -> PlanResult:
    """Plans `scenario` with TSympOCNet (or the PINN baseline).

    Args:
        scenario: A Scenario, a built-in name or a scenario JSON path.
        method: "tsympocnet" or "pinn".
        config: Hyper-parameters; overrides `preset`.
        preset: A preset name (see :data:`planners.tsympocnet.presets.PRESETS`); default
            :func:`planners.tsympocnet.presets.default_preset` of the scenario (what
            ``tsymp plan`` uses: "fast", "fast-maze" for the maze, "fast-large" for 64
            drones or more).
        seed: PRNG seed of the initialisation and the time samples.
        margin: Safety margin >= 0 added to the drones' radius in the constraints.
        init_params: Parameters of an earlier solve of a scenario with as many drones
            (warm start; skips the warm-up).
        n_times: Points of the plan's uniform time grid (>= 3).
        progress: Show a progress bar.
        checkpoint_dir: Directory for the training checkpoint.
        resume: Resume from the checkpoint in `checkpoint_dir`.
        fly: Also replay the plan in the environment for its verdict.

    Returns:
        The plan (its verdict in ``meta.metrics``), the trained parameters, the training
        history and the verdict.

    Raises:
        ValueError: On an unknown method or preset, bad `seed`/`n_times`/`margin`.
        planners.tsympocnet.trainer.TrainingDivergedError: If training produced NaNs.
    """
    check_choice("method", method, sorted(METHODS))
    # One place checks the options: the registry's options type of this method.
    TSympOCNetOptions(config=config, preset=preset, seed=seed, margin=margin, n_times=n_times,
                      progress=progress, checkpoint_dir=checkpoint_dir, resume=resume, fly=fly)
    if not isinstance(scenario, Scenario):
        scenario = make_scenario(scenario)
    if config is None and preset is None:
        preset = default_preset(scenario)
    cfg = resolve_config(config, preset)
    if method == "pinn" and cfg.stop_rtol is not None:
        # The PINN baseline runs its whole budget. Its plans graze between the evaluation
        # times, so the early stop would cut it short of what its steps reach (room_swap
        # M = 8, `fast`: stopped at 4000 of 6000 steps, cost 0.0902 against 0.0870).
        cfg = cfg.replace(stop_rtol=None)
    problem = ControlProblem.from_scenario(scenario, margin=margin, **cfg.problem_options())
    with _precision(cfg):
        result = train(problem, cfg, METHODS[method], key=jax.random.PRNGKey(int(seed)),
                       init_params=init_params, progress=progress,
                       checkpoint_dir=checkpoint_dir, resume=resume)
        times, pos, vel, ctrl, cost, residual = _evaluate_plan(result, int(n_times))
    metrics = plan_metrics(scenario, times, pos, vel, ctrl, hamiltonian_residual=residual,
                           runtime_s=result.runtime_s, iterations=result.iterations, seed=seed)
    eps, l = cfg.schedule()[-1]
    meta = PlanMeta(scenario=scenario.to_dict(), planner=method, config=cfg.to_dict(),
                    preset=None if config is not None else preset, metrics=metrics,
                    margin=float(margin), eps=eps, l=l, seed=int(seed),
                    warmup_velocities=result.warmup_velocities)
    plan = validate_plan(Plan(times, pos, vel, ctrl, cost, meta), "plan_scenario")
    verdict = judge_plan(plan, scenario, fly=fly)
    return PlanResult(plan=verdict.plan, params=result.params, history=result.history,
                      verdict=verdict)


class TSympOCNetPlanner:
    """The network planners of the registry ("tsympocnet", "pinn") behind the planner protocol.

    ``make_planner("tsympocnet", **options)`` builds one; so does this constructor.

    Args:
        config: Hyper-parameters (default: the `preset` option, else each scenario's
            default preset, as :func:`plan_scenario` picks it).
        method: "tsympocnet" or "pinn".
        **options: The other fields of :class:`planners.registry.TSympOCNetOptions`
            (``preset``, ``seed``, ``margin``, ``n_times``, ``progress``, ...).

    Raises:
        ValueError: On an unknown method, an unknown option or a bad option value.
    """

    def __init__(self, config: TSympOCNetConfig | None = None, *, method: str = "tsympocnet",
                 **options: Any):
        check_choice("method", method, sorted(METHODS))
        self.method = method
        self.options: TSympOCNetOptions = make_options(
            TSympOCNetOptions, {"config": config, **options}, planner=method)

    @property
    def config(self) -> TSympOCNetConfig | None:
        """The explicit hyper-parameters, or None for the preset or scenario default."""
        return self.options.config

    @property
    def seed(self) -> int:
        """The PRNG seed of every plan."""
        return self.options.seed

    @property
    def margin(self) -> float:
        """The safety margin added to the drones' radius."""
        return self.options.margin

    def plan(self, scenario: Scenario, warm_start: Any = None) -> tuple[Plan, Any]:
        """Plans `scenario`, optionally from the parameters of an earlier plan.

        Returns:
            (plan, warm_start for the next call): the trained network parameters.
        """
        o = self.options
        result = plan_scenario(scenario, method=self.method, config=o.config, preset=o.preset,
                               seed=o.seed, margin=o.margin, init_params=warm_start,
                               n_times=o.n_times, progress=o.progress,
                               checkpoint_dir=o.checkpoint_dir, resume=o.resume, fly=o.fly)
        return result.plan, result.params
