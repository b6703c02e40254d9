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


def structural_candidates(d, a, b, dtype):
    """The candidates that are closed-form functions of the geometry: the end-face poles, the cross
    direction and the centre-to-centre direction."""
    pole_a = v3.where(v3.dot(d, a) >= 0, v3.neg(a), a)
    pole_b = v3.where(v3.dot(d, b) >= 0, v3.neg(b), b)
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
    cross = v3.where(v3.dot(d, w) >= 0, v3.neg(w), w)
    centre = v3.safe_normalize(v3.neg(d), u_a)
    return pole_a, pole_b, cross, centre
