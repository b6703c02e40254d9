"""Triangle meshes for the viewer: the collision shapes, and a URDF's own visual or collision meshes.

Shapes are tessellated from the surface grids of :func:`jaxcollide.plot.robot.shape_meshes` (the
same surfaces the matplotlib pictures draw), in the shape's own frame, so that moving a body is
only a change of its frame's pose. Lengths in metres.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxcollide.plot.robot import shape_meshes


class Mesh(NamedTuple):
    """A triangle mesh in a frame of the robot.

    vertices: ``(V, 3)`` float32, metres, in the frame. faces: ``(T, 3)`` uint32 vertex indices.
    T_frame_mesh: ``(4, 4)`` pose of the vertices in the frame (identity for the shapes).
    color: RGB 0-255 or None (the viewer's default).
    """

    vertices: np.ndarray
    faces: np.ndarray
    T_frame_mesh: np.ndarray
    color: tuple[int, int, int] | None = None


def grid_triangles(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(m*n, 3)`` and faces ``(2*(m-1)*(n-1), 3)`` of a surface grid ``(m, n, 3)``."""
    m, n, _ = grid.shape
    idx = np.arange(m * n).reshape(m, n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return grid.reshape(-1, 3), faces


def shape_mesh(shape) -> Mesh:
    """One triangle mesh of an unbatched shape (Cylinder, Capsule, Sphere or Box), in its frame."""
    verts, faces, offset = [], [], 0
    for grid in shape_meshes(shape):
        v, f = grid_triangles(np.asarray(grid, np.float64))
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return Mesh(
        np.concatenate(verts).astype(np.float32),
        np.concatenate(faces).astype(np.uint32),
        np.eye(4),
    )


def urdf_meshes(
    path: str | os.PathLike, kind: str = "visual", package_dirs=()
) -> dict[str, list[Mesh]]:
    """The URDF's ``<visual>`` (``kind="visual"``) or ``<collision>`` geometry, per link name.

    Meshes (``package://``, ``file://`` or relative paths, resolved as
    :func:`jaxcollide.urdf.resolve_uri` does) are loaded with trimesh and scaled; boxes, cylinders
    and spheres are tessellated. Each mesh is placed in its link's frame by its ``<origin>``.
    ValueError for an unknown ``kind``, a file that cannot be parsed or a mesh that cannot be read.
    """
    import trimesh
    import yourdfpy

    from jaxcollide.urdf import resolve_uri

    if kind not in ("visual", "collision"):
        raise ValueError(f"meshes: expected 'visual' or 'collision', got {kind!r}")
    path = Path(path)
    try:
        urdf = yourdfpy.URDF.load(
            str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
        )
    except Exception as err:  # yourdfpy raises many types on bad files
        raise ValueError(f"{path}: cannot read the URDF ({type(err).__name__}: {err})") from None
    out: dict[str, list[Mesh]] = {}
    for link in urdf.robot.links:
        items = link.visuals if kind == "visual" else link.collisions
        for item in items:
            g = item.geometry
            T = np.eye(4) if item.origin is None else np.asarray(item.origin, np.float64)
            color = None
            material = getattr(item, "material", None)
            rgba = getattr(getattr(material, "color", None), "rgba", None)
            if rgba is not None:
                color = tuple(round(255 * float(c)) for c in np.asarray(rgba)[:3])
            if g.mesh is not None:
                file = resolve_uri(g.mesh.filename, path.parent, package_dirs)
                try:
                    tm = trimesh.load(file, force="mesh")
                except Exception as err:  # trimesh raises many types for unreadable files
                    raise ValueError(
                        f"cannot load mesh {file} ({type(err).__name__}: {err})"
                    ) from None
                v = np.asarray(tm.vertices, np.float64)
                if g.mesh.scale is not None:
                    v = v * np.broadcast_to(np.asarray(g.mesh.scale, np.float64), (3,))
                f = np.asarray(tm.faces)
            elif g.box is not None:
                tm = trimesh.creation.box(extents=np.asarray(g.box.size, np.float64))
                v, f = tm.vertices, tm.faces
            elif g.cylinder is not None:
                tm = trimesh.creation.cylinder(radius=g.cylinder.radius, height=g.cylinder.length)
                v, f = tm.vertices, tm.faces
            elif g.sphere is not None:
                tm = trimesh.creation.icosphere(subdivisions=2, radius=g.sphere.radius)
                v, f = tm.vertices, tm.faces
            else:
                continue
            out.setdefault(link.name, []).append(
                Mesh(np.asarray(v, np.float32), np.asarray(f, np.uint32), T, color)
            )
    return out
