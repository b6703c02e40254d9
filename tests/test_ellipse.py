"""The kink circles' 2-D subproblem (``cylinder.ellipse.ellipse_normal``): the outward normal of an
ellipse at the boundary point closest to a point q, inside or outside, against a brute-force
reference.

The normal m is right when it minimises g(m) = h_E(m) - q.m over unit m (h_E the ellipse's support
function): that minimum is minus q's signed distance to the ellipse, and the kink circles' candidate
values are g plus terms that do not depend on m. The reference minimises g by dense sampling of the
angle and a golden-section refinement around the best sample: no root-finding, nothing shared with
the kernel. The problems are adversarial on purpose: degenerate ellipses (a segment, a circle),
points at the centre, on the axes, on the boundary and at the evolute's cusp, where the root the
kernel solves for is a near-triple one.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollide.geometry import cylinder as cyl


def _g(q0, q1, e0, e1, m0, m1):
    n = np.hypot(m0, m1)
    m0, m1 = m0 / n, m1 / n
    return np.sqrt(e0**2 * m0**2 + e1**2 * m1**2) - (q0 * m0 + q1 * m1)


def _reference(q0, q1, e0, e1, samples=4096, rounds=60):
    """min over the angle p of g((cos p, sin p)): the best of ``samples`` angles, refined by golden
    section on the bracket of its two neighbours (float64 numpy)."""
    p = np.linspace(-np.pi, np.pi, samples, endpoint=False)
    vals = _g(q0[:, None], q1[:, None], e0[:, None], e1[:, None], np.cos(p), np.sin(p))
    best = p[np.argmin(vals, axis=1)]
    step = 2 * np.pi / samples
    lo, hi = best - step, best + step
    r = (np.sqrt(5) - 1) / 2

    def at(x):
        return _g(q0, q1, e0, e1, np.cos(x), np.sin(x))

    for _ in range(rounds):
        x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
        left = at(x1) < at(x2)
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
    return np.minimum(at(0.5 * (lo + hi)), vals.min(axis=1))


def _problems(n=4000, seed=0):
    """Random ellipses (e0 >= e1, thin ones included) and points around them, plus special cases."""
    rng = np.random.default_rng(seed)
    e0 = 10 ** rng.uniform(-2, 0.3, n)
    e1 = e0 * np.where(rng.random(n) < 0.3, 10 ** rng.uniform(-7, 0, n), rng.random(n))
    scale = np.where(rng.random(n) < 0.5, 1.0, 10 ** rng.uniform(-3, 1, n))
    q0 = rng.normal(size=n) * e0 * scale
    q1 = rng.normal(size=n) * e0 * scale
    near = rng.random(n) < 0.25
    q1[near] *= 10 ** rng.uniform(-8, -2, near.sum())
    near = rng.random(n) < 0.25
    q0[near] *= 10 ** rng.uniform(-8, -2, near.sum())
    # Near the evolute's cusp on the major axis, x0 = (e0^2 - e1^2) / e0, just inside or outside.
    m = 400
    c0 = 10 ** rng.uniform(-1.5, 0.3, m)
    c1 = c0 * rng.uniform(0.01, 0.9, m)
    cusp = (c0**2 - c1**2) / c0 * (1 + rng.uniform(-0.05, 0.05, m))
    off = c1 * 10 ** rng.uniform(-7, -1, m) * rng.choice([-1, 1], m)
    special = [
        # a point at the centre, on each axis, on the boundary; a circle; a segment (e1 = 0)
        (0.0, 0.0, 1.0, 0.5),
        (0.3, 0.0, 1.0, 0.5),
        (0.0, 0.2, 1.0, 0.5),
        (-2.0, 0.0, 1.0, 0.5),
        (0.0, -3.0, 1.0, 0.5),
        (1.0, 0.0, 1.0, 0.5),
        (0.0, 0.5, 1.0, 0.5),
        (0.6, 0.4, 1.0, 1.0),
        (0.0, 0.0, 1.0, 1.0),
        (0.4, 0.3, 1.0, 0.0),
        (0.4, 0.0, 1.0, 0.0),
        (2.0, 0.1, 1.0, 0.0),
        (0.0, 0.0, 0.7, 0.0),
    ]
    sp = np.array(special).T
    cols = [np.concatenate(x) for x in zip((q0, q1, e0, e1), (cusp, off, c0, c1), sp, strict=True)]
    return [np.asarray(c, np.float64) for c in cols]


_ELLIPSE_NORMAL = jax.jit(cyl.ellipse.ellipse_normal, static_argnums=4)


def _solve(cols, dtype, iters):
    args = [jnp.asarray(c, dtype) for c in cols]
    m0, m1 = _ELLIPSE_NORMAL(*args, iters)
    return np.asarray(m0, np.float64), np.asarray(m1, np.float64)


@functools.cache
def _problems_and_reference(seed):
    """:func:`_problems` and their reference minima (computed once per seed)."""
    cols = _problems(seed=seed)
    return cols, _reference(*cols)


def test_ellipse_normal_float64_matches_brute_force(x64):
    cols, ref = _problems_and_reference(0)
    m0, m1 = _solve(cols, jnp.float64, cyl.ellipse.ELLIPSE_ITERS_F64)
    assert np.all(np.isfinite(m0)) and np.all(np.isfinite(m1))
    err = _g(*cols, m0, m1) - ref
    # Never below the minimum (the reference is a minimum over directions too), and at it.
    assert err.min() > -1e-12
    assert err.max() < 1e-10 * max(1.0, np.abs(cols[:2]).max())


def test_ellipse_normal_float32_within_its_tolerance():
    cols, ref = _problems_and_reference(1)
    m0, m1 = _solve(cols, jnp.float32, cyl.ellipse.ELLIPSE_ITERS_F32)
    assert np.all(np.isfinite(m0)) and np.all(np.isfinite(m1))
    err = _g(*cols, m0, m1) - ref
    # float32 rounding of the inputs and of the normal: well inside the kernel's 1e-4 m.
    assert np.abs(err).max() < 2e-5


@pytest.mark.parametrize("iters", [3])
def test_ellipse_reference_tells_an_unconverged_solver(x64, iters):
    """The comparison above can fail: stopped early, the same solver is far from the minimum."""
    cols, ref = _problems_and_reference(0)
    err = _g(*cols, *_solve(cols, jnp.float64, iters)) - ref
    assert err.max() > 1e-4


def test_ellipse_normal_nan_in_nan_out():
    cols = [
        np.array([np.nan, 0.3]),
        np.array([0.2, np.nan]),
        np.array([1.0, 1.0]),
        np.array([0.5, 0.5]),
    ]
    m0, m1 = _solve(cols, jnp.float32, cyl.ellipse.ELLIPSE_ITERS_F32)
    assert np.all(np.isnan(m0) | np.isnan(m1))
