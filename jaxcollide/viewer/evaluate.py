"""What the viewer shows at one configuration, computed with the library's exact checks.

:class:`Evaluator` compiles, once, everything one update needs (forward kinematics, the exact
per-pair distances of :func:`jaxcollide.self_collision`, the monitor's decision and the witness
points of :func:`jaxcollide.closest_points`); :meth:`Evaluator.at` then returns a
:class:`Snapshot` from cached programs only, so a slider can move at interactive rates.

Colours say how close each body is to its monitor threshold: red at or below it (or when a
distance is not finite), orange just above, fading to the neutral body colour with clearance.
Lengths in metres, angles in radians.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxcollide.check import self_collision
from jaxcollide.geometry import closest_points
from jaxcollide.monitor import Decision, Monitor

# Body colours (RGB 0-255): below the threshold, just above it, far from it, and bodies that are
# in no checked pair (nothing to colour them by).
RED = (228, 26, 28)
ORANGE = (255, 140, 0)
NEUTRAL = (141, 160, 203)
UNCHECKED = (190, 190, 190)
# Above its threshold by this much (metres) or more, a body has the neutral colour.
FADE_DISTANCE = 0.25


class Snapshot(NamedTuple):
    """The robot at one configuration, as the viewer draws it (NumPy arrays, Python floats).

    Attributes:
      q: ``(dof,)`` joint values (radians / metres).
      poses: ``(F, 4, 4)`` world pose of every frame in ``robot.frame_names`` order.
      distances: ``(P,)`` exact signed distance of every checked pair (``robot.pairs`` order).
      thresholds: ``(P,)`` the monitor's per-pair thresholds (margin included).
      min_distance: the smallest distance; closest_pair: its ``(name_a, name_b)``.
      decision: the :class:`~jaxcollide.monitor.Decision` of ``Monitor.step(q)`` (None when the
        robot has no thresholds, see :attr:`Evaluator.note`).
      body_margin: ``(B,)`` per body, the least ``distance - threshold`` over its checked pairs
        (+inf for a body in no checked pair, -inf where a distance is not finite).
      colors: ``(B, 3)`` uint8 body colours (:func:`clearance_color`).
      witness: ``(p_a, p_b)`` world points of the closest pair (``p_b = p_a + distance * normal``),
        from :func:`jaxcollide.closest_points` on its closest two shapes; None if not finite.
      within_limits: every joint value inside the robot's limits.
    """

    q: np.ndarray
    poses: np.ndarray
    distances: np.ndarray
    thresholds: np.ndarray
    min_distance: float
    closest_pair: tuple[str, str]
    decision: Decision | None
    body_margin: np.ndarray
    colors: np.ndarray
    witness: tuple[np.ndarray, np.ndarray] | None
    within_limits: bool


def clearance_color(margin: float) -> tuple[int, int, int]:
    """The colour of a body ``margin`` metres above its threshold (red at or below it, or NaN)."""
    if math.isinf(margin) and margin > 0:
        return UNCHECKED
    if not margin > 0:  # at or below the threshold, or NaN
        return RED
    t = min(margin / FADE_DISTANCE, 1.0)
    return tuple(round(a + t * (b - a)) for a, b in zip(ORANGE, NEUTRAL, strict=True))


class Evaluator:
    """Compiled evaluation of one configuration of ``robot`` for the viewer.

    Args:
      robot: a :class:`~jaxcollide.robot.Robot` with at least one checked pair.
      control_period: the monitor's control period T (seconds) for the eq. 3 thresholds.
      margin: extra safety margin (metres) added to every threshold.

    Building it compiles every program :meth:`at` runs (a few seconds for the paper arm); each
    :meth:`at` afterwards is a handful of cached calls. A robot whose thresholds cannot be
    computed (a joint without a velocity limit) is still shown: its thresholds are the margin
    alone, ``decision`` is None and :attr:`note` says why.
    """

    def __init__(self, robot, control_period: float = 0.1, margin: float = 0.0):
        if len(robot.pairs) == 0:
            raise ValueError(f"robot {robot.name!r} has no checked pairs: nothing to show")
        self.robot = robot
        self.control_period = float(control_period)
        self.note = ""
        try:
            self.monitor: Monitor | None = Monitor(robot, control_period, margin=margin)
            self.thresholds = np.asarray(self.monitor.thresholds, np.float64)
        except ValueError as err:
            if "velocity" not in str(err) and "limit" not in str(err):
                raise
            self.monitor = None
            self.thresholds = np.full(len(robot.pairs), float(margin))
            self.note = f"no monitor thresholds ({str(err).splitlines()[0]})"
        # (B, P) which pairs each body is in.
        P = len(robot.pairs)
        self._member = np.zeros((len(robot.bodies), P), bool)
        self._member[robot.pairs[:, 0], np.arange(P)] = True
        self._member[robot.pairs[:, 1], np.arange(P)] = True
        self._fk = jax.jit(lambda q: robot.fk(q))
        q0 = np.clip(np.zeros(robot.dof), robot.q_lower, robot.q_upper)
        first = self.at(q0)  # compiles fk, the report and the monitor
        for p in range(P):  # and closest_points for every kind pair, in either order
            self._witness(first.poses, p)

    def at(self, q: Any) -> Snapshot:
        """The :class:`Snapshot` at ``q`` (``(dof,)``); ValueError for a wrong length."""
        robot = self.robot
        q = np.asarray(q, np.float64).reshape(-1)
        if q.shape != (robot.dof,):
            raise ValueError(f"q: the robot has {robot.dof} joints, got {q.size} values")
        poses = np.asarray(self._fk(q), np.float64)
        report = self_collision(robot, q)
        d = np.asarray(report.distances, np.float64)
        closest = int(report.closest_pair)
        decision = None if self.monitor is None else self.monitor.step(q)
        gap = np.where(np.isfinite(d), d - self.thresholds, -np.inf)
        body_margin = np.where(self._member, gap[None, :], np.inf).min(axis=1)
        colors = np.array([clearance_color(float(m)) for m in body_margin], np.uint8)
        return Snapshot(
            q=q,
            poses=poses,
            distances=d,
            thresholds=self.thresholds,
            min_distance=float(report.min_distance),
            closest_pair=robot.pair_names[closest],
            decision=decision,
            body_margin=body_margin,
            colors=colors,
            witness=self._witness(poses, closest),
            within_limits=bool(report.within_limits),
        )

    def _witness(self, poses: np.ndarray, pair: int):
        """World witness points of the closest shapes of body pair ``pair`` (None if not finite)."""
        robot = self.robot
        ia, ib = (int(i) for i in robot.pairs[pair])
        best = None
        for sa in self.world_shapes(poses, ia):
            for sb in self.world_shapes(poses, ib):
                r = closest_points(sa, sb)
                dist = float(r.distance)
                if math.isfinite(dist) and (best is None or dist < best[0]):
                    best = (dist, np.asarray(r.p_a, np.float64), np.asarray(r.p_b, np.float64))
        return None if best is None else (best[1], best[2])

    def world_shapes(self, poses: np.ndarray, body: int) -> list:
        """The shapes of body ``body`` moved into the world by its frame's pose in ``poses``."""
        robot = self.robot
        T = poses[robot.body_frame[body]]
        return [move_shape(s, T) for s in robot.bodies[body].shapes]


def move_shape(shape, T: np.ndarray):
    """A local shape (NumPy fields) moved by the rigid transform ``T`` (4x4), in NumPy float64."""
    R, t = T[:3, :3], T[:3, 3]
    kind = shape.kind
    if kind in ("cylinder", "capsule"):
        fields = (R @ shape.p0 + t, R @ shape.p1 + t, np.float64(shape.radius))
    elif kind == "sphere":
        fields = (R @ shape.center + t, np.float64(shape.radius))
    else:
        fields = (R @ shape.center + t, R @ shape.rotation, np.asarray(shape.half_extents))
    return type(shape).tree_unflatten(None, fields)
