"""The TSympOCNet re-planner: a few warm-started Adam steps in one compiled program.

:class:`TSympOCNetReplanner` has the planner protocol ``plan(scenario, warm_start) ->
(plan, warm_start)`` of :class:`planners.policies.ReplanningPolicy`. The scenario is
the re-plan's ("from the current state to the goals in T_r = T - t"); the warm start
is the network parameters of the previous plan (the first plan's, from
``PlanResult.params`` or a ``plan.npz`` that carries them). Each call is one run of a
:class:`planners.policies.replan_program.ReplanProgram`, compiled once per drone count
and reused for every remaining horizon, goal and obstacle set (obstacles are padded to
a capacity that grows, with one recompilation, only when an event adds more than it
holds). No verification or flight runs per re-plan: the policy checks the planned
clearance itself. The plan's velocities and controls are the derivatives of its planned
positions (a cubic spline clamped to the boundary velocities), so what is tracked is the
path that was checked, whatever residual the small budget leaves.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import jax
import numpy as np

from planners.plan import Plan, PlanMeta
from planners.policies.reference import path_spline
from planners.policies.replan_program import ObstacleCapacity, ReplanProgram
from planners.tsympocnet import network
from planners.tsympocnet.config import TSympOCNetConfig
from tsymp_env.checks import check_float, check_int
from tsymp_env.scenario import Scenario

__all__ = ["TSympOCNetReplanner", "restrict_params"]


def restrict_params(params: network.TLSympNetParams, keep: Any, n_agents: int,
                    dim: int) -> network.TLSympNetParams:
    """The parameters of the same network on a subset of its drones.

    Drops the columns of K that act on the removed drones' positions and velocities
    (the global layout (positions, velocities), agent-major); the rows of K, b and the
    time MLPs are shared by all drones and stay. With per-drone blocks
    (``TSympOCNetConfig.drone_width``) the removed drones' blocks go, with their rows of
    b and their outputs of the time MLPs.

    Args:
        params: Parameters of a network of `n_agents` drones.
        keep: Indices of the drones kept, in order.
        n_agents: The drone count of `params`.
        dim: Spatial dimension.

    Raises:
        ValueError: If `params` does not act on 2 `n_agents` `dim` coordinates or `keep` is
            out of range.
    """
    keep = np.asarray(keep, dtype=int).reshape(-1)
    n = 2 * n_agents * dim
    blocked = network.is_blocked(params)
    if blocked and (params.K.shape[1] != n_agents or params.K.shape[3:] != (2, dim)):
        raise ValueError(f"`params` have blocks of shape {params.K.shape[1:]}, expected "
                         f"({n_agents}, w, 2, {dim}) for M = {n_agents}")
    if not blocked and params.K.shape[-1] != n:
        raise ValueError(f"`params` act on {params.K.shape[-1]} coordinates, expected 2 M dim "
                         f"= {n} for M = {n_agents}")
    if keep.size and (keep.min() < 0 or keep.max() >= n_agents):
        raise ValueError(f"`keep` must index drones 0..{n_agents - 1}, got {keep.tolist()}")
    if blocked:
        w = params.K.shape[2]
        rows = (keep[:, None] * w + np.arange(w)[None, :]).ravel()
        weights, biases = params.mlp
        mlp = params.mlp._replace(weights=weights[:-1] + (weights[-1][..., rows],),
                                  biases=biases[:-1] + (biases[-1][..., rows],))
        return params._replace(K=params.K[:, keep], b=params.b[:, keep], mlp=mlp)
    cols = np.concatenate([block * n_agents * dim + i * dim + np.arange(dim)
                           for block in (0, 1) for i in keep]).astype(int)
    return params._replace(K=params.K[..., cols])


class TSympOCNetReplanner:
    """Re-plans with a few Adam steps from the previous network parameters.

    Args:
        scenario: The scenario of the first plan (its horizon is the network's clock).
        config: The re-plans' config: the first plan's network (sizes, activation, dtype,
            time samples, penalty kind) with one stage of ``adam_steps`` steps (the
            budget) at ``learning_rate`` and the penalty ``eps0``, ``l0`` (the first
            plan's final ones); what :func:`planners.policies.make_replanner` builds.
        margin: Radius inflation of the constraints (the first plan's).
        seed: PRNG seed of the time samples.
        n_out: Points of each re-plan's uniform time grid.
        extra_obstacles: Room for obstacles beyond the scenario's own before the program
            has to be recompiled: (circles, segments, boxes). Every padded obstacle costs
            time in every step (a segment or box kind about as much as the pair
            penalty), so by default only circles (pop-up obstacles, disabled drones)
            have room; a segment or box that does not fit recompiles once.
        prepare_failures: :meth:`prepare` also compiles the programs of up to this many
            fewer drones (disabled drones leave the re-plans), so that no re-plan after
            a failure waits for a compilation.
        knot_stride: The flown path is the clamped cubic spline through every this many
            of the `n_out` planned positions (and the last).
        latency_budget: None: every re-plan runs ``config.adam_steps`` steps. Seconds:
            each re-plan runs as many steps as fit in that wall-clock time, at least
            `min_steps` and at most ``config.adam_steps``, from a timing of this machine
            (:meth:`calibrate`, run by :meth:`prepare` or else before the first re-plan):
            a larger swarm gets fewer, slower steps and keeps its latency. The count then
            depends on the machine's speed and load when calibrated.
        min_steps: The fewest steps of a re-plan under `latency_budget`.

    Raises:
        TypeError: If `config` is not a TSympOCNetConfig.
        ValueError: On a bad margin, seed or size.
    """

    def __init__(self, scenario: Scenario, config: TSympOCNetConfig, *, margin: float = 0.0,
                 seed: int = 0, n_out: int = 201,
                 extra_obstacles: tuple[int, int, int] = (2, 0, 0), prepare_failures: int = 1,
                 knot_stride: int = 4, latency_budget: float | None = None,
                 min_steps: int = 10):
        if not isinstance(config, TSympOCNetConfig):
            raise TypeError(f"`config` must be a TSympOCNetConfig, got {type(config).__name__}")
        self.scenario, self.config = scenario, config
        self.margin = check_float("margin", margin, minimum=0)
        self.seed = check_int("seed", seed, minimum=0)
        self.n_out = check_int("n_out", n_out, minimum=3)
        if len(tuple(extra_obstacles)) != 3:
            raise ValueError(f"`extra_obstacles` must be (circles, segments, boxes), got "
                             f"{extra_obstacles!r}")
        extra = [check_int("extra_obstacles", n, minimum=0) for n in extra_obstacles]
        self.prepare_failures = check_int("prepare_failures", prepare_failures, minimum=0)
        self.knot_stride = check_int("knot_stride", knot_stride, minimum=1)
        self.latency_budget = (None if latency_budget is None else
                               check_float("latency_budget", latency_budget, minimum=0,
                                           exclusive=True))
        self.min_steps = check_int("min_steps", min_steps, minimum=1)
        #: Steps per re-plan under the budget (None until :meth:`calibrate`), and the
        #: timing it came from: seconds per Adam step and seconds of the rest of a call.
        self.budget_steps: int | None = None
        self.step_seconds: float | None = None
        self.fixed_seconds: float | None = None
        g = scenario.geometry()
        self.capacity = ObstacleCapacity(g.circle_radii.shape[0] + extra[0],
                                         g.segment_half_widths.shape[0] + extra[1],
                                         g.box_lows.shape[0] + extra[2])
        self._programs: dict[tuple[int, ObstacleCapacity], ReplanProgram] = {}
        self.calls = 0

    @property
    def steps(self) -> int:
        """Adam steps per re-plan (under a latency budget, once calibrated: the budget's)."""
        return self.config.adam_steps if self.budget_steps is None else self.budget_steps

    def calibrate(self, scenario: Scenario, warm_start: Any = None) -> int:
        """Times re-plans of `scenario` and sets :attr:`budget_steps` from `latency_budget`.

        Calls of all ``config.adam_steps`` steps and of a quarter of them (after a first,
        compiling call where the program is new), three of each, alternating, give the
        seconds per step and the rest of a call from their medians (one pair alone let a
        moment of load change the count by 2 x between runs); the budget's steps are what
        fits in `latency_budget`, clipped to [`min_steps`, ``config.adam_steps``]. The
        results are dropped and the call counter kept.

        Raises:
            ValueError: If the replanner has no `latency_budget`.
        """
        if self.latency_budget is None:
            raise ValueError("calibrate needs a `latency_budget` (seconds), got None")
        calls, most = self.calls, self.config.adam_steps
        few = max(1, most // 4)
        if (scenario.n_agents, self.capacity) not in self._programs:
            self._run(scenario, warm_start, most)  # compiles, untimed
        timings: dict[int, list[float]] = {most: [], few: []}
        for _ in range(3):
            for n in (most, few):
                start = time.perf_counter()
                self._run(scenario, warm_start, n)
                timings[n].append(time.perf_counter() - start)
        seconds = {n: float(np.median(t)) for n, t in timings.items()}
        per_step = (max(seconds[most] - seconds[few], 0.0) / (most - few) if most > few
                    else seconds[most] / most)
        per_step = max(per_step, 1e-9)
        fixed = max(seconds[most] - per_step * most, 0.0)
        fits = int(np.floor((self.latency_budget - fixed) / per_step + 1e-9))
        self.step_seconds, self.fixed_seconds = per_step, fixed
        self.budget_steps = int(np.clip(fits, min(self.min_steps, most), most))
        self.calls = calls
        return self.budget_steps

    def prepare(self, scenario: Scenario, warm_start: Any = None) -> None:
        """Compiles the re-plan programs ahead (all drones, and up to `prepare_failures` fewer).

        Runs one re-plan of `scenario` (and of its first M - j drones) from `warm_start`;
        the results are dropped and the call counter is left as it was.
        """
        calls, m = self.calls, scenario.n_agents
        for j in range(min(self.prepare_failures, m - 1) + 1):
            keep = np.arange(m - j)
            sub = scenario if j == 0 else scenario.replace(
                starts=scenario.starts[keep], goals=scenario.goals[keep],
                start_velocities=scenario.start_velocities[keep],
                goal_velocities=scenario.goal_velocities[keep])
            warm = warm_start if j == 0 else self.restrict_warm_start(warm_start, keep, m)
            self._run(sub, warm, self.config.adam_steps)
        self.calls = calls
        if self.latency_budget is not None:
            self.calibrate(scenario, warm_start)

    def _precision(self) -> contextlib.AbstractContextManager[Any]:
        return (jax.enable_x64(True) if self.config.dtype == "float64"
                else contextlib.nullcontext())

    def program(self, n_agents: int) -> ReplanProgram:
        """The compiled program of `n_agents` drones at the current obstacle capacity."""
        key = (n_agents, self.capacity)
        if key not in self._programs:
            s = self.scenario
            if not 1 <= n_agents <= s.n_agents:
                raise ValueError(f"a re-plan has 1 to {s.n_agents} drones (the first plan's), "
                                 f"got {n_agents}")
            # Only the drone count matters to the program: any subset of the drones will do.
            family = s.replace(starts=s.starts[:n_agents], goals=s.goals[:n_agents],
                               start_velocities=s.start_velocities[:n_agents],
                               goal_velocities=s.goal_velocities[:n_agents])
            self._programs[key] = ReplanProgram(
                family, self.config, steps=self.config.adam_steps,
                learning_rate=self.config.learning_rate, margin=self.margin, n_out=self.n_out,
                full_horizon=s.horizon)
        return self._programs[key]

    @property
    def n_traces(self) -> int:
        """How many times any of the re-plan programs was traced (compiled)."""
        return sum(p.n_traces for p in self._programs.values())

    def _grow(self, scenario: Scenario) -> None:
        g = scenario.geometry()
        have = (g.circle_radii.shape[0], g.segment_half_widths.shape[0], g.box_lows.shape[0])
        if any(h > c for h, c in zip(have, self.capacity)):
            self.capacity = ObstacleCapacity(*(max(h, c) for h, c in zip(have, self.capacity)))

    def initial_params(self, n_agents: int) -> network.TLSympNetParams:
        """An untrained network of `n_agents` drones (near the identity)."""
        n = 2 * n_agents * self.scenario.dim
        c = self.config
        with self._precision():
            return network.init_tl_sympnet(jax.random.PRNGKey(self.seed), n,
                                           n_modules=c.n_modules, width=c.network_width(n),
                                           hidden=c.mlp_hidden(n),
                                           hidden_layers=c.hidden_layers, dtype=c.dtype,
                                           drone_width=c.drone_width,
                                           layout=(n_agents, self.scenario.dim))

    def restrict_warm_start(self, warm_start: Any, keep: Any, n_agents: int) -> Any:
        """The warm start of the same network on the drones `keep` of `n_agents`."""
        if warm_start is None:
            return None
        return restrict_params(warm_start, keep, n_agents, self.scenario.dim)

    def plan(self, scenario: Scenario, warm_start: Any = None) -> tuple[Plan, Any]:
        """One re-plan of `scenario` (horizon T_r <= T) from `warm_start` parameters.

        Returns:
            (plan on `n_out` uniform times of [0, T_r], the new parameters).

        Raises:
            ValueError: If the horizon exceeds the network's clock, or `warm_start`
                does not fit the scenario's drone count.
        """
        if self.latency_budget is not None and self.budget_steps is None:
            self.calibrate(scenario, warm_start)
        return self._run(scenario, warm_start, self.steps)

    def _run(self, scenario: Scenario, warm_start: Any, steps: int) -> tuple[Plan, Any]:
        """:meth:`plan` with `steps` Adam steps."""
        if scenario.horizon > self.scenario.horizon + 1e-9:
            raise ValueError(f"the re-plan's horizon {scenario.horizon} exceeds the first "
                             f"plan's T = {self.scenario.horizon}")
        start = time.perf_counter()
        m, d = scenario.n_agents, scenario.dim
        self._grow(scenario)
        with self._precision():
            params = self.initial_params(m) if warm_start is None else warm_start
            if network.state_size(params) != 2 * m * d:
                raise ValueError(f"`warm_start` acts on {network.state_size(params)} "
                                 f"coordinates, the "
                                 f"scenario has {m} drones (2 M dim = {2 * m * d}); restrict it "
                                 "with restrict_warm_start")
            program = self.program(m)
            key = jax.random.fold_in(jax.random.PRNGKey(self.seed), self.calls)
            self.calls += 1
            out = program.run(params, program.inputs(scenario, self.capacity, self.config.eps0,
                                                     self.config.l0, key, steps))
            x, p = np.asarray(out.x, np.float64), np.asarray(out.p, np.float64)
            loss = float(out.loss)
        k = self.n_out
        times = np.linspace(0.0, scenario.horizon, k)
        positions = x[:, : m * d].reshape(k, m, d)
        costates = np.concatenate([p[:, : m * d].reshape(k, m, d),
                                   p[:, m * d:].reshape(k, m, d)], axis=-1)
        finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(p)))
        if finite:
            # The checked path is what flies (see `path_spline`): a few Adam steps leave a
            # residual between the network's positions, its velocities and u = B^T p.
            positions, velocities, controls = path_spline(
                times, positions, scenario.start_velocities, scenario.goal_velocities,
                scenario.drag, self.knot_stride)
        else:
            velocities, controls = x[:, m * d:].reshape(k, m, d), p[:, m * d:].reshape(k, m, d)
        meta = PlanMeta(scenario=scenario.to_dict(), planner="tsympocnet",
                        config=self.config.to_dict(), margin=self.margin,
                        eps=self.config.eps0, l=self.config.l0, seed=self.seed,
                        metrics={"hamiltonian_residual": loss, "steps": steps,
                                 "converged": finite and np.isfinite(loss),
                                 "runtime_s": time.perf_counter() - start})
        if not finite:
            positions, velocities, controls, costates = (np.nan_to_num(a) for a in
                                                         (positions, velocities, controls,
                                                          costates))
        return Plan(times, positions, velocities, controls, costates, meta), out.params

