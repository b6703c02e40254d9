"""The compiled host step (jaxcollide.realtime_host): its certified bounds hold against the exact
kernels in float64 on the paper arm, the Panda (cylinders and boxes) and a prismatic arm with world
bodies and a moving base; refined to a tolerance they meet the exact distance; its decisions are
those of the exact distances; non-finite input aborts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollide import realtime, realtime_host
from jaxcollide.check import pair_distances
from jaxcollide.world import World
from tests.test_realtime import _random, _slider


def _exact_shape_pairs(robot, qs, bases=None):
    """``(N, S)`` exact signed distance of every shape pair (the float64 kernels)."""

    def f(q, b):
        w = World(robot, q, b)
        return jnp.concatenate([w.group_distances(g) for g in robot.groups])

    if bases is None:
        return np.asarray(jax.jit(jax.vmap(lambda q: f(q, None)))(jnp.asarray(qs)))
    return np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(qs), jnp.asarray(bases)))


def _host_bounds(robot, qs, bases=None, tol=None, thr=None, minimum=False):
    hs = realtime_host.host_step(robot)
    los, ups = [], []
    for i, q in enumerate(qs):
        lo, up, _ = hs.bounds(q, None if bases is None else bases[i], thr, tol=tol, minimum=minimum)
        los.append(lo)
        ups.append(up)
    return np.array(los), np.array(ups)


# The float64 kernels' own error is far below this (tests/test_cylinder.py: 1e-6 m floors); the
# bounds' slack is a few ulps.
TOL = 1e-7


@pytest.mark.parametrize("name", ["paper", "panda"])
def test_bounds_hold_and_converge(name, paper, panda, x64):
    robot = paper if name == "paper" else panda
    qs = _random(robot, 256, 11).astype(np.float64)
    exact = _exact_shape_pairs(robot, qs)
    # deciding against thresholds: cheap bounds, refined only where they straddle
    thr = np.full(len(robot.pairs), 0.05)
    lo, up = _host_bounds(robot, qs, thr=thr)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(up))
    assert np.all(lo <= exact + TOL), float(np.max(lo - exact))
    assert np.all(exact <= up + TOL), float(np.max(exact - up))
    # refined to 1e-9 m: the exact distance wherever the pair is separated
    lo, up = _host_bounds(robot, qs, tol=1e-9)
    assert np.all(lo <= exact + TOL) and np.all(exact <= up + TOL)
    sep = exact > 1e-3
    assert np.mean(up[sep] - lo[sep] <= 1e-9) > 0.97, np.mean(up[sep] - lo[sep] <= 1e-9)
    # refined where a pair may be the closest: the minimum to 1e-9 m where it is separated
    lo, up = _host_bounds(robot, qs, tol=1e-9, minimum=True)
    assert np.all(lo <= exact + TOL) and np.all(exact <= up + TOL)
    dmin, lmin, umin = exact.min(axis=1), lo.min(axis=1), up.min(axis=1)
    sep = dmin > 1e-3
    done = umin - lmin <= 1e-9
    assert np.mean(done[sep]) > 0.97
    assert np.all(np.abs(lmin[done] - dmin[done]) < TOL)


def test_bounds_with_world_bodies_and_a_moving_base(x64):
    robot = _slider()
    rng = np.random.default_rng(5)
    xs = rng.uniform(-2, 2, (64, 1))
    quat = rng.normal(size=(64, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    bases = np.concatenate([rng.uniform(-1, 1, (64, 3)), quat], axis=1)
    exact = _exact_shape_pairs(robot, xs, bases)
    for tol in (None, 1e-9):
        lo, up = _host_bounds(robot, xs, bases, tol=tol)
        assert np.all(lo <= exact + TOL) and np.all(exact <= up + TOL)
    # the same base as a (4, 4) matrix
    from jaxcollide.kinematics import pose_to_matrix

    Ts = np.asarray(pose_to_matrix(jnp.asarray(bases)))
    lo4, up4 = _host_bounds(robot, xs, Ts, tol=1e-9)
    np.testing.assert_allclose(lo4, lo, atol=1e-12)
    np.testing.assert_allclose(up4, up, atol=1e-12)
    # hand-checkable: base at the identity, x = 0, the post 0.85 m away side by side
    lo, up = _host_bounds(robot, np.zeros((1, 1)), tol=1e-12)
    d = np.asarray(pair_distances(robot, jnp.zeros((1, 1))))[0]
    k = robot.pair_names.index(("slide", "post"))
    assert d[k] == pytest.approx(0.85, abs=1e-9)
    owner = robot.shape_pair_owner
    assert lo[0, owner == k].min() == pytest.approx(0.85, abs=1e-9)
    assert up[0, owner == k].min() == pytest.approx(0.85, abs=1e-9)


def test_decisions_against_the_exact_distances(paper, panda):
    import jaxcollide as jc

    for robot, seed in ((paper, 21), (panda, 22)):
        # 128 configurations: the batched program tests/test_single_config.py compiles too
        qs = _random(robot, 128, seed)
        P = len(robot.pairs)
        thr = np.linspace(0.005, 0.15, P)
        hs = realtime_host.host_step(robot)
        d = np.asarray(jc.self_collision(robot, qs).distances, np.float64)
        decided = 0
        for q, dq in zip(qs, d, strict=True):
            v = realtime.read(hs.decide(q, None, thr), P)
            if v.how == realtime.OPEN:
                continue
            decided += 1
            lo, up = v.lower + thr[v.pair], v.upper + thr[v.pair]
            assert lo <= dq[v.pair] + 1e-4 and dq[v.pair] <= up + 1e-4  # float32 kernels: 1e-4 m
            if np.min(np.abs(dq - thr)) > 1e-4:
                assert v.abort == bool(np.any(dq < thr))
        assert decided >= 0.97 * len(qs)


def test_non_finite_aborts(paper):
    hs = realtime_host.host_step(paper)
    P = len(paper.pairs)
    thr = np.full(P, 0.01)
    q = np.zeros(7)
    assert realtime.read(hs.decide(q, None, thr), P).how in (realtime.SAFE, realtime.ABORT)
    for bad in (np.nan, np.inf, -np.inf):
        q2 = q.copy()
        q2[3] = bad
        v = realtime.read(hs.decide(q2, None, thr), P)
        assert v.how == realtime.NON_FINITE and v.abort
    b = np.array([0, 0, np.nan, 1, 0, 0, 0.0])
    v = realtime.read(hs.decide(q, b, thr), P)
    assert v.how == realtime.NON_FINITE and v.abort
