"""Cheap, safe bounds on signed distances: what lets the checks skip most exact kernels.

Every function here bounds a distance from below (or, for :func:`inner_bound_robot`, from above)
in closed form; :mod:`jaxcollide.check`, :mod:`jaxcollide.monitor`,
:mod:`jaxcollide.collision_matrix`, :mod:`jaxcollide.maps` and the planners build on them.

* **Capsule twins.** A capsule on a cylinder's axis with its radius contains the cylinder, and a
  signed distance can only shrink when shapes grow, so the twin's distances are lower bounds
  (:func:`capsule_bound_robot`); the capsule of the shortened axis, or the inscribed sphere, lies
  inside it, so that twin's are upper bounds (:func:`inner_bound_robot`). Both are robots with the
  same pairs in the same order, evaluated by the closed-form kernels. A box gets twins too
  (:func:`outer_bound_robot`, :func:`upper_bound_robot`): the capsule on its longest axis through
  its corners around it, the capsule of its smallest half extent inside it.
* **Enclosing capsules, per shape pair** (:func:`segment_lower_bound`), and for two cylinders the
  **separating-axis** bound of the end-face, cross and side-by-side directions
  (:func:`cylinder_sat_lower_bound`), and for a cylinder and a box that of the face normals, the
  cylinder's axis and their cross directions (:func:`cylinder_box_sat_lower_bound`), on
  structure-of-arrays coordinates.
* **Certificates** (:func:`top_certificates`): for the cylinder-cylinder and cylinder-box pairs
  of smallest bound, a lower and an upper bound from a few rounds of alternating projection
  (:func:`jaxcollide.geometry.cylinder.certificate`,
  :func:`jaxcollide.geometry.box.cylinder_box_certificate`); where they agree within a tolerance
  the pair's distance is known without the exact search.

Each lower bound subtracts a slack of a few ulps of its coordinates' scale, so that round-off
cannot lift it above the exact value.
"""

from __future__ import annotations

import weakref
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxcollide.geometry import box as box_kernels
from jaxcollide.geometry import cylinder as cylinder_kernels
from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.primitives import segment_params_v3
from jaxcollide.geometry.shapes import Capsule, Sphere
from jaxcollide.robot import Body, KindGroup, Robot, make_shape
from jaxcollide.world import World, body_pair_values

Array = jax.Array

CLOSED_FORM_KINDS = frozenset({"sphere", "capsule"})
"""Kinds whose pair kernels are closed forms about as cheap as a bound: evaluated exactly."""


# ----------------------------------------------------------------------------------------------
# Twins: robots whose pair distances bound the robot's


def has_cylinders(robot: Robot) -> bool:
    """True if any body has a flat-capped Cylinder (whose exact kernel is the expensive one)."""
    return any(s.kind == "cylinder" for b in robot.bodies for s in b.shapes)


def _twin(robot: Robot, replace, label: str) -> Robot:
    bodies = [Body(b.name, b.frame, [replace(s) for s in b.shapes]) for b in robot.bodies]
    model = [pair for pair, why in robot.excluded.items() if why != "adjacent"]
    twin = Robot(robot.kinematics, bodies, exclude=model, name=f"{robot.name} ({label})")
    if twin.pair_names != robot.pair_names:  # same bodies and exclusions: cannot differ
        raise ValueError(f"{label} twin: pair lists differ (internal error)")
    return twin


# One twin per robot object, so that jit caches keyed on the (identity-hashed) twin are reused.
_OUTER: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_INNER: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def capsule_bound_robot(robot: Robot) -> Robot | None:
    """The robot with every Cylinder replaced by the Capsule of the same axis and radius, or None
    if it has no cylinders.

    A capsule contains its cylinder, so the twin's pair distances are lower bounds of the robot's
    (same pairs, same order): a cheap closed-form first pass. Cached per robot object.
    """
    if robot not in _OUTER:

        def grow(s):
            return Capsule(s.p0, s.p1, s.radius) if s.kind == "cylinder" else s

        _OUTER[robot] = _twin(robot, grow, "capsule bound") if has_cylinders(robot) else None
    return _OUTER[robot]


def inner_bound_robot(robot: Robot) -> Robot:
    """The robot with every Cylinder replaced by a shape it contains: the Capsule of the same
    radius on the axis shortened by the radius at both ends, or (for a cylinder no longer than its
    diameter) the inscribed Sphere at its centre. Shrinking shapes can only increase signed
    distances, so this twin's pair distances are UPPER bounds of the robot's (same pairs, same
    order). Cached per robot object."""
    if robot not in _INNER:

        def shrink(s):
            if s.kind != "cylinder":
                return s
            p0, p1, r = np.asarray(s.p0), np.asarray(s.p1), float(s.radius)
            L = float(np.linalg.norm(p1 - p0))
            a = (p1 - p0) / L
            if L > 2 * r * (1 + 1e-9):
                return Capsule(p0 + r * a, p1 - r * a, r)
            return Sphere(0.5 * (p0 + p1), 0.5 * L)

        _INNER[robot] = _twin(robot, shrink, "inner bound")
    return _INNER[robot]


def has_boxes(robot: Robot) -> bool:
    """True if any body has a Box (whose exact kernels against cylinders are the slowest)."""
    return any(s.kind == "box" for b in robot.bodies for s in b.shapes)


def _box_axes(s):
    """``(c, R, e, k, i, j)`` of a box: centre, rotation, half extents and the axis indices with
    ``e[k]`` the largest and ``e[i] >= e[j]`` the others."""
    c, R, e = (
        np.asarray(getattr(s, f), np.float64) for f in ("center", "rotation", "half_extents")
    )
    k, i, j = (int(x) for x in np.argsort(-e, kind="stable"))
    return c, R, e, k, i, j


def enclosing_box_shape(s):
    """A closed-form shape (Capsule or Sphere) containing the Box ``s``, of smallest Hausdorff
    distance to it among the capsules on its longest axis (the sphere is the zero-length one),
    with float64 fields.

    The capsule of half-length ``h`` on the longest axis (half extent ``a``; ``b``, ``c`` the
    others) with radius ``rho = sqrt((a - h)^2 + b^2 + c^2)`` reaches every corner, so it contains
    the box; it lies within ``rho - min(a - h, b, c)`` of it. ``h`` is the best of a fine grid.
    """
    c, R, e, k, i, j = _box_axes(s)
    a, side2 = e[k], e[i] ** 2 + e[j] ** 2
    h = np.linspace(0.0, a, 257)
    rho = np.sqrt((a - h) ** 2 + side2)
    gap = rho - np.minimum(a - h, e[j])
    best = int(np.argmin(gap))
    h, rho = float(h[best]), float(rho[best])
    if h <= 1e-9 * a:
        return make_shape("sphere", center=c, radius=float(np.linalg.norm(e)))
    return make_shape("capsule", p0=c - h * R[:, k], p1=c + h * R[:, k], radius=rho)


def inscribed_box_shape(s):
    """A closed-form shape inside the Box ``s``: the Capsule on its longest axis with the radius
    of its smallest half extent (as long as the box allows), or the inscribed Sphere of a box
    whose longest and smallest half extents are (nearly) equal."""
    c, R, e, k, _, j = _box_axes(s)
    r = float(e[j])
    h = float(e[k]) - r
    if h <= 1e-9 * float(e[k]):
        return make_shape("sphere", center=c, radius=r)
    return make_shape("capsule", p0=c - h * R[:, k], p1=c + h * R[:, k], radius=r)


_OUTER_BOX: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_INNER_BOX: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def outer_bound_robot(robot: Robot) -> Robot | None:
    """Closed-form LOWER-bound twin of every cylinder and box: :func:`capsule_bound_robot` itself
    for a robot without boxes; otherwise its cylinders become their capsules and its boxes
    :func:`enclosing_box_shape`. None for a robot of spheres and capsules only. Cached per robot
    object."""
    if not has_boxes(robot):
        return capsule_bound_robot(robot)
    if robot not in _OUTER_BOX:

        def grow(s):
            if s.kind == "cylinder":
                return make_shape("capsule", p0=s.p0, p1=s.p1, radius=s.radius)
            return enclosing_box_shape(s) if s.kind == "box" else s

        _OUTER_BOX[robot] = _twin(robot, grow, "closed-form lower bound")
    return _OUTER_BOX[robot]


def upper_bound_robot(robot: Robot) -> Robot:
    """Closed-form UPPER-bound twin of every cylinder and box: :func:`inner_bound_robot` itself
    for a robot without boxes; otherwise its cylinders are shrunk as there and its boxes become
    :func:`inscribed_box_shape`. Cached per robot object."""
    if not has_boxes(robot):
        return inner_bound_robot(robot)
    if robot not in _INNER_BOX:
        inner = inner_bound_robot(robot)

        def shrink(body_index):
            def f(k, s):
                if s.kind == "box":
                    return inscribed_box_shape(s)
                return inner.bodies[body_index].shapes[k]

            return f

        bodies = [
            Body(b.name, b.frame, [shrink(n)(k, s) for k, s in enumerate(b.shapes)])
            for n, b in enumerate(robot.bodies)
        ]
        model = [pair for pair, why in robot.excluded.items() if why != "adjacent"]
        twin = Robot(
            robot.kinematics, bodies, exclude=model, name=f"{robot.name} (closed-form upper bound)"
        )
        if twin.pair_names != robot.pair_names:
            raise ValueError("upper-bound twin: pair lists differ (internal error)")
        _INNER_BOX[robot] = twin
    return _INNER_BOX[robot]


BOUND_METHODS = ("auto", "exact", "bounds")


def bound_robots(robot: Robot, method: str) -> tuple[Robot, Robot]:
    """``(lower, upper)`` robots whose pair distances bound ``robot``'s from below and above.

    ``method="exact"``: both are ``robot``. ``"bounds"``: :func:`outer_bound_robot` and
    :func:`upper_bound_robot` (closed-form kernels only: every cylinder and box replaced by a
    capsule or sphere containing it, or inside it). ``"auto"``: ``"bounds"`` if the robot has
    cylinders or boxes, else exact.
    """
    if method not in BOUND_METHODS:
        raise ValueError(f"method must be one of {BOUND_METHODS}, got {method!r}")
    needs = has_cylinders(robot) or has_boxes(robot)
    if method == "auto":
        method = "bounds" if needs else "exact"
    if method == "exact" or not needs:
        return robot, robot
    return outer_bound_robot(robot), upper_bound_robot(robot)


# ----------------------------------------------------------------------------------------------
# Closed-form lower bounds per shape pair (structure of arrays)


def segment_lower_bound(A, B) -> Array:
    """Distance between the enclosing capsules (SoA, ``(*batch, G)``): a lower bound of the shapes'
    signed distance, since each shape lies inside its capsule. The clamped closed form of
    ``primitives.segment_segment_params`` on coordinate arrays, so it runs as fused elementwise
    loops. Differentiable, with finite gradients (the planners' smoothing differentiates it)."""
    (p0, p1, ra), (q0, q1, rb) = A, B
    s, t, d1, d2 = segment_params_v3(p0, p1, q0, q1)
    r = v3.sub(p0, q0)
    gap = v3.sub(v3.axpy(r, s, d1), v3.scale(t, d2))
    # safe_norm: a zero gradient, not a NaN, at a zero-length vector (a box's enclosing capsule is
    # its bounding sphere, a zero-length segment; and the planners' smoothing differentiates these
    # bounds); below 1e-15 m it reads 0, which only lowers the bound.
    dist = v3.safe_norm(gap) - ra - rb
    # Float round-off could put the closed form a hair above the true capsule distance; subtract a
    # slack of a few ulps of the coordinates' scale so the bound stays a bound.
    scale = v3.safe_norm(d1) + v3.safe_norm(d2) + v3.safe_norm(r) + ra + rb
    return dist - 64 * jnp.finfo(dist.dtype).eps * scale


def cylinder_sat_lower_bound(A, B) -> Array:
    """Separating-axis lower bound of two cylinders' signed distance (SoA, ``(*batch, G)``).

    With ``h(n)`` the support function of ``A - B`` (see :mod:`jaxcollide.geometry.cylinder`),
    ``-h(n) <= sd`` for ANY unit ``n``, separated or penetrating. Four candidates, each in closed
    form, the sign of each chosen so that ``d.n <= 0``: the end-face normals ``a`` and ``b``, the
    cross direction ``a x b`` (side against side) and the part of the centre offset ``d`` across
    ``a`` (side by side, for (near-)parallel axes). Where the closest features are end faces (the
    capsule bound's worst case, off by up to a radius) one of them is usually exact. Never
    differentiated (only :func:`_select` uses it).

    Written so that XLA's CPU backend emits few loops (one with the legacy emitters): the terms
    that vanish in exact arithmetic are simplified (at ``n = a``, ``|a x n| = 0`` and ``|b x n| =
    |a x b|``), except the axial terms ``al |a.n|``, ``be |b.n|`` of the two side directions, which
    are kept so that a rounded ``n`` still gives a bound; their radial terms ``|a x n|``, ``|b x n|``
    are taken as 1, which can only lower the bound (the general form, every term evaluated, compiled
    to 9 loops and ran three times slower)."""
    (p0, p1, ra), (q0, q1, rb) = A, B

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    ua = [p1[c] - p0[c] for c in range(3)]
    ub = [q1[c] - q0[c] for c in range(3)]
    la, lb = jnp.sqrt(dot(ua, ua)), jnp.sqrt(dot(ub, ub))
    inv_a, inv_b = 1.0 / la, 1.0 / lb
    a = [ua[c] * inv_a for c in range(3)]
    b = [ub[c] * inv_b for c in range(3)]
    al, be = 0.5 * la, 0.5 * lb
    d = [0.5 * (p0[c] + p1[c] - q0[c] - q1[c]) for c in range(3)]
    w = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    ww = dot(w, w)
    wl = jnp.sqrt(ww)
    ab = jnp.abs(dot(a, b))
    da = dot(d, a)
    # End faces: n = a and n = b.
    end_a = jnp.abs(da) - al - be * ab - rb * wl
    end_b = jnp.abs(dot(d, b)) - al * ab - be - ra * wl
    # Side against side: n = (a x b) / |a x b|.
    ok = ww > 1e-12
    inv_w = 1.0 / jnp.where(ok, wl, 1.0)
    side = jnp.abs(dot(d, w)) - al * jnp.abs(dot(a, w)) - be * jnp.abs(dot(b, w))
    side = jnp.where(ok, side * inv_w - ra - rb, -jnp.inf)
    # Side by side: n = the part of d across a (coaxial: undefined, not used).
    dp = [d[c] - da * a[c] for c in range(3)]
    dd = dot(dp, dp)
    okp = dd > 1e-18
    inv_p = lax.rsqrt(jnp.where(okp, dd, 1.0))
    par = dd - al * jnp.abs(dot(a, dp)) - be * jnp.abs(dot(b, dp))
    par = jnp.where(okp, par * inv_p - ra - rb, -jnp.inf)
    best = jnp.maximum(jnp.maximum(end_a, end_b), jnp.maximum(side, par))
    # Same round-off slack as the capsule bound, so that the bound stays a bound in float32.
    scale = la + lb + jnp.sqrt(dot(d, d)) + ra + rb
    return best - 64 * jnp.finfo(best.dtype).eps * scale


# Slack of the cylinder-box bound, in ulps of its coordinates' scale (see there).
CYLINDER_BOX_SLACK = 4096


def cylinder_box_sat_lower_bound(A, B) -> Array:
    """Separating-axis lower bound of a cylinder's and a box's signed distance (SoA, ``(*batch,
    G)``).

    ``A = (p0 xyz, p1 xyz, radius)`` is the cylinder, ``B = (centre xyz, R, half_extents)`` the box
    with ``R[i][k]`` the entries of its rotation (column ``k`` is box axis ``R_k``) and
    ``half_extents (G, 3)``. As for two cylinders, ``-h(n) <= sd`` for any unit ``n`` (``h`` the
    support function of ``A - B``); the candidates are the symmetric ones of
    :func:`jaxcollide.geometry.box.cylinder_box`, in closed form: the box face normals ``R_k``, the
    cylinder axis ``a`` and the cross directions ``a x R_k``, whose box term is ``e_i |a.R_j| +
    e_j |a.R_i|`` (``R_i.(a x R_k) = ±a.R_j`` for the other two axes ``i, j``). Exact where a box
    face or the cylinder's end face is the closest feature; the enclosing capsule of a box (its
    bounding sphere) is loose for a long, thin box. Never differentiated."""
    (p0, p1, r), (c, R, e) = A, B
    e = [jnp.broadcast_to(e[..., k], jnp.shape(c[0])) for k in range(3)]
    ua = [p1[k] - p0[k] for k in range(3)]
    L = jnp.sqrt(ua[0] * ua[0] + ua[1] * ua[1] + ua[2] * ua[2])
    inv = 1.0 / L
    a = [ua[k] * inv for k in range(3)]
    hl = 0.5 * L
    D = [c[k] - 0.5 * (p0[k] + p1[k]) for k in range(3)]
    col = [[R[i][k] for i in range(3)] for k in range(3)]  # box axis k in the frame

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    ak = [dot(a, col[k]) for k in range(3)]
    abs_ak = [jnp.abs(x) for x in ak]
    # Box face k: the box's own term is e_k; the cylinder's hl |a.R_k| + r sqrt(1 - (a.R_k)^2).
    best = None
    for k in range(3):
        radial = jnp.sqrt(jnp.maximum(1.0 - ak[k] * ak[k], 0.0))
        v = jnp.abs(dot(D, col[k])) - e[k] - hl * abs_ak[k] - r * radial
        best = v if best is None else jnp.maximum(best, v)
    # Cylinder end face: n = a.
    v = jnp.abs(dot(D, a)) - hl - (e[0] * abs_ak[0] + e[1] * abs_ak[1] + e[2] * abs_ak[2])
    best = jnp.maximum(best, v)
    # Side against a box edge: n = (a x R_k) / |a x R_k| (a.n = 0: the cylinder's term is r).
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        u = col[k]
        wk = [a[1] * u[2] - a[2] * u[1], a[2] * u[0] - a[0] * u[2], a[0] * u[1] - a[1] * u[0]]
        ww = dot(wk, wk)
        ok = ww > 1e-12
        inv_w = lax.rsqrt(jnp.where(ok, ww, 1.0))
        v = (jnp.abs(dot(D, wk)) - e[i] * abs_ak[j] - e[j] * abs_ak[i]) * inv_w - r
        best = jnp.maximum(best, jnp.where(ok, v, -jnp.inf))
    # Round-off slack of the same form as the other bounds', but wider: the bound must also stay
    # below the exact kernel's own float32 value, which can lie a few hundred ulps of the scale
    # below the true distance (its rim-edge arcs are polished by a search).
    scale = L + jnp.sqrt(dot(D, D)) + r + e[0] + e[1] + e[2]
    return best - CYLINDER_BOX_SLACK * jnp.finfo(best.dtype).eps * scale


def group_lower_bound(w: World, grp: KindGroup) -> Array:
    """``(B, G)`` safe lower bound of every shape pair of the group in every configuration (the
    batch flattened)."""
    A, B = w.segments(grp.kind_a, grp.ia), w.segments(grp.kind_b, grp.ib)
    lb = segment_lower_bound(A, B)
    if grp.kind_a == grp.kind_b == "cylinder":
        # A tighter (still safe) bound: fewer pairs need an exact evaluation.
        lb = jnp.maximum(lb, cylinder_sat_lower_bound(A, B))
    return w.flat(lb)


def pair_lower_bounds(robot: Robot, q: Any, base_pose: Any = None) -> Array:
    """``(..., P)`` a safe lower bound of every checked body pair's signed distance, in closed form
    (no validation; traceable).

    Pairs of spheres and capsules get their exact distance; a pair with a cylinder (or a box) the
    larger of its enclosing capsules' distance and, for two cylinders, the separating-axis bound of
    the end-face and cross directions (exact when an end face is the closest feature, where the
    capsule bound is off by up to a radius). Each is <= the exact distance, so the result is.
    """
    w = World(robot, q, base_pose)
    parts = []
    for grp in robot.groups:
        if grp.kind_a in CLOSED_FORM_KINDS and grp.kind_b in CLOSED_FORM_KINDS:
            parts.append(w.flat(w.group_distances(grp)))
        else:
            parts.append(group_lower_bound(w, grp))
    parts.append(jnp.full((w.size, 1), jnp.inf, w.dtype))  # the padding slot of the gather
    d = jnp.concatenate(parts, axis=-1)
    return jnp.min(body_pair_values(d, robot), axis=-1).reshape((*w.batch, -1))


def group_bound(w: World, grp: KindGroup) -> Array:
    """``(B, G)`` the safe lower bound of every shape pair of a group that the bound-first loops
    and the certificates start from: :func:`group_lower_bound`, and for cylinder-box pairs also
    :func:`cylinder_box_sat_lower_bound` (the box's enclosing sphere leaves most pairs of a long
    finger box to its exact kernel, the slowest of all)."""
    lb = group_lower_bound(w, grp)
    if (grp.kind_a, grp.kind_b) == ("cylinder", "box"):
        A = w.segments("cylinder", grp.ia)
        lb = jnp.maximum(lb, w.flat(cylinder_box_sat_lower_bound(A, w.box_soa(grp.ib))))
    return lb


# ----------------------------------------------------------------------------------------------
# Certificates: two-sided bounds of single cylinder-cylinder and cylinder-box pairs


def top_certificates(w: World, grp: KindGroup, top: Array, iters: int, witness: bool = False):
    """``(lower, upper[, witness])``, each ``(B, K)``: the certificate of the shape pairs ``top (B,
    K)`` (indices into the group) of each configuration after ``iters`` rounds of alternating
    projection: ``cylinder.certificate`` for two cylinders (with ``witness``, its candidate),
    :func:`jaxcollide.geometry.box.cylinder_box_certificate` for a cylinder and a box (no
    witness)."""
    ia, ib = jnp.asarray(grp.ia, jnp.int32), jnp.asarray(grp.ib, jnp.int32)
    cfg = jnp.broadcast_to(jnp.arange(top.shape[0])[:, None], top.shape)
    fa, fb = w.gather_fields(grp.kind_a), w.gather_fields(grp.kind_b)
    sa = w.gather_shapes(grp.kind_a, fa, cfg, ia[top])
    sb = w.gather_shapes(grp.kind_b, fb, cfg, ib[top])
    u = v3.unpack
    if (grp.kind_a, grp.kind_b) == ("cylinder", "box"):
        if witness:
            raise ValueError("top_certificates: no witness for a cylinder-box pair")
        R = sb.rotation
        cols = [(R[..., 0, k], R[..., 1, k], R[..., 2, k]) for k in range(3)]
        return box_kernels.cylinder_box_certificate(
            u(sa.p0), u(sa.p1), sa.radius, u(sb.center), cols, u(sb.half_extents), iters
        )
    return cylinder_kernels.certificate(
        u(sa.p0), u(sa.p1), sa.radius, u(sb.p0), u(sb.p1), sb.radius, iters, witness
    )


def group_certificates(w: World, grp: KindGroup, iters: int) -> tuple[Array, Array]:
    """``(lower, upper)``, each ``(B, G)``: two-sided bounds of every shape pair of a cylinder
    group in every configuration (the batch flattened), after ``iters`` rounds of alternating
    projection: :func:`group_bound` raised by the pair's certificate (``cylinder.certificate``
    for two cylinders, :func:`jaxcollide.geometry.box.cylinder_box_certificate` for a cylinder and
    a box). Other kind pairs get their lower bound and an infinite upper bound."""
    lower = group_bound(w, grp)
    kinds = (grp.kind_a, grp.kind_b)
    if kinds == ("cylinder", "cylinder"):
        (p0a, p1a, ra), (p0b, p1b, rb) = (
            w.segments("cylinder", grp.ia),
            w.segments("cylinder", grp.ib),
        )
        lo, up = cylinder_kernels.certificate(
            tuple(p0a), tuple(p1a), ra, tuple(p0b), tuple(p1b), rb, iters
        )
    elif kinds == ("cylinder", "box"):
        p0, p1, r = w.segments("cylinder", grp.ia)
        c, R, e = w.box_soa(grp.ib)
        cols = [(R[0][k], R[1][k], R[2][k]) for k in range(3)]
        ext = tuple(jnp.broadcast_to(e[..., k], jnp.shape(c[0])) for k in range(3))
        lo, up = box_kernels.cylinder_box_certificate(
            tuple(p0), tuple(p1), r, tuple(c), cols, ext, iters
        )
    else:
        return lower, jnp.full_like(lower, jnp.inf)
    return jnp.maximum(lower, w.flat(lo)), w.flat(up)
