"""The global stage: a batched RRT-Connect whose edges are certified by conservative advancement.

An edge from ``qa`` to ``qb`` is walked from ``s = 0`` towards ``s = 1`` (``q(s) = qa + s (qb - qa)``)
with steps that are safe by construction: at ``q(s)`` a lower bound ``d_p`` of every checked pair's
distance is known (:func:`jaxcollide.bounds.pair_lower_bounds`: capsules and separating axes, never
above the exact distance; the exact distances at a step where that bound is below the margin),
and pair p's distance changes by at most ``L_p = sum_j rho[p, j] |qb_j -
qa_j|`` per unit of ``s`` (``rho`` = :func:`jaxcollide.monitor.motion_radii`, the monitor's eq. 3
reach; the argument is the one of :mod:`planners.verify`). So every point of ``[s, s + ds]`` with
``ds = min_p (d_p - margin) / L_p`` is at least ``margin`` clear, and the walk has certified the
whole prefix ``[0, s]`` when it stops. It stops at ``s = 1``, when a step would be shorter than
``min_step`` metres of motion (an obstacle ahead: the edge is blocked), or after ``max_steps``
steps. Far from obstacles the steps are long, so an edge costs a few bound evaluations.

:class:`EdgeWalker` runs ``lanes`` such walks in lockstep in one compiled call (two fixed shapes,
``narrow`` lanes for a call of few edges: no recompilation whatever the problem). :func:`rrt_connect` grows two trees per problem, for many
problems at once: each round draws random targets, extends the nearest nodes towards them and tries
to connect every new node to the other tree, all edges of all problems in the same call. A path is
then shortened by :func:`shortcut` (random shortcuts, checked in batches). The result is a
piecewise-linear path with every segment certified at the margin; :mod:`planners.trajopt` smooths it
and :mod:`planners.verify` judges the final trajectory.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide import bounds
from jaxcollide.check import pair_distances

Array = jax.Array


class Walk(NamedTuple):
    """Result of :meth:`EdgeWalker.walk` for each lane (host NumPy arrays).

    Attributes:
        s: how far along the edge the walk certified (``[0, s]`` is clear), in ``[0, 1]``.
        s_node: the last position reached with every pair at least ``margin + node_slack`` clear
            (a good place for a new tree node), ``<= s``.
        done: ``s == 1``: the whole edge is certified.
    """

    s: np.ndarray
    s_node: np.ndarray
    done: np.ndarray


class EdgeWalker:
    """Certified straight-edge walks for one robot and margin, ``lanes`` edges per compiled call.

    Args:
        robot: a :class:`jaxcollide.robot.Robot`.
        margin: required clearance (metres).
        reach: ``(P, dof)`` per-pair reach (:func:`jaxcollide.monitor.motion_radii`).
        lanes: edges per call (padding lanes are zero-length edges, done at once).
        max_steps: steps per call; a lane still walking then returns its certified prefix.
        min_step: metres of motion below which a step counts as blocked.
        node_slack: extra clearance (metres) a position needs to become a tree node.
        exact_below: a step where some lane's bound is less than this above its margin uses the
            exact distances (None: bounds only; default: where a bound alone would stop a lane).
            Near contact the bound can be off by up to a radius; without it an end whose bound
            is below the margin could not be left at all.
        exact_lanes: up to this many such lanes get the exact distances in a call of their own
            size (the other lanes keep their bounds); more, and every lane gets them.
        narrow: a call of at most this many edges runs in a program of this many lanes (0: every
            call has ``lanes``): on a CPU a step's cost grows with its lanes, padding included.
    """

    def __init__(
        self,
        robot,
        margin: float,
        reach: np.ndarray,
        *,
        lanes: int = 64,
        max_steps: int = 48,
        min_step: float = 2e-3,
        node_slack: float = 0.01,
        exact_below: float | None = 0.0,
        exact_lanes: int = 8,
        narrow: int = 16,
    ):
        self.robot = robot
        self.margin = float(margin)
        self.lanes = int(lanes)
        self.narrow = min(max(int(narrow), 0), self.lanes)
        self.dof = robot.dof
        dt = jnp.result_type(float)
        self._dt = dt
        reach_j = jnp.asarray(reach, dt)
        slack = jnp.asarray(node_slack, dt)
        exact_max = max(1, int(exact_lanes))

        def walk(qa, qb, m):
            n_exact = min(exact_max, qa.shape[0])
            m = m[:, None]  # (R, 1) each lane's required clearance
            dq = qb - qa  # (R, dof)
            L = jnp.abs(dq) @ reach_j.T  # (R, P) metres of pair motion per unit of s
            L_max = jnp.max(L, axis=1)
            ds_min = min_step / jnp.maximum(L_max, 1e-30)

            def cond(c):
                k, _, _, active = c
                return (k < max_steps) & jnp.any(active)

            def body(c):
                k, s, s_node, active = c
                q = qa + s[:, None] * dq
                d = bounds.pair_lower_bounds(robot, q)  # (R, P) <= exact
                if exact_below is not None:
                    # Where a walking lane's bound is within exact_below of its margin, the exact
                    # distances: the larger of two values <= the truth. Up to exact_lanes such
                    # lanes are gathered into a small call, more run all lanes at once (the exact
                    # kernels' cost grows with the lanes: a Panda's 64 cost ~10x its 8).
                    near = active & (jnp.min(d - m, axis=1) < exact_below)
                    n_near = jnp.sum(near)

                    def few(d):
                        (idx,) = jnp.nonzero(near, size=n_exact, fill_value=0)
                        # A filler index repeats lane 0: the maximum with its own exact
                        # distances is still at most the truth.
                        return d.at[idx].max(pair_distances(robot, q[idx]))

                    d = jax.lax.cond(
                        n_near == 0,
                        lambda d: d,
                        lambda d: jax.lax.cond(
                            n_near <= n_exact,
                            few,
                            lambda d: jnp.maximum(d, pair_distances(robot, q)),
                            d,
                        ),
                        d,
                    )
                gap = d - m
                gap = jnp.where(jnp.isnan(gap), -jnp.inf, gap)
                ds = jnp.min(jnp.where(L > 0, gap / jnp.maximum(L, 1e-30), jnp.inf), axis=1)
                ds = jnp.where(jnp.min(gap, axis=1) < 0, -1.0, ds)  # inside the margin: stop
                good = jnp.min(gap, axis=1) >= slack
                s_node = jnp.where(active & good, s, s_node)
                ok = active & (ds >= ds_min)
                s_new = jnp.where(ok, jnp.minimum(1.0, s + ds), s)
                still = ok & (s_new < 1.0)
                return k + 1, s_new, s_node, still

            R = qa.shape[0]
            zero = jnp.zeros((R,), dt)
            active = L_max > 0
            s0 = jnp.where(active, zero, 1.0)
            _, s, s_node, _ = jax.lax.while_loop(cond, body, (0, s0, zero, active))
            # A lane that reached s = 1 is certified to its end; its end is a node if clear enough
            # (checked by the caller's next walk from it).
            return s, s_node

        self._walk = jax.jit(walk)

    def walk(self, qa: np.ndarray, qb: np.ndarray, margin=None) -> Walk:
        """Walk ``n`` edges ``qa[i] -> qb[i]`` (``(n, dof)``), ``lanes`` per compiled call, each
        certified at its own ``margin[i]`` (default: the walker's margin; never below it)."""
        qa = np.asarray(qa, np.float64).reshape(-1, self.dof)
        qb = np.asarray(qb, np.float64).reshape(-1, self.dof)
        n = qa.shape[0]
        m_all = np.full(n, self.margin) if margin is None else np.asarray(margin, np.float64)
        if not np.all(m_all >= self.margin):
            raise ValueError("EdgeWalker.walk: a lane margin below the walker's margin")
        s_all, n_all = np.zeros(n), np.zeros(n)
        for lo in range(0, n, self.lanes):
            hi = min(lo + self.lanes, n)
            R = self.narrow if hi - lo <= self.narrow else self.lanes
            a = np.zeros((R, self.dof))
            b = np.zeros((R, self.dof))
            a[: hi - lo], b[: hi - lo] = qa[lo:hi], qb[lo:hi]
            m = np.full(R, self.margin)
            m[: hi - lo] = m_all[lo:hi]
            s, sn = jax.device_get(self._walk(*(jnp.asarray(x, self._dt) for x in (a, b, m))))
            s_all[lo:hi], n_all[lo:hi] = s[: hi - lo], sn[: hi - lo]
        return Walk(s=s_all, s_node=n_all, done=s_all >= 1.0)

    def segment_clear(self, qa: np.ndarray, qb: np.ndarray, margin=None) -> np.ndarray:
        """``(n,)`` bool: the whole edge certified (walked to its end, possibly over several calls)."""
        qa = np.asarray(qa, np.float64).reshape(-1, self.dof).copy()
        qb = np.asarray(qb, np.float64).reshape(-1, self.dof)
        m = np.full(qa.shape[0], self.margin) if margin is None else np.asarray(margin, float)
        ok = np.zeros(qa.shape[0], bool)
        todo = np.arange(qa.shape[0])
        for _ in range(8):
            if len(todo) == 0:
                break
            w = self.walk(qa[todo], qb[todo], m[todo])
            ok[todo[w.done]] = True
            moved = (~w.done) & (w.s > 0.05)
            # Continue from the certified prefix (the prefix and the rest together cover the edge).
            qa[todo[moved]] += w.s[moved, None] * (qb[todo[moved]] - qa[todo[moved]])
            todo = todo[moved]
        return ok


class ConnectResult(NamedTuple):
    """Result of :func:`rrt_connect` per problem.

    Attributes:
        paths: per problem, the ``(K, dof)`` certified path (start first, goal last) or None.
        rounds: rounds run.
        nodes: nodes in both trees at the end, per problem.
        time_s: wall time (seconds).
    """

    paths: list
    rounds: int
    nodes: list
    time_s: float


class _Tree:
    """Nodes, parents and each node's margin (the clearance its edges may assume: the planning
    margin, or less near a root closer than that)."""

    def __init__(self, root: np.ndarray, root_margin: float, cap: int = 1 << 14):
        self.q = np.zeros((cap, root.shape[0]))
        self.parent = np.full(cap, -1, np.int64)
        self.m = np.zeros(cap)
        self.q[0], self.m[0] = root, root_margin
        self.n = 1

    def add(self, q: np.ndarray, parent: np.ndarray, m: np.ndarray) -> np.ndarray:
        k = min(len(q), len(self.q) - self.n)
        idx = np.arange(self.n, self.n + k)
        self.q[idx], self.parent[idx], self.m[idx] = (
            q[:k],
            parent[:k],
            np.broadcast_to(m, len(q))[:k],
        )
        self.n += k
        return idx

    def nearest(self, x: np.ndarray, scale: np.ndarray) -> np.ndarray:
        d = np.abs(self.q[None, : self.n] - x[:, None]) @ scale  # weighted L1 (metres of motion)
        return np.argmin(d, axis=1)

    def branch(self, i: int) -> list:
        out = []
        while i >= 0:
            out.append(self.q[i])
            i = int(self.parent[i])
        return out  # node first, root last


def rrt_connect(
    walker: EdgeWalker,
    starts: np.ndarray,
    goals: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    scale: np.ndarray,
    *,
    time_limit: float = 5.0,
    extend: float = 20.0,
    plan_margin: float | None = None,
    end_margins: tuple | None = None,
    node_slack: float = 0.01,
    rng: np.random.Generator | None = None,
) -> ConnectResult:
    """Bidirectional RRT (RRT-Connect) for ``B`` problems at once, every edge certified.

    Args:
        walker: the certified edge walks (its ``lanes`` edges run per compiled call).
        starts, goals: ``(B, dof)``; each must be at least the margin clear (not checked here).
        q_lower, q_upper: ``(dof,)`` the sampling box.
        scale: ``(dof,)`` metres of motion per joint unit (the distance for nearest neighbours).
        time_limit: seconds for all problems together; unsolved problems get None.
        extend: longest extension towards a random target (metres of motion).
        plan_margin: the clearance edges are walked at (default the walker's margin); a larger
            one leaves room for the smoothing. Never below the walker's margin.
        end_margins: ``((B,), (B,))`` the margins edges at the start and at the goal may assume
            (between the walker's margin and ``plan_margin``, e.g. the ends' clearances): a tree
            node ``node_slack`` clearer than its edge's margin may assume that much more.
        rng: NumPy generator (default seeded with 0).

    Round 0 walks the straight line start -> goal of every problem; each later round draws random
    targets (one in ten is the other tree's root), extends each problem's current tree towards
    them, walks every new node towards its nearest node in the other tree (a connection when the
    walk reaches it; otherwise its certified prefix joins the other tree), then swaps the trees.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    t0 = time.perf_counter()
    starts = np.asarray(starts, np.float64)
    goals = np.asarray(goals, np.float64)
    B, dof = starts.shape
    lo, hi = np.asarray(q_lower, np.float64), np.asarray(q_upper, np.float64)
    scale = np.asarray(scale, np.float64)
    mp = walker.margin if plan_margin is None else max(float(plan_margin), walker.margin)
    if end_margins is None:
        m_s = m_g = np.full(B, mp)
    else:
        m_s, m_g = (np.clip(np.asarray(x, np.float64), walker.margin, mp) for x in end_margins)
    paths: list = [None] * B
    w = walker.walk(starts, goals, np.minimum(m_s, m_g))
    for b in np.flatnonzero(w.done):
        paths[b] = np.stack([starts[b], goals[b]])
    trees = [[_Tree(starts[b], m_s[b]), _Tree(goals[b], m_g[b])] for b in range(B)]
    rounds = 1
    while time.perf_counter() - t0 < time_limit:
        todo = [b for b in range(B) if paths[b] is None]
        if not todo:
            break
        per = max(1, walker.lanes // len(todo))
        side = rounds % 2
        # -- extend tree A of each problem towards random targets
        qa, qb, owner, par, lane_m = [], [], [], [], []
        for b in todo:
            A, Bt = trees[b][side], trees[b][1 - side]
            x = rng.uniform(lo, hi, size=(per, dof))
            x[rng.random(per) < 0.1] = Bt.q[0]  # goal bias: the other tree's root
            near = A.nearest(x, scale)
            qn = A.q[near]
            step = np.abs(x - qn) @ scale
            f = np.minimum(1.0, extend / np.maximum(step, 1e-12))[:, None]
            qa.append(qn)
            qb.append(qn + f * (x - qn))
            owner += [b] * per
            par.append(near)
            lane_m.append(A.m[near])
        qa, qb, par = np.concatenate(qa), np.concatenate(qb), np.concatenate(par)
        lane_m = np.concatenate(lane_m)
        owner = np.asarray(owner)
        w = walker.walk(qa, qb, lane_m)
        new_q, new_owner, new_idx = [], [], []
        for b in todo:
            sel = np.flatnonzero((owner == b) & (w.s_node > 0))
            if len(sel) == 0:
                continue
            q_new = qa[sel] + w.s_node[sel, None] * (qb[sel] - qa[sel])
            idx = trees[b][side].add(q_new, par[sel], np.minimum(mp, lane_m[sel] + node_slack))
            new_q.append(q_new[: len(idx)])
            new_owner += [b] * len(idx)
            new_idx.append(idx)
        if new_q:
            # -- connect: walk from the other tree's nearest node towards each new node
            new_q = np.concatenate(new_q)
            new_idx = np.concatenate(new_idx)
            new_owner = np.asarray(new_owner)
            near_b = np.zeros(len(new_q), np.int64)
            for b in set(new_owner.tolist()):
                sel = new_owner == b
                near_b[sel] = trees[b][1 - side].nearest(new_q[sel], scale)
            src = np.stack(
                [trees[b][1 - side].q[i] for b, i in zip(new_owner, near_b, strict=True)]
            )
            m2 = np.array(
                [
                    min(trees[b][1 - side].m[i], trees[b][side].m[j])
                    for b, i, j in zip(new_owner, near_b, new_idx, strict=True)
                ]
            )
            w2 = walker.walk(src, new_q, m2)
            for k in range(len(new_q)):
                b = int(new_owner[k])
                if paths[b] is not None:
                    continue
                A, Bt = trees[b][side], trees[b][1 - side]
                if w2.done[k]:
                    a_branch = A.branch(int(new_idx[k]))[::-1]  # A's root ... new node
                    b_branch = Bt.branch(int(near_b[k]))  # B's nearest ... B's root
                    path = np.stack(a_branch + b_branch)
                    paths[b] = path if side == 0 else path[::-1]
                elif w2.s_node[k] > 0:
                    q = src[k] + w2.s_node[k] * (new_q[k] - src[k])
                    Bt.add(q[None], np.array([near_b[k]]), min(mp, m2[k] + node_slack))
        rounds += 1
    nodes = [trees[b][0].n + trees[b][1].n for b in range(B)]
    for b in range(B):
        if paths[b] is not None:
            paths[b] = _dedup(paths[b])
    return ConnectResult(paths=paths, rounds=rounds, nodes=nodes, time_s=time.perf_counter() - t0)


def _dedup(path: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.any(np.diff(path, axis=0) != 0, axis=1)])
    keep[-1] = True
    return path[keep]


def shortcut(
    walker: EdgeWalker,
    paths: list,
    scale: np.ndarray,
    *,
    rounds: int = 4,
    margins=None,
    rng: np.random.Generator | None = None,
) -> list:
    """Shorten certified paths by certified shortcuts, all paths' candidates in the same calls.

    Each round proposes, per path, random pairs of points on the path (at vertices and inside
    segments), walks the straight edges between them, and splices in the certified ones that save
    the most length without overlapping. The result is still certified segment by segment.
    ``margins``: per path, the clearance shortcuts are walked at (default the walker's margin).
    """
    rng = np.random.default_rng(1) if rng is None else rng
    out = [None if p is None else np.asarray(p, np.float64) for p in paths]
    scale = np.asarray(scale, np.float64)
    for _ in range(rounds):
        todo = [b for b, p in enumerate(out) if p is not None and len(p) > 2]
        if not todo:
            break
        per = max(2, walker.lanes // len(todo))
        cand = []  # (b, u, v, qa, qb): path positions u < v (vertex index + fraction)
        for b in todo:
            p = out[b]
            n = len(p) - 1
            u = np.sort(rng.uniform(0, n, size=(per, 2)), axis=1)
            if per > 2:
                u[0] = [0.0, float(n)]  # the whole path
            for a, c in u:
                if int(c) - int(a) >= 1 or (a == 0 and c == n):
                    cand.append((b, a, c, _at(p, a), _at(p, c)))
        if not cand:
            break
        m = None if margins is None else np.array([margins[c[0]] for c in cand])
        ok = walker.segment_clear(np.stack([c[3] for c in cand]), np.stack([c[4] for c in cand]), m)
        for b in todo:
            mine = [c for c, k in zip(cand, ok, strict=True) if k and c[0] == b]
            p = out[b]
            best, gain = None, 1e-9
            for _, a, c, qa, qc in mine:
                old = _length(p, a, c, scale)
                new = float(np.abs(qc - qa) @ scale)
                if old - new > gain:
                    best, gain = (a, c, qa, qc), old - new
            if best is not None:
                a, c, qa, qc = best
                ia, ic = int(np.floor(a)), int(np.ceil(c))
                out[b] = _dedup(np.concatenate([p[: ia + 1], qa[None], qc[None], p[ic:]]))
    return out


def _at(p: np.ndarray, u: float) -> np.ndarray:
    k = min(int(np.floor(u)), len(p) - 2)
    f = u - k
    return p[k] + f * (p[k + 1] - p[k])


def _length(p: np.ndarray, a: float, c: float, scale: np.ndarray) -> float:
    ia, ic = int(np.floor(a)), int(np.ceil(c))
    pts = np.concatenate([_at(p, a)[None], p[ia + 1 : ic], _at(p, c)[None]])
    return float(np.sum(np.abs(np.diff(pts, axis=0)) @ scale))


def resample(path: np.ndarray, n: int, scale: np.ndarray) -> np.ndarray:
    """``n`` points uniformly spaced in weighted-L1 length along a polyline (ends exact)."""
    path = np.asarray(path, np.float64)
    seg = np.abs(np.diff(path, axis=0)) @ np.asarray(scale, np.float64)
    c = np.concatenate([[0.0], np.cumsum(seg)])
    if c[-1] <= 0:
        return np.repeat(path[:1], n, axis=0)
    u = np.linspace(0.0, c[-1], n)
    k = np.clip(np.searchsorted(c, u, side="right") - 1, 0, len(path) - 2)
    f = np.clip((u - c[k]) / np.maximum(seg[k], 1e-30), 0.0, 1.0)
    out = path[k] + f[:, None] * (path[k + 1] - path[k])
    out[0], out[-1] = path[0], path[-1]
    return out
