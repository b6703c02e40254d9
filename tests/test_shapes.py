"""Shape construction, validation and rigid transforms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollide import Box, Capsule, Cylinder, Sphere


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_cylinder_derived_fields():
    c = Cylinder([0, 0, 0], [0, 0, 2], 0.5)
    np.testing.assert_allclose(c.center, [0, 0, 1])
    np.testing.assert_allclose(c.axis, [0, 0, 1])
    np.testing.assert_allclose(c.length, 2.0)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: Cylinder([0, 0, 0], [0, 0, 1], 0.0), "radius"),
        (lambda: Cylinder([0, 0, 0], [0, 0, 1], -1.0), "radius"),
        (lambda: Capsule([0, 0, 0], [0, 0, 0], 0.1), "p0/p1"),
        (lambda: Cylinder([0, 0], [0, 0, 1], 0.1), "p0"),
        (lambda: Sphere([0, 0, 0], 0.0), "radius"),
        (lambda: Sphere([[0, 0, 0, 0]], 1.0), "center"),
        (lambda: Box([0, 0, 0], np.eye(3), [1, 0, 1]), "half_extents"),
        (lambda: Box([0, 0, 0], 2 * np.eye(3), [1, 1, 1]), "rotation"),
        (lambda: Box([0, 0, 0], np.diag([1.0, 1.0, -1.0]), [1, 1, 1]), "rotation"),
        (lambda: Box([0, 0, 0], np.eye(2), [1, 1, 1]), "rotation"),
    ],
)
def test_bad_input_names_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_nan_is_let_through():
    s = Sphere([np.nan, 0, 0], 1.0)
    assert np.isnan(np.asarray(s.center)).any()


def test_transform_moves_points_and_rotations():
    T = np.eye(4)
    T[:3, :3] = _rot_z(np.pi / 2)
    T[:3, 3] = [1, 2, 3]
    c = Cylinder([1, 0, 0], [1, 0, 1], 0.1).transform(T)
    np.testing.assert_allclose(c.p0, [1, 3, 3], atol=1e-6)
    np.testing.assert_allclose(c.p1, [1, 3, 4], atol=1e-6)
    b = Box([1, 0, 0], np.eye(3), [1, 2, 3]).transform(T)
    np.testing.assert_allclose(b.rotation, _rot_z(np.pi / 2), atol=1e-6)
    np.testing.assert_allclose(b.center, [1, 3, 3], atol=1e-6)


def test_shapes_are_pytrees_with_batch_axes():
    p0 = jnp.zeros((5, 3))
    p1 = p0.at[:, 2].set(jnp.arange(1.0, 6.0))
    c = Cylinder(p0, p1, jnp.full((5,), 0.1))
    assert c.batch_shape == (5,)
    lengths = jax.jit(jax.vmap(lambda c: c.length))(c)
    np.testing.assert_allclose(lengths, np.arange(1.0, 6.0))
    leaves, tree = jax.tree_util.tree_flatten(c)
    assert len(leaves) == 3
    assert type(jax.tree_util.tree_unflatten(tree, leaves)) is Cylinder
