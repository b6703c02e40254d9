"""planners: verified trajectory optimisation, batched planning and real-time avoidance.

Built on the exact, differentiable checker (:mod:`jaxcollide.check`) and the monitor's per-pair
motion bound (eq. 3, :func:`jaxcollide.monitor.motion_radii`):

* :mod:`planners.costs` — plain cost functions of a waypoint array, and the capsule surrogate.
* :mod:`planners.connect` — the global stage: batched RRT-Connect with certified edges.
* :mod:`planners.walls` — proofs that no path exists (walls across a joint).
* :mod:`planners.trajopt` — the jitted optax loop, :class:`Planner`, :func:`plan`.
* :mod:`planners.timing` — B-spline and stop-and-go timing within velocity and acceleration limits.
* :mod:`planners.verify` — the continuous-safety certificate with the exact checker.
* :mod:`planners.pipeline` — the pipeline behind :meth:`Planner.plan_many`.
* :mod:`planners.batched` — :func:`plan_many`, :func:`rrt_plan` (the global stage alone).
* :mod:`planners.avoid` — the velocity-damper / control-barrier filter.
* :mod:`planners.rrt` — OMPL's RRTConnect on any checker (optional dependency ``ompl``; the
  benchmark's comparison).
* :mod:`planners.cli` — ``jaxcollide plan``.
"""

from planners.avoid import FilterResult, barrier_qp, make_filter
from planners.batched import plan_many, rrt_plan
from planners.connect import EdgeWalker, rrt_connect, shortcut
from planners.result import PlanResult
from planners.timing import Timing, bspline_trajectory, stop_and_go
from planners.trajopt import (
    Planner,
    TrajOptOptions,
    TrajOptState,
    get_planner,
    make_optimizer,
    plan,
    time_parameterise,
)
from planners.verify import Verification, verify_path
from planners.walls import Wall, blocking_wall, find_walls

__all__ = [
    "EdgeWalker",
    "FilterResult",
    "PlanResult",
    "Planner",
    "Timing",
    "TrajOptOptions",
    "TrajOptState",
    "Verification",
    "Wall",
    "barrier_qp",
    "blocking_wall",
    "bspline_trajectory",
    "find_walls",
    "get_planner",
    "make_filter",
    "make_optimizer",
    "plan",
    "plan_many",
    "rrt_connect",
    "rrt_plan",
    "shortcut",
    "stop_and_go",
    "time_parameterise",
    "verify_path",
]
