"""URDF import validated against pinocchio + coal on example-robot-data's robots.

For each robot (Panda, UR5, Kinova Jaco j2s6s200), with the SRDF's disabled pairs on both sides and
exactly the body pairs our Robot checks:

1. in-collision decisions of our fitted models (``--fits``: one minimal cylinder per mesh — the
   paper's envelope —, one capsule per mesh as pyroki builds it; also available: our tighter
   capsule, 3 cylinders per mesh) against pinocchio + coal's ``computeCollisions`` on the ORIGINAL
   meshes, per (configuration, pair): false alarms (we say collision, coal does not) and misses
   (coal says collision, we do not). Decisions are float32 (one compiled check per model, also the
   one timed); ``--f64`` computes them in float64 as well and reports the float32 decisions beside
   them (float32 results of the cylinder-cylinder kernel were once found to depend on the batch
   they are evaluated in; fixed since, and ``benchmarks/accuracy_cylinder.py`` checks it);
2. throughput: our batched float32 check (jit, compiled before timing, ``block_until_ready``) and
   pinocchio + coal (``computeCollisions`` over all pairs, one configuration at a time, C++ loop
   driven from Python) on the same configurations.

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): 5,000 configurations per robot
(the issue asks for 100,000: ``--n 100000``), robots in order while the ``--budget``
(``DEFAULT_BUDGET`` seconds from the process start, about 70 % of that limit) allows; a robot that
would end past it is listed as not run. The section ``## URDF robots`` of benchmarks/RESULTS.md is
rewritten after every robot.

Run:  .venv/bin/python benchmarks/urdf_validation.py [--n 100000] [--robots panda,ur5,kinova]
      [--fits cylinder,pyroki_capsule,capsule,cylinders] [--f64] [--budget 0] [--no-write]

The helpers (``pin_models``, ``pin_configs``, ``set_pairs``, ``coal_*``) are also used by
tests/test_urdf.py.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import sysconfig
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# example-robot-data installs its files under the running interpreter's site-packages.
SHARE = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share"
ERD = SHARE / "example-robot-data/robots"

ROBOTS = {
    "panda": (
        ERD / "panda_description/urdf/panda.urdf",
        ERD / "panda_description/srdf/panda.srdf",
    ),
    "panda_primitives": (
        ERD / "panda_description/urdf/panda_collision.urdf",
        ERD / "panda_description/srdf/panda.srdf",
    ),
    "ur5": (ERD / "ur_description/urdf/ur5_robot.urdf", ERD / "ur_description/srdf/ur5.srdf"),
    "kinova": (
        ERD / "kinova_description/robots/kinova.urdf",
        ERD / "kinova_description/srdf/kinova.srdf",
    ),
}


def load(name: str, mesh_fit: str = "cylinder", margin: float = 0.0):
    """Our import of one of :data:`ROBOTS` (mimic joints independent, as in pinocchio)."""
    from jaxcollide.urdf import load_urdf

    urdf, srdf = ROBOTS[name]
    return load_urdf(urdf, srdf, [SHARE], mesh_fit=mesh_fit, margin=margin, mimic="independent")


def pin_models(urdf: Path):
    """pinocchio Model and collision GeometryModel (original meshes/primitives) of a URDF."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf))
    gmodel = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, [str(SHARE)])
    return model, gmodel


def pin_configs(model, robot, Q: np.ndarray) -> np.ndarray:
    """Our ``(N, dof)`` configurations as pinocchio ``(N, nq)`` ones (continuous joints: cos, sin)."""
    out = np.zeros((len(Q), model.nq))
    for i, name in enumerate(robot.joint_names):
        jm = model.joints[model.getJointId(name)]
        if jm.nq == 1:
            out[:, jm.idx_q] = Q[:, i]
        else:
            out[:, jm.idx_q] = np.cos(Q[:, i])
            out[:, jm.idx_q + 1] = np.sin(Q[:, i])
    return out


def random_configs(robot, n: int, seed: int = 0) -> np.ndarray:
    """Uniform within the joint limits (continuous joints: [-pi, pi])."""
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, (n, robot.dof))


def set_pairs(model, gmodel, robot) -> list[list[int]]:
    """Replace gmodel's collision pairs by the geometry pairs of our robot's checked body pairs.

    Returns, per body pair (``robot.pair_names`` order), the indices of its coal collision pairs.
    """
    import pinocchio as pin

    link = [model.frames[g.parentFrame].name for g in gmodel.geometryObjects]
    link = ["world_urdf" if n == "world" else n for n in link]
    gmodel.removeAllCollisionPairs()
    groups: list[list[int]] = []
    for a, b in robot.pair_names:
        ga = [i for i, n in enumerate(link) if n == a]
        gb = [i for i, n in enumerate(link) if n == b]
        if not ga or not gb:
            raise ValueError(f"pair ({a}, {b}): no coal geometry")
        idx = []
        for i in ga:
            for j in gb:
                gmodel.addCollisionPair(pin.CollisionPair(min(i, j), max(i, j)))
                idx.append(gmodel.collisionPairs.__len__() - 1)
        groups.append(idx)
    return groups


def coal_collisions(model, gmodel, groups, Qp: np.ndarray) -> tuple[np.ndarray, float]:
    """``(N, P)`` bool: coal's per-body-pair collision decisions; and seconds per configuration."""
    import pinocchio as pin

    data, gdata = model.createData(), pin.GeometryData(gmodel)
    out = np.zeros((len(Qp), len(groups)), bool)
    n_cp = len(gmodel.collisionPairs)
    flags = np.zeros(n_cp, bool)
    t = 0.0
    for k in range(len(Qp)):
        t0 = time.perf_counter()
        pin.computeCollisions(model, data, gmodel, gdata, Qp[k], False)
        t += time.perf_counter() - t0
        res = gdata.collisionResults
        for c in range(n_cp):
            flags[c] = res[c].isCollision()
        for p, idx in enumerate(groups):
            out[k, p] = flags[idx].any()
    return out, t / max(len(Qp), 1)


def coal_distances(model, gmodel, groups, Qp: np.ndarray) -> tuple[np.ndarray, float]:
    """``(N, P)`` coal ``computeDistances`` per body pair (min over its geometry pairs)."""
    import pinocchio as pin

    data, gdata = model.createData(), pin.GeometryData(gmodel)
    out = np.zeros((len(Qp), len(groups)))
    t = 0.0
    for k in range(len(Qp)):
        t0 = time.perf_counter()
        pin.computeDistances(model, data, gmodel, gdata, Qp[k])
        t += time.perf_counter() - t0
        d = np.array([r.min_distance for r in gdata.distanceResults])
        for p, idx in enumerate(groups):
            out[k, p] = d[idx].min()
    return out, t / max(len(Qp), 1)


def _padded(Q: np.ndarray, chunk: int, dtype) -> tuple[int, np.ndarray]:
    """``(chunk, Qf)``: the chunk size (at most ``len(Q)``) and ``Q`` in ``dtype`` padded with
    copies of its first row to a whole number of chunks (one compiled shape)."""
    chunk = min(chunk, len(Q))
    pad = (-len(Q)) % chunk
    return chunk, np.concatenate([Q, np.repeat(Q[:1], pad, 0)]).astype(dtype)


def our_decisions(robot, Q: np.ndarray, chunk: int = 20000, dtype=np.float64):
    """``(N, P)`` bool ``distance < 0`` from our batched check, and seconds per configuration
    (compile excluded: compiled ahead of time for the chunk's shape). float64 needs
    ``jax_enable_x64``; the decisions reported by :func:`main` are float64 (see its note on float32).
    """
    import jax
    import jax.numpy as jnp

    from jaxcollide.check import pair_distances

    n = len(Q)
    chunk, Qf = _padded(Q, chunk, dtype)
    # Compiled ahead of time for the chunk's shape (no warm-up run of a whole chunk).
    f = jax.jit(lambda q: pair_distances(robot, q) < 0.0).lower(jnp.asarray(Qf[:chunk])).compile()
    out = []
    t0 = time.perf_counter()
    for s in range(0, len(Qf), chunk):
        out.append(f(jnp.asarray(Qf[s : s + chunk])).block_until_ready())
    t = time.perf_counter() - t0
    return np.concatenate([np.asarray(o) for o in out])[:n], t / n


def our_any_collision(robot, Q: np.ndarray, chunk: int = 20000) -> tuple[np.ndarray, float]:
    """``(N,)`` bool "some checked pair in collision" (exact distance < 0) from
    ``jaxcollide.below_threshold``'s core with zero thresholds (exact kernels only where a bound
    is below zero, a configuration done at its first such pair), float32, compiled as the library
    compiles it for concrete inputs (``forward_options()``), and seconds per configuration."""
    import jax
    import jax.numpy as jnp

    from jaxcollide.check import _below_threshold
    from jaxcollide.xla import forward_options

    n = len(Q)
    chunk, Qf = _padded(Q, chunk, np.float32)
    thr = jnp.zeros((len(robot.pairs),), jnp.float32)
    f = jax.jit(lambda q: _below_threshold(robot, q, None, thr))
    f = f.lower(jnp.asarray(Qf[:chunk])).compile(forward_options())
    parts = [jnp.asarray(Qf[s : s + chunk]) for s in range(0, len(Qf), chunk)]
    f(parts[0]).block_until_ready()  # warm
    t0 = time.perf_counter()
    out = [f(x).block_until_ready() for x in parts]
    t = time.perf_counter() - t0
    return np.concatenate([np.asarray(o) for o in out])[:n], t / n


def confusion(ours: np.ndarray, ref: np.ndarray) -> dict:
    """False alarms / misses per (configuration, pair) and per configuration (any pair)."""
    any_o, any_r = ours.any(1), ref.any(1)
    return dict(
        pairs_ref=int(ref.sum()),
        false_alarms=int((ours & ~ref).sum()),
        misses=int((~ours & ref).sum()),
        configs_ref=int(any_r.sum()),
        config_false_alarms=int((any_o & ~any_r).sum()),
        config_misses=int((~any_o & any_r).sum()),
    )


TITLE = "URDF robots"
DEFAULT_BUDGET = 55.0  # seconds from process start: ~70 % of run_all.LIMITS[this script]
LABEL = {"panda": "Panda", "ur5": "UR5", "kinova": "Kinova j2s6s200"}


def markdown(rows: list, args, command: str, budget, skipped: dict, final: bool) -> str:
    import _common as C

    f64 = args.f64
    head = [
        "robot",
        "fit",
        "pairs (shape pairs)",
        "fit vol / hull vol",
        "coal collisions (pair, config)",
        "false alarms (pair, config)",
        "misses (pair, config)",
    ]
    if f64:
        head.append("float32: false alarms, misses (pair)")
    head += ["ours float32 µs/config", "ours, any pair (boolean) µs/config", "coal µs/config"]
    table = []
    for r in rows:
        line = [
            LABEL.get(r["robot"], r["robot"]),
            r["fit"],
            f"{r['pairs']} ({r['shape_pairs']})",
            f"{r['volume_ratio']:.2f}",
            f"{r['pairs_ref']}, {r['configs_ref']}",
            f"{r['false_alarms']}, {r['config_false_alarms']}",
            f"{r['misses']}, {r['config_misses']}",
        ]
        if f64:
            line.append(f"{r['f32_false_alarms']}, {r['f32_misses']}")
        anyc = f"{r['t_any_us']:.3g}" if r.get("t_any_us") is not None else "—"
        line += [f"{r['t_ours_us']:.3g}", anyc, f"{r['t_coal_us']:.3g}"]
        table.append(line)
    done = {r["robot"] for r in rows}
    for name in args.robots.split(","):
        if name not in done:
            why = skipped.get(name, C.PENDING)
            table.append([LABEL.get(name, name), args.fits, why, *(["—"] * (len(head) - 3))])
    misses = sum(r["misses"] for r in rows)
    fa = {}
    for r in rows:
        fa.setdefault(r["robot"], {})[r["fit"]] = r["config_false_alarms"]
    comp = [
        f"{LABEL.get(k, k)}: {v['cylinder']:,} vs {v['pyroki_capsule']:,}"
        for k, v in fa.items()
        if "cylinder" in v and "pyroki_capsule" in v
    ]
    dec = (
        "float64 (`--f64`; the float32 column: the float32 check on the same configurations)"
        if f64
        else "float32 (`--f64` adds float64 decisions beside them)"
    )
    parts = [
        f"Command: `{command}`",
        *([] if final else [C.PARTIAL_NOTE]),
        f"{C.cpu_model()}, {len(os.sched_getaffinity(0))} cores, {C.load_note()}. {args.n:,} random "
        "configurations per robot (uniform within the joint limits, seed 0; the issue asks for "
        "100,000: `--n 100000`). "
        + (
            f"Robots run in order while the script's budget ({budget.seconds:.0f} s from its "
            "start, `--budget`) allows."
            if budget.seconds
            else "No time budget (`--budget 0`)."
        ),
        "Our in-collision decisions (body-pair signed distance < 0) against pinocchio + coal "
        "`computeCollisions` on the ORIGINAL meshes, over exactly the body pairs our Robot checks "
        f"(adjacent and SRDF-disabled pairs excluded on both sides). Decisions in {dec}.",
        C.table(head, table),
        (
            f"Misses: {misses} in total"
            + (
                " (none, as there must be none when the fit contains the mesh)."
                if misses == 0
                else " — a miss means a fit does NOT contain its mesh somewhere: investigate."
            )
        )
        + (
            " Configurations falsely flagged, minimal cylinders vs pyroki capsules: "
            + "; ".join(comp)
            + "."
            if comp
            else ""
        )
        + " Throughput (last three columns): ours is one jitted batched float32 call per chunk of "
        "up to 20,000 configurations (compiled before timing, `block_until_ready`), for every "
        "pair's decision and, on the Panda's cylinders (beside VAMP's figure below), for the "
        "boolean alone (some pair in collision: `jaxcollide.below_threshold` with zero thresholds, which stops at a "
        "configuration's first pair in collision and evaluates exact kernels only where a "
        "capsule or separating-axis bound is below zero; configurations where it disagrees with "
        "the per-pair decisions: "
        + (
            ", ".join(
                f"{LABEL.get(r['robot'], r['robot'])} {r['any_disagree']}"
                for r in rows
                if r.get("any_disagree") is not None
            )
            or "none compared"
        )
        + "); coal is `computeCollisions` over all pairs, one "
        "configuration per call.",
    ]
    panda = next((r for r in rows if r["robot"] == "panda" and r.get("t_any_us")), None)
    if panda:
        parts.append(
            "Beside VAMP (quoted in the Peers section, not measured by us: its C++ boolean check "
            "of a 59-sphere Panda, 8 configurations per SIMD call, 63–79 ns per configuration on "
            "one core; ~0.8 µs per single call from Python), our Panda from its URDF: "
            f"{panda['t_any_us']:.3g} µs per configuration for the boolean, "
            f"{panda['t_ours_us']:.3g} µs for every pair's decision ({panda['shape_pairs']} "
            f"cylinder pairs, {panda['pairs']} body pairs, float32, batches of "
            f"{min(args.n, 20000):,}, both cores). What differs: VAMP's spheres approximate "
            "the meshes and may miss or invent contacts where the fit is loose; our cylinders "
            "contain the meshes (0 misses above) and their distances are exact to the kernel's "
            "tolerance; VAMP gives a boolean only, we give signed distances and gradients too; "
            "VAMP's figure is one core of hand-vectorised C++, ours XLA on two cores."
        )
    return "\n\n".join(parts)


def main(argv=None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import _common as C

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=5_000)
    ap.add_argument("--robots", default="panda,ur5,kinova")
    ap.add_argument("--fits", default="cylinder,pyroki_capsule")
    ap.add_argument("--f64", action="store_true", help="decisions in float64 too (2nd compile)")
    ap.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        help="seconds from process start; robots that would end past it are not run (0: none)",
    )
    ap.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = ap.parse_args(argv)
    budget = C.Budget(args.budget)
    import jax

    import jaxcollide  # noqa: F401  (XLA flags before JAX starts)

    if args.f64:
        jax.config.update("jax_enable_x64", True)  # float64 decisions; timing below is float32

    command = (
        C.command_line()
        if argv is None
        else C.command_line(["benchmarks/urdf_validation.py", *argv])
    )
    print(f"# {platform.processor() or platform.machine()}, jax {jax.__version__}, {jax.devices()}")
    print(f"# N = {args.n} random configurations per robot (uniform in joint limits, seed 0)")
    rows: list = []
    skipped: dict = {}
    per_robot: list[float] = []

    def flush(final=False):
        text = markdown(rows, args, command, budget, skipped, final)
        if not args.no_write:
            C.write_section(TITLE, text)
        if final:
            print(text)

    for name in args.robots.split(","):
        est = max(per_robot, default=0.0)
        if not budget.fits(est):
            skipped[name] = budget.why(est)
            flush()
            continue
        t_robot, t_extra = time.perf_counter(), 0.0
        urdf, _ = ROBOTS[name]
        model, gmodel = pin_models(urdf)
        ref = None
        for fit in args.fits.split(","):
            t0 = time.perf_counter()
            imp = load(name, mesh_fit=fit)
            t_load = time.perf_counter() - t0
            robot = imp.robot
            Q = random_configs(robot, args.n)
            if ref is None:
                groups = set_pairs(model, gmodel, robot)
                Qp = pin_configs(model, robot, Q)
                ref, t_coal = coal_collisions(model, gmodel, groups, Qp)
                ref_pairs = list(robot.pair_names)
            assert list(robot.pair_names) == ref_pairs
            ours32, t_ours = our_decisions(robot, Q, dtype=np.float32)
            ours = our_decisions(robot, Q, dtype=np.float64)[0] if args.f64 else ours32
            t_any = disagree = None
            if name == "panda" and fit == "cylinder":  # our boolean, beside VAMP's figure
                t0 = time.perf_counter()
                anyc, t_any = our_any_collision(robot, Q)
                disagree = int(np.sum(anyc != ours32.any(axis=-1)))
                t_extra += time.perf_counter() - t0
            c = confusion(ours, ref)
            c32 = confusion(ours32, ref)
            vol = sum(m.volume for m in imp.fits.values())
            hull = sum(m.hull_volume for m in imp.fits.values())
            row = dict(robot=name, fit=fit, pairs=len(robot.pairs), shape_pairs=robot.n_shape_pairs,
                       volume_ratio=vol / hull, t_ours_us=t_ours * 1e6, t_coal_us=t_coal * 1e6,
                       t_any_us=None if t_any is None else t_any * 1e6, any_disagree=disagree,
                       load_s=t_load, f32_false_alarms=c32["false_alarms"],
                       f32_misses=c32["misses"], **c)  # fmt: skip
            rows.append(row)
            print(row, flush=True)
        # The next robot's estimate leaves out the Panda's extra boolean compile.
        per_robot.append(time.perf_counter() - t_robot - t_extra)
        flush()
    flush(final=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
