"""Enclosing shapes fitted to link meshes: the paper's cylinder envelope, capsules, stepped cylinders.

Every fit here *contains* the points it is given, by construction: after the optimiser has chosen an
axis, the radius is recomputed as the largest distance of a point from that axis and the extent as the
largest and smallest axial coordinate, so round-off in the search can only make a fit a little larger,
never leave a vertex outside. A mesh is enclosed exactly when its vertices are (a cylinder, capsule
or slab is convex, so it contains the convex hull of anything whose vertices it contains). A
``margin`` m then grows the radius by m and each end by m, so the fitted shape contains every point
within m of the mesh (the mesh dilated by a ball of radius m).

The minimal enclosing cylinder (:func:`fit_cylinder`) minimises the **cylinder volume**
``pi r^2 h`` over the axis direction u (two parameters). For a fixed u the optimum is exact: the
points are projected onto the plane orthogonal to u and their minimal enclosing circle is computed
with Welzl's algorithm (:func:`min_enclosing_circle`, exact, expected linear time); h is the spread
of the points along u. The direction search is global-then-local: candidates are the link-frame
axes, the principal axes (PCA), the normals of the largest convex-hull facets, the directions of the
longest hull edges and a Fibonacci lattice of 64 directions on the half sphere; the best few are
refined by Nelder-Mead in a local 2-D chart around each. The volume is a non-smooth function of u,
so the result is a very good local optimum, not a certified global one (the tests compare it with
trimesh's independent ``minimum_cylinder``).

Everything here is NumPy (build time, not traced): fits are computed once when a robot is built,
and :func:`fit_mesh` keeps each mesh's fit, in the process and on disk (:func:`fit_cache_dir`), so
that loading the same URDF again does not fit its meshes again.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CylinderAxisFit",
    "MeshFit",
    "capsule_like_pyroki",
    "contains",
    "fit_cache_dir",
    "fit_capsule",
    "fit_cylinder",
    "fit_cylinders",
    "fit_mesh",
    "hull_points",
    "min_enclosing_circle",
]

# Relative tolerance of the in-circle test inside Welzl's algorithm (the final radius is recomputed
# exactly as a maximum distance, so this only affects which circle is chosen, never containment).
_CIRCLE_RTOL = 1e-12
_N_LATTICE = 64


# ----------------------------------------------------------------------------------------------
# Minimal enclosing circle (Welzl / Seidel incremental form, vectorised search for violators)
# ----------------------------------------------------------------------------------------------


_FILTER_DIRS = np.stack(
    [np.cos(np.pi * np.arange(8) / 8), np.sin(np.pi * np.arange(8) / 8)], axis=1
)


def _interior_mask(P: np.ndarray) -> np.ndarray:
    """Mask of the points NOT strictly inside the polygon of the extreme points in 16 directions
    (Akl-Toussaint): they are interior to the convex hull, and the minimal enclosing circle depends
    only on the hull's vertices."""
    proj = P @ _FILTER_DIRS.T
    poly = P[
        np.concatenate([np.argmax(proj, axis=0), np.argmin(proj, axis=0)])
    ]  # counter-clockwise
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * np.subtract.outer(P[:, 1], poly[:, 1]) - e[:, 1] * np.subtract.outer(
        P[:, 0], poly[:, 0]
    )
    # Repeated polygon vertices give zero edges (cross == 0), which keep their points: conservative.
    return ~np.all(cross > 0.0, axis=1)


def _welzl(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """Centre of the minimal enclosing circle of the points (xs, ys), in the given order (plain
    Python floats: for the few points left after filtering this beats NumPy's per-call overhead)."""

    def circle2(i: int, j: int) -> tuple[float, float, float]:
        cx, cy = 0.5 * (xs[i] + xs[j]), 0.5 * (ys[i] + ys[j])
        return cx, cy, (xs[i] - cx) ** 2 + (ys[i] - cy) ** 2

    def circle3(i: int, j: int, k: int) -> tuple[float, float, float]:
        ax, ay = xs[i], ys[i]
        bx, by = xs[j] - ax, ys[j] - ay
        cx, cy = xs[k] - ax, ys[k] - ay
        d = 2.0 * (bx * cy - by * cx)
        b2, c2 = bx * bx + by * by, cx * cx + cy * cy
        if abs(d) <= 1e-14 * max(b2, c2, 1e-300):
            # (Numerically) collinear: the circle on the farthest pair encloses all three.
            return max((circle2(i, j), circle2(i, k), circle2(j, k)), key=lambda t: t[2])
        ux, uy = (cy * b2 - by * c2) / d, (bx * c2 - cx * b2) / d
        return ax + ux, ay + uy, ux * ux + uy * uy

    tol = 1.0 + _CIRCLE_RTOL
    X, Y = np.asarray(xs), np.asarray(ys)

    def first_out(lo: int, hi: int, cx: float, cy: float, r2: float) -> int:
        # First index in [lo, hi) outside the circle, or -1: NumPy for long ranges, Python for
        # short ones (where NumPy's per-call overhead dominates).
        lim = r2 * tol
        if hi - lo > 48:
            d2 = (X[lo:hi] - cx) ** 2 + (Y[lo:hi] - cy) ** 2
            k = int(np.argmax(d2 > lim))
            return lo + k if d2[k] > lim else -1
        for m in range(lo, hi):
            if (xs[m] - cx) ** 2 + (ys[m] - cy) ** 2 > lim:
                return m
        return -1

    n = len(xs)
    cx, cy, r2 = xs[0], ys[0], 0.0
    i = first_out(1, n, cx, cy, r2)
    while i >= 0:
        # Point i is on the boundary of the circle of points 0..i.
        cx, cy, r2 = xs[i], ys[i], 0.0
        j = first_out(0, i, cx, cy, r2)
        while j >= 0:
            # Points i and j are on the boundary of the circle of points 0..j and i.
            cx, cy, r2 = circle2(i, j)
            k = first_out(0, j, cx, cy, r2)
            while k >= 0:
                cx, cy, r2 = circle3(i, j, k)
                k = first_out(k + 1, j, cx, cy, r2)
            j = first_out(j + 1, i, cx, cy, r2)
        i = first_out(i + 1, n, cx, cy, r2)
    return cx, cy


def min_enclosing_circle(points: Any, seed: int = 0) -> tuple[np.ndarray, float]:
    """Exact minimal enclosing circle of 2-D points (Welzl's algorithm, incremental form).

    Args:
      points: ``(N, 2)`` points, N >= 1.
      seed: seed of the random insertion order (expected O(N) time for any input).

    Returns:
      ``(center (2,), radius)``; the radius is the largest distance of a point from the centre
      (recomputed over all points), so every point lies in the returned circle.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] == 0:
        raise ValueError(f"min_enclosing_circle: expected shape (N >= 1, 2), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("min_enclosing_circle: points contain NaN or inf")
    c, r, _ = _mec(P, np.random.default_rng(seed))
    return c, r


def _mec(P: np.ndarray, rng, first: np.ndarray | None = None):
    """Minimal enclosing circle; ``first``: indices inserted first (the support of a nearby
    problem: with the right circle found early, later points rarely trigger the inner loops).
    Returns ``(center, radius, support indices)``."""
    idx = np.flatnonzero(_interior_mask(P)) if len(P) > 32 else np.arange(len(P))
    order = idx[rng.permutation(len(idx))]
    if first is not None and len(first):
        order = np.concatenate([first, order[~np.isin(order, first)]])
    Q = P[order]
    c = np.array(_welzl(Q[:, 0].tolist(), Q[:, 1].tolist()))
    d2 = np.sum((P - c) ** 2, axis=1)
    r2 = float(np.max(d2))
    support = np.flatnonzero(d2 >= r2 * (1.0 - 1e-9))[:4]
    return c, float(np.sqrt(r2)), support


# ----------------------------------------------------------------------------------------------
# Cylinder for a fixed axis, direction search
# ----------------------------------------------------------------------------------------------


def _basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit vector u to a right-handed orthonormal frame."""
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


@dataclass(frozen=True)
class CylinderAxisFit:
    """The enclosing cylinder (or capsule) of a point set for one axis direction.

    ``p0``/``p1`` are the end-face centres (for a capsule, the segment ends), ``radius`` the radius,
    ``volume`` the shape's volume, all in the points' frame and in metres.
    """

    p0: np.ndarray
    p1: np.ndarray
    radius: float
    volume: float

    @property
    def axis(self) -> np.ndarray:
        d = self.p1 - self.p0
        return d / np.linalg.norm(d)


class _Hint:
    """Carries the support points of the last circle to the next, nearby, axis direction."""

    def __init__(self):
        self.rng = np.random.default_rng(0)
        self.support: np.ndarray | None = None

    def circle(self, xy: np.ndarray) -> tuple[np.ndarray, float]:
        c, r, self.support = _mec(xy, self.rng, self.support)
        return c, r


def _cylinder_for_axis(P: np.ndarray, u: np.ndarray, hint: _Hint | None = None) -> CylinderAxisFit:
    u = u / np.linalg.norm(u)
    e1, e2 = _basis(u)
    xy = np.stack([P @ e1, P @ e2], axis=1)
    c2, r = (hint or _Hint()).circle(xy)
    t = P @ u
    t0, t1 = float(t.min()), float(t.max())
    base = c2[0] * e1 + c2[1] * e2
    return CylinderAxisFit(base + t0 * u, base + t1 * u, r, float(np.pi * r * r * (t1 - t0)))


def _capsule_for_axis(P: np.ndarray, u: np.ndarray, hint: _Hint | None = None) -> CylinderAxisFit:
    # Radius = the minimal enclosing circle of the projection (the smallest a capsule along u can
    # have); the segment is then as short as containment allows: a point at axial coordinate t and
    # distance rho <= r from the axis is inside iff the segment reaches t -/+ sqrt(r^2 - rho^2).
    u = u / np.linalg.norm(u)
    e1, e2 = _basis(u)
    xy = np.stack([P @ e1, P @ e2], axis=1)
    c2, r = (hint or _Hint()).circle(xy)
    rho2 = np.sum((xy - c2) ** 2, axis=1)
    slack = np.sqrt(np.maximum(r * r - rho2, 0.0))
    t = P @ u
    t0 = float(np.min(t + slack))
    t1 = float(np.max(t - slack))
    if t1 < t0:  # all points fit in one ball around a point of the axis
        mid = 0.5 * (t0 + t1)
        t0 = t1 = mid
    base = c2[0] * e1 + c2[1] * e2
    p0, p1 = base + t0 * u, base + t1 * u
    # Exact radius for the final segment (containment by construction).
    r = float(np.max(_dist_to_segment(P, p0, p1)))
    vol = float(np.pi * r * r * (t1 - t0) + 4.0 / 3.0 * np.pi * r**3)
    return CylinderAxisFit(p0, p1, r, vol)


def _dist_to_segment(P: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    L2 = float(ab @ ab)
    s = np.zeros(len(P)) if L2 == 0.0 else np.clip((P - a) @ ab / L2, 0.0, 1.0)
    return np.linalg.norm(P - (a + s[:, None] * ab), axis=1)


def _fibonacci_half_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = i / n  # z in (0, 1): one direction of each +-u pair
    phi = np.pi * (1.0 + 5.0**0.5) * i
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def hull_points(points: Any) -> np.ndarray:
    """The convex-hull vertices of ``(N, 3)`` points (all unique points if they are degenerate).

    Every convex shape that contains these contains all the points (and their hull)."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) < 5:
        return np.unique(P, axis=0)
    from scipy.spatial import ConvexHull, QhullError

    try:
        return P[ConvexHull(P).vertices]
    except QhullError:  # flat or collinear input: no 3-D hull
        return np.unique(P, axis=0)


def _candidate_directions(P: np.ndarray) -> np.ndarray:
    cands = [np.eye(3)]
    X = P - P.mean(axis=0)
    if len(P) >= 2:
        _, _, vt = np.linalg.svd(X, full_matrices=False)
        cands.append(vt)
    if len(P) >= 5:
        from scipy.spatial import ConvexHull, QhullError

        try:
            hull = ConvexHull(P)
            tri = P[hull.simplices]
            areas = 0.5 * np.linalg.norm(
                np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1
            )
            order = np.argsort(-areas)[:16]
            cands.append(hull.equations[order, :3])
            edges = np.concatenate([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1]])
            lengths = np.linalg.norm(edges, axis=1)
            order = np.argsort(-lengths)[:16]
            cands.append(edges[order] / lengths[order, None])
        except QhullError:
            pass
    cands.append(_fibonacci_half_sphere(_N_LATTICE))
    D = np.concatenate(cands)
    D = D[np.linalg.norm(D, axis=1) > 1e-12]
    return D / np.linalg.norm(D, axis=1, keepdims=True)


def _search_axis(P: np.ndarray, for_axis, n_refine: int = 2) -> CylinderAxisFit:
    from scipy.optimize import minimize

    D = _candidate_directions(P)
    hint = _Hint()
    fits = [for_axis(P, u, hint) for u in D]
    vols = np.array([f.volume for f in fits])
    best = fits[int(np.argmin(vols))]
    # Refine the best few distinct candidate directions.
    starts: list[np.ndarray] = []
    for k in np.argsort(vols):
        u = D[k]
        if all(abs(float(u @ s)) < np.cos(0.05) for s in starts):
            starts.append(u)
        if len(starts) == n_refine:
            break
    for u0 in starts:
        e1, e2 = _basis(u0)

        def chart(x, u0=u0, e1=e1, e2=e2):
            v = u0 + x[0] * e1 + x[1] * e2
            return v / np.linalg.norm(v)

        res = minimize(
            lambda x, chart=chart: for_axis(P, chart(x), hint).volume,
            np.zeros(2),
            method="Nelder-Mead",
            options={
                "initial_simplex": np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]]),
                "xatol": 1e-3,
                "fatol": 1e-9 * max(best.volume, 1e-30),
                "maxiter": 120,
            },
        )
        f = for_axis(P, chart(res.x), hint)
        if f.volume < best.volume:
            best = f
    return best


def _check_points(name: str, points: Any) -> np.ndarray:
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"{name}: expected points of shape (N >= 1, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name}: points contain NaN or inf")
    return P


def _check_margin(name: str, margin: float) -> float:
    m = float(margin)
    if not np.isfinite(m) or m < 0:
        raise ValueError(f"{name}: margin must be a finite number >= 0, got {margin!r}")
    return m


def _grow(fit: CylinderAxisFit, margin: float, capsule: bool) -> CylinderAxisFit:
    u = fit.axis if np.linalg.norm(fit.p1 - fit.p0) > 0 else np.array([0.0, 0.0, 1.0])
    # A capsule grows by the margin through its radius alone; a cylinder also at each end.
    ext = 0.0 if capsule else margin
    # Keep the axis non-degenerate (shapes reject zero-length axes); this only enlarges the shape.
    L = float(np.linalg.norm(fit.p1 - fit.p0)) + 2 * ext
    pad = max(0.0, 0.5 * (1e-6 - L))
    p0 = fit.p0 - (ext + pad) * u
    p1 = fit.p1 + (ext + pad) * u
    r = fit.radius + margin
    r = max(r, 1e-6)
    L = float(np.linalg.norm(p1 - p0))
    vol = np.pi * r * r * L + (4.0 / 3.0 * np.pi * r**3 if capsule else 0.0)
    return CylinderAxisFit(p0, p1, r, float(vol))


def fit_cylinder(points: Any, margin: float = 0.0) -> CylinderAxisFit:
    """Minimal-volume enclosing cylinder of ``(N, 3)`` points, grown by ``margin`` (m).

    The objective is the cylinder volume pi r^2 h; see the module docstring for the search.
    Every input point lies inside the result (radius and extent are recomputed exactly).
    """
    P = hull_points(_check_points("fit_cylinder", points))
    m = _check_margin("fit_cylinder", margin)
    return _grow(_search_axis(P, _cylinder_for_axis), m, capsule=False)


def fit_capsule(points: Any, margin: float = 0.0) -> CylinderAxisFit:
    """Small-volume enclosing capsule of ``(N, 3)`` points, grown by ``margin`` (m).

    For each axis direction the radius is that of the minimal enclosing circle of the projected
    points and the segment is the shortest that still contains every point; the direction is searched
    as for :func:`fit_cylinder` with the capsule volume as objective.
    """
    P = hull_points(_check_points("fit_capsule", points))
    m = _check_margin("fit_capsule", margin)
    return _grow(_search_axis(P, _capsule_for_axis), m, capsule=True)


def _slab_points(P: np.ndarray, edges: np.ndarray, u: np.ndarray, t_lo: float, t_hi: float):
    """Vertices of (hull) ∩ {t_lo <= x.u <= t_hi}: the hull vertices inside plus edge crossings."""
    t = P @ u
    inside = P[(t >= t_lo) & (t <= t_hi)]
    a, b = P[edges[:, 0]], P[edges[:, 1]]
    ta, tb = t[edges[:, 0]], t[edges[:, 1]]
    extra = [inside]
    for level in (t_lo, t_hi):
        cross = (ta - level) * (tb - level) < 0
        if np.any(cross):
            s = (level - ta[cross]) / (tb[cross] - ta[cross])
            extra.append(a[cross] + s[:, None] * (b[cross] - a[cross]))
    return np.concatenate(extra)


def fit_cylinders(points: Any, segments: int = 3, margin: float = 0.0) -> list[CylinderAxisFit]:
    """Several cylinders along one axis that together enclose the convex hull of ``points``.

    The axis is that of :func:`fit_cylinder`; the hull is cut into ``segments`` slabs of equal
    length along it and each slab (hull ∩ slab, whose vertices are the hull vertices in the slab and
    the hull edges' crossings of its two planes) gets its own minimal circle, so a link that is thin
    in one part and thick in another is not wrapped in one fat cylinder. Each piece is grown by
    ``margin`` radially and at both ends, so neighbouring pieces overlap by 2 * margin.
    """
    if int(segments) != segments or segments < 1:
        raise ValueError(f"fit_cylinders: segments must be an integer >= 1, got {segments!r}")
    P0 = _check_points("fit_cylinders", points)
    m = _check_margin("fit_cylinders", margin)
    whole = fit_cylinder(P0)
    if segments == 1:
        return [_grow(whole, m, capsule=False)]
    from scipy.spatial import ConvexHull, QhullError

    P = hull_points(P0)
    try:
        hull = ConvexHull(P)
        tri = hull.simplices
        edges = np.unique(
            np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1),
            axis=0,
        )
    except QhullError:
        idx = np.arange(len(P))
        edges = np.stack(np.meshgrid(idx, idx), -1).reshape(-1, 2)
        edges = edges[edges[:, 0] < edges[:, 1]]
    u = whole.axis
    t0, t1 = float(whole.p0 @ u), float(whole.p1 @ u)
    levels = np.linspace(t0, t1, int(segments) + 1)
    out = []
    e1, e2 = _basis(u)
    for lo, hi in itertools.pairwise(levels):
        S = _slab_points(P, edges, u, lo, hi)
        if len(S) == 0:
            continue
        c2, r = min_enclosing_circle(np.stack([S @ e1, S @ e2], axis=1))
        base = c2[0] * e1 + c2[1] * e2
        piece = CylinderAxisFit(base + lo * u, base + hi * u, r, float(np.pi * r * r * (hi - lo)))
        out.append(_grow(piece, m, capsule=False))
    return out


def capsule_like_pyroki(points: Any) -> CylinderAxisFit:
    """One capsule per link the way pyroki builds it (``pyroki.collision.Capsule.from_trimesh``):
    trimesh's ``minimum_cylinder`` of the mesh gives radius r, height h and a pose; the capsule's
    segment is the cylinder's full height h, so it caps each end with a hemisphere beyond the
    cylinder. Used as the baseline in the validation benchmark."""
    import trimesh

    P = hull_points(_check_points("capsule_like_pyroki", points))
    # On the hull mesh, as pyroki passes a Trimesh (a PointCloud input gives a much worse cylinder).
    res = trimesh.bounds.minimum_cylinder(trimesh.convex.convex_hull(P))
    T = np.asarray(res["transform"], dtype=np.float64)
    h, r = float(res["height"]), float(res["radius"])
    z = T[:3, 2]
    p0 = T[:3, 3] - 0.5 * h * z
    p1 = T[:3, 3] + 0.5 * h * z
    vol = float(np.pi * r * r * h + 4.0 / 3.0 * np.pi * r**3)
    return CylinderAxisFit(p0, p1, r, vol)


def contains(
    fit: CylinderAxisFit, points: Any, capsule: bool = False, tol: float = 0.0
) -> np.ndarray:
    """``(N,)`` bool: which points lie in the fitted cylinder (or capsule), to ``tol`` metres."""
    P = np.asarray(points, dtype=np.float64)
    if capsule:
        return _dist_to_segment(P, fit.p0, fit.p1) <= fit.radius + tol
    u = fit.axis
    t = (P - fit.p0) @ u
    L = float(np.linalg.norm(fit.p1 - fit.p0))
    radial = np.linalg.norm((P - fit.p0) - t[:, None] * u, axis=1)
    return (t >= -tol) & (t <= L + tol) & (radial <= fit.radius + tol)


# ----------------------------------------------------------------------------------------------
# Meshes
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeshFit:
    """Shapes fitted to one mesh, with the numbers to judge the fit.

    ``shapes``: the fitted Cylinder/Capsule shapes in the mesh's frame (float64 NumPy fields);
    ``volume``: their total volume (m^3; an upper bound on the volume of their union);
    ``hull_volume``: the volume of the mesh's convex hull (m^3); ``ratio = volume / hull_volume``
    (>= 1 for margin >= 0; 1 would be a perfect fit of the hull).
    """

    kind: str
    shapes: tuple
    volume: float
    hull_volume: float

    @property
    def ratio(self) -> float:
        return self.volume / self.hull_volume if self.hull_volume > 0 else float("inf")


_MESH_FITS = ("cylinder", "capsule", "cylinders", "pyroki_capsule")


def _hull_volume(P: np.ndarray) -> float:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(P).volume)
    except QhullError:
        return 0.0


def fit_mesh(
    vertices: Any, kind: str = "cylinder", margin: float = 0.0, segments: int = 3
) -> MeshFit:
    """Fit enclosing shape(s) to mesh ``vertices`` ``(N, 3)`` (metres, any frame; results in it).

    Args:
      vertices: the mesh vertices (a ``trimesh.Trimesh``'s ``.vertices``).
      kind: ``"cylinder"`` (the paper's envelope, :func:`fit_cylinder`), ``"capsule"``
        (:func:`fit_capsule`), ``"cylinders"`` (``segments`` pieces, :func:`fit_cylinders`) or
        ``"pyroki_capsule"`` (:func:`capsule_like_pyroki`, for comparison).
      margin: safety margin added around the mesh (m, >= 0).
      segments: number of pieces for ``kind="cylinders"``.

    A fit already computed for the same points and arguments (in this process, or in another one
    through :func:`fit_cache_dir`) is returned without fitting again: the same values.
    """
    if kind not in _MESH_FITS:
        raise ValueError(f"fit_mesh: unknown kind {kind!r}; expected one of {_MESH_FITS}")
    P = _check_points("fit_mesh", vertices)
    m = _check_margin("fit_mesh", margin)
    shape_kind = "capsule" if kind in ("capsule", "pyroki_capsule") else "cylinder"
    key = _fit_key(P, kind, m, segments)
    fit = _FIT_MEMO.get(key)
    if fit is None:
        fit = _read_fit(key)
    if fit is None:
        if kind == "cylinder":
            fits = [fit_cylinder(P, m)]
        elif kind == "capsule":
            fits = [fit_capsule(P, m)]
        elif kind == "cylinders":
            fits = fit_cylinders(P, segments, m)
        else:
            fits = [_grow(capsule_like_pyroki(P), m, capsule=True)]
        fit = {
            "p0": np.array([f.p0 for f in fits], np.float64).reshape(-1, 3),
            "p1": np.array([f.p1 for f in fits], np.float64).reshape(-1, 3),
            "radius": np.array([f.radius for f in fits], np.float64),
            "volume": np.float64(sum(f.volume for f in fits)),
            "hull_volume": np.float64(_hull_volume(hull_points(P))),
        }
        _write_fit(key, fit)
    if len(_FIT_MEMO) >= 4096:
        _FIT_MEMO.clear()
    _FIT_MEMO[key] = fit
    from jaxcollide.robot import (
        make_shape,
    )  # float64 NumPy fields (the shape classes store float32)

    shapes = tuple(  # copies: a shape never shares memory with the kept fit
        make_shape(
            shape_kind,
            p0=fit["p0"][i].copy(),
            p1=fit["p1"][i].copy(),
            radius=float(fit["radius"][i]),
        )
        for i in range(len(fit["radius"]))
    )
    return MeshFit(kind, shapes, float(fit["volume"]), float(fit["hull_volume"]))


# Fits already computed, in this process and on disk (a mesh's fit takes a few hundred milliseconds;
# a URDF robot has one per link). The key covers everything the result depends on: the points'
# bytes, the fit's arguments, this module's source and the NumPy and SciPy versions.
_FIT_MEMO: dict[str, dict] = {}
_FIT_FIELDS = ("p0", "p1", "radius", "volume", "hull_volume")


def fit_cache_dir() -> Path | None:
    """Where :func:`fit_mesh` keeps its fits between processes: beside the compiled programs,
    ``jaxcollide.xla.default_cache_dir()`` with ``-fits`` appended (for example
    ``~/.cache/jaxcollide/xla-fits``); None when ``JAXCOLLIDE_NO_CACHE`` is set (then fits are kept
    in the process only)."""
    if os.environ.get("JAXCOLLIDE_NO_CACHE"):
        return None
    from jaxcollide.xla import default_cache_dir

    try:
        d = default_cache_dir()
    except RuntimeError:  # no home directory
        return None
    return d.with_name(d.name + "-fits")


@functools.cache
def _source_digest() -> bytes:
    return hashlib.sha256(Path(__file__).read_bytes()).digest()


def _fit_key(P: np.ndarray, kind: str, margin: float, segments: int) -> str:
    import scipy

    h = hashlib.sha256(_source_digest())
    args = (np.__version__, scipy.__version__, kind, repr(float(margin)), int(segments), P.shape)
    h.update(repr(args).encode())
    h.update(np.ascontiguousarray(P, np.float64).tobytes())
    return h.hexdigest()


def _read_fit(key: str) -> dict | None:
    d = fit_cache_dir()
    if d is None:
        return None
    try:
        with np.load(d / f"{key}.npz", allow_pickle=False) as z:
            fit = {k: np.array(z[k], np.float64) for k in _FIT_FIELDS}
    except (OSError, KeyError, ValueError, EOFError):  # missing, unreadable or not ours
        return None
    n = fit["radius"].shape
    if (
        len(n) != 1
        or fit["p0"].shape != (*n, 3)
        or fit["p1"].shape != (*n, 3)
        or fit["volume"].shape != ()
        or fit["hull_volume"].shape != ()
        or not all(np.all(np.isfinite(v)) for v in fit.values())
    ):
        return None
    return fit


def _write_fit(key: str, fit: dict) -> None:
    d = fit_cache_dir()
    if d is None:
        return
    tmp = None
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d, suffix=".tmp", delete=False) as f:
            tmp = f.name
            np.savez(f, **fit)
        os.replace(tmp, d / f"{key}.npz")  # atomic: a reader sees the whole file or none
    except OSError:  # an unwritable cache: the fit is simply not kept
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
