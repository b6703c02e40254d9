"""One configuration decided by two-sided certified bounds, with exact kernels only for the shape
pairs they leave open, on a fixed budget: the real-time monitor's step.

Per shape pair, in closed form and elementwise over "lanes" (one per side of every shape pair,
each with its own forward kinematics: no gathers, so XLA fuses the step into few loops):

* **lower bounds** (a signed distance only shrinks when shapes grow): the distance of enclosing
  capsules (a cylinder's own; a box's along its longest axis), for two cylinders the
  separating-axis bound (:func:`jaxcollide.bounds.cylinder_sat_lower_bound`), and ``-h(n)``
  along the direction ``n`` between the alternating-projection points below;
* **upper bounds** (the distance between two points that lie in the two bodies): the distance
  of inscribed capsules (a cylinder's axis shortened by its radius at both ends, or its inscribed
  sphere; a box's along its longest axis) and the distance between the points that
  :data:`PROJECTION_ROUNDS` rounds of alternating projection reach.

Spheres and capsules are their own capsules: their pairs get the exact distance. A body pair's
bounds are the minima over its shape pairs. Against a threshold ``t``: an upper bound below ``t``
aborts for certain, all lower bounds at or above ``t`` are safe for certain; otherwise, with a
budget, the exact kernel runs on the straddling shape pairs (lower bound below ``t``, upper not) of
smallest ``lower - t``, at most ``budget`` per kind group (one fixed-size gather: a step's work does
not depend on the configuration). More than that, and the step says so (``OPEN``): the caller
decides another way (:class:`jaxcollide.monitor.Monitor` computes every pair's exact distance).
Each bound carries a slack of a few ulps of its coordinates' scale on its safe side, so that
round-off cannot move it across the distance.

:func:`decide_fn` is one step as a traceable function, :func:`step_function` its jitted form per
robot, :func:`read` the decision from its output vector. The monitor and the single-configuration
calls (:func:`below_threshold_one`, :func:`min_distance_one`, :func:`pair_distances_one`) compute
the same bounds first with the compiled host step (:mod:`jaxcollide.realtime_host`, the same
vector); the jitted step with a budget serves what that leaves open.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxcollide import realtime_host
from jaxcollide.bounds import CLOSED_FORM_KINDS, cylinder_sat_lower_bound
from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.distance import signed_distance
from jaxcollide.geometry.primitives import segment_params_v3
from jaxcollide.kinematics import base_pose_matrix
from jaxcollide.robot import Robot
from jaxcollide.world import World, i32
from jaxcollide.xla import forward_options

Array = jax.Array

BUDGET = 2
"""Shape pairs evaluated exactly per kind group and step, at most (those straddling first)."""

# How read() finds a step: decided safe, decided to abort, left open (straddling shape pairs
# beyond the budget), or non-finite (aborts).
SAFE, ABORT, OPEN, NON_FINITE = range(4)


class Layout:
    """What :func:`shape_pair_bounds` needs of a robot, in NumPy, built once: one lane per side of
    every shape pair (so that the whole computation is elementwise over lanes, without gathers:
    XLA fuses it into a few loops), each lane's frame and its local geometry."""

    def __init__(self, robot: Robot):
        kin = robot.kinematics
        if any(int(kin.frame_parent[k + 1]) > k for k in range(len(kin.joints))):
            raise ValueError("realtime: joints are not in tree order (internal error)")
        # blocks: (kind, lane slice, shape indices) for side A and side B of every group
        self.blocks, frames = [], []
        for grp in robot.groups:
            for kind, idx in ((grp.kind_a, grp.ia), (grp.kind_b, grp.ib)):
                idx = np.asarray(idx, np.int64)
                st = robot.shape_stacks[kind]
                self.blocks.append((kind, slice(len(frames), len(frames) + len(idx)), idx))
                frames += [int(f) for f in np.asarray(st["frame"])[idx]]
        frames = np.asarray(frames, np.int64)  # robot frames: 0 = world, f >= 1 = kin frame f - 1
        self.world = frames == 0
        self.frames = frames
        self.joints = kin.joints
        self.q_index = np.asarray(kin.joint_q_index, np.int64)
        self.frame_parent = np.asarray(kin.frame_parent, np.int64)
        self.stacks = robot.shape_stacks


def _frame_fk(lay: Layout, q: Array, dtype) -> Array:
    """``(12, lanes)``: rotation (row-major, rows 0-8) and translation (rows 9-11) of every lane's
    frame in the base frame (the identity for world lanes): one composition per frame, on 0-d
    arrays, and a selection per lane among the frames. XLA repeats the lanes' transforms in every
    loop that reads them, and a selection costs less there than a chain of products per joint
    (the step ran 6 us faster on the paper arm)."""
    parent = lay.frame_parent
    used = sorted({int(f) for f in lay.frames if f > 0})  # robot frames: f >= 1 = kin frame f - 1
    need = set()
    for f in used:  # every kinematics frame on the way to a used one
        i = f - 1
        while i > 0 and i not in need:
            need.add(i)
            i = int(parent[i])
    eye = [[1.0 if a == b else 0.0 for b in range(3)] for a in range(3)]
    frames = {0: (eye, [0.0, 0.0, 0.0])}  # the base
    for k, j in enumerate(lay.joints):
        if k + 1 not in need:
            continue
        R, t = frames[int(parent[k + 1])]
        O = np.asarray(j.origin, np.float64)
        OR, Ot = O[:3, :3], O[:3, 3]
        A = [[float(x) for x in row] for row in OR]
        At = [float(x) for x in Ot]
        if j.movable:
            x = q[int(lay.q_index[k])] + j.offset
            if j.type == "prismatic":
                Ou = OR @ np.asarray(j.axis, np.float64)
                At = [Ot[a] + Ou[a] * x for a in range(3)]
            else:
                u = np.asarray(j.axis, np.float64)
                K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
                B, C = OR @ K, OR @ K @ K
                # sin x and 1 - cos x = 2 sin^2(x / 2) (no cancellation near 0)
                s, c1 = jnp.sin(x), 2.0 * jnp.sin(0.5 * x) ** 2
                A = [[OR[a, b] + B[a, b] * s + C[a, b] * c1 for b in range(3)] for a in range(3)]
        t = [t[a] + R[a][0] * At[0] + R[a][1] * At[1] + R[a][2] * At[2] for a in range(3)]
        R = [[R[a][0] * A[0][b] + R[a][1] * A[1][b] + R[a][2] * A[2][b] for b in range(3)]
             for a in range(3)]  # fmt: skip
        frames[k + 1] = (R, t)
    n = len(lay.frames)
    rows = []
    for e in range(12):  # world lanes: the identity (the caller moves them by the base pose)
        val = jnp.full((n,), float(e in (0, 4, 8)), dtype)
        for f in used:
            R, t = frames[f - 1]
            v = R[e // 3][e % 3] if e < 9 else t[e - 9]
            val = jnp.where(jnp.asarray(lay.frames == f), jnp.asarray(v, dtype), val)
        rows.append(val)
    return jnp.stack(rows)


def _apply(R, t, sl, p_local):
    """Points ``p_local (n, 3)`` (NumPy) of the lanes ``sl`` moved by the lanes' transforms: V3."""
    p = np.asarray(p_local, np.float64)
    return tuple(
        R[a][0][sl] * p[:, 0] + R[a][1][sl] * p[:, 1] + R[a][2][sl] * p[:, 2] + t[a][sl]
        for a in range(3)
    )


def _rotate(R, sl, v_local):
    v = np.asarray(v_local, np.float64)
    return tuple(R[a][0][sl] * v[:, 0] + R[a][1][sl] * v[:, 1] + R[a][2][sl] * v[:, 2]
                 for a in range(3))  # fmt: skip


def _place(lay: Layout, R, t) -> list[dict]:
    """Each block's world geometry (SoA, V3 of ``(n,)`` arrays; static radii and half extents as
    NumPy): cylinders and capsules ``p0, p1``, spheres ``c``, boxes ``c`` and their three axes
    ``u``."""
    out = []
    for kind, sl, idx in lay.blocks:
        st = lay.stacks[kind]
        if kind in ("cylinder", "capsule"):
            g = {"p0": _apply(R, t, sl, st["p0"][idx]), "p1": _apply(R, t, sl, st["p1"][idx]),
                 "r": np.asarray(st["radius"], np.float64)[idx]}  # fmt: skip
        elif kind == "sphere":
            g = {"c": _apply(R, t, sl, st["center"][idx]),
                 "r": np.asarray(st["radius"], np.float64)[idx]}  # fmt: skip
        else:
            rot = np.asarray(st["rotation"], np.float64)[idx]
            g = {
                "c": _apply(R, t, sl, st["center"][idx]),
                "u": [_rotate(R, sl, rot[:, :, i]) for i in range(3)],
                "e_np": np.asarray(st["half_extents"], np.float64)[idx],
            }
        out.append(g)
    return out


def _capsules(kind: str, S: dict, dtype):
    """Outer and inner capsules ``(p0, p1, r)`` of shapes of one kind (from :func:`_take`)."""
    if kind == "capsule":
        cap = (S["p0"], S["p1"], S["r"])
        return cap, cap
    if kind == "sphere":
        cap = (S["c"], S["c"], S["r"])
        return cap, cap
    if kind == "cylinder":
        p0, p1, r = S["p0"], S["p1"], S["r"]
        u = v3.sub(p1, p0)
        L = jnp.sqrt(v3.dot(u, u))
        long = L > 2.0 * r * (1 + 1e-6)
        f = jnp.where(long, r / jnp.where(L > 0, L, 1.0), 0.5)
        inner = (v3.axpy(p0, f, u), v3.axpy(p1, -f, u), jnp.where(long, r, 0.5 * L))
        return (p0, p1, r), inner
    # box: capsules along the longest axis (static per box)
    e = np.asarray(S["e_np"], np.float64)
    ax = np.argmax(e, axis=-1)
    rows = np.arange(len(e))
    srt = np.sort(e, axis=-1)
    u = tuple(
        sum(jnp.where(jnp.asarray(ax == i), S["u"][i][c], 0.0) for i in range(3)) for c in range(3)
    )
    c = S["c"]
    e1 = jnp.asarray(e[rows, ax], dtype)
    e_in = jnp.asarray(e[rows, ax] - srt[:, 0], dtype)
    r_out = jnp.asarray(np.sqrt(srt[:, 0] ** 2 + srt[:, 1] ** 2), dtype)
    outer = (v3.axpy(c, -e1, u), v3.axpy(c, e1, u), r_out)
    inner = (v3.axpy(c, -e_in, u), v3.axpy(c, e_in, u), jnp.asarray(srt[:, 0], dtype))
    return outer, inner


def _project(kind: str, S: dict, x):
    """The point of each shape closest to ``x`` (V3): a point that lies in the shape."""
    if kind in ("cylinder", "capsule"):
        p0, p1, r = S["p0"], S["p1"], S["r"]
        u = v3.sub(p1, p0)
        uu = v3.dot(u, u)
        s = jnp.clip(v3.dot(v3.sub(x, p0), u) / jnp.where(uu > 0, uu, 1.0), 0.0, 1.0)
        base = v3.axpy(p0, s, u)
        off = v3.sub(x, base)
        if kind == "cylinder":  # the radial part only: the axial clamp keeps it between the faces
            off = v3.axpy(off, -v3.dot(off, u) / jnp.where(uu > 0, uu, 1.0), u)
        n2 = v3.dot(off, off)
        k = jnp.minimum(1.0, r * lax.rsqrt(jnp.where(n2 > 0, n2, 1.0)))
        return v3.axpy(base, k, off)
    if kind == "sphere":
        c, r = S["c"], S["r"]
        off = v3.sub(x, c)
        n2 = v3.dot(off, off)
        return v3.axpy(c, jnp.minimum(1.0, r * lax.rsqrt(jnp.where(n2 > 0, n2, 1.0))), off)
    c, e = S["c"], S["e"]
    rel = v3.sub(x, c)
    out = c
    for i in range(3):
        li = jnp.clip(v3.dot(rel, S["u"][i]), -e[..., i], e[..., i])
        out = v3.axpy(out, li, S["u"][i])
    return out


def _support(kind: str, S: dict, n):
    """``max over the shape of x . n`` for unit ``n`` (V3)."""
    if kind in ("cylinder", "capsule"):
        p0, p1, r = S["p0"], S["p1"], S["r"]
        if kind == "capsule":
            return jnp.maximum(v3.dot(p0, n), v3.dot(p1, n)) + r
        u = v3.sub(p1, p0)
        L = jnp.sqrt(v3.dot(u, u))
        un = v3.dot(u, n) / jnp.where(L > 0, L, 1.0)
        mid = v3.scale(0.5, v3.add(p0, p1))
        return (
            v3.dot(mid, n) + 0.5 * L * jnp.abs(un) + r * jnp.sqrt(jnp.maximum(1.0 - un * un, 0.0))
        )
    if kind == "sphere":
        return v3.dot(S["c"], n) + S["r"]
    e = S["e"]
    return v3.dot(S["c"], n) + sum(e[..., i] * jnp.abs(v3.dot(S["u"][i], n)) for i in range(3))


def _scale(kind: str, S: dict):
    """A length that bounds the shapes' coordinates' round-off (their extent and position)."""
    if kind in ("cylinder", "capsule"):
        return jnp.sqrt(v3.dot(S["p0"], S["p0"])) + jnp.sqrt(v3.dot(S["p1"], S["p1"])) + S["r"]
    if kind == "sphere":
        return jnp.sqrt(v3.dot(S["c"], S["c"])) + S["r"]
    return jnp.sqrt(v3.dot(S["c"], S["c"])) + S["e"][..., 0] + S["e"][..., 1] + S["e"][..., 2]


def _capsule_distance(A, B):
    (p0, p1, ra), (q0, q1, rb) = A, B
    s, t, d1, d2 = segment_params_v3(p0, p1, q0, q1)
    gap = v3.sub(v3.axpy(v3.sub(p0, q0), s, d1), v3.scale(t, d2))
    return jnp.sqrt(v3.dot(gap, gap)) - ra - rb, s, t


PROJECTION_ROUNDS = 6
"""Alternating-projection rounds of the upper bound (unrolled: elementwise, one fused loop)."""


def _group_bounds(kind_a: str, kind_b: str, A: dict, B: dict, dtype, extra=0.0):
    """``(lower, upper)`` of one kind group's shape pairs (see the module docstring); ``extra``
    a length added to the round-off scale."""
    eps = jnp.finfo(dtype).eps
    slack = 64 * eps * (_scale(kind_a, A) + _scale(kind_b, B) + extra)
    oa, ia = _capsules(kind_a, A, dtype)
    ob, ib = _capsules(kind_b, B, dtype)
    cap, s, _ = _capsule_distance(oa, ob)
    if kind_a in CLOSED_FORM_KINDS and kind_b in CLOSED_FORM_KINDS:
        return cap, cap  # the exact distance, as the pair kernel computes it (no slack)
    lower = cap
    if kind_a == kind_b == "cylinder":
        lower = jnp.maximum(lower, cylinder_sat_lower_bound(oa, ob) + slack)
    inner, _, _ = _capsule_distance(ia, ib)
    # Alternating projection from the outer capsules' closest axis points: every iterate lies in
    # its shape, so the distance between the two is an upper bound, and the direction between
    # them gives a separating-axis lower bound.
    xa = v3.axpy(oa[0], s, v3.sub(oa[1], oa[0]))
    xb = _project(kind_b, B, xa)
    for _ in range(PROJECTION_ROUNDS):
        xa = _project(kind_a, A, xb)
        xb = _project(kind_b, B, xa)
    g = v3.sub(xb, xa)
    gg = v3.dot(g, g)
    upper = jnp.minimum(inner, jnp.sqrt(gg))
    n = v3.scale(lax.rsqrt(jnp.where(gg > 0, gg, 1.0)), g)
    sep = -_support(kind_a, A, n) - _support(kind_b, B, v3.neg(n))
    lower = jnp.maximum(lower, jnp.where(gg > 0, sep, -jnp.inf))
    return lower - slack, upper + slack


def shape_pair_bounds(
    robot: Robot, lay: Layout, q: Array, T_base: Array | None, dtype
) -> tuple[Array, Array]:
    """``(lower, upper)``, each ``(S,)``: certified bounds of every shape pair's signed distance at
    one configuration ``q (dof,)``, in ``robot.groups`` order (the order ``robot.pair_gather``
    indexes), in the robot's base frame: shapes on the world frame are moved by the inverse of
    ``T_base (4, 4)`` (their round-off then scales with the base's offset, added to the slack)."""
    M = _frame_fk(lay, q, dtype)
    extra = 0.0
    if lay.world.any() and T_base is not None:
        Rb = [[T_base[j, i] for j in range(3)] for i in range(3)]  # R^T
        tb = [-(Rb[i][0] * T_base[0, 3] + Rb[i][1] * T_base[1, 3] + Rb[i][2] * T_base[2, 3])
              for i in range(3)]  # fmt: skip
        Mw = jnp.stack([x for r in Rb for x in r] + tb)
        M = jnp.where(jnp.asarray(lay.world)[None, :], Mw[:, None], M)
        extra = jnp.sqrt(T_base[0, 3] ** 2 + T_base[1, 3] ** 2 + T_base[2, 3] ** 2)
    R = [[M[3 * a + b] for b in range(3)] for a in range(3)]
    t = [M[9 + a] for a in range(3)]
    placed = _place(lay, R, t)
    lows, ups = [], []
    for g, grp in enumerate(robot.groups):
        A, B = (
            {k: (jnp.asarray(v, dtype) if isinstance(v, np.ndarray) else v) for k, v in S.items()}
            for S in placed[2 * g : 2 * g + 2]
        )
        for S, raw in zip((A, B), placed[2 * g : 2 * g + 2], strict=True):
            if "e_np" in raw:
                S["e"], S["e_np"] = jnp.asarray(raw["e_np"], dtype), raw["e_np"]
        lo, up = _group_bounds(grp.kind_a, grp.kind_b, A, B, dtype, extra)
        lows.append(lo)
        ups.append(up)
    return jnp.concatenate(lows), jnp.concatenate(ups)


def _per_pair(robot: Robot, s_values: Array) -> Array:
    """``(P,)`` minimum over each body pair's shape pairs of ``s_values (S,)``."""
    padded = jnp.concatenate([s_values, jnp.full((1,), jnp.inf, s_values.dtype)])
    return jnp.min(jnp.take(padded, i32(robot.pair_gather)), axis=-1)


def decide_fn(robot: Robot, lay: Layout, budget: int, q: Array, base: Array, thr: Array) -> Array:
    """The bounds and the decision's ingredients for one configuration ``q (dof,)`` with base pose
    ``base`` (``(7,)`` or ``(4, 4)``) against the per-pair thresholds ``thr (P,)``, as one vector
    (:func:`read`): the smallest ``lower - threshold`` and ``upper - threshold`` over the pairs and
    their pairs, whether ``q`` is within its limits and finite, how many shape pairs stayed open,
    and every pair's two margins. NaN counts as ``-inf`` (below every threshold: fail-safe).

    With ``budget > 0`` the exact kernels run on up to ``budget`` open shape pairs per expensive
    kind group (lower bound below the threshold, upper bound not), those of smallest ``lower -
    threshold`` first, and their exact distances replace both bounds."""
    dtype = q.dtype
    T_base = base_pose_matrix(base, dtype=dtype)
    lo_s, up_s = shape_pair_bounds(robot, lay, q, T_base, dtype)
    n_open = jnp.zeros((), dtype)
    if budget:
        w = World(robot, q, base)
        thr_s = jnp.take(thr, i32(robot.shape_pair_owner))
        open_s = (lo_s < thr_s) & (up_s >= thr_s)
        start = 0
        for grp in robot.groups:
            G = len(grp)
            sl = slice(start, start + G)
            start += G
            if grp.kind_a in CLOSED_FORM_KINDS and grp.kind_b in CLOSED_FORM_KINDS:
                continue
            k = min(budget, G)
            key = jnp.where(open_s[sl], lo_s[sl] - thr_s[sl], jnp.inf)
            _, top = lax.top_k(-key, k)
            cfg = jnp.zeros((k,), jnp.int32)
            ia, ib = jnp.asarray(grp.ia, jnp.int32), jnp.asarray(grp.ib, jnp.int32)
            sa = w.gather_shapes(grp.kind_a, w.gather_fields(grp.kind_a), cfg, ia[top])
            sb = w.gather_shapes(grp.kind_b, w.gather_fields(grp.kind_b), cfg, ib[top])
            d = signed_distance(sa, sb)
            valid = jnp.isfinite(key[top])
            gi = sl.start + top
            lo_s = lo_s.at[gi].set(jnp.where(valid, d, lo_s[gi]))
            up_s = up_s.at[gi].set(jnp.where(valid, d, up_s[gi]))
            n_open = n_open + (jnp.sum(open_s[sl]) - jnp.sum(valid)).astype(dtype)
    both = jnp.concatenate([jnp.stack([lo_s, up_s]), jnp.full((2, 1), jnp.inf, dtype)], axis=1)
    per_pair = jnp.min(jnp.take(both, i32(robot.pair_gather), axis=1), axis=-1)  # (2, P)
    margins = per_pair - thr[None, :]
    margins = jnp.where(jnp.isnan(margins), -jnp.inf, margins)
    P = margins.shape[1]
    lo_lim = jnp.asarray(robot.q_lower, dtype)
    hi_lim = jnp.asarray(robot.q_upper, dtype)
    lim = jnp.minimum(q - lo_lim, hi_lim - q)
    lim = jnp.where(jnp.isnan(lim), -jnp.inf, lim)
    inputs = jnp.concatenate([q, base.reshape(-1)])
    fin = jnp.where(jnp.isfinite(inputs), 0.0, -jnp.inf).astype(dtype)
    N = max(P, lim.shape[0], fin.shape[0])

    def row(x):
        return jnp.concatenate([x, jnp.full((N - x.shape[0],), jnp.inf, dtype)])

    rows = jnp.stack([row(margins[0]), row(margins[1]), row(lim), row(fin)])
    mins = jnp.min(rows, axis=1)
    args = jnp.argmin(rows, axis=1).astype(dtype)
    return jnp.concatenate([mins, args, n_open[None], margins[0], margins[1]])


class Verdict(NamedTuple):
    """:func:`read` of a :func:`decide_fn` vector (host Python values)."""

    how: int  # SAFE, ABORT, OPEN or NON_FINITE
    abort: bool
    pair: int
    lower: float  # certified bounds of the deciding pair's distance - threshold
    upper: float
    within_limits: bool


def read(out, P: int) -> Verdict:
    """The decision from :func:`decide_fn`'s vector: non-finite input or bounds abort; else some
    pair's upper bound below its threshold aborts (that pair decides); else every lower bound at or
    above its threshold is safe (the pair of least margin decides); else the step is open
    (``OPEN``, ``abort`` True: the caller must decide another way or abort). ``out`` a list."""
    lo, up, lim, fin, a_lo, a_up = out[0], out[1], out[2], out[3], out[4], out[5]
    within = lim >= 0
    if fin < 0 or lo == -np.inf:
        pair = int(a_lo)
        return Verdict(NON_FINITE, True, pair, lo, out[9 + P + pair], within)
    if up < 0:
        pair = int(a_up)
        return Verdict(ABORT, True, pair, out[9 + pair], up, within)
    pair = int(a_lo)
    if lo >= 0:
        return Verdict(SAFE, False, pair, lo, out[9 + P + pair], within)
    return Verdict(OPEN, True, pair, lo, out[9 + P + pair], within)


_STEPS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def step_function(robot: Robot, budget: int):
    """``jax.jit`` of :func:`decide_fn` ``(q, base, thr)`` for ``robot`` (closed over, with its
    :class:`Layout`), one per robot object and budget, shared by its monitors.

    A closure rather than an ahead-of-time ``Compiled`` object: a ``jax.jit`` call with array
    arguments only takes JAX's C++ dispatch path, a few microseconds faster per call. The caller
    compiles it by calling it once with the argument kinds it will pass (see
    :class:`jaxcollide.monitor.Monitor`), after which no call traces or compiles."""
    per = _STEPS.setdefault(robot, {})
    if budget not in per:
        ref = weakref.ref(robot)  # a strong reference in the value would keep the key alive
        lay = Layout(robot)

        def step(q, base, thr):
            return decide_fn(ref(), lay, budget, q, base, thr)

        per[budget] = jax.jit(step, compiler_options=forward_options())
    return per[budget]


# A single configuration's decision closer than this to a threshold (metres, per float dtype) is
# left to the caller's exact path: that path's values differ from the distance by its kernels'
# float error (tests/test_cylinder.py's floors: 1e-4 m in float32, 1e-6 m in float64) and, in
# float32, its certificates' tolerance (1e-5 m); outside the band the certified bounds and the
# exact path decide alike.
AGREEMENT_BAND = {np.dtype(np.float32): 2e-4, np.dtype(np.float64): 2e-6}

_IDENTITY: dict = {}
_BOOLS: dict = {}
_THRESHOLDS: dict = {}  # (dtype, bytes) -> the thresholds on the device (a few, kept)
_F32, _F64 = np.dtype(np.float32), np.dtype(np.float64)


def call_dtype(q: np.ndarray):
    """The float dtype a jitted call computes ``q`` in (float64 only with x64 on), or None for
    another dtype (not this path's)."""
    if q.dtype == _F32:
        return _F32
    if q.dtype == _F64:
        return _F64 if jax.config.jax_enable_x64 else _F32
    return None


def _device_thresholds(thr, dtype):
    """``thr (P,)`` as a device array of ``dtype``, kept for the next call with the same values
    (a host array costs a transfer per call)."""
    host = np.asarray(thr, dtype)
    key = (dtype, host.tobytes())
    out = _THRESHOLDS.get(key)
    if out is None:
        if len(_THRESHOLDS) >= 16:
            _THRESHOLDS.clear()
        out = _THRESHOLDS[key] = jnp.asarray(host)
    return out


def below_threshold_one(robot: Robot, q: np.ndarray, thr) -> Array | None:
    """:func:`jaxcollide.check.below_threshold` of one concrete configuration ``q (dof,)`` (base
    pose at the identity) against ``thr (P,)`` by the monitor's path: the compiled host step's
    certified bounds (:mod:`jaxcollide.realtime_host`), then the exact kernels on the budget. None
    (the caller then runs its own path) where more shape pairs straddle than the budget holds,
    where the deciding margin is within :data:`AGREEMENT_BAND` of its threshold, and for a ``q``
    that is not float32 or float64. Non-finite input: True (fail-safe). Returns a 0-d device bool
    (one of two kept on the device: no transfer)."""
    dtype = call_dtype(q)
    if dtype is None or not robot.groups:
        return None
    q = np.asarray(q, dtype)
    if not _BOOLS:
        _BOOLS.update({True: jnp.asarray(True), False: jnp.asarray(False)})
    band = AGREEMENT_BAND[dtype]
    P = len(robot.pairs)
    v = read(realtime_host.host_step(robot).decide(q, None, np.asarray(thr, np.float64)), P)
    if v.how == OPEN:  # the exact kernels on the straddling shape pairs
        base = _IDENTITY.get(dtype)
        if base is None:
            base = _IDENTITY[dtype] = jnp.asarray([0, 0, 0, 1, 0, 0, 0], dtype)
        thr_dev = _device_thresholds(thr, dtype)
        v = read(np.asarray(step_function(robot, BUDGET)(q, base, thr_dev)).tolist(), P)
    if v.how == NON_FINITE:  # fail-safe, as the monitor (NaN or inf anywhere in q)
        return _BOOLS[True]
    if v.how == ABORT:
        return _BOOLS[True] if v.upper <= -band else None
    if v.how == SAFE:
        return _BOOLS[False] if v.lower >= band else None
    return None


REFINE_TOL = 1e-9
"""Metres: how close the host step's bounds must come for a single configuration's distance."""


def _separated_distances(robot: Robot, q: np.ndarray, minimum: bool):
    """The host step's bounds of one finite ``q (dof,)`` refined to :data:`REFINE_TOL`
    (``minimum``: only the shape pairs that may be the closest) as body-pair ``(lower, upper)``
    ``(P,)``, or None for a ``q`` that is not float32/float64 or not finite."""
    if call_dtype(q) is None or not robot.groups or not np.isfinite(q).all():
        return None
    lo, up, _ = realtime_host.host_step(robot).pair_bounds(q, tol=REFINE_TOL, minimum=minimum)
    return lo, up


def min_distance_one(robot: Robot, q: np.ndarray) -> Array | None:
    """:func:`jaxcollide.check.min_distance` of one concrete configuration ``q (dof,)`` (base pose
    at the identity) from the host step's bounds: the certified lower bound of the closest pair,
    within :data:`REFINE_TOL` of its distance. None (the caller runs its own path) where the
    bounds do not meet (a penetrating cylinder or box pair closest, or too slow a convergence),
    for a non-finite ``q`` and for one not float32 or float64."""
    b = _separated_distances(robot, q, minimum=True)
    if b is None:
        return None
    lo, up = b
    if up.min() - lo.min() > REFINE_TOL:
        return None
    return jnp.asarray(np.asarray(lo.min(), call_dtype(q)))  # a NumPy scalar: the faster put


def pair_distances_one(robot: Robot, q: np.ndarray) -> np.ndarray | None:
    """Every checked body pair's signed distance ``(P,)`` (float64 NumPy) at one concrete
    configuration ``q (dof,)`` (base pose at the identity) from the host step's bounds refined on
    every shape pair: each the certified lower bound, within :data:`REFINE_TOL` of the distance.
    None where some pair's bounds do not meet (penetrating cylinders or boxes, or too slow a
    convergence), for a non-finite ``q`` and for one not float32 or float64."""
    b = _separated_distances(robot, q, minimum=False)
    if b is None:
        return None
    lo, up = b
    if np.max(up - lo) > REFINE_TOL:
        return None
    return lo
