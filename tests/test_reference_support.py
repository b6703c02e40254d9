"""Self-tests of the independent oracle in tests/reference/support.py, on cases computed on paper."""

import numpy as np
import pytest

from tests.reference.support import (
    RefShape,
    fibonacci_sphere,
    reference_closest_distance,
    reference_signed_distance,
    support,
)


def cyl(p0, p1, r):
    return RefShape("cylinder", p0=np.array(p0, float), p1=np.array(p1, float), radius=float(r))


def cap(p0, p1, r):
    return RefShape("capsule", p0=np.array(p0, float), p1=np.array(p1, float), radius=float(r))


def sph(c, r):
    return RefShape("sphere", center=np.array(c, float), radius=float(r))


def box(c, R, e):
    return RefShape("box", center=np.array(c, float), rotation=np.array(R, float), half_extents=e)


def rot_z(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


# (A, B, signed distance worked out by hand, unit normal from A to B or None where not unique)
PAPER_CASES = {
    # coaxial, end face against end face: gap between the planes z = 1 and z = 1.3.
    "coaxial_gap": (
        cyl([0, 0, 0], [0, 0, 1], 0.2),
        cyl([0, 0, 1.3], [0, 0, 2], 0.5),
        0.3,
        [0, 0, 1],
    ),
    # coaxial overlap of 0.1 along z; sideways escape would cost 0.7, so the depth is 0.1.
    "coaxial_pen": (
        cyl([0, 0, 0], [0, 0, 1], 0.2),
        cyl([0, 0, 0.9], [0, 0, 2], 0.5),
        -0.1,
        [0, 0, 1],
    ),
    # parallel axes side by side, overlapping along the axis: 0.5 - 0.2 - 0.2.
    "side_by_side": (
        cyl([0, 0, 0], [0, 0, 1], 0.2),
        cyl([0.5, 0, 0.3], [0.5, 0, 2], 0.2),
        0.1,
        [1, 0, 0],
    ),
    # parallel, side by side, penetrating by 0.05 sideways (axial escape costs 0.7).
    "side_by_side_pen": (
        cyl([0, 0, 0], [0, 0, 1], 0.2),
        cyl([0.35, 0, 0.3], [0.35, 0, 2], 0.2),
        -0.05,
        [1, 0, 0],
    ),
    # parallel, offset laterally (rho = 0.6) and axially (gap g = 0.3): rim against rim.
    "rim_rim": (
        cyl([0, 0, 0], [0, 0, 1], 0.2),
        cyl([0.6, 0, 1.3], [0.6, 0, 2], 0.1),
        float(np.hypot(0.6 - 0.2 - 0.1, 0.3)),
        np.array([0.3, 0, 0.3]) / np.hypot(0.3, 0.3),
    ),
    # T shape: B's end face (plane x = 0.5) against A's side (x = 0.2).
    "t_end_face_side": (
        cyl([0, 0, 0], [0, 0, 1], 0.2),
        cyl([0.5, 0, 0.5], [1.5, 0, 0.5], 0.1),
        0.3,
        [1, 0, 0],
    ),
    # perpendicular skew axes, side against side: 0.5 - 0.1 - 0.15.
    "skew_side_side": (
        cyl([-1, 0, 0], [1, 0, 0], 0.1),
        cyl([0, -1, 0.5], [0, 1, 0.5], 0.15),
        0.25,
        [0, 0, 1],
    ),
    "touching": (
        cyl([-1, 0, 0], [1, 0, 0], 0.1),
        cyl([0, -1, 0.25], [0, 1, 0.25], 0.15),
        0.0,
        [0, 0, 1],
    ),
    # perpendicular axes crossing at the origin (deep T): escape along z costs 0.1 + 0.15.
    "crossing_deep": (
        cyl([-1, 0, 0], [1, 0, 0], 0.1),
        cyl([0, -1, 0], [0, 1, 0], 0.15),
        -0.25,
        None,
    ),
    "sphere_box_face": (sph([0, 0, 2], 0.5), box([0, 0, 0], np.eye(3), [1, 1, 1]), 0.5, [0, 0, -1]),
    "capsule_capsule_pen": (
        cap([0, 0, 0], [0, 0, 1], 0.3),
        cap([0.4, 0, 0], [0.4, 0, 1], 0.3),
        -0.2,
        [1, 0, 0],
    ),
    # B rotated 45 degrees about z: its vertical edge at x = 3 - sqrt(2) faces A's face x = 1.
    "box_box_rotated": (
        box([0, 0, 0], np.eye(3), [1, 1, 1]),
        box([3, 0, 0], rot_z(np.pi / 4), [1, 1, 1]),
        2 - np.sqrt(2),
        [1, 0, 0],
    ),
}


@pytest.mark.parametrize("name", sorted(PAPER_CASES))
def test_oracle_on_paper_cases(name):
    A, B, want, normal = PAPER_CASES[name]
    sd, n = reference_signed_distance(A, B, return_normal=True)
    assert abs(sd - want) < 1e-9
    if normal is not None:
        np.testing.assert_allclose(n, normal, atol=1e-6)
    if want > 0:
        assert abs(reference_closest_distance(A, B) - want) < 1e-9


def test_support_formulas_match_brute_force_vertices():
    """h_S(n) against the max over many sampled surface points (the disc rim and end points)."""
    rng = np.random.default_rng(0)
    A = cyl([0.1, -0.2, 0.3], [0.5, 0.7, -0.4], 0.3)
    a, c = A.axis, A.c
    u = np.cross(a, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    th = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    rim = c + A.radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)
    pts = np.concatenate([rim + A.half_length * a, rim - A.half_length * a])
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(support(A, n), (pts @ n.T).max(axis=0), atol=1e-7)


def test_fibonacci_sphere_is_unit_and_spread():
    d = fibonacci_sphere(2000)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert abs(d.mean(axis=0)).max() < 1e-3


def test_two_oracles_sandwich_random_separated_cylinders():
    """The support form errs low, the closest-point form errs high; on separated pairs they agree."""
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 12:
        A = cyl(rng.normal(size=3), rng.normal(size=3), rng.uniform(0.02, 0.4))
        B = cyl(rng.normal(size=3), rng.normal(size=3), rng.uniform(0.02, 0.4))
        sd = reference_signed_distance(A, B)
        if sd < 1e-3:
            continue
        cd = reference_closest_distance(A, B)
        assert sd <= cd + 1e-12
        assert cd - sd < 1e-9
        checked += 1
