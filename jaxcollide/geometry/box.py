"""Pair kernels involving a Box: sphere–box, capsule–box, box–box, cylinder–box.

Each kernel is written for ONE pair and returns ``(sd, n, p_a)`` (see
:mod:`jaxcollide.geometry.primitives`): signed distance in metres (+ clearance, − penetration depth),
unit normal from A to B, and a witness point on A (``p_b = p_a + sd * n`` is on B).

Two facts carry every kernel here. With ``h_S`` the support function of a shape,
``sd(A, B) = -min_{|n|=1} h_A(n) + h_B(-n)``, and for ANY unit ``n`` the value ``-(h_A(n) + h_B(-n))``
is a lower bound of ``sd`` (separating-axis theorem). So:

* penetration: ``sd = max`` over candidate directions of that lower bound, exact once the
  candidates contain the minimiser (for polytopes and zonotopes, the face normals of the Minkowski
  difference; for the cylinder, also the normals of its curved pieces);
* separation: the distance of the closest pair of features, found by exact closed forms
  (point–box, segment–box), which is an upper bound that is exact once the enumeration contains the
  closest pair.

The box support function is ``c·n + sum_i e_i |R[:, i]·n|`` (``R`` maps local to world).
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide.geometry.primitives import safe_div, safe_norm, safe_normalize

Array = jax.Array

# The 4 edges of a box parallel to local axis k: signs of the two other axes (k+1, k+2 mod 3).
_EDGE_SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=2)))  # (4, 2)
_VERTEX_SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))  # (8, 3)


def _box_sym(R: Array, e: Array, u: Array) -> Array:
    """Symmetric part of the box support function: ``sum_i e_i |R[:, i]·u|``."""
    return jnp.dot(jnp.abs(u @ R), e)


def _sign(x: Array) -> Array:
    """Sign with ``sign(0) = +1``, so that a normal picked from ``±u`` is always a unit vector."""
    return jnp.where(x < 0, -1.0, 1.0).astype(x.dtype)


def _sat_best(D: Array, U: Array, sym: Array) -> tuple[Array, Array]:
    """Best separating-axis lower bound over the rows of ``U`` (unit directions).

    ``D = c_B - c_A`` (centre offset), ``sym[k]`` the sum of both shapes' symmetric support parts
    along ``U[k]``. For each axis the better sign is taken: the value is ``|D·u| - sym``, attained by
    ``n = sign(D·u) u``, which points from A to B. Returns ``(value, n)``.
    """
    du = U @ D
    vals = jnp.abs(du) - sym
    k = jnp.argmax(vals)
    return vals[k], _sign(du[k]) * U[k]


def _unit_rows(V: Array, fallback: Array) -> Array:
    """Normalise the rows of ``V``; rows that vanish (parallel cross products) become ``fallback``
    rows, which are unit vectors too, so every row still gives a valid separating-axis bound."""
    return jax.vmap(safe_normalize)(V, fallback)


# --------------------------------------------------------------------------------------------------
# point–box and segment–box: exact closed forms


def point_box(p: Array, c: Array, R: Array, e: Array) -> tuple[Array, Array, Array]:
    """Signed distance from point ``p`` to the box; unit normal from the box to ``p``; the box point.

    Outside: distance to the clamped point. Inside: minus the distance to the nearest face, normal
    along that face's outward axis (exact: the depth of a point in a box).
    """
    q = (p - c) @ R
    qc = jnp.clip(q, -e, e)
    diff = q - qc
    out2 = jnp.dot(diff, diff)
    outside = out2 > 0
    dist = jnp.sqrt(jnp.where(outside, out2, 1.0))
    gap = e - jnp.abs(q)  # > 0 inside, per axis
    k = jnp.argmin(gap)
    onehot = jax.nn.one_hot(k, 3, dtype=q.dtype)
    n_in = onehot * _sign(q)
    n_local = jnp.where(outside, diff / jnp.where(outside, dist, 1.0), n_in)
    sd = jnp.where(outside, dist, -gap[k])
    y_local = jnp.where(outside, qc, jnp.where(onehot > 0, _sign(q) * e, q))
    return sd, R @ n_local, c + R @ y_local


def _segment_box_separated(
    p0: Array, p1: Array, c: Array, R: Array, e: Array
) -> tuple[Array, Array, Array]:
    """Exact distance from segment ``p0``–``p1`` to the box (0 if they meet), the parameter ``t`` of
    the closest segment point and the closest box point.

    ``f(t) = |q(t) - clamp(q(t))|^2`` is convex and piecewise quadratic in ``t``, with breakpoints where
    a local coordinate crosses a face plane. Minimising the quadratic of each of the 7 pieces between
    the sorted breakpoints (clipped to the piece) and taking the least value is exact.
    """
    q0 = (p0 - c) @ R
    v = (p1 - p0) @ R
    bp = jnp.concatenate([safe_div(e - q0, v), safe_div(-e - q0, v)])
    T = jnp.sort(jnp.concatenate([jnp.zeros(1, v.dtype), jnp.ones(1, v.dtype), jnp.clip(bp, 0, 1)]))
    lo, hi = T[:-1], T[1:]
    mid = 0.5 * (lo + hi)
    E, V, Q0 = e[None, :], v[None, :], q0[None, :]
    qm = Q0 + mid[:, None] * V  # (7, 3)
    b = jnp.where(qm > E, E, jnp.where(qm < -E, -E, 0.0))
    w = (jnp.abs(qm) > E).astype(v.dtype)
    num = -jnp.sum(w * V * (Q0 - b), axis=1)
    den = jnp.sum(w * V * V, axis=1)
    ts = jnp.clip(safe_div(num, den, 0.0) + jnp.where(den > 0, 0.0, mid), lo, hi)
    ts = jax.lax.stop_gradient(ts)  # envelope theorem: the value's gradient needs no dt/dinput
    qs = Q0 + ts[:, None] * V
    f = jnp.sum((qs - jnp.clip(qs, -E, E)) ** 2, axis=1)
    k = jnp.argmin(f)
    t = ts[k]
    q = q0 + t * v
    qc = jnp.clip(q, -e, e)
    return safe_norm(q - qc), t, c + R @ qc


def segment_box(p0: Array, p1: Array, c: Array, R: Array, e: Array) -> tuple[Array, Array, Array]:
    """Signed distance of segment ``p0``–``p1`` (A) against the box (B): ``(sd, n, x)``.

    Separated: exact closest pair (:func:`_segment_box_separated`). Penetrating: the Minkowski
    difference is a zonotope with generators the segment and the three box axes, so the depth is the
    separating-axis minimum over its face normals: the box axes and ``segment x box axis``.
    """
    dist, t, y = _segment_box_separated(p0, p1, c, R, e)
    x_sep = p0 + t * (p1 - p0)
    d = p1 - p0
    dhat = safe_normalize(d, R[:, 0])
    U = jnp.concatenate([R.T, _unit_rows(jnp.cross(jnp.broadcast_to(dhat, (3, 3)), R.T), R.T)])
    sym = 0.5 * jnp.abs(U @ d) + jax.vmap(lambda u: _box_sym(R, e, u))(U)
    m = 0.5 * (p0 + p1)
    sat, n_sat = _sat_best(c - m, U, sym)
    # The axes decide separation, as in box_box (they are the zonotope's face normals, so sat > 0
    # exactly when the two are apart). Not ``dist > 0``: a segment crossing the box can come out
    # of the clamped closest-point computation a rounding error above zero, and where XLA computed
    # that test in another fusion than the value (closest_points, which also asks for n and the
    # witness) 0.5 % of random penetrating capsule-box pairs reported minus the radius instead of
    # the depth, up to 0.47 m too high (tests/test_box.py's test_closest_points_capsule_box_depth).
    # Both branches agree where sat is near zero, so a test that rounds either way there is safe.
    separated = sat > 0
    n_sep = safe_normalize(y - x_sep, n_sat)
    # Penetrating witness: the segment's support point along n (midpoint when parallel to a face).
    x_pen = m + 0.5 * jnp.sign(jnp.dot(n_sat, d)) * d
    return (
        jnp.where(separated, dist, sat),
        jnp.where(separated, n_sep, n_sat),
        jnp.where(separated, x_sep, x_pen),
    )


# --------------------------------------------------------------------------------------------------
# the public pair kernels


def sphere_box(
    center: Array, radius: Array, c: Array, R: Array, e: Array
) -> tuple[Array, Array, Array]:
    """Sphere (A) against box (B): signed point–box distance minus the radius (exact)."""
    sd, n_bp, _ = point_box(center, c, R, e)
    n = -n_bp
    return sd - radius, n, center + radius * n


def capsule_box(
    p0: Array, p1: Array, radius: Array, c: Array, R: Array, e: Array
) -> tuple[Array, Array, Array]:
    """Capsule (A) against box (B): signed segment–box distance minus the radius (exact)."""
    sd, n, x = segment_box(p0, p1, c, R, e)
    return sd - radius, n, x + radius * n


def _box_edges(c: Array, R: Array, e: Array) -> tuple[Array, Array]:
    """The 12 edges of a box as ``(p0s, p1s)``, each ``(12, 3)``."""
    p0s, p1s = [], []
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        sg = jnp.asarray(_EDGE_SIGNS, e.dtype)
        off = c[None, :] + (sg[:, :1] * e[i]) * R[None, :, i]
        off = off + (sg[:, 1:] * e[j]) * R[None, :, j]
        p0s.append(off - e[k] * R[None, :, k])
        p1s.append(off + e[k] * R[None, :, k])
    return jnp.concatenate(p0s), jnp.concatenate(p1s)


def _box_vertices(c: Array, R: Array, e: Array) -> Array:
    """The 8 vertices of a box, ``(8, 3)``."""
    return c[None, :] + (jnp.asarray(_VERTEX_SIGNS, e.dtype) * e[None, :]) @ R.T


def box_box(
    ca: Array, Ra: Array, ea: Array, cb: Array, Rb: Array, eb: Array
) -> tuple[Array, Array, Array]:
    """Box (A) against box (B).

    Separated: the closest pair has a point on an edge of A or a vertex of B (face–face and
    edge–face contacts contain such a pair too), so the distance is the least of 12 exact
    edge(A)–box(B) distances and 8 exact vertex(B)–box(A) distances. Penetrating: the 15 separating
    axes (3 + 3 face normals, 9 edge cross products) are the face normals of the Minkowski
    difference, so their minimum is the exact depth.
    """
    p0s, p1s = _box_edges(ca, Ra, ea)
    d_e, t_e, y_e = jax.vmap(_segment_box_separated, in_axes=(0, 0, None, None, None))(
        p0s, p1s, cb, Rb, eb
    )
    vb = _box_vertices(cb, Rb, eb)
    d_v, _, x_v = jax.vmap(point_box, in_axes=(0, None, None, None))(vb, ca, Ra, ea)
    ke, kv = jnp.argmin(d_e), jnp.argmin(d_v)
    x_e = p0s[ke] + t_e[ke] * (p1s[ke] - p0s[ke])
    use_e = d_e[ke] <= d_v[kv]
    dist = jnp.where(use_e, d_e[ke], d_v[kv])
    x_sep = jnp.where(use_e, x_e, x_v[kv])
    y_sep = jnp.where(use_e, y_e[ke], vb[kv])

    A, B = Ra.T, Rb.T  # rows are the local axes
    cross = jnp.cross(jnp.repeat(A, 3, axis=0), jnp.tile(B, (3, 1)))
    U = jnp.concatenate([A, B, _unit_rows(cross, jnp.repeat(A, 3, axis=0))])
    sym = jnp.abs(U @ Ra) @ ea + jnp.abs(U @ Rb) @ eb
    sat, n_sat = _sat_best(cb - ca, U, sym)

    # The 15 axes decide separation exactly for two boxes; the feature enumeration above is the
    # distance only when they are apart (crossing boxes can have no A edge in B, no B vertex in A).
    separated = sat > 0
    n_sep = safe_normalize(y_sep - x_sep, n_sat)
    x_pen = ca + Ra @ (ea * jnp.sign(n_sat @ Ra))
    return (
        jnp.where(separated, dist, sat),
        jnp.where(separated, n_sep, n_sat),
        jnp.where(separated, x_sep, x_pen),
    )


# --------------------------------------------------------------------------------------------------
# cylinder–box (the paper's cylinder–cuboid, Sec. II-D)

_GOLDEN = 0.6180339887498949
_ARC_SAMPLES = 8  # coarse samples per quarter arc before the golden-section polish
_ARC_ITERS = 30  # golden-section steps: the bracket shrinks by 0.618^30 ~ 5e-7


def _cyl_sym(a: Array, hl: Array, r: Array, n: Array) -> Array:
    """Symmetric part of the cylinder support function for unit ``n``: ``hl|a·n| + r|P_a n|``."""
    an = n @ a
    s2 = 1.0 - an * an
    ok = s2 > 0  # n = ±a exactly (end-face contacts): sqrt has an infinite slope at 0
    return hl * jnp.abs(an) + r * jnp.where(ok, jnp.sqrt(jnp.where(ok, s2, 1.0)), 0.0)


def _rim_edge_arcs(D: Array, a: Array, hl: Array, r: Array, R: Array, e: Array):
    """Critical directions of the rim-against-box-edge pieces (1-D minimisations).

    For the box edges parallel to axis k (signs ``s_i, s_j`` of the two other axes) the normals of the
    rim ⊕ edge surface lie on the quarter arc ``n(φ) = s_i cos φ R_i + s_j sin φ R_j``, φ in [0, π/2],
    where ``h_K(n(φ)) = A cos φ + B sin φ + hl|α·n| + r sqrt(1 - (α·n)^2)``. Each arc is sampled, then
    the best sample's bracket is polished by golden-section search (robust to the |α·n| kink, whose
    own minimum ``a x R_k`` is a separate candidate). Returns the 12 arc directions ``(12, 3)``.
    """
    ks, i_s, j_s, si, sj = [], [], [], [], []
    for k in range(3):
        for s1, s2 in _EDGE_SIGNS:
            ks.append(k)
            i_s.append((k + 1) % 3)
            j_s.append((k + 2) % 3)
            si.append(s1)
            sj.append(s2)
    i_s, j_s = np.array(i_s), np.array(j_s)
    si, sj = jnp.asarray(np.array(si), D.dtype), jnp.asarray(np.array(sj), D.dtype)
    Ri, Rj = R[:, i_s].T, R[:, j_s].T  # (12, 3)
    # D = c_C - c_B here: h_K(n) = D·n + cylinder part + box part.
    A = si * (Ri @ D) + e[i_s]
    B = sj * (Rj @ D) + e[j_s]
    al1 = si * (Ri @ a)
    al2 = sj * (Rj @ a)

    def f(tau):
        # Chord parametrisation n ∝ (1 - τ) e_i + τ e_j, τ in [0, 1]: monotone in φ, and a square
        # root is much cheaper than the cos/sin pair on CPU.
        inv = jax.lax.rsqrt((1.0 - tau) ** 2 + tau * tau)
        c, s = (1.0 - tau) * inv, tau * inv
        an = al1 * c + al2 * s
        return A * c + B * s + hl * jnp.abs(an) + r * jnp.sqrt(jnp.maximum(1.0 - an * an, 0.0))

    step = 1.0 / (_ARC_SAMPLES - 1)
    grid = jnp.arange(_ARC_SAMPLES, dtype=D.dtype) * step  # (S,)
    vals = jax.vmap(f)(grid)  # (S, 12)
    best = jnp.argmin(vals, axis=0)
    lo = jnp.maximum(grid[best] - step, 0.0)
    hi = jnp.minimum(grid[best] + step, 1.0)
    x1 = hi - _GOLDEN * (hi - lo)
    x2 = lo + _GOLDEN * (hi - lo)

    def body(_, st):
        # Golden-section search reusing one of the two interior values per step.
        lo, hi, x1, x2, f1, f2 = st
        left = f1 < f2
        lo, hi = jnp.where(left, lo, x1), jnp.where(left, x2, hi)
        x_new = jnp.where(left, hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo))
        f_new = f(x_new)
        x1, x2 = jnp.where(left, x_new, x2), jnp.where(left, x1, x_new)
        f1, f2 = jnp.where(left, f_new, f2), jnp.where(left, f1, f_new)
        return lo, hi, x1, x2, f1, f2

    lo, hi, *_ = jax.lax.fori_loop(0, _ARC_ITERS, body, (lo, hi, x1, x2, f(x1), f(x2)))
    tau = jax.lax.stop_gradient(0.5 * (lo + hi))  # envelope theorem: no dτ/dinput needed
    inv = jax.lax.rsqrt((1.0 - tau) ** 2 + tau * tau)
    phi_c, phi_s = (1.0 - tau) * inv, tau * inv
    return (si * phi_c)[:, None] * Ri + (sj * phi_s)[:, None] * Rj


def cylinder_box(
    p0: Array, p1: Array, radius: Array, c: Array, R: Array, e: Array
) -> tuple[Array, Array, Array]:
    """Cylinder (A) against box (B): exact signed distance, separated and penetrating.

    ``sd = max`` over candidate directions ``n`` of ``-(h_C(n) + h_B(-n))`` (each a valid lower
    bound). The candidates are the normals at every kind of boundary piece of the Minkowski difference
    ``K = C ⊕ (-B)``, so the nearest boundary point's normal, the minimiser, is always among them:

    * box face against anything (and the cylinder rim against a box face): the box axes ``±R_i``;
    * cylinder end face against a box vertex or edge: ``±a``;
    * cylinder side against a box edge: ``±(a x R_k)/|a x R_k|``;
    * cylinder side against a box vertex: on the circle ``a·n = 0`` the support is ``r + w_s·n``
      for the vertex with signs ``s``, minimised at ``n = -P_a w_s / |P_a w_s|`` (8 vertices);
    * rim against a box edge: 1-D minimisation on 12 quarter arcs (:func:`_rim_edge_arcs`);
    * separated only, rim against a box vertex (an edge of K): the closest rim point ``x`` to the
      vertex ``v`` in closed form, ``n = (v - x)/|v - x|`` (2 rims x 8 vertices).

    The witness returned is the cylinder's support point along ``n`` (the contact point when it is
    unique; ``closest_points`` refines it).
    """
    axis = p1 - p0
    length = safe_norm(axis)
    a = safe_normalize(axis, R[:, 2])
    hl = 0.5 * length
    r = radius
    cc = 0.5 * (p0 + p1)
    D = c - cc  # centre offset, from the cylinder (A) to the box (B)

    # Symmetric candidates (both signs of the axis are tried; the better one is kept).
    U = jnp.concatenate(
        [R.T, a[None, :], _unit_rows(jnp.cross(jnp.broadcast_to(a, (3, 3)), R.T), R.T)]
    )
    sym = jax.vmap(lambda u: _cyl_sym(a, hl, r, u) + _box_sym(R, e, u))(U)
    v_sym, n_sym = _sat_best(D, U, sym)

    # Directed candidates: side–vertex, rim–edge arcs, rim–vertex.
    Pa = jnp.eye(3, dtype=a.dtype) - jnp.outer(a, a)
    w = (
        -D[None, :] + (jnp.asarray(_VERTEX_SIGNS, e.dtype) * e[None, :]) @ R.T
    )  # (8, 3): c_C - c_B + R (s * e)
    n_side = _unit_rows(-(w @ Pa), jnp.broadcast_to(n_sym, (8, 3)))
    n_arc = _rim_edge_arcs(-D, a, hl, r, R, e)
    verts = _box_vertices(c, R, e)  # (8, 3)
    rims = jnp.stack([cc - hl * a, cc + hl * a])  # (2, 3)
    rel = jnp.concatenate([verts - rims[0][None, :], verts - rims[1][None, :]])  # (16, 3)
    radial = _unit_rows(rel @ Pa, jnp.broadcast_to(n_sym, (16, 3)))
    x_rim = jnp.repeat(rims, 8, axis=0) + r * radial
    n_rimv = _unit_rows(verts[jnp.tile(jnp.arange(8), 2)] - x_rim, jnp.broadcast_to(n_sym, (16, 3)))
    N = jnp.concatenate([n_side, n_arc, n_rimv])
    vals = N @ D - jax.vmap(lambda u: _cyl_sym(a, hl, r, u) + _box_sym(R, e, u))(N)
    k = jnp.argmax(vals)
    better = vals[k] > v_sym
    sd = jnp.where(better, vals[k], v_sym)
    n = jnp.where(better, N[k], n_sym)

    # The cylinder's support point along n: end-face centre side, then out to the rim.
    an = jnp.dot(a, n)
    x = cc + hl * jnp.sign(an) * a + r * safe_normalize(n - an * a, jnp.zeros_like(n))
    return sd, n, x
