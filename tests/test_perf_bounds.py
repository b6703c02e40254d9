"""The separating-axis lower bound that speeds up ``min_distance`` (check._cylinder_sat_lower_bound).

It must never exceed the true signed distance (else ``min_distance`` could skip the closest pair):
checked in float64 against the independent support-function oracle (tests/reference/support.py) on
random arm-scale cylinder pairs, separated and penetrating, and on hand-made cases where the bound
is exact (coaxial end faces; parallel side by side) or must stay below (a T shape).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollide import Cylinder
from jaxcollide.check import _cylinder_sat_lower_bound, _segment_lower_bound
from tests.reference.support import reference_signed_distance


def _soa(p0, p1, r):
    p0, p1 = jnp.asarray(p0, jnp.float64), jnp.asarray(p1, jnp.float64)
    return [p0[:, c] for c in range(3)], [p1[:, c] for c in range(3)], jnp.asarray(r, jnp.float64)


def _pairs(n, seed):
    rng = np.random.default_rng(seed)

    def one(spread):
        c = rng.uniform(-spread, spread, (n, 3))
        u = rng.standard_normal((n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        h = 0.5 * rng.uniform(0.05, 3.0, (n, 1))
        return c - h * u, c + h * u, rng.uniform(0.02, 0.5, n)

    return one(1.0), one(1.0)


def test_sat_bound_never_above_the_oracle(x64):
    (p0a, p1a, ra), (p0b, p1b, rb) = _pairs(40, seed=5)
    bound = np.asarray(_cylinder_sat_lower_bound(_soa(p0a, p1a, ra), _soa(p0b, p1b, rb)))
    capsule = np.asarray(_segment_lower_bound(_soa(p0a, p1a, ra), _soa(p0b, p1b, rb)))
    truth = np.array(
        [
            reference_signed_distance(
                Cylinder(p0a[i], p1a[i], ra[i]), Cylinder(p0b[i], p1b[i], rb[i])
            )
            for i in range(len(ra))
        ]
    )
    assert np.any(truth < 0) and np.any(truth > 0)  # both regimes covered
    assert np.all(bound <= truth + 1e-9), np.max(bound - truth)
    assert np.all(capsule <= truth + 1e-9)
    # It is a useful bound: tighter than the capsule bound on some pairs.
    assert np.any(bound > capsule + 1e-3)


@pytest.mark.parametrize(
    "a, b, want",
    [
        # coaxial, end face against end face, gap 0.5: exact
        (([0, 0, 0], [0, 0, 1], 0.3), ([0, 0, 1.5], [0, 0, 2.5], 0.2), 0.5),
        # parallel, side by side, gap 1 - 0.3 - 0.2: exact (cross direction undefined)
        (([0, 0, 0], [0, 0, 1], 0.3), ([1, 0, 0], [1, 0, 1], 0.2), 0.5),
    ],
)
def test_sat_bound_exact_cases(x64, a, b, want):
    A = _soa([a[0]], [a[1]], [a[2]])
    B = _soa([b[0]], [b[1]], [b[2]])
    got = float(_cylinder_sat_lower_bound(A, B)[0])
    assert got == pytest.approx(want, abs=1e-9)


def test_sat_bound_t_shape_stays_below(x64):
    # The end face of B (radius 0.2) faces the side of A (radius 0.3) 0.5 m from A's axis: the
    # truth is 0.2; every candidate direction gives at most that.
    A = _soa([[0, 0, -1]], [[0, 0, 1]], [0.3])
    B = _soa([[0.5, 0, 0]], [[1.5, 0, 0]], [0.2])
    got = float(_cylinder_sat_lower_bound(A, B)[0])
    assert got <= 0.2 + 1e-12
    assert got == pytest.approx(0.2, abs=1e-9)  # n = b (B's end-face normal) is exact here
