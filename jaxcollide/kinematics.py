"""Joint trees, Denavit–Hartenberg constructors, floating base and forward kinematics.

A :class:`Kinematics` is a tree of named frames joined by :class:`Joint` s, the same structure a URDF
describes. Joint ``j`` places its child frame relative to its parent frame as

    T_parent_child(q) = origin_j @ M_j(q_j + offset_j)

where ``origin_j`` is a fixed 4x4 transform and ``M_j`` is a rotation about ``axis_j`` (revolute,
continuous), a translation along ``axis_j`` (prismatic) or the identity (fixed); ``axis_j`` is expressed
in the joint frame (after ``origin_j``), so the joint axis passes through the origin of
``T_parent_child``'s frame. The root frame is the *base*; its pose in the world is an FK input
(floating base): ``(..., 7)`` as ``[x, y, z, qw, qx, qy, qz]`` (unit quaternion) or ``(..., 4, 4)``.

All structure (names, parents, joint types, origins, axes) is static NumPy/Python data built once;
only ``q`` and the base pose are traced, so :func:`fk` works under ``jit``, ``vmap`` and ``grad``.
Units: metres and radians. Rotation matrices map local to world (frame) coordinates.

Standard DH rows (``T_{i-1,i} = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)``) and modified (Craig) rows
(``T_{i-1,i} = Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i) Tz(d_i)``), with ``θ_i = q_i + offset_i``, are built
by :func:`from_dh`. A standard-DH joint rotates *before* its fixed part, so each standard row gives
two frames: ``"{O_{i-1}}_{q_i}"`` (frame ``O_{i-1}`` turned by joint ``i``, origin at ``O_{i-1}``,
z along the joint axis) and ``O_i`` (a fixed child of it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxcollide.geometry import vec3 as v3

Array = jax.Array

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
# Rigid transforms and rotations must be orthonormal to this tolerance (float32 input round-off).
_ORTHO_TOL = 1e-4
# Base-pose quaternions must have unit norm to this tolerance (they are normalised after the check).
_QUAT_TOL = 1e-4

# What a model may hold. Far beyond any real manipulator, so that a typo or a unit mistake (a
# value in millimetres, 1e300) is an error at load time instead of a robot whose distances are
# meaningless: float32 resolves a millimetre only within about 1e4 m, and sin/cos of angles past
# 1e4 rad keep few correct digits.
MAX_LENGTH = 1e4
"""Largest length or coordinate of a robot (metres): link offsets, shape sizes and positions in
robot frames, prismatic limits."""
MAX_WORLD_COORDINATE = 1e9
"""Largest coordinate of a world obstacle (metres; the world frame may be far from the robot)."""
MAX_ANGLE = 1e4
"""Largest angle (radians): joint offsets, position limits, rotations."""
MAX_VELOCITY = 1e4
"""Largest finite velocity limit (radians or metres per second)."""
MAX_SHAPE_PAIRS = 100_000
"""Most shape pairs a loaded robot may check per configuration. A real manipulator checks a few
hundred to a few thousand; above this the first computation would take minutes and gigabytes
(every pair is evaluated for every configuration of a batch)."""


def _float(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a number, got {value!r}") from err
    if math.isnan(v):
        raise ValueError(f"{name}: is NaN")
    return v


def check_number(
    name: str, value: Any, limit: float, *, positive: bool = False, infinite: bool = False
) -> float:
    """``value`` as a float after checking it: a number (not a bool), not NaN, ``|value| <=
    limit`` (``±inf`` allowed only when ``infinite``), and ``> 0`` when ``positive``. ValueError
    naming ``name`` and the value otherwise."""
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if math.isnan(v):
        raise ValueError(f"{name}: is NaN (expected a number)")
    if positive and not v > 0:
        raise ValueError(f"{name}: must be > 0, got {v!r}")
    if math.isinf(v):
        if not infinite:
            raise ValueError(f"{name}: must be finite, got {v!r}")
    elif abs(v) > limit:
        raise ValueError(f"{name}: {v!r} is beyond the largest allowed magnitude {limit:g}")
    return v


def check_rigid(name: str, T: Any) -> np.ndarray:
    """Return ``T`` as a float64 ``(4, 4)`` array after checking it is a rigid transform."""
    try:
        T = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a 4x4 array of numbers") from err
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name}: not finite")
    R = T[:3, :3]
    if (
        np.max(np.abs(R.T @ R - np.eye(3))) > _ORTHO_TOL
        or np.linalg.det(R) < 0
        or np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])) > 0
    ):
        raise ValueError(
            f"{name}: not a rigid transform (R^T R != I, det(R) < 0 or last row != 0001)"
        )
    return T


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to a 3x3 rotation: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_matrix` (roll, pitch, yaw in radians; pitch in [-π/2, π/2])."""
    R = np.asarray(R, np.float64)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put the whole rotation into roll
        return np.array([math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0])
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def transform(xyz: Sequence[float] = (0.0, 0.0, 0.0), rpy: Sequence[float] = (0.0, 0.0, 0.0)):
    """A 4x4 transform from a translation and URDF roll-pitch-yaw angles (radians)."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = np.asarray(xyz, np.float64)
    return T


@dataclass(frozen=True, eq=False)
class Joint:
    """One joint of the tree. Units: metres, radians, radians (or metres) per second.

    Args:
      name: joint name (unique).
      type: ``"revolute"``, ``"continuous"`` (revolute without position limits), ``"prismatic"`` or
        ``"fixed"``.
      parent: name of the parent frame.
      child: name of the frame this joint creates (unique).
      origin: ``(4, 4)`` fixed transform ``T_parent_joint`` applied before the joint motion.
      axis: ``(3,)`` joint axis in the joint frame (normalised here); unused for fixed joints.
      offset: added to the joint variable before the motion (``θ = q + offset``).
      lower, upper: position limits of ``q`` (not of ``q + offset``); ±inf when unlimited.
      velocity: velocity limit ``|dq/dt|`` (> 0; inf when unknown).
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray = field(default_factory=lambda: np.eye(4))
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    offset: float = 0.0
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf

    def __post_init__(self):
        where = f"joint {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"joint name: expected a non-empty string, got {self.name!r}")
        if self.type not in JOINT_TYPES:
            raise ValueError(
                f"{where}: unknown joint type {self.type!r} (expected one of {JOINT_TYPES})"
            )
        for attr in ("parent", "child"):
            v = getattr(self, attr)
            if not isinstance(v, str) or not v:
                raise ValueError(f"{where}: {attr} must be a non-empty frame name, got {v!r}")
        if self.parent == self.child:
            raise ValueError(f"{where}: parent and child are the same frame {self.parent!r}")
        set_ = object.__setattr__
        set_(self, "origin", check_rigid(f"{where}: origin", self.origin))
        if np.max(np.abs(self.origin[:3, 3])) > MAX_LENGTH:
            raise ValueError(
                f"{where}: origin translation {self.origin[:3, 3].tolist()} is beyond "
                f"{MAX_LENGTH:g} m"
            )
        axis = np.asarray(self.axis, dtype=np.float64)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)):
            raise ValueError(f"{where}: axis must be 3 finite numbers, got {self.axis!r}")
        n = np.linalg.norm(axis)
        if self.type != "fixed" and n < 1e-9:
            raise ValueError(f"{where}: axis has zero length")
        set_(self, "axis", axis / n if n > 0 else np.array([0.0, 0.0, 1.0]))
        span = MAX_LENGTH if self.type == "prismatic" else MAX_ANGLE
        set_(self, "offset", check_number(f"{where}: offset", self.offset, span))
        lower = check_number(f"{where}: lower", self.lower, span, infinite=True)
        upper = check_number(f"{where}: upper", self.upper, span, infinite=True)
        if self.type == "continuous" and (math.isfinite(lower) or math.isfinite(upper)):
            raise ValueError(f"{where}: a continuous joint has no position limits")
        if lower > upper:
            raise ValueError(f"{where}: lower limit {lower} > upper limit {upper}")
        if lower == upper and math.isinf(lower):
            raise ValueError(f"{where}: both limits are {lower} (no position is allowed)")
        set_(self, "lower", lower)
        set_(self, "upper", upper)
        velocity = _float(f"{where}: velocity", self.velocity)
        if velocity <= 0:
            raise ValueError(f"{where}: velocity limit must be > 0, got {velocity}")
        check_number(f"{where}: velocity", velocity, MAX_VELOCITY, infinite=True)
        set_(self, "velocity", velocity)

    @property
    def movable(self) -> bool:
        """True for revolute, continuous and prismatic joints (those with an entry in ``q``)."""
        return self.type != "fixed"


class Kinematics:
    """A tree of frames joined by joints; static structure, built once (see the module docstring).

    Args:
      joints: the joints, in any order; each creates one child frame.
      base: name of the root frame (the floating base). Every joint's parent must be the base or
        another joint's child, and the tree must be connected with no loops.
      dh: optional record of the DH table this tree was built from (kept for saving).

    Attributes:
      frame_names: ``(F,)`` frame names; index 0 is the base, then joint children in tree order.
      joints: the joints in tree order (parents before children); joint ``k`` creates frame ``k + 1``.
      joint_names: names of the movable joints, in the order of ``q``.
      dof: number of movable joints (length of ``q``).
      frame_parent: ``(F,)`` parent frame index (-1 for the base).
      q_lower, q_upper, velocity_limits: ``(dof,)`` float64 limits.
    """

    def __init__(self, joints: Sequence[Joint], base: str = "base", dh: dict | None = None):
        if not isinstance(base, str) or not base:
            raise ValueError(f"base: expected a non-empty frame name, got {base!r}")
        joints = list(joints)
        names = [j.name for j in joints]
        for n in names:
            if names.count(n) > 1:
                raise ValueError(f"joint {n!r}: duplicate joint name")
        by_child: dict[str, Joint] = {}
        for j in joints:
            if not isinstance(j, Joint):
                raise ValueError(f"joints: expected Joint objects, got {type(j).__name__}")
            if j.child == base:
                raise ValueError(f"joint {j.name!r}: child is the base frame {base!r}")
            if j.child in by_child:
                raise ValueError(
                    f"joint {j.name!r}: frame {j.child!r} is already the child of joint "
                    f"{by_child[j.child].name!r}"
                )
            by_child[j.child] = j
        # Order parents before children (breadth-first from the base); anything left over is either
        # attached to an unknown frame or part of a loop.
        ordered: list[Joint] = []
        frames = [base]
        known = {base}
        frontier = [base]
        children: dict[str, list[Joint]] = {}
        for j in joints:
            children.setdefault(j.parent, []).append(j)
        while frontier:
            nxt = []
            for f in frontier:
                for j in children.get(f, []):
                    ordered.append(j)
                    frames.append(j.child)
                    known.add(j.child)
                    nxt.append(j.child)
            frontier = nxt
        for j in joints:
            if j.child not in known:
                if j.parent not in by_child and j.parent != base:
                    raise ValueError(f"joint {j.name!r}: unknown parent frame {j.parent!r}")
                raise ValueError(
                    f"joint {j.name!r}: part of a loop (not connected to base {base!r})"
                )
        self.base = base
        self.joints: tuple[Joint, ...] = tuple(ordered)
        self.frame_names: tuple[str, ...] = tuple(frames)
        self._frame_index = {n: i for i, n in enumerate(frames)}
        self.frame_parent = np.array(
            [-1] + [self._frame_index[j.parent] for j in ordered], np.int64
        )
        # Movable joints keep the order the caller gave (that is the order of q).
        movable = [j for j in joints if j.movable]
        self.joint_names: tuple[str, ...] = tuple(j.name for j in movable)
        self.dof = len(movable)
        qi = {j.name: i for i, j in enumerate(movable)}
        self.joint_q_index = np.array([qi.get(j.name, -1) for j in ordered], np.int64)
        self.q_lower = np.array([j.lower for j in movable], np.float64)
        self.q_upper = np.array([j.upper for j in movable], np.float64)
        self.velocity_limits = np.array([j.velocity for j in movable], np.float64)
        self.dh = dh
        # Stacked static data for the vectorised joint motions.
        self._origins = np.stack([j.origin for j in ordered]) if ordered else np.zeros((0, 4, 4))
        self._axes = np.stack([j.axis for j in ordered]) if ordered else np.zeros((0, 3))
        self._offsets = np.array([j.offset for j in ordered], np.float64)
        self._kind = np.array([JOINT_TYPES.index(j.type) for j in ordered], np.int64)

    def __repr__(self) -> str:
        return f"Kinematics(dof={self.dof}, frames={len(self.frame_names)}, base={self.base!r})"

    def frame_index(self, name: str) -> int:
        """Index of frame ``name`` in :attr:`frame_names`; ValueError naming it if unknown."""
        try:
            return self._frame_index[name]
        except KeyError:
            raise ValueError(f"unknown frame {name!r}") from None

    def joint(self, name: str) -> Joint:
        """The joint called ``name``; ValueError naming it if unknown."""
        for j in self.joints:
            if j.name == name:
                return j
        raise ValueError(f"unknown joint {name!r}")

    def path_to_base(self, frame: str) -> list[int]:
        """Indices (into :attr:`joints`) of the joints from ``frame`` up to the base, child first."""
        i = self.frame_index(frame)
        out = []
        while i > 0:
            out.append(i - 1)
            i = int(self.frame_parent[i])
        return out

    def joints_between(self, frame_a: str, frame_b: str) -> list[str]:
        """Names of the movable joints on the tree path between two frames (in ``q`` order)."""
        pa, pb = set(self.path_to_base(frame_a)), set(self.path_to_base(frame_b))
        on_path = pa ^ pb  # joints above the common ancestor appear in both paths and cancel
        names = {self.joints[k].name for k in on_path if self.joints[k].movable}
        return [n for n in self.joint_names if n in names]

    def rigid_group(self) -> np.ndarray:
        """``(F,)`` id of the rigid body each frame belongs to (frames joined only by fixed joints
        share an id; the id is the index of the group's top frame)."""
        group = np.zeros(len(self.frame_names), np.int64)
        for k, j in enumerate(self.joints):
            group[k + 1] = group[self.frame_parent[k + 1]] if not j.movable else k + 1
        return group

    def fixed_transform(self, frame_from: str, frame_to: str) -> np.ndarray:
        """``T_from_to`` between two frames of the same rigid group (float64 NumPy)."""
        g = self.rigid_group()
        a, b = self.frame_index(frame_from), self.frame_index(frame_to)
        if g[a] != g[b]:
            raise ValueError(
                f"frames {frame_from!r} and {frame_to!r} are not rigidly attached (a movable joint "
                "lies between them)"
            )
        T = [np.eye(4) for _ in self.frame_names]
        for k, j in enumerate(self.joints):
            f = k + 1
            if j.movable:
                T[f] = np.eye(4)
            else:
                T[f] = T[self.frame_parent[f]] @ j.origin
        return np.linalg.inv(T[a]) @ T[b]


def count_shape_pairs(
    kin: Kinematics,
    body_frames: Sequence[str],
    shape_counts: Sequence[int],
    exclude: Iterable[tuple[int, int]] = (),
) -> int:
    """How many shape pairs a :class:`jaxcollide.robot.Robot` with these bodies checks, counted
    without listing them (a loader refuses a robot above :data:`MAX_SHAPE_PAIRS` before building
    it).

    The Robot's pair rule: body ``i`` and body ``j`` are not checked when their frames are in the
    same rigid group (``"world"`` is one group), when one group hangs from the other by one movable
    joint, or when ``(i, j)`` is in ``exclude`` (body indices); every other body pair checks
    ``shape_counts[i] * shape_counts[j]`` shape pairs.
    """
    rg = kin.rigid_group()
    parent_group = {
        int(rg[k]): int(rg[kin.frame_parent[k]]) for k in range(1, len(rg)) if rg[k] == k
    }
    group = np.array([-1 if f == "world" else rg[kin.frame_index(f)] for f in body_frames])
    s = np.asarray(shape_counts, np.int64)
    total = (int(s.sum()) ** 2 - int((s * s).sum())) // 2
    per_group: dict[int, list[int]] = {}
    for g, n in zip(group.tolist(), s.tolist(), strict=True):
        acc = per_group.setdefault(g, [0, 0])
        acc[0] += n
        acc[1] += n * n
    for g, (sg, qg) in per_group.items():
        total -= (sg * sg - qg) // 2
        pg = parent_group.get(g)
        if pg in per_group:
            total -= sg * per_group[pg][0]

    def adjacent(i, j):
        gi, gj = int(group[i]), int(group[j])
        return gi == gj or parent_group.get(gi) == gj or parent_group.get(gj) == gi

    for i, j in {(min(p), max(p)) for p in exclude if p[0] != p[1]}:
        if not adjacent(i, j):
            total -= int(s[i] * s[j])
    return total


# ----------------------------------------------------------------------------------------------
# DH constructors


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _tr(x=0.0, z=0.0):
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, z
    return T


DH_KEYS = ("d", "a", "alpha", "offset")


def from_dh(
    rows: Sequence[dict | Sequence[float]],
    convention: str = "standard",
    *,
    joint_names: Sequence[str] | None = None,
    frame_names: Sequence[str] | None = None,
    lower: Sequence[float] | None = None,
    upper: Sequence[float] | None = None,
    velocity: Sequence[float] | None = None,
    prismatic: Sequence[bool] | None = None,
) -> Kinematics:
    """Build a serial chain from DH rows (metres, radians).

    Args:
      rows: one row per joint, either a mapping with keys ``d, a, alpha`` and optional ``offset`` or a
        sequence ``(d, a, alpha[, offset])``. For ``convention="standard"`` row ``i`` holds
        ``d_i, a_i, α_i`` with ``T_{i-1,i} = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)``; for
        ``"modified"`` (Craig) it holds ``d_i, a_{i-1}, α_{i-1}`` with
        ``T_{i-1,i} = Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i) Tz(d_i)``. ``θ_i = q_i + offset_i``; a
        prismatic row moves ``d_i = d + q_i`` instead (``θ_i = offset_i``).
      joint_names: default ``q1..qn``. frame_names: ``n + 1`` names, default ``O0..On``
        (``O0`` is the base).
      lower, upper, velocity: per-joint limits (default unlimited / inf).
      prismatic: per-joint flags (default all revolute).

    Returns:
      a :class:`Kinematics` whose frames include ``O0..On``; standard DH adds the turned frames
      ``"{O_{i-1}}_{q_i}"`` (see the module docstring).

    Example:
      >>> kin = from_dh([(0.5, 0.0, 1.5707963), (0.0, 1.0, 0.0)])
      >>> kin.dof, kin.frame_names
      (2, ('O0', 'O0_q1', 'O1', 'O1_q2', 'O2'))
    """
    if convention not in ("standard", "modified"):
        raise ValueError(f"convention: expected 'standard' or 'modified', got {convention!r}")
    n = len(rows)
    joint_names = list(joint_names) if joint_names is not None else [f"q{i + 1}" for i in range(n)]
    frame_names = list(frame_names) if frame_names is not None else [f"O{i}" for i in range(n + 1)]
    if len(joint_names) != n:
        raise ValueError(f"joint_names: expected {n} names, got {len(joint_names)}")
    if len(frame_names) != n + 1:
        raise ValueError(f"frame_names: expected {n + 1} names, got {len(frame_names)}")

    def per_joint(name, seq, default):
        if seq is None:
            return [default] * n
        seq = list(seq)
        if len(seq) != n:
            raise ValueError(f"{name}: expected {n} values, got {len(seq)}")
        return seq

    lower = per_joint("lower", lower, -math.inf)
    upper = per_joint("upper", upper, math.inf)
    velocity = per_joint("velocity", velocity, math.inf)
    prismatic = per_joint("prismatic", prismatic, False)

    parsed = []
    for i, row in enumerate(rows):
        where = f"DH row {i + 1}"
        if isinstance(row, dict):
            unknown = set(row) - set(DH_KEYS)
            if unknown:
                raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
            missing = [k for k in ("d", "a", "alpha") if k not in row]
            if missing:
                raise ValueError(f"{where}: missing {missing}")
            vals = [row[k] for k in ("d", "a", "alpha")] + [row.get("offset", 0.0)]
        else:
            vals = list(row)
            if len(vals) not in (3, 4):
                raise ValueError(f"{where}: expected (d, a, alpha[, offset]), got {row!r}")
            vals = vals + [0.0] * (4 - len(vals))
        parsed.append([_float(f"{where}: {k}", v) for k, v in zip(DH_KEYS, vals, strict=True)])

    joints = []
    for i, (d, a, alpha, offset) in enumerate(parsed):
        jtype = "prismatic" if prismatic[i] else "revolute"
        if jtype == "revolute" and not (math.isfinite(lower[i]) or math.isfinite(upper[i])):
            jtype = "continuous"
        limits = dict(lower=lower[i], upper=upper[i], velocity=velocity[i])
        prev, cur = frame_names[i], frame_names[i + 1]
        # Prismatic rows slide along z by q; their θ is the constant offset (folded into the origin).
        if convention == "standard":
            turned = f"{prev}_{joint_names[i]}"
            if jtype == "prismatic":
                joints.append(
                    Joint(joint_names[i], jtype, prev, turned, _rz(offset) @ _tr(z=d), **limits)
                )
                joints.append(Joint(f"{turned}_fixed", "fixed", turned, cur, _tr(x=a) @ _rx(alpha)))
            else:
                joints.append(
                    Joint(joint_names[i], jtype, prev, turned, np.eye(4), offset=offset, **limits)
                )
                fixed = _tr(z=d) @ _tr(x=a) @ _rx(alpha)
                joints.append(Joint(f"{turned}_fixed", "fixed", turned, cur, fixed))
        else:
            if jtype == "prismatic":
                origin = _rx(alpha) @ _tr(x=a) @ _rz(offset) @ _tr(z=d)
                joints.append(Joint(joint_names[i], jtype, prev, cur, origin, **limits))
            else:
                origin = _rx(alpha) @ _tr(x=a) @ _tr(z=d)  # Tz(d) commutes with Rz(θ)
                joints.append(
                    Joint(joint_names[i], jtype, prev, cur, origin, offset=offset, **limits)
                )
    dh = dict(
        convention=convention,
        rows=[dict(zip(DH_KEYS, r, strict=True)) for r in parsed],
        joint_names=joint_names,
        frame_names=frame_names,
        prismatic=[bool(p) for p in prismatic],
    )
    return Kinematics(joints, base=frame_names[0], dh=dh)


# ----------------------------------------------------------------------------------------------
# Base pose and forward kinematics


def base_pose_matrix(base_pose: Any, dtype: Any = None) -> Array | None:
    """Convert a base pose to ``(..., 4, 4)`` (``T_world_base``).

    Accepts ``None`` (identity, returned as None), ``(..., 7)`` ``[x, y, z, qw, qx, qy, qz]`` with a
    unit quaternion, or ``(..., 4, 4)`` rigid transforms. Concrete input is validated (ValueError on a
    wrong shape, a non-unit quaternion or a non-rigid matrix); traced quaternions are normalised.
    NaN passes through (NaN in, NaN out).
    """
    if base_pose is None:
        return None
    concrete = not isinstance(base_pose, jax.core.Tracer)
    if concrete and not isinstance(base_pose, jax.Array):
        try:
            base_pose = np.asarray(base_pose, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError("base_pose: expected an array of numbers") from err
    shape = tuple(np.shape(base_pose))
    dtype = dtype if dtype is not None else jnp.result_type(float)
    if len(shape) >= 2 and shape[-2:] == (4, 4):
        if concrete:
            T = np.asarray(base_pose, np.float64)
            R = T[..., :3, :3]
            ok = np.isnan(T).any(axis=(-1, -2))
            err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
            bottom = np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1)
            bad = ~ok & ((err > _ORTHO_TOL) | (np.linalg.det(np.nan_to_num(R)) < 0) | (bottom > 0))
            if np.any(bad):
                raise ValueError("base_pose: a (4, 4) base pose is not a rigid transform")
        return jnp.asarray(base_pose, dtype=dtype)
    if len(shape) >= 1 and shape[-1] == 7:
        if concrete:
            quat = np.asarray(base_pose, np.float64)[..., 3:]
            norm = np.linalg.norm(quat, axis=-1)
            bad = np.abs(norm - 1.0) > _QUAT_TOL  # NaN compares False: passes through
            if np.any(bad):
                raise ValueError(
                    "base_pose: quaternion [qw, qx, qy, qz] must have unit norm, got norm "
                    f"{norm[bad].ravel()[0]!r}"
                )
        pose = jnp.asarray(base_pose, dtype=dtype)
        return pose_to_matrix(pose)
    raise ValueError(f"base_pose: expected shape (..., 7) or (..., 4, 4), got {shape}")


def pose_to_matrix(pose: Array) -> Array:
    """``(..., 7)`` ``[x, y, z, qw, qx, qy, qz]`` → ``(..., 4, 4)``; the quaternion is normalised."""
    t, quat = pose[..., :3], pose[..., 3:]
    # Normalise with a floor so a zero quaternion (invalid anyway) gives finite values, not NaN.
    quat = quat / jnp.sqrt(jnp.maximum(jnp.sum(quat * quat, axis=-1, keepdims=True), 1e-30))
    w, x, y, z = (quat[..., i] for i in range(4))
    R = jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    top = jnp.concatenate([R, t[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], pose.dtype), (*top.shape[:-2], 1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def float_dtype(*xs):
    """The result dtype of ``xs``, or the default float dtype if that is not a float."""
    dt = jnp.result_type(*xs)
    return dt if jnp.issubdtype(dt, jnp.floating) else jnp.result_type(float)


# Scalar-level ("structure of arrays") transform algebra. An entry is either a Python float (static,
# folded at trace time) or an array of the batch shape. A 4x4 product of batched arrays runs as a
# tiny matrix multiply per configuration on the CPU; written out entry by entry it is a handful of
# fused elementwise loops over the batch, and the structural zeros and ones of DH chains cost nothing.
_SNAP = 1e-14  # static coefficients this small (e.g. cos(90°) = 6e-17) are exact zeros


def _is_c(a) -> bool:
    return isinstance(a, float)


def _mul(a, b):
    if _is_c(a) and _is_c(b):
        return a * b
    if _is_c(b):
        a, b = b, a
    if _is_c(a):
        if a == 0.0:
            return 0.0
        if a == 1.0:
            return b
        if a == -1.0:
            return -b
    return v3.mul(a, b)


def _add(a, b):
    if _is_c(a) and _is_c(b):
        return a + b
    if _is_c(a) and a == 0.0:
        return b
    if _is_c(b) and b == 0.0:
        return a
    return v3.plus(a, b)


def _lin(terms):
    out = 0.0
    for coef, x in terms:
        out = _add(out, _mul(coef, x))
    return out


def _snap(x: float) -> float:
    return 0.0 if abs(x) < _SNAP else float(x)


def compose_entries(T1, T2):
    """``T1 @ T2`` for transforms given as ``(R, t)`` nested lists of entries (see above)."""
    R1, t1 = T1
    R2, t2 = T2
    R = [[_lin([(R1[i][j], R2[j][k]) for j in range(3)]) for k in range(3)] for i in range(3)]
    t = [_add(_lin([(R1[i][j], t2[j]) for j in range(3)]), t1[i]) for i in range(3)]
    return R, t


def constant_entries(T: np.ndarray):
    """A static 4x4 transform as ``(R, t)`` entries (Python floats; tiny values snapped to 0)."""
    return [[_snap(T[i, j]) for j in range(3)] for i in range(3)], [
        _snap(T[i, 3]) for i in range(3)
    ]


def fk_entries(kin: Kinematics, q: Array, T_world_base: Array | None) -> list:
    """World pose of every frame as ``(R, t)`` nested lists of entries (floats or ``q.shape[:-1]``
    arrays). ``q`` and ``T_world_base`` must already share their batch shape. Internal fast path
    of :func:`fk`; the check driver moves shapes with it directly."""
    if T_world_base is None:
        base = constant_entries(np.eye(4))
    else:
        base = (
            [[T_world_base[..., i, j] for j in range(3)] for i in range(3)],
            [T_world_base[..., i, 3] for i in range(3)],
        )
    Ts = [base]
    for k, j in enumerate(kin.joints):
        x = None
        if j.movable:
            x = q[..., int(kin.joint_q_index[k])]
            if j.offset != 0.0:
                x = x + j.offset
        Ts.append(compose_entries(Ts[int(kin.frame_parent[k + 1])], _joint_entries(j, x)))
    return Ts


def _joint_entries(j: Joint, x, sincos=None):
    """``T_parent_child`` of joint ``j`` at the joint value ``x`` (``q + offset``; None for a fixed
    joint) as ``(R, t)`` entries; ``sincos``: a revolute joint's ``(sin x, 1 - cos x)``, computed
    already (see :func:`fk_frames`)."""
    O = j.origin
    if not j.movable:
        return constant_entries(O)
    OR, Ot = O[:3, :3], O[:3, 3]
    if j.type == "prismatic":
        Ou = OR @ j.axis
        R = [[_snap(OR[a, b]) for b in range(3)] for a in range(3)]
        t = [_add(_snap(Ot[a]), _mul(_snap(Ou[a]), x)) for a in range(3)]
        return R, t
    u = j.axis
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    B, C = OR @ K, OR @ K @ K
    s, c1 = sincos if sincos is not None else _sin_terms(x)
    # Rodrigues: origin_R @ (I + sin K + (1 - cos) K²)
    R = [
        [_lin([(_snap(OR[a, b]), 1.0), (_snap(B[a, b]), s), (_snap(C[a, b]), c1)])
         for b in range(3)]
        for a in range(3)
    ]  # fmt: skip
    return R, [_snap(Ot[a]) for a in range(3)]


def _sin_terms(x):
    """``(sin x, 1 - cos x)``, the second as ``2 sin^2(x / 2)`` (no cancellation near 0)."""
    return jnp.sin(x), 2.0 * jnp.sin(0.5 * x) ** 2


def _sin_rows(kin: Kinematics, qT: Array) -> dict:
    """``{joint index: (sin x, 1 - cos x)}`` of every revolute joint, each a row of ``qT``'s
    length (``x = q + offset``), computed in a loop over the joints: a loop's results are stored,
    so each is evaluated once per configuration (XLA's CPU backend evaluated an inline ``sin``
    again in the loop of every entry that reads it; FK times: benchmarks/RESULTS.md, "Robots: URDF
    arms")."""
    rev = [k for k, j in enumerate(kin.joints) if j.movable and j.type != "prismatic"]
    if not rev:
        return {}
    X = qT[np.asarray([int(kin.joint_q_index[k]) for k in rev], np.int64)]
    off = np.asarray([kin.joints[k].offset for k in rev], np.float64)
    if np.any(off != 0.0):
        X = X + jnp.asarray(off, X.dtype)[:, None]

    def body(i, sc):
        s, c1 = _sin_terms(lax.dynamic_index_in_dim(X, i, 0, keepdims=False))
        return tuple(
            lax.dynamic_update_index_in_dim(a, v, i, 0) for a, v in zip(sc, (s, c1), strict=True)
        )

    S, C1 = lax.fori_loop(0, len(rev), body, (jnp.zeros_like(X), jnp.zeros_like(X)))
    return {k: (S[i], C1[i]) for i, k in enumerate(rev)}


def materialise_entry(e, batch, dtype) -> Array:
    """An entry as an array of shape ``batch`` and ``dtype`` (a float is broadcast)."""
    if _is_c(e):
        return jnp.full(batch, e, dtype)
    return e.astype(dtype)


def apply_entries(T, p: np.ndarray) -> list:
    """``R @ p + t`` for a static point ``p`` (NumPy ``(3,)``): three entries."""
    R, t = T
    return [_add(_lin([(R[i][j], _snap(p[j])) for j in range(3)]), t[i]) for i in range(3)]


def prepare(kin: Kinematics, q: Any, T_world_base: Any = None) -> tuple[Array, Array | None, tuple]:
    """Shape-check ``q``, convert the base pose, and broadcast both to their common batch shape."""
    q = jnp.asarray(q)
    q = q.astype(float_dtype(q))
    if q.ndim < 1 or q.shape[-1] != kin.dof:
        raise ValueError(f"q: expected shape (..., {kin.dof}), got {q.shape}")
    T_base = base_pose_matrix(T_world_base, dtype=q.dtype)
    batch = (
        q.shape[:-1] if T_base is None else jnp.broadcast_shapes(q.shape[:-1], T_base.shape[:-2])
    )
    q = jnp.broadcast_to(q, (*batch, kin.dof))
    if T_base is not None:
        T_base = jnp.broadcast_to(T_base, (*batch, 4, 4))
    return q, T_base, tuple(batch)


def fk(kin: Kinematics, q: Any, T_world_base: Any = None) -> Array:
    """Forward kinematics: world pose of every frame.

    Args:
      kin: the tree.
      q: ``(..., dof)`` joint positions (radians / metres), in :attr:`Kinematics.joint_names` order.
      T_world_base: ``None`` (identity), ``(..., 7)`` ``[x, y, z, qw, qx, qy, qz]`` or
        ``(..., 4, 4)``; its batch axes broadcast with those of ``q``.

    Returns:
      ``Ts_world_frame`` ``(..., F, 4, 4)`` in :attr:`Kinematics.frame_names` order, dtype of ``q``
      (float32 by default). A large batch is computed in blocks of a few thousand
      configurations, with the same values.

    Example:
      >>> kin = from_dh([(0.0, 1.0, 0.0)])
      >>> fk(kin, jnp.array([0.0]))[..., -1, :3, 3].tolist()
      [1.0, 0.0, 0.0]
    """
    q, T_base, batch = prepare(kin, q, T_world_base)
    n = math.prod(batch)
    q2 = q.reshape((n, kin.dof))
    T2 = None if T_base is None else T_base.reshape((n, 4, 4))
    if n > _FK_BLOCK:
        out = _fk_blocks(kin, q2, T2, _FK_BLOCK)
    else:
        out = _frames_matrices(fk_frames(kin, q2, T2))
    return out.reshape((*batch, len(kin.frame_names), 4, 4))


# Configurations per block of a large fk batch: one block's frames (a few hundred kilobytes) stay
# in cache, and the temporaries do not grow with the batch (a fresh buffer of tens of megabytes
# pays its page faults again on every call). Not a power of two, so that the rows of a block do not
# fall into the same cache sets.
_FK_BLOCK = 2000


def _frames_matrices(frames: Array) -> Array:
    """``(F, 12, B)`` frames (see :func:`fk_frames`) as ``(B, F, 4, 4)`` matrices."""
    F, _, n = frames.shape
    R = frames[:, :9].reshape((F, 3, 3, n))
    t = frames[:, 9:].reshape((F, 3, 1, n))
    bottom = jnp.broadcast_to(
        jnp.asarray([0.0, 0.0, 0.0, 1.0], frames.dtype)[:, None], (F, 1, 4, n)
    )
    out = jnp.concatenate([jnp.concatenate([R, t], axis=2), bottom], axis=1)  # (F, 4, 4, n)
    return jnp.transpose(out, (3, 0, 1, 2))


def _fk_blocks(kin: Kinematics, q: Array, T_world_base: Array | None, block: int) -> Array:
    """:func:`fk` of ``q (n, dof)``, ``n > block``, as ``(n, F, 4, 4)``: one loop step per block
    of ``block`` configurations, the last one ending at ``n`` (it overlaps the one before).

    Each step runs :func:`fk_frames`' program on its block, so that a configuration gets the same
    values as in a small batch. ``q`` is transposed once, before the loop: a step reads each
    joint's values as one contiguous row."""
    n = q.shape[0]
    qT = q.T  # (dof, n)

    def step(i, out):
        start = jnp.minimum(i * block, n - block)
        q_block = lax.dynamic_slice_in_dim(qT, start, block, 1)
        T_block = (
            None
            if T_world_base is None
            else lax.dynamic_slice_in_dim(T_world_base, start, block, 0)
        )
        Ts = _frames_matrices(_frames_columns(kin, q_block, T_block))
        return lax.dynamic_update_slice_in_dim(out, Ts, start, 0)

    out = jnp.zeros((n, len(kin.frame_names), 4, 4), q.dtype)
    return lax.fori_loop(0, -(-n // block), step, out)


def fk_frames(kin: Kinematics, q: Array, T_world_base: Array | None = None) -> Array:
    """World pose of every frame as one ``(F, 12, B)`` array (``R`` row by row, then ``t``), for
    ``q (B, dof)`` and ``T_world_base (B, 4, 4)`` or None: the core of :func:`fk`.

    Each frame is materialised as it is computed (``lax.optimization_barrier``), from its parent's
    array and its joint's ``sin`` and ``1 - cos``, which are computed first, once per
    configuration (:func:`_sin_rows`): written as one expression, XLA's CPU backend evaluated the
    whole chain of ancestors again for every entry it wrote out, several times the arithmetic (FK
    times: benchmarks/RESULTS.md, "Robots: URDF arms"). Static zeros and ones of the joint
    transforms still cost nothing (see :func:`compose_entries`)."""
    return _frames_columns(kin, q.T, T_world_base)


def _frames_columns(kin: Kinematics, qT: Array, T_world_base: Array | None) -> Array:
    """:func:`fk_frames` of ``qT (dof, B)``: ``q`` transposed, each joint's values one row."""
    B = qT.shape[1]
    dtype = qT.dtype
    if T_world_base is None:
        base = constant_entries(np.eye(4))
        arrays: list = [None]
    else:
        base = (
            [[T_world_base[:, i, j] for j in range(3)] for i in range(3)],
            [T_world_base[:, i, 3] for i in range(3)],
        )
        arrays = [_frame_array(base, (B,), dtype)]
    entries = [base]
    sines = _sin_rows(kin, qT)
    for k, j in enumerate(kin.joints):
        p = int(kin.frame_parent[k + 1])
        if arrays[p] is None:
            parent = entries[p]
        else:
            A = arrays[p]
            parent = (
                [[A[3 * i + c] for c in range(3)] for i in range(3)],
                [A[9 + i] for i in range(3)],
            )
        x = None
        if j.movable:
            x = qT[int(kin.joint_q_index[k])]
            if j.offset != 0.0:
                x = x + j.offset
        local = _joint_entries(j, x, sincos=sines.get(k))
        T = compose_entries(parent, local)
        entries.append(T)
        arrays.append(lax.optimization_barrier(_frame_array(T, (B,), dtype)))
    eye = jnp.asarray([1.0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0], dtype)[:, None]
    full = [jnp.broadcast_to(eye, (12, B)) if a is None else a for a in arrays]
    return jnp.stack(full)


def fk_frame_entries(kin: Kinematics, q: Array) -> list:
    """:func:`fk_entries` without a base pose, each frame but the base materialised by
    :func:`fk_frames`: the entries are rows of one array per frame, so that XLA computes every
    frame once instead of re-evaluating its ancestors inside each consumer (what a large batch's
    bounds and kernels would otherwise do). ``q (..., dof)``; entries of shape ``q.shape[:-1]``."""
    batch = q.shape[:-1]
    n = math.prod(batch)
    frames = fk_frames(kin, q.reshape((n, kin.dof)), None)  # (F, 12, n)
    out = [constant_entries(np.eye(4))]
    for f in range(1, frames.shape[0]):
        A = frames[f].reshape((12, *batch))
        out.append(
            ([[A[3 * i + c] for c in range(3)] for i in range(3)], [A[9 + i] for i in range(3)])
        )
    return out


def _frame_array(T, batch, dtype) -> Array:
    """``(R, t)`` entries as one ``(12, *batch)`` array (``R`` row by row, then ``t``)."""
    R, t = T
    flat = [*R[0], *R[1], *R[2], *t]
    return jnp.stack([materialise_entry(e, batch, dtype) for e in flat])


def joint_axes_world(kin: Kinematics, Ts_world_frame: Array) -> tuple[Array, Array]:
    """World position and direction of every movable joint's axis, from :func:`fk` output.

    Returns ``(points (..., dof, 3), directions (..., dof, 3))``, in ``q`` order: the axis of joint
    ``j`` is the line through ``points[..., j, :]`` along the unit ``directions[..., j, :]``.
    """
    order = [int(np.flatnonzero(kin.joint_q_index == i)[0]) for i in range(kin.dof)]
    child = np.array(order, np.int64) + 1
    T = Ts_world_frame[..., child, :, :]
    # The axis passes through the child frame's origin (the motion is applied after the origin).
    axes = jnp.asarray(kin._axes[np.array(order, np.int64)], T.dtype)
    return T[..., :3, 3], jnp.einsum("...jab,jb->...ja", T[..., :3, :3], axes)
