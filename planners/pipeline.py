"""The planning pipeline behind :meth:`planners.trajopt.Planner.plan_many`.

For a batch of start-goal problems:

1. **Honest failures first.** A start or goal closer than the margin (exact distances) fails at
   once; so does a problem whose start and goal lie on opposite sides of a proven wall
   (:mod:`planners.walls`: on the paper arm, the joint-4 fold).
2. **Global stage.** :func:`planners.connect.rrt_connect` finds a certified piecewise-linear path for
   every remaining problem (all problems' edges in the same compiled calls), within the time limit;
   :func:`planners.connect.shortcut` shortens it.
3. **Smoothing.** The path, resampled to ``options.n_waypoints``, seeds the optax optimiser
   (``n_seeds`` lanes per problem: the path and perturbed copies, vmapped over seeds and over
   ``smooth_batch`` problems), which smooths it and pushes the links apart to ``margin + buffer``.
4. **Timing and judgement.** Each optimised lane becomes a B-spline trajectory within the velocity
   and acceleration limits (:mod:`planners.timing`); the dense exact verification
   (:mod:`planners.verify`) of the samples, with the chord deviation added to the margin, decides.
   The best lane is verified first, then the global stage's own path run stop-and-go, then the
   other lanes. A result is a success only when the verification says so.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from planners import connect, timing
from planners.result import PlanResult

ROWS = 513  # samples of a returned trajectory
_ROW_PAD = 128  # verified arrays are padded to a multiple of this (few compiled shapes)
PLAN_BUFFER = 0.0  # metres: the global stage walks at margin + this


def run(
    pl, starts, goals, key, time_limit: float, stats: dict | None = None, smooth: bool = True
) -> list:
    """Plan every problem (``(B, dof)`` radians, already validated); see the module docstring.

    ``stats``, when given, receives the wall time of each stage (seconds) and counters. With
    ``smooth=False`` the global stage's path is timed stop-and-go and verified, without the
    optimiser."""
    t0 = time.perf_counter()
    B = starts.shape[0]
    out: list = [None] * B
    msg: list = [""] * B
    # 1. Ends and walls.
    d_ends = pl.pair_clearances(np.concatenate([starts, goals]))
    for b in range(B):
        for name, d in (("start", d_ends[b]), ("goal", d_ends[B + b])):
            if not msg[b] and not (d.min() >= pl.margin):
                a, c = pl.robot.pair_names[int(np.argmin(d))]
                msg[b] = (
                    f"no path: the {name} is closer than the margin ({float(d.min()):.4g} m < "
                    f"{pl.margin:.4g} m, pair {a}-{c})"
                )
    bound = np.full(B, np.nan)  # what a failure reports as its clearance, and its pair
    pair = np.argmin(np.minimum(d_ends[:B], d_ends[B:]), axis=1)
    for b in range(B):
        if msg[b]:
            bound[b] = min(d_ends[b].min(), d_ends[B + b].min())
            continue
        w = pl.blocking_wall(starts[b], goals[b])
        if w is not None:
            bound[b], pair[b] = w.bound, w.pair  # every path crosses it: none is clearer
            a, c = pl.robot.pair_names[w.pair]
            msg[b] = (
                f"no path: {pl.robot.joint_names[w.joint]} = {np.degrees(w.value):.1f} deg is a "
                f"wall (pair {a}-{c} closer than the margin whatever the other joints do) "
                "between the start and the goal"
            )
    todo = [b for b in range(B) if not msg[b]]
    # The ends' clearance (less a round-off allowance) is what edges at the ends may assume.
    m_ends = np.clip(d_ends.min(axis=1) - 1e-4, pl.margin, pl.margin + PLAN_BUFFER)
    stats = {} if stats is None else stats
    stats["ends_walls_s"] = time.perf_counter() - t0
    # 2. Global stage.
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel()[-1:])
    paths: list = [None] * B
    if todo:
        walker = pl.walker  # (compiled on first use, outside the search's time limit)
        res = connect.rrt_connect(
            walker,
            starts[todo],
            goals[todo],
            pl.robot.q_lower,
            pl.robot.q_upper,
            pl.joint_scale,
            time_limit=time_limit,
            plan_margin=pl.margin + PLAN_BUFFER,
            end_margins=(m_ends[:B][todo], m_ends[B:][todo]),
            rng=rng,
        )
        m_short = np.minimum(m_ends[:B][todo], m_ends[B:][todo])
        found = connect.shortcut(pl.walker, res.paths, pl.joint_scale, margins=m_short, rng=rng)
        for b, p in zip(todo, found, strict=True):
            if p is None:
                msg[b] = f"no path found within the time limit ({time_limit:g} s)"
            else:
                paths[b] = p
        stats["rounds"] = res.rounds
    stats["global_s"] = time.perf_counter() - t0 - stats["ends_walls_s"]
    todo = [b for b in range(B) if paths[b] is not None]
    t1 = time.perf_counter()
    # 3. Smoothing, all problems and seeds together.
    lanes = {}
    n_lanes = pl.n_seeds if smooth else 0
    if todo and smooth:
        q_opt, iters, feasible, length = pl.smooth(
            starts[todo], goals[todo], [paths[b] for b in todo], rng
        )
        for k, b in enumerate(todo):
            order = np.lexsort((length[k], ~feasible[k]))
            lanes[b] = [(q_opt[k, i], int(iters[k, i])) for i in order]
    stats["smooth_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    # 4. Timing and verification, one candidate of every unsolved problem per round: the best
    # lane, then the global stage's path run stop-and-go (certified already: it almost always
    # verifies, where a problem's other lanes mostly fail with its best one), then the other lanes.
    cands = {b: [*(lanes[b][:1] if b in lanes else []), None, *lanes.get(b, [])[1:]] for b in todo}
    chosen: dict = {}
    fallback: dict = {}
    for r in range(n_lanes + 1):
        batch = []
        for b in todo:
            if b in chosen or r >= len(cands[b]):
                continue
            if cands[b][r] is not None:
                q, it = cands[b][r]
                tr = timing.bspline_trajectory(q, pl.velocity_limits, pl.acceleration_limits, ROWS)
            else:
                it = 0
                tr = timing.stop_and_go(paths[b], pl.velocity_limits, pl.acceleration_limits, ROWS)
            batch.append((b, tr, it, cands[b][r] is None))
        if not batch:
            break
        vers = pl.verify_many(
            [tr.q for _, tr, _, _ in batch],
            [pl.margin + timing.chord_deviation(pl.reach, tr.deviation) for _, tr, _, _ in batch],
        )
        for (b, tr, it, stop_and_go), v in zip(batch, vers, strict=True):
            if bool(v.ok):
                chosen[b] = (tr, it, v)
            elif stop_and_go:
                fallback[b] = (tr, it, v)
    for b in todo:
        if b not in chosen:  # nothing verified: the global stage's own path is reported
            chosen[b] = fallback[b]
    stats["verify_s"] = time.perf_counter() - t1
    stats["fallback"] = sum(int(chosen[b][1] == 0) for b in chosen)
    elapsed = time.perf_counter() - t0
    for b in range(B):
        if b in chosen:
            tr, it, v = chosen[b]
            ok = bool(v.ok)
            out[b] = PlanResult(
                q=tr.q,
                t=tr.t,
                success=ok,
                clearance=float(v.clearance),
                iterations=it,
                time_s=elapsed / B,
                path_length=float(np.sum(np.linalg.norm(np.diff(tr.q, axis=0), axis=1))),
                worst_pair=tuple(pl.robot.pair_names[int(v.worst_pair)]),
                message=""
                if ok
                else "no verified trajectory: best certified clearance "
                f"{float(v.clearance):.4g} m < margin {pl.margin:.4g} m",
                max_acceleration=tr.max_acceleration,
                max_jerk=tr.max_jerk,
            )
        else:
            q = np.stack([starts[b], goals[b]])
            out[b] = PlanResult(
                q=q,
                t=np.zeros(2),
                success=False,
                clearance=float(bound[b]),
                iterations=0,
                time_s=elapsed / B,
                path_length=float(np.linalg.norm(q[1] - q[0])),
                worst_pair=tuple(pl.robot.pair_names[int(pair[b])]),
                message=msg[b],
            )
    return out


def smooth_seeds(path: np.ndarray, n_waypoints: int, n_seeds: int, scale, rng) -> np.ndarray:
    """``(n_seeds, N, dof)`` initial trajectories from a certified path: the path resampled
    uniformly in length, then copies with a small random bend (zero at the ends)."""
    base = connect.resample(path, n_waypoints, scale)
    out = np.repeat(base[None], n_seeds, axis=0)
    if n_seeds > 1:
        taper = np.sin(np.linspace(0.0, np.pi, n_waypoints))[None, :, None]
        # Bends of a few centimetres of motion per joint.
        noise = rng.normal(size=(n_seeds - 1, 1, path.shape[1])) * (0.05 / np.asarray(scale))
        out[1:] += taper * noise
    return out


def pad_rows(q: np.ndarray) -> np.ndarray:
    """``q`` padded with copies of its last row to a multiple of ``_ROW_PAD`` rows."""
    target = -(-q.shape[0] // _ROW_PAD) * _ROW_PAD
    return np.concatenate([q, np.repeat(q[-1:], target - q.shape[0], axis=0)])
