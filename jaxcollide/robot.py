"""Robot: kinematics + bodies (shapes attached to frames) + the body pairs to check.

A :class:`Robot` is a frozen value built once, in NumPy. Everything in it is static: JAX sees it as a
pytree with no array leaves, so it can be passed straight into ``jit``/``vmap``-ed functions (it is
hashed by identity) and only ``q`` and the base pose are traced.

* A :class:`Body` is one or more shapes (:mod:`jaxcollide.geometry.shapes`) given in the coordinates of
  one frame of the kinematic tree. A body's distance to another body is the minimum over their shape
  pairs. The base body (the paper's L0) is attached to the base frame and moves with the base pose.
* World obstacles (fixed in the inertial frame) are bodies attached to the frame ``"world"``
  (:data:`WORLD`), which ignores the base pose. The kinematic tree may not have a frame of that name.
* Pair filter: two bodies are *adjacent*, and never checked, if their frames belong to the same rigid
  group (frames joined only by fixed joints, or the same frame) or to two groups joined by one movable
  joint. Two world bodies are adjacent to each other (their distance is constant). ``exclude`` removes
  more pairs. The remaining pairs become static index arrays at build time, grouped by shape-kind pair.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide.geometry.shapes import Box, Capsule, Cylinder, Sphere
from jaxcollide.kinematics import MAX_SHAPE_PAIRS, Kinematics, count_shape_pairs, fk

WORLD = "world"
"""Name of the inertial frame world obstacles attach to (ignores the base pose)."""

SHAPE_KINDS = ("sphere", "capsule", "cylinder", "box")
"""The shape kinds, in the order kind pairs are written (the lower kind first)."""
SHAPE_FIELDS = {
    "sphere": ("center", "radius"),
    "capsule": ("p0", "p1", "radius"),
    "cylinder": ("p0", "p1", "radius"),
    "box": ("center", "rotation", "half_extents"),
}
"""The fields of each shape kind, in the order of its pytree children."""
SHAPE_CLASSES = {"sphere": Sphere, "capsule": Capsule, "cylinder": Cylinder, "box": Box}
"""The shape class of each kind."""


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only (a Robot's static arrays are part of its identity)."""
    a.setflags(write=False)
    return a


def make_shape(kind: str, **fields: Any):
    """Build a validated shape of ``kind`` whose fields are float64 NumPy arrays.

    The constructors in :mod:`jaxcollide.geometry.shapes` validate (ValueError naming the field) and
    store ``jax`` arrays in the default dtype; here the validated values are kept in float64 so that a
    float64 computation sees the model's exact numbers. A robot's shapes must also be finite (a body
    with a NaN or infinite field could never be checked).
    """
    if kind not in SHAPE_CLASSES:
        raise ValueError(f"unknown shape type {kind!r} (expected one of {SHAPE_KINDS})")
    cls = SHAPE_CLASSES[kind]
    try:
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in fields.items()}
    except (TypeError, ValueError) as err:
        raise ValueError(f"{cls.__name__}: fields must be arrays of numbers") from err
    cls(**arrays)  # validation only
    for k, a in arrays.items():  # model geometry: NaN and inf would make every distance NaN
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{cls.__name__}: {k} must be finite, got {a.tolist()!r}")
    if kind == "box" and "rotation" not in arrays:
        arrays["rotation"] = np.eye(3)
    return cls.tree_unflatten(None, tuple(arrays[f] for f in SHAPE_FIELDS[kind]))


def _as_local_shape(shape: Any):
    kind = getattr(shape, "kind", None)
    if kind not in SHAPE_FIELDS:
        raise ValueError(f"expected a Cylinder, Capsule, Sphere or Box, got {type(shape).__name__}")
    return make_shape(kind, **{f: np.asarray(getattr(shape, f)) for f in SHAPE_FIELDS[kind]})


@dataclass(frozen=True, eq=False)
class Body:
    """A rigid body: shapes in the coordinates of one frame.

    Args:
      name: unique body name.
      frame: a frame of the kinematic tree, or ``"world"`` for an obstacle fixed in the world.
      shapes: one shape or a sequence of shapes (Cylinder, Capsule, Sphere, Box) in ``frame``
        coordinates (metres). They are stored with float64 NumPy fields.
    """

    name: str
    frame: str
    shapes: tuple

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"body name: expected a non-empty string, got {self.name!r}")
        if not isinstance(self.frame, str) or not self.frame:
            raise ValueError(f"body {self.name!r}: frame must be a non-empty name")
        shapes = self.shapes
        if hasattr(shapes, "kind"):
            shapes = (shapes,)
        try:
            shapes = tuple(shapes)
        except TypeError:
            raise ValueError(f"body {self.name!r}: shapes must be a shape or a sequence") from None
        if not shapes:
            raise ValueError(f"body {self.name!r}: needs at least one shape")
        local = []
        for k, s in enumerate(shapes):
            try:
                local.append(_as_local_shape(s))
            except ValueError as err:
                raise ValueError(f"body {self.name!r}, shape {k}: {err}") from None
        object.__setattr__(self, "shapes", tuple(local))


@dataclass(frozen=True, eq=False)
class KindGroup:
    """The checked shape pairs of one kind pair (``kind_a`` no later than ``kind_b`` in
    :data:`SHAPE_KINDS`), as static index arrays.

    Attributes:
      kind_a, kind_b: the shape kinds.
      ia, ib: ``(G,)`` indices of the two shapes into :attr:`Robot.shape_stacks` of their kind.
      pair: ``(G,)`` index into :attr:`Robot.pairs` of the body pair each shape pair belongs to.
    """

    kind_a: str
    kind_b: str
    ia: np.ndarray
    ib: np.ndarray
    pair: np.ndarray

    def __len__(self) -> int:
        return len(self.ia)


class Robot:
    """Kinematics, bodies and checked pairs (see the module docstring).

    Args:
      kinematics: the joint tree (:class:`jaxcollide.kinematics.Kinematics`).
      bodies: the :class:`Body` s.
      exclude: extra body-name pairs never to check (unknown names raise ValueError).
      name: a label.

    A robot that would check more than :data:`jaxcollide.kinematics.MAX_SHAPE_PAIRS` (100,000)
    shape pairs, far beyond any manipulator, is refused with a ValueError: its programs would take
    minutes to compile and gigabytes to run.

    A Robot is immutable: its attributes cannot be reassigned and its NumPy arrays are read-only
    (jit caches are keyed on the object, so a changed robot would run stale programs).

    Attributes (all static NumPy/Python):
      dof, joint_names, q_lower, q_upper, velocity_limits: from the kinematics (``q`` order).
      frame_names: ``("world",) + kinematics.frame_names``; :meth:`fk` returns poses in this order.
      bodies, body_names: the bodies in the order given; body_frame: ``(n_bodies,)`` index of each
        body's frame into ``frame_names``.
      pairs: ``(P, 2)`` body indices of the checked pairs (``a < b``); pair_names: ``((a, b), ...)``.
      excluded: ``{(name_a, name_b): reason}`` for every pair not checked ("adjacent" or "model").
      n_shape_pairs: number of shape pairs evaluated per configuration.

    What the checks evaluate (built once here; :mod:`jaxcollide.check` and
    :mod:`jaxcollide.world` read it):
      shape_stacks: ``{kind: {field: array}}``: every shape of each kind stacked, in local (frame)
        coordinates, float64, with ``"frame"`` (its frame index) and ``"body"`` (its body index).
      groups: tuple of :class:`KindGroup`, one per kind pair present (sorted by the kinds' names):
        the checked shape pairs. Concatenating the groups' shape-pair values, in this order, gives
        the ``S = n_shape_pairs`` values that ``pair_gather`` indexes.
      pair_gather: ``(P, K)`` indices into those ``S`` values plus one padding slot ``S`` (which
        holds +inf): a body pair's distance is the minimum over its row.
      shape_pair_owner: ``(S,)`` the body pair of each shape pair; group_start: ``(n_groups,)``
        where each group starts in the ``S`` values (so shape pair ``i`` of group ``g`` belongs to
        body pair ``shape_pair_owner[group_start[g] + i]``).

    Example:
      >>> from jaxcollide.kinematics import from_dh
      >>> kin = from_dh([(0.0, 1.0, 0.0), (0.0, 1.0, 0.0)])
      >>> bodies = [Body("base", "O0", Sphere([0, 0, 0], 0.1)),
      ...           Body("link1", "O1", Capsule([-1, 0, 0], [0, 0, 0], 0.05)),
      ...           Body("link2", "O2", Capsule([-1, 0, 0], [0, 0, 0], 0.05))]
      >>> Robot(kin, bodies).pair_names
      (('base', 'link2'),)
    """

    def __init__(
        self,
        kinematics: Kinematics,
        bodies: Sequence[Body],
        exclude: Iterable[Sequence[str]] = (),
        name: str = "robot",
    ):
        if not isinstance(kinematics, Kinematics):
            raise ValueError(f"kinematics: expected a Kinematics, got {type(kinematics).__name__}")
        if WORLD in kinematics.frame_names:
            raise ValueError(
                f"kinematics: frame name {WORLD!r} is reserved for the inertial frame; rename it"
            )
        self.name = str(name)
        self.kinematics = kinematics
        self.frame_names: tuple[str, ...] = (WORLD, *kinematics.frame_names)
        self.bodies: tuple[Body, ...] = tuple(bodies)
        if not self.bodies:
            raise ValueError("bodies: a robot needs at least one body")
        names = [b.name for b in self.bodies]
        for b in self.bodies:
            if not isinstance(b, Body):
                raise ValueError(f"bodies: expected Body objects, got {type(b).__name__}")
            if names.count(b.name) > 1:
                raise ValueError(f"body {b.name!r}: duplicate body name")
            if b.frame not in self.frame_names:
                raise ValueError(f"body {b.name!r}: unknown frame {b.frame!r}")
        self.body_names: tuple[str, ...] = tuple(names)
        self._body_index = {n: i for i, n in enumerate(names)}
        self.body_frame = _frozen(
            np.array([self.frame_names.index(b.frame) for b in self.bodies], np.int64)
        )
        exclude = [tuple(p) for p in exclude]
        # Refuse a robot too large to check before listing its pairs (a bound without the model's
        # exclusions first, the exact count only when that bound is over the limit).
        frames, counts = [b.frame for b in self.bodies], [len(b.shapes) for b in self.bodies]
        n_pairs = count_shape_pairs(kinematics, frames, counts)
        if n_pairs > MAX_SHAPE_PAIRS:
            idx = [(self._body_index.get(a), self._body_index.get(b)) for a, b in exclude]
            known = [(i, j) for i, j in idx if i is not None and j is not None]
            n_pairs = count_shape_pairs(kinematics, frames, counts, known)
            if n_pairs > MAX_SHAPE_PAIRS:
                raise ValueError(
                    f"robot {name!r}: {n_pairs:,} shape pairs to check, more than the limit of "
                    f"{MAX_SHAPE_PAIRS:,} (jaxcollide.kinematics.MAX_SHAPE_PAIRS); exclude pairs"
                )

        # Rigid group of every robot frame (world = -1), and the parent group of each group.
        group = np.concatenate([[-1], kinematics.rigid_group()])
        parent_group = {}
        for f in range(1, len(self.frame_names)):
            if group[f] == f - 1 and f > 1:  # top frame of a group below a movable joint
                parent_group[group[f]] = group[kinematics.frame_parent[f - 1] + 1]
        bg = group[self.body_frame]

        def adjacent(i, j):
            gi, gj = bg[i], bg[j]
            return gi == gj or parent_group.get(gi) == gj or parent_group.get(gj) == gi

        self.excluded: dict[tuple[str, str], str] = {}
        n = len(self.bodies)
        for i in range(n):
            for j in range(i + 1, n):
                if adjacent(i, j):
                    self.excluded[(names[i], names[j])] = "adjacent"
        for k, pair in enumerate(exclude):
            pair = tuple(pair)
            if len(pair) != 2:
                raise ValueError(f"exclude[{k}]: expected two body names, got {pair!r}")
            ia, ib = (self.body_index(p) for p in pair)
            if ia == ib:
                raise ValueError(f"exclude[{k}]: a body paired with itself ({pair[0]!r})")
            key = (names[min(ia, ib)], names[max(ia, ib)])
            self.excluded.setdefault(key, "model")
        pairs = [
            (i, j)
            for i in range(n)
            for j in range(i + 1, n)
            if (names[i], names[j]) not in self.excluded
        ]
        self.pairs = _frozen(np.array(pairs, np.int64).reshape(-1, 2))
        self.pair_names: tuple[tuple[str, str], ...] = tuple((names[i], names[j]) for i, j in pairs)
        self.excluded = MappingProxyType(self.excluded)
        self._build_groups()
        self._sealed = True

    def __setattr__(self, name: str, value: Any) -> None:
        if getattr(self, "_sealed", False):
            raise AttributeError(f"Robot is immutable: cannot set {name!r} (build a new Robot)")
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"Robot is immutable: cannot delete {name!r}")

    # --- static pair data -----------------------------------------------------------------

    def _build_groups(self) -> None:
        # Stack every shape by kind: per kind, the local fields, the robot frame index, the body.
        stacks: dict[str, dict[str, list]] = {k: {"frame": [], "body": []} for k in SHAPE_KINDS}
        where: list[list[tuple[str, int]]] = []  # per body: (kind, index in its kind stack)
        for b, body in enumerate(self.bodies):
            where.append([])
            for s in body.shapes:
                st = stacks[s.kind]
                where[b].append((s.kind, len(st["frame"])))
                st["frame"].append(self.body_frame[b])
                st["body"].append(b)
                for f in SHAPE_FIELDS[s.kind]:
                    st.setdefault(f, []).append(getattr(s, f))
        self.shape_stacks = MappingProxyType(
            {
                k: MappingProxyType({f: _frozen(np.asarray(v)) for f, v in st.items()})
                for k, st in stacks.items()
                if st["frame"]
            }
        )
        # Shape pairs per body pair, grouped by the unordered kind pair (kinds in SHAPE_KINDS order).
        groups: dict[tuple[str, str], list[tuple[int, int, int]]] = {}
        for p, (i, j) in enumerate(self.pairs):
            for ka, ia in where[i]:
                for kb, ib in where[j]:
                    if SHAPE_KINDS.index(ka) > SHAPE_KINDS.index(kb):
                        ka_, ia_, kb_, ib_ = kb, ib, ka, ia
                    else:
                        ka_, ia_, kb_, ib_ = ka, ia, kb, ib
                    groups.setdefault((ka_, kb_), []).append((ia_, ib_, p))
        built = []
        for ka, kb in sorted(groups):
            r = np.array(groups[(ka, kb)], np.int64).reshape(-1, 3)
            built.append(KindGroup(ka, kb, *(_frozen(r[:, c].copy()) for c in range(3))))
        self.groups: tuple[KindGroup, ...] = tuple(built)
        # (P, K) indices into the concatenation of all groups' distances (+1 slot holding +inf),
        # so that the min over a body pair's shape pairs is one static gather and a min.
        owner = np.concatenate([g.pair for g in self.groups]) if self.groups else np.zeros(0)
        self.n_shape_pairs = len(owner)
        self.shape_pair_owner = _frozen(owner.astype(np.int32))
        self.group_start = _frozen(
            np.cumsum([0] + [len(g) for g in self.groups])[:-1].astype(np.int32)
        )
        P = len(self.pairs)
        counts = np.bincount(owner.astype(np.int64), minlength=P) if P else np.zeros(0, np.int64)
        K = int(counts.max()) if P else 1
        gather = np.full((P, K), self.n_shape_pairs, np.int64)
        fill = np.zeros(P, np.int64)
        for s, p in enumerate(owner.astype(np.int64)):
            gather[p, fill[p]] = s
            fill[p] += 1
        self.pair_gather = _frozen(gather)

    # --- lookups --------------------------------------------------------------------------

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, dof={self.dof}, bodies={len(self.bodies)}, "
            f"pairs={len(self.pairs)}, shape_pairs={self.n_shape_pairs})"
        )

    @property
    def dof(self) -> int:
        """Number of joint variables (length of ``q``)."""
        return self.kinematics.dof

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Movable joint names in ``q`` order."""
        return self.kinematics.joint_names

    @property
    def q_lower(self) -> np.ndarray:
        """``(dof,)`` lower position limits (radians / metres; -inf if none)."""
        return self.kinematics.q_lower

    @property
    def q_upper(self) -> np.ndarray:
        """``(dof,)`` upper position limits (radians / metres; +inf if none)."""
        return self.kinematics.q_upper

    @property
    def velocity_limits(self) -> np.ndarray:
        """``(dof,)`` joint velocity limits (rad/s or m/s)."""
        return self.kinematics.velocity_limits

    def body_index(self, name: str) -> int:
        """Index of body ``name``; ValueError naming it if unknown."""
        try:
            return self._body_index[name]
        except (KeyError, TypeError):
            raise ValueError(
                f"unknown body {name!r} (bodies: {', '.join(self.body_names)})"
            ) from None

    def body(self, name: str) -> Body:
        """The body called ``name``."""
        return self.bodies[self.body_index(name)]

    def pair_index(self, name_a: str, name_b: str) -> int:
        """Index into :attr:`pairs` of the checked pair (either order); ValueError if not checked."""
        ia, ib = self.body_index(name_a), self.body_index(name_b)
        hit = np.flatnonzero((self.pairs[:, 0] == min(ia, ib)) & (self.pairs[:, 1] == max(ia, ib)))
        if not len(hit):
            raise ValueError(
                f"pair ({name_a!r}, {name_b!r}) is not checked (excluded or same body)"
            )
        return int(hit[0])

    def joints_between(self, name_a: str, name_b: str) -> list[str]:
        """Movable joints on the tree path between two bodies, in ``q`` order.

        For a world body and a robot body this is every joint from the base to the robot body (the
        floating base's own motion is not a joint and is not listed).
        """
        fa = self.bodies[self.body_index(name_a)].frame
        fb = self.bodies[self.body_index(name_b)].frame
        base = self.kinematics.base
        fa = base if fa == WORLD else fa
        fb = base if fb == WORLD else fb
        return self.kinematics.joints_between(fa, fb)

    # --- geometry helpers (jax.numpy; batch axes lead) -------------------------------------

    def fk(self, q: Any, base_pose: Any = None) -> jax.Array:
        """``(..., F, 4, 4)`` world pose of every frame in :attr:`frame_names` order (``world``
        first, always the identity)."""
        Ts = fk(self.kinematics, q, base_pose)
        eye = jnp.broadcast_to(jnp.eye(4, dtype=Ts.dtype), (*Ts.shape[:-3], 1, 4, 4))
        return jnp.concatenate([eye, Ts], axis=-3)

    def world_shapes(self, q: Any, base_pose: Any = None) -> list[list[Any]]:
        """Every body's shapes moved into the world, as ``[[shape, ...] per body]``; each shape's
        fields carry the batch axes of ``q`` / ``base_pose``."""
        Ts = self.fk(q, base_pose)
        out = []
        for b, body in enumerate(self.bodies):
            T = Ts[..., self.body_frame[b], :, :]
            out.append([_transform_local(s, T) for s in body.shapes])
        return out


def _transform_local(shape, T):
    """Move a float64-NumPy local shape by ``T`` in ``T``'s dtype (no validation: traced-safe)."""
    dt = T.dtype
    R, t = T[..., :3, :3], T[..., :3, 3]
    batch = T.shape[:-2]

    def pt(p):
        return jnp.einsum("...ij,j->...i", R, jnp.asarray(p, dt)) + t

    def scalar(r):
        return jnp.broadcast_to(jnp.asarray(r, dt), batch)

    kind = shape.kind
    if kind in ("cylinder", "capsule"):
        fields = (pt(shape.p0), pt(shape.p1), scalar(shape.radius))
    elif kind == "sphere":
        fields = (pt(shape.center), scalar(shape.radius))
    else:
        fields = (
            pt(shape.center),
            jnp.einsum("...ij,jk->...ik", R, jnp.asarray(shape.rotation, dt)),
            _bcast(shape.half_extents, dt, batch),
        )
    return type(shape).tree_unflatten(None, fields)


def _bcast(x, dt, batch):
    x = jnp.asarray(x, dt)
    return jnp.broadcast_to(x, (*batch, *x.shape))


# A Robot is static data: a pytree with no leaves whose treedef carries the object (hashed by id).
jax.tree_util.register_pytree_node(Robot, lambda r: ((), r), lambda r, _: r)
