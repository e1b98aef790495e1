"""Direct multiple shooting of the control problem as a CasADi NLP.

Nodes, one RK4 step per interval, and the constraints added lazily round by round.
"""

from __future__ import annotations

import time
from typing import Any

import jax.numpy as jnp
import numpy as np

from planners.baselines.collocation.config import CollocationConfig
from planners.baselines.collocation.constraints import (
    _casadi,
    _obstacle_constraints,
    _rk4,
    pair_constraint,
    wall_clearances_ca,
)
from planners.baselines.collocation.warm_start import _grid_clearances, _held_control_states
from tsymp_env.scenario import Scenario


class _Transcription:
    """The NLP of one scenario: symbols, dynamics, cost and a growing constraint set."""

    def __init__(self, scenario: Scenario, config: CollocationConfig) -> None:
        ca = self.ca = _casadi()
        self.scenario, self.config = scenario, config
        m, d, N = scenario.n_agents, scenario.dim, config.n_intervals
        self.md, self.n, self.N = m * d, 2 * m * d, N
        self.dt = scenario.horizon / N
        self.radius = scenario.radius + config.margin
        self.X = ca.SX.sym("X", self.n, N + 1)
        self.U = ca.SX.sym("U", self.md, N)
        self._states: dict[tuple[int, float], Any] = {}
        c = scenario.velocity_cost
        cost, cont = 0, []
        for k in range(N):
            uk = self.U[:, k]
            cont.append(self.X[:, k + 1] - self._step(k, 1.0, exact_end=False))
            cost += 0.5 * self.dt * ca.sumsqr(uk)
            if c:
                v0, vm, v1 = (self.state(k, s)[self.md:] for s in (0.0, 0.5, 1.0))
                cost += 0.5 * c * self.dt / 6 * (ca.sumsqr(v0) + 4 * ca.sumsqr(vm) + ca.sumsqr(v1))
        self.cost, self.cont = cost, ca.vertcat(*cont)
        x0 = np.concatenate([scenario.starts.ravel(), scenario.start_velocities.ravel()])
        self.init = self.X[:, 0] - x0
        # Obstacles at every interior node and every midpoint, from the start.
        fixed = []
        if scenario.obstacles:
            for k, s in self.sample_points():
                w = self.state(k, s)[: self.md]
                for i in range(m):
                    fixed += _obstacle_constraints(w[i * d:(i + 1) * d], scenario, self.radius)
        self.fixed = ca.vertcat(*fixed) if fixed else ca.SX(0, 1)
        self.lazy: dict[tuple, Any] = {}
        self.quarters = (0.25, 0.5, 0.75)
        self._build_s = 0.0

    def sample_points(self) -> list[tuple[int, float]]:
        """Interior nodes (k, 0) for k >= 1 and midpoints (k, 0.5)."""
        return [(k, 0.5) for k in range(self.N)] + [(k, 0.0) for k in range(1, self.N)]

    def _step(self, k: int, s: float, exact_end: bool = True) -> Any:
        if exact_end and s == 1.0:
            return self.X[:, k + 1]
        return _rk4(self.X[:, k], self.U[:, k], s * self.dt, self.scenario.drag, self.md,
                    self.config.rk4_substeps, self.ca.fabs)

    def state(self, k: int, s: float) -> Any:
        """The state at t_k + s dt, an exact function of node k's state and control."""
        key = (k, round(float(s), 9))
        if key not in self._states:
            self._states[key] = self.X[:, k] if s == 0.0 else self._step(k, s)
        return self._states[key]

    def add(self, key: tuple) -> bool:
        """Adds a lazy constraint ('pair', i, j, k, s) / ('obst', i, o, k, s) /
        ('wall', i, side, k, s); returns False if it was there already."""
        if key in self.lazy:
            return False
        kind, a, b, k, s = key
        d = self.scenario.dim
        w = self.state(k, s)[: self.md]
        wa = w[a * d:(a + 1) * d]
        if kind == "pair":
            expr = pair_constraint(wa, w[b * d:(b + 1) * d], self.radius)
        elif kind == "obst":
            expr = _obstacle_constraints(wa, self.scenario, self.radius)[b]
        else:
            expr = wall_clearances_ca(wa, self.scenario.room, self.radius)[b]
        self.lazy[key] = expr
        return True

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds: fixed final state, walls at interior nodes, |u| <= u_max."""
        s, N, md, buf = self.scenario, self.N, self.md, self.config.buffer
        lx, ux = np.full((self.n, N + 1), -np.inf), np.full((self.n, N + 1), np.inf)
        xT = np.concatenate([s.goals.ravel(), s.goal_velocities.ravel()])
        lx[:, N] = ux[:, N] = xT
        if s.room is not None:
            lo = np.tile(s.room[:, 0] + self.radius + buf, s.n_agents)
            hi = np.tile(s.room[:, 1] - self.radius - buf, s.n_agents)
            lx[:md, 1:N], ux[:md, 1:N] = lo[:, None], hi[:, None]
        lu = np.full((md, N), -s.max_acceleration)
        return (np.concatenate([lx.ravel(order="F"), lu.ravel(order="F")]),
                np.concatenate([ux.ravel(order="F"), -lu.ravel(order="F")]))

    def solve(self, z0: np.ndarray, lam_g0: np.ndarray | None, deadline: float | None,
              mu_init: float | None = None) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """One IPOPT solve; `deadline` is a `time.perf_counter()` value or None."""
        ca, cfg = self.ca, self.config
        lazy = ca.vertcat(*self.lazy.values()) if self.lazy else ca.SX(0, 1)
        g = ca.vertcat(self.init, self.cont, self.fixed, lazy)
        n_eq = self.init.shape[0] + self.cont.shape[0]
        lbg = np.concatenate([np.zeros(n_eq), np.full(g.shape[0] - n_eq, cfg.buffer)])
        ubg = np.concatenate([np.zeros(n_eq), np.full(g.shape[0] - n_eq, np.inf)])
        z = ca.vertcat(ca.vec(self.X), ca.vec(self.U))
        opts = {"ipopt.linear_solver": "mumps",
                "ipopt.mumps_pivot_order": cfg.mumps_pivot_order,
                "ipopt.tol": cfg.tol, "ipopt.max_iter": cfg.max_iter,
                "ipopt.print_level": 5 if cfg.verbose else 0, "print_time": False,
                "ipopt.sb": "yes"}
        if mu_init is not None:
            opts["ipopt.mu_init"] = mu_init
        if lam_g0 is not None and not cfg.warm_start_duals:
            lam_g0 = None
            opts["ipopt.mu_init"] = 1e-4
        if lam_g0 is not None:
            opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                         "ipopt.warm_start_bound_push": 1e-6,
                         "ipopt.warm_start_mult_bound_push": 1e-6})
        if deadline is not None:  # leave time for building the solver (as long as last time)
            left = deadline - time.perf_counter() - self._build_s
            opts["ipopt.max_wall_time"] = max(left, 1e-3)
        started = time.perf_counter()
        solver = ca.nlpsol("collocation", "ipopt", {"x": z, "f": self.cost, "g": g}, opts)
        self._build_s = time.perf_counter() - started
        lbx, ubx = self.bounds()
        args = {"x0": np.clip(z0, lbx, ubx), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if lam_g0 is not None:
            lam = np.zeros(g.shape[0])
            lam[: min(len(lam_g0), len(lam))] = lam_g0[: len(lam)]
            args["lam_g0"] = lam
        sol = solver(**args)
        return (np.asarray(sol["x"]).ravel(), np.asarray(sol["lam_g"]).ravel(),
                dict(solver.stats()))

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(X (N + 1, n), U (N, md)) from the flat decision vector."""
        nx = self.n * (self.N + 1)
        return (z[:nx].reshape(self.N + 1, self.n), z[nx:].reshape(self.N, self.md))

    def detect(self, X: np.ndarray, U: np.ndarray, times: np.ndarray, *,
               between: bool) -> tuple[int, np.ndarray]:
        """Adds constraints for near pairs/walls on the grid `times` and, with `between`, at
        the fraction of every remaining overlap. Returns (number added, positions (K, M, d))."""
        s, N, dt = self.scenario, self.N, self.dt
        states = _held_control_states(s, X, U, times, self.config.rk4_substeps)
        pos = states[:, : self.md].reshape(len(times), s.n_agents, s.dim)
        pairs, obst, walls = (np.asarray(a) for a in _grid_clearances(
            jnp.asarray(pos), s.geometry(), jnp.asarray(self.radius)))
        k_of = np.clip(np.floor(times / dt + 1e-9).astype(int), 0, N - 1)
        s_of = np.round((times - k_of * dt) / dt, 9)
        near = self.config.activation * 2 * s.radius
        added = 0

        def cover(kind: str, t_idx: np.ndarray, a: np.ndarray, b: np.ndarray) -> int:
            count = 0
            triples = np.unique(np.stack([a, b, k_of[t_idx]], axis=1), axis=0)
            for ai, bi, k in triples.tolist():
                count += self.add((kind, ai, bi, k, 0.5))
                if kind == "pair":
                    count += sum(self.add((kind, ai, bi, kk, 0.0)) for kk in (k, k + 1)
                                 if 1 <= kk <= N - 1)
            return count

        def inside(kind: str, t_idx: np.ndarray, a: np.ndarray, b: np.ndarray) -> int:
            # An overlap between samples: constrain the offending fraction, and the quarter
            # points of this and the neighbouring intervals, where contact arcs drift to.
            count = 0
            for t, ai, bi in zip(t_idx.tolist(), a.tolist(), b.tolist()):
                k = int(k_of[t])
                count += self.add((kind, ai, bi, k, float(s_of[t])))
                for kk in (k - 1, k, k + 1):
                    if 0 <= kk < N:
                        count += sum(self.add((kind, ai, bi, kk, q)) for q in self.quarters)
            return count

        if s.n_agents > 1:
            t_idx, i, j = np.nonzero(np.triu(pairs < self.radius - s.radius + near, 1))
            added += cover("pair", t_idx, i, j)
            if between:
                added += inside("pair", *np.nonzero(np.triu(pairs < 0, 1)))
        if walls.shape[-1]:
            added += cover("wall", *np.nonzero(walls < near))
            if between:
                added += inside("wall", *np.nonzero(walls < 0))
        if obst.shape[-1] and between:
            added += inside("obst", *np.nonzero(obst < 0))
        return added, pos


# ---------------------------------------------------------------- the planner
