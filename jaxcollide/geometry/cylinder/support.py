"""The support function h(n) of the Minkowski difference of two cylinders, and a cylinder's centre and axis."""

from __future__ import annotations

import jax.numpy as jnp

from jaxcollide.geometry import vec3 as v3


def _lateral(a, ra, b, rb, n):
    """``ra |a x n| + rb |b x n|``: the rim terms of the support function (``|a x n|`` rather than
    ``sqrt(1 - (a.n)^2)`` keeps it accurate, and its gradient zero, not NaN, at the poles)."""
    return ra * v3.safe_norm(v3.cross(a, n)) + rb * v3.safe_norm(v3.cross(b, n))


def support(n, d, a, al, ra, b, be, rb):
    """Support function of A - B at the unit direction ``n``."""
    return (
        v3.dot(n, d)
        + al * jnp.abs(v3.dot(n, a))
        + be * jnp.abs(v3.dot(n, b))
        + _lateral(a, ra, b, rb, n)
    )


def support_unit(n, d, a, al, ra, b, be, rb):
    """:func:`support` at ``n / |n|`` (h is positively homogeneous), ``inf`` where ``|n| < 1/2``: the
    value of a candidate direction, a valid bound even if its components came out of different
    branches of a ``where`` near its threshold. XLA's CPU backend may compute each component in
    its own fusion, with its own rounding: with the fusion emitters on, the projection's direction
    snapped onto B's kink circle came out as ``(0, 0, -0.66)`` (one component from each side of
    :func:`snap`'s test), and its value at that shorter vector won, 0.41 m too deep after
    :func:`rebuild` (``test_branch_mixed_candidate`` in tests/test_cylinder.py)."""
    norm = v3.safe_norm(n)
    ok = norm > 0.5
    return jnp.where(ok, support(n, d, a, al, ra, b, be, rb) / jnp.where(ok, norm, 1.0), jnp.inf)


def centre_axis(p0, p1):
    axis = v3.sub(p1, p0)
    length = v3.safe_norm(axis)
    return (
        v3.scale(0.5, v3.add(p0, p1)),
        v3.safe_normalize(axis, (0.0 * length, 0.0 * length, 1.0 + 0.0 * length)),
        0.5 * length,
    )
