"""Closed-form pair kernels (sphere–sphere, sphere–capsule, capsule–capsule) and the small helpers
the other kernels share: gradient-safe norms, point–segment and segment–segment closest points.

Every kernel is written for ONE pair (3-vectors and scalars, no batch axes); the public functions in
:mod:`jaxcollide.geometry.distance` broadcast and vmap them. A kernel returns ``(sd, n, p_a)``:
the signed distance in metres (positive = clearance, negative = penetration depth), the unit normal
``n`` pointing from shape A to shape B, and a witness point ``p_a`` on A such that
``p_b = p_a + sd * n`` lies on B.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxcollide.geometry import vec3 as v3

Array = jax.Array

# Squared lengths below this (m^2) count as zero when normalising: keeps gradients finite at exact
# contact, coincident centres and parallel axes (the double-`where` trick).
_TINY2 = 1e-30


def safe_norm(v: Array) -> Array:
    """``|v|`` over the last axis with a finite (zero) gradient at ``v = 0``."""
    n2 = jnp.sum(v * v, axis=-1)
    ok = n2 > _TINY2
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


def safe_normalize(v: Array, fallback: Array) -> Array:
    """``v / |v|``, or the unit vector ``fallback`` where ``v`` is (numerically) zero."""
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = n2 > _TINY2
    return jnp.where(ok, v / jnp.sqrt(jnp.where(ok, n2, 1.0)), fallback)


def safe_div(num: Array, den: Array, default: float = 0.0) -> Array:
    """``num / den`` where ``|den| > 0``, else ``default``; finite gradients either way."""
    ok = jnp.abs(den) > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), default)


def any_perpendicular(u: Array) -> Array:
    """A unit vector perpendicular to ``u`` (any; used where the normal is not unique)."""
    return v3.pack(_any_perpendicular_v3(v3.unpack(u)))


def closest_on_segment(p: Array, p0: Array, p1: Array) -> Array:
    """Parameter ``t`` in [0, 1] of the point of segment ``p0``–``p1`` closest to ``p``."""
    p, p0, p1 = (v3.unpack(x) for x in (p, p0, p1))
    return _closest_on_segment_v3(p, p0, v3.sub(p1, p0))


def _closest_on_segment_v3(p, p0, u):
    """:func:`closest_on_segment` on tuple 3-vectors, for the segment ``p0 + t u``."""
    return jnp.clip(safe_div(v3.dot(v3.sub(p, p0), u), v3.dot(u, u)), 0.0, 1.0)


def segment_segment_params(p0: Array, p1: Array, q0: Array, q1: Array) -> tuple[Array, Array]:
    """Parameters ``(s, t)`` in [0, 1]^2 of the closest points ``p0 + s(p1-p0)``, ``q0 + t(q1-q0)``.

    Exact for skew, intersecting, parallel and collinear segments (clamped closed form after Ericson,
    *Real-Time Collision Detection* 5.1.9, plus two alternating exact re-projections, which can only
    lower the distance and settle near-parallel round-off). Gradient-safe when the lines are parallel.
    """
    s, t, _, _ = segment_params_v3(*(v3.unpack(x) for x in (p0, p1, q0, q1)))
    return s, t


def segment_params_v3(p0, p1, q0, q1):
    """:func:`segment_segment_params` on tuple 3-vectors (elementwise over any batch shape), for
    the structure-of-arrays kernels: ``(s, t, p1 - p0, q1 - q0)``."""
    d1, d2, r = v3.sub(p1, p0), v3.sub(q1, q0), v3.sub(p0, q0)
    a, e, b, c, f = v3.dot(d1, d1), v3.dot(d2, d2), v3.dot(d1, d2), v3.dot(d1, r), v3.dot(d2, r)
    denom = a * e - b * b
    nonpar = denom > 1e-12 * a * e
    s = jnp.where(nonpar, jnp.clip(safe_div(b * f - c * e, jnp.where(nonpar, denom, 1.0)), 0, 1), 0)
    t = jnp.clip(safe_div(b * s + f, e), 0.0, 1.0)
    s = jnp.clip(safe_div(b * t - c, a), 0.0, 1.0)
    t = jnp.clip(safe_div(b * s + f, e), 0.0, 1.0)
    return s, t, d1, d2


def _any_perpendicular_v3(u):
    """:func:`any_perpendicular` on a tuple 3-vector: ``u`` crossed with the coordinate axis least
    aligned with it (never parallel to it); the next axis for ``u = 0``."""
    e = v3.least_aligned_axis(u)
    return v3.safe_normalize(v3.cross(u, e), (e[2], e[0], e[1]))


def sphere_sphere(ca: Array, ra: Array, cb: Array, rb: Array) -> tuple[Array, Array, Array]:
    """Sphere–sphere: ``sd = |cb - ca| - ra - rb``; normal from A's centre to B's (any if coincident)."""
    ca_ = v3.unpack(ca)
    d = v3.sub(v3.unpack(cb), ca_)
    one = jnp.ones_like(d[0])
    n = v3.safe_normalize(d, (one, 0.0 * one, 0.0 * one))
    return v3.safe_norm(d) - ra - rb, v3.pack(n), v3.pack(v3.axpy(ca_, ra, n))


def sphere_capsule(
    c: Array, rs: Array, p0: Array, p1: Array, rc: Array
) -> tuple[Array, Array, Array]:
    """Sphere (A) against capsule (B): point–segment distance minus both radii."""
    c, p0, p1 = v3.unpack(c), v3.unpack(p0), v3.unpack(p1)
    u = v3.sub(p1, p0)
    d = v3.sub(v3.axpy(p0, _closest_on_segment_v3(c, p0, u), u), c)
    # Centre on the axis: the depth is the same in every direction perpendicular to it.
    n = v3.safe_normalize(d, _any_perpendicular_v3(u))
    return v3.safe_norm(d) - rs - rc, v3.pack(n), v3.pack(v3.axpy(c, rs, n))


def capsule_capsule(
    p0a: Array, p1a: Array, ra: Array, p0b: Array, p1b: Array, rb: Array
) -> tuple[Array, Array, Array]:
    """Capsule (A) against capsule (B): segment–segment distance minus both radii.

    Exact when penetrating too: two segments that cross can be separated by an arbitrarily small
    translation, so the depth of the capsules is ``ra + rb - |x - y|``. Written on coordinate
    tuples (see :mod:`jaxcollide.geometry.vec3`): elementwise over the batch.
    """
    p0a, p1a, p0b, p1b = (v3.unpack(x) for x in (p0a, p1a, p0b, p1b))
    s, t, u, w = segment_params_v3(p0a, p1a, p0b, p1b)
    x = v3.axpy(p0a, s, u)
    d = v3.sub(v3.axpy(p0b, t, w), x)
    # Crossing axes: the normal of their common plane (then any perpendicular if also parallel).
    fallback = v3.safe_normalize(v3.cross(u, w), _any_perpendicular_v3(u))
    n = v3.safe_normalize(d, fallback)
    return v3.safe_norm(d) - ra - rb, v3.pack(n), v3.pack(v3.axpy(x, ra, n))
