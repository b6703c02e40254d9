"""numba kernels of :mod:`jaxcollide.realtime_host` (imported by it on first use: importing numba and
loading the compiled code costs a fraction of a second, paid only by callers of the host step).

Shapes are 16-float records (see ``realtime_host._REC``); 3-vectors are tuples of floats (no
allocation per shape pair)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

CYLINDER, CAPSULE, SPHERE, BOX = 0, 1, 2, 3
EPS = 2.220446049250313e-16
SLACK_ULPS = 64.0  # round-off slack of a bound, in ulps of its coordinates' scale

jit = njit(cache=True, nogil=True, error_model="numpy")


@jit
def _dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@jit
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@jit
def pose_matrix(b, T):
    """``[x, y, z, qw, qx, qy, qz]`` into ``T (4, 4)``; the quaternion normalised (a floor keeps a
    zero quaternion finite), as ``kinematics.pose_to_matrix``."""
    n = math.sqrt(max(b[3] * b[3] + b[4] * b[4] + b[5] * b[5] + b[6] * b[6], 1e-30))
    w, x, y, z = b[3] / n, b[4] / n, b[5] / n, b[6] / n
    T[0, 0] = 1 - 2 * (y * y + z * z)
    T[0, 1] = 2 * (x * y - w * z)
    T[0, 2] = 2 * (x * z + w * y)
    T[1, 0] = 2 * (x * y + w * z)
    T[1, 1] = 1 - 2 * (x * x + z * z)
    T[1, 2] = 2 * (y * z - w * x)
    T[2, 0] = 2 * (x * z - w * y)
    T[2, 1] = 2 * (y * z + w * x)
    T[2, 2] = 1 - 2 * (x * x + y * y)
    T[0, 3], T[1, 3], T[2, 3] = b[0], b[1], b[2]
    T[3, 0] = T[3, 1] = T[3, 2] = 0.0
    T[3, 3] = 1.0


@jit
def _fk(q, jtype, jparent, jO, jOt, jB, jC, jOu, jq, joff, R, t, A, At):
    """Every kinematics frame's rotation ``R (J + 1, 3, 3)`` and translation ``t (J + 1, 3)`` in
    the base frame (frame 0 the base): ``A = O (I + sin x K + (1 - cos x) K^2)`` per revolute
    joint, with ``1 - cos x = 2 sin^2(x / 2)`` (no cancellation near 0); ``A (3, 3)``, ``At (3,)``
    scratch."""
    for a in range(3):
        for b in range(3):
            R[0, a, b] = 1.0 if a == b else 0.0
        t[0, a] = 0.0
    for k in range(jtype.shape[0]):
        p = jparent[k]
        typ = jtype[k]
        if typ == 1:
            x = q[jq[k]] + joff[k]
            s = math.sin(x)
            h = math.sin(0.5 * x)
            c1 = 2.0 * h * h
            for a in range(3):
                for b in range(3):
                    A[a, b] = jO[k, a, b] + jB[k, a, b] * s + jC[k, a, b] * c1
                At[a] = jOt[k, a]
        elif typ == 2:
            x = q[jq[k]] + joff[k]
            for a in range(3):
                for b in range(3):
                    A[a, b] = jO[k, a, b]
                At[a] = jOt[k, a] + jOu[k, a] * x
        else:
            for a in range(3):
                for b in range(3):
                    A[a, b] = jO[k, a, b]
                At[a] = jOt[k, a]
        for a in range(3):
            t[k + 1, a] = t[p, a] + R[p, a, 0] * At[0] + R[p, a, 1] * At[1] + R[p, a, 2] * At[2]
            for b in range(3):
                R[k + 1, a, b] = R[p, a, 0] * A[0, b] + R[p, a, 1] * A[1, b] + R[p, a, 2] * A[2, b]


@jit
def _place(kind, g, R, t, w):
    """Shape record ``g`` (local) moved by ``(R, t)`` into ``w``."""
    for a in range(3):
        w[a] = R[a, 0] * g[0] + R[a, 1] * g[1] + R[a, 2] * g[2] + t[a]
    if kind == BOX:
        for i in range(3):
            o = 3 + 3 * i
            for a in range(3):
                w[o + a] = R[a, 0] * g[o] + R[a, 1] * g[o + 1] + R[a, 2] * g[o + 2]
        w[12], w[13], w[14] = g[12], g[13], g[14]
    else:
        for a in range(3):
            w[3 + a] = R[a, 0] * g[3] + R[a, 1] * g[4] + R[a, 2] * g[5] + t[a]
        w[6] = g[6]


@jit
def _scale(kind, w):
    """A length that bounds the record's coordinates' round-off (extent and position)."""
    c = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if kind == BOX:
        return c + w[12] + w[13] + w[14]
    return c + math.sqrt(w[3] * w[3] + w[4] * w[4] + w[5] * w[5]) + w[6]


@jit
def _support(kind, w, nx, ny, nz):
    """``max over the shape of x . n`` for unit ``n``."""
    if kind == BOX:
        s = _dot(w[0], w[1], w[2], nx, ny, nz)
        for i in range(3):
            o = 3 + 3 * i
            s += w[12 + i] * abs(_dot(w[o], w[o + 1], w[o + 2], nx, ny, nz))
        return s
    d0 = _dot(w[0], w[1], w[2], nx, ny, nz)
    d1 = _dot(w[3], w[4], w[5], nx, ny, nz)
    if kind != CYLINDER:  # capsule, sphere (p0 = p1)
        return max(d0, d1) + w[6]
    ux, uy, uz = w[3] - w[0], w[4] - w[1], w[5] - w[2]
    L = math.sqrt(ux * ux + uy * uy + uz * uz)
    un = _dot(ux, uy, uz, nx, ny, nz) / L if L > 0 else 0.0
    return 0.5 * (d0 + d1) + 0.5 * L * abs(un) + w[6] * math.sqrt(max(1.0 - un * un, 0.0))


@jit
def _project(kind, w, x, y, z):
    """The point of the shape closest to ``(x, y, z)`` (a point that lies in the shape)."""
    if kind == BOX:
        rx, ry, rz = x - w[0], y - w[1], z - w[2]
        ox, oy, oz = w[0], w[1], w[2]
        for i in range(3):
            o = 3 + 3 * i
            e = w[12 + i]
            li = _clip(_dot(rx, ry, rz, w[o], w[o + 1], w[o + 2]), -e, e)
            ox += li * w[o]
            oy += li * w[o + 1]
            oz += li * w[o + 2]
        return ox, oy, oz
    ux, uy, uz = w[3] - w[0], w[4] - w[1], w[5] - w[2]
    uu = ux * ux + uy * uy + uz * uz
    s = _dot(x - w[0], y - w[1], z - w[2], ux, uy, uz) / uu if uu > 0 else 0.0
    s = _clip(s, 0.0, 1.0)
    bx, by, bz = w[0] + s * ux, w[1] + s * uy, w[2] + s * uz
    fx, fy, fz = x - bx, y - by, z - bz
    if kind == CYLINDER and uu > 0:  # the radial part only: the axial clamp keeps it between faces
        a = _dot(fx, fy, fz, ux, uy, uz) / uu
        fx, fy, fz = fx - a * ux, fy - a * uy, fz - a * uz
    n2 = fx * fx + fy * fy + fz * fz
    k = min(1.0, w[6] / math.sqrt(n2)) if n2 > 0 else 1.0
    return bx + k * fx, by + k * fy, bz + k * fz


@jit
def _capsules(kind, w, cap):
    """Outer (``cap[0:7]``) and inner (``cap[7:14]``) capsules ``p0, p1, r`` of a shape."""
    if kind == BOX:
        ax = 0
        if w[13] > w[12 + ax]:
            ax = 1
        if w[14] > w[12 + ax]:
            ax = 2
        e1 = w[12 + ax]
        o1, o2 = w[12 + (ax + 1) % 3], w[12 + (ax + 2) % 3]
        emin = min(o1, o2)
        r_out = math.sqrt(o1 * o1 + o2 * o2)
        o = 3 + 3 * ax
        for a in range(3):
            cap[a] = w[a] - e1 * w[o + a]
            cap[3 + a] = w[a] + e1 * w[o + a]
            cap[7 + a] = w[a] - (e1 - emin) * w[o + a]
            cap[10 + a] = w[a] + (e1 - emin) * w[o + a]
        cap[6] = r_out
        cap[13] = emin
        return
    for a in range(6):
        cap[a] = cap[7 + a] = w[a]
    cap[6] = cap[13] = w[6]
    if kind == CYLINDER:
        r = w[6]
        ux, uy, uz = w[3] - w[0], w[4] - w[1], w[5] - w[2]
        L = math.sqrt(ux * ux + uy * uy + uz * uz)
        if L > 2.0 * r * (1 + 1e-6):  # axis shortened by the radius at both ends
            f = r / L
            cap[7], cap[8], cap[9] = w[0] + f * ux, w[1] + f * uy, w[2] + f * uz
            cap[10], cap[11], cap[12] = w[3] - f * ux, w[4] - f * uy, w[5] - f * uz
        else:  # the inscribed sphere
            for a in range(3):
                cap[7 + a] = cap[10 + a] = 0.5 * (w[a] + w[3 + a])
            cap[13] = 0.5 * L


@jit
def _capsule_distance(c, oa, d, ob):
    """Distance of capsules ``c[oa:oa + 7]`` and ``d[ob:ob + 7]`` and the closest point's
    parameter ``s`` on the first's axis (``geometry.primitives.segment_params_v3``)."""
    d1x, d1y, d1z = c[oa + 3] - c[oa], c[oa + 4] - c[oa + 1], c[oa + 5] - c[oa + 2]
    d2x, d2y, d2z = d[ob + 3] - d[ob], d[ob + 4] - d[ob + 1], d[ob + 5] - d[ob + 2]
    rx, ry, rz = c[oa] - d[ob], c[oa + 1] - d[ob + 1], c[oa + 2] - d[ob + 2]
    a = _dot(d1x, d1y, d1z, d1x, d1y, d1z)
    e = _dot(d2x, d2y, d2z, d2x, d2y, d2z)
    b = _dot(d1x, d1y, d1z, d2x, d2y, d2z)
    cc = _dot(d1x, d1y, d1z, rx, ry, rz)
    f = _dot(d2x, d2y, d2z, rx, ry, rz)
    denom = a * e - b * b
    s = 0.0
    if denom > 1e-12 * a * e:
        s = _clip((b * f - cc * e) / denom, 0.0, 1.0)
    t = _clip((b * s + f) / e, 0.0, 1.0) if e != 0 else 0.0
    s = _clip((b * t - cc) / a, 0.0, 1.0) if a != 0 else 0.0
    t = _clip((b * s + f) / e, 0.0, 1.0) if e != 0 else 0.0
    gx, gy, gz = rx + s * d1x - t * d2x, ry + s * d1y - t * d2y, rz + s * d1z - t * d2z
    return math.sqrt(gx * gx + gy * gy + gz * gz) - c[oa + 6] - d[ob + 6], s


DECIDE, REFINE, MINIMUM = 0, 1, 2  # what pass 2 refines (see decide)


@jit
def _setup(s, kinds, frames, geom, R, t, W, extra, wa, wb, ca, cb):
    """Shape pair ``s`` placed (``wa``, ``wb``: world records; ``ca``, ``cb``: their capsules):
    ``(outer capsule distance, its closest point's parameter on A's axis, round-off slack)``.
    Robot frame 0 is the world (frame ``W`` of ``R``, ``t``), frame ``f >= 1`` kinematics frame
    ``f - 1``."""
    ka, kb = kinds[s, 0], kinds[s, 1]
    fa, fb = frames[s, 0], frames[s, 1]
    _place(ka, geom[s, 0], R[W if fa == 0 else fa - 1], t[W if fa == 0 else fa - 1], wa)
    _place(kb, geom[s, 1], R[W if fb == 0 else fb - 1], t[W if fb == 0 else fb - 1], wb)
    _capsules(ka, wa, ca)
    _capsules(kb, wb, cb)
    cap, sa = _capsule_distance(ca, 0, cb, 0)
    return cap, sa, SLACK_ULPS * EPS * (_scale(ka, wa) + _scale(kb, wb) + extra)


@jit
def _refine(ka, wa, kb, wb, x0, y0, z0, lo, up, slack, thr, tol, mode, rounds):
    """Alternating projection from ``(x0, y0, z0)`` (a point of A's axis): each round's two points
    lie in A and B (their distance bounds the signed distance from above) and the direction
    between them gives a support lower bound. Stops when the bounds decide against ``thr``
    (``DECIDE``), when they are within ``tol`` (``REFINE``), and also when the lower bound reaches
    ``thr`` (``MINIMUM``: the pair is not the closest). Returns ``(lo, up, rounds run)``."""
    bx, by, bz = _project(kb, wb, x0, y0, z0)
    for i in range(rounds):
        ax, ay, az = _project(ka, wa, bx, by, bz)
        bx, by, bz = _project(kb, wb, ax, ay, az)
        gx, gy, gz = bx - ax, by - ay, bz - az
        gg = gx * gx + gy * gy + gz * gz
        g = math.sqrt(gg)
        up = min(up, g + slack)
        if gg > 0:
            nx, ny, nz = gx / g, gy / g, gz / g
            sep = -_support(ka, wa, nx, ny, nz) - _support(kb, wb, -nx, -ny, -nz)
            lo = max(lo, sep - slack)
        if mode == DECIDE:
            if lo >= thr or up < thr:
                return lo, up, i + 1
        elif up - lo <= tol or (mode == MINIMUM and lo >= thr):
            return lo, up, i + 1
    return lo, up, rounds


@jit
def decide(q, T, thr, mode, tol, rounds, has_world, jtype, jparent, jO, jOt, jB, jC, jOu, jq, joff,
           kinds, frames, geom, closed, owner, q_lower, q_upper, lo_s, up_s, out, work):  # fmt: skip
    """Fill ``out`` as ``realtime.decide_fn`` lays out its vector (``lo_s``, ``up_s``: every shape
    pair's bounds; ``closed``: the pairs of two closed-form kinds, whose capsule distance is
    exact). Pass 2 refines, by ``mode``: ``DECIDE`` the shape pairs whose bounds straddle
    their threshold, until they decide (none once an abort is certain); ``REFINE`` every shape
    pair until its bounds are within ``tol``; ``MINIMUM`` the shape pairs that may be the closest
    (lower bound below every upper bound so far), until within ``tol`` or out of the running.
    ``out[8]``: how many shape pairs pass 2 left undecided (not within ``tol``). ``work``: scratch
    of ``12 (J + 2) + 72`` floats for ``J`` joints (no allocation per call)."""
    P = thr.shape[0]
    S = kinds.shape[0]
    inf = np.inf
    finite = True
    for i in range(q.shape[0]):
        if not math.isfinite(q[i]):
            finite = False
    for a in range(4):
        for b in range(4):
            if not math.isfinite(T[a, b]):
                finite = False
    # joint limits
    lim, a_lim = inf, 0
    for i in range(q.shape[0]):
        m = min(q[i] - q_lower[i], q_upper[i] - q[i])
        if math.isnan(m):
            m = -inf
        if m < lim:
            lim, a_lim = m, i
    if not finite:
        for i in range(P):
            out[9 + i] = -inf
            out[9 + P + i] = -inf
        out[0], out[1], out[2], out[3] = -inf, -inf, lim, -inf
        out[4], out[5], out[6], out[7], out[8] = 0.0, 0.0, a_lim, 0.0, 0.0
        for s in range(S):
            lo_s[s] = up_s[s] = -inf
        return
    J = jtype.shape[0]
    F = J + 2  # the kinematics frames and the world
    R = work[: 9 * F].reshape((F, 3, 3))
    t = work[9 * F : 12 * F].reshape((F, 3))
    o = 12 * F
    A = work[o : o + 9].reshape((3, 3))
    At = work[o + 9 : o + 12]
    wa = work[o + 12 : o + 28]
    wb = work[o + 28 : o + 44]
    ca = work[o + 44 : o + 58]
    cb = work[o + 58 : o + 72]
    _fk(q, jtype, jparent, jO, jOt, jB, jC, jOu, jq, joff, R, t, A, At)
    extra = 0.0
    W = J + 1  # the world frame in the base frame: the inverse of T_world_base
    if has_world:
        for a in range(3):
            for b in range(3):
                R[W, a, b] = T[b, a]
        for a in range(3):
            t[W, a] = -(T[0, a] * T[0, 3] + T[1, a] * T[1, 3] + T[2, a] * T[2, 3])
        extra = math.sqrt(T[0, 3] ** 2 + T[1, 3] ** 2 + T[2, 3] ** 2)
    aborting = False
    n_open = 0
    # pass 1: the cheap bounds of every shape pair (pass 2 refines only where they straddle)
    for s in range(S):
        cap, _, slack = _setup(s, kinds, frames, geom, R, t, W, extra, wa, wb, ca, cb)
        if closed[s]:
            lo_s[s] = up_s[s] = cap  # the exact distance, as the pair kernel computes it
        else:
            inner, _ = _capsule_distance(ca, 7, cb, 7)
            lo_s[s], up_s[s] = cap - slack, inner + slack
            th = thr[owner[s]]
            if up_s[s] < th:
                aborting = True
    # pass 2: projection rounds where needed (see the docstring)
    best = inf
    if mode == MINIMUM:
        for s in range(S):
            best = min(best, up_s[s])
    for s in range(S):
        if closed[s]:
            continue
        ka, kb = kinds[s, 0], kinds[s, 1]
        th = thr[owner[s]] if mode == DECIDE else best
        if mode == DECIDE:
            if aborting or lo_s[s] >= th or up_s[s] < th:
                continue
        elif up_s[s] - lo_s[s] <= tol or (mode == MINIMUM and lo_s[s] >= best):
            continue
        _, sa, slack = _setup(s, kinds, frames, geom, R, t, W, extra, wa, wb, ca, cb)
        x0 = ca[0] + sa * (ca[3] - ca[0])
        y0 = ca[1] + sa * (ca[4] - ca[1])
        z0 = ca[2] + sa * (ca[5] - ca[2])
        lo, up, _ = _refine(ka, wa, kb, wb, x0, y0, z0, lo_s[s], up_s[s], slack, th, tol, mode,
                            rounds)  # fmt: skip
        lo_s[s], up_s[s] = lo, up
        if mode == DECIDE:
            if up < th:
                aborting = True
            elif lo < th:
                n_open += 1
        else:
            best = min(best, up)
            if up - lo > tol and not (mode == MINIMUM and lo >= best):
                n_open += 1
    # per body pair: the minimum over its shape pairs, less its threshold
    for i in range(P):
        out[9 + i] = inf
        out[9 + P + i] = inf
    for s in range(S):
        p = owner[s]
        if lo_s[s] < out[9 + p]:
            out[9 + p] = lo_s[s]
        if up_s[s] < out[9 + P + p]:
            out[9 + P + p] = up_s[s]
    lo_min, a_lo, up_min, a_up = inf, 0, inf, 0
    for i in range(P):
        m0 = out[9 + i] - thr[i]
        m1 = out[9 + P + i] - thr[i]
        if math.isnan(m0):
            m0 = -inf
        if math.isnan(m1):
            m1 = -inf
        out[9 + i], out[9 + P + i] = m0, m1
        if m0 < lo_min:
            lo_min, a_lo = m0, i
        if m1 < up_min:
            up_min, a_up = m1, i
    out[0], out[1], out[2], out[3] = lo_min, up_min, lim, 0.0
    out[4], out[5], out[6], out[7], out[8] = a_lo, a_up, a_lim, 0.0, n_open
