"""An interactive 3-D viewer in the browser: a robot's collision bodies, their clearances, the
closest pair and the monitor's decision, with one slider per joint (viser, the ``view`` extra).

    import jaxcollide as jc

    v = jc.view("paper", q=[-1.69, -0.19, -2.39, 1.59, 0.16, 0.1, 0.35], block=False)
    print(v.url)                   # open it; v.set_q(...) moves the robot; v.close() stops it
    v.export_html("scene.html")    # the same scene as one page that needs no server

* :mod:`jaxcollide.viewer.evaluate`: :class:`Evaluator` (compiled once, then one cached call per
  configuration) and the :class:`Snapshot` the page draws.
* :mod:`jaxcollide.viewer.server`: :class:`Viewer`, the viser server and its page.
* :mod:`jaxcollide.viewer.meshes`: shape tessellation and a URDF's visual or collision meshes.
* :mod:`jaxcollide.viewer.slice_map`: the joint-slice map beside the robot.
* :mod:`jaxcollide.viewer.trajectory`: the ``.npz`` of ``jaxcollide plan``, played back.
* :mod:`jaxcollide.viewer.browser`: headless Chromium over the DevTools protocol (screenshots, and
  the browser tests).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from jaxcollide.viewer.evaluate import Evaluator, Snapshot, clearance_color
from jaxcollide.viewer.meshes import Mesh, shape_mesh, urdf_meshes
from jaxcollide.viewer.trajectory import Trajectory, load_trajectory

__all__ = [
    "Evaluator",
    "Mesh",
    "Snapshot",
    "Trajectory",
    "Viewer",
    "clearance_color",
    "load_trajectory",
    "shape_mesh",
    "urdf_meshes",
    "view",
]


def __getattr__(name: str):
    if name == "Viewer":  # imports viser
        from jaxcollide.viewer.server import Viewer

        return Viewer
    raise AttributeError(f"module 'jaxcollide.viewer' has no attribute {name!r}")


def view(
    robot: Any,
    q: Sequence[float] | None = None,
    *,
    trajectory: Any = None,
    port: int = 8080,
    host: str = "127.0.0.1",
    control_period: float = 0.1,
    margin: float = 0.0,
    meshes: str | None = None,
    urdf: str | os.PathLike | None = None,
    package_dirs: Sequence[str] = (),
    map_joints: Sequence[int] | None = (0, 1),
    map_res: int = 48,
    block: bool = True,
):
    """Show ``robot`` at ``q`` in the browser, at ``http://host:port/``.

    Args:
      robot: a :class:`~jaxcollide.robot.Robot`, or what :func:`jaxcollide.load_robot` takes (a
        preset name, a ``.toml`` or a ``.urdf``).
      q: ``(dof,)`` joint values, radians (metres for prismatic joints); default zeros.
      trajectory: a :class:`Trajectory` or the path of a ``jaxcollide plan`` ``.npz`` to play.
      port, host: where to serve; port 0 picks a free one. A port in use is an OSError.
      control_period, margin: the monitor's control period (s) and extra margin (m).
      meshes: ``"visual"`` or ``"collision"``: draw the URDF's own meshes beside the collision
        bodies (needs ``urdf``, or ``robot`` given as a ``.urdf`` path; ``package_dirs`` resolve
        ``package://``).
      map_joints: the two 0-based joints of the joint-slice map (None: no map); map_res: its
        cells per side.
      block: serve until Ctrl-C (then return None), or return the running :class:`Viewer`.

    Raises:
      ValueError for bad input (wrong joint count, a malformed trajectory, meshes without a URDF),
      OSError when the port cannot be used.
    """
    from jaxcollide.model_file import load_robot
    from jaxcollide.viewer.server import Viewer

    if isinstance(robot, str | os.PathLike):
        name = os.fspath(robot)
        if urdf is None and name.lower().endswith(".urdf"):
            urdf = name
        robot = load_robot(name)
    if isinstance(trajectory, str | os.PathLike):
        trajectory = load_trajectory(trajectory, robot.dof)
    mesh_data = None
    if meshes is not None:
        if urdf is None:
            raise ValueError(f"meshes={meshes!r}: needs the URDF (urdf=...)")
        mesh_data = urdf_meshes(urdf, meshes, package_dirs)
    viewer = Viewer(
        robot,
        q,
        trajectory=trajectory,
        host=host,
        port=port,
        control_period=control_period,
        margin=margin,
        meshes=mesh_data,
        map_joints=map_joints,
        map_res=map_res,
    )
    if not block:
        return viewer
    print(f"jaxcollide view: {viewer.url} (Ctrl-C to stop)", flush=True)
    viewer.serve_forever()
    return None
