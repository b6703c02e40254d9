"""jaxcollide: batched, differentiable self-collision checking of robot manipulators in JAX.

Conventions, stated once: lengths in metres, angles in radians; a signed distance is positive for
clearance and negative for penetration depth; a rotation matrix maps local to world coordinates.
"""

from jaxcollide._xla import configure_xla_flags

configure_xla_flags()

from jaxcollide.geometry import Box, Capsule, Cylinder, Shape, Sphere  # noqa: E402

__version__ = "0.1.0"

__all__ = ["Box", "Capsule", "Cylinder", "Shape", "Sphere", "__version__"]
