"""Exact signed distances between flat-capped cylinders, and of a capsule or a sphere against one.

Each kernel takes ``(..., 3)`` points and ``(...)`` radii with any leading batch axes and computes
every pair elementwise (a large batch runs the tiered search of :mod:`.tiers`);
:mod:`jaxcollide.geometry.distance` dispatches to them. Each returns ``(sd, n)``: the signed
distance in metres (positive = clearance, negative = penetration depth, the shortest translation of
B that separates the pair) and the unit normal ``n`` from A to B (``p_b = p_a + sd * n`` for the
witness points). A first in the dispatch table's kind order sphere < capsule < cylinder::

    cylinder_cylinder(p0a, p1a, ra, p0b, p1b, rb) -> (sd, n)
    capsule_cylinder(p0a, p1a, ra, p0b, p1b, rb)  -> (sd, n)   # A is the capsule
    sphere_cylinder(ca, ra, p0b, p1b, rb)         -> (sd, n)   # A is the sphere

Method (separating axes). With d = c_A - c_B, unit axes a, b, half lengths al, be and radii ra, rb,
the support function of the Minkowski difference A - B at a unit direction n is

    h(n) = d.n + al |a.n| + ra |a x n| + be |b.n| + rb |b x n|,

and sd = -min_{|n|=1} h(n). Any unit n gives a lower bound, -h(n) <= sd, so the kernel returns the
best of a set of candidate directions that contains the global minimiser. h is smooth except at the
poles n = +-a, +-b and on the kink circles a.n = 0, b.n = 0, so the minimiser is one of the paper's
cases (Sec. II-A), each found by its own module:

* end face against anything (end face against end face for coaxial axes, against a side in the T
  shape, against a rim): the poles, in :mod:`.structural`;
* side against side for skew or crossing axes: the cross direction +-(a x b)/|a x b|, in
  :mod:`.structural`;
* the side of one against the rim or side of the other (and side against side for parallel axes):
  a critical point on a kink circle, a 2-D problem per circle (:mod:`.kinks`, :mod:`.ellipse`);
* rim against rim: a smooth critical point, sought along one rim circle from its distance to the
  other, on the pairs where such a minimum is possible (:mod:`.rim`);
* and, for the separated case whatever the local solvers reach, the direction between the points
  that alternating projection reaches, also snapped onto each kink circle (:mod:`.projection`).

:mod:`.candidates` holds the candidates' kinds and the tie rule, :mod:`.search` the search of one
pair, :mod:`.certificates` the cheap two-sided bounds that settle a separated pair without it,
:mod:`.tiers` the tiered search of large batches (certificates first, the kinks alone where no
rim-rim minimum is possible, the whole search on the rest; :mod:`.batching` gathers each tier),
:mod:`.solve` the minimum as a differentiable function (the search held constant, the winning
candidate rebuilt: exact gradients where sd is smooth, finite ones everywhere) and :mod:`.kernels`
the public functions. Solver iteration counts are fixed; NaN in gives NaN out. The accuracy screens
are in RESULTS.md, Geometry: cylinder accuracy.

Layout: inside the kernels a 3-vector is a tuple of three arrays of the batch shape
(:mod:`jaxcollide.geometry.vec3`), so that every operation is elementwise over the batch, which
XLA's CPU backend vectorises; with a trailing axis of 3 they run an order of magnitude slower, in
tiny reductions and batched matrix-vector products. The public kernels take and return ``(..., 3)``
arrays.
"""

from jaxcollide.geometry.cylinder.certificates import certificate
from jaxcollide.geometry.cylinder.kernels import (
    capsule_cylinder,
    cylinder_cylinder,
    cylinder_cylinder_at,
    cylinder_cylinder_search,
    sphere_cylinder,
)
from jaxcollide.geometry.cylinder.tiers import TIER_MIN

__all__ = [
    "TIER_MIN",
    "capsule_cylinder",
    "certificate",
    "cylinder_cylinder",
    "cylinder_cylinder_at",
    "cylinder_cylinder_search",
    "sphere_cylinder",
]
