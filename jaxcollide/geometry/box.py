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

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.primitives import safe_div, safe_norm, safe_normalize

Array = jax.Array

# The 4 edges of a box parallel to local axis k: signs of the two other axes (k+1, k+2 mod 3).
_EDGE_SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=2)))  # (4, 2)
_VERTEX_SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))  # (8, 3)


def _box_sym(R: Array, e: Array, u: Array) -> Array:
    """Symmetric part of the box support function: ``sum_i e_i |R[:, i]·u|`` (``u`` a unit
    direction; :func:`_kink_abs`)."""
    return jnp.dot(_kink_abs(u @ R), e)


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
    sym = _kink_abs(U @ Ra) @ ea + _kink_abs(U @ Rb) @ eb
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
# Golden-section steps per dtype: the bracket shrinks by 0.618 per step. float64: 0.618^30 ~ 5e-7
# of a sample's spacing; float32: 16 steps leave the polished value within ~1e-7 m of 30 steps'
# (the error shrinks with the square of the bracket), far below float32's own error here.
_ARC_ITERS = {"float32": 16, "float64": 30}


def _stack(vs: list) -> v3.V3:
    """Component-wise stack of a list of ``V3`` along a new leading (candidate) axis."""
    return tuple(jnp.stack(jnp.broadcast_arrays(*(v[k] for v in vs))) for k in range(3))


def _lead(v: v3.V3) -> v3.V3:
    """A per-pair ``V3`` with a leading length-1 axis, to broadcast against a candidate set."""
    return tuple(jnp.asarray(x)[None] for x in v)


def _pick(vals: Array, cand: tuple, best=None, pick=None) -> tuple[Array, tuple]:
    """The largest of ``vals (K, ...)`` and its entries of the ``(K, ...)`` arrays ``cand`` (the
    first on ties, as ``argmax``; ``best, pick`` continue an earlier selection, whose candidates
    come first). Plain reductions (the maximum, then the least index attaining it) and a one-hot
    sum: an ``argmax`` is a variadic reduction that XLA's CPU backend runs several times slower,
    and a running maximum over the rows multiplies the program's size."""
    if best is not None:
        vals = jnp.concatenate([best[None], vals])
        cand = tuple(jnp.concatenate([p[None], x]) for p, x in zip(pick, cand, strict=True))
    top = jnp.max(vals, axis=0)
    iota = jnp.arange(vals.shape[0]).reshape((-1,) + (1,) * top.ndim)
    k = jnp.min(jnp.where(vals == top[None], iota, vals.shape[0]), axis=0)
    return top, _one_hot(k, cand)


def _one_hot(i: Array, cand: tuple) -> tuple:
    """Entry ``i`` of each ``(K, ...)`` array of ``cand`` (exact: the others add zeros)."""
    hot = jnp.arange(cand[0].shape[0]).reshape((-1,) + (1,) * i.ndim) == i[None]
    return tuple(jnp.sum(jnp.where(hot, x, jnp.zeros_like(x)), axis=0) for x in cand)


def _cyl_sym(a: v3.V3, hl: Array, r: Array, n: v3.V3) -> Array:
    """Symmetric part of the cylinder support function for unit ``n``: ``hl|a·n| + r|P_a n|``.

    ``|P_a n|`` is taken as ``|a x n|``, not ``sqrt(1 - (a·n)^2)``: near ``n = ±a`` (end faces
    and rims, the commonest winners) ``1 - (a·n)^2`` cancels, which in float32 costs tens of
    micrometres in the value and can make the search pick a candidate that does not touch (a
    wrong derivative). Both terms have a zero derivative at their kinks (:func:`_kink_abs`,
    :func:`_kink_norm`)."""
    return hl * _kink_abs(v3.dot(n, a)) + r * _kink_norm(v3.cross(a, n))


def _kink_abs(x: Array) -> Array:
    """``|x|`` of a dot product of unit vectors, with a zero derivative where ``|x|`` is within
    round-off of its kink (64 ulps of 1). There its sign is round-off: a candidate direction built
    from a box axis or the cylinder axis is perpendicular to the others (``R_j·R_i``, ``a·(a x
    R_k)``), and XLA's CPU backend may compute the sign in each of the fusions that use it with
    a different rounding, so that a reverse pass mixes ``+1`` and ``-1`` in terms that cancel
    exactly (the rigid motion keeps them perpendicular): a wrong gradient. Any value in
    ``[-1, 1]`` is a valid subgradient at the kink; 0 is the one that cannot be mixed."""
    return _flat_near_zero(jnp.abs(x))


def _kink_norm(u: v3.V3) -> Array:
    """``|u|`` of a cross product of unit vectors, with a zero derivative where ``|u|`` is within
    round-off of zero (64 ulps of 1), as :func:`_kink_abs`: along the end-face candidate ``n =
    +-a`` the direction of ``a x n`` is round-off, and two fusions may round it differently."""
    return _flat_near_zero(v3.safe_norm(u))


def _flat_near_zero(m: Array) -> Array:
    """``m >= 0`` (a magnitude of unit vectors' products), its derivative zeroed where ``m`` is
    within 64 ulps of 1 of zero (:func:`_kink_abs`)."""
    return jnp.where(m > 64 * jnp.finfo(m.dtype).eps, m, jax.lax.stop_gradient(m))


def _box_sym_v3(cols: list, e: v3.V3, n: v3.V3) -> Array:
    """Symmetric part of the box support function: ``sum_i e_i |R_i·n|`` (``cols[i]`` = axis i;
    :func:`_kink_abs`)."""
    return (
        e[0] * _kink_abs(v3.dot(cols[0], n))
        + e[1] * _kink_abs(v3.dot(cols[1], n))
        + e[2] * _kink_abs(v3.dot(cols[2], n))
    )


def _arc_frames(cols: list, dt, nb: int):
    """The 12 quarter arcs of :func:`_rim_edge_arcs`: signs ``s_i, s_j`` ``(12, 1...)`` and the axes
    ``R_i, R_j`` (``V3`` of ``(12, ...)``) of the box edges parallel to each axis ``k``."""
    ks = [(k, s1, s2) for k in range(3) for s1, s2 in _EDGE_SIGNS]
    si = jnp.asarray(np.array([s for _, s, _ in ks]).reshape((12,) + (1,) * nb), dt)
    sj = jnp.asarray(np.array([s for _, _, s in ks]).reshape((12,) + (1,) * nb), dt)
    Ri = _stack([cols[(k + 1) % 3] for k, _, _ in ks])
    Rj = _stack([cols[(k + 2) % 3] for k, _, _ in ks])
    return ks, si, sj, Ri, Rj


def _arc_directions(cols: list, tau: Array) -> v3.V3:
    """The directions of the 12 quarter arcs at their parameters ``tau (12, ...)``."""
    _, si, sj, Ri, Rj = _arc_frames(cols, tau.dtype, tau.ndim - 1)
    return _on_arc(si, sj, Ri, Rj, tau)


def _on_arc(si, sj, Ri: v3.V3, Rj: v3.V3, tau) -> v3.V3:
    """The direction at chord parameter ``tau`` of the arc from ``si R_i`` to ``sj R_j``."""
    inv = jax.lax.rsqrt((1.0 - tau) ** 2 + tau * tau)
    wc, ws = si * ((1.0 - tau) * inv), sj * (tau * inv)
    return tuple(wc * Ri[k] + ws * Rj[k] for k in range(3))


def _arc_support(tau, A, B, al1, al2, al3, hl, r) -> Array:
    """The support of the rim-edge piece along the arc direction at chord parameter ``tau``: ``n ∝
    (1 - τ) e_i + τ e_j``, τ in [0, 1], monotone in φ (a square root is much cheaper than the
    cos/sin pair on CPU); ``A, B, al1, al2, al3`` from :func:`_arc_coefficients`.
    ``1 - (a·n)^2`` is written as ``al3^2 + (al1 s - al2 c)^2`` (Lagrange's identity), without
    the cancellation near ``a·n = ±1``."""
    inv = jax.lax.rsqrt((1.0 - tau) ** 2 + tau * tau)
    c, s = (1.0 - tau) * inv, tau * inv
    an = al1 * c + al2 * s
    w = al1 * s - al2 * c
    return A * c + B * s + hl * jnp.abs(an) + r * jnp.sqrt(al3 * al3 + w * w)


def _arc_coefficients(si, sj, Ri: v3.V3, Rj: v3.V3, Rk: v3.V3, ei, ej, D: v3.V3, a: v3.V3):
    """``(A, B, al1, al2, al3)`` of :func:`_arc_support` for the arcs with signs ``si, sj``, box
    axes ``R_i, R_j`` across the edge and ``R_k`` along it, half extents ``ei, ej`` across it,
    ``D = c_C - c_B`` and the cylinder axis ``a``."""
    A = si * v3.dot(Ri, D) + ei
    B = sj * v3.dot(Rj, D) + ej
    return A, B, si * v3.dot(Ri, a), sj * v3.dot(Rj, a), v3.dot(Rk, a)


def _rim_edge_arcs(D: v3.V3, a: v3.V3, hl, r, cols: list, e: v3.V3) -> Array:
    """Critical directions of the rim-against-box-edge pieces (1-D minimisations).

    For the box edges parallel to axis k (signs ``s_i, s_j`` of the two other axes) the normals of the
    rim ⊕ edge surface lie on the quarter arc ``n(φ) = s_i cos φ R_i + s_j sin φ R_j``, φ in [0, π/2],
    where ``h_K(n(φ)) = A cos φ + B sin φ + hl|α·n| + r sqrt(1 - (α·n)^2)``. Each arc is sampled, then
    the best sample's bracket is polished by golden-section search (robust to the |α·n| kink, whose
    own minimum ``a x R_k`` is a separate candidate). Returns the arcs' parameters ``tau (12, ...)``
    (:func:`_arc_directions` gives the directions). Run on values only (the caller's derivative
    holds them fixed: the envelope theorem, no dτ/dinput).
    """
    dt = jnp.result_type(D[0])
    ks, si, sj, Ri, Rj = _arc_frames(cols, dt, jnp.ndim(D[0]))
    ei = jnp.stack(jnp.broadcast_arrays(*(e[(k + 1) % 3] for k, _, _ in ks)))
    ej = jnp.stack(jnp.broadcast_arrays(*(e[(k + 2) % 3] for k, _, _ in ks)))
    # D = c_C - c_B here: h_K(n) = D·n + cylinder part + box part.
    Rk = _stack([cols[k] for k, _, _ in ks])
    coef = _arc_coefficients(si, sj, Ri, Rj, Rk, ei, ej, _lead(D), _lead(a))
    hl1, r1 = hl[None], r[None]

    def f(tau):
        return _arc_support(tau, *coef, hl1, r1)

    step = 1.0 / (_ARC_SAMPLES - 1)

    def sample(s, st):  # the first sample of least value, as argmin
        best_v, best_t = st
        t = s.astype(dt) * step
        v = f(t)
        better = v < best_v
        return jnp.where(better, v, best_v), jnp.where(better, t, best_t)

    # A loop, not unrolled: its result is then computed once, where XLA would fuse the samples
    # into each of the four expressions below that read the best one.
    zero = jnp.zeros_like(coef[0])
    _, best_t = jax.lax.fori_loop(1, _ARC_SAMPLES, sample, (f(zero), zero))
    lo = jnp.maximum(best_t - step, 0.0)
    hi = jnp.minimum(best_t + step, 1.0)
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

    iters = _ARC_ITERS.get(jnp.dtype(dt).name, 30)
    lo, hi, *_ = jax.lax.fori_loop(0, iters, body, (lo, hi, x1, x2, f(x1), f(x2)))
    return 0.5 * (lo + hi)


def _geometry(p0, p1, radius, c, R, e):
    """The cylinder's and the box's coordinates, the axis ``a``, half length, centre and offset."""
    P0, P1, C, E = v3.unpack(p0), v3.unpack(p1), v3.unpack(c), v3.unpack(e)
    cols = [v3.unpack(col) for col in v3.unpack(R)]  # cols[k][i] = R[i, k]: box axis k
    r = jnp.asarray(radius)
    axis = v3.sub(P1, P0)
    a = v3.safe_normalize(axis, cols[2])
    hl = 0.5 * v3.safe_norm(axis)
    cc = v3.scale(0.5, v3.add(P0, P1))
    D = v3.sub(C, cc)  # centre offset, from the cylinder (A) to the box (B)
    return C, E, cols, r, a, hl, cc, D


def _support_sym(g, n: v3.V3) -> Array:
    """Both shapes' symmetric support parts along the candidates ``n`` (``(K, ...)``)."""
    _, E, cols, r, a, hl, _, _ = g
    return _cyl_sym(_lead(a), hl[None], r[None], n) + _box_sym_v3(
        [_lead(x) for x in cols], _lead(E), n
    )


def _symmetric(g) -> tuple[v3.V3, Array]:
    """The symmetric candidates (both signs are tried; the better is kept): the box axes, the
    cylinder axis, the cross directions ``a x R_k``; and their offsets ``D·u``."""
    _, _, cols, _, a, _, _, D = g
    crosses = [v3.safe_normalize(v3.cross(a, cols[k]), cols[k]) for k in range(3)]
    U = _stack([*cols, a, *crosses])
    return U, v3.dot(U, _lead(D))


def _directed(g, tau: Array, n_sym: v3.V3) -> list:
    """The directed candidate families, each a ``V3`` of ``(K, ...)``: side–vertex (8), rim–edge
    arcs at ``tau`` (12), rim–vertex (8 per rim); ``n_sym`` replaces a direction that vanishes."""
    C, E, cols, r, a, hl, cc, D = g
    al, rl, Dl, n_syml = _lead(a), r[None], _lead(D), _lead(n_sym)
    # R (s * e) for the 8 vertices
    corner = _stack([_corner([float(x) for x in s], E, cols) for s in np.asarray(_VERTEX_SIGNS)])
    fams = [_side_vertex(corner, Dl, al, n_syml), _arc_directions(cols, tau)]
    verts = v3.add(_lead(C), corner)
    for rim in (_lead(v3.axpy(cc, -hl, a)), _lead(v3.axpy(cc, hl, a))):
        fams.append(_rim_vertex(verts, rim, al, rl, n_syml))
    return fams


def _perp(w: v3.V3, a: v3.V3) -> v3.V3:
    """``P_a w = w - (a·w) a``."""
    return v3.axpy(w, -v3.dot(a, w), a)


def _corner(s, E: v3.V3, cols: list) -> v3.V3:
    """``R (s * e)``: the box vertex of signs ``s`` (three numbers or arrays of +-1), from its
    centre."""
    return v3.add(
        v3.add(v3.scale(s[0] * E[0], cols[0]), v3.scale(s[1] * E[1], cols[1])),
        v3.scale(s[2] * E[2], cols[2]),
    )


def _side_vertex(corner: v3.V3, D: v3.V3, a: v3.V3, n_sym: v3.V3) -> v3.V3:
    """The cylinder's side against the box vertex at ``corner``: ``-P_a (corner - D)``, unit."""
    return v3.safe_normalize(v3.neg(_perp(v3.sub(corner, D), a)), n_sym)


def _rim_vertex(verts: v3.V3, rim: v3.V3, a: v3.V3, r, n_sym: v3.V3) -> v3.V3:
    """From the point of the rim (centre ``rim``) nearest to the vertex ``verts`` to the vertex,
    unit."""
    radial = v3.safe_normalize(_perp(v3.sub(verts, rim), a), n_sym)
    return v3.safe_normalize(v3.sub(verts, v3.axpy(rim, r, radial)), n_sym)


def _select3(m: Array, xs):
    """``xs[m]`` for an int array ``m`` in 0..2, elementwise (a choice, not a gather)."""
    return jnp.where(m == 0, xs[0], jnp.where(m == 1, xs[1], xs[2]))


def _arc_axes(cols, i_dir: Array, dt):
    """The rim-edge arc of the directed candidate ``i_dir`` (arc ``i_dir - 8``, clipped to
    0..11): its edge's box axis ``k``, the signs ``(si, sj)`` of the edge's offsets and the two
    box axes ``(R_i, R_j)`` across it (:func:`_rim_edge_arcs`' numbering)."""
    j = jnp.clip(i_dir - 8, 0, 11)
    k = j // 4
    si = jnp.asarray(_EDGE_SIGNS[:, 0], dt)[j % 4]
    sj = jnp.asarray(_EDGE_SIGNS[:, 1], dt)[j % 4]
    return k, si, sj, _select_axis(cols, (k + 1) % 3), _select_axis(cols, (k + 2) % 3)


def _select_axis(cols, m: Array) -> v3.V3:
    """The box axis ``m`` (an int array in 0..2), elementwise."""
    return tuple(_select3(m, [cols[0][c], cols[1][c], cols[2][c]]) for c in range(3))


def _directed_at(g, t: Array, n_sym: v3.V3, i_dir: Array) -> v3.V3:
    """The directed candidate ``i_dir`` of :func:`_directed` (numbered family after family: 8
    side-vertex, 12 arcs at the parameter ``t`` of the arc ``i_dir - 8``, 8 per rim), ``n_sym``
    where ``i_dir < 0``: its formula on its own
    vertex, edge or rim, picked before the arithmetic, so that one direction per family is computed
    instead of 36 (the same operations on the same values as :func:`_directed`'s entry)."""
    C, E, cols, r, a, hl, cc, D = g
    dt = jnp.result_type(D[0])

    def corner(j):  # the vertex j of _VERTEX_SIGNS (j: an int array)
        return _corner([jnp.asarray(_VERTEX_SIGNS[:, c], dt)[j] for c in range(3)], E, cols)

    sv = _side_vertex(corner(jnp.clip(i_dir, 0, 7)), D, a, n_sym)  # 0..7
    # Rim against edge (8..19): the arc's signs and box axes, at its parameter.
    _, si, sj, Ri, Rj = _arc_axes(cols, i_dir, dt)
    arc = _on_arc(si, sj, Ri, Rj, t)
    # Rim against vertex (20..35): rim 0 at cc - hl a, rim 1 at cc + hl a.
    m = jnp.clip(i_dir - 20, 0, 15)
    rim = v3.axpy(cc, jnp.where(m >= 8, 1.0, -1.0).astype(dt) * hl, a)
    rv = _rim_vertex(v3.add(C, corner(m % 8)), rim, a, r, n_sym)
    nn = v3.where(i_dir >= 20, rv, v3.where(i_dir >= 8, arc, sv))
    return v3.where(i_dir >= 0, nn, n_sym)


def _witness(g, n: v3.V3) -> v3.V3:
    """The cylinder's support point along ``n``: end-face centre side, then out to the rim."""
    _, _, _, r, a, hl, cc, _ = g
    an = v3.dot(a, n)
    zero = jnp.zeros_like(an)
    radial = v3.safe_normalize(v3.axpy(n, -an, a), (zero, zero, zero))
    return v3.axpy(v3.axpy(cc, hl * jnp.sign(an), a), r, radial)


def _cylinder_box_search(p0, p1, radius, c, R, e):
    """``(sd, n, x)`` and what the derivative needs: the arcs' parameters, the index of the best
    symmetric candidate and that of the winner among the directed ones (-1: the symmetric one)."""
    g = _geometry(p0, p1, radius, c, R, e)
    _, E, cols, r, a, hl, _, D = g
    U, du = _symmetric(g)
    ids = jnp.broadcast_to(jnp.arange(7).reshape((7,) + (1,) * hl.ndim), du.shape)
    v_sym, (*u_best, du_best, i_sym) = _pick(jnp.abs(du) - _support_sym(g, U), (*U, du, ids))
    n_sym = v3.scale(_sign(du_best), tuple(u_best))
    tau = _rim_edge_arcs(v3.neg(D), a, hl, r, cols, E)
    # The best directed candidate, family by family in this order (first on ties), without
    # concatenating the families: XLA's fused concatenation evaluates every family's expression
    # for each component, about twice the work.
    v_dir = n_dir = None
    start = 0
    for fam in _directed(g, tau, n_sym):
        k = fam[0].shape[0]
        ids = jnp.broadcast_to(
            jnp.arange(start, start + k).reshape((k,) + (1,) * hl.ndim), fam[0].shape
        )
        start += k
        v_dir, n_dir = _pick(
            v3.dot(fam, _lead(D)) - _support_sym(g, fam), (*fam, ids), v_dir, n_dir
        )
    better = v_dir > v_sym
    sd = jnp.where(better, v_dir, v_sym)
    n = v3.where(better, n_dir[:3], n_sym)
    i_dir = jnp.where(better, n_dir[3], -1)
    return sd, v3.pack(n), v3.pack(_witness(g, n)), (tau, i_sym, i_dir)


@jax.custom_jvp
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

    Written on the coordinates (:mod:`jaxcollide.geometry.vec3`) for any batch shape of pairs, with
    each family of candidates along a new leading axis: elementwise loops over the batch, without
    the small matrix products that XLA's CPU backend runs one pair at a time (the distance API
    calls it on the flat batch, not vmapped). The witness returned is the cylinder's support point
    along ``n`` (the contact point when it is unique; ``closest_points`` refines it).
    """
    sd, n, x, _ = _cylinder_box_search(p0, p1, radius, c, R, e)
    return sd, n, x


def cylinder_box_search(p0, p1, radius, c, R, e):
    """:func:`cylinder_box`'s value with its winning candidate, not differentiated: ``(sd,
    (i_sym, i_dir, t))``, each shaped like ``sd``: the best symmetric candidate, the winner
    among the directed ones (-1: the symmetric one) and, for a rim-edge arc, its parameter.
    :func:`cylinder_box_at` turns the candidate back into the distance as a closed-form,
    differentiable function of the shapes, so that a caller who searched once (the robot checks'
    bound-first loop) differentiates without a second search."""
    sd, _, _, found = _cylinder_box_search(p0, p1, radius, c, R, e)
    return jax.lax.stop_gradient(sd), _candidate(*found)


def _candidate(tau, i_sym, i_dir):
    """``(i_sym, i_dir, t)`` from the search's ``(tau, i_sym, i_dir)``: the winning arc's parameter
    alone (any arc's where the winner is not one), held fixed."""
    t = jnp.take_along_axis(tau, jnp.clip(i_dir - 8, 0, 11)[None], axis=0)[0]
    return jax.lax.stop_gradient((i_sym, i_dir, t))


def cylinder_box_at(p0, p1, radius, c, R, e, witness):
    """The signed distance along the candidate ``witness`` of :func:`cylinder_box_search` on the
    same shapes (differentiable: the derivative is :func:`cylinder_box`'s, that of the winner's
    closed form with the arc's parameter held fixed). At other shapes it is a lower bound."""
    return _winner((p0, p1, radius, c, R, e), jax.lax.stop_gradient(witness))[0]


def _arc_polish(g, t: Array, i_dir: Array, steps: int = 1) -> Array:
    """The winning rim-edge arc's parameter ``t`` polished by a Newton step on the arc's support
    function (:func:`_arc_support`), where the winner ``i_dir`` is an arc (8..19); ``t``
    unchanged elsewhere. The golden-section search compares values, which are flat at the
    minimum: in float32 it leaves ``t`` (the direction the derivative is taken along) up to
    ~1e-3 off, where ``f``'s own round-off exceeds how much it rises over that distance, though
    the value is settled. Newton's step uses the derivative, which is not flat: one step from the
    search's parameter lands within round-off of the minimiser (more steps compile longer and
    gain nothing in float32). A step is bounded by the coarse samples' spacing, and taken only
    where ``f`` curves upwards; ``f`` has a kink where ``a·n = 0``, taken where its value is no
    worse (a V, where values compare reliably; near a smooth minimum they do not: float32's ``f``
    is a few 1e-6 m off)."""
    _, E, cols, r, a, hl, _, D = g
    dt = jnp.result_type(D[0])
    k, si, sj, Ri, Rj = _arc_axes(cols, i_dir, dt)
    ei, ej = _select3((k + 1) % 3, E), _select3((k + 2) % 3, E)
    # D as _rim_edge_arcs is called with: c_C - c_B.
    coef = _arc_coefficients(si, sj, Ri, Rj, _select_axis(cols, k), ei, ej, v3.neg(D), a)
    al1, al2 = coef[2], coef[3]

    def f(tau):
        return _arc_support(tau, *coef, hl, r)

    one = jnp.ones_like(t)

    def slope(tau):
        return jax.jvp(f, (tau,), (one,))[1]

    limit = 1.0 / (_ARC_SAMPLES - 1)  # the coarse samples' spacing
    tau = t
    for _ in range(steps):
        d1, d2 = jax.jvp(slope, (tau,), (one,))
        move = jnp.clip(jnp.where(d2 > 0, d1 / jnp.where(d2 > 0, d2, 1.0), 0.0), -limit, limit)
        tau = jnp.clip(tau - move, 0.0, 1.0)
    # The kink a·n = 0 (where f is not smooth, and Newton does not settle): kept where it is
    # at least as good; there the function is V-shaped, so the values compare reliably.
    den = al1 - al2
    kink = jnp.clip(al1 / jnp.where(den != 0, den, 1.0), 0.0, 1.0)
    near = (den != 0) & (jnp.abs(kink - t) <= limit) & (f(kink) <= f(tau))
    tau = jnp.where(near, kink, tau)
    ok = (i_dir >= 8) & (i_dir < 20) & jnp.isfinite(tau)
    return jnp.where(ok, tau, t)


def _winner(args, witness):
    """``(sd, n, x)`` of the candidate ``witness = (i_sym, i_dir, t)``: its direction rebuilt from
    its closed form (:func:`_directed_at`) at the arc parameter polished (:func:`_arc_polish`,
    held fixed), the value along it and the cylinder's support point."""
    i_sym, i_dir, t = witness
    sg = jax.lax.stop_gradient
    t = sg(_arc_polish(_geometry(*(sg(x) for x in args)), t, i_dir))
    g = _geometry(*args)
    U, du = _symmetric(g)
    n_sym = v3.scale(_sign(_one_hot(i_sym, (du,))[0]), _one_hot(i_sym, U))
    nn = _directed_at(g, t, n_sym, i_dir)
    val = v3.dot(nn, g[7]) - _support_sym(g, _lead(nn))[0]
    return val, v3.pack(nn), v3.pack(_witness(g, nn))


@cylinder_box.defjvp
def _cylinder_box_jvp(primals, tangents):
    # The search picks a candidate; the derivative is that of the winner's closed form (its
    # direction and the value along it) with the arcs' parameters held fixed, as differentiating
    # the whole search would give, without carrying tangents through every candidate and loop;
    # only the winning direction is rebuilt (_directed_at), not its whole family.
    # Under a second derivative the primals are themselves being differentiated: the search sees
    # constants, and the primal result carries the winner's derivative (numerically the search's).
    sg = jax.lax.stop_gradient
    sd, n, x, found = _cylinder_box_search(*(sg(p) for p in primals))
    wit = _candidate(*found)
    won, t_out = jax.jvp(lambda *args: _winner(args, wit), primals, tangents)
    return tuple(v + (w - sg(w)) for v, w in zip((sd, n, x), won, strict=True)), t_out


# --------------------------------------------------------------------------------------------------
# cylinder–box certificate: two-sided bounds without the search

# Round-off slack of the certificate's bounds, in ulps of the coordinates' scale.
CERTIFICATE_SLACK = 16


def _project_cylinder(x: v3.V3, cc: v3.V3, a: v3.V3, hl, r) -> v3.V3:
    """The point of the cylinder (centre ``cc``, unit axis ``a``, half length ``hl``, radius ``r``)
    closest to ``x``: the axial coordinate clamped to the length, the radial offset to the radius."""
    rel = v3.sub(x, cc)
    t = v3.dot(rel, a)
    rad = v3.axpy(rel, -t, a)
    rl2 = v3.dot(rad, rad)
    f = jnp.where(rl2 > r * r, r * jax.lax.rsqrt(jnp.maximum(rl2, 1e-30)), 1.0)
    return v3.add(v3.axpy(cc, jnp.clip(t, -hl, hl), a), v3.scale(f, rad))


def _project_box(x: v3.V3, c: v3.V3, cols: list, e: v3.V3) -> v3.V3:
    """The point of the box closest to ``x``: each local coordinate clamped to its half extent."""
    rel = v3.sub(x, c)
    out = c
    for k in range(3):
        out = v3.axpy(out, jnp.clip(v3.dot(rel, cols[k]), -e[k], e[k]), cols[k])
    return out


def cylinder_box_certificate(p0: v3.V3, p1: v3.V3, r, c: v3.V3, cols: list, e: v3.V3, iters: int):
    """Cheap two-sided bounds ``(lower, upper)`` of a cylinder's and a box's signed distance,
    elementwise over any batch shape (3-vectors as tuples of arrays, ``cols[k]`` box axis ``k``,
    ``e`` the half extents; never differentiated), with ``lower <= sd <= upper``.

    * ``upper``: the distance between a point of the cylinder and a point of the box after
      ``iters`` rounds of alternating projection, started from the cylinder's axis point closest
      to the box centre (both points lie in their shapes, so their distance bounds ``sd`` from
      above, also when the shapes overlap).
    * ``lower``: ``-h(n)`` (``h`` the support function of cylinder minus box: a separating-axis
      bound for ANY unit ``n``) at the projection's direction and at it with the component along
      the cylinder's axis or along one box axis removed (the normals of side and box-edge
      contacts, where ``h`` has a kink and a direction off by ``eps`` costs ``eps`` instead of
      ``eps^2``).

    For separated shapes the projection converges to the closest points and the bounds meet: the
    robot checks settle such a pair at ``lower`` where ``upper - lower`` is within their
    tolerance. Overlapping shapes get ``upper`` about 0 and are left to :func:`cylinder_box`.
    Computed about the cylinder's centre (the offset to the box is formed once, as the kernel
    forms it), so that the round-off slack scales with the pair's extent, not its distance from
    the origin."""
    u = v3.sub(p1, p0)
    L = jnp.sqrt(v3.dot(u, u))
    a = v3.scale(1.0 / L, u)
    hl = 0.5 * L
    D = v3.sub(c, v3.scale(0.5, v3.add(p0, p1)))  # the box centre, the cylinder's at the origin
    zero = jnp.zeros_like(L)
    origin = (zero, zero, zero)
    xa = v3.scale(jnp.clip(v3.dot(D, a), -hl, hl), a)
    xb = _project_box(xa, D, cols, e)

    def body(_, w):  # a loop, not unrolled: the rounds would multiply the compile time
        xa = _project_cylinder(w[1], origin, a, hl, r)
        return xa, _project_box(xa, D, cols, e)

    xa, xb = jax.lax.fori_loop(0, iters, body, (xa, xb))
    g = v3.sub(xb, xa)
    upper = jnp.sqrt(v3.dot(g, g))

    def sep(w):  # -h(w / |w|) for a direction w from the cylinder towards the box
        ww = v3.dot(w, w)
        ok = ww > 1e-24
        n = v3.scale(jax.lax.rsqrt(jnp.where(ok, ww, 1.0)), w)
        # |a x n|, not sqrt(1 - (a.n)^2): near an end-face contact (a.n ~ 1) the latter loses
        # half the digits, and a radial term rounded low lifts the bound above the distance.
        cyl = hl * jnp.abs(v3.dot(a, n)) + r * v3.safe_norm(v3.cross(a, n))
        box = e[0] * jnp.abs(v3.dot(cols[0], n))
        box = box + e[1] * jnp.abs(v3.dot(cols[1], n)) + e[2] * jnp.abs(v3.dot(cols[2], n))
        return jnp.where(ok, v3.dot(D, n) - cyl - box, -jnp.inf)

    lower = sep(g)
    for axis in (a, *cols):
        lower = jnp.maximum(lower, sep(v3.axpy(g, -v3.dot(g, axis), axis)))
    scale = v3.safe_norm(D) + L + r + e[0] + e[1] + e[2]
    slack = CERTIFICATE_SLACK * jnp.finfo(lower.dtype).eps * scale
    return lower - slack, upper + slack
