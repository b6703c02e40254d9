"""Audit another SRDF: which of its disabled pairs collide within the joint limits.

An SRDF shipped with a robot (MoveIt's, a vendor's) disables pairs its generator judged harmless.
:func:`audit_srdf` checks each of them against the evidence of a
:class:`~jaxcollide.collision_matrix.CollisionMatrix` of the same robot (our samples, our envelopes:
the certain collision rate, the deepest certain penetration and the configuration where it
occurred) and, given a :class:`MeshChecker`, against the URDF's own collision geometry (its
meshes), with pinocchio + coal: the fraction of random configurations within the limits in which
the meshes collide, and a configuration where they do. Our envelopes contain the meshes, so a pair
that collides on the meshes collides on the envelopes too, not the other way round: the meshes
say whether the disabled pair hides a real collision.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from jaxcollide.collision_matrix import CollisionMatrix, read_srdf_disabled
from jaxcollide.robot import Robot

VERDICTS = ("collides", "may collide", "no collision found", "adjacent", "unknown link")
"""What the audit says of a disabled pair: it collides (certainly, on our envelopes or on the
meshes); only the lower bounds of our envelopes reach it ("may collide"); nothing reached it;
the pair is adjacent (not evaluated: adjacent links touch at their joint); a link is not a body
of the robot."""


@dataclass(frozen=True)
class AuditEntry:
    """One disabled pair of the audited SRDF and the evidence about it.

    Rates are fractions of samples; depths in metres (negative = penetration); configurations
    ``(dof,)`` in radians, in the robot's joint order, or None.
    """

    link1: str
    link2: str
    reason: str  # the SRDF's
    our_class: str  # the collision matrix's ("" for an unknown link)
    rate: float  # certainly in collision on our envelopes (the lower rate when on bounds)
    rate_possible: float  # possibly in collision on our envelopes
    depth: float  # deepest certain penetration sampled (the smallest upper bound)
    witness: np.ndarray | None  # where (our envelopes)
    mesh_rate: (
        float | None
    )  # of the random configurations, in collision on the meshes (None: not checked)
    mesh_witness: np.ndarray | None  # a configuration where the meshes collide (None: none found)
    verdict: str

    @property
    def collides(self) -> bool:
        """True if the pair certainly collides within the limits (envelopes or meshes)."""
        return self.verdict == "collides"


@dataclass(frozen=True)
class Audit:
    """The audit of one SRDF (:func:`audit_srdf`)."""

    srdf: str
    robot_name: str
    entries: list[AuditEntry]
    n_samples: int  # our samples (the collision matrix's)
    n_mesh: int  # configurations checked on the meshes (0: not checked)
    mesh_note: str  # why the meshes were not checked, or how they were
    joint_names: tuple[str, ...]

    def colliding(self) -> list[AuditEntry]:
        """The disabled pairs that certainly collide within the limits."""
        return [e for e in self.entries if e.collides]

    def on_meshes(self) -> list[AuditEntry]:
        """The disabled pairs that collide on the meshes."""
        return [e for e in self.entries if e.mesh_witness is not None]

    def summary(self) -> str:
        """Plain text: one line per disabled pair that collides or may, then the counts."""

        def q(x):
            return "[" + ", ".join(f"{v:.3f}" for v in x) + "]"

        n = len(self.entries)
        bad = self.colliding()
        lines = [
            f"audit of {self.srdf}: {n} disabled pairs; {len(bad)} collide within the joint "
            f"limits ({len(self.on_meshes())} on the meshes); our envelopes: {self.n_samples:,} "
            f"samples; meshes: {self.mesh_note}"
        ]
        for e in self.entries:
            if e.verdict not in ("collides", "may collide", "unknown link"):
                continue
            head = f"  {e.link1}-{e.link2} ({e.reason or 'no reason'}; ours: {e.our_class or '-'})"
            if e.verdict == "unknown link":
                lines.append(f"{head}: not a body pair of the robot (a link without collision "
                             "geometry, or not in its URDF)")  # fmt: skip
                continue
            env = f"envelopes {e.rate:.2%}"
            if e.rate_possible != e.rate:
                env += f" .. {e.rate_possible:.2%}"
            if e.depth < 0 and e.witness is not None:
                env += f", deepest {e.depth:.4f} m at q = {q(e.witness)}"
            mesh = ""
            if e.mesh_rate is not None:
                mesh = f"; meshes {e.mesh_rate:.2%}"
                if e.mesh_witness is not None:
                    mesh += f", e.g. at q = {q(e.mesh_witness)}"
            lines.append(f"{head}: {e.verdict}: {env}{mesh}")
        counts = {v: sum(e.verdict == v for e in self.entries) for v in VERDICTS}
        lines.append("  " + ", ".join(f"{v} {c}" for v, c in counts.items() if c))
        return "\n".join(lines)


class MeshChecker:
    """Collisions of a URDF's own collision geometry (meshes and primitives), by pinocchio + coal.

    Args:
      urdf: the URDF file the robot was loaded from.
      robot: our robot of it (its joint names and order give the configurations).
      package_dirs: where ``package://`` URIs resolve.
      fixed: ``{joint: value}`` of joints our robot froze (``--fix``); other joints of the URDF
        that our robot lacks stay at pinocchio's neutral value.

    ImportError when pinocchio or coal is not installed; ValueError when the URDF cannot be read.
    """

    def __init__(
        self,
        urdf: str | os.PathLike,
        robot: Robot,
        package_dirs: Sequence[str | os.PathLike] = (),
        fixed: dict[str, float] | None = None,
    ):
        import warnings

        import coal  # noqa: F401  (pinocchio's collision backend)
        import pinocchio as pin

        self._pin = pin
        urdf = os.fspath(urdf)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pinocchio warns about package dirs it was given
                self.model = pin.buildModelFromUrdf(urdf)
                self.gmodel = pin.buildGeomFromUrdf(
                    self.model,
                    urdf,
                    pin.GeometryType.COLLISION,
                    [os.fspath(d) for d in package_dirs],
                )
        except (RuntimeError, ValueError, OSError) as err:
            raise ValueError(f"{urdf}: pinocchio cannot load it ({err})") from None
        self.robot = robot
        self._q0 = np.asarray(pin.neutral(self.model), np.float64).copy()
        self._slots = []  # (our joint index, pinocchio idx_q, nq)
        for i, name in enumerate(robot.joint_names):
            if not self.model.existJointName(name):
                raise ValueError(f"{urdf}: joint {name!r} of the robot is not in pinocchio's model")
            jm = self.model.joints[self.model.getJointId(name)]
            self._slots.append((i, jm.idx_q, jm.nq))
        for name, value in (fixed or {}).items():
            if self.model.existJointName(name):
                jm = self.model.joints[self.model.getJointId(name)]
                self._set(self._q0, jm.idx_q, jm.nq, float(value))
        self.link_of = [self.model.frames[g.parentFrame].name for g in self.gmodel.geometryObjects]

    @staticmethod
    def _set(out, idx, nq, value):
        if nq == 1:
            out[..., idx] = value
        else:  # continuous joint: (cos, sin)
            out[..., idx] = np.cos(value)
            out[..., idx + 1] = np.sin(value)

    def configurations(self, Q: np.ndarray) -> np.ndarray:
        """Our ``(N, dof)`` configurations as pinocchio's ``(N, nq)``."""
        Q = np.asarray(Q, np.float64).reshape(-1, self.robot.dof)
        out = np.repeat(self._q0[None], len(Q), axis=0)
        for i, idx, nq in self._slots:
            self._set(out, idx, nq, Q[:, i])
        return out

    def has_geometry(self, link: str) -> bool:
        """True if the URDF gives ``link`` collision geometry."""
        return link in self.link_of

    def collisions(self, pairs: Sequence[tuple[str, str]], Q: np.ndarray) -> np.ndarray:
        """``(N, len(pairs))`` bool: do the two links' collision geometries intersect at each of
        the configurations ``Q (N, dof)``? A pair whose link has no geometry never does."""
        pin = self._pin
        self.gmodel.removeAllCollisionPairs()
        groups = []
        for a, b in pairs:
            ga = [i for i, n in enumerate(self.link_of) if n == a]
            gb = [i for i, n in enumerate(self.link_of) if n == b]
            idx = []
            for i in ga:
                for j in gb:
                    self.gmodel.addCollisionPair(pin.CollisionPair(min(i, j), max(i, j)))
                    idx.append(len(self.gmodel.collisionPairs) - 1)
            groups.append(np.asarray(idx, np.int64))
        Qp = self.configurations(Q)
        out = np.zeros((len(Qp), len(pairs)), bool)
        n_cp = len(self.gmodel.collisionPairs)
        if n_cp == 0:
            return out
        data, gdata = self.model.createData(), pin.GeometryData(self.gmodel)
        flags = np.zeros(n_cp, bool)
        for k in range(len(Qp)):
            pin.computeCollisions(self.model, data, self.gmodel, gdata, Qp[k], False)
            res = gdata.collisionResults
            for c in range(n_cp):
                flags[c] = res[c].isCollision()
            for p, idx in enumerate(groups):
                out[k, p] = len(idx) > 0 and flags[idx].any()
        return out


def audit_srdf(
    matrix: CollisionMatrix,
    disabled: Iterable[Sequence[str]] | str | os.PathLike,
    meshes: MeshChecker | None = None,
    *,
    n_mesh: int = 20_000,
    seed: int = 0,
    mesh_note: str | None = None,
    name: str | None = None,
) -> Audit:
    """Check the disabled pairs of an SRDF (a path, or ``(link1, link2[, reason])`` entries)
    against ``matrix`` and, with ``meshes``, on ``n_mesh`` configurations uniform within the joint
    limits (``seed``) plus our witnesses of each pair (the configurations of its smallest lower
    and upper bounds and of the adversarial search).

    A pair "collides" when some sample certainly collides on our envelopes (its upper bound is
    negative, or, on exact distances, the adversarial search drove it into contact) or the meshes
    collide somewhere; "may collide" when only the lower bounds of our envelopes do. ``name``
    labels the SRDF in the summary (default: its path); ``mesh_note`` replaces the summary's line
    about the meshes.
    """
    from jaxcollide.sampling import sample_bounds

    is_path = isinstance(disabled, (str, os.PathLike))
    label = name or (os.fspath(disabled) if is_path else "the given pairs")
    entries = (
        read_srdf_disabled(disabled)
        if isinstance(disabled, (str, os.PathLike))
        else [tuple(e) for e in disabled]
    )
    known = set(matrix.body_names)
    rows, mesh_pairs = [], []
    for e in entries:
        if len(e) not in (2, 3):
            raise ValueError(f"disabled entry {e!r}: expected (link1, link2[, reason])")
        a, b = str(e[0]), str(e[1])
        reason = str(e[2]) if len(e) == 3 else ""
        k = matrix.index(a, b) if a in known and b in known and a != b else None
        rows.append((a, b, reason, k))
        if k is not None and matrix.reason[k] != "Adjacent":
            if meshes is not None and meshes.has_geometry(a) and meshes.has_geometry(b):
                mesh_pairs.append(k)
    mesh_pairs = sorted(set(mesh_pairs))
    mesh_rate: dict[int, float] = {}
    mesh_q: dict[int, np.ndarray] = {}
    n_checked = 0
    if meshes is not None and mesh_pairs:
        lo, hi = sample_bounds(meshes.robot)
        Q = lo + (hi - lo) * np.random.default_rng(seed).random((int(n_mesh), meshes.robot.dof))
        names = [matrix.pair_names[k] for k in mesh_pairs]
        hit = meshes.collisions(names, Q)
        n_checked = len(Q)
        # Our witnesses of each pair, checked on the meshes too (a collision there is evidence).
        W = np.stack(
            [
                np.concatenate([matrix.min_upper_q[k], matrix.min_q[k], matrix.adversarial_q[k]])
                for k in mesh_pairs
            ]
        ).reshape(len(mesh_pairs), 3, -1)
        finite = np.all(np.isfinite(W), axis=-1)
        Wq = np.where(finite[..., None], W, Q[:1][None])
        hit_w = meshes.collisions(names, Wq.reshape(-1, W.shape[-1])).reshape(
            len(mesh_pairs), 3, len(names)
        )
        for j, k in enumerate(mesh_pairs):
            mesh_rate[k] = float(hit[:, j].mean())
            at_w = np.flatnonzero(hit_w[j, :, j] & finite[j])
            if at_w.size:
                mesh_q[k] = W[j, at_w[0]]
            elif hit[:, j].any():
                mesh_q[k] = Q[np.flatnonzero(hit[:, j])[0]]
    out = []
    for a, b, reason, k in rows:
        if k is None:
            out.append(AuditEntry(a, b, reason, "", np.nan, np.nan, np.nan, None, None, None,
                                  "unknown link"))  # fmt: skip
            continue
        cls = matrix.reason[k]
        if cls == "Adjacent":
            out.append(AuditEntry(a, b, reason, cls, np.nan, np.nan, np.nan, None, None, None,
                                  "adjacent"))  # fmt: skip
            continue
        rate, hi_rate, depth = (float(x[k]) for x in (matrix.fraction, matrix.fraction_hi,
                                                      matrix.min_upper))  # fmt: skip
        mr = mesh_rate.get(k) if k in mesh_pairs else None
        # On exact distances the search's minimum is a distance too (on bounds, a lower bound).
        searched = matrix.method == "exact" and matrix.adversarial_min[k] < 0
        certain = rate > 0 or depth < 0 or searched or k in mesh_q
        if certain:
            verdict = "collides"
        elif hi_rate > 0 or matrix.min_distance[k] < 0 or matrix.adversarial_min[k] < 0:
            verdict = "may collide"
        else:
            verdict = "no collision found"
        witness = matrix.min_upper_q[k] if depth < 0 else None
        if searched and not depth < matrix.adversarial_min[k]:
            depth, witness = float(matrix.adversarial_min[k]), matrix.adversarial_q[k]
        out.append(AuditEntry(a, b, reason, cls, rate, hi_rate, depth, witness, mr, mesh_q.get(k),
                              verdict))  # fmt: skip
    if mesh_note is None:
        mesh_note = (
            f"{n_checked:,} configurations within the limits (pinocchio + coal, seed {seed}) and "
            "our witnesses"
            if meshes is not None
            else "not checked"
        )
    return Audit(
        srdf=label,
        robot_name=matrix.robot_name,
        entries=out,
        n_samples=matrix.n_samples,
        n_mesh=n_checked,
        mesh_note=mesh_note,
        joint_names=matrix.joint_names,
    )
