"""jaxcollide: batched, differentiable self-collision checking of robot manipulators in JAX.

Conventions, stated once: lengths in metres, angles in radians; a signed distance is positive for
clearance and negative for penetration depth; a rotation matrix maps local to world coordinates.
"""

from jaxcollide.xla import (
    configure_xla_flags,
    enable_compilation_cache,
    enable_default_cache,
    retain_freed_memory,
)

configure_xla_flags()
enable_default_cache()

from jaxcollide.check import (  # noqa: E402
    CollisionReport,
    below_threshold,
    min_distance,
    min_distance_and_grad,
    min_distance_chunked,
    self_collision,
)
from jaxcollide.collision_matrix import CollisionMatrix, collision_matrix  # noqa: E402
from jaxcollide.geometry import (  # noqa: E402
    Box,
    Capsule,
    ClosestPoints,
    Cylinder,
    Shape,
    Sphere,
    closest_points,
    intersects,
    signed_distance,
)
from jaxcollide.kinematics import Joint, Kinematics, fk, from_dh  # noqa: E402
from jaxcollide.maps import joint_slice, load_map, workspace_map  # noqa: E402
from jaxcollide.model_file import load_robot, save_robot  # noqa: E402
from jaxcollide.monitor import (  # noqa: E402
    Decision,
    Monitor,
    pair_thresholds,
    scalar_threshold,
)
from jaxcollide.robot import Body, Robot  # noqa: E402
from jaxcollide.urdf import from_urdf  # noqa: E402

__version__ = "0.1.0"


def __getattr__(name: str):
    # jc.view (the browser viewer, jaxcollide.viewer) is imported on first use.
    if name == "view":
        from jaxcollide.viewer import view

        return view
    raise AttributeError(f"module 'jaxcollide' has no attribute {name!r}")


__all__ = [
    "Body",
    "Box",
    "Capsule",
    "ClosestPoints",
    "CollisionMatrix",
    "CollisionReport",
    "Cylinder",
    "Decision",
    "Joint",
    "Kinematics",
    "Monitor",
    "Robot",
    "Shape",
    "Sphere",
    "__version__",
    "below_threshold",
    "closest_points",
    "collision_matrix",
    "enable_compilation_cache",
    "fk",
    "from_dh",
    "from_urdf",
    "intersects",
    "joint_slice",
    "load_map",
    "load_robot",
    "min_distance",
    "min_distance_and_grad",
    "min_distance_chunked",
    "pair_thresholds",
    "retain_freed_memory",
    "save_robot",
    "scalar_threshold",
    "self_collision",
    "signed_distance",
    "view",
    "workspace_map",
]
