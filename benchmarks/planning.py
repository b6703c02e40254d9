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

Sizing: the issue's suite is 200 problems; ``make bench`` (limit: ``run_all.LIMITS``) runs the first
10 of the same suite, RRT on the first 3 with a 1 s limit, and the single-problem row only if it
fits the ``--budget`` (``DEFAULT_BUDGET`` seconds from the process start, about 70 % of the limit;
rows that would end past it say not run). The issue's size: ``.venv/bin/python
benchmarks/planning.py --problems 200 --subset 40 --rrt-time 5 --budget 0``. The section is
rewritten after every row.

Usage: ``.venv/bin/python benchmarks/planning.py [--problems 200] [--subset 40] [--rrt-time 5]
[--chunk 25] [--budget 0] [--no-write]``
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


# Exact checks in compiled chunks of 1024 configurations (bounded memory, one executable).
CHUNK = 1024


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


DEFAULT_BUDGET = 42.0  # seconds from process start: ~75 % of run_all.LIMITS[this script]
HEADERS = [
    "planner",
    "problems",
    "success",
    "median time / problem",
    "p95 time / problem",
    "median path length (rad)",
    "min certified clearance (m)",
    "min exact clearance, 8 samples / segment re-check (m)",
]


def _row(r) -> list:
    if isinstance(r, list):  # [name, note]: not measured
        return [r[0], "—", r[1], *(["—"] * 5)]
    return [
        r["name"],
        r["n"],
        f"{100 * r['success']:.1f} % ({r['n_success']})",
        C.fmt_s(r["median_s"]),
        C.fmt_s(r["p95_s"]),
        f"{r['length']:.2f}",
        f"{r['min_clearance']:.4f}",
        f"{r['indep_min']:.4f}",
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=10, help="the issue's suite: 200")
    ap.add_argument("--subset", type=int, default=3, help="problems for single and RRT runs")
    ap.add_argument("--chunk", type=int, default=25, help="problems per batched call (at most)")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--rrt-time", type=float, default=1.0)
    ap.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        help="seconds from process start; rows that would end past it are not run (0: none)",
    )
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    budget = C.Budget(args.budget)
    command = C.command_line(argv if argv is None else ["benchmarks/planning.py", *argv])

    def log(msg):
        print(f"[planning {budget.spent():5.0f} s] {msg}", flush=True)

    robot = load_robot("paper")
    exact = exact_fn(robot)
    t0 = time.perf_counter()
    starts, goals = make_problems(robot, args.problems)
    t_gen = time.perf_counter() - t0
    wall = wall_check(robot)
    log(f"{len(starts)} problems in {t_gen:.1f} s; max clearance at q4=-90 deg: {wall:.3f} m")
    chunk = min(args.chunk, len(starts))
    subset = min(args.subset, len(starts))
    sub = slice(0, subset)
    options = TrajOptOptions()
    batched = Planner(robot, margin=MARGIN, options=options, n_seeds=args.seeds, batch=chunk)
    names = {
        "batched": f"trajopt, batched ({chunk} problems x {args.seeds} seeds per call)",
        "sub": "trajopt, batched, same subset",
        "single": f"trajopt, single problem ({args.seeds} seeds)",
        "rrt": f"RRTConnect (OMPL, {args.rrt_time:g} s limit, simplified)",
    }
    rows: dict = {k: [v, C.PENDING] for k, v in names.items()}
    t_compile: dict = {}

    def flush(final=False):
        compile_txt = ", ".join(f"{k} {v:.0f} s" for k, v in t_compile.items()) or "—"
        sizing = (
            f"Sizing: {len(starts)} of the issue's 200 problems (`--problems 200 --subset 40 "
            "--rrt-time 5 --budget 0` runs the issue's size); "
            + (
                f"rows that would end past the script's budget ({budget.seconds:.0f} s from its "
                "start, `--budget`) say not run."
                if budget.seconds
                else "no time budget."
            )
        )
        body = f"""Command: `{command}` — CPU only ({C.cpu_model()}), float32; {C.load_note()}.
{"" if final else chr(10) + C.PARTIAL_NOTE + chr(10)}
{sizing}

Suite: {len(starts)} start-goal problems of the paper arm (seed {SEED}; starts uniform in
[-150, 150] deg, goals within +-90 deg per joint of the start, both ends >= 0.15 m clear, q4 on one
side of the folded-elbow wall at -90 deg, the straight line self-colliding with the exact checker).
Margin {MARGIN} m. Every success is certified by the dense exact verification (samples spaced so no
point moves more than the margin, eq. 3's motion bound) and re-checked with exact distances at 8
samples per segment. The single-problem and RRT rows use the first {subset} problems (RRT: seconds
per problem, OMPL not reseeded per problem; it shares the batched planner's verifier). Problem
generation {t_gen:.0f} s; compilation and warm-up (not in the times): {compile_txt}. Largest exact
clearance found at q4 = -90 deg over 512 random configurations: {wall:.3f} m.

{C.table(HEADERS, [_row(rows[k]) for k in ("batched", "sub", "single", "rrt")])}
"""
        if not args.no_write:
            C.write_section("Planning", body)
        if final:
            print(body)

    # Batched: compile (and warm) on the first chunk, outside the timings; then the whole suite.
    t0 = time.perf_counter()
    batched.plan_many(starts[:chunk], goals[:chunk])
    t_compile["batched"] = time.perf_counter() - t0
    res_b = batched.plan_many(starts, goals, key=1)
    rows["batched"] = summarise(names["batched"], res_b, exact)
    rows["sub"] = summarise(names["sub"], res_b[sub], exact)
    log(rows["batched"])
    flush()

    # RRTConnect on the subset (certified edges, the batched planner's verifier).
    per = args.rrt_time + 2.0
    est = 0.8 * t_compile["batched"] + per * (subset + 1)
    if budget.fits(est):
        t0 = time.perf_counter()
        rrt_plan(robot, starts[0], goals[0], margin=MARGIN, planner=batched, time_limit=1.0)
        t_compile["RRT checker"] = time.perf_counter() - t0
        res_r = [
            rrt_plan(robot, s, g, margin=MARGIN, planner=batched, time_limit=args.rrt_time)
            for s, g in zip(starts[sub], goals[sub], strict=True)
        ]
        rows["rrt"] = summarise(names["rrt"], res_r, exact)
        log(rows["rrt"])
    else:
        rows["rrt"] = [names["rrt"], budget.why(est)]
    flush()

    # Single problem per call: another compile (batch 1).
    est = t_compile["batched"] + 2.0 * subset
    if budget.fits(est):
        single = Planner(robot, margin=MARGIN, options=options, n_seeds=args.seeds, batch=1)
        t0 = time.perf_counter()
        single.plan(starts[0], goals[0])
        t_compile["single"] = time.perf_counter() - t0
        res_s = [single.plan(s, g, key=1) for s, g in zip(starts[sub], goals[sub], strict=True)]
        rows["single"] = summarise(names["single"], res_s, exact)
        log(rows["single"])
    else:
        rows["single"] = [names["single"], budget.why(est)]
    flush(final=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
