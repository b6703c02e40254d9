"""A robot's collision shapes in 3-D: surface meshes of every shape kind, and the robot at one
configuration with a highlighted pair and a zoom on it.

Drawing is done in NumPy on the host (these are pictures, not hot paths). Lengths in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxcollide.plot.backend import pyplot

# Colours: neutral bodies, the highlighted (closest) pair.
_BODY_COLOR = "#8da0cb"
_HIGHLIGHT_COLORS = ("#e41a1c", "#ff7f00")


def _orthonormal_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to ``axis`` and to each other."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def _cylinder_mesh(p0, p1, radius, n: int = 24):
    """Side surface and the two end discs of a flat-capped cylinder, as (X, Y, Z) grids."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    axis = d / np.linalg.norm(d)
    u, v = _orthonormal_frame(axis)
    t = np.linspace(0.0, 2.0 * np.pi, n)
    ring = np.cos(t)[:, None] * u + np.sin(t)[:, None] * v  # (n, 3)
    # Rows every ~5 cm along the axis, so that a zoomed view (axlim_clip drops every face with a
    # vertex outside the limits) still shows the part of a long boom inside it.
    s = np.linspace(0.0, 1.0, int(np.clip(np.linalg.norm(d) / 0.05, 1, 200)) + 1)
    side = p0 + s[None, :, None] * d + radius * ring[:, None, :]  # (n, rows, 3)
    rr = np.array([0.0, radius])
    caps = [c + rr[None, :, None] * ring[:, None, :] for c in (p0, p1)]
    return [side, *caps]


def _sphere_mesh(center, radius, n: int = 16):
    center = np.asarray(center, float)
    th, ph = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, 2 * n), indexing="ij")
    unit = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    return [center + radius * unit]


def _box_mesh(center, rotation, half_extents):
    center, R, h = (np.asarray(x, float) for x in (center, rotation, half_extents))
    grids = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        for sign in (-1.0, 1.0):
            a, b = np.meshgrid([-1.0, 1.0], [-1.0, 1.0], indexing="ij")
            local = np.zeros((2, 2, 3))
            local[..., i] = a * h[i]
            local[..., j] = b * h[j]
            local[..., k] = sign * h[k]
            grids.append(center + local @ R.T)
    return grids


def shape_meshes(shape: Any) -> list[np.ndarray]:
    """Surface grids ``(m, n, 3)`` (world coordinates) of one unbatched shape, for ``plot_surface``.

    Dispatches on ``shape.kind``: a capsule is drawn as its cylinder plus two end spheres.
    """
    kind = shape.kind
    if kind == "cylinder":
        return _cylinder_mesh(shape.p0, shape.p1, float(shape.radius))
    if kind == "capsule":
        r = float(shape.radius)
        return [
            *_cylinder_mesh(shape.p0, shape.p1, r),
            *_sphere_mesh(shape.p0, r),
            *_sphere_mesh(shape.p1, r),
        ]
    if kind == "sphere":
        return _sphere_mesh(shape.center, float(shape.radius))
    if kind == "box":
        return _box_mesh(shape.center, shape.rotation, shape.half_extents)
    raise ValueError(f"plot: unknown shape kind {kind!r}")


def _has_axlim_clip() -> bool:
    import matplotlib

    major, minor = (int(x) for x in matplotlib.__version__.split(".")[:2])
    return (major, minor) >= (3, 10)


def set_axes_equal(ax, points: np.ndarray, pad: float = 0.05) -> None:
    """Give a 3-D axis the same scale on x, y and z, framing ``points`` (``(n, 3)``)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) * (1.0 + pad)
    half = max(half, 1e-3)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def draw_bodies(
    bodies: Sequence[tuple[str, Sequence[Any]]],
    *,
    highlight: Sequence[str] = (),
    segment: tuple[np.ndarray, np.ndarray] | None = None,
    title: str | None = None,
    path: str | None = None,
    ax=None,
    label_all: bool = True,
    view: tuple[np.ndarray, float] | None = None,
):
    """Draw named bodies (each a list of world-frame shapes) on one 3-D axis with equal scaling.

    Args:
      bodies: ``[(name, [shape, ...]), ...]`` shapes already in world coordinates, unbatched.
      highlight: body names drawn in the highlight colours and labelled in bold.
      segment: optional ``(p_a, p_b)`` pair of world points (e.g. the closest points) drawn as a
        dashed line between the highlighted bodies.
      title: axis title. path: write the figure there as a PNG. ax: draw into an existing 3-D axis.
      label_all: label every body at its first shape's centre, not just the highlighted ones.
      view: optional ``(centre (3,), half_width)``: show only that cube (a zoom) instead of framing
        every body; bodies are drawn whole and clipped by the axis limits.

    Returns:
      the matplotlib Figure.
    """
    plt = pyplot()
    if ax is None:
        fig = plt.figure(figsize=(7, 7))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    highlight = list(highlight)
    # In a zoomed view, cut surfaces at the axis limits (matplotlib >= 3.10) instead of overflowing.
    clip = {"axlim_clip": True} if view is not None and _has_axlim_clip() else {}
    all_pts = []
    for name, shapes in bodies:
        hot = name in highlight
        color = _HIGHLIGHT_COLORS[highlight.index(name) % 2] if hot else _BODY_COLOR
        alpha = 0.9 if hot else 0.35
        for shape in shapes:
            for grid in shape_meshes(shape):
                ax.plot_surface(
                    grid[..., 0],
                    grid[..., 1],
                    grid[..., 2],
                    color=color,
                    alpha=alpha,
                    linewidth=0,
                    shade=True,
                    **clip,
                )
                all_pts.append(grid.reshape(-1, 3))
        c = np.mean(shape_meshes(shapes[0])[0].reshape(-1, 3), axis=0) if shapes else None
        if hot and segment is not None and highlight.index(name) < 2:
            c = np.asarray(segment[highlight.index(name)], float)  # label at the nearest point
        inside = hot or view is None or np.all(np.abs(c - np.asarray(view[0])) <= view[1])
        if shapes and (label_all or hot) and inside:
            ax.text(
                *c,
                f"  {name}",
                fontsize=10 if hot else 7,
                fontweight="bold" if hot else "normal",
                color="black",
            )
    if segment is not None:
        a, b = (np.asarray(p, float) for p in segment)
        ax.plot(*np.stack([a, b]).T, "k--", linewidth=1.5)
        all_pts.append(np.stack([a, b]))
    if view is not None:
        centre, half = np.asarray(view[0], float), float(view[1])
        set_axes_equal(ax, np.stack([centre - half, centre + half]), pad=0.0)
    elif all_pts:
        set_axes_equal(ax, np.concatenate(all_pts))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    if title:
        ax.set_title(title, fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def _host_shape(shape):
    """A world shape with NumPy float64 fields (unbatched), for drawing."""
    fields = tuple(np.asarray(getattr(shape, f), float) for f in shape._fields)
    return type(shape).tree_unflatten(None, fields)


def _surface_points(shape) -> np.ndarray:
    return np.concatenate([g.reshape(-1, 3) for g in shape_meshes(shape)])


def approximate_closest_points(shapes_a, shapes_b) -> tuple[np.ndarray, np.ndarray]:
    """The nearest pair among points sampled on two bodies' surfaces (for drawing only: the exact
    distance comes from the kernels, this only places the dashed line)."""
    pa = np.concatenate([_surface_points(s) for s in shapes_a])
    pb = np.concatenate([_surface_points(s) for s in shapes_b])
    d2 = np.sum((pa[:, None, :] - pb[None, :, :]) ** 2, axis=-1)
    i, j = np.unravel_index(np.argmin(d2), d2.shape)
    return pa[i], pb[j]


def plot_robot(
    robot,
    q,
    base_pose=None,
    *,
    highlight: tuple[str, str] | None = None,
    title: str | None = None,
    path: str | None = None,
    ax=None,
    zoom: float = 1.0,
):
    """Draw a robot's collision shapes at one configuration, optionally highlighting a body pair.

    Args:
      robot: a :class:`jaxcollide.robot.Robot`.
      q: ``(dof,)`` joint values (radians / metres). base_pose: as for ``Robot.fk``.
      highlight: ``(name_a, name_b)`` drawn in red/orange, labelled, and joined by a dashed line
        between (approximate, sampled) nearest surface points.
      title, path, ax: as in :func:`draw_bodies`.
      zoom: with ``highlight`` and no ``ax``: add a second panel showing a cube of this half-width
        (metres, at least 0.75 x the pair's gap) around the pair's nearest points; 0 = no zoom.

    Returns:
      the matplotlib Figure.
    """
    world = robot.world_shapes(np.asarray(q, np.float64), base_pose)
    bodies = [
        (name, [_host_shape(s) for s in shapes])
        for name, shapes in zip(robot.body_names, world, strict=True)
    ]
    segment = None
    if highlight is not None:
        for name in highlight:
            robot.body_index(name)  # ValueError naming an unknown body
        shapes = dict(bodies)
        segment = approximate_closest_points(shapes[highlight[0]], shapes[highlight[1]])
    if ax is not None or segment is None or not zoom:
        return draw_bodies(
            bodies, highlight=highlight or (), segment=segment, title=title, path=path, ax=ax
        )
    # Two panels: the whole arm, and a zoom on the highlighted pair (same scale on all axes).
    plt = pyplot()
    fig = plt.figure(figsize=(13, 6.5))
    ax_full = fig.add_subplot(1, 2, 1, projection="3d")
    ax_zoom = fig.add_subplot(1, 2, 2, projection="3d")
    draw_bodies(bodies, highlight=highlight, segment=segment, title=title, ax=ax_full)
    mid = 0.5 * (segment[0] + segment[1])
    half = max(zoom, 0.75 * float(np.linalg.norm(segment[1] - segment[0])))
    draw_bodies(
        bodies,
        highlight=highlight,
        segment=segment,
        title=f"zoom: {half:g} m around the closest points of {highlight[0]}-{highlight[1]}",
        ax=ax_zoom,
        view=(mid, half),
    )
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig
