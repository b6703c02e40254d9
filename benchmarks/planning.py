"""Planning benchmark: the pipeline (single and batched) on problems drawn as a user would, against
OMPL's RRTConnect on pinocchio + coal, on the paper arm and the Panda.

Suite (per robot, a fixed seed): start and goal uniform within the joint limits (any sides of the
paper arm's joint-4 fold), both at least ``CLEAR`` = 0.1 m clear (exact), the straight joint-space
line between them self-colliding (exact distance < 0 on one of 64 samples); for the Panda, whose
lines between such ends almost never collide, ends 0.06 m clear and the line closer than the margin.
Each problem is labelled:

* **wall** — start and goal on opposite sides of a proven wall (:mod:`planners.walls`: on the paper
  arm the q4 fold): no path exists, so OMPL is not run on it;
* **feasible** — OMPL's RRTConnect (``planners.rrt``, OMPL's discrete edge check every 0.5 deg),
  with pinocchio + coal distances of the same shapes as its validity test (every pair at least the
  margin clear), finds a path within ``--ompl-time`` seconds (the issue: 20 s);
* **unknown** — neither.

Rows: the pipeline one problem per call (``Planner.plan``), and ``--chunk`` problems per call
(``Planner.plan_many``: time per problem = the chunk's wall time / its problems); OMPL with
pinocchio + coal (the labeller) and, on the first ``--subset`` feasible problems, OMPL with this
library's exact checker (``jaxcollide.min_distance``) as its validity test. Reported: success on the
feasible problems (every success certified by the dense exact verification, then re-checked here
with exact distances on 16 samples per interval of the returned trajectory: a success that fails it
counts as a false success), time per problem (median and p95; compilation excluded: a warm-up
problem first), path length, largest joint acceleration and jerk (the trajectory's own bounds), and
the smallest certified clearance. Problems the pipeline reports infeasible fast (walls, ends
closer than the margin) are counted separately; a feasible problem a row does not solve, or a
false success, is named by its index in the suite.

Sizing: ``make bench`` (limit: ``run_all.LIMITS``) runs what fits its ``--budget``
(``DEFAULT_BUDGET`` seconds from the process start); rows that would end past it say not run. The
issue's size: ``.venv/bin/python benchmarks/planning.py --problems 200 --panda 50 --budget 0``;
``--quick`` is ``--problems 30 --panda 10 --subset 5``. The section is rewritten after every row.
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
import numpy as np

import jaxcollide as jc
from jaxcollide.check import min_distance_chunked
from planners import costs, rrt
from planners.trajopt import Planner

MARGIN = 0.05
CLEAR = 0.1
# The Panda: with both ends 0.1 m clear its straight lines almost never self-collide (none of 25
# drawn), so its ends are 0.06 m clear and its line closer than the margin somewhere.
PANDA_CLEAR = 0.06
SEED = 20260627
CHUNK = 256  # exact checks in compiled chunks of this many configurations
DEFAULT_BUDGET = 180.0  # seconds from process start: 75 % of run_all.LIMITS[this script]
# What a row is expected to take, to decide whether it fits the budget (this machine, RESULTS.md
# "Planning"): compiling a planner and its warm-up problem (33-65 s), a feasible problem for the
# pipeline (median 0.2-0.5 s, p95 under 0.8 s), a wall problem (milliseconds), OMPL's labelling
# of a problem that is not a wall (median 0.8-1.7 s; one problem may run to --ompl-time).
COMPILE_S = 45.0
PER_PROBLEM_S = 1.0
PER_WALL_S = 0.05
PER_OMPL_S = 3.0


def load_panda():
    """The Panda of example-robot-data (fitted cylinders, its SRDF), fingers fixed half open."""
    import urdf_validation as V

    from jaxcollide.urdf import load_urdf

    urdf, srdf = V.ROBOTS["panda"]
    fixed = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}
    return load_urdf(urdf, srdf, [V.SHARE], fixed_joints=fixed).robot


def exact_min(robot, q: np.ndarray) -> np.ndarray:
    return np.asarray(min_distance_chunked(robot, np.asarray(q, np.float32), chunk=CHUNK))


def make_problems(robot, n: int, seed: int = SEED, clear: float = CLEAR, line_below: float = 0.0):
    """The suite (module docstring): ``(starts, goals)`` ``(n, dof)`` radians; ends at least
    ``clear`` clear, the straight line closer than ``line_below`` somewhere."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.q_lower, robot.q_upper
    s = np.linspace(0.0, 1.0, 64)[:, None]
    starts, goals = [], []
    while len(starts) < n:
        a = rng.uniform(lo, hi, size=(CHUNK, robot.dof))
        b = rng.uniform(lo, hi, size=(CHUNK, robot.dof))
        keep = (exact_min(robot, a) >= clear) & (exact_min(robot, b) >= clear)
        for i in np.flatnonzero(keep):
            if exact_min(robot, a[i] + s * (b[i] - a[i])).min() < line_below:
                starts.append(a[i])
                goals.append(b[i])
                if len(starts) >= n:
                    break
    return np.array(starts), np.array(goals)


def ompl_pinocchio(robot):
    """State validity by pinocchio + coal (same shapes): every pair at least the margin clear."""
    from peers import PinocchioModel

    pm = PinocchioModel(robot)

    def valid(q):
        return bool(pm.distances(pm.q(q)).min() >= MARGIN)

    return valid


def ompl_ours(robot):
    """State validity by this library's exact checker (one configuration per call)."""

    def valid(q):
        return bool(float(jc.min_distance(robot, np.asarray(q, np.float32))) >= MARGIN)

    return valid


def run_ompl(robot, valid, starts, goals, limit: float):
    out = []
    for s, g in zip(starts, goals, strict=True):
        t0 = time.perf_counter()
        r = rrt.rrt_connect(valid, None, s, g, robot.q_lower, robot.q_upper, time_limit=limit)
        out.append((r.solved, time.perf_counter() - t0, r.q))
    return out


def independent_min(robot, q: np.ndarray) -> float:
    """Exact min distance on 16 samples per interval of a returned trajectory."""
    return float(exact_min(robot, np.asarray(costs.upsample(np.asarray(q, np.float32), 16))).min())


def summarise_ours(robot, name, results, feasible) -> dict:
    fe = [r for r, f in zip(results, feasible, strict=True) if f]
    ok = [r for r in fe if r.success]
    false_idx = [
        i for i, r in enumerate(results) if r.success and independent_min(robot, r.q) < MARGIN
    ]
    false = len(false_idx)
    missed = [
        i for i, (r, f) in enumerate(zip(results, feasible, strict=True)) if f and not r.success
    ]
    times = [r.time_s for r in fe] or [float("nan")]
    return {
        "name": name,
        "n": len(fe),
        "success": f"{100 * len(ok) / max(len(fe), 1):.1f} % ({len(ok)}/{len(fe)})",
        "false": false,
        "median_s": statistics.median(times),
        "p95_s": float(np.percentile(times, 95)),
        "length": statistics.median([r.path_length for r in ok]) if ok else float("nan"),
        "acc": statistics.median([r.max_acceleration for r in ok]) if ok else float("nan"),
        "jerk": statistics.median([r.max_jerk for r in ok]) if ok else float("nan"),
        "clear": min((r.clearance for r in ok), default=float("nan")),
        "missed": missed,
        "false_idx": false_idx,
        "messages": [results[i].message for i in missed],
    }


def failures_note(robot_name, r) -> str | None:
    """A note naming the feasible problems a pipeline row did not solve and its false successes
    (indices into the suite)."""
    if not r["missed"] and not r["false_idx"]:
        return None
    parts = [f"{robot_name}, {r['name']}:"]
    if r["missed"]:
        why = "; ".join(f"#{i}: {m}" for i, m in zip(r["missed"], r["messages"], strict=True))
        parts.append(f"feasible problems not solved {why}.")
    if r["false_idx"]:
        parts.append(f"false successes at problems {r['false_idx']}.")
    return " ".join(parts)


def summarise_ompl(name, results) -> dict:
    ok = [r for r in results if r[0]]
    times = [r[1] for r in results] or [float("nan")]
    lengths = [float(np.sum(np.linalg.norm(np.diff(r[2], axis=0), axis=1))) for r in ok]
    return {
        "name": name,
        "n": len(results),
        "success": f"{100 * len(ok) / max(len(results), 1):.1f} % ({len(ok)}/{len(results)})",
        "false": "—",
        "median_s": statistics.median(times),
        "p95_s": float(np.percentile(times, 95)),
        "length": statistics.median(lengths) if lengths else float("nan"),
        "acc": float("nan"),
        "jerk": float("nan"),
        "clear": float("nan"),
    }


HEADERS = [
    "robot",
    "planner",
    "feasible problems",
    "solved and verified",
    "false successes",
    "median time / problem",
    "p95 time / problem",
    "median path length (rad)",
    "median max acceleration (rad/s^2)",
    "median max jerk (rad/s^3)",
    "min certified clearance (m)",
]


def _f(x, fmt):
    return "—" if not isinstance(x, float) or x != x else format(x, fmt)


def _row(robot_name, r) -> list:
    if isinstance(r, list):
        return [robot_name, r[0], "—", r[1], *(["—"] * 7)]
    return [
        robot_name,
        r["name"],
        r["n"],
        r["success"],
        r["false"],
        C.fmt_s(r["median_s"]),
        C.fmt_s(r["p95_s"]),
        _f(r["length"], ".2f"),
        _f(r["acc"], ".3g"),
        _f(r["jerk"], ".3g"),
        _f(r["clear"], ".4f"),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=24, help="paper-arm problems (issue: 200)")
    ap.add_argument("--panda", type=int, default=0, help="Panda problems (issue: 50)")
    ap.add_argument("--subset", type=int, default=3, help="problems for OMPL on our checker")
    ap.add_argument("--chunk", type=int, default=8, help="problems per batched call")
    ap.add_argument("--ompl-time", type=float, default=20.0, help="OMPL's limit (issue: 20 s)")
    ap.add_argument("--time-limit", type=float, default=5.0, help="the pipeline's search limit")
    ap.add_argument("--quick", action="store_true", help="--problems 30 --panda 10 --subset 5")
    ap.add_argument("--budget", type=float, default=DEFAULT_BUDGET,
                    help="seconds from process start; rows that would end past it are not run")  # fmt: skip
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        args.problems, args.panda, args.subset = 30, 10, 5
    budget = C.Budget(args.budget)
    command = C.command_line(argv if argv is None else ["benchmarks/planning.py", *argv])

    def log(msg):
        print(f"[planning {budget.spent():5.0f} s] {msg}", flush=True)

    # (name, loader, problems, ends' clearance, the line's distance below which it counts)
    robots = [("paper arm", lambda: jc.load_robot("paper"), args.problems, CLEAR, 0.0)]
    if args.panda:
        robots.append(("Panda", load_panda, args.panda, PANDA_CLEAR, MARGIN))
    rows: list = []
    notes: list = []

    def flush(final=False):
        body = f"""Command: `{command}` — CPU only ({C.cpu_model()}), float32; {C.load_note()}.
{"" if final else chr(10) + C.PARTIAL_NOTE + chr(10)}
Suite per robot (seed {SEED}): start and goal uniform within the joint limits, both >= {CLEAR} m
clear, the straight line self-colliding (Panda: ends >= {PANDA_CLEAR} m clear, the line closer
than the margin); margin {MARGIN} m. Labels: *wall* (a proven wall between
start and goal: no path; OMPL not run), *feasible* (OMPL RRTConnect on pinocchio + coal, 0.5 deg
edge checks, finds a path within {args.ompl_time:g} s), otherwise *unknown*. Success is counted on
the feasible problems; every success is certified by the dense exact verification and re-checked
with exact distances on 16 samples per interval (a failure there is a false success). Times
exclude compilation (a warm-up problem first); batched = `plan_many` with {args.chunk} problems
per call, time per problem = the call's wall time / its problems. The pipeline's search limit
{args.time_limit:g} s.

{chr(10).join(notes)}

{C.table(HEADERS, [_row(n, r) for n, r in rows])}
"""
        if not args.no_write:
            C.write_section("Planning", body)
        if final:
            print(body)

    for name, load, n, clear, line_below in robots:
        if n <= 0:
            continue
        est = 15.0 + 3.0 * n
        if not budget.fits(est):
            rows.append((name, ["problem generation", budget.why(est)]))
            continue
        robot = load()
        t0 = time.perf_counter()
        starts, goals = make_problems(robot, n, clear=clear, line_below=line_below)
        single = Planner(robot, margin=MARGIN, time_limit=args.time_limit)
        walls = [single.blocking_wall(s, g) is not None for s, g in zip(starts, goals, strict=True)]
        log(f"{name}: {n} problems in {time.perf_counter() - t0:.0f} s, {sum(walls)} across a wall")
        # Labels by OMPL on pinocchio + coal (not on the wall problems: proven infeasible).
        est = PER_OMPL_S * (n - sum(walls)) + args.ompl_time
        if budget.fits(est):
            valid = ompl_pinocchio(robot)
            idx = [i for i in range(n) if not walls[i]]
            res = run_ompl(robot, valid, starts[idx], goals[idx], args.ompl_time)
            feasible = np.zeros(n, bool)
            feasible[idx] = [r[0] for r in res]
            rows.append((name, summarise_ompl("OMPL RRTConnect, pinocchio + coal", res)))
        else:
            rows.append((name, ["OMPL RRTConnect, pinocchio + coal", budget.why(est)]))
            feasible = ~np.asarray(walls)
            notes.append(f"{name}: not labelled by OMPL (budget): every non-wall problem counted.")
        notes.append(
            f"{name}: {n} problems, {sum(walls)} across a wall, {int(feasible.sum())} feasible, "
            f"{n - sum(walls) - int(feasible.sum())} unknown."
        )
        log(rows[-1])
        flush()
        # The pipeline, one problem per call (warm-up first: compilation not in the times).
        # The warm-up is a problem that reaches every stage (not a wall problem).
        w0 = next((i for i in range(n) if not walls[i]), 0)
        est = COMPILE_S + PER_PROBLEM_S * (n - sum(walls)) + PER_WALL_S * sum(walls)
        if budget.fits(est):
            t0 = time.perf_counter()
            single.plan(starts[w0], goals[w0])
            compile_s = time.perf_counter() - t0
            res_s = [
                single.plan(s, g, key=k) for k, (s, g) in enumerate(zip(starts, goals, strict=True))
            ]
            rows.append((name, summarise_ours(robot, "pipeline, single problem", res_s, feasible)))
            if note := failures_note(name, rows[-1][1]):
                notes.append(note)
            fast = [r for r, w in zip(res_s, walls, strict=True) if w]
            if fast:
                notes.append(
                    f"{name}: the {len(fast)} wall problems reported infeasible in a median "
                    f"{C.fmt_s(statistics.median(r.time_s for r in fast))} each, "
                    f"{sum(not r.success for r in fast)} of them without a success."
                )
            notes.append(f"{name}: compilation and warm-up {compile_s:.0f} s.")
        else:
            rows.append((name, ["pipeline, single problem", budget.why(est)]))
        log(rows[-1])
        flush()
        # Batched.
        est = COMPILE_S + 0.5 * PER_PROBLEM_S * n
        if budget.fits(est):
            chunk = min(args.chunk, n)
            many = Planner(robot, margin=MARGIN, time_limit=args.time_limit, batch=chunk)
            many.plan_many(starts[[w0] * chunk], goals[[w0] * chunk])  # warm-up
            res_b = many.plan_many(starts, goals, key=1)
            rows.append(
                (name, summarise_ours(robot, f"pipeline, batched ({chunk})", res_b, feasible))
            )
            if note := failures_note(name, rows[-1][1]):
                notes.append(note)
        else:
            rows.append((name, ["pipeline, batched", budget.why(est)]))
        log(rows[-1])
        flush()
        # OMPL on our checker, a subset of the feasible problems.
        idx = np.flatnonzero(feasible)[: args.subset]
        est = 30.0 + PER_OMPL_S * len(idx) + args.ompl_time
        if len(idx) == 0:
            rows.append((name, ["OMPL RRTConnect, jaxcollide checker", "no feasible problem"]))
        elif budget.fits(est):
            jc.min_distance(robot, starts[0].astype(np.float32))  # compile
            res = run_ompl(robot, ompl_ours(robot), starts[idx], goals[idx], args.ompl_time)
            rows.append((name, summarise_ompl("OMPL RRTConnect, jaxcollide checker", res)))
        else:
            rows.append((name, ["OMPL RRTConnect, jaxcollide checker", budget.why(est)]))
        log(rows[-1])
        flush()
    flush(final=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
