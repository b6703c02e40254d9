"""Two-sided bounds of a cylinder pair's signed distance, cheap enough to settle a pair without the
search.

The lower bound is -h at the best of a few closed-form and projected candidates, the upper bound the
distance between the points that alternating projection reaches (or minus a lower bound of a
penetration's depth). Most separated pairs get bounds that agree within a tolerance: the robot
checks' bound-first loop (:mod:`jaxcollide.check`) and the first tier of :mod:`.tiers` settle them
at the lower bound, the safe side.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.candidates import (
    CIRCLE_A,
    CIRCLE_B,
    CROSS,
    POLE_A,
    POLE_B,
    REFINED,
    first_at_minimum,
    pick_chain,
    stack,
)
from jaxcollide.geometry.cylinder.projection import axes_closest, projection_candidates
from jaxcollide.geometry.cylinder.structural import structural_candidates
from jaxcollide.geometry.cylinder.support import centre_axis, support_unit
from jaxcollide.geometry.primitives import safe_div


def certificate(p0a, p1a, ra, p0b, p1b, rb, iters: int, witness: bool = False):
    """Cheap two-sided bounds of two cylinders' signed distance, elementwise over any batch shape
    (3-vectors as tuples of arrays; never differentiated). Returns ``(lower, upper)``, with
    ``lower <= sd <= upper``:

    * ``upper``: the distance between a point of A and a point of B after ``iters`` rounds of
      alternating projection (:mod:`.projection`), or, if lower, minus a lower bound of a
      penetration's depth (:func:`_depth_lower`).
    * ``lower``: ``-h(n)`` (a separating-axis bound, valid for ANY unit ``n``) at the best of the
      end-face poles, the cross direction, the projection's direction and that direction snapped
      onto each kink circle (side against rim): the candidates the search adds from the
      projection, so that a settled pair gets what the kernel would report at least.

    Where ``upper - lower`` is within a tolerance the pair is settled: its distance is within the
    tolerance above ``lower`` (the safe side). A penetrating pair is settled this way where its
    depth bound meets ``lower``: side against side, where the axes' common perpendicular lies
    inside both lengths.

    With ``witness`` a third result: the candidate that gives ``lower``, in
    :func:`.kernels.cylinder_cylinder_search`'s form ``(kind, n, (cu, cv))``, so that
    :func:`.kernels.cylinder_cylinder_at` differentiates ``lower`` in closed form (the robot checks'
    gradient of a pair settled this way: the envelope-theorem derivative at that direction)."""
    ca, a, al = centre_axis(p0a, p1a)
    cb, b, be = centre_axis(p0b, p1b)
    return certify(v3.sub(ca, cb), a, al, ra, b, be, rb, iters, witness)


def certify(d, a, al, ra, b, be, rb, iters: int, witness: bool):
    """:func:`certificate` on the centre offset and axes (:func:`.solve.solve`'s arguments)."""
    dtype = jnp.result_type(d[0])
    upper, n_proj, snaps, (coef_a, coef_b) = projection_candidates(d, a, al, ra, b, be, rb, iters)
    # Penetrating: minus a lower bound of the depth is an upper bound too (side against side).
    upper = jnp.minimum(upper, -_depth_lower(d, a, al, ra, b, be, rb))
    pole_a, pole_b, cross, _ = structural_candidates(d, a, b, dtype)
    cands = [pole_a, pole_b, cross, *snaps, n_proj]
    hs = [support_unit(n, d, a, al, ra, b, be, rb) for n in cands]
    if not witness:
        return -functools.reduce(jnp.minimum, hs), upper
    # search's tie rule, on search's kinds: the snaps are circle candidates, the projection's
    # direction refined.
    batch = hs[0].shape
    h_all = jnp.stack(hs, -1)
    j = first_at_minimum(h_all, d, al, ra, be, rb)
    n_all = stack(cands, batch, dtype)
    zero = jnp.zeros(batch, dtype)
    cu = jnp.stack([zero, zero, zero, coef_a[0], coef_b[0], zero], -1)
    cv = jnp.stack([zero, zero, zero, coef_a[1], coef_b[1], zero], -1)
    kinds = (POLE_A, POLE_B, CROSS, CIRCLE_A.start, CIRCLE_B.start, REFINED.start)
    kind = jnp.asarray(kinds, jnp.int32)[j]
    n = tuple(pick_chain(x, j) for x in n_all)
    return -pick_chain(h_all, j), upper, (kind, n, (pick_chain(cu, j), pick_chain(cv, j)))


def _inner_depth(x, c, u, hl, r):
    """The distance from ``x`` to the boundary of the cylinder (centre ``c``, unit axis ``u``, half
    length ``hl``, radius ``r``) if ``x`` is inside it; negative outside."""
    rel = v3.sub(x, c)
    t = v3.dot(rel, u)
    rad = v3.axpy(rel, -t, u)
    return jnp.minimum(hl - jnp.abs(t), r - v3.safe_norm(rad))


def _depth_lower(d, a, al, ra, b, be, rb):
    """A lower bound of the penetration depth (``-sd``), or a negative number: for any point c of
    both cylinders, A - B contains the ball of radius dA(c) + dB(c) about the origin (dX the
    distance from c to X's boundary), so the depth is at least that. c: a point of the segment
    between the closest points of the two axes (the capsule solution), at its middle and at the
    radii's ratio; for side against side, where those points lie inside both lengths, the bound
    is the depth itself, ra + rb - |pB - pA| (the cross direction's value)."""
    pa, pb = axes_closest(d, a, al, b, be)
    zero = 0.0 * d[0]
    origin = (zero, zero, zero)
    best = jnp.full_like(d[0], -jnp.inf)
    for lam in (0.5, safe_div(ra, ra + rb)):
        c = v3.add(pa, v3.scale(lam, v3.sub(pb, pa)))
        da, db = _inner_depth(c, d, a, al, ra), _inner_depth(c, origin, b, be, rb)
        best = jnp.maximum(best, jnp.where((da >= 0) & (db >= 0), da + db, -jnp.inf))
    return best
