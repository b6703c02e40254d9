"""Exact signed distances between flat-capped cylinders (and capsule/sphere against a cylinder).

Every kernel is written for ONE pair (3-vectors and scalars, no batch axes); the dispatch in
:mod:`jaxcollide.geometry.distance` vmaps them. Each returns ``(sd, n)``: the signed distance in metres
(positive = clearance, negative = penetration depth, the shortest translation of B that separates the
pair) and the unit normal ``n`` pointing from A to B (``p_b = p_a + sd * n`` for the witness points).

Signatures (A first, in the dispatch table's kind order sphere < capsule < cylinder)::

    cylinder_cylinder(p0a, p1a, ra, p0b, p1b, rb) -> (sd, n)
    capsule_cylinder(p0a, p1a, ra, p0b, p1b, rb)  -> (sd, n)   # A is the capsule
    sphere_cylinder(ca, ra, p0b, p1b, rb)         -> (sd, n)   # A is the sphere

Method (separating-axis / support-function form). With d = c_A - c_B, half lengths hl, unit axes a, b,
the support function of the Minkowski difference K = A + (-B) is, for a unit direction n,

    h(n) = d.n + hl_A |a.n| + r_A |a x n| + hl_B |b.n| + r_B |b x n|,

and sd = -min_{|n|=1} h(n). For ANY unit n, -h(n) <= sd (n is a separating-axis candidate), so the
kernel returns the best of a set of candidate directions, each a safe lower bound, refined so that the
global minimiser is among them. The minimiser is one of (the paper's Sec. II-A cases):

* the poles n = +-a, +-b: an end face against anything (end face - end face for coaxial axes, end face
  - side for the T shape, end face - rim);
* the cross directions n = +-(a x b)/|a x b|: side against side for skew or intersecting axes;
* a critical point on a kink circle a.n = 0 (or b.n = 0): the side of one against the rim of the other,
  and side against side for parallel axes; a 1-D problem in the circle's angle, solved by sampling
  plus Newton on each smooth branch (sign of b.n);
* a smooth critical point in one of the four sign patterns of (a.n, b.n): rim against rim; a 2-D
  problem, solved by Riemannian Newton on the sphere from the best sampled direction.

In the separated case the sublevel sets {h <= t < 0} are convex cones, so each descent converges to the
global minimum of its piece; penetration is the non-convex part, covered by the samples. Iteration counts
are fixed (no data-dependent control flow). Gradients: the refined directions are held constant
(``stop_gradient``; by the envelope theorem the derivative of a smooth minimum does not see them) while
the structural candidates (poles, cross directions, circle frames) stay differentiable, so ``jax.grad``
is exact where sd is smooth and finite everywhere (parallel and coaxial axes, exact contact, a point on
an axis). NaN in gives NaN out.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry.primitives import safe_div, safe_norm, safe_normalize

Array = jax.Array

__all__ = ["capsule_cylinder", "cylinder_cylinder", "sphere_cylinder"]

# Sampled sphere directions and Riemannian Newton iterations for the rim-rim case.
_SPHERE_SAMPLES = 32
_NEWTON_2D = 12
# The quadratic model of the rim term |a x n| is clamped at |a x n|^2 >= _POLE_CLAMP * 10^-k in Newton
# iteration k: at a pole the cone kink makes the exact model infinitely stiff and Newton could never
# leave a pole seed (seen in float32, where 1 - (a.n)^2 rounds to 0); the clamp then shrinks so that
# minima near a pole still converge. Steps are accepted only if the true value drops.
_POLE_CLAMP = 1e-4


def _dot(x: Array, y: Array) -> Array:
    return jnp.sum(x * y, axis=-1)


def _perp_basis(a: Array) -> tuple[Array, Array]:
    """Two unit vectors completing the unit vector ``a`` to a right-handed orthonormal frame; smooth
    in ``a`` away from the (harmless) switch of the helper axis."""
    ax, ay, az = jnp.abs(a[..., 0]), jnp.abs(a[..., 1]), jnp.abs(a[..., 2])
    use_x = (ax <= ay) & (ax <= az)
    use_y = ~use_x & (ay <= az)
    zero = jnp.zeros_like(ax)
    one = jnp.ones_like(ax)
    e = jnp.stack(
        [
            jnp.where(use_x, one, zero),
            jnp.where(use_y, one, zero),
            jnp.where(use_x | use_y, zero, one),
        ],
        axis=-1,
    )
    # |a x e| >= sqrt(2/3) for the least aligned coordinate axis: the division is always safe.
    u = jnp.cross(a, e)
    u = u * lax.rsqrt(_dot(u, u))[..., None]
    return u, jnp.cross(a, u)


def _h(n, d, a, al, ra, b, be, rb):
    """Support function of A - B at unit directions ``n`` (k, 3); |a x n| rather than
    sqrt(1 - (a.n)^2) keeps it accurate (and its gradient zero, not NaN) at the poles n = +-a."""
    return (
        n @ d
        + al * jnp.abs(n @ a)
        + ra * safe_norm(jnp.cross(a[None], n))
        + be * jnp.abs(n @ b)
        + rb * safe_norm(jnp.cross(b[None], n))
    )


def _fibonacci(count: int, dtype) -> Array:
    i = jnp.arange(count, dtype=dtype) + 0.5
    z = 1.0 - 2.0 * i / count
    rho = jnp.sqrt(1.0 - z * z)
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    return jnp.stack([rho * jnp.cos(phi), rho * jnp.sin(phi), z], axis=-1)


def _ellipse_normal(q0, q1, e0, e1, iters):
    """Outward unit normal (2-D) of the ellipse x0^2/e0^2 + x1^2/e1^2 = 1 (e0 >= e1) at the boundary
    point closest to q, for q outside or inside (Eberly's root of F(s) = (e0 y0/(s + e0^2 - e1^2))^2
    + (e1 y1/s)^2 - 1, s = t + e1^2, on the first-quadrant reflection y = |q|). The root is bracketed
    by [e1 y1, |(e0 y0, e1 y1)|] where F changes sign; safeguarded Newton in u = log s (bisection
    when a step leaves the bracket) keeps thin ellipses and points near the axes well conditioned."""
    tiny = 1e-15
    y0 = jnp.maximum(jnp.abs(q0), tiny)
    y1 = jnp.maximum(jnp.abs(q1), tiny)
    e0 = jnp.maximum(e0, tiny)
    e1 = jnp.maximum(e1, tiny)
    k = jnp.maximum(e0 * e0 - e1 * e1, 0.0)
    c0, c1 = (e0 * y0) ** 2, (e1 * y1) ** 2
    lo = jnp.log(e1 * y1)
    hi = 0.5 * jnp.log(c0 + c1)

    def body(_, state):
        lo, hi, u = state
        s = jnp.exp(u)
        r0, r1 = 1.0 / (s + k), 1.0 / s
        f = c0 * r0 * r0 + c1 * r1 * r1 - 1.0
        df = -2.0 * s * (c0 * r0 * r0 * r0 + c1 * r1 * r1 * r1)  # dF/du
        lo = jnp.where(f > 0, u, lo)
        hi = jnp.where(f > 0, hi, u)
        un = u - safe_div(f, df)
        un = jnp.where((un > lo) & (un < hi), un, 0.5 * (lo + hi))
        return lo, hi, un

    _, _, u = lax.fori_loop(0, iters, body, (lo, hi, 0.5 * (lo + hi)))
    s = jnp.exp(u)
    m1 = jnp.where(q1 >= 0, 1.0, -1.0) * y1 / s
    m0 = jnp.where(q0 >= 0, 1.0, -1.0) * y0 / (s + k)
    inv = lax.rsqrt(m0 * m0 + m1 * m1)
    return m0 * inv, m1 * inv


def _ellipse_polish(q0, q1, e0, e1, m0, m1, iters=5):
    """Newton in the angle p of e = (cos p, sin p) on g(p) = sqrt(e0^2 cos^2 + e1^2 sin^2) - q.e,
    from the unit direction (m0, m1): finds the local minimum near the seed (for a point inside the
    ellipse, the second local minimum on the other side of the major axis)."""
    k = e1 * e1 - e0 * e0

    def body(_, p):
        c, s = jnp.cos(p), jnp.sin(p)
        r = jnp.sqrt(jnp.maximum(e0 * e0 * c * c + e1 * e1 * s * s, 1e-30))
        r1 = k * s * c / r
        r2 = (k * (c * c - s * s) - r1 * r1) / r
        g1 = r1 + q0 * s - q1 * c
        g2 = r2 + q0 * c + q1 * s
        step = jnp.where(g2 > 0, -safe_div(g1, g2), -0.1 * jnp.sign(g1))
        return p + jnp.clip(step, -0.3, 0.3)

    p = lax.fori_loop(0, iters, body, jnp.arctan2(m1, m0))
    return jnp.cos(p), jnp.sin(p)


def _circle_candidates(d, a, b, be, rb):
    """Candidate directions on the kink circle a.n = 0 (the side of A against the rim or side of B).

    On the circle, n = cos t u + sin t v and, on each smooth branch sigma = sign(b.n),
    h = (d + sigma be b).n + r_A + rb sqrt(1 - (b.n)^2): a linear term plus the support function of
    the ellipse that B's disc projects to in the plane of the circle (semi-axes rb along a x b and
    rb |a.b| along the projection of b). Its minimum over the circle is minus the signed distance from
    the point -(d + sigma be b) to that ellipse, attained at the ellipse's outward normal at the closest
    boundary point: solved globally (outside or inside) by :func:`_ellipse_normal`. The direction is
    held constant for the gradient; the circle's frame (u, v) stays differentiable, so n stays
    exactly on the circle."""
    sg = lax.stop_gradient
    u, v = _perp_basis(a)
    bu, bv = sg(_dot(b, u)), sg(_dot(b, v))
    bl2 = bu * bu + bv * bv
    ok = bl2 > 1e-30
    inv = lax.rsqrt(jnp.where(ok, bl2, 1.0))
    # Ellipse frame in (u, v) coordinates: major axis w_hat (perpendicular to b's projection), minor
    # axis b_hat (along it); parallel axes give a circle, any frame.
    bh = (jnp.where(ok, bu * inv, 1.0), jnp.where(ok, bv * inv, 0.0))
    wh = (-bh[1], bh[0])
    e0 = sg(rb)
    e1 = sg(rb * jnp.abs(_dot(a, b)))
    iters = 24 if d.dtype == jnp.float64 else 14
    out = []
    for sign in (1.0, -1.0):
        pu = sg(_dot(d, u) + sign * be * _dot(b, u))
        pv = sg(_dot(d, v) + sign * be * _dot(b, v))
        # q = -P in the ellipse frame.
        q0 = -(pu * wh[0] + pv * wh[1])
        q1 = -(pu * bh[0] + pv * bh[1])
        sols = [_ellipse_normal(q0, q1, e0, e1, iters)]
        # Penetration (q inside the ellipse): the minimum on this branch's side of the major axis may
        # be the second local minimum; seed it from the reflected point and polish.
        r0, r1 = _ellipse_normal(q0, -q1, e0, e1, iters)
        sols.append(_ellipse_polish(q0, q1, e0, e1, r0, r1))
        for m0, m1 in sols:
            cu = m0 * wh[0] + m1 * bh[0]
            cv = m0 * wh[1] + m1 * bh[1]
            out.append(cu * u + cv * v)
    return out


def _rim_newton(q, a, ra, b, rb, n0):
    """Riemannian trust-region Newton on the sphere for F(n) = q.n + ra |a x n| + rb |b x n| (one
    sign pattern of (a.n, b.n): rim against rim). For this positively homogeneous F the Riemannian
    Hessian in a tangent basis (t1, t2) is T^T H T - F I. A step is kept only if it lowers F (the
    poles n = +-a, +-b are cone-like kinks next to which the quadratic model overshoots); the trust
    radius doubles after a success and shrinks fourfold after a failure."""

    def value(n):
        an, bn = _dot(a, n), _dot(b, n)
        return (
            _dot(q, n)
            + ra * jnp.sqrt(jnp.maximum(1.0 - an * an, 0.0))
            + rb * jnp.sqrt(jnp.maximum(1.0 - bn * bn, 0.0))
        )

    def body(it, state):
        n, f, radius = state
        t1, t2 = _perp_basis(n)
        an, bn = _dot(a, n), _dot(b, n)
        a1, a2 = _dot(a, t1), _dot(a, t2)
        b1, b2 = _dot(b, t1), _dot(b, t2)
        # Continuation: a soft pole model first (to leave a pole seed), the exact one after.
        clamp = jnp.maximum(_POLE_CLAMP * 0.1 ** it.astype(q.dtype), 10 * jnp.finfo(q.dtype).eps)
        sa2 = jnp.maximum(1.0 - an * an, clamp)
        sb2 = jnp.maximum(1.0 - bn * bn, clamp)
        ka, kb = ra * lax.rsqrt(sa2), rb * lax.rsqrt(sb2)
        g1 = _dot(q, t1) - ka * an * a1 - kb * bn * b1
        g2 = _dot(q, t2) - ka * an * a2 - kb * bn * b2
        h11 = ka * (1.0 - a1 * a1 / sa2) + kb * (1.0 - b1 * b1 / sb2) - f
        h22 = ka * (1.0 - a2 * a2 / sa2) + kb * (1.0 - b2 * b2 / sb2) - f
        h12 = -ka * a1 * a2 / sa2 - kb * b1 * b2 / sb2
        det = h11 * h22 - h12 * h12
        pd = (det > 0) & (h11 > 0)
        inv = safe_div(1.0, det)
        n1 = jnp.where(pd, -(h22 * g1 - h12 * g2) * inv, -g1)
        n2 = jnp.where(pd, -(h11 * g2 - h12 * g1) * inv, -g2)
        scale = jnp.minimum(1.0, radius * lax.rsqrt(jnp.maximum(n1 * n1 + n2 * n2, 1e-30)))
        m = n + scale * (n1 * t1 + n2 * t2)
        m = m * lax.rsqrt(_dot(m, m))
        fm = value(m)
        better = fm < f
        n = jnp.where(better, m, n)
        f = jnp.where(better, fm, f)
        radius = jnp.where(better, jnp.minimum(2.0 * radius, 0.5), 0.25 * radius)
        return n, f, radius

    n, _, _ = lax.fori_loop(0, _NEWTON_2D, body, (n0, value(n0), jnp.asarray(0.3, q.dtype)))
    return n


def _solve(d, a, al, ra, b, be, rb):
    """min over unit n of h(n) for A - B (A: axis a, half length al, radius ra; B likewise; d = c_A -
    c_B). Returns (h_min, n_min). ``ra = 0`` gives a segment, ``al = ra = 0`` a point."""
    dtype = d.dtype
    cands = []
    # End faces (poles): the better sign of each axis.
    cands.append(jnp.where(_dot(d, a) >= 0, -a, a))
    cands.append(jnp.where(_dot(d, b) >= 0, -b, b))
    # Side against side (skew or intersecting axes): n = a x b, built as a x (b - (a.b) a) so that it
    # stays exactly perpendicular to a for near-parallel axes; parallel axes fall back to a circle
    # direction (any unit n is still a valid bound).
    b_perp = b - _dot(a, b) * a
    eps = 100.0 * jnp.finfo(dtype).eps
    u_a, _ = _perp_basis(a)
    bp2 = _dot(b_perp, b_perp)
    ok = bp2 > eps * eps
    bp_unit = jnp.where(ok, b_perp * lax.rsqrt(jnp.where(ok, bp2, 1.0)), jnp.cross(a, u_a))
    w = jnp.cross(a, bp_unit)
    cands.append(jnp.where(_dot(d, w) >= 0, -w, w))
    # Kink circles: the side of A against B, and the side of B against A (note h(n) for B - A is
    # h(-n) with d -> -d, so solve B's circle with the roles swapped and flip the direction back).
    cands += _circle_candidates(d, a, b, be, rb)
    cands += [-n for n in _circle_candidates(-d, b, a, al, ra)]
    # Sampled directions, plus the structural candidates so far: the best is itself a candidate and
    # each sign pattern's best seeds its rim-rim Newton.
    sg = lax.stop_gradient
    dirs = jnp.concatenate([_fibonacci(_SPHERE_SAMPLES, dtype), sg(jnp.stack(cands))])
    dn, an, bn = dirs @ d, dirs @ a, dirs @ b
    lat = ra * safe_norm(jnp.cross(a[None], dirs)) + rb * safe_norm(jnp.cross(b[None], dirs))
    hs = dn + al * jnp.abs(an) + be * jnp.abs(bn) + lat
    cands.append(sg(dirs[jnp.argmin(hs)]))
    for sa in (1.0, -1.0):
        for sb in (1.0, -1.0):
            q = d + sa * al * a + sb * be * b
            f = dn + sa * al * an + sb * be * bn + lat
            n0 = sg(dirs[jnp.argmin(f)])
            cands.append(sg(_rim_newton(*(sg(z) for z in (q, a, ra, b, rb)), n0)))
    # Centre to centre.
    cands.append(safe_normalize(-d, u_a))
    n_all = jnp.stack(cands)
    h_all = _h(n_all, d, a, al, ra, b, be, rb)
    # h_all[argmin], not jnp.min: min's gradient is shared among tied candidates, and a tie between a
    # structural candidate (which follows a kink minimum, so its gradient is the total derivative) and
    # a held-constant refined copy of it would halve the part of the gradient that moves the kink.
    # argmin takes the first of tied entries, and the structural candidates come first.
    i = jnp.argmin(h_all)
    return h_all[i], n_all[i]


def _axis(p0, p1):
    axis = p1 - p0
    length = safe_norm(axis)
    return (
        0.5 * (p0 + p1),
        safe_normalize(axis, jnp.array([0.0, 0.0, 1.0], axis.dtype)),
        0.5 * length,
    )


def cylinder_cylinder(
    p0a: Array, p1a: Array, ra: Array, p0b: Array, p1b: Array, rb: Array
) -> tuple[Array, Array]:
    """Signed distance between two flat-capped cylinders (end-face centres p0, p1 (3,), radius ()).

    Returns ``(sd, n)``: metres (+ clearance, - penetration depth) and the unit normal from A to B.
    """
    ca, a, al = _axis(p0a, p1a)
    cb, b, be = _axis(p0b, p1b)
    hmin, n = _solve(ca - cb, a, al, ra, b, be, rb)
    return -hmin, n


def capsule_cylinder(
    p0a: Array, p1a: Array, ra: Array, p0b: Array, p1b: Array, rb: Array
) -> tuple[Array, Array]:
    """Capsule A (segment p0a-p1a, radius ra) against cylinder B: sd(segment, B) - ra, normal A to B."""
    ca, a, al = _axis(p0a, p1a)
    cb, b, be = _axis(p0b, p1b)
    hmin, n = _solve(ca - cb, a, al, jnp.zeros_like(ra), b, be, rb)
    return -hmin - ra, n


def sphere_cylinder(ca: Array, ra: Array, p0b: Array, p1b: Array, rb: Array) -> tuple[Array, Array]:
    """Sphere A (centre ca, radius ra) against cylinder B, in closed form: the signed distance from the
    centre to the cylinder (axial and radial parts, as for a 2-D box in (axial, radial)) minus ra."""
    cb, b, be = _axis(p0b, p1b)
    rel = ca - cb
    z = _dot(rel, b)
    radial = rel - z * b
    rho = safe_norm(radial)
    u_b, _ = _perp_basis(b)
    e_r = safe_normalize(radial, u_b)  # centre on the axis: every radial direction is as good
    dz = jnp.abs(z) - be
    dr = rho - rb
    e_z = jnp.where(z >= 0, b, -b)
    both = (dz > 0) & (dr > 0)
    corner = safe_normalize(
        jnp.maximum(dz, 0.0) * e_z + jnp.maximum(dr, 0.0) * e_r, jnp.where(dz > dr, e_z, e_r)
    )
    grad = jnp.where(both, corner, jnp.where(dz > dr, e_z, e_r))
    # Outward gradient of the cylinder's distance at the centre; the normal from A to B is its negative.
    sd = jnp.where(both, safe_norm(jnp.stack([dz, dr])), jnp.maximum(dz, dr))
    return sd - ra, -grad
