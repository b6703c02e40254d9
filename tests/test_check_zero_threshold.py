"""below_threshold at zero thresholds runs its own program (check._below_zero, no per-pair offset):
the same decisions, bit for bit, as the thresholds program, on a robot whose cylinder pairs take
the certificates and the bound-first loop. (The thresholds program is checked against the dense
distances in tests/test_check.py.)"""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollide as jc
from jaxcollide import check
from jaxcollide.kinematics import from_dh
from jaxcollide.robot import Body, Robot
from tests import small_robots


@pytest.fixture(scope="module")
def arm():
    """tests/test_check.py's cylinder arm (the same object: its compiled programs)."""
    return small_robots.cylinder_arm()


def test_zero_thresholds_decide_as_the_thresholds_program(arm):
    q = np.random.default_rng(3).uniform(-3, 3, (256, 3)).astype(np.float32)
    q[0] = np.nan
    zero = np.zeros(len(arm.pairs), np.float32)
    want = np.asarray(check.concrete_program(check._below_threshold, q)(arm, q, None, zero))
    assert want[0] and want.any() and not want.all()
    fast = check.concrete_program(check._below_zero, q)
    n = fast._cache_size()
    for thr in (0.0, -0.0, zero, jnp.asarray(zero)):
        np.testing.assert_array_equal(np.asarray(jc.below_threshold(arm, q, thr)), want)
    assert fast._cache_size() == n + 1  # every zero spelling took the offset-free program
    # Thresholds that are not all zero keep the thresholds program.
    thr = zero.copy()
    thr[1] = 0.05
    jc.below_threshold(arm, q, thr)
    assert fast._cache_size() == n + 1


def test_zero_thresholds_without_pairs():
    kin = from_dh([(0.0, 0.5, 0.0)], lower=[-3], upper=[3], velocity=[1])
    lone = Robot(kin, [Body("link1", "O1", jc.Cylinder([-0.5, 0, 0], [0, 0, 0], 0.05))])
    assert not lone.groups
    q = np.array([[0.1], [np.nan]], np.float32)
    np.testing.assert_array_equal(np.asarray(jc.below_threshold(lone, q, 0.0)), [False, True])
