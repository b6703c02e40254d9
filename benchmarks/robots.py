"""URDF robots at full speed: the Panda, the UR5 and the Kinova arm of example-robot-data, each with
its SRDF, beside pinocchio + coal in the same run.

Per robot (loaded with ``urdf_validation.load``: the default minimal-cylinder fit of the meshes,
``mimic="independent"`` as pinocchio reads the URDF), float32, configurations uniform within the
joint limits (continuous joints: [-π, π]):

* ``fk`` (jitted with ``forward_options()``), ``min_distance``, ``below_threshold(q, 0)``,
  ``self_collision`` (every pair's exact distance), ``min_distance_and_grad`` (the library's value
  and gradient per configuration) and ``value_and_grad`` (a user's ``jax.jit`` of
  ``jax.value_and_grad`` of the summed ``min_distance``), at ``--sizes`` (``--report-sizes`` for
  the three slow ones): the first call in this process (tracing and compiling, with an empty cache
  of its own) and the median of warm calls (``benchmarks/_common.time_sized``);
* the first call of each of these but ``fk`` at ``--first-n`` configurations in a fresh process
  with an empty compilation cache,
  then in a second fresh process with the cache the first one left (the robot's loading, mesh
  fitting included, is timed apart);
* the README's ``jaxcollide check --robot paper …`` command as a user runs it (the whole process:
  interpreter, imports, compilation or cache, output), with an empty cache, then twice with it;
* pinocchio ``computeCollisions`` (stop at the first collision) and ``computeDistances`` from a
  Python loop over ``--pin-configs`` configurations, on the original meshes and on our fitted
  shapes (the same cylinders and boxes as coal objects).

Usage::

    .venv/bin/python benchmarks/robots.py            # every row (tens of minutes on two cores)
    .venv/bin/python benchmarks/robots.py --quick    # 1e5 (1e4 for the slow two), first calls of the Panda
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

# This process's own empty compilation cache, so that its first calls compile (set before
# jaxcollide is imported); a --first-child process keeps the cache its parent chose.
if "--first-child" not in sys.argv:
    os.environ["JAXCOLLIDE_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxcollide-robots-")
os.environ["JAXCOLLIDE_NO_CACHE"] = ""  # the library's default (benchmarks/_common turns it off)

import _common as C
import jax
import jax.numpy as jnp
import numpy as np
import urdf_validation as U

import jaxcollide as jc
from jaxcollide.xla import forward_options

TITLE = "Robots: URDF arms"
LABEL = {"panda": "Panda", "ur5": "UR5", "kinova": "Kinova j2s6s200"}
FUNCS = (
    "fk",
    "min_distance",
    "below_threshold(q, 0)",
    "self_collision",
    "min_distance_and_grad",
    "value_and_grad",
)
SLOW = ("self_collision", "min_distance_and_grad", "value_and_grad")  # at --report-sizes only
FIRST = FUNCS[1:]
# VAMP, quoted as benchmarks/peers.py quotes it (not measured by us).
VAMP = (
    "VAMP's Panda (quoted in the Peers section, not measured by us): a C++ boolean check of 59 "
    "spheres fitted to the meshes, 63–79 ns per configuration on one core, 8 configurations per "
    "SIMD call. What differs: spheres approximating the meshes, a boolean only, no distances or "
    "gradients, one core of hand-vectorised C++; ours: exact cylinders and boxes containing the "
    "meshes, signed distances and gradients, XLA on two cores."
)


def functions(robot):
    """``{name: f(q)}``: the public calls timed, each compiled on its first call."""
    kin = robot.kinematics
    fk = jax.jit(lambda q: jc.fk(kin, q), compiler_options=forward_options())
    vg = jax.jit(jax.value_and_grad(lambda q: jnp.sum(jc.min_distance(robot, q))))
    return {
        "fk": fk,
        "min_distance": lambda q: jc.min_distance(robot, q),
        "below_threshold(q, 0)": lambda q: jc.below_threshold(robot, q, 0.0),
        "self_collision": lambda q: jc.self_collision(robot, q).distances,
        "min_distance_and_grad": lambda q: jc.min_distance_and_grad(robot, q),
        "value_and_grad": vg,
    }


# ----------------------------------------------------------------------------------------------
# pinocchio + coal


def pin_fitted(model, robot):
    """A coal GeometryModel of our robot's shapes (cylinders and boxes) on pinocchio's frames, with
    our shape pairs: coal on exactly the shapes we check. Returns ``(gmodel, groups)`` as
    ``urdf_validation.set_pairs`` does."""
    import coal
    import pinocchio as pin

    gmodel = pin.GeometryModel()
    ids: dict[tuple[int, int], int] = {}
    for b, body in enumerate(robot.bodies):
        fid = model.getFrameId("world" if body.frame == "world_urdf" else body.frame)
        frame = model.frames[fid]
        for k, s in enumerate(body.shapes):
            if s.kind == "cylinder":
                p0, p1 = np.asarray(s.p0), np.asarray(s.p1)
                axis = p1 - p0
                length = float(np.linalg.norm(axis))
                z = axis / length
                x = np.cross(z, [1.0, 0, 0]) if abs(z[0]) < 0.9 else np.cross(z, [0, 1.0, 0])
                x /= np.linalg.norm(x)
                place = pin.SE3(np.column_stack([x, np.cross(z, x), z]), 0.5 * (p0 + p1))
                geom = coal.Cylinder(float(s.radius), length)
            elif s.kind == "box":
                place = pin.SE3(np.asarray(s.rotation), np.asarray(s.center))
                geom = coal.Box(*(2.0 * np.asarray(s.half_extents)))
            else:
                raise ValueError(f"{s.kind}: this benchmark builds cylinders and boxes only")
            obj = pin.GeometryObject(
                f"{body.name}_{k}", frame.parentJoint, frame.placement * place, geom
            )
            ids[(b, k)] = gmodel.addGeometryObject(obj)
    groups = []
    for i, j in robot.pairs:
        idx = []
        for ka in range(len(robot.bodies[i].shapes)):
            for kb in range(len(robot.bodies[j].shapes)):
                gmodel.addCollisionPair(pin.CollisionPair(ids[(i, ka)], ids[(j, kb)]))
                idx.append(len(gmodel.collisionPairs) - 1)
        groups.append(idx)
    return gmodel, groups


def pin_rows(name, robot, Q, ours):
    """pinocchio + coal seconds per configuration: ``{(geometry, call): s}``, and the largest
    |ours - coal| of the fitted shapes' body-pair distances over separated pairs (``ours``: our
    ``self_collision`` distances of ``Q``)."""
    model, meshes = U.pin_models(U.ROBOTS[name][0])
    mesh_groups = U.set_pairs(model, meshes, robot)
    fitted, fit_groups = pin_fitted(model, robot)
    Qp = U.pin_configs(model, robot, Q.astype(np.float64))
    out = {}
    for geom, (gm, groups) in {
        "meshes": (meshes, mesh_groups),
        "our shapes": (fitted, fit_groups),
    }.items():
        _, out[(geom, "computeCollisions")] = U.coal_collisions(model, gm, groups, Qp)
        d, out[(geom, "computeDistances")] = U.coal_distances(model, gm, groups, Qp)
        if geom == "our shapes":
            sep = d > 1e-3
            out["agree"] = float(np.max(np.abs(ours - d)[sep])) if sep.any() else float("nan")
    return out


# ----------------------------------------------------------------------------------------------
# First calls in fresh processes


def first_calls_child(name: str, n: int) -> None:
    """In a fresh process: load the robot, then time the first call of each of :data:`FIRST`."""
    t0 = time.perf_counter()
    robot = U.load(name).robot
    out = {"load_s": time.perf_counter() - t0}
    q = jnp.asarray(C.random_configs(robot, n, seed=1))
    f = functions(robot)
    for k in FIRST:
        t0 = time.perf_counter()
        C.block(f[k](q))
        out[k] = time.perf_counter() - t0
    print("FIRST " + json.dumps(out), flush=True)


def _fresh_cache_env(prefix: str) -> dict:
    """This process's environment for a child with a new, empty cache of its own (no other
    jaxcollide or JAX cache setting carried over)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXCOLLIDE_", "JAX_COMP"))}
    env["JAXCOLLIDE_CACHE_DIR"] = tempfile.mkdtemp(prefix=prefix)
    return env


def first_calls(name: str, n: int) -> dict:
    """``{"cold": {...}, "cached": {...}}`` from two fresh processes sharing one new cache."""
    env = _fresh_cache_env("jaxcollide-first-")
    res = {}
    for label in ("cold", "cached"):
        p = subprocess.run(
            [sys.executable, __file__, "--first-child", name, "--first-n", str(n)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        line = next(x for x in p.stdout.splitlines() if x.startswith("FIRST "))
        res[label] = json.loads(line[len("FIRST ") :])
    return res


# ----------------------------------------------------------------------------------------------


CHECK_COMMAND = ["check", "--robot", "paper", "--deg", "-97,-11,-137,91,9,6,20"]


def check_command() -> dict:
    """Wall seconds of ``jaxcollide CHECK_COMMAND`` in fresh processes sharing one new cache:
    ``{"cold": s, "cached": [s, s]}``."""
    env = _fresh_cache_env("jaxcollide-check-")
    exe = os.path.join(os.path.dirname(sys.executable), "jaxcollide")
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([exe, *CHECK_COMMAND], env=env, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    return {"cold": times[0], "cached": times[1:]}


def run(args):
    rows = []  # (robot, function, n, first_s, timing)
    pins, firsts, info, cmd = {}, {}, {}, {}

    def flush(final=False):
        text = markdown(args, rows, pins, firsts, info, final, cmd)
        if not args.no_write:
            C.write_section(TITLE, text)
        if final:
            print(text)

    for name in args.robots:
        robot = U.load(name).robot
        kinds = {f"{g.kind_a}-{g.kind_b}": len(g) for g in robot.groups}
        info[name] = (robot.dof, len(robot.pairs), robot.n_shape_pairs, kinds)
        f = functions(robot)
        Q = C.random_configs(robot, max(args.sizes + args.report_sizes), seed=0)
        for k in FUNCS:
            for n in args.report_sizes if k in SLOW else args.sizes:
                q = jnp.asarray(Q[:n])
                t0 = time.perf_counter()
                C.block(f[k](q))
                first = time.perf_counter() - t0
                t = C.time_sized(f[k], q, repeats=args.repeats, min_time=0.2, max_time=5.0)
                rows.append((name, k, n, first, t))
                print(f"[robots] {name} {k} n={n}: first {first:.1f} s, {t}", flush=True)
                flush()
        if args.pin_configs:
            # Ours from the self_collision executable already compiled for a batch that holds
            # the pinocchio configurations (a prefix of it).
            n = min((m for m in args.report_sizes if m >= args.pin_configs), default=None)
            k = args.pin_configs if n is not None else min(args.pin_configs, max(args.report_sizes))
            n = n or max(args.report_sizes)
            ours = np.asarray(f["self_collision"](jnp.asarray(Q[:n])))[:k]
            pins[name] = pin_rows(name, robot, Q[:k], ours)
            flush()
        if name in args.first_robots:
            firsts[name] = first_calls(name, args.first_n)
            flush()
    if args.first_robots:
        cmd.update(check_command())
        print(f"[robots] jaxcollide check: {cmd}", flush=True)
    flush(final=True)


def _us(t, n):
    return t["median"] / n * 1e6


def markdown(args, rows, pins, firsts, info, final: bool, cmd=None) -> str:
    lines = [f"Command: `{C.command_line()}`", ""]
    if not final:
        lines += [C.PARTIAL_NOTE, ""]
    lines.append(
        f"example-robot-data URDFs with their SRDFs, the default minimal-cylinder fit, "
        f'`mimic="independent"`; float32; configurations uniform within the joint limits '
        f"(seed 0); {C.cpu_model()}, {jax.devices()[0].device_kind}, jax {jax.__version__}; "
        f"{C.load_note()} (at the end of the run). First call: tracing, compiling and one run in "
        "this process, whose compilation cache starts empty; run: median of warm calls "
        "(`block_until_ready`; one call where a call takes over 1 s, marked 1 run)."
    )
    lines.append("")
    for name, (dof, P, S, kinds) in info.items():
        lines.append(
            f"- {LABEL.get(name, name)}: {dof} dof, {P} body pairs, {S} shape pairs "
            f"({', '.join(f'{k} {v}' for k, v in kinds.items())})."
        )
    lines += [
        "",
        "| robot | call | N | first call (s) | run (s) | µs / config |",
        "|---|---|---|---|---|---|",
    ]
    for name, k, n, first, t in rows:
        run = f"{t['median']:.4g}" + (" (1 run)" if t.get("single") else "")
        lines.append(
            f"| {LABEL.get(name, name)} | {k} | {n:,} | {first:.1f} | {run} | {_us(t, n):.3g} |"
        )
    if pins:
        lines += [
            "",
            f"pinocchio + coal, one configuration per call from a Python loop over "
            f"{args.pin_configs:,} configurations of the same batch:",
            "",
            "| robot | geometry | computeCollisions (µs) | computeDistances (µs) | "
            "our below_threshold (µs) | ours faster |",
            "|---|---|---|---|---|---|",
        ]
        for name, p in pins.items():
            ours = [_us(t, n) for r, k, n, _, t in rows if r == name and k == FUNCS[2]]
            mine = ours[-1] if ours else float("nan")
            for geom in ("meshes", "our shapes"):
                cc = p[(geom, "computeCollisions")] * 1e6
                cd = p[(geom, "computeDistances")] * 1e6
                lines.append(
                    f"| {LABEL.get(name, name)} | {geom} | {cc:.3g} | {cd:.3g} | {mine:.3g} | "
                    f"{cc / mine:.1f}× |"
                )
        agree = ", ".join(f"{LABEL.get(n, n)} {p['agree']:.1e} m" for n, p in pins.items())
        lines += [
            "",
            f"Largest |ours − coal| body-pair distance on our shapes, over pairs separated by more "
            f"than 1 mm (coal's GJK tolerance on cylinders): {agree}.",
        ]
    if firsts:
        lines += [
            "",
            f"First call at N = {args.first_n:,} in a fresh process: with an empty compilation "
            "cache, then in a second process with the cache the first left (robot loading and "
            "mesh fitting apart):",
            "",
            "| robot | cache | load (s) | " + " | ".join(FIRST) + " |",
            "|---|---|---|" + "---|" * len(FIRST),
        ]
        for name, r in firsts.items():
            for label in ("cold", "cached"):
                x = r[label]
                cells = " | ".join(f"{x[k]:.1f}" for k in FIRST)
                lines.append(f"| {LABEL.get(name, name)} | {label} | {x['load_s']:.1f} | {cells} |")
    if cmd:
        cached = ", ".join(f"{t:.1f}" for t in cmd["cached"])
        lines += [
            "",
            f"`jaxcollide {' '.join(CHECK_COMMAND)}` (the README's command), the whole process as a "
            f"user runs it: {cmd['cold']:.1f} s with an empty cache, then {cached} s with the cache "
            "it left (floor: 3 s with the cache).",
        ]
    lines += ["", VAMP]
    floors = []
    big = {(r, k): _us(t, n) for r, k, n, _, t in rows if n == max(args.sizes)}
    for r in info:
        if (r, "fk") in big:
            floors.append(f"{LABEL.get(r, r)} FK {big[(r, 'fk')]:.2g} µs (floor 0.5)")
    for k, floor in (("min_distance", 5), (FUNCS[2], 2), ("self_collision", 15)):
        if ("panda", k) in big:
            floors.append(f"Panda {k} {big[('panda', k)]:.3g} µs (floor {floor})")
    if floors:
        lines += [
            "",
            f"Against the issue's floors at N = {max(args.sizes):,}: " + "; ".join(floors) + ".",
        ]
    return "\n".join(lines)


def _ints(s):
    return [int(float(x)) for x in s.split(",") if x]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--robots", type=lambda s: s.split(","), default=["panda", "ur5", "kinova"])
    p.add_argument("--sizes", type=_ints, default=_ints("1,100,1e4,1e5"))
    p.add_argument("--report-sizes", type=_ints, default=_ints("100,1e4"))
    p.add_argument("--pin-configs", type=int, default=2000)
    p.add_argument("--first-robots", type=lambda s: [x for x in s.split(",") if x], default=None)
    p.add_argument("--first-n", type=int, default=100)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--quick",
        action="store_true",
        help="1e5 (1e4: self_collision, value_and_grad), short loops, Panda first calls",
    )
    p.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    p.add_argument("--first-child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.first_child:
        first_calls_child(args.first_child, args.first_n)
        return
    if args.quick:
        args.sizes, args.report_sizes = _ints("1e5"), _ints("1e4")
        args.pin_configs, args.repeats = min(args.pin_configs, 300), 3
        if args.first_robots is None:
            args.first_robots = ["panda"]
    if args.first_robots is None:
        args.first_robots = list(args.robots)
    run(args)


if __name__ == "__main__":
    main()
