"""The tiered search of large batches: most pairs are settled without the whole search.

On a batch of at least :data:`TIER_MIN` pairs (the kernels called on a batch, and
``signed_distance``) every pair first gets a certificate (:mod:`.certificates`); in float32 the
pairs it settles (most separated ones) keep its lower bound, the others where no rim-rim minimum is
possible (:func:`.rim.rim_possible`) run only the kink candidates, and the rest the whole search,
with the rim circles on the sign patterns that may hold the minimum only, two at a time. Each tier
is gathered into chunks (:mod:`.batching`). A vmapped single pair, or a small batch, runs the whole
search on every pair. The results are the plain search's, within the certificate tolerance in
float32 and to rounding in float64 (tests/test_tiers.py).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from jax import lax

from jaxcollide import compact
from jaxcollide.geometry.cylinder.batching import map_in_chunks, on_columns, run_tier
from jaxcollide.geometry.cylinder.candidates import tie_tolerance
from jaxcollide.geometry.cylinder.certificates import certify
from jaxcollide.geometry.cylinder.rim import rim_patterns
from jaxcollide.geometry.cylinder.search import search, search_kinks_after, search_rim

# Batches of at least this many pairs run the tiered search (:func:`search_tiered`); smaller ones
# (a vmapped single pair, the monitor's few pairs) the plain search on every pair.
TIER_MIN = 2048
# A pair whose certificate bounds agree within this many metres is settled at its lower bound
# (float32 only, as the robot checks' ``check.CERTIFY_TOLERANCE``; float64 pairs all go on).
TIER_TOLERANCE = {"float32": 1e-5}
# Alternating-projection rounds of the tier certificates. A settled pair's candidate is also its
# gradient's witness, whose direction converges more slowly than its value: 8 rounds settle most
# separated pairs with float32 gradients about as good as the plain search's (tests/test_tiers.py).
# Values do not depend on it: a pair settles only where its bounds agree within TIER_TOLERANCE.
TIER_ITERS = 8
# Pairs per call of a later tier's search (at most; a smaller batch uses an eighth of itself).
TIER_CHUNK = 8192
# The first tier (certificates and rim-rim tests, on every pair) runs over chunks of this many
# pairs (:func:`.batching.map_in_chunks`), so that its ~30 arrays per pair stay in cache between
# XLA's kernels instead of going through memory (a third less time on a batch of 1e6 pairs).
TIER_FIRST_CHUNK = 32768


def classify(d, a, al, ra, b, be, rb):
    """The tier tests of :func:`search_tiered`: ``((lower, upper, witness), settled, rim)``. A
    pair is settled (float32 only) when its certificate's bounds agree within
    :data:`TIER_TOLERANCE`; ``rim``: a rim-rim minimum is possible (:func:`.rim.rim_possible`)."""
    bounds, settled, oks = classify_patterns(d, a, al, ra, b, be, rb)
    return bounds, settled, functools.reduce(jnp.logical_or, oks)


def classify_patterns(d, a, al, ra, b, be, rb):
    """:func:`classify` with the rim-rim test per sign pattern (:func:`rim_patterns`, a list of
    four boolean arrays) instead of their union."""
    dtype = jnp.result_type(d[0])
    lower, upper, witness = certify(d, a, al, ra, b, be, rb, TIER_ITERS, True)
    tol = TIER_TOLERANCE.get(jnp.dtype(dtype).name)
    if tol is not None:
        settled = upper - lower <= tol
    else:
        settled = jnp.zeros(jnp.shape(lower), bool)
    oks = rim_patterns(d, a, al, ra, b, be, rb, jnp.maximum(-lower, upper))
    return (lower, upper, witness), settled, oks


def search_tiered(d, a, al, ra, b, be, rb):
    """:func:`search`'s results, cheaper on large batches (at least :data:`TIER_MIN` pairs):

    1. every pair gets a certificate (:func:`certify`, :data:`TIER_ITERS` rounds); in float32 a
       pair whose bounds agree within :data:`TIER_TOLERANCE` (separated pairs; penetrating ones
       where the certificate's depth bound meets the lower bound: side against side) is settled at
       its lower bound, with the certificate's candidate as its witness (within the tolerance below
       the exact distance: the safe side);
    2. the other pairs where no sign pattern can hold a rim-rim minimum (:func:`.rim.rim_possible`,
       with the bound ``max(-lower, upper) >= |min h|``) run the kink candidates
       (:func:`search_kinks_after`: the certificate stands in for their projection);
    3. the rest run the whole search (:func:`search_rim`), its rim circles on the sign
       patterns that :func:`rim_patterns` leaves possible only, two at a time
       (:func:`_run_pattern_pairs`; a pair with three or four possible patterns runs twice).

    Later tiers gather their pairs into chunks, so that a batch pays the expensive search only for
    the pairs that need it. Smaller batches, and any batch under ``vmap`` of a single pair, run the
    whole search on every pair."""
    batch = jnp.shape(d[0])
    m = math.prod(batch)
    if m < TIER_MIN:
        return search(d, a, al, ra, b, be, rb)
    sg = lax.stop_gradient
    flat = jax.tree.map(lambda x: sg(x).reshape(m), (d, a, al, ra, b, be, rb))
    (lower, _, (kind, n, coef)), settled, oks = map_in_chunks(
        classify_patterns, flat, TIER_FIRST_CHUNK
    )
    found = (-lower, n, kind, coef)
    chunk = min(TIER_CHUNK, max(256, m // 8))
    # The rank of each possible pattern among its pair's (1..4), and their count.
    rank = jnp.cumsum(jnp.stack([ok.astype(jnp.int32) for ok in oks], 0), axis=0)
    count = rank[-1]
    # The k-th possible pattern of each pair (k = 1..4; pattern 0 where there is none).
    nth = [
        functools.reduce(jnp.add, [jnp.where(oks[j] & (rank[j] == k), j, 0) for j in range(4)])
        for k in (1, 2, 3, 4)
    ]
    first = (nth[0], jnp.where(count >= 2, nth[1], nth[0]))
    second = (nth[2], jnp.where(count >= 4, nth[3], nth[2]))
    found = run_tier(
        ~settled & (count == 0), search_kinks_after, flat, found, chunk, with_found=True
    )
    found = _run_pattern_pairs(
        ~settled & (count >= 1), ~settled & (count >= 3), first, second, flat, found, chunk
    )
    return jax.tree.map(lambda x: x.reshape(batch), found)


def _run_pattern_pairs(mask1, mask2, pats1, pats2, geometry, found, chunk: int):
    """The whole search (:func:`search_rim`) over two sign patterns at a time: first on the pairs of
    ``mask1`` with the patterns ``pats1`` (its result replaces ``found``), then on those of
    ``mask2`` with ``pats2`` (kept where it is lower than the first by more than the tie
    tolerance). One loop over the chunks of both, the second's starting on a chunk of its own
    (no pair twice in a chunk), so that the search is compiled once. Most pairs of the whole
    tier leave one or two patterns possible (nine in ten on random arm-scale pairs): the rim
    circles then run on two patterns instead of four."""
    m = mask1.shape[0]
    n1 = (jnp.sum(mask1, dtype=jnp.int32) + chunk - 1) // chunk
    n2 = (jnp.sum(mask2, dtype=jnp.int32) + chunk - 1) // chunk
    idx1 = compact.nonzero(mask1, m + chunk, m)
    idx2 = compact.nonzero(mask2, m + chunk, m)

    def body(c, found):
        later = c >= n1
        ids = jnp.where(
            later,
            lax.dynamic_slice(idx2, ((c - n1) * chunk,), (chunk,)),
            lax.dynamic_slice(idx1, (c * chunk,), (chunk,)),
        )
        take = jnp.minimum(ids, m - 1)
        g = jax.tree.map(lambda x: x[take], geometry)
        pats = tuple(
            jnp.where(later, p2[take], p1[take]) for p1, p2 in zip(pats1, pats2, strict=True)
        )
        old = jax.tree.map(lambda x: x[take], found)
        # Each pass merges into the pair's result so far: the first tier's certificate, then the
        # first pass's (kept by the second unless it is lower by more than the tie tolerance).
        res = on_columns(search_rim)(old, *g, pats=pats)  # see there
        d, _, al, ra, _, be, rb = g
        keep = later & ~(res[0] < old[0] - tie_tolerance(res[0].dtype, d, al, ra, be, rb))
        res = jax.tree.map(lambda o, r: jnp.where(keep, o, r), old, res)
        return jax.tree.map(lambda o, r: o.at[ids].set(r, mode="drop"), found, res)

    return lax.fori_loop(0, n1 + n2, body, found)
