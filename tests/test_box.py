"""Box pair kernels (sphere–box, capsule–box, box–box, cylinder–box) through the public API.

Three independent checks: hand-constructed contacts whose signed distance is known by construction
(face–face, edge–edge, vertex–face, end face–face, side–edge, rim–face, concentric deep penetration,
exact touching; many random instances each), the support-function oracle of tests/reference (float64,
random separated and penetrating pairs), and float32 against float64.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollide as jc
from tests.reference.support import reference_signed_distance

TOL64_SEP, TOL64_PEN, TOL32 = 1e-7, 1e-6, 1e-4
N = 24  # random instances per constructed case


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


def _unit(v):
    return v / np.linalg.norm(v)


def _perp(n, rng):
    """A random unit vector perpendicular to n."""
    return _unit(np.cross(n, rng.normal(size=3)))


def _frame_with(n, u):
    """Rotation whose columns are u, and two unit vectors splitting the edge normal cone about n:
    the edge of a box with these axes that is parallel to u and has local signs (-, -) on the other
    two axes has -n strictly inside its normal cone."""
    g = 0.25 * np.pi
    c1 = np.cos(g) * n + np.sin(g) * np.cross(n, u)
    return np.stack([u, c1, np.cross(u, c1)], axis=1)  # right-handed; -n.c1 < 0, -n.c2 < 0


def _sd(a, b):
    return np.asarray(_jit_sd(a, b), dtype=np.float64)


_jit_sd = jax.jit(jc.signed_distance)


def _stack(shapes):
    return jax.tree.map(lambda *x: jnp.stack(x), *shapes)


def _gaps(rng, n=N):
    g = rng.uniform(-0.004, 0.3, n)
    g[:4] = 0.0  # exact touching
    return g


# --------------------------------------------------------------------------------------------------
# hand-constructed contacts, float64


def _face_face(rng, g):
    ea = rng.uniform(0.05, 0.5, 3)
    eb = rng.uniform(0.02, 0.5, 3)
    Rb = np.eye(3)
    th = rng.uniform(0, 2 * np.pi)
    Rb[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    xy = rng.uniform(-0.9, 0.9, 2) * ea[:2]
    cb = np.array([*xy, ea[2] + g + eb[2]])
    return (np.zeros(3), np.eye(3), ea), (cb, Rb, eb)


def _vertex_face(rng, g):
    ea = rng.uniform(0.05, 0.5, 3)
    eb = rng.uniform(0.02, 0.5, 3)
    Rb = _rot(rng)
    signs = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T
    verts = (signs * eb) @ Rb.T
    low = verts[np.argmin(verts[:, 2])]
    target = np.array([*(rng.uniform(-0.9, 0.9, 2) * ea[:2]), ea[2] + g])
    return (np.zeros(3), np.eye(3), ea), (target - low, Rb, eb)


def _edge_edge(rng, g):
    ea = rng.uniform(0.05, 0.5, 3)
    eb = rng.uniform(0.02, 0.5, 3)
    beta = rng.uniform(0.2, np.pi / 2 - 0.2)
    n = np.array([0.0, np.cos(beta), np.sin(beta)])  # inside the normal cone of A's (+y,+z) edge
    P = np.array([rng.uniform(-0.9, 0.9) * ea[0], ea[1], ea[2]])
    u = _perp(n, rng)
    Rb = _frame_with(n, u)
    # B's edge along u with local signs (-, -) on its other two axes is its support set along -n.
    cb = P + g * n + eb[1] * Rb[:, 1] + eb[2] * Rb[:, 2]
    return (np.zeros(3), np.eye(3), ea), (cb, Rb, eb)


def _global(rng, box_a, box_b):
    """The same random rigid motion applied to both boxes (so no case is axis-aligned)."""
    R, t = _rot(rng), rng.normal(size=3)
    return [(R @ c + t, R @ Rr, e) for c, Rr, e in (box_a, box_b)]


@pytest.mark.parametrize("case", [_face_face, _vertex_face, _edge_edge])
def test_box_box_constructed(case, x64):
    rng = np.random.default_rng(hash(case.__name__) % 2**32)
    g = _gaps(rng)
    if case is _vertex_face or case is _edge_edge:
        g = np.abs(g)  # constructed distance holds for separated/touching pairs only
    pairs = [_global(rng, *case(rng, gi)) for gi in g]
    A = jc.Box(*[np.stack([p[0][i] for p in pairs]) for i in range(3)])
    B = jc.Box(*[np.stack([p[1][i] for p in pairs]) for i in range(3)])
    np.testing.assert_allclose(_sd(A, B), g, atol=TOL64_SEP, rtol=0)
    np.testing.assert_allclose(_sd(B, A), g, atol=TOL64_SEP, rtol=0)


def _cylinder_pose(rng):
    a = _unit(rng.normal(size=3))
    L = rng.uniform(0.05, 3.0)
    r = rng.uniform(0.02, 0.5)
    c = rng.normal(size=3)
    return c, a, L, r


def _end_face(rng, g):
    c, a, L, r = _cylinder_pose(rng)
    e = rng.uniform(0.02, 0.5, 3)
    Rb = _frame_with(-a, _perp(a, rng))
    Rb = np.stack([Rb[:, 0], np.cross(a, Rb[:, 0]), a], axis=1)  # local z along the axis
    off = rng.uniform(-0.9, 0.9) * e[0] * Rb[:, 0] + rng.uniform(-0.9, 0.9) * e[1] * Rb[:, 1]
    cb = c + 0.5 * L * a + g * a + e[2] * a + off
    return (c - 0.5 * L * a, c + 0.5 * L * a, r), (cb, Rb, e)


def _side_edge(rng, g):
    c, a, L, r = _cylinder_pose(rng)
    e = rng.uniform(0.02, 0.5, 3)
    n = _perp(a, rng)
    u = _unit(np.cross(n, rng.normal(size=3)))
    Rb = _frame_with(n, u)
    M = c + rng.uniform(-0.9, 0.9) * 0.5 * L * a + (r + g) * n
    cb = M + e[1] * Rb[:, 1] + e[2] * Rb[:, 2]
    return (c - 0.5 * L * a, c + 0.5 * L * a, r), (cb, Rb, e)


def _rim_face(rng, g):
    c, a, L, r = _cylinder_pose(rng)
    e = rng.uniform(0.02, 0.5, 3)
    n = _unit(_perp(a, rng) + rng.uniform(0.2, 3.0) * rng.choice([-1, 1]) * a)
    an = a @ n
    X = c + 0.5 * L * np.sign(an) * a + r * _unit(n - an * a)  # the unique support point along n
    u = _perp(n, rng)
    Rb = np.stack([u, np.cross(n, u), n], axis=1)
    off = rng.uniform(-0.9, 0.9) * e[0] * u + rng.uniform(-0.9, 0.9) * e[1] * Rb[:, 1]
    cb = X + (g + e[2]) * n + off
    return (c - 0.5 * L * a, c + 0.5 * L * a, r), (cb, Rb, e)


@pytest.mark.parametrize("case", [_end_face, _side_edge, _rim_face])
def test_cylinder_box_constructed(case, x64):
    rng = np.random.default_rng(hash(case.__name__) % 2**32)
    g = _gaps(rng)
    if case is _side_edge:
        g = np.abs(g)
    pairs = [case(rng, gi) for gi in g]
    C = jc.Cylinder(*[np.stack([p[0][i] for p in pairs]) for i in range(3)])
    B = jc.Box(*[np.stack([p[1][i] for p in pairs]) for i in range(3)])
    np.testing.assert_allclose(_sd(C, B), g, atol=TOL64_SEP, rtol=0)
    np.testing.assert_allclose(_sd(B, C), g, atol=TOL64_SEP, rtol=0)


def test_concentric_deep_penetration(x64):
    """A shape centred in a box along its local z axis: the depth is the cheapest of the three axis
    escapes (shown on paper: h_K(n) >= min over the axes for every unit n)."""
    rng = np.random.default_rng(7)
    R = np.stack([_rot(rng) for _ in range(N)])
    c = rng.normal(size=(N, 3))
    e = rng.uniform(0.02, 0.5, (N, 3))
    hl = rng.uniform(0.025, 1.5, N)
    r = rng.uniform(0.02, 0.5, N)
    z = R[:, :, 2]
    box = jc.Box(c, R, e)
    p0, p1 = c - hl[:, None] * z, c + hl[:, None] * z
    escape_xy = np.minimum(e[:, 0], e[:, 1]) + r
    want_cyl = -np.minimum(escape_xy, e[:, 2] + hl)
    want_cap = -np.minimum(escape_xy, e[:, 2] + hl + r)
    e2 = rng.uniform(0.02, 0.5, (N, 3))
    want_box = -np.min(e + e2, axis=1)
    for a, b, want in [
        (jc.Cylinder(p0, p1, r), box, want_cyl),
        (jc.Capsule(p0, p1, r), box, want_cap),
        (jc.Sphere(c, r), box, -(np.min(e, axis=1) + r)),
        (jc.Box(c, R, e2), box, want_box),
    ]:
        np.testing.assert_allclose(_sd(a, b), want, atol=TOL64_PEN, rtol=0)
        np.testing.assert_allclose(_sd(b, a), want, atol=TOL64_PEN, rtol=0)


# --------------------------------------------------------------------------------------------------
# against the support-function oracle (float64), random separated and penetrating pairs


def _random_shape(kind, rng, centre):
    if kind == "sphere":
        return jc.Sphere(centre, rng.uniform(0.02, 0.5))
    if kind == "box":
        return jc.Box(centre, _rot(rng), rng.uniform(0.02, 0.5, 3))
    a = _unit(rng.normal(size=3))
    L = rng.uniform(0.05, 3.0)
    cls = jc.Capsule if kind == "capsule" else jc.Cylinder
    return cls(centre - 0.5 * L * a, centre + 0.5 * L * a, rng.uniform(0.02, 0.5))


ORACLE_COUNTS = {"sphere": 4, "capsule": 6, "box": 6, "cylinder": 8}


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box", "cylinder"])
def test_box_pairs_vs_oracle(kind, x64):
    rng = np.random.default_rng({"sphere": 1, "capsule": 2, "box": 3, "cylinder": 4}[kind])
    m = ORACLE_COUNTS[kind]
    # Half near contact or penetrating (centres close), half well separated.
    scale = np.where(np.arange(m) < m // 2, 0.3, 1.2)
    A = [_random_shape(kind, rng, np.zeros(3)) for _ in range(N)]
    B = [_random_shape("box", rng, rng.normal(size=3) * s) for s in np.resize(scale, N)]
    # The whole batch of N is evaluated (one compiled shape for every test), the first m checked.
    got = _sd(_stack(A), _stack(B))[:m]
    got_swapped = _sd(_stack(B), _stack(A))[:m]
    want = np.array(
        [reference_signed_distance(a, b, samples=2000) for a, b in zip(A[:m], B[:m], strict=True)]
    )
    assert (want < 0).sum() >= 2 and (want > 0).sum() >= 2, "both regimes must be exercised"
    tol = np.where(want > 0, TOL64_SEP, TOL64_PEN)
    assert np.all(np.abs(got - want) <= tol), np.abs(got - want).max()
    np.testing.assert_allclose(got, got_swapped, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# float32, gradients, witnesses


def _random_batch(kind, rng, n, spread):
    shapes = [_random_shape(kind, rng, rng.normal(size=3) * spread) for _ in range(n)]
    return jax.tree.map(lambda *x: np.stack(x), *shapes)


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box", "cylinder"])
def test_float32_matches_float64(kind, x64):
    """float32 inputs compute in float32 (also with x64 on) and stay within 1e-4 m of float64."""
    rng = np.random.default_rng(11)
    A = _random_batch(kind, rng, N, 0.4)
    B = _random_batch("box", rng, N, 0.4)
    f64 = _sd(A, B)
    to32 = lambda t: jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), t)  # noqa: E731
    out32 = _jit_sd(to32(A), to32(B))
    assert out32.dtype == jnp.float32
    assert np.abs(np.asarray(out32, np.float64) - f64).max() <= TOL32
    assert (f64 < 0).any() and (f64 > 0).any()


def _grad_sd(a, b):
    return jax.grad(jc.signed_distance, argnums=(0, 1))(a, b)


_jit_grad = jax.jit(jax.vmap(_grad_sd))


def _finite_tree(t):
    return all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(t))


def test_gradients_finite_at_degenerate_contacts(x64):
    """Coincident boxes, axes parallel to box axes, exact touching, a sphere centre exactly on a
    face or at the centre, a capsule along a box edge or through the centre."""
    I = np.eye(3)
    e = np.array([0.2, 0.3, 0.4])
    box = jc.Box(np.zeros(3), I, e)
    cases = [
        (jc.Box(np.zeros(3), I, e), box),  # coincident
        (jc.Box([0.0, 0.0, 0.8], I, e), box),  # face-face touching, all axes parallel
        (jc.Box([0.4, 0.6, 0.8], I, e), box),  # vertex-vertex touching
        (jc.Sphere([0.0, 0.0, 0.4], 0.1), box),  # centre on a face
        (jc.Sphere([0.0, 0.0, 0.0], 0.1), box),  # centre at the centre
        (jc.Sphere([0.2, 0.3, 0.5], 0.1), box),  # touching a vertex region
        (jc.Capsule([0.2, 0.3, -0.4], [0.2, 0.3, 0.4], 0.1), box),  # along an edge
        (jc.Capsule([0.0, 0.0, -1.0], [0.0, 0.0, 1.0], 0.1), box),  # through the centre
        (jc.Capsule([-1.0, 0.0, 0.5], [1.0, 0.0, 0.5], 0.1), box),  # touching a face, parallel
        (jc.Cylinder([0.0, 0.0, -0.1], [0.0, 0.0, 0.1], 0.1), box),  # concentric, coaxial
        (jc.Cylinder([0.0, 0.0, 0.4], [0.0, 0.0, 1.0], 0.1), box),  # end face on a face
        (jc.Cylinder([-1.0, 0.0, 0.5], [1.0, 0.0, 0.5], 0.1), box),  # side touching a face
        (jc.Cylinder([0.3, 0.4, -1.0], [0.3, 0.4, 1.0], 0.1), box),  # side along an edge
    ]
    # Group the cases by kind so that each group is one jitted, vmapped gradient call.
    groups = {}
    for a, b in cases:
        groups.setdefault(a.kind, []).append((a, b))
    for kind, group in groups.items():
        group = group + [group[0]] * (N - len(group))  # pad to N: reuse the compiled gradient
        A = _stack([jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), a) for a, _ in group])
        B = _stack([jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), b) for _, b in group])
        ga, gb = _jit_grad(A, B)
        assert _finite_tree(ga) and _finite_tree(gb), kind
        assert np.isfinite(_sd(A, B)).all(), kind


def _tangent(x, rng):
    """A random perturbation direction for a leaf: along SO(3) for (n, 3, 3) rotations."""
    if np.ndim(x) == 3:
        w = rng.normal(size=(x.shape[0], 3))
        K = np.zeros((x.shape[0], 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
        return np.einsum("nij,njk->nik", x, K - np.swapaxes(K, 1, 2))
    return rng.normal(size=np.shape(x))


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box", "cylinder"])
def test_gradients_match_finite_differences(kind, x64):
    rng = np.random.default_rng(21)
    A = _random_batch(kind, rng, N, 0.5)
    B = _random_batch("box", rng, N, 0.5)
    ga, gb = _jit_grad(A, B)
    la, lb = jax.tree.leaves(A), jax.tree.leaves(B)
    # Rotations move along the rotation manifold (dR = R [w]x): off it a box is not a box, and the
    # support function's |R_j . R_i| kinks (zero only for orthonormal R) make the derivative ill-posed.
    da = [_tangent(x, rng) for x in la]
    db = [_tangent(x, rng) for x in lb]
    dA = jax.tree.unflatten(jax.tree.structure(A), da)
    dB = jax.tree.unflatten(jax.tree.structure(B), db)
    h = 1e-6

    def moved(t, d, s):
        return jax.tree.map(lambda x, y: x + s * y, t, d)

    fd = (_sd(moved(A, dA, h), moved(B, dB, h)) - _sd(moved(A, dA, -h), moved(B, dB, -h))) / (2 * h)
    ad = sum(
        np.sum(np.asarray(g) * d, axis=tuple(range(1, np.ndim(d))))
        for g, d in zip(jax.tree.leaves(ga) + jax.tree.leaves(gb), da + db, strict=True)
    )
    np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-6)


def _cylinder_box_args(rng, n):
    """``(p0, p1, radius, c, R, e)`` float64 of ``n`` random cylinder-box pairs (spread 0.5)."""
    A = _random_batch("cylinder", rng, n, 0.5)
    B = _random_batch("box", rng, n, 0.5)
    fields = (A.p0, A.p1, A.radius, B.center, B.rotation, B.half_extents)
    return tuple(jnp.asarray(x, jnp.float64) for x in fields)


def test_winner_directions_and_their_derivatives(x64):
    """The cylinder-box derivative rebuilds the winning direction alone (box._directed_at): on
    random pairs, for every candidate index (-1: the symmetric winner), it equals that entry of
    the whole directed family (box._directed), and the derivative of the pairs won by each
    directed family (side-vertex, rim-edge arcs, the two rims' vertices) matches central
    differences along the pairs' coordinates and the box's rotation manifold."""
    from jaxcollide.geometry import box
    from jaxcollide.geometry import vec3 as v3

    rng = np.random.default_rng(31)
    n = 1500
    args = _cylinder_box_args(rng, n)
    _, _, _, (tau, i_sym, i_dir) = jax.jit(box._cylinder_box_search)(*args)

    @jax.jit
    def both(i):
        g = box._geometry(*args)
        U, du = box._symmetric(g)
        n_sym = v3.scale(box._sign(box._one_hot(i_sym, (du,))[0]), box._one_hot(i_sym, U))
        fams = box._directed(g, tau, n_sym)
        whole = tuple(jnp.concatenate([f[c] for f in fams]) for c in range(3))
        pick = tuple(jnp.take_along_axis(x, jnp.maximum(i, 0)[None], 0)[0] for x in whole)
        want = v3.where(i >= 0, pick, n_sym)
        t = jnp.take_along_axis(tau, jnp.clip(i - 8, 0, 11)[None], 0)[0]
        return jnp.stack(want), jnp.stack(box._directed_at(g, t, n_sym, i))

    for k in range(-1, 36):
        want, got = both(jnp.full_like(i_dir, k))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"candidate {k}")
    family = np.searchsorted([8, 20, 28, 36], np.asarray(i_dir), side="right")  # 4: symmetric
    family[np.asarray(i_dir) < 0] = 4
    assert set(range(5)) <= set(family.tolist()), np.bincount(family)

    tangents = [_tangent(np.asarray(x), rng) for x in args]
    tangents[2] = np.zeros(n)  # radii and half extents held: the positions and rotation move
    tangents[5] = np.zeros((n, 3))
    f = jax.jit(lambda *a: box.cylinder_box(*a)[0])
    _, ad = jax.jit(lambda *t: jax.jvp(f, args, t))(*(jnp.asarray(t) for t in tangents))
    h = 1e-6
    fd = (
        f(*(x + h * t for x, t in zip(args, tangents, strict=True)))
        - f(*(x - h * t for x, t in zip(args, tangents, strict=True)))
    ) / (2 * h)
    for fam in range(4):
        sel = family == fam
        np.testing.assert_allclose(
            np.asarray(ad)[sel], np.asarray(fd)[sel], rtol=1e-4, atol=1e-6, err_msg=f"{fam}"
        )


def test_float32_arc_winners_are_differentiated_along_the_polished_direction(monkeypatch):
    """Where a rim-edge arc wins (separated pairs), the float32 derivative of cylinder_box with
    respect to the box centre (the unit normal) matches float64's on the same float32 pairs:
    the derivative is taken at the arc parameter polished by a Newton step (box._arc_polish).
    The golden-section parameter alone, whose values are flat at the minimum in float32, leaves
    the normals ten times further off (checked here with the polish turned off)."""
    from jaxcollide.geometry import box

    with jax.enable_x64(True):
        args = _cylinder_box_args(np.random.default_rng(43), 3000)
    args32 = tuple(np.asarray(x, np.float32) for x in args)
    _, _, _, (_, _, i_dir) = jax.jit(box._cylinder_box_search)(*args32)
    sd32 = np.asarray(jax.jit(lambda *a: box.cylinder_box(*a)[0])(*args32))
    arc = (np.asarray(i_dir) >= 8) & (np.asarray(i_dir) < 20) & (sd32 > 0.01)
    assert arc.sum() >= 50

    def normal(*a):
        return jax.vmap(jax.grad(lambda *x: box.cylinder_box(*x)[0], argnums=3))(*a)

    with jax.enable_x64(True):
        want = np.asarray(jax.jit(normal)(*(jnp.asarray(x, jnp.float64) for x in args32)))

    def error():  # a fresh function each time: traced again, with the module's _arc_polish
        got = np.asarray(jax.jit(lambda *a: normal(*a))(*args32), np.float64)
        return np.linalg.norm(got - want, axis=-1)[arc]

    polished = error()
    assert np.percentile(polished, 99) < 2e-5 and polished.max() < 2e-4
    monkeypatch.setattr(box, "_arc_polish", lambda g, t, i_dir, steps=1: t)
    plain = error()
    assert np.percentile(plain, 99) > 1e-4 and plain.max() > 5e-4


def _beyond_the_end_face(rng, n):
    """``(p0, p1, radius, c, R, e)`` float32 of ``n`` cylinder-box pairs where a box of a few
    millimetres sits 4-20 cm beyond an end face, near the rim's radius (half to 1.3 times it),
    at robot-arm coordinates: the winning normal is within a few degrees of the axis (an end
    face, a rim against a vertex or an edge), as for a fingertip against a link."""
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    u = np.cross(a, rng.normal(size=(n, 3)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    L, r = rng.uniform(0.1, 0.5, (n, 1)), rng.uniform(0.02, 0.1, n)
    c = rng.normal(size=(n, 3)) * 0.5
    p0, p1 = c - 0.5 * L * a, c + 0.5 * L * a
    gap, rho = rng.uniform(0.04, 0.2, (n, 1)), rng.uniform(0.5, 1.3, (n, 1)) * r[:, None]
    R = np.stack([_rot(rng) for _ in range(n)])
    e = rng.uniform(0.002, 0.02, (n, 3))
    cb = p1 + gap * a + rho * u
    return tuple(np.asarray(x, np.float32) for x in (p0, p1, r, cb, R, e))


def test_float32_near_the_axis_stays_below_float64():
    """float32 distances where the winning normal is close to the cylinder's axis, against
    float64 on the same float32 pairs: never above by more than 2e-7 m, and within 5e-7 m. The
    cylinder's support there is ``r |a x n|``; written as ``r sqrt(1 - (a·n)^2)`` it cancels:
    on these pairs float32 is then up to 3e-5 m above and 7e-5 m off, and the search picks
    candidates that do not touch (whose derivative is wrong)."""
    from jaxcollide.geometry import box

    args32 = _beyond_the_end_face(np.random.default_rng(47), 4096)
    sd = jax.jit(lambda *a: box.cylinder_box(*a)[0])
    got = np.asarray(sd(*args32), np.float64)
    with jax.enable_x64(True):
        want = np.asarray(sd(*(jnp.asarray(x, jnp.float64) for x in args32)))
    assert want.min() > 0.005
    err = got - want
    assert err.max() <= 2e-7 and np.abs(err).max() <= 5e-7, (err.max(), np.abs(err).max())


def test_search_then_closed_form(x64):
    """cylinder_box_search's candidate, turned back into a distance by cylinder_box_at: the
    kernel's value, and its derivative (the one the robot checks' gradient takes), on random
    pairs, separated and penetrating."""
    from jaxcollide.geometry import box

    rng = np.random.default_rng(37)
    n = 400
    args = _cylinder_box_args(rng, n)
    sd, wit = jax.jit(box.cylinder_box_search)(*args)
    want = jax.jit(lambda *a: box.cylinder_box(*a)[0])(*args)
    assert np.any(np.asarray(want) < 0) and np.any(np.asarray(want) > 0)
    tol = 1e-12
    np.testing.assert_allclose(sd, want, rtol=0, atol=tol)
    np.testing.assert_allclose(jax.jit(box.cylinder_box_at)(*args, wit), want, rtol=0, atol=tol)
    # Derivatives along positions and rotations (SO(3) tangents: against a rotation's raw entries
    # an arc winner sits on a kink of the box support, R_k.n = 0, whose side is round-off).
    tangents = [jnp.asarray(_tangent(np.asarray(x), rng)) for x in args]
    tangents[2] = jnp.zeros(n)  # radii and half extents held
    tangents[5] = jnp.zeros((n, 3))
    jvps = [
        jax.jit(lambda t, f=f: jax.jvp(f, args, tuple(t))[1])(tangents)
        for f in (lambda *a: box.cylinder_box(*a)[0], lambda *a: box.cylinder_box_at(*a, wit))
    ]
    np.testing.assert_allclose(jvps[1], jvps[0], rtol=0, atol=1e-10)


def _arm_scale_draw(n, seed):
    """benchmarks/geometry.py's random capsules (at the origin) and boxes (spread 0.6), float32."""
    rng = np.random.default_rng(seed)
    c = (rng.normal(size=(n, 3)) * 0.0).astype(np.float32)
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    hl = rng.uniform(0.025, 1.5, (n, 1))
    caps = jc.Capsule(
        (c - hl * a).astype(np.float32),
        (c + hl * a).astype(np.float32),
        rng.uniform(0.02, 0.5, n).astype(np.float32),
    )
    cb = (rng.normal(size=(n, 3)) * 0.6).astype(np.float32)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    rot = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    ).astype(np.float32)
    boxes = jc.Box(cb, rot, rng.uniform(0.02, 0.5, (n, 3)).astype(np.float32))
    return caps, boxes


def test_closest_points_capsule_box_depth():
    """``closest_points`` of penetrating capsule-box pairs reports the depth, as
    ``signed_distance`` does. On the first 4,096 pairs of this draw (benchmarks/geometry.py's, seed
    1, 262,144 pairs) segment_box once decided separation by ``dist > 0``; where XLA computed that
    test in another fusion than the value, rounding put some crossing segments a hair above zero
    and the pair came out at minus the radius: 0.33 m too high on pair 3,854 (depth 0.72 m)."""
    caps, boxes = _arm_scale_draw(262_144, 1)
    a, b = (jax.tree.map(lambda x: x[:4096], s) for s in (caps, boxes))
    sd = np.asarray(jax.jit(jc.signed_distance)(a, b))
    cp = jax.jit(jc.closest_points)(a, b)
    assert np.max(np.abs(np.asarray(cp.distance) - sd)) < 1e-5
    worst = [3854, 3374, 430, 2501]
    for i in worst:
        ai, bi = (jax.tree.map(lambda x, i=i: np.asarray(x[i], np.float64), s) for s in (a, b))
        want = reference_signed_distance(ai, bi)
        assert abs(float(cp.distance[i]) - want) < 1e-4, (i, float(cp.distance[i]), want)


def test_cylinder_box_certificate_brackets_the_oracle():
    """The cylinder-box certificate on float32 coordinates of random arm-scale pairs (separated
    and penetrating, some far from the origin) against the support-function oracle on the same
    coordinates in float64: lower <= sd <= upper always, and the bounds of most separated pairs
    agree within 1e-5 m (what lets the report settle them without the kernel)."""
    from jaxcollide.geometry.box import cylinder_box_certificate

    rng = np.random.default_rng(23)
    n = 300
    shift = np.where(rng.uniform(size=(n, 1)) < 0.3, rng.uniform(-3, 3, (n, 3)), 0.0)
    c = rng.uniform(-0.3, 0.3, (n, 3)) + shift
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    h = rng.uniform(0.02, 0.4, (n, 1))
    p0, p1 = (c - h * u).astype(np.float32), (c + h * u).astype(np.float32)
    r = rng.uniform(0.02, 0.1, n).astype(np.float32)
    Rs = np.linalg.qr(rng.standard_normal((n, 3, 3)))[0]
    Rs[:, :, 2] *= np.sign(np.linalg.det(Rs))[:, None]
    Rs = Rs.astype(np.float32)
    cb = (rng.uniform(-0.4, 0.4, (n, 3)) + shift).astype(np.float32)
    e = rng.uniform(0.005, 0.1, (n, 3)).astype(np.float32)
    # Hand-made: a cylinder standing on a box face (an end face against a face, 0.05 m apart).
    p0[0], p1[0], r[0], Rs[0], cb[0], e[0] = [0, 0, 0.15], [0, 0, 0.5], 0.05, np.eye(3), 0, 0.1

    def t(x):
        return tuple(jnp.asarray(x[:, k]) for k in range(3))

    cols = [tuple(jnp.asarray(Rs[:, i, k]) for i in range(3)) for k in range(3)]
    lo, up = jax.jit(cylinder_box_certificate, static_argnums=6)(
        t(p0), t(p1), jnp.asarray(r), t(cb), cols, t(e), 8
    )
    assert lo.dtype == jnp.float32
    lo, up = np.asarray(lo, np.float64), np.asarray(up, np.float64)
    f = np.float64
    truth = np.array(
        [
            reference_signed_distance(
                jc.Cylinder(p0[i].astype(f), p1[i].astype(f), float(r[i])),
                jc.Box(cb[i].astype(f), Rs[i].astype(f), e[i].astype(f)),
            )
            for i in range(n)
        ]
    )
    sep = truth > 1e-4
    assert sep.sum() > n // 2 and (truth < 0).sum() > 10
    assert np.all(lo <= truth + 1e-7), (lo - truth).max()
    assert np.all(up >= truth - 1e-7), (truth - up).max()
    assert np.mean((up - lo)[sep] <= 1e-5) > 0.9
    assert abs(lo[0] - 0.05) <= 1e-5 and abs(up[0] - 0.05) <= 1e-5
