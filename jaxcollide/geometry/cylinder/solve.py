"""The minimum of h as a differentiable function of the two cylinders.

The search (loops, samples, Newton steps) is never differentiated: :func:`solve` has a custom JVP,
the derivative of :func:`rebuild` at the winning candidate, a small closed-form graph. By the
envelope theorem the derivative of a smooth minimum does not see the minimiser move, so a refined
direction (the projection's, the rim circles') is held constant; a minimum on a kink moves with the
kink, so its structural candidate is rebuilt from the geometry (the poles and the cross direction
exactly; a kink-circle candidate keeps its angle in the circle's frame, which turns with the axis).
``jax.grad`` is then exact where the distance is smooth, and finite everywhere (parallel and
coaxial axes, exact contact, a point on an axis).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.batching import on_columns
from jaxcollide.geometry.cylinder.candidates import (
    CENTRE,
    CIRCLE_A,
    CIRCLE_B,
    CROSS,
    POLE_A,
    POLE_B,
)
from jaxcollide.geometry.cylinder.kinks import on_circle, unit_coef
from jaxcollide.geometry.cylinder.structural import structural_candidates
from jaxcollide.geometry.cylinder.support import support
from jaxcollide.geometry.cylinder.tiers import search_tiered


def rebuild(i, n_const, coef, d, a, al, ra, b, be, rb):
    """The winning candidate as a differentiable function of the geometry, and h there.

    A refined direction (``n_const``: the projection's, the rim circles') is held constant; a
    structural or kink-circle candidate (kind ``i``, circle coefficients ``coef``) is built from the
    geometry (see the module docstring). The constant direction and the circle coefficients are
    normalised here and h is evaluated at the direction built, so that ``-h`` is a valid lower bound
    of the distance whatever the search handed over: XLA's CPU backend may compute each component of
    a candidate in its own fusion, and copies that round differently can take different branches of
    a ``where`` near its threshold (see :func:`.support.support_unit`)."""
    dtype = jnp.result_type(d[0])
    pole_a, pole_b, cross, centre = structural_candidates(d, a, b, dtype)
    ua, va = v3.perp_basis(a)
    ub, vb = v3.perp_basis(b)
    cu, cv = unit_coef(*coef, 0.0)
    n_const = v3.safe_normalize(n_const, centre)
    n = v3.where(i == CENTRE, centre, n_const)
    n = v3.where((i >= CIRCLE_B.start) & (i < CIRCLE_B.stop), on_circle(ub, vb, cu, cv, True), n)
    n = v3.where((i >= CIRCLE_A.start) & (i < CIRCLE_A.stop), on_circle(ua, va, cu, cv, False), n)
    n = v3.where(i == CROSS, cross, n)
    n = v3.where(i == POLE_B, pole_b, n)
    n = v3.where(i == POLE_A, pole_a, n)
    return support(n, d, a, al, ra, b, be, rb), n


@jax.custom_jvp
def solve(d, a, al, ra, b, be, rb):
    """min over unit n of h(n) for A - B (A: axis a, half length al, radius ra; B likewise; d = c_A -
    c_B; 3-vectors as tuples). Returns (h_min, n_min). ``ra = 0`` gives a segment, ``al = ra = 0`` a
    point.

    Differentiated by a custom JVP (see the module docstring): the search
    (:func:`.tiers.search_tiered`, loops and all) is never differentiated, which keeps gradients
    cheap to compile and to run, and avoids a wrong gradient that XLA's CPU backend produces at
    optimisation level >= 1 when the whole structure-of-arrays search is differentiated
    (tests/test_cylinder.py's finite-difference checks)."""
    _, n, i, coef = search_tiered(d, a, al, ra, b, be, rb)
    return _rebuild_columns(i, n, coef, d, a, al, ra, b, be, rb)


@solve.defjvp
def _solve_jvp(primals, tangents):
    _, n, i, coef = search_tiered(*primals)
    n_const = v3.stop_gradient(n)
    coef = tuple(lax.stop_gradient(c) for c in coef)
    return jax.jvp(lambda *p: _rebuild_columns(i, n_const, coef, *p), primals, tangents)


# The rebuild on columns: the same numbers, faster (see batching.on_columns).
_rebuild_columns = on_columns(rebuild)
