"""jaxcollide beside its peers on the same robot and the same configurations, in one run.

The paper's arm (``load_robot("paper")``: 25 checked body pairs, 37 cylinder pairs), float32, the
same random configurations (uniform within the joint limits, fixed seed) for every implementation:

* **jaxcollide**, batched (``--sizes``, default 1, 1e2, 1e4 and 1e6 configurations):
  per-pair distances (``check.pair_distances``), the boolean abort (any pair below its eq. 3
  threshold, the Monitor's rule: ``jaxcollide.below_threshold``), the minimum distance
  (``check.min_distance``) and the value and gradient of the minimum distance
  (``vmap(value_and_grad(min_distance))``).
  Compile time is separate (``lower().compile()``; the min-distance and abort rows with
  ``jaxcollide.xla.forward_options()``, as the library compiles them for concrete inputs); run
  time is the median of warm runs; memory is
  XLA's buffer estimate of the executable (arguments + outputs + temporaries) and this process's
  peak RSS. A batch above 1e4 runs as calls of the 1e4 executable on device-resident slices
  (bounded memory, no extra compile), timed once; one whose pass would take longer than
  ``--max-big-s`` (30 s; the pair distances: ~280 s) says not run, with its estimate.
  ``--monitor`` adds the single-configuration ``Monitor.step`` (NumPy in, Python bool out), which
  ``monitor_latency.py`` measures anyway.
* **pinocchio + coal** (C++): ``computeDistances`` and ``computeCollisions(stop_at_first_collision)``
  per configuration from Python, on a pinocchio model built from the same joint tree and the same 37
  cylinders (coal's security margin set to each pair's threshold, so the boolean is the same abort).
* **coal** and **python-fcl** called per pair from a Python loop (what many users write), after
  pinocchio's C++ forward kinematics. python-fcl is known to overestimate cylinder clearances by
  millimetres: its rows are speed only.
* **MuJoCo MJX** (JAX, batched with vmap): ``mjx.kinematics`` + ``mjx.collision`` with the same pairs
  as explicit contact pairs and a margin large enough that every pair reports a distance. MJX has no
  exact cylinder–cylinder test: it runs a few gradient steps on the two signed distance fields from
  4 starting points (collision_sdf.cylinder_cylinder); the capsule variant (capsules with the
  cylinders' segments and radii: a lower bound of the cylinders' distance) is MJX's closed form.
* **VAMP**: quoted, not measured by us (it cannot be built here).

Then ratios (ours / theirs) and the machine's limit: operations per configuration counted from the
jaxpr (loops times trip counts) and by XLA's cost analysis, against the measured peak of
``machine_limit.py`` (run it first; ``run_all.py`` does).

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): the peers run first (on
``--peer-configs`` 100 configurations: the slow Python loops), then our pair distances and abort
rows (the peers' references), then MJX and the minimum distance while the ``--budget``
(``DEFAULT_BUDGET`` seconds from the process start, about 75 % of that limit) allows; what would end
past it says "not run" with its estimate. The section is rewritten after every row. Every executable
is compiled once and reused (agreement checks, cost analysis).

Run: ``.venv/bin/python benchmarks/peers.py`` (``--tiny`` for a smoke run; the full table:
``--sizes 1,100,10000,1000000 --ops pair,abort,min,grad --peer-configs 500 --mjx-sizes 1000
--monitor --budget 0``).
"""

from __future__ import annotations

import argparse
import math
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import _common as C
import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide.check import EMITTERS_FROM
from jaxcollide.xla import forward_options

TITLE = "Peers side by side"
SEED = 7
CHUNK = 10_000  # batches above this run as calls of the CHUNK executable
CONTROL_PERIOD = 0.1  # seconds; the abort thresholds are the Monitor's eq. 3 per-pair values
# Compiled executables of our rows, reused (agreement checks, cost analysis) to save compiles.
EXECUTABLES: dict[tuple[str, int], Any] = {}

# VAMP, quoted (not measured by us): a hand-built copy measured on this machine, reported to us.
VAMP_QUOTE = (
    "VAMP (not measured by us: a hand-built copy measured on this machine, quoted): C++ boolean "
    "check of its 59-sphere Panda, 8 configurations per SIMD call, 63–79 ns per configuration on "
    "one core; ~0.8 µs per single call from Python. It differs from our rows: spheres (an "
    "approximation fitted to the meshes) instead of exact cylinders, a boolean instead of "
    "distances, no gradient, one core. Our Panda (from its URDF, exact cylinders containing the "
    "meshes) stands beside it in the URDF robots section: the boolean and every pair's decision."
)


# ----------------------------------------------------------------------------------------------
# Rigid transforms
# ----------------------------------------------------------------------------------------------


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """4x4 rotation about a unit axis through the origin (Rodrigues)."""
    a = np.asarray(axis, np.float64)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
    return T


def _shape_pose(shape) -> tuple[np.ndarray, dict]:
    """Pose of a local shape's own frame (in its body frame) and its size, as coal/fcl/MuJoCo
    describe it: cylinders and capsules centred on their axis midpoint along local z."""
    kind = shape.kind
    T = np.eye(4)
    if kind in ("cylinder", "capsule"):
        p0, p1 = np.asarray(shape.p0, float), np.asarray(shape.p1, float)
        axis = p1 - p0
        length = float(np.linalg.norm(axis))
        z = axis / length
        # Any rotation taking e_z to z (the shapes are symmetric about their axis).
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        T[:3, 3] = 0.5 * (p0 + p1)
        return T, {"radius": float(shape.radius), "length": length}
    if kind == "sphere":
        T[:3, 3] = np.asarray(shape.center, float)
        return T, {"radius": float(shape.radius)}
    T[:3, :3] = np.asarray(shape.rotation, float)
    T[:3, 3] = np.asarray(shape.center, float)
    return T, {"half_extents": np.asarray(shape.half_extents, float)}


def shape_pairs(robot) -> list[tuple[int, int, int, int, int]]:
    """(body pair p, body a, shape index in a, body b, shape index in b) for every checked shape
    pair, in body-pair order."""
    out = []
    for p, (i, j) in enumerate(robot.pairs):
        for sa in range(len(robot.bodies[i].shapes)):
            for sb in range(len(robot.bodies[j].shapes)):
                out.append((p, int(i), sa, int(j), sb))
    return out


# ----------------------------------------------------------------------------------------------
# pinocchio + coal
# ----------------------------------------------------------------------------------------------


class PinocchioModel:
    """The robot as a pinocchio Model + GeometryModel (coal shapes), same tree, same shapes."""

    def __init__(self, robot, thresholds: np.ndarray | None = None):
        import coal
        import pinocchio as pin

        kin = robot.kinematics
        model = pin.Model()
        # kinematic frame index -> (pinocchio joint id, placement of the frame in that joint)
        where: dict[int, tuple[int, np.ndarray]] = {0: (0, np.eye(4))}
        qi = {n: k for k, n in enumerate(kin.joint_names)}
        self.q_index = np.zeros(kin.dof, np.int64)  # our q index -> pinocchio q index
        for k, j in enumerate(kin.joints):
            f = k + 1
            pj, pM = where[int(kin.frame_parent[f])]
            if not j.movable:
                where[f] = (pj, pM @ j.origin)
                continue
            if j.type == "prismatic":
                off = np.eye(4)
                off[:3, 3] = j.axis * j.offset
                jm = pin.JointModelPrismaticUnaligned(np.asarray(j.axis, float))
            else:
                off = _rot(j.axis, j.offset)
                jm = pin.JointModelRevoluteUnaligned(np.asarray(j.axis, float))
            M = pM @ j.origin @ off
            jid = model.addJoint(pj, jm, pin.SE3(M[:3, :3], M[:3, 3]), j.name)
            where[f] = (jid, np.eye(4))
            self.q_index[qi[j.name]] = model.joints[jid].idx_q
        gmodel = pin.GeometryModel()
        self.geom: dict[tuple[int, int], int] = {}  # (body, shape) -> geometry id
        self.coal_shapes: list[Any] = []
        self.local: list[np.ndarray] = []  # placement of each geometry in its joint frame
        self.joint_of: list[int] = []
        for b, body in enumerate(robot.bodies):
            rf = int(robot.body_frame[b])  # robot frame index; 0 = world
            jid, M = (0, np.eye(4)) if rf == 0 else where[rf - 1]
            for s, shape in enumerate(body.shapes):
                T_frame_shape, size = _shape_pose(shape)
                if shape.kind == "cylinder":
                    g = coal.Cylinder(size["radius"], size["length"])
                elif shape.kind == "capsule":
                    g = coal.Capsule(size["radius"], size["length"])
                elif shape.kind == "sphere":
                    g = coal.Sphere(size["radius"])
                else:
                    g = coal.Box(*(2.0 * size["half_extents"]))
                P = M @ T_frame_shape
                go = pin.GeometryObject(f"{body.name}:{s}", jid, pin.SE3(P[:3, :3], P[:3, 3]), g)
                self.geom[(b, s)] = gmodel.addGeometryObject(go)
                self.coal_shapes.append(g)
                self.local.append(P)
                self.joint_of.append(jid)
        self.pairs = shape_pairs(robot)
        for _, a, sa, b, sb in self.pairs:
            gmodel.addCollisionPair(pin.CollisionPair(self.geom[(a, sa)], self.geom[(b, sb)]))
        self.pair_of = np.array([p for p, *_ in self.pairs], np.int64)
        self.n_pairs = len(robot.pairs)
        self.model, self.gmodel = model, gmodel
        self.data, self.gdata = model.createData(), pin.GeometryData(gmodel)
        if thresholds is not None:
            for k, p in enumerate(self.pair_of):
                self.gdata.collisionRequests[k].security_margin = float(thresholds[p])
        self.pin = pin

    def q(self, q_ours: np.ndarray) -> np.ndarray:
        out = np.zeros(self.model.nq)
        out[self.q_index] = q_ours
        return out

    def distances(self, q_pin: np.ndarray) -> np.ndarray:
        """(P,) body-pair distances (min over shape pairs) by ``computeDistances``."""
        self.pin.computeDistances(self.model, self.data, self.gmodel, self.gdata, q_pin)
        d = np.array([r.min_distance for r in self.gdata.distanceResults])
        out = np.full(self.n_pairs, np.inf)
        np.minimum.at(out, self.pair_of, d)
        return out

    def collides(self, q_pin: np.ndarray) -> bool:
        return self.pin.computeCollisions(
            self.model, self.data, self.gmodel, self.gdata, q_pin, True
        )

    def placements(self, q_pin: np.ndarray) -> list:
        """World poses of every geometry (pinocchio's C++ FK), as pinocchio SE3 objects."""
        self.pin.forwardKinematics(self.model, self.data, q_pin)
        self.pin.updateGeometryPlacements(self.model, self.data, self.gmodel, self.gdata)
        return self.gdata.oMg


def coal_loop(pm: PinocchioModel):
    """Per configuration: pinocchio FK, then ``coal.distance`` for each shape pair in a Python loop."""
    import coal

    req = coal.DistanceRequest()
    res = coal.DistanceResult()
    idx = [(pm.geom[(a, sa)], pm.geom[(b, sb)]) for _, a, sa, b, sb in pm.pairs]
    shapes = pm.coal_shapes

    def run(q_pin):
        oMg = pm.placements(q_pin)
        T = [coal.Transform3s(M.rotation, M.translation) for M in oMg]
        out = []
        for ga, gb in idx:
            res.clear()
            out.append(coal.distance(shapes[ga], T[ga], shapes[gb], T[gb], req, res))
        return out

    return run


def fcl_loop(pm: PinocchioModel):
    """Per configuration: pinocchio FK, ``setTransform`` of each python-fcl object, then
    ``fcl.distance`` for each shape pair in a Python loop (speed only: see the module docstring)."""
    import fcl

    objs = []
    for g in pm.coal_shapes:
        name = type(g).__name__
        if name == "Cylinder":
            geom = fcl.Cylinder(g.radius, 2.0 * g.halfLength)
        elif name == "Capsule":
            geom = fcl.Capsule(g.radius, 2.0 * g.halfLength)
        elif name == "Sphere":
            geom = fcl.Sphere(g.radius)
        else:
            geom = fcl.Box(*(2.0 * np.asarray(g.halfSide)))
        objs.append(fcl.CollisionObject(geom, fcl.Transform()))
    idx = [(pm.geom[(a, sa)], pm.geom[(b, sb)]) for _, a, sa, b, sb in pm.pairs]
    req = fcl.DistanceRequest()

    def run(q_pin):
        oMg = pm.placements(q_pin)
        for o, M in zip(objs, oMg, strict=True):
            o.setTransform(fcl.Transform(M.rotation, M.translation))
        return [fcl.distance(objs[a], objs[b], req, fcl.DistanceResult()) for a, b in idx]

    return run


# ----------------------------------------------------------------------------------------------
# MuJoCo MJX
# ----------------------------------------------------------------------------------------------


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    import scipy.spatial.transform as st

    x, y, z, w = st.Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def mjcf(robot, kind: str = "cylinder", margin: float = 20.0) -> str:
    """An MJCF model of the robot: one body per movable joint (hinge/slide), geoms placed as ours,
    default collisions off and every checked shape pair as an explicit contact pair."""
    kin = robot.kinematics
    where: dict[int, tuple[str, np.ndarray]] = {0: ("world", np.eye(4))}
    children: dict[str, list[str]] = {"world": []}
    body_xml: dict[str, list[str]] = {"world": []}
    for k, j in enumerate(kin.joints):
        f = k + 1
        pb, pM = where[int(kin.frame_parent[f])]
        if not j.movable:
            where[f] = (pb, pM @ j.origin)
            continue
        if j.type == "prismatic":
            off = np.eye(4)
            off[:3, 3] = j.axis * j.offset
        else:
            off = _rot(j.axis, j.offset)
        M = pM @ j.origin @ off
        name = f"b{k}"
        jt = "slide" if j.type == "prismatic" else "hinge"
        pos = " ".join(f"{v:.17g}" for v in M[:3, 3])
        quat = " ".join(f"{v:.17g}" for v in _quat(M[:3, :3]))
        ax = " ".join(f"{v:.17g}" for v in j.axis)
        body_xml[name] = [
            f'<body name="{name}" pos="{pos}" quat="{quat}">',
            f'<joint name="{j.name}" type="{jt}" axis="{ax}" limited="false"/>',
        ]
        children.setdefault(pb, []).append(name)
        children.setdefault(name, [])
        where[f] = (name, np.eye(4))
    geoms: dict[tuple[int, int], str] = {}
    for b, body in enumerate(robot.bodies):
        rf = int(robot.body_frame[b])
        bname, M = ("world", np.eye(4)) if rf == 0 else where[rf - 1]
        for s, shape in enumerate(body.shapes):
            T, size = _shape_pose(shape)
            P = M @ T
            gname = f"g{b}_{s}"
            geoms[(b, s)] = gname
            pos = " ".join(f"{v:.17g}" for v in P[:3, 3])
            quat = " ".join(f"{v:.17g}" for v in _quat(P[:3, :3]))
            gk = shape.kind if shape.kind != "cylinder" else kind
            if shape.kind in ("cylinder", "capsule"):
                sz = f"{size['radius']:.17g} {0.5 * size['length']:.17g}"
            elif shape.kind == "sphere":
                sz = f"{size['radius']:.17g}"
            else:
                sz = " ".join(f"{v:.17g}" for v in size["half_extents"])
            body_xml[bname].append(
                f'<geom name="{gname}" type="{gk}" size="{sz}" pos="{pos}" quat="{quat}" '
                'contype="0" conaffinity="0"/>'
            )

    def emit(name: str) -> list[str]:
        lines = list(body_xml[name])
        for c in children.get(name, []):
            lines += emit(c)
        if name != "world":
            lines.append("</body>")
        return lines

    pairs = [
        f'<pair geom1="{geoms[(a, sa)]}" geom2="{geoms[(b, sb)]}" margin="{margin}"/>'
        for _, a, sa, b, sb in shape_pairs(robot)
    ]
    return "\n".join(
        [
            '<mujoco model="jaxcollide-peer">',
            "<worldbody>",
            *emit("world"),
            "</worldbody>",
            "<contact>",
            *pairs,
            "</contact>",
            "</mujoco>",
        ]
    )


class MJXModel:
    """MJX distance of every checked shape pair for a batch of configurations."""

    def __init__(self, robot, kind: str = "cylinder"):
        import mujoco
        from mujoco import mjx

        self.kind = kind
        self.mj = mujoco.MjModel.from_xml_string(mjcf(robot, kind))
        self.m = mjx.put_model(self.mj)
        d0 = mjx.make_data(self.m)
        kin = robot.kinematics
        # our q order -> MuJoCo qpos address of the joint of the same name
        self.qadr = np.array(
            [self.mj.jnt_qposadr[mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_JOINT, n)]
             for n in kin.joint_names]
        )  # fmt: skip
        self.n_pairs = len(robot.pairs)
        m = self.m

        def contacts(d):
            d = mjx.collision(m, mjx.kinematics(m, d))
            return d._impl.contact if hasattr(d, "_impl") else d.contact

        # Which body pair each contact belongs to, from its geom ids (contacts are grouped by
        # collider, several per pair for multi-contact colliders such as cylinder-cylinder).
        gid = {
            mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_GEOM, f"g{a}_{sa}"): (a, sa)
            for _, a, sa, _, _ in shape_pairs(robot)
        } | {
            mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_GEOM, f"g{b}_{sb}"): (b, sb)
            for _, _, _, b, sb in shape_pairs(robot)
        }
        key = {((a, sa), (b, sb)): p for p, a, sa, b, sb in shape_pairs(robot)}
        geom = np.asarray(contacts(d0).geom)
        self.contact_pair = np.array(
            [key.get((gid[g1], gid[g2]), key.get((gid[g2], gid[g1]), -1)) for g1, g2 in geom]
        )
        if np.any(self.contact_pair < 0):
            raise ValueError("MJX returned a contact for a geom pair we did not ask for")
        pair_of = jnp.asarray(self.contact_pair)
        qadr = jnp.asarray(self.qadr)
        n_pairs = self.n_pairs

        def one(q):
            d = d0.replace(qpos=jnp.zeros(self.mj.nq, q.dtype).at[qadr].set(q))
            dist = contacts(d).dist
            return jnp.full(n_pairs, jnp.inf, dist.dtype).at[pair_of].min(dist)

        self.fn = jax.vmap(one)


# ----------------------------------------------------------------------------------------------
# The run
# ----------------------------------------------------------------------------------------------


def _chunks(q: jax.Array, n: int) -> list[jax.Array]:
    return [q[i : i + CHUNK] for i in range(0, n, CHUNK)] if n > CHUNK else [q[:n]]


OPS = {  # --ops key -> row name
    "pair": "pair distances",
    "min": "min distance",
    "abort": "abort (any pair < its threshold)",
    "grad": "min distance: value and gradient",
}


# Our operations that the library compiles with forward_options() when called on concrete arrays
# (batches of at least check.EMITTERS_FROM configurations).
FORWARD_OPS = {"min distance", "abort (any pair < its threshold)"}


def _our_fns(robot, thr: np.ndarray) -> dict:
    from jaxcollide.check import _below_threshold, min_distance, pair_distances

    thr_d = jnp.asarray(thr, jnp.float32)
    return {
        "pair distances": lambda q: pair_distances(robot, q),
        "min distance": lambda q: min_distance(robot, q),
        # jaxcollide.below_threshold's traceable core: exact kernels only where a bound is below
        # its threshold, a configuration done at its first pair below.
        "abort (any pair < its threshold)": lambda q: _below_threshold(robot, q, None, thr_d),
        "min distance: value and gradient": jax.vmap(
            jax.value_and_grad(lambda q: min_distance(robot, q))
        ),
    }


def jaxcollide_rows(
    robot,
    q_all: np.ndarray,
    sizes: list[int],
    thr: np.ndarray,
    log,
    max_big_s: float = 30.0,
    names: list[str] | None = None,
    budget: C.Budget | None = None,
    out: dict | None = None,
    flush=None,
    force_first: bool = True,
) -> dict:
    """Our rows (into ``out``, by operation name); a batch above CHUNK whose estimated pass (from
    the previous size's rate) exceeds ``max_big_s`` seconds is reported as not run rather than
    blowing the time budget, and so is any row whose estimated compile + run does not fit
    ``budget`` (the first operation's rows always run if ``force_first``). ``flush()`` is called
    after every row."""
    fmt = C.fmt_n
    fns = _our_fns(robot, thr)
    names = list(fns) if names is None else names
    budget = budget or C.Budget(None)
    q_dev = jnp.asarray(q_all)
    out = {} if out is None else out
    for name in names:
        fn = fns[name]
        exe: dict[int, Any] = {}
        for n in sizes:
            m = min(n, CHUNK)
            row: dict = {"n": n}
            parts = _chunks(q_dev, n)
            prev = out[name][-1].get("per_config_s", math.inf) if out.get(name) else math.inf
            if len(parts) > 1:  # a batch above CHUNK: skip it when it would take too long
                est = prev * n
                if est > max_big_s:
                    row["skipped"] = f"not run: ~{est:.0f} s per pass at the {fmt(m)} rate"
                    out.setdefault(name, []).append(row)
                    log(f"jaxcollide {name} n={n}: {row}")
                    continue
            seen = [r["compile_s"] for rs in out.values() for r in rs if "compile_s" in r]
            if (name != names[0] or not force_first) and seen:
                est = (0.0 if m in exe else max(seen)) + (0.0 if prev == math.inf else prev * n)
                if not budget.fits(est):
                    row["skipped"] = budget.why(est)
                    out.setdefault(name, []).append(row)
                    log(f"jaxcollide {name} n={n}: {row}")
                    if flush:
                        flush()
                    continue
            if m not in exe:
                # The forward-only operations compile as the library compiles them for concrete
                # inputs (jaxcollide.xla.forward_options, XLA's CPU fusion emitters on, from
                # check.EMITTERS_FROM configurations).
                fwd = name in FORWARD_OPS and m >= EMITTERS_FROM
                opts = {"compiler_options": forward_options()} if fwd else {}
                exe[m], row["compile_s"] = C.compile_fn(fn, q_dev[:m], **opts)
                EXECUTABLES[(name, m)] = exe[m]
                row["xla_mib"] = C.xla_buffer_mib(exe[m])
            f = exe[m]
            prev = 0.0 if prev == math.inf else prev
            if len(parts) == 1 and prev * n > 2.0:  # a slow call (seconds): two timed calls
                t = C.time_fn(f, parts[0], repeats=2, min_time=0, warmup=0)
            elif len(parts) == 1:
                t = C.time_fn(f, parts[0], repeats=7, min_time=0.3, max_time=6)
            else:

                def all_chunks(f=f, parts=parts):
                    return [f(p) for p in parts]

                # One timed pass (the executable is warm: it ran the CHUNK row).
                t = C.time_fn(all_chunks, repeats=1, min_time=0, warmup=0)
                row["chunked"] = len(parts)
            row["median_s"] = t["median"]
            row["per_config_s"] = t["median"] / n
            row["rss_mib"] = C.peak_rss_mib()
            out.setdefault(name, []).append(row)
            log(f"jaxcollide {name} n={n}: {row}")
            if flush:
                flush()
    return out


def operation_counts(robot) -> dict:
    """Operations per configuration of min_distance and pair distances: the jaxpr walk (tracing
    only) and XLA's cost analysis of the largest executable compiled for the rows (none: no XLA
    figures; nothing is compiled for this table)."""
    from jaxcollide.check import min_distance, pair_distances

    q1 = jnp.zeros((1, robot.dof), jnp.float32)
    res = {}
    for name, fn in {
        "pair distances": lambda q: pair_distances(robot, q),
        "min distance": lambda q: min_distance(robot, q),
    }.items():
        ops = C.jaxpr_ops(fn, q1)
        have = sorted(m for (k, m) in EXECUTABLES if k == name)
        xla = C.xla_cost(EXECUTABLES[(name, have[-1])]) if have else {}
        m = have[-1] if have else 1
        res[name] = {
            "jaxpr": ops,
            "xla_flops": xla.get("flops", math.nan) / m,
            "xla_transcendentals": xla.get("transcendentals", math.nan) / m,
            "xla_bytes": xla.get("bytes", math.nan) / m,
        }
    return res


def _our_distances(robot, q_all: np.ndarray, n: int) -> np.ndarray:
    """Our pair distances of the first n configurations, with an executable already compiled
    for the rows when there is one large enough (its result is sliced)."""
    from jaxcollide.check import pair_distances

    for (name, m), exe in sorted(EXECUTABLES.items(), key=lambda kv: kv[0][1]):
        if name == "pair distances" and m >= n and m <= len(q_all):
            return np.asarray(exe(jnp.asarray(q_all[:m])))[:n]
    return np.asarray(jax.jit(lambda q: pair_distances(robot, q))(jnp.asarray(q_all[:n])))


def peer_timings(robot, q_all: np.ndarray, n_peer: int, thr: np.ndarray, log) -> dict:
    """Seconds per configuration of each peer on the first ``n_peer`` configurations."""
    out: dict = {}
    pm = PinocchioModel(robot, thr)
    qs = [pm.q(q) for q in q_all[:n_peer].astype(np.float64)]

    def per_config(fn, reps=3):
        best = []
        for _ in range(reps):
            t0 = time.perf_counter()
            for q in qs:
                fn(q)
            best.append((time.perf_counter() - t0) / len(qs))
        return float(np.median(best))

    out["pinocchio + coal computeDistances"] = per_config(pm.distances)
    out["pinocchio + coal computeCollisions (stop at first)"] = per_config(pm.collides)
    out["coal.distance in a Python loop"] = per_config(coal_loop(pm))
    try:
        out["python-fcl distance in a Python loop"] = per_config(fcl_loop(pm))
    except ImportError as err:
        out["python-fcl distance in a Python loop"] = f"not installed ({err})"
    log(f"peers: {out}")
    return out


def peer_agreement(robot, q_all: np.ndarray, n_peer: int, thr: np.ndarray) -> dict:
    """Same robot? pinocchio + coal against our pair distances on the peers' configurations
    (separated pairs), and the abort decisions."""
    pm = PinocchioModel(robot, thr)
    qs = [pm.q(q) for q in q_all[:n_peer].astype(np.float64)]
    ours = _our_distances(robot, q_all, n_peer)
    theirs = np.stack([pm.distances(q) for q in qs])
    sep = (theirs > 1e-3) & (ours > 1e-3)
    return {
        "max_abs_diff_separated": float(np.max(np.abs(ours - theirs)[sep])) if sep.any() else None,
        "pairs_compared": int(sep.sum()),
        "abort_agree": float(
            np.mean(np.any(ours < thr, axis=1) == np.array([pm.collides(q) for q in qs]))
        ),
    }


def peer_rows(robot, q_all: np.ndarray, n_peer: int, thr: np.ndarray, log) -> dict:
    """:func:`peer_timings` and, under ``_agreement``, :func:`peer_agreement`."""
    out = peer_timings(robot, q_all, n_peer, thr, log)
    out["_agreement"] = peer_agreement(robot, q_all, n_peer, thr)
    return out


def mjx_rows(robot, q_all: np.ndarray, sizes: list[int], log, budget=None) -> dict:
    """MJX timings at each batch size, and its distances against ours on the largest batch (the
    capsule model is not built when ``budget`` has no time left after the cylinder one)."""

    out: dict = {}
    budget = budget or C.Budget(None)
    spent: list[float] = []
    try:
        from mujoco import mjx  # noqa: F401
    except ImportError as err:
        return {"error": f"mujoco-mjx not installed ({err})"}
    for kind in ("cylinder", "capsule"):
        rows = []
        if spent and not budget.fits(spent[-1]):
            out[kind] = {"error": budget.why(spent[-1]), "rows": rows}
            continue
        t_kind = time.perf_counter()
        try:
            mm = MJXModel(robot, kind)
            for n in sizes:
                q = jnp.asarray(q_all[:n])
                f, compile_s = C.compile_fn(mm.fn, q)
                t = C.time_fn(f, q, repeats=5, min_time=0.3, max_time=20)
                row = {"n": n, "compile_s": compile_s, "median_s": t["median"]}
                row["per_config_s"] = t["median"] / n
                rows.append(row)
                log(f"mjx {kind} n={n}: {row}")
            m = min(sizes[-1], 1000)
            theirs = np.asarray(f(q))[:m]
        except Exception as err:  # an MJX version that cannot build or run this model
            out[kind] = {"error": f"{type(err).__name__}: {str(err)[:160]}", "rows": rows}
            log(f"mjx {kind}: {out[kind]}")
            continue
        ours = _our_distances(robot, q_all, m)
        err = theirs - ours
        sep = ours > 1e-3
        out[kind] = {
            "rows": rows,
            "n_compared": m,
            "err_max_above": float(np.max(err[sep])) if sep.any() else None,
            "err_max_below": float(-np.min(err[sep])) if sep.any() else None,
            "err_median_abs": float(np.median(np.abs(err[sep]))) if sep.any() else None,
        }
        spent.append(time.perf_counter() - t_kind)
    return out


def markdown(res: dict, command: str, partial: bool = False) -> str:
    """The section's text from the results; ``partial``: written while the run is in progress
    (parts not measured yet say pending)."""
    fs, fn = C.fmt_s, C.fmt_n
    ours = res.get("jaxcollide", {})
    rows = []
    for name, rs in ours.items():
        for r in rs:
            if "skipped" in r:
                rows.append([name, fn(r["n"]), "—", r["skipped"], "—", "—", "—"])
                continue
            note = f" ({r['chunked']} × 1e4 calls, 1 run)" if "chunked" in r else ""
            rows.append(
                [
                    name,
                    fn(r["n"]) + note,
                    fs(r.get("compile_s")) if "compile_s" in r else "(same executable)",
                    fs(r["median_s"]),
                    fs(r["per_config_s"]),
                    f"{r['xla_mib']:.1f}" if r.get("xla_mib") is not None else "—",
                    f"{r['rss_mib']:.0f}",
                ]
            )
    mon = res.get("monitor")
    lines = [
        f'Command: `{command}` ({C.load_note()}). Robot: the paper\'s arm (`load_robot("paper")`, '
        f"{res['robot']}), float32, the same {fn(res['n_max'])} random configurations (uniform in "
        f"the joint limits, seed {SEED}) for every implementation (peers: the first "
        f"{res['n_peer']}). Abort thresholds: the Monitor's per-pair eq. 3 values for T = "
        f"{CONTROL_PERIOD} s. CPU only (no GPU rows: none was available).",
        "",
        *([C.PARTIAL_NOTE, ""] if partial else []),
        *([res["sizing"], ""] if res.get("sizing") else []),
        "### jaxcollide, batched",
        "",
        C.table(
            [
                "operation",
                "batch",
                "compile",
                "time per call",
                "per configuration",
                "XLA buffers (MiB)",
                "process peak RSS (MiB)",
            ],
            rows,
        ),
        "",
        "The min-distance and abort rows are compiled with `jaxcollide.xla.forward_options()` "
        f"(XLA's CPU fusion emitters on) from {EMITTERS_FROM:,} configurations, as the library "
        "compiles them for concrete inputs; the "
        "pair-distance and gradient rows with the default settings (`jaxcollide/xla.py`).",
        "",
    ]
    if mon:
        lines += [
            f"Single-configuration `Monitor(paper, control_period={CONTROL_PERIOD}).step(q)`, "
            f"NumPy in → Python bool out, {mon['n']} calls: median {fs(mon['median'])}, "
            f"p90 {fs(mon['p90'])}, p99 {fs(mon['p99'])} (target ≤ 20 µs median); building "
            f"the Monitor (its compile) took {fs(mon['build_s'])}.",
            "",
        ]
    elif res.get("monitor_note"):
        lines += [res["monitor_note"], ""]
    # Peers table with ratios.
    best = {k: min(r.get("per_config_s", math.inf) for r in v) for k, v in ours.items()}
    one = {
        k: next((r.get("per_config_s", math.nan) for r in v if r["n"] == 1), math.nan)
        for k, v in ours.items()
    }
    one = defaultdict(lambda: math.nan, one)
    best = defaultdict(lambda: math.inf, best)
    same = {
        "pinocchio + coal computeDistances": "pair distances",
        "pinocchio + coal computeCollisions (stop at first)": "abort (any pair < its threshold)",
        "coal.distance in a Python loop": "pair distances",
        "python-fcl distance in a Python loop": "pair distances",
    }
    prow = []
    if "peers" not in res:
        prow.append(["pinocchio, coal, python-fcl", C.PENDING, "—", "—", "—"])
    for name, v in res.get("peers", {}).items():
        if name.startswith("_"):
            continue
        ref = same[name]
        if isinstance(v, str):
            prow.append([name, v, "—", "—", ref])
            continue
        r1, rb = one[ref] / v, best[ref] / v
        prow.append(
            [
                name,
                fs(v),
                f"{r1:.2g}" if math.isfinite(r1) else "—",
                f"{rb:.2g}" if math.isfinite(rb) else "—",
                f"our {ref} row",
            ]
        )
    mj = res.get("mjx", {})
    for kind in ("cylinder", "capsule"):
        e = mj.get(kind)
        label = f"MuJoCo MJX {kind}s (vmap, batched)"
        if not e:
            continue
        if "error" in e:
            msg = e["error"] if e["error"].startswith("not run") else f"did not run: {e['error']}"
            prow.append([label, msg, "—", "—", "pair distances"])
        for r in e.get("rows", []):
            o = next(
                (x.get("per_config_s") for x in ours.get("pair distances", []) if x["n"] == r["n"]),
                None,
            )
            prow.append(
                [
                    f"{label}, batch {fn(r['n'])}",
                    fs(r["per_config_s"]),
                    f"{one['pair distances'] / r['per_config_s']:.2g}",
                    f"{o / r['per_config_s']:.2g}" if o else "—",
                    "our pair distances row at the same batch (last column)",
                ]
            )
    lines += [
        "### Peers on the same robot and configurations",
        "",
        "Ratios are our time per configuration over theirs: above 1, we are slower.",
        "",
        C.table(
            [
                "implementation",
                "per configuration",
                "ours at batch 1 / theirs",
                "ours (best batch) / theirs",
                "compared with",
            ],
            prow,
        ),
        "",
    ]
    ag = res.get("peers", {}).get("_agreement", {})
    if ag:
        mad = ag["max_abs_diff_separated"]
        lines += [
            f"Same robot check: over {ag['pairs_compared']} separated (> 1 mm) pair distances "
            f"pinocchio + coal and jaxcollide differ by at most {mad:.2e} m; the abort decisions "
            f"agree on {100 * ag['abort_agree']:.1f} % of the configurations. python-fcl is known "
            "to overestimate cylinder clearances by millimetres: its row is speed only.",
            "",
        ]
    for kind in ("cylinder", "capsule"):
        e = mj.get(kind)
        if e and e.get("err_max_above") is not None:
            what = (
                "MJX's cylinder–cylinder is not exact: gradient steps on the two SDFs from 4 starts"
                if kind == "cylinder"
                else "capsules around our cylinders: MJX's closed form, a lower bound of the "
                "cylinder distance by construction"
            )
            lines.append(
                f"MJX {kind}s vs our exact cylinder distances (separated pairs, first "
                f"{e['n_compared']} configurations): up to {e['err_max_above'] * 1e3:.3g} mm above and "
                f"{e['err_max_below'] * 1e3:.3g} mm below ours, median |difference| "
                f"{e['err_median_abs'] * 1e3:.3g} mm ({what})."
            )
    lines += ["", VAMP_QUOTE, ""]
    # Machine limit.
    ml, ops = res.get("machine"), res.get("ops")
    if ops:
        lines += ["### How far from the machine's limit", ""]
        mrows = []
        for name, o in ops.items():
            j = o["jaxpr"]
            flops = (
                j["flops"] + j["transcendentals"] * 20
            )  # ~20 flops per vectorised transcendental
            t = best[name] if math.isfinite(best[name]) else None
            peak = ml.get("peak_flops") if ml else None
            bw = ml.get("peak_bw") if ml else None
            floor = None
            if peak and bw:
                floor = max(flops / peak, 64.0 / bw)  # input q + output bytes per config at least
            mrows.append(
                [
                    name,
                    f"{'≥ ' if j['unknown_loops'] else ''}{j['flops']:.3g} + "
                    f"{j['transcendentals']:.3g} transc.",
                    f"{o['xla_flops']:.3g} + {o['xla_transcendentals']:.3g} transc."
                    if o["xla_flops"] == o["xla_flops"]
                    else "— (no executable of this operation was compiled)",
                    f"{o['xla_bytes']:.3g}" if o["xla_bytes"] == o["xla_bytes"] else "—",
                    fs(t) if t else "not run",
                    fs(floor) if floor else "—",
                    f"{floor / t * 100:.2g} %" if floor and t else "—",
                ]
            )
        lines += [
            C.table(
                [
                    "operation",
                    "ops / config (jaxpr, loops × trips)",
                    "ops / config (XLA cost analysis)",
                    "bytes / config (XLA)",
                    "our best time / config",
                    "compute floor / config",
                    "fraction of peak",
                ],
                mrows,
            ),
            "",
            "Compute floor = (jaxpr flops + 20 × transcendentals) / measured peak "
            + (
                f"({ml['peak_flops'] * 1e-9:.1f} GFLOP/s, `benchmarks/machine_limit.py`)"
                if ml
                else "(machine_limit.py not run)"
            )
            + ". XLA's cost analysis counts a `while` body once, so it undercounts loops; the jaxpr "
            "count multiplies `scan` bodies by their length (a `while` with a data-dependent trip "
            "count, such as the bound-first loop of `min_distance`, is counted once: '≥'). The "
            "kernels are elementwise, so the float32 matmul peak is out of reach; the elementwise "
            "multiply-add rate of machine_limit.py is the realistic ceiling.",
            "",
        ]
    return "\n".join(lines)


DEFAULT_BUDGET = 190.0  # seconds from process start: ~75 % of run_all.LIMITS[this script]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiny", action="store_true", help="tiny sizes (smoke test)")
    ap.add_argument(
        "--sizes",
        default="1,100,10000,1000000",
        help="jaxcollide batch sizes (e.g. 1,100,10000)",
    )
    ap.add_argument(
        "--ops",
        default="pair,abort,min,grad",
        help=f"our operations, in this order ({','.join(OPS)}); the first always runs",
    )
    ap.add_argument("--peer-configs", type=int, default=100, help="configurations for the peers")
    ap.add_argument("--mjx-sizes", default="100", help="MJX batch sizes ('' to skip)")
    ap.add_argument("--monitor", action="store_true", help="also time Monitor.step here")
    ap.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        help="seconds from process start; rows and MJX that would end past it are not run "
        "(0: no budget)",
    )
    ap.add_argument(
        "--max-big-s", type=float, default=30.0, help="skip a 1e6 row whose pass would take longer"
    )
    ap.add_argument("--results", type=Path, default=None, help="markdown file to update")
    ap.add_argument("--no-write", action="store_true", help="print only; touch no file")
    args = ap.parse_args(argv)
    from jaxcollide.model_file import load_robot
    from jaxcollide.monitor import pair_thresholds

    budget = C.Budget(args.budget)

    def log(msg):
        print(f"[peers] {msg:.600s} ({budget.spent():.0f} s)", flush=True)

    if args.tiny:
        sizes, n_peer, mjx_sizes = [1, 4], 4, []
    else:
        sizes = [int(float(s)) for s in args.sizes.split(",") if s]
        n_peer = args.peer_configs
        mjx_sizes = [int(float(s)) for s in args.mjx_sizes.split(",") if s]
    ops = [OPS[k] for k in args.ops.split(",") if k]
    robot = load_robot("paper")
    n_max = max([*sizes, n_peer, *mjx_sizes])
    q_all = C.random_configs(robot, n_max, seed=SEED)
    thr = np.asarray(pair_thresholds(robot, CONTROL_PERIOD))  # = Monitor(...).thresholds
    command = C.command_line()
    res: dict = {
        "robot": f"{len(robot.pairs)} checked body pairs, {robot.n_shape_pairs} shape pairs",
        "n_max": n_max,
        "n_peer": n_peer,
        "machine": C.load_json("machine_limit"),
        "sizing": (
            f"Sizing: our operations {', '.join(ops)} (`--ops`; the others: not run), "
            f"at batch {', '.join(C.fmt_n(n) for n in sizes)} (`--sizes`), "
            f"peers on {n_peer} configurations (`--peer-configs`), MJX at batch "
            f"{', '.join(C.fmt_n(n) for n in mjx_sizes) or '— (skipped)'} (`--mjx-sizes`); "
            + (
                f"after the first operation, rows that would end past the script's budget "
                f"({budget.seconds:.0f} s from its start, `--budget`) say not run."
                if budget.seconds
                else "no time budget (`--budget 0`)."
            )
        ),
    }

    def flush(final: bool = False) -> None:
        if args.no_write:
            return
        C.write_section(TITLE, markdown(res, command, partial=not final), args.results or C.RESULTS)

    if args.monitor:
        from jaxcollide.monitor import Monitor

        t0 = time.perf_counter()
        mon = Monitor(robot, control_period=CONTROL_PERIOD)
        build_s = time.perf_counter() - t0
        lat = C.time_each(lambda q: mon.step(q).abort, list(q_all[: max(200, min(n_max, 3000))]))
        res["monitor"] = {**lat, "build_s": build_s}
        log(f"monitor: {res['monitor']}")
    else:
        res["monitor_note"] = (
            "`Monitor.step` latency is not timed here by default (`--monitor` adds it): the "
            "Monitor latency section (`benchmarks/monitor_latency.py`) measures it."
        )
    # The peers first (cheap), then our rows, then MJX and our optional rows while the budget allows.
    res["peers"] = peer_timings(robot, q_all, n_peer, thr, log)
    flush()
    mine: dict = {}
    res["jaxcollide"] = mine
    for name in OPS.values():
        if name not in ops:
            mine[name] = [{"n": n, "skipped": "not run (`--ops`)"} for n in sizes]
    first, rest = ops[:2], ops[2:]  # pair distances and abort: the peers' references
    jaxcollide_rows(robot, q_all, sizes, thr, log, args.max_big_s, first, budget, mine, flush)
    res["peers"]["_agreement"] = peer_agreement(robot, q_all, n_peer, thr)
    flush()
    if mjx_sizes:
        # Estimate: two models, each about 15 s here (import, compile, a few calls, agreement).
        est = 2 * 15.0
        if budget.fits(est):
            res["mjx"] = mjx_rows(robot, q_all, mjx_sizes, log, budget)
        else:
            res["mjx"] = {k: {"error": budget.why(est)} for k in ("cylinder", "capsule")}
        flush()
    jaxcollide_rows(
        robot, q_all, sizes, thr, log, args.max_big_s, rest, budget, mine, flush, force_first=False
    )
    res["jaxcollide"] = {k: mine[k] for k in OPS.values() if k in mine}
    res["ops"] = operation_counts(robot) if not args.tiny else None
    text = markdown(res, command)
    print(f"## {TITLE}\n\n{text}")
    if not args.no_write:
        C.save_json("peers", res)
        C.write_section(TITLE, text, args.results or C.RESULTS)
    return res


if __name__ == "__main__":
    main()
