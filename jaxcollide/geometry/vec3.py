"""Structure-of-arrays 3-vectors: the helpers the elementwise kernels are written with.

A ``V3`` is ``(x, y, z)``, each an array of the batch shape (or a Python float for a constant
direction). Every helper is elementwise, so a kernel written with them runs as fused, vectorised
loops over the batch on XLA's CPU backend, with or without ``vmap``, where the same kernel on
``(..., 3)`` arrays spends its time in tiny reductions (the layout note of
:mod:`jaxcollide.geometry.cylinder`). :func:`unpack` and :func:`pack` convert at a kernel's
boundary.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

V3 = tuple[Any, Any, Any]

# Squared lengths below this (m^2) count as zero when normalising (as in primitives).
_TINY2 = 1e-30


def unpack(x: Any) -> V3:
    """``(..., 3)`` array → tuple of three ``(...)`` arrays.

    Differentiated through dot products: the tangent of component c is ``t @ e_c`` (exact: one
    product by 1, two by 0), so that the gradient assembles the ``(..., 3)`` cotangent by the dots'
    transposes. With the slices' own transposes (pads; a split's is a concatenate), XLA's CPU
    backend fuses the three components' whole backward expressions into the loop that writes the
    ``(..., 3)`` cotangent, recomputing them for every element: ``vmap(grad)`` of the cylinder
    kernels runs an order of magnitude slower or worse. The value itself is sliced: as a dot each
    component is a call of its own, which makes the monitor's step almost half as slow again. A
    non-finite tangent component makes the other two NaN (``inf * 0``)."""
    x = jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.floating):
        return _unpack_float(x)
    return _slices(x)


def _slices(x):
    return (x[..., 0], x[..., 1], x[..., 2])


@jax.custom_jvp
def _unpack_float(x):
    return _slices(x)


@_unpack_float.defjvp
def _unpack_float_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    e = np.eye(3, dtype=x.dtype)
    hi = lax.Precision.HIGHEST  # exact on every backend (no reduced-precision passes)
    return _slices(x), tuple(jnp.matmul(t, e[c], precision=hi) for c in range(3))


def pack(v: V3) -> Any:
    """Tuple of three arrays (broadcast to a common shape) → ``(..., 3)`` array."""
    x, y, z = jnp.broadcast_arrays(*v)
    return jnp.stack([x, y, z], axis=-1)


def _same(a: Any, b: Any) -> bool:
    """Both operands arrays (tracers included) of one floating dtype and one shape: then
    ``lax``'s operation is exactly what ``jnp``'s operator binds, without ``jnp``'s jitted
    wrapper, whose tracing is most of the time a check's trace takes (the helpers here and in
    :mod:`jaxcollide.kinematics` are called thousands of times per robot program)."""
    return (
        isinstance(a, jax.Array)
        and isinstance(b, jax.Array)
        and a.dtype == b.dtype
        and a.shape == b.shape
        and a.dtype.kind == "f"
    )


def mul(a: Any, b: Any) -> Any:
    """``a * b``."""
    return lax.mul(a, b) if _same(a, b) else a * b


def plus(a: Any, b: Any) -> Any:
    """``a + b``."""
    return lax.add(a, b) if _same(a, b) else a + b


def minus(a: Any, b: Any) -> Any:
    """``a - b``."""
    return lax.sub(a, b) if _same(a, b) else a - b


def dot(u: V3, v: V3) -> Any:
    return plus(plus(mul(u[0], v[0]), mul(u[1], v[1])), mul(u[2], v[2]))


def cross(u: V3, v: V3) -> V3:
    return (
        minus(mul(u[1], v[2]), mul(u[2], v[1])),
        minus(mul(u[2], v[0]), mul(u[0], v[2])),
        minus(mul(u[0], v[1]), mul(u[1], v[0])),
    )


def add(u: V3, v: V3) -> V3:
    return (plus(u[0], v[0]), plus(u[1], v[1]), plus(u[2], v[2]))


def sub(u: V3, v: V3) -> V3:
    return (minus(u[0], v[0]), minus(u[1], v[1]), minus(u[2], v[2]))


def scale(s: Any, u: V3) -> V3:
    return (mul(s, u[0]), mul(s, u[1]), mul(s, u[2]))


def axpy(u: V3, s: Any, v: V3) -> V3:
    """``u + s v``."""
    return (plus(u[0], mul(s, v[0])), plus(u[1], mul(s, v[1])), plus(u[2], mul(s, v[2])))


def neg(u: V3) -> V3:
    return (-u[0], -u[1], -u[2])


def where(c: Any, u: V3, v: V3) -> V3:
    return (jnp.where(c, u[0], v[0]), jnp.where(c, u[1], v[1]), jnp.where(c, u[2], v[2]))


def stop_gradient(u: V3) -> V3:
    return (lax.stop_gradient(u[0]), lax.stop_gradient(u[1]), lax.stop_gradient(u[2]))


def safe_norm(u: V3) -> Any:
    """``|u|`` with a finite (zero) gradient at ``u = 0``."""
    n2 = dot(u, u)
    ok = n2 > _TINY2
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


def safe_normalize(u: V3, fallback: V3) -> V3:
    """``u / |u|``, or the unit vector ``fallback`` where ``u`` is (numerically) zero."""
    n2 = dot(u, u)
    ok = n2 > _TINY2
    inv = lax.rsqrt(jnp.where(ok, n2, 1.0))
    return where(ok, scale(inv, u), fallback)


def least_aligned_axis(u: V3) -> V3:
    """The coordinate axis ``e`` with the smallest ``|u . e|`` (the first on ties, as ``argmin``)."""
    ax, ay, az = jnp.abs(u[0]), jnp.abs(u[1]), jnp.abs(u[2])
    use_x = (ax <= ay) & (ax <= az)
    use_y = ~use_x & (ay <= az)
    zero = jnp.zeros_like(ax)
    one = jnp.ones_like(ax)
    return (
        jnp.where(use_x, one, zero),
        jnp.where(use_y, one, zero),
        jnp.where(use_x | use_y, zero, one),
    )


def perp_basis(a: V3) -> tuple[V3, V3]:
    """Two unit vectors completing the unit vector ``a`` to a right-handed orthonormal frame; smooth
    in ``a`` away from the (harmless) switch of the helper axis."""
    # |a x e| >= sqrt(2/3) for the least aligned coordinate axis: the division is always safe.
    u = cross(a, least_aligned_axis(a))
    u = scale(lax.rsqrt(dot(u, u)), u)
    return u, cross(a, u)
