"""Batched checking: the paper's figures against the independent oracle, the fast exact minimum against
the full report, NaN fail-safe, base pose, gradients, chunking and recompilation.

Run as a script to print the per-figure table of docs/paper_arm.md:
``.venv/bin/python tests/test_check.py``.
"""

import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from jaxpr_walk import equations
from reference.support import RefShape, reference_signed_distance

import jaxcollide as jc
from jaxcollide import bounds, check
from jaxcollide.kinematics import from_dh
from jaxcollide.robot import WORLD, Body, Robot
from tests import small_robots

# The paper's figure configurations (degrees) and the pair each figure says is closest.
FIGURES = {
    10: ([89, -74, 180, 180, 34, -73, 153], ("L6", "L8")),
    11: ([-49, -13, 69, 180, -15, -174, -180], ("L5", "L8")),
    12: ([-17, 51, -29, 169, 9, 6, 0], ("L0", "L8")),
    13: ([-97, -11, -137, 91, 9, 6, 20], ("L0", "L4")),
}
REPRODUCED = (10, 13)

# --- an independent model of the paper arm: textbook DH products and hand-placed cylinders ----
D = [0.6, 0.5, 0.5, 0.1, 0.5, 0.5, 0.6]
A = [0.0, 0.0, 5.0, 5.0, 0.0, 0.0, 0.0]
ALPHA = np.radians([90, 90, 0, 0, -90, 90, 0])
OFFSET = np.radians([-90, 0, 0, -90, -90, -90, 0])


def _dh(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0, sa, ca, d],
            [0, 0, 0, 1],
        ]
    )


def independent_cylinders(q):
    """Body name -> world cylinders of the reconstruction (docs/paper_arm.md), from O_i and z_i."""
    T = [np.eye(4)]
    for i in range(7):
        T.append(T[-1] @ _dh(q[i] + OFFSET[i], D[i], A[i], ALPHA[i]))
    O = [t[:3, 3] for t in T]
    z = [t[:3, 2] for t in T]

    def cyl(p0, p1, r):
        return RefShape("cylinder", p0=p0, p1=p1, radius=r)

    J = [None] + [cyl(O[i - 1], O[i - 1] + D[i - 1] * z[i - 1], 0.2) for i in range(1, 8)]
    return {
        "L0": [cyl(O[0] - 1.0 * z[0], O[0], 0.3)],
        "L1": [J[1]],
        "L2": [J[2]],
        "L3": [J[3]],
        "L4": [cyl(O[2] + D[2] * z[2], O[3], 0.15), J[4]],
        "L5": [cyl(O[3] + D[3] * z[3], O[4], 0.15)],
        "L6": [J[5], J[6]],
        "L7": [J[7]],
        "L8": [cyl(O[7], O[7] + 0.6 * z[7], 0.2)],
    }


def oracle_pair(q, a, b):
    bodies = independent_cylinders(q)
    return min(reference_signed_distance(x, y) for x in bodies[a] for y in bodies[b])


# One batch of the paper arm for every test below that needs one, so that each compiled program
# serves them all: the paper's four figures first, then random configurations (uniform in the
# limits' central turn; some in collision).
N_PAPER = 256
N_FIG = len(FIGURES)


@pytest.fixture(scope="module")
def paper_q():
    figs = np.radians(np.array([v[0] for v in FIGURES.values()], np.float64))
    rand = np.random.default_rng(3).uniform(-math.pi, math.pi, (N_PAPER - N_FIG, 7))
    return np.concatenate([figs, rand]).astype(np.float32)


@pytest.fixture(scope="module")
def paper_report(paper, paper_q):
    return jc.self_collision(paper, paper_q)


def test_paper_figures_against_oracle(paper, paper_q, paper_report):
    qs, rep = paper_q, paper_report
    assert rep.distances.shape == (N_PAPER, 25) and rep.distances.dtype == jnp.float32
    names = rep.closest_names()
    for k, (fig, (_, paper_pair)) in enumerate(FIGURES.items()):
        q64 = qs[k].astype(np.float64)
        closest = tuple(names[k])
        d_ours = float(rep.min_distance[k])
        d_ref = oracle_pair(q64, *closest)
        # float32 floor 1e-4 m, and never a clearance above the truth by more than that
        assert abs(d_ours - d_ref) <= 1e-4, (fig, closest, d_ours, d_ref)
        # the paper's pair: its distance from the report against the oracle too
        d_pp = float(rep.distances[k, paper.pair_index(*paper_pair)])
        assert abs(d_pp - oracle_pair(q64, *paper_pair)) <= 1e-4
        if fig in REPRODUCED:
            assert closest == paper_pair, fig
        else:
            assert closest != paper_pair, f"Fig {fig} now reproduces: update docs/paper_arm.md"
    # the values the docs quote (Fig 10 ≈ 0.159 m, Fig 13 ≈ 0.042 m), checked by the oracle above
    assert abs(float(rep.min_distance[0]) - 0.1585) < 5e-4
    assert abs(float(rep.min_distance[3]) - 0.0423) < 5e-4
    assert not np.any(np.asarray(rep.in_collision)[:N_FIG])
    assert np.any(np.asarray(rep.in_collision)[N_FIG:])  # some random ones collide
    np.testing.assert_array_equal(rep.closest_pair, np.argmin(rep.distances, axis=-1))


def _assert_fast_min(fast, full):
    """The bound-first minimum against the dense report's: equal up to float32 round-off, or (a
    certificate settled the pair, float32) at most the certificate tolerance below it, or up to
    1e-5 m above it where the float32 kernel itself fell short and the certificate did not (both
    against the truth: test_float32_certificates_against_float64)."""
    from jaxcollide.check import certify_tolerance

    diff = np.asarray(fast, np.float64) - np.asarray(full, np.float64)
    assert np.all(diff <= 1e-5), diff.max()
    assert np.all(diff >= -(certify_tolerance(np.float32) + 2e-6)), diff.min()


def test_fast_min_equals_report_on_paper(paper, paper_q, paper_report):
    # The figures and random configurations, some in collision: the lower-bound driven minimum is
    # the exact one.
    _assert_fast_min(jc.min_distance(paper, paper_q), paper_report.min_distance)


# The closed-form bounds, jitted once (the robot is a static pytree: one program per robot and shape).
_lower_bounds = jax.jit(bounds.pair_lower_bounds)


def test_fast_min_compaction_many_passes(paper, paper_q, paper_report, monkeypatch):
    """The bound-first loop with a block far smaller than the work: 256 configurations need
    hundreds of exact pair evaluations, 64 per pass; every configuration still gets its exact
    minimum and the argmin pair's distance (the gradient path) is that minimum."""
    monkeypatch.setattr(check, "CAPACITY_FRACTION", 0.01)
    assert check._capacity(N_PAPER) == 64
    qr, full = paper_q, paper_report
    best, grp, idx = jax.jit(lambda q: check.bound_first_minimum(paper, q, None))(jnp.asarray(qr))
    _assert_fast_min(best, full.min_distance)
    assert np.any(full.in_collision) and not np.all(full.in_collision)
    # More than one pass of 64 items was needed: the minimum's pairs are not all among the first.
    lb = np.asarray(_lower_bounds(paper, qr))
    assert np.sum(lb < np.asarray(full.min_distance)[:, None]) > 2 * 64
    at = jax.jit(lambda q, g, i: check._exact_at(paper, q, None, g, i))(jnp.asarray(qr), grp, idx)
    _assert_fast_min(best, at)  # the argmin pair's exact distance is the minimum


@pytest.mark.parametrize("scale", [1.0, 2.5])
def test_below_threshold_matches_dense_distances(paper, paper_q, paper_report, scale):
    """The bound-first abort test against comparing every exact pair distance with its threshold:
    the monitor's eq. 3 thresholds (scale 1: a third of the configurations abort) and 2.5 times
    them (half do), with a block far smaller than the work (64 items per pass for 256
    configurations). Configurations within 1e-5 m of a threshold are left out of the comparison
    (float32 round-off of two differently batched kernel calls)."""
    from jaxcollide.monitor import pair_thresholds

    assert check._capacity(N_PAPER) == 64
    qr = paper_q
    thr = np.asarray(pair_thresholds(paper, 0.1), np.float32) * scale
    got = np.asarray(jc.below_threshold(paper, qr, thr))
    margin = np.asarray(paper_report.distances) - thr[None, :]
    want = margin.min(axis=-1) < 0
    clear = np.abs(margin).min(axis=-1) > 1e-5
    assert clear.mean() > 0.9 and want.any() and not want.all()
    np.testing.assert_array_equal(got[clear], want[clear])


def test_below_threshold_public_api(paper, paper_q):
    q = paper_q.copy()  # the shared batch's shape: its compiled program
    q[0] = np.radians([89.0, -74, 180, 180, 34, -73, 153])  # Fig 10
    q[1] = np.radians([-97.0, -11, -137, 91, 9, 6, 20])  # Fig 13
    q[2] = np.nan
    # Fig 10's closest pair is 0.159 m apart, Fig 13's 0.042 m: a 0.1 m threshold splits them.
    np.testing.assert_array_equal(jc.below_threshold(paper, q, 0.1)[:3], [False, True, True])
    with pytest.raises(ValueError, match="thresholds"):
        jc.below_threshold(paper, q, np.zeros(3))
    with pytest.raises(ValueError, match="thresholds"):
        jc.below_threshold(paper, q, np.nan)
    with pytest.raises(ValueError, match="q"):
        jc.below_threshold(paper, q[:, :5], 0.1)


# --- a cheap synthetic robot (capsules and spheres: closed-form kernels, fast compiles) ---------


@pytest.fixture(scope="module")
def snake():
    rows = [(0.1, 0.6, 0.0), (0.0, 0.6, math.pi / 2), (0.0, 0.6, 0.0), (0.0, 0.5, -math.pi / 2)]
    kin = from_dh(rows, lower=[-3] * 4, upper=[3] * 4, velocity=[1] * 4)
    bodies = [Body("base", "O0", jc.Sphere([0, 0, 0], 0.15))]
    for i in range(1, 5):
        length = rows[i - 1][1]
        bodies.append(Body(f"link{i}", f"O{i}", jc.Capsule([-length, 0, 0], [0, 0, 0], 0.05)))
    bodies.append(Body("tip", "O4", jc.Sphere([0.1, 0, 0], 0.06)))
    bodies.append(Body("ball", WORLD, jc.Sphere([0.8, 0.3, 0.2], 0.1)))
    return Robot(kin, bodies, name="snake")


def _brute_min(robot, q, base_pose=None):
    """Min over every checked pair by calling signed_distance on each shape pair directly."""
    ws = robot.world_shapes(q, base_pose)
    out = []
    for i, j in robot.pairs:
        out.append(jnp.min(jnp.stack([jc.signed_distance(a, b) for a in ws[i] for b in ws[j]]), 0))
    return jnp.min(jnp.stack(out, -1), -1)


B = 256  # one batch size for the synthetic robot's tests: each jitted function compiles once


@pytest.fixture(scope="module")
def snake_qs():
    return np.random.default_rng(1).uniform(-3, 3, size=(B, 4)).astype(np.float32)


def test_snake_report_and_fast_min(snake, snake_qs):
    rep = jc.self_collision(snake, snake_qs)
    assert rep.distances.shape == (B, len(snake.pairs))
    np.testing.assert_allclose(rep.min_distance, _brute_min(snake, snake_qs), atol=1e-6)
    fast = jc.min_distance(snake, snake_qs)
    np.testing.assert_allclose(fast, rep.min_distance, atol=1e-6)
    assert np.any(rep.in_collision) and not np.all(rep.in_collision)
    np.testing.assert_array_equal(rep.in_collision, ~(np.asarray(rep.min_distance) > 0))


def test_nan_is_fail_safe(snake, snake_qs):
    qs = snake_qs.copy()
    qs[1, 2] = np.nan
    rep = jc.self_collision(snake, qs)
    dmin = np.asarray(rep.min_distance)
    assert np.isnan(dmin[1]) and bool(rep.in_collision[1])
    assert np.isnan(np.asarray(rep.distances[1])).any()
    assert np.all(np.isfinite(np.delete(dmin, 1)))
    md = np.asarray(jc.min_distance(snake, qs))
    assert np.isnan(md[1]) and np.all(np.isfinite(np.delete(md, 1)))


def _poses(n):
    """Alternating identity and a fixed non-trivial base pose, (n, 7)."""
    pose = np.array([0.5, -0.2, 0.1, math.cos(0.4), 0, 0, math.sin(0.4)], np.float32)
    out = np.tile(np.array([0, 0, 0, 1, 0, 0, 0], np.float32), (n, 1))
    out[1::2] = pose
    return out


def test_base_pose_moves_only_against_world(snake, snake_qs):
    poses = _poses(B)
    rep = jc.self_collision(snake, snake_qs, poses)
    d = np.asarray(rep.distances)
    d0 = np.asarray(jc.self_collision(snake, snake_qs).distances)
    world = np.array(["ball" in p for p in snake.pair_names])
    np.testing.assert_allclose(d[0::2], d0[0::2], atol=1e-6)  # identity pose
    np.testing.assert_allclose(d[1::2][:, ~world], d0[1::2][:, ~world], atol=2e-5)
    assert np.abs(d[1::2][:, world] - d0[1::2][:, world]).max() > 0.05
    np.testing.assert_allclose(jc.min_distance(snake, snake_qs, poses), rep.min_distance, atol=1e-6)
    # batch axes of q and base pose broadcast: (3, 2, dof) with (2, 7)
    Ts = snake.fk(np.zeros((3, 2, 4), np.float32), poses[:2])
    assert Ts.shape == (3, 2, len(snake.frame_names), 4, 4)


def test_gradients_snake(x64, snake):
    f = lambda q: jc.min_distance(snake, q).sum()  # noqa: E731
    # folded back on itself (parallel, overlapping links), stretched straight (collinear), random
    q = np.random.default_rng(3).uniform(-2, 2, size=(6, 4))
    q[0] = [0.0, 0.0, math.pi, 0.0]
    q[1] = [0.0, 0.0, 0.0, 0.0]
    q = jnp.asarray(q)
    g = jax.grad(f)(q)
    assert np.all(np.isfinite(g))
    h = 1e-6
    fd = np.stack(
        [(jc.min_distance(snake, q.at[:, i].add(h)) - jc.min_distance(snake, q.at[:, i].add(-h)))
         / (2 * h) for i in range(4)], -1
    )  # fmt: skip
    np.testing.assert_allclose(g[2:], fd[2:], rtol=1e-4, atol=1e-6)  # smooth at the random ones


def _grad_sum_min_distance(robot, q, base_pose=None):
    """``jax.grad`` of the summed ``min_distance`` with respect to ``q``: one compiled derivative
    per robot, shape and dtype, shared by the tests that take it."""
    return jax.grad(lambda x: jc.min_distance(robot, x, base_pose).sum())(q)


def test_gradients_paper_finite_and_match_fd(x64, paper, paper_q):
    """The gradient at Fig 13 and at the all-zero pose (in a batch shaped like the other paper-arm
    tests', so the compiled derivative is theirs): finite, and at Fig 13 equal to central
    differences of the exact float64 distances (the 14 perturbed configurations in one batch)."""
    q = np.asarray(paper_q, np.float64).copy()
    q[0], q[1] = np.radians(FIGURES[13][0]), 0.0  # Fig 13, and the all-zero pose
    g = np.asarray(_grad_sum_min_distance(paper, jnp.asarray(q)))
    assert np.all(np.isfinite(g))
    h = 1e-6
    steps = np.concatenate([np.eye(7) * h, -np.eye(7) * h])
    qf = np.repeat(q[:1], N_PAPER, axis=0)
    qf[:14] += steps
    d = np.asarray(jc.self_collision(paper, jnp.asarray(qf)).min_distance)
    fd = (d[:7] - d[7:14]) / (2 * h)
    np.testing.assert_allclose(g[0], fd, rtol=1e-4, atol=1e-6)

    # min_distance_and_grad: the same values and gradients in one program, per configuration; a
    # NaN configuration gets NaN and leaves the others alone.
    q[2, 3] = np.nan
    v2, g2 = jc.min_distance_and_grad(paper, q)
    keep = np.arange(len(q)) != 2
    want = np.asarray(jc.min_distance(paper, q))
    tol = 1e-9 if x64 else 2e-5  # the two paths run different certificate rounds (float32)
    np.testing.assert_allclose(np.asarray(v2)[keep], want[keep], rtol=0, atol=tol)
    np.testing.assert_allclose(np.asarray(g2)[keep], g[keep], rtol=1e-5, atol=1e-6)
    assert np.isnan(v2[2]) and np.all(np.isnan(g2[2])) and g2.shape == q.shape
    with pytest.raises(ValueError, match="q: expected shape"):
        jc.min_distance_and_grad(paper, q[:, :6])


def test_chunked_matches_and_pads(snake, snake_qs):
    n = B + 44  # two chunks, the second padded with 212 copies of its first row
    qs = np.concatenate([snake_qs, snake_qs[:44] + 0.25])
    chunked = np.asarray(jc.min_distance_chunked(snake, qs, chunk=B))
    assert chunked.shape == (n,)
    ref = jc.self_collision(snake, np.concatenate([qs[B:], qs[: 2 * B - n]])).min_distance
    np.testing.assert_allclose(chunked[:B], jc.min_distance(snake, snake_qs), atol=1e-6)
    np.testing.assert_allclose(chunked[B:], ref[: n - B], atol=1e-6)
    poses = _poses(n)
    with_pose = jc.min_distance_chunked(snake, qs, poses, chunk=B)
    np.testing.assert_allclose(
        with_pose[:B], jc.min_distance(snake, snake_qs, poses[:B]), atol=1e-6
    )
    with pytest.raises(ValueError, match=f"expected one pose or {n} poses"):
        jc.min_distance_chunked(snake, qs, poses[:5], chunk=B)
    with pytest.raises(ValueError, match="chunk"):
        jc.min_distance_chunked(snake, qs, chunk=0)


def test_no_recompile_and_report_through_jit(snake, snake_qs):
    jc.self_collision(snake, snake_qs)
    n = check._report_jit._cache_size()
    jc.self_collision(snake, snake_qs + 0.5)
    jc.min_distance(snake, snake_qs)
    fwd = check.concrete_program(check._min_distance, snake_qs)
    m = fwd._cache_size()
    jc.min_distance(snake, snake_qs - 0.5)
    assert check._report_jit._cache_size() == n and fwd._cache_size() == m
    rep = jax.jit(lambda q: jc.self_collision(snake, q))(snake_qs)
    assert isinstance(rep, check.CollisionReport) and rep.pair_names == tuple(snake.pair_names)


def test_forward_program_matches_the_traced_one(snake, snake_qs):
    """Concrete calls of EMITTERS_FROM configurations or more run a program compiled with the CPU
    fusion emitters on (forward only); smaller ones, and traced calls (jit, grad, vmap), the
    default one. Both give the same minimum and abort decisions."""
    fast = np.asarray(jc.min_distance(snake, snake_qs))
    traced = np.asarray(jax.jit(lambda q: jc.min_distance(snake, q))(snake_qs))
    np.testing.assert_allclose(fast, traced, atol=1e-6)
    # A batch of EMITTERS_FROM configurations runs the program compiled with the emitters on.
    big = np.resize(snake_qs, (check.EMITTERS_FROM, snake_qs.shape[-1]))
    assert check.concrete_program(check._min_distance, big) is check.forward_jit(
        check._min_distance
    )
    assert check.concrete_program(check._min_distance, snake_qs) is check._min_distance_jit
    np.testing.assert_allclose(
        np.asarray(jc.min_distance(snake, big)),
        np.asarray(jax.jit(lambda q: jc.min_distance(snake, q))(big)),
        atol=1e-6,
    )
    thr = np.full(len(snake.pairs), float(np.median(fast)))
    batched = np.asarray(jc.below_threshold(snake, snake_qs, thr))
    np.testing.assert_array_equal(
        batched, np.asarray(jax.jit(lambda q: jc.below_threshold(snake, q, thr))(snake_qs))
    )
    # One configuration without a batch axis: the same decision as in the batch.
    k = int(np.argmin(batched))  # a configuration that does not abort
    assert not batched[k] and not bool(jc.below_threshold(snake, snake_qs[k], thr))
    assert bool(jc.below_threshold(snake, snake_qs[int(np.argmax(batched))], thr))
    g = jax.grad(lambda q: jc.min_distance(snake, q).sum())(snake_qs)
    assert np.all(np.isfinite(np.asarray(g)))


def test_bad_input(snake):
    with pytest.raises(ValueError, match=r"q: expected shape \(\.\.\., 4\)"):
        jc.self_collision(snake, np.zeros(5))
    with pytest.raises(ValueError, match="unit norm"):
        jc.min_distance(snake, np.zeros(4), [0, 0, 0, 2.0, 0, 0, 0])
    with pytest.raises(ValueError, match="robot: expected a Robot"):
        jc.self_collision("paper", np.zeros(4))


def figure_table() -> str:
    """The per-figure table of docs/paper_arm.md, float64, with the oracle beside our numbers."""
    jax.config.update("jax_enable_x64", True)
    robot = jc.load_robot("paper")
    qs = np.radians(np.array([v[0] for v in FIGURES.values()], np.float64))
    rep = jc.self_collision(robot, qs)
    lines = [
        "| Fig. | q (deg) | closest pair (ours) | distance (m) | oracle (m) | paper's pair | its distance (m) | oracle (m) | reproduced |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, (fig, (deg, pp)) in enumerate(FIGURES.items()):
        c = tuple(rep.closest_names()[k])
        dpp = float(rep.distances[k, robot.pair_index(*pp)])
        lines.append(
            f"| {fig} | {deg} | {c[0]}–{c[1]} | {float(rep.min_distance[k]):.4f} | "
            f"{oracle_pair(qs[k], *c):.4f} | {pp[0]}–{pp[1]} | {dpp:.4f} | "
            f"{oracle_pair(qs[k], *pp):.4f} | {'yes' if c == pp else 'no'} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(figure_table())


def test_pair_lower_bounds_below_exact(paper, paper_q, paper_report, snake, snake_qs):
    """The closed-form bounds the collision matrix samples with: never above the exact distance,
    exact for sphere/capsule robots, and tight (separating axes) where cylinder end faces meet."""
    qr = paper_q
    lb = np.asarray(_lower_bounds(paper, qr))
    ex = np.asarray(paper_report.distances)
    assert lb.shape == ex.shape
    assert np.all(lb <= ex + 1e-5)
    # L0-L2 (excluded by the preset, so from the all-pairs robot): end face on end face, q-independent.
    from jaxcollide.collision_matrix import all_pairs_robot

    full = all_pairs_robot(paper)
    k = [tuple(p) for p in full.pair_names].index(("L0", "L2"))
    lbf = np.asarray(_lower_bounds(full, qr[:8]))[:, k]
    exf = np.asarray(jc.self_collision(full, qr[:8]).distances)[:, k]
    np.testing.assert_allclose(lbf, exf, atol=5e-5)  # the bound subtracts a float32 round-off slack
    snake_lb = np.asarray(_lower_bounds(snake, snake_qs))
    np.testing.assert_allclose(snake_lb, jc.self_collision(snake, snake_qs).distances, atol=1e-6)


def test_float32_certificates_against_float64(paper, paper_q):
    """float32 min_distance settles most pairs by certificate (check.CERTIFY_TOLERANCE): its values
    against the float64 exact ones (no certificates in float64) on random configurations: within
    the float32 floor (1e-4 m) and never above the truth by more than it; the gradient (the exact
    search's: no certificates on its path) close to float64's. The float32 values are computed
    as a user computes them, with float64 off (the programs the other paper-arm tests run)."""
    from jaxcollide import check

    assert (
        check.certify_tolerance(np.float32) == 1e-5 and check.certify_tolerance(np.float64) is None
    )
    m32, g32 = jc.min_distance(paper, paper_q), _grad_sum_min_distance(paper, jnp.asarray(paper_q))
    assert m32.dtype == g32.dtype == jnp.float32
    m32, g32 = np.asarray(m32, np.float64), np.asarray(g32, np.float64)
    with jax.enable_x64(True):
        q64 = jnp.asarray(paper_q, jnp.float64)
        d = np.sort(np.asarray(jc.self_collision(paper, q64).distances), -1)
        g64 = np.asarray(_grad_sum_min_distance(paper, q64))
    assert d.dtype == g64.dtype == np.float64
    assert np.all(np.abs(m32 - d[:, 0]) <= 1e-4) and np.all(m32 <= d[:, 0] + 1e-4)
    ok = (d[:, 0] > 1e-3) & (d[:, 1] > d[:, 0] + 1e-3)  # separated, one closest pair
    assert ok.sum() > 0.5 * N_PAPER
    err = np.linalg.norm(g32 - g64, axis=-1)
    rel = (err / np.maximum(np.linalg.norm(g64, axis=-1), 1e-2))[ok]
    assert np.percentile(rel, 90) < 1e-3 and rel.max() < 5e-2, np.percentile(rel, [90, 100])


@pytest.fixture(scope="module")
def cyl_arm():
    """Three cylinder links on a spatial chain and a world cylinder: the bound-first loop runs."""
    return small_robots.cylinder_arm()


def _while_carries(jaxpr) -> list:
    """The carry shapes of every ``while`` in a closed jaxpr (nested jaxprs included)."""
    return [
        tuple(v.aval.shape for v in eqn.outvars)
        for eqn in equations(jaxpr)
        if eqn.primitive.name == "while"
    ]


def test_a_gradient_inside_jit_traces_the_search_once(cyl_arm, monkeypatch):
    """``jax.jit(jax.value_and_grad(...))`` of ``min_distance`` traces the bound-first search once
    (its jvp rule's, with the witness), not also as the primal of a nested jit; a plain
    ``jax.jit`` keeps the nested jitted program (test_xla: eager ``jax.grad`` keeps it too)."""
    # A robot object of this test's own: no trace of it is cached from another test.
    robot = Robot(cyl_arm.kinematics, cyl_arm.bodies, name="cylinder arm, traced once")
    calls = []
    search = check.bound_first_minimum

    def counted(*args, **kwargs):
        calls.append(kwargs.get("witness", False))
        return search(*args, **kwargs)

    monkeypatch.setattr(check, "bound_first_minimum", counted)
    q = jnp.zeros((5, 3), jnp.float32)
    jax.jit(jax.value_and_grad(lambda x: jc.min_distance(robot, x).sum())).trace(q)
    assert calls == [True]
    calls.clear()
    jax.jit(jax.vmap(jax.grad(lambda x: jc.min_distance(robot, x)))).trace(q)
    assert calls == [True, True]  # custom_vmap traces the function, then its batched rule
    calls.clear()
    jax.jit(lambda x: jc.min_distance(robot, x)).trace(q)
    assert calls == [False]


def test_vmap_runs_the_batched_search(cyl_arm):
    """``jax.vmap`` of ``min_distance`` (and of its value and gradient) runs the batched
    bound-first search once on the whole batch (``check._batched_select``, a custom_vmap), not a
    lockstep loop batched primitive by primitive: same values, same gradients, and the same
    ``while`` carries as the batched call; nested vmaps and a vmapped base pose too."""
    qs = jnp.asarray(np.random.default_rng(4).uniform(-3, 3, size=(64, 3)), jnp.float32)
    md = lambda q: jc.min_distance(cyl_arm, q)  # noqa: E731
    want = np.asarray(jax.jit(md)(qs))
    assert np.any(want < 0) and np.any(want > 0)
    np.testing.assert_allclose(jax.jit(jax.vmap(md))(qs), want, atol=1e-6)
    v, g = jax.jit(jax.vmap(jax.value_and_grad(md)))(qs)
    v2, g2 = jax.jit(jax.value_and_grad(lambda q: md(q).sum()))(qs)
    np.testing.assert_allclose(v, want, atol=2e-5)  # the gradient's path: no certificates
    np.testing.assert_allclose(g, g2, atol=1e-6)
    np.testing.assert_allclose(v2, np.sum(np.asarray(v, np.float64)), rtol=1e-5)
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 0

    # The vmapped programs' loops carry the batched shapes: (64, G) masks, not (64, 1, G).
    def carries(f, x):
        out = _while_carries(jax.make_jaxpr(f)(x))
        assert out, "no while loop found"
        return out

    assert carries(jax.vmap(md), qs) == carries(md, qs)
    assert carries(jax.vmap(jax.value_and_grad(md)), qs) == carries(
        jax.value_and_grad(lambda q: md(q).sum()), qs
    )
    q88 = qs.reshape(8, 8, 3)
    assert carries(jax.vmap(jax.vmap(md)), q88) == carries(md, q88)
    nested = jax.jit(jax.vmap(jax.vmap(md)))(q88)
    np.testing.assert_allclose(np.asarray(nested).reshape(-1), want, atol=1e-6)
    poses = jnp.asarray(_poses(8))
    by_pose = jax.jit(jax.vmap(lambda b: jc.min_distance(cyl_arm, qs[0], b)))(poses)
    np.testing.assert_allclose(
        by_pose, jc.min_distance(cyl_arm, jnp.broadcast_to(qs[0], (8, 3)), poses), atol=1e-6
    )


def _shifted_pair_distances(robot, q, h):
    """Float64 :func:`check.pair_distances` at ``q (n, dof)`` ``(n, P)`` and at ``q +- h e_i``
    ``(n, dof, P)`` each, in one call: central differences without the kernel's derivative."""
    q64 = np.asarray(q, np.float64)
    n, dof = q64.shape
    steps = np.concatenate([np.zeros((1, dof)), np.eye(dof), -np.eye(dof)]) * h
    with jax.enable_x64(True):
        shifted = jnp.asarray((q64[None] + steps[:, None]).reshape(-1, dof))
        d = np.asarray(check.pair_distances(robot, shifted)).reshape(1 + 2 * dof, n, -1)
    up, down = (d[k : k + dof].transpose(1, 0, 2) for k in (1, 1 + dof))
    return d[0], up, down


def test_vmap_of_self_collision_runs_the_batched_report(cyl_arm):
    """``jax.vmap`` of ``self_collision`` runs the bounds-first report once on the whole batch
    (``check._report_vmappable``, a custom_vmap), not every configuration's dense kernels: the
    same distances bit for bit, and the same ``while`` carries as the batched call under nested
    vmaps and a vmapped base pose too. Its gradient, from :data:`check.REPORT_FROM`
    configurations up (where the report's loops have no reverse mode), is each pair's exact
    kernel's: float64 central differences of the distances, also for the value of
    ``value_and_grad`` differentiated again."""
    n = check.REPORT_FROM
    qs = jnp.asarray(np.random.default_rng(11).uniform(-3, 3, size=(n, 3)), jnp.float32)
    dist = lambda q: jc.self_collision(cyl_arm, q).distances  # noqa: E731

    def carries(f, *x):
        out = _while_carries(jax.make_jaxpr(f)(*x))
        assert out, "no while loop found"
        return out

    assert carries(jax.vmap(dist), qs) == carries(dist, qs)
    q2 = qs.reshape(2, n // 2, 3)
    assert carries(jax.vmap(jax.vmap(dist)), q2) == carries(dist, q2)
    poses = jnp.asarray(_poses(n))
    posed = lambda q, b: jc.self_collision(cyl_arm, q, b).distances  # noqa: E731
    assert carries(jax.vmap(posed), qs, poses) == carries(posed, qs, poses)

    # Distances and gradient in one program each, batched and vmapped (compiling is the cost).
    def md(q):
        r = jc.self_collision(cyl_arm, q)
        return r.min_distance.sum(), r.distances

    def batched(q):
        (_, dist), g = jax.value_and_grad(md, has_aux=True)(q)
        # The gradient of value_and_grad's value: the primal of the custom JVP, differentiated.
        g2 = jax.grad(lambda x: jax.value_and_grad(lambda y: md(y)[0])(x)[0])(q)
        return dist, g, g2

    want, g, g2 = jax.jit(batched)(qs)
    (_, got), g_v = jax.jit(jax.vmap(jax.value_and_grad(md, has_aux=True)))(qs)
    want, g = np.asarray(want), np.asarray(g, np.float64)
    assert np.any(want < 0) and np.any(want > 0)
    np.testing.assert_allclose(g2, g, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(got, want)
    # vmapped, each configuration's kernels are batched primitive by primitive: round-off apart.
    np.testing.assert_allclose(g_v, g, rtol=0, atol=1e-6)
    h = 1e-6
    d0, up, down = _shifted_pair_distances(cyl_arm, qs, h)
    fd = (up.min(-1) - down.min(-1)) / (2 * h)
    # Where the closest pair leads the next by a millimetre (no kink of the minimum nearby).
    d64 = np.sort(d0, -1)
    smooth = d64[:, 1] - d64[:, 0] > 1e-3
    assert smooth.sum() > n // 2
    np.testing.assert_allclose(g[smooth], fd[smooth], rtol=1e-3, atol=1e-3)


def test_coplanar_axes_take_one_side_of_the_cross_direction(cyl_arm):
    """A regression: the arm's base and third link have coplanar axes (their cross direction is
    normal to the centres' offset, d . w ~ 1e-17), and the forward program once chose the sign of
    w per component, each rounding d . w its own way: a mixed, shorter direction and a distance
    3.3 cm below the truth, in float64 at batch 1. Every pair against the oracle."""
    q = np.array([-2.7281339168548584, -1.9778851733932494, -1.5265028476715088])
    with jax.enable_x64(True):
        got = np.asarray(check.pair_distances(cyl_arm, jnp.asarray(q[None])))[0]
        shapes = cyl_arm.world_shapes(jnp.asarray(q))
    ref = [
        RefShape("cylinder", p0=np.asarray(c.p0), p1=np.asarray(c.p1), radius=float(c.radius))
        for body in shapes
        for c in body
    ]
    assert len(ref) == len(cyl_arm.bodies)
    names = [b.name for b in cyl_arm.bodies]
    want = [
        reference_signed_distance(ref[names.index(a)], ref[names.index(b)])
        for a, b in cyl_arm.pair_names
    ]
    assert min(want) < 0
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-7)


def test_vmap_of_below_threshold_runs_the_batched_search(cyl_arm):
    """``jax.vmap`` of ``below_threshold`` runs the batched, early-stopping search once on the
    whole batch as well (it ran 5.5x slower batched primitive by primitive): same decisions and
    the same ``while`` carries as the batched call, nested too; thresholds mapped per
    configuration fall back to primitive-by-primitive batching. Decisions checked against the
    exact pair distances."""
    qs = jnp.asarray(np.random.default_rng(5).uniform(-3, 3, size=(64, 3)), jnp.float32)
    P = len(cyl_arm.pairs)
    thr = jnp.linspace(0.02, 0.2, P, dtype=jnp.float32)
    bt = lambda q: jc.below_threshold(cyl_arm, q, thr)  # noqa: E731
    # The reference: exact pair distances against the thresholds.
    d = np.asarray(jc.check.pair_distances(cyl_arm, qs))
    want = want0 = np.any(d < np.asarray(thr), axis=-1)
    assert want.any() and not want.all()
    vbt = jax.jit(jax.vmap(bt))
    np.testing.assert_array_equal(vbt(qs), want)
    assert _while_carries(jax.make_jaxpr(jax.vmap(bt))(qs)) == _while_carries(
        jax.make_jaxpr(bt)(qs)
    )
    assert bool(vbt(qs.at[3, 1].set(jnp.nan))[3])  # fail-safe under vmap too
    q88 = qs.reshape(8, 8, 3)
    assert _while_carries(jax.make_jaxpr(jax.vmap(jax.vmap(bt)))(q88)) == _while_carries(
        jax.make_jaxpr(bt)(q88)
    )
    # One threshold vector per configuration.
    thrs = np.random.default_rng(6).uniform(0.0, 0.4, size=(64, P)).astype(np.float32)
    per = jax.jit(jax.vmap(lambda q, t: jc.below_threshold(cyl_arm, q, t)))(qs, thrs)
    want = np.any(d < thrs, axis=-1)
    assert want.any() and not want.all()
    np.testing.assert_array_equal(per, want)
    # Inside differentiated code the decision is a constant: grad, and a JVP under vmap, run.
    f = lambda q: jnp.where(bt(q), 0.0, jnp.sum(q * q))  # noqa: E731
    g = jax.jit(jax.vmap(jax.grad(f)))(qs)
    np.testing.assert_allclose(g, np.where(want0[:, None], 0.0, 2 * np.asarray(qs)), atol=1e-6)
    _, t = jax.jit(jax.vmap(lambda q: jax.jvp(f, (q,), (jnp.ones_like(q),))))(qs)
    np.testing.assert_allclose(t, np.where(want0, 0.0, 2 * np.asarray(qs).sum(-1)), atol=1e-5)


def test_second_derivatives(x64, cyl_arm):
    """Second derivatives of ``min_distance`` run and are finite (forward over reverse through the
    custom JVP, grad of grad, a vmapped hessian), where the selection once recursed without end.
    They are not the exact Hessian (the support direction is held fixed; see ``min_distance``):
    at the second configuration they differ from central differences of the gradient, as
    documented, and at the first, where the closest feature's direction does not turn, they
    agree."""
    md = lambda q: jc.min_distance(cyl_arm, q)  # noqa: E731
    # Each transformation jitted once: one program per transformation, whatever the point.
    g = jax.jit(jax.grad(md))
    hess = jax.jit(jax.hessian(md))
    grad_of_grad = jax.jit(jax.grad(lambda q: jax.grad(md)(q).sum()))
    h = 1e-5
    err = []
    for q0 in (jnp.asarray([0.3, 1.1, -0.7]), jnp.asarray([-1.2, 0.4, 2.1])):
        H = np.asarray(hess(q0))
        assert np.all(np.isfinite(H)) and np.abs(H).max() > 1e-3
        fd = np.stack([(g(q0.at[i].add(h)) - g(q0.at[i].add(-h))) / (2 * h) for i in range(3)], -1)
        err.append(np.abs(H - fd).max())
        np.testing.assert_allclose(grad_of_grad(q0), H.sum(0), atol=1e-9)
    assert err[0] < 1e-6 and 1e-2 < err[1] < 1.0, err
    assert jax.jit(jax.vmap(jax.hessian(md)))(jnp.stack([q0, q0 + 0.1])).shape == (2, 3, 3)


# --- far from the origin, out of the limits, bad input ----------------------------------------


def _pose(d, angle=0.7, axis=(0.0, 0.6, 0.8)):
    """A base pose at x = y = z = ``d`` metres, turned by ``angle`` about ``axis``."""
    s = math.sin(angle / 2)
    return np.array([d, d, d, math.cos(angle / 2), *(s * np.asarray(axis))])


@pytest.mark.parametrize("d", [1e4, 1e6])
def test_self_collision_is_invariant_under_a_far_base_pose(paper, paper_q, paper_report, d):
    """Self-collision distances do not depend on the base pose: computed in the robot's frame,
    they stay within 1e-5 m in float32 with the base 1e6 m from the origin (the world frame's
    float32 spacing there is 6 cm)."""
    rep = jc.self_collision(paper, paper_q, _pose(d))
    np.testing.assert_allclose(rep.distances, paper_report.distances, atol=1e-5, rtol=0)
    md = jc.min_distance(paper, paper_q, _pose(d))
    np.testing.assert_allclose(md, jc.min_distance(paper, paper_q), atol=1e-5, rtol=0)
    bt = jc.below_threshold(paper, paper_q, 0.1, _pose(d))
    np.testing.assert_array_equal(bt, jc.below_threshold(paper, paper_q, 0.1))


def _far_snake(offset, R):
    """The snake with its world obstacles (a sphere and a box, float64 model coordinates) moved by
    ``(R, offset)``: at the base pose ``(R, offset)`` it is the snake at the origin."""
    from jaxcollide.robot import make_shape

    rows = [(0.1, 0.6, 0.0), (0.0, 0.6, math.pi / 2), (0.0, 0.6, 0.0), (0.0, 0.5, -math.pi / 2)]
    kin = from_dh(rows, lower=[-3] * 4, upper=[3] * 4, velocity=[1] * 4)
    bodies = [Body("base", "O0", jc.Sphere([0, 0, 0], 0.15))]
    for i in range(1, 5):
        length = rows[i - 1][1]
        bodies.append(Body(f"link{i}", f"O{i}", jc.Capsule([-length, 0, 0], [0, 0, 0], 0.05)))
    c = offset + R @ np.array([0.8, 0.3, 0.2])
    box_c = offset + R @ np.array([0.8, 0.7, 0.2])
    obstacles = [
        make_shape("sphere", center=c, radius=0.1),
        make_shape("box", center=box_c, rotation=R, half_extents=[0.1, 0.2, 0.05]),
    ]
    bodies.append(Body("ball", WORLD, obstacles))
    return Robot(kin, bodies, name="far snake")


def test_world_obstacles_stay_exact_far_from_the_origin(snake_qs):
    """Pairs with a world obstacle depend on the base pose: with the base and the obstacles 1e6 m
    from the origin (float64 model coordinates, a float32 base pose), the distances equal those
    at the origin within 1e-5 m."""
    near = jc.self_collision(_far_snake(np.zeros(3), np.eye(3)), snake_qs)
    for d in (1e3, 1e6):
        pose = _pose(d)
        w, x, y, z = pose[3:]
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        far_robot = _far_snake(pose[:3], R)
        far = jc.self_collision(far_robot, snake_qs, pose)
        np.testing.assert_allclose(far.distances, near.distances, atol=1e-5, rtol=0)
        np.testing.assert_allclose(
            jc.min_distance(far_robot, snake_qs, pose), near.min_distance, atol=1e-5, rtol=0
        )


def test_gradient_with_respect_to_the_base_pose_against_central_differences(x64):
    """The base pose moves the world obstacles: jax.grad of min_distance with respect to the
    pose's position equals central differences of the exact distances (configurations whose
    minimum is a pair with an obstacle and whose argmin is not near a tie)."""
    robot = _far_snake(np.zeros(3), np.eye(3))
    rng = np.random.default_rng(9)
    q = jnp.asarray(rng.uniform(-3, 3, size=(32, 4)))
    pose = jnp.asarray(np.tile(_pose(0.3), (32, 1)))
    g = jax.grad(lambda p: jc.min_distance(robot, q, p).sum())(pose)
    h = 1e-6
    fd = []
    for i in range(3):
        step = jnp.zeros((1, 7)).at[0, i].set(h)
        up = jc.self_collision(robot, q, pose + step).min_distance
        down = jc.self_collision(robot, q, pose - step).min_distance
        fd.append((up - down) / (2 * h))
    fd = np.stack(fd, -1)
    moved = np.abs(fd).max(-1) > 1e-3  # the minimum is a pair with an obstacle
    assert moved.sum() >= 4
    np.testing.assert_allclose(np.asarray(g)[moved, :3], fd[moved], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(g)[~moved, :3], 0.0, atol=1e-7)


def test_a_non_finite_base_pose_gives_nan_everywhere(snake, snake_qs):
    """A NaN or infinite base pose poisons every distance, the self pairs' too (which do not
    depend on the base pose): NaN in, NaN out, and every decision aborts."""
    for bad in (np.nan, np.inf):
        pose = np.array([0.0, bad, 0.0, 1.0, 0.0, 0.0, 0.0])
        rep = jc.self_collision(snake, snake_qs[:8], pose)
        assert np.all(np.isnan(rep.distances)) and np.all(rep.in_collision)
        assert np.all(np.isnan(jc.min_distance(snake, snake_qs[:8], pose)))
        assert np.all(jc.below_threshold(snake, snake_qs[:8], 0.0, pose))


def test_non_finite_in_a_joint_that_moves_no_checked_shape_is_fail_safe(paper, paper_q):
    """The paper arm's last joint turns its cylinder about its own axis: no distance depends on
    it, yet NaN or inf there must give NaN distances and aborts."""
    from jaxcollide.monitor import pair_thresholds

    qs = paper_q.copy()  # the shared batch's shape: its compiled programs
    qs[:4] = np.radians([-97.0, -11, -137, 91, 9, 6, 20])
    qs[1, 6] += 1.0  # turned: the same distances
    qs[2, 6], qs[3, 6] = np.nan, -np.inf
    rep = jc.self_collision(paper, qs)
    np.testing.assert_array_equal(rep.distances[0], rep.distances[1])
    assert np.all(np.isfinite(rep.distances[:2])) and not np.any(rep.in_collision[:2])
    assert np.all(np.isnan(rep.distances[2:4])) and np.all(rep.in_collision[2:4])
    md = np.asarray(jc.min_distance(paper, qs))
    assert np.all(np.isfinite(md[:2])) and np.all(np.isnan(md[2:4]))
    thr = np.asarray(pair_thresholds(paper, 0.1), np.float32)
    for t in (0.0, thr):
        ok = bool(np.any(rep.distances[0] < t))  # the finite configurations' answer
        got = jc.below_threshold(paper, qs, t)[:4]
        np.testing.assert_array_equal(got, [ok, ok, True, True])
    assert bool(jc.below_threshold(paper, qs[2], thr))  # one configuration (the real-time path)


def test_report_says_when_q_is_outside_the_limits(paper, paper_q, paper_report):
    assert np.all(paper_report.within_limits)
    q = paper_q.copy()
    q[0, 2] = paper.q_upper[2] + 1e-3  # just past joint 3's upper limit
    q[1, 0] = np.nan
    q[2] = paper.q_lower  # exactly at the limits: inside
    rep = jc.self_collision(paper, q)
    np.testing.assert_array_equal(rep.within_limits[:3], [False, False, True])
    assert np.all(rep.within_limits[3:])
    assert np.isfinite(rep.min_distance[0])  # the distances are still computed


@pytest.mark.parametrize("q", ["1,2,3,4", None, [1j, 0, 0, 0], ["1", "2", "3", "4"]])
def test_non_numbers_are_refused(snake, q):
    with pytest.raises(ValueError, match="q: expected real numbers"):
        jc.self_collision(snake, q)
    with pytest.raises(ValueError, match="q: expected real numbers"):
        jc.min_distance(snake, q)


# --- mixed kinds: cylinders and boxes (a gripper's fingers) ------------------------------------


@pytest.fixture(scope="module")
def boxed_arm():
    """Three cylinder links with two box fingers at the tip and a box on the base: a cylinder-box
    group beside the cylinder-cylinder one, as a URDF gripper gives."""
    rows = [(0.2, 0.5, math.pi / 2), (0.0, 0.5, 0.0), (0.0, 0.4, -math.pi / 2)]
    kin = from_dh(rows, lower=[-3] * 3, upper=[3] * 3, velocity=[1] * 3)
    bodies = [
        Body("base", "O0", [jc.Cylinder([0, 0, -0.3], [0, 0, 0], 0.12)]),
        Body("plate", "O0", [jc.Box([0.0, 0.0, -0.35], np.eye(3), [0.3, 0.3, 0.02])]),
    ]
    for i in range(1, 4):
        length = rows[i - 1][1]
        bodies.append(Body(f"link{i}", f"O{i}", jc.Cylinder([-length, 0, 0], [0, 0, 0], 0.06)))
    turn = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    for k, y in enumerate((-0.05, 0.05)):
        boxes = [
            jc.Box([0.06, y, 0.0], np.eye(3), [0.06, 0.01, 0.02]),
            jc.Box([0.12, y, 0.0], turn, [0.01, 0.02, 0.015]),
        ]
        bodies.append(Body(f"finger{k}", "O3", boxes))
    return Robot(kin, bodies, exclude=[("finger0", "finger1")], name="boxed arm")


def test_cylinder_box_bound_never_above_the_oracle(x64):
    """The cylinder-box separating-axis bound against the support-function oracle (float64, random
    arm-scale pairs, separated and penetrating), and exact where a box face meets the cylinder's
    side or end face."""
    rng = np.random.default_rng(11)
    n = 40
    c = rng.uniform(-0.3, 0.3, (n, 3))
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    h = rng.uniform(0.02, 0.4, (n, 1))
    p0, p1, r = c - h * u, c + h * u, rng.uniform(0.02, 0.1, n)
    Rs = np.linalg.qr(rng.standard_normal((n, 3, 3)))[0]
    Rs[:, :, 2] *= np.sign(np.linalg.det(Rs))[:, None]  # proper rotations
    cb = rng.uniform(-0.3, 0.3, (n, 3))
    e = rng.uniform(0.005, 0.1, (n, 3))
    # Two hand-made cases: a cylinder standing on a box face, and one lying on it.
    p0[0], p1[0], r[0] = [0, 0, 0.15], [0, 0, 0.5], 0.05
    p0[1], p1[1], r[1] = [-0.2, 0, 0.2], [0.2, 0, 0.2], 0.05
    for k in (0, 1):
        Rs[k], cb[k], e[k] = np.eye(3), [0, 0, 0], [0.1, 0.1, 0.1]

    def soa(x):
        return [jnp.asarray(x[:, k]) for k in range(3)]

    A = (soa(p0), soa(p1), jnp.asarray(r))
    R = [[jnp.asarray(Rs[:, i, k]) for k in range(3)] for i in range(3)]
    bound = np.asarray(
        jax.jit(bounds.cylinder_box_sat_lower_bound)(A, (soa(cb), R, jnp.asarray(e)))
    )
    truth = np.array(
        [
            reference_signed_distance(jc.Cylinder(p0[i], p1[i], r[i]), jc.Box(cb[i], Rs[i], e[i]))
            for i in range(n)
        ]
    )
    assert np.any(truth < 0) and np.any(truth > 0)
    assert np.all(bound <= truth + 1e-9), np.max(bound - truth)
    np.testing.assert_allclose(bound[:2], [0.05, 0.05], atol=1e-9)


def test_mixed_kinds_fast_paths_match_the_dense_report(boxed_arm):
    """min_distance and below_threshold on a robot with cylinder-box pairs (visited after the
    cylinder pairs, with their own separating-axis bound) against the dense report of every
    exact pair distance."""
    robot = boxed_arm
    kinds = [(g.kind_a, g.kind_b) for g in robot.groups]
    assert kinds == [("box", "box"), ("cylinder", "box"), ("cylinder", "cylinder")]
    assert kinds[check.group_order(robot)[0]] == ("cylinder", "cylinder")
    qs = np.random.default_rng(5).uniform(-3, 3, size=(B, 3)).astype(np.float32)
    rep = jc.self_collision(robot, qs)
    _assert_fast_min(jc.min_distance(robot, qs), rep.min_distance)
    # The closest pair is a cylinder-box pair in some configurations, a cylinder pair in others.
    names = rep.closest_names()
    boxy = np.array(["finger" in a + b or "plate" in a + b for a, b in names])
    assert boxy.any() and not boxy.all()
    for thr in (0.0, 0.05):
        got = np.asarray(jc.below_threshold(robot, qs, thr))
        margin = np.asarray(rep.distances) - thr
        want = margin.min(axis=-1) < 0
        clear = np.abs(margin).min(axis=-1) > 1e-5
        assert want[clear].any() and not want[clear].all()
        np.testing.assert_array_equal(got[clear], want[clear])


def test_cylinder_box_gradients_in_a_jitted_program():
    """The gradient of min_distance and self_collision on an arm whose closest pair is a cylinder
    against a box hand, jitted (as users differentiate), against float64 central differences. A
    regression: the box's support ``e_i |R_i . n|`` along a candidate built from a box axis has a
    kink at ``R_j . R_i = 0``, where XLA's CPU backend rounded the sign differently in the
    fusions of the reverse pass (legacy emitters, optimisation level >= 1), mixing terms that
    cancel: the gradient of configuration 0 below was (-0.0147, -0.0339) for (0, -0.0184)."""
    robot = small_robots.box_hand_arm()
    qs = np.random.default_rng(11).uniform(-3, 3, size=(256, 2)).astype(np.float32)
    qs = jnp.asarray(np.concatenate([qs[27:28], qs[:63]]))

    def grads(q):
        g_min = jax.grad(lambda x: jc.min_distance(robot, x).sum())(q)
        g_report = jax.grad(lambda x: jc.self_collision(robot, x).min_distance.sum())(q)
        return g_min, g_report

    h = 1e-6
    _, up, down = _shifted_pair_distances(robot, qs, h)
    fd = (up - down)[..., 0] / (2 * h)  # the arm's one pair
    for g in jax.jit(grads)(qs):
        np.testing.assert_allclose(g, fd, rtol=1e-3, atol=1e-4)


# --- the report's bounds-first path against the dense exact distances ---------------------------


def _uniform_with_poses(robot, name, n, seed):
    """``(q (n, dof), poses (n, 7))`` float64: configurations uniform within the Panda's limits
    (the paper arm's joints over [-pi, pi]) and base poses within 2 m of the origin, uniformly
    oriented."""
    rng = np.random.default_rng(seed)
    lo, hi = (robot.q_lower, robot.q_upper) if name == "panda" else (-math.pi, math.pi)
    q = rng.uniform(lo, hi, (n, robot.dof))
    quat = rng.standard_normal((n, 4))
    poses = np.concatenate(
        [rng.uniform(-2, 2, (n, 3)), quat / np.linalg.norm(quat, axis=1)[:, None]], 1
    )
    return q, poses


@pytest.mark.parametrize("name", ["panda", "paper"])
def test_report_bounds_first_against_dense_float64(name, panda, paper):
    """self_collision's distances (certificates and pruning per body pair, exact kernels only on
    the shape pairs left open) against the dense exact pair_distances in float64, on uniform
    random configurations (some penetrating), with random base poses and a NaN configuration:
    float32 within the float32 floor (1e-4 m) of the truth and within the certificate tolerance
    below the dense float32 report, never above it by more than the kernel's own round-off;
    float64 equal to the dense values."""
    robot = panda if name == "panda" else paper
    n = 512
    q, poses = _uniform_with_poses(robot, name, n, seed=17)
    q[5, 2] = np.nan
    assert n >= check.REPORT_FROM
    rep = jc.self_collision(robot, q.astype(np.float32), poses.astype(np.float32))
    got = np.asarray(rep.distances, np.float64)
    dense32 = np.asarray(
        jax.jit(check.pair_distances)(robot, q.astype(np.float32), poses.astype(np.float32)),
        np.float64,
    )
    with jax.enable_x64(True):
        q64, p64 = jnp.asarray(q), jnp.asarray(poses)
        ref = np.asarray(jax.jit(check.pair_distances)(robot, q64, p64))
        got64 = np.asarray(jax.jit(check.report_distances)(robot, q64, p64))
    assert got.shape == ref.shape == (n, len(robot.pairs))
    assert np.all(np.isnan(got[5])) and bool(rep.in_collision[5])
    ok = np.ones(n, bool)
    ok[5] = False
    got, ref, dense32, got64 = got[ok], ref[ok], dense32[ok], got64[ok]
    assert np.any(ref < 0) and np.any(ref > 0.05)
    # Never above the truth by more than the float32 kernels' own round-off (on the pairs the
    # exact kernels evaluate), never below it by more than the certificate tolerance and that.
    tol = check.certify_tolerance(np.float32)
    assert np.all(got <= ref + 1e-5), (got - ref).max()
    assert np.all(got >= ref - (tol + 1e-5)), (got - ref).min()
    # At least as close to the truth as the dense float32 values, up to the tolerance.
    assert np.all(np.abs(got - ref) <= np.abs(dense32 - ref) + tol)
    np.testing.assert_allclose(got64, ref, rtol=0, atol=1e-8)
    # The closest pair and the verdict follow the distances.
    np.testing.assert_array_equal(np.asarray(rep.closest_pair)[ok], np.argmin(got, -1))
    np.testing.assert_array_equal(np.asarray(rep.in_collision)[ok], ~(got.min(-1) > 0))


# --- the bound-first minimum against the dense exact distances -----------------------------------


@pytest.mark.parametrize("name", ["panda", "paper"])
def test_fast_min_against_dense_float64(name, panda, paper, monkeypatch):
    """min_distance (certificates for the cylinder-cylinder and cylinder-box pairs of smallest
    bound, pruning by their least upper bound) and below_threshold against the minimum of the dense
    exact pair_distances in float64, on uniform random configurations (some penetrating) with
    random base poses and a NaN configuration: float32 never above the truth by more than the
    kernels' round-off and never further below it than the dense float32 minimum plus the
    certificate tolerance; float64 equal to the truth; the decisions those of the truth. The
    certificates settle configurations (the result differs from the uncertified float32 one)."""
    robot = panda if name == "panda" else paper
    n = 512
    q, poses = _uniform_with_poses(robot, name, n, seed=23)
    q[7, 1] = np.nan
    q32, p32 = q.astype(np.float32), poses.astype(np.float32)
    got = np.asarray(jc.min_distance(robot, q32, p32), np.float64)
    dense32 = np.asarray(jax.jit(check.pair_distances)(robot, q32, p32), np.float64).min(-1)
    with jax.enable_x64(True):
        q64, p64 = jnp.asarray(q), jnp.asarray(poses)
        ref = np.asarray(jax.jit(check.pair_distances)(robot, q64, p64)).min(-1)
        got64 = np.asarray(jc.min_distance(robot, q64, p64))
        bt64 = np.asarray(jc.below_threshold(robot, q64, 0.0, p64))
    bt = np.asarray(jc.below_threshold(robot, q32, 0.0, p32))
    assert np.isnan(got[7]) and np.isnan(got64[7]) and bt[7] and bt64[7]
    ok = np.ones(n, bool)
    ok[7] = False
    got, ref, dense32, got64, bt, bt64 = (x[ok] for x in (got, ref, dense32, got64, bt, bt64))
    assert np.any(ref < 0) and np.any(ref > 0.05)
    tol = check.certify_tolerance(np.float32)
    assert np.all(got <= ref + 1e-5), (got - ref).max()
    assert np.all(got >= ref - np.abs(dense32 - ref) - tol), (got - ref).min()
    np.testing.assert_allclose(got64, ref, rtol=0, atol=1e-8)  # the kernels' own arc search
    np.testing.assert_array_equal(bt64, ref < 0)
    clear = np.abs(ref) > 1e-4
    np.testing.assert_array_equal(bt[clear], ref[clear] < 0)
    # Without certificates the float32 minimum is that of the exact kernels: the certified one
    # differs from it in some configurations.
    monkeypatch.setattr(check, "CERTIFY_TOP", {})
    plain = np.asarray(
        jax.jit(lambda q, p: check._min_distance(robot, q, p))(q32, p32), np.float64
    )[ok]
    assert np.any(plain != got)
    assert np.all(plain <= ref + 1e-5) and np.all(plain >= ref - np.abs(dense32 - ref) - 1e-5)


def test_fast_min_gradient_on_the_panda_against_float64(panda):
    """The value and gradient of the summed float32 min_distance on the Panda (a cylinder-box
    pair is the closest in most configurations; certificates settle its value, its kernel gives
    the gradient) against float64's, at separated configurations with one closest pair, under
    random base poses (the batch shapes of the dense comparisons above, whose programs these
    calls share)."""
    q, poses = _uniform_with_poses(panda, "panda", 512, seed=29)
    q32, p32 = q.astype(np.float32), poses.astype(np.float32)
    v32 = np.asarray(jc.min_distance(panda, q32, p32), np.float64)
    g32 = np.asarray(_grad_sum_min_distance(panda, jnp.asarray(q32), p32), np.float64)
    with jax.enable_x64(True):
        q64, p64 = jnp.asarray(q), jnp.asarray(poses)
        d = np.sort(np.asarray(jax.jit(check.pair_distances)(panda, q64, p64)), -1)
        g64 = np.asarray(_grad_sum_min_distance(panda, q64, p64))
    assert np.all(np.abs(v32 - d[:, 0]) <= 1e-4)
    ok = (d[:, 0] > 1e-3) & (d[:, 1] > d[:, 0] + 1e-3)
    assert ok.sum() > 0.5 * len(q)
    err = np.linalg.norm(g32 - g64, axis=-1)
    rel = (err / np.maximum(np.linalg.norm(g64, axis=-1), 1e-2))[ok]
    assert np.percentile(rel, 90) < 1e-3 and rel.max() < 5e-2, np.percentile(rel, [90, 100])
    # min_distance_and_grad below CERTIFY_FROM configurations (no certificates: every pair's
    # candidate is recorded, cylinder-box ones included, and only the winner is differentiated).
    n = check.CERTIFY_FROM // 2
    v, g = jc.min_distance_and_grad(panda, q32[:n], p32[:n])
    assert np.all(np.abs(np.asarray(v, np.float64) - d[:n, 0]) <= 1e-4)
    err = np.linalg.norm(np.asarray(g, np.float64) - g64[:n], axis=-1)
    rel = (err / np.maximum(np.linalg.norm(g64[:n], axis=-1), 1e-2))[ok[:n]]
    assert np.percentile(rel, 90) < 1e-3 and rel.max() < 5e-2, np.percentile(rel, [90, 100])
