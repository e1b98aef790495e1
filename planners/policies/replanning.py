"""Re-planning: re-solve from the current state over the remaining horizon, track in between."""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import jax
import numpy as np

from planners.plan import Plan
from planners.policies.base import Planner, _PolicyBase, _Tracker, make_tracker
from planners.policies.observation import env_spec
from planners.policies.reference import check_plan_matches
from planners.policies.replan_program import ObstacleCapacity, bucket_capacity, pad_geometry
from tsymp_env.checks import check_bool, check_float, check_int
from tsymp_env.dynamics import rk4_step
from tsymp_env.geometry import clearances_numpy
from tsymp_env.metrics import clearance_minima
from tsymp_env.scenario import Scenario

__all__ = ["ReplanningPolicy", "restrict_warm_start"]


class _Pending(NamedTuple):
    """A re-plan computed from the state at `step`, flown from `switch_step` on."""

    step: int
    switch_step: int
    tracker: _Tracker
    warm_start: Any
    live: np.ndarray


def _world_of(env: Any) -> Any:
    """The ``world()`` method of `env` or of the environment it wraps (None if it has none)."""
    for _ in range(8):
        if callable(getattr(env, "world", None)):
            return env.world
        inner = next((getattr(env, a) for a in ("par_env", "env", "unwrapped")
                      if getattr(env, a, None) not in (None, env)), None)
        if inner is None:
            return None
        env = inner
    return None


def restrict_warm_start(planner: Any, warm_start: Any, keep: np.ndarray, n_agents: int,
                        dim: int) -> Any:
    """The warm start of `n_agents` drones cut to the drones `keep` (indices, in order).

    The planner's own ``restrict_warm_start`` if it has one (network parameters); a
    :class:`Plan` or a warm start with ``states`` (K, 2 M dim) and ``controls``
    (K', M dim) (the IPOPT baseline's) by selecting the drones' columns; None otherwise
    (the planner then starts from its own guess).
    """
    if warm_start is None:
        return None
    own = getattr(planner, "restrict_warm_start", None)
    if callable(own):
        return own(warm_start, keep, n_agents)
    if isinstance(warm_start, Plan):
        return warm_start._replace(positions=warm_start.positions[:, keep],
                                   velocities=warm_start.velocities[:, keep],
                                   controls=warm_start.controls[:, keep],
                                   costates=warm_start.costates[:, keep])
    states, controls = getattr(warm_start, "states", None), getattr(warm_start, "controls", None)
    if states is not None and controls is not None and hasattr(warm_start, "_replace"):
        cols = (np.arange(n_agents * dim).reshape(n_agents, dim)[keep]).ravel()
        return warm_start._replace(states=np.asarray(states)[:, np.concatenate(
            [cols, cols + n_agents * dim])], controls=np.asarray(controls)[:, cols])
    return None


#: Default `refine_below` of :class:`ReplanningPolicy`: half the re-plan margin, metres.
REFINE_BELOW = 0.005


class ReplanningPolicy(_PolicyBase):
    """Re-solves from the current state over the remaining horizon; tracks in between.

    Every `every` steps, as soon as the largest position error from the current plan
    exceeds `error_threshold`, and, bound to an environment with events
    (``env.world()``), as soon as an event changes the world (``world.version``), the
    policy builds the scenario "from the current state to the current goals in the
    remaining time T - t" (bound to such an environment: ``world.from_now()``, the
    live drones with the obstacles present now and the disabled drones as obstacles),
    calls ``planner.plan(scenario, warm_start)`` with the warm start the previous call
    returned, and tracks the new plan with a fresh LQR (`PlanTrackingPolicy`'s gains).
    Disabled drones get zero controls.

    The world does not wait for a re-plan. With ``latency="measured"`` the wall-clock
    time L of the re-plan started at step k (planner, checks and tracker) is measured
    and the drones keep flying the previous plan until step k + ceil(L / dt), when the
    new plan takes over; a float fixes L instead (0.0: the new plan flies at once), so
    a run is reproducible. With `predict` (the default) the re-plan does not start from
    the state at step k but from the state predicted at the step k + D where it is
    expected to take over: the previous plan's tracker flown D steps ahead through the
    environment's own integrator (no noise or wind), D = ceil(L_e / dt) for the
    expected latency L_e (the fixed latency, or 1.25 times the largest of the last five
    measured ones; at :meth:`bind` one re-plan is timed when the planner has
    ``prepare``); where the predicted state overlaps an obstacle or a drone, D is
    halved until it does not (down to 0). The new plan then flies from step
    k + max(D, ceil(L / dt)). One
    re-plan is computed at a time: a re-plan due while another is pending starts once
    it has switched, except on an event, which drops the pending re-plan (it was made
    for the world before the event) and starts a new one at once.

    With a `detour` (:class:`planners.policies.RouteDetour`), a re-plan whose planned
    clearance is below `min_plan_clearance` (0 when None) is set beside a detour: the
    current plan's remaining path with the drones it now sends into an obstacle or a
    wall rerouted on a grid. The clearer of the two goes on to the checks below (counted
    in ``detours`` when it is the detour); the warm start stays the previous one, since
    the planner's parameters are those of the route it could not leave.

    A re-plan that cannot be made (the state overlaps, the planner raises), that the
    planner reports as not converged (``plan.meta.metric("converged")`` False, as IPOPT
    does when a perturbed start violates the inflated constraints), or whose planned path
    comes closer than `min_plan_clearance` to a collision (true radius) and no less
    close than what is left of the current plan, is counted in :attr:`stats` and the
    current plan is kept.

    :attr:`stats` (per episode): ``replans``, ``replan_failures``, ``replan_rejected``,
    ``detours``, ``replan_thin`` (re-plans flown with a planned clearance below
    `refine_below`),
    ``replan_superseded`` (pending re-plans dropped by an event), ``replan_shortened``
    (predictions cut back because the predicted state overlapped),
    ``replan_seconds``, ``failures`` (messages), ``event_replans``, and per re-plan
    started, ``replan_latencies`` (seconds, as measured), ``replan_budgets`` (the
    simulated time it had: `every` dt), ``replan_steps`` (the step it started from),
    ``replan_delays`` (steps flown on the previous plan), ``replan_lookaheads`` (D) and
    ``replan_clearances`` (the least planned clearance against the true radius and the
    world of the re-plan).
    :attr:`latency_log` keeps every re-plan's ``latency`` (the one flown), ``seconds``
    (its wall-clock time, equal to the latency when measured), ``budget`` and ``event``
    since :meth:`bind`, across episodes.

    Args:
        planner: Any object with ``plan(scenario, warm_start) -> (Plan, warm_start)``;
            a ``prepare(scenario, warm_start)`` method, if it has one, runs at
            :meth:`bind` (compiling ahead, so no re-plan's latency includes it).
        plan: The first plan (e.g. loaded from ``plan.npz``); planned on the first
            call when None.
        env: The environment (checked against the plan; dt and substeps are used).
        scenario: The scenario to plan for when there is neither `plan` nor `env`.
        warm_start: Warm start for the first re-plan (e.g. the first plan's parameters).
        every: Re-plan every this many steps (>= 1).
        followups: Re-plans started right after an event's re-plan takes over, each from
            the one before (0, the default: the next re-plan waits for the schedule). A
            warm-started re-plan with a small budget leaves the path near its start; the
            follow-ups move it further before the drones reach what the event changed.
        refine_below: When a re-plan flies whose least planned clearance (true radius)
            is below this, in metres (counted in ``replan_thin``), the next re-plan starts
            as soon as it takes over, from it, and so on until one reaches it; None: off.
            The default, 5 mm, is half the TSympOCNet re-planner's margin
            (:data:`~planners.policies.replanners.REPLAN_MARGIN`): a re-plan that ends
            further below its margin has not converged, as when a small budget moves the
            paths only part of the way round a pop-up obstacle, and the next scheduled
            re-plan can come too late. A detour is not refined: the re-plan after it
            would start from the parameters of the route it left.
        error_threshold: Also re-plan when the position error exceeds this (None: off).
        min_remaining_steps: No re-plan with fewer steps left than this.
        min_plan_clearance: Reject a re-plan whose least planned clearance (against the
            true radius) is below this and below the current plan's; None accepts every
            re-plan.
        latency: "measured" or a fixed latency in seconds >= 0 (see above).
        predict: Plan from the state predicted at the step the re-plan takes over
            (see above); False plans from the state at the step it starts.
        detour: A fallback with ``plan(scenario, times, positions, velocities) -> Plan |
            None`` (the current plan's remaining path; and
            optionally ``prepare(scenario)``, run at :meth:`bind`), e.g.
            :class:`planners.policies.RouteDetour`; None (default): none.
        dt: As for `PlanTrackingPolicy` when no `env` is given.
        n_substeps: As for `PlanTrackingPolicy` when no `env` is given.
        sampling: How the plan is sampled on the step grid (`PlanTrackingPolicy`'s).
        **tracking: LQR weights of `PlanTrackingPolicy` (q_position, q_velocity, r,
            terminal_scale).
    """

    def __init__(self, planner: Planner, *, plan: Plan | None = None, env: Any = None,
                 scenario: Scenario | None = None, warm_start: Any = None, every: int = 20,
                 followups: int = 0, refine_below: float | None = REFINE_BELOW,
                 error_threshold: float | None = None, min_remaining_steps: int = 10,
                 min_plan_clearance: float | None = 0.0, latency: str | float = "measured",
                 predict: bool = True, detour: Any = None, dt: float | None = None,
                 n_substeps: int = 1,
                 sampling: str = "midpoint",
                 **tracking: float):
        if not callable(getattr(planner, "plan", None)):
            raise TypeError(f"`planner` must have a `plan(scenario, warm_start)` method, got "
                            f"{type(planner).__name__}")
        every = check_int("every", every, minimum=1)
        self.followups = check_int("followups", followups, minimum=0)
        self.refine_below = (None if refine_below is None
                             else check_float("refine_below", refine_below))
        if error_threshold is not None and not error_threshold > 0:
            raise ValueError(f"`error_threshold` must be > 0 or None, got {error_threshold!r}")
        min_remaining_steps = check_int("min_remaining_steps", min_remaining_steps, minimum=1)
        if latency != "measured" and (isinstance(latency, bool | str)
                                      or not isinstance(latency, int | float)
                                      or not math.isfinite(latency) or latency < 0):
            raise ValueError(f"`latency` must be 'measured' or a finite number of seconds >= 0, "
                             f"got {latency!r}")
        base = plan.scenario if plan is not None else scenario
        if base is None:
            if env is None:
                raise ValueError("give a `plan`, a `scenario` or an `env` to plan for")
            base = env_spec(env).scenario
        defaults = {"q_position": 100.0, "q_velocity": 10.0, "r": 1.0, "terminal_scale": 10.0}
        unknown = sorted(set(tracking) - set(defaults))
        if unknown:
            raise ValueError(f"unknown tracking option(s) {unknown}; allowed are {list(defaults)}")
        self.planner, self.every, self.error_threshold = planner, every, error_threshold
        self.min_remaining_steps, self.sampling = min_remaining_steps, sampling
        self.min_plan_clearance = min_plan_clearance
        self.latency = latency if latency == "measured" else float(latency)
        self.predict = check_bool("predict", predict)
        if detour is not None and not callable(getattr(detour, "plan", None)):
            raise TypeError(f"`detour` must have a `plan(scenario, times, positions, "
                            f"velocities)` method, got {type(detour).__name__}")
        self.detour = detour
        self.weights = {**defaults, **{k: float(v) for k, v in tracking.items()}}
        self.initial_plan, self.initial_warm_start = plan, warm_start
        self._configure(base, env, dt, n_substeps, 0.0 if plan is None else plan.margin)
        self._first: _Tracker | None = None
        self._world = None if env is None else _world_of(env)
        self.latency_log: list[dict[str, float]] = []
        self._timed: float | None = None  # one timed re-plan at bind (the first L_e)
        self.reset()

    def bind(self, env: Any) -> ReplanningPolicy:
        spec = env_spec(env)
        if self.initial_plan is not None:
            check_plan_matches(self.initial_plan.scenario, spec.scenario,
                               margin=self.initial_plan.margin)
        else:
            check_plan_matches(self.scenario, spec.scenario)
        if (not np.isclose(spec.dt, self.dt) or spec.n_steps != self.n_steps
                or spec.n_substeps != self.n_substeps):
            self._first = None
        self.scenario, self.dt, self.n_steps = spec.scenario, spec.dt, spec.n_steps
        self.n_substeps = spec.n_substeps
        self._world = _world_of(env)
        prepare = getattr(self.planner, "prepare", None)
        self.latency_log, self._timed = [], None
        if callable(prepare):
            prepare(self.scenario, self.initial_warm_start)
            start = time.perf_counter()
            plan, _ = self.planner.plan(self.scenario, self.initial_warm_start)
            self._timed = time.perf_counter() - start  # the first expected latency
            self._warm_up(plan)
        if callable(getattr(self.detour, "prepare", None)):
            self.detour.prepare(self.scenario)
        self.reset()
        return self

    def reset(self) -> None:
        """Back to the first plan and warm start (call at an episode's start)."""
        m = self.scenario.n_agents
        self.tracker = self._first
        self.warm_start = self.initial_warm_start
        self.warm_agents = np.arange(m)  # the drones the warm start is for
        self.live = np.ones(m, bool)  # the drones the current plan flies
        self.pending: _Pending | None = None
        self.version = 0
        self._followups_left = 0  # follow-up re-plans still to start after an event's
        self.last_plan_step: int | None = None if self._first is None else 0
        self.stats: dict[str, Any] = {"replans": 0, "replan_failures": 0, "replan_rejected": 0,
                                      "detours": 0, "replan_thin": 0,
                                      "replan_superseded": 0, "replan_shortened": 0,
                                      "replan_seconds": 0.0, "failures": [],
                                      "event_replans": 0, "replan_latencies": [],
                                      "replan_budgets": [], "replan_steps": [],
                                      "replan_delays": [], "replan_lookaheads": [],
                                      "replan_clearances": []}

    def _track(self, plan: Plan, k0: int) -> _Tracker:
        return make_tracker(plan, self.scenario, self.dt, k0, self.n_steps, self.n_substeps,
                            self.sampling, self.weights)

    def _expected_latency(self) -> float:
        """L_e: the fixed latency, or 1.25 x the largest of the last five measured."""
        if self.latency != "measured":
            return self.latency
        recent = [e["latency"] for e in self.latency_log[-5:]]
        if not recent and self._timed is not None:
            recent = [self._timed]
        return 1.25 * max(recent) if recent else 0.0

    def _lookahead(self, k: int) -> int:
        """D: the steps the current plan is expected to fly before a re-plan from k."""
        if not self.predict:
            return 0
        d = int(math.ceil(self._expected_latency() / self.dt - 1e-9))
        return max(0, min(d, self.n_steps - k - self.min_remaining_steps))

    def _predict(self, positions: np.ndarray, velocities: np.ndarray, k: int, steps: int,
                 live: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The states of the current tracker flying `steps` steps from step k (no noise):
        positions and velocities, each of shape (steps + 1, M, dim)."""
        w, v = np.nan_to_num(positions), np.nan_to_num(velocities)
        ws, vs = [w], [v]
        for j in range(steps):
            u = self.tracker.control(w, v, k + j)
            u[~live] = 0.0
            w, v = (np.asarray(a, np.float64) for a in _step(w, v, u, self.dt,
                                                             self.scenario.drag,
                                                             self.n_substeps))
            ws.append(w)
            vs.append(v)
        return np.stack(ws), np.stack(vs)

    def _subproblem(self, world: Any, positions: np.ndarray, velocities: np.ndarray,
                    k: int) -> tuple[Scenario, np.ndarray]:
        """The re-plan's scenario from step k and the drones it plans for (a bool mask)."""
        s = self.scenario
        if world is not None:
            world = world._replace(time=k * self.dt, step=k, positions=positions,
                                   velocities=velocities)
            return world.from_now(name=f"{s.name}_from_step_{k}"), np.asarray(world.live, bool)
        sub = s.replace(name=f"{s.name}_from_step_{k}", starts=positions,
                        start_velocities=velocities, horizon=s.horizon - k * self.dt)
        return sub, np.ones(s.n_agents, bool)

    def _full_plan(self, plan: Plan, live: np.ndarray, positions: np.ndarray, t: float) -> Plan:
        """The plan of the live drones as a plan of every drone (the others hold still)."""
        times = np.asarray(plan.times, np.float64) + t
        if live.all():
            return plan._replace(times=times)
        k, (m, d) = len(times), positions.shape
        full = {name: np.zeros((k, m, d * (2 if name == "costates" else 1)))
                for name in ("positions", "velocities", "controls", "costates")}
        full["positions"][:] = np.nan_to_num(positions)
        for name, arrays in full.items():
            arrays[:, live] = np.asarray(getattr(plan, name))
        return plan._replace(times=times, **full)

    def _least_clearance(self, sub: Scenario, positions: np.ndarray) -> float:
        """The least clearance of `positions` in the world of `sub` (true radius).

        The obstacles are padded (far away) to a few sizes, so that a pop-up obstacle or
        a failed drone compiles no new check in the middle of an episode; the time samples
        are padded (the last one repeated, which leaves the minimum unchanged) to one
        length, so that a re-plan over any remaining horizon compiles none either (each new
        length compiled the check anew: 0.6 s inside a re-plan's latency).
        """
        samples = 1 << (max(len(positions), self.n_steps + 1) - 1).bit_length()
        positions = np.pad(positions, ((0, samples - len(positions)), (0, 0), (0, 0)),
                           mode="edge")
        g = sub.geometry()
        least = clearance_minima(sub, positions, pad_geometry(g, bucket_capacity(g), sub.dim))
        return math.inf if least["min_clearance"] is None else float(least["min_clearance"])

    def _warm_up(self, plan: Plan) -> None:
        """Compiles what a re-plan needs before the first episode, not during it.

        From a re-plan `plan` of the whole scenario: the clearance checks of its paths for
        M and M - 1 drones, the validation of a re-plan's scenario with up to two more
        circles (pop-up obstacles, a failed drone), the LQR gains of a new plan and the
        integrator of the prediction.
        """
        s = self.scenario
        g = s.geometry()
        self._track(plan, 0)
        for m in {s.n_agents, max(1, s.n_agents - 1)}:
            self._least_clearance(s, np.asarray(plan.positions)[:, :m])
            for extra in range(3):
                capacity = ObstacleCapacity(g.circle_radii.shape[0] + extra,
                                            g.segment_half_widths.shape[0], g.box_lows.shape[0])
                clearances_numpy(s.starts[:m], pad_geometry(g, capacity, s.dim), s.radius)
        _step(s.starts, s.start_velocities, np.zeros_like(s.starts), self.dt, s.drag,
              self.n_substeps)

    def _replan(self, world: Any, positions: np.ndarray, velocities: np.ndarray, k: int,
                event: bool, lookahead: bool = True) -> None:
        start = time.perf_counter()
        ahead = self._lookahead(k) if lookahead else 0
        try:
            if ahead:
                live_now = (np.ones(self.scenario.n_agents, bool) if world is None
                            else ~np.asarray(world.disabled, bool))
                path = self._predict(positions, velocities, k, ahead, live_now & self.live)
                while ahead:
                    w, v = path[0][ahead], path[1][ahead]
                    try:
                        sub, live = self._subproblem(world, w, v, k + ahead)
                        break
                    except ValueError:  # the predicted state overlaps: look less far ahead
                        self.stats["replan_shortened"] += 1
                        ahead //= 2
            if not ahead:
                w = positions
                sub, live = self._subproblem(world, positions, velocities, k)
        except ValueError as err:  # no time left, or the state overlaps: keep the current plan
            self._failed(k, err)
            return
        k_plan = k + ahead  # the step the new plan starts from
        agents = np.flatnonzero(live)
        warm = self.warm_start
        if not np.array_equal(agents, self.warm_agents):
            keep = np.searchsorted(self.warm_agents, agents)
            warm = restrict_warm_start(self.planner, warm, keep, len(self.warm_agents),
                                       self.scenario.dim)
        warm_before = warm
        try:
            plan, warm = self.planner.plan(sub, warm)
            converged = plan.meta.metric("converged") is not False
            least = (self._least_clearance(sub, np.asarray(plan.positions)) if converged
                     else -math.inf)
            j = int(np.clip(k_plan - self.tracker.k0, 0, self.tracker.reference.n_steps))
            floor = 0.0 if self.min_plan_clearance is None else self.min_plan_clearance
            detoured = False
            if self.detour is not None and least < floor:
                ref = self.tracker.reference
                try:
                    alt = self.detour.plan(sub, ref.times[j:] - ref.times[j],
                                           ref.positions[j:, live], ref.velocities[j:, live])
                except ValueError as err:  # no route: the re-plan is judged on its own
                    alt = None
                    self.stats["failures"].append(f"step {k}: detour: {err}")
                alt_least = (-math.inf if alt is None
                             else self._least_clearance(sub, np.asarray(alt.positions)))
                if alt_least > least:
                    plan, least, warm, converged = alt, alt_least, warm_before, True
                    detoured = True
                    self.stats["detours"] += 1
            if not converged:
                self.stats["replan_rejected"] += 1
                raise ValueError(f"re-plan rejected: the planner did not converge (status "
                                 f"{plan.meta.metric('status')!r})")
            if self.min_plan_clearance is not None:
                if least < self.min_plan_clearance:
                    now = self._least_clearance(sub, self.tracker.reference.positions[j:, live])
                    if least <= now:
                        self.stats["replan_rejected"] += 1
                        raise ValueError(f"re-plan rejected: its least clearance {least:.4g} is "
                                         f"below min_plan_clearance = {self.min_plan_clearance}")
            tracker = self._track(self._full_plan(plan, live, w, k_plan * self.dt), k_plan)
        except (ValueError, RuntimeError, FloatingPointError) as err:
            self._failed(k, err)
            return
        finally:
            seconds = time.perf_counter() - start
            self.stats["replan_seconds"] += seconds
        latency = seconds if self.latency == "measured" else self.latency
        delay = max(ahead, int(math.ceil(latency / self.dt - 1e-9)))
        budget = self.every * self.dt
        for name, value in (("replan_latencies", latency), ("replan_budgets", budget),
                            ("replan_steps", k), ("replan_delays", delay),
                            ("replan_lookaheads", ahead), ("replan_clearances", least)):
            self.stats[name].append(value)
        self.latency_log.append({"latency": latency, "seconds": seconds, "budget": budget,
                                 "event": event})
        self.stats["replans"] += 1
        self.stats["event_replans"] += int(event)
        self.last_plan_step, self.warm_agents = k, agents
        self.pending = _Pending(k, k + delay, tracker, warm, live)
        if self.refine_below is not None and least < self.refine_below and not detoured:
            self.stats["replan_thin"] += 1
            self._followups_left = max(self._followups_left, 1)

    def _switch(self, k: int) -> None:
        """Flies the pending plan once its latency has passed."""
        if self.pending is not None and k >= self.pending.switch_step:
            p, self.pending = self.pending, None
            self.tracker, self.warm_start, self.live = p.tracker, p.warm_start, p.live

    def _failed(self, k: int, err: Exception) -> None:
        self.stats["replan_failures"] += 1
        self.stats["failures"].append(f"step {k}: {type(err).__name__}: {err}")
        if self.last_plan_step is not None:
            self.last_plan_step = k  # try again `every` steps later, not at every step

    def _first_plan(self, positions: np.ndarray, velocities: np.ndarray, k: int) -> None:
        if self.initial_plan is not None:
            self._first = self._track(self.initial_plan, 0)
            self.tracker, self.last_plan_step = self._first, 0
            return
        world = self._world() if self._world is not None else None
        self.tracker = self._track(_hold(self.scenario, positions), k)
        self._replan(world, positions, velocities, k, event=False, lookahead=False)
        if self.pending is None:
            raise RuntimeError(f"the first plan failed: {self.stats['failures'][-1]}")
        self.pending = self.pending._replace(switch_step=k)  # nothing flies before it
        self._switch(k)

    def act(self, positions: np.ndarray, velocities: np.ndarray, t: float) -> np.ndarray:
        k = self._step_index(t)
        if k == 0 and self.last_plan_step not in (None, 0):
            self.reset()  # a new episode
        if self.tracker is None:
            self._first_plan(positions, velocities, k)
        self._switch(k)
        world = self._world() if self._world is not None else None
        event = world is not None and world.version != self.version
        if event and self.pending is not None:  # made for the world before the event
            self.pending = None
            self.stats["replan_superseded"] += 1
        due = (event or k - self.last_plan_step >= self.every
               or (self.pending is None and self._followups_left > 0))
        if (not due and self.error_threshold is not None
                and k > self.last_plan_step):
            due = self.tracker.position_error(positions, k) > self.error_threshold
        if (due and self.pending is None and self.n_steps - k >= self.min_remaining_steps
                and (event or k > self.last_plan_step)):
            if world is not None:
                self.version = world.version
                w, v = np.asarray(world.positions), np.asarray(world.velocities)
            else:  # an agent missing from the observations is assumed on its plan
                j = int(np.clip(k - self.tracker.k0, 0, self.tracker.reference.n_steps))
                w = np.where(np.isnan(positions), self.tracker.reference.positions[j], positions)
                v = np.where(np.isnan(velocities), self.tracker.reference.velocities[j],
                             velocities)
            if event:
                self._followups_left = self.followups
            elif self._followups_left:
                self._followups_left -= 1
            self._replan(world, w, v, k, event)
            self._switch(k)
        u = self.tracker.control(positions, velocities, k)
        u[~self.live] = 0.0
        return u


_step = jax.jit(rk4_step, static_argnames=("n_substeps",))  # the environment's integrator


def _hold(scenario: Scenario, positions: np.ndarray) -> Plan:
    """A plan that holds every drone where it is (what flies before a first plan exists)."""
    from planners.plan import PlanMeta

    m, d = positions.shape
    times = np.array([0.0, scenario.horizon])
    w = np.broadcast_to(np.nan_to_num(positions), (2, m, d)).copy()
    zero = np.zeros((2, m, d))
    return Plan(times, w, zero, zero, np.zeros((2, m, 2 * d)),
                PlanMeta(scenario=scenario.to_dict(), planner="hold"))
