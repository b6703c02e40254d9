"""The search of one pair for the minimiser of h: every case's candidates, the best of them kept.

The kink candidates (the poles, the cross direction, the kink circles, the projection's direction
and its snaps, the centre direction) run on every pair; the rim circles (:mod:`.rim`) only where a
rim-rim minimum is possible. Nothing here is differentiated: every input is held constant, and
:mod:`.solve` rebuilds the winner. The tiers (:mod:`.tiers`) call the pieces on their own pairs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.candidates import (
    CENTRE,
    CIRCLE_A,
    CIRCLE_B,
    CROSS,
    POLE_A,
    POLE_B,
    REFINED,
    best,
    tie_tolerance,
)
from jaxcollide.geometry.cylinder.kinks import circle_candidates
from jaxcollide.geometry.cylinder.projection import (
    PROJECTION_ITERS,
    PROJECTION_ITERS_F32,
    projection_candidates,
)
from jaxcollide.geometry.cylinder.rim import pattern_signs, rim_merge, with_rim_rim
from jaxcollide.geometry.cylinder.structural import structural_candidates


def _kinks(d, a, al, ra, b, be, rb, projection: bool = True):
    """The candidates on the kinks, shared by :func:`search` and :func:`search_kinks`: ``(cands,
    coef, n_proj, centre, upper)`` with ``cands`` the poles, the cross direction, the 8 kink-circle
    candidates and the projection's 2 snapped directions, ``coef`` the circle coefficients of the
    last 10, ``upper`` the projection's upper bound of the signed distance (the distance between a
    point of A and one of B). Inputs already held constant. Without ``projection`` neither the
    snapped directions nor the projection's are computed (``n_proj`` and ``upper`` None)."""
    dtype = jnp.result_type(d[0])
    batch = jnp.shape(d[0])
    pole_a, pole_b, cross, centre = structural_candidates(d, a, b, dtype)
    # Kink circles: the side of A against B, and the side of B against A.
    circ, coef = circle_candidates(d, a, al, ra, b, be, rb, batch, dtype)
    # The direction of an alternating projection between the two, and that direction snapped onto
    # each kink circle: the separated minimum where the local solvers stop short of it (robot
    # pairs with perpendicular axes: see the projection module).
    if not projection:
        return [pole_a, pole_b, cross, *circ], coef, None, centre, None
    iters = PROJECTION_ITERS if dtype == jnp.float64 else PROJECTION_ITERS_F32
    upper, n_proj, snaps, snap_coef = projection_candidates(d, a, al, ra, b, be, rb, iters)
    return [pole_a, pole_b, cross, *circ, *snaps], [*coef, *snap_coef], n_proj, centre, upper


def _kinks_best(d, a, al, ra, b, be, rb, projection: bool = True):
    """:func:`search_kinks`'s result and the projection's upper bound of the signed distance
    (without ``projection``: the kink candidates of :func:`_kinks` without the projection's, and
    no bound)."""
    d, a, b = v3.stop_gradient(d), v3.stop_gradient(a), v3.stop_gradient(b)
    al, ra, be, rb = (lax.stop_gradient(x) for x in (al, ra, be, rb))
    cands, coef, n_proj, centre, upper = _kinks(d, a, al, ra, b, be, rb, projection)
    kinds = (POLE_A, POLE_B, CROSS, *CIRCLE_A, *CIRCLE_B)
    coef_of = (0, 0, 0, *range(8))
    if projection:  # the snaps (circle candidates) and the projection's direction (refined)
        kinds = (*kinds, CIRCLE_A.start, CIRCLE_B.start, REFINED.start)
        coef_of = (*coef_of, 8, 9, 0)
        cands = [*cands, n_proj]
    found = best([*cands, centre], coef, (*kinds, CENTRE), (*coef_of, 0), d, a, al, ra, b, be, rb)
    return found, upper


def search(d, a, al, ra, b, be, rb):
    """The global minimiser of h (not differentiated: every input is held constant). Returns
    ``(h_min, n_min, i, (cu, cv))``: ``i`` the kind of the winning candidate (see the constants
    above) and, for a kink-circle candidate, its coefficients in the circle's frame. The kink
    candidates (:func:`search_kinks`), and the rim circles (:func:`.rim.rim_rim`, all four sign
    patterns) on the pairs where a rim-rim minimum is possible."""
    found, upper = _kinks_best(d, a, al, ra, b, be, rb)
    d, a, b = v3.stop_gradient(d), v3.stop_gradient(a), v3.stop_gradient(b)
    al, ra, be, rb = (lax.stop_gradient(x) for x in (al, ra, be, rb))
    return with_rim_rim(found, upper, d, a, al, ra, b, be, rb)


def search_kinks(d, a, al, ra, b, be, rb):
    """:func:`search` restricted to the kinks: the poles, the cross direction, the kink circles
    and the projection's candidates, without the rim circles. Exact where no sign pattern can
    hold the rim-rim minimum (:func:`.rim.rim_possible`); same results' form."""
    return _kinks_best(d, a, al, ra, b, be, rb)[0]


def search_kinks_after(found, d, a, al, ra, b, be, rb):
    """:func:`search_kinks` for the tiers' later tiers, whose pairs already hold the first tier's
    certificate ``found`` (the best of the poles, the cross direction and the projection's
    candidates after :data:`.tiers.TIER_ITERS` rounds, at least as many as :func:`_kinks` runs): the
    kink circles, the poles, the cross and the centre direction, then ``found`` where it is lower by
    more than the tie tolerance (the structural candidates win ties). The projection is not run
    again."""
    res = _kinks_best(d, a, al, ra, b, be, rb, projection=False)[0]
    old = found[0] < res[0] - tie_tolerance(res[0].dtype, d, al, ra, be, rb)
    return jax.tree.map(lambda o, r: jnp.where(old, o, r), found, res)


def search_rim(found, d, a, al, ra, b, be, rb, pats):
    """The tiers' whole search: :func:`search_kinks_after` (``found``: the first tier's
    certificate), then the rim circles (:func:`.rim.rim_rim`) on the sign patterns ``pats`` (a tuple
    of P int arrays of the batch shape, indices into the rim module's four patterns: those that
    :func:`.rim.rim_patterns` leaves possible; a pattern it rules out cannot hold the global minimum
    as a rim-rim point) on every pair."""
    found = search_kinks_after(found, d, a, al, ra, b, be, rb)
    d, a, b = v3.stop_gradient(d), v3.stop_gradient(a), v3.stop_gradient(b)
    al, ra, be, rb = (lax.stop_gradient(x) for x in (al, ra, be, rb))
    signs = pattern_signs(pats, jnp.result_type(d[0]))
    return rim_merge(found, d, a, al, ra, b, be, rb, signs)
