"""The 2-D problem of a kink circle: where on an ellipse a point is closest, as the outward normal.

On a kink circle h is a linear term plus the support function of an ellipse (the other cylinder's
end disc seen along the circle's axis, :mod:`.kinks`), so its minimum over the circle is minus the
signed distance from a point q to that ellipse, attained at the ellipse's outward normal at the
boundary point closest to q. :func:`ellipse_normal` finds that normal for q inside or outside;
:func:`ellipse_polish` refines a seed to the nearby local minimum (for q inside, the one on the
other side of the major axis). tests/test_ellipse.py checks both against a brute-force minimiser.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry.primitives import safe_div

# Newton iterations of ellipse_normal, the fewest that meet each dtype's tolerance on the
# adversarial problems of tests/test_ellipse.py (float32: a value error of a few 1e-6 m, well inside
# the kernel's 1e-4 m; float64: 1e-10 relative), whose slowest lie near the evolute's cusp.
ELLIPSE_ITERS_F32 = 8
ELLIPSE_ITERS_F64 = 16


def ellipse_normal(q0, q1, e0, e1, iters):
    """Outward unit normal (2-D) of the ellipse x0^2/e0^2 + x1^2/e1^2 = 1 (e0 >= e1) at the boundary
    point closest to q, for q outside or inside (Eberly's root of F(s) = (e0 y0/(s + e0^2 - e1^2))^2
    + (e1 y1/s)^2 - 1, s = t + e1^2, on the first-quadrant reflection y = |q|).

    F is convex and decreasing for s > 0, so Newton's method started left of the root climbs to it
    monotonically (each tangent stays below F, so no step overshoots): no bracket, no safeguard, one
    loop-carried array (a safeguarded Newton, whose loop carries a bracket too, compiles on XLA's
    CPU backend into several kernels per iteration, each another pass over the stacked problems).
    The start is the larger of two lower
    bounds of the root that follow from its upper bound S = |(e0 y0, e1 y1)| (F(S) <= 0):
    c0/(s+k)^2 = 1 - c1/s^2 >= 1 - c1/S^2 gives s >= S - k, and c1/s^2 = 1 - c0/(s+k)^2 >=
    1 - c0/(S+k)^2 gives s >= (S+k) sqrt(c1/(c1 + k(2S+k))) (both written without cancellation;
    c0 = (e0 y0)^2, c1 = (e1 y1)^2, k = e0^2 - e1^2).
    Slowest are points near the evolute's cusp on the major axis, where the root is a near-triple
    one."""
    tiny = 1e-15
    y0 = jnp.maximum(jnp.abs(q0), tiny)
    y1 = jnp.maximum(jnp.abs(q1), tiny)
    e0 = jnp.maximum(e0, tiny)
    e1 = jnp.maximum(e1, tiny)
    k = jnp.maximum(e0 * e0 - e1 * e1, 0.0)
    # F = (p0/(s+k))^2 + (p1/s)^2 - 1, the ratios formed before squaring: p1 = e1 y1 underflows
    # when squared in float32 for a thin ellipse and a point near its major axis (and XLA's CPU
    # backend flushes subnormals to zero), while s >= p1 keeps p1/s <= 1.
    p0, p1 = e0 * y0, e1 * y1
    big = jnp.sqrt(p0 * p0 + p1 * p1)
    s = jnp.maximum(big - k, safe_div((big + k) * p1, jnp.sqrt(p1 * p1 + k * (2.0 * big + k))))
    s = jnp.maximum(s, p1)

    def body(_, s):
        r0, r1 = 1.0 / (s + k), 1.0 / s
        t0, t1 = p0 * r0, p1 * r1
        a0, a1 = t0 * t0, t1 * t1
        return s + safe_div(a0 + a1 - 1.0, 2.0 * (a0 * r0 + a1 * r1))

    s = lax.fori_loop(0, iters, body, s)
    m1 = jnp.where(q1 >= 0, 1.0, -1.0) * y1 / s
    m0 = jnp.where(q0 >= 0, 1.0, -1.0) * y0 / (s + k)
    inv = lax.rsqrt(m0 * m0 + m1 * m1)
    return m0 * inv, m1 * inv


def ellipse_polish(q0, q1, e0, e1, m0, m1, iters=5):
    """Newton in the angle p of e = (cos p, sin p) on g(p) = sqrt(e0^2 cos^2 + e1^2 sin^2) - q.e,
    from the unit direction (m0, m1): finds the local minimum near the seed (for a point inside the
    ellipse, the second local minimum on the other side of the major axis). The angle is never
    formed: a step dp turns (cos p, sin p) by atan(dp) (one rsqrt, no trigonometric functions, which
    cost tens of multiply-adds each); near the minimum atan(dp) = dp to third order."""
    k = e1 * e1 - e0 * e0

    def body(_, cs):
        c, s = cs
        r = jnp.sqrt(jnp.maximum(e0 * e0 * c * c + e1 * e1 * s * s, 1e-30))
        r1 = k * s * c / r
        r2 = (k * (c * c - s * s) - r1 * r1) / r
        g1 = r1 + q0 * s - q1 * c
        g2 = r2 + q0 * c + q1 * s
        step = jnp.clip(jnp.where(g2 > 0, -safe_div(g1, g2), -0.1 * jnp.sign(g1)), -0.3, 0.3)
        inv = lax.rsqrt(1.0 + step * step)
        return (c - s * step) * inv, (s + c * step) * inv

    return lax.fori_loop(0, iters, body, (m0, m1))
