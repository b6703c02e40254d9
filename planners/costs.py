"""Trajectory costs: plain functions of a waypoint array.

A trajectory is an array ``q`` of shape ``(N, dof)`` (radians for revolute joints, metres for
prismatic ones): row 0 is the start, row N-1 the goal, consecutive rows are joined by straight lines
in joint space. Every cost below is a pure function of such an array (and of fixed parameters), so it
can be summed, weighted, differentiated with ``jax.grad`` and vmapped over many trajectories.

Finite differences are taken per *segment index*, not per second: the time scaling is chosen after
optimisation from the joint velocity limits (see :func:`planners.trajopt.time_parameterise`), so
"velocity" here is ``q[k+1] - q[k]`` and "acceleration" is ``q[k+1] - 2 q[k] + q[k-1]``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from jaxcollide.geometry.primitives import capsule_capsule

Array = jax.Array


def velocity(q: Array) -> Array:
    """First differences ``q[k+1] - q[k]``: ``(N, dof) -> (N-1, dof)``."""
    return q[1:] - q[:-1]


def acceleration(q: Array) -> Array:
    """Second differences ``q[k+1] - 2 q[k] + q[k-1]``: ``(N, dof) -> (N-2, dof)``."""
    return q[2:] - 2.0 * q[1:-1] + q[:-2]


def smoothness_cost(q: Array, acc_weight: float = 1.0) -> Array:
    """Sum of squared first differences plus ``acc_weight`` x sum of squared second differences.

    Both terms are scaled so that they do not depend on the number of waypoints N for a fixed path:
    for a straight line of joint-space length ``l`` sampled uniformly, the velocity term equals
    ``l**2`` and the acceleration term is 0. The velocity term is minimised (for a fixed geometric path)
    by uniformly spaced waypoints, which is what the uniform time scaling assumes.
    """
    n_seg = q.shape[0] - 1
    v = velocity(q)
    a = acceleration(q)
    return n_seg * jnp.sum(v * v) + acc_weight * n_seg**3 * jnp.sum(a * a)


def clearance_hinge(distances: Array, target: float | Array) -> Array:
    """Mean over samples of the squared hinge ``sum_pairs max(0, target - d)**2``.

    ``distances`` is ``(S, P)`` (samples x checked pairs, metres); pairs with clearance above the
    target cost nothing, so the gradient only acts on pairs that are too close (or penetrating).
    """
    h = jnp.maximum(target - distances, 0.0)
    return jnp.sum(h * h) / distances.shape[0]


def limit_cost(q: Array, q_lower: Array, q_upper: Array) -> Array:
    """Sum of squared joint-position limit violations of ``q`` ``(N, dof)`` (0 inside the box)."""
    over = jnp.maximum(q - q_upper[None, :], 0.0)
    under = jnp.maximum(q_lower[None, :] - q, 0.0)
    return jnp.sum(over * over + under * under)


def upsample(q: Array, factor: int) -> Array:
    """Points on the piecewise-linear path: each segment split into ``factor`` equal steps.

    ``(N, dof) -> ((N-1) * factor + 1, dof)``; the original waypoints are included.
    """
    if factor < 1:
        raise ValueError(f"upsample: factor must be >= 1, got {factor}")
    s = jnp.arange(factor, dtype=q.dtype) / factor  # (factor,)
    inner = q[:-1, None, :] + s[None, :, None] * velocity(q)[:, None, :]  # (N-1, factor, dof)
    return jnp.concatenate([inner.reshape(-1, q.shape[1]), q[-1:]], axis=0)


def bspline_samples(q: Array, factor: int) -> Array:
    """Points on the clamped uniform cubic B-spline of waypoints ``q`` ``(N, dof)`` (first and
    last repeated three times, as :func:`planners.timing.bspline_trajectory` runs it), ``factor``
    per segment: ``(N+1) * factor + 1`` points, the ends included."""
    if factor < 1:
        raise ValueError(f"bspline_samples: factor must be >= 1, got {factor}")
    C = jnp.concatenate([q[:1], q[:1], q, q[-1:], q[-1:]], axis=0)  # (N+4, dof)
    n_seg = C.shape[0] - 3
    t = jnp.arange(factor, dtype=q.dtype) / factor
    basis = (
        jnp.stack(
            [(1 - t) ** 3, 3 * t**3 - 6 * t**2 + 4, -3 * t**3 + 3 * t**2 + 3 * t + 1, t**3], axis=1
        )
        / 6.0
    )  # (factor, 4)
    windows = jnp.stack([C[k : k + n_seg] for k in range(4)], axis=1)  # (n_seg, 4, dof)
    pts = jnp.einsum("fk,skd->sfd", basis, windows).reshape(-1, q.shape[1])
    return jnp.concatenate([pts, q[-1:]], axis=0)


def path_length(q: Array) -> Array:
    """Euclidean joint-space length of the piecewise-linear path (radians for revolute joints)."""
    return jnp.sum(jnp.linalg.norm(velocity(q), axis=-1))


def capsule_clearance(robot) -> Callable[[Array], Array]:
    """A cheap, differentiable surrogate of the robot's clearances: ``q (dof,) -> (S,)`` metres.

    One entry per checked *shape* pair (the hinge then acts on every shape pair, which is smoother
    than on the per-body minimum). Every cylinder is replaced by the capsule on the same axis with the
    same radius, and a sphere by a zero-length capsule: the capsule contains the cylinder, so each
    surrogate distance is a lower bound of the exact one (tested) and a trajectory the surrogate finds
    clear is, up to sampling, clear for the exact cylinders too. Robots with boxes are not supported
    by this surrogate (ValueError); the verification always uses the exact checker.
    """
    import numpy as np

    p0s, p1s, radii, frames = [], [], [], []
    first = []  # index of each body's first shape in the stacked arrays
    for b, body in enumerate(robot.bodies):
        first.append(len(p0s))
        for k, s in enumerate(body.shapes):
            if s.kind in ("cylinder", "capsule"):
                p0s.append(np.asarray(s.p0))
                p1s.append(np.asarray(s.p1))
            elif s.kind == "sphere":
                p0s.append(np.asarray(s.center))
                p1s.append(np.asarray(s.center))
            else:
                raise ValueError(
                    f"capsule_clearance: body {body.name!r}, shape {k}: kind {s.kind!r} has no "
                    "capsule surrogate (cylinders, capsules and spheres only)"
                )
            radii.append(float(np.asarray(s.radius)))
            frames.append(int(robot.body_frame[b]))
    ia, ib = [], []
    for a, b in robot.pairs:
        na, nb = len(robot.bodies[a].shapes), len(robot.bodies[b].shapes)
        for i in range(na):
            for j in range(nb):
                ia.append(first[a] + i)
                ib.append(first[b] + j)
    p0s = np.stack(p0s)
    p1s = np.stack(p1s)
    radii = np.asarray(radii)
    frames = np.asarray(frames)
    ia = np.asarray(ia, np.int64)
    ib = np.asarray(ib, np.int64)
    kernel = jax.vmap(capsule_capsule)

    def clearance(q: Array) -> Array:
        Ts = robot.fk(q)[frames]  # (n_shapes, 4, 4)
        dt = Ts.dtype
        R, t = Ts[:, :3, :3], Ts[:, :3, 3]
        w0 = jnp.einsum("nij,nj->ni", R, jnp.asarray(p0s, dt)) + t
        w1 = jnp.einsum("nij,nj->ni", R, jnp.asarray(p1s, dt)) + t
        r = jnp.asarray(radii, dt)
        sd, _, _ = kernel(w0[ia], w1[ia], r[ia], w0[ib], w1[ib], r[ib])
        return sd

    return clearance


def capsule_pair_lower_bound(robot) -> Callable[[Array], Array]:
    """Per checked *body* pair, a proven lower bound of the exact distance: ``q (dof,) -> (P,)``.

    The minimum over each pair's shape pairs of :func:`capsule_clearance` (capsules contain the
    cylinders, and a signed distance can only decrease when a body grows).
    """
    import numpy as np

    per_shape = capsule_clearance(robot)
    owner = []
    for p, (a, b) in enumerate(robot.pairs):
        owner += [p] * (len(robot.bodies[a].shapes) * len(robot.bodies[b].shapes))
    owner = np.asarray(owner, np.int64)
    n_pairs = len(robot.pairs)

    def bound(q: Array) -> Array:
        sd = per_shape(q)
        return jnp.full((n_pairs,), jnp.inf, sd.dtype).at[owner].min(sd)

    return bound
