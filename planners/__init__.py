"""planners: verified trajectory optimisation, batched planning and real-time avoidance.

Built on the exact, differentiable checker (:mod:`jaxcollide.check`) and the monitor's per-pair
motion bound (eq. 3, :func:`jaxcollide.monitor.motion_radii`):

* :mod:`planners.costs` — plain cost functions of a waypoint array, and the capsule surrogate.
* :mod:`planners.trajopt` — the jitted optax loop, :class:`Planner`, :func:`plan`.
* :mod:`planners.verify` — the continuous-safety certificate with the exact checker.
* :mod:`planners.batched` — :func:`plan_many` (vmap over problems and seeds), :func:`rrt_plan`.
* :mod:`planners.avoid` — the velocity-damper / control-barrier filter.
* :mod:`planners.rrt` — OMPL RRTConnect with the exact checker (optional dependency ``ompl``).
* :mod:`planners.cli` — ``jaxcollide plan``.
"""

from planners.avoid import FilterResult, barrier_qp, make_filter
from planners.batched import plan_many, rrt_plan
from planners.trajopt import (
    Planner,
    PlanResult,
    TrajOptOptions,
    TrajOptState,
    get_planner,
    make_optimizer,
    plan,
    time_parameterise,
)
from planners.verify import Verification, verify_path

__all__ = [
    "FilterResult",
    "PlanResult",
    "Planner",
    "TrajOptOptions",
    "TrajOptState",
    "Verification",
    "barrier_qp",
    "get_planner",
    "make_filter",
    "make_optimizer",
    "plan",
    "plan_many",
    "rrt_plan",
    "time_parameterise",
    "verify_path",
]
