"""Convex primitives and their exact signed distances."""

from jaxcollide.geometry.shapes import Box, Capsule, Cylinder, Shape, Sphere

__all__ = ["Box", "Capsule", "Cylinder", "Shape", "Sphere"]
