"""Batched exact self-collision of the paper arm (float32) beside pinocchio + coal on the same cylinders.

Times, per configuration (compile separate, warm, ``block_until_ready``, best of ``--repeats``):

* ``self_collision``: the full report, the exact distance of all 25 body pairs (37 cylinder pairs);
* ``min_distance``: the exact minimum via enclosing-capsule lower bounds and exact kernels only on the
  pairs those bounds cannot rule out (:mod:`jaxcollide.check`); ``min_distance_chunked`` for the largest
  size, whose peak RSS is reported;
* pinocchio ``computeDistances`` / ``computeCollisions`` (coal, C++), called from a Python loop over the
  same configurations, on a GeometryModel built from the same 37 cylinder pairs.

Agreement: the largest |ours - coal| over separated configurations is printed (coal's GJK has a small
tolerance on cylinders, so this is a sanity check, not the reference).

Usage::

    .venv/bin/python benchmarks/robot_throughput.py --sizes 1e3,1e5,1e6 --report-sizes 1e3,1e5 \
        --write benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import platform
import resource
import time

import coal
import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin

import jaxcollide as jc  # first: sets the XLA CPU flag before JAX computes anything
from jaxcollide import check

SECTION = "## Robot: batched checking"


def timed(fn, arg, repeats):
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(arg).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(arg))  # warm
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(arg))
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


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


def run(args):
    robot = jc.load_robot("paper")
    rng = np.random.default_rng(0)
    lines = []
    rows = []
    for n in args.report_sizes:
        q = jnp.asarray(rng.uniform(-np.pi, np.pi, size=(n, 7)).astype(np.float32))
        c, t = timed(lambda q: check._report(robot, q, None, 0.0).distances, q, args.repeats)
        rows.append(("self_collision (all 25 pairs exact)", n, c, t))
        print(rows[-1], flush=True)
    for n in args.sizes:
        q = jnp.asarray(rng.uniform(-np.pi, np.pi, size=(n, 7)).astype(np.float32))
        if n <= args.chunk:
            c, t = timed(lambda q: check._min_distance(robot, q, None), q, args.repeats)
            rows.append(("min_distance (exact min)", n, c, t))
        else:
            qh = np.asarray(q)
            t0 = time.perf_counter()
            jax.block_until_ready(
                jc.min_distance_chunked(robot, qh[: args.chunk], chunk=args.chunk)
            )
            c = time.perf_counter() - t0
            t0 = time.perf_counter()
            jax.block_until_ready(jc.min_distance_chunked(robot, qh, chunk=args.chunk))
            t = time.perf_counter() - t0
            rows.append((f"min_distance_chunked (chunk {args.chunk})", n, c, t))
        print(rows[-1], flush=True)
    rss_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    # Sanity: the largest batch's first 256 results against the same configurations run alone
    # (batch-size independence; an exact kernel must not depend on its neighbours).
    big = np.asarray(jc.min_distance_chunked(robot, np.asarray(q), chunk=args.chunk)[:256])
    alone = np.asarray(jc.min_distance(robot, np.asarray(q)[:256]))
    batch_dev = float(np.max(np.abs(big - alone)))

    # pinocchio + coal on the same configurations (Python loop over C++ calls)
    model, geom = pinocchio_model(robot)
    data, gdata = model.createData(), pin.GeometryData(geom)
    npin = args.pin_configs
    qp = rng.uniform(-np.pi, np.pi, size=(npin, 7))
    t0 = time.perf_counter()
    coal_min = np.empty(npin)
    for k in range(npin):
        pin.computeDistances(model, data, geom, gdata, q_to_pin(robot, qp[k]))
        coal_min[k] = min(r.min_distance for r in gdata.distanceResults)
    t_dist = (time.perf_counter() - t0) / npin
    t0 = time.perf_counter()
    for k in range(npin):
        pin.computeCollisions(model, data, geom, gdata, q_to_pin(robot, qp[k]), False)
    t_coll = (time.perf_counter() - t0) / npin
    ours = np.asarray(jc.min_distance(robot, qp.astype(np.float32)))
    sep = coal_min > 1e-3
    agree = float(np.max(np.abs(ours[sep] - coal_min[sep])))

    lines.append(SECTION)
    lines.append("")
    lines.append(
        f"Paper arm (25 body pairs, 37 cylinder pairs), float32, q uniform in [-π, π]^7, "
        f"{platform.processor() or platform.machine()}, {jax.devices()[0].device_kind}, "
        f"jax {jax.__version__}. Compile time separate; run time = best of {args.repeats} warm "
        "calls with `block_until_ready` (the chunked row: one warm pass over all N)."
    )
    lines.append("")
    lines.append("| method | N | compile (s) | run (s) | µs / config |")
    lines.append("|---|---|---|---|---|")
    for name, n, c, t in rows:
        lines.append(f"| {name} | {n:,} | {c:.1f} | {t:.3f} | {t / n * 1e6:.2f} |")
    lines.append(
        f"| pinocchio computeDistances (coal, Python loop) | {npin:,} | – | {t_dist * npin:.3f} | "
        f"{t_dist * 1e6:.2f} |"
    )
    lines.append(
        f"| pinocchio computeCollisions (coal, Python loop) | {npin:,} | – | {t_coll * npin:.3f} | "
        f"{t_coll * 1e6:.2f} |"
    )
    lines.append("")
    lines.append(
        f"Peak RSS of the process after the runs above: {rss_gib:.2f} GiB. Largest |ours − coal| "
        f"min distance over the {int(sep.sum())} separated configurations of the pinocchio run: "
        f"{agree:.2e} m. Largest difference between the first 256 results of the N = {n:,} run "
        f"and the same 256 configurations evaluated alone: {batch_dev:.2e} m."
    )
    lines.append("")
    lines.append(f"Command: `.venv/bin/python benchmarks/robot_throughput.py {args.argv}`")
    text = "\n".join(lines)
    print(text)
    if args.write:
        write_section(args.write, text)


def write_section(path, text):
    """Replace (or append) this script's section of RESULTS.md, leaving the others alone."""
    try:
        with open(path) as f:
            old = f.read()
    except FileNotFoundError:
        old = "# Benchmark results\n"
    start = old.find(SECTION)
    if start < 0:
        new = old.rstrip("\n") + "\n\n" + text + "\n"
    else:
        nxt = old.find("\n## ", start + len(SECTION))
        new = old[:start] + text + "\n" + (old[nxt:] if nxt >= 0 else "")
    with open(path, "w") as f:
        f.write(new)


def main(argv=None):
    import sys

    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ints = lambda s: [int(float(x)) for x in s.split(",") if x]  # noqa: E731
    p.add_argument("--sizes", type=ints, default=ints("1e3,1e5,1e6"))
    p.add_argument("--report-sizes", type=ints, default=ints("1e3,1e5"))
    p.add_argument("--chunk", type=int, default=65536)
    p.add_argument("--pin-configs", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--write", default=None, help="RESULTS.md to update")
    args = p.parse_args(argv)
    args.argv = " ".join(argv)
    run(args)


if __name__ == "__main__":
    main()
