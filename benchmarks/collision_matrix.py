"""Collision matrices of example-robot-data's robots, checked on their meshes, and the shipped SRDFs
audited; the Panda's ``jaxcollide acm`` timed.

For each robot (default: Panda, UR5, Kinova j2s6s200; ``--robots all`` adds xArm7, Z1, UR3 and
UR5 with its gripper), loaded from its URDF with the default minimal-cylinder fit (mimic joints
independent):

1. our collision matrix at clearance 0 (``n`` samples, the adversarial search on): every pair it
   disables that is not adjacent is checked on the URDF's own collision meshes with pinocchio +
   coal (:class:`jaxcollide.audit.MeshChecker`) on ``--mesh-n`` random configurations within the
   limits plus our witnesses of each pair. Clearance 0 disables the most pairs: at any larger
   clearance the disabled pairs are a subset (Never needs more, Adjacent and Always are the same);
2. the SRDFs example-robot-data ships for it, audited (:func:`jaxcollide.audit.audit_srdf`): their
   disabled pairs that collide within the limits, on our envelopes and on the meshes.

First ``jaxcollide acm`` on the Panda with ``--timing-samples`` (1e6) samples, in a fresh process
with an empty compilation cache: the wall and CPU time of the whole call and of the sampling (as
it prints them). Robots then run in order while the ``--budget`` allows (``--budget 0``: all).

Run:  .venv/bin/python benchmarks/collision_matrix.py [--robots panda,ur5,kinova|all] [--n 100000]
      [--mesh-n 20000] [--timing-samples 1000000] [--budget 0] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

SHARE = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share"
ERD = SHARE / "example-robot-data/robots"
UR = ERD / "ur_description"
ROBOTS = {
    "panda": ("Panda", ERD / "panda_description/urdf/panda.urdf",
              [ERD / "panda_description/srdf/panda.srdf"]),
    "ur5": ("UR5", UR / "urdf/ur5_robot.urdf", [UR / "srdf/ur5.srdf"]),
    "kinova": ("Kinova j2s6s200", ERD / "kinova_description/robots/kinova.urdf",
               [ERD / "kinova_description/srdf/kinova.srdf"]),
    "xarm7": ("xArm7", ERD / "xarm_description/urdf/xarm7.urdf",
              [ERD / "xarm_description/srdf/xarm7.srdf"]),
    "z1": ("Z1", ERD / "z1_description/urdf/z1.urdf", [ERD / "z1_description/srdf/z1.srdf"]),
    "ur3_gripper": ("UR3 + gripper", UR / "urdf/ur3_gripper.urdf", [UR / "srdf/ur3_gripper.srdf"]),
    "ur5_gripper": ("UR5 + gripper", UR / "urdf/ur5_gripper.urdf", [UR / "srdf/ur5_gripper.srdf"]),
    "ur5_limited": ("UR5 (joint-limited)", UR / "urdf/ur5_joint_limited_robot.urdf",
                    [UR / "srdf/ur5_joint_limited_robot.srdf"]),
}  # fmt: skip
DEFAULT_ROBOTS = "panda,ur5,kinova"
TITLE = "Collision matrix on real robots"
DEFAULT_BUDGET = 85.0  # seconds from process start: ~70 % of run_all's default limit per script


def run_robot(name: str, n: int, mesh_n: int) -> dict:
    """Matrix, mesh check of its disabled pairs, audit of the shipped SRDFs, for one robot."""
    from jaxcollide.audit import MeshChecker, audit_srdf
    from jaxcollide.collision_matrix import collision_matrix
    from jaxcollide.urdf import load_urdf

    label, urdf, srdfs = ROBOTS[name]
    t0 = time.perf_counter()
    robot = load_urdf(urdf, None, [SHARE], mimic="independent").robot
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = collision_matrix(robot, n_samples=n, seed=0, clearance=0.0)
    t_matrix = time.perf_counter() - t0
    meshes = MeshChecker(urdf, robot, [SHARE])
    ours = [(a, b, r) for a, b, r in m.disabled() if r != "Adjacent"]
    t0 = time.perf_counter()
    mine = audit_srdf(m, ours, meshes, n_mesh=mesh_n, seed=1, name="ours")
    t_mesh = time.perf_counter() - t0
    audits = [audit_srdf(m, s, meshes, n_mesh=mesh_n, seed=1, name=s.name) for s in srdfs]
    return dict(
        name=name, label=label, robot=robot, matrix=m, mine=mine, audits=audits,
        t_load=t_load, t_matrix=t_matrix, t_mesh=t_mesh,
    )  # fmt: skip


def time_cli(samples: int) -> dict:
    """``jaxcollide acm`` on the Panda in a fresh process with an empty compilation cache."""
    _, urdf, _ = ROBOTS["panda"]
    script = Path(sys.executable).parent / "jaxcollide"
    with tempfile.TemporaryDirectory() as cache:
        env = {k: v for k, v in os.environ.items() if k not in ("JAXCOLLIDE_NO_CACHE",)}
        env["JAXCOLLIDE_CACHE_DIR"] = cache
        argv = [str(script), "acm", "--robot", str(urdf), "--package-dir", str(SHARE), "--mimic",
                "independent", "--samples", str(samples), "--quiet"]  # fmt: skip
        t0 = time.perf_counter()
        r0 = os.times()
        out = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=1800)
        wall = time.perf_counter() - t0
        r1 = os.times()
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    line = next(x for x in out.stdout.splitlines() if x.startswith("sampling:"))
    sampling = float(line.split("(")[1].split(" s")[0])
    sampling_cpu = float(line.split("; ")[1].split(" s")[0]) if "; " in line else float("nan")
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    cmd = " ".join(["jaxcollide", "acm", "--robot", "…/panda.urdf", "--package-dir", "…",
                    "--mimic", "independent", "--samples", f"{samples:g}", "--quiet"])  # fmt: skip
    return dict(samples=samples, wall=wall, sampling=sampling, sampling_cpu=sampling_cpu, cpu=cpu,
                command=cmd, load=os.getloadavg()[0])  # fmt: skip


def markdown(rows: list, timing: dict | None, args, command: str, skipped: dict) -> str:
    import _common as C

    def pairs(entries, on_meshes=True):
        sel = [e for e in entries if (e.mesh_witness is not None if on_meshes else e.collides)]
        if not sel:
            return "none"
        return "; ".join(
            f"{e.link1}–{e.link2} ({e.reason}"
            + (f", meshes {e.mesh_rate:.2%}" if e.mesh_rate is not None else "")
            + (f", envelopes ≥ {e.rate:.2%}, deepest {e.depth:.3f} m" if e.depth < 0 else "")
            + ")"
            for e in sel
        )

    head = ["robot", "pairs (non-adjacent)", "ours at clearance 0: Always / Never",
            "ours disabled, colliding on the meshes", "shipped SRDF", "its disabled pairs",
            "colliding within the limits (envelopes)", "colliding on the meshes"]  # fmt: skip
    table = []
    for r in rows:
        m = r["matrix"]
        c = m.counts()
        n_eval = len(m.pair_names) - c["Adjacent"]
        for k, a in enumerate(r["audits"]):
            first = k == 0
            table.append([
                r["label"] if first else "",
                f"{len(m.pair_names)} ({n_eval})" if first else "",
                f"{c['Always']} / {c['Never']}" if first else "",
                (f"{len(r['mine'].on_meshes())} of {len(r['mine'].entries)}") if first else "",
                a.srdf, str(len(a.entries)), str(len(a.colliding())),
                f"{len(a.on_meshes())}: {pairs(a.entries)}",
            ])  # fmt: skip
    for name in args.robots.split(","):
        if name in skipped:
            table.append([ROBOTS[name][0], skipped[name], *(["—"] * (len(head) - 2))])
    total = sum(len(r["mine"].on_meshes()) for r in rows)
    floor_robots = [r for r in rows if r["name"] in ("panda", "ur5", "kinova")]
    parts = [
        f"Command: `{command}`",
        f"{C.cpu_model()}, {len(os.sched_getaffinity(0))} cores, {C.load_note()}. Robots from "
        "example-robot-data's URDFs, default fit (one minimal cylinder per mesh), mimic joints "
        f"independent. Our matrix: {args.n:,} samples within the joint limits (seed 0), clearance "
        '0 ("never in contact"; a larger clearance disables a subset of these pairs), the '
        "adversarial search on, distances from closed-form bounds. Meshes: the URDF's own "
        f"collision geometry, pinocchio + coal `computeCollisions` on {args.mesh_n:,} random "
        "configurations within the limits (seed 1) plus our witnesses of each pair (the "
        "configurations of its smallest sampled lower and upper bounds and of the search).",
        C.table(head, table),
        f"Our disabled non-adjacent pairs that collide on the meshes: {total} in total"
        + (
            " (the floor: 0 on the Panda, the UR5 and a third robot; met)."
            if total == 0 and len(floor_robots) >= 3
            else "."
        )
        + ' A shipped pair "colliding within the limits (envelopes)" certainly collides on our '
        "fitted cylinders somewhere (an upper bound below zero); only the mesh column says that "
        "the robot itself collides there.",
    ]
    for r in rows:
        for a in r["audits"]:
            bad = [e for e in a.entries if e.mesh_witness is not None]
            for e in bad:
                q = ", ".join(f"{v:.3f}" for v in e.mesh_witness)
                parts.append(
                    f"- {r['label']}, {a.srdf}: {e.link1}–{e.link2} ({e.reason or 'no reason'}) "
                    "collides on "
                    f"the meshes in {e.mesh_rate:.2%} of the configurations, e.g. at q = [{q}] "
                    f"rad ({', '.join(r['robot'].joint_names)})."
                )
    if timing:
        rate = timing["samples"] / timing["sampling"]
        parts.append(
            f"Timing: `{timing['command']}` in a fresh process with an empty compilation cache "
            f"(load average {timing['load']:.2f} at the end): {timing['wall']:.1f} s for the "
            f"whole call (URDF import and mesh fit, compilation, sampling, search), of which "
            f"{timing['sampling']:.1f} s sampling ({rate:,.0f} configurations/s, its compilation "
            f"included); CPU time {timing['cpu']:.1f} s for the call, "
            f"{timing.get('sampling_cpu', float('nan')):.1f} s for the sampling (both cores' "
            "work, whatever the load: on an idle 2-core machine the wall time is at least half "
            "of it). Floors: ≤ 20 s of sampling and ≤ 40 s for the call"
            + (
                " — met."
                if timing["sampling"] <= 20 and timing["wall"] <= 40
                else " — not met in this run (the load average says how busy the machine was)."
            )
        )
    return "\n\n".join(parts)


def main(argv=None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import _common as C

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default=DEFAULT_ROBOTS, help="comma-separated, or 'all'")
    ap.add_argument("--n", type=int, default=100_000, help="samples per collision matrix")
    ap.add_argument(
        "--mesh-n", type=int, default=20_000, help="random configurations on the meshes"
    )
    ap.add_argument("--timing-samples", type=int, default=1_000_000,
                    help="samples of the timed Panda command (0: not timed)")  # fmt: skip
    ap.add_argument("--budget", type=float, default=DEFAULT_BUDGET,
                    help="seconds from process start; robots that would end past it are not run")  # fmt: skip
    ap.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = ap.parse_args(argv)
    if args.robots == "all":
        args.robots = ",".join(ROBOTS)
    budget = C.Budget(args.budget)
    command = (
        C.command_line()
        if argv is None
        else C.command_line(["benchmarks/collision_matrix.py", *argv])
    )
    timing = time_cli(args.timing_samples) if args.timing_samples else None
    if timing:
        print(timing, flush=True)
    rows, skipped, took = [], {}, []
    for name in args.robots.split(","):
        est = max(took, default=0.0)
        if not budget.fits(est):
            skipped[name] = budget.why(est)
            continue
        t0 = time.perf_counter()
        rows.append(run_robot(name, args.n, args.mesh_n))
        took.append(time.perf_counter() - t0)
        r = rows[-1]
        print(r["label"], r["matrix"].counts(), f"{took[-1]:.0f} s", flush=True)
        print(r["mine"].summary())
        for a in r["audits"]:
            print(a.summary(), flush=True)
    text = markdown(rows, timing, args, command, skipped)
    if not args.no_write:
        C.write_section(TITLE, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
