"""Gradient-based trajectory optimisation with optax, jitted end to end.

The decision variable is the interior of a waypoint array ``q`` ``(N, dof)`` whose first and last
rows are pinned to the start and the goal. The cost (all terms in :mod:`planners.costs`) is

    smooth_weight * smoothness(q)
  + clearance_weight * mean_samples sum_pairs max(0, margin + buffer - d_pair(q_sample))**2
  + limit_weight * joint-limit violation**2

where the clearance samples are the waypoints plus ``substeps - 1`` points inside every segment
(``curve="polyline"``) or ``substeps`` points per segment of the waypoints' B-spline
(``curve="bspline"``, the curve :mod:`planners.timing` runs), and ``d_pair`` is a differentiable
*surrogate* of the per-pair distances (for a robot: :func:`jaxcollide.bounds.pair_lower_bounds`,
a lower bound of the exact distance). The optimiser result is never trusted: :mod:`planners.verify`
certifies it with the exact checker. :class:`Planner` runs the optimiser as the smoothing stage of
:mod:`planners.pipeline`.

Optimiser: ``optax.adam`` with a cosine-decayed step. Adam's per-coordinate normalisation makes the
step size (in radians) independent of the very different scales of the smoothness and clearance
terms (a 5 m boom arm gives gradients 10x larger than a 0.5 m wrist), the hinge cost is only
piecewise smooth so second-order / line-search methods (L-BFGS) buy little, and a fixed-size update
vmaps cleanly over problems and seeds. The loop is a ``lax.while_loop`` that stops once the surrogate
clearance at every sample is at least ``margin + buffer / 2`` and the limits hold (after
``min_iterations``), or after ``max_iterations``; under ``vmap`` it runs until every lane stops.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from planners import costs, pipeline, verify
from planners.result import PlanResult

Array = jax.Array


class TrajOptOptions(NamedTuple):
    """Hyper-parameters of the optimiser (all static: changing one recompiles).

    Attributes:
        n_waypoints: N, waypoints including start and goal.
        substeps: collision samples per segment in the cost (1 = waypoints only).
        max_iterations / min_iterations: bounds on the optax loop.
        learning_rate: Adam's initial step (metres of motion with the planner's joint scale, radians
            without one), cosine-decayed to 10 % over max_iterations.
        buffer: the optimiser aims for ``margin + buffer`` (metres) so that the exact, densely
            verified clearance ends above ``margin`` despite the surrogate and the sampling.
        smooth_weight, acc_weight, clearance_weight, limit_weight: cost weights.
        curve: what the clearance samples lie on: ``"polyline"`` (the waypoints joined by
            straight lines) or ``"bspline"`` (the clamped cubic B-spline of the waypoints, the
            curve the planner's timing runs, :mod:`planners.timing`).
        stop_no_worse: also stop (after min_iterations) once the surrogate clearance is at least
            the initial trajectory's: for smoothing a path that is certified already, whose
            surrogate (a lower bound) may never reach ``margin + buffer / 2``.
        run_iterations: when > 0, the loop ends after this many updates, the step schedule
            still spanning max_iterations (a lane that has not stopped by then rarely does).
    """

    n_waypoints: int = 16
    substeps: int = 2
    max_iterations: int = 200
    min_iterations: int = 20
    learning_rate: float = 0.1
    buffer: float = 0.05
    smooth_weight: float = 1.0
    acc_weight: float = 0.1
    clearance_weight: float = 1.0e4
    limit_weight: float = 1.0e3
    curve: str = "polyline"
    stop_no_worse: bool = False
    run_iterations: int = 0


class TrajOptState(NamedTuple):
    """State of the optimisation loop.

    Attributes:
        q_inner: ``(N-2, dof)`` interior waypoints times the joint scale (the decision variable).
        opt_state: optax state of the Adam transform.
        iteration: number of updates done (int32 scalar).
        feasible: whether the last evaluated trajectory met the surrogate stopping test.
        cost: the last total cost (scalar).
    """

    q_inner: Array
    opt_state: optax.OptState
    iteration: Array
    feasible: Array
    cost: Array


def straight_line(start: Array, goal: Array, n_waypoints: int) -> Array:
    """``n_waypoints`` points evenly spaced on the joint-space line from start to goal: ``(N, dof)``."""
    s = jnp.linspace(0.0, 1.0, n_waypoints, dtype=start.dtype)[:, None]
    return start[None, :] + s * (goal - start)[None, :]


def via_point_path(start: Array, goal: Array, via: Array, n_waypoints: int) -> Array:
    """A two-leg path start -> via -> goal, resampled to ``n_waypoints`` points uniform in length.

    Used as a random initial guess (multi-start); ``via`` ``(dof,)``.
    """
    l1 = jnp.linalg.norm(via - start)
    l2 = jnp.linalg.norm(goal - via)
    # Guard the division: a via point on the start gives a zero-length first leg.
    total = jnp.maximum(l1 + l2, 1e-9)
    s = jnp.linspace(0.0, 1.0, n_waypoints, dtype=start.dtype)[:, None] * total
    l1c = jnp.maximum(l1, 1e-9)
    l2c = jnp.maximum(l2, 1e-9)
    leg1 = start[None, :] + jnp.clip(s / l1c, 0.0, 1.0) * (via - start)[None, :]
    leg2 = via[None, :] + jnp.clip((s - l1) / l2c, 0.0, 1.0) * (goal - via)[None, :]
    return jnp.where(s <= l1, leg1, leg2)


def make_cost(
    clearance_fn: Callable[[Array], Array],
    q_lower: Array,
    q_upper: Array,
    options: TrajOptOptions,
) -> Callable[[Array, Array, Array, Array], tuple[Array, Array]]:
    """Build ``cost(q_inner, start, goal, margin) -> (total, min_sample_clearance)``.

    ``clearance_fn(q (dof,)) -> (P,)`` per-pair (surrogate) distances in metres.
    """
    batched_clearance = jax.vmap(clearance_fn)

    def cost(q_inner, start, goal, margin):
        q = jnp.concatenate([start[None], q_inner, goal[None]], axis=0)
        if options.curve == "bspline":
            samples = costs.bspline_samples(q, options.substeps)
        else:
            samples = costs.upsample(q, options.substeps)
        d = batched_clearance(samples)  # (S, P)
        total = (
            options.smooth_weight * costs.smoothness_cost(q, options.acc_weight)
            + options.clearance_weight * costs.clearance_hinge(d, margin + options.buffer)
            + options.limit_weight * costs.limit_cost(q_inner, q_lower, q_upper)
        )
        return total, jnp.min(d)

    return cost


def make_optimizer(
    clearance_fn: Callable[[Array], Array],
    q_lower: Array,
    q_upper: Array,
    options: TrajOptOptions | None = None,
    joint_scale: Array | None = None,
    group: bool = False,
) -> Callable[[Array, Array, Array, Array], tuple[Array, Array, Array]]:
    """Build the jittable ``optimise(start, goal, q_init, margin) -> (q, iterations, feasible)``.

    ``start``, ``goal`` ``(dof,)``; ``q_init`` ``(N, dof)`` an initial trajectory (its first and last
    rows are replaced by start and goal); ``margin`` a scalar in metres. Returns the optimised
    ``(N, dof)`` trajectory, the iteration count and the surrogate feasibility flag. Pure and
    traceable: vmap it over problems and seeds, and jit it once.

    ``joint_scale`` ``(dof,)`` (metres per joint unit, default 1): Adam runs on ``z = q * scale``, so
    ``learning_rate`` is a step in metres of motion rather than in radians. With the largest
    distance of any body from each joint's axis as the scale, one step moves no point of the arm by
    much more than the learning rate whichever joint moves (a 0.03 rad step of a base joint swings
    a 12 m boom tip by 0.36 m, the same step of a wrist joint moves 0.2 m of end effector by 6 mm).

    ``group=True``: ``q_init`` ``(S, N, dof)`` holds S lanes of one problem (the outputs gain a
    leading S axis), optimised together in one loop that ends as soon as one lane stops: a caller
    that wants one trajectory per problem has it then, and the other lanes' remaining iterations
    would cost as much as the first's (a vmapped loop runs every lane until all stop).
    """
    options = TrajOptOptions() if options is None else options
    if options.curve not in ("polyline", "bspline"):
        raise ValueError(f"options.curve: 'polyline' or 'bspline', got {options.curve!r}")
    cost = make_cost(clearance_fn, q_lower, q_upper, options)
    schedule = optax.cosine_decay_schedule(options.learning_rate, options.max_iterations, alpha=0.1)
    tx = optax.adam(schedule)
    q_lower = jnp.asarray(q_lower)
    q_upper = jnp.asarray(q_upper)
    scale = jnp.ones_like(q_lower) if joint_scale is None else jnp.asarray(joint_scale)

    def scaled_cost(z_inner, start, goal, margin):
        return cost(z_inner / scale[None, :], start, goal, margin)

    value_and_grad = jax.value_and_grad(scaled_cost, has_aux=True)

    last = options.max_iterations
    if options.run_iterations > 0:
        last = min(last, options.run_iterations)

    def feasible_of(z_inner, dmin, stop_at):
        q_inner = z_inner / scale[None, :]
        inside = jnp.all((q_inner >= q_lower[None, :]) & (q_inner <= q_upper[None, :]))
        return (dmin >= stop_at) & inside

    def init(start, goal, q_init, margin):
        """The loop's first state and the lane's stopping clearance."""
        q_inner0 = q_init[1:-1] * scale[None, :]  # the optimiser's variable z = q * scale
        (c0, d0), _ = value_and_grad(q_inner0, start, goal, margin)
        stop_at = margin + 0.5 * options.buffer
        if options.stop_no_worse:
            stop_at = jnp.minimum(stop_at, d0)
        state = TrajOptState(
            q_inner=q_inner0,
            opt_state=tx.init(q_inner0),
            iteration=jnp.zeros((), jnp.int32),
            feasible=feasible_of(q_inner0, d0, stop_at),
            cost=c0,
        )
        return state, stop_at

    def running(s: TrajOptState):
        done = s.feasible & (s.iteration >= options.min_iterations)
        return (s.iteration < last) & ~done

    def step(s: TrajOptState, start, goal, margin, stop_at):
        (c, dmin), g = value_and_grad(s.q_inner, start, goal, margin)
        # The feasibility test refers to the point the gradient was taken at: if it already
        # passes (after min_iterations) the loop stops before moving away from it.
        ok = feasible_of(s.q_inner, dmin, stop_at)
        updates, opt_state = tx.update(g, s.opt_state, s.q_inner)
        stop = ok & (s.iteration >= options.min_iterations)
        q_inner = jnp.where(stop, s.q_inner, optax.apply_updates(s.q_inner, updates))
        return TrajOptState(
            q_inner=q_inner,
            opt_state=opt_state,
            iteration=s.iteration + jnp.where(stop, 0, 1).astype(jnp.int32),
            feasible=ok,
            cost=c,
        )

    def optimise_one(start, goal, q_init, margin):
        state, stop_at = init(start, goal, q_init, margin)
        final = jax.lax.while_loop(running, lambda s: step(s, start, goal, margin, stop_at), state)
        q_inner = final.q_inner / scale[None, :]
        q = jnp.concatenate([start[None], q_inner, goal[None]], axis=0)
        return q, final.iteration, final.feasible

    def optimise_group(start, goal, q_init, margin):
        # One problem's lanes, each with its own loop body (vmapped), while no lane has stopped.
        state, stop_at = jax.vmap(lambda q0: init(start, goal, q0, margin))(q_init)
        lanes_step = jax.vmap(lambda s, m: step(s, start, goal, margin, m))
        final = jax.lax.while_loop(
            lambda s: jnp.all(jax.vmap(running)(s)), lambda s: lanes_step(s, stop_at), state
        )
        q_inner = final.q_inner / scale[None, None, :]
        S = q_init.shape[0]
        ends = lambda x: jnp.broadcast_to(x[None, None], (S, 1, x.shape[0]))  # noqa: E731
        q = jnp.concatenate([ends(start), q_inner, ends(goal)], axis=1)
        return q, final.iteration, final.feasible

    return optimise_group if group else optimise_one


# ----------------------------------------------------------------------------------------------
# Robot-level planning


def time_parameterise(q: Array, velocity_limits: Array) -> Array:
    """Time stamps ``(N,)`` (seconds) for waypoints ``q`` ``(N, dof)``: uniform segment duration
    ``dt = max_{k, j} |q[k+1, j] - q[k, j]| / v_j``, the shortest uniform timing that keeps every joint
    at or below its velocity limit ``v_j`` on the piecewise-linear path (0 for a path that does not
    move)."""
    v = jnp.asarray(velocity_limits, q.dtype)
    dt = jnp.max(jnp.abs(costs.velocity(q)) / v[None, :])
    return jnp.arange(q.shape[0], dtype=q.dtype) * dt


def initial_guesses(
    start: Array,
    goal: Array,
    q_lower: Array,
    q_upper: Array,
    n_waypoints: int,
    n_seeds: int,
    key: Array,
    spread: float,
) -> Array:
    """``(n_seeds, N, dof)`` initial trajectories: seed 0 the straight line, the others two-leg
    paths through a random via point (the midpoint plus a uniform offset in ``[-spread, spread]``
    radians per joint, clipped into the limits)."""
    mid = 0.5 * (start + goal)
    offsets = jax.random.uniform(
        key, (n_seeds, start.shape[0]), start.dtype, minval=-spread, maxval=spread
    )
    offsets = offsets.at[0].set(0.0)
    vias = jnp.clip(mid[None, :] + offsets, q_lower[None, :], q_upper[None, :])
    return jax.vmap(lambda v: via_point_path(start, goal, v, n_waypoints))(vias)


def validate_joint_vector(robot, name: str, q) -> np.ndarray:
    """``q`` as a ``(dof,)`` float64 array within the joint limits (a round-off of 1e-6 past a
    limit is clipped); ValueError naming ``name`` for a wrong shape, a non-finite value or a joint
    outside its limits."""
    try:
        v = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {robot.dof} joint values, got {q!r}") from None
    if v.shape != (robot.dof,):
        raise ValueError(f"{name}: expected {robot.dof} joint values, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: joint values must be finite, got {v.tolist()}")
    lo, hi = np.asarray(robot.q_lower), np.asarray(robot.q_upper)
    # A float32 round-off of a value on the limit (1e-6 rad) is not an error; it is clipped below.
    bad = np.flatnonzero((v < lo - 1e-6) | (v > hi + 1e-6))
    if len(bad):
        j = int(bad[0])
        raise ValueError(
            f"{name}: joint {robot.joint_names[j]!r} = {v[j]:.6g} is outside its limits "
            f"[{lo[j]:.6g}, {hi[j]:.6g}]"
        )
    return np.clip(v, lo, hi)


class Planner:
    """The planning pipeline for one robot and one set of options, compiled once and reused.

    :meth:`plan` / :meth:`plan_many` run :mod:`planners.pipeline`: honest failures (ends closer
    than the margin, a proven wall between them), the global stage (:mod:`planners.connect`), the
    optax smoothing of its path, B-spline timing within the velocity and acceleration limits and
    the dense exact verification, which alone decides ``success``.

    Args:
        robot: a :class:`jaxcollide.robot.Robot` (any shapes; the smoothing uses the lower bounds of
            :func:`jaxcollide.bounds.pair_lower_bounds`).
        margin: required clearance of every checked pair along the whole path (metres, > 0).
        options: :class:`TrajOptOptions`.
        n_seeds: trajectories optimised in parallel per problem (seed 0 starts from the global
            stage's path, the others from bent copies of it); the first that verifies is returned.
            Each lane costs about as much as the first on a CPU, and the bent copies seldom verify
            where seed 0 does not (the stop-and-go path is tried before them): one by default.
        seed_spread: half-width (radians) of the random via-point offsets of :meth:`optimise_lines`.
        verify_samples: samples of the dense verification per trajectory.
        exact_samples: exact distances per chunk where the lower bounds alone do not certify an
            interval (chunk after chunk, until every interval is certified or one whose two
            ends are exact is not); elsewhere the bound of
            :func:`jaxcollide.bounds.pair_lower_bounds`, never above the exact distance, so the
            certificate stays a proven lower bound.
        batch: problems per compiled call (``plan`` pads to it, ``plan_many`` chunks by it); on
            a CPU the smoothing runs one problem per call whatever ``batch`` is.
        time_limit: seconds the global stage may search per group of ``batch`` problems; a
            problem without a path by then fails with a message that says so.
        acceleration_limits: ``(dof,)`` rad/s^2 (m/s^2 for prismatic joints); default twice the
            velocity limits (full speed in half a second).

    Example:
        >>> import jaxcollide, numpy as np
        >>> from planners import Planner
        >>> robot = jaxcollide.load_robot("paper")
        >>> planner = Planner(robot, margin=0.05)
        >>> res = planner.plan(np.radians([0, 30, 120, 0, 0, 0, 0]),
        ...                    np.radians([0, 30, -120, 0, 0, 0, 0]))   # doctest: +SKIP
        >>> res.success, res.clearance >= 0.05                           # doctest: +SKIP
        (True, True)
    """

    def __init__(
        self,
        robot,
        *,
        margin: float = 0.05,
        options: TrajOptOptions | None = None,
        n_seeds: int = 1,
        seed_spread: float = 1.5,
        verify_samples: int = 16384,
        exact_samples: int = 256,
        batch: int = 1,
        time_limit: float = 5.0,
        acceleration_limits=None,
    ):
        from jaxcollide import bounds
        from jaxcollide.check import pair_distances
        from jaxcollide.monitor import motion_radii

        options = TrajOptOptions() if options is None else options
        margin = float(margin)
        if not (np.isfinite(margin) and margin > 0):
            raise ValueError(f"margin: must be a positive number of metres, got {margin!r}")
        if int(n_seeds) < 1:
            raise ValueError(f"n_seeds: must be >= 1, got {n_seeds!r}")
        if options.n_waypoints < 3:
            raise ValueError(f"options.n_waypoints: must be >= 3, got {options.n_waypoints}")
        lo = np.asarray(robot.q_lower, np.float64)
        hi = np.asarray(robot.q_upper, np.float64)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("robot: every joint needs finite position limits for planning")
        v = np.asarray(robot.velocity_limits, np.float64)
        if not (np.all(np.isfinite(v)) and np.all(v > 0)):
            raise ValueError("robot: every joint needs a finite, positive velocity limit")
        self.robot = robot
        self.margin = margin
        self.options = options
        self.n_seeds = int(n_seeds)
        self.seed_spread = float(seed_spread)
        self.verify_samples = int(verify_samples)
        self.batch = int(batch)
        # Problems per smoothing call. The optimiser's loop runs until every lane in the call
        # stops, and on a CPU a lane costs the same whether it still moves or not: there, a call
        # per problem does less work than one call for a batch (RESULTS.md, Planning).
        self.smooth_batch = 1 if jax.default_backend() == "cpu" else self.batch
        self.exact_samples = int(exact_samples)
        if self.batch < 1:
            raise ValueError(f"batch: must be >= 1, got {batch!r}")
        self.time_limit = float(time_limit)
        if not (np.isfinite(self.time_limit) and self.time_limit >= 0):
            raise ValueError(f"time_limit: must be a number of seconds >= 0, got {time_limit!r}")
        self.velocity_limits = v
        a = 2.0 * v if acceleration_limits is None else np.asarray(acceleration_limits, np.float64)
        if a.shape != v.shape or not (np.all(np.isfinite(a)) and np.all(a > 0)):
            raise ValueError(
                f"acceleration_limits: expected {robot.dof} finite, positive values, got {a!r}"
            )
        self.acceleration_limits = a
        self.reach = motion_radii(robot)  # (P, dof), the monitor's eq. 3 radii
        dt = jnp.result_type(float)
        q_lower, q_upper = jnp.asarray(lo, dt), jnp.asarray(hi, dt)
        reach = jnp.asarray(self.reach, dt)
        # Joint scale: the largest reach of any checked body about each joint (metres / radian).
        self.joint_scale = np.maximum(self.reach.max(axis=0, initial=0.0), 0.1)
        optimise = make_optimizer(
            lambda q: bounds.pair_lower_bounds(robot, q),
            q_lower,
            q_upper,
            options,
            joint_scale=jnp.asarray(self.joint_scale, dt),
        )

        def exact(qs):
            return pair_distances(robot, qs)

        def lower(qs):
            return bounds.pair_lower_bounds(robot, qs)

        def check(q):
            return verify.verify_path(
                exact,
                reach,
                q,
                q_lower,
                q_upper,
                margin,
                n_samples=self.verify_samples,
                lower_fn=lower,
                n_exact=self.exact_samples,
            )

        # The smoothing of the global stage's paths: clearance sampled on the B-spline the timing
        # runs, and a smaller buffer (some pairs of an arm stay close along whole regions).
        self.smooth_options = options._replace(
            curve="bspline",
            buffer=min(options.buffer, 0.02),
            substeps=max(options.substeps, 4),
            max_iterations=min(options.max_iterations, 100),
            # Smaller steps: Adam moves every joint by about the step (in metres of motion),
            # joints that barely affect the clearance included, and the path is feasible already.
            learning_rate=0.25 * options.learning_rate,
            stop_no_worse=True,
            # A problem's lanes stop once one of them stops, within about 30 iterations where
            # they stop at all: the rest of the 100 would only delay the stop-and-go fallback.
            run_iterations=40,
        )
        # A problem's lanes stop together once one of them stops: the pipeline returns one
        # trajectory per problem (the first lane that verifies).
        optimise_lanes = make_optimizer(
            lambda q: bounds.pair_lower_bounds(robot, q),
            q_lower,
            q_upper,
            self.smooth_options,
            joint_scale=jnp.asarray(self.joint_scale, dt),
            group=True,
        )

        def solve_lane(start, goal, q_init, fn=optimise):
            q, iters, feasible = fn(start, goal, q_init, margin)
            # Project the interior into the limits (the hinge leaves it at most slightly outside);
            # start and goal are inside already.
            q = q.at[1:-1].set(jnp.clip(q[1:-1], q_lower[None, :], q_upper[None, :]))
            return q, iters, feasible

        def solve(starts, goals, keys):
            # starts, goals (B, dof); keys (B, 2) -> lanes (B, n_seeds).
            inits = jax.vmap(
                lambda s, g, k: initial_guesses(
                    s, g, q_lower, q_upper, options.n_waypoints, self.n_seeds, k, self.seed_spread
                )
            )(starts, goals, keys)  # (B, S, N, dof)
            B, S = inits.shape[:2]
            flat = inits.reshape(B * S, *inits.shape[2:])
            rep = lambda x: jnp.repeat(x, S, axis=0)  # noqa: E731
            q, iters, feasible = jax.vmap(solve_lane)(rep(starts), rep(goals), flat)
            length = jax.vmap(costs.path_length)(q)
            t = jax.vmap(lambda qq: time_parameterise(qq, jnp.asarray(v, dt)))(q)
            unflat = lambda x: x.reshape(B, S, *x.shape[1:])  # noqa: E731
            return jax.tree.map(unflat, (q, t, iters, feasible, length))

        self._solve = jax.jit(solve)
        self._exact = jax.jit(exact)
        self._check = jax.jit(check)
        # One lane per problem per round, lane by lane (lax.map bounds memory: one lane is
        # verify_samples configurations).
        self._check_batch = jax.jit(lambda qs: jax.lax.map(check, qs))
        self._dtype = dt

        def smooth_problem(start, goal, inits):
            # inits (S, N, dof): the problem's lanes, each from its guess.
            q, iters, feasible = optimise_lanes(start, goal, inits, margin)
            # The interior projected into the limits, as in solve_lane.
            q = q.at[:, 1:-1].set(jnp.clip(q[:, 1:-1], q_lower[None, None], q_upper[None, None]))
            return q, iters, feasible, jax.vmap(costs.path_length)(q)

        self._smooth = jax.jit(jax.vmap(smooth_problem))

        n_verify = self.verify_samples

        # Every COARSE-th sample (and the last) of the dense samples, and each sample's coarse
        # interval.
        ci = np.r_[np.arange(0, n_verify - 1, COARSE), n_verify - 1]
        self._coarse_k = np.clip(
            np.searchsorted(ci, np.arange(n_verify), side="right") - 1, 0, len(ci) - 2
        )
        self._inner = np.ones(n_verify, bool)
        self._inner[ci] = False
        k_j, a_j, b_j = (
            jnp.asarray(x) for x in (self._coarse_k, ci[self._coarse_k], ci[self._coarse_k + 1])
        )

        def dense(q, m):
            # The verification's samples, their motion bounds and lower bounds of the exact
            # distances: pair_lower_bounds (capsules and separating axes) at the coarse samples;
            # at the others, where the coarse interval's certified bound is at least m +
            # COARSE_SLACK, the bound its two ends prove, max(d_a - (S - S_a), d_b - (S_b - S))
            # per pair (a pair's distance is 1-Lipschitz in its motion metric S: planners.verify),
            # whose intervals certify what the coarse one does. The other samples (ok_c False
            # for their coarse interval) get pair_lower_bounds on the host's request.
            qs, S = verify.dense_samples(q, reach, n_verify)
            d_c = bounds.pair_lower_bounds(robot, qs[ci])
            ok_c = jnp.min(verify.certified_lower_bound(d_c, S[ci]), axis=1) >= m + COARSE_SLACK
            d = jnp.maximum(d_c[k_j] - (S - S[a_j]), d_c[k_j + 1] - (S[b_j] - S))
            d = d.at[ci].set(d_c)
            return qs, S, d, ok_c

        self._dense = jax.jit(dense)
        self._lower = jax.jit(lambda qs: bounds.pair_lower_bounds(robot, qs))
        self._certify = jax.jit(
            lambda d, S, q, m: verify.certify(d, S, q, q_lower, q_upper, m, jnp.asarray(margin, dt))
        )
        self._walker = None
        self._walls = None

    # -- public -------------------------------------------------------------------------

    def verify(self, q) -> verify.Verification:
        """Certify any piecewise-linear trajectory ``q`` ``(K, dof)`` with the exact checker.

        Trajectories are padded to a multiple of 128 rows by repeating the last row (a
        zero-length segment changes nothing), so few lengths are ever compiled; the samples
        are ``verify_samples``, with the capsule / separating-axis bounds of
        :func:`jaxcollide.bounds.pair_lower_bounds` at every ``COARSE``-th one and at the others
        of each coarse interval that does not certify ``COARSE_SLACK`` above the margin (the
        other samples get the bound their coarse interval's ends prove), and the exact
        distances where the bounds are smallest.
        """
        q = np.asarray(q, np.float64)
        if q.ndim != 2 or q.shape[1] != self.robot.dof or q.shape[0] < 2:
            raise ValueError(f"q: expected (K >= 2, {self.robot.dof}) waypoints, got {q.shape}")
        return self.verify_many([q], [self.margin])[0]

    def plan(
        self, start, goal, key: Array | int = 0, time_limit: float | None = None
    ) -> PlanResult:
        """Plan one start-goal problem (radians); see :class:`PlanResult` and :meth:`plan_many`."""
        return self.plan_many(np.asarray(start)[None], np.asarray(goal)[None], key, time_limit)[0]

    def plan_many(
        self, starts, goals, key: Array | int = 0, time_limit: float | None = None
    ) -> list[PlanResult]:
        """Plan B problems: ``starts``, ``goals`` ``(B, dof)`` radians -> B :class:`PlanResult`.

        The pipeline (:mod:`planners.pipeline`) runs ``batch`` problems at a time, each group with
        the global stage's ``time_limit``; each result's ``time_s`` is its group's wall time divided
        by the number of problems in the group (amortised). A problem whose goal equals its start
        gets the trivial trajectory (:meth:`stay`). ``time_limit`` (seconds) overrides the
        planner's for this call.
        """
        import time

        starts, goals = self._problems(starts, goals)
        limit = self.time_limit if time_limit is None else float(time_limit)
        if not (np.isfinite(limit) and limit >= 0):
            raise ValueError(f"time_limit: must be a number of seconds >= 0, got {time_limit!r}")
        if isinstance(key, int):
            key = jax.random.PRNGKey(key)
        same = np.all(starts == goals, axis=1)
        out: list[PlanResult | None] = [None] * starts.shape[0]
        for b in np.flatnonzero(same):
            out[b] = self.stay(starts[b])
        todo = np.flatnonzero(~same)
        for c, lo in enumerate(range(0, len(todo), self.batch)):
            idx = todo[lo : lo + self.batch]
            t0 = time.perf_counter()
            res = pipeline.run(self, starts[idx], goals[idx], jax.random.fold_in(key, c), limit)
            wall = (time.perf_counter() - t0) / len(idx)
            for b, r in zip(idx, res, strict=True):
                out[b] = r._replace(time_s=wall)
        return out

    # -- the pipeline's parts --------------------------------------------------------------

    @property
    def walker(self):
        """The global stage's certified edge walks (:class:`planners.connect.EdgeWalker`)."""
        if self._walker is None:
            from planners.connect import EdgeWalker

            # 64 lanes per call, shared by a batch's problems: on a CPU a call's cost grows with
            # its lanes, so wider calls buy nothing there (RESULTS.md, Planning).
            self._walker = EdgeWalker(self.robot, self.margin, self.reach, lanes=64)
            q = np.zeros((self._walker.lanes, self.robot.dof))
            # Compile both widths now, not inside a search's time limit.
            self._walker.walk(q[:1], q[:1])
            self._walker.walk(q, q)
        return self._walker

    def walls(self) -> list:
        """The proven walls of the robot at the margin (:func:`planners.walls.find_walls`)."""
        if self._walls is None:
            from planners.walls import find_walls

            self._walls = find_walls(self.robot, self.reach, self.margin)
        return self._walls

    def blocking_wall(self, start, goal):
        """The proven wall between ``start`` and ``goal``, or None."""
        from planners.walls import blocking_wall

        return blocking_wall(self.walls(), np.asarray(start), np.asarray(goal))

    def pair_clearances(self, qs) -> np.ndarray:
        """``(n, P)`` exact per-pair distances of configurations ``qs`` ``(n, dof)``
        (:func:`jaxcollide.self_collision` in padded chunks of 256 rows: one compiled shape,
        shared with other callers of that size)."""
        import jaxcollide as jc

        qs = np.asarray(qs, np.float64)
        out = []
        for lo in range(0, len(qs), EXACT_CHUNK):
            part = qs[lo : lo + EXACT_CHUNK]
            pad = np.concatenate([part, np.repeat(part[:1], EXACT_CHUNK - len(part), axis=0)])
            d = jc.self_collision(self.robot, pad.astype(self._dtype)).distances
            out.append(np.asarray(d, np.float64)[: len(part)])
        return np.concatenate(out)

    def smooth(self, starts, goals, paths, rng):
        """Optimise ``n_seeds`` lanes per problem seeded from its certified path; returns host
        arrays ``q (B, S, N, dof)``, ``iterations``, ``feasible``, ``length`` ``(B, S)``."""

        n = self.options.n_waypoints
        inits = np.stack(
            [pipeline.smooth_seeds(p, n, self.n_seeds, self.joint_scale, rng) for p in paths]
        )
        outs = []
        chunk = self.smooth_batch
        for lo in range(0, len(paths), chunk):
            s, g, x = (starts[lo : lo + chunk], goals[lo : lo + chunk], inits[lo : lo + chunk])
            k = s.shape[0]
            if k < chunk:
                s, g, x = (_pad_to(a, chunk) for a in (s, g, x))
            r = jax.device_get(self._smooth(*(jnp.asarray(a, self._dtype) for a in (s, g, x))))
            outs.append([np.asarray(a)[:k] for a in r])
        return tuple(np.concatenate([o[i] for o in outs]) for i in range(4))

    def verify_many(self, qs: list, margins: list) -> list:
        """Verify trajectories (each ``(K, dof)``) at their own margins; host results."""

        # One trajectory per call: one compiled shape whatever the number of trajectories.
        # Every call is dispatched before the host work on the first result starts.
        padded = [pipeline.pad_rows(np.asarray(q, np.float64)) for q in qs]
        pending = [
            self._dense(jnp.asarray(q, self._dtype), jnp.asarray(m, self._dtype))
            for q, m in zip(padded, margins, strict=True)
        ]
        out: list = []
        for q, m, dense in zip(padded, margins, pending, strict=True):
            qs_k, S_k, dk, ok_c = (np.asarray(x) for x in jax.device_get(dense))
            m = float(m)
            # The samples of the coarse intervals that do not certify with room to spare.
            dk = np.array(dk)
            fine = np.flatnonzero(self._inner & ~ok_c[self._coarse_k])
            for lo in range(0, len(fine), FINE_CHUNK):
                idx = fine[lo : lo + FINE_CHUNK]
                part = qs_k[idx]
                pad = np.concatenate([part, np.repeat(part[:1], FINE_CHUNK - len(part), axis=0)])
                dk[idx] = np.asarray(self._lower(jnp.asarray(pad, self._dtype)))[: len(idx)]
            exact = np.zeros(dk.shape[0], bool)
            while True:
                # Exact distances at the ends of the intervals the bounds do not certify,
                # smallest bound first, a chunk at a time; the larger of two values that are
                # both at most the truth is kept. An interval whose two ends are exact already
                # and that still fails (by more than the device's round-off) decides the verdict.
                bad = _uncertified(dk, S_k, m)
                cand = np.flatnonzero((np.r_[bad, False] | np.r_[False, bad]) & ~exact)
                if len(cand) == 0:
                    break
                if np.any(_uncertified(dk, S_k, m - 1e-5) & exact[:-1] & exact[1:]):
                    break
                idx = cand[np.argsort(np.min(dk[cand], axis=1))][: self.exact_samples]
                dk[idx] = np.maximum(dk[idx], self.pair_clearances(qs_k[idx]))
                exact[idx] = True
            out.append(
                jax.device_get(
                    self._certify(*(jnp.asarray(x, self._dtype) for x in (dk, S_k, q, m)))
                )
            )
        return out

    def stay(self, q) -> PlanResult:
        """The trivial trajectory for a goal equal to the start ``q``: one waypoint, zero duration,
        its clearance the exact clearance of ``q``; ``success`` when that is at least the margin."""
        import time

        t0 = time.perf_counter()
        q = validate_joint_vector(self.robot, "q", q)
        d = self.pair_clearances(q[None])[0]
        worst = int(np.argmin(d))
        clearance = float(d[worst])
        ok = bool(clearance >= self.margin)
        msg = (
            ""
            if ok
            else f"start = goal, and its clearance {clearance:.4g} m < margin {self.margin:.4g} m"
        )
        return PlanResult(
            q=q[None],
            t=np.zeros(1),
            success=ok,
            clearance=clearance,
            iterations=0,
            time_s=time.perf_counter() - t0,
            path_length=0.0,
            worst_pair=tuple(self.robot.pair_names[worst]),
            message=msg,
        )

    def _problems(self, starts, goals) -> tuple[np.ndarray, np.ndarray]:
        """``(B, dof)`` starts and goals, each checked and within the limits."""
        starts = np.array(np.atleast_2d(np.asarray(starts, dtype=np.float64)))
        goals = np.array(np.atleast_2d(np.asarray(goals, dtype=np.float64)))
        for name, x in (("start", starts), ("goal", goals)):
            if x.ndim != 2 or x.shape[1] != self.robot.dof:
                raise ValueError(
                    f"{name}: expected {self.robot.dof} joint values per problem, got shape {x.shape}"
                )
        if starts.shape != goals.shape:
            raise ValueError(f"starts/goals: shapes differ, {starts.shape} vs {goals.shape}")
        for b in range(starts.shape[0]):
            starts[b] = validate_joint_vector(self.robot, f"start[{b}]", starts[b])
            goals[b] = validate_joint_vector(self.robot, f"goal[{b}]", goals[b])
        return starts, goals

    def optimise_lines(self, starts, goals, key) -> list[PlanResult]:
        """Trajectory optimisation alone, from the straight line and random via-point paths
        (``n_seeds`` lanes per problem; ``batch`` problems, already validated), each lane verified
        with the uniform timing of :func:`time_parameterise`: the local method, without the
        global stage (kept for comparison; :meth:`plan_many` runs the pipeline)."""
        import time

        starts, goals = self._problems(starts, goals)
        keys = jax.random.split(key, starts.shape[0])
        t0 = time.perf_counter()
        out = self._solve(jnp.asarray(starts, self._dtype), jnp.asarray(goals, self._dtype), keys)
        q, t, iters, feasible, length = jax.device_get(out)
        B, S = q.shape[:2]
        # Verify lanes in order of promise (surrogate-feasible first, then shorter), one lane per
        # unsolved problem per round, until each problem has a verified lane or none is left.
        order = [np.lexsort((length[b], ~feasible[b])) for b in range(B)]
        tried: list[list[tuple[int, verify.Verification]]] = [[] for _ in range(B)]
        solved = np.zeros(B, bool)
        for r in range(S):
            todo = [b for b in range(B) if not solved[b]]
            if not todo:
                break
            lanes = np.array([order[b][r] for b in range(B)])
            ver = jax.device_get(
                self._check_batch(jnp.asarray(q[np.arange(B), lanes], self._dtype))
            )
            for b in todo:
                v = jax.tree.map(lambda x, b=b: x[b], ver)
                tried[b].append((int(lanes[b]), v))
                solved[b] = bool(v.ok)
        elapsed = time.perf_counter() - t0
        results = []
        for b in range(B):
            ok_lanes = [(k, v) for k, v in tried[b] if bool(v.ok)]
            k, v = (
                ok_lanes[0] if ok_lanes else max(tried[b], key=lambda kv: _finite(kv[1].clearance))
            )
            results.append(
                _result(
                    self.robot,
                    q[b, k],
                    t[b, k],
                    iters[b, k],
                    v,
                    length[b, k],
                    self.margin,
                    elapsed / B,
                )
            )
        return results


def _pad_to(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` padded to ``n`` rows with copies of its last row."""
    return np.concatenate([a, np.repeat(a[-1:], n - a.shape[0], axis=0)])


EXACT_CHUNK = 256  # rows per exact evaluation (the size other paper-arm callers use)
COARSE = 8  # the verification's lower bounds first at every COARSE-th dense sample
COARSE_SLACK = 0.02  # metres above the margin a coarse interval's bound must be to stand
FINE_CHUNK = 512  # rows per evaluation of the finer samples' lower bounds


def _uncertified(d: np.ndarray, S: np.ndarray, margin: float) -> np.ndarray:
    """``(M-1,)`` the intervals whose :func:`planners.verify.certified_lower_bound` is below
    ``margin`` (or not finite) for some pair: where the exact distances are worth computing (the
    verdict is :func:`planners.verify.certify`'s)."""
    da, db = d[:-1], d[1:]
    lb = np.minimum(np.minimum(da, db), 0.5 * (da + db - (S[1:] - S[:-1])))
    return ~np.all(lb >= margin, axis=1)


def _finite(x) -> float:
    x = float(x)
    return x if np.isfinite(x) else -np.inf


def _result(robot, q, t, iters, v, length, margin, time_s) -> PlanResult:
    """A PlanResult from one lane and its verification."""
    ok = bool(v.ok)
    msg = ""
    if not ok:
        step = float(v.max_step)
        if not bool(v.within_limits):
            msg = "no verified trajectory: joint limits violated"
        elif step > margin:
            msg = f"no verified trajectory: verification step {step:.3g} m exceeds the margin"
        else:
            msg = (
                f"no verified trajectory: best certified clearance {float(v.clearance):.4g} m "
                f"< margin {margin:.4g} m"
            )
    return PlanResult(
        q=np.asarray(q),
        t=np.asarray(t),
        success=ok,
        clearance=float(v.clearance),
        iterations=int(iters),
        time_s=float(time_s),
        path_length=float(length),
        worst_pair=tuple(robot.pair_names[int(v.worst_pair)]),
        message=msg,
    )


def plan(robot, start, goal, *, margin: float = 0.05, key: int = 0, **kwargs) -> PlanResult:
    """Plan one trajectory from ``start`` to ``goal`` (``(dof,)`` radians) for ``robot``.

    A convenience around :class:`Planner` (which it caches per robot and options, so repeated calls do
    not recompile); ``kwargs`` go to :class:`Planner`.
    """
    return get_planner(robot, margin=margin, **kwargs).plan(start, goal, key)


_PLANNERS: dict = {}


def get_planner(robot, **kwargs) -> Planner:
    """A cached :class:`Planner` for ``robot`` and these keyword arguments."""
    k = (id(robot), tuple(sorted(kwargs.items())))
    hit = _PLANNERS.get(k)
    if hit is None or hit.robot is not robot:
        hit = Planner(robot, **kwargs)
        _PLANNERS[k] = hit
    return hit
