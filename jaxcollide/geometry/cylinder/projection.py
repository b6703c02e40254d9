"""Alternating projection between two cylinders: an upper bound and the separated case's candidate.

From the closest points of the two axes (the capsule solution), rounds of projecting onto A, then
onto B, give a point of each: their distance bounds the signed distance from above, and for
separated cylinders their direction converges to the minimiser of h. That direction, and it snapped
onto each kink circle, are candidates of the search (:mod:`.search`) and of the certificate
(:mod:`.certificates`): on robot pairs with perpendicular axes the local solvers can stop short of
a separated minimum that they reach (test_separated_robot_pair_regressions in
tests/test_cylinder.py).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.kinks import on_circle, snap
from jaxcollide.geometry.primitives import segment_params_v3

# Alternating-projection rounds of the search's candidate, per dtype (float64, float32).
PROJECTION_ITERS = 8
PROJECTION_ITERS_F32 = 4


def _project(x, c, u, hl, r):
    """The point of the cylinder (centre ``c``, unit axis ``u``, half length ``hl``, radius ``r``)
    closest to ``x``: clamp the axial coordinate to the axis, the radial offset to the radius."""
    rel = v3.sub(x, c)
    t = v3.dot(rel, u)
    rad = v3.axpy(rel, -t, u)
    rl2 = v3.dot(rad, rad)
    f = jnp.where(rl2 > r * r, r * lax.rsqrt(jnp.maximum(rl2, 1e-30)), 1.0)
    return v3.add(v3.axpy(c, jnp.clip(t, -hl, hl), u), v3.scale(f, rad))


def axes_closest(d, a, al, b, be):
    """The closest points of the two axis segments (A's centred at ``d``, B's at the origin):
    the capsule solution, where the projection starts and the certificate's depth bound looks."""
    p0a, p1a = v3.axpy(d, -al, a), v3.axpy(d, al, a)
    p0b, p1b = v3.scale(-be, b), v3.scale(be, b)
    s, t, d1, d2 = segment_params_v3(p0a, p1a, p0b, p1b)
    return v3.axpy(p0a, s, d1), v3.axpy(p0b, t, d2)


def _projection(d, a, al, ra, b, be, rb, iters: int):
    """Alternating projection between A (centre ``d``) and B (centre 0), started from the closest
    points of the two axes (the capsule solution). Returns ``(upper, n)``: the distance between the
    final points, one of A and one of B (an upper bound of sd for ANY such pair, also when they
    overlap), and the unit direction from A's point to B's. For separated cylinders the points
    converge to the closest points, and ``-h(n)`` to sd."""
    zero = 0.0 * d[0]
    _, pb = axes_closest(d, a, al, b, be)
    origin = (zero, zero, zero)
    wa = _project(pb, d, a, al, ra)
    wb = _project(wa, origin, b, be, rb)

    def body(_, w):  # a loop, not unrolled: the rounds would multiply every program's compile time
        wa = _project(w[1], d, a, al, ra)
        return wa, _project(wa, origin, b, be, rb)

    wa, wb = lax.fori_loop(0, iters, body, (wa, wb))
    gap = v3.sub(wb, wa)
    return v3.safe_norm(gap), v3.safe_normalize(gap, a)


def projection_candidates(d, a, al, ra, b, be, rb, iters: int):
    """:func:`_projection`'s ``(upper, n)``, with ``n`` snapped onto the kink circles a.n = 0 and
    b.n = 0: ``(upper, n, (snap_a, snap_b), (coef_a, coef_b))``, the coefficients in
    :func:`.kinks.on_circle`'s form (what the search and the certificate both add)."""
    upper, n = _projection(d, a, al, ra, b, be, rb, iters)
    ua, va = v3.perp_basis(a)
    ub, vb = v3.perp_basis(b)
    coef_a, coef_b = snap(n, ua, va, False), snap(n, ub, vb, True)
    snaps = (on_circle(ua, va, *coef_a, False), on_circle(ub, vb, *coef_b, True))
    return upper, n, snaps, (coef_a, coef_b)
