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

from planners.baselines.collocation.config import GUESSES, CollocationConfig, CollocationWarmStart
from planners.baselines.collocation.planner import CollocationPlanner, solve_collocation
from planners.baselines.collocation.warm_start import (
    grid_path_guess,
    roundabout_guess,
    slots_guess,
)

__all__ = ["GUESSES", "CollocationConfig", "CollocationPlanner", "CollocationWarmStart",
           "grid_path_guess", "roundabout_guess", "slots_guess", "solve_collocation"]
