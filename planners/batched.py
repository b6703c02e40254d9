"""Many planning problems at once, and the sampling-based baseline on the same checker.

:func:`plan_many` vmaps the trajectory optimiser over problems and over random seeds per problem
(seed 0 starts from the straight line, the others from random via-point paths), verifies every lane
with the exact dense certificate, and keeps the shortest verified lane of each problem. Problems go
through the compiled function in fixed-size chunks (the last one padded by repetition), so any number
of problems uses one compiled shape and bounded memory.

:func:`rrt_plan` runs OMPL's RRTConnect (:mod:`planners.rrt`) with the exact checker as its validity
test and certified edges, then verifies its path with the same certificate as the optimiser's.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from planners import costs, verify
from planners.trajopt import (
    Planner,
    PlanResult,
    get_planner,
    time_parameterise,
    validate_joint_vector,
)


def plan_many(
    robot,
    starts,
    goals,
    *,
    margin: float = 0.05,
    key: int = 0,
    chunk: int = 16,
    planner: Planner | None = None,
    **kwargs,
) -> list[PlanResult]:
    """Plan ``B`` problems: ``starts``, ``goals`` ``(B, dof)`` radians -> B :class:`PlanResult`.

    ``chunk`` problems (times ``n_seeds`` lanes) run per compiled call. Each result's ``time_s`` is
    the chunk's wall time divided by the number of real problems in it (amortised). ``kwargs`` go to
    :class:`planners.trajopt.Planner` (``n_seeds``, ``options``, ...); or pass a ``planner`` (its
    own ``batch`` is then the chunk).
    """
    pl = (
        planner if planner is not None else get_planner(robot, margin=margin, batch=chunk, **kwargs)
    )
    return pl.plan_many(starts, goals, key=key)


class _EdgeChecker:
    """Certified straight-edge and state checks for RRT (host callables on one robot/margin)."""

    def __init__(self, pl: Planner, samples: int = 256):
        from jaxcollide.check import pair_distances

        robot = pl.robot
        dt = pl._dtype
        lo = jnp.asarray(robot.q_lower, dt)
        hi = jnp.asarray(robot.q_upper, dt)
        reach = jnp.asarray(pl.reach, dt)
        self.margin = pl.margin
        # Edge steps at most half the margin: a state valid at margin + step/2 certifies easily.
        self.step = 0.5 * pl.margin
        lower = costs.capsule_pair_lower_bound(robot)
        self._edge = jax.jit(
            lambda q: verify.verify_path(
                lambda qs: pair_distances(robot, qs),
                reach,
                q,
                lo,
                hi,
                pl.margin,
                n_samples=samples,
                max_step=self.step,
                lower_fn=jax.vmap(lower),
                n_exact=8,
            )
        )
        # State check: the capsule bound first (cheap); the exact distance only when it is close.
        self._state = jax.jit(lambda q: jnp.min(lower(q)))
        self._state_exact = jax.jit(lambda q: jnp.min(pair_distances(robot, q)))
        self._dt = dt
        self.edges = 0

    def state_valid(self, q: np.ndarray) -> bool:
        need = self.margin + 0.5 * self.step
        q = jnp.asarray(q, self._dt)
        return float(self._state(q)) >= need or float(self._state_exact(q)) >= need

    def segment(self, qa: np.ndarray, qb: np.ndarray) -> bool:
        self.edges += 1
        r = self._edge(jnp.asarray(np.stack([qa, qb]), self._dt))
        if bool(r.ok):
            return True
        if float(r.max_step) <= self.step or not np.isfinite(float(r.max_step)):
            return False  # fine enough and still not certified: the edge is not safe
        mid = 0.5 * (qa + qb)  # too coarse: split (a certificate on both halves covers the edge)
        return self.segment(qa, mid) and self.segment(mid, qb)


_EDGE_CHECKERS: dict = {}


def rrt_plan(
    robot,
    start,
    goal,
    *,
    margin: float = 0.05,
    time_limit: float = 5.0,
    planner: Planner | None = None,
) -> PlanResult:
    """Plan with OMPL's RRTConnect using the exact checker; verified like the optimiser's plans.

    Returns a :class:`PlanResult` whose ``success`` is the dense verification of the simplified
    RRT path (``iterations`` holds the number of certified edge checks, ``time_s`` the wall time).
    """
    from planners import rrt

    pl = planner if planner is not None else get_planner(robot, margin=margin)
    start = validate_joint_vector(robot, "start", start)
    goal = validate_joint_vector(robot, "goal", goal)
    checker = _EDGE_CHECKERS.get(id(pl))
    if checker is None:
        checker = _EDGE_CHECKERS[id(pl)] = _EdgeChecker(pl)
    t0 = time.perf_counter()
    if not (checker.state_valid(start) and checker.state_valid(goal)):
        q = np.stack([start, goal])
        return _result(robot, pl, q, False, t0, 0, "start or goal closer than the margin")
    before = checker.edges
    res = rrt.rrt_connect(
        checker.state_valid,
        checker.segment,
        start,
        goal,
        np.asarray(robot.q_lower),
        np.asarray(robot.q_upper),
        time_limit=time_limit,
    )
    if not res.solved:
        q = np.stack([start, goal])
        return _result(robot, pl, q, False, t0, checker.edges - before, "RRTConnect found no path")
    return _result(robot, pl, res.q, True, t0, checker.edges - before, "")


def _result(robot, pl: Planner, q, solved: bool, t0: float, edges: int, msg: str) -> PlanResult:
    v = pl.verify(q)
    ok = bool(v.ok) and solved
    t = np.asarray(time_parameterise(jnp.asarray(q), jnp.asarray(robot.velocity_limits)))
    if solved and not ok:
        msg = f"RRT path failed verification (certified clearance {float(v.clearance):.4g} m)"
    return PlanResult(
        q=np.asarray(q),
        t=t,
        success=ok,
        clearance=float(v.clearance),
        iterations=int(edges),
        time_s=time.perf_counter() - t0,
        path_length=float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1))),
        worst_pair=tuple(robot.pair_names[int(v.worst_pair)]),
        message=msg,
    )
