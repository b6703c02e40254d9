"""Proofs that no path exists: walls across a joint that every configuration on them violates.

A checked pair whose distance depends on two joints only, ``j`` and ``k`` (``rho[p]`` of
:func:`jaxcollide.monitor.motion_radii` is zero elsewhere: the other joints do not move the two
bodies relative to each other), is a function ``d_p(q_j, q_k)``. If at ``q_j = c`` it is below the
margin for every ``q_k`` within the limits, ``q_j = c`` is a *wall*: a continuous path within the
limits from ``q_j < c`` to ``q_j > c`` passes ``q_j = c`` and there violates the margin, whatever the
other joints do. The same holds for a pair that depends on ``q_j`` alone.

The proof samples ``q_k`` on a grid of spacing ``h`` and evaluates an upper bound of the distance
(:func:`jaxcollide.bounds.inner_bound_robot`: every cylinder shrunk to a capsule inside it, closed
form): between grid points ``d_p`` exceeds a grid value by at most ``rho[p, k] h / 2`` (the reach
bound of :mod:`planners.verify`), so ``max_grid d_p + rho[p, k] h / 2 < margin - tol`` proves the
wall (``tol`` covers round-off). Candidate values ``c`` come from a sweep of
``q_j`` with ``q_k`` at the middle of its range. On the paper arm this finds the joint-4 fold: at
``q4 = -90 deg`` (and ``270 deg``) the lower boom lies on the upper one for every ``q3``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide import bounds
from jaxcollide.check import pair_distances


class Wall(NamedTuple):
    """A proven wall: every configuration with ``q[joint] == value`` has pair ``pair`` closer than
    the margin (its largest distance there is at most ``bound`` metres)."""

    joint: int
    value: float
    pair: int
    bound: float


def find_walls(
    robot,
    reach: np.ndarray,
    margin: float,
    *,
    sweep_step: float = np.radians(1.0),
    proof_step: float = np.radians(0.25),
    tol: float = 1e-3,
    chunk: int = 512,
) -> list[Wall]:
    """Every proven wall of ``robot`` at ``margin`` (see the module docstring); ``[]`` if none."""
    reach = np.asarray(reach)
    lo, hi = np.asarray(robot.q_lower, np.float64), np.asarray(robot.q_upper, np.float64)
    dt = jnp.result_type(float)
    inner = bounds.inner_bound_robot(robot)  # same pairs; distances >= the robot's
    upper = jax.jit(lambda q: pair_distances(inner, q))

    def distances(qs: np.ndarray, p: int) -> np.ndarray:
        out = []
        for a in range(0, len(qs), chunk):
            part = qs[a : a + chunk]
            pad = np.repeat(part[:1], chunk - len(part), axis=0)
            d = np.asarray(upper(jnp.asarray(np.concatenate([part, pad]), dt)))[: len(part), p]
            out.append(d)
        return np.concatenate(out)

    walls: list[Wall] = []
    mid = 0.5 * (lo + hi)
    for p in range(reach.shape[0]):
        joints = np.flatnonzero(reach[p] > 0)
        if not 1 <= len(joints) <= 2:
            continue
        for j in joints:
            others = [k for k in joints if k != j]
            c = np.arange(lo[j], hi[j] + 1e-12, sweep_step)
            qs = np.repeat(mid[None], len(c), axis=0)
            qs[:, j] = c
            d = distances(qs, p)
            for value in _run_minima(c, d, margin - tol):
                if not others:
                    walls.append(Wall(int(j), float(value), p, float("nan")))
                    continue
                k = others[0]
                n = int(np.ceil((hi[k] - lo[k]) / proof_step)) + 1
                grid = np.linspace(lo[k], hi[k], n)
                h = (hi[k] - lo[k]) / max(n - 1, 1)
                qs = np.repeat(mid[None], n, axis=0)
                qs[:, j], qs[:, k] = value, grid
                top = float(distances(qs, p).max()) + reach[p, k] * h / 2
                if top < margin - tol:
                    walls.append(Wall(int(j), float(value), p, top))
    return walls


def _run_minima(c: np.ndarray, d: np.ndarray, below: float) -> list[float]:
    """The value of ``c`` where ``d`` is smallest in each run of consecutive ``d < below``."""
    out, k = [], 0
    bad = d < below
    while k < len(c):
        if not bad[k]:
            k += 1
            continue
        e = k
        while e < len(c) and bad[e]:
            e += 1
        out.append(float(c[k + int(np.argmin(d[k:e]))]))
        k = e
    return out


def blocking_wall(walls: list[Wall], start: np.ndarray, goal: np.ndarray) -> Wall | None:
    """The first wall that separates ``start`` from ``goal`` (its value between theirs), or None."""
    for w in walls:
        a, b = sorted((float(start[w.joint]), float(goal[w.joint])))
        if a <= w.value <= b:
            return w
    return None
