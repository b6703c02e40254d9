"""The candidate directions' kinds, and how the best of them is picked.

A search scores its candidates by h at each (:func:`.support.support_unit`) and keeps the first
within a few ulps of the minimum, so that a structural candidate wins a tie with a refined copy of
the same direction (only the structural one carries the whole gradient at a kink minimum). The
winner is reported as its kind, its direction and, for a kink-circle candidate, its coefficients in
the circle's frame (:func:`.solve.rebuild` turns them back into a differentiable direction). The
helpers below compare candidates along a trailing axis with single-output reductions: the forms
that XLA's CPU backend runs fastest.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.support import support_unit

# Candidate kinds, in the order of the search's list (the structural ones first: they win ties).
POLE_A, POLE_B, CROSS = 0, 1, 2
CIRCLE_A = range(3, 7)  # on a.n = 0
CIRCLE_B = range(7, 11)  # on b.n = 0
REFINED = range(11, 16)  # the projection's and the rim circles' directions: held constant
CENTRE = 16


def tie_tolerance(dtype, d, al, ra, be, rb):
    """Values of h within this of each other are a tie (a few ulps of the pair's scale)."""
    return 16 * jnp.finfo(dtype).eps * (v3.safe_norm(d) + al + be + ra + rb)


def first_at_minimum(h_all, d, al, ra, be, rb):
    """Index along the trailing axis of the first candidate within a few ulps of the minimum of
    ``h_all``: copies of one direction reached by different formulas differ in the last bits, and
    the structural candidates (first in the lists of the search and the certificate) must win such
    ties, since only they carry the whole gradient at a kink minimum (see :mod:`.solve`).
    The value reported is the chosen candidate's own, so the clearance can only come out lower, by
    at most the tolerance: the safe side."""
    tol = tie_tolerance(h_all.dtype, d, al, ra, be, rb)
    return first_true(h_all <= jnp.min(h_all, axis=-1, keepdims=True) + last(tol), -1)


def best(cands, coef, kinds, coef_of, d, a, al, ra, b, be, rb):
    """``(h_min, n_min, i, (cu, cv))`` over the candidate directions ``cands`` (tie rule:
    :func:`first_at_minimum`), with ``kinds[j]`` and ``coef[coef_of[j]]`` of the winner ``j``."""
    dtype = jnp.result_type(d[0])
    n_all = stack(cands, jnp.shape(d[0]), dtype)
    dk, ak, bk, alk, bek, rak, rbk = (last(x) for x in (d, a, b, al, be, ra, rb))
    h_all = support_unit(n_all, dk, ak, alk, rak, bk, bek, rbk)
    j = first_at_minimum(h_all, d, al, ra, be, rb)
    n = tuple(pick(x, j) for x in n_all)
    cu = jnp.stack([c[0] for c in coef], -1)
    cv = jnp.stack([c[1] for c in coef], -1)
    k = jnp.asarray(coef_of, jnp.int32)[j]
    i = jnp.asarray(kinds, jnp.int32)[j]
    return pick(h_all, j), n, i, (pick(cu, k), pick(cv, k))


def stack(vs, batch, dtype):
    """List of K 3-vectors (arrays of the batch shape or Python floats) → a 3-vector of
    ``(*batch, K)`` arrays. Candidates are compared by a reduction over this trailing axis: a
    chain of pairwise ``where`` selections instead makes XLA's CPU fusion recompute the whole chain
    for every consumer (many times the flops), and the same reduction over a leading ``(K, *batch)``
    axis runs up to twice as slow for the whole kernel (strided instead of contiguous rows)."""
    return tuple(
        jnp.stack([jnp.broadcast_to(jnp.asarray(v[c], dtype), batch) for v in vs], -1)
        for c in range(3)
    )


def pick(x, i):
    """``x[..., i[...]]`` along the trailing axis (the gradient reaches the picked entry only)."""
    return jnp.take_along_axis(x, i[..., None], axis=-1)[..., 0]


def pick_chain(x, i):
    """:func:`pick` as a chain of selections, for the certificates' few candidates, where it runs
    faster than the gather (a gather of 6-45 entries runs several times slower than the chain). The
    index must come from a reduction (:func:`first_at_minimum` here): an index computed by a chain
    of selections is an elementwise value that XLA may compute once per consumer, each copy rounding
    its own way, and then the picks of one candidate's components can disagree."""
    out = x[..., -1]
    for k in range(x.shape[-1] - 2, -1, -1):
        out = jnp.where(i == k, x[..., k], out)
    return out


def last(u):
    """A scalar field or a 3-vector with a trailing length-1 axis, to broadcast against ``stack``."""
    return tuple(x[..., None] for x in u) if isinstance(u, tuple) else u[..., None]


def argmin(x, axis: int, keepdims: bool = False):
    """``jnp.argmin(x, axis)``, the same index (the first minimum; the first NaN where there is
    one), as two single-output reductions (a ``min``, then the ``min`` of the indices where ``x``
    is at it) instead of XLA's variadic value-and-index reduction, which its CPU backend runs
    1.2-1.7x slower (more with a producer fused in)."""
    axis = axis % x.ndim
    # One buffer for both reductions: XLA could otherwise fuse a copy of x's producer into each,
    # and two copies may round differently (then no entry equals the minimum).
    x = lax.optimization_barrier(x)
    m = jnp.min(x, axis=axis, keepdims=True)
    return first_true((x == m) | (jnp.isnan(x) & jnp.isnan(m)), axis, keepdims)


def first_true(mask, axis: int, keepdims: bool = False):
    """``jnp.argmax(mask, axis)`` of a boolean ``mask`` (the first True; 0 where there is none) as
    a ``min`` reduction of indices (see :func:`argmin`)."""
    axis = axis % mask.ndim
    k = mask.shape[axis]
    iota = lax.broadcasted_iota(jnp.int32, mask.shape, axis)
    j = jnp.min(jnp.where(mask, iota, k), axis=axis, keepdims=keepdims)
    return jnp.where(j == k, 0, j)
