"""Real-time self-collision monitor: the paper's loop s1–s4 and its safety threshold (eq. 3).

The paper's loop: (s1) from the joint angles and the base pose compute the key points, (s2) check every
pair of links, (s3) if no pair collides take the next sample, (s4) otherwise abort. Because the arm keeps
moving during a control period T, a pair is reported *before* it touches: the loop aborts when a pair's
distance falls below a threshold ``D_min ≥ φ̇ R T`` (eq. 3: φ̇ a joint-velocity bound, R the rotation
radius of the checked links about the joint, T the control period).

Thresholds
==========

``scalar_threshold`` is eq. 3 as printed: φ̇ = the largest joint velocity limit, R = the largest radius
ρ_j (below) over all checked pairs and the revolute joints between them, D = φ̇ R T. It treats the arm
as if one joint moved; it is *not* a bound when several joints move at once.

``pair_thresholds`` is the bound this module guarantees, one per checked pair (A, B):

    D_AB = T · Σ_{j ∈ path(A, B)} v_j ρ_j          (prismatic j: ρ_j = 1, i.e. v_j T)

over the movable joints j on the tree path between the frames of A and B, with v_j the joint's velocity
limit and ρ_j an upper bound, over all configurations, of the distance from joint j's axis to the
points of the body (A or B) on the far side of j.

*Why it bounds the motion.* The signed distance of A and B does not change when everything moves
rigidly, so look at the pair from their deepest common frame C. A point p of B (fixed in B's frame)
moves in C only through the joints on the path C → B; at any instant its velocity is
``ṗ = Σ_j q̇_j a_j × (p − o_j)`` (revolute j: unit axis a_j through o_j) ``+ Σ_j q̇_j a_j``
(prismatic), so ``|ṗ| ≤ Σ_j |q̇_j| dist(p, axis_j) ≤ Σ_j v_j ρ_j``. While every ``|q̇_j| ≤ v_j``, each
point of B is displaced by at most ``δ_B = T Σ_{j ∈ C→B} v_j ρ_j`` within one period, each point of A by
at most δ_A likewise, and ``D_AB = δ_A + δ_B``. If at the start of a period ``d(A, B) = |a − b|_min >
D_AB`` then for every later instant s of the period and every pair of points ``a(s), b(s)``:
``|a(s) − b(s)| ≥ |a − b| − δ_A − δ_B > 0``: the pair cannot touch before the next check. So: the
monitor that aborts at ``d < D_AB`` lets no collision through as long as the joint velocities respect
their limits (and the distance kernel's error is within its tolerance; add it with ``margin``).

*Why ρ_j is an upper bound (configuration independent).* Joint j turns its child frame c about an
axis through c's origin (``T_parent_child = origin_j @ M(q_j)``). Expressed in c the axis is fixed, and
so is everything rigidly attached to c: shapes on frames joined to c by fixed joints have exactly
computable distances to the axis (the extreme points: cylinder/capsule end centres + radius, sphere
centre + radius, box corners; distance to a line is convex so the maximum is at an extreme point).
Past the first movable joint m below c (child frame h), m's child origin o_h sits at a fixed point of c
(revolute) or on a segment of m's axis (prismatic, within its position limits), so by the triangle
inequality ``dist(p, axis_j) ≤ dist(o_h, axis_j) + |p − o_h|``, and ``|p − o_h|`` is bounded the same
way down the chain: ``|p − o_g| ≤ |t_k| + travel_k + |p − o_child(k)|`` for each joint k (``t_k`` its
origin translation, ``travel_k = max |q_k + offset_k|`` for prismatic joints, 0 otherwise) until the
body's frame, where ``|p − o_f|`` is the largest norm of a shape's extreme point. None of these terms
depends on q, so ρ_j holds for every configuration. tests/test_monitor.py checks the bound against
sampled motions.

World bodies (attached to the world, not the base) see the base move too: give ``base_speed`` (m/s)
and ``base_rate`` (rad/s) bounds and the pair threshold adds ``T (base_speed + base_rate ρ_base)``
(ρ_base the reach of the robot body from the base origin). Both default to 0 (base at rest).

The monitor
===========

:class:`Monitor` compiles the check of one configuration when it is built (``jax.jit`` of fixed
shapes and dtype, called once per argument form) so that a steady-state :meth:`Monitor.step` never
traces or compiles, copies one small array device → host per executable it runs and returns a
:class:`Decision`. :meth:`Monitor.run` checks a whole trajectory in one batched call and returns
the first aborting step (s4) or None. Fail-safe: a NaN or inf in q, in the base pose or in any
bound aborts.

Decided by certified bounds (:mod:`jaxcollide.realtime_host`, compiled CPU code): for every pair, a
lower bound (enclosing capsules, separating axes) and an upper bound (the distance between two
points that lie in the two bodies: inscribed capsules, alternating projection) of its distance. A
pair whose upper bound is below its threshold aborts for certain; if every lower bound is at or
above its threshold the step is safe for certain. Otherwise (bounds still straddling after the host
step's projection rounds) an executable runs the exact kernels on the straddling shape pairs, at
most :data:`jaxcollide.realtime.BUDGET` per kind group; only if more straddle than that does a
third compute every pair's exact distance. Every decision is the one exact distances give;
``Decision.by`` says how it was reached, and the exact distances are computed only when read.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Sequence
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide import program_cache, realtime, realtime_host
from jaxcollide.check import (
    as_numbers,
    bound_first_minimum,
    non_finite,
    pair_distances,
    within_limits,
)
from jaxcollide.kinematics import Kinematics
from jaxcollide.xla import forward_options

Array = jax.Array


# ----------------------------------------------------------------------------------------------
# Geometry of the bound (host NumPy, float64, built once)


def _extreme_points(shape: Any) -> tuple[np.ndarray, float]:
    """Points ``(n, 3)`` and a radius r such that the shape lies within r of their convex hull."""
    kind = shape.kind
    if kind in ("cylinder", "capsule"):
        pts = np.stack([np.asarray(shape.p0, np.float64), np.asarray(shape.p1, np.float64)])
        return pts.reshape(-1, 3), float(np.max(np.asarray(shape.radius, np.float64)))
    if kind == "sphere":
        c = np.asarray(shape.center, np.float64).reshape(-1, 3)
        return c, float(np.max(np.asarray(shape.radius, np.float64)))
    if kind == "box":
        c = np.asarray(shape.center, np.float64).reshape(-1, 3)
        R = np.asarray(shape.rotation, np.float64).reshape(-1, 3, 3)
        h = np.asarray(shape.half_extents, np.float64).reshape(-1, 3)
        signs = np.array(
            [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float
        )
        corners = c[:, None, :] + np.einsum("bij,bkj->bki", R, signs[None] * h[:, None, :])
        return corners.reshape(-1, 3), 0.0
    raise ValueError(f"monitor: unknown shape kind {kind!r}")


def _shapes_bound(shapes: Sequence[Any], T: np.ndarray, axis: np.ndarray | None) -> float:
    """Largest distance of the shapes' points (local coordinates, moved by ``T``) from the origin
    (``axis`` None) or from the line through the origin along the unit ``axis``."""
    best = 0.0
    for s in shapes:
        pts, r = _extreme_points(s)
        p = pts @ T[:3, :3].T + T[:3, 3]
        if axis is not None:
            p = p - np.outer(p @ axis, axis)
        best = max(best, float(np.max(np.linalg.norm(p, axis=-1))) + r)
    return best


def _travel(kin: Kinematics, k: int) -> float:
    """Largest ``|q + offset|`` of a prismatic joint (tree index k) within its limits (inf if open)."""
    j = kin.joints[k]
    return max(abs(j.lower + j.offset), abs(j.upper + j.offset))


def _chain(kin: Kinematics, top: int, frame: int) -> list[int]:
    """Joint tree indices from frame ``top`` (exclusive) down to ``frame`` (``top`` an ancestor)."""
    out = []
    i = frame
    while i != top:
        if i <= 0:
            raise ValueError("monitor: internal error, frame is not below the given ancestor")
        out.append(i - 1)
        i = int(kin.frame_parent[i])
    return out[::-1]


def _reach(kin: Kinematics, top: int, frame: int, shapes: Sequence[Any], axis=None) -> float:
    """Upper bound over all q of the distance of the shapes (attached to ``frame``) from the origin
    of frame ``top`` (or from the line through it along ``axis``, expressed in ``top``)."""
    chain = _chain(kin, top, frame)
    T = np.eye(4)
    for n, k in enumerate(chain):
        j = kin.joints[k]
        if not j.movable:
            T = T @ j.origin
            continue
        # First movable joint m: its child origin o_h sits at a fixed point of `top` (revolute)
        # or on a segment of its axis (prismatic); everything below is within `rest` of o_h.
        To = T @ j.origin
        o = To[:3, 3]
        if j.type == "prismatic":
            u = To[:3, :3] @ j.axis
            lo, hi = j.lower + j.offset, j.upper + j.offset
            if not (math.isfinite(lo) and math.isfinite(hi)):
                return math.inf
            ends = [o + lo * u, o + hi * u]
        else:
            ends = [o]
        if axis is not None:
            d0 = max(float(np.linalg.norm(e - (e @ axis) * axis)) for e in ends)
        else:
            d0 = max(float(np.linalg.norm(e)) for e in ends)
        return d0 + _reach_loose(kin, chain[n + 1 :], shapes)
    return _shapes_bound(shapes, T, axis)


def _reach_loose(kin: Kinematics, chain: Sequence[int], shapes: Sequence[Any]) -> float:
    """Triangle inequality down a chain: ``Σ (|t_k| + travel_k) + reach of the shapes``."""
    total = 0.0
    T = np.eye(4)  # fixed joints are composed exactly until the next movable one
    for k in chain:
        j = kin.joints[k]
        T = T @ j.origin
        if j.movable:
            total += float(np.linalg.norm(T[:3, 3]))
            if j.type == "prismatic":
                total += _travel(kin, k)
            T = np.eye(4)
    return total + _shapes_bound(shapes, T, None)


def _kin_frame(robot, b: int) -> int:
    """Kinematics frame index of body b (the base for world bodies, which the caller handles)."""
    return max(int(robot.body_frame[b]) - 1, 0)


def _is_world(robot, b: int) -> bool:
    return int(robot.body_frame[b]) == 0


def motion_radii(robot) -> np.ndarray:
    """``(P, dof)`` configuration-independent radii ρ of every checked pair about every joint.

    Entry ``[p, i]`` is 0 when joint i is not on the tree path between pair p's bodies, 1 for a
    prismatic joint on the path (its points move by at most ``v_i T``), and for a revolute joint an
    upper bound (metres) on the distance from the joint's axis to the points of the pair's body on
    the far side of the joint (derivation in the module docstring). Per-pair thresholds are
    ``T * motion_radii(robot) @ robot.velocity_limits`` (plus base terms, see :func:`pair_thresholds`).
    """
    kin = robot.kinematics
    qi = {n: i for i, n in enumerate(kin.joint_names)}
    tree_index = {j.name: k for k, j in enumerate(kin.joints)}
    out = np.zeros((len(robot.pairs), kin.dof))
    for p, (a, b) in enumerate(robot.pairs):
        name_a, name_b = robot.body_names[a], robot.body_names[b]
        paths = {
            side: (
                set()
                if _is_world(robot, side)
                else set(kin.path_to_base(kin.frame_names[_kin_frame(robot, side)]))
            )
            for side in (a, b)
        }
        for jname in robot.joints_between(name_a, name_b):
            k = tree_index[jname]
            side = a if k in paths[a] else b
            joint = kin.joints[k]
            if joint.type == "prismatic":
                out[p, qi[jname]] = 1.0
                continue
            out[p, qi[jname]] = _reach(
                kin, k + 1, _kin_frame(robot, side), robot.bodies[side].shapes, axis=joint.axis
            )
    return out


def base_radii(robot) -> np.ndarray:
    """``(P,)`` for pairs of a world body and a robot body: an upper bound (metres) on the distance
    of the robot body's points from the base origin (so a base turning at rate ω moves them by at
    most ω ρ T per period); 0 for robot–robot pairs, whose distance the base motion cannot change."""
    kin = robot.kinematics
    out = np.zeros(len(robot.pairs))
    for p, (a, b) in enumerate(robot.pairs):
        wa, wb = _is_world(robot, a), _is_world(robot, b)
        if wa == wb:
            continue
        side = b if wa else a
        out[p] = _reach(kin, 0, _kin_frame(robot, side), robot.bodies[side].shapes)
    return out


def _check_period(control_period: float) -> float:
    try:
        T = float(control_period)
    except (TypeError, ValueError):
        raise ValueError(
            f"control_period: expected a number of seconds, got {control_period!r}"
        ) from None
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"control_period: must be a positive finite number of seconds, got {T!r}")
    return T


def pair_thresholds(
    robot, control_period: float, *, base_speed: float = 0.0, base_rate: float = 0.0
) -> np.ndarray:
    """``(P,)`` per-pair safety thresholds in metres (eq. 3 made per pair; a proven bound).

    ``D_p = T (Σ_i v_i ρ_pi + [p involves a world body] (base_speed + base_rate ρ_base,p))`` with
    ``ρ = motion_radii(robot)``, ``v = robot.velocity_limits``, ``ρ_base = base_radii(robot)``: the
    largest amount the pair's distance can shrink within one control period ``T`` (seconds) while
    each joint moves no faster than its limit (and the base no faster than ``base_speed`` m/s,
    ``base_rate`` rad/s). A pair whose path contains a joint without a finite velocity limit (or a
    prismatic joint without finite travel under it) raises ValueError naming the joint.
    """
    T = _check_period(control_period)
    for name, v in (("base_speed", base_speed), ("base_rate", base_rate)):
        if not (math.isfinite(float(v)) and float(v) >= 0):
            raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
    rho = motion_radii(robot)
    v = np.asarray(robot.velocity_limits, np.float64)
    on_path = rho > 0
    for p, i in zip(*np.nonzero(on_path & ~np.isfinite(v)[None, :]), strict=True):
        a, b = robot.pair_names[p]
        raise ValueError(
            f"joint {robot.joint_names[i]!r}: no finite velocity limit, needed for the threshold of "
            f"pair ({a}, {b})"
        )
    for p, i in zip(*np.nonzero(~np.isfinite(rho)), strict=True):
        a, b = robot.pair_names[p]
        raise ValueError(
            f"pair ({a}, {b}): unbounded reach about joint {robot.joint_names[i]!r} (a prismatic "
            "joint without finite limits lies between them)"
        )
    terms = np.where(on_path, rho * np.where(np.isfinite(v), v, 0.0)[None, :], 0.0)
    world = base_radii(robot)
    base = (
        np.where(
            np.array([_is_world(robot, a) != _is_world(robot, b) for a, b in robot.pairs], bool),
            float(base_speed) + float(base_rate) * world,
            0.0,
        )
        if len(robot.pairs)
        else np.zeros(0)
    )
    return T * (terms.sum(axis=1) + base)


def scalar_threshold(robot, control_period: float) -> float:
    """The paper's eq. 3 as printed: ``D = φ̇ R T`` (metres).

    φ̇ = the largest finite joint velocity limit, R = the largest rotation radius ρ of a checked body
    about a revolute joint between it and its partner (:func:`motion_radii`), T = ``control_period``.
    This assumes one joint moving at a time; :func:`pair_thresholds` is the bound for all joints.
    """
    T = _check_period(control_period)
    v = np.asarray(robot.velocity_limits, np.float64)
    kin = robot.kinematics
    revolute = np.array([kin.joint(n).type in ("revolute", "continuous") for n in kin.joint_names])
    rho = motion_radii(robot)
    R = float(np.max(rho[:, revolute])) if rho.size and revolute.any() else 0.0
    finite = v[np.isfinite(v)]
    phi = float(np.max(finite)) if finite.size else math.inf
    return phi * R * T


# ----------------------------------------------------------------------------------------------
# The monitor


class Decision:
    """One monitor decision (host Python values), and the exact distances on request.

    Attributes:
      abort: True when some checked pair's distance is below its threshold, or when anything (q,
        base pose, a bound) is NaN/inf (fail-safe). The paper's s4.
      by: how it was decided: ``"bound"`` (certified bounds alone), ``"exact"`` (the exact kernels
        on the straddling shape pairs, within the step's budget), ``"every pair"`` (more pairs
        straddled than the budget allows: the exact distances of every pair) or ``"non-finite"``.
      pair: ``(name_a, name_b)`` of the deciding pair: the one whose bound or exact distance
        decided. An abort: a pair certainly below its threshold (the least upper margin); safe:
        the pair of least lower margin.
      pair_index: its index into ``Monitor.pair_names``.
      threshold: that pair's threshold, margin included (metres).
      lower, upper: certified bounds of that pair's signed distance (metres): ``lower <= d <=
        upper`` (equal where the exact kernel ran).
      exact: True: the distances a decision reports (below) are the exact ones, whichever way
        it was decided (``by`` says that).
      within_limits: every joint value inside the robot's position limits (False for NaN). The
        decision is made either way; outside the limits ``q`` describes a pose the robot should
        not be in (a wrong unit, a sensor fault), which the caller should treat as such.

    On request, computed when first read (one exact evaluation of every pair, after the decision
    was returned, so it never delays it): ``distance`` (the deciding pair's exact signed distance),
    ``min_distance`` (the smallest over the checked pairs; negative = penetration),
    ``closest_pair`` (its names) and ``distances`` (every pair's, ``(P,)``).
    """

    __slots__ = ("_d", "_src", "abort", "by", "lower", "pair_index", "upper", "within_limits")

    def __init__(self, abort, by, pair_index, lower, upper, within_limits, src):
        self.abort = abort
        self.by = by
        self.pair_index = pair_index
        self.lower = lower
        self.upper = upper
        self.within_limits = within_limits
        self._src = src  # (monitor, q, base pose) for the exact distances on request
        self._d = None

    @property
    def exact(self) -> bool:
        return True

    @property
    def pair(self) -> tuple[str, str]:
        return self._src[0].pair_names[self.pair_index]

    @property
    def threshold(self) -> float:
        return self._src[0]._thr_list[self.pair_index]

    @property
    def distances(self) -> np.ndarray:
        if self._d is None:
            mon, q, base = self._src
            self._d = mon.exact_distances(q, base)
        return self._d

    @property
    def distance(self) -> float:
        return float(self.distances[self.pair_index])

    @property
    def min_distance(self) -> float:
        d = self.distances
        return float(d[_nan_first_argmin(d)])

    @property
    def closest_pair(self) -> tuple[str, str]:
        return self._src[0].pair_names[_nan_first_argmin(self.distances)]

    def __repr__(self) -> str:
        return (
            f"Decision(abort={self.abort}, by={self.by!r}, pair={self.pair}, "
            f"lower={self.lower:.6g}, upper={self.upper:.6g}, threshold={self.threshold:.6g}, "
            f"within_limits={self.within_limits})"
        )


def _nan_first_argmin(d: np.ndarray) -> int:
    """Index of the smallest entry, a NaN first (a NaN distance is the one to report)."""
    return int(np.argmin(np.where(np.isnan(d), -np.inf, d)))


class Trace(NamedTuple):
    """Monitor results along a trajectory of N steps (NumPy arrays).

    Attributes:
      abort: ``(N,)`` bool, per step as in :class:`Decision`.
      distances: ``(N, P)`` signed distance of every checked pair (metres).
      pair_index: ``(N,)`` index (into ``Monitor.pair_names``) of each step's deciding pair.
      min_distance: ``(N,)`` smallest distance per step.
      threshold: ``(N,)`` the deciding pair's threshold (metres, margin included).
      within_limits: ``(N,)`` bool, per step as in :class:`Decision`.
    """

    abort: np.ndarray
    distances: np.ndarray
    pair_index: np.ndarray
    min_distance: np.ndarray
    threshold: np.ndarray
    within_limits: np.ndarray


class count_compilations:
    """Context manager counting XLA backend compilations (and traces) inside its block.

    >>> with count_compilations() as c:
    ...     pass
    >>> c.compiles
    0
    """

    def __enter__(self):
        self.compiles = 0
        self.traces = 0

        def listener(event, duration, **kw):
            if event == "/jax/core/compile/backend_compile_duration":
                self.compiles += 1
            elif event == "/jax/core/compile/jaxpr_trace_duration":
                self.traces += 1

        self._listener = listener
        jax.monitoring.register_event_duration_secs_listener(listener)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self._listener)
        return False


def _validate_base_np(base: np.ndarray, where: str) -> str:
    """Shape / validity check of a host base pose; returns its form ``"pose7"`` or ``"matrix"``."""
    shape = base.shape
    if shape[-1:] == (7,):
        quat = base[..., 3:]
        norm = np.sqrt(np.sum(quat * quat, axis=-1))
        if np.any(np.abs(norm - 1.0) > 1e-4):  # NaN compares False: fail-safe abort later
            raise ValueError(f"{where}: quaternion [qw, qx, qy, qz] must have unit norm")
        return "pose7"
    if shape[-2:] == (4, 4):
        R = base[..., :3, :3]
        nan = np.isnan(base).any(axis=(-1, -2))
        err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
        bottom = np.abs(base[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1)
        if np.any(~nan & ((err > 1e-4) | (bottom > 0))):
            raise ValueError(f"{where}: a (4, 4) base pose is not a rigid transform")
        return "matrix"
    raise ValueError(
        f"{where}: expected shape (7,) [x, y, z, qw, qx, qy, qz] or (4, 4), got {shape}"
    )


def _pack_decision(q, base, d, thr):
    """In-graph decision for configurations ``q (..., dof)`` with base poses ``base`` (None, ``(...,
    7)`` or ``(..., 4, 4)``) and distances ``d (..., P)``: abort, the deciding pair and its
    distance, the closest pair and its distance, each ``(...)``. NaN distances count as the
    smallest (so a NaN pair is the one reported), and NaN/inf in q, the base pose or any distance
    aborts."""
    finite = ~non_finite(q, base) & jnp.all(jnp.isfinite(d), axis=-1)
    margin = d - jnp.broadcast_to(thr, d.shape)

    def at(x, i):
        return jnp.take_along_axis(x, i[..., None], -1)[..., 0]

    crit = jnp.argmin(jnp.where(jnp.isnan(margin), -jnp.inf, margin), axis=-1)
    abort = jnp.logical_not(finite) | (at(margin, crit) < 0)
    closest = jnp.argmin(jnp.where(jnp.isnan(d), -jnp.inf, d), axis=-1)
    return abort, crit, at(d, crit), closest, at(d, closest)


def _packed(robot, q, base, d, thr, flag):
    """The decision of :func:`_pack_decision`, ``flag`` and whether ``q`` is within the joint
    limits as one array (one device → host copy)."""
    out = (*_pack_decision(q, base, d, thr), flag, within_limits(robot, q))
    return jnp.stack([x.astype(q.dtype) for x in out])


def _exact_step_fn(robot, q, base, thr):
    """One configuration, exact distances → ``[abort, pair, distance, closest, min_distance, 1]``.

    The same decision as exact distances of every pair would give (:func:`_pack_decision`), from
    :func:`jaxcollide.check.bound_first_minimum` twice: of ``distance - threshold`` (the deciding
    pair) and of the distance (the closest pair). Exact kernels run only for pairs whose lower
    bound is below the best exact value so far: one or a few instead of every pair."""
    if not robot.groups:
        return _packed(robot, q, base, pair_distances(robot, q, base), thr, jnp.bool_(True))

    def body_pair(grp, idx):
        return jnp.asarray(robot.shape_pair_owner)[jnp.asarray(robot.group_start)[grp] + idx]

    # No certificates: the exact step runs where some bound is within its threshold, and there
    # they rarely settle a pair, so they only add latency (benchmarks/monitor_latency.py).
    sel = partial(bound_first_minimum, robot, q[None], base[None], certify=False)
    margin, g1, i1 = (x[0] for x in sel(offset=thr))
    dmin, g2, i2 = (x[0] for x in sel())
    crit, closest = body_pair(g1, i1), body_pair(g2, i2)
    finite = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(base))
    finite = finite & jnp.isfinite(margin) & jnp.isfinite(dmin)
    abort = jnp.logical_not(finite) | (margin < 0)
    out = (abort, crit, margin + thr[crit], closest, dmin, jnp.bool_(True), within_limits(robot, q))
    return jnp.stack([jnp.asarray(x).astype(q.dtype) for x in out])


# Two executables rather than one with a lax.cond: on XLA's CPU runtime an untaken branch holding
# the exact cylinder kernels still costs several times the bound's own step, so the host picks
# the second call.
_STEP_JITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _step_jit(fn, robot):
    """``jax.jit(partial(fn, robot))`` with :func:`forward_options`, one per (robot object, fn):
    monitors of one robot share its compiled executables.

    The robot is closed over rather than passed: a ``jax.jit`` call with array arguments only
    takes JAX's C++ dispatch path, faster than an ahead-of-time ``Compiled`` object with the robot
    pytree as its first argument. Traced when first called, while the robot is alive."""
    per = _STEP_JITS.setdefault(robot, {})
    if fn not in per:
        ref = weakref.ref(robot)  # a strong reference in the value would keep the key alive

        def step(*args):
            return fn(ref(), *args)

        per[fn] = jax.jit(step, compiler_options=forward_options())
    return per[fn]


def _batch_fn(robot, qs, bases, thr):
    """Exact decisions for ``qs (N, dof)`` with one base pose per row (``(N, 7)`` or ``(N, 4, 4)``):
    :func:`_pack_decision` on the batched distances (the library's batched kernels, not a ``vmap``
    of one configuration's: a shorter trace and the same program shape as
    :func:`jaxcollide.check.self_collision`'s)."""
    d = pair_distances(robot, qs, bases)
    abort, crit, _, _, dmin = _pack_decision(qs, bases, d, thr)
    return abort, d, crit, dmin


_batch_jit = jax.jit(_batch_fn)
_distances_jit = jax.jit(pair_distances)
# Batches are padded to a power of two, at least this: few distinct shapes, few compilations.
_MIN_BUCKET = 64
# Longer batches run in chunks of this many rows (the demo's 131072 configurations in one call
# took over 9 GB on the CPU).
_MAX_CHUNK = 4096


def _aliased_buffer(shape, dtype):
    """``(host buffer, device array)`` sharing memory on the CPU backend (``(None, None)`` where
    they cannot: another backend, or a copy instead of an alias)."""
    if jax.default_backend() != "cpu":
        return None, None
    size = int(np.prod(shape)) * np.dtype(dtype).itemsize
    raw = np.zeros(size + 64, np.uint8)
    off = (-raw.ctypes.data) % 64  # XLA's CPU runtime wants aligned buffers
    buf = raw[off : off + size].view(dtype).reshape(shape)
    try:
        dev = jnp.from_dlpack(buf)
    except Exception:  # no zero-copy import here: pass NumPy instead
        return None, None
    if dev.unsafe_buffer_pointer() != buf.ctypes.data:
        return None, None
    return buf, dev


class Monitor:
    """The paper's real-time loop (s1–s4) with the eq. 3 threshold, compiled when built.

    Args:
      robot: a :class:`jaxcollide.robot.Robot`.
      control_period: T in seconds.
      margin: extra clearance in metres added to every threshold (e.g. the model's fitting error or
        the distance kernel's tolerance). Default 0.
      threshold: ``"pair"`` (default, :func:`pair_thresholds`, a proven bound), ``"scalar"`` (the
        paper's ``φ̇ R T`` for every pair, :func:`scalar_threshold`) or a scalar / ``(P,)`` array of
        thresholds in metres.
      base_speed, base_rate: bounds on the base's linear (m/s) and angular (rad/s) speed, used for
        pairs with world bodies (default 0).
      prefilter: in :meth:`step`, decide from certified bounds first and run exact kernels only
        for pairs they leave open (module docstring); False: every step computes every pair's
        exact distance. The abort decision is the same either way; default True.
      precompile: compile :meth:`step` for ``base_pose=None`` now (default True), so that even the
        first step is fast.
      dtype: float dtype of the computation (default: JAX's default float, float32 unless x64).

    Attributes:
      thresholds: ``(P,)`` float64 thresholds compared with the distances (margin included).
      pair_names: the robot's checked pairs. scalar_threshold: the paper's scalar eq. 3 value.

    ``step`` takes NumPy (or list) input, calls a compiled executable (rarely a second or a
    third) and copies one small array back. On the CPU, ``q`` is copied into a host buffer that
    the executables read in place (no host-to-device transfer); steps from several threads take
    turns. No tracing or compilation happens after the first call of each base-pose form
    (``None`` and ``(7,)`` share one, compiled in the constructor; ``(4, 4)`` has its own).
    Compiled functions are shared by monitors of the same robot object, dtype and shapes.

    Example:
      >>> from jaxcollide.model_file import load_robot
      >>> mon = Monitor(load_robot("paper"), control_period=0.1)
      >>> d = mon.step(np.radians([89, -74, 180, 180, 34, -73, 153]))
      >>> d.abort, d.closest_pair
      (False, ('L6', 'L8'))
    """

    def __init__(
        self,
        robot,
        control_period: float,
        *,
        margin: float = 0.0,
        threshold: str | float | Sequence[float] = "pair",
        base_speed: float = 0.0,
        base_rate: float = 0.0,
        prefilter: bool = True,
        precompile: bool = True,
        dtype: Any = None,
    ):
        self.robot = robot
        self.control_period = _check_period(control_period)
        margin = float(margin)
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin: must be a finite number >= 0 metres, got {margin!r}")
        self.margin = margin
        P = len(robot.pairs)
        if P == 0:
            raise ValueError("robot: has no checked pairs; nothing to monitor")
        self.scalar_threshold = scalar_threshold(robot, self.control_period)
        if isinstance(threshold, str):
            if threshold == "pair":
                base = pair_thresholds(
                    robot, self.control_period, base_speed=base_speed, base_rate=base_rate
                )
            elif threshold == "scalar":
                base = np.full(P, self.scalar_threshold)
            else:
                raise ValueError(
                    f"threshold: expected 'pair', 'scalar' or numbers, got {threshold!r}"
                )
        else:
            try:
                base = np.broadcast_to(np.asarray(threshold, np.float64), (P,)).copy()
            except ValueError:
                raise ValueError(
                    f"threshold: expected a scalar or {P} values (one per checked pair), got shape "
                    f"{np.shape(threshold)}"
                ) from None
            if not np.all(np.isfinite(base)) or np.any(base < 0):
                raise ValueError("threshold: values must be finite and >= 0 metres")
        self.thresholds = base + margin
        self._thr_list = self.thresholds.tolist()
        self._thr64 = np.ascontiguousarray(self.thresholds, np.float64)
        self.pair_names: tuple[tuple[str, str], ...] = robot.pair_names
        self.dtype = jnp.dtype(dtype if dtype is not None else jnp.result_type(float))
        self._np_dtype = np.dtype(self.dtype)
        self.dof = robot.dof
        self._qshape = (robot.dof,)
        self._thr_device = jnp.asarray(self.thresholds, self.dtype)
        self.prefilter = bool(prefilter)
        self._exe: dict[str, Any] = {}
        self._P = P
        # No base pose = the identity pose: one compiled form serves both (the quaternion to
        # matrix conversion costs far less than a second executable would).
        # On the device once: a NumPy argument costs a host-to-device copy per call.
        self._identity_np = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], self._np_dtype)
        self._identity = jnp.asarray(self._identity_np)
        # On the CPU, q goes in through one host buffer that a device array aliases (zero-copy):
        # a NumPy argument costs a host-to-device transfer per call, a few microseconds of the
        # step. The lock keeps concurrent steps from sharing the buffer.
        self._lock = threading.Lock()
        self._qbuf, self._qdev = _aliased_buffer(self._qshape, self._np_dtype)
        self._fast: Any = None  # the pose7 executables, once compiled
        if precompile:
            self._compiled("pose7")

    # --- compiled single-configuration check ------------------------------------------

    def _compiled(self, form: str):
        """``(host, budget, every_pair)`` steps for a base-pose form (the first two None without
        prefilter): the compiled host step of the certified bounds
        (:mod:`jaxcollide.realtime_host`) and two jitted steps, each called once here with the
        argument kinds :meth:`step` passes (NumPy ``q``; the base pose as the persistent device
        identity or as NumPy), so that no later call traces or compiles."""
        exe = self._exe.get(form)
        if exe is None:
            every = _step_jit(_exact_step_fn, self.robot)
            steps = [every]
            host = budget = None
            if self.prefilter:
                host = realtime_host.host_step(self.robot)
                budget = realtime.step_function(self.robot, realtime.BUDGET)
                steps.append(budget)
            q = np.zeros(self._qshape, self._np_dtype)
            # q as step passes it: the aliased device array (a committed array: a program of
            # its own, distinct from the one a NumPy q gets), else NumPy
            qs = [q] if self._qdev is None else [self._qdev]
            if form == "pose7":
                bases = [self._identity, self._identity_np]
            else:
                bases = [np.eye(4, dtype=self._np_dtype)]
            with self._lock:
                if self._qbuf is not None:
                    self._qbuf[...] = 0
                for f in steps:
                    for qq in qs:
                        for b in bases:
                            jax.block_until_ready(f(qq, b, self._thr_device))
                if host is not None:
                    host.decide(q, bases[-1], self._thr64)
            exe = self._exe[form] = (host, budget, every)
            if form == "pose7":
                self._fast = exe
        return exe

    def _device_q(self, q):
        """``q`` as the jitted steps take it: copied into the aliased host buffer (its device
        array returned), or ``q`` itself where there is none. Under the lock."""
        if self._qbuf is None:
            return q
        self._qbuf[...] = q
        return self._qdev

    def _decide(self, exe, q, base, base_host) -> Decision:
        host, budget, every = exe
        src = (self, q, base)
        with self._lock:
            if host is not None:
                v = realtime.read(host.decide(q, base_host, self._thr64), self._P)
                by = "bound"
                if v.how == realtime.OPEN:
                    qa = self._device_q(q)
                    v = realtime.read(
                        np.asarray(budget(qa, base, self._thr_device)).tolist(), self._P
                    )
                    by = "exact"
                if v.how != realtime.OPEN:
                    t = self._thr_list[v.pair]
                    if v.how == realtime.NON_FINITE:
                        by = "non-finite"
                    return Decision(v.abort, by, v.pair, v.lower + t, v.upper + t,
                                    v.within_limits, src)  # fmt: skip
            # Every pair exactly: more shape pairs straddled their thresholds than the budget holds.
            out = np.asarray(every(self._device_q(q), base, self._thr_device)).tolist()
        abort, crit, dcrit, _, _, _, within = out
        crit = int(crit)
        finite = (
            math.isfinite(dcrit)
            and bool(np.all(np.isfinite(q)))
            and bool(np.all(np.isfinite(np.asarray(base))))
        )
        by = "every pair" if finite else "non-finite"
        return Decision(bool(abort), by, crit, dcrit, dcrit, bool(within), src)

    def exact_distances(self, q, base_pose=None) -> np.ndarray:
        """``(P,)`` exact signed distance of every checked pair at ``q`` (float64 NumPy, metres):
        what :class:`Decision` reports on request. Not for the control loop (every pair's exact
        kernel: RESULTS.md, Monitor latency)."""
        q = as_numbers(q).astype(self._np_dtype, copy=False)
        if base_pose is not None:
            base_pose = np.asarray(base_pose, self._np_dtype)
        return np.asarray(_distances_jit(self.robot, q, base_pose), np.float64)

    def step(self, q, base_pose=None) -> Decision:
        """Check one configuration (s1–s2) and decide whether to abort (s4).

        Args:
          q: ``(dof,)`` joint values (radians / metres), NumPy or a list.
          base_pose: None (identity), ``(7,)`` ``[x, y, z, qw, qx, qy, qz]`` or ``(4, 4)``.

        Returns:
          a :class:`Decision`. NaN/inf anywhere → ``abort=True``. Wrong shapes raise ValueError.
        """
        if not (type(q) is np.ndarray and q.dtype == self._np_dtype and q.shape == self._qshape):
            q = as_numbers(q).astype(self._np_dtype, copy=False)
            if q.shape != self._qshape:
                raise ValueError(f"q: expected shape ({self.dof},), got {q.shape}")
        if base_pose is None:
            return self._decide(self._fast or self._compiled("pose7"), q, self._identity, None)
        b = as_numbers(base_pose, "base_pose").astype(self._np_dtype, copy=False)
        form = _validate_base_np(b, "base_pose")
        if b.ndim != (1 if form == "pose7" else 2):
            raise ValueError(f"base_pose: expected one pose, got shape {b.shape}")
        return self._decide(self._compiled(form), q, b, b)

    # --- batched trajectory check -----------------------------------------------------

    def evaluate(self, trajectory, base_poses=None) -> Trace:
        """Check every step of a trajectory in one batched call, with exact distances.

        Args:
          trajectory: ``(N, dof)`` joint values, one row per control period.
          base_poses: None, one pose (``(7,)`` / ``(4, 4)``) for all steps, or one per step
            (``(N, 7)`` / ``(N, 4, 4)``).

        Returns:
          a :class:`Trace` of NumPy arrays. The batch is padded to a power of two >= 64 (repeating
          the last row) and runs in chunks of at most 4096 rows (bounded memory); trajectories of
          similar length share one compiled function.
        """
        qs = as_numbers(trajectory, "trajectory").astype(self._np_dtype, copy=False)
        if qs.ndim != 2 or qs.shape[1] != self.dof or qs.shape[0] < 1:
            raise ValueError(
                f"trajectory: expected shape (N, {self.dof}) with N >= 1, got {qs.shape}"
            )
        n = qs.shape[0]
        if base_poses is None:
            bases = np.broadcast_to(self._identity_np, (n, 7))
        else:
            bases = as_numbers(base_poses, "base_poses").astype(self._np_dtype, copy=False)
            form = _validate_base_np(bases, "base_poses")
            one = 1 if form == "pose7" else 2
            if bases.ndim == one:  # one pose for every step
                bases = np.broadcast_to(bases, (n, *bases.shape))
            elif not (bases.ndim == one + 1 and bases.shape[0] == n):
                raise ValueError(
                    f"base_poses: expected one pose or one per step ({n}), got shape {bases.shape}"
                )
        # Pad to a power of two (at most _MAX_CHUNK) and run fixed-size chunks: few compilations,
        # bounded memory (one chunk's intermediates) however long the trajectory.
        size = min(max(_MIN_BUCKET, 1 << (n - 1).bit_length()), _MAX_CHUNK)
        total = -(-n // size) * size
        if total > n:
            qs = np.concatenate([qs, np.repeat(qs[-1:], total - n, axis=0)])
            bases = np.concatenate([bases, np.repeat(bases[-1:], total - n, axis=0)])
        parts = [
            jax.device_get(
                program_cache.run(
                    _batch_jit,
                    self.robot,
                    qs[lo : lo + size],
                    bases[lo : lo + size],
                    self._thr_device,
                )
            )
            for lo in range(0, total, size)
        ]
        abort, d, crit, dmin = (np.concatenate(x) for x in zip(*parts, strict=True))
        crit = np.asarray(crit[:n], np.int64)
        # The limits in the trajectory's dtype (rounding is monotone: a value within the float64
        # limits stays within the rounded ones).
        lo, hi = (np.asarray(x, self._np_dtype) for x in (self.robot.q_lower, self.robot.q_upper))
        return Trace(
            abort=np.asarray(abort[:n], bool),
            distances=np.asarray(d[:n]),
            pair_index=crit,
            min_distance=np.asarray(dmin[:n]),
            threshold=self.thresholds[crit],
            within_limits=np.all((qs[:n] >= lo) & (qs[:n] <= hi), axis=-1),
        )

    def run(self, trajectory, base_poses=None) -> int | None:
        """Index of the first step that aborts (s4), or None if the whole trajectory is safe.

        Evaluates all steps in one batched call (:meth:`evaluate`), then finds the first abort.
        """
        abort = self.evaluate(trajectory, base_poses).abort
        hits = np.flatnonzero(abort)
        return int(hits[0]) if hits.size else None
