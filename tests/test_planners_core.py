"""Robot-independent tests of the planners' pieces: costs, the certificate, the optax loop, the QP.

A point "robot" in the plane (q = position, one circular obstacle) has an exact distance
``|q - c| - r`` that is 1-Lipschitz in q, i.e. reach 1 per coordinate, so every claim can be checked
against a closed form or a brute-force dense evaluation.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners import avoid, costs, trajopt, verify

CENTRE = jnp.array([0.0, 0.0])
RADIUS = 0.5
LOWER = jnp.array([-2.0, -2.0])
UPPER = jnp.array([2.0, 2.0])
REACH = jnp.ones((1, 2))
# No joint scale for the point: a 0.03 step (metres = radians here) over 24 waypoints.
POINT_OPTIONS = trajopt.TrajOptOptions(n_waypoints=24, substeps=3, learning_rate=0.03)


def point_distance(q):
    """Exact signed distance of the point q to the disc: (dof,) -> (P=1,)."""
    d = jnp.sqrt(jnp.sum((q - CENTRE) ** 2) + 1e-30) - RADIUS
    return d[None]


def test_finite_differences_and_smoothness_of_a_line():
    q = trajopt.straight_line(jnp.array([0.0, 1.0]), jnp.array([3.0, 5.0]), 11)
    np.testing.assert_allclose(costs.velocity(q), np.tile([0.3, 0.4], (10, 1)), atol=1e-6)
    np.testing.assert_allclose(costs.acceleration(q), 0.0, atol=1e-6)
    # Uniform straight line of length 5: the velocity term is l^2, the acceleration term 0.
    assert float(costs.smoothness_cost(q)) == pytest.approx(25.0, rel=1e-5)
    assert float(costs.path_length(q)) == pytest.approx(5.0, rel=1e-6)
    # Moving one waypoint off the line raises the cost.
    bent = q.at[5].add(jnp.array([0.2, -0.1]))
    assert float(costs.smoothness_cost(bent)) > 25.0


def test_upsample_hits_waypoints_and_midpoints():
    q = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    u = costs.upsample(q, 2)
    np.testing.assert_allclose(u, [[0, 0], [0.5, 0], [1, 0], [1, 1], [1, 2]])
    with pytest.raises(ValueError, match="factor"):
        costs.upsample(q, 0)


def test_hinge_and_limit_costs_are_zero_when_satisfied_and_positive_otherwise():
    d = jnp.array([[0.3, 0.2], [0.5, 0.01]])
    assert float(costs.clearance_hinge(d, 0.01)) == 0.0
    assert float(costs.clearance_hinge(d, 0.1)) == pytest.approx(0.09**2 / 2)
    lo, hi = jnp.array([-1.0, -1.0]), jnp.array([1.0, 1.0])
    assert float(costs.limit_cost(jnp.array([[0.5, -0.5]]), lo, hi)) == 0.0
    assert float(costs.limit_cost(jnp.array([[1.5, -1.25]]), lo, hi)) == pytest.approx(0.3125)


@pytest.fixture(scope="module")
def verify_point():
    fn = jax.vmap(point_distance)
    return jax.jit(lambda q, m: verify.verify_path(fn, REACH, q, LOWER, UPPER, m, n_samples=256))


def test_certificate_catches_tunnelling_between_clear_samples(verify_point):
    # Two waypoints, both 0.5 m clear; the segment between them passes through the disc.
    q = jnp.array([[-1.0, 0.0], [1.0, 0.0]])
    assert np.all(np.asarray(jax.vmap(point_distance)(q)) > 0.4)
    r = verify_point(q, 0.05)
    assert not bool(r.ok)
    assert float(r.clearance) < 0.0
    assert float(r.clearance) >= -RADIUS - 1e-5  # a lower bound, not below the true depth by much


def test_certificate_is_a_lower_bound_and_tight(verify_point):
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = jnp.asarray(rng.uniform(-1.8, 1.8, size=(4, 2)), jnp.float32)
        r = verify_point(q, 0.05)
        dense = jax.vmap(point_distance)(costs.upsample(q, 20000))
        true_min = float(jnp.min(dense))
        assert float(r.clearance) <= true_min + 1e-5
        # The certificate loses at most half a step (plus float32 round-off).
        assert float(r.clearance) >= true_min - 0.5 * float(r.max_step) - 1e-5


def test_verification_rejects_limits_nan_and_coarse_steps(verify_point):
    clear_path = jnp.array([[-1.0, 1.0], [1.0, 1.0]])
    assert bool(verify_point(clear_path, 0.05).ok)
    assert not bool(verify_point(clear_path.at[0, 0].set(-2.5), 0.05).ok)  # outside the limits
    assert not bool(verify_point(clear_path.at[1, 1].set(jnp.nan), 0.05).ok)
    # With a 1 mm margin, 256 samples over a 4 m (L1) path give a step above the margin.
    r = verify_point(clear_path, 0.001)
    assert float(r.max_step) > 0.001 and not bool(r.ok)


def test_dense_samples_metric_and_endpoints():
    q = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    reach = jnp.array([[1.0, 0.0], [1.0, 2.0]])
    qs, S = verify.dense_samples(q, reach, 31)
    np.testing.assert_allclose(qs[0], q[0])
    np.testing.assert_allclose(qs[-1], q[-1])
    # Pair 1's metric: segment 0 costs 1, segment 1 costs 2 -> total 3; pair 0's total is 1.
    np.testing.assert_allclose(S[-1], [1.0, 3.0], rtol=1e-6)
    assert np.all(np.diff(np.asarray(S), axis=0) >= -1e-7)


@pytest.fixture(scope="module")
def point_optimizer():
    opt = trajopt.make_optimizer(point_distance, LOWER, UPPER, POINT_OPTIONS)
    return jax.jit(opt)


def test_optimizer_repairs_a_colliding_line_and_does_not_recompile(point_optimizer, verify_point):
    start, goal = jnp.array([-1.0, 0.01]), jnp.array([1.0, 0.0])
    q0 = trajopt.straight_line(start, goal, POINT_OPTIONS.n_waypoints)
    assert not bool(verify_point(q0, 0.05).ok)
    q, iters, _ = point_optimizer(start, goal, q0, 0.05)
    r = verify_point(q, 0.05)
    assert bool(r.ok), r
    np.testing.assert_allclose(q[0], start)
    np.testing.assert_allclose(q[-1], goal)
    assert 0 < int(iters) <= POINT_OPTIONS.max_iterations
    size = point_optimizer._cache_size()
    point_optimizer(goal, start, q0[::-1], 0.05)
    assert point_optimizer._cache_size() == size


def test_grouped_lanes_stop_with_the_first_and_run_iterations_caps_the_loop(point_optimizer):
    start, goal = jnp.array([-1.0, 0.01]), jnp.array([1.0, 0.0])
    line = trajopt.straight_line(start, goal, POINT_OPTIONS.n_waypoints)
    # A lane already around the disc (stops at min_iterations) beside the colliding line.
    around = line.at[1:-1, 1].add(jnp.sin(jnp.linspace(0.0, jnp.pi, 24))[1:-1] * 1.2)
    q_one, it_one, ok_one = point_optimizer(start, goal, around, 0.05)
    group = jax.jit(trajopt.make_optimizer(point_distance, LOWER, UPPER, POINT_OPTIONS, group=True))
    q, iters, feasible = group(start, goal, jnp.stack([around, line]), 0.05)
    assert q.shape == (2, *line.shape)
    assert bool(ok_one) and int(it_one) == POINT_OPTIONS.min_iterations
    # The loop ended when the first lane stopped: both lanes ran its iterations, and that lane
    # is the one its own loop gives.
    np.testing.assert_array_equal(np.asarray(iters), [int(it_one)] * 2)
    assert bool(feasible[0]) and not bool(feasible[1])
    np.testing.assert_allclose(q[0], q_one, atol=1e-6)
    for k in range(2):
        np.testing.assert_allclose(q[k, 0], start)
        np.testing.assert_allclose(q[k, -1], goal)
    capped = jax.jit(
        trajopt.make_optimizer(
            point_distance, LOWER, UPPER, POINT_OPTIONS._replace(run_iterations=7, min_iterations=0)
        )
    )
    # The line through the disc cannot stop in 7 updates: the cap ends it.
    assert int(capped(start, goal, line, 0.05)[1]) == 7


_qp = jax.jit(avoid.barrier_qp, static_argnames="sweeps")


def test_barrier_qp_single_constraint_closed_form():
    # min |x - u|^2 s.t. a.x >= b has the closed form x = u + max(0, (b - a.u)/|a|^2) a.
    u = jnp.array([1.0, 0.0, 0.0])
    a = jnp.array([[-1.0, 1.0, 0.0]])
    b = jnp.array([-0.2])
    x, _, scale = _qp(u, a, b, jnp.array([10.0, 10.0, 10.0]), sweeps=3)
    expected = u + max(0.0, (-0.2 - (-1.0)) / 2.0) * np.array([-1.0, 1.0, 0.0])
    np.testing.assert_allclose(x, expected, atol=1e-6)
    assert float(a[0] @ x) == pytest.approx(-0.2, abs=1e-6)
    assert float(scale) == pytest.approx(1.0)


def test_barrier_qp_two_constraints_matches_scipy_and_respects_limits():
    from scipy.optimize import minimize

    rng = np.random.default_rng(1)
    for _ in range(10):
        u = rng.normal(size=4)
        A = rng.normal(size=(2, 4))
        b = -np.abs(rng.normal(size=2)) * 0.3
        x, _, _ = _qp(jnp.asarray(u), jnp.asarray(A), jnp.asarray(b), jnp.full(4, 1e3), sweeps=50)
        ref = minimize(
            lambda z, u=u: np.sum((z - u) ** 2),
            u * 0,
            constraints=[{"type": "ineq", "fun": lambda z, A=A, b=b: A @ z - b}],
            method="SLSQP",
            options={"ftol": 1e-12},
        )
        np.testing.assert_allclose(np.asarray(x), ref.x, atol=2e-4)
        assert np.all(A @ np.asarray(x) >= b - 1e-5)
    # Velocity limits: the scaled result stays feasible for b <= 0 and within the box.
    u = jnp.array([3.0, -4.0])
    A = jnp.array([[0.0, 1.0]])
    x, _, scale = _qp(u, A, jnp.array([-1.0]), jnp.array([1.0, 1.0]), sweeps=5)
    assert np.all(np.abs(np.asarray(x)) <= 1.0 + 1e-6)
    assert float(A[0] @ x) >= -1.0 - 1e-6
    assert float(scale) < 1.0


# ----------------------------------------------------------------------------------------------
# Timing (planners.timing), the global stage's helpers, walls, OMPL


def _finite_difference_limits(q, t):
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    a = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
    return np.abs(v).max(axis=0), np.abs(a).max(axis=0)


def test_bspline_trajectory_is_exact_at_the_ends_and_within_its_limits():
    from planners import timing

    rng = np.random.default_rng(0)
    w = np.cumsum(rng.normal(size=(9, 3)), axis=0)
    v_max, a_max = np.array([1.0, 0.5, 2.0]), np.array([0.3, 1.0, 0.2])
    tr = timing.bspline_trajectory(w, v_max, a_max, rows=2001)
    np.testing.assert_array_equal(tr.q[0], w[0])
    np.testing.assert_array_equal(tr.q[-1], w[-1])
    assert tr.t[0] == 0.0 and np.all(np.diff(tr.t) > 0)
    v, a = _finite_difference_limits(tr.q, tr.t)
    assert np.all(v <= v_max * (1 + 1e-6)) and np.all(a <= a_max * (1 + 1e-3))
    # One of the two limits is reached (the shortest duration under the bounds), up to sampling.
    assert np.max(np.maximum(v / v_max, a / a_max)) > 0.9
    assert tr.max_acceleration <= a_max.max() + 1e-12 and np.isfinite(tr.max_jerk)
    # The samples of costs.bspline_samples lie on the same curve (the optimiser's view of it).
    pts = np.asarray(costs.bspline_samples(jnp.asarray(w), 4))
    dense = timing.bspline_trajectory(w, v_max, a_max, rows=(len(w) + 1) * 4 + 1).q
    np.testing.assert_allclose(pts, dense, atol=1e-5)
    # The chord deviation bound holds between samples (checked at midpoints).
    coarse = timing.bspline_trajectory(w, v_max, a_max, rows=41)
    mid = timing.bspline_trajectory(w, v_max, a_max, rows=81).q[1::2]
    chord = 0.5 * (coarse.q[1:] + coarse.q[:-1])
    assert np.all(np.abs(mid - chord) <= coarse.deviation[None, :] + 1e-9)


def test_stop_and_go_follows_the_polygon_within_its_limits():
    from planners import timing

    V = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [-1.0, 2.5]])
    v_max, a_max = np.array([1.0, 1.0]), np.array([2.0, 0.5])
    tr = timing.stop_and_go(V, v_max, a_max, rows=401)
    assert tr.q.shape[0] == 401
    for vertex in V:  # every vertex is a sample
        assert np.min(np.abs(tr.q - vertex).sum(axis=1)) == 0.0
    v, a = _finite_difference_limits(tr.q, tr.t)
    assert np.all(v <= v_max * (1 + 1e-6)) and np.all(a <= a_max * (1 + 1e-2))
    np.testing.assert_array_equal(tr.deviation, 0.0)


def test_resample_and_walls_between_start_and_goal():
    from planners import connect, walls

    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    r = connect.resample(p, 5, np.array([1.0, 1.0]))
    np.testing.assert_allclose(r, [[0, 0], [0.5, 0], [1, 0], [1, 0.5], [1, 1]])
    w = [walls.Wall(joint=1, value=-0.5, pair=0, bound=-0.1)]
    assert walls.blocking_wall(w, np.array([0.0, 0.0]), np.array([0.0, -1.0])) == w[0]
    assert walls.blocking_wall(w, np.array([0.0, 0.0]), np.array([5.0, -0.4])) is None


def test_ompl_rrt_connect_around_the_disc():
    from planners import rrt

    def valid(q):
        return float(point_distance(jnp.asarray(q))[0]) >= 0.05

    start, goal = np.array([-1.0, 0.01]), np.array([1.0, 0.0])
    rrt.seed(0)
    res = rrt.rrt_connect(
        valid, None, start, goal, np.asarray(LOWER), np.asarray(UPPER), time_limit=5.0
    )
    assert res.solved
    np.testing.assert_allclose(res.q[0], start)
    np.testing.assert_allclose(res.q[-1], goal)
    dense = np.asarray(jax.vmap(point_distance)(costs.upsample(jnp.asarray(res.q), 200)))
    assert dense.min() >= 0.05 - 1e-3  # OMPL's discrete check: clear at 0.5 deg (here 0.0087)


def test_smoothing_on_a_robot_with_boxes_stays_finite_and_pushes_apart():
    """The smoothing stage differentiates ``jaxcollide.bounds.pair_lower_bounds``; on a robot
    with a box (whose enclosing capsule is a zero-length segment) its lanes come out finite and
    clearer than the path they start from, not NaN (which no verification can accept)."""
    from jaxcollide import bounds
    from tests.small_robots import box_hand_arm

    robot = box_hand_arm()
    pl = trajopt.Planner(robot, margin=0.05, n_seeds=2)
    # The hand folded back over the base column, about 0.06 m above it (q1 turns about the
    # column's axis, so the whole line is as close): inside the smoothing's margin + buffer.
    start, goal = np.array([[-1.0, -2.25]]), np.array([[1.0, -2.25]])
    path = np.concatenate([start, goal])
    q, iters, _, _ = pl.smooth(start, goal, [path], np.random.default_rng(0))
    assert q.shape == (1, 2, pl.options.n_waypoints, 2) and np.all(np.isfinite(q))
    assert np.all(iters > 0)
    line = np.linspace(start[0], goal[0], pl.options.n_waypoints)
    lb = lambda x: np.asarray(bounds.pair_lower_bounds(robot, x.astype(np.float32)))  # noqa: E731
    before, after = lb(line)[1:-1].min(), lb(q[0, 0])[1:-1].min()
    assert 0.05 < before < 0.05 + 0.02 and after > before + 0.005, (before, after)
