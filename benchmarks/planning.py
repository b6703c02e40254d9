"""Planning benchmark: trajectory optimisation (single and batched) against OMPL RRTConnect.

A fixed suite of start-goal problems for the paper arm, generated with a fixed seed: starts uniform
in [-150, 150] deg per joint, goals the start plus a uniform offset in [-90, 90] deg (clipped into
the limits), both ends at least 0.15 m clear (exact checker), q4 on the same side of -90 deg at both
ends (q4 = -90 deg folds the lower boom back onto the upper one: every configuration there collides,
so no path crosses it; checked below on random configurations), and the straight joint-space line
between them self-colliding (exact distance < 0 on 64 samples). Every reported success is a plan the
exact dense certificate verified; the script re-checks each success independently on 8 exact samples per
segment.

Reported: success rate, time per problem (batched: wall time of a chunk / problems in it; single:
one problem per call, on a subset), joint-space path length, the smallest certified clearance over the
successes, and the same for RRTConnect (OMPL 2, exact checker as validity test, certified edges,
OMPL's path simplification) on the same subset.

Usage: ``.venv/bin/python benchmarks/planning.py [--problems 200] [--subset 40] [--rrt-time 5]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _common as C
import jax
import numpy as np

from jaxcollide.check import min_distance_chunked
from jaxcollide.model_file import load_robot
from planners import costs
from planners.batched import rrt_plan
from planners.trajopt import Planner, TrajOptOptions

MARGIN = 0.05
SEED = 20260613


# Exact checks in chunks of 32 configurations: the batched cylinder kernel currently disagrees
# with itself above ~4096 cylinder pairs per call (R2's note in c7031f5).
CHUNK = 32


def exact_fn(robot):
    """Exact per-configuration min distance of ``(n, dof)`` configurations (chunked)."""

    def f(q):
        return np.asarray(min_distance_chunked(robot, np.asarray(q, np.float32), chunk=CHUNK))

    return f


def make_problems(robot, n: int, seed: int = SEED):
    """The fixed suite (see the module docstring): ``(starts, goals)`` ``(n, dof)`` radians."""
    rng = np.random.default_rng(seed)
    cap = jax.jit(jax.vmap(costs.capsule_clearance(robot)))
    exact = exact_fn(robot)
    lo, hi = robot.q_lower, robot.q_upper
    wall = np.radians(-90.0)
    starts, goals = [], []
    s = np.linspace(0.0, 1.0, 64)[None, :, None]
    while len(starts) < n:
        a = rng.uniform(np.radians(-150), np.radians(150), size=(4096, robot.dof))
        b = np.clip(a + rng.uniform(-np.pi / 2, np.pi / 2, size=a.shape), lo, hi)
        keep = (a[:, 3] > wall) == (b[:, 3] > wall)
        a, b = a[keep], b[keep]
        # Capsule clearance > 0.15 m at both ends proves the exact one is too (capsules contain
        # the cylinders).
        ends = np.asarray(cap(np.concatenate([a, b]).astype(np.float32))).min(axis=1)
        keep = (ends[: len(a)] > 0.15) & (ends[len(a) :] > 0.15)
        a, b = a[keep], b[keep]
        lines = (a[:, None, :] + s * (b - a)[:, None, :]).reshape(-1, robot.dof)
        # The capsules contain the cylinders: capsule clearance >= 0 on the whole line proves the
        # exact one is too, so only capsule-colliding lines need the exact check.
        dcap = np.asarray(cap(lines.astype(np.float32))).min(axis=1).reshape(len(a), -1)
        for i in np.flatnonzero(dcap.min(axis=1) < 0):
            # Exact distances only where the capsules collide (elsewhere exact >= capsule >= 0).
            line = lines.reshape(len(a), -1, robot.dof)[i][dcap[i] < 0]
            if exact(line).min() < 0:
                starts.append(a[i])
                goals.append(b[i])
                if len(starts) >= n:
                    break
    return np.array(starts[:n]), np.array(goals[:n])


def wall_check(robot, n: int = 512) -> float:
    """Largest exact min distance over random configurations with q4 = -90 deg (metres)."""
    rng = np.random.default_rng(1)
    q = rng.uniform(robot.q_lower, robot.q_upper, size=(n, robot.dof))
    q[:, 3] = np.radians(-90.0)
    return float(exact_fn(robot)(q).max())


def independent_min(exact, q: np.ndarray) -> float:
    return float(exact(np.asarray(costs.upsample(np.asarray(q, np.float32), 8))).min())


def summarise(name: str, results, exact) -> dict:
    ok = [r for r in results if r.success]
    times = [r.time_s for r in results]
    indep = [independent_min(exact, r.q) for r in ok]
    return {
        "name": name,
        "n": len(results),
        "success": len(ok) / len(results),
        "n_success": len(ok),
        "median_s": statistics.median(times),
        "p95_s": float(np.percentile(times, 95)),
        "length": statistics.median([r.path_length for r in ok]) if ok else float("nan"),
        "min_clearance": min((r.clearance for r in ok), default=float("nan")),
        "indep_min": min(indep, default=float("nan")),
        "indep_ok": all(d >= MARGIN for d in indep),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=200)
    ap.add_argument("--subset", type=int, default=40, help="problems for single and RRT runs")
    ap.add_argument("--chunk", type=int, default=25, help="problems per batched call")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--rrt-time", type=float, default=5.0)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)

    robot = load_robot("paper")
    exact = exact_fn(robot)
    t0 = time.perf_counter()
    starts, goals = make_problems(robot, args.problems)
    t_gen = time.perf_counter() - t0
    wall = wall_check(robot)
    print(f"{len(starts)} problems in {t_gen:.1f} s; max clearance at q4=-90 deg: {wall:.3f} m")
    options = TrajOptOptions()
    batched = Planner(robot, margin=MARGIN, options=options, n_seeds=args.seeds, batch=args.chunk)
    single = Planner(robot, margin=MARGIN, options=options, n_seeds=args.seeds, batch=1)

    # Compile (and warm) once on the first problems, outside the timings.
    t0 = time.perf_counter()
    batched.plan_many(starts[: args.chunk], goals[: args.chunk])
    single.plan(starts[0], goals[0])
    t_compile = time.perf_counter() - t0

    res_b = batched.plan_many(starts, goals, key=1)
    sub = slice(0, args.subset)
    res_s = [single.plan(s, g, key=1) for s, g in zip(starts[sub], goals[sub], strict=True)]
    rrt_plan(robot, starts[0], goals[0], margin=MARGIN, planner=single, time_limit=1.0)  # warm
    res_r = [
        rrt_plan(robot, s, g, margin=MARGIN, planner=single, time_limit=args.rrt_time)
        for s, g in zip(starts[sub], goals[sub], strict=True)
    ]
    rows = [
        summarise(
            f"trajopt, batched ({args.chunk} problems x {args.seeds} seeds per call)", res_b, exact
        ),
        summarise(f"trajopt, single problem ({args.seeds} seeds)", res_s, exact),
        summarise(f"RRTConnect (OMPL, {args.rrt_time:g} s limit, simplified)", res_r, exact),
    ]
    sub_b = summarise("trajopt, batched, same subset", res_b[sub], exact)
    for r in rows:
        print(r)
    table = C.table(
        [
            "planner",
            "problems",
            "success",
            "median time / problem",
            "p95 time / problem",
            "median path length (rad)",
            "min certified clearance (m)",
            "min exact clearance, 8 samples / segment re-check (m)",
        ],
        [
            [
                r["name"],
                r["n"],
                f"{100 * r['success']:.1f} % ({r['n_success']})",
                C.fmt_s(r["median_s"]),
                C.fmt_s(r["p95_s"]),
                f"{r['length']:.2f}",
                f"{r['min_clearance']:.4f}",
                f"{r['indep_min']:.4f}",
            ]
            for r in [*rows[:1], sub_b, *rows[1:]]
        ],
    )
    body = f"""Command: `{C.command_line(argv)}` — CPU only ({C.cpu_model()}), float32.

Suite: {len(starts)} start-goal problems of the paper arm (seed {SEED}; starts uniform in
[-150, 150] deg, goals within +-90 deg per joint of the start, both ends >= 0.15 m clear, q4 on one
side of the folded-elbow wall at -90 deg, the straight line self-colliding with the exact checker).
Margin {MARGIN} m. Every success is certified by the dense exact verification (samples spaced so no
point moves more than the margin, eq. 3's motion bound) and re-checked with exact distances at 8 samples per segment. The
single-problem and RRT rows use the first {args.subset} problems (RRT: seconds per problem, OMPL not
reseeded per problem). Problem generation {t_gen:.0f} s, compilation {t_compile:.0f} s (not in the
times). Largest exact clearance found at q4 = -90 deg over 512 random configurations: {wall:.3f} m.

{table}
"""
    print(body)
    if not args.no_write:
        C.write_section("Planning", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
