"""Classical reference planner: direct multiple shooting with CasADi + IPOPT.

The same optimal control problem as the networks solve (:mod:`planners.problem`),
transcribed directly and solved with hard constraints:

    minimise  sum_k dt 1/2|u_k|^2 + int 1/2 c|v|^2 dt (Simpson per interval)
    s.t.      x_{k+1} = F(x_k, u_k)   (one RK4 step of w' = v, v' = u - k v*|v| under a
                                       zero-order hold, the environment's integrator),
              x_0 = x(0), x_N = x(T)  (rest-to-rest for the built-ins),
              |u| <= max_acceleration componentwise,
              h(w(t)) >= buffer at every node and interval midpoint, where h are
              the walls (as bounds at the nodes), circles, segments, boxes and pairs.

Constraints inside intervals: positions at an interval's midpoint (or any fraction s)
are one RK4 step of length s dt from the node, so they are exact functions of the
node state and control. Pair constraints are added lazily: solve, check every pair on
the output grid (K = 1001), add node and midpoint constraints for each (pair, interval)
that came within `activation` x 2 C_d, add a constraint at the offending fraction where
a covered pair or obstacle still overlaps between samples, re-solve from the previous
solution; stop when a round adds nothing.

Clearance formulas (CasADi expressions of the same quantities as
:mod:`tsymp_env.geometry`, tested against it numerically): walls, segments and boxes
are exact; pairs and circles (and segments) are constrained in the smooth squared form
g = (d^2 - R^2) / (2 R), which has the sign of the clearance d - R, equals it to first
order at contact (so the multipliers keep their scale) and has no square root whose
derivative blows up at d = 0. Boxes use the exact signed distance (square root guarded).

Costates: with CasADi's Lagrangian f + lam^T g and g_k = x_{k+1} - F(x_k, u_k), the
stationarity in u_k reads dt u_k = dF/du^T lam_{k+1}, i.e. u_k = B^T p at the interval
midpoint to O(dt^2) when p(t_{k+1}) = lam_{k+1}; p(0) is the multiplier of x_0 = x(0).
That is the convention of H = p.f + 1/2|B^T p|^2 - 1/2 c|v|^2 - eps U, u = B^T p.

Needs the optional extra ``ipopt`` (``pip install -e ".[ipopt]"``). IPOPT uses MUMPS
with METIS ordering (``mumps_pivot_order`` 5, about 5x faster than the default here);
``OMP_NUM_THREADS`` defaults to 1 (set before the solver library loads) so that two
cores are not oversubscribed.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from planners.guesses import bump_paths, roundabout_paths, slot_offsets
from planners.plan import PLAN_FORMAT, PLAN_SCHEMA_VERSION, Plan
from tsymp_env.geometry import (
    obstacle_clearances,
    pair_clearance_matrix,
    static_clearances,
    wall_clearances,
)
from tsymp_env.metrics import trajectory_metrics
from tsymp_env.scenario import Scenario

__all__ = [
    "CollocationConfig",
    "CollocationPlanner",
    "CollocationWarmStart",
    "box_clearance",
    "circle_clearance",
    "circle_constraint",
    "grid_path_guess",
    "pair_clearance",
    "pair_constraint",
    "roundabout_guess",
    "slots_guess",
    "segment_clearance",
    "segment_constraint",
    "solve_collocation",
    "wall_clearances_ca",
]


def _casadi() -> Any:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import casadi
    except ImportError as err:
        raise ImportError("planners.collocation needs CasADi (IPOPT): install the `ipopt` extra, "
                          "e.g. `pip install -e \".[ipopt]\"`") from err
    return casadi


# ---------------------------------------------------------------- clearances (CasADi)
def _safe_sqrt(ca: Any, s: Any) -> Any:
    positive = s > 0
    return ca.if_else(positive, ca.sqrt(ca.if_else(positive, s, 1.0)), 0.0)


def pair_clearance(w_i: Any, w_j: Any, radius: float) -> Any:
    """Exact |w_i - w_j| - 2 C_d as a CasADi expression (vectors of shape (dim,))."""
    ca = _casadi()
    return _safe_sqrt(ca, ca.sumsqr(w_i - w_j)) - 2.0 * radius


def pair_constraint(w_i: Any, w_j: Any, radius: float) -> Any:
    """Smooth pair constraint (|w_i - w_j|^2 - R^2) / (2 R), R = 2 C_d (sign of the clearance)."""
    ca = _casadi()
    big = 2.0 * radius
    return (ca.sumsqr(w_i - w_j) - big**2) / (2.0 * big)


def circle_clearance(w: Any, center: np.ndarray, radius_o: float, radius: float) -> Any:
    """Exact |w - c| - C_o - C_d."""
    ca = _casadi()
    return _safe_sqrt(ca, ca.sumsqr(w - center)) - radius_o - radius


def circle_constraint(w: Any, center: np.ndarray, radius_o: float, radius: float) -> Any:
    """Smooth circle constraint (|w - c|^2 - R^2) / (2 R), R = C_o + C_d."""
    ca = _casadi()
    big = radius_o + radius
    return (ca.sumsqr(w - center) - big**2) / (2.0 * big)


def _segment_sq_distance(w: Any, start: np.ndarray, end: np.ndarray) -> Any:
    ca = _casadi()
    d = np.asarray(end, float) - np.asarray(start, float)
    dd = float(d @ d)
    s = ca.dot(w - start, d) / (dd if dd > 0 else 1.0)
    s = ca.fmin(ca.fmax(s, 0.0), 1.0)
    return ca.sumsqr(w - (start + s * d))


def segment_clearance(w: Any, start: np.ndarray, end: np.ndarray, half_width: float,
                      radius: float) -> Any:
    """Exact distance to the segment minus half-width minus C_d (round caps)."""
    ca = _casadi()
    return _safe_sqrt(ca, _segment_sq_distance(w, start, end)) - half_width - radius


def segment_constraint(w: Any, start: np.ndarray, end: np.ndarray, half_width: float,
                       radius: float) -> Any:
    """(dist^2 - R^2) / (2 R), R = half-width + C_d: the squared distance to a convex set
    is C^1, so this stays smooth enough for IPOPT at the caps."""
    big = half_width + radius
    return (_segment_sq_distance(w, start, end) - big**2) / (2.0 * big)


def box_clearance(w: Any, low: np.ndarray, high: np.ndarray, radius: float) -> Any:
    """Exact signed Euclidean distance to the box minus C_d (also used as the constraint)."""
    ca = _casadi()
    q = ca.fmax(low - w, w - high)
    outside = _safe_sqrt(ca, ca.sumsqr(ca.fmax(q, 0.0)))
    return outside + ca.fmin(ca.mmax(q), 0.0) - radius


def wall_clearances_ca(w: Any, room: np.ndarray, radius: float) -> list[Any]:
    """[w_a - low_a - C_d for each axis a] + [high_a - w_a - C_d for each axis a]."""
    dim = room.shape[0]
    return ([w[a] - room[a, 0] - radius for a in range(dim)]
            + [room[a, 1] - w[a] - radius for a in range(dim)])


def _obstacle_constraints(w: Any, scenario: Scenario, radius: float) -> list[Any]:
    g = scenario.geometry()
    out = [circle_constraint(w, c, r, radius) for c, r in zip(g.circle_centers, g.circle_radii)]
    out += [segment_constraint(w, a, b, hw, radius) for a, b, hw in
            zip(g.segment_starts, g.segment_ends, g.segment_half_widths)]
    out += [box_clearance(w, lo, hi, radius) for lo, hi in zip(g.box_lows, g.box_highs)]
    return out


# ---------------------------------------------------------------- configuration
GUESSES = ("auto", "roundabout", "grid", "slots")


@dataclass(frozen=True, kw_only=True)
class CollocationConfig:
    """Settings of the IPOPT baseline.

    Args:
        n_intervals: Shooting intervals N (dt = T / N).
        margin: Radius inflation R >= 0 for the constraints (metrics use the true radius).
        time_limit: Wall-clock limit in seconds for all rounds together, or None.
        seed: 0 for the plain roundabout guess; > 0 randomises the bump sizes.
        roundabout: Bump amplitude, as a fraction of each drone's straight-line distance.
        guess: "roundabout", "grid" (`grid_path_guess`), "slots" (`slots_guess`) or
            "auto": the roundabout guess, with the grid path for each drone whose
            roundabout path crosses an obstacle.
        activation: A pair gets constraints in an interval where it comes within
            `activation` x 2 C_d of contact.
        buffer: Constraints are h >= buffer (absorbs IPOPT's tolerance and float32 checks).
        max_rounds: Most lazy-constraint rounds.
        tol: IPOPT `tol`.
        max_iter: IPOPT iterations per round.
        n_output: Points K of the returned plan's time grid.
        rk4_substeps: RK4 substeps per interval.
        verbose: Print IPOPT's log and the rounds.
    """

    n_intervals: int = 100
    margin: float = 0.0
    time_limit: float | None = None
    seed: int = 0
    roundabout: float = 0.25
    guess: str = "auto"
    activation: float = 1.5
    buffer: float = 1e-5
    max_rounds: int = 12
    tol: float = 1e-8
    max_iter: int = 3000
    n_output: int = 1001
    rk4_substeps: int = 1
    mumps_pivot_order: int = 5
    warm_start_duals: bool = True
    verbose: bool = False

    def __post_init__(self) -> None:
        for key in ("n_intervals", "max_rounds", "max_iter", "rk4_substeps"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"`{key}` must be an int >= 1, got {value!r}")
        if isinstance(self.n_output, bool) or not isinstance(self.n_output, int) \
                or self.n_output < 3:
            raise ValueError(f"`n_output` must be an int >= 3, got {self.n_output!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"`seed` must be an int >= 0, got {self.seed!r}")
        for key in ("margin", "roundabout", "buffer"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"`{key}` must be >= 0, got {getattr(self, key)!r}")
        for key in ("activation", "tol"):
            if not getattr(self, key) > 0:
                raise ValueError(f"`{key}` must be > 0, got {getattr(self, key)!r}")
        if self.guess not in GUESSES:
            raise ValueError(f"`guess` must be one of {list(GUESSES)}, got {self.guess!r}")
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f"`time_limit` must be > 0 seconds or None, got {self.time_limit!r}")


class CollocationWarmStart(NamedTuple):
    """A previous solution on its shooting grid (what `CollocationPlanner.plan` returns).

    Attributes:
        times: Node times, shape (N + 1,).
        states: Node states x = (positions, velocities), shape (N + 1, n).
        controls: Interval controls, shape (N, n_agents * dim).
    """

    times: np.ndarray
    states: np.ndarray
    controls: np.ndarray


# ---------------------------------------------------------------- dynamics (numpy/CasADi)
def _rk4(x: Any, u: Any, h: Any, drag: float, half: int, substeps: int, abs_: Any) -> Any:
    """RK4 (zero-order hold) of w' = v, v' = u - k v|v| on stacked states (first `half` = w)."""
    def f(z: Any) -> Any:
        v = z[half:]
        return _vcat([v, u - drag * v * abs_(v)])

    def _vcat(parts: list[Any]) -> Any:
        if isinstance(x, np.ndarray):
            return np.concatenate(parts, axis=0)
        return _casadi().vertcat(*parts)

    if drag == 0:  # RK4 is exact for the double integrator; the closed form is a smaller graph
        v, w = x[half:], x[:half]
        return _vcat([w + h * v + 0.5 * h * h * u, v + h * u])
    step = h / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + 0.5 * step * k1)
        k3 = f(x + 0.5 * step * k2)
        k4 = f(x + step * k3)
        x = x + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _paths_warm_start(scenario: Scenario, tau: np.ndarray, w: np.ndarray,
                      v: np.ndarray) -> CollocationWarmStart:
    """Node states of paths (K = N + 1 times) and the controls that fly them."""
    N, T, k = len(tau) - 1, scenario.horizon, scenario.drag
    x = np.concatenate([w.reshape(N + 1, -1), v.reshape(N + 1, -1)], axis=1)
    # The control that reproduces the next node's velocity (drag included) to first order.
    dt = T / N
    vel = x[:, x.shape[1] // 2:]
    u = np.diff(vel, axis=0) / dt + k * vel[:-1] * np.abs(vel[:-1])
    return CollocationWarmStart(times=tau * T, states=x, controls=u)


def roundabout_guess(scenario: Scenario, n_intervals: int, amplitude: float = 0.25,
                     seed: int = 0) -> CollocationWarmStart:
    """The "roundabout" initial guess: the cubic Hermite path of each drone, offset to its
    right by a sin^2(pi t / T) bump of `amplitude` x its straight-line distance.

    With `seed` > 0 each drone's amplitude is scaled by a factor drawn from U(0.5, 1.5).
    """
    tau = np.linspace(0.0, 1.0, n_intervals + 1)
    w, v = roundabout_paths(scenario.starts, scenario.goals, scenario.start_velocities,
                            scenario.goal_velocities, scenario.horizon, tau, amplitude, seed)
    return _paths_warm_start(scenario, tau, w, v)


def slots_guess(scenario: Scenario, n_intervals: int, margin: float = 0.0
                ) -> CollocationWarmStart:
    """The prioritised slot guess (:func:`planners.guesses.slot_offsets`, radius + `margin`)."""
    ends = (scenario.starts, scenario.goals, scenario.start_velocities, scenario.goal_velocities)
    offsets, _ = slot_offsets(*ends, scenario.horizon, scenario.geometry(),
                              scenario.radius + margin)
    tau = np.linspace(0.0, 1.0, n_intervals + 1)
    w, v = bump_paths(*ends, scenario.horizon, tau, offsets)
    return _paths_warm_start(scenario, tau, w, v)


_static_clearance_jit = jax.jit(static_clearances)


def _static_clearance(scenario: Scenario, points: np.ndarray, radius: float) -> np.ndarray:
    """Least obstacle and wall clearance of each point (geometry functions), shape (P,).
    Points are padded to a power of two so that few shapes are compiled."""
    n = len(points)
    size = 1 << max(8, (n - 1).bit_length())
    padded = np.concatenate([points, np.repeat(points[:1], size - n, axis=0)])
    return np.asarray(_static_clearance_jit(jnp.asarray(padded), scenario.geometry(),
                                            radius))[:n]


def grid_path_guess(scenario: Scenario, n_intervals: int, seed: int = 0,
                    cells: int | None = None) -> CollocationWarmStart:
    """A guess through cluttered space: per drone the shortest 8- (26-) connected path on a
    grid of free cells (Dijkstra; edge lengths randomised by `seed` > 0 to pick other
    corridors), shortcut where the straight segment stays free, flown along its arc length
    with the rest-to-rest profile 3 tau^2 - 2 tau^3. Pairs are ignored (added lazily)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    d, N, T = scenario.dim, n_intervals, scenario.horizon
    cells = cells or (90 if d == 2 else 28)
    ends = np.concatenate([scenario.starts, scenario.goals])
    if scenario.room is not None:
        lo, hi = scenario.room[:, 0], scenario.room[:, 1]
    else:
        g = scenario.geometry()
        corners = np.concatenate([ends, g.box_lows, g.box_highs, g.circle_centers])
        lo, hi = corners.min(0) - 1.0, corners.max(0) + 1.0
    axes = [np.linspace(lo[a], hi[a], cells) for a in range(d)]
    spacing = float(max((hi - lo) / (cells - 1)))
    shape = (cells,) * d
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    radius = scenario.radius
    free = _static_clearance(scenario, pts, radius) > 0.5 * spacing
    index = np.arange(pts.shape[0]).reshape(shape)
    rows, cols, lens = [], [], []
    for off in np.ndindex(*(3,) * d):
        off = np.array(off) - 1
        if not off.any():
            continue
        src = index[tuple(slice(max(0, -o), cells - max(0, o)) for o in off)].ravel()
        dst = index[tuple(slice(max(0, o), cells - max(0, -o)) for o in off)].ravel()
        ok = free[src] & free[dst]
        rows.append(src[ok]), cols.append(dst[ok])
        lens.append(np.full(ok.sum(), spacing * np.linalg.norm(off)))
    weight = np.concatenate(lens)
    if seed:
        weight = weight * np.random.default_rng(seed).uniform(1.0, 3.0, weight.shape)
    graph = coo_matrix((weight, (np.concatenate(rows), np.concatenate(cols))),
                       shape=(len(pts),) * 2).tocsr()
    free_idx = np.flatnonzero(free)

    def nearest(p: np.ndarray) -> int:
        return int(free_idx[np.argmin(np.sum((pts[free_idx] - p) ** 2, axis=1))])

    starts = [nearest(p) for p in scenario.starts]
    _, pred = dijkstra(graph, indices=starts, return_predecessors=True)
    tau = np.linspace(0.0, 1.0, N + 1)
    s_of_t = 3 * tau**2 - 2 * tau**3
    w = np.empty((N + 1, scenario.n_agents, d))
    for i in range(scenario.n_agents):
        node, path = nearest(scenario.goals[i]), []
        while node >= 0:
            path.append(pts[node])
            node = pred[i, node]
        if len(path) == 1 and starts[i] != nearest(scenario.goals[i]):
            raise ValueError(f"no free path on the grid for drone {i} of {scenario.name!r}; "
                             f"try another `guess` or finer `cells`")
        poly = np.array([scenario.starts[i], *path[::-1], scenario.goals[i]])
        poly = _shortcut(scenario, poly, radius, spacing)
        seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        target = s_of_t * arc[-1]
        w[:, i] = np.stack([np.interp(target, arc, poly[:, a]) for a in range(d)], axis=1)
    v = np.gradient(w, tau * T, axis=0)
    v[[0, -1]] = scenario.start_velocities, scenario.goal_velocities
    x = np.concatenate([w.reshape(N + 1, -1), v.reshape(N + 1, -1)], axis=1)
    vel = x[:, x.shape[1] // 2:]
    u = np.diff(vel, axis=0) / (T / N) + scenario.drag * vel[:-1] * np.abs(vel[:-1])
    return CollocationWarmStart(times=tau * T, states=x, controls=u)


def _shortcut(scenario: Scenario, poly: np.ndarray, radius: float, spacing: float
              ) -> np.ndarray:
    """Greedy shortcutting: from each kept vertex jump to the farthest visible one."""
    out, i = [poly[0]], 0
    while i < len(poly) - 1:
        later = poly[i + 1:]
        n = int(np.max(np.linalg.norm(later - poly[i], axis=1)) / (0.25 * spacing)) + 2
        frac = np.linspace(0.0, 1.0, n)[None, :, None]
        seg = poly[i][None, None] + frac * (later - poly[i])[:, None]  # (J, n, d)
        clear = _static_clearance(scenario, seg.reshape(-1, seg.shape[-1]), radius)
        visible = np.all(clear.reshape(len(later), n) > 0.25 * spacing, axis=1)
        visible[0] = True  # the next grid vertex is always reachable
        i = i + 1 + int(np.flatnonzero(visible)[-1])
        out.append(poly[i])
    return np.array(out)


def _adapt_warm_start(warm: CollocationWarmStart | Plan, scenario: Scenario,
                      n_intervals: int) -> CollocationWarmStart:
    """Resamples a previous solution to this grid (in t / T) and moves its ends onto the new
    boundary states linearly in time (a re-planning step starts from the current state)."""
    if isinstance(warm, Plan):
        times, pos, vel = (np.asarray(a, float) for a in (warm.times, warm.positions,
                                                          warm.velocities))
        states = np.concatenate([pos.reshape(len(times), -1), vel.reshape(len(times), -1)], 1)
        controls = np.asarray(warm.controls, float).reshape(len(times), -1)[:-1]
        warm = CollocationWarmStart(times=times, states=states, controls=controls)
    if not isinstance(warm, CollocationWarmStart):
        raise TypeError(f"`warm_start` must be a CollocationWarmStart, a Plan or None, "
                        f"got {type(warm).__name__}")
    n = scenario.state_dim
    if warm.states.shape[1:] != (n,):
        raise ValueError(f"`warm_start` has states of size {warm.states.shape[1:]}, the scenario "
                         f"needs ({n},) (n = 2 M dim)")
    src = (warm.times - warm.times[0]) / (warm.times[-1] - warm.times[0])
    tau = np.linspace(0.0, 1.0, n_intervals + 1)
    x = np.stack([np.interp(tau, src, warm.states[:, j]) for j in range(n)], axis=1)
    x0 = np.concatenate([scenario.starts.ravel(), scenario.start_velocities.ravel()])
    xT = np.concatenate([scenario.goals.ravel(), scenario.goal_velocities.ravel()])
    x = x + (1 - tau)[:, None] * (x0 - x[0]) + tau[:, None] * (xT - x[-1])
    mid = 0.5 * (tau[:-1] + tau[1:])
    idx = np.clip(np.searchsorted(src, mid, side="right") - 1, 0, len(warm.controls) - 1)
    return CollocationWarmStart(times=tau * scenario.horizon, states=x,
                                controls=np.asarray(warm.controls, float)[idx])


# ---------------------------------------------------------------- grid checks (geometry)
@jax.jit
def _grid_clearances(positions: jax.Array, geometry: Any,
                     radius: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Pair matrices (K, M, M), obstacle (K, M, O) and wall (K, M, 2 dim) clearances."""
    pairs = jax.vmap(lambda w: pair_clearance_matrix(w, radius))(positions)
    obst = jax.vmap(lambda w: obstacle_clearances(w, geometry, radius))(positions)
    walls = jax.vmap(lambda w: wall_clearances(w, geometry.room, radius))(positions)
    return pairs, obst, walls


def _resample(scenario: Scenario, X: np.ndarray, U: np.ndarray, times: np.ndarray,
              substeps: int) -> np.ndarray:
    """States at `times` by RK4 from the interval's node under its held control, (K, n)."""
    N = U.shape[0]
    dt = scenario.horizon / N
    k = np.clip(np.floor(times / dt + 1e-9).astype(int), 0, N - 1)
    h = times - k * dt
    half = X.shape[1] // 2
    states = _rk4(X[k].T, U[k].T, h, scenario.drag, half, substeps, np.abs).T
    at_node = np.isclose(h, 0.0, atol=1e-12 * scenario.horizon)
    states[at_node] = X[k[at_node]]
    states[-1] = X[-1] if np.isclose(times[-1], scenario.horizon) else states[-1]
    return states


# ---------------------------------------------------------------- the transcription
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
        states = _resample(s, X, U, times, self.config.rk4_substeps)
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
    metrics = plan.meta["metrics"]
    metrics.update({"runtime_s": runtime, "iterations": iterations, "status": status,
                    "converged": success and bool(rounds) and rounds[-1]["constraints_added"] == 0,
                    "rounds": len(rounds), "lazy_constraints": len(tr.lazy)})
    plan.meta["rounds"] = rounds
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
        pos = _resample(scenario, guess.states, guess.controls, times, 1)[:, : m * d]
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
    states = _resample(scenario, X, U, times, config.rk4_substeps)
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
    meta = {"format": PLAN_FORMAT, "schema_version": PLAN_SCHEMA_VERSION,
            "scenario": scenario.to_dict(), "planner": "ipopt", "config": asdict(config),
            "metrics": metrics, "margin": config.margin}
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
