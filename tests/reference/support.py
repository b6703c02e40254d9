"""Independent float64 oracle for signed distances between convex primitives (NumPy/SciPy only).

Written to share nothing with the JAX kernels. Two different methods:

* :func:`reference_signed_distance`: the support-function (separating-axis) form, exact for separated
  AND penetrating convex pairs::

      sd(A, B) = -min_{|n| = 1} h_A(n) + h_B(-n),

  where h_S(n) = max_{x in S} n.x is the support function. The minimiser n is the unit normal pointing
  from A to B (translate B by -sd * n to bring the pair into touching contact). The minimum is found by a
  brute-force global search: dense Fibonacci sampling of the sphere, exact evaluation at the special
  directions (axes, cross products of axes), 1-D bounded Brent searches along every kink great circle
  (axis . n = 0), and 2-D Nelder-Mead polishing in a tangent chart from the best seeds. Every direction
  tried gives a valid LOWER bound on sd, so the returned value can only err low.

* :func:`reference_closest_distance`: for separated pairs, min |x - y| over x in A, y in B by SLSQP over
  each shape's own convex parameterisation (a cylinder point is c + t a + s u + w v with |t| <= L/2 and
  s^2 + w^2 <= r^2). The problem is convex, so a few starts suffice; the returned distance is measured
  between feasible points, so it can only err HIGH. Together the two sandwich the truth.

Shapes are given either as jaxcollide shapes (one pair, no batch axes) or as :class:`RefShape`.
These are slow (milliseconds to a second per pair): call them hundreds of times, not millions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, minimize_scalar

__all__ = [
    "RefShape",
    "fibonacci_sphere",
    "reference_closest_distance",
    "reference_signed_distance",
    "support",
    "support_difference",
    "to_ref",
]


@dataclass(frozen=True)
class RefShape:
    """One unbatched shape in float64.

    kind: "cylinder" | "capsule" | "sphere" | "box".
    cylinder/capsule: p0, p1 (3,), radius. sphere: center (3,), radius. box: center (3,),
    rotation (3, 3) (columns = local axes in the world), half_extents (3,).
    """

    kind: str
    p0: np.ndarray | None = None
    p1: np.ndarray | None = None
    radius: float = 0.0
    center: np.ndarray | None = None
    rotation: np.ndarray | None = None
    half_extents: np.ndarray | None = None

    def __post_init__(self):
        for name in ("p0", "p1", "center", "rotation", "half_extents"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, np.asarray(value, dtype=np.float64))
        object.__setattr__(self, "radius", float(self.radius))

    @property
    def c(self) -> np.ndarray:
        if self.kind in ("cylinder", "capsule"):
            return 0.5 * (self.p0 + self.p1)
        return self.center

    @property
    def half_length(self) -> float:
        return 0.5 * float(np.linalg.norm(self.p1 - self.p0))

    @property
    def axis(self) -> np.ndarray:
        d = self.p1 - self.p0
        return d / np.linalg.norm(d)

    def axes(self) -> list[np.ndarray]:
        """Directions whose great circles (axis . n = 0) are kinks of the support function."""
        if self.kind in ("cylinder", "capsule"):
            return [self.axis]
        if self.kind == "box":
            return [self.rotation[:, i] for i in range(3)]
        return []


def to_ref(shape) -> RefShape:
    """Convert a jaxcollide shape (unbatched) or a RefShape into a float64 RefShape."""
    if isinstance(shape, RefShape):
        return shape
    kind = shape.kind
    f = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    if kind in ("cylinder", "capsule"):
        return RefShape(kind, p0=f(shape.p0), p1=f(shape.p1), radius=float(f(shape.radius)))
    if kind == "sphere":
        return RefShape(kind, center=f(shape.center), radius=float(f(shape.radius)))
    if kind == "box":
        return RefShape(
            kind,
            center=f(shape.center),
            rotation=f(shape.rotation),
            half_extents=f(shape.half_extents),
        )
    raise ValueError(f"unknown shape kind {kind!r}")


def support(shape, n: np.ndarray) -> np.ndarray:
    """Support function h_S(n) = max_{x in S} n.x for directions n (..., 3); not necessarily unit
    (the formulas are written positively homogeneous of degree one)."""
    s = to_ref(shape)
    n = np.asarray(n, dtype=np.float64)
    norm = np.linalg.norm(n, axis=-1)
    cn = n @ s.c
    if s.kind == "sphere":
        return cn + s.radius * norm
    if s.kind == "box":
        return cn + np.abs(n @ s.rotation) @ s.half_extents
    an = n @ s.axis
    if s.kind == "capsule":
        return cn + s.half_length * np.abs(an) + s.radius * norm
    # cylinder: the disc of radius r perpendicular to the axis contributes r |P n|, P = I - a a^T.
    return cn + s.half_length * np.abs(an) + s.radius * np.sqrt(np.maximum(norm**2 - an**2, 0.0))


def support_difference(A, B, n: np.ndarray) -> np.ndarray:
    """h_A(n) + h_B(-n): the support function of the Minkowski difference A - B."""
    return support(A, n) + support(B, -np.asarray(n, dtype=np.float64))


def _scalar_support(shape, sign: float):
    """A fast pure-Python evaluator of n -> h_S(sign * n) for one 3-vector (the polishing loops call
    it thousands of times; NumPy's per-call overhead would dominate)."""
    s = to_ref(shape)
    c0, c1, c2 = (sign * float(x) for x in s.c)
    if s.kind == "box":
        cols = [tuple(sign * float(x) for x in s.rotation[:, i]) for i in range(3)]
        (u0, u1, u2), (v0, v1, v2), (w0, w1, w2) = cols
        e0, e1, e2 = (float(e) for e in s.half_extents)

        def h_box(n):
            n0, n1, n2 = n
            v = c0 * n0 + c1 * n1 + c2 * n2
            v += e0 * abs(u0 * n0 + u1 * n1 + u2 * n2)
            v += e1 * abs(v0 * n0 + v1 * n1 + v2 * n2)
            v += e2 * abs(w0 * n0 + w1 * n1 + w2 * n2)
            return v

        return h_box
    r = float(s.radius)
    if s.kind == "sphere":
        return lambda n: c0 * n[0] + c1 * n[1] + c2 * n[2] + r * math.hypot(*n)
    a0, a1, a2 = (float(x) for x in s.axis)
    hl = s.half_length
    sqrt = math.sqrt

    if s.kind == "cylinder":

        def h_cylinder(n):
            n0, n1, n2 = n
            an = a0 * n0 + a1 * n1 + a2 * n2
            lat = n0 * n0 + n1 * n1 + n2 * n2 - an * an
            return c0 * n0 + c1 * n1 + c2 * n2 + hl * abs(an) + r * sqrt(0.0 if lat < 0.0 else lat)

        return h_cylinder

    def h_capsule(n):
        n0, n1, n2 = n
        an = a0 * n0 + a1 * n1 + a2 * n2
        return c0 * n0 + c1 * n1 + c2 * n2 + hl * abs(an) + r * sqrt(n0 * n0 + n1 * n1 + n2 * n2)

    return h_capsule


def fibonacci_sphere(count: int) -> np.ndarray:
    """``count`` nearly uniform unit vectors (golden-angle spiral), shape (count, 3)."""
    i = np.arange(count) + 0.5
    z = 1.0 - 2.0 * i / count
    rho = np.sqrt(1.0 - z**2)
    phi = np.pi * (1.0 + 5**0.5) * i
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray | None:
    norm = np.linalg.norm(v)
    return v / norm if norm > 1e-12 else None


def _perp_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = np.argmin(np.abs(a))
    e = np.zeros(3)
    e[k] = 1.0
    u = np.cross(a, e)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def _special_directions(A: RefShape, B: RefShape) -> list[np.ndarray]:
    axes = A.axes() + B.axes()
    out = []
    for a in axes:
        out += [a, -a]
    for i in range(len(axes)):
        for j in range(i + 1, len(axes)):
            w = _unit(np.cross(axes[i], axes[j]))
            if w is not None:
                out += [w, -w]
    w = _unit(B.c - A.c)
    if w is not None:
        out += [w, -w]
    return out


def _circle_minima(A, B, a: np.ndarray, samples: int, keep: int) -> list[np.ndarray]:
    """Minimise h along the kink great circle a . n = 0: sample, then bounded Brent around the best
    local minima of the samples (Brent tolerates the kinks where the circle meets other circles)."""
    u, v = _perp_basis(a)
    th = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    dirs = np.cos(th)[:, None] * u + np.sin(th)[:, None] * v
    vals = support_difference(A, B, dirs)
    local = np.flatnonzero((vals <= np.roll(vals, 1)) & (vals <= np.roll(vals, -1)))
    local = local[np.argsort(vals[local])][:keep]
    step = 2.0 * np.pi / samples
    hA, hB = _scalar_support(A, 1.0), _scalar_support(B, -1.0)
    u_, v_ = list(map(float, u)), list(map(float, v))

    def g(t):
        ct, st = math.cos(t), math.sin(t)
        m = [ct * u_[i] + st * v_[i] for i in range(3)]
        return hA(m) + hB(m)

    out = []
    for k in local:
        res = minimize_scalar(
            g, bounds=(th[k] - step, th[k] + step), method="bounded", options={"xatol": 1e-13}
        )
        out.append(np.cos(res.x) * u + np.sin(res.x) * v)
    return out


def _nelder_mead_2d(f, simplex, xatol: float, fatol: float, maxiter: int) -> list[float]:
    """The best vertex of a 2-D Nelder-Mead search from ``simplex`` (three points), in pure Python.

    The textbook method with the standard coefficients (reflection 1, expansion 2, contraction and
    shrink 1/2) and the rules of ``scipy.optimize.minimize(method="Nelder-Mead")``, step for step
    (vertices sorted by value, ties in their order; stop when every vertex is within ``xatol`` of
    the best in each coordinate and every value within ``fatol``, or after ``maxiter``
    iterations), so it returns the same vertex. Written for two floats: on 2-vectors NumPy's
    per-step overhead would cost several times the function evaluations.
    """
    sim = [[float(p[0]), float(p[1])] for p in simplex]
    fs = [f(p) for p in sim]

    def order():
        idx = sorted(range(3), key=fs.__getitem__)
        return [sim[i] for i in idx], [fs[i] for i in idx]

    sim, fs = order()
    sim, fs = order()
    it = 1
    while it < maxiter:
        b, w = sim[0], sim[2]
        if (
            max(abs(sim[1][0] - b[0]), abs(sim[1][1] - b[1]), abs(w[0] - b[0]), abs(w[1] - b[1]))
            <= xatol
            and max(abs(fs[0] - fs[1]), abs(fs[0] - fs[2])) <= fatol
        ):
            break
        xbar = [(b[0] + sim[1][0]) / 2, (b[1] + sim[1][1]) / 2]
        xr = [2 * xbar[0] - w[0], 2 * xbar[1] - w[1]]
        fxr = f(xr)
        if fxr < fs[0]:
            xe = [3 * xbar[0] - 2 * w[0], 3 * xbar[1] - 2 * w[1]]
            fxe = f(xe)
            sim[2], fs[2] = (xe, fxe) if fxe < fxr else (xr, fxr)
        elif fxr < fs[1]:
            sim[2], fs[2] = xr, fxr
        else:
            if fxr < fs[2]:  # outside contraction
                xc = [1.5 * xbar[0] - 0.5 * w[0], 1.5 * xbar[1] - 0.5 * w[1]]
                fxc = f(xc)
                shrink = not fxc <= fxr
                if not shrink:
                    sim[2], fs[2] = xc, fxc
            else:  # inside contraction
                xcc = [0.5 * xbar[0] + 0.5 * w[0], 0.5 * xbar[1] + 0.5 * w[1]]
                fxcc = f(xcc)
                shrink = not fxcc < fs[2]
                if not shrink:
                    sim[2], fs[2] = xcc, fxcc
            if shrink:  # towards the best vertex
                for j in (1, 2):
                    sim[j] = [b[0] + 0.5 * (sim[j][0] - b[0]), b[1] + 0.5 * (sim[j][1] - b[1])]
                    fs[j] = f(sim[j])
        it += 1
        sim, fs = order()
    return sim[0]


def _polish(A, B, n0: np.ndarray, rounds: int = 3) -> np.ndarray:
    """Nelder-Mead in the tangent chart n(x, y) = normalise(n0 + x t1 + y t2), re-centred each round."""
    hA, hB = _scalar_support(A, 1.0), _scalar_support(B, -1.0)
    n = n0
    for _ in range(rounds):
        t1, t2 = _perp_basis(n)
        (o0, o1, o2), (p0, p1, p2), (q0, q1, q2) = (list(map(float, v)) for v in (n, t1, t2))

        def h(x, o0=o0, o1=o1, o2=o2, p0=p0, p1=p1, p2=p2, q0=q0, q1=q1, q2=q2):
            x0, x1 = x
            m0, m1, m2 = o0 + x0 * p0 + x1 * q0, o1 + x0 * p1 + x1 * q1, o2 + x0 * p2 + x1 * q2
            k = 1.0 / math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            m = (k * m0, k * m1, k * m2)
            return hA(m) + hB(m)

        x = _nelder_mead_2d(h, [[0.0, 0.0], [1e-3, 0.0], [0.0, 1e-3]], 1e-13, 1e-15, 4000)
        m = n + x[0] * t1 + x[1] * t2
        m /= np.linalg.norm(m)
        if support_difference(A, B, m) <= support_difference(A, B, n):
            n = m
    return n


def reference_signed_distance(
    A, B, samples: int = 6000, seeds: int = 8, return_normal: bool = False
):
    """Signed distance (metres; + clearance, - penetration depth) between two convex shapes.

    sd = -min over unit n of h_A(n) + h_B(-n), found by a global search (see the module docstring).
    With ``return_normal`` also returns the minimising unit n, which points from A to B.
    """
    A, B = to_ref(A), to_ref(B)
    cands = [*fibonacci_sphere(samples)]
    cands += _special_directions(A, B)
    for a in A.axes() + B.axes():
        cands += _circle_minima(A, B, a, samples=720, keep=4)
    cands = np.array(cands)
    vals = support_difference(A, B, cands)
    order = np.argsort(vals)
    best_n, best = cands[order[0]], vals[order[0]]
    picked: list[np.ndarray] = []
    for k in order:
        if len(picked) >= seeds:
            break
        if any(np.dot(cands[k], p) > np.cos(0.05) for p in picked):
            continue  # keep seeds spread out so distinct local minima are each polished
        picked.append(cands[k])
    for n0 in picked:
        n = _polish(A, B, n0)
        v = float(support_difference(A, B, n))
        if v < best:
            best, best_n = v, n
    sd = -float(best)
    return (sd, best_n) if return_normal else sd


# ---------------------------------------------------------------------------------------------------
# Second method: closest points by convex optimisation over each shape's parameters.


def _param_count(s: RefShape) -> int:
    return {"cylinder": 3, "capsule": 4, "sphere": 3, "box": 3}[s.kind]


def _point_and_jac(s: RefShape, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World point of parameters x and d point / d x (3, k): all parameterisations are affine."""
    if s.kind == "cylinder":
        u, v = _perp_basis(s.axis)
        J = np.stack([s.axis, u, v], axis=1)
        return s.c + J @ x, J
    if s.kind == "capsule":
        J = np.concatenate([s.axis[:, None], np.eye(3)], axis=1)
        return s.c + J @ x, J
    if s.kind == "sphere":
        return s.c + x, np.eye(3)
    return s.c + s.rotation @ x, s.rotation


def _bounds_and_cons(s: RefShape, offset: int):
    """Bounds for this shape's parameters and its convex inequality constraints (fun >= 0)."""
    k = _param_count(s)
    sl = slice(offset, offset + k)
    if s.kind == "box":
        return [(-e, e) for e in s.half_extents], []
    if s.kind == "sphere":
        bounds, ball = [(-s.radius, s.radius)] * 3, sl
    elif s.kind == "cylinder":
        hl = s.half_length
        bounds, ball = (
            [(-hl, hl), (-s.radius, s.radius), (-s.radius, s.radius)],
            slice(offset + 1, offset + 3),
        )
    else:
        hl = s.half_length
        bounds, ball = [(-hl, hl)] + [(-s.radius, s.radius)] * 3, slice(offset + 1, offset + 4)

    def fun(z, ball=ball, r=s.radius):
        return np.array([r**2 - np.dot(z[ball], z[ball])])

    def jac(z, ball=ball, n=None):
        g = np.zeros((1, len(z)))
        g[0, ball] = -2.0 * z[ball]
        return g

    return bounds, [{"type": "ineq", "fun": fun, "jac": jac}]


def _feasible(s: RefShape, x: np.ndarray) -> np.ndarray:
    """Project parameters exactly onto the feasible set so the returned points lie in the shapes."""
    x = x.copy()
    if s.kind == "box":
        return np.clip(x, -s.half_extents, s.half_extents)
    if s.kind == "sphere":
        ball = slice(0, 3)
    else:
        x[0] = np.clip(x[0], -s.half_length, s.half_length)
        ball = slice(1, 3) if s.kind == "cylinder" else slice(1, 4)
    norm = np.linalg.norm(x[ball])
    if norm > s.radius:
        x[ball] *= s.radius / norm
    return x


def reference_closest_distance(A, B, starts: int = 4, seed: int = 0, return_points: bool = False):
    """Distance min |x - y| over x in A, y in B (metres, >= 0; 0 when they overlap), by SLSQP.

    A second method, independent of the support form; meaningful as a check for separated pairs.
    With ``return_points`` also returns the closest points (x on A, y on B).
    """
    A, B = to_ref(A), to_ref(B)
    ka, kb = _param_count(A), _param_count(B)
    bA, cA = _bounds_and_cons(A, 0)
    bB, cB = _bounds_and_cons(B, ka)
    rng = np.random.default_rng(seed)

    def split(z):
        return z[:ka], z[ka:]

    def obj(z):
        xa, xb = split(z)
        pa, Ja = _point_and_jac(A, xa)
        pb, Jb = _point_and_jac(B, xb)
        d = pa - pb
        return float(d @ d), np.concatenate([2.0 * Ja.T @ d, -2.0 * Jb.T @ d])

    best = (np.inf, None, None)
    for i in range(starts):
        z0 = np.zeros(ka + kb)
        if i:
            lo = np.array([b[0] for b in bA + bB])
            hi = np.array([b[1] for b in bA + bB])
            z0 = np.concatenate(
                [_feasible(A, rng.uniform(lo, hi)[:ka]), _feasible(B, rng.uniform(lo, hi)[ka:])]
            )
        res = minimize(
            obj,
            z0,
            jac=True,
            method="SLSQP",
            bounds=bA + bB,
            constraints=cA + cB,
            options={"ftol": 1e-16, "maxiter": 300},
        )
        xa, xb = split(res.x)
        pa = _point_and_jac(A, _feasible(A, xa))[0]
        pb = _point_and_jac(B, _feasible(B, xb))[0]
        dist = float(np.linalg.norm(pa - pb))
        if dist < best[0]:
            best = (dist, pa, pb)
    return best if return_points else best[0]
