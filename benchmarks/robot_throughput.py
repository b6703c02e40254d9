"""Batched exact self-collision of the paper arm (float32) beside pinocchio + coal on the same cylinders.

Times, per configuration (compile separate via ``lower().compile()``, warm, ``block_until_ready``;
the median of ``--repeats`` calls, or one timed call where a single call takes over a second):

* ``min_distance``: the exact minimum via enclosing-capsule lower bounds and exact kernels only on the
  pairs those bounds cannot rule out (:mod:`jaxcollide.check`), at the issue's batch sizes 1,
  1e2, 1e4, 1e5 and 1e6 (``--sizes``); a batch above ``--chunk`` (1e4) runs as calls of the 1e4
  executable on device-resident slices (no extra compile, bounded memory);
* ``self_collision``: the full report, the exact distance of all 25 body pairs (37 cylinder pairs),
  at ``--report-sizes`` (1e4);
* pinocchio ``computeDistances`` / ``computeCollisions`` (coal, C++), called from a Python loop over
  ``--pin-configs`` configurations, on a GeometryModel built from the same 37 cylinder pairs.

Agreement: the largest |ours - coal| over separated configurations (coal's GJK has a small tolerance
on cylinders, so this is a sanity check, not the reference), and batch-size independence (the first
100 results of the 1e4 call against the 1e2 executable on the same configurations). Both reuse the
executables compiled for the rows: no extra compile.

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): the rows at 1, 1e2 and 1e4
always run; the 1e5 and 1e6 passes and the ``self_collision`` rows run when their estimate (from
the 1e4 rate and the compile times seen) fits the ``--budget`` (``DEFAULT_BUDGET`` seconds from the
process start, about 70 % of that limit), and otherwise say "not run" with the estimate. The
section is rewritten after every row.

Usage::

    .venv/bin/python benchmarks/robot_throughput.py                      # make bench's run
    .venv/bin/python benchmarks/robot_throughput.py --budget 0           # every row, no budget
"""

from __future__ import annotations

import argparse
import math
import time

import _common as C
import coal
import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin

import jaxcollide as jc  # first: sets the XLA CPU flag before JAX computes anything
from jaxcollide.check import EMITTERS_FROM
from jaxcollide.xla import forward_options

TITLE = "Robot: batched checking"
DEFAULT_BUDGET = 46.0  # seconds from process start: ~70 % of run_all.LIMITS[this script]
MIN = "min_distance (exact min)"
REPORT = "self_collision (all 25 pairs exact)"


def pinocchio_model(robot):
    """pinocchio Model + GeometryModel of ``robot`` (revolute/prismatic/fixed tree, cylinders only)."""
    kin = robot.kinematics
    model = pin.Model()
    where = {kin.base: (0, pin.SE3.Identity())}  # frame -> (pinocchio joint, placement in it)
    for j in kin.joints:
        pj, M = where[j.parent]
        origin = M * pin.SE3(j.origin[:3, :3], j.origin[:3, 3])
        if not j.movable:
            where[j.child] = (pj, origin)
            continue
        jm = (
            pin.JointModelPrismaticUnaligned(j.axis)
            if j.type == "prismatic"
            else pin.JointModelRevoluteUnaligned(j.axis)
        )
        where[j.child] = (model.addJoint(pj, jm, origin, j.name), pin.SE3.Identity())
    geom = pin.GeometryModel()
    ids = {}
    for b, body in enumerate(robot.bodies):
        pj, M = where[body.frame]
        for k, s in enumerate(body.shapes):
            if s.kind != "cylinder":
                raise ValueError("this benchmark builds cylinders only")
            p0, p1 = np.asarray(s.p0), np.asarray(s.p1)
            axis = p1 - p0
            length = float(np.linalg.norm(axis))
            z = axis / length
            x = np.cross(z, [1.0, 0, 0]) if abs(z[0]) < 0.9 else np.cross(z, [0, 1.0, 0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
            place = M * pin.SE3(R, 0.5 * (p0 + p1))  # coal cylinders are centred, along local z
            obj = pin.GeometryObject(
                f"{body.name}_{k}", pj, place, coal.Cylinder(float(s.radius), length)
            )
            ids[(b, k)] = geom.addGeometryObject(obj)
    for i, j in robot.pairs:
        for ka in range(len(robot.bodies[i].shapes)):
            for kb in range(len(robot.bodies[j].shapes)):
                geom.addCollisionPair(pin.CollisionPair(ids[(i, ka)], ids[(j, kb)]))
    return model, geom


def q_to_pin(robot, q):
    """Our q (with DH offsets applied inside our joints) → pinocchio's joint angles (offset added)."""
    offsets = np.array([robot.kinematics.joint(n).offset for n in robot.joint_names])
    return q + offsets


def _ints(s):
    return [int(float(x)) for x in s.split(",") if x]


def run(args):
    budget = C.Budget(args.budget)
    robot = jc.load_robot("paper")
    rng = np.random.default_rng(0)
    sizes = sorted(set(args.sizes))
    direct = [n for n in sizes if n <= args.chunk]
    big = [n for n in sizes if n > args.chunk]
    report_sizes = sorted(set(args.report_sizes))
    n_all = max([*sizes, *report_sizes, args.chunk if big else 0])
    q_all = rng.uniform(-np.pi, np.pi, size=(n_all, 7)).astype(np.float32)
    q_dev = jnp.asarray(q_all)
    fns = {
        MIN: lambda q: jc.min_distance(robot, q),
        REPORT: lambda q: jc.self_collision(robot, q).distances,
    }
    # rows: (name, n, compile_s or None, timing dict or None, note); None timing = not measured
    rows: list = [[MIN, n, None, None, C.PENDING] for n in sizes]
    rows += [[REPORT, n, None, None, C.PENDING] for n in report_sizes]
    exe: dict = {}  # (name, n) -> compiled
    notes: dict = {}

    def row(name, n):
        return next(r for r in rows if r[0] == name and r[1] == n)

    def flush(final=False):
        text = markdown(args, rows, notes, budget, final)
        if not args.no_write:
            C.write_section(TITLE, text)
        if final:
            print(text)

    def measure(name, n):
        x = q_dev[:n]
        # min_distance compiles as the library compiles it for concrete inputs (forward_options,
        # XLA's CPU fusion emitters on, from check.EMITTERS_FROM configurations); the report
        # keeps the default.
        fwd = name == MIN and n >= EMITTERS_FROM
        opts = {"compiler_options": forward_options()} if fwd else {}
        exe[(name, n)], cs = C.compile_fn(fns[name], x, **opts)
        t = C.time_sized(exe[(name, n)], x, repeats=args.repeats, min_time=0.1, max_time=10.0)
        r = row(name, n)
        r[2], r[3], r[4] = cs, t, ""
        print(f"[robot] {name} n={n}: compile {cs:.1f} s, {t}", flush=True)
        flush()

    for n in direct:  # the sizes up to the chunk: always measured
        measure(MIN, n)
    compiles = [r[2] for r in rows if r[2] is not None]
    for n in big:  # above the chunk: calls of the chunk executable, when the estimate fits
        r = row(MIN, n)
        base = exe.get((MIN, args.chunk))
        if base is None:
            r[4] = f"not run: needs the {C.fmt_n(args.chunk)} row (`--sizes`)"
            continue
        rate = row(MIN, args.chunk)[3]["median"] / args.chunk
        est = rate * n
        if not budget.fits(est):
            r[4] = f"{budget.why(est)}; ~{est:.0f} s per pass at the {C.fmt_n(args.chunk)} rate"
            flush()
            continue
        parts = [q_dev[i : i + args.chunk] for i in range(0, n, args.chunk)]
        if len(q_all) < n or parts[-1].shape[0] != args.chunk:
            r[4] = f"not run: {n} is not a multiple of --chunk {args.chunk}"
            continue

        def all_chunks(f=base, parts=parts):
            return [f(p) for p in parts]

        r[3] = C.time_sized(all_chunks, repeats=args.repeats, min_time=0.0, max_time=10.0)
        r[4] = f"{len(parts)} × {C.fmt_n(args.chunk)} calls"
        print(f"[robot] {MIN} n={n}: {r[3]}", flush=True)
        flush()

    # Batch-size independence: the first 100 results of the largest direct call against the
    # 1e2 executable on the same configurations (both already compiled).
    small_n = next((n for n in direct if n >= 100), None)
    large_n = direct[-1] if direct else None
    if small_n is not None and large_n is not None and large_n > small_n:
        a = np.asarray(exe[(MIN, large_n)](q_dev[:large_n]))[:small_n]
        b = np.asarray(exe[(MIN, small_n)](q_dev[:small_n]))
        notes["batch_dev"] = (float(np.max(np.abs(a - b))), small_n, large_n)

    # pinocchio + coal on their own configurations (Python loop over C++ calls)
    model, geom = pinocchio_model(robot)
    data, gdata = model.createData(), pin.GeometryData(geom)
    npin = args.pin_configs
    qp = rng.uniform(-np.pi, np.pi, size=(npin, 7))
    coal_min = np.empty(npin)
    t0 = time.perf_counter()
    for k in range(npin):
        pin.computeDistances(model, data, geom, gdata, q_to_pin(robot, qp[k]))
        coal_min[k] = min(r.min_distance for r in gdata.distanceResults)
    t_dist = (time.perf_counter() - t0) / npin
    t0 = time.perf_counter()
    for k in range(npin):
        pin.computeCollisions(model, data, geom, gdata, q_to_pin(robot, qp[k]), False)
    t_coll = (time.perf_counter() - t0) / npin
    notes["pin"] = (npin, t_dist, t_coll)
    # Ours on the pinocchio configurations: the smallest compiled executable that holds them
    # (padded by repeating the last configuration; the padding rows are dropped).
    fit = sorted(m for (name, m) in exe if name == MIN and m >= min(npin, 100))
    if fit:
        m = fit[0]
        k = min(npin, m)
        qq = np.concatenate([qp[:k], np.repeat(qp[k - 1 : k], m - k, 0)]).astype(np.float32)
        ours = np.asarray(exe[(MIN, m)](jnp.asarray(qq)))[:k]
        sep = coal_min[:k] > 1e-3
        diff = np.abs(ours[sep] - coal_min[:k][sep])
        notes["agree"] = (float(np.max(diff)) if sep.any() else math.nan, int(sep.sum()), k)
    flush()

    for n in report_sizes:  # the all-pairs report, when its estimate fits
        r = row(REPORT, n)
        compiles = [x[2] for x in rows if x[2] is not None]
        base = row(MIN, n)[3] if any(x[0] == MIN and x[1] == n for x in rows) else None
        # all pairs exact: far slower than the bound-first minimum; 10x its rate as an estimate
        run_est = 10 * base["median"] if isinstance(base, dict) else 5.0
        est = max(compiles, default=20.0) + run_est * (1 if run_est > 1 else args.repeats)
        if not budget.fits(est):
            r[4] = budget.why(est)
            flush()
            continue
        measure(REPORT, n)
    notes["rss_gib"] = C.peak_rss_mib() / 1024
    flush(final=True)


def markdown(args, rows, notes, budget, final: bool) -> str:
    lines = [f"Command: `{C.command_line()}`", ""]
    if not final:
        lines += [C.PARTIAL_NOTE, ""]
    lines.append(
        f"Paper arm (25 body pairs, 37 cylinder pairs), float32, q uniform in [-π, π]^7 (seed 0; "
        f"every batch is a prefix of the same configurations), {C.cpu_model()}, "
        f"{jax.devices()[0].device_kind}, jax {jax.__version__}; {C.load_note()}. Compile time "
        "separate (`lower().compile()`; `min_distance` with `jaxcollide.xla.forward_options()` "
        f"from {EMITTERS_FROM:,} configurations, as the library compiles it for concrete "
        "inputs); run time = median of "
        f"{args.repeats} warm calls with "
        "`block_until_ready`, or one warm call where a single call takes over 1 s "
        '(marked "1 run"). Batches above '
        f"{C.fmt_n(args.chunk)} run as calls of the {C.fmt_n(args.chunk)} executable on "
        "device-resident slices. "
        + (
            f"Rows past the script's budget ({budget.seconds:.0f} s from its start, `--budget`; "
            "`--budget 0` runs every row) say not run, with their estimate."
            if budget.seconds
            else "No time budget (`--budget 0`)."
        )
    )
    lines.append("")
    lines.append("| method | N | compile (s) | run (s) | µs / config | note |")
    lines.append("|---|---|---|---|---|---|")
    for name, n, cs, t, note in rows:
        comp = f"{cs:.1f}" if cs is not None else ("(same executable)" if t else "—")
        if t is None:
            lines.append(f"| {name} | {n:,} | — | — | — | {note} |")
            continue
        run = f"{t['median']:.4g}" + (" (1 run)" if t.get("single") else "")
        lines.append(
            f"| {name} | {n:,} | {comp} | {run} | {t['median'] / n * 1e6:.3g} | {note or '—'} |"
        )
    if "pin" in notes:
        npin, t_dist, t_coll = notes["pin"]
        lines.append(
            f"| pinocchio computeDistances (coal, Python loop) | {npin:,} | – | "
            f"{t_dist * npin:.3f} | {t_dist * 1e6:.3g} | one configuration per call |"
        )
        lines.append(
            f"| pinocchio computeCollisions (coal, Python loop) | {npin:,} | – | "
            f"{t_coll * npin:.3f} | {t_coll * 1e6:.3g} | one configuration per call |"
        )
    else:
        lines.append(
            f"| pinocchio computeDistances / computeCollisions | — | — | — | — | {C.PENDING} |"
        )
    lines.append("")
    facts = []
    if "agree" in notes:
        d, nsep, k = notes["agree"]
        facts.append(
            f"Largest |ours − coal| min distance over the {nsep} separated configurations among "
            f"the first {k} of the pinocchio run: {d:.2e} m."
        )
    if "batch_dev" in notes:
        d, a, b = notes["batch_dev"]
        facts.append(
            f"Largest difference between the first {a} results of the N = {b:,} call and the "
            f"same {a} configurations in the N = {a} executable: {d:.2e} m."
        )
    if "rss_gib" in notes:
        facts.append(f"Peak RSS of the process after the runs above: {notes['rss_gib']:.2f} GiB.")
    measured = [(n, t["median"] / n * 1e6) for name, n, _, t, _ in rows if name == MIN and t]
    floor_rows = [(n, per) for n, per in measured if n >= 100_000] or measured[-1:]
    if floor_rows:
        met = all(per <= 5 for _, per in floor_rows)
        at = ", ".join(f"N = {n:,}: {per:.3g} µs" for n, per in floor_rows)
        facts.append(
            f"Issue floor ≤ 5 µs per configuration at 1e5–1e6: {'met' if met else 'NOT met'} "
            f"({at})."
        )
    lines.append(" ".join(facts))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", type=_ints, default=_ints("1,1e2,1e4,1e5,1e6"), help="min_distance")
    p.add_argument("--report-sizes", type=_ints, default=_ints("1e4"), help="self_collision")
    p.add_argument("--chunk", type=int, default=10_000, help="larger batches: calls of this size")
    p.add_argument("--pin-configs", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        help="seconds from process start; optional rows past it are not run (0: no budget)",
    )
    p.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = p.parse_args(argv)
    run(args)


if __name__ == "__main__":
    main()
