"""The real-time step's certified bounds as compiled CPU code: one configuration decided in a few
microseconds, without a jitted call's dispatch cost (RESULTS.md, Monitor latency).

The same bounds as :mod:`jaxcollide.realtime`, in float64 whatever the robot's dtype, one shape pair
at a time and with the work adapted to the pair:

* **lower bounds** of a pair's signed distance: its enclosing capsules' distance, and ``-h_A(n) -
  h_B(-n)`` (``h`` a support function) along the direction ``n`` between the
  alternating-projection points below (any unit ``n`` bounds the signed distance from below,
  separated or penetrating);
* **upper bounds**: the distance of inscribed capsules, and the distance between two points that
  lie in the two shapes, reached by alternating projection.

Capsules and spheres are their own capsules: their pairs get the exact distance. A shape pair
whose cheap bounds straddle its threshold runs projection rounds, each tightening both bounds, until
its bounds decide it or :data:`MAX_ROUNDS` have run (then the step is left open for the exact
kernels: :mod:`jaxcollide.realtime`'s budget step). Refining to a tolerance, rounds run until the
bounds are within it (a distance to that tolerance, for separated pairs), at most
:data:`REFINE_ROUNDS`.
Each bound carries a slack of a few float64 ulps of its coordinates' scale on its safe side.

:class:`HostStep` packs a robot once (NumPy arrays) and its :meth:`HostStep.decide` fills the
vector :func:`jaxcollide.realtime.read` reads, exactly as :func:`jaxcollide.realtime.decide_fn`
lays it out. The code is compiled by numba on first use and cached on disk.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np

from jaxcollide.bounds import CLOSED_FORM_KINDS
from jaxcollide.robot import Robot

CYLINDER, CAPSULE, SPHERE, BOX = range(4)
DECIDE, REFINE, MINIMUM = range(3)  # the kernel's modes
KIND_CODE = {"cylinder": CYLINDER, "capsule": CAPSULE, "sphere": SPHERE, "box": BOX}

MAX_ROUNDS = 256
"""Alternating-projection rounds per shape pair and step, at most (the step's work bound)."""

REFINE_ROUNDS = 256
"""Rounds per shape pair, at most, when refining to a tolerance (a distance, not a decision)."""

_REC = 16  # a shape's record: p0 | centre (0:3), p1 | box axes (3:12), radius (6), half extents


_KERNEL = None


def _compile():
    """The numba kernel (compiled, or loaded from numba's cache, on first use)."""
    global _KERNEL
    if _KERNEL is None:
        from jaxcollide import realtime_kernels as k

        _KERNEL = k
    return _KERNEL


class HostStep:
    """A robot packed for the compiled step (built once; see the module docstring)."""

    def __init__(self, robot: Robot):
        kin = robot.kinematics
        J = len(kin.joints)
        parent = np.asarray(kin.frame_parent, np.int64)
        if any(int(parent[k + 1]) > k for k in range(J)):
            raise ValueError("realtime_host: joints are not in tree order (internal error)")
        self.P = len(robot.pairs)
        jtype = np.zeros(J, np.int64)
        jO = np.zeros((J, 3, 3))
        jOt = np.zeros((J, 3))
        jB = np.zeros((J, 3, 3))
        jC = np.zeros((J, 3, 3))
        jOu = np.zeros((J, 3))
        jq = np.zeros(J, np.int64)
        joff = np.zeros(J)
        for k, j in enumerate(kin.joints):
            O = np.asarray(j.origin, np.float64)
            jO[k], jOt[k] = O[:3, :3], O[:3, 3]
            jq[k] = int(kin.joint_q_index[k])
            joff[k] = float(j.offset)
            if not j.movable:
                continue
            u = np.asarray(j.axis, np.float64)
            if j.type == "prismatic":
                jtype[k] = 2
                jOu[k] = O[:3, :3] @ u
            else:
                jtype[k] = 1
                K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
                jB[k], jC[k] = O[:3, :3] @ K, O[:3, :3] @ K @ K
        self.joints = (jtype, parent[1 : J + 1].copy(), jO, jOt, jB, jC, jOu, jq, joff)
        kinds, frames, geom = [], [], []
        for grp in robot.groups:
            for a, b in zip(grp.ia, grp.ib, strict=True):
                row_k, row_f, row_g = [], [], []
                for kind, i in ((grp.kind_a, int(a)), (grp.kind_b, int(b))):
                    st = robot.shape_stacks[kind]
                    rec = np.zeros(_REC)
                    if kind in ("cylinder", "capsule"):
                        rec[0:3], rec[3:6] = st["p0"][i], st["p1"][i]
                        rec[6] = st["radius"][i]
                    elif kind == "sphere":
                        rec[0:3] = rec[3:6] = st["center"][i]
                        rec[6] = st["radius"][i]
                    else:
                        rot = np.asarray(st["rotation"][i], np.float64)
                        rec[0:3] = st["center"][i]
                        rec[3:12] = rot.T.reshape(-1)  # the box axes (rot's columns), one by one
                        rec[12:15] = st["half_extents"][i]
                    row_k.append(KIND_CODE[kind])
                    row_f.append(int(np.asarray(st["frame"])[i]))
                    row_g.append(rec)
                kinds.append(row_k)
                frames.append(row_f)
                geom.append(row_g)
        S = len(kinds)
        self.kinds = np.asarray(kinds, np.int64).reshape(S, 2)
        self.frames = np.asarray(frames, np.int64).reshape(S, 2)
        self.geom = np.asarray(geom, np.float64).reshape(S, 2, _REC)
        self.closed = np.asarray(
            [a in CLOSED_FORM_KINDS and b in CLOSED_FORM_KINDS
             for grp in robot.groups for a, b in [(grp.kind_a, grp.kind_b)] * len(grp)],
            np.bool_,
        ).reshape(S)  # fmt: skip
        self.has_world = bool((self.frames == 0).any())
        self.owner = np.asarray(robot.shape_pair_owner, np.int64)
        self.q_lower = np.asarray(robot.q_lower, np.float64)
        self.q_upper = np.asarray(robot.q_upper, np.float64)
        # scratch, reused by every call under the lock
        self._lock = threading.Lock()
        self._lo = np.empty(S)
        self._up = np.empty(S)
        self._out = np.empty(9 + 2 * self.P)
        self._zeros = np.zeros(self.P)
        self._work = np.empty(12 * (J + 2) + 72)  # the kernel's scratch (see its decide)
        self._T = np.eye(4)
        self._eye = np.eye(4)

    def base_matrix(self, base) -> np.ndarray:
        """``T_world_base (4, 4)`` float64 of a base pose (None, ``(7,)`` or ``(4, 4)``), in the
        reused scratch matrix; the quaternion is normalised as
        :func:`jaxcollide.kinematics.pose_to_matrix` does."""
        if base is None:
            return self._eye  # never written: the kernel only reads T
        T = self._T
        b = np.asarray(base, np.float64)
        if b.shape == (4, 4):
            T[...] = b
            return T
        _compile().pose_matrix(b, T)
        return T

    def _run(self, q, base, thr, mode, tol):
        k = _KERNEL or _compile()
        q = np.asarray(q, np.float64)
        T = self.base_matrix(base)
        rounds = MAX_ROUNDS if mode == DECIDE else REFINE_ROUNDS
        k.decide(q, T, thr, mode, tol, rounds, self.has_world, *self.joints, self.kinds,
                 self.frames, self.geom, self.closed, self.owner, self.q_lower, self.q_upper,
                 self._lo, self._up, self._out, self._work)  # fmt: skip

    def decide(self, q, base, thr: np.ndarray) -> list:
        """The :func:`jaxcollide.realtime.read` vector (a list) of one configuration ``q (dof,)``
        against ``thr (P,)`` (float64 NumPy), the base pose as for :meth:`base_matrix`."""
        with self._lock:
            self._run(q, base, thr, DECIDE, -1.0)
            return self._out.tolist()

    def bounds(self, q, base=None, thr=None, *, tol: float | None = None, minimum: bool = False):
        """``(lower, upper, n_open)``: every shape pair's certified bounds ``(S,)`` (in
        ``robot.groups`` order, copies) and how many shape pairs were left open. ``tol`` None:
        as :meth:`decide` leaves them against ``thr`` (default zeros); else refined to within
        ``tol`` metres, every shape pair or (``minimum``) those that may be the closest."""
        thr = np.zeros(self.P) if thr is None else np.asarray(thr, np.float64)
        mode = DECIDE if tol is None else (MINIMUM if minimum else REFINE)
        with self._lock:
            self._run(q, base, thr, mode, -1.0 if tol is None else float(tol))
            return self._lo.copy(), self._up.copy(), int(self._out[8])

    def pair_bounds(self, q, base=None, *, tol: float, minimum: bool = False):
        """``(lower, upper, n_open)``: every body pair's certified bounds ``(P,)`` (float64 NumPy,
        the minima over its shape pairs) refined as :meth:`bounds` with ``tol``."""
        P = self.P
        with self._lock:
            self._run(q, base, self._zeros, MINIMUM if minimum else REFINE, float(tol))
            out = self._out
            return out[9 : 9 + P].copy(), out[9 + P :].copy(), int(out[8])


_STEPS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def host_step(robot: Robot) -> HostStep:
    """The :class:`HostStep` of ``robot`` (one per robot object, shared)."""
    hs = _STEPS.get(robot)
    if hs is None:
        hs = _STEPS[robot] = HostStep(robot)
    return hs
