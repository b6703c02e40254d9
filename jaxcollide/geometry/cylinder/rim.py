"""Rim against rim: a smooth critical point of h, as a critical point of the rims' distance.

In a sign pattern sigma = (sign(a.n), sign(b.n)) a smooth critical point of h has its support
points on one rim circle each: X on A's (centre q_sigma = d + sigma_a al a + sigma_b be b, radius
ra, normal a; B's centre at the origin) and Y on B's (centre 0, radius rb, normal b). Its direction
is that of a critical point p = X - Y of the distance between the two circles, with Y the point of
B's rim nearest to X: a 1-D problem in X's angle theta. Along it n(theta) = s p / |p| (s =
sign(p.(p - q_sigma)), the side on which X and -Y are support points of the rims) and H(theta) =
h(n(theta)) >= min h, equal to |p| where p lies on the boundary of A - B.

Each pattern samples RIM_SAMPLES angles, keeps its RIM_KEEP_H best samples by H, then its
RIM_KEEP_G best by |p|, none adjacent to one taken before, and refines them by Newton steps on
|p|^2, each at most half a sample spacing (from a sample in a basin the Newton stays in it). H
ranks the samples because |p| also has local minima inside A - B, and the one that matters can sit
on a slope of |p| between samples (test_rim_rim_regressions in tests/test_cylinder.py); |p| ranks
them too because where the pair is separated or barely penetrating, p is short near the minimum and
n(theta) turns fast with theta, so that H is large at the samples next to it. With both kinds of
seed, 12 samples find what more do; the accuracy screens show no miss (RESULTS.md, Geometry:
cylinder accuracy).

The rim circles run only on the pairs where a rim-rim minimum is possible at all
(:func:`rim_possible`: a lower bound of each pattern's circles' distance against a bound of
|min h|); elsewhere the minimum lies on a kink.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.batching import run_tier
from jaxcollide.geometry.cylinder.candidates import REFINED, argmin, tie_tolerance
from jaxcollide.geometry.cylinder.support import support
from jaxcollide.geometry.primitives import safe_div

# The sign patterns (sign(a.n), sign(b.n)) of the rim-rim problems.
_PATTERNS_NP = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))
# Sampled angles per sign pattern, seeds kept by H and by |p|, Newton steps (float64, float32).
RIM_SAMPLES = 12
RIM_KEEP_H = 2
RIM_KEEP_G = 2
RIM_ITERS = 10
RIM_ITERS_F32 = 6
_RIM_ANGLES = [
    (math.cos(2 * math.pi * k / RIM_SAMPLES), math.sin(2 * math.pi * k / RIM_SAMPLES))
    for k in range(RIM_SAMPLES)
]


def _rim_point(cq, e1, e2, ra, b, rb, c, s):
    """X = cq + ra (c e1 + s e2), Y the point of B's rim nearest to X, and p = X - Y."""
    x = v3.add(cq, v3.add(v3.scale(ra * c, e1), v3.scale(ra * s, e2)))
    z = v3.dot(x, b)
    radial = v3.axpy(x, -z, b)
    rho2 = v3.dot(radial, radial)
    ok = rho2 > 1e-30
    k = jnp.where(ok, rb * lax.rsqrt(jnp.where(ok, rho2, 1.0)), 0.0)
    return x, z, rho2, v3.sub(x, v3.scale(k, radial))


def _rim_gap2(cq, e1, e2, ra, b, rb, c, s):
    """``|p|^2`` of :func:`_rim_point`, to rank the samples, written apart from it (``rho^2`` as
    ``|x|^2 - z^2``): with ``|p|^2`` taken from its ``p``, XLA's CPU backend stores ``p`` for
    both rankings, and the seeds' selection costs about twice as much."""
    x = v3.add(cq, v3.add(v3.scale(ra * c, e1), v3.scale(ra * s, e2)))
    z = v3.dot(x, b)
    rho = jnp.sqrt(jnp.maximum(v3.dot(x, x) - z * z, 0.0))
    return z * z + (rho - rb) * (rho - rb)


def _rim_dir(p, cq):
    """n = s p / |p| with s = sign(p.(p - cq)) (see the module docstring)."""
    s = jnp.where(v3.dot(p, v3.sub(p, cq)) >= 0, 1.0, -1.0)
    return v3.scale(s * lax.rsqrt(jnp.maximum(v3.dot(p, p), 1e-30)), p)


def rim_rim(d, a, al, ra, b, be, rb, signs=None):
    """Candidate directions for rim against rim (see the module docstring): 4 sign patterns (or the
    P patterns ``signs``, a list of per-pair ``(sa, sb)`` arrays: see :func:`pattern_signs`) x R
    refined angles (``R = RIM_KEEP_H + RIM_KEEP_G``), as a 3-vector of ``(P * R, *batch)`` arrays
    (held constant: refined).

    The pattern and sample axes lead, so that every operation runs along the contiguous batch
    (with them trailing, after the batch, the same solver runs almost twice as slow)."""
    dtype = jnp.result_type(d[0])
    batch = jnp.shape(d[0])
    nb = len(batch)
    e1, e2 = v3.perp_basis(a)
    # The geometry with two leading axes (pattern, sample), each of length 1 here.
    lead = lambda x: jnp.asarray(x)[None, None]  # noqa: E731
    npat = 4 if signs is None else len(signs)
    sa, sb = (x[:, None] for x in _pattern_axes(signs, dtype, nb))
    cq = tuple(lead(d[c]) + sa * lead(al * a[c]) + sb * lead(be * b[c]) for c in range(3))
    dk, ak, e1k, e2k, bk = (tuple(lead(x) for x in u) for u in (d, a, e1, e2, b))
    alk, rak, bek, rbk = lead(al), lead(ra), lead(be), lead(rb)

    cs = np.asarray(_RIM_ANGLES)
    col = lambda x: jnp.asarray(x, dtype).reshape((1, -1) + (1,) * nb)  # noqa: E731
    ck, sk = col(cs[:, 0]), col(cs[:, 1])
    _, _, _, pk = _rim_point(cq, e1k, e2k, rak, bk, rbk, ck, sk)
    hk = support(_rim_dir(pk, cq), dk, ak, alk, rak, bk, bek, rbk)  # (4, K, *batch)
    gk = _rim_gap2(cq, e1k, e2k, rak, bk, rbk, ck, sk)
    iota = jnp.arange(RIM_SAMPLES, dtype=jnp.int32).reshape((1, -1) + (1,) * nb)
    keep = RIM_KEEP_H + RIM_KEEP_G
    c0, s0 = [], []
    for r in range(keep):
        rank = hk if r < RIM_KEEP_H else gk
        j = argmin(rank, 1, keepdims=True)  # (4, 1, *batch)
        hit = iota == j
        c0.append(jnp.sum(jnp.where(hit, ck, 0.0), axis=1, keepdims=True))
        s0.append(jnp.sum(jnp.where(hit, sk, 0.0), axis=1, keepdims=True))
        gap = jnp.abs(iota - j)
        near = jnp.minimum(gap, RIM_SAMPLES - gap) <= 1
        hk = jnp.where(near, jnp.inf, hk)
        gk = jnp.where(near, jnp.inf, gk)
    c0, s0 = jnp.concatenate(c0, 1), jnp.concatenate(s0, 1)  # (4, R, *batch)
    iters = RIM_ITERS if dtype == jnp.float64 else RIM_ITERS_F32
    half = math.pi / RIM_SAMPLES

    def body(_, st):
        c, s = st
        x, z, rho2, _ = _rim_point(cq, e1k, e2k, rak, bk, rbk, c, s)
        # d/dtheta of G = z^2 + (rho - rb)^2, from X' = ra (-s e1 + c e2) and X'' = cq - X.
        x1 = v3.add(v3.scale(-rak * s, e1k), v3.scale(rak * c, e2k))
        x2 = v3.sub(cq, x)
        z1, z2 = v3.dot(x1, bk), v3.dot(x2, bk)
        rho = jnp.sqrt(rho2)
        inv = 1.0 / jnp.maximum(rho, 1e-30)
        r1 = (v3.dot(x, x1) - z * z1) * inv
        r2 = (v3.dot(x1, x1) + v3.dot(x, x2) - z1 * z1 - z * z2 - r1 * r1) * inv
        g1 = z * z1 + (rho - rbk) * r1
        g2 = z1 * z1 + z * z2 + r1 * r1 + (rho - rbk) * r2
        step = jnp.where(g2 > 0, -safe_div(g1, g2), -half * jnp.sign(g1))
        step = jnp.clip(step, -half, half)
        k = lax.rsqrt(1.0 + step * step)
        return (c - s * step) * k, (s + c * step) * k

    c, s = lax.fori_loop(0, iters, body, (c0, s0))
    x, z, _, p = _rim_point(cq, e1k, e2k, rak, bk, rbk, c, s)
    n = _rim_dir(p, cq)
    # At a critical point p is perpendicular to both rims' tangents, so n is also +-(tX x tY),
    # on the side of its sign pattern: where the rims touch, p vanishes and only that form gives
    # the direction (with n from p, exactly touching pairs come out ~1e-5 m too deep in float64).
    tx = v3.add(v3.scale(-rak * s, e1k), v3.scale(rak * c, e2k))
    nc = v3.cross(tx, v3.cross(bk, v3.axpy(x, -z, bk)))
    an, bn = v3.dot(ak, nc), v3.dot(bk, nc)
    flip = jnp.where(jnp.abs(an) >= jnp.abs(bn), sa * an, sb * bn) < 0
    nc2 = v3.dot(nc, nc)
    ok = nc2 > 1e-30
    k = jnp.where(flip, -1.0, 1.0) * lax.rsqrt(jnp.where(ok, nc2, 1.0))
    n = v3.where(ok, v3.scale(k, nc), n)
    return tuple(x.reshape((npat * keep, *batch)) for x in n)


# A batch of at least this many pairs gathers the pairs that need rim_rim into chunks of a
# 32nd of the batch (at least 16 pairs); a smaller one (a vmapped single pair, the monitor's few
# pairs) runs it on every pair. Small chunks: the robot checks' passes hold a few such pairs each.
_RIM_GATHER_MIN = 256
_RIM_CHUNK_MIN = 16
_RIM_CHUNK_DIV = 32


def rim_merge(found, d, a, al, ra, b, be, rb, signs=None):
    """``found`` with the best of :func:`rim_rim`'s directions where that is lower than
    ``found``'s value by more than the tie tolerance (a refined candidate, held constant)."""
    h, n, i, coef = found
    rim = rim_rim(d, a, al, ra, b, be, rb, signs)
    lead = lambda x: x[None]  # noqa: E731
    hr = support(
        rim,
        *(tuple(map(lead, u)) for u in (d, a)),
        lead(al),
        lead(ra),
        tuple(map(lead, b)),
        lead(be),
        lead(rb),
    )
    j = argmin(hr, 0)
    hj = jnp.take_along_axis(hr, j[None], axis=0)[0]
    nj = tuple(jnp.take_along_axis(x, j[None], axis=0)[0] for x in rim)
    take = hj < h - tie_tolerance(h.dtype, d, al, ra, be, rb)
    zero = jnp.zeros_like(h)
    return (
        jnp.where(take, hj, h),
        v3.where(take, nj, n),
        jnp.where(take, REFINED.start, i),
        tuple(jnp.where(take, zero, c) for c in coef),
    )


def with_rim_rim(found, upper, d, a, al, ra, b, be, rb):
    """Add :func:`rim_rim`'s candidates to ``found`` (the kinks' result) on the pairs where a
    rim-rim minimum is possible (:func:`rim_possible`, with the bound ``max(h, upper) >= |min
    h|``: ``h`` of ``found`` bounds a penetration's depth, ``upper``, an upper bound of the
    signed distance from the projection, a clearance). On a batch of at least
    :data:`_RIM_GATHER_MIN` pairs those are gathered into chunks (a robot check's pairs are mostly
    separated, most of them with the minimum on a kink)."""
    h = found[0]
    batch = jnp.shape(h)
    m = math.prod(batch)
    need = rim_possible(d, a, al, ra, b, be, rb, jnp.maximum(h, upper))
    if m < _RIM_GATHER_MIN:
        merged = rim_merge(found, d, a, al, ra, b, be, rb)
        return jax.tree.map(lambda x, y: jnp.where(need, x, y), merged, found)
    flat = jax.tree.map(lambda x: x.reshape(m), ((d, a, al, ra, b, be, rb), found, need))
    geometry, found, need = flat
    out = run_tier(
        need, rim_merge, geometry, found, max(_RIM_CHUNK_MIN, m // _RIM_CHUNK_DIV), with_found=True
    )
    return jax.tree.map(lambda x: x.reshape(batch), out)


def pattern_signs(pats, dtype):
    """Per-pair sign patterns: indices into :data:`_PATTERNS_NP` (int arrays) → a list of
    ``(sa, sb)`` float arrays."""
    table = np.asarray(_PATTERNS_NP)
    return [tuple(jnp.asarray(table[:, k], dtype)[p] for k in (0, 1)) for p in pats]


def _pattern_axes(signs, dtype, nb: int):
    """``(sa, sb)`` with a leading pattern axis: the four of :data:`_PATTERNS_NP` as constants of
    shape ``(4, 1, ...)`` (``nb`` ones) where ``signs`` is None, else the per-pair ``signs``
    stacked, ``(P, *batch)``."""
    if signs is None:
        table = np.asarray(_PATTERNS_NP)
        return tuple(jnp.asarray(table[:, k], dtype).reshape((4,) + (1,) * nb) for k in (0, 1))
    return tuple(jnp.stack([sg[k] for sg in signs], 0) for k in (0, 1))


def rim_possible(d, a, al, ra, b, be, rb, bound, signs=None):
    """Whether some sign pattern may hold the global minimum of h as a smooth (rim-rim) critical
    point, given ``bound >= |min h|``. At such a point n* of pattern sigma, the support point of
    A - B is p = X - Y = h(n*) n*, with X on A's rim circle (centre q_sigma = d + sigma_a al a +
    sigma_b be b, radius ra, normal a) and Y on B's (centre 0, radius rb, normal b): so the two
    circles come within |h(n*)| <= bound of each other. Their distance is at least |q_sigma| - ra -
    rb, |a.q_sigma| - rb |a x b| (the distance of Y from X's plane) and |b.q_sigma| - ra |a x b|.
    Where every pattern's circles lie farther apart, the minimum lies on a kink and
    :func:`.search.search_kinks` finds it. A relative slack of 1e-3 keeps rounding on the side of the
    whole search."""
    return functools.reduce(jnp.logical_or, rim_patterns(d, a, al, ra, b, be, rb, bound, signs))


def rim_patterns(d, a, al, ra, b, be, rb, bound, signs=None):
    """:func:`rim_possible` per sign pattern (``signs``: default the four of
    :data:`_PATTERNS_NP`, or per-pair ``(sa, sb)`` arrays): a list of boolean arrays."""
    reach = bound * (1.0 + 1e-3) + 1e-6 * (1.0 + ra + rb)
    s = v3.safe_norm(v3.cross(a, b))
    out = []
    for sa, sb in _PATTERNS_NP if signs is None else signs:
        q = v3.add(d, v3.add(v3.scale(sa * al, a), v3.scale(sb * be, b)))
        gap = jnp.maximum(v3.safe_norm(q) - ra - rb, jnp.abs(v3.dot(a, q)) - rb * s)
        gap = jnp.maximum(gap, jnp.abs(v3.dot(b, q)) - ra * s)
        out.append(gap <= reach)
    return out
