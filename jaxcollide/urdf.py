"""URDF/SRDF import: a :class:`~jaxcollide.robot.Robot` from a URDF, meshes replaced by fitted shapes.

``from_urdf(path, srdf=None, package_dirs=(), mesh_fit="cylinder", margin=0.0)`` reads the URDF with
yourdfpy (the XML is first checked with the standard library parser so that a malformed file is an
error, not a silently "recovered" document) and builds:

* **Kinematics**: one frame per URDF link (frame name = link name), the root link is the base. Joint
  types revolute, continuous, prismatic and fixed are supported, with origin xyz/rpy, axis, position
  limits (continuous joints have none) and velocity limits (>= 0; ``velocity="0"``, as many
  exporters write an unspecified limit, and a missing attribute both become ``inf``, "unknown":
  the collision checks work, the monitor's eq. 3 thresholds then need a limit; a fixed joint's
  ``<limit>`` is ignored). **Joint order** (the order of ``q``): the movable joints in the order
  they appear in the URDF file. Other joint types (floating, planar, unknown) are refused with a
  ValueError naming the file and the joint. Mimic joints are refused by default
  (``mimic="error"``); ``mimic="independent"`` gives the mimic joint its own entry in ``q`` (what
  pinocchio's ``buildModelFromUrdf`` does by default), and ``fixed_joints={name: value}`` freezes any
  movable joint at a value (for example a gripper), turning it into a fixed joint.
* **Bodies**: one body per link that has collision geometry (body name = link name), its shapes in
  the link frame. URDF ``cylinder`` (centred on its origin, along its local z), ``sphere``, ``box`` and
  ``capsule`` (same convention as cylinder; ``length`` is the length of the cylindrical part) map to
  our shapes. A ``mesh`` (``package://``, ``file://``, absolute or relative to the URDF) is loaded with
  trimesh, scaled, placed by its collision origin and replaced by a fitted enclosing shape
  (:mod:`jaxcollide.fitting`): ``mesh_fit="cylinder"`` (the paper's envelope: the minimal-volume
  enclosing cylinder), ``"capsule"``, ``"cylinders"`` (``segments`` cylinders along the link) or
  ``"pyroki_capsule"`` (one capsule as pyroki builds it, for comparison). Every fit contains every
  mesh vertex, so it contains the mesh. ``margin`` (m) grows every shape (primitives included): radii
  and half-extents by ``margin`` and cylinder ends by ``margin``, so a shape contains everything
  within ``margin`` of the original geometry.
* **Pairs**: adjacent links (same rigid group or joined by one movable joint) are excluded by the
  Robot; an SRDF's ``<disable_collisions link1= link2= .../>`` entries are excluded too (entries
  naming links without collision geometry have nothing to disable and are skipped; entries naming
  links that are not in the URDF are errors).

``package://PKG/REST`` resolves to ``DIR/PKG/REST`` for each of ``package_dirs`` in turn (or
``DIR/REST`` if ``DIR`` is itself named ``PKG``), then to ``PKG/REST`` searched upwards from the
URDF's own directory; ``REST`` may not leave the package directory (``package://p/../../x`` is
refused). ``file://`` URIs and absolute paths are used as given, other paths are relative to the
URDF's directory.

**Refused at load**, with the file, the element and the value: malformed XML, duplicate link or
joint names, a missing mesh file, non-finite numbers anywhere in an origin, axis, limit or
geometry, radii and box sizes <= 0, a mesh scale of 0 (a negative one mirrors the mesh), a
``<cylinder>`` length <= 0 (a ``<capsule>`` of length 0 is a ball), a velocity limit < 0, a
revolute joint without ``lower`` and ``upper``, lengths, positions, angles and velocities beyond
the bounds of :mod:`jaxcollide.kinematics` (``MAX_LENGTH`` = 1e4 m, ``MAX_ANGLE`` = 1e4 rad,
``MAX_VELOCITY`` = 1e4 per second; a mesh in millimetres needs its ``scale``), a mesh whose
vertices all lie at one point, and a robot that would check more than ``MAX_SHAPE_PAIRS`` =
100,000 shape pairs (the message gives the count; an SRDF can disable pairs). The limits of a
joint frozen by ``fixed_joints`` are not looked at.

:func:`load_urdf` returns the robot together with the per-mesh fit report (volumes against each
mesh's convex hull). ``jaxcollide fit`` (:mod:`jaxcollide.cli.fit`) writes the imported model as a
TOML model file (:func:`jaxcollide.model_file.save_robot`) for inspection and editing.
"""

from __future__ import annotations

import math
import os
import posixpath
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jaxcollide.fitting import MeshFit, fit_mesh
from jaxcollide.kinematics import (
    MAX_ANGLE,
    MAX_LENGTH,
    MAX_SHAPE_PAIRS,
    MAX_VELOCITY,
    Joint,
    Kinematics,
    count_shape_pairs,
)
from jaxcollide.robot import Body, Robot, make_shape

__all__ = [
    "UrdfImport",
    "from_urdf",
    "load_urdf",
    "read_srdf",
    "resolve_uri",
    "urdf_kinematics",
]

_SUPPORTED = ("revolute", "continuous", "prismatic", "fixed")
_GEOMETRY_TAGS = ("box", "cylinder", "sphere", "mesh", "capsule")
# Mesh fits are deterministic and take ~0.1-1 s each: reuse them within a process (keyed by the
# resolved mesh file, scale, placement and fit options; a changed file on disk is not noticed).
_FIT_CACHE: dict[tuple, MeshFit] = {}


@dataclass(frozen=True)
class UrdfImport:
    """What :func:`load_urdf` returns.

    Attributes:
      robot: the :class:`~jaxcollide.robot.Robot`.
      fits: ``{"link/collision_index": MeshFit}`` for every mesh that was replaced by a fit.
      disabled: the SRDF's ``(link1, link2, reason)`` entries that were applied.
      source: the URDF path.
    """

    robot: Robot
    fits: dict[str, MeshFit] = field(default_factory=dict)
    disabled: list[tuple[str, str, str]] = field(default_factory=list)
    source: str = ""


def resolve_uri(uri: str, urdf_dir: str | os.PathLike, package_dirs=()) -> Path:
    """Resolve a URDF mesh filename to an existing path; ValueError listing the tried places."""
    tried: list[Path] = []
    if uri.startswith("package://"):
        rest = uri[len("package://") :]
        pkg, _, sub = rest.partition("/")
        if pkg in ("", ".", "..") or not sub:
            raise ValueError(f"mesh {uri!r}: expected package://PACKAGE/PATH")
        # The path stays inside the package directory (symbolic links inside it are followed).
        norm = posixpath.normpath(sub.replace(os.sep, "/"))
        if norm == ".." or norm.startswith(("../", "/")):
            raise ValueError(f"mesh {uri!r}: the path leaves the package directory of {pkg!r}")
        sub = norm
        for d in [Path(p) for p in package_dirs]:
            tried.append(d / pkg / sub)
            if d.name == pkg:
                tried.append(d / sub)
        up = Path(urdf_dir).resolve()
        for parent in [up, *up.parents]:
            tried.append(parent / pkg / sub)
            if parent.name == pkg:
                tried.append(parent / sub)
    elif uri.startswith("file://"):
        tried.append(Path(uri[len("file://") :]))
    else:
        p = Path(uri)
        tried.append(p if p.is_absolute() else Path(urdf_dir) / p)
    for p in tried:
        if p.is_file():
            return p
    shown = ", ".join(str(p) for p in tried[:4]) + (" ..." if len(tried) > 4 else "")
    raise ValueError(f"mesh {uri!r} not found (tried {shown}; pass package_dirs for package://)")


def read_srdf(path: str | os.PathLike) -> list[tuple[str, str, str]]:
    """The ``(link1, link2, reason)`` of every ``<disable_collisions>`` in an SRDF file."""
    try:
        root = ET.parse(os.fspath(path)).getroot()
    except FileNotFoundError:
        raise ValueError(f"{path}: SRDF file not found") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not an SRDF file") from None
    except OSError as err:
        raise ValueError(f"{path}: cannot read SRDF ({err.strerror or err})") from None
    except (ET.ParseError, RecursionError, UnicodeError) as err:
        raise ValueError(f"{path}: malformed SRDF ({type(err).__name__}: {err})") from None
    out = []
    for k, el in enumerate(root.iter("disable_collisions")):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise ValueError(f"{path}: disable_collisions #{k}: needs link1 and link2 attributes")
        out.append((a, b, el.get("reason", "")))
    return out


def _motion(joint_type: str, axis: np.ndarray, value: float) -> np.ndarray:
    T = np.eye(4)
    if joint_type in ("revolute", "continuous"):
        u = axis / np.linalg.norm(axis)
        K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        T[:3, :3] = np.eye(3) + math.sin(value) * K + (1 - math.cos(value)) * (K @ K)
    elif joint_type == "prismatic":
        T[:3, 3] = value * axis / np.linalg.norm(axis)
    return T


def _xml_collisions(root: ET.Element) -> dict[str, list[str | None]]:
    """Per link, the tag of the geometry of each <collision>, in file order."""
    out: dict[str, list[str | None]] = {}
    for link in root.findall("link"):
        tags = []
        for c in link.findall("collision"):
            g = c.find("geometry")
            tags.append(g[0].tag if g is not None and len(g) else None)
        out[link.get("name", "")] = tags
    return out


def _element(el: ET.Element, attr: str) -> str:
    """``<tag attr="value">`` for a message (the value cut to a readable length)."""
    v = el.get(attr, "")
    v = v if len(v) <= 40 else v[:37] + "..."
    return f'<{el.tag} {attr}="{v}">'


def _numbers(path, where, el, attr, count, limit, *, positive=False, required=False):
    """The ``count`` numbers of attribute ``attr`` of ``el`` (``count`` may be a tuple of allowed
    counts), each finite, within ``±limit`` and > 0 when ``positive``; None when absent."""
    text = el.get(attr)
    if text is None:
        if required:
            raise ValueError(f"{path}: {where}: <{el.tag}> needs the attribute {attr!r}")
        return None
    counts = count if isinstance(count, tuple) else (count,)
    try:
        vals = [float(t) for t in text.split()]
    except ValueError:
        vals = None
    if vals is None or len(vals) not in counts:
        n = " or ".join(map(str, counts))
        raise ValueError(f"{path}: {where}: {_element(el, attr)}: expected {n} number(s)")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{path}: {where}: {_element(el, attr)}: not a finite number")
    if positive and not all(v > 0 for v in vals):
        raise ValueError(f"{path}: {where}: {_element(el, attr)}: must be > 0")
    if any(abs(v) > limit for v in vals):
        raise ValueError(
            f"{path}: {where}: {_element(el, attr)}: beyond the largest allowed magnitude {limit:g}"
        )
    return vals


def _check_origin(path, where, parent):
    o = parent.find("origin")
    if o is not None:
        _numbers(path, where, o, "xyz", 3, MAX_LENGTH)
        _numbers(path, where, o, "rpy", 3, MAX_ANGLE)


def _check_xml(path: str, root: ET.Element, fixed=()) -> None:
    """Refuse, naming the file, the element and the value, what yourdfpy would accept silently:
    duplicate names, and numbers that are not finite, not positive where a size must be, or
    beyond the bounds of :mod:`jaxcollide.kinematics`. The limits of the joints in ``fixed``
    (frozen by the caller) are not looked at."""
    seen: dict[str, set[str]] = {"link": set(), "joint": set()}
    for tag in ("link", "joint"):
        for el in root.findall(tag):
            name = el.get("name")
            if not name:
                raise ValueError(f"{path}: a <{tag}> without a name")
            if name in seen[tag]:
                raise ValueError(f"{path}: duplicate {tag} name {name!r}")
            seen[tag].add(name)
    for link in root.findall("link"):
        for k, c in enumerate(link.findall("collision")):
            where = f"link {link.get('name')!r}, collision {k}"
            _check_origin(path, where, c)
            g = c.find("geometry")
            shape = g[0] if g is not None and len(g) else None
            if shape is None:
                continue  # reported by the caller
            if shape.tag == "box":
                _numbers(path, where, shape, "size", 3, MAX_LENGTH, positive=True, required=True)
            elif shape.tag in ("cylinder", "capsule", "sphere"):
                _numbers(path, where, shape, "radius", 1, MAX_LENGTH, positive=True, required=True)
                if shape.tag != "sphere":
                    (length,) = _numbers(path, where, shape, "length", 1, MAX_LENGTH, required=True)
                    # A capsule of length 0 is a ball; a cylinder needs a height.
                    if length < 0 or (length == 0 and shape.tag == "cylinder"):
                        raise ValueError(
                            f"{path}: {where}: {_element(shape, 'length')}: must be > 0"
                            + (" (use a <sphere>)" if shape.tag == "cylinder" else "")
                        )
            elif shape.tag == "mesh":
                if not shape.get("filename"):
                    raise ValueError(f"{path}: {where}: <mesh> needs a filename")
                scale = _numbers(path, where, shape, "scale", (1, 3), math.inf)
                # A negative factor mirrors the mesh (a left arm from a right one); zero flattens.
                if scale is not None and not all(scale):
                    raise ValueError(
                        f"{path}: {where}: {_element(shape, 'scale')}: a scale factor of 0 "
                        "flattens the mesh"
                    )
    for j in root.findall("joint"):
        where = f"joint {j.get('name')!r}"
        _check_origin(path, where, j)
        axis = j.find("axis")
        if axis is not None:
            _numbers(path, where, axis, "xyz", 3, MAX_LENGTH)
        lim = j.find("limit")
        if j.get("name") in fixed:
            continue
        if j.get("type") == "revolute" and (
            lim is None or lim.get("lower") is None or lim.get("upper") is None
        ):
            raise ValueError(
                f"{path}: {where}: a revolute joint needs <limit lower=... upper=...> (a joint "
                'without limits is type="continuous")'
            )
        if lim is not None and j.get("type") != "fixed":  # a fixed joint's limits mean nothing
            span = MAX_LENGTH if j.get("type") == "prismatic" else MAX_ANGLE
            _numbers(path, where, lim, "lower", 1, span)
            _numbers(path, where, lim, "upper", 1, span)
            if _numbers(path, where, lim, "velocity", 1, MAX_VELOCITY) is not None:
                if float(lim.get("velocity")) < 0:
                    raise ValueError(
                        f"{path}: {where}: {_element(lim, 'velocity')}: a velocity limit must be "
                        ">= 0 (0 or no attribute: unknown)"
                    )


def _parse(path: str, fixed=()):
    """Strict XML check + yourdfpy parse. <capsule> (not known to yourdfpy) is fed to it as a cylinder
    of the same radius/length and restored from the XML afterwards."""
    try:
        return _parse_checked(path, fixed)
    except RecursionError:
        raise ValueError(f"{path}: malformed URDF (elements nested too deeply)") from None


def _parse_checked(path: str, fixed):
    import yourdfpy

    try:
        tree = ET.parse(path)
    except FileNotFoundError:
        raise ValueError(f"{path}: URDF file not found") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not a URDF file") from None
    except ET.ParseError as err:
        raise ValueError(f"{path}: malformed URDF (XML error: {err})") from None
    except OSError as err:
        raise ValueError(f"{path}: cannot read URDF ({err.strerror or err})") from None
    except UnicodeError as err:
        raise ValueError(f"{path}: malformed URDF ({type(err).__name__}: {err})") from None
    root = tree.getroot()
    if root.tag != "robot":
        raise ValueError(f"{path}: malformed URDF (root element is <{root.tag}>, expected <robot>)")
    _check_xml(path, root, fixed)
    if root.get("name") is None:  # required by yourdfpy, unused here (the robot is named by path)
        root.set("name", Path(path).stem)
    geoms = _xml_collisions(root)
    for link, gs in geoms.items():
        for k, g in enumerate(gs):
            if g is None:
                raise ValueError(f"{path}: link {link!r}, collision {k}: no <geometry> element")
            if g not in _GEOMETRY_TAGS:
                raise ValueError(
                    f"{path}: link {link!r}, collision {k}: unsupported geometry <{g}>"
                )
    for el in root.iter("capsule"):
        el.tag = "cylinder"
    for el in root.iter("joint"):
        t = el.get("type")
        if el.find("parent") is not None and t not in _SUPPORTED:
            kind = "unknown" if t not in ("floating", "planar") else "unsupported"
            raise ValueError(
                f"{path}: joint {el.get('name')!r}: {kind} joint type {t!r} "
                f"(supported: {', '.join(_SUPPORTED)})"
            )
    import io

    try:
        urdf = yourdfpy.URDF.load(
            io.BytesIO(ET.tostring(root)),
            build_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )
    except Exception as err:  # yourdfpy raises ValueError/AttributeError/... on bad elements
        raise ValueError(f"{path}: malformed URDF ({type(err).__name__}: {err})") from None
    return urdf.robot, geoms


def _frame(link: str) -> str:
    # "world" is the Robot's inertial frame; a URDF link of that name gets another frame name.
    return "world_urdf" if link == "world" else link


def _kinematics(path: str, robot_xml, mimic: str, fixed_joints) -> Kinematics:
    if mimic not in ("error", "independent"):
        raise ValueError(f"mimic: expected 'error' or 'independent', got {mimic!r}")
    fixed_joints = dict(fixed_joints or {})
    link_names = [link.name for link in robot_xml.links]
    if not robot_xml.links:
        raise ValueError(f"{path}: URDF has no links")
    for j in robot_xml.joints:
        for end in (j.parent, j.child):
            if end not in link_names:
                raise ValueError(f"{path}: joint {j.name!r}: unknown link {end!r}")
    children = {j.child for j in robot_xml.joints}
    roots = [n for n in link_names if n not in children]
    if len(roots) != 1:
        # No root: every link is some joint's child, so the joints form a loop.
        what = "a loop (every link is a joint's child)" if not roots else f"several roots {roots}"
        raise ValueError(f"{path}: the link tree has {what}")
    joints = []
    for j in robot_xml.joints:
        where = f"joint {j.name!r}"
        if j.mimic is not None and mimic == "error" and j.name not in fixed_joints:
            raise ValueError(
                f"{path}: {where} mimics {j.mimic.joint!r}: mimic joints are not supported; pass "
                f"mimic='independent' (its own entry in q, as pinocchio does by default) or "
                f"fixed_joints={{{j.name!r}: value}}"
            )
        origin = np.eye(4) if j.origin is None else np.asarray(j.origin, np.float64)
        axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, np.float64)
        jtype = j.type
        lower, upper, velocity = -math.inf, math.inf, math.inf
        if j.limit is not None:
            if jtype in ("revolute", "prismatic"):
                lower = -math.inf if j.limit.lower is None else float(j.limit.lower)
                upper = math.inf if j.limit.upper is None else float(j.limit.upper)
            # >= 0 (checked in the XML); 0, as many exporters write it, or absent: unknown.
            if j.limit.velocity is not None and float(j.limit.velocity) > 0:
                velocity = float(j.limit.velocity)
        if j.name in fixed_joints:
            if jtype == "fixed":
                raise ValueError(f"fixed_joints: joint {j.name!r} is already fixed")
            origin = origin @ _motion(jtype, axis, float(fixed_joints.pop(j.name)))
            jtype = "fixed"
        try:
            if jtype == "fixed":
                joints.append(Joint(j.name, "fixed", _frame(j.parent), _frame(j.child), origin))
            else:
                joints.append(
                    Joint(
                        j.name,
                        jtype,
                        _frame(j.parent),
                        _frame(j.child),
                        origin,
                        axis,
                        0.0,
                        lower,
                        upper,
                        velocity,
                    )
                )
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
    if fixed_joints:
        raise ValueError(f"fixed_joints: unknown joints {sorted(fixed_joints)}")
    try:
        kin = Kinematics(joints, base=_frame(roots[0]))
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None

    return kin


def urdf_kinematics(
    path: str | os.PathLike, mimic: str = "error", fixed_joints: dict[str, float] | None = None
) -> Kinematics:
    """Only the kinematic tree of a URDF (no meshes loaded); same rules as :func:`from_urdf`.

    Frame names are the link names (a link called ``"world"`` becomes frame ``"world_urdf"``: the
    name ``"world"`` is reserved for the inertial frame)."""
    path = os.fspath(path)
    robot_xml, _ = _parse(path, tuple(fixed_joints or ()))
    return _kinematics(path, robot_xml, mimic, fixed_joints)


def load_urdf(
    path: str | os.PathLike,
    srdf: str | os.PathLike | None = None,
    package_dirs=(),
    mesh_fit: str = "cylinder",
    margin: float = 0.0,
    segments: int = 3,
    mimic: str = "error",
    fixed_joints: dict[str, float] | None = None,
) -> UrdfImport:
    """Import a URDF (see the module docstring); returns the robot and the mesh-fit report."""
    path = os.fspath(path)
    if isinstance(package_dirs, (str, os.PathLike)):
        package_dirs = (package_dirs,)
    margin = float(margin)
    if not math.isfinite(margin) or margin < 0:
        raise ValueError(f"margin: must be a finite number >= 0, got {margin!r}")
    robot_xml, xml_geoms = _parse(path, tuple(fixed_joints or ()))
    kin = _kinematics(path, robot_xml, mimic, fixed_joints)
    link_names = [link.name for link in robot_xml.links]
    urdf_dir = os.path.dirname(os.path.abspath(path))

    # --- bodies -------------------------------------------------------------------------------
    bodies = []
    fits: dict[str, MeshFit] = {}
    for link in robot_xml.links:
        shapes = []
        for k, c in enumerate(link.collisions):
            where = f"link {link.name!r}, collision {k}"
            T = np.eye(4) if c.origin is None else np.asarray(c.origin, np.float64)
            R, t = T[:3, :3], T[:3, 3]
            g = c.geometry
            tag = xml_geoms[link.name][k]
            try:
                if tag in ("cylinder", "capsule"):
                    r, L = float(g.cylinder.radius), float(g.cylinder.length)
                    half = 0.5 * L + (margin if tag == "cylinder" else 0.0)
                    if half <= 0:  # a capsule of length 0 is a ball (a cylinder has L > 0)
                        shapes.append(make_shape("sphere", center=t, radius=r + margin))
                        continue
                    p0, p1 = t - half * R[:, 2], t + half * R[:, 2]
                    shapes.append(make_shape(tag, p0=p0, p1=p1, radius=r + margin))
                elif tag == "sphere":
                    shapes.append(
                        make_shape("sphere", center=t, radius=float(g.sphere.radius) + margin)
                    )
                elif tag == "box":
                    he = 0.5 * np.asarray(g.box.size, np.float64) + margin
                    shapes.append(make_shape("box", center=t, rotation=R, half_extents=he))
                else:
                    mesh_path = resolve_uri(g.mesh.filename, urdf_dir, package_dirs)
                    key = (str(mesh_path.resolve()), repr(g.mesh.scale), T.tobytes(), mesh_fit,
                           margin, segments)  # fmt: skip
                    mf = _FIT_CACHE.get(key)
                    if mf is None:
                        V = _mesh_vertices(mesh_path, g.mesh.scale) @ R.T + t
                        mf = fit_mesh(V, kind=mesh_fit, margin=margin, segments=segments)
                        _FIT_CACHE[key] = mf
                    fits[f"{link.name}/{k}"] = mf
                    shapes.extend(mf.shapes)
            except ValueError as err:
                raise ValueError(f"{path}: {where}: {err}") from None
        if shapes:
            bodies.append(Body(link.name, _frame(link.name), tuple(shapes)))
    if not bodies:
        raise ValueError(f"{path}: no link has collision geometry")

    # --- pairs --------------------------------------------------------------------------------
    disabled: list[tuple[str, str, str]] = []
    exclude = []
    body_index = {b.name: i for i, b in enumerate(bodies)}
    if srdf is not None:
        for a, b, reason in read_srdf(srdf):
            for n in (a, b):
                if n not in link_names:
                    raise ValueError(f"{srdf}: disable_collisions names unknown link {n!r}")
            disabled.append((a, b, reason))
            if a in body_index and b in body_index and a != b:
                exclude.append((a, b))
    n_pairs = count_shape_pairs(
        kin,
        [b.frame for b in bodies],
        [len(b.shapes) for b in bodies],
        [(body_index[a], body_index[b]) for a, b in exclude],
    )
    if n_pairs > MAX_SHAPE_PAIRS:
        raise ValueError(
            f"{path}: {len(bodies)} links with collision geometry give {n_pairs:,} checked shape "
            f"pairs, more than the limit of {MAX_SHAPE_PAIRS:,} "
            "(jaxcollide.kinematics.MAX_SHAPE_PAIRS); disable pairs with an SRDF"
        )
    name = Path(path).stem
    robot = Robot(kin, bodies, exclude=exclude, name=name)
    return UrdfImport(robot, fits, disabled, path)


def _mesh_vertices(mesh_path: Path, scale: Any) -> np.ndarray:
    import trimesh

    try:
        mesh = trimesh.load(mesh_path, force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ValueError(f"cannot load mesh {mesh_path} ({type(err).__name__}: {err})") from None
    V = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise ValueError(f"mesh {mesh_path} has no vertices")
    if scale is not None:
        V = V * np.broadcast_to(np.asarray(scale, np.float64), (3,))
    if not np.all(np.isfinite(V)):
        raise ValueError(f"mesh {mesh_path}: vertices are not finite")
    if np.max(np.abs(V)) > MAX_LENGTH:
        raise ValueError(
            f"mesh {mesh_path} (scale {scale}): vertices reach {np.max(np.abs(V)):.3g} m, beyond "
            f'{MAX_LENGTH:g} m (a mesh in millimetres needs scale="0.001 0.001 0.001")'
        )
    if not np.ptp(V, axis=0).max() > 0:
        raise ValueError(f"mesh {mesh_path} (scale {scale}): every vertex is at one point")
    return V


def from_urdf(
    path: str | os.PathLike,
    srdf: str | os.PathLike | None = None,
    package_dirs=(),
    mesh_fit: str = "cylinder",
    margin: float = 0.0,
    segments: int = 3,
    mimic: str = "error",
    fixed_joints: dict[str, float] | None = None,
) -> Robot:
    """A :class:`~jaxcollide.robot.Robot` from a URDF (and optionally an SRDF).

    Args:
      path: the ``.urdf`` file.
      srdf: optional SRDF whose ``disable_collisions`` pairs are not checked.
      package_dirs: directories that ``package://`` URIs resolve against.
      mesh_fit: ``"cylinder"`` (default), ``"capsule"``, ``"cylinders"`` or ``"pyroki_capsule"``.
      margin: safety margin in metres added around every collision shape (default 0).
      segments: pieces per mesh for ``mesh_fit="cylinders"``.
      mimic: ``"error"`` (default) or ``"independent"``; fixed_joints: ``{joint: value}`` to freeze.

    Body names are the URDF link names; ``q`` follows the URDF's order of movable joints.

    Example:
      >>> robot = from_urdf("panda.urdf", srdf="panda.srdf", package_dirs=["share"],
      ...                   mimic="independent")  # doctest: +SKIP
    """
    return load_urdf(
        path, srdf, package_dirs, mesh_fit, margin, segments, mimic, fixed_joints
    ).robot
