"""The sampling-based comparison: OMPL's RRTConnect on any state checker.

``pip install ompl`` ships Python bindings whose ``MotionValidator`` can be subclassed, so every
edge RRTConnect (and the path shortcutting after it) tries can be checked by a caller's certified
edge test; without one, OMPL's discrete check tests states every ``resolution`` radians along each
edge. OMPL is an optional dependency (the ``test`` extra); importing this module without it raises
an ImportError that says so.

The planner is generic: it needs only ``state_valid(q (dof,)) -> bool`` and optionally
``segment_certified(qa, qb) -> bool`` (host callables). ``benchmarks/planning.py`` runs it with
pinocchio + coal and with this library's checker, as the comparison for :mod:`planners.connect`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

try:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou
except ImportError as err:  # pragma: no cover - exercised only without the optional dependency
    raise ImportError(
        "planners.rrt needs OMPL's Python bindings: pip install ompl (the 'test' extra)"
    ) from err

ou.setLogLevel(ou.LogLevel.LOG_ERROR)
_SEEDED = False


def seed(value: int) -> None:
    """Seed OMPL's global random generator (only effective before OMPL first draws a number)."""
    global _SEEDED
    if not _SEEDED:
        ou.RNG.setSeed(int(value))
        _SEEDED = True


class RRTResult(NamedTuple):
    """Raw result of :func:`rrt_connect`.

    Attributes:
        q: ``(K, dof)`` the path's states (start first, goal last), or None when not solved.
        solved: OMPL reported an exact solution.
        time_s: wall time of solve + simplification (seconds).
        edge_checks: number of certified edge checks done.
    """

    q: np.ndarray | None
    solved: bool
    time_s: float
    edge_checks: int


class _CertifiedMotion(ob.MotionValidator):
    """OMPL motion validator that delegates to a certified edge check."""

    def __init__(self, si, dof: int, segment_certified: Callable[[np.ndarray, np.ndarray], bool]):
        super().__init__(si)
        self._dof = dof
        self._ok = segment_certified
        self.count = 0

    def checkMotion(self, a, b):  # OMPL's method name
        self.count += 1
        qa = np.fromiter((a[i] for i in range(self._dof)), np.float64, self._dof)
        qb = np.fromiter((b[i] for i in range(self._dof)), np.float64, self._dof)
        return bool(self._ok(qa, qb))


def rrt_connect(
    state_valid: Callable[[np.ndarray], bool],
    segment_certified: Callable[[np.ndarray, np.ndarray], bool] | None,
    start: np.ndarray,
    goal: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    *,
    time_limit: float = 5.0,
    planner_range: float = 0.0,
    simplify: bool = True,
    resolution: float = np.radians(0.5),
) -> RRTResult:
    """Plan from start to goal with OMPL's RRTConnect.

    Args:
        state_valid: host predicate on one configuration ``(dof,)``.
        segment_certified: host predicate on a straight joint-space edge (qa, qb), or None for
            OMPL's discrete check of ``state_valid`` every ``resolution`` radians along the edge.
        start, goal: ``(dof,)`` joint vectors inside the limits.
        q_lower, q_upper: ``(dof,)`` joint limits (the sampling box).
        time_limit: seconds given to OMPL's solve (simplification comes on top, also time-limited).
        planner_range: RRT step length in joint space (0 = OMPL's default, 20 % of the extent).
        simplify: shortcut and smooth the path with OMPL's simplifier (each edge re-certified).
        resolution: joint-space step (radians) of the discrete edge check (``segment_certified``
            None).
    """
    start = np.asarray(start, np.float64)
    goal = np.asarray(goal, np.float64)
    dof = start.shape[0]
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    for j in range(dof):
        bounds.setLow(j, float(q_lower[j]))
        bounds.setHigh(j, float(q_upper[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    if segment_certified is None:
        # OMPL's own discrete motion check: states every ``resolution`` (radians) along an edge.
        extent = float(np.linalg.norm(np.asarray(q_upper) - np.asarray(q_lower)))
        si.setStateValidityCheckingResolution(float(resolution) / extent)
        motion = None
    else:
        motion = _CertifiedMotion(si, dof, segment_certified)
        si.setMotionValidator(motion)

    def valid(s):
        q = np.fromiter((s[i] for i in range(dof)), np.float64, dof)
        return bool(state_valid(q))

    ss.setStateValidityChecker(valid)
    s0 = space.allocState()
    s1 = space.allocState()
    for j in range(dof):
        s0[j] = float(start[j])
        s1[j] = float(goal[j])
    ss.setStartAndGoalStates(s0, s1)
    planner = og.RRTConnect(si)
    if planner_range > 0:
        planner.setRange(float(planner_range))
    ss.setPlanner(planner)
    t0 = time.perf_counter()
    status = ss.solve(float(time_limit))
    solved = bool(status) and ss.haveExactSolutionPath()
    q = None
    if solved:
        if simplify:
            ss.simplifySolution(max(0.1, 0.2 * time_limit))
        path = ss.getSolutionPath()
        q = np.array(
            [[path.getState(i)[j] for j in range(dof)] for i in range(path.getStateCount())]
        )
    elapsed = time.perf_counter() - t0
    return RRTResult(
        q=q, solved=solved, time_s=elapsed, edge_checks=-1 if motion is None else motion.count
    )
