"""The TOML robot model format: :func:`load_robot` and :func:`save_robot`.

``load_robot("paper")`` loads a preset shipped in ``jaxcollide/robots/`` (``"paper"`` is the
reconstructed 7-DOF arm of the paper); a path ending ``.urdf`` is imported by
``jaxcollide.urdf.from_urdf``; any other path is read as a TOML model file. Errors are ValueErrors
that name the file, the entry and the problem.

Format (version 1), units metres, and radians or degrees as ``angle_unit`` says::

    format = 1                 # required
    name = "my_arm"            # optional label
    angle_unit = "rad"         # "rad" or "deg", required when the file holds an angle (alpha,
                               # rpy, a revolute or continuous joint's offset, limits, velocity);
                               # it applies to every angle in the file

    # Kinematics: EITHER a DH table ...
    [dh]
    convention = "standard"    # "standard": T = Rz(q+offset) Tz(d) Tx(a) Rx(alpha)
                               # "modified" (Craig): T = Rx(alpha) Tx(a) Rz(q+offset) Tz(d),
                               #   where a, alpha are the a_{i-1}, alpha_{i-1} of row i
    frames = ["O0", "O1"]      # optional, n + 1 frame names (default O0..On; O0 is the base)
    [[dh.rows]]
    joint = "q1"               # optional name (default q1..qn)
    type = "revolute"          # optional: "revolute" (default), "continuous" or "prismatic"
    d = 0.6                    # required (m)
    a = 0.0                    # required (m)
    alpha = 90.0               # required (angle)
    offset = -90.0             # optional (angle; default 0)
    lower = -270.0             # optional position limits (angle, or m if prismatic)
    upper = 270.0
    velocity = 4.0             # optional velocity limit (angle/s, or m/s if prismatic)

    # ... OR a joint tree (the structure of a URDF):
    base = "base_link"         # root frame (moves with the floating base pose)
    [[joints]]
    name = "j1"                # required, unique
    type = "revolute"          # required: revolute | continuous | prismatic | fixed
    parent = "base_link"       # required: the base or another joint's child
    child = "link1"            # required, unique
    xyz = [0.0, 0.0, 0.1]      # optional origin translation (m)
    rpy = [0.0, 0.0, 0.0]      # optional origin roll-pitch-yaw (URDF convention; angle)
    axis = [0.0, 0.0, 1.0]     # optional joint axis in the joint frame (default z)
    offset = 0.0               # optional, added to q before the motion
    lower = -3.0               # optional limits and velocity as above (a revolute joint needs
    upper = 3.0                # both limits; a fixed joint has no offset, limits or velocity)
    velocity = 1.0

    # Bodies: shapes in the coordinates of a frame ("world" = fixed obstacle, ignores the base pose).
    [[bodies]]
    name = "link1"             # required, unique
    frame = "link1"            # required
    [[bodies.shapes]]
    type = "cylinder"          # cylinder | capsule: p0, p1 (m), radius (m, > 0)
    p0 = [0.0, 0.0, 0.0]       # sphere: center, radius
    p1 = [0.0, 0.0, 0.5]       # box: center, half_extents, and rotation (3x3, columns = local
    radius = 0.1               #      axes) or rpy (angle); identity when both are omitted
    frame = "link1"            # optional: the frame these coordinates are in; it must be rigidly
                               # attached to the body's frame (joined by fixed joints only)

    [collision]
    exclude = [["link1", "link3"]]   # optional extra body pairs never checked
                                     # (adjacent bodies are excluded automatically)

Unknown keys are errors (a typo must not silently drop a limit), and so is every value no robot
has: NaN or infinite numbers (leave a limit out for "no limit", a velocity out for "unknown"), radii
and half extents <= 0, velocity limits <= 0, an empty ``joints`` or ``bodies`` array, and magnitudes
beyond the bounds of :mod:`jaxcollide.kinematics` (``MAX_LENGTH`` = 1e4 m for lengths and positions
on the robot, ``MAX_WORLD_COORDINATE`` = 1e9 m for world obstacles' positions, ``MAX_ANGLE`` = 1e4
rad, ``MAX_VELOCITY`` = 1e4 per second). A model that would check more than ``MAX_SHAPE_PAIRS`` =
100,000 shape pairs is refused, with the count. Every error is a ValueError that names the file,
the entry and the value.

:func:`save_robot` writes the same
format back in radians (DH form when the robot was built from a DH table, else the joint tree), with
every shape in its body's frame; loading the saved file gives the same robot.
"""

from __future__ import annotations

import functools
import json
import math
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from jaxcollide.kinematics import (
    JOINT_TYPES,
    MAX_ANGLE,
    MAX_LENGTH,
    MAX_SHAPE_PAIRS,
    MAX_VELOCITY,
    MAX_WORLD_COORDINATE,
    Joint,
    Kinematics,
    count_shape_pairs,
    from_dh,
    matrix_rpy,
    rpy_matrix,
    transform,
)
from jaxcollide.robot import SHAPE_FIELDS, WORLD, Body, Robot, make_shape

FORMAT_VERSION = 1
_TOP_KEYS = {"format", "name", "angle_unit", "dh", "base", "joints", "bodies", "collision"}
_DH_KEYS = {"convention", "frames", "rows"}
_ROW_KEYS = {"joint", "type", "d", "a", "alpha", "offset", "lower", "upper", "velocity"}
_JOINT_KEYS = {"name", "type", "parent", "child", "xyz", "rpy", "axis", "offset", "lower", "upper",
               "velocity"}  # fmt: skip
_SHAPE_KEYS = {
    "cylinder": {"type", "frame", "p0", "p1", "radius"},
    "capsule": {"type", "frame", "p0", "p1", "radius"},
    "sphere": {"type", "frame", "center", "radius"},
    "box": {"type", "frame", "center", "rotation", "rpy", "half_extents"},
}


def presets() -> list[str]:
    """Names of the model files shipped in ``jaxcollide/robots/``."""
    root = resources.files("jaxcollide") / "robots"
    return sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml"))


@functools.lru_cache(maxsize=8)
def load_preset(name: str) -> Robot:
    """The shipped preset ``name``, loaded once per process and shared.

    Presets are read-only package data, so one Robot can serve every caller in the process; jitted
    functions are cached per Robot object, so sharing it also shares their compilations.
    """
    if name not in presets():
        raise ValueError(f"unknown preset {name!r} (presets: {', '.join(presets())})")
    res = resources.files("jaxcollide") / "robots" / f"{name}.toml"
    return loads_robot(res.read_text(), source=f"preset {name!r}")


def load_robot(path_or_name: str | os.PathLike, *, srdf=None, package_dirs=()) -> Robot:
    """Load a robot: a preset name (``"paper"``), a ``.urdf`` path or a TOML model file path.

    Args:
      path_or_name: preset name, or path to a ``.toml`` model file or a ``.urdf``.
      srdf: optional SRDF file whose ``<disable_collisions>`` pairs are not checked, for every
        kind of robot (see :func:`apply_srdf`; for a URDF, ``jaxcollide.urdf.from_urdf``'s rules).
      package_dirs: directories ``package://`` URIs resolve against (a URDF only; ValueError for
        another robot, so that it is never silently ignored).

    Returns:
      a :class:`jaxcollide.robot.Robot`. A preset is loaded once per process and the same
      (immutable) object returned every time (:func:`load_preset`), so every caller shares its
      compiled programs; a file, or a preset with an SRDF, builds a new Robot on each call (jitted
      functions are cached per Robot object: load once, reuse it).

    Example:
      >>> robot = load_robot("paper")
      >>> robot.dof, len(robot.pairs), robot.n_shape_pairs
      (7, 25, 37)
    """
    s = os.fspath(path_or_name)
    if s.lower().endswith(".urdf"):
        from jaxcollide.urdf import from_urdf  # lazy: the URDF extras are optional

        return from_urdf(s, srdf=srdf, package_dirs=package_dirs)
    if isinstance(package_dirs, (str, os.PathLike)) or tuple(package_dirs):
        raise ValueError(f"package_dirs: applies to a URDF robot only, not {s!r}")
    p = Path(s)
    if not p.suffix and not p.exists():
        names = presets()
        if s not in names:
            raise ValueError(
                f"unknown robot {s!r}: not a file and not a preset ({', '.join(names)})"
            )
        robot = load_preset(s)
    else:
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as err:
            why = getattr(err, "strerror", None) or err
            raise ValueError(f"{s}: cannot read model file ({why})") from None
        robot = loads_robot(text, source=s)
    return robot if srdf is None else apply_srdf(robot, srdf)


def apply_srdf(robot: Robot, srdf: str | os.PathLike) -> Robot:
    """``robot`` with the ``<disable_collisions>`` pairs of the SRDF file ``srdf`` not checked,
    beside the model's own exclusions.

    An entry naming a frame of the robot that carries no body has nothing to disable and is
    skipped (an SRDF written for the URDF a model was fitted from names every link); an entry
    naming neither a body nor a frame is an error naming the SRDF and the name. A missing or
    malformed SRDF is a ValueError naming the file.
    """
    from jaxcollide.urdf import read_srdf

    model = [pair for pair, why in robot.excluded.items() if why == "model"]
    bodies, frames = set(robot.body_names), set(robot.frame_names)
    pairs = []
    for a, b, _reason in read_srdf(srdf):
        for n in (a, b):
            if n not in bodies and n not in frames:
                raise ValueError(f"{srdf}: disable_collisions names unknown link {n!r}")
        if a in bodies and b in bodies and a != b:
            pairs.append((a, b))
    return Robot(robot.kinematics, robot.bodies, exclude=[*model, *pairs], name=robot.name)


def _show(v: Any) -> str:
    """``repr(v)``, cut to a length that fits in a one-line message."""
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


class _Ctx:
    """Error context: the file being read, and its angle unit (None until the file names one)."""

    def __init__(self, source: str):
        self.source = source
        self.unit: str | None = None

    def fail(self, where: str, msg: str):
        raise ValueError(f"{self.source}: {where}: {msg}")

    def angle(self, where: str, key: str, v: float) -> float:
        """An angle of the file in radians; the file must say which unit it writes angles in."""
        if self.unit is None:
            self.fail(
                where,
                f'{key!r} is an angle but the file has no angle_unit: add angle_unit = "rad" '
                'or "deg" at the top level',
            )
        return math.radians(v) if self.unit == "deg" else float(v)


def _is_num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _get(ctx, table: dict, key: str, where: str, kind, required=True, default=None):
    if key not in table:
        if required:
            ctx.fail(where, f"missing key {key!r}")
        return default
    v = table[key]
    ok = {
        "str": isinstance(v, str),
        "num": _is_num(v),
        "table": isinstance(v, dict),
        "list": isinstance(v, list),
    }[kind]
    if not ok:
        want = {"str": "a string", "num": "a number", "table": "a table", "list": "an array"}[kind]
        ctx.fail(where, f"{key!r} must be {want}, got {type(v).__name__} {_show(v)}")
    return v


def _num(ctx, table, key, where, limit, required=True, default=None, positive=False, hint=""):
    """A finite number within ``±limit`` (and > 0 when ``positive``), or ``default``."""
    v = _get(ctx, table, key, where, "num", required, None)
    if v is None:
        return default
    try:
        x = float(v)
    except OverflowError:
        x = math.inf if v > 0 else -math.inf
    if not math.isfinite(x):
        ctx.fail(where, f"{key!r} = {_show(v)} is not a finite number{hint}")
    if positive and not x > 0:
        ctx.fail(where, f"{key!r} must be > 0, got {_show(v)}")
    if abs(x) > limit:
        ctx.fail(where, f"{key!r} = {_show(v)} is beyond the largest allowed magnitude {limit:g}")
    return x


def _vec(ctx, table, key, where, n, limit, required=True, default=None):
    """A ``(3,)`` or ``(3, 3)`` array of finite numbers within ``±limit``, or ``default``."""
    v = _get(ctx, table, key, where, "list", required, None)
    if v is None:
        return default
    rows = v if len(n) == 2 else [v]
    width = n[-1]
    ok = len(rows) == n[0] if len(n) == 2 else True
    ok = ok and all(
        isinstance(r, list) and len(r) == width and all(_is_num(x) for x in r) for r in rows
    )
    if not ok:
        shape = "x".join(map(str, n))
        ctx.fail(where, f"{key!r} must be an array of {shape} numbers, got {_show(v)}")
    try:
        arr = np.asarray(v, dtype=np.float64)
    except OverflowError:
        arr = np.full(n, np.inf)
    if not np.all(np.isfinite(arr)):
        ctx.fail(where, f"{key!r} must hold finite numbers, got {_show(v)}")
    if np.max(np.abs(arr)) > limit:
        ctx.fail(where, f"{key!r} = {_show(v)} is beyond the largest allowed magnitude {limit:g}")
    return arr


def _angles(ctx, table, key, where) -> np.ndarray:
    """A 3-vector of angles (rpy), in radians; zeros when the key is absent."""
    v = _vec(ctx, table, key, where, (3,), math.inf, False, None)
    if v is None:
        return np.zeros(3)
    out = np.array([ctx.angle(where, key, x) for x in v])
    if np.max(np.abs(out)) > MAX_ANGLE:
        ctx.fail(where, f"{key!r} = {_show(table[key])} is beyond {MAX_ANGLE:g} rad")
    return out


def _unknown(ctx, table: dict, allowed: set, where: str):
    extra = sorted(set(table) - allowed)
    if extra:
        ctx.fail(where, f"unknown key(s) {_show(extra)} (allowed: {sorted(allowed)})")


def loads_robot(text: str, source: str = "<string>") -> Robot:
    """Parse a TOML model from a string (see the module docstring); ``source`` names it in errors."""
    ctx = _Ctx(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{source}: not valid TOML ({err})") from None
    except RecursionError:
        raise ValueError(f"{source}: not valid TOML (arrays or tables nested too deeply)") from None
    except TypeError as err:
        raise ValueError(f"{source}: expected the text of a TOML file ({err})") from None
    _unknown(ctx, doc, _TOP_KEYS, "top level")
    version = _get(ctx, doc, "format", "top level", "num")
    if version != FORMAT_VERSION:
        ctx.fail(
            "top level", f"unsupported format {_show(version)} (this reader knows {FORMAT_VERSION})"
        )
    name = _get(ctx, doc, "name", "top level", "str", required=False, default=Path(source).stem)
    unit = _get(ctx, doc, "angle_unit", "top level", "str", required=False, default=None)
    if unit is not None and unit not in ("rad", "deg"):
        ctx.fail("top level", f"angle_unit must be 'rad' or 'deg', got {_show(unit)}")
    ctx.unit = unit

    if ("dh" in doc) == ("joints" in doc):
        ctx.fail("top level", "give exactly one of [dh] (a DH table) or [[joints]] (a joint tree)")
    kin = _read_dh(ctx, doc) if "dh" in doc else _read_tree(ctx, doc)

    bodies_raw = _get(ctx, doc, "bodies", "top level", "list")
    if not bodies_raw:
        ctx.fail("top level", "'bodies' is empty: a robot needs at least one [[bodies]] entry")
    bodies = []
    for b, braw in enumerate(bodies_raw):
        where = f"bodies[{b}]"
        if not isinstance(braw, dict):
            ctx.fail(where, "must be a table")
        _unknown(ctx, braw, {"name", "frame", "shapes"}, where)
        bname = _get(ctx, braw, "name", where, "str")
        where = f"bodies[{b}] ({_show(bname)})"
        frame = _get(ctx, braw, "frame", where, "str")
        if frame != WORLD and frame not in kin.frame_names:
            ctx.fail(where, f"unknown frame {_show(frame)}")
        shapes_raw = _get(ctx, braw, "shapes", where, "list")
        if not shapes_raw:
            ctx.fail(where, "needs at least one shape")
        shapes = [
            _read_shape(ctx, kin, sraw, frame, f"{where}.shapes[{k}]")
            for k, sraw in enumerate(shapes_raw)
        ]
        try:
            bodies.append(Body(bname, frame, shapes))
        except ValueError as err:
            ctx.fail(where, str(err))

    exclude = []
    coll = _get(ctx, doc, "collision", "top level", "table", required=False, default={})
    _unknown(ctx, coll, {"exclude"}, "[collision]")
    body_names = {b.name: i for i, b in enumerate(bodies)}
    for k, pair in enumerate(_get(ctx, coll, "exclude", "[collision]", "list", False, [])):
        where = f"[collision] exclude[{k}]"
        if not (
            isinstance(pair, list) and len(pair) == 2 and all(isinstance(x, str) for x in pair)
        ):
            ctx.fail(where, f"expected a pair of body names, got {_show(pair)}")
        for x in pair:
            if x not in body_names:
                ctx.fail(where, f"unknown body {_show(x)}")
        exclude.append(tuple(pair))
    n_pairs = count_shape_pairs(
        kin,
        [b.frame for b in bodies],
        [len(b.shapes) for b in bodies],
        [(body_names[a], body_names[b]) for a, b in exclude],
    )
    if n_pairs > MAX_SHAPE_PAIRS:
        ctx.fail(
            "[[bodies]]",
            f"{len(bodies)} bodies give {n_pairs:,} checked shape pairs, more than the limit "
            f"of {MAX_SHAPE_PAIRS:,} (jaxcollide.kinematics.MAX_SHAPE_PAIRS); exclude pairs in "
            "[collision] or merge bodies",
        )
    try:
        return Robot(kin, bodies, exclude=exclude, name=name)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None


def _limits(ctx, table, where, prismatic: bool):
    """``(lower, upper, velocity)`` of a joint in radians (metres when prismatic); ``∓inf`` and
    ``inf`` for the ones the table leaves out."""
    out = []
    for key, default in (("lower", -math.inf), ("upper", math.inf), ("velocity", math.inf)):
        limit = MAX_VELOCITY if key == "velocity" else (MAX_LENGTH if prismatic else MAX_ANGLE)
        if not prismatic:
            limit = math.degrees(limit) if ctx.unit == "deg" else limit
        hint = f" (leave {key!r} out for {'no limit' if key != 'velocity' else 'an unknown one'})"
        v = _num(ctx, table, key, where, limit, False, None, key == "velocity", hint)
        if v is None:
            out.append(default)
        else:
            out.append(v if prismatic else ctx.angle(where, key, v))
    return tuple(out)


def _read_dh(ctx, doc) -> Kinematics:
    dh = _get(ctx, doc, "dh", "top level", "table")
    if "base" in doc:
        ctx.fail(
            "top level", "'base' belongs to the joint-tree form; [dh] names frames in 'frames'"
        )
    _unknown(ctx, dh, _DH_KEYS, "[dh]")
    conv = _get(ctx, dh, "convention", "[dh]", "str")
    if conv not in ("standard", "modified"):
        ctx.fail("[dh]", f"convention must be 'standard' or 'modified', got {_show(conv)}")
    rows_raw = _get(ctx, dh, "rows", "[dh]", "list")
    if not rows_raw:
        ctx.fail("[dh]", "needs at least one [[dh.rows]] entry")
    frames = _get(ctx, dh, "frames", "[dh]", "list", required=False)
    if frames is not None and (
        len(frames) != len(rows_raw) + 1 or not all(isinstance(f, str) for f in frames)
    ):
        ctx.fail("[dh]", f"'frames' must be {len(rows_raw) + 1} frame names (rows + 1)")
    span = math.degrees(MAX_ANGLE) if ctx.unit == "deg" else MAX_ANGLE
    rows, names, lower, upper, vel, prism = [], [], [], [], [], []
    for i, r in enumerate(rows_raw):
        where = f"dh.rows[{i}]"
        if not isinstance(r, dict):
            ctx.fail(where, "must be a table")
        _unknown(ctx, r, _ROW_KEYS, where)
        names.append(_get(ctx, r, "joint", where, "str", False, f"q{i + 1}"))
        where = f"dh.rows[{i}] ({_show(names[-1])})"
        jtype = _get(ctx, r, "type", where, "str", False, "revolute")
        if jtype not in ("revolute", "continuous", "prismatic"):
            ctx.fail(
                where,
                f"unknown joint type {_show(jtype)} (DH rows: revolute, continuous, prismatic)",
            )
        is_p = jtype == "prismatic"
        rows.append(
            dict(
                d=_num(ctx, r, "d", where, MAX_LENGTH),
                a=_num(ctx, r, "a", where, MAX_LENGTH),
                alpha=ctx.angle(where, "alpha", _num(ctx, r, "alpha", where, span)),
                offset=ctx.angle(where, "offset", _num(ctx, r, "offset", where, span))
                if "offset" in r
                else 0.0,
            )
        )
        lo, hi, v = _limits(ctx, r, where, is_p)
        if jtype == "continuous" and (math.isfinite(lo) or math.isfinite(hi)):
            ctx.fail(where, "a continuous joint has no position limits")
        if jtype == "revolute" and not (math.isfinite(lo) and math.isfinite(hi)):
            missing = [k for k in ("lower", "upper") if k not in r]
            ctx.fail(
                where,
                f"a revolute joint needs 'lower' and 'upper', missing {missing} (use type = "
                "'continuous' for a joint without limits)",
            )
        lower.append(lo)
        upper.append(hi)
        vel.append(v)
        prism.append(is_p)
    try:
        return from_dh(
            rows, conv, joint_names=names, frame_names=frames, lower=lower, upper=upper,
            velocity=vel, prismatic=prism,
        )  # fmt: skip
    except ValueError as err:
        ctx.fail("[dh]", str(err))


def _read_tree(ctx, doc) -> Kinematics:
    base = _get(ctx, doc, "base", "top level", "str")
    joints_raw = _get(ctx, doc, "joints", "top level", "list")
    if not joints_raw:
        ctx.fail("top level", "'joints' is empty: a joint tree needs at least one [[joints]] entry")
    span = math.degrees(MAX_ANGLE) if ctx.unit == "deg" else MAX_ANGLE
    joints = []
    for k, jr in enumerate(joints_raw):
        where = f"joints[{k}]"
        if not isinstance(jr, dict):
            ctx.fail(where, "must be a table")
        _unknown(ctx, jr, _JOINT_KEYS, where)
        name = _get(ctx, jr, "name", where, "str")
        where = f"joints[{k}] ({_show(name)})"
        jtype = _get(ctx, jr, "type", where, "str")
        if jtype not in JOINT_TYPES:
            ctx.fail(
                where, f"unknown joint type {_show(jtype)} (expected one of {list(JOINT_TYPES)})"
            )
        is_p = jtype == "prismatic"
        xyz = _vec(ctx, jr, "xyz", where, (3,), MAX_LENGTH, False, np.zeros(3))
        rpy = _angles(ctx, jr, "rpy", where)
        axis = _vec(ctx, jr, "axis", where, (3,), MAX_LENGTH, False, np.array([0.0, 0.0, 1.0]))
        offset = 0.0
        if "offset" in jr:
            v = _num(ctx, jr, "offset", where, MAX_LENGTH if is_p else span)
            offset = v if is_p else ctx.angle(where, "offset", v)
        if jtype == "fixed":
            for key in ("offset", "lower", "upper", "velocity"):
                if key in jr:  # it would be dropped without a word
                    ctx.fail(where, f"a fixed joint has no {key!r}")
            lo, hi, vel = -math.inf, math.inf, math.inf
        else:
            lo, hi, vel = _limits(ctx, jr, where, is_p)
        if jtype == "revolute" and not (math.isfinite(lo) and math.isfinite(hi)):
            missing = [k for k in ("lower", "upper") if k not in jr]
            ctx.fail(
                where,
                f"a revolute joint needs 'lower' and 'upper', missing {missing} (use type = "
                "'continuous' for a joint without limits)",
            )
        parent = _get(ctx, jr, "parent", where, "str")
        child = _get(ctx, jr, "child", where, "str")
        try:
            joints.append(
                Joint(name, jtype, parent, child, transform(xyz, rpy), axis=axis, offset=offset,
                      lower=lo, upper=hi, velocity=vel)
            )  # fmt: skip
        except ValueError as err:
            ctx.fail(where, str(err))
    try:
        return Kinematics(joints, base=base)
    except ValueError as err:
        ctx.fail("[[joints]]", str(err))


def _read_shape(ctx, kin: Kinematics, s, body_frame: str, where: str):
    if not isinstance(s, dict):
        ctx.fail(where, "must be a table")
    kind = _get(ctx, s, "type", where, "str")
    if kind not in _SHAPE_KEYS:
        ctx.fail(where, f"unknown shape type {_show(kind)} (expected one of {sorted(_SHAPE_KEYS)})")
    _unknown(ctx, s, _SHAPE_KEYS[kind], where)
    frame = _get(ctx, s, "frame", where, "str", False, body_frame)
    T = np.eye(4)
    if frame != body_frame:
        if WORLD in (frame, body_frame):
            ctx.fail(where, f"frame {_show(frame)} is not rigidly attached to the body's frame")
        if frame not in kin.frame_names:
            ctx.fail(where, f"unknown frame {_show(frame)}")
        try:
            T = kin.fixed_transform(body_frame, frame)  # T_body_shapeframe
        except ValueError as err:
            ctx.fail(where, str(err))
    # Positions of a world obstacle may lie far from the origin; a robot's shapes may not.
    reach = MAX_WORLD_COORDINATE if body_frame == WORLD else MAX_LENGTH
    R, t = T[:3, :3], T[:3, 3]
    fields: dict[str, Any] = {}
    if kind in ("cylinder", "capsule"):
        fields["p0"] = R @ _vec(ctx, s, "p0", where, (3,), reach) + t
        fields["p1"] = R @ _vec(ctx, s, "p1", where, (3,), reach) + t
        fields["radius"] = _num(ctx, s, "radius", where, MAX_LENGTH, positive=True)
        if np.array_equal(fields["p0"], fields["p1"]):
            ctx.fail(where, f"'p0' and 'p1' are the same point {_show(s['p0'])} (use a sphere)")
    elif kind == "sphere":
        fields["center"] = R @ _vec(ctx, s, "center", where, (3,), reach) + t
        fields["radius"] = _num(ctx, s, "radius", where, MAX_LENGTH, positive=True)
    else:
        if "rotation" in s and "rpy" in s:
            ctx.fail(where, "give 'rotation' or 'rpy', not both")
        rot = _vec(ctx, s, "rotation", where, (3, 3), 2.0, False, None)
        if rot is None:
            rot = rpy_matrix(_angles(ctx, s, "rpy", where))
        fields["center"] = R @ _vec(ctx, s, "center", where, (3,), reach) + t
        fields["rotation"] = R @ rot
        he = _vec(ctx, s, "half_extents", where, (3,), MAX_LENGTH)
        if not np.all(he > 0):
            ctx.fail(where, f"'half_extents' must all be > 0, got {_show(s['half_extents'])}")
        fields["half_extents"] = he
    try:
        return make_shape(kind, **fields)
    except ValueError as err:
        ctx.fail(where, str(err))


# ----------------------------------------------------------------------------------------------
# Writing


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)  # shortest repr that round-trips exactly
    if isinstance(v, list | tuple | np.ndarray):
        return (
            "[" + ", ".join(_fmt(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)) + "]"
        )
    raise TypeError(f"cannot write {type(v).__name__}")


def dumps_robot(robot: Robot) -> str:
    """The TOML text :func:`save_robot` writes (radians, shapes in their body's frame)."""
    kin = robot.kinematics
    out = [
        "# jaxcollide robot model (written by jaxcollide.save_robot); units: metres, radians",
        f"format = {FORMAT_VERSION}",
        f"name = {_fmt(robot.name)}",
        'angle_unit = "rad"',
        "",
    ]

    def limits(lines, lower, upper, velocity):
        for key, val in (("lower", lower), ("upper", upper), ("velocity", velocity)):
            if math.isfinite(val):
                lines.append(f"{key} = {_fmt(val)}")

    if kin.dh is not None:
        dh = kin.dh
        out += [
            "[dh]",
            f"convention = {_fmt(dh['convention'])}",
            f"frames = {_fmt(dh['frame_names'])}",
        ]
        for i, row in enumerate(dh["rows"]):
            j = kin.joint(dh["joint_names"][i])
            out += ["", "[[dh.rows]]", f"joint = {_fmt(j.name)}", f"type = {_fmt(j.type)}"]
            out += [f"{k} = {_fmt(row[k])}" for k in ("d", "a", "alpha", "offset")]
            limits(out, j.lower, j.upper, j.velocity)
    else:
        out.append(f"base = {_fmt(kin.base)}")
        for j in kin.joints:
            out += ["", "[[joints]]", f"name = {_fmt(j.name)}", f"type = {_fmt(j.type)}"]
            out += [f"parent = {_fmt(j.parent)}", f"child = {_fmt(j.child)}"]
            out += [f"xyz = {_fmt(j.origin[:3, 3])}", f"rpy = {_fmt(matrix_rpy(j.origin[:3, :3]))}"]
            if j.movable:
                out += [f"axis = {_fmt(j.axis)}", f"offset = {_fmt(j.offset)}"]
                limits(out, j.lower, j.upper, j.velocity)
    for body in robot.bodies:
        out += ["", "[[bodies]]", f"name = {_fmt(body.name)}", f"frame = {_fmt(body.frame)}"]
        for s in body.shapes:
            out += ["[[bodies.shapes]]", f"type = {_fmt(s.kind)}"]
            for f in SHAPE_FIELDS[s.kind]:
                v = np.asarray(getattr(s, f))
                out.append(f"{f} = {_fmt(v if v.ndim else float(v))}")
    model = sorted(k for k, why in robot.excluded.items() if why == "model")
    if model:
        out += ["", "[collision]", f"exclude = {_fmt([list(p) for p in model])}"]
    return "\n".join(out) + "\n"


def save_robot(robot: Robot, path: str | os.PathLike) -> None:
    """Write ``robot`` as a TOML model file that :func:`load_robot` reads back to the same robot.

    A tree whose rpy cannot represent the origin exactly is written to float64 round-off (~1e-16).
    """
    if not isinstance(robot, Robot):
        raise ValueError(f"robot: expected a Robot, got {type(robot).__name__}")
    Path(path).write_text(dumps_robot(robot))
