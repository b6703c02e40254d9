"""Real-time avoidance: a velocity-damper / control-barrier filter on the per-pair distances.

Given the current configuration ``q`` and a commanded joint velocity ``u``, the filter returns

    x* = argmin ||x - u||^2   subject to   grad d_p(q) . x >= -gamma (d_p(q) - d_safe_p)   for all p,

then scales it into the joint velocity limits. The constraint is the discrete form of
``d/dt d_p >= -gamma (d_p - d_safe_p)``: a pair may approach its safety distance at most
exponentially, so the arm slows down near a contact and keeps the tangential part of the command
(it slides past instead of stopping). Pairs far from ``d_safe`` have a very negative right-hand side
and are inactive.

The QP has one constraint per checked pair and a few are active at a time, so it is solved by
Hildreth's dual coordinate ascent (``x = u + sum_p lambda_p a_p``, ``lambda >= 0``), a fixed number of
sweeps in a ``lax.fori_loop`` — exact for one active constraint after one sweep. Two closing steps
keep the result safe whatever the number of sweeps: the velocity is scaled by the largest factor in
[0, 1] that satisfies every constraint whose right-hand side is <= 0 (``x = 0`` satisfies those, so
such a factor exists), and then by the largest factor that respects the velocity limits (scaling
towards 0 keeps those same constraints satisfied). A pair that is already inside ``d_safe`` (right-hand
side > 0) gets the best effort of the QP only.

Time discretisation: executing ``x`` for one control period T changes ``d_p`` by
``T grad d_p . x + O(T^2 |x|^2)``, so ``d_p - d_safe_p`` shrinks at most by the factor
``(1 - gamma T)`` per period up to the second-order term; keep ``gamma T <= 0.5`` (the default
``gamma`` is chosen from T by :func:`make_filter`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

Array = jax.Array


class FilterResult(NamedTuple):
    """Output of one filter step.

    Attributes:
        velocity: ``(dof,)`` the filtered joint velocity (rad/s or m/s).
        distances: ``(P,)`` exact per-pair distances at q (metres).
        active: ``(P,)`` bool, constraints with a positive multiplier.
        scale: the safety/limit scaling factor applied after the QP (1 = none).
    """

    velocity: Array
    distances: Array
    active: Array
    scale: Array


def barrier_qp(
    u: Array,
    A: Array,
    b: Array,
    v_max: Array,
    sweeps: int = 10,
) -> tuple[Array, Array, Array]:
    """Solve ``min ||x - u||^2 s.t. A x >= b`` (Hildreth), then scale into ``|x_j| <= v_max_j``.

    ``u`` ``(dof,)``, ``A`` ``(P, dof)``, ``b`` ``(P,)``, ``v_max`` ``(dof,)``.
    Returns ``(x, lambda, scale)``.
    """
    # Rows with zero gradient (parallel contact at a kink, or a NaN guard) get a unit norm so the
    # division is finite; their multiplier stays at 0 unless b > 0.
    norms2 = jnp.sum(A * A, axis=1)
    safe_norms2 = jnp.where(norms2 > 1e-12, norms2, 1.0)

    def sweep(_, carry):
        x, lam = carry

        def one(i, carry):
            x, lam = carry
            a = A[i]
            step = (b[i] - a @ x) / safe_norms2[i]
            new = jnp.maximum(lam[i] + step, 0.0)
            x = x + (new - lam[i]) * a
            return x, lam.at[i].set(new)

        return jax.lax.fori_loop(0, A.shape[0], one, (x, lam))

    x, lam = jax.lax.fori_loop(0, sweeps, sweep, (u, jnp.zeros_like(b)))
    # Safety scaling: constraints with b <= 0 hold at x = 0; take the largest s in [0, 1] that
    # keeps all of them (a x >= b with a x < 0 needs s <= b / (a x)).
    ax = A @ x
    need = (b <= 0.0) & (ax < b)
    s_safe = jnp.min(jnp.where(need, b / jnp.where(need, ax, -1.0), 1.0))
    x = x * jnp.clip(s_safe, 0.0, 1.0)
    # Limit scaling towards 0 keeps every b <= 0 constraint satisfied.
    s_lim = jnp.min(jnp.where(jnp.abs(x) > v_max, v_max / jnp.maximum(jnp.abs(x), 1e-30), 1.0))
    x = x * s_lim
    return x, lam, jnp.clip(s_safe, 0.0, 1.0) * s_lim


def make_filter(
    distances_fn: Callable[[Array], Array],
    d_safe: Array,
    v_max: Array,
    control_period: float,
    gamma: float | None = None,
    sweeps: int = 10,
) -> Callable[[Array, Array], FilterResult]:
    """Build the jittable filter ``step(q, u) -> FilterResult``.

    Args:
        distances_fn: differentiable exact per-pair distances ``(dof,) -> (P,)`` metres.
        d_safe: ``(P,)`` or scalar, the distance each pair must stay above (metres).
        v_max: ``(dof,)`` joint velocity limits.
        control_period: T in seconds (only used for the default gamma).
        gamma: barrier rate in 1/s; default ``0.5 / T``.
        sweeps: Hildreth sweeps over all pairs.
    """
    if control_period <= 0:
        raise ValueError(f"make_filter: control_period must be > 0, got {control_period}")
    g = 0.5 / control_period if gamma is None else float(gamma)
    if g <= 0:
        raise ValueError(f"make_filter: gamma must be > 0, got {g}")
    jac = jax.jacfwd(distances_fn)
    d_safe = jnp.asarray(d_safe)
    v_max = jnp.asarray(v_max)

    def step(q, u):
        d = distances_fn(q)
        A = jac(q)  # (P, dof)
        b = -g * (d - d_safe)
        x, lam, scale = barrier_qp(u, A, b, v_max.astype(u.dtype), sweeps)
        # Fail-safe: any non-finite value stops the arm.
        finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(d)) & jnp.all(jnp.isfinite(A))
        x = jnp.where(finite, x, jnp.zeros_like(x))
        return FilterResult(velocity=x, distances=d, active=lam > 0, scale=scale)

    return step


def simulate(
    step: Callable[[Array, Array], FilterResult] | None,
    distances_fn: Callable[[Array], Array],
    q0: Array,
    goal: Array,
    v_max: Array,
    control_period: float,
    steps: int,
    gain: float = 1.0,
) -> tuple[Array, Array, Array]:
    """Closed loop: command ``u = clip(gain (goal - q), -v_max, v_max)``, filter it (``step``; None =
    unfiltered), integrate ``q += T x`` for ``steps`` control periods (``lax.scan``; jittable).

    Returns ``(qs (steps+1, dof), distances (steps+1, P), commanded (steps, dof))``.
    """
    v_max = jnp.asarray(v_max, q0.dtype)

    def body(q, _):
        u = jnp.clip(gain * (goal - q), -v_max, v_max)
        if step is None:
            x, d = u, distances_fn(q)
        else:
            r = step(q, u)
            x, d = r.velocity, r.distances
        return q + control_period * x, (q, d, u)

    q_end, (qs, ds, us) = jax.lax.scan(body, q0, None, length=steps)
    qs = jnp.concatenate([qs, q_end[None]], axis=0)
    ds = jnp.concatenate([ds, distances_fn(q_end)[None]], axis=0)
    return qs, ds, us
