"""Planning on the paper arm: the pipeline (global stage, smoothing, timing, verification), its
honest failures, batching, the global stage alone, the CLI.

Every claimed success is re-checked here independently of the planner's certificate: the exact
distances (``min_distance_chunked``) on a 16x denser sampling of the returned trajectory, the joint
limits, and the joint velocities and accelerations implied by the returned samples and time stamps.
One Planner (the CLI's: same robot object, same options) is compiled once for the whole module.
"""

import numpy as np
import pytest

import jaxcollide as jc
from jaxcollide import cli
from jaxcollide.check import min_distance_chunked
from planners import costs, rrt_plan
from planners.trajopt import get_planner

MARGIN = 0.05
LIMIT = 60.0  # seconds of search: generous, so that a loaded machine does not fail a test
# A start-goal pair of the paper arm whose straight joint-space line self-collides (exact distance
# about -0.12 m in the middle) while both ends are more than 0.15 m clear. Found by a seeded search
# (random starts in +-150 deg, goals within +-60 deg, q4 on one side of the folded-elbow wall).
START_DEG = [-6.0, -44.0, 18.0, 7.0, -30.0, -55.0, 12.0]
GOAL_DEG = [-17.0, -101.0, -26.0, -27.0, -58.0, -37.0, -37.0]
START, GOAL = np.radians(START_DEG), np.radians(GOAL_DEG)
# Drawn as a user would (uniform within +-170 deg, both ends > 0.1 m clear, the line colliding, q4
# on one side of the fold): far apart in every joint, where optimisation from the line gets stuck.
FAR_START = np.radians([146.2, -115.0, -60.6, -41.2, -31.8, 8.7, 109.0])
FAR_GOAL = np.radians([73.7, 154.2, -138.8, 7.5, 108.5, 125.5, 65.7])


@pytest.fixture(scope="module")
def robot(paper):
    return paper  # the preset object: shares compiled functions with the CLI and the other tests


@pytest.fixture(scope="module")
def planner(robot):
    return get_planner(robot, margin=MARGIN, n_seeds=1)  # the CLI's defaults


@pytest.fixture(scope="module")
def planned(planner):
    return planner.plan(START, GOAL, time_limit=LIMIT)


# Exact distances in compiled chunks of 256 configurations (37 cylinder pairs each): the batch
# size of the other paper-arm tests, so the programs are theirs.
CHUNK = 256


def exact_distances(robot, qs):
    """``(N, P)`` exact per-pair distances (``self_collision``), in chunks of :data:`CHUNK` rows
    (the last one padded with copies of its first row)."""
    qs = np.asarray(qs)
    out = []
    for k in range(0, len(qs), CHUNK):
        part = qs[k : k + CHUNK]
        pad = np.repeat(part[:1], CHUNK - len(part), axis=0)
        d = jc.self_collision(robot, np.concatenate([part, pad])).distances
        out.append(np.asarray(d)[: len(part)])
    return np.concatenate(out)


def dense_exact_min(robot, q, factor=16):
    """Exact min distance on ``factor`` points per segment (independent of the certificate)."""
    qs = np.asarray(costs.upsample(np.asarray(q, np.float32), factor))
    return float(np.min(np.asarray(min_distance_chunked(robot, qs, chunk=CHUNK))))


def independently_verified(robot, res, start, goal):
    """The checks every success must pass, independent of the planner's certificate."""
    assert res.success, res.message
    assert res.clearance >= MARGIN
    np.testing.assert_allclose(res.q[0], start, atol=1e-6)
    np.testing.assert_allclose(res.q[-1], goal, atol=1e-6)
    dense = dense_exact_min(robot, res.q)
    assert dense >= res.clearance - 1e-4  # the certificate is a lower bound
    assert dense >= MARGIN
    assert np.all(res.q >= robot.q_lower - 1e-6) and np.all(res.q <= robot.q_upper + 1e-6)
    # Velocity and acceleration limits from the samples and their time stamps.
    dt = np.diff(res.t)
    assert np.all(dt > 0)
    v = np.diff(res.q, axis=0) / dt[:, None]
    assert np.all(np.abs(v) <= robot.velocity_limits[None, :] * (1 + 1e-5))
    a_lim = 2.0 * robot.velocity_limits  # the planner's default acceleration limits
    a = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
    assert np.all(np.abs(a) <= a_lim[None, :] * (1 + 1e-3))
    assert np.isfinite(res.max_acceleration) and res.max_acceleration <= a_lim.max() * (1 + 1e-9)
    assert np.isfinite(res.max_jerk)


def test_the_straight_line_collides_and_the_certificate_says_so(robot, planner):
    line = np.linspace(START, GOAL, 16)
    ends = exact_distances(robot, np.stack([START, GOAL]).astype(np.float32))
    assert ends.min() > 0.15  # both ends clear
    assert dense_exact_min(robot, line) < 0.0  # the line passes through a body
    v = planner.verify(line)
    assert not bool(v.ok)
    assert float(v.clearance) < 0.0


def test_verification_catches_tunnelling_between_two_clear_samples(robot, planner):
    # Two waypoints only: a check of the samples alone sees two clear configurations.
    two = np.stack([START, GOAL])
    assert exact_distances(robot, np.asarray(two, np.float32)).min() > 0.15
    v = planner.verify(two)
    assert not bool(v.ok)
    assert float(v.clearance) < 0.0
    assert float(v.max_step) <= MARGIN


def test_colliding_line_is_repaired_and_independently_clear(robot, planned):
    independently_verified(robot, planned, START, GOAL)


def test_far_problem_is_solved_by_the_global_stage_and_smoothed(robot, planner):
    line = planner.verify(np.stack([FAR_START, FAR_GOAL]))
    assert not bool(line.ok) and float(line.clearance) < 0
    res = planner.plan(FAR_START, FAR_GOAL, key=1, time_limit=LIMIT)
    independently_verified(robot, res, FAR_START, FAR_GOAL)


def test_certificate_is_below_the_dense_truth_on_the_arm(robot, planner, planned):
    v = planner.verify(planned.q)
    assert float(v.clearance) <= dense_exact_min(robot, planned.q, 64) + 1e-4
    assert float(v.min_sample_distance) >= float(v.clearance)


def test_second_plan_does_not_recompile(planner, planned):
    fns = (planner._smooth, planner._dense, planner._lower, planner.walker._walk)
    sizes = [f._cache_size() for f in fns]
    res = planner.plan(GOAL, START, key=3, time_limit=LIMIT)
    assert [f._cache_size() for f in fns] == sizes
    assert res.success, res.message


def test_plan_many_matches_single_problems(robot, planner):
    res = planner.plan_many(
        np.stack([START, GOAL]), np.stack([GOAL, START]), key=1, time_limit=LIMIT
    )
    assert len(res) == 2
    for r, (s, g) in zip(res, [(START, GOAL), (GOAL, START)], strict=True):
        independently_verified(robot, r, s, g)


def test_bad_inputs_raise_value_errors(planner):
    with pytest.raises(ValueError, match="outside its limits"):
        planner.plan(START + np.array([0, 0, 0, 0, 0, 0, 10.0]), GOAL)
    with pytest.raises(ValueError, match="finite"):
        planner.plan(START * np.nan, GOAL)
    with pytest.raises(ValueError, match="7 joint values"):
        planner.plan(START[:6], GOAL)
    with pytest.raises(ValueError, match="margin"):
        type(planner)(planner.robot, margin=-1.0)
    with pytest.raises(ValueError, match="time_limit"):
        planner.plan(START, GOAL, time_limit=float("nan"))


def test_across_the_fold_fails_fast_with_the_wall_named(planner):
    import time

    # q4 = -90 deg folds the lower boom back onto the upper one whatever q3 is: a proven wall.
    start = np.radians([0.0, 30.0, 60.0, -60.0, 0.0, 0.0, 0.0])
    goal = np.radians([0.0, 30.0, 60.0, -120.0, 0.0, 0.0, 0.0])
    planner.walls()  # found once per planner
    t0 = time.perf_counter()
    res = planner.plan(start, goal)
    assert time.perf_counter() - t0 < 2.0
    assert not res.success and "wall" in res.message and "q4" in res.message, res.message
    wall = planner.blocking_wall(start, goal)
    assert wall is not None and wall.joint == 3 and abs(np.degrees(wall.value) + 90) <= 1.0


def test_ends_closer_than_the_margin_and_the_time_limit_are_reported(robot, planner):
    close = np.radians([-97.0, -11, -137, 91, 9, 6, 20])  # 0.042 m from L0-L4 (jc's docstring)
    res = planner.plan(close, GOAL)
    assert not res.success and "start is closer than the margin" in res.message
    res = planner.plan(START, close)
    assert not res.success and "goal is closer than the margin" in res.message
    res = planner.plan(START, GOAL, time_limit=0.0)  # the straight line collides: no search
    assert not res.success and "within the time limit" in res.message


def test_global_stage_alone_is_verified_and_timed(robot, planner):
    res = rrt_plan(robot, START, GOAL, margin=MARGIN, planner=planner, time_limit=LIMIT)
    assert res.iterations == 0
    independently_verified(robot, res, START, GOAL)


def _deg(v):
    return ",".join(f"{x:g}" for x in v)


def test_cli_plan_writes_a_verified_npz_and_plot(tmp_path, robot, planned, capsys):
    out, png = tmp_path / "traj.npz", tmp_path / "traj.png"
    argv = ["plan", "--robot", "paper", "--start-deg", _deg(START_DEG)]
    argv += ["--goal-deg", _deg(GOAL_DEG), "--out", str(out), "--plot", str(png)]
    argv += ["--time-limit", str(LIMIT)]
    assert cli.main(argv) == 0
    data = np.load(out)
    assert data["q"].shape[1] == 7 and data["t"].shape == (data["q"].shape[0],)
    np.testing.assert_allclose(data["q"][0], START, atol=1e-6)
    np.testing.assert_allclose(data["q"][-1], GOAL, atol=1e-6)
    assert bool(data["success"]) and float(data["clearance"]) >= MARGIN
    assert np.isfinite(float(data["max_jerk"]))
    assert dense_exact_min(robot, data["q"]) >= MARGIN
    assert png.stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "plan verified" in printed and "jerk" in printed


def test_cli_exit_1_when_no_verified_plan(tmp_path, capsys):
    # q4 = -90 deg folds the lower boom back onto the upper boom: every configuration there
    # self-collides, so no path can cross it (the planner must say so, not report a success).
    start = [0.0, 30.0, 60.0, -60.0, 0.0, 0.0, 0.0]
    goal = [0.0, 30.0, 60.0, -120.0, 0.0, 0.0, 0.0]
    out = tmp_path / "none.npz"
    argv = ["plan", "--start-deg", _deg(start), "--goal-deg", _deg(goal), "--out", str(out)]
    assert cli.main([*argv, "--rrt"]) == 1
    assert cli.main(argv) == 1
    assert not bool(np.load(out)["success"])
    printed = capsys.readouterr().out
    assert "NOT verified" in printed and "wall" in printed


@pytest.mark.parametrize(
    "start, message",
    [
        ("0,0,0,0,0,0,400", "outside its limits"),
        ("0,0,0,0,0,0", "7 joints, got 6"),
        ("0,0,nan,0,0,0,0", "not a finite number"),
        ("0,0,x,0,0,0,0", "cannot parse"),
    ],
)
def test_cli_bad_input_exit_2(tmp_path, capsys, start, message):
    argv = ["plan", "--start-deg", start, "--goal-deg", _deg(GOAL_DEG)]
    argv += ["--out", str(tmp_path / "x.npz")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_avoidance_filter_completes_a_motion_the_monitor_aborts(robot):
    import jax
    import jax.numpy as jnp

    from jaxcollide.monitor import Monitor, pair_thresholds
    from planners import avoid
    from planners.costs import capsule_pair_lower_bound

    T = 0.1
    mon = Monitor(robot, control_period=T)
    thr = pair_thresholds(robot, T)
    d_safe = thr + 0.02
    lower = capsule_pair_lower_bound(robot)  # <= exact: keeping it above d_safe keeps the exact too
    v = jnp.asarray(robot.velocity_limits, jnp.float32)
    step = avoid.make_filter(lower, jnp.asarray(d_safe, jnp.float32), v, T)
    s, g = jnp.asarray(START, jnp.float32), jnp.asarray(GOAL, jnp.float32)
    run = jax.jit(lambda f: avoid.simulate(f, lower, s, g, v, T, 600, gain=0.5), static_argnums=0)
    qs0, _, _ = run(None)
    qs, ds, _ = run(step)
    qs0, qs, ds = np.asarray(qs0), np.asarray(qs), np.asarray(ds)
    # Without the filter the monitor (exact distances, eq. 3 thresholds) aborts on the way.
    aborts = [k for k in range(len(qs0)) if mon.step(qs0[k]).abort]
    assert aborts, "the unfiltered motion should be aborted by the monitor"
    # With it: the goal is reached, no step aborts, every pair stays above d_safe (exact check).
    assert np.degrees(np.abs(qs[-1] - GOAL)).max() < 0.1
    assert not any(mon.step(q).abort for q in qs)
    exact = exact_distances(robot, qs)
    # 1e-4 m: float32 round-off and the O(T^2) term of the discrete step (module docstring).
    assert np.all(ds >= d_safe[None, :] - 1e-4)
    assert np.all(exact >= d_safe[None, :] - 1e-4)


def test_capsule_bound_is_below_the_exact_distance(robot):
    import jax

    from planners.costs import capsule_pair_lower_bound

    rng = np.random.default_rng(3)
    q = rng.uniform(robot.q_lower, robot.q_upper, size=(CHUNK, robot.dof)).astype(np.float32)
    bound = np.asarray(jax.vmap(capsule_pair_lower_bound(robot))(q))  # float32, as the planner
    # Against the float64 exact distances: the float32 kernel may sit up to its 1e-4 m tolerance
    # below the truth (seen: 1.1e-5 m at 4 m), which says nothing about the bound.
    with jax.enable_x64(True):
        exact = exact_distances(robot, q.astype(np.float64))
    assert bound.dtype == np.float32 and exact.dtype == np.float64
    assert bound.shape == exact.shape
    assert np.all(bound <= exact + 1e-5)
    assert np.mean(exact - bound) < 0.3  # a useful bound, not just -inf
