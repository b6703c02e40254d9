"""The public distance API over every pair of Cylinder, Capsule, Sphere and Box.

Called on concrete arrays (outside ``jit``, ``vmap`` and ``grad``), each of the three runs one
compiled program per batch shape and dtype, with :func:`jaxcollide.xla.forward_options` (XLA's
CPU fusion emitters on: it is never differentiated): microseconds per call after the first
compile, where running the kernel operation by operation takes a large fraction of a second;
large cylinder batches also run faster than inside a user's ``jax.jit`` (RESULTS.md, Geometry: all
pairs). Traced calls are traced, with the process-wide settings of :mod:`jaxcollide.xla`.

``signed_distance(a, b)``, ``closest_points(a, b)`` and ``intersects(a, b, margin)`` dispatch on the
class attribute ``kind`` of each shape (never on ``isinstance``: a Capsule is a subclass of Cylinder)
to one kernel per unordered kind pair, written for a single pair. The driver broadcasts the fields
of both shapes to a common batch shape, flattens it, vmaps the kernel (the cylinder kernels run on
the flat batch itself: see ``_BATCHED``) and restores the shape.

Sign convention, stated once: the signed distance is in metres, positive = clearance, negative =
penetration depth (the length of the shortest translation of B that separates the pair); the normal
is a unit vector pointing from ``a`` to ``b`` (translating ``b`` by ``-sd * n`` brings the pair into
touching contact).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxcollide.geometry import box as _box
from jaxcollide.geometry import cylinder as _cyl
from jaxcollide.geometry import primitives as _prim
from jaxcollide.xla import concrete, forward_jit

Array = jax.Array

_KINDS = ("sphere", "capsule", "cylinder", "box")
_RANK = {k: i for i, k in enumerate(_KINDS)}
# Per kind: the field names and their trailing (per-shape) shapes.
_FIELDS: dict[str, tuple[tuple[str, tuple[int, ...]], ...]] = {
    "sphere": (("center", (3,)), ("radius", ())),
    "capsule": (("p0", (3,)), ("p1", (3,)), ("radius", ())),
    "cylinder": (("p0", (3,)), ("p1", (3,)), ("radius", ())),
    "box": (("center", (3,)), ("rotation", (3, 3)), ("half_extents", (3,))),
}

Kernel = Callable[..., tuple[Array, Array, Array]]


def _with_witness(kernel: Callable[..., tuple[Array, Array]]) -> Kernel:
    """Adapt a ``(sd, n)`` kernel to ``(sd, n, p_a)``; the witness is then found by
    :func:`_refine_witness` (``closest_points`` always refines)."""

    def k(*args):
        sd, n = kernel(*args)
        return sd, n, jnp.full(n.shape, jnp.nan, sd.dtype)

    return k


def _kernels() -> dict[tuple[str, str], tuple[Kernel, bool]]:
    """The dispatch table: canonical ``(kind_a, kind_b)`` (by ``_RANK``) → (kernel, exact witness?)."""
    table: dict[tuple[str, str], tuple[Kernel, bool]] = {
        ("sphere", "sphere"): (_prim.sphere_sphere, True),
        ("sphere", "capsule"): (_prim.sphere_capsule, True),
        ("capsule", "capsule"): (_prim.capsule_capsule, True),
        ("sphere", "box"): (_box.sphere_box, True),
        ("capsule", "box"): (_box.capsule_box, True),
        ("box", "box"): (_box.box_box, True),
        ("cylinder", "box"): (_box.cylinder_box, False),
        ("sphere", "cylinder"): (_with_witness(_cyl.sphere_cylinder), False),
        ("capsule", "cylinder"): (_with_witness(_cyl.capsule_cylinder), False),
        ("cylinder", "cylinder"): (_with_witness(_cyl.cylinder_cylinder), False),
    }
    return table


_TABLE = _kernels()
# Kernels called on the whole flat batch instead of vmapped over single pairs: the cylinder
# kernels' search is tiered over a batch (jaxcollide.geometry.cylinder.tiers: most pairs of a large
# batch are settled by a certificate or need only the kink candidates, and the others are gathered
# into the whole search), which a vmapped single pair cannot do. The cylinder-box kernel is written
# on coordinates with its candidates along a leading axis, which vmap would move behind the batch.
_BATCHED = {("capsule", "cylinder"), ("cylinder", "cylinder"), ("cylinder", "box")}


def _check_shape(name: str, s: Any) -> str:
    kind = getattr(type(s), "kind", None)
    if kind not in _RANK or not all(hasattr(s, f) for f, _ in _FIELDS.get(kind, ())):
        raise TypeError(
            f"{name}: expected a Cylinder, Capsule, Sphere or Box, got {type(s).__name__}"
        )
    return kind


def _fields(s: Any, kind: str) -> list[Array]:
    return [jnp.asarray(getattr(s, f)) for f, _ in _FIELDS[kind]]


def _batch_shape(fields: list[Array], kind: str) -> tuple[int, ...]:
    shapes = []
    for x, (f, trail) in zip(fields, _FIELDS[kind], strict=True):
        if x.ndim < len(trail) or x.shape[x.ndim - len(trail) :] != trail:
            raise ValueError(f"{kind}.{f}: expected trailing shape {trail}, got {x.shape}")
        shapes.append(x.shape[: x.ndim - len(trail)])
    return jnp.broadcast_shapes(*shapes)


def _project(kind: str, fields: list[Array], x: Array) -> Array:
    """Exact Euclidean projection of point ``x`` onto a solid shape (one shape, one point)."""
    if kind == "sphere":
        c, r = fields
        d = x - c
        return c + d * jnp.minimum(1.0, _prim.safe_div(r, _prim.safe_norm(d), 1.0))
    if kind == "box":
        c, R, e = fields
        return c + R @ jnp.clip((x - c) @ R, -e, e)
    p0, p1, r = fields
    if kind == "capsule":
        y = p0 + _prim.closest_on_segment(x, p0, p1) * (p1 - p0)
        d = x - y
        return y + d * jnp.minimum(1.0, _prim.safe_div(r, _prim.safe_norm(d), 1.0))
    # cylinder: clamp the axial coordinate to the length and the radial one to the radius.
    axis = p1 - p0
    length = _prim.safe_norm(axis)
    a = _prim.safe_normalize(axis, jnp.array([0.0, 0.0, 1.0], x.dtype))
    t = jnp.dot(x - p0, a)
    w = (x - p0) - t * a
    w = w * jnp.minimum(1.0, _prim.safe_div(r, _prim.safe_norm(w), 1.0))
    return p0 + jnp.clip(t, 0.0, length) * a + w


def _face_project(kind: str, fields: list[Array], n: Array, x: Array, tol: float) -> Array:
    """Project ``x`` onto the support face of a shape along unit ``n`` (the points maximising
    ``n·x``), treating directions within ``tol`` of perpendicular to an axis as exactly so: a box
    face, edge or vertex; a cylinder end disc, side segment or rim point; a capsule's segment or end
    point pushed out by ``r n``. The result always lies in the shape."""
    if kind == "sphere":
        return fields[0] + fields[1] * n
    if kind == "box":
        c, R, e = fields
        rn = n @ R
        q = jnp.clip((x - c) @ R, -e, e)
        return c + R @ jnp.where(jnp.abs(rn) > tol, e * jnp.sign(rn), q)
    p0, p1, r = fields
    d = p1 - p0
    hl = 0.5 * _prim.safe_norm(d)
    a = _prim.safe_normalize(d, jnp.array([0.0, 0.0, 1.0], x.dtype))
    m = 0.5 * (p0 + p1)
    an = jnp.dot(a, n)
    t = jnp.where(jnp.abs(an) > tol, hl * jnp.sign(an), jnp.clip(jnp.dot(x - m, a), -hl, hl))
    if kind == "capsule":
        return m + t * a + r * n
    pn = n - an * a
    w = (x - m) - jnp.dot(x - m, a) * a
    disc = w * jnp.minimum(1.0, _prim.safe_div(r, _prim.safe_norm(w), 1.0))
    ring = r * _prim.safe_normalize(pn, jnp.zeros_like(pn))
    return m + t * a + jnp.where(_prim.safe_norm(pn) > tol, ring, disc)


def _refine_witness(ka, fa, kb, fb, sd, n, p_a, iters: int = 8) -> Array:
    """A point of A that, moved by ``sd * n``, lies on B. Both lie on their shape's support face
    (A along ``n``, B along ``-n``); after translating B by ``-sd * n`` the two faces are coplanar
    and overlap, and alternating projections between them (a vertex, segment, disc or rectangle
    each) find a common point. The result is always a point of A."""
    tol = 1e-7 if n.dtype == jnp.float64 else 1e-4
    shift = sd * n
    z = _face_project(ka, fa, n, jnp.where(jnp.all(jnp.isfinite(p_a)), p_a, _centre(ka, fa)), tol)

    def body(_, z):
        y = _face_project(kb, fb, -n, z + shift, tol) - shift
        return _face_project(ka, fa, n, y, tol)

    return jax.lax.fori_loop(0, iters, body, z)


def _centre(kind: str, fields: list[Array]) -> Array:
    if kind in ("sphere", "box"):
        return fields[0]
    return 0.5 * (fields[0] + fields[1])


def _concrete_pair(a: Any, b: Any, *rest: Any) -> bool:
    """Whether the call takes the compiled forward program (see the module docstring); the
    shapes' kinds are checked first, so that a wrong argument gets this module's error rather than
    ``jit``'s."""
    _check_shape("a", a)
    _check_shape("b", b)
    return concrete(a, b, *rest)


def _pair(a: Any, b: Any, witness: bool):
    """Broadcast, dispatch, vmap. Returns ``(sd, n, p_a)`` with the batch shape leading."""
    ka, kb = _check_shape("a", a), _check_shape("b", b)
    fa, fb = _fields(a, ka), _fields(b, kb)
    batch = jnp.broadcast_shapes(_batch_shape(fa, ka), _batch_shape(fb, kb))
    dtype = jnp.result_type(*fa, *fb)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    swap = _RANK[ka] > _RANK[kb]
    (k1, f1), (k2, f2) = ((kb, fb), (ka, fa)) if swap else ((ka, fa), (kb, fb))
    if (k1, k2) not in _TABLE:
        raise NotImplementedError(f"no signed-distance kernel for {k1}–{k2}")
    kernel, exact_witness = _TABLE[(k1, k2)]
    n1 = len(f1)

    def finish(sd, n, p, *args):
        g1, g2 = list(args[:n1]), list(args[n1:])
        if witness and not exact_witness:
            p = _refine_witness(k1, g1, k2, g2, sd, n, p)
        elif witness:
            # Exact when separated; a penetrating witness is a support point, refine it.
            p = jnp.where(sd > 0, p, _refine_witness(k1, g1, k2, g2, sd, n, p))
        # NaN in, NaN out, whatever path the kernel took.
        bad = jnp.any(jnp.array([jnp.any(jnp.isnan(x)) for x in args]))
        sd = jnp.where(bad, jnp.nan, sd)
        n = jnp.where(bad, jnp.nan, n)
        p = jnp.where(bad, jnp.nan, p)
        if swap:  # kernel computed (b, a): same distance, flipped normal, b's witness for a.
            p = p + sd * n
            n = -n
        return sd, n, p

    specs = _FIELDS[k1] + _FIELDS[k2]
    args = [
        jnp.broadcast_to(x.astype(dtype), batch + trail).reshape((-1, *trail))
        for x, (_, trail) in zip(f1 + f2, specs, strict=True)
    ]
    if (k1, k2) in _BATCHED:
        sd, n, p = kernel(*args)
    else:
        sd, n, p = jax.vmap(kernel)(*args)
    sd, n, p = jax.vmap(finish)(sd, n, p, *args)
    return sd.reshape(batch), n.reshape((*batch, 3)), p.reshape((*batch, 3))


def signed_distance(a: Any, b: Any) -> Array:
    """Exact signed distance between two convex shapes, in metres.

    Positive = clearance (the distance between the closest points); negative = penetration depth
    (minus the length of the shortest translation that separates them). Works for every pair of
    :class:`Cylinder`, :class:`Capsule`, :class:`Sphere` and :class:`Box`, in either order
    (``signed_distance(a, b) == signed_distance(b, a)``), under ``jit``, ``vmap`` and ``grad``.

    Args:
      a, b: shapes whose fields may carry leading batch axes; the result's batch shape is the
        broadcast of both shapes' batch shapes (``a.batch_shape`` and ``b.batch_shape``).

    Returns:
      ``(*batch,)`` signed distances. NaN anywhere in a pair's fields gives NaN for that pair.

    Example:
      >>> import jaxcollide as jc
      >>> a = jc.Capsule([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1)
      >>> b = jc.Sphere([0.5, 0.5, 0.0], 0.2)
      >>> round(float(jc.signed_distance(a, b)), 6)
      0.2
    """
    if _concrete_pair(a, b):
        return forward_jit(_signed_distance)(a, b)
    return _signed_distance(a, b)


def _signed_distance(a, b):
    return _pair(a, b, witness=False)[0]


class ClosestPoints(NamedTuple):
    """Result of :func:`closest_points` (batch axes lead).

    Attributes:
      distance: ``(*batch,)`` signed distance in metres (as :func:`signed_distance`).
      p_a: ``(*batch, 3)`` witness point on ``a``.
      p_b: ``(*batch, 3)`` witness point on ``b``; ``p_b = p_a + distance * normal``.
      normal: ``(*batch, 3)`` unit normal from ``a`` to ``b``.
    """

    distance: Array
    p_a: Array
    p_b: Array
    normal: Array


def closest_points(a: Any, b: Any) -> ClosestPoints:
    """Signed distance, witness points and normal of two shapes (batch shapes broadcast).

    Separated pairs: ``p_a`` and ``p_b`` are the closest points. Penetrating pairs: ``p_a`` is the
    deepest point of ``a`` inside ``b`` along ``normal`` and ``p_b = p_a + distance * normal``
    (negative distance) the matching point of ``b``: translating ``b`` by ``-distance * normal``
    makes them coincide. Witnesses that no closed form gives directly (pairs with a Cylinder, and
    all penetrating pairs) come from 16 alternating exact projections, accurate to well below the
    distance tolerance in the cases tested.

    Example:
      >>> import jaxcollide as jc
      >>> r = jc.closest_points(jc.Sphere([0.0, 0.0, 0.0], 0.5), jc.Sphere([2.0, 0.0, 0.0], 0.5))
      >>> [round(float(v), 6) for v in r.p_a], [round(float(v), 6) for v in r.p_b]
      ([0.5, 0.0, 0.0], [1.5, 0.0, 0.0])
    """
    if _concrete_pair(a, b):
        return forward_jit(_closest_points)(a, b)
    return _closest_points(a, b)


def _closest_points(a, b):
    sd, n, p = _pair(a, b, witness=True)
    return ClosestPoints(sd, p, p + sd[..., None] * n, n)


def intersects(a: Any, b: Any, margin: float | Array = 0.0) -> Array:
    """``signed_distance(a, b) <= margin`` as booleans of the broadcast batch shape.

    ``margin`` (metres, broadcastable to the batch shape) inflates the test: with ``margin > 0``
    pairs closer than ``margin`` count as intersecting. A NaN distance counts as intersecting
    (``True``): an unknown clearance is treated as a collision.

    Example:
      >>> import jaxcollide as jc
      >>> bool(jc.intersects(jc.Sphere([0.0, 0, 0], 0.5), jc.Sphere([1.05, 0, 0], 0.5), margin=0.1))
      True
    """
    if _concrete_pair(a, b, margin):
        return forward_jit(_intersects)(a, b, margin)
    return _intersects(a, b, margin)


def _intersects(a, b, margin):
    return ~(_signed_distance(a, b) > margin)
