"""The monitor: eq. 3 thresholds (bound checked against sampled motions), the decision, fail-safe
behaviour, input validation, no recompilation in steady state, and the batched ``run``."""

import math

import coal
import numpy as np
import pytest

from jaxcollide.demo import FIGURES, demo_trajectory
from jaxcollide.geometry import Box, Capsule, Cylinder, Sphere
from jaxcollide.kinematics import Joint, Kinematics, transform
from jaxcollide.monitor import (
    Monitor,
    Trace,
    base_radii,
    count_compilations,
    motion_radii,
    pair_thresholds,
    scalar_threshold,
)
from jaxcollide.robot import Body, Robot

# ----------------------------------------------------------------------------------------------
# Independent float64 NumPy forward kinematics (written from the Joint convention
# T_parent_child = origin @ M(q + offset), not from the library's jax code).


def _rot(axis, theta):
    """(N, 3, 3) rotations about a unit axis by angles theta (N,) — Rodrigues, written out."""
    x, y, z = axis
    c, s = np.cos(theta), np.sin(theta)
    C = 1 - c
    return np.stack(
        [
            np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], -1),
            np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], -1),
            np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1),
        ],
        -2,
    )


def numpy_fk(kin: Kinematics, q: np.ndarray) -> np.ndarray:
    """(N, F, 4, 4) poses of every kinematics frame relative to the base, for q (N, dof)."""
    n = q.shape[0]
    Ts = [np.broadcast_to(np.eye(4), (n, 4, 4))]
    qi = {name: i for i, name in enumerate(kin.joint_names)}
    for k, j in enumerate(kin.joints):
        M = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        if j.movable:
            x = q[:, qi[j.name]] + j.offset
            if j.type == "prismatic":
                M[:, :3, 3] = x[:, None] * j.axis
            else:
                M[:, :3, :3] = _rot(j.axis, x)
        Ts.append(Ts[int(kin.frame_parent[k + 1])] @ j.origin @ M)
    return np.stack(Ts, axis=1)


def surface_samples(shape, n=24) -> np.ndarray:
    """Points on the shape's surface (local coordinates) including its extreme points."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    if shape.kind in ("cylinder", "capsule"):
        p0, p1, r = np.asarray(shape.p0), np.asarray(shape.p1), float(shape.radius)
        e = (p1 - p0) / np.linalg.norm(p1 - p0)
        u = np.cross(e, [1.0, 0, 0] if abs(e[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(e, u)
        ring = r * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        pts = [p0 + ring, p1 + ring]
        if shape.kind == "capsule":
            pts += [p0 - r * e[None], p1 + r * e[None]]
        return np.concatenate(pts)
    if shape.kind == "sphere":
        c, r = np.asarray(shape.center), float(shape.radius)
        g = np.random.default_rng(0).normal(size=(64, 3))
        return c + r * g / np.linalg.norm(g, axis=1, keepdims=True)
    c, R, h = (np.asarray(x) for x in (shape.center, shape.rotation, shape.half_extents))
    s = np.array([[a, b, d] for a in (-1, 1) for b in (-1, 1) for d in (-1, 1)], float)
    return c + (s * h) @ R.T


def _ancestors(robot: Robot, f: int) -> list[int]:
    """Robot frame indices from f up to "world" (index 0); the base (1) hangs below the world."""
    kin = robot.kinematics
    out = [f]
    while f > 0:
        f = 0 if f == 1 else int(kin.frame_parent[f - 1]) + 1
        out.append(f)
    return out


def max_pair_displacement(robot, q0, qdot, T, base_motion=None, n_sub=4) -> np.ndarray:
    """(N, P): the largest displacement of any sampled point of A plus that of B, in the frame of
    their deepest common ancestor, over sub-steps of one period of constant joint velocity.

    base_motion: optional (v_lin (N, 3), omega (N, 3)) base velocity (world bodies only)."""
    kin = robot.kinematics
    n = q0.shape[0]
    samples = [np.concatenate([surface_samples(s) for s in b.shapes]) for b in robot.bodies]
    worst = np.zeros((n, len(robot.pairs)))
    ts = np.linspace(0.0, T, n_sub + 1)
    fks = [numpy_fk(kin, q0 + t * qdot) for t in ts]  # (N, F, 4, 4) relative to the base
    base = []
    for t in ts:
        Tb = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        if base_motion is not None:
            v, w = base_motion
            ang = np.linalg.norm(w, axis=1) * t
            axis = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
            for i in range(n):
                Tb[i, :3, :3] = _rot(axis[i], np.array([ang[i]]))[0]
            Tb[:, :3, 3] = v * t
        base.append(Tb)

    def pose(step, f):  # world pose of robot frame f
        if f == 0:
            return np.broadcast_to(np.eye(4), (n, 4, 4))
        return base[step] @ fks[step][:, f - 1]

    for p, (a, b) in enumerate(robot.pairs):
        fa, fb = int(robot.body_frame[a]), int(robot.body_frame[b])
        anc_b = set(_ancestors(robot, fb))
        c = next(f for f in _ancestors(robot, fa) if f in anc_b)
        for body, f in ((a, fa), (b, fb)):
            pts = samples[body]
            ref = None
            disp = np.zeros(n)
            for step in range(len(ts)):
                T_c_f = np.linalg.inv(pose(step, c)) @ pose(step, f)
                x = np.einsum("nij,kj->nki", T_c_f[:, :3, :3], pts) + T_c_f[:, None, :3, 3]
                if ref is None:
                    ref = x
                disp = np.maximum(disp, np.linalg.norm(x - ref, axis=-1).max(axis=1))
            worst[:, p] += disp
    return worst


def sample_motion(robot, n, rng, corners=0.75):
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    q0 = rng.uniform(lo, hi, size=(n, robot.dof))
    v = robot.velocity_limits
    qdot = rng.uniform(-1, 1, size=(n, robot.dof))
    k = int(corners * n)  # most samples at the corners of the velocity box: the worst case
    qdot[:k] = np.sign(qdot[:k])
    return q0, qdot * v


def synthetic_robot() -> Robot:
    """A branching tree with fixed, prismatic and revolute joints, boxes, spheres and capsules, and
    a world obstacle: every code path of the reach bound."""
    joints = [
        Joint("j1", "revolute", "base", "l1", transform((0, 0, 0.3)), (0, 0, 1), lower=-3, upper=3,
              velocity=0.5),
        Joint("f1", "fixed", "l1", "l1b", transform((0.2, 0.1, 0.4), (0.3, 0.0, 0.2))),
        Joint("p2", "prismatic", "l1b", "l2", transform((0.1, 0, 0)), (1, 0, 0), lower=-0.2,
              upper=0.6, velocity=0.3),
        Joint("j3", "revolute", "l2", "l3", transform((0.5, 0, 0), (0, 0.4, 0)), (0, 1, 0),
              lower=-2, upper=2, velocity=0.8),
        Joint("f3", "fixed", "l3", "l3tip", transform((0.6, 0, 0))),
        Joint("j4", "continuous", "l1", "l4", transform((0, 0.3, 0.2)), (1, 1, 0), velocity=1.2),
        Joint("j5", "revolute", "l4", "l5", transform((0, 0.4, 0)), (0, 0, 1), lower=-1, upper=1,
              velocity=0.6, offset=0.3),
    ]  # fmt: skip
    kin = Kinematics(joints, base="base")
    R = transform(rpy=(0.2, -0.3, 0.5))[:3, :3]
    bodies = [
        Body("base", "base", [Cylinder([0, 0, -0.5], [0, 0, 0], 0.25)]),
        Body("upper", "l1b", [Box([0.1, 0, 0], R, [0.15, 0.1, 0.05])]),
        Body("slider", "l2", [Capsule([0, 0, 0], [0.5, 0, 0], 0.07)]),
        Body("fore", "l3", [Cylinder([0, 0, 0], [0.6, 0, 0], 0.06)]),
        Body("tip", "l3tip", [Sphere([0.05, 0.0, 0.02], 0.09)]),
        Body("side", "l4", [Capsule([0, 0, 0], [0, 0.4, 0], 0.05)]),
        Body("hand", "l5", [Box([0.1, 0.0, 0.0], np.eye(3), [0.1, 0.05, 0.05])]),
        Body("wall", "world", [Sphere([1.5, 0.2, 0.4], 0.3)]),
    ]
    return Robot(kin, bodies, name="synthetic")


# ----------------------------------------------------------------------------------------------
# Thresholds


def _two_link_arm(velocity_j: float) -> Robot:
    """Base sphere, link l (1 m capsule, joint j about z) and link m (0.5 m capsule, joint k 1 m along
    l's x axis, 0.25 rad/s); only b-m is checked."""
    kin = Kinematics(
        [
            Joint(
                "j",
                "revolute",
                "base",
                "l",
                np.eye(4),
                (0, 0, 1),
                lower=-1,
                upper=1,
                velocity=velocity_j,
            ),
            Joint(
                "k",
                "revolute",
                "l",
                "m",
                transform((1, 0, 0)),
                (0, 0, 1),
                lower=-1,
                upper=1,
                velocity=0.25,
            ),
        ]
    )
    return Robot(
        kin,
        [
            Body("b", "base", Sphere([0, 0, -2.0], 0.2)),
            Body("l", "l", Capsule([0, 0, 0], [1, 0, 0], 0.1)),
            Body("m", "m", Capsule([0, 0, 0], [0.5, 0, 0], 0.1)),
        ],
    )


def test_radii_hand_computed():
    """A one-joint arm: a capsule of length 1 and radius 0.1 turning about z through the origin.
    Its farthest point from the axis is the far cap: 1 + 0.1; the base sphere does not move."""
    kin = Kinematics(
        [Joint("j", "revolute", "base", "l", np.eye(4), (0, 0, 1), lower=-1, upper=1, velocity=0.5)]
    )
    robot = Robot(
        kin,
        [
            Body("b", "base", Sphere([0, 0, -2.0], 0.2)),
            Body("l", "l", Capsule([0, 0, 0], [1, 0, 0], 0.1)),
        ],
        exclude=(),
    )
    # base and l are adjacent (one joint apart): nothing to check; add a second link.
    assert robot.pair_names == ()
    robot = _two_link_arm(velocity_j=0.5)
    assert robot.pair_names == (("b", "m"),)
    rho = motion_radii(robot)
    # about j: m's origin is 1 from the axis, then at most 0.5 + 0.1 further; about k: 0.5 + 0.1.
    np.testing.assert_allclose(rho, [[1.6, 0.6]], atol=1e-12)
    np.testing.assert_allclose(pair_thresholds(robot, 0.2), [0.2 * (0.5 * 1.6 + 0.25 * 0.6)])
    # eq. 3 as printed: the largest velocity (0.5) x the largest radius (1.6) x T
    assert scalar_threshold(robot, 0.2) == pytest.approx(0.5 * 1.6 * 0.2)


def test_paper_thresholds_structure(paper):
    rho = motion_radii(paper)
    thr = pair_thresholds(paper, 0.1)
    assert rho.shape == (25, 7) and thr.shape == (25,)
    assert np.all(np.isfinite(thr)) and np.all(thr > 0)
    # The joints used are exactly the ones on the tree path between the two bodies.
    for p, (a, b) in enumerate(paper.pair_names):
        on = {paper.joint_names[i] for i in np.flatnonzero(rho[p] > 0)}
        assert on == set(paper.joints_between(a, b)), (a, b)
    # Linear in T.
    np.testing.assert_allclose(pair_thresholds(paper, 0.3), 3 * thr)
    assert np.all(base_radii(paper) == 0)  # no world bodies


@pytest.mark.parametrize("T", [0.1, 2.0])
def test_pair_threshold_bounds_sampled_motion_paper(paper, T):
    """Sampled configurations and joint velocities within limits: no sampled point of either body
    moves (relative to the pair's common frame) by more than the pair's threshold in one period."""
    rng = np.random.default_rng(1)
    q0, qdot = sample_motion(paper, 300, rng)
    moved = max_pair_displacement(paper, q0, qdot, T)
    thr = pair_thresholds(paper, T)
    assert np.all(moved <= thr * (1 + 1e-9)), np.max(moved / thr)
    # Not vacuous: the worst sampled motion of some pair uses most of its bound.
    assert np.max(moved / thr) > 0.6


def test_pair_threshold_bounds_sampled_motion_synthetic():
    robot = synthetic_robot()
    rng = np.random.default_rng(2)
    T, vmax, wmax = 0.5, 0.2, 0.3
    thr = pair_thresholds(robot, T, base_speed=vmax, base_rate=wmax)
    n = 300
    q0, qdot = sample_motion(robot, n, rng)
    v = rng.normal(size=(n, 3))
    v *= vmax / np.linalg.norm(v, axis=1, keepdims=True)
    w = rng.normal(size=(n, 3))
    w *= wmax / np.linalg.norm(w, axis=1, keepdims=True)
    moved = max_pair_displacement(robot, q0, qdot, T, base_motion=(v, w))
    assert np.all(moved <= thr * (1 + 1e-9)), np.max(moved / thr, axis=0)
    assert np.max(moved / thr) > 0.5
    # The prismatic joint contributes exactly v T per pair it separates.
    rho = motion_radii(robot)
    ip = robot.joint_names.index("p2")
    assert set(np.unique(rho[:, ip])) <= {0.0, 1.0}
    world = [p for p, (a, b) in enumerate(robot.pair_names) if "wall" in (a, b)]
    assert world and np.all(base_radii(robot)[world] > 0)


def test_threshold_errors(paper):
    with pytest.raises(ValueError, match="control_period"):
        pair_thresholds(paper, 0.0)
    with pytest.raises(ValueError, match="control_period"):
        scalar_threshold(paper, float("nan"))
    with pytest.raises(ValueError, match="base_speed"):
        pair_thresholds(paper, 0.1, base_speed=-1.0)
    robot = _two_link_arm(velocity_j=math.inf)  # j has no velocity limit
    with pytest.raises(ValueError, match=r"'j'.*velocity"):
        pair_thresholds(robot, 0.1)
    assert math.isfinite(scalar_threshold(robot, 0.1))


# ----------------------------------------------------------------------------------------------
# The monitor. One Monitor (one compiled step, one batch bucket of 64) shared by the tests below.


def coal_pair_distances(robot, q) -> np.ndarray:
    """(P,) distances of the checked pairs by coal (GJK on its own Cylinder), placed with the
    independent NumPy FK above. Only used at configurations without penetration."""
    Ts = numpy_fk(robot.kinematics, np.asarray(q, np.float64)[None])[0]
    geoms = []
    for b, body in enumerate(robot.bodies):
        T = Ts[int(robot.body_frame[b]) - 1]
        items = []
        for s in body.shapes:
            assert s.kind == "cylinder"
            p0 = T[:3, :3] @ np.asarray(s.p0) + T[:3, 3]
            p1 = T[:3, :3] @ np.asarray(s.p1) + T[:3, 3]
            e = (p1 - p0) / np.linalg.norm(p1 - p0)
            u = np.cross(e, [1.0, 0, 0] if abs(e[0]) < 0.9 else [0, 1.0, 0])
            u /= np.linalg.norm(u)
            R = np.column_stack([u, np.cross(e, u), e])
            geom = coal.Cylinder(float(s.radius), float(np.linalg.norm(p1 - p0)))
            items.append((geom, coal.Transform3s(R, 0.5 * (p0 + p1))))
        geoms.append(items)
    out = []
    for a, b in robot.pairs:
        best = math.inf
        for ga, Ma in geoms[a]:
            for gb, Mb in geoms[b]:
                res = coal.DistanceResult()
                best = min(best, coal.distance(ga, Ma, gb, Mb, coal.DistanceRequest(), res))
        out.append(best)
    return np.array(out)


@pytest.fixture(scope="module")
def monitor(paper):
    return Monitor(paper, control_period=0.1)


@pytest.fixture(scope="module")
def fig_q():
    return np.radians([f[1] for f in FIGURES])


@pytest.fixture(scope="module")
def batch_configs(paper, fig_q):
    """64 rows: the four figures, configurations near them, and uniform random ones."""
    rng = np.random.default_rng(5)
    near = np.repeat(fig_q, 6, axis=0) + rng.normal(scale=np.radians(3.0), size=(24, 7))
    rand = rng.uniform(paper.q_lower, paper.q_upper, size=(36, 7))
    return np.concatenate([fig_q, near, rand])


@pytest.fixture(scope="module")
def batch_trace(monitor, batch_configs):
    return monitor.evaluate(batch_configs)


def test_step_figures_against_coal(paper, monitor, fig_q):
    for k, q in enumerate(fig_q):
        ref = coal_pair_distances(paper, q)
        d = monitor.step(q)
        # the deciding pair's certified bounds hold; the distances on request are exact
        i = monitor.pair_names.index(d.pair)
        assert d.lower <= ref[i] + 1e-4 and ref[i] <= d.upper + 1e-4
        assert d.min_distance == pytest.approx(ref.min(), abs=1e-4)
        assert d.distance == pytest.approx(ref[i], abs=1e-4)
        margin = ref - monitor.thresholds
        if abs(margin).min() > 1e-3:  # the decision is unambiguous
            assert d.abort == bool(np.any(margin < 0)), k
        if d.exact:
            assert d.min_distance == pytest.approx(ref.min(), abs=1e-4)
            assert d.closest_pair == paper.pair_names[int(np.argmin(ref))]
    # Fig 10 is safe (L6-L8 at ~0.159 m > its 0.011 m threshold); Fig 13 aborts: L0-L4 at ~0.042 m
    # is inside its threshold (the boom swings the whole arm about joints 1-3).
    assert not monitor.step(fig_q[0]).abort
    d13 = monitor.step(fig_q[3])
    assert d13.abort and d13.pair == ("L0", "L4") and d13.by == "bound"
    assert d13.upper < d13.threshold  # certainly inside: no exact kernel was needed


def test_step_agrees_with_batched_evaluate(monitor, batch_configs, batch_trace):
    tr = batch_trace
    thr = monitor.thresholds
    # The batched decision is the rule itself: some pair's distance below its threshold, or NaN.
    np.testing.assert_array_equal(tr.abort, np.any(tr.distances < thr, axis=1))
    np.testing.assert_allclose(tr.min_distance, tr.distances.min(axis=1), rtol=0, atol=0)
    by = []
    for k, q in enumerate(batch_configs):
        d = monitor.step(q)
        assert d.abort == bool(tr.abort[k]), k
        exact = tr.distances[k, d.pair_index]
        assert d.lower <= exact + 2e-5 and exact <= d.upper + 2e-5, k
        if d.abort:  # the deciding pair is one that is below its threshold
            assert exact < thr[d.pair_index] + 2e-5, k
        else:  # ... and safe: the pair of least lower margin, every pair clear
            assert np.all(tr.distances[k] >= thr - 2e-5), k
        by.append(d.by)
    assert d.min_distance == pytest.approx(float(tr.min_distance[k]), abs=2e-5)
    assert d.closest_pair == monitor.pair_names[int(np.argmin(tr.distances[k]))]
    assert "bound" in by


def test_scalar_threshold_mode(paper, monitor, fig_q):
    # ``monitor`` first, in this process: under pytest-xdist this test may run in a worker where no
    # other test has built (and compiled) a Monitor of the same robot yet.
    with count_compilations() as c:
        mon = Monitor(paper, control_period=0.1, threshold="scalar", margin=0.01)
        d = mon.step(fig_q[0])
    assert c.compiles == 0  # same robot, shapes and dtype: the compiled step is shared
    np.testing.assert_allclose(mon.thresholds, mon.scalar_threshold + 0.01)
    assert d.pair == d.closest_pair
    assert d.threshold == pytest.approx(mon.scalar_threshold + 0.01)


def test_no_recompilation_in_steady_state(monitor, fig_q):
    monitor.step(fig_q[1])  # warm
    rng = np.random.default_rng(0)
    with count_compilations() as c:
        for k in range(30):
            q = fig_q[k % 4] + rng.normal(scale=0.01, size=7)
            q = q.tolist() if k % 3 == 0 else (q.astype(np.float32) if k % 3 == 1 else q)
            monitor.step(q)
    assert c.compiles == 0 and c.traces == 0


def test_steps_from_two_threads(monitor, batch_configs, batch_trace):
    # q goes in through one host buffer that the device aliases: steps from two threads at once
    # each decide their own configuration, and the caller's array is free again once step
    # returns.
    import threading

    got: dict[int, tuple[bool, str]] = {}

    def run(rows):
        for k in rows:
            q = batch_configs[k].copy()
            d = monitor.step(q)
            q[:] = np.nan  # the caller reuses its array
            got[k] = (bool(d.abort), d.by)

    n = len(batch_configs)
    threads = [threading.Thread(target=run, args=(range(i, n, 2),)) for i in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [got[k][0] for k in range(n)] == batch_trace.abort.tolist()
    assert all(by != "non-finite" for _, by in got.values())


def test_fail_safe_non_finite(monitor, fig_q):
    for bad in (np.nan, np.inf, -np.inf):
        q = fig_q[0].copy()
        q[3] = bad
        d = monitor.step(q)
        assert d.abort and d.by == "non-finite"
    q = fig_q[0]
    assert not monitor.step(q, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]).abort
    assert monitor.step(q, [np.nan, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]).by == "non-finite"
    assert monitor.step(q, [0.0, 0.0, np.inf, 1.0, 0.0, 0.0, 0.0]).abort
    traj = np.repeat(fig_q[:1], 10, axis=0)
    traj[6, 2] = np.nan
    assert monitor.run(traj) == 6


def test_base_pose_does_not_change_self_collision(monitor, fig_q):
    c, s = math.cos(0.4), math.sin(0.4)
    pose = [1.0, -2.0, 3.0, c, s * 0.6, 0.0, s * 0.8]
    for q in fig_q:
        a, b = monitor.step(q), monitor.step(q, pose)
        assert a.abort == b.abort and a.pair == b.pair
        assert b.min_distance == pytest.approx(a.min_distance, abs=1e-4)


def test_run_first_abort(paper, monitor):
    traj = demo_trajectory(paper, monitor.control_period)
    tr = monitor.evaluate(traj)
    hits = np.flatnonzero(np.any(tr.distances < monitor.thresholds, axis=1))
    first = monitor.run(traj)
    assert first == int(hits[0])
    streamed = next(k for k, q in enumerate(traj) if monitor.step(q).abort)
    assert streamed == first
    # The trajectory does go on into contact, and the abort comes before it.
    contact = np.flatnonzero(tr.min_distance < 0)
    assert contact.size and contact[0] > first
    assert monitor.run(traj[:first]) is None
    # one base pose for all steps, or one per step
    pose = np.array([0.5, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0])
    assert monitor.run(traj, pose) == first
    assert monitor.run(traj, np.repeat(pose[None], len(traj), axis=0)) == first


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda m: m.step(np.zeros(6)), r"q: expected shape \(7,\)"),
        (lambda m: m.step(np.zeros((1, 7))), "q: expected shape"),
        (lambda m: m.step(np.zeros(7), np.zeros(3)), "base_pose: expected shape"),
        (lambda m: m.step(np.zeros(7), [0, 0, 0, 2.0, 0, 0, 0]), "unit norm"),
        (lambda m: m.step(np.zeros(7), np.tile([0.0, 0, 0, 1, 0, 0, 0], (2, 1))), "one pose"),
        (lambda m: m.step(np.zeros(7), 2 * np.eye(4)), "not a rigid transform"),
        (lambda m: m.run(np.zeros((5, 6))), "trajectory: expected shape"),
        (lambda m: m.run(np.zeros(7)), "trajectory: expected shape"),
        (lambda m: m.run(np.zeros((0, 7))), "trajectory: expected shape"),
        (
            lambda m: m.run(np.zeros((5, 7)), np.tile([0.0, 0, 0, 1, 0, 0, 0], (4, 1))),
            "one per step",
        ),
    ],
)
def test_monitor_input_errors(monitor, call, match):
    with pytest.raises(ValueError, match=match):
        call(monitor)


def test_monitor_constructor_errors(paper):
    with pytest.raises(ValueError, match="control_period"):
        Monitor(paper, control_period=-1.0, precompile=False)
    with pytest.raises(ValueError, match="margin"):
        Monitor(paper, control_period=0.1, margin=-0.1, precompile=False)
    with pytest.raises(ValueError, match="threshold"):
        Monitor(paper, control_period=0.1, threshold="huge", precompile=False)
    with pytest.raises(ValueError, match="one per checked pair"):
        Monitor(paper, control_period=0.1, threshold=np.ones(3), precompile=False)
    with pytest.raises(ValueError, match="threshold"):
        Monitor(paper, control_period=0.1, threshold=-1.0, precompile=False)


# ----------------------------------------------------------------------------------------------
# The real-time path over a long mixed run: every decision against the exact distances


def _mixed_run(robot, monitor, n, seed):
    """Far from every threshold, uniform random, within 2 cm of a threshold (either side), and a
    motion into contact (the paper arm: Fig. 13's; others: a joint-space line into collision)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    pool = rng.uniform(lo, hi, size=(4096, robot.dof)).astype(np.float32)
    tr = monitor.evaluate(pool)
    margin = np.min(tr.distances - monitor.thresholds, axis=1)
    near = pool[np.abs(margin) < 0.02][:n]
    assert len(near) >= n // 4
    if robot.name == "paper":
        motion = demo_trajectory(robot, 0.1).astype(np.float32)  # on into contact
    else:
        end = pool[np.argmin(np.min(tr.distances, axis=1))]
        s = np.linspace(0.0, 1.0, n, dtype=np.float32)[:, None]
        motion = (1 - s) * pool[np.argmax(margin)] + s * end
    return {"far": pool[margin > 0.05][:n], "random": pool[:n], "near": near, "motion": motion}


def _check_run(monitor, cases, tol=5e-5):
    """Every step's decision equals the exact one; the deciding pair's bounds hold and, for an
    abort, that pair is below its threshold. Returns how often each way of deciding was used."""
    thr = monitor.thresholds
    by: dict[str, int] = {}
    # One batched reference for every case, padded to the pool's 4096 rows (its compiled size).
    allq = np.concatenate(list(cases.values()))
    assert len(allq) <= 4096
    ref = monitor.evaluate(np.concatenate([allq, np.repeat(allq[:1], 4096 - len(allq), 0)]))
    start = 0
    with count_compilations() as c:
        for name, qs in cases.items():
            tr = Trace(*(x[start : start + len(qs)] for x in ref))
            start += len(qs)
            for k, q in enumerate(qs):
                d = monitor.step(q)
                assert d.abort == bool(tr.abort[k]), (name, k, d)
                e = tr.distances[k, d.pair_index]
                assert d.lower <= e + tol and e <= d.upper + tol, (name, k, d, e)
                if d.abort:
                    assert e < thr[d.pair_index] + tol, (name, k, d, e)
                by[d.by] = by.get(d.by, 0) + 1
    assert c.compiles == 0 and c.traces == 0  # steady state: nothing traced or compiled
    return by


@pytest.fixture(scope="module")
def paper_run(paper):
    mon = Monitor(paper, control_period=0.05)
    return mon, _mixed_run(paper, mon, 400, seed=11)


def test_mixed_run_decisions_paper(paper_run):
    mon, cases = paper_run
    assert np.any(mon.evaluate(cases["motion"]).min_distance < 0)  # it does reach contact
    by = _check_run(mon, cases)
    assert by["bound"] > 0.9 * sum(by.values()), by


def test_open_steps_run_the_exact_kernels(paper, paper_run, monkeypatch):
    # Without projection rounds the cheap bounds leave steps open: the exact kernels decide those.
    from jaxcollide import realtime_host

    monkeypatch.setattr(realtime_host, "MAX_ROUNDS", 0)
    mon = Monitor(paper, control_period=0.05)
    by = _check_run(mon, {"near": paper_run[1]["near"]})
    assert by.get("exact", 0) > 0 and by.get("bound", 0) > 0, by


def test_mixed_run_decisions_panda(panda):
    mon = Monitor(panda, control_period=0.01)
    cases = _mixed_run(panda, mon, 400, seed=12)
    assert np.any(mon.evaluate(cases["motion"]).min_distance < 0)
    by = _check_run(mon, cases)
    assert by["bound"] > 0.9 * sum(by.values()), by
    q = cases["far"][0].copy()
    q[-1] = np.nan
    assert mon.step(q).abort and mon.step(q).by == "non-finite"


def test_over_budget_falls_back_to_every_pair(paper, paper_run, monkeypatch):
    # With no projection rounds and no exact evaluations allowed, the steps that the jitted
    # step's bounds leave open compute every pair's distance.
    from jaxcollide import realtime, realtime_host

    monkeypatch.setattr(realtime, "BUDGET", 0)
    monkeypatch.setattr(realtime_host, "MAX_ROUNDS", 0)
    mon = Monitor(paper, control_period=0.05)
    by = _check_run(mon, {"near": paper_run[1]["near"]})
    assert by.get("every pair", 0) > 0, by
