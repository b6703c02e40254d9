"""The result of a plan: :class:`PlanResult`."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class PlanResult(NamedTuple):
    """A planned trajectory (host NumPy values).

    Attributes:
        q: ``(N, dof)`` waypoints, first row the start, last the goal (radians / metres); one row
            when the goal equals the start (:meth:`Planner.stay`).
        t: ``(N,)`` time stamps in seconds (velocity and acceleration limits respected, see
            :mod:`planners.timing`).
        success: True only when the exact, dense verification certified the trajectory.
        clearance: certified lower bound of the clearance along the whole path (metres).
        iterations: optimiser iterations of the returned trajectory (0 for the global stage's
            own path).
        time_s: wall time of the call (seconds, including any compilation on the first call).
        path_length: joint-space length (radians).
        worst_pair: ``(body_a, body_b)`` of the pair that attains ``clearance``.
        message: a one-line reason when not successful ("" otherwise).
        max_acceleration, max_jerk: the trajectory's largest joint acceleration (rad/s^2) and
            jerk (rad/s^3), bounds of the continuous trajectory (:mod:`planners.timing`); NaN
            when there is no trajectory.
    """

    q: np.ndarray
    t: np.ndarray
    success: bool
    clearance: float
    iterations: int
    time_s: float
    path_length: float
    worst_pair: tuple[str, str]
    message: str = ""
    max_acceleration: float = float("nan")
    max_jerk: float = float("nan")


def thinned(res, keep: int = 33):
    """``res`` with about ``keep`` of its samples (the first and last among them), for a picture
    whose markers stay readable; the curves between them are drawn from the same trajectory."""
    n = res.q.shape[0]
    if n <= keep:
        return res
    idx = np.unique(np.linspace(0, n - 1, keep).round().astype(int))
    return res._replace(q=res.q[idx], t=res.t[idx])
