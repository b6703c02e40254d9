"""Which body pairs can collide: the allowed-collision matrix, and SRDF files.

An allowed-collision matrix is a safety document: a disabled pair is a collision nobody checks.
:func:`collision_matrix` therefore disables a pair only on evidence, in this order:

``Adjacent``
    rigidly attached or joined by one joint (the robot's own rule); not evaluated.
``Always``
    certainly in collision in at least ``always_fraction`` (default 95 %) of the samples.
``Never``
    never closer than ``clearance``, in any sample **and** under an adversarial search. The monitor
    aborts when a pair comes within its threshold (:mod:`jaxcollide.monitor`, eq. 3), so the
    default clearance is the monitor's largest per-pair threshold (``control_period`` 0.1 s) plus
    ``margin`` (0.05 m); ``clearance=0`` asks for "never in contact".
``Checked``
    everything else. A pair that overlaps at the default configuration but collides in fewer
    samples stays checked (MoveIt's "Default" rule would disable it): the matrix reports it with
    its collision rate and deepest penetration (:meth:`CollisionMatrix.at_default`).

The default configuration is ``q = 0`` where 0 lies within a joint's limits and the middle of the
range where it does not (:func:`default_configuration`); ``default=`` sets another.

Distances. ``method="bounds"`` (``"auto"`` picks it for robots with cylinders or boxes, whose exact
kernels are the expensive ones) samples closed forms only, all from one forward kinematics per
configuration: a LOWER bound (the larger of :func:`jaxcollide.bounds.pair_lower_bounds` and the
distance of the enclosing capsules and spheres of :func:`jaxcollide.bounds.bound_robots`) and an
UPPER bound (the inscribed capsules and spheres). Every decision stays on the safe side:
``Always`` counts only samples whose upper bound collides, ``Never`` needs the lower bound beyond
the clearance everywhere, and the colliding fraction is bracketed (``fraction .. fraction_hi``).
``method="exact"`` samples the exact kernels.

Sampling: ``n_samples`` configurations uniform within the joint limits (:mod:`jaxcollide.sampling`),
evaluated in chunks by :func:`jaxcollide.sharding.map_chunks` (sharded over a device mesh if given).
Per pair: the number of samples certainly and possibly in collision and within the clearance, the
smallest lower bound and the smallest upper bound (the deepest certain penetration), each with the
configuration where it was seen.

Adversarial search: for every pair that sampling would call ``Never``, the sampled distance (the
lower bound, or the exact one) is minimised over ``q`` by projected Adam (optax; projection = clip
into the limits) from ``n_seeds`` starts (the closest sample and random ones). One jitted program
per robot runs eight pairs at a time. A pair driven within the clearance stays ``Checked`` and is
listed in :attr:`CollisionMatrix.flagged`; one that survives is "not found within the clearance",
which is what ``Never`` means here.

SRDF: :meth:`CollisionMatrix.write_srdf` writes a ``<disable_collisions>`` per disabled pair, each
after a comment with its evidence; :meth:`CollisionMatrix.write_report` writes every pair's
evidence as CSV; :func:`read_srdf_disabled` reads an SRDF's pairs and :func:`apply_disabled` builds a
robot checking all pairs but those. :mod:`jaxcollide.audit` checks another SRDF's disabled pairs.
"""

from __future__ import annotations

import csv
import functools
import math
import os
import time
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide.bounds import BOUND_METHODS, CLOSED_FORM_KINDS, bound_robots, pair_lower_bounds
from jaxcollide.robot import Body, Robot
from jaxcollide.sampling import sample_bounds, sample_q, sampler_args
from jaxcollide.sharding import Static, map_chunks

REASONS = ("Adjacent", "Default", "Always", "Never", "Checked")
"""The reasons an SRDF may give (MoveIt's); :func:`collision_matrix` assigns all but Default."""
CLASSES = ("Adjacent", "Always", "Never", "Checked")
"""The classes :func:`collision_matrix` assigns."""
METHODS = BOUND_METHODS
DEFAULT_PERIOD = 0.1  # s; the control period the default clearance is computed for
DEFAULT_MARGIN = 0.05  # m; added to the monitor's largest threshold for the default clearance
SEARCH_ROWS = 8  # pairs per call of the adversarial search's one compiled program
EXTRA_ROWS = 8  # configurations evaluated beside every sampling chunk (the default pose)


# ----------------------------------------------------------------------------------------------
# Helpers shared with the maps


_FULL: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def all_pairs_robot(robot: Robot) -> Robot:
    """The same robot checking every non-adjacent body pair (the model's extra exclusions dropped).

    Cached per robot object, so repeated calls reuse the compiled evaluations.
    """
    full = _FULL.get(robot)
    if full is None:
        full = Robot(robot.kinematics, robot.bodies, exclude=(), name=robot.name)
        _FULL[robot] = full
    return full


def default_configuration(robot: Robot, q: Any = None) -> np.ndarray:
    """``(dof,)`` the default pose: ``q = 0`` where 0 is within a joint's limits, else the middle
    of its range (its finite limit when the other is infinite). With ``q`` given: ``q`` itself,
    checked (ValueError naming the joint when it lies outside the limits)."""
    lo = np.asarray(robot.q_lower, np.float64)
    hi = np.asarray(robot.q_upper, np.float64)
    if q is None:
        fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
        mid = np.where(fin_lo & fin_hi, 0.5 * (np.where(fin_lo, lo, 0) + np.where(fin_hi, hi, 0)),
                       np.where(fin_lo, lo, np.where(fin_hi, hi, 0.0)))  # fmt: skip
        return np.where((lo <= 0.0) & (0.0 <= hi), 0.0, mid)
    q = np.asarray(q, np.float64).reshape(-1)
    if q.shape != (robot.dof,):
        raise ValueError(f"default: expected {robot.dof} joint values, got {q.size}")
    for j, (v, a, b) in enumerate(zip(q, lo, hi, strict=True)):
        if not (math.isfinite(v) and a - 1e-9 <= v <= b + 1e-9):
            raise ValueError(
                f"default: joint {robot.joint_names[j]!r} = {v:.6g} is outside its limits "
                f"[{a:.6g}, {b:.6g}]"
            )
    return np.clip(q, lo, hi)


def default_clearance(
    robot: Robot, control_period: float = DEFAULT_PERIOD, margin: float = DEFAULT_MARGIN
) -> float:
    """The monitor's largest per-pair threshold over all non-adjacent pairs, plus ``margin`` (m)."""
    from jaxcollide.monitor import pair_thresholds

    full = all_pairs_robot(robot)
    if len(full.pairs) == 0:
        return float(margin)
    return float(np.max(pair_thresholds(full, control_period))) + float(margin)


# ----------------------------------------------------------------------------------------------
# Distances sampled: the bounds of one combined robot (one forward kinematics), or exact


_COMBINED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _closed_form(robot: Robot) -> bool:
    return all(s.kind in CLOSED_FORM_KINDS for b in robot.bodies for s in b.shapes)


def sampled_distances(full: Robot, method: str, upper: bool = True) -> tuple[Robot, Static]:
    """``(robot, spec)`` for :func:`pair_bounds`: what the matrix evaluates for the pairs of
    ``full`` (every non-adjacent pair of a robot, :func:`all_pairs_robot`).

    For ``"bounds"``: one robot holding each body up to three times on its frame, checking only the
    pairs of like with like, so that a single :func:`jaxcollide.bounds.pair_lower_bounds`
    evaluates every bound from one forward kinematics. The lower bound of a pair is the body's
    own (capsules and separating axes for cylinders) where neither body has a box, else that of
    the enclosing twins of :func:`jaxcollide.bounds.bound_robots` (a box's bounding sphere in
    ``pair_lower_bounds`` is looser than its enclosing capsule); the upper bound (if ``upper``)
    that of the largest inscribed twin of each body. Cached per robot, method and ``upper``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    closed = _closed_form(full)
    if method == "exact" or closed:
        return full, Static(("closed" if closed else "exact",))
    cache = _COMBINED.setdefault(full, {})
    if upper not in cache:
        outer, inner = bound_robots(full, "bounds")
        boxed = [any(s.kind == "box" for s in b.shapes) for b in full.bodies]
        parts = [("", full), (" (enclosing)", outer)] + ([(" (inscribed)", inner)] if upper else [])
        bodies = [
            Body(b.name + tag, b.frame, _largest(b.shapes) if tag == " (inscribed)" else b.shapes)
            for tag, twin in parts
            for b in twin.bodies
        ]
        n, ix = len(full.bodies), full.body_index
        keep = set()
        for a, b in full.pair_names:
            boxes = boxed[ix(a)] or boxed[ix(b)]
            keep.add((1 if boxes else 0, ix(a), ix(b)))
            if upper:
                keep.add((2, ix(a), ix(b)))
        exclude = [
            (bodies[t * n + i].name, bodies[u * n + j].name)
            for t in range(len(parts))
            for u in range(t, len(parts))
            for i in range(n)
            for j in range(i + 1 if t == u else 0, n)
            if not (t == u and (t, i, j) in keep)
        ]
        comb = Robot(full.kinematics, bodies, exclude=exclude, name=f"{full.name} (bounds)")
        tag = [p[0] for p in parts]
        lower = tuple(
            comb.pair_index(a + tag[t], b + tag[t])
            for a, b in full.pair_names
            for t in [1 if boxed[ix(a)] or boxed[ix(b)] else 0]
        )
        spec = ("bounds", lower)
        if upper:
            spec += (tuple(comb.pair_index(a + tag[2], b + tag[2]) for a, b in full.pair_names),)
        cache[upper] = (comb, Static(spec))
    return cache[upper]


def _largest(shapes) -> list:
    """The shape of largest volume among spheres and capsules: inside a body, one shape is
    enough for an upper bound (a distance to part of a body is no smaller than to all of it)."""

    def volume(s):
        r = float(s.radius)
        length = 0.0 if s.kind == "sphere" else float(np.linalg.norm(np.subtract(s.p1, s.p0)))
        return math.pi * r * r * (length + 4.0 * r / 3.0)

    return [max(shapes, key=volume)]


def pair_bounds(robot: Robot, spec: Static, q: Any) -> tuple[jax.Array, jax.Array]:
    """``(lower, upper)``, each ``(..., P)``: bounds of the signed distance of every pair of the
    robot :func:`sampled_distances` was built for (equal when exact; ``upper`` is ``lower`` when
    it was built without). Traceable."""
    mode = spec.value[0]
    if mode == "exact":
        from jaxcollide.check import pair_distances

        d = pair_distances(robot, q)
        return d, d
    d = pair_lower_bounds(robot, q)
    if mode == "closed":  # spheres and capsules: pair_lower_bounds is exact for them
        return d, d
    lower = d[..., np.asarray(spec.value[1], np.int64)]
    if len(spec.value) < 3:
        return lower, lower
    return lower, d[..., np.asarray(spec.value[2], np.int64)]


# ----------------------------------------------------------------------------------------------
# The result


def _q_text(q: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4f}" for v in np.asarray(q, np.float64)) + "]"


@dataclass(frozen=True, eq=False)
class CollisionMatrix:
    """Classification of every body pair (``a < b`` in body order), with the evidence.

    Arrays are ``(M,)`` over :attr:`pair_names` (M = N(N-1)/2 for N bodies); NaN where not
    evaluated (adjacent pairs; ``adversarial_min`` for pairs not searched). Distances in metres,
    configurations ``(M, dof)`` in radians (metres for prismatic joints).
    """

    robot_name: str
    body_names: tuple[str, ...]
    pair_names: list[tuple[str, str]]
    reason: list[str]
    fraction: np.ndarray  # fraction of samples certainly in collision (exact: in collision)
    fraction_hi: np.ndarray  # fraction possibly in collision (= fraction when exact)
    within: np.ndarray  # number of samples (possibly) closer than the clearance
    min_distance: np.ndarray  # smallest sampled distance (the lower bound if "bounds")
    min_q: np.ndarray  # (M, dof) where it was seen
    min_upper: np.ndarray  # smallest sampled upper bound: < 0 is a certain penetration this deep
    min_upper_q: np.ndarray  # (M, dof) where it was seen (the witness of that penetration)
    default_distance: np.ndarray  # at the default configuration (the upper bound if "bounds")
    default_lower: np.ndarray  # at the default configuration (the lower bound if "bounds")
    adversarial_min: np.ndarray  # smallest distance found by the adversarial search
    adversarial_q: np.ndarray  # (M, dof) where
    flagged: list[tuple[str, str]]  # sampling said Never, the search came within the clearance
    n_samples: int
    seed: int
    clearance: float
    always_fraction: float
    q_default: np.ndarray
    method: str = "exact"
    joint_names: tuple[str, ...] = ()
    adjacent_joints: dict = field(default_factory=dict)  # (a, b) -> joints between them
    search: tuple[int, int] = (0, 0)  # (starts, steps) of the adversarial search per pair
    seconds: dict[str, float] = field(default_factory=dict)

    def index(self, a: str, b: str) -> int:
        """Index into :attr:`pair_names` of the pair (either order); ValueError if unknown."""
        for k, (x, y) in enumerate(self.pair_names):
            if (x, y) in ((a, b), (b, a)):
                return k
        raise ValueError(f"no pair ({a!r}, {b!r}) among bodies {', '.join(self.body_names)}")

    def reason_of(self, a: str, b: str) -> str:
        """The class of the pair ``(a, b)``."""
        return self.reason[self.index(a, b)]

    def disabled(self) -> list[tuple[str, str, str]]:
        """``[(a, b, reason)]`` for every pair that need not be checked (all but ``Checked``)."""
        return [
            (a, b, r)
            for (a, b), r in zip(self.pair_names, self.reason, strict=True)
            if r != "Checked"
        ]

    def checked(self) -> list[tuple[str, str]]:
        """The pairs to check."""
        return [p for p, r in zip(self.pair_names, self.reason, strict=True) if r == "Checked"]

    def counts(self) -> dict[str, int]:
        """Number of pairs per class."""
        return {r: self.reason.count(r) for r in CLASSES}

    def overlaps_default(self, k: int) -> str:
        """``"yes"`` if pair ``k`` certainly overlaps at the default configuration, ``"maybe"``
        if only its lower bound does (bounds), else ``""``."""
        if self.default_distance[k] < 0:
            return "yes"
        return "maybe" if self.default_lower[k] < 0 else ""

    def at_default(self) -> list[tuple[str, str, float, float]]:
        """``[(a, b, collision rate, deepest penetration)]`` of the checked pairs that overlap
        (or, on bounds, may overlap) at the default configuration, which MoveIt's "Default" rule
        would disable: the rate is the certain fraction, the depth the smallest upper bound
        sampled (a penetration at least that deep was seen when it is negative)."""
        return [
            (a, b, float(self.fraction[k]), float(self.min_upper[k]))
            for k, (a, b) in enumerate(self.pair_names)
            if self.reason[k] == "Checked" and self.overlaps_default(k)
        ]

    def evidence(self, k: int) -> str:
        """One line of evidence for pair ``k`` (what the SRDF comment of a disabled pair says)."""
        r, n = self.reason[k], self.n_samples
        a, b = self.pair_names[k]
        if r == "Adjacent":
            joints = self.adjacent_joints.get((a, b), ())
            return (
                f"Adjacent: joined by joint {joints[0]}"
                if joints
                else "Adjacent: rigidly attached (no joint between them)"
            )
        bound = " (lower bound)" if self.method == "bounds" else ""
        closest = (
            f"smallest distance {self.min_distance[k]:.4g} m{bound} at q = {_q_text(self.min_q[k])}"
        )
        if r == "Always":
            hi = f" ({self.fraction_hi[k]:.2%} possibly)" if self.method == "bounds" else ""
            return (
                f"Always: in collision in {self.fraction[k]:.2%} of {n:,} samples{hi} "
                f"(seed {self.seed}); deepest {self.min_upper[k]:.4g} m at q = "
                f"{_q_text(self.min_upper_q[k])}"
            )
        text = (
            f"{r}: {int(self.within[k]):,} of {n:,} samples (seed {self.seed}) within the "
            f"clearance {self.clearance:.4g} m, {self.fraction[k]:.2%} in collision; {closest}"
        )
        if np.isfinite(self.adversarial_min[k]):
            starts, steps = self.search
            text += (
                f"; adversarial search ({starts} starts x {steps} steps): smallest "
                f"{self.adversarial_min[k]:.4g} m at q = {_q_text(self.adversarial_q[k])}"
            )
        return text

    def summary(self) -> str:
        """A plain-text table: one line per pair, then the checked pairs that overlap at the
        default configuration."""
        bounds = self.method == "bounds"
        lines = [
            f"{self.robot_name}: {len(self.pair_names)} body pairs, {self.n_samples:,} samples "
            f"(seed {self.seed}), clearance {self.clearance:.4f} m, Always at >= "
            f"{self.always_fraction:.0%}; distances {self.method}"
            + (" (min sampled = lower bound; colliding = certain .. possible)" if bounds else ""),
            "  " + ", ".join(f"{r} {c}" for r, c in self.counts().items()),
            f"  {'pair':<24} {'class':<9} {'colliding':>9} {'min sampled':>12} {'adversarial':>12}",
        ]
        for k, (a, b) in enumerate(self.pair_names):
            r = self.reason[k]
            if r == "Adjacent":
                lines.append(f"  {a + '-' + b:<24} {r:<9}")
                continue
            adv = self.adversarial_min[k]
            adv_s = f"{adv:12.4f}" if np.isfinite(adv) else f"{'-':>12}"
            notes = []
            if (a, b) in self.flagged:
                notes.append("flagged: the adversarial search came within the clearance")
            ov = self.overlaps_default(k)
            if ov:
                notes.append(
                    "overlaps at the default pose" + (" (bounds: maybe)" if ov == "maybe" else "")
                )
            frac = f"{self.fraction[k]:9.2%}"
            if self.fraction_hi[k] != self.fraction[k]:
                frac += f" .. {self.fraction_hi[k]:.2%}"
            lines.append(
                f"  {a + '-' + b:<24} {r:<9} {frac:>9} {self.min_distance[k]:12.4f} {adv_s}"
                + ("  <- " + "; ".join(notes) if notes else "")
            )
        dflt = self.at_default()
        if dflt:
            lines.append(
                f"  default pose q = {_q_text(self.q_default)}: {len(dflt)} pair(s) overlap there "
                "and stay checked (not Always):"
            )
            for a, b, rate, depth in dflt:
                deep = f"deepest {depth:.4f} m" if depth < 0 else "no certain penetration sampled"
                lines.append(f"    {a}-{b}: in collision in {rate:.2%} of the samples, {deep}")
        return "\n".join(lines)

    def write_srdf(self, path: str | os.PathLike) -> None:
        """Write an SRDF with one ``<disable_collisions>`` per disabled pair (see
        :meth:`disabled`), each after a comment with its evidence (:meth:`evidence`)."""
        disabled = [
            (a, b, r, self.evidence(k))
            for k, ((a, b), r) in enumerate(zip(self.pair_names, self.reason, strict=True))
            if r != "Checked"
        ]
        write_srdf(
            path,
            self.robot_name,
            disabled,
            comment=(
                f" generated by jaxcollide.collision_matrix: {self.n_samples:,} samples (seed "
                f"{self.seed}) within the joint limits, distances {self.method}, clearance "
                f"{self.clearance:.6g} m, Always at >= {self.always_fraction:g}; default pose q = "
                f"{_q_text(self.q_default)}; {len(self.checked())} pairs left checked "
            ),
        )

    REPORT_COLUMNS = (
        "link1", "link2", "class", "overlaps_default", "collision_rate",
        "collision_rate_possible", "within_clearance_rate", "smallest_distance", "q_smallest",
        "deepest_certain", "q_deepest", "default_distance_lower", "default_distance_upper",
        "adversarial_min", "q_adversarial", "flagged",
    )  # fmt: skip

    def write_report(self, path: str | os.PathLike) -> None:
        """Write every pair's evidence as CSV, one row per pair (columns :attr:`REPORT_COLUMNS`):
        its class, the certain and possible collision rates, the rate within the clearance, the
        smallest sampled distance (a lower bound with ``method="bounds"``) and the configuration
        where it occurred, the smallest upper bound (a certain penetration when negative) and
        where, the distance at the default pose, and the adversarial result. Configurations are
        space-separated joint values in radians (metres for prismatic joints), in
        :attr:`joint_names` order; empty cells where a pair was not evaluated."""

        def num(x):
            return "" if not np.isfinite(x) else f"{float(x):.6g}"

        def qs(q):
            return "" if not np.all(np.isfinite(q)) else " ".join(f"{v:.6g}" for v in q)

        n = max(self.n_samples, 1)
        with open(os.fspath(path), "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(self.REPORT_COLUMNS)
            for k, (a, b) in enumerate(self.pair_names):
                w.writerow([
                    a, b, self.reason[k], self.overlaps_default(k), num(self.fraction[k]),
                    num(self.fraction_hi[k]),
                    "" if self.reason[k] == "Adjacent" else num(self.within[k] / n),
                    num(self.min_distance[k]), qs(self.min_q[k]), num(self.min_upper[k]),
                    qs(self.min_upper_q[k]), num(self.default_lower[k]),
                    num(self.default_distance[k]), num(self.adversarial_min[k]),
                    qs(self.adversarial_q[k]), "yes" if (a, b) in self.flagged else "",
                ])  # fmt: skip


# ----------------------------------------------------------------------------------------------
# SRDF


def write_srdf(
    path: str | os.PathLike,
    robot_name: str,
    disabled: Iterable[Sequence[str]],
    comment: str | None = None,
) -> None:
    """Write ``<robot name=...>`` with ``<disable_collisions link1 link2 reason/>`` per entry.

    ``disabled``: ``(link1, link2, reason)`` triples, or ``(link1, link2, reason, evidence)``
    with a comment written before the element; reason one of ``REASONS`` except "Checked".
    """
    root = ET.Element("robot", {"name": str(robot_name)})
    if comment:
        root.append(ET.Comment(_comment_text(comment)))
    for k, entry in enumerate(disabled):
        if len(entry) not in (3, 4):
            raise ValueError(f"disabled[{k}]: expected (link1, link2, reason), got {entry!r}")
        a, b, r = (str(x) for x in entry[:3])
        if r not in REASONS or r == "Checked":
            raise ValueError(f"disabled[{k}]: reason must be one of {REASONS[:-1]}, got {r!r}")
        if len(entry) == 4 and entry[3]:
            root.append(ET.Comment(_comment_text(f" {entry[3]} ")))
        ET.SubElement(root, "disable_collisions", {"link1": a, "link2": b, "reason": r})
    ET.indent(root)
    ET.ElementTree(root).write(os.fspath(path), encoding="utf-8", xml_declaration=True)


def _comment_text(text: str) -> str:
    # XML comments may not hold "--" nor end with "-".
    text = str(text).replace("--", "- -")
    return text + " " if text.endswith("-") else text


def read_srdf_disabled(path: str | os.PathLike) -> list[tuple[str, str, str]]:
    """The ``(link1, link2, reason)`` of every ``<disable_collisions>`` in an SRDF file.

    The SRDF reader of :mod:`jaxcollide.urdf` (one reader in the package); ValueError naming the file
    when it is missing or malformed.
    """
    from jaxcollide.urdf import read_srdf

    return read_srdf(path)


def apply_disabled(
    robot: Robot, disabled: Iterable[Sequence[str]] | str | os.PathLike | CollisionMatrix
) -> Robot:
    """A robot checking every non-adjacent pair except ``disabled``.

    ``disabled``: ``(a, b[, reason])`` entries, an SRDF path, or a :class:`CollisionMatrix`. The
    robot's own extra exclusions are *replaced* (the matrix or SRDF decides). Unknown body names
    raise ValueError naming them.
    """
    if isinstance(disabled, CollisionMatrix):
        entries = disabled.disabled()
    elif isinstance(disabled, (str, os.PathLike)):
        entries = read_srdf_disabled(disabled)
    else:
        entries = list(disabled)
    pairs = []
    for k, e in enumerate(entries):
        e = tuple(e)
        if len(e) not in (2, 3):
            raise ValueError(f"disabled[{k}]: expected (a, b[, reason]), got {e!r}")
        pairs.append(e[:2])
    return Robot(robot.kinematics, robot.bodies, exclude=pairs, name=robot.name)


# ----------------------------------------------------------------------------------------------
# The computation


def _pair_table(robot: Robot, full: Robot) -> tuple[list[tuple[str, str]], np.ndarray]:
    """All body pairs (a < b) and, for each, its index in ``full.pairs`` (-1 = adjacent)."""
    n = len(robot.bodies)
    lookup = {tuple(p): k for k, p in enumerate(full.pairs.tolist())}
    names, where = [], []
    for i in range(n):
        for j in range(i + 1, n):
            names.append((robot.body_names[i], robot.body_names[j]))
            where.append(lookup.get((i, j), -1))
    return names, np.asarray(where, np.int64)


def _stats_chunk(idx, valid, robot, spec, key, lo, span, clearance, q_extra):
    q = sample_q(key, lo, span, idx)
    c = q.shape[0]
    d, du = pair_bounds(robot, spec, jnp.concatenate([q, q_extra.astype(q.dtype)]))
    extra_lo, extra_hi = d[c:], du[c:]  # the default pose (and padding rows)
    d, du = d[:c], du[:c]
    v = valid[:, None]
    dm = jnp.where(v, d, jnp.inf)
    dum = jnp.where(v, du, jnp.inf)
    # NaN distances (not expected from valid q) count as near (keeps the pair checked) but not as
    # certainly colliding (which could disable it as Always): fail-safe both ways.
    coll = (du < 0) & v
    coll_hi = ((d < 0) | jnp.isnan(d)) & v
    near = ((d < clearance) | jnp.isnan(d)) & v
    k = jnp.argmin(dm, axis=0)
    ku = jnp.argmin(dum, axis=0)
    return {}, {
        "colliding": jnp.sum(coll.astype(jnp.int32), axis=0),
        "colliding_hi": jnp.sum(coll_hi.astype(jnp.int32), axis=0),
        "within": jnp.sum(near.astype(jnp.int32), axis=0),
        "min_d": jnp.min(dm, axis=0),
        "min_idx": idx[k],
        "min_u": jnp.min(dum, axis=0),
        "min_u_idx": idx[ku],
        # The same every chunk: min keeps it (NaN would too, and keeps the pair checked).
        "extra_lo": jnp.where(jnp.isnan(extra_lo), -jnp.inf, extra_lo),
        "extra_hi": extra_hi,
    }


_STATS_RED = {
    "colliding": "sum",
    "colliding_hi": "sum",
    "within": "sum",
    "min_d": "min",
    "min_idx": "argmin:min_d",
    "min_u": "min",
    "min_u_idx": "argmin:min_u",
    "extra_lo": "min",
    "extra_hi": "max",
}
_sample_q_jit = jax.jit(sample_q)


def _sample_stats(robot, spec, n, seed, clearance, chunk, mesh, progress, q_default):
    key, lo, span = sampler_args(robot, seed)
    extra = np.repeat(np.asarray(q_default, np.float64)[None], EXTRA_ROWS, axis=0)
    args = (
        robot,
        spec,
        key,
        lo,
        span,
        jnp.asarray(clearance, lo.dtype),
        jnp.asarray(extra, lo.dtype),
    )
    r = map_chunks(_stats_chunk, n, args=args, chunk=chunk, reductions=_STATS_RED, mesh=mesh,
                   progress=progress, desc="collision matrix")  # fmt: skip
    both = jnp.asarray(np.stack([r.reduced["min_idx"], r.reduced["min_u_idx"]]), jnp.int32)
    qs = np.asarray(_sample_q_jit(key, lo, span, both), np.float64)
    return r, qs[0], qs[1]


@functools.lru_cache(maxsize=8)
def _adversarial_runner(steps: int, learning_rate: float):
    """Jitted ``run(robot, spec, q0 (K, S, dof), pair (K,), lo, hi) -> (d (K, S), q (K, S, dof))``:
    projected Adam on the lower distance of :func:`pair_bounds`."""
    import optax

    sched = optax.cosine_decay_schedule(learning_rate, steps, alpha=0.01)
    opt = optax.adam(sched)

    def solve(robot, spec, q, p, lo, hi):
        def loss(q):
            return pair_bounds(robot, spec, q)[0][p]

        def body(carry, _):
            q, state, best_d, best_q = carry
            d, g = jax.value_and_grad(loss)(q)
            better = d < best_d
            best_d = jnp.where(better, d, best_d)
            best_q = jnp.where(better, q, best_q)
            g = jnp.where(jnp.isfinite(g), g, 0.0)
            upd, state = opt.update(g, state, q)
            q = jnp.clip(optax.apply_updates(q, upd), lo, hi)
            return (q, state, best_d, best_q), None

        init = (q, opt.init(q), jnp.asarray(jnp.inf, q.dtype), q)
        (q, _, best_d, best_q), _ = jax.lax.scan(body, init, None, length=steps)
        d_last = loss(q)
        # NaN anywhere keeps the pair checked: report it as the minimum.
        better = (d_last < best_d) | jnp.isnan(d_last)
        return jnp.where(better, d_last, best_d), jnp.where(better, q, best_q)

    per_seed = jax.vmap(solve, in_axes=(None, None, 0, None, None, None))
    per_pair = jax.vmap(per_seed, in_axes=(None, None, 0, 0, None, None))
    return jax.jit(per_pair)


def adversarial_search(
    robot: Robot,
    pair_index: Sequence[int],
    q_start: np.ndarray | None = None,
    *,
    n_seeds: int = 32,
    steps: int = 200,
    learning_rate: float = 0.05,
    seed: int = 0,
    method: str = "exact",
) -> tuple[np.ndarray, np.ndarray]:
    """Minimise the signed distance of each of ``robot``'s pairs ``pair_index`` over ``q``.

    Projected Adam (optax; projection = clip into the joint limits; unlimited joints free) from
    ``n_seeds`` starts per pair: ``q_start[k]`` (e.g. the closest sample) if given, the rest uniform
    in :func:`sample_bounds`. The learning rate (radians or metres per step) decays by cosine to 1 %.
    ``method="exact"`` minimises the exact distance; ``"bounds"`` its closed-form lower bound (a
    minimum found there is no higher than the exact one). One jitted program per robot, method and
    search size, called on :data:`SEARCH_ROWS` pairs at a time (all their seeds vmapped in one
    ``lax.scan``).

    Returns:
      ``(d_min (K,), q_min (K, dof))``: the smallest distance found per pair (metres, evaluated at
      ``q_min``) and where.
    """
    pair_index = np.asarray(pair_index, np.int64).reshape(-1)
    K = len(pair_index)
    dof = robot.dof
    if K == 0:
        return np.zeros(0), np.zeros((0, dof))
    if n_seeds < 1 or steps < 1:
        raise ValueError(f"n_seeds and steps must be >= 1, got {n_seeds}, {steps}")
    evaluated, spec = sampled_distances(robot, method, upper=False)
    Kp = int(math.ceil(K / SEARCH_ROWS) * SEARCH_ROWS)
    pidx = np.concatenate([pair_index, np.full(Kp - K, pair_index[0])])
    dtype = jnp.result_type(float)
    lo, hi = sample_bounds(robot)
    rng = np.random.default_rng(seed)
    q0 = lo + (hi - lo) * rng.random((Kp, n_seeds, dof))
    if q_start is not None:
        q0[:K, 0] = np.asarray(q_start, np.float64).reshape(K, dof)
    clip_lo = jnp.asarray(np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.inf), dtype)
    clip_hi = jnp.asarray(np.where(np.isfinite(robot.q_upper), robot.q_upper, np.inf), dtype)
    run = _adversarial_runner(int(steps), float(learning_rate))
    ds, qs = [], []
    for s in range(0, Kp, SEARCH_ROWS):
        rows = slice(s, s + SEARCH_ROWS)
        d, q = run(evaluated, spec, jnp.asarray(q0[rows], dtype),
                   jnp.asarray(pidx[rows], jnp.int32), clip_lo, clip_hi)  # fmt: skip
        ds.append(np.asarray(d))
        qs.append(np.asarray(q))
    d, q = np.concatenate(ds)[:K], np.concatenate(qs)[:K]
    best = np.argmin(np.where(np.isnan(d), -np.inf, d), axis=1)
    rows = np.arange(K)
    return d[rows, best].astype(np.float64), q[rows, best].astype(np.float64)


def collision_matrix(
    robot: Robot,
    n_samples: int = 1_000_000,
    seed: int = 0,
    *,
    clearance: float | None = None,
    always_fraction: float = 0.95,
    control_period: float = DEFAULT_PERIOD,
    margin: float = DEFAULT_MARGIN,
    default: Any = None,
    adversarial: bool = True,
    method: str = "auto",
    n_seeds: int = 32,
    steps: int = 200,
    chunk: int = 65536,
    mesh: Any = None,
    progress: bool = False,
) -> CollisionMatrix:
    """Classify every body pair of ``robot`` (see the module docstring).

    Args:
      robot: the robot; all its non-adjacent pairs are evaluated, whatever its own exclusions.
      n_samples: configurations sampled uniformly within the joint limits.
      seed: sampling (and adversarial start) seed.
      clearance: ``Never`` means never closer than this (m); default :func:`default_clearance`
        (monitor's largest threshold at ``control_period`` + ``margin``).
      always_fraction: ``Always`` if at least this fraction of samples certainly collides.
      default: ``(dof,)`` the default configuration (within the limits); None:
        :func:`default_configuration`. Pairs overlapping there are reported, not disabled.
      adversarial: run the gradient search on every ``Never`` candidate (``n_seeds``, ``steps``).
      method: ``"exact"`` (the robot's exact kernels), ``"bounds"`` (closed-form bounds below and
        above every cylinder and box, see :func:`sampled_distances`; every decision stays
        conservative) or ``"auto"`` (bounds if the robot has cylinders or boxes).
      chunk, mesh, progress: passed to :func:`jaxcollide.sharding.map_chunks`.

    Returns:
      :class:`CollisionMatrix`.

    Example:
      >>> from jaxcollide.model_file import load_robot
      >>> acm = collision_matrix(load_robot("paper"), n_samples=10_000)  # doctest: +SKIP
      >>> acm.write_srdf("paper.srdf")  # doctest: +SKIP
    """
    if not isinstance(robot, Robot):
        raise ValueError(f"robot: expected a Robot, got {type(robot).__name__}")
    if not 1 <= int(n_samples) <= 2**31 - 1:
        raise ValueError(f"n_samples must be in 1 .. 2**31 - 1, got {n_samples}")
    if not 0.0 < float(always_fraction) <= 1.0:
        raise ValueError(f"always_fraction must be in (0, 1], got {always_fraction}")
    if clearance is None:
        clearance = default_clearance(robot, control_period, margin)
    clearance = float(clearance)
    if not math.isfinite(clearance) or clearance < 0:
        raise ValueError(f"clearance must be a finite number >= 0, got {clearance}")
    q_def = default_configuration(robot, default)
    full = all_pairs_robot(robot)
    evaluated, spec = sampled_distances(full, method)
    used = "bounds" if spec.value[0] == "bounds" else "exact"
    names, where = _pair_table(robot, full)
    M, dof = len(names), robot.dof
    times: dict[str, float] = {}

    def nan(*shape):
        return np.full(shape, np.nan)

    fraction, fraction_hi, min_d, min_u = nan(M), nan(M), nan(M), nan(M)
    d_def, d_def_lo, adv_d = nan(M), nan(M), nan(M)
    min_q, min_uq, adv_q = nan(M, dof), nan(M, dof), nan(M, dof)
    within = np.zeros(M, np.int64)
    reason = ["Adjacent" if w < 0 else "" for w in where]
    flagged: list[tuple[str, str]] = []
    ev = where >= 0
    if len(full.pairs):
        t0, c0 = time.perf_counter(), time.process_time()
        r, mq, muq = _sample_stats(
            evaluated, spec, n_samples, seed, clearance, chunk, mesh, progress, q_def
        )
        times["sampling"] = time.perf_counter() - t0
        times["sampling_cpu"] = time.process_time() - c0  # all threads: the work, whatever the load
        red, w = r.reduced, where[ev]
        fraction[ev] = red["colliding"][w] / n_samples
        fraction_hi[ev] = red["colliding_hi"][w] / n_samples
        within[ev] = red["within"][w]
        min_d[ev], min_q[ev] = red["min_d"][w], mq[w]
        min_u[ev], min_uq[ev] = red["min_u"][w], muq[w]
        d_def_lo[ev], d_def[ev] = red["extra_lo"][0, w], red["extra_hi"][0, w]
        for k in np.flatnonzero(ev):
            if fraction[k] >= always_fraction:
                reason[k] = "Always"
            elif within[k] == 0 and min_d[k] >= clearance:
                reason[k] = "Never"
            else:
                reason[k] = "Checked"
        cand = [k for k in range(M) if reason[k] == "Never"]
        if adversarial and cand:
            t0 = time.perf_counter()
            dmin, qmin = adversarial_search(
                full, where[cand], min_q[cand], n_seeds=n_seeds, steps=steps, seed=seed,
                method="exact" if used == "exact" else "bounds",
            )  # fmt: skip
            times["adversarial"] = time.perf_counter() - t0
            for j, k in enumerate(cand):
                adv_d[k], adv_q[k] = dmin[j], qmin[j]
                if not dmin[j] >= clearance:  # NaN also keeps the pair checked
                    reason[k] = "Checked"
                    flagged.append(names[k])
    adjacent_joints = {
        names[k]: tuple(robot.joints_between(*names[k])) for k in range(M) if where[k] < 0
    }
    return CollisionMatrix(
        robot_name=robot.name,
        body_names=tuple(robot.body_names),
        pair_names=names,
        reason=reason,
        fraction=fraction,
        fraction_hi=fraction_hi,
        within=within,
        min_distance=min_d,
        min_q=min_q,
        min_upper=min_u,
        min_upper_q=min_uq,
        default_distance=d_def,
        default_lower=d_def_lo,
        adversarial_min=adv_d,
        adversarial_q=adv_q,
        flagged=flagged,
        n_samples=int(n_samples),
        seed=int(seed),
        clearance=clearance,
        always_fraction=float(always_fraction),
        q_default=q_def,
        method=used,
        joint_names=tuple(robot.joint_names),
        adjacent_joints=adjacent_joints,
        search=(int(n_seeds), int(steps)) if adversarial else (0, 0),
        seconds=times,
    )
