"""Time parameterisation: a smooth trajectory within velocity and acceleration limits.

Two forms, both sampled at ``rows`` times into the ``(K, dof)`` array a plan returns:

* :func:`bspline_trajectory` — the uniform cubic B-spline whose control points are the waypoints,
  with the first and last repeated three times (so it starts and ends exactly at them with zero
  velocity and acceleration), run at a constant parameter rate. Its derivatives are B-splines of
  the control points' differences, which lie in the convex hull of those (the B-spline property):
  ``|q_j'| <= max_k |dC_kj|``, ``|q_j''| <= max_k |d2C_kj|`` (attained: the second derivative is
  piecewise linear), and the jerk is ``d3C`` exactly. The duration is the shortest that keeps every
  joint within ``v_j`` and ``a_j`` by these bounds. The curve cuts the control polygon's corners,
  so it is verified itself: its samples joined by straight lines, with the chord's largest
  deviation from the curve, ``max|q_j''| dt^2 / 8`` per joint, added to the margin
  (:func:`chord_deviation`).
* :func:`stop_and_go` — the polygon itself, each segment run with the minimum-jerk profile
  ``10 s^3 - 15 s^4 + 6 s^5`` (zero velocity and acceleration at every vertex): exactly the
  certified path of the global stage, slower, and always available.

Both are C2 (continuous acceleration, bounded jerk); :class:`Timing` reports the largest joint
velocity, acceleration and jerk (rad/s, rad/s^2, rad/s^3).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Timing(NamedTuple):
    """A time-parameterised trajectory (host NumPy values).

    Attributes:
        q: ``(K, dof)`` samples; first row the start, last the goal.
        t: ``(K,)`` increasing time stamps (seconds), ``t[0] = 0``.
        max_velocity, max_acceleration, max_jerk: largest absolute value over joints and time
            (bounds of the continuous trajectory, not of the samples).
        deviation: ``(dof,)`` largest distance of the continuous trajectory from the straight
            lines between its samples, per joint (radians / metres).
    """

    q: np.ndarray
    t: np.ndarray
    max_velocity: float
    max_acceleration: float
    max_jerk: float
    deviation: np.ndarray


_B = (
    np.array(
        [[1.0, 4.0, 1.0, 0.0], [-3.0, 0.0, 3.0, 0.0], [3.0, -6.0, 3.0, 0.0], [-1.0, 3.0, -3.0, 1.0]]
    )
    / 6.0
)  # uniform cubic B-spline: q(t) = [1, t, t^2, t^3] @ _B @ C[i:i+4]


def _control_points(waypoints: np.ndarray) -> np.ndarray:
    w = np.asarray(waypoints, np.float64)
    return np.concatenate([w[:1], w[:1], w, w[-1:], w[-1:]])


def bspline_trajectory(
    waypoints: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, rows: int = 513
) -> Timing:
    """The clamped uniform cubic B-spline of ``waypoints`` ``(N >= 2, dof)``, timed within the
    limits (see the module docstring), sampled at ``rows`` uniform times."""
    C = _control_points(waypoints)
    n_seg = C.shape[0] - 3
    d1 = np.abs(np.diff(C, axis=0)).max(axis=0)
    d2 = np.abs(np.diff(C, 2, axis=0)).max(axis=0)
    d3 = np.abs(np.diff(C, 3, axis=0)).max(axis=0)
    v_max, a_max = np.asarray(v_max, np.float64), np.asarray(a_max, np.float64)
    # q_dot = q'(u) n_seg / T and q_ddot = q''(u) (n_seg / T)^2 with u in [0, n_seg].
    T = max(float(np.max(n_seg * d1 / v_max)), float(np.max(n_seg * np.sqrt(d2 / a_max))), 1e-9)
    rate = n_seg / T
    u = np.linspace(0.0, n_seg, rows)
    i = np.minimum(np.floor(u).astype(np.int64), n_seg - 1)
    s = u - i
    powers = np.stack([np.ones_like(s), s, s * s, s**3], axis=1)  # (rows, 4)
    basis = powers @ _B  # (rows, 4)
    idx = i[:, None] + np.arange(4)[None, :]
    q = np.einsum("rk,rkd->rd", basis, C[idx])
    q[0], q[-1] = waypoints[0], waypoints[-1]
    du = n_seg / (rows - 1)
    return Timing(
        q=q,
        t=u / rate,
        max_velocity=float(np.max(d1 * rate)),
        max_acceleration=float(np.max(d2 * rate**2)),
        max_jerk=float(np.max(d3 * rate**3)),
        deviation=d2 * du * du / 8.0,
    )


def stop_and_go(vertices: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, rows: int = 513):
    """The polygon ``vertices`` ``(M >= 2, dof)``, each segment with the minimum-jerk profile and
    the shortest duration within the limits; about ``rows`` samples (at least two per segment, so
    every vertex is a sample and the samples lie on the polygon: ``deviation`` is 0)."""
    V = np.asarray(vertices, np.float64)
    v_max, a_max = np.asarray(v_max, np.float64), np.asarray(a_max, np.float64)
    dq = np.abs(np.diff(V, axis=0))  # (M-1, dof)
    # Minimum-jerk: peak velocity 1.875 |dq| / T, peak acceleration 10 / sqrt(3) |dq| / T^2,
    # peak jerk 60 |dq| / T^3.
    T = np.maximum(
        np.max(1.875 * dq / v_max, axis=1), np.sqrt(np.max(5.7735026919 * dq / a_max, axis=1))
    )
    T = np.maximum(T, 1e-9)
    # Intervals per segment: at least 2, about proportional to its duration, rows - 1 in all
    # when there are few enough segments (the rows of a trajectory stay one compiled size).
    n = np.full(len(T), 2, np.int64)
    spare = rows - 1 - n.sum()
    if spare > 0:
        share = spare * T / T.sum()
        n += np.floor(share).astype(np.int64)
        rest = spare - int(np.floor(share).sum())
        n[np.argsort(-(share - np.floor(share)))[:rest]] += 1
    qs, ts, t0 = [V[:1]], [np.zeros(1)], 0.0
    for k in range(len(T)):
        tau = np.arange(1, n[k] + 1) / n[k]
        sig = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        qs.append(V[k] + sig[:, None] * (V[k + 1] - V[k]))
        ts.append(t0 + tau * T[k])
        t0 += T[k]
    q = np.concatenate(qs)
    q[-1] = V[-1]
    return Timing(
        q=q,
        t=np.concatenate(ts),
        max_velocity=float(np.max(1.875 * dq / T[:, None])),
        max_acceleration=float(np.max(5.7735026919 * dq / T[:, None] ** 2)),
        max_jerk=float(np.max(60.0 * dq / T[:, None] ** 3)),
        deviation=np.zeros(V.shape[1]),
    )


def chord_deviation(reach: np.ndarray, deviation: np.ndarray) -> float:
    """Largest per-pair motion bound (metres) of a joint deviation ``(dof,)``: what the distances
    of the continuous trajectory can lose against the straight lines between its samples."""
    return float(np.max(np.asarray(reach) @ np.asarray(deviation), initial=0.0))
