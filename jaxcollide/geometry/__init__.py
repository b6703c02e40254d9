"""Convex primitives and their exact signed distances."""

from jaxcollide.geometry.distance import (
    ClosestPoints,
    closest_points,
    intersects,
    signed_distance,
)
from jaxcollide.geometry.shapes import Box, Capsule, Cylinder, Shape, Sphere

__all__ = [
    "Box",
    "Capsule",
    "ClosestPoints",
    "Cylinder",
    "Shape",
    "Sphere",
    "closest_points",
    "intersects",
    "signed_distance",
]
