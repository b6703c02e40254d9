"""The joint-slice map the viewer shows beside the robot, and the map's coordinates.

A :func:`jaxcollide.joint_slice` of two joints (the others held at the current configuration) is
drawn as an image: joint ``a`` from left to right, joint ``b`` from bottom to top. Cells in
collision are dark red, cells where the monitor would abort (``abort_margin < 0``) orange, and free
cells lighter with clearance. :meth:`SliceMap.joints_at` turns a point of the image into the two
joint values, :meth:`SliceMap.position_of` the other way.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxcollide.maps import JointSlice, joint_slice

# Cell colours (RGB 0-255).
COLLISION = (150, 20, 25)
ABORT = (250, 150, 40)
NEAR = (120, 160, 215)  # free, at the threshold
FAR = (240, 245, 252)  # free, FAR_DISTANCE or more above the threshold
FAR_DISTANCE = 0.5  # metres


class SliceMap(NamedTuple):
    """A joint slice and its picture.

    slice: the :class:`~jaxcollide.maps.JointSlice`. image: ``(n_b, n_a, 3)`` uint8, row 0 at the
    top (joint b's upper end). joints: the two 0-based joint indices ``(a, b)``.
    """

    slice: JointSlice
    image: np.ndarray
    joints: tuple[int, int]

    def joints_at(self, u: float, v: float) -> tuple[float, float]:
        """Joint values at image coordinates ``u`` (0 left .. 1 right) and ``v`` (0 bottom .. 1
        top), clamped to the swept ranges."""
        a, b = self.slice.axis0, self.slice.axis1
        u, v = float(np.clip(u, 0, 1)), float(np.clip(v, 0, 1))
        return a[0] + u * (a[-1] - a[0]), b[0] + v * (b[-1] - b[0])

    def position_of(self, qa: float, qb: float) -> tuple[float, float]:
        """Image coordinates ``(u, v)`` of the joint values (outside [0, 1] when outside the
        swept ranges)."""
        a, b = self.slice.axis0, self.slice.axis1
        return (qa - a[0]) / (a[-1] - a[0]), (qb - b[0]) / (b[-1] - b[0])


def slice_colors(m: JointSlice) -> np.ndarray:
    """``(n0, n1, 3)`` uint8 cell colours of a joint slice (see the module docstring)."""
    margin = np.asarray(m.abort_margin, np.float64)
    if not np.any(np.isfinite(margin)):  # no thresholds: colour by distance alone
        margin = np.asarray(m.min_distance, np.float64)
    t = np.clip(np.nan_to_num(margin, nan=0.0) / FAR_DISTANCE, 0.0, 1.0)[..., None]
    rgb = np.asarray(NEAR) + t * (np.asarray(FAR) - np.asarray(NEAR))
    rgb[~(margin > 0)] = ABORT
    rgb[np.asarray(m.in_collision, bool)] = COLLISION
    return np.round(rgb).astype(np.uint8)


def make_slice_map(robot, joints, q, res: int, thresholds, cell: int = 1) -> SliceMap:
    """The :class:`SliceMap` of ``joints`` (two 0-based indices) at ``q``, ``res`` x ``res`` cells,
    each drawn as ``cell`` x ``cell`` pixels. Exact distances (``method="exact"``)."""
    m = joint_slice(robot, joints, res=res, q=q, thresholds=thresholds)
    colors = slice_colors(m)  # [i (joint a), j (joint b)]
    image = np.ascontiguousarray(np.transpose(colors, (1, 0, 2))[::-1])  # rows: b, top first
    if cell > 1:
        image = np.repeat(np.repeat(image, cell, axis=0), cell, axis=1)
    return SliceMap(m, image, (int(joints[0]), int(joints[1])))
