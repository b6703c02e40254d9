"""One configuration through ``below_threshold`` (the real-time path of jaxcollide.realtime, with
the batched path for what it leaves open): every answer equal to the batched path's on the same
configurations, on the paper arm, a small URDF robot (cylinders, boxes, a sphere) and the Panda
(URDF), for uniform configurations in the joint limits, ones near a threshold (down to a hair
either side), float32 and float64; NaN and inf abort; the result's type the batched path's; no
trace or compile once warm.

The batched reference runs on one padded batch of :data:`BATCH` configurations (one program per
robot and dtype serves every comparison)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollide as jc
from jaxcollide import realtime
from jaxcollide.monitor import count_compilations, pair_thresholds
from jaxcollide.urdf import from_urdf

BATCH = 128

SMALL = """<robot name="small">
  <link name="base">
    <collision><origin xyz="0 0 0.1"/><geometry><box size="0.4 0.3 0.2"/></geometry></collision>
  </link>
  <link name="l1">
    <collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.06" length="0.5"/></geometry>
    </collision>
  </link>
  <link name="l2">
    <collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.05" length="0.4"/></geometry>
    </collision>
    <collision><origin xyz="0 0 0.45"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="l3">
    <collision><origin xyz="0 0 0.1"/><geometry><box size="0.08 0.12 0.2"/></geometry></collision>
    <collision><origin xyz="0 0 0.3"/><geometry><cylinder radius="0.04" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/>
  </joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 1 0"/><limit lower="-2.8" upper="2.8" velocity="1" effort="1"/>
  </joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 1 0"/><limit lower="-2.8" upper="2.8" velocity="1" effort="1"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    path = tmp_path_factory.mktemp("single") / "small.urdf"
    path.write_text(SMALL)
    robot = from_urdf(path)
    kinds = {(g.kind_a, g.kind_b) for g in robot.groups}
    assert ("cylinder", "cylinder") in kinds and any("box" in k for k in kinds), kinds
    return robot


def _uniform(robot, n, seed, dtype=np.float32):
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, (n, robot.dof)).astype(dtype)


def _batched_below(robot, qs, thr):
    """The batched path's decisions of ``qs (n <= BATCH, dof)``, on the padded batch."""
    pad = np.concatenate([qs, np.repeat(qs[:1], BATCH - len(qs), 0)])
    return np.asarray(jc.below_threshold(robot, pad, thr))[: len(qs)]


def _near(robot, thr, seed, dtype=np.float32):
    """Configurations along a joint-space line from a safe configuration into an aborting one,
    packed about the first abort (spaced some 1e-4 of the line apart: some within the agreement
    band of a threshold, either side)."""
    qs = _uniform(robot, BATCH, seed, dtype)
    below = _batched_below(robot, qs, thr)
    assert below.any() and not below.all()
    a, b = qs[np.argmin(below)], qs[np.argmax(below)]
    lo, hi = 0.0, 1.0  # bisect the line's first abort (below at hi, not at lo)
    for _ in range(2):
        s = np.linspace(lo, hi, BATCH)
        line = ((1 - s[:, None]) * a + s[:, None] * b).astype(dtype)
        hit = _batched_below(robot, line, thr)
        k = int(np.argmax(hit)) if hit.any() else BATCH - 1
        lo, hi = s[max(k - 1, 0)], s[k]
    s = lo + (hi - lo) * np.linspace(-20, 21, 60)
    return ((1 - s[:, None]) * a + s[:, None] * b).astype(dtype)


def _same_below(robot, qs, thr):
    """Every single-configuration answer equals the batched path's; returns how many the
    real-time path decided."""
    thr_p = np.broadcast_to(np.asarray(thr, np.float64), (len(robot.pairs),))
    # The reference takes the thresholds per pair (a scalar broadcast): one batched program per
    # robot and dtype serves every comparison.
    want = _batched_below(robot, qs, thr_p)
    fast = 0
    for q, w in zip(qs, want, strict=True):
        one = jc.below_threshold(robot, q, thr)
        assert isinstance(one, jax.Array) and one.shape == () and one.dtype == jnp.bool_
        assert bool(one) == bool(w), q
        fast += realtime.below_threshold_one(robot, q, thr_p) is not None
    return fast


def _check_robot(robot, thr, seed):
    uniform, near = _uniform(robot, 60, seed), _near(robot, thr, seed + 1)
    qs = np.concatenate([uniform, near])
    fast = _same_below(robot, qs, thr)
    assert fast >= 0.7 * len(qs), fast  # the real-time path decided most
    assert fast < len(qs)  # and some close calls went to the batched path
    # A scalar threshold
    _same_below(robot, uniform[:10], 0.02)
    # NaN and inf anywhere: an abort (fail-safe, as documented), also in a joint that moves no
    # checked shape but about its own axis (the paper arm's last)
    safe = uniform[~_batched_below(robot, uniform, thr)][:1]
    bad = np.repeat(safe, 4, 0)
    bad[0, 0], bad[1, -1], bad[2, 0], bad[3, -1] = np.nan, np.inf, -np.inf, np.nan
    for q in bad:
        assert bool(jc.below_threshold(robot, q, thr))


def test_single_config_paper(paper):
    _check_robot(paper, pair_thresholds(paper, 0.05), seed=21)


def test_single_config_small_urdf(small):
    _check_robot(small, pair_thresholds(small, 0.05), seed=31)


def test_single_config_panda(panda):
    _check_robot(panda, pair_thresholds(panda, 0.01), seed=41)


def test_single_config_float64(paper, x64):
    thr = pair_thresholds(paper, 0.05)
    qs = np.concatenate([_uniform(paper, 30, 22, np.float64), _near(paper, thr, 23, np.float64)])
    assert jc.below_threshold(paper, qs[0], thr).dtype == jnp.bool_
    fast = _same_below(paper, qs, thr)
    assert fast >= 0.8 * len(qs), fast
    # float32 q with x64 on computes in float32, as the batched path does
    assert jc.below_threshold(paper, qs[0].astype(np.float32), thr).shape == ()


def test_single_config_does_not_retrace(paper):
    thr = pair_thresholds(paper, 0.05)
    qs = _uniform(paper, 40, 5)
    qs[0] = np.nan  # the batched path too
    for q in qs:  # every path these take, compiled
        jc.below_threshold(paper, q, thr)
    with count_compilations() as c:
        for q in qs:  # new arrays, the same values (no cache keyed on the array object)
            jc.below_threshold(paper, q.copy(), thr.copy())
    assert c.compiles == 0 and c.traces == 0


def _check_distances(robot, qs, tol):
    """min_distance and self_collision of one configuration against the batched self_collision
    (one padded batch): the same values within ``tol`` (the batched float32 kernels' error; the
    single path's certified bounds are within 1e-9 m), never above them by more, the same closest
    pair where it is clear, the same verdicts and types. Returns how many the host path answered."""
    pad = np.concatenate([qs, np.repeat(qs[:1], BATCH - len(qs), 0)])
    ref = jc.self_collision(robot, pad)
    d_ref = np.asarray(ref.distances)[: len(qs)]
    own = 0
    for k, q in enumerate(qs):
        m = jc.min_distance(robot, q)
        r = jc.self_collision(robot, q)
        assert isinstance(m, jax.Array) and m.shape == () and m.dtype == ref.min_distance.dtype
        assert r.distances.shape == d_ref[k].shape and r.distances.dtype == ref.distances.dtype
        if not np.isfinite(q).all():
            assert np.isnan(float(m)) and bool(r.in_collision)
            continue
        np.testing.assert_allclose(float(m), d_ref[k].min(), atol=tol)
        np.testing.assert_allclose(np.asarray(r.distances), d_ref[k], atol=tol)
        assert float(r.min_distance) == pytest.approx(float(np.min(r.distances)))
        assert bool(r.in_collision) == bool(ref.in_collision[k]) or abs(d_ref[k].min()) < tol
        assert bool(r.within_limits) == bool(ref.within_limits[k])
        gap = np.sort(d_ref[k])[:2]
        if gap[1] - gap[0] > 2 * tol:
            assert int(r.closest_pair) == int(ref.closest_pair[k])
        own += realtime.min_distance_one(robot, q) is not None
    return own


@pytest.mark.parametrize("name", ["paper", "panda"])
def test_single_config_distances(name, paper, panda):
    robot = paper if name == "paper" else panda
    qs = _uniform(robot, 40, 51)
    qs[-1, 0] = np.nan  # NaN in: NaN out, in collision (the batched path answers)
    own = _check_distances(robot, qs, 1e-4)
    assert own >= 0.6 * len(qs), own  # the host path answered most (penetrating ones: batched)
