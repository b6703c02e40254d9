"""Exact signed distances between flat-capped cylinders (and capsule/sphere against a cylinder).

Every kernel is written for ONE pair (3-vectors and scalars, no batch axes); the dispatch in
:mod:`jaxcollide.geometry.distance` vmaps them. Each returns ``(sd, n)``: the signed distance in metres
(positive = clearance, negative = penetration depth, the shortest translation of B that separates the
pair) and the unit normal ``n`` pointing from A to B (``p_b = p_a + sd * n`` for the witness points).

Signatures (A first, in the dispatch table's kind order sphere < capsule < cylinder)::

    cylinder_cylinder(p0a, p1a, ra, p0b, p1b, rb) -> (sd, n)
    capsule_cylinder(p0a, p1a, ra, p0b, p1b, rb)  -> (sd, n)   # A is the capsule
    sphere_cylinder(ca, ra, p0b, p1b, rb)         -> (sd, n)   # A is the sphere

Method (separating-axis / support-function form). With d = c_A - c_B, half lengths hl, unit axes a, b,
the support function of the Minkowski difference K = A + (-B) is, for a unit direction n,

    h(n) = d.n + hl_A |a.n| + r_A |a x n| + hl_B |b.n| + r_B |b x n|,

and sd = -min_{|n|=1} h(n). For ANY unit n, -h(n) <= sd (n is a separating-axis candidate), so the
kernel returns the best of a set of candidate directions, each a safe lower bound, refined so that the
global minimiser is among them. The minimiser is one of (the paper's Sec. II-A cases):

* the poles n = +-a, +-b: an end face against anything (end face - end face for coaxial axes, end face
  - side for the T shape, end face - rim);
* the cross directions n = +-(a x b)/|a x b|: side against side for skew or intersecting axes;
* a critical point on a kink circle a.n = 0 (or b.n = 0): the side of one against the rim of the other,
  and side against side for parallel axes; a 1-D problem in the circle's angle, solved by sampling
  plus Newton on each smooth branch (sign of b.n);
* a smooth critical point in one of the four sign patterns of (a.n, b.n): rim against rim, where
  the support points are a point X of A's rim circle and a point Y of B's, Y the point of B's rim
  nearest to X; a 1-D problem in X's angle along the rim (:func:`_rim_rim`), solved by sampling
  plus Newton from the best samples by h and by |X - Y|, on the pairs where such a minimum is
  possible at all (:func:`_rim_possible`).

One more candidate covers the separated case whatever the local solvers do: the direction between
the points that a few rounds of alternating projection (closest point of A to B's point, then of B
to A's, from the axes' closest points) reach, and that direction snapped onto each kink circle. On
robot pairs with perpendicular axes the local solvers stopped short of a rim-rim minimum (up to
8e-5 m in float64; tests/test_cylinder.py::test_separated_robot_pair_regressions). The same
construction, with the distance of the projected points as an upper bound, is :func:`certificate`,
which the robot checks use in float32 to settle a pair without the search.

Until session 13 the rim-rim minima were also sought on the sphere: a Riemannian Newton per sign
pattern from its best of 32 sampled directions (and, in the plain search, from a second sample 45
degrees away, for thin discs in deep penetration). With the rim circles seeded by |X - Y| as well
as by h it found nothing they miss: on the 139,042 pairs of the whole tier of the 1e6 draw of
``benchmarks/geometry.py`` the kinks and the rim circles alone came within 4.3e-5 m of the float64
search in float32 (three seeds by h alone missed 224 pairs by up to 4.1 cm, all rim-rim minima
the sphere Newton found), ``benchmarks/accuracy_cylinder.py --screen 5000`` finds no miss beyond
the floors in any case in either dtype, on the tiers and on the plain search, and the regression
pairs that each earlier miss left in tests/test_cylinder.py pass. Dropping the sphere search made
that draw 731 -> 576 ns per pair, and the paper arm's ``min_distance`` of 10,000 configurations
ran 4.51 -> 4.09 us per configuration (3.98 -> 3.94 us in a later run with the touching fix
below; its value and gradient 8.05 -> 7.61 us; benchmarks/RESULTS.md, session 14). Iteration
counts are fixed (no data-dependent control flow). Gradients: the refined directions are held
constant (``stop_gradient``; by the envelope theorem the derivative of a smooth minimum does not
see them) while the structural candidates (poles, cross directions, circle frames) stay
differentiable, so ``jax.grad`` is exact where sd is smooth and finite everywhere (parallel and
coaxial axes, exact contact, a point on an axis). NaN in gives NaN out.

Tiers (:func:`_search_tiered`): on a batch of at least :data:`TIER_MIN` pairs (the kernels called
on a batch, and ``signed_distance``), every pair first gets a certificate; in float32 the pairs
it settles (most separated ones) keep its bound, the others whose rim-rim minimum is impossible
(:func:`_rim_possible`) run only the kink candidates, and the rest the whole search with the
rim circles on the sign patterns that may hold the minimum only (two at a time), each tier
gathered into chunks. A vmapped single pair runs the whole search.

Layout: inside the kernels a 3-vector is a tuple of three arrays of the batch shape (structure of
arrays), never an array with a trailing axis of 3. Every operation is then elementwise over the
batch, which XLA's CPU backend vectorises; the same code on ``(..., 3)`` inputs with a trailing
axis (vmapped 3-vectors, ``n @ d`` over stacked candidates) ran 15-20x slower, in tiny reductions
and batched matrix-vector products. The public kernels take and return ``(..., 3)`` arrays and
convert at the boundary.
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
