"""Continuous-safety verification of a piecewise-linear joint trajectory with the exact checker.

The bound (the same one as the monitor's per-pair threshold, eq. 3 of the paper, with ``v_j T``
replaced by the joint displacement): when the joints move along a path ``q(s)``, a point of body B at
distance ``r`` from joint j's axis moves by at most ``r |dq_j|`` for an infinitesimal rotation
``dq_j`` of joint j (``|dq_j|`` for a prismatic joint). Only the joints on the tree path between the
two bodies of a pair change their relative pose. With ``rho[p, j]`` a configuration-independent
upper bound on the distance from joint j's axis of every point of the body that joint j moves in pair
p (0 for joints off the path), the relative displacement of the pair between path positions
``s_a < s_b`` is at most

    S_p(s_b) - S_p(s_a),   S_p(s) = integral_0^s sum_j rho[p, j] |q_j'(u)| du,

an arc length along the path in a per-pair metric. The signed distance of two convex sets is
``max_n -h_A(n) - h_B(-n)`` (support functions ``h``), which changes by at most the largest point
displacement, in the clearance and in the penetration regime alike; a body-pair distance is a
minimum of such functions, so it is 1-Lipschitz in ``S_p`` as well. Hence between two samples
``a, b`` with exact distances ``d_a, d_b`` and ``L = S_p(s_b) - S_p(s_a)``:

    d_p(s) >= max(d_a - (S_p(s) - S_p(s_a)), d_b - (S_p(s_b) - S_p(s))) >= (d_a + d_b - L) / 2.

The verifier samples the path uniformly in the largest per-pair metric (so the step bounds the
motion of every pair), evaluates the exact per-pair distances at every sample, and reports the
certified lower bound ``min over samples and pairs of min(d_a, d_b, (d_a + d_b - L) / 2)``. A plan
is verified when that bound is at least the margin, the step (largest ``L``) is at most the margin,
every waypoint is within the joint limits (the box is convex, so the segments are too) and every
value is finite. The certificate inherits the exact checker's own tolerance, nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

Array = jax.Array


class Verification(NamedTuple):
    """Result of :func:`verify_path` (all fields are arrays; batch axes lead under vmap).

    Attributes:
        ok: True when the path is certified (see the module docstring).
        clearance: certified lower bound of the minimum clearance over the continuous path (metres).
        min_sample_distance: smallest exact distance at the samples (metres, >= clearance).
        max_step: largest per-pair motion bound between consecutive samples (metres).
        worst_pair: index of the pair that attains ``clearance``.
        worst_s: start of the worst interval as a fraction of the path (in the largest-pair metric).
        within_limits: every waypoint inside ``[q_lower, q_upper]``.
    """

    ok: Array
    clearance: Array
    min_sample_distance: Array
    max_step: Array
    worst_pair: Array
    worst_s: Array
    within_limits: Array


def segment_bounds(q: Array, reach: Array) -> Array:
    """Per-segment, per-pair motion bounds ``L[k, p] = sum_j reach[p, j] |q[k+1, j] - q[k, j]|``.

    ``q`` ``(N, dof)``, ``reach`` ``(P, dof)`` metres (per radian for revolute joints, 1 for
    prismatic ones) -> ``(N-1, P)`` metres.
    """
    dq = jnp.abs(q[1:] - q[:-1])  # (N-1, dof)
    return dq @ reach.T


def dense_samples(q: Array, reach: Array, n_samples: int) -> tuple[Array, Array]:
    """Sample the piecewise-linear path uniformly in the largest per-pair motion metric.

    Returns ``(qs (M, dof), S (M, P))``: the sampled configurations (first = q[0], last = q[-1]) and
    the per-pair cumulative motion bound ``S_p`` at each sample (metres).
    """
    L = segment_bounds(q, reach)  # (N-1, P)
    m = jnp.max(L, axis=1)  # (N-1,) the metric used for spacing
    C = jnp.concatenate([jnp.zeros((1,), m.dtype), jnp.cumsum(m)])  # (N,)
    Cp = jnp.concatenate([jnp.zeros((1, L.shape[1]), L.dtype), jnp.cumsum(L, axis=0)])  # (N, P)
    u = jnp.linspace(0.0, 1.0, n_samples, dtype=q.dtype) * C[-1]
    n_seg = q.shape[0] - 1
    k = jnp.clip(jnp.searchsorted(C, u, side="right") - 1, 0, n_seg - 1)
    # A zero-length segment (repeated waypoint) has m = 0: any fraction is the same point.
    frac = jnp.clip((u - C[k]) / jnp.maximum(m[k], 1e-30), 0.0, 1.0)
    qs = q[k] + frac[:, None] * (q[k + 1] - q[k])
    # The last sample is the goal exactly (u = C[-1] may land on k = n_seg - 1, frac = 1 already).
    qs = qs.at[-1].set(q[-1])
    S = Cp[k] + frac[:, None] * L[k]
    S = S.at[-1].set(Cp[-1])
    return qs, S


def certified_lower_bound(d: Array, S: Array) -> Array:
    """Per-interval, per-pair certified lower bound ``(M-1, P)`` from sample distances and metric.

    ``d`` ``(M, P)`` exact distances at the samples, ``S`` ``(M, P)`` cumulative motion bounds.
    """
    da, db = d[:-1], d[1:]
    L = S[1:] - S[:-1]
    return jnp.minimum(jnp.minimum(da, db), 0.5 * (da + db - L))


def verify_path(
    distances_fn: Callable[[Array], Array] | None,
    reach: Array,
    q: Array,
    q_lower: Array,
    q_upper: Array,
    margin: float | Array,
    n_samples: int = 2048,
    max_step: float | Array | None = None,
    lower_fn: Callable[[Array], Array] | None = None,
    n_exact: int = 0,
) -> Verification:
    """Certify a piecewise-linear joint path with the exact per-pair distances.

    Args:
        distances_fn: exact per-pair signed distances, batched: ``(M, dof) -> (M, P)`` metres.
        reach: ``(P, dof)`` per-pair reach bounds (see the module docstring).
        q: ``(N, dof)`` waypoints.
        q_lower, q_upper: ``(dof,)`` joint position limits.
        margin: required clearance in metres.
        n_samples: M, samples along the path (static).
        max_step: largest allowed motion bound between samples (metres); default ``margin``.
        lower_fn: optional cheap per-pair *lower bound* of the exact distances, batched like
            ``distances_fn`` (e.g. capsules around the cylinders). When given, it is evaluated at
            every sample and the exact ``distances_fn`` only at the ``n_exact`` samples where the
            bound is smallest; the certificate stays valid because it is monotone in the sample
            distances and every value used is at most the exact one.
        n_exact: number of exact evaluations with ``lower_fn`` (static).
    Returns:
        a :class:`Verification`. Traceable; no host round-trip.
    """
    if n_samples < 2:
        raise ValueError(f"verify_path: n_samples must be >= 2, got {n_samples}")
    margin = jnp.asarray(margin, q.dtype)
    q_lower = jnp.asarray(q_lower, q.dtype)
    q_upper = jnp.asarray(q_upper, q.dtype)
    step_limit = margin if max_step is None else jnp.asarray(max_step, q.dtype)
    qs, S = dense_samples(q, reach, n_samples)
    if lower_fn is None:
        d = distances_fn(qs)  # (M, P)
    else:
        d = lower_fn(qs)  # (M, P), <= exact
        if n_exact > 0 and distances_fn is not None:
            # Exact distances where the bound is closest to failing; max() keeps the larger of
            # two values that are both at most the truth (up to the exact kernel's tolerance).
            score = jnp.min(d, axis=1)
            score = jnp.where(jnp.isnan(score), -jnp.inf, score)
            _, idx = jax.lax.top_k(-score, min(n_exact, n_samples))

            def refine(d):
                return d.at[idx].set(jnp.maximum(d[idx], distances_fn(qs[idx])))

            # The exact kernel runs only when the bound alone does not certify the path.
            enough = jnp.min(certified_lower_bound(d, S)) >= margin
            d = jax.lax.cond(enough, lambda d: d, refine, d)
    return certify(d, S, q, q_lower, q_upper, margin, step_limit)


def certify(
    d: Array, S: Array, q: Array, q_lower: Array, q_upper: Array, margin, step_limit
) -> Verification:
    """The :class:`Verification` of a path ``q`` ``(N, dof)`` from its samples' distances ``d``
    ``(M, P)`` (each at most the exact one) and cumulative motion bounds ``S`` ``(M, P)``
    (:func:`dense_samples`); the last step of :func:`verify_path`, for callers that compute the
    sample distances themselves."""
    n_samples = d.shape[0]
    lb = certified_lower_bound(d, S)  # (M-1, P)
    flat = jnp.argmin(lb)
    i, p = jnp.divmod(flat, lb.shape[1])
    clearance = lb.reshape(-1)[flat]
    steps = S[1:] - S[:-1]
    step = jnp.max(steps)
    within = jnp.all((q >= q_lower[None, :]) & (q <= q_upper[None, :]))
    finite = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(d))
    # NaN compares False, so a NaN clearance or step cannot pass either.
    ok = finite & within & (clearance >= margin) & (step <= step_limit)
    return Verification(
        ok=ok,
        clearance=clearance,
        min_sample_distance=jnp.min(d),
        max_step=step,
        worst_pair=p,
        worst_s=i.astype(q.dtype) / (n_samples - 1),
        within_limits=within,
    )
