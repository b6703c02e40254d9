"""Pictures: a robot's collision shapes in 3-D, clearance over time, and self-collision maps.

* :mod:`jaxcollide.plot.robot`: :func:`plot_robot` (the robot at one configuration, a highlighted
  pair and a zoom on it), :func:`draw_bodies`, :func:`shape_meshes`.
* :mod:`jaxcollide.plot.clearance`: :func:`plot_clearance` (distances along a trajectory with the
  threshold and the abort step), :func:`plot_trajectory` (a planned trajectory).
* :mod:`jaxcollide.plot.maps`: :func:`plot_joint_slice` and :func:`plot_workspace`.

Matplotlib is an optional dependency (the ``plot`` extra), imported on the first picture with the
non-interactive ``Agg`` backend unless a backend was already chosen (:mod:`jaxcollide.plot.backend`).
Lengths in metres.
"""

from jaxcollide.plot.clearance import plot_clearance, plot_trajectory
from jaxcollide.plot.maps import plot_joint_slice, plot_workspace
from jaxcollide.plot.robot import (
    approximate_closest_points,
    draw_bodies,
    plot_robot,
    set_axes_equal,
    shape_meshes,
)

__all__ = [
    "approximate_closest_points",
    "draw_bodies",
    "plot_clearance",
    "plot_joint_slice",
    "plot_robot",
    "plot_trajectory",
    "plot_workspace",
    "set_axes_equal",
    "shape_meshes",
]
