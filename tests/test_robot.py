"""Robot: pair filter, lookups, world obstacles, the Python builder, pytree behaviour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollide import Box, Capsule, Cylinder, Sphere
from jaxcollide.kinematics import Joint, Kinematics, from_dh
from jaxcollide.robot import WORLD, Body, Robot


def test_paper_pairs(paper):
    names = [f"L{i}" for i in range(9)]
    assert paper.body_names == tuple(names)
    consecutive = {(names[i], names[i + 1]) for i in range(8)}
    excluded = consecutive | {("L0", "L2"), ("L1", "L3"), ("L2", "L4")}
    expected = tuple(
        (a, b) for i, a in enumerate(names) for b in names[i + 1 :] if (a, b) not in excluded
    )
    assert paper.pair_names == expected
    assert len(paper.pairs) == 25 and paper.n_shape_pairs == 37
    assert set(paper.excluded) == excluded
    assert paper.pairs.shape == (25, 2) and np.all(paper.pairs[:, 0] < paper.pairs[:, 1])
    assert [paper.body_names[i] for i in paper.pairs[0]] == list(paper.pair_names[0])
    assert paper.dof == 7 and paper.joint_names == tuple(f"q{i}" for i in range(1, 8))
    np.testing.assert_allclose(paper.q_lower, np.radians([-270] * 7))
    np.testing.assert_allclose(paper.velocity_limits, np.radians([4.0] * 7))


def test_lookups(paper):
    assert paper.joints_between("L4", "L6") == ["q4", "q5"]
    assert paper.joints_between("L6", "L4") == ["q4", "q5"]
    assert paper.joints_between("L0", "L8") == [f"q{i}" for i in range(1, 8)]
    assert paper.joints_between("L6", "L7") == ["q6"]
    assert paper.pair_index("L8", "L6") == paper.pair_names.index(("L6", "L8"))
    with pytest.raises(ValueError, match="unknown body 'L9'"):
        paper.body_index("L9")
    with pytest.raises(ValueError, match="unknown body 'nope'"):
        paper.joints_between("L0", "nope")
    with pytest.raises(ValueError, match="not checked"):
        paper.pair_index("L0", "L1")


def _two_link(obstacle=True):
    """A synthetic planar arm: base sphere, two capsule links, a tool box on a fixed frame, and a
    world obstacle."""
    kin = from_dh([(0.0, 1.0, 0.0), (0.0, 1.0, 0.0)], "standard", lower=[-3, -3], upper=[3, 3])
    tool = Joint("tool_mount", "fixed", "O2", "tool", np.eye(4))
    kin = Kinematics([*kin.joints, tool], base="O0")
    bodies = [
        Body("base", "O0", Sphere([0.0, 0.0, 0.0], 0.1)),
        Body("link1", "O1", [Capsule([-1.0, 0, 0], [0.0, 0, 0], 0.05)]),
        Body("link2", "O2", Cylinder([-1.0, 0, 0], [0.0, 0, 0], 0.05)),
        Body("tool", "tool", Box([0.1, 0, 0], np.eye(3), [0.05, 0.05, 0.05])),
    ]
    if obstacle:
        bodies.append(Body("post", WORLD, Cylinder([1.5, 0, -1], [1.5, 0, 1], 0.1)))
    return Robot(kin, bodies, name="two_link")


def test_adjacency_through_fixed_joints_and_world():
    r = _two_link()
    # link2 and tool share a rigid group (fixed joint): adjacent; link1-tool one joint apart.
    assert r.excluded[("link2", "tool")] == "adjacent"
    assert r.excluded[("link1", "tool")] == "adjacent"
    assert ("base", "post") in r.pair_names  # the floating base is not a joint
    assert ("base", "tool") in r.pair_names and ("base", "link2") in r.pair_names
    assert r.joints_between("post", "tool") == ["q1", "q2"]
    assert len(r.pairs) == 6 and r.n_shape_pairs == 6
    # shape pairs are grouped by unordered kind pair (sphere < capsule < cylinder < box)
    groups = {(g.kind_a, g.kind_b): len(g) for g in r.groups}
    assert groups == {
        ("sphere", "cylinder"): 2,  # base-link2, base-post
        ("sphere", "box"): 1,
        ("capsule", "cylinder"): 1,  # link1-post
        ("cylinder", "cylinder"): 1,  # link2-post
        ("cylinder", "box"): 1,  # post-tool
    }


def test_world_obstacle_ignores_base_pose():
    r = _two_link()
    q = np.array([0.3, -0.2])
    pose = np.array([0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0])
    moved = r.world_shapes(q, pose)
    still = r.world_shapes(q)
    ib, ip = r.body_index("base"), r.body_index("post")
    np.testing.assert_allclose(moved[ip][0].p0, still[ip][0].p0)
    np.testing.assert_allclose(np.asarray(moved[ib][0].center) - still[ib][0].center, [0, 0, 2])
    # the tool box rides on link2's tip: centre at tip + 0.1 along link2's x axis
    tip = np.array([np.cos(0.3) + np.cos(0.1), np.sin(0.3) + np.sin(0.1), 0.0])
    expect = tip + 0.1 * np.array([np.cos(0.1), np.sin(0.1), 0.0])
    np.testing.assert_allclose(still[r.body_index("tool")][0].center, expect, atol=1e-6)


def test_bad_bodies_and_exclusions():
    kin = from_dh([(0.0, 1.0, 0.0)])
    with pytest.raises(ValueError, match=r"body 'b', shape 0: .*radius"):
        Body("b", "O1", Sphere.tree_unflatten(None, (np.zeros(3), np.array(-1.0))))
    with pytest.raises(ValueError, match="body 'b': unknown frame 'O7'"):
        Robot(kin, [Body("b", "O7", Sphere([0, 0, 0], 0.1))])
    with pytest.raises(ValueError, match="duplicate body name"):
        Robot(kin, [Body("b", "O1", Sphere([0, 0, 0], 0.1))] * 2)
    with pytest.raises(ValueError, match="unknown body 'zz'"):
        Robot(kin, [Body("b", "O1", Sphere([0, 0, 0], 0.1))], exclude=[("b", "zz")])
    with pytest.raises(ValueError, match="needs at least one shape"):
        Body("b", "O1", [])
    with pytest.raises(ValueError, match="reserved"):
        Robot(
            Kinematics([Joint("j", "fixed", "base", WORLD)]),
            [Body("b", "base", Sphere([0, 0, 0], 1.0))],
        )


def test_robot_is_a_static_pytree(paper):
    assert jax.tree_util.tree_leaves(paper) == []
    traces = []

    @jax.jit
    def f(robot, q):
        traces.append(1)
        return robot.fk(q)[..., -1, :3, 3]

    q = jnp.zeros(7)
    f(paper, q)
    f(paper, q + 1.0)
    assert len(traces) == 1  # same robot, same shapes: no retrace
    assert f(paper, q).shape == (3,)


def test_builder_docstring_example():
    kin = from_dh([(0.0, 1.0, 0.0), (0.0, 1.0, 0.0)])
    bodies = [
        Body("base", "O0", Sphere([0, 0, 0], 0.1)),
        Body("link1", "O1", Capsule([-1, 0, 0], [0, 0, 0], 0.05)),
        Body("link2", "O2", Capsule([-1, 0, 0], [0, 0, 0], 0.05)),
    ]
    assert Robot(kin, bodies).pair_names == (("base", "link2"),)
