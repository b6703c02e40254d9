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
    qm = q0 + mid[:, None] * v  # (7, 3)
    b = jnp.where(qm > e, e, jnp.where(qm < -e, -e, 0.0))
    w = (jnp.abs(qm) > e).astype(v.dtype)
    num = -jnp.sum(w * v * (q0 - b), axis=1)
    den = jnp.sum(w * v * v, axis=1)
    ts = jnp.clip(safe_div(num, den, 0.0) + jnp.where(den > 0, 0.0, mid), lo, hi)
    ts = jax.lax.stop_gradient(ts)  # envelope theorem: the value's gradient needs no dt/dinput
    qs = q0 + ts[:, None] * v
    f = jnp.sum((qs - jnp.clip(qs, -e, e)) ** 2, axis=1)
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
    U = jnp.concatenate([R.T, _unit_rows(jnp.cross(dhat[None, :], R.T), R.T)])
    sym = 0.5 * jnp.abs(U @ d) + jax.vmap(lambda u: _box_sym(R, e, u))(U)
    m = 0.5 * (p0 + p1)
    sat, n_sat = _sat_best(c - m, U, sym)
    separated = dist > 0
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
        off = c + (_EDGE_SIGNS[:, :1] * e[i]) * R[:, i] + (_EDGE_SIGNS[:, 1:] * e[j]) * R[:, j]
        p0s.append(off - e[k] * R[:, k])
        p1s.append(off + e[k] * R[:, k])
    return jnp.concatenate(p0s), jnp.concatenate(p1s)


def _box_vertices(c: Array, R: Array, e: Array) -> Array:
    """The 8 vertices of a box, ``(8, 3)``."""
    return c + (_VERTEX_SIGNS * e) @ R.T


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
    cross = jnp.cross(A[:, None, :], B[None, :, :]).reshape(9, 3)
    U = jnp.concatenate([A, B, _unit_rows(cross, jnp.repeat(A, 3, axis=0))])
    sym = jnp.abs(U @ Ra) @ ea + jnp.abs(U @ Rb) @ eb
    sat, n_sat = _sat_best(cb - ca, U, sym)

    separated = jnp.minimum(d_e[ke], d_v[kv]) > 0
    n_sep = safe_normalize(y_sep - x_sep, n_sat)
    x_pen = ca + Ra @ (ea * jnp.sign(n_sat @ Ra))
    return (
        jnp.where(separated, dist, sat),
        jnp.where(separated, n_sep, n_sat),
        jnp.where(separated, x_sep, x_pen),
    )
