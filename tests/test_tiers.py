"""The tiered search of large cylinder batches (``cylinder._search_tiered``) against the plain search.

A batch of at least ``cylinder.TIER_MIN`` pairs settles most separated pairs by a certificate
(float32), runs only the kink candidates where no rim-rim minimum is possible, and gathers the rest
into the whole search. Its results must be the plain search's (every pair searched, as a vmapped
single pair runs), within the certificate tolerance in float32 and to rounding in float64, values
and gradients, and each tier must be exercised by the draw.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollide as jc
from jaxcollide.geometry import _vec3 as v3
from jaxcollide.geometry import cylinder as cyl
from tests.reference.support import RefShape, reference_signed_distance

M = 2 * cyl.TIER_MIN


def _draw(m: int, seed: int = 0):
    """``m`` random arm-scale cylinder pairs (lengths 0.05-3 m, radii 0.02-0.5 m, centres spread
    0.6 m: about a quarter penetrating), as the kernel's six float64 arguments."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(2):
        c = rng.normal(size=(m, 3)) * 0.6
        a = rng.normal(size=(m, 3))
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        hl = rng.uniform(0.025, 1.5, (m, 1))
        out += [c - hl * a, c + hl * a, rng.uniform(0.02, 0.5, m)]
    return out


def _tiers(args):
    """The tier of each pair (0 settled, 1 kinks only, 2 whole search): ``cylinder._tiers``, the
    tests ``_search_tiered`` makes."""
    p0a, p1a, ra, p0b, p1b, rb = cyl._prep("vvsvvs", *args)
    ca, a, al = cyl._axis(p0a, p1a)
    cb, b, be = cyl._axis(p0b, p1b)
    _, settled, rim = cyl._tiers(v3.sub(ca, cb), a, al, ra, b, be, rb)
    return np.asarray(jnp.where(settled, 0, jnp.where(rim, 2, 1)))


_TIERED = jax.jit(lambda *x: cyl.cylinder_cylinder(*x)[0])
_PLAIN = jax.jit(jax.vmap(lambda *x: cyl.cylinder_cylinder(*x)[0]))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_tiered_search_matches_the_plain_search(dtype, x64):
    args = [jnp.asarray(x, dtype) for x in _draw(M)]
    tier = _tiers(args)
    counts = np.bincount(tier, minlength=3)
    if dtype == np.float32:
        assert counts.min() >= 200, counts  # every tier exercised
    else:
        assert counts[0] == 0 and counts[1:].min() >= 200, counts  # float64 settles nothing
    tiered = np.asarray(_TIERED(*args), np.float64)
    plain = np.asarray(_PLAIN(*args), np.float64)
    tol = 1e-9 if dtype == np.float64 else 2e-5
    for t in range(3):
        diff = np.abs(tiered - plain)[tier == t]
        assert diff.size == 0 or diff.max() <= tol, (t, diff.max())


def test_tiered_search_matches_the_oracle(x64):
    """Pairs of each tier (float64 and float32) against the independent support-function oracle."""
    m = M
    base = _draw(m, seed=1)
    tier32 = _tiers([jnp.asarray(x, np.float32) for x in base])
    rows = np.concatenate([np.flatnonzero(tier32 == t)[:8] for t in range(3)])
    want = np.array(
        [
            reference_signed_distance(
                RefShape("cylinder", p0=base[0][k], p1=base[1][k], radius=float(base[2][k])),
                RefShape("cylinder", p0=base[3][k], p1=base[4][k], radius=float(base[5][k])),
            )
            for k in rows
        ]
    )
    for dtype, sep, pen in ((np.float64, 1e-7, 1e-6), (np.float32, 1e-4, 1e-4)):
        got = np.asarray(_TIERED(*[jnp.asarray(x, dtype) for x in base]), np.float64)[rows]
        tol = np.where(want > 0, sep, pen)
        assert np.all(np.abs(got - want) <= tol), (dtype, got - want)


def test_tiered_gradient_matches_the_plain_gradient(x64):
    args = [jnp.asarray(x) for x in _draw(M, seed=2)]
    grad = jax.jit(jax.grad(lambda *x: jnp.sum(cyl.cylinder_cylinder(*x)[0]), argnums=range(6)))
    plain = jax.jit(jax.vmap(jax.grad(lambda *x: cyl.cylinder_cylinder(*x)[0], argnums=range(6))))
    g64 = [np.asarray(g) for g in grad(*args)]
    p64 = [np.asarray(g) for g in plain(*args)]
    # Where the two runs settle on different candidates of one minimum (a kink reached by a refined
    # direction), the envelope-theorem gradients differ by the directions' rounding: the issue's
    # finite-difference tolerance, rel. 1e-4.
    for g, p in zip(g64, p64, strict=True):
        np.testing.assert_allclose(g, p, rtol=1e-4, atol=1e-6)
    # float32: the settled pairs' gradient comes from the certificate's candidate. Against the
    # float64 gradient, per pair (the largest relative error of the six fields' norms), the tiers
    # must do no worse than the plain float32 search (which errs too, near kinks where float32
    # and float64 take different sides).
    a32 = [x.astype(np.float32) for x in args]
    tier = _tiers(a32)

    def err(gs):
        return np.max(
            [
                np.linalg.norm((np.asarray(g, np.float64) - b).reshape(M, -1), axis=1)
                / np.maximum(np.linalg.norm(b.reshape(M, -1), axis=1), 1e-3)
                for g, b in zip(gs, p64, strict=True)
            ],
            axis=0,
        )

    tiered, every = err(grad(*a32)), err(plain(*a32))
    assert np.all(np.isfinite(tiered))
    for t in range(3):
        for q in (0.5, 0.9, 0.99):
            got, ref = np.quantile(tiered[tier == t], q), np.quantile(every[tier == t], q)
            assert got <= 1.5 * ref + 1e-3, (t, q, got, ref)


def test_tiered_search_nan_in_nan_out():
    args = [np.asarray(x, np.float32) for x in _draw(M, seed=3)]
    args[0][5, 1] = np.nan
    args[5][9] = np.nan
    sd = np.asarray(_TIERED(*args))
    assert np.isnan(sd[5]) and np.isnan(sd[9])
    assert np.all(np.isfinite(np.delete(sd, [5, 9])))


def test_signed_distance_runs_the_tiers_and_vmaps():
    """``signed_distance`` hands cylinder batches to the kernel whole (tiered), also under vmap."""
    p0a, p1a, ra, p0b, p1b, rb = [np.asarray(x, np.float32) for x in _draw(M, seed=4)]
    a, b = jc.Cylinder(p0a, p1a, ra), jc.Cylinder(p0b, p1b, rb)
    sd = np.asarray(jax.jit(jc.signed_distance)(a, b))
    np.testing.assert_array_equal(sd, np.asarray(_TIERED(p0a, p1a, ra, p0b, p1b, rb)))
    two = jax.tree.map(lambda x: np.stack([x, x[::-1]]), (a, b))
    sd2 = np.asarray(jax.jit(jax.vmap(jc.signed_distance))(*two))
    np.testing.assert_allclose(sd2[0], sd, atol=2e-5)
    np.testing.assert_allclose(sd2[1], sd[::-1], atol=2e-5)
