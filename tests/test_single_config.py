"""One configuration through the functional API (the real-time path of jaxcollide.realtime, with
the batched path for what it leaves open): every answer equal to the batched path's on the same
configuration (``q[None]``), on the paper arm and the Panda (URDF), for uniform configurations in
the joint limits, ones near their thresholds, NaN and inf, float32 and float64; the result's type
the batched path's; no trace or compile once warm."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollide as jc
from jaxcollide import realtime
from jaxcollide.monitor import count_compilations, pair_thresholds


@pytest.fixture(scope="module")
def panda():
    from test_realtime import load_panda

    return load_panda()


def _uniform(robot, n, seed, dtype=np.float32):
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, (n, robot.dof)).astype(dtype)


def _cases(robot, thr, n, seed, dtype=np.float32):
    """``n`` uniform configurations, then up to ``n`` whose least exact ``distance - threshold``
    is within 2 cm of 0 (either side), from a batch of uniform ones."""
    pool = _uniform(robot, 16 * n, seed, dtype)
    d = np.asarray(jc.self_collision(robot, pool).distances)
    margin = np.min(d - thr, axis=1)
    return pool[:n], pool[np.abs(margin) < 0.02][:n]


def _same_below(robot, qs, thr):
    """Every single-configuration answer equals the batched path's; returns how many the
    real-time path decided."""
    fast = 0
    thr_p = np.broadcast_to(np.asarray(thr, np.float64), (len(robot.pairs),))
    for q in qs:
        one = jc.below_threshold(robot, q, thr)
        assert isinstance(one, jax.Array) and one.shape == () and one.dtype == jnp.bool_
        want = jc.below_threshold(robot, q[None], thr)
        assert bool(one) == bool(want[0]), q
        fast += realtime.below_threshold_one(robot, q, thr_p) is not None
    return fast


@pytest.mark.parametrize("name", ["paper", "panda"])
def test_below_threshold_one_config(name, paper, request):
    robot = paper if name == "paper" else request.getfixturevalue("panda")
    thr = pair_thresholds(robot, 0.05 if name == "paper" else 0.01)
    uniform, near = _cases(robot, thr, 60, seed=21)
    assert len(near) >= 20
    fast = _same_below(robot, np.concatenate([uniform, near]), thr)
    assert fast >= 0.9 * (len(uniform) + len(near)), fast  # the real-time path decided most
    # Thresholds at the exact distance of a pair, a hair either side: inside the agreement band,
    # the batched path decides.
    q = uniform[0]
    d = np.asarray(jc.self_collision(robot, q).distances)
    k = int(np.argmin(d - thr))
    for eps in (-1e-5, 0.0, 1e-5, 1e-3, -1e-3):
        t = thr.copy()
        t[k] = max(d[k] + eps, 0.0)
        _same_below(robot, q[None], t)
    # A scalar threshold and zero thresholds (the offset-free program's decisions).
    _same_below(robot, uniform[:10], 0.02)
    _same_below(robot, uniform[:10], np.zeros(len(robot.pairs)))


def test_below_threshold_one_config_non_finite(paper):
    thr = pair_thresholds(paper, 0.05)
    q = _uniform(paper, 1, 3)[0]
    for bad in (np.nan, np.inf, -np.inf):
        for j in (0, 6):
            qb = q.copy()
            qb[j] = bad
            assert bool(jc.below_threshold(paper, qb, thr))  # fail-safe
            assert bool(jc.below_threshold(paper, qb[None], thr)[0])


def test_below_threshold_one_config_float64(paper, x64):
    thr = pair_thresholds(paper, 0.05)
    uniform, near = _cases(paper, thr, 25, seed=22, dtype=np.float64)
    qs = np.concatenate([uniform, near])
    assert jc.below_threshold(paper, qs[0], thr).shape == ()
    fast = _same_below(paper, qs, thr)
    assert fast >= 0.8 * len(qs), fast
    # float32 q with x64 on computes in float32, as the batched path does
    _same_below(paper, qs[:5].astype(np.float32), thr)


def test_below_threshold_one_config_does_not_retrace(paper):
    thr = pair_thresholds(paper, 0.05)
    qs = _uniform(paper, 40, 5)
    qs[0] = np.nan  # the batched path too
    for q in qs:  # every path these take, compiled
        jc.below_threshold(paper, q, thr)
    with count_compilations() as c:
        for q in qs:  # new arrays, the same values (no cache keyed on the array object)
            jc.below_threshold(paper, q.copy(), thr.copy())
    assert c.compiles == 0 and c.traces == 0


def _same_min(robot, qs):
    """Every single-configuration minimum equals the batched path's within the float32
    certificate tolerance (tests/test_check.py's contract against the dense report: at most the
    tolerance below, within round-off above); returns how many the real-time path gave."""
    from jaxcollide.check import CERTIFY_TOP, certify_tolerance

    fast, tol = 0, certify_tolerance(np.float32)
    for q in qs:
        one = jc.min_distance(robot, q)
        assert isinstance(one, jax.Array) and one.shape == () and one.dtype == jnp.float32
        want = float(jc.min_distance(robot, q[None])[0])
        diff = float(one) - want
        assert -(tol + 2e-6) <= diff <= 1e-5, (q, diff)
        fast += realtime.min_distance_one(robot, q, certify_tolerance, CERTIFY_TOP) is not None
    return fast


@pytest.mark.parametrize("name", ["paper", "panda"])
def test_min_distance_one_config(name, paper, request):
    robot = paper if name == "paper" else request.getfixturevalue("panda")
    thr = pair_thresholds(robot, 0.05 if name == "paper" else 0.01)
    uniform, near = _cases(robot, thr, 60, seed=23)
    fast = _same_min(robot, np.concatenate([uniform, near]))
    # most settle by certificates; penetrations mostly take the batched path
    assert fast >= (0.5 if name == "paper" else 0.3) * (len(uniform) + len(near)), fast
    dense = np.asarray(jc.self_collision(robot, uniform).min_distance)
    one = np.array([float(jc.min_distance(robot, q)) for q in uniform])
    assert np.all(one <= dense + 1e-5) and np.all(one >= dense - 1.2e-5)


def test_min_distance_one_config_non_finite_and_float64(paper):
    q = _uniform(paper, 1, 4)[0]
    for bad in (np.nan, np.inf):
        qb = q.copy()
        qb[2] = bad
        assert np.isnan(float(jc.min_distance(paper, qb)))
    with jax.enable_x64(True):
        qs = _uniform(paper, 8, 6, np.float64)
        for q in qs:
            one = jc.min_distance(paper, q)
            assert one.dtype == jnp.float64 and one.shape == ()
            np.testing.assert_allclose(float(one), float(jc.min_distance(paper, q[None])[0]),
                                       atol=1e-9, rtol=0)  # fmt: skip


def test_min_distance_one_config_does_not_retrace(paper):
    qs = _uniform(paper, 40, 7)
    qs[0] = np.nan  # the batched path too
    for q in qs:
        jc.min_distance(paper, q)
    with count_compilations() as c:
        for q in qs:
            jc.min_distance(paper, q.copy())
    assert c.compiles == 0 and c.traces == 0
