"""Convex primitives: Cylinder, Capsule, Sphere and Box.

Every shape is a frozen pytree of arrays. Fields may carry the same leading batch axes
(``(..., 3)`` points, ``(...,)`` radii, ``(..., 3, 3)`` rotations); the distance functions broadcast
over them. Units are metres. A rotation matrix maps local to world coordinates: its columns are the
shape's local axes expressed in the world frame.

Construction validates concrete values (wrong trailing shape, non-positive radius or half-extent,
zero-length axis, non-orthonormal rotation) and raises ``ValueError`` naming the field. Values that
are JAX tracers (inside ``jit``/``vmap``/``grad``) are not inspected. NaN is allowed through on
purpose: NaN in gives NaN out, and the monitor treats any non-finite distance as an abort.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array

# Rotations must be orthonormal to this tolerance (float32 round-off of a 4x4 product is ~1e-6).
_ORTHO_TOL = 1e-4
# A cylinder or capsule axis shorter than this is treated as degenerate (metres).
_MIN_LENGTH = 1e-9


def _is_concrete(x: Any) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _as_array(name: str, cls: str, x: Any) -> Any:
    if isinstance(x, jax.core.Tracer):
        return x
    if isinstance(x, (np.ndarray, jax.Array)):
        if not np.issubdtype(x.dtype, np.floating):
            x = jnp.asarray(x, dtype=jnp.result_type(float))
        return jnp.asarray(x)
    try:
        return jnp.asarray(np.asarray(x, dtype=np.float64), dtype=jnp.result_type(float))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{cls}.{name}: expected an array of numbers, got {x!r}") from err


def _check_trailing(cls: str, name: str, x: Any, trailing: tuple[int, ...]) -> None:
    shape = tuple(np.shape(x))
    n = len(trailing)
    if len(shape) < n or shape[len(shape) - n :] != trailing:
        want = "(..., " + ", ".join(map(str, trailing)) + ")"
        raise ValueError(f"{cls}.{name}: expected shape {want}, got {shape}")


def _check_positive(cls: str, name: str, x: Any) -> None:
    if _is_concrete(x):
        v = np.asarray(x)
        if np.any(v <= 0):  # NaN compares False and passes: NaN in, NaN out.
            raise ValueError(f"{cls}.{name}: must be > 0, got min {np.nanmin(v)!r}")


def _check_length(cls: str, p0: Any, p1: Any) -> None:
    if _is_concrete(p0) and _is_concrete(p1):
        length = np.linalg.norm(np.asarray(p1, np.float64) - np.asarray(p0, np.float64), axis=-1)
        if np.any(length < _MIN_LENGTH):
            raise ValueError(f"{cls}.p0/p1: zero-length axis (|p1 - p0| = {np.nanmin(length)!r})")


def _check_rotation(cls: str, name: str, R: Any) -> None:
    if _is_concrete(R):
        r = np.asarray(R, np.float64)
        err = np.abs(np.swapaxes(r, -1, -2) @ r - np.eye(3))
        err = np.where(np.isnan(err), 0.0, err)
        det = np.linalg.det(np.where(np.isnan(r), 0.0, r) if r.size else r)
        if np.any(err > _ORTHO_TOL) or np.any((det < 0) & ~np.isnan(r).any(axis=(-1, -2))):
            raise ValueError(f"{cls}.{name}: not a rotation (R^T R != I or det(R) < 0)")


def _rigid(T: Any) -> tuple[Array, Array]:
    T = jnp.asarray(T)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"transform: expected shape (..., 4, 4), got {T.shape}")
    return T[..., :3, :3], T[..., :3, 3]


def _apply(T: Any, p: Array) -> Array:
    R, t = _rigid(T)
    return jnp.einsum("...ij,...j->...i", R, p) + t


class _Shape:
    """Common pytree plumbing: ``_fields`` lists the array fields in order."""

    _fields: ClassVar[tuple[str, ...]] = ()
    kind: ClassVar[str] = ""

    def tree_flatten(self):
        return tuple(getattr(self, f) for f in self._fields), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        # Bypass __init__: JAX rebuilds pytrees with tracers or placeholder objects.
        obj = object.__new__(cls)
        for f, c in zip(cls._fields, children, strict=True):
            object.__setattr__(obj, f, c)
        return obj

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is frozen")

    def _set(self, **kw):
        for k, v in kw.items():
            object.__setattr__(self, k, v)

    def __repr__(self) -> str:
        parts = ", ".join(f"{f}={getattr(self, f)!r}" for f in self._fields)
        return f"{type(self).__name__}({parts})"

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Broadcast leading batch shape of the fields."""
        raise NotImplementedError


@jax.tree_util.register_pytree_node_class
class Cylinder(_Shape):
    """Flat-capped solid cylinder.

    Args:
      p0: ``(..., 3)`` centre of one end face (the paper's X_i).
      p1: ``(..., 3)`` centre of the other end face (the paper's S_i).
      radius: ``(...,)`` radius R_i > 0.

    The axis ``e_i = (p1 - p0) / |p1 - p0|`` and the centre ``P_i = (p0 + p1) / 2`` follow (eq. 1).
    """

    _fields = ("p0", "p1", "radius")
    kind = "cylinder"
    p0: Array
    p1: Array
    radius: Array

    def __init__(self, p0, p1, radius):
        name = type(self).__name__
        p0 = _as_array("p0", name, p0)
        p1 = _as_array("p1", name, p1)
        radius = _as_array("radius", name, radius)
        _check_trailing(name, "p0", p0, (3,))
        _check_trailing(name, "p1", p1, (3,))
        _check_positive(name, "radius", radius)
        _check_length(name, p0, p1)
        self._set(p0=p0, p1=p1, radius=radius)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return jnp.broadcast_shapes(self.p0.shape[:-1], self.p1.shape[:-1], jnp.shape(self.radius))

    @property
    def center(self) -> Array:
        """``(..., 3)`` midpoint of the axis (the paper's P_i)."""
        return 0.5 * (self.p0 + self.p1)

    @property
    def length(self) -> Array:
        """``(...,)`` distance between the two end-face centres."""
        return jnp.linalg.norm(self.p1 - self.p0, axis=-1)

    @property
    def axis(self) -> Array:
        """``(..., 3)`` unit axis from p0 to p1 (the paper's e_i)."""
        d = self.p1 - self.p0
        return d / jnp.linalg.norm(d, axis=-1, keepdims=True)

    def transform(self, T_world_local) -> Cylinder:
        """Return this shape moved by the rigid transform ``T_world_local`` (``(..., 4, 4)``)."""
        return type(self)(
            _apply(T_world_local, self.p0), _apply(T_world_local, self.p1), self.radius
        )


@jax.tree_util.register_pytree_node_class
class Capsule(Cylinder):
    """Capsule: the points within ``radius`` of the segment ``p0``–``p1`` (a cylinder with
    hemispherical caps). Fields and shapes as for :class:`Cylinder`."""

    kind = "capsule"


@jax.tree_util.register_pytree_node_class
class Sphere(_Shape):
    """Solid sphere.

    Args:
      center: ``(..., 3)`` centre.
      radius: ``(...,)`` radius > 0.
    """

    _fields = ("center", "radius")
    kind = "sphere"
    center: Array
    radius: Array

    def __init__(self, center, radius):
        center = _as_array("center", "Sphere", center)
        radius = _as_array("radius", "Sphere", radius)
        _check_trailing("Sphere", "center", center, (3,))
        _check_positive("Sphere", "radius", radius)
        self._set(center=center, radius=radius)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return jnp.broadcast_shapes(self.center.shape[:-1], jnp.shape(self.radius))

    def transform(self, T_world_local) -> Sphere:
        """Return this sphere moved by the rigid transform ``T_world_local`` (``(..., 4, 4)``)."""
        return Sphere(_apply(T_world_local, self.center), self.radius)


@jax.tree_util.register_pytree_node_class
class Box(_Shape):
    """Solid cuboid (the paper's cuboid).

    Args:
      center: ``(..., 3)`` centre in the world.
      rotation: ``(..., 3, 3)`` rotation whose columns are the box's local axes in the world.
      half_extents: ``(..., 3)`` half side lengths along the local axes, each > 0.
    """

    _fields = ("center", "rotation", "half_extents")
    kind = "box"
    center: Array
    rotation: Array
    half_extents: Array

    def __init__(self, center, rotation=None, half_extents=None):
        center = _as_array("center", "Box", center)
        if rotation is None:
            rotation = jnp.broadcast_to(
                jnp.eye(3, dtype=center.dtype), (*jnp.shape(center)[:-1], 3, 3)
            )
        rotation = _as_array("rotation", "Box", rotation)
        if half_extents is None:
            raise ValueError("Box.half_extents: required")
        half_extents = _as_array("half_extents", "Box", half_extents)
        _check_trailing("Box", "center", center, (3,))
        _check_trailing("Box", "rotation", rotation, (3, 3))
        _check_trailing("Box", "half_extents", half_extents, (3,))
        _check_positive("Box", "half_extents", half_extents)
        _check_rotation("Box", "rotation", rotation)
        self._set(center=center, rotation=rotation, half_extents=half_extents)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return jnp.broadcast_shapes(
            self.center.shape[:-1], self.rotation.shape[:-2], self.half_extents.shape[:-1]
        )

    def transform(self, T_world_local) -> Box:
        """Return this box moved by the rigid transform ``T_world_local`` (``(..., 4, 4)``)."""
        R, _ = _rigid(T_world_local)
        return Box(_apply(T_world_local, self.center), R @ self.rotation, self.half_extents)


Shape = Cylinder | Capsule | Sphere | Box
