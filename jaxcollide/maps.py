"""Self-collision maps: joint-space slices and workspace voxel maps, at any scale.

Joint-space slice (:func:`joint_slice`): two joints swept over a grid (e.g. 1024 x 1024), the others
held at a fixed configuration; per cell the minimum signed distance over the robot's checked pairs,
the index of the closest pair and the in-collision flag. ``min_distance[i, j]`` belongs to the first
joint's ``axis0[i]`` and the second joint's ``axis1[j]`` (radians).

Workspace map (:func:`workspace_map`): random configurations within the joint limits; the world
position of a chosen point of a chosen body (default: the last body's frame origin) is binned into a
regular voxel grid; per voxel the number of configurations, how many of them were in self-collision
and the best clearance seen (the largest minimum distance among them; NaN where empty).

Both run through :func:`jaxcollide.sharding.map_chunks`: configurations are built on the device from
their index (grid cell or ``fold_in(key, index)``), chunked (memory bounded), optionally sharded over
a device mesh, with a tqdm progress bar (configurations per second). Results are NamedTuples with
``save(path)`` writing ``.npz`` (grid axes and the robot name included) and :func:`load_map` reading
it back; :func:`jaxcollide.plot.plot_joint_slice` and :func:`jaxcollide.plot.plot_workspace` draw
them, and ``jaxcollide map`` (:mod:`jaxcollide.cli.map`) runs both from the command line.

Units: metres, radians (degrees only on picture axes). Signed distance > 0 is clearance.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxcollide.sharding import Static, map_chunks

# Joints without finite limits (continuous) are swept / sampled over one turn.
_TURN = (-np.pi, np.pi)


# ----------------------------------------------------------------------------------------------
# Results


class JointSlice(NamedTuple):
    """A joint-space slice.

    min_distance: ``(n0, n1)`` float, metres; ``[i, j]`` at ``axis0[i]``, ``axis1[j]``.
    closest_pair: ``(n0, n1)`` int32 index into ``pair_names``.
    in_collision: ``(n0, n1)`` bool (NaN distance counts as in collision).
    abort_margin: ``(n0, n1)`` ``min_p (d_p - D_p)`` over pairs p with thresholds ``D_p``: negative
      where the monitor would abort (NaN when no thresholds were given).
    thresholds: ``(P,)`` the per-pair thresholds used (NaN when none).
    axis0, axis1: ``(n0,)``, ``(n1,)`` joint values, radians (or metres for prismatic joints).
    q: ``(dof,)`` the configuration the other joints are held at.
    joints: ``(2,)`` the swept joints, 0-based indices into ``q``.
    joint_names: the two joints' names. pair_names: ``(P, 2)`` body names. robot_name: str.
    method: ``"exact"`` or ``"lower"`` (capsule lower bounds, see :func:`joint_slice`).
    """

    min_distance: np.ndarray
    closest_pair: np.ndarray
    in_collision: np.ndarray
    abort_margin: np.ndarray
    thresholds: np.ndarray
    axis0: np.ndarray
    axis1: np.ndarray
    q: np.ndarray
    joints: np.ndarray
    joint_names: tuple[str, str]
    pair_names: np.ndarray
    robot_name: str
    method: str = "exact"

    def save(self, path: str | os.PathLike) -> None:
        """Write the arrays and names to ``path`` (``.npz``)."""
        _save(path, "joint_slice", self._asdict())


class WorkspaceMap(NamedTuple):
    """A workspace voxel map.

    count: ``(nx, ny, nz)`` int64 configurations whose point fell in the voxel.
    collisions: ``(nx, ny, nz)`` int64 of those, how many were in self-collision.
    best_clearance: ``(nx, ny, nz)`` float, the largest minimum distance seen there (NaN if empty).
    edges_x, edges_y, edges_z: voxel edges (metres, world frame), ``(n + 1,)`` each.
    n_samples: configurations sampled. n_outside: how many fell outside the grid (0 by
      construction when the bounds come from the reach bound). seed: the sampling seed.
    body: the body whose point is binned; point: ``(3,)`` that point in the body's frame.
    robot_name: str.
    """

    count: np.ndarray
    collisions: np.ndarray
    best_clearance: np.ndarray
    edges_x: np.ndarray
    edges_y: np.ndarray
    edges_z: np.ndarray
    n_samples: int
    n_outside: int
    seed: int
    body: str
    point: np.ndarray
    robot_name: str
    method: str = "exact"

    @property
    def collision_fraction(self) -> np.ndarray:
        """``(nx, ny, nz)`` fraction of the voxel's configurations in self-collision (NaN if empty)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self.collisions / np.maximum(self.count, 1), np.nan)

    def save(self, path: str | os.PathLike) -> None:
        """Write the arrays and names to ``path`` (``.npz``)."""
        _save(path, "workspace", self._asdict())


def _save(path, kind: str, fields: dict[str, Any]) -> None:
    arrays = {"map_kind": np.str_(kind)}
    for k, v in fields.items():
        if isinstance(v, str):
            arrays[k] = np.str_(v)
        elif isinstance(v, tuple) and all(isinstance(s, str) for s in v):
            arrays[k] = np.array(v, dtype=np.str_)
        else:
            arrays[k] = np.asarray(v)
    np.savez_compressed(path, **arrays)


def load_map(path: str | os.PathLike) -> JointSlice | WorkspaceMap:
    """Read a map written by ``save`` (no pickles: names are stored as unicode arrays)."""
    with np.load(path, allow_pickle=False) as z:
        kind = str(z["map_kind"])
        if kind == "joint_slice":
            cls = JointSlice
        elif kind == "workspace":
            cls = WorkspaceMap
        else:
            raise ValueError(f"{path}: unknown map kind {kind!r}")
        vals = {}
        for f in cls._fields:
            if f not in z:
                if f == "method":
                    continue
                raise ValueError(f"{path}: missing array {f!r}")
            v = z[f]
            if f in ("robot_name", "body", "method"):
                v = str(v)
            elif f == "joint_names":
                v = tuple(str(s) for s in v)
            elif f in ("n_samples", "n_outside", "seed"):
                v = int(v)
            vals[f] = v
        return cls(**vals)


# ----------------------------------------------------------------------------------------------
# Computation


def _sweep_bounds(robot, j: int) -> tuple[float, float]:
    lo, hi = float(robot.q_lower[j]), float(robot.q_upper[j])
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = _TURN
    return lo, hi


def _check_joint(robot, j: Any, what: str) -> int:
    if isinstance(j, str):
        if j not in robot.joint_names:
            raise ValueError(
                f"{what}: unknown joint {j!r} (joints: {', '.join(robot.joint_names)})"
            )
        return robot.joint_names.index(j)
    if isinstance(j, bool) or not isinstance(j, (int, np.integer)):
        raise ValueError(f"{what}: expected a joint index or name, got {j!r}")
    if not 0 <= int(j) < robot.dof:
        raise ValueError(f"{what}: joint index {j} out of range 0 .. {robot.dof - 1} (0-based)")
    return int(j)


def _res2(res: Any) -> tuple[int, int]:
    r = (res, res) if np.ndim(res) == 0 else tuple(res)
    if len(r) != 2 or any(int(x) != x or int(x) < 2 for x in r):
        raise ValueError(f"res: expected an integer >= 2 or two of them, got {res!r}")
    return int(r[0]), int(r[1])


def _method_robot(robot, method: str):
    """``(used, robot to evaluate)`` for ``method`` in ``("exact", "lower", "auto")``."""
    from jaxcollide.bounds import capsule_bound_robot, has_cylinders

    if method not in ("exact", "lower", "auto"):
        raise ValueError(f"method must be 'exact', 'lower' or 'auto', got {method!r}")
    if method == "auto":
        method = "lower" if has_cylinders(robot) else "exact"
    if method == "lower" and has_cylinders(robot):
        return "lower", capsule_bound_robot(robot)
    return "exact", robot


def _pair_d(robot, q):
    from jaxcollide.check import pair_distances

    return pair_distances(robot, q)


def _slice_chunk(idx, valid, robot, qf, a0, a1, thr, joints):
    j0, j1 = joints.value
    n0, n1 = a0.shape[0], a1.shape[0]
    i = jnp.minimum(idx // n1, n0 - 1)  # padded lanes: clamp into the grid (dropped later)
    j = idx % n1
    qq = jnp.broadcast_to(qf, (idx.shape[0], qf.shape[0]))
    qq = qq.at[:, j0].set(a0[i]).at[:, j1].set(a1[j])
    d = _pair_d(robot, qq)
    dmin = jnp.min(d, axis=-1)
    out = {
        "min_distance": dmin,
        "closest_pair": jnp.argmin(d, axis=-1).astype(jnp.int32),
        "in_collision": ~(dmin > 0),
    }
    if thr is not None:
        out["abort_margin"] = jnp.min(d - thr[None, :], axis=-1)
    return out, {}


def _workspace_chunk(idx, valid, robot, key, lo_q, span_q, pt, lo_b, inv, static):
    from jaxcollide.sampling import sample_q

    frame, r3 = static.value
    nvox = r3[0] * r3[1] * r3[2]
    dims = jnp.asarray(r3, jnp.int32)[None, :]
    qq = sample_q(key, lo_q, span_q, idx)
    T = robot.fk(qq)[:, frame]
    p = jnp.einsum("nij,j->ni", T[:, :3, :3], pt) + T[:, :3, 3]
    dmin = jnp.min(_pair_d(robot, qq), axis=-1)
    cell = jnp.floor((p - lo_b[None, :]) * inv[None, :]).astype(jnp.int32)
    inside = jnp.all((cell >= 0) & (cell < dims), axis=-1) & valid
    cell = jnp.clip(cell, 0, dims - 1)
    flat = (cell[:, 0] * r3[1] + cell[:, 1]) * r3[2] + cell[:, 2]
    w = inside.astype(jnp.int32)
    coll = (~(dmin > 0)).astype(jnp.int32) * w  # NaN counts as in collision
    best = jnp.where(inside & ~jnp.isnan(dmin), dmin, -jnp.inf)
    partial = {
        "count": jnp.zeros(nvox, jnp.int32).at[flat].add(w),
        "collisions": jnp.zeros(nvox, jnp.int32).at[flat].add(coll),
        "best": jnp.full(nvox, -jnp.inf, dmin.dtype).at[flat].max(best),
        "outside": jnp.sum((valid & ~inside).astype(jnp.int32)),
    }
    return {"position": p, "min_distance": dmin}, partial


_WS_RED = {"count": "sum", "collisions": "sum", "best": "max", "outside": "sum"}


def joint_slice(
    robot,
    joints: Sequence[Any],
    res: int | Sequence[int] = 256,
    q: Sequence[float] | None = None,
    *,
    ranges: Sequence[Sequence[float]] | None = None,
    thresholds: Sequence[float] | None = None,
    method: str = "exact",
    chunk: int = 65536,
    mesh: Any = None,
    out_dir: str | os.PathLike | None = None,
    progress: bool = False,
) -> JointSlice:
    """Sweep two joints over a grid, the others held at ``q``.

    Args:
      robot: a :class:`~jaxcollide.robot.Robot` (its checked pairs are evaluated).
      joints: two joints, as 0-based indices into ``q`` or joint names.
      res: grid size, one integer or ``(n0, n1)``.
      q: ``(dof,)`` configuration of the other joints (radians); default all zero.
      ranges: ``((lo0, hi0), (lo1, hi1))`` swept intervals; default each joint's limits
        ([-π, π] for unlimited joints). Both ends are included.
      thresholds: optional ``(P,)`` per-pair thresholds (e.g. :func:`jaxcollide.monitor.pair_thresholds`);
        then ``abort_margin[i, j] = min_p (d_p - D_p)`` is computed too (< 0 where the monitor aborts).
      method: ``"exact"``, ``"lower"`` (every cylinder replaced by its capsule: closed form, much
        faster, distances are lower bounds, so clearance is under-reported and collisions
        over-reported, never the other way) or ``"auto"`` (lower if the robot has cylinders).
      chunk, mesh, progress: see :func:`jaxcollide.sharding.map_chunks`.
      out_dir: stream the per-cell arrays to ``.npy`` files there (then the fields are memmaps).

    Returns:
      :class:`JointSlice`.
    """
    if len(joints) != 2:
        raise ValueError(f"joints: expected two joints, got {len(joints)}")
    j0 = _check_joint(robot, joints[0], "joints[0]")
    j1 = _check_joint(robot, joints[1], "joints[1]")
    if j0 == j1:
        raise ValueError(f"joints: the two joints must differ, got {j0} twice")
    n0, n1 = _res2(res)
    q_fixed = np.zeros(robot.dof) if q is None else np.asarray(q, np.float64).reshape(-1)
    if q_fixed.shape != (robot.dof,):
        raise ValueError(f"q: expected {robot.dof} joint values, got {q_fixed.size}")
    if not np.all(np.isfinite(q_fixed)):
        raise ValueError("q: joint values must be finite")
    if ranges is None:
        ranges = (_sweep_bounds(robot, j0), _sweep_bounds(robot, j1))
    ranges = [tuple(float(v) for v in r) for r in ranges]
    if len(ranges) != 2 or any(
        len(r) != 2 or not (np.isfinite(r).all() and r[0] < r[1]) for r in ranges
    ):
        raise ValueError(f"ranges: expected two finite (lo, hi) with lo < hi, got {ranges!r}")
    axis0 = np.linspace(*ranges[0], n0)
    axis1 = np.linspace(*ranges[1], n1)
    P = len(robot.pairs)
    if P == 0:
        raise ValueError(f"robot {robot.name!r} has no checked pairs")
    thr = None
    if thresholds is not None:
        thr = np.asarray(thresholds, np.float64).reshape(-1)
        if thr.shape != (P,):
            raise ValueError(
                f"thresholds: expected {P} values (one per checked pair), got {thr.size}"
            )
    dtype = jnp.result_type(float)
    a0, a1 = jnp.asarray(axis0, dtype), jnp.asarray(axis1, dtype)
    qf = jnp.asarray(q_fixed, dtype)
    thr_j = None if thr is None else jnp.asarray(thr, dtype)

    used, eval_robot = _method_robot(robot, method)
    args = (eval_robot, qf, a0, a1, thr_j, Static((j0, j1)))
    r = map_chunks(_slice_chunk, n0 * n1, args=args, chunk=chunk, mesh=mesh, out_dir=out_dir,
                   progress=progress, desc="joint slice")  # fmt: skip
    per = r.per_config
    shape = (n0, n1)
    margin = (
        per["abort_margin"].reshape(shape) if thr is not None else np.full(shape, np.nan, dtype)
    )
    return JointSlice(
        min_distance=per["min_distance"].reshape(shape),
        closest_pair=per["closest_pair"].reshape(shape),
        in_collision=per["in_collision"].reshape(shape),
        abort_margin=margin,
        thresholds=np.full(P, np.nan) if thr is None else thr,
        axis0=axis0,
        axis1=axis1,
        q=q_fixed,
        joints=np.array([j0, j1]),
        joint_names=(robot.joint_names[j0], robot.joint_names[j1]),
        pair_names=np.array(robot.pair_names, dtype=np.str_).reshape(-1, 2),
        robot_name=robot.name,
        method=used,
    )


def reach_bound(robot, body: str, point: Sequence[float] = (0.0, 0.0, 0.0)) -> float:
    """Upper bound (m) on the distance of ``point`` (in ``body``'s frame) from the base origin,
    over all configurations: the sum along the chain of each joint origin's translation length and
    each prismatic joint's largest travel, plus ``|point|`` (triangle inequality; a revolute
    motion turns about an axis through the joint frame's origin, so it moves nothing there)."""
    from jaxcollide.robot import WORLD

    b = robot.body(body)
    p = float(np.linalg.norm(np.asarray(point, np.float64)))
    if b.frame == WORLD:
        return p
    kin = robot.kinematics
    total = p
    for k in kin.path_to_base(b.frame):
        jnt = kin.joints[k]
        total += float(np.linalg.norm(jnt.origin[:3, 3]))
        if jnt.type == "prismatic":
            travel = max(abs(jnt.lower + jnt.offset), abs(jnt.upper + jnt.offset))
            if not np.isfinite(travel):
                raise ValueError(
                    f"joint {jnt.name!r}: prismatic without finite limits (unbounded reach)"
                )
            total += travel
    return total


def workspace_map(
    robot,
    n_samples: int = 1_000_000,
    *,
    body: str | None = None,
    point: Sequence[float] = (0.0, 0.0, 0.0),
    res: int | Sequence[int] = 48,
    bounds: Sequence[Sequence[float]] | None = None,
    seed: int = 0,
    method: str = "exact",
    chunk: int = 65536,
    mesh: Any = None,
    out_dir: str | os.PathLike | None = None,
    progress: bool = False,
) -> WorkspaceMap:
    """Bin a body point's world position over random configurations into voxels.

    Args:
      robot: the robot (its checked pairs decide "in self-collision": min distance <= 0).
      n_samples: configurations, uniform within the joint limits ([-π, π] for unlimited joints).
      body: the body whose point is binned (default: the last body). point: ``(3,)`` in its frame.
      res: voxels per axis, one integer or three.
      bounds: ``((x0, x1), (y0, y1), (z0, z1))`` world box; default the cube of half-width
        :func:`reach_bound` around the base origin (nothing falls outside).
      seed: sampling seed (same samples as :func:`jaxcollide.sampling.sampler`).
      method: ``"exact"``, ``"lower"`` or ``"auto"``, as in :func:`joint_slice`.
      chunk, mesh, progress: see :func:`jaxcollide.sharding.map_chunks`.
      out_dir: also stream every sample's ``position (n, 3)`` and ``min_distance (n,)`` to ``.npy``.

    Returns:
      :class:`WorkspaceMap`.
    """
    from jaxcollide.sampling import sampler_args

    if body is None:
        body = robot.body_names[-1]
    b = robot.body_index(body)
    pt = np.asarray(point, np.float64).reshape(-1)
    if pt.shape != (3,) or not np.all(np.isfinite(pt)):
        raise ValueError(f"point: expected 3 finite numbers, got {point!r}")
    r3 = (res,) * 3 if np.ndim(res) == 0 else tuple(res)
    if len(r3) != 3 or any(int(x) != x or int(x) < 1 for x in r3):
        raise ValueError(f"res: expected a positive integer or three of them, got {res!r}")
    r3 = tuple(int(x) for x in r3)
    if bounds is None:
        R = reach_bound(robot, body, pt) * 1.0001 + 1e-6
        bounds = [(-R, R)] * 3
    bounds = [tuple(float(v) for v in bb) for bb in bounds]
    if len(bounds) != 3 or any(
        len(bb) != 2 or not (np.isfinite(bb).all() and bb[0] < bb[1]) for bb in bounds
    ):
        raise ValueError(f"bounds: expected three finite (lo, hi) with lo < hi, got {bounds!r}")
    if len(robot.pairs) == 0:
        raise ValueError(f"robot {robot.name!r} has no checked pairs")
    edges = [np.linspace(lo, hi, n + 1) for (lo, hi), n in zip(bounds, r3, strict=True)]
    dtype = jnp.result_type(float)
    lo_j = jnp.asarray([bb[0] for bb in bounds], dtype)
    inv = jnp.asarray([n / (bb[1] - bb[0]) for bb, n in zip(bounds, r3, strict=True)], dtype)
    frame = int(robot.body_frame[b])
    pt_j = jnp.asarray(pt, dtype)

    key, lo_q, span_q = sampler_args(robot, seed, dtype)
    used, eval_robot = _method_robot(robot, method)
    args = (eval_robot, key, lo_q, span_q, pt_j, lo_j, inv, Static((frame, r3)))
    r = map_chunks(_workspace_chunk, n_samples, args=args, chunk=chunk, reductions=_WS_RED,
                   mesh=mesh, out_dir=out_dir, keep=False, progress=progress,
                   desc="workspace map")  # fmt: skip
    count = r.reduced["count"].reshape(r3).astype(np.int64)
    best = r.reduced["best"].reshape(r3).astype(np.float64)
    best[count == 0] = np.nan
    return WorkspaceMap(
        count=count,
        collisions=r.reduced["collisions"].reshape(r3).astype(np.int64),
        best_clearance=best,
        edges_x=edges[0],
        edges_y=edges[1],
        edges_z=edges[2],
        n_samples=int(n_samples),
        n_outside=int(r.reduced["outside"]),
        seed=int(seed),
        body=body,
        point=pt,
        robot_name=robot.name,
        method=used,
    )
