"""Small synthetic robots shared by several test files.

Each builder is cached, so every test file of a pytest process gets the same Robot object and
so the same compiled programs (the jit caches are keyed on the robot).
"""

import functools
import math

import numpy as np

import jaxcollide as jc
from jaxcollide.kinematics import from_dh
from jaxcollide.robot import WORLD, Body, Robot


@functools.cache
def cylinder_arm() -> Robot:
    """Three cylinder links on a spatial chain and a world cylinder: the bound-first loop runs."""
    rows = [(0.2, 0.5, math.pi / 2), (0.0, 0.5, 0.0), (0.0, 0.4, -math.pi / 2)]
    kin = from_dh(rows, lower=[-3] * 3, upper=[3] * 3, velocity=[1] * 3)
    bodies = [Body("base", "O0", jc.Cylinder([0, 0, -0.3], [0, 0, 0], 0.12))]
    for i in range(1, 4):
        length = rows[i - 1][1]
        bodies.append(Body(f"link{i}", f"O{i}", jc.Cylinder([-length, 0, 0], [0, 0, 0], 0.06)))
    bodies.append(Body("post", WORLD, jc.Cylinder([0.5, 0.3, -0.3], [0.5, 0.3, 0.6], 0.1)))
    return Robot(kin, bodies, name="cylinder arm")


@functools.cache
def box_hand_arm() -> Robot:
    """Two cylinder links and a box hand: one cylinder-box pair (base, hand), whose enclosing
    capsules are a segment and a sphere (a box's bounding sphere)."""
    rows = [(0.2, 0.5, math.pi / 2), (0.0, 0.5, 0.0)]
    kin = from_dh(rows, lower=[-3] * 2, upper=[3] * 2, velocity=[1] * 2)
    bodies = [
        Body("base", "O0", jc.Cylinder([0, 0, -0.3], [0, 0, 0], 0.12)),
        Body("link1", "O1", jc.Cylinder([-0.5, 0, 0], [0, 0, 0], 0.06)),
        Body("hand", "O2", jc.Box([-0.1, 0, 0], np.eye(3), [0.05, 0.04, 0.03])),
    ]
    return Robot(kin, bodies, name="boxed")
