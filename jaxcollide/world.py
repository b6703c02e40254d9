"""Shapes placed for checking: a robot's shapes moved by forward kinematics, ready for the kernels.

The paper's s1 for a batch of configurations. :class:`World` places every shape of a
:class:`~jaxcollide.robot.Robot` at ``q`` and the base pose, kind by kind, and hands the checks
(:mod:`jaxcollide.check`) and the bounds (:mod:`jaxcollide.bounds`) what they need: batched shapes
for a kind group's static pairs, per-configuration gathers for the bound-first loop, and
structure-of-arrays coordinates for the closed-form bounds. Coordinates stay FK "entries" (Python
floats where static, batch arrays otherwise; see :mod:`jaxcollide.kinematics`) until a consumer
asks for arrays, so static zeros and ones cost nothing.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxcollide.geometry.distance import signed_distance
from jaxcollide.kinematics import (
    apply_entries,
    compose_entries,
    constant_entries,
    fk_entries,
    fk_frame_entries,
    materialise_entry,
    prepare,
)
from jaxcollide.robot import SHAPE_CLASSES, SHAPE_FIELDS, KindGroup, Robot

Array = jax.Array

STATIC_FIELDS = ("radius", "half_extents")
"""Shape fields that are the same in every configuration (not moved by the kinematics)."""


def i32(idx) -> Array:
    """A static index as an int32 device array, for ``jnp.take``: indexing with a NumPy array
    (``x[..., np_idx]``) mixed int32 and int64 and raised after ``jax_enable_x64`` was switched on
    mid-process (inside custom_jvp and in eager calls)."""
    return jnp.asarray(np.asarray(idx, np.int32))


class World:
    """Every shape of ``robot`` at ``q`` and ``base_pose``, placed in the robot's BASE frame, per
    kind: lists (one item per shape) of entry triples.

    Self-collision distances do not depend on the base pose, so the robot's own shapes are placed
    by forward kinematics from the base (the base pose never enters their coordinates, and a base
    far from the origin costs them no precision). Only world obstacles (bodies on the ``"world"``
    frame) are moved, into the base frame: ``R^T (p - t)`` for the base pose ``(R, t)``, with the
    obstacle's float64 coordinates split into a float32 part and its remainder so that ``p - t`` is
    as exact as ``t`` itself. Signed distances are the same in any frame. A non-finite base pose
    makes every coordinate NaN (fail-safe: NaN in, NaN out), even where it does not enter.

    With ``materialise`` the frames come from :func:`jaxcollide.kinematics.fk_frame_entries`, one
    array per frame: the same products, computed once per frame instead of once per consumer
    (equal to float32 rounding; what a large batch wants).

    Attributes:
      batch: the common batch shape of ``q`` and the base pose.
      dtype: the float dtype of the computation (that of ``q``).
      points: ``{kind: {field: [entries per shape]}}`` for the moving fields, base frame.
      static: ``robot.shape_stacks`` (the fields that do not move: radii, half extents).
    """

    def __init__(self, robot: Robot, q: Any, base_pose: Any, materialise: bool = False):
        kin = robot.kinematics
        q, T_base, batch = prepare(kin, q, base_pose)
        self.batch, self.dtype = batch, q.dtype
        if T_base is not None:
            finite = jnp.all(jnp.isfinite(T_base), axis=(-2, -1))
            q = q + jnp.where(finite, 0.0, jnp.nan).astype(q.dtype)[..., None]
            R = [[T_base[..., i, j] for j in range(3)] for i in range(3)]
            t = [T_base[..., i, 3] for i in range(3)]
        # Frame 0 is the world: the identity without a base pose, else placed by place/turn below.
        frames = fk_frame_entries(kin, q) if materialise else fk_entries(kin, q, None)
        Ts = [constant_entries(np.eye(4)), *frames]

        def place(f, p):
            if f != 0 or T_base is None:  # without a base pose, the base is the world frame
                return apply_entries(Ts[f], p)
            # R^T (p - t), with p = hi + lo and hi - t exact for t near hi. The barrier keeps XLA
            # from folding hi + lo into one constant (which would round p again).
            hi = np.asarray(p, self.dtype)
            lo = np.asarray(p, np.float64) - hi.astype(np.float64)
            near = lax.optimization_barrier([float(hi[c]) - t[c] for c in range(3)])
            d = [near[c] + float(lo[c]) for c in range(3)]
            return [R[0][c] * d[0] + R[1][c] * d[1] + R[2][c] * d[2] for c in range(3)]

        def turn(f, Rl):
            Rl = np.asarray(Rl).tolist()
            if f != 0 or T_base is None:
                return compose_entries(Ts[f], (Rl, [0.0, 0.0, 0.0]))[0]
            Rt = [[R[j][i] for j in range(3)] for i in range(3)]  # R^T
            return compose_entries((Rt, [0.0, 0.0, 0.0]), (Rl, [0.0, 0.0, 0.0]))[0]

        self.points: dict[str, dict[str, list]] = {}
        for kind, st in robot.shape_stacks.items():
            fr = st["frame"]
            fields = ("p0", "p1") if kind in ("cylinder", "capsule") else ("center",)
            pts = {f: [place(int(k), p) for k, p in zip(fr, st[f], strict=True)] for f in fields}
            if kind == "box":
                pts["rotation"] = [
                    turn(int(k), Rl) for k, Rl in zip(fr, st["rotation"], strict=True)
                ]
            self.points[kind] = pts
        self.static = robot.shape_stacks
        self._gathered: dict[str, dict[str, Array]] = {}  # see gather_fields

    @property
    def size(self) -> int:
        """The number of configurations (the batch flattened)."""
        return math.prod(self.batch)

    def flat(self, x: Array) -> Array:
        """``x (*batch, ...)`` with the batch flattened: ``(B, ...)``."""
        return x.reshape((self.size, *x.shape[len(self.batch) :]))

    def mat(self, e) -> Array:
        """An entry as a ``batch``-shaped array."""
        return materialise_entry(e, self.batch, self.dtype)

    def coord(self, kind: str, field: str, idx: np.ndarray, c: int) -> Array:
        """``(*batch, len(idx))`` coordinate ``c`` of ``field`` of the shapes ``idx``. Pairs trail:
        the bounds built from these are ``(*batch, G)`` as their consumers want them (computed
        ``(G, *batch)`` and transposed, XLA's CPU backend laid the whole bound computation out
        transposed, at twice the cost)."""
        return jnp.stack([self.mat(self.points[kind][field][i][c]) for i in idx], -1)

    def aos(self, kind: str, field: str) -> Array:
        """``(*batch, N, 3)`` (or ``(*batch, N, 3, 3)`` for rotations) for all shapes of ``kind``."""
        items = self.points[kind][field]
        if field == "rotation":
            return jnp.stack(
                [
                    jnp.stack([jnp.stack([self.mat(e) for e in row], -1) for row in R], -2)
                    for R in items
                ],
                -3,
            )
        return jnp.stack([jnp.stack([self.mat(e) for e in p], -1) for p in items], -2)

    def gather_fields(self, kind: str) -> dict:
        """The world coordinates of every shape of ``kind`` as ``(B, N, ...)`` arrays (the batch
        flattened), one per moving field: what :meth:`gather_shapes` picks items from. Built
        once per world and kind (the certificates and the bound-first loop of a cylinder group,
        and both sides of it, share them)."""
        if kind not in self._gathered:
            aos = {f: self.aos(kind, f) for f in SHAPE_FIELDS[kind] if f not in STATIC_FIELDS}
            self._gathered[kind] = {f: self.flat(x) for f, x in aos.items()}
        return self._gathered[kind]

    def gather_shapes(self, kind: str, fields: dict, cfg: Array, sidx: Array):
        """The shapes ``sidx (C,)`` of ``kind`` in the configurations ``cfg (C,)`` (indices into
        the flattened batch) as one batched shape. ``fields`` is :meth:`gather_fields` of the
        kind, taken by the caller outside any loop that calls this (so that the loop body closes
        over the arrays instead of building them)."""
        out = []
        for f in SHAPE_FIELDS[kind]:
            if f in STATIC_FIELDS:
                out.append(jnp.asarray(self.static[kind][f], self.dtype)[sidx])
            else:
                out.append(fields[f][cfg, sidx])
        return SHAPE_CLASSES[kind].tree_unflatten(None, tuple(out))

    def shapes(self, kind: str, idx: Array | np.ndarray, dynamic: bool):
        """The shapes ``idx`` of ``kind`` as one batched shape: static ``idx (G,)`` or per-config
        ``idx (*batch, k)``."""
        out = []
        for f in SHAPE_FIELDS[kind]:
            if f in STATIC_FIELDS and not dynamic:
                x = jnp.asarray(np.asarray(self.static[kind][f])[np.asarray(idx)], self.dtype)
            elif f in STATIC_FIELDS:
                x = jnp.asarray(self.static[kind][f], self.dtype)[idx]
            elif dynamic:
                x = self.aos(kind, f)
                extra = (None,) * (x.ndim - len(self.batch) - 1)
                x = jnp.take_along_axis(x, idx[(..., *extra)], axis=len(self.batch))
            else:
                x = jnp.take(self.aos(kind, f), i32(idx), axis=len(self.batch))
            out.append(x)
        return SHAPE_CLASSES[kind].tree_unflatten(None, tuple(out))

    def segments(self, kind: str, idx: np.ndarray):
        """An enclosing capsule of each shape ``idx`` as SoA coordinates ``(p0 xyz, p1 xyz, radius)``,
        each ``(*batch, len(idx))``: a cylinder's own capsule (same segment and radius contains
        it), a box's bounding sphere."""
        st = self.static[kind]
        if kind in ("cylinder", "capsule"):
            p0 = [self.coord(kind, "p0", idx, c) for c in range(3)]
            p1 = [self.coord(kind, "p1", idx, c) for c in range(3)]
            r = st["radius"][idx]
        else:
            p0 = [self.coord(kind, "center", idx, c) for c in range(3)]
            p1 = p0
            r = (
                st["radius"][idx]
                if kind == "sphere"
                else np.linalg.norm(st["half_extents"][idx], axis=-1)
            )
        return p0, p1, jnp.broadcast_to(jnp.asarray(r, self.dtype), (*self.batch, len(idx)))

    def box_soa(self, idx: np.ndarray):
        """The boxes ``idx`` as SoA coordinates ``(centre xyz, R, half_extents)``: the centre and
        the rotation entries ``R[i][k]`` (column ``k`` is box axis ``k`` in the base frame) each
        ``(*batch, len(idx))``, the half extents ``(len(idx), 3)``."""
        c = [self.coord("box", "center", idx, k) for k in range(3)]
        rot = self.points["box"]["rotation"]
        R = [
            [jnp.stack([self.mat(rot[s][i][k]) for s in idx], -1) for k in range(3)]
            for i in range(3)
        ]
        e = jnp.asarray(np.asarray(self.static["box"]["half_extents"])[np.asarray(idx)], self.dtype)
        return c, R, e

    def group_distances(self, grp: KindGroup) -> Array:
        """``(*batch, G)`` exact distances of every shape pair of a kind group: one vmapped
        kernel."""
        a = self.shapes(grp.kind_a, grp.ia, dynamic=False)
        b = self.shapes(grp.kind_b, grp.ib, dynamic=False)
        return signed_distance(a, b)


def body_pair_values(d: Array, robot: Robot) -> Array:
    """``(..., P, K)``: the shape-pair values ``d (..., S + 1)`` of each body pair (the groups'
    values concatenated in ``robot.groups`` order, then the padding slot ``S``, which must hold
    +inf); their minimum over the last axis is the body pair's value."""
    return jnp.take(d, i32(robot.pair_gather), axis=-1)
