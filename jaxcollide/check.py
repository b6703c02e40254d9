"""Batched self-collision checking: :func:`self_collision`, :func:`min_distance` and a chunked
entry point for huge batches.

The paper's s1–s2 for any number of configurations at once: forward kinematics places every shape
in the world (s1), then every checked body pair's signed distance is the minimum over its shape pairs
(s2). Shape pairs are grouped by kind pair when the :class:`~jaxcollide.robot.Robot` is built; each
group is evaluated by one call of :func:`jaxcollide.geometry.distance.signed_distance` (one kernel
per kind pair, vmapped over the group and the batch), and the per-body-pair minimum is one static
gather. No N x N matrix is formed and nothing leaves the device. The report of a large batch
(:func:`report_distances`) bounds every shape pair first and runs the exact kernels only on the
shape pairs its bounds leave open.

Sign convention: metres, positive = clearance, negative = penetration depth.

Fail-safe: NaN anywhere in ``q`` or the base pose gives NaN distances for the affected
configurations, and the report's ``in_collision`` is True for them (a NaN clearance is not a
clearance). Inputs are validated when concrete (wrong ``q`` length, a non-unit base quaternion,
a non-rigid base matrix → ValueError); inside ``jit`` only shapes can be checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxcollide import compact, program_cache, realtime
from jaxcollide.bounds import (
    CLOSED_FORM_KINDS,
    group_bound,
    group_certificates,
    top_certificates,
)
from jaxcollide.geometry import box as box_kernels
from jaxcollide.geometry import cylinder as cylinder_kernels
from jaxcollide.geometry.distance import signed_distance
from jaxcollide.kinematics import base_pose_matrix, float_dtype, prepare
from jaxcollide.robot import KindGroup, Robot
from jaxcollide.world import World, body_pair_values, i32
from jaxcollide.xla import concrete, forward_jit, plain_jit, transformed_in_jit

Array = jax.Array


@dataclass(frozen=True)
class CollisionReport:
    """Result of :func:`self_collision` (a pytree; batch axes lead).

    Attributes:
      distances: ``(..., P)`` signed distance of each checked body pair (metres), in
        ``robot.pairs`` order.
      min_distance: ``(...,)`` the smallest of ``distances`` (NaN if any is NaN).
      closest_pair: ``(...,)`` int32 index of that pair into ``pair_names``.
      in_collision: ``(...,)`` bool, ``not (min_distance > margin)``: True on contact, penetration
        or NaN.
      within_limits: ``(...,)`` bool, every joint value inside ``[q_lower, q_upper]`` (False for
        NaN). The distances are computed either way; outside the limits they describe a pose the
        robot should not be in (a wrong unit, a sensor fault).
      pair_names: static tuple of ``(body_a, body_b)`` names, one per pair.
    """

    distances: Array
    min_distance: Array
    closest_pair: Array
    in_collision: Array
    within_limits: Array
    pair_names: tuple = ()

    def closest_names(self):
        """Host-side: the closest pair's names, ``(a, b)`` for one configuration or a NumPy array of
        pairs for a batch."""
        idx = np.asarray(self.closest_pair)
        names = np.array(self.pair_names, dtype=object).reshape(-1, 2)
        if idx.ndim == 0:
            return tuple(names[int(idx)])
        return names[idx]


# A pytree whose arrays are children and whose pair names are static (part of the treedef).
jax.tree_util.register_pytree_node(
    CollisionReport,
    lambda r: (
        (r.distances, r.min_distance, r.closest_pair, r.in_collision, r.within_limits),
        r.pair_names,
    ),
    lambda names, c: CollisionReport(*c, pair_names=names),
)


# ----------------------------------------------------------------------------------------------
# Exact distances of every pair (the report)


def pair_distances(robot: Robot, q: Any, base_pose: Any = None) -> Array:
    """``(..., P)`` exact signed distance of every checked body pair (no validation; traceable).

    Use :func:`self_collision` for the full report; this is its core, for callers that compose it
    inside their own ``jit``.
    """
    w = World(robot, q, base_pose)
    parts = [w.group_distances(grp) for grp in robot.groups]
    parts.append(jnp.full((*w.batch, 1), jnp.inf, w.dtype))  # the padding slot of the gather
    d = jnp.concatenate(parts, axis=-1)
    return jnp.min(body_pair_values(d, robot), axis=-1)


# Alternating-projection rounds of the report's certificates (:func:`report_distances`).
REPORT_ITERS = 8
# From this many configurations the report runs :func:`report_distances`' bounds first; a smaller
# batch evaluates every shape pair exactly (:func:`pair_distances`), a program that compiles in
# half the time (Panda, 100 configurations: 7 s against 13 s), where run time matters less.
REPORT_FROM = 256
# Configurations per chunk of the report's bounds (:func:`_report_bounds`), computed in a loop so
# that each chunk's intermediate arrays stay in cache.
REPORT_CHUNK = 256


def report_distances(robot: Robot, q: Any, base_pose: Any = None) -> Array:
    """``(..., P)`` every checked body pair's signed distance, as :func:`pair_distances` gives it,
    with exact kernels only where the bounds leave a body pair open (no validation; traceable,
    not differentiable: the report's core).

    Every shape pair gets a lower and an upper bound (``bounds.group_certificates``; the exact
    value for spheres and capsules), :data:`REPORT_CHUNK` configurations at a time. A body pair's
    distance is at most ``U``, the least upper bound of its shape pairs, so a shape pair whose
    lower bound is at least ``U`` cannot be its minimum and is skipped; in float32
    (:data:`CERTIFY_TOLERANCE`) a shape pair whose bounds agree within the tolerance is settled at
    its lower bound. The shape pairs left open (mostly penetrating ones) get their exact kernel in
    compacted passes (:func:`_exact_where`). The result is the exact distance in float64, and in
    float32 within the tolerance below it (the safe side). Batches of fewer than
    :data:`REPORT_FROM` configurations: :func:`pair_distances` itself."""
    q, T_base, batch = prepare(robot.kinematics, q, base_pose)
    B = math.prod(batch)
    if not robot.groups or B < REPORT_FROM:
        return pair_distances(robot, q, base_pose)
    qf = q.reshape(B, robot.dof)
    Tf = None if T_base is None else T_base.reshape(B, 4, 4)
    lo, need = _in_chunks(partial(_report_bounds, robot), (qf, Tf), REPORT_CHUNK)
    w = World(robot, qf, Tf, materialise=B >= MATERIALISE_FROM)
    vals = []
    for g, grp in enumerate(robot.groups):
        cols = slice(int(robot.group_start[g]), int(robot.group_start[g]) + len(grp))
        closed = grp.kind_a in CLOSED_FORM_KINDS and grp.kind_b in CLOSED_FORM_KINDS
        vals.append(lo[:, cols] if closed else _exact_where(w, grp, need[:, cols], lo[:, cols]))
    pad = jnp.full((B, 1), jnp.inf, w.dtype)  # the padding slot of the gather
    d = jnp.min(body_pair_values(jnp.concatenate([*vals, pad], axis=-1), robot), axis=-1)
    return d.reshape((*batch, -1))


def _report_bounds(robot: Robot, q, T_base):
    """``(lower, need)``, each ``(B, S)`` for ``q (B, dof)``: every shape pair's lower bound (its
    exact value for two closed-form kinds) and whether it needs its exact kernel (see
    :func:`report_distances`)."""
    w = World(robot, q, T_base, materialise=q.shape[0] >= MATERIALISE_FROM)
    tol = certify_tolerance(w.dtype)
    lows, ups, closed = [], [], []
    for grp in robot.groups:
        if grp.kind_a in CLOSED_FORM_KINDS and grp.kind_b in CLOSED_FORM_KINDS:
            lo = up = w.flat(w.group_distances(grp))
        else:
            lo, up = group_certificates(w, grp, REPORT_ITERS)
        lows.append(lo)
        ups.append(up)
        closed.append(np.full(len(grp), lo is up))
    lo, up = jnp.concatenate(lows, axis=-1), jnp.concatenate(ups, axis=-1)
    pad = jnp.full((w.size, 1), jnp.inf, w.dtype)  # the padding slot of the gather
    least_up = jnp.min(body_pair_values(jnp.concatenate([up, pad], axis=-1), robot), axis=-1)
    need = lo < jnp.take(least_up, i32(robot.shape_pair_owner), axis=-1)
    need = need & ~jnp.asarray(np.concatenate(closed))[None, :]
    if tol is not None:
        need = need & ~(up - lo <= tol)
    return lo, need


def _in_chunks(f, args, chunk: int):
    """``f(*args)`` for ``f`` row-wise in the leading axis of its arguments (``None`` allowed),
    computed ``chunk`` rows at a time in a loop (:func:`jax.lax.map`), the last chunk padded with
    copies of the last row."""
    m = jax.tree.leaves(args)[0].shape[0]
    if m <= chunk:
        return f(*args)
    count = -(-m // chunk)
    pad = count * chunk - m

    def split(x):
        if pad:
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad, *x.shape[1:]))])
        return x.reshape(count, chunk, *x.shape[1:])

    out = lax.map(lambda a: f(*a), jax.tree.map(split, args))
    return jax.tree.map(lambda x: x.reshape(count * chunk, *x.shape[2:])[:m], out)


def _exact_where(w: World, grp: KindGroup, need: Array, vals: Array) -> Array:
    """``vals (B, G)`` with the exact distance of the group's shape pair in each configuration
    where ``need (B, G)``: the wanted items listed once (:func:`jaxcollide.compact.nonzero`), then
    a loop over passes of :func:`_capacity` ``(B)`` items side by side, one kernel call each."""
    B, G = need.shape
    n = B * G
    cap = min(_capacity(B), n)
    flat = need.reshape(-1)
    items = compact.nonzero(flat, size=n, fill_value=n)
    items = jnp.concatenate([items, jnp.full((cap,), n, jnp.int32)])  # slice pad
    passes = (jnp.sum(flat.astype(jnp.int32)) + cap - 1) // cap
    ia, ib = jnp.asarray(grp.ia, jnp.int32), jnp.asarray(grp.ib, jnp.int32)
    fa, fb = w.gather_fields(grp.kind_a), w.gather_fields(grp.kind_b)

    def body(k, out):
        it = lax.dynamic_slice(items, (k * cap,), (cap,))
        cfg = jnp.minimum(it // G, B - 1)
        pair = it % G
        d = signed_distance(
            w.gather_shapes(grp.kind_a, fa, cfg, ia[pair]),
            w.gather_shapes(grp.kind_b, fb, cfg, ib[pair]),
        )
        return out.at[it].set(d, mode="drop")  # the padding (n) is dropped

    return lax.fori_loop(0, passes, body, vals.reshape(-1)).reshape(B, G)


def _report_vmappable(robot: Robot):
    """:func:`report_distances` ``(q[, T_base])`` (equal batch shapes, as :func:`prepare` gives
    them) as a ``custom_vmap`` function: under ``jax.vmap`` it runs once on the whole batch (the
    mapped axis becomes a leading batch axis), bounds first from :data:`REPORT_FROM`
    configurations, instead of every configuration's dense :func:`pair_distances` (a vmapped
    single configuration is a batch of one). Built afresh per call, as :func:`_batched_select`."""

    @jax.custom_batching.custom_vmap
    def run(*args):
        return report_distances(robot, *args)

    @run.def_vmap
    def _rule(axis_size, in_batched, *args):
        args = [
            x if b else jnp.broadcast_to(x, (axis_size, *x.shape))
            for x, b in zip(args, in_batched, strict=True)
        ]
        return _report_vmappable(robot)(*args), True

    return run


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _report_values(robot: Robot, *args):
    """The report's distances ``(..., P)`` of ``(q[, T_base])`` (see :func:`_report_vmappable`),
    differentiable: the tangent is :func:`pair_distances`' (each pair's exact kernel), whose
    value the report's equals (within :data:`CERTIFY_TOLERANCE` below it in float32)."""
    return _report_vmappable(robot)(*args)


@_report_values.defjvp
def _report_values_jvp(robot, primals, tangents):
    # custom_vmap has no reverse mode: the report runs on stop_gradient inputs, never
    # differentiated (as min_distance's selection). Under a second derivative the primals are
    # themselves being differentiated: the primal result carries the exact kernels' derivative
    # (out + e - stop_gradient(e), numerically out).
    sg = lax.stop_gradient
    out = _report_vmappable(robot)(*(sg(x) for x in primals))
    e, dt = jax.jvp(partial(pair_distances, robot), primals, tangents)
    return out + (e - sg(e)), dt


def _report(robot: Robot, q, base_pose, margin) -> CollisionReport:
    qp, T_base, _ = prepare(robot.kinematics, q, base_pose)
    d = _report_values(robot, qp, *(() if T_base is None else (T_base,)))
    d = jnp.where(non_finite(q, base_pose)[..., None], jnp.nan, d)
    if d.shape[-1] == 0:  # nothing to check: infinitely far from self-collision
        dmin = jnp.full(d.shape[:-1], jnp.inf, d.dtype)
        idx = jnp.full(d.shape[:-1], -1, jnp.int32)
    else:
        dmin = jnp.min(d, axis=-1)
        idx = jnp.argmin(d, axis=-1).astype(jnp.int32)
    return CollisionReport(
        distances=d,
        min_distance=dmin,
        closest_pair=idx,
        in_collision=~(dmin > margin),
        within_limits=jnp.broadcast_to(within_limits(robot, q), dmin.shape),
        pair_names=tuple(robot.pair_names),
    )


def non_finite(q: Any, base_pose: Any = None) -> Array:
    """``(...,)`` bool: some joint value of ``q (..., dof)`` or some entry of the base pose is NaN
    or infinite. A joint that moves no checked shape (e.g. a last joint turning a tool about its
    own axis) would otherwise leave the distances finite; every check answers such a
    configuration fail-safe (NaN distances, in collision, below threshold). Traceable."""
    q = jnp.asarray(q)
    bad = ~jnp.all(jnp.isfinite(q), axis=-1)
    if base_pose is not None:
        b = jnp.asarray(base_pose)
        b = b.reshape((*b.shape[:-2], 16)) if b.shape[-2:] == (4, 4) else b
        bad = bad | ~jnp.all(jnp.isfinite(b), axis=-1)
    return bad


def within_limits(robot: Robot, q: Any) -> Array:
    """``(...,)`` bool: every joint value of ``q (..., dof)`` inside the robot's position limits
    (False where one is NaN). Traceable."""
    q = jnp.asarray(q)
    lo = jnp.broadcast_to(jnp.asarray(robot.q_lower, q.dtype), q.shape)
    hi = jnp.broadcast_to(jnp.asarray(robot.q_upper, q.dtype), q.shape)
    return jnp.all((q >= lo) & (q <= hi), axis=-1)


_report_jit = jax.jit(_report)


# ----------------------------------------------------------------------------------------------
# The exact minimum, fast: lower bounds for every shape pair, exact kernels only where needed


def group_order(robot: Robot) -> list[int]:
    """The order in which :func:`bound_first_minimum` visits ``robot.groups``: the closed forms,
    then the cylinder pairs, then the groups with a box (whose exact kernels are the slowest), so
    that a costly pair is evaluated only where its bound is below the exact minimum of the cheap
    ones."""

    def cost(gi):
        g = robot.groups[gi]
        kinds = {g.kind_a, g.kind_b}
        return 0 if kinds <= CLOSED_FORM_KINDS else 2 if "box" in kinds else 1

    return sorted(range(len(robot.groups)), key=cost)


# Shape pairs evaluated exactly per pass of the bound-first loop, as a fraction of the batch (a
# sweep of 1/4 to 1/32 on the paper arm ran fastest at 1/16, about equal to 1/32).
CAPACITY_FRACTION = 0.0625


# Certificates (``bounds.top_certificates``): a cylinder-cylinder or cylinder-box pair whose lower
# and upper bounds agree within the tolerance of its float dtype is settled at the lower bound,
# without the exact kernel.
# float32 only (its kernel is itself within 1e-4 m); float64 evaluates every needed pair exactly.
CERTIFY_TOLERANCE = {"float32": 1e-5}
# Alternating-projection rounds of the certificate's upper bound.
CERTIFY_ITERS = 4
# Certificates per configuration and kind pair: for its pairs of smallest lower bound.
CERTIFY_TOP = {("cylinder", "cylinder"): 2, ("cylinder", "box"): 2}
# The kind groups whose winning candidate the gradient's path can record (``witness=True``), so
# that the gradient differentiates the winner's closed form instead of searching again.
WITNESS = (("cylinder", "cylinder"), ("cylinder", "box"))
# Rounds on the gradient's path (``bound_first_minimum(witness=True)``) for cylinder pairs, where
# the settled pair's candidate direction is also the direction the gradient is taken at: the
# projection's direction must have converged, not only its value (16 rounds keep the float32
# gradient within tests/test_check.py::test_float32_certificates_against_float64's bounds; 4 and
# 8 do not).
CERTIFY_ITERS_WITNESS = 16


def certify_tolerance(dtype) -> float | None:
    """The certificate tolerance in metres for ``dtype`` (None: no certificates)."""
    return CERTIFY_TOLERANCE.get(jnp.dtype(dtype).name)


# From this many configurations :func:`bound_first_minimum` places its shapes from one array per
# frame (``World(materialise=True)``): on the Panda at 1e4 configurations min_distance and
# below_threshold ran 2.2-2.5x faster and compiled in half the time, and from 2 to 100
# configurations they ran as fast or faster and compiled 1-1.5 s sooner. A single configuration
# (the Monitor's exact step) keeps the fused program.
MATERIALISE_FROM = 2
# From this many configurations the certificates run (float32, see CERTIFY_TOLERANCE): they pay
# for themselves on large batches; a smaller batch evaluates every needed pair exactly, in a
# program that compiles ~2 s sooner on the Panda (its first call).
CERTIFY_FROM = 256


def _capacity(batch_size: int) -> int:
    return max(min(batch_size, 64), math.ceil(CAPACITY_FRACTION * batch_size))


def bound_first_minimum(
    robot: Robot,
    q,
    base_pose,
    offset=None,
    stop=None,
    witness=False,
    certify=True,
    box_witness=None,
):
    """Exact min over all shape pairs, and the argmin per configuration, computed with as few exact
    kernel calls as the lower bounds allow (not differentiable: see :func:`_min_fast`).

    With ``offset`` ``(P,)`` (one value per checked body pair, e.g. its abort threshold) the
    minimum is that of ``distance - offset``; with ``stop`` a configuration gets no more exact
    evaluations once its minimum is below ``stop`` (the value returned is then only known to be
    below it: enough for a yes/no decision).

    Per kind group: the enclosing-capsule lower bound of every shape pair (and, for two cylinders,
    the separating-axis bound); then :func:`_bound_first` evaluates exact distances only where a
    bound is below the best exact value so far, in compacted fixed-size passes of
    :func:`_capacity` ``(B)`` items, so that a pass costs a sixteenth of the batch's kernels however
    few configurations still need work. The result is the exact minimum: every pair not evaluated
    has a lower bound >= it. Groups of spheres and capsules only are evaluated densely (closed
    forms).

    In float32 (:data:`CERTIFY_TOLERANCE`), on batches of at least :data:`CERTIFY_FROM`
    configurations and without ``stop``, the :data:`CERTIFY_TOP` cylinder-cylinder and
    cylinder-box pairs of smallest bound in each configuration (the ones bound-first would
    evaluate first) first get a certificate (``bounds.top_certificates``: a lower and an upper
    bound from an alternating projection); a pair whose bounds agree within the tolerance is
    settled at its lower bound, with no exact kernel call. The minimum is then within the
    tolerance below the exact one (the safe side). The least upper bound of the certified pairs
    bounds the minimum from above, so every group's loop skips the pairs whose lower bound is at
    least it (it prunes; the value returned is always an exact distance or a settled pair's lower
    bound). The certificates of every group come before the first loop, so that each loop prunes
    with all of them. Not with ``certify=False`` (the Monitor's exact step: see there).

    With ``witness`` a fourth result: the winning candidate of the exact kernel's search for each
    configuration's argmin pair, ``(cylinder-cylinder, cylinder-box)``
    (``cylinder.cylinder_cylinder_search``, ``box.cylinder_box_search``; each meaningful where
    that pair is in its group), or, where a certificate settled a cylinder pair, the
    certificate's own candidate, so that the gradient needs no second search
    (:func:`_min_fast_jvp`). Where certificates run the cylinder-box part is None (a settled pair
    has no candidate: the gradient searches that pair again; ``box_witness`` True records it
    anyway, with no cylinder-box certificates, False never), and the cylinder certificates run
    :data:`CERTIFY_ITERS_WITNESS` projection rounds (they halve the cost of a value and gradient,
    for a few seconds more compile)."""
    w = World(robot, q, base_pose, materialise=math.prod(np.shape(q)[:-1]) >= MATERIALISE_FROM)
    B = w.size
    certify = certify and B >= CERTIFY_FROM
    best = jnp.full((B,), jnp.inf, w.dtype)
    best_grp = jnp.zeros((B,), jnp.int32)
    best_idx = jnp.zeros((B,), jnp.int32)
    # The least upper bound of the certified pairs: the minimum is at most this, so a pair whose
    # lower bound is at least it is never evaluated (it prunes; it is never returned).
    ceiling = jnp.full((B,), jnp.inf, w.dtype)
    nan = jnp.zeros((B,), bool)
    zero = jnp.zeros((B,), w.dtype)
    izero = jnp.zeros((B,), jnp.int32)
    # The winning candidate per configuration, by kind group (see witness above): two cylinders'
    # (kind, n, coefficients), a cylinder and a box's (i_sym, i_dir, t) where no certificates run.
    box_wit = witness and (not certify if box_witness is None else box_witness)
    wit = ((izero, (zero, zero, zero), (zero, zero)), (izero, izero, zero) if box_wit else None)

    def loop(gi, grp, lb, off, settled, wit_kind, ceil):
        # One group's bound-first loop from the current (best, best_idx, best_grp, wit).
        state = (best, best_idx, best_grp, *((wit,) if wit_kind else ()))
        out = _bound_first(w, grp, gi, lb, state, off, stop, settled, ceil)
        return (*out[:3], out[3] if wit_kind else wit)

    # First every group's bounds and certificates (so that the ceiling is known to all groups),
    # then the bound-first loops.
    pending = []
    for gi in group_order(robot):
        grp = robot.groups[gi]
        off = 0.0
        if offset is not None:
            off = jnp.take(offset, i32(grp.pair))[None, :]
        if grp.kind_a in CLOSED_FORM_KINDS and grp.kind_b in CLOSED_FORM_KINDS:
            d = w.flat(w.group_distances(grp)) - off
            nan = nan | jnp.any(jnp.isnan(d), axis=-1)
            dj = jnp.min(d, axis=-1)
            better = dj < best
            best = jnp.where(better, dj, best)
            best_idx = jnp.where(better, jnp.argmin(d, axis=-1).astype(jnp.int32), best_idx)
            best_grp = jnp.where(better, gi, best_grp)
            continue
        lb = group_bound(w, grp) - off
        nan = nan | jnp.any(jnp.isnan(lb), axis=-1)
        kinds = (grp.kind_a, grp.kind_b)
        cyl_wit = witness and kinds == ("cylinder", "cylinder")
        # A cylinder-box group whose candidates are recorded gets no certificates (a settled pair
        # would have none).
        box_rec = box_wit and kinds == ("cylinder", "box")
        wit_kind = cyl_wit or box_rec
        # Where asked (the Monitor's exact step) and for a decision, the exact search only: a
        # decision evaluates a pair only where its bound is below the threshold, so the bounds a
        # certificate raises save few kernel calls (below_threshold ran faster without them).
        certified = certify and stop is None and not box_rec
        k_top = min(CERTIFY_TOP.get(kinds, 0), len(grp)) if certified else 0
        tol = certify_tolerance(w.dtype) if k_top else None
        settled = None
        if tol is not None:
            # The pairs of smallest bound (those bound-first would evaluate first) get a
            # certificate; those whose bounds agree within tol are settled at the lower one.
            top = _smallest(lb, k_top)  # (B, K)
            iters = CERTIFY_ITERS_WITNESS if cyl_wit else CERTIFY_ITERS
            lo, up, *cert_wit = top_certificates(w, grp, top, iters, cyl_wit)
            if jnp.ndim(off):
                o = jnp.take(off[0], top)
                lo, up = lo - o, up - o
            rows = jnp.arange(lb.shape[0])[:, None]
            lb = lb.at[rows, top].max(lo)
            ok = up - lo <= tol
            settled = jnp.zeros(lb.shape, bool).at[rows, top].set(ok)
            ceiling = jnp.minimum(ceiling, jnp.min(up, axis=-1))
            val = jnp.where(ok, lo, jnp.inf)
            dj = jnp.min(val, axis=-1)
            better = dj < best
            best = jnp.where(better, dj, best)
            pick = jnp.argmin(val, axis=-1)[:, None]
            best_idx = jnp.where(better, jnp.take_along_axis(top, pick, -1)[:, 0], best_idx)
            best_grp = jnp.where(better, gi, best_grp)
            if cert_wit:  # the settled pair's candidate, for the gradient
                wit_cyl = jax.tree.map(
                    lambda old, x, better=better, pick=pick: jnp.where(
                        better, jnp.take_along_axis(x, pick, -1)[:, 0], old
                    ),
                    wit[0],
                    cert_wit[0],
                )
                wit = (wit_cyl, wit[1])
        item = (gi, grp, lb, off, settled, wit_kind)
        if stop is None:
            pending.append(item)
        else:  # a decision: each group's loop right after its bounds, without a ceiling
            best, best_idx, best_grp, wit = loop(*item, None)
    for item in pending:
        best, best_idx, best_grp, wit = loop(*item, ceiling)
    best = jnp.where(nan, jnp.nan, best)
    out = (
        best.reshape(w.batch),
        best_grp.reshape(w.batch),
        best_idx.reshape(w.batch),
    )
    if witness:
        out = (*out, jax.tree_util.tree_map(lambda x: x.reshape(w.batch), wit))
    return out


def _smallest(x: Array, k: int) -> Array:
    """``(B, k)`` int32 indices of the ``k`` smallest entries of each row of ``x (B, G)``."""
    out = []
    for _ in range(k):
        i = jnp.argmin(x, axis=-1).astype(jnp.int32)
        out.append(i)
        x = x.at[jnp.arange(x.shape[0]), i].set(jnp.inf)
    return jnp.stack(out, -1)


def _bound_first(w, grp, gi: int, lb: Array, state, off=0.0, stop=None, settled=None, ceiling=None):
    """Lower ``(best, best_idx, best_grp)`` (each ``(B,)``) to the exact minimum over the group's
    pairs, given their lower bounds ``lb (B, G)``.

    A ``while`` loop over passes, each evaluating up to :func:`_capacity` ``(B)`` (configuration,
    pair) items side by side with one kernel call, in two rounds:

    1. the first item of every configuration that needs one: its unsettled pair of smallest bound,
       if that bound is below its best value so far. These are listed once, before the loop
       (``jnp.nonzero`` over the batch), and a pass takes the next slice of the list: no per-pass
       work over the whole ``(B, G)`` bounds.
    2. then, while any remain, the items still wanted: unevaluated pairs whose bound is below their
       configuration's best exact value, compacted in two levels with ``jnp.nonzero(size=...)``
       (the configurations with a wanted pair, then the wanted items among them: cheaper than
       compacting the whole ``(B, G)`` mask). A configuration's remaining candidates share a pass
       instead of taking one pass each.

    On the paper arm the first round holds about a third of the configurations and the second a
    few per cent, so a batch takes a handful of passes. The result is exact: the loop stops when
    every unevaluated pair's bound is >= the best, or >= ``ceiling (B,)`` (an upper bound of the
    configuration's minimum, from certificates; None: none). ``off`` ``(1, G)`` is subtracted from
    the exact values (``lb`` is already offset) and ``stop`` ends a configuration's evaluations
    once its best is below it (see :func:`bound_first_minimum`)."""
    B, G = lb.shape
    ia, ib = jnp.asarray(grp.ia, jnp.int32), jnp.asarray(grp.ib, jnp.int32)
    cap = _capacity(B)
    fa, fb = w.gather_fields(grp.kind_a), w.gather_fields(grp.kind_b)
    pending0 = jnp.ones((B, G), bool) if settled is None else ~settled
    masked = jnp.where(pending0, lb, jnp.inf)
    first_pair = jnp.argmin(masked, axis=-1).astype(jnp.int32)

    def limit(best):  # a pair is wanted while its bound is below this
        return best if ceiling is None else jnp.minimum(best, ceiling)

    need = jnp.min(masked, axis=-1) < limit(state[0])
    if stop is not None:
        need = need & (jnp.min(masked, axis=-1) < stop) & (state[0] >= stop)
    (first_cfg,) = jnp.nonzero(need, size=B, fill_value=B)
    n_first = jnp.sum(need.astype(jnp.int32))
    first_passes = (n_first + cap - 1) // cap
    first_cfg = jnp.concatenate([first_cfg, jnp.full((cap,), B, first_cfg.dtype)])  # slice pad

    # With ``stop``, a pair whose bound is >= stop cannot bring the minimum below it: never wanted.
    def wanted(pending, best):
        want = pending & (lb < limit(best)[:, None])
        return want if stop is None else want & (lb < stop) & (best >= stop)[:, None]

    def first_items(k, pending, best):
        cfg = lax.dynamic_slice(first_cfg, (k * cap,), (cap,))
        valid = cfg < B
        pair = first_pair[jnp.minimum(cfg, B - 1)]
        return jnp.where(valid, cfg, B), pair, valid

    def later_items(k, pending, best):
        want = wanted(pending, best)
        # Two-level compaction: the first ``cap`` configurations with a wanted pair, then the first
        # ``cap`` wanted items among their (cap, G) pairs.
        (rows,) = jnp.nonzero(jnp.any(want, axis=-1), size=cap, fill_value=B)
        sub = want[jnp.minimum(rows, B - 1)] & (rows < B)[:, None]
        (item,) = jnp.nonzero(sub.reshape(-1), size=cap, fill_value=cap * G)
        valid = item < cap * G
        cfg = jnp.where(valid, rows[jnp.minimum(item // G, cap - 1)], B)  # B: dropped below
        return cfg, (item % G).astype(jnp.int32), valid

    with_wit = len(state) == 4  # (best, bidx, bgrp, witness): see bound_first_minimum

    def body(carry):
        k, pending, best, bidx, bgrp, *wit = carry
        cfg, pair, valid = lax.cond(k < first_passes, first_items, later_items, k, pending, best)
        c = jnp.minimum(cfg, B - 1)
        sa = w.gather_shapes(grp.kind_a, fa, c, ia[pair])
        sb = w.gather_shapes(grp.kind_b, fb, c, ib[pair])
        if with_wit and grp.kind_b == "box":
            d, found = box_kernels.cylinder_box_search(
                sa.p0, sa.p1, sa.radius, sb.center, sb.rotation, sb.half_extents
            )
        elif with_wit:
            # On the batch itself, not vmapped over single pairs: the kernel's leading-axis
            # stages (cylinder._rim_rim) run along the contiguous batch that way.
            d, found = cylinder_kernels.cylinder_cylinder_search(
                sa.p0, sa.p1, sa.radius, sb.p0, sb.p1, sb.radius
            )
        else:
            d = signed_distance(sa, sb)
        if jnp.ndim(off):
            d = d - off[0, pair]
        # Several items of one configuration may share a pass: scatter-min the values, then record
        # the pair of an item that attains the new minimum (ties: equal distances, either will do).
        new = best.at[cfg].min(jnp.where(valid, d, jnp.inf), mode="drop")
        tgt = jnp.where(valid & (d < best[c]) & (d == new[c]), cfg, B)
        if with_wit:
            cyl, cbox = wit[0]
            upd = jax.tree_util.tree_map(
                lambda old, x: old.at[tgt].set(x.astype(old.dtype), mode="drop"),
                cbox if grp.kind_b == "box" else cyl,
                found,
            )
            wit = [(cyl, upd) if grp.kind_b == "box" else (upd, cbox)]
        return (
            k + 1,
            pending.at[cfg, pair].set(False, mode="drop"),
            new,
            bidx.at[tgt].set(pair, mode="drop"),
            bgrp.at[tgt].set(gi, mode="drop"),
            *wit,
        )

    def cond(carry):
        k, pending, best = carry[:3]
        return lax.cond(
            k < first_passes, lambda: jnp.bool_(True), lambda: jnp.any(wanted(pending, best))
        )

    _, _, *state = lax.while_loop(cond, body, (jnp.int32(0), pending0, *state))
    return tuple(state)


def _exact_at(robot: Robot, q, base_pose, grp_id, idx, wit=None):
    """Exact distance of the shape pair ``idx`` of group ``grp_id`` per configuration
    (differentiable; one kernel call per kind group). With ``wit`` (from
    :func:`bound_first_minimum`) the groups of :data:`WITNESS` whose candidate it recorded are
    evaluated at that candidate: a closed form, no search."""
    w = World(robot, q, base_pose)
    out = jnp.full(w.batch, jnp.nan, w.dtype)
    for gi, grp in enumerate(robot.groups):
        ia, ib = jnp.asarray(grp.ia, jnp.int32), jnp.asarray(grp.ib, jnp.int32)
        sel = jnp.minimum(idx, len(grp) - 1)[..., None]
        a = w.shapes(grp.kind_a, ia[sel], dynamic=True)
        b = w.shapes(grp.kind_b, ib[sel], dynamic=True)
        kinds = (grp.kind_a, grp.kind_b)
        part = None if wit is None else dict(zip(WITNESS, wit, strict=True)).get(kinds)
        if part is not None:
            n = math.prod(w.batch)
            if kinds == ("cylinder", "box"):
                fields = (a.p0, a.p1, a.radius, b.center, b.rotation, b.half_extents)
                at = box_kernels.cylinder_box_at
            else:  # written for one pair: vmapped over the flattened batch
                fields = (a.p0, a.p1, a.radius, b.p0, b.p1, b.radius)
                at = jax.vmap(cylinder_kernels.cylinder_cylinder_at)
            args = [x.reshape((n, *x.shape[len(w.batch) + 1 :])) for x in fields]
            wflat = jax.tree_util.tree_map(lambda x, n=n: x.reshape(n), part)
            d = at(*args, wflat).reshape(w.batch)
        else:
            d = signed_distance(a, b)[..., 0]
        out = jnp.where(grp_id == gi, d, out)
    return out


def _batched_select(robot: Robot, witness: bool = False, stop=None, box_witness=None):
    """:func:`bound_first_minimum` ``(q, T_base[, offset])`` as a ``custom_vmap`` function: under
    ``jax.vmap`` it runs once on the whole batch (the mapped axis becomes a leading batch axis)
    instead of being batched primitive by primitive, which would run its bound-first ``while``
    loop in lockstep, every pass evaluating the kernel for every configuration until the one
    needing most passes was done (``vmap(value_and_grad(min_distance))`` is how users
    differentiate per configuration). An ``offset`` (thresholds) that is itself mapped (one per
    configuration) is batched primitive by primitive: correct, in lockstep.

    Built afresh per call (a cache keyed by the robot would keep every robot alive), and never
    differentiated: callers pass ``stop_gradient`` inputs (custom_vmap has no reverse mode, and
    its forward mode re-entered the rule endlessly under second-order derivatives).

    The batched rule records what the unbatched function's witness holds (whether the
    cylinder-box candidates are there depends on the batch size: see
    :func:`bound_first_minimum`), so that the two agree."""

    def run(q, T_base, *offset, box=box_witness):
        return bound_first_minimum(
            robot, q, T_base, *offset, stop=stop, witness=witness, box_witness=box
        )

    @jax.custom_batching.custom_vmap
    def sel(q, T_base, *offset):
        return run(q, T_base, *offset)

    @sel.def_vmap
    def _rule(axis_size, in_batched, q, T_base, *offset):
        q_b, T_b, *o_b = in_batched
        if any(o_b):
            axes = (0 if q_b else None, 0 if T_b else None, 0)
            out = jax.vmap(run, in_axes=axes)(q, T_base, *offset)
        else:
            if not q_b:
                q = jnp.broadcast_to(q, (axis_size, *q.shape))
            if not T_b:
                T_base = jnp.broadcast_to(T_base, (axis_size, *T_base.shape))
            # Both carry the same batch axes (prepare broadcast them): one vmapped level adds one.
            box = box_witness
            if box is None:  # as the unbatched call decides: no certificates below CERTIFY_FROM
                box = math.prod(q.shape[1:-1]) < CERTIFY_FROM
            out = _batched_select(robot, witness, stop, box)(q, T_base, *offset)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return sel


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _min_fast(robot: Robot, q, T_base):
    return _batched_select(robot, False)(q, T_base)[0]


@_min_fast.defjvp
def _min_fast_jvp(robot, primals, tangents):
    # The minimum is the exact distance of its argmin pair; differentiate that pair's kernel
    # (the selection itself is piecewise constant). Under a second derivative the primals are
    # themselves being differentiated: the selection sees constants, and the primal result
    # carries the argmin pair's derivative (val + e - stop_gradient(e), numerically val).
    q, T_base = primals
    sg = lax.stop_gradient
    val, grp_id, idx, wit = _batched_select(robot, True)(sg(q), sg(T_base))
    e, dval = jax.jvp(lambda q, T: _exact_at(robot, q, T, grp_id, idx, wit), (q, T_base), tangents)
    return val + (e - sg(e)), dval


def _prepare_select(robot: Robot, q, base_pose):
    """``(q, T_base)`` for :func:`bound_first_minimum`: the base pose as ``(..., 4, 4)``, the
    identity if None."""
    q, T_base, _ = prepare(robot.kinematics, q, base_pose)
    if T_base is None:
        T_base = jnp.broadcast_to(jnp.eye(4, dtype=q.dtype), (*q.shape[:-1], 4, 4))
    return q, T_base


# Concrete calls of at least this many configurations compile with XLA's CPU fusion emitters
# (:func:`jaxcollide.xla.forward_options`): on the Panda they run 1.5-2x faster from 1,000
# configurations up, and compile 30-40% longer. A smaller batch, which runs in a few milliseconds
# either way, compiles with the process-wide settings: a shorter first call.
EMITTERS_FROM = 1024


def batch_size(q: Any, base_pose: Any = None) -> int:
    """The number of configurations of a call: ``q (..., dof)`` broadcast against the batch of
    ``base_pose`` (``(..., 7)`` or ``(..., 4, 4)``, or None)."""
    shape = np.shape(q)[:-1]
    if base_pose is not None:
        b = np.shape(base_pose)
        shape = np.broadcast_shapes(shape, b[:-1] if b[-1:] == (7,) else b[:-2])
    return math.prod(shape)


def concrete_program(fn, q: Any, base_pose: Any = None):
    """The jitted ``fn(robot, q, base_pose, ...)`` that a call on concrete arrays runs (through
    :mod:`jaxcollide.program_cache`): :func:`jaxcollide.xla.forward_jit` ``(fn)`` for a batch of
    at least :data:`EMITTERS_FROM` configurations, else :func:`jaxcollide.xla.plain_jit`
    ``(fn)``, the program a traced call runs."""
    return forward_jit(fn) if batch_size(q, base_pose) >= EMITTERS_FROM else plain_jit(fn)


def _min_distance(robot: Robot, q, base_pose) -> Array:
    if not robot.groups:
        q = jnp.asarray(q)
        return jnp.full(q.shape[:-1], jnp.inf, float_dtype(q))
    out = _min_fast(robot, *_prepare_select(robot, q, base_pose))
    return jnp.where(non_finite(q, base_pose), jnp.nan, out)


_min_distance_jit = plain_jit(_min_distance)


def as_numbers(x: Any, name: str = "q") -> np.ndarray:
    """``x`` as a NumPy float array (at least float32), or ValueError naming ``name``: strings,
    None, objects and complex numbers are refused (never silently converted or truncated).
    Booleans and integers are numbers."""
    a = np.asarray(x)
    if a.dtype.kind in "fiub":
        return a if a.dtype.kind == "f" and a.dtype.itemsize >= 4 else a.astype(np.float32)
    what = {"c": "complex numbers", "U": "strings", "S": "bytes", "O": "objects"}.get(a.dtype.kind)
    raise ValueError(f"{name}: expected real numbers, got {what or f'dtype {a.dtype}'}")


def _validate(robot: Robot, q: Any, base_pose: Any):
    if not isinstance(robot, Robot):
        raise ValueError(f"robot: expected a Robot, got {type(robot).__name__}")
    if not isinstance(q, jax.core.Tracer):
        if not isinstance(q, jax.Array):
            q = as_numbers(q)
        if np.ndim(q) < 1 or np.shape(q)[-1] != robot.dof:
            raise ValueError(f"q: expected shape (..., {robot.dof}), got {np.shape(q)}")
    if base_pose is not None and not isinstance(base_pose, jax.core.Tracer):
        base_pose_matrix(base_pose)  # validation only (shape, unit quaternion, rigid matrix)
    return q, base_pose


def self_collision(robot: Robot, q: Any, base_pose: Any = None, margin: float = 0.0):
    """Signed distance of every checked body pair, the closest pair and the collision verdict.

    Args:
      robot: the :class:`~jaxcollide.robot.Robot`.
      q: ``(..., dof)`` joint positions (radians / metres), float32 or float64.
      base_pose: ``None`` (base at the world origin), ``(..., 7)`` ``[x, y, z, qw, qx, qy, qz]`` or
        ``(..., 4, 4)``; batch axes broadcast with those of ``q``.
      margin: ``in_collision`` is ``not (min_distance > margin)`` (metres; 0 = contact).

    Returns:
      a :class:`CollisionReport` with ``distances (..., P)``, ``min_distance (...)``,
      ``closest_pair (...)``, ``in_collision (...)`` and the static ``pair_names``. NaN in ``q`` or
      the base pose gives NaN distances and ``in_collision = True`` for that configuration.

    Jitted (compiled once per robot, input shape and dtype); also callable inside ``jit``,
    ``vmap`` and ``grad``. From :data:`REPORT_FROM` configurations the distances are
    :func:`report_distances`': exact in float64, within :data:`CERTIFY_TOLERANCE` below the exact
    ones (never above) in float32. Under ``jax.vmap`` the mapped axis joins the batch (the same
    program as a batched call); the gradient is each pair's exact kernel's.
    One concrete configuration ``q (dof,)`` without a base pose is answered by the real-time
    path's certified bounds where they meet on every pair
    (:func:`jaxcollide.realtime.pair_distances_one`: each within 1e-9 m, never above).

    Example:
      >>> import jaxcollide as jc, numpy as np
      >>> robot = jc.load_robot("paper")
      >>> r = jc.self_collision(robot, np.radians([-97.0, -11, -137, 91, 9, 6, 20]))
      >>> r.closest_names(), round(float(r.min_distance), 3)
      (('L0', 'L4'), 0.042)
    """
    q, base_pose = _validate(robot, q, base_pose)
    if base_pose is None and np.ndim(q) == 1 and concrete(q, margin):
        out = _report_one(robot, np.asarray(q), float(margin))
        if out is not None:
            return out
    return program_cache.run(_report_jit, robot, q, base_pose, margin)


@jax.jit
def _report_arrays(d, flags):
    """The arrays of a :class:`CollisionReport` of one configuration from host values: one call,
    one transfer (five arrays put on the device one by one cost five times as much)."""
    i = flags[0]
    return d, d[i], i, flags[1] != 0, flags[2] != 0


def _report_one(robot: Robot, q: np.ndarray, margin: float) -> CollisionReport | None:
    """:func:`self_collision` of one concrete configuration from the real-time path's refined
    bounds (:func:`jaxcollide.realtime.pair_distances_one`), or None where they leave a pair
    open."""
    d = realtime.pair_distances_one(robot, q)
    if d is None:
        return None
    dtype = realtime.call_dtype(q)
    d = d.astype(dtype)
    i = int(np.argmin(d))
    lo, hi = (np.asarray(x, dtype) for x in (robot.q_lower, robot.q_upper))
    q = q.astype(dtype)
    within = bool(np.all((q >= lo) & (q <= hi)))
    flags = np.array([i, not (d[i] > margin), within], np.int32)
    d, dmin, idx, hit, ok = _report_arrays(d, flags)
    return CollisionReport(
        distances=d,
        min_distance=dmin,
        closest_pair=idx,
        in_collision=hit,
        within_limits=ok,
        pair_names=tuple(robot.pair_names),
    )


def min_distance(robot: Robot, q: Any, base_pose: Any = None) -> Array:
    """``(...,)`` smallest signed distance over the checked pairs (metres), differentiable in ``q``
    and the base pose.

    Same arguments and batching as :func:`self_collision`. ``jax.grad`` of the sum gives the
    gradient of each configuration's clearance; where two pairs tie for the minimum the gradient
    is one of theirs (a valid subgradient). NaN in → NaN out.

    Second derivatives (``jax.hessian``, grad of grad) run, but are not the exact Hessian: the
    closest pair's support direction found by the search is held fixed, so they omit how that
    direction turns with ``q`` (tests/test_check.py: off by 0.2 against central differences of
    the gradient at one configuration of a 3-link arm). Use first-order methods, or differences
    of the gradient.

    One concrete configuration ``q (dof,)`` without a base pose is answered by the real-time
    path's certified bounds where they meet (:func:`jaxcollide.realtime.min_distance_one`: within
    1e-9 m of the distance, never above it).
    """
    q, base_pose = _validate(robot, q, base_pose)
    if concrete(q, base_pose):  # nothing to differentiate: the forward program (concrete_program)
        if base_pose is None and np.ndim(q) == 1:
            # One configuration: the real-time path's bounds, refined, where they meet (a
            # separated closest pair); what they leave open, the program below.
            out = realtime.min_distance_one(robot, np.asarray(q))
            if out is not None:
                return out
        return program_cache.run(concrete_program(_min_distance, q, base_pose), robot, q, base_pose)
    if transformed_in_jit(q, base_pose):
        # Differentiated (or vmapped) inside jit: inline, so that linearising traces the search
        # once (in the jvp rule), not also as the primal of a nested jit.
        return _min_distance(robot, q, base_pose)
    return _min_distance_jit(robot, q, base_pose)


def _select_with_witness(robot: Robot, q, base_pose):
    """:func:`min_distance_and_grad`'s first program: the minimum (NaN where the input is not
    finite), its argmin pair and the search's witness (:func:`bound_first_minimum`)."""
    q = jnp.asarray(q)
    qs, T_base = _prepare_select(robot, q, base_pose)
    sg = lax.stop_gradient
    val, grp_id, idx, wit = bound_first_minimum(robot, sg(qs), sg(T_base), witness=True)
    return jnp.where(non_finite(q, base_pose), jnp.nan, val), grp_id, idx, wit


def _gradient_at(robot: Robot, q, base_pose, val, grp_id, idx, wit):
    """:func:`min_distance_and_grad`'s second program: the gradient of the argmin pair's exact
    distance (``val`` is not used: the first program's results are passed whole)."""
    q = jnp.asarray(q)
    qs, T_base = _prepare_select(robot, q, base_pose)
    # The minimum is the exact distance of its argmin pair: differentiate that pair's kernel
    # alone (as min_distance's jvp does), one reverse pass for the whole batch (configurations
    # are independent, so the gradient of the sum is each one's own).
    e, pull = jax.vjp(lambda x: _exact_at(robot, x, T_base, grp_id, idx, wit), qs)
    (g,) = pull(jnp.ones_like(e))
    g = jnp.broadcast_to(g, (*grp_id.shape, q.shape[-1]))
    return jnp.where(non_finite(q, base_pose)[..., None], jnp.nan, g)


def _min_distance_and_grad(robot: Robot, q, base_pose):
    q = jnp.asarray(q)
    if not robot.groups:
        return jnp.full(q.shape[:-1], jnp.inf, float_dtype(q)), jnp.zeros_like(q, float_dtype(q))
    first = _select_with_witness(robot, q, base_pose)
    return first[0], _gradient_at(robot, q, base_pose, *first)


_min_distance_and_grad_jit = jax.jit(_min_distance_and_grad)
_select_with_witness_jit = jax.jit(_select_with_witness)
_gradient_at_jit = jax.jit(_gradient_at)


def min_distance_and_grad(robot: Robot, q: Any, base_pose: Any = None) -> tuple[Array, Array]:
    """``(d, g)``: :func:`min_distance` ``(...,)`` and its gradient with respect to ``q``
    ``(..., dof)``, per configuration.

    The values and gradients of ``jax.vmap(jax.value_and_grad(min_distance))`` (the same selection
    and the same differentiated kernel). On concrete arrays: two jitted programs, the search and
    the gradient at its witness, compiled side by side on their first call
    (:func:`jaxcollide.program_cache.run_chain`) and, like :func:`min_distance`'s, kept on disk
    between processes, so that a later process loads them instead of tracing and compiling. NaN
    in ``q`` or the base pose gives NaN for that configuration's value and gradient. For
    derivatives with respect to the base pose, or inside a larger differentiated function, use
    ``jax.grad`` of :func:`min_distance`.

    Example:
      >>> import jaxcollide as jc, numpy as np
      >>> robot = jc.load_robot("paper")
      >>> d, g = jc.min_distance_and_grad(robot, np.radians([-97.0, -11, -137, 91, 9, 6, 20]))
      >>> round(float(d), 3), g.shape
      (0.042, (7,))
    """
    q, base_pose = _validate(robot, q, base_pose)
    if not robot.groups or not concrete(q, base_pose):
        return _min_distance_and_grad_jit(robot, q, base_pose)
    # Two programs (the search, then the gradient at its witness), compiled side by side: their
    # first call takes half as long as one program of both, and they run as fast.
    first, g = program_cache.run_chain(
        _select_with_witness_jit, _gradient_at_jit, robot, q, base_pose
    )
    return first[0], g


def _below_threshold(robot: Robot, q, base_pose, thresholds) -> Array:
    if not robot.groups:
        q = jnp.asarray(q)
        return jnp.zeros(q.shape[:-1], bool) | ~jnp.all(jnp.isfinite(q), axis=-1)
    q, T_base = _prepare_select(robot, q, base_pose)
    sg = lax.stop_gradient  # a decision: nothing to differentiate (see _batched_select)
    thr = jnp.asarray(thresholds, q.dtype)
    margin = _batched_select(robot, stop=0.0)(sg(q), sg(T_base), sg(thr))[0]
    return ~(margin >= 0) | non_finite(q, T_base)  # NaN anywhere: True (fail-safe)


_below_threshold_jit = plain_jit(_below_threshold)


def _below_zero(robot: Robot, q, base_pose) -> Array:
    """:func:`_below_threshold` at zero thresholds, without the thresholds: ``distance - 0`` is
    ``distance``, so the margin and the decision are the same bits, and the bound-first search
    runs without a per-pair offset (a traced offset splits the lower bounds' fused loops, which
    halves the search's speed on the paper arm)."""
    if not robot.groups:
        return _below_threshold(robot, q, base_pose, 0.0)
    q, T_base = _prepare_select(robot, q, base_pose)
    sg = lax.stop_gradient
    margin = _batched_select(robot, stop=0.0)(sg(q), sg(T_base))[0]
    return ~(margin >= 0) | non_finite(q, T_base)  # NaN anywhere: True (fail-safe)


def below_threshold(robot: Robot, q: Any, thresholds: Any, base_pose: Any = None) -> Array:
    """``(...,)`` bool: does some checked pair's exact distance fall below its threshold? The
    monitor's abort test (eq. 3) for many configurations at once.

    ``thresholds`` ``(P,)``: metres, one per checked body pair in ``robot.pair_names`` order (a
    scalar applies to every pair), e.g. :func:`jaxcollide.monitor.pair_thresholds`. Same
    ``q``/``base_pose`` batching as :func:`self_collision`. Exact, but cheaper than comparing
    :func:`pair_distances`: a pair is evaluated exactly only where its lower bound is below its
    threshold, and a configuration is done as soon as one pair is. Zero thresholds (contact) run
    without per-pair offsets: the same decisions, faster. One configuration ``q (dof,)`` without a
    base pose is decided by the real-time monitor's certified bounds where they settle it
    (:func:`jaxcollide.realtime.below_threshold_one`): the same decisions. NaN in ``q`` or the base
    pose gives True (fail-safe). Not differentiable (a decision).
    """
    q, base_pose = _validate(robot, q, base_pose)
    P = len(robot.pairs)
    thr = (
        as_numbers(thresholds, "thresholds")
        if not isinstance(thresholds, jax.Array)
        else thresholds
    )
    if np.ndim(thr) == 0:
        thr = jnp.full((P,), thr)
    if np.shape(thr) != (P,):
        raise ValueError(f"thresholds: expected a scalar or shape ({P},), got {np.shape(thr)}")
    zero = False
    if not isinstance(thr, jax.core.Tracer):
        host = np.asarray(thr)
        if not np.isfinite(host).all():
            raise ValueError("thresholds: expected finite numbers")
        zero = not host.any()
    if concrete(q, base_pose, thr):
        if base_pose is None and np.ndim(q) == 1:
            # One configuration: the monitor's certified bounds decide most (RESULTS.md, Monitor
            # latency); what they leave open, this path below.
            out = realtime.below_threshold_one(robot, np.asarray(q), host)
            if out is not None:
                return out
        if zero:  # the offset-free program: the same decisions (see _below_zero)
            prog = concrete_program(_below_zero, q, base_pose)
            return program_cache.run(prog, robot, q, base_pose)
        prog = concrete_program(_below_threshold, q, base_pose)
        return program_cache.run(prog, robot, q, base_pose, thr)
    return _below_threshold_jit(robot, q, base_pose, thr)


def min_distance_chunked(robot: Robot, qs: Any, base_pose: Any = None, chunk: int = 65536) -> Array:
    """:func:`min_distance` of ``qs (N, dof)`` in fixed-size compiled chunks (bounded memory).

    The configurations are fed ``chunk`` at a time to one compiled function (the last chunk is padded
    with copies of its first row and the padding is dropped), so memory beyond the input and the
    ``(N,)`` result is that of one chunk, whatever ``N``. ``qs`` may be a NumPy array on the host
    (each chunk is copied to the device as it is needed) or a device array. ``base_pose`` is None, one
    pose for all, or ``(N, 7)`` / ``(N, 4, 4)``, chunked alongside.

    Returns:
      ``(N,)`` min distances (device array, dtype of the chunks: float32 unless x64 is on and ``qs``
      is float64).
    """
    if not isinstance(robot, Robot):
        raise ValueError(f"robot: expected a Robot, got {type(robot).__name__}")
    chunk = int(chunk)
    if chunk < 1:
        raise ValueError(f"chunk: must be >= 1, got {chunk}")
    if not isinstance(qs, jax.Array):
        qs = as_numbers(qs, "qs")
    if np.ndim(qs) != 2 or np.shape(qs)[1] != robot.dof:
        raise ValueError(f"qs: expected shape (N, {robot.dof}), got {np.shape(qs)}")
    n = int(np.shape(qs)[0])
    bshape = np.shape(base_pose) if base_pose is not None else ()
    per_config = (len(bshape) == 2 and bshape[1] == 7) or len(bshape) == 3
    if per_config and bshape[0] != n:
        raise ValueError(f"base_pose: expected one pose or {n} poses, got shape {bshape}")
    if base_pose is not None:
        _validate(robot, np.zeros(robot.dof), base_pose)
    if n == 0:
        return jnp.zeros((0,), jnp.result_type(float))

    def take(x, lo, hi):
        part = x[lo:hi]
        if hi - lo < chunk:  # pad the last chunk to the compiled size
            pad = np.repeat(np.asarray(part[:1]), chunk - (hi - lo), axis=0)
            part = np.concatenate([np.asarray(part), pad], axis=0)
        return part

    out = []
    for lo in range(0, n, chunk):
        hi = min(lo + chunk, n)
        bp = take(base_pose, lo, hi) if per_config else base_pose
        part = jnp.asarray(take(qs, lo, hi))
        d = program_cache.run(concrete_program(_min_distance, part, bp), robot, part, bp)
        out.append(d[: hi - lo])
    return out[0] if len(out) == 1 else jnp.concatenate(out)
