"""The public distance API: dispatch over all 10 kind pairs, closed forms, witnesses, batching,
jit/vmap/grad, bad input and NaN handling.

Closed forms are checked against a brute-force minimiser over the segment parameters (grid + bounded
L-BFGS-B polish, float64 NumPy/SciPy, written independently of the kernels). Witness points are
checked with NumPy point-to-shape distances written here.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

import jaxcollide as jc

KINDS = ("sphere", "capsule", "cylinder", "box")
PAIRS = list(itertools.combinations_with_replacement(KINDS, 2))  # the 10 unordered pairs
M = 32  # batch per pair


def _rot(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _batch(kind, rng, n, spread):
    c = rng.normal(size=(n, 3)) * spread
    if kind == "sphere":
        return jc.Sphere(c, rng.uniform(0.02, 0.5, n))
    if kind == "box":
        return jc.Box(c, np.stack([_rot(rng) for _ in range(n)]), rng.uniform(0.02, 0.5, (n, 3)))
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    hl = rng.uniform(0.025, 1.5, (n, 1))
    cls = jc.Capsule if kind == "capsule" else jc.Cylinder
    return cls(c - hl * a, c + hl * a, rng.uniform(0.02, 0.5, n))


def _outside_distance(shape, p):
    """NumPy distance from points p (n, 3) to a batched shape (0 inside)."""
    f = {
        k: np.asarray(v, np.float64)
        for k, v in zip(shape._fields, jax.tree.leaves(shape), strict=True)
    }
    if shape.kind == "sphere":
        return np.maximum(np.linalg.norm(p - f["center"], axis=1) - f["radius"], 0)
    if shape.kind == "box":
        q = np.einsum("nij,ni->nj", f["rotation"], p - f["center"])
        return np.linalg.norm(np.maximum(np.abs(q) - f["half_extents"], 0), axis=1)
    d = f["p1"] - f["p0"]
    L = np.linalg.norm(d, axis=1)
    a = d / L[:, None]
    t = np.sum((p - f["p0"]) * a, axis=1)
    if shape.kind == "capsule":
        y = f["p0"] + np.clip(t, 0, L)[:, None] * a
        return np.maximum(np.linalg.norm(p - y, axis=1) - f["radius"], 0)
    rho = np.linalg.norm((p - f["p0"]) - t[:, None] * a, axis=1)
    ax = np.maximum(np.maximum(-t, t - L), 0)
    return np.hypot(ax, np.maximum(rho - f["radius"], 0))


_cp = jax.jit(jc.closest_points)


@pytest.fixture(scope="module")
def pair_results():
    """closest_points for every ordered kind pair on one fixed float32 batch (compiled once each)."""
    rng = np.random.default_rng(0)
    out = {}
    for ka, kb in PAIRS:
        A = _batch(ka, rng, M, 0.0)
        B = _batch(kb, rng, M, 0.5)
        out[(ka, kb)] = (A, B, _cp(A, B), _cp(B, A))
    return out


@pytest.mark.parametrize("pair", PAIRS, ids=lambda p: f"{p[0]}-{p[1]}")
def test_both_orders_agree(pair, pair_results):
    _, _, ab, ba = pair_results[pair]
    np.testing.assert_allclose(ab.distance, ba.distance, atol=2e-6, rtol=0)
    # Where the normal is unique (no tie between directions), swapping negates it.
    sd = np.asarray(ab.distance)
    ok = np.abs(sd) > 1e-3
    np.testing.assert_allclose(np.asarray(ab.normal)[ok], -np.asarray(ba.normal)[ok], atol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(ab.normal, axis=-1), 1.0, atol=1e-5)
    assert (sd > 0).any() and (sd < 0).any()


@pytest.mark.parametrize("pair", PAIRS, ids=lambda p: f"{p[0]}-{p[1]}")
def test_witness_points(pair, pair_results):
    A, B, r, _ = pair_results[pair]
    pa, pb = np.asarray(r.p_a, np.float64), np.asarray(r.p_b, np.float64)
    sd, n = np.asarray(r.distance, np.float64), np.asarray(r.normal, np.float64)
    np.testing.assert_allclose(pb, pa + sd[:, None] * n, atol=1e-5)
    da, db = _outside_distance(A, pa), _outside_distance(B, pb)
    assert da.max() <= 1e-4  # p_a is always a point of a (a projection onto a's support face)
    sep = sd > 0
    np.testing.assert_allclose(np.linalg.norm(pb - pa, axis=1)[sep], sd[sep], atol=1e-4)
    exact = "cylinder" not in pair
    # Closed forms and separated box pairs give exact witnesses; the others come from alternating
    # projections on the support faces (measured worst case on this batch, see the report).
    tol = 1e-4 if exact else 5e-2
    assert db[sep].max(initial=0) <= tol
    assert db[~sep].max(initial=0) <= (
        1e-4 if pair[1] == "sphere" and pair[0] == "sphere" else 5e-2
    )


def test_nan_in_nan_out(pair_results):
    for (ka, kb), (A, B, _, _) in pair_results.items():
        leaves = jax.tree.leaves(A)
        poisoned = [
            jnp.asarray(x).at[0].set(jnp.nan) if i == 0 else x for i, x in enumerate(leaves)
        ]
        A_nan = jax.tree.unflatten(jax.tree.structure(A), poisoned)
        r = _cp(A_nan, B)
        assert np.isnan(np.asarray(r.distance)[0]), (ka, kb)
        assert np.isnan(np.asarray(r.normal)[0]).all(), (ka, kb)
        assert np.isfinite(np.asarray(r.distance)[1:]).all(), (ka, kb)
        # intersects is signed_distance <= margin with NaN counted as a collision (unknown clearance)
        assert not bool(np.asarray(r.distance)[0] > 0.0)


_inter = jax.jit(jc.intersects)


def test_intersects_consistent_with_distance(pair_results):
    for pair in [("sphere", "capsule"), ("capsule", "capsule"), ("capsule", "box")]:
        A, B, r, _ = pair_results[pair]
        sd = np.asarray(r.distance)
        for margin in (0.0, 0.05):
            np.testing.assert_array_equal(np.asarray(_inter(A, B, margin)), sd <= margin)
        A_nan = jax.tree.map(lambda x: jnp.asarray(x).at[0].set(jnp.nan), A)
        assert bool(_inter(A_nan, B, 0.0)[0]), "an unknown clearance counts as a collision"


def test_second_call_does_not_recompile(pair_results):
    A, B, _, _ = pair_results[("capsule", "box")]
    size = _cp._cache_size()
    moved = jax.tree.map(lambda x: x + 0.01, A)
    _cp(moved, B).distance.block_until_ready()
    assert _cp._cache_size() == size


# --------------------------------------------------------------------------------------------------
# closed forms against brute force (float64)


def _segment_distance(p0, p1, q0, q1):
    """min |x(s) - y(t)| over [0,1]^2: 41x41 grid, then bounded L-BFGS-B from the best cell."""
    s = np.linspace(0, 1, 41)
    X = p0 + s[:, None] * (p1 - p0)
    Y = q0 + s[:, None] * (q1 - q0)
    D = np.linalg.norm(X[:, None, :] - Y[None, :, :], axis=2)
    i, j = np.unravel_index(np.argmin(D), D.shape)

    def f(z):
        d = p0 + z[0] * (p1 - p0) - q0 - z[1] * (q1 - q0)
        return d @ d

    res = minimize(f, [s[i], s[j]], bounds=[(0, 1), (0, 1)], method="L-BFGS-B", tol=1e-16)
    return float(np.sqrt(max(min(res.fun, D[i, j] ** 2), 0.0)))


def _capsule_cases(rng):
    """Random skew pairs, plus parallel, collinear, crossing and touching ones."""
    cases = []
    for _ in range(12):
        p0, q0 = rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.5
        cases.append((p0, p0 + rng.normal(size=3), q0, q0 + rng.normal(size=3)))
    for _ in range(4):  # parallel, offset sideways and along the axis
        p0, d = rng.normal(size=3), rng.normal(size=3)
        off = np.cross(d, rng.normal(size=3)) * 0.1 + d * rng.uniform(-1.5, 1.5)
        cases.append((p0, p0 + d, p0 + off, p0 + off + d * rng.uniform(0.2, 2)))
    for _ in range(2):  # collinear, overlapping and apart
        p0, d = rng.normal(size=3), rng.normal(size=3)
        cases.append((p0, p0 + d, p0 + 0.5 * d, p0 + 2.5 * d))
        cases.append((p0, p0 + d, p0 + 1.5 * d, p0 + 2.5 * d))
    for _ in range(2):  # crossing at a point (distance 0)
        x, u, v = rng.normal(size=(3, 3))
        cases.append((x - u, x + 0.5 * u, x - 0.3 * v, x + v))
    return cases


def test_capsule_capsule_vs_brute_force(x64):
    rng = np.random.default_rng(3)
    cases = _capsule_cases(rng)
    ra, rb = rng.uniform(0.02, 0.5, len(cases)), rng.uniform(0.02, 0.5, len(cases))
    P0, P1, Q0, Q1 = (np.stack(c) for c in zip(*cases, strict=True))
    got = np.asarray(jc.signed_distance(jc.Capsule(P0, P1, ra), jc.Capsule(Q0, Q1, rb)))
    want = np.array([_segment_distance(*c) for c in cases]) - ra - rb
    np.testing.assert_allclose(got, want, atol=1e-7, rtol=0)


def test_sphere_pairs_vs_brute_force(x64):
    rng = np.random.default_rng(4)
    n = 16
    c = rng.normal(size=(n, 3))
    p0, p1 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    rs, rc = rng.uniform(0.02, 0.5, n), rng.uniform(0.02, 0.5, n)
    got = np.asarray(jc.signed_distance(jc.Sphere(c, rs), jc.Capsule(p0, p1, rc)))
    want = np.array([_segment_distance(c[i], c[i], p0[i], p1[i]) for i in range(n)]) - rs - rc
    np.testing.assert_allclose(got, want, atol=1e-7, rtol=0)
    c2 = rng.normal(size=(n, 3))
    got = np.asarray(jc.signed_distance(jc.Sphere(c, rs), jc.Sphere(c2, rc)))
    np.testing.assert_allclose(got, np.linalg.norm(c - c2, axis=1) - rs - rc, atol=1e-12)


def _tile(shape, m=M):
    """One shape broadcast to the fixture's batch (reuses the compiled closest_points)."""
    return jax.tree.map(
        lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (m, *np.shape(x))), shape
    )


def test_hand_computed_cylinder_pairs_through_dispatch(pair_results):
    """Routing of the cylinder kernels: side by side, coaxial end faces, sphere on the axis."""
    cyl = jc.Cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.3)
    cases = [
        (jc.Cylinder([1.0, 0.0, 0.2], [1.0, 0.0, 0.8], 0.2), 0.5),  # parallel, side by side
        (jc.Cylinder([0.0, 0.0, 1.5], [0.0, 0.0, 2.5], 0.1), 0.5),  # coaxial, end face to end face
        (jc.Capsule([1.0, -1.0, 0.5], [1.0, 1.0, 0.5], 0.2), 0.5),  # capsule across the side
        (jc.Sphere([0.0, 0.0, 1.4], 0.1), 0.3),  # sphere on the axis above the end face
    ]
    for other, want in cases:
        for x, y in ((cyl, other), (other, cyl)):
            got = np.asarray(_cp(_tile(x), _tile(y)).distance)
            np.testing.assert_allclose(got, want, atol=2e-6)


# --------------------------------------------------------------------------------------------------
# batching, gradients, errors


def test_broadcasting_over_batch_axes():
    rng = np.random.default_rng(5)
    s = jc.Sphere(rng.normal(size=(4, 1, 3)), rng.uniform(0.1, 0.3, (4, 1)))
    c = jc.Capsule(rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), 0.1)  # scalar radius
    got = jc.signed_distance(s, c)
    assert got.shape == (4, 3)
    for i, j in [(0, 0), (3, 2), (1, 2)]:
        one = jc.signed_distance(
            jc.Sphere(s.center[i, 0], s.radius[i, 0]), jc.Capsule(c.p0[j], c.p1[j], 0.1)
        )
        np.testing.assert_allclose(got[i, j], one, atol=1e-6)
    r = jc.closest_points(s, c)
    assert r.p_a.shape == r.p_b.shape == r.normal.shape == (4, 3, 3)
    assert jax.jit(jax.vmap(jc.signed_distance, in_axes=(0, None)))(s, c).shape == (4, 3)


_GRAD_SD = jax.jit(jax.grad(jc.signed_distance, argnums=(0, 1)))


def test_closed_form_gradients_finite_at_degenerate_configurations():
    z = np.zeros(3)
    ex = np.array([1.0, 0.0, 0.0])
    cases = [
        (jc.Sphere(z, 0.2), jc.Sphere(z, 0.3)),  # coincident centres
        (jc.Sphere(z, 0.2), jc.Sphere(0.5 * ex, 0.3)),  # exactly touching
        (jc.Sphere(0.5 * ex, 0.2), jc.Capsule(z, ex, 0.1)),  # centre on the axis
        (jc.Sphere(ex * 2, 0.2), jc.Capsule(z, ex, 0.1)),  # beyond the end, on the axis line
        (jc.Capsule(z, ex, 0.1), jc.Capsule([0, 0.3, 0], [1, 0.3, 0], 0.1)),  # parallel
        (jc.Capsule(z, ex, 0.1), jc.Capsule(z, ex, 0.2)),  # coincident
        (jc.Capsule(z, ex, 0.1), jc.Capsule([2, 0, 0], [3, 0, 0], 0.1)),  # collinear, apart
        (jc.Capsule(-ex, ex, 0.1), jc.Capsule([0, -1, 0], [0, 1, 0], 0.1)),  # crossing
        (jc.Capsule(z, ex, 0.1), jc.Capsule([0.5, 0.2, 0], [0.5, 1, 0], 0.1)),  # touching (T)
    ]
    grad = _GRAD_SD
    for a, b in cases:
        for g in (*grad(a, b), *grad(b, a)):
            assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(g)), (a, b)


def _moved(t, d, h):
    return jax.tree.map(lambda x, y: x + h * y, t, d)


def test_closed_form_gradients_match_finite_differences(x64):
    rng = np.random.default_rng(6)
    f = jax.jit(lambda a, b: jc.signed_distance(a, b))
    g = jax.jit(jax.grad(lambda a, b: jnp.sum(jc.signed_distance(a, b)), argnums=(0, 1)))
    for ka, kb in [("sphere", "sphere"), ("sphere", "capsule"), ("capsule", "capsule")]:
        A, B = _batch(ka, rng, 16, 0.0), _batch(kb, rng, 16, 0.6)
        ga, gb = g(A, B)
        dA = jax.tree.map(lambda x: rng.normal(size=np.shape(x)), A)
        dB = jax.tree.map(lambda x: rng.normal(size=np.shape(x)), B)
        h = 1e-6
        plus = f(_moved(A, dA, h), _moved(B, dB, h))
        minus = f(_moved(A, dA, -h), _moved(B, dB, -h))
        fd = (np.asarray(plus) - np.asarray(minus)) / (2 * h)
        ad = sum(
            np.sum(np.asarray(gg) * d, axis=tuple(range(1, np.ndim(d))))
            for gg, d in zip(
                jax.tree.leaves(ga) + jax.tree.leaves(gb),
                jax.tree.leaves(dA) + jax.tree.leaves(dB),
                strict=True,
            )
        )
        np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-7)


def test_bad_input():
    s = jc.Sphere([0.0, 0.0, 0.0], 0.1)
    with pytest.raises(TypeError, match="a: expected"):
        jc.signed_distance(np.zeros(3), s)
    with pytest.raises(TypeError, match="b: expected"):
        jc.closest_points(s, "box")
    with pytest.raises(ValueError, match="center"):
        jc.signed_distance(jc.Sphere([0.0, 0.0], 0.1), s)
    with pytest.raises(ValueError, match="half_extents"):
        jc.intersects(s, jc.Box([0.0, 0.0, 0.0], None, [0.1, 0.1]))
    with pytest.raises(ValueError):  # incompatible batch shapes
        jc.signed_distance(jc.Sphere(np.zeros((2, 3)), 0.1), jc.Sphere(np.zeros((3, 3)), 0.1))


def test_concrete_calls_run_one_compiled_forward_program(pair_results):
    """On concrete arrays the three functions run a cached program compiled with the forward
    options (one per batch shape and dtype), with the traced call's results: the same distance
    within float32 rounding, NaN in NaN out, and the same witnesses."""
    from jaxcollide.geometry import distance as D
    from jaxcollide.xla import forward_jit

    A, B, _, _ = pair_results[("cylinder", "cylinder")]  # the traced closest_points is compiled
    compiled = forward_jit(D._signed_distance)
    before = compiled._cache_size()
    got = np.asarray(jc.signed_distance(A, B))
    assert compiled._cache_size() == before + 1
    np.asarray(jc.signed_distance(A, B))  # the same shapes: no new program
    assert compiled._cache_size() == before + 1
    want = np.asarray(jax.jit(jc.signed_distance)(A, B))  # traced: the process-wide settings
    np.testing.assert_allclose(got, want, atol=2e-5)
    cp, cp_jit = jc.closest_points(A, B), _cp(A, B)
    for x, y in zip(cp, cp_jit, strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=2e-4)
    hit = np.asarray(jc.intersects(A, B, margin=0.05))
    np.testing.assert_array_equal(hit, ~(got > 0.05))
    p0 = np.array(A.p0)
    p0[3, 1] = np.nan
    bad = jc.Cylinder(p0, A.p1, A.radius)
    out = np.asarray(jc.signed_distance(bad, B))
    assert np.isnan(out[3]) and np.isfinite(np.delete(out, 3)).all()
    assert bool(jc.intersects(bad, B)[3])  # an unknown clearance counts as a collision
