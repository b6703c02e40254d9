"""The candidates in closed form: the paper's end-face cases and side against side.

* The poles n = -+a, -+b (the sign that faces the other cylinder): an end face against anything,
  which is end face against end face for coaxial axes, against a side in the T shape, and against
  a rim.
* The cross direction n = +-(a x b)/|a x b|: side against side for skew or crossing axes.
* The centre direction -d/|d|: a valid bound for any pair, and the fallback of a degenerate one.

They are differentiable functions of the geometry, so a minimum on one of them moves with it
(:mod:`.solve`).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry import vec3 as v3


def facing(v, d, dtype):
    """``-v`` where ``d . v`` is positive beyond its round-off, else ``v``: of the two directions
    ``+-v``, the one whose h is the smaller (h(n) - h(-n) = 2 d . n for two centrally symmetric
    shapes), or either where ``d . v`` is zero within round-off (coplanar axes, centres level
    along an axis: common in robot poses), which then differ in h by at most twice that. The
    threshold keeps the choice away from ``d . v``'s round-off: XLA's CPU backend may compute a
    3-vector's components in separate fusions, each rounding ``d . v`` its own way, and a sign
    taken per component would then mix ``+v`` and ``-v`` into a unit vector that is neither."""
    tol = 16 * jnp.finfo(dtype).eps * (jnp.abs(d[0]) + jnp.abs(d[1]) + jnp.abs(d[2]))
    return v3.where(v3.dot(d, v) > tol, v3.neg(v), v)


def structural_candidates(d, a, b, dtype):
    """The candidates that are closed-form functions of the geometry: the end-face poles, the cross
    direction and the centre-to-centre direction."""
    pole_a = facing(a, d, dtype)
    pole_b = facing(b, d, dtype)
    # Side against side (skew or intersecting axes): n = a x b, built as a x (b - (a.b) a) so that it
    # stays exactly perpendicular to a for near-parallel axes; parallel axes fall back to a circle
    # direction (any unit n is still a valid bound).
    b_perp = v3.axpy(b, -v3.dot(a, b), a)
    eps = 100.0 * jnp.finfo(dtype).eps
    u_a, v_a = v3.perp_basis(a)
    bp2 = v3.dot(b_perp, b_perp)
    ok = bp2 > eps * eps
    bp_unit = v3.where(ok, v3.scale(lax.rsqrt(jnp.where(ok, bp2, 1.0)), b_perp), v_a)
    w = v3.cross(a, bp_unit)
    cross = facing(w, d, dtype)
    centre = v3.safe_normalize(v3.neg(d), u_a)
    return pole_a, pole_b, cross, centre
