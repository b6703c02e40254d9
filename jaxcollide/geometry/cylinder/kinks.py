"""Candidates on the kink circles: the side of one cylinder against the rim or side of the other.

On the circle a.n = 0 (n perpendicular to A's axis, so that A's side faces B) h is, on each smooth
branch sign(b.n), a linear term plus the support function of the ellipse that B's end disc projects
to in the circle's plane: its minimum over the circle is where that ellipse is closest to a point
(:mod:`.ellipse`). The circle b.n = 0 is the same problem with the roles swapped. Side against side
for parallel axes lies on both circles. A candidate is kept as its coefficients ``(cu, cv)`` in the
circle's frame ``(u, v)`` (:func:`on_circle`), so that it stays on the circle when the axis turns
(the gradient of a minimum on a kink: :mod:`.solve`).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.ellipse import (
    ELLIPSE_ITERS_F32,
    ELLIPSE_ITERS_F64,
    ellipse_normal,
    ellipse_polish,
)


def _circle_problems(d, a, b, be, rb):
    """The 2-D problems on the kink circle a.n = 0 (the side of A against the rim or side of B).

    On the circle, n = cos t u + sin t v and, on each smooth branch sigma = sign(b.n),
    h = (d + sigma be b).n + r_A + rb sqrt(1 - (b.n)^2): a linear term plus the support function of
    the ellipse that B's disc projects to in the plane of the circle (semi-axes rb along a x b and
    rb |a.b| along the projection of b). Its minimum over the circle is minus the signed distance from
    the point -(d + sigma be b) to that ellipse, attained at the ellipse's outward normal at the closest
    boundary point: solved globally (outside or inside) by :func:`ellipse_normal`.

    Returns the circle's frame ``(u, v)``, the ellipse frame ``(wh, bh)`` in (u, v) coordinates, the
    semi-axes ``(e0, e1)`` and the point ``q = (q0, q1)`` of each branch (held constant for the
    gradient; the circle's frame stays differentiable, so a candidate stays exactly on the circle)."""
    sg = lax.stop_gradient
    u, v = v3.perp_basis(a)
    bu, bv = sg(v3.dot(b, u)), sg(v3.dot(b, v))
    bl2 = bu * bu + bv * bv
    ok = bl2 > 1e-30
    inv = lax.rsqrt(jnp.where(ok, bl2, 1.0))
    # Ellipse frame in (u, v) coordinates: major axis w_hat (perpendicular to b's projection), minor
    # axis b_hat (along it); parallel axes give a circle, any frame.
    bh = (jnp.where(ok, bu * inv, 1.0), jnp.where(ok, bv * inv, 0.0))
    wh = (-bh[1], bh[0])
    e0 = sg(rb)
    e1 = sg(rb * jnp.abs(v3.dot(a, b)))
    du, dv = sg(v3.dot(d, u)), sg(v3.dot(d, v))
    qs = []
    for sign in (1.0, -1.0):
        pu = du + sign * sg(be) * bu
        pv = dv + sign * sg(be) * bv
        # q = -P in the ellipse frame.
        qs.append((-(pu * wh[0] + pv * wh[1]), -(pu * bh[0] + pv * bh[1])))
    return (u, v), (wh, bh), (e0, e1), qs


def circle_candidates(d, a, al, ra, b, be, rb, batch, dtype):
    """Candidate directions on both kink circles: a.n = 0 (A's side against B) and b.n = 0 (B's side
    against A; h(n) for B - A is h(-n) with d -> -d, so that circle is solved with the roles swapped
    and its directions flipped back). Per circle and branch: the ellipse normal at the closest point,
    and, for penetration (q inside the ellipse), where the minimum on this branch's side of the major
    axis may be the second local minimum, one seeded from the reflected point and polished. All
    eight ellipse problems are solved in one stacked loop, the four polishes in another (one
    loop per stage keeps the program small; many sibling loops also drew a miscompiled gradient
    from XLA's CPU backend)."""
    circles = [_circle_problems(d, a, b, be, rb), _circle_problems(v3.neg(d), b, a, al, ra)]
    iters = ELLIPSE_ITERS_F64 if dtype == jnp.float64 else ELLIPSE_ITERS_F32

    def stack(xs):
        return jnp.stack([jnp.broadcast_to(x, batch) for x in xs], 0)

    # Problem k: circle k // 4, branch (k // 2) % 2, reflected if k is odd.
    q0 = stack([q[0] for c in circles for q in c[3] for _ in (0, 1)])
    q1 = stack([q[1] * s for c in circles for q in c[3] for s in (1.0, -1.0)])
    e0 = stack([c[2][0] for c in circles for _ in range(4)])
    e1 = stack([c[2][1] for c in circles for _ in range(4)])
    m0, m1 = ellipse_normal(q0, q1, e0, e1, iters)
    # Polish the reflected seeds against the unreflected points.
    r = slice(1, None, 2)
    p0, p1 = ellipse_polish(q0[r], -q1[r], e0[r], e1[r], m0[r], m1[r])
    m0 = m0.at[r].set(p0)
    m1 = m1.at[r].set(p1)
    out, coef = [], []
    for k in range(8):
        (u, v), (wh, bh), _, _ = circles[k // 4]
        cu = m0[k] * wh[0] + m1[k] * bh[0]
        cv = m0[k] * wh[1] + m1[k] * bh[1]
        out.append(on_circle(u, v, cu, cv, flip=k >= 4))
        coef.append((cu, cv))
    return out, coef


def on_circle(u, v, cu, cv, flip: bool):
    """The direction ``cu u + cv v`` of the kink circle spanned by ``(u, v)``, negated with
    ``flip`` (the circle b.n = 0 is solved for B - A)."""
    n = v3.add(v3.scale(cu, u), v3.scale(cv, v))
    return v3.neg(n) if flip else n


def snap(n, u, v, flip: bool):
    """``n`` projected onto the kink circle spanned by ``(u, v)`` as unit coefficients in that frame
    (:func:`on_circle`'s form); any point of the circle where ``n`` is at its pole."""
    sign = -1.0 if flip else 1.0
    return unit_coef(sign * v3.dot(n, u), sign * v3.dot(n, v), 1e-12)


def unit_coef(cu, cv, tiny):
    """Circle coefficients ``(cu, cv)`` scaled to unit length, ``(1, 0)`` where
    ``cu^2 + cv^2 <= tiny``."""
    r2 = cu * cu + cv * cv
    ok = r2 > tiny
    k = lax.rsqrt(jnp.where(ok, r2, 1.0))
    return jnp.where(ok, cu * k, 1.0), jnp.where(ok, cv * k, 0.0)
