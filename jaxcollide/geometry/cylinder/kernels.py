"""The public kernels, re-exported by the package (signatures and conventions: its docstring).

Each takes ``(..., 3)`` end points or centres and ``(...)`` radii, converts them to the
structure-of-arrays form, and returns ``(..., )`` distances with ``(..., 3)`` normals.
:func:`cylinder_cylinder_search` and :func:`cylinder_cylinder_at` split :func:`cylinder_cylinder`
in two, for a caller that searches once and differentiates later (the robot checks).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jaxcollide.geometry import vec3 as v3
from jaxcollide.geometry.cylinder.search import search
from jaxcollide.geometry.cylinder.solve import rebuild, solve
from jaxcollide.geometry.cylinder.support import centre_axis

Array = jax.Array


def prep(spec: str, *args):
    """Promote the kernel inputs to one float dtype, broadcast them to one batch shape and unpack
    the 3-vectors; ``spec`` has one letter per argument: ``v`` a ``(..., 3)`` vector, ``s`` a
    scalar field."""
    arrs = [jnp.asarray(x) for x in args]
    dtype = jnp.result_type(*arrs)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    batch = jnp.broadcast_shapes(
        *(x.shape[:-1] if k == "v" else x.shape for k, x in zip(spec, arrs, strict=True))
    )
    out = []
    for k, x in zip(spec, arrs, strict=True):
        x = x.astype(dtype)
        if k == "v":
            out.append(v3.unpack(jnp.broadcast_to(x, (*batch, 3))))
        else:
            out.append(jnp.broadcast_to(x, batch))
    return out


def cylinder_cylinder(
    p0a: Array, p1a: Array, ra: Array, p0b: Array, p1b: Array, rb: Array
) -> tuple[Array, Array]:
    """Signed distance between two flat-capped cylinders (end-face centres p0, p1 ``(..., 3)``,
    radius ``(...)``).

    Returns ``(sd, n)``: metres (+ clearance, - penetration depth) and the unit normal from A to B.
    """
    p0a, p1a, ra, p0b, p1b, rb = prep("vvsvvs", p0a, p1a, ra, p0b, p1b, rb)
    ca, a, al = centre_axis(p0a, p1a)
    cb, b, be = centre_axis(p0b, p1b)
    hmin, n = solve(v3.sub(ca, cb), a, al, ra, b, be, rb)
    return -hmin, v3.pack(n)


def cylinder_cylinder_search(p0a, p1a, ra, p0b, p1b, rb):
    """:func:`cylinder_cylinder`'s value with the winning candidate of its search, not
    differentiated: ``(sd, (kind, n, (cu, cv)))``, each field shaped like ``sd`` (``n`` a tuple of
    three). :func:`cylinder_cylinder_at` turns the candidate back into the distance as a
    closed-form, differentiable function of the shapes, so that a caller who searched once (the
    robot checks' bound-first loop) differentiates without a second search (half the gradient
    program)."""
    p0a, p1a, ra, p0b, p1b, rb = prep("vvsvvs", p0a, p1a, ra, p0b, p1b, rb)
    ca, a, al = centre_axis(p0a, p1a)
    cb, b, be = centre_axis(p0b, p1b)
    d = v3.sub(ca, cb)
    _, n, i, coef = search(d, a, al, ra, b, be, rb)
    # The value at the candidate as cylinder_cylinder_at rebuilds it (see rebuild: a valid bound
    # whatever the search handed over).
    h, n = rebuild(i, n, coef, d, a, al, ra, b, be, rb)
    return -lax.stop_gradient(h), (i, v3.stop_gradient(n), coef)


def cylinder_cylinder_at(p0a, p1a, ra, p0b, p1b, rb, witness):
    """The signed distance at a candidate from :func:`cylinder_cylinder_search` on the same shapes
    (differentiable: the derivative is :func:`cylinder_cylinder`'s, the envelope-theorem form of
    :func:`rebuild`). At other shapes it is a lower bound, not the distance."""
    p0a, p1a, ra, p0b, p1b, rb = prep("vvsvvs", p0a, p1a, ra, p0b, p1b, rb)
    ca, a, al = centre_axis(p0a, p1a)
    cb, b, be = centre_axis(p0b, p1b)
    i, n, coef = witness
    n = v3.stop_gradient(n)
    coef = tuple(lax.stop_gradient(c) for c in coef)
    h, _ = rebuild(i, n, coef, v3.sub(ca, cb), a, al, ra, b, be, rb)
    return -h


def capsule_cylinder(
    p0a: Array, p1a: Array, ra: Array, p0b: Array, p1b: Array, rb: Array
) -> tuple[Array, Array]:
    """Capsule A (segment p0a-p1a, radius ra) against cylinder B: sd(segment, B) - ra, normal A to B."""
    p0a, p1a, ra, p0b, p1b, rb = prep("vvsvvs", p0a, p1a, ra, p0b, p1b, rb)
    ca, a, al = centre_axis(p0a, p1a)
    cb, b, be = centre_axis(p0b, p1b)
    hmin, n = solve(v3.sub(ca, cb), a, al, jnp.zeros_like(ra), b, be, rb)
    return -hmin - ra, v3.pack(n)


def sphere_cylinder(ca: Array, ra: Array, p0b: Array, p1b: Array, rb: Array) -> tuple[Array, Array]:
    """Sphere A (centre ca, radius ra) against cylinder B, in closed form: the signed distance from the
    centre to the cylinder (axial and radial parts, as for a 2-D box in (axial, radial)) minus ra."""
    ca, ra, p0b, p1b, rb = prep("vsvvs", ca, ra, p0b, p1b, rb)
    cb, b, be = centre_axis(p0b, p1b)
    rel = v3.sub(ca, cb)
    z = v3.dot(rel, b)
    radial = v3.axpy(rel, -z, b)
    rho = v3.safe_norm(radial)
    u_b, _ = v3.perp_basis(b)
    e_r = v3.safe_normalize(radial, u_b)  # centre on the axis: every radial direction is as good
    dz = jnp.abs(z) - be
    dr = rho - rb
    e_z = v3.where(z >= 0, b, v3.neg(b))
    both = (dz > 0) & (dr > 0)
    corner = v3.safe_normalize(
        v3.add(v3.scale(jnp.maximum(dz, 0.0), e_z), v3.scale(jnp.maximum(dr, 0.0), e_r)),
        v3.where(dz > dr, e_z, e_r),
    )
    grad = v3.where(both, corner, v3.where(dz > dr, e_z, e_r))
    # Outward gradient of the cylinder's distance at the centre; the normal from A to B is its negative.
    corner_d = jnp.sqrt(jnp.where(both, dz * dz + dr * dr, 1.0))
    sd = jnp.where(both, corner_d, jnp.maximum(dz, dr))
    return sd - ra, v3.pack(v3.neg(grad))
