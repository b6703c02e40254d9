"""The support function h(n) of A - B, by which every candidate direction is scored.

For cylinders A and B with centres c_A, c_B, unit axes a, b, half lengths al, be and radii ra, rb,
and d = c_A - c_B, the support function of the Minkowski difference A - B is

    h(n) = d.n + al |a.n| + ra |a x n| + be |b.n| + rb |b x n|,

and the signed distance is -min_{|n|=1} h(n); any unit n gives the lower bound -h(n) (n is a
separating axis). ``ra = 0`` makes A a segment, ``al = ra = 0`` a point. The functions take
3-vectors as tuples of arrays (:mod:`jaxcollide.geometry.vec3`), elementwise over any batch shape.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxcollide.geometry import vec3 as v3


def _lateral(a, ra, b, rb, n):
    """``ra |a x n| + rb |b x n|``: the rim terms of the support function (``|a x n|`` rather than
    ``sqrt(1 - (a.n)^2)`` keeps it accurate, and its gradient zero, not NaN, at the poles)."""
    return ra * v3.safe_norm(v3.cross(a, n)) + rb * v3.safe_norm(v3.cross(b, n))


def support(n, d, a, al, ra, b, be, rb):
    """h(n), the support function of A - B at the unit direction ``n``."""
    return (
        v3.dot(n, d)
        + al * jnp.abs(v3.dot(n, a))
        + be * jnp.abs(v3.dot(n, b))
        + _lateral(a, ra, b, rb, n)
    )


def support_unit(n, d, a, al, ra, b, be, rb):
    """:func:`support` at ``n / |n|`` (h is positively homogeneous), ``inf`` where ``|n| < 1/2``:
    the value of a candidate direction, a valid bound even where its components came out of
    different branches of a ``where`` near its threshold. XLA's CPU backend may compute each
    component in its own fusion, with its own rounding, so a candidate need not come out of unit
    length (``test_branch_mixed_candidate`` in tests/test_cylinder.py)."""
    norm = v3.safe_norm(n)
    ok = norm > 0.5
    return jnp.where(ok, support(n, d, a, al, ra, b, be, rb) / jnp.where(ok, norm, 1.0), jnp.inf)


def centre_axis(p0, p1):
    """The centre, unit axis and half length of the segment ``p0``-``p1`` (axis +z where the
    segment has zero length)."""
    axis = v3.sub(p1, p0)
    length = v3.safe_norm(axis)
    return (
        v3.scale(0.5, v3.add(p0, p1)),
        v3.safe_normalize(axis, (0.0 * length, 0.0 * length, 1.0 + 0.0 * length)),
        0.5 * length,
    )
