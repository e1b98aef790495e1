"""The ``auto`` pipeline: any scenario in, a verified plan out, or a loud failure.

:func:`plan_auto` is what ``tsymp plan`` runs by default (``--method auto``):

1. **Proof of infeasibility first.** Cheap checks
   (:func:`planners.selection.prove_infeasible`: a start or goal inside an obstacle, a
   start and its goal in different parts of the free space) run before any training;
   when one holds, :class:`InfeasibleScenarioError` names the drone and the obstacle.
2. **The pipeline from what the scenario contains**
   (:func:`planners.selection.choose_preset`: dimension, walls, obstacle types and the
   straight lines they block, drones, ...), never from its name.
3. **Every plan is verified** (:func:`planners.validation.verify.verify_plan`: clearances
   against the true radius on the full grid, refined where a crossing could hide between
   samples, boundary conditions, the controls re-integrated open loop) **and flown**
   (:func:`planners.verdict.fly_plan`: replayed in :class:`tsymp_env.env.DroneSwarmEnv` at
   its default step, no collision, every drone within the evaluation's goal tolerance at T).
4. **An escalation ladder** while that fails, stopping at the first plan that passes:
   the other initial guesses, a larger margin, more steps, and an IPOPT polish
   warm-started from the least infeasible plan so far (extra ``ipopt``; skipped without
   it). The total time is bounded by :attr:`AutoOptions.time_limit`; every attempt, its
   time and its result are in :attr:`AutoResult.attempts` and ``metrics["attempts"]``.
5. **Failure is loud.** :attr:`AutoResult.feasible`, ``metrics["feasible"]`` and the
   verdict's failures say what fails, where and by how much; ``tsymp plan`` exits with
   :data:`EXIT_INFEASIBLE` (and :data:`EXIT_UNSOLVABLE` for a proof before training).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

from planners.pipeline import PlanResult, plan_scenario
from planners.plan import Plan
from planners.selection import Infeasibility, choose_preset, prove_infeasible
from planners.tsympocnet.config import INITIAL_GUESSES, TSympOCNetConfig
from planners.tsympocnet.presets import preset as get_preset
from planners.validation.verify import VerificationReport
from planners.verdict import Verdict, judge_plan
from tsymp_env.checks import check_bool, check_float, check_int
from tsymp_env.scenario import Scenario

__all__ = ["DEFAULT_MARGIN", "EXIT_INFEASIBLE", "EXIT_UNSOLVABLE", "Attempt", "AutoOptions",
           "AutoPlanner", "AutoResult", "InfeasibleScenarioError", "plan_auto"]

#: Safety margin (m) added to the drones' radius by default: plans at zero clearance do
#: not survive the environment's discretisation.
DEFAULT_MARGIN = 0.002
#: Share of :attr:`AutoOptions.time_limit` after which no network attempt starts (the rest
#: is the IPOPT polish's).
NETWORK_SHARE = 0.75
#: Exit code of ``tsymp plan`` when no attempt gave a verified plan (the best is written).
EXIT_INFEASIBLE = 3
#: Exit code of ``tsymp plan`` when the scenario is proven infeasible before training.
EXIT_UNSOLVABLE = 4


class InfeasibleScenarioError(ValueError):
    """The scenario has no solution, proven before any training.

    Attributes:
        reasons: What makes it infeasible, one entry per drone concerned.
    """

    def __init__(self, reasons: list[Infeasibility]):
        self.reasons = list(reasons)
        super().__init__("the scenario has no feasible plan: "
                         + "; ".join(r.message for r in self.reasons))


@dataclass(frozen=True, kw_only=True)
class AutoOptions:
    """Options of :func:`plan_auto`.

    Args:
        seed: PRNG seed of every network attempt.
        margin: Safety margin >= 0 added to the drones' radius in the first attempts
            (verification is always against the true radius).
        time_limit: Seconds > 0 for all attempts together: no network attempt starts after
            :data:`NETWORK_SHARE` of it (with `ipopt`), none at all after it, and the IPOPT
            polish gets what is left.
        preset: Start from this named preset instead of the one chosen from the scenario.
        config: Start from this config instead (overrides `preset`).
        steps_scale: Multiply every network attempt's steps by this (quick runs), or None.
        n_times: Points of the plan's time grid (>= 3).
        fly: Also replay every plan in the environment (at its default step) as part of
            the verdict.
        ipopt: Allow the IPOPT polish as the last rung (needs the ``ipopt`` extra).
        ladder: Escalate when a plan fails; False returns the first attempt's verdict.
        progress: Show training progress bars.
    """

    seed: int = 0
    margin: float = DEFAULT_MARGIN
    time_limit: float = 1800.0
    preset: str | None = None
    config: TSympOCNetConfig | None = None
    steps_scale: float | None = None
    n_times: int = 1001
    fly: bool = True
    ipopt: bool = True
    ladder: bool = True
    progress: bool = False

    def __post_init__(self) -> None:
        check_int("seed", self.seed, minimum=0)
        check_float("margin", self.margin, minimum=0)
        check_float("time_limit", self.time_limit, minimum=0, exclusive=True)
        check_int("n_times", self.n_times, minimum=3)
        if self.steps_scale is not None:
            check_float("steps_scale", self.steps_scale, minimum=0, exclusive=True)
        if self.preset is not None:
            get_preset(self.preset)
        if self.config is not None and not isinstance(self.config, TSympOCNetConfig):
            raise TypeError(f"`config` must be a TSympOCNetConfig or None, got "
                            f"{type(self.config).__name__}")
        for name in ("fly", "ipopt", "ladder", "progress"):
            check_bool(name, getattr(self, name))


class Attempt(NamedTuple):
    """One rung of the ladder.

    Attributes:
        rung: What was tried ("chosen preset", "initial guess slots", "margin 6 mm", ...).
        method: "tsympocnet" or "ipopt".
        preset: The preset the config came from (None for IPOPT or a given config).
        initial_guess: The network's initial guess (None for IPOPT).
        margin: The radius inflation of the attempt.
        runtime_s: Wall time of the attempt, verification included.
        feasible: Whether its plan passed verification and the flight.
        cost: The plan's cost (None when the attempt produced no plan).
        verdict: The verification's message, or the error that stopped the attempt.
    """

    rung: str
    method: str
    preset: str | None
    initial_guess: str | None
    margin: float
    runtime_s: float
    feasible: bool
    cost: float | None
    verdict: str


class AutoResult(NamedTuple):
    """Outcome of :func:`plan_auto`.

    Attributes:
        plan: The first plan that passed, else the least infeasible one; its
            ``meta.metrics`` holds ``feasible``, ``attempts``, ``verification``, ``flight``.
        params: Network parameters of that plan (None for an IPOPT plan).
        history: Its training history.
        attempts: Every attempt in order.
        verdict: The verdict on `plan` (its verification and flight).
        reason: Why the first preset was chosen.
    """

    plan: Plan
    params: Any
    history: list[dict[str, Any]]
    attempts: tuple[Attempt, ...]
    verdict: Verdict
    reason: str

    @property
    def feasible(self) -> bool:
        """Whether `plan` passed verification (and the flight)."""
        return self.verdict.feasible

    @property
    def report(self) -> VerificationReport:
        """The verification of `plan`."""
        return self.verdict.report

    @property
    def flight(self) -> dict[str, Any] | None:
        """The flight check of `plan` (None with ``fly=False``)."""
        return self.verdict.flight


def _other_guesses(config: TSympOCNetConfig, scenario: Scenario) -> list[str]:
    """The initial guesses not yet tried, most promising first for the scenario.

    Grid routes need a room (the grid spans it) and stay 2-D: the TSympOCNet route guess's
    cell size (1 cm) in a 3-D room is millions of cells, which ran out of memory on the
    corpus's 3-D window.
    """
    order = (["routes"] if scenario.room is not None and scenario.dim == 2 else []) + [
        "slots", "roundabout"]
    return [g for g in order if g in INITIAL_GUESSES and g != config.initial_guess]


class _Rung(NamedTuple):
    name: str
    method: str
    preset: str | None
    config: TSympOCNetConfig | None
    margin: float


def _ladder(first: _Rung, scenario: Scenario, best: Callable[[], _Rung | None],
            options: AutoOptions) -> Iterator[_Rung]:
    """The rungs in order; later rungs start from the least infeasible attempt so far."""
    yield first
    if not options.ladder:
        return
    for guess in _other_guesses(first.config, scenario):
        cfg = first.config.replace(initial_guess=guess, warmup=False)
        yield first._replace(name=f"initial guess {guess}", config=cfg)
    base = best() or first
    wider = max(3.0 * base.margin, base.margin + 0.004)
    yield base._replace(name=f"margin {1e3 * wider:g} mm", margin=wider)
    base = best() or first
    # Twice the steps, every one of them run (an early stop would end where it did).
    yield base._replace(name="steps x2", config=base.config.scaled(2.0).replace(stop_rtol=None))
    if options.ipopt:
        base = best() or first
        yield base._replace(name="IPOPT polish from the best plan", method="ipopt",
                            config=None, preset=None)


def _run_rung(rung: _Rung, scenario: Scenario, options: AutoOptions, warm: Plan | None,
              time_left: float) -> PlanResult:
    """The rung's plan with its verdict (``PlanResult.verdict``)."""
    if rung.method == "ipopt":
        from planners.registry import make_planner

        planner = make_planner("ipopt", margin=rung.margin,
                               time_limit=max(1.0, time_left))
        plan, _ = planner.plan(scenario, warm)
        return PlanResult(plan=plan, params=None, history=[],
                          verdict=judge_plan(plan, scenario, fly=options.fly))
    return plan_scenario(scenario, config=rung.config, seed=options.seed, margin=rung.margin,
                         n_times=options.n_times, progress=options.progress, fly=options.fly)


def _finish(result: PlanResult, attempts: list[Attempt], reason: str) -> AutoResult:
    verdict = result.verdict
    metrics = {**verdict.plan.meta.metrics, "attempts": [a._asdict() for a in attempts]}
    plan = verdict.plan._replace(meta=verdict.plan.meta.replace(metrics=metrics))
    return AutoResult(plan=plan, params=result.params, history=result.history,
                      attempts=tuple(attempts), verdict=verdict, reason=reason)


def _least_infeasible(outcomes: list[tuple[_Rung, PlanResult]], *, networks_only: bool = False
                      ) -> tuple[_Rung, PlanResult] | None:
    """The attempt whose verdict scores best (the earliest among equals), or None."""
    pool = [o for o in outcomes if not (networks_only and o[0].method == "ipopt")]
    return max(pool, key=lambda o: o[1].verdict.score(), default=None)


def plan_auto(scenario: Scenario, options: AutoOptions | None = None,
              log: Callable[[str], None] | None = None) -> AutoResult:
    """Plans `scenario` with the chosen pipeline, verifies, escalates; see the module doc.

    Args:
        scenario: The scenario.
        options: The options (default :class:`AutoOptions`).
        log: Called with one line per attempt (e.g. ``print``), or None.

    Returns:
        The first verified plan, or the least infeasible one with ``feasible=False``.

    Raises:
        InfeasibleScenarioError: If the scenario is proven infeasible before training.
        TypeError: If `scenario` is not a Scenario.
        RuntimeError: If no attempt produced a plan at all (every one raised).
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"`scenario` must be a Scenario, got {type(scenario).__name__}")
    options = AutoOptions() if options is None else options
    if not isinstance(options, AutoOptions):
        raise TypeError(f"`options` must be an AutoOptions, got {type(options).__name__}")
    reasons = prove_infeasible(scenario, margin=0.0)
    if reasons:
        raise InfeasibleScenarioError(reasons)
    if options.config is not None:
        name, config, reason = None, options.config, "the given config"
    elif options.preset is not None:
        name, reason = options.preset, f"preset {options.preset} as asked"
        config = get_preset(name)
    else:
        name, reason = choose_preset(scenario)
        config = get_preset(name)
    if options.steps_scale is not None:
        config = config.scaled(options.steps_scale)
    start = time.perf_counter()
    attempts: list[Attempt] = []
    outcomes: list[tuple[_Rung, PlanResult]] = []

    def best() -> _Rung | None:
        found = _least_infeasible(outcomes, networks_only=True)
        return None if found is None else found[0]

    def record(rung: _Rung, runtime: float, feasible: bool, cost: float | None,
               verdict: str) -> None:
        guess = None if rung.config is None else rung.config.initial_guess
        attempts.append(Attempt(rung.name, rung.method, rung.preset, guess, rung.margin,
                                runtime, feasible, cost, verdict))
        if log:
            log(f"attempt {len(attempts)} ({rung.name}, margin {1e3 * rung.margin:g} mm): "
                f"{verdict} ({runtime:.1f} s)")

    first = _Rung("chosen preset" if options.config is None else "given config",
                  "tsympocnet", name, config, float(options.margin))
    for rung in _ladder(first, scenario, best, options):
        elapsed = time.perf_counter() - start
        # The network rungs leave a quarter of the budget to the IPOPT polish.
        budget = options.time_limit * (NETWORK_SHARE if options.ipopt and rung.method != "ipopt"
                                       else 1.0)
        if attempts and elapsed >= budget:
            record(rung, 0.0, False, None, f"skipped: time limit {budget:g} s reached")
            continue
        t0 = time.perf_counter()
        warm = None
        if rung.method == "ipopt" and outcomes:
            warm = _least_infeasible(outcomes)[1].plan
        try:
            result = _run_rung(rung, scenario, options, warm, options.time_limit - elapsed)
        except (ValueError, RuntimeError, ImportError) as err:
            record(rung, time.perf_counter() - t0, False, None, f"failed: {err}")
            continue
        outcomes.append((rung, result))
        cost = result.plan.meta.metric("cost")
        record(rung, time.perf_counter() - t0, result.verdict.feasible,
               None if cost is None or not math.isfinite(cost) else float(cost),
               result.verdict.message())
        if result.verdict.feasible:
            return _finish(result, attempts, reason)
    if not outcomes:
        raise RuntimeError("no attempt produced a plan: "
                           + "; ".join(f"{a.rung}: {a.verdict}" for a in attempts))
    return _finish(_least_infeasible(outcomes)[1], attempts, reason)


class AutoPlanner:
    """The ``auto`` entry of :data:`planners.registry.PLANNERS`: :func:`plan_auto` behind
    the planner protocol.

    Args:
        options: The :class:`AutoOptions`.
        log: Called with one line per attempt, or None.
    """

    def __init__(self, options: AutoOptions | None = None,
                 log: Callable[[str], None] | None = None):
        self.options = AutoOptions() if options is None else options
        self.log = log

    def plan(self, scenario: Scenario, warm_start: Any = None) -> tuple[Plan, Any]:
        """Plans `scenario`; the plan's metrics say whether it is feasible.

        Raises:
            InfeasibleScenarioError: If the scenario is proven infeasible before training.
        """
        result = plan_auto(scenario, self.options, log=self.log)
        return result.plan, result.params
