"""Which body pairs can collide: the allowed-collision matrix, checked adversarially, and SRDF files.

:func:`collision_matrix` classifies every pair of bodies of a robot, in this order (first match wins),
like MoveIt's setup assistant:

``Adjacent``
    the two bodies are rigidly attached or joined by one joint (the robot's own rule); not evaluated.
``Default``
    in collision at the default configuration (``q = 0``, clipped into the joint limits).
``Always``
    in collision in at least ``always_fraction`` (default 95 %) of the sampled configurations.
``Never``
    **never closer than** ``clearance`` over all samples **and** over an adversarial search (below).
    Not merely "never in contact": the monitor aborts when a pair comes within its threshold
    (:mod:`jaxcollide.monitor`, eq. 3), so every pair that can come within the largest threshold must
    stay checked. The default clearance is the largest per-pair threshold of the monitor
    (``control_period`` default 0.1 s) plus ``margin`` (default 0.05 m).
``Checked``
    everything else: keep checking it.

Distances: ``method="exact"`` evaluates the robot's exact kernels. ``method="bounds"`` (the default
for robots with flat-capped cylinders, whose exact kernel is far slower than the closed-form ones)
evaluates closed forms instead: a LOWER bound on every pair distance, the larger of the distance of
the cylinders' capsules (which contain them) and the separating-axis bound of
:func:`jaxcollide.bounds.pair_lower_bounds` (exact where end faces meet, where the capsule bound is off
by up to a radius), and an UPPER bound from the capsule or sphere inscribed in each cylinder. Every
decision stays on the safe side: ``Default`` and ``Always`` count only samples whose upper bound
collides (certain collisions), ``Never`` needs the lower bound beyond the clearance in every sample
(and the exact kernels beyond it in the adversarial search), and the reported minimum distance is
the lower bound. A pair the bounds cannot decide stays ``Checked``.

Sampling: ``n_samples`` configurations drawn uniformly within the joint limits (one turn, [-π, π],
for joints without limits), made on the device from ``fold_in(key(seed), index)`` and evaluated in
chunks by :func:`jaxcollide.sharding.map_chunks` (sharded over a device mesh if given). Per pair it
keeps the fraction of samples in collision (signed distance < 0), the number within the clearance, the
smallest distance seen and the configuration where it was seen.

Adversarial check: sampling can miss a small region of joint space. For every pair that sampling
would call ``Never``, the pair's exact signed distance (whatever ``method`` sampled with) is minimised over ``q`` by projected gradient descent
(optax Adam, projection = clipping into the joint limits) from ``n_seeds`` starts (the closest sample
and random ones), all pairs and seeds vmapped in one jitted ``lax.scan``. A pair that can be driven
within the clearance is *not* disabled: it is listed in :attr:`CollisionMatrix.flagged` and classified
``Checked``. The search gives a local minimum; a pair that survives it is still only "not found
within the clearance", which is what the reason ``Never`` means here.

SRDF: :meth:`CollisionMatrix.write_srdf` writes ``<disable_collisions link1= link2= reason=.../>`` for
every non-``Checked`` pair; :func:`read_srdf_disabled` reads them back and :func:`apply_disabled` builds
a robot that checks all pairs except those.
"""

from __future__ import annotations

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

from jaxcollide.bounds import BOUND_METHODS, bound_robots, pair_lower_bounds
from jaxcollide.robot import Robot
from jaxcollide.sampling import sample_bounds, sample_q, sampler_args
from jaxcollide.sharding import map_chunks

REASONS = ("Adjacent", "Default", "Always", "Never", "Checked")
METHODS = BOUND_METHODS
DEFAULT_PERIOD = 0.1  # s; the control period the default clearance is computed for
DEFAULT_MARGIN = 0.05  # m; added to the monitor's largest threshold for the default clearance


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


def default_configuration(robot: Robot) -> np.ndarray:
    """``(dof,)`` zeros clipped into the joint limits."""
    return np.clip(np.zeros(robot.dof), robot.q_lower, robot.q_upper)


def default_clearance(
    robot: Robot, control_period: float = DEFAULT_PERIOD, margin: float = DEFAULT_MARGIN
) -> float:
    """The monitor's largest per-pair threshold over all non-adjacent pairs, plus ``margin`` (m)."""
    from jaxcollide.monitor import pair_thresholds

    full = all_pairs_robot(robot)
    if len(full.pairs) == 0:
        return float(margin)
    return float(np.max(pair_thresholds(full, control_period))) + float(margin)


def _distances(robot: Robot, q):
    from jaxcollide.check import pair_distances

    return pair_distances(robot, q)


_distances_jit = jax.jit(_distances)


# ----------------------------------------------------------------------------------------------
# The result


@dataclass(frozen=True, eq=False)
class CollisionMatrix:
    """Classification of every body pair (``a < b`` in body order), with the evidence.

    Arrays are ``(M,)`` over :attr:`pair_names` (M = N(N-1)/2 for N bodies); NaN where not evaluated
    (adjacent pairs; ``adversarial_min`` for pairs not searched). Distances in metres.
    """

    robot_name: str
    body_names: tuple[str, ...]
    pair_names: list[tuple[str, str]]
    reason: list[str]
    fraction: np.ndarray  # fraction of samples certainly in collision (exact: in collision)
    fraction_hi: np.ndarray  # fraction possibly in collision (= fraction when exact)
    within: np.ndarray  # number of samples closer than the clearance
    min_distance: np.ndarray  # smallest sampled distance (the lower bound if "bounds")
    min_q: np.ndarray  # (M, dof) where it was seen
    default_distance: np.ndarray  # at the default configuration (the upper bound if "bounds")
    adversarial_min: np.ndarray  # smallest distance found by the adversarial search
    adversarial_q: np.ndarray  # (M, dof) where
    flagged: list[tuple[str, str]]  # sampling said Never, the search came within the clearance
    n_samples: int
    seed: int
    clearance: float
    always_fraction: float
    q_default: np.ndarray
    method: str = "exact"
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
        """Number of pairs per reason."""
        return {r: self.reason.count(r) for r in REASONS}

    def summary(self) -> str:
        """A plain-text table: one line per pair."""
        lines = [
            f"{self.robot_name}: {len(self.pair_names)} body pairs, {self.n_samples:,} samples "
            f"(seed {self.seed}), clearance {self.clearance:.4f} m, Always at >= "
            f"{self.always_fraction:.0%}; distances {self.method}"
            + (
                " (min sampled = capsule lower bound; colliding = certain .. possible)"
                if self.method == "bounds"
                else ""
            ),
            "  " + ", ".join(f"{r} {c}" for r, c in self.counts().items()),
            f"  {'pair':<24} {'reason':<9} {'colliding':>9} {'min sampled':>12} {'adversarial':>12}",
        ]
        for k, (a, b) in enumerate(self.pair_names):
            r = self.reason[k]
            if r == "Adjacent":
                lines.append(f"  {a + '-' + b:<24} {r:<9}")
                continue
            adv = self.adversarial_min[k]
            adv_s = f"{adv:12.4f}" if np.isfinite(adv) else f"{'-':>12}"
            flag = (
                "  <- flagged: adversarial search came within the clearance"
                if (a, b) in self.flagged
                else ""
            )
            frac = f"{self.fraction[k]:9.2%}"
            if self.fraction_hi[k] != self.fraction[k]:
                frac += f" .. {self.fraction_hi[k]:.2%}"
            lines.append(
                f"  {a + '-' + b:<24} {r:<9} {frac:>9} {self.min_distance[k]:12.4f} {adv_s}{flag}"
            )
        return "\n".join(lines)

    def write_srdf(self, path: str | os.PathLike) -> None:
        """Write an SRDF with one ``<disable_collisions>`` per disabled pair (see :meth:`disabled`)."""
        write_srdf(
            path,
            self.robot_name,
            self.disabled(),
            comment=(
                f" generated by jaxcollide.collision_matrix: {self.n_samples} samples (seed "
                f"{self.seed}), clearance {self.clearance:.6g} m, Always at >= {self.always_fraction:g}; "
                f"{len(self.checked())} pairs left checked "
            ),
        )


# ----------------------------------------------------------------------------------------------
# SRDF


def write_srdf(
    path: str | os.PathLike,
    robot_name: str,
    disabled: Iterable[Sequence[str]],
    comment: str | None = None,
) -> None:
    """Write ``<robot name=...>`` with ``<disable_collisions link1 link2 reason/>`` per entry.

    ``disabled``: ``(link1, link2, reason)`` triples; reason one of ``REASONS`` except "Checked".
    """
    root = ET.Element("robot", {"name": str(robot_name)})
    if comment:
        root.append(ET.Comment(comment))
    for k, entry in enumerate(disabled):
        if len(entry) != 3:
            raise ValueError(f"disabled[{k}]: expected (link1, link2, reason), got {entry!r}")
        a, b, r = (str(x) for x in entry)
        if r not in REASONS or r == "Checked":
            raise ValueError(f"disabled[{k}]: reason must be one of {REASONS[:-1]}, got {r!r}")
        ET.SubElement(root, "disable_collisions", {"link1": a, "link2": b, "reason": r})
    ET.indent(root)
    ET.ElementTree(root).write(os.fspath(path), encoding="utf-8", xml_declaration=True)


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


def _stats_chunk(idx, valid, lower, upper, tight, key, lo, span, clearance):
    q = sample_q(key, lo, span, idx)
    if tight is None:
        d = _distances(lower, q)  # (chunk, P) exact, or a lower bound
    else:  # the robot itself: its closed-form bounds (separating axes) are tighter
        d = pair_lower_bounds(tight, q)
        if any(s.kind == "box" for b in tight.bodies for s in b.shapes):
            # Its box bounds are bounding spheres: the lower robot's exact box kernels are tighter.
            # Without boxes they already hold the outer capsules' distances (less a few ulps).
            d = jnp.maximum(d, _distances(lower, q))
    du = d if upper is lower else _distances(upper, q)  # exact, or an upper bound
    v = valid[:, None]
    dm = jnp.where(v, d, jnp.inf)
    # NaN distances (not expected from valid q) count as near (keeps the pair checked) but not as
    # certainly colliding (which could disable it as Always): fail-safe both ways.
    coll = (du < 0) & v
    coll_hi = ((d < 0) | jnp.isnan(d)) & v
    near = ((d < clearance) | jnp.isnan(d)) & v
    k = jnp.argmin(dm, axis=0)
    return {}, {
        "colliding": jnp.sum(coll.astype(jnp.int32), axis=0),
        "colliding_hi": jnp.sum(coll_hi.astype(jnp.int32), axis=0),
        "within": jnp.sum(near.astype(jnp.int32), axis=0),
        "min_d": jnp.min(dm, axis=0),
        "min_idx": idx[k],
    }


_STATS_RED = {
    "colliding": "sum",
    "colliding_hi": "sum",
    "within": "sum",
    "min_d": "min",
    "min_idx": "argmin:min_d",
}
_sample_q_jit = jax.jit(sample_q)


def _sample_stats(
    lower, upper, n: int, seed: int, clearance: float, chunk: int, mesh, progress, tight=None
):
    key, lo, span = sampler_args(lower, seed)
    args = (lower, upper, tight, key, lo, span, jnp.asarray(clearance, lo.dtype))
    r = map_chunks(_stats_chunk, n, args=args, chunk=chunk, reductions=_STATS_RED, mesh=mesh,
                   progress=progress, desc="collision matrix")  # fmt: skip
    idx = jnp.asarray(r.reduced["min_idx"], jnp.int32)
    min_q = np.asarray(_sample_q_jit(key, lo, span, idx), np.float64)
    return r, min_q


@functools.lru_cache(maxsize=8)
def _adversarial_runner(steps: int, learning_rate: float):
    """Jitted ``run(robot, q0 (K, S, dof), pair (K,), lo, hi) -> (d (K, S), q (K, S, dof))``."""
    import optax

    sched = optax.cosine_decay_schedule(learning_rate, steps, alpha=0.01)
    opt = optax.adam(sched)

    def solve(robot, q, p, lo, hi):
        def loss(q):
            return _distances(robot, q)[p]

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
        better = d_last < best_d
        return jnp.where(better, d_last, best_d), jnp.where(better, q, best_q)

    per_seed = jax.vmap(solve, in_axes=(None, 0, None, None, None))
    per_pair = jax.vmap(per_seed, in_axes=(None, 0, 0, None, None))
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
) -> tuple[np.ndarray, np.ndarray]:
    """Minimise the signed distance of each of ``robot``'s pairs ``pair_index`` over ``q``.

    Projected Adam (optax; projection = clip into the joint limits; unlimited joints free) from
    ``n_seeds`` starts per pair: ``q_start[k]`` (e.g. the closest sample) if given, the rest uniform
    in :func:`sample_bounds`. The learning rate (radians or metres per step) decays by cosine to 1 %.
    All pairs and seeds run vmapped in one jitted scan (pairs padded to a multiple of 8 to limit
    recompiles).

    Returns:
      ``(d_min (K,), q_min (K, dof))``: the smallest distance found per pair (metres, re-evaluated at
      ``q_min``) and where.
    """
    pair_index = np.asarray(pair_index, np.int64).reshape(-1)
    K = len(pair_index)
    dof = robot.dof
    if K == 0:
        return np.zeros(0), np.zeros((0, dof))
    if n_seeds < 1 or steps < 1:
        raise ValueError(f"n_seeds and steps must be >= 1, got {n_seeds}, {steps}")
    Kp = int(math.ceil(K / 8) * 8)
    pidx = np.concatenate([pair_index, np.full(Kp - K, pair_index[0])])
    dtype = jnp.result_type(float)
    lo, hi = sample_bounds(robot)
    rng = np.random.default_rng(seed)
    q0 = lo + (hi - lo) * rng.random((Kp, n_seeds, dof))
    if q_start is not None:
        qs = np.asarray(q_start, np.float64).reshape(K, dof)
        q0[:K, 0] = qs
    clip_lo = jnp.asarray(np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.inf), dtype)
    clip_hi = jnp.asarray(np.where(np.isfinite(robot.q_upper), robot.q_upper, np.inf), dtype)
    run = _adversarial_runner(int(steps), float(learning_rate))
    d, q = run(robot, jnp.asarray(q0, dtype), jnp.asarray(pidx, jnp.int32), clip_lo, clip_hi)
    d, q = np.asarray(d)[:K], np.asarray(q)[:K]
    best = np.argmin(np.where(np.isnan(d), np.inf, d), axis=1)
    q_min = q[np.arange(K), best].astype(np.float64)
    # Re-evaluate where the minimum was found (one batched call).
    d_eval = np.asarray(_distances_jit(robot, jnp.asarray(q_min, dtype)))
    d_min = d_eval[np.arange(K), pair_index]
    return d_min.astype(np.float64), q_min


def collision_matrix(
    robot: Robot,
    n_samples: int = 1_000_000,
    seed: int = 0,
    *,
    clearance: float | None = None,
    always_fraction: float = 0.95,
    control_period: float = DEFAULT_PERIOD,
    margin: float = DEFAULT_MARGIN,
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
      always_fraction: ``Always`` if at least this fraction of samples collides.
      adversarial: run the gradient search on every ``Never`` candidate (``n_seeds``, ``steps``).
      method: ``"exact"`` (the robot's exact kernels), ``"bounds"`` (closed-form capsule bounds
        below and above every cylinder, see :func:`bound_robots`; every decision stays
        conservative) or ``"auto"`` (bounds if the robot has cylinders).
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
    full = all_pairs_robot(robot)
    names, where = _pair_table(robot, full)
    M, dof = len(names), robot.dof
    times: dict[str, float] = {}

    q_def = default_configuration(robot)
    fraction = np.full(M, np.nan)
    fraction_hi = np.full(M, np.nan)
    within = np.zeros(M, np.int64)
    min_d = np.full(M, np.nan)
    min_q = np.full((M, dof), np.nan)
    d_def = np.full(M, np.nan)
    adv_d = np.full(M, np.nan)
    adv_q = np.full((M, dof), np.nan)
    reason = ["Adjacent" if w < 0 else "" for w in where]
    flagged: list[tuple[str, str]] = []
    ev = where >= 0
    used = "exact" if bound_robots(full, method)[0] is full else "bounds"
    if len(full.pairs):
        t0 = time.perf_counter()
        lower, upper = bound_robots(full, method)
        used = "exact" if lower is upper else "bounds"
        qd = jnp.asarray(q_def, jnp.result_type(float))
        # Default must be certain (it disables the pair): the upper bound must collide.
        dd = np.asarray(_distances_jit(upper, qd))
        d_def[ev] = dd[where[ev]]
        tight = None if lower is upper else full
        r, mq = _sample_stats(
            lower, upper, n_samples, seed, clearance, chunk, mesh, progress, tight=tight
        )
        times["sampling"] = time.perf_counter() - t0
        # Always must be certain too: count only samples whose upper bound collides.
        fraction[ev] = r.reduced["colliding"][where[ev]] / n_samples
        fraction_hi[ev] = r.reduced["colliding_hi"][where[ev]] / n_samples
        within[ev] = r.reduced["within"][where[ev]]
        min_d[ev] = r.reduced["min_d"][where[ev]]
        min_q[ev] = mq[where[ev]]
        for k in np.flatnonzero(ev):
            if d_def[k] < 0 or np.isnan(d_def[k]):
                reason[k] = "Default"
            elif fraction[k] >= always_fraction:
                reason[k] = "Always"
            elif within[k] == 0 and min_d[k] >= clearance:
                reason[k] = "Never"
            else:
                reason[k] = "Checked"
        cand = [k for k in range(M) if reason[k] == "Never"]
        if adversarial and cand:
            t0 = time.perf_counter()
            # On the exact kernels (differentiable, and cheap to differentiate: their gradient is
            # a small closed form), whatever the sampling used: the capsule bound of a pair whose
            # end faces meet is off by up to a radius, and would flag every such pair.
            # Only the candidates are checked in the searched robot (each step evaluates them).
            names_c = {names[k] for k in cand}
            others = [pn for pn in full.pair_names if tuple(pn) not in names_c]
            sub = Robot(full.kinematics, full.bodies, exclude=others, name=full.name)
            sub_idx = [sub.pair_index(*names[k]) for k in cand]
            dmin, qmin = adversarial_search(
                sub, sub_idx, min_q[cand], n_seeds=n_seeds, steps=steps, seed=seed
            )
            times["adversarial"] = time.perf_counter() - t0
            for j, k in enumerate(cand):
                adv_d[k], adv_q[k] = dmin[j], qmin[j]
                if not dmin[j] >= clearance:  # NaN also keeps the pair checked
                    reason[k] = "Checked"
                    flagged.append(names[k])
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
        default_distance=d_def,
        adversarial_min=adv_d,
        adversarial_q=adv_q,
        flagged=flagged,
        n_samples=int(n_samples),
        seed=int(seed),
        clearance=clearance,
        always_fraction=float(always_fraction),
        q_default=q_def,
        method=used,
        seconds=times,
    )
