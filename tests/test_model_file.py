"""TOML model format: the paper preset, round trips, the .urdf dispatch, and error messages."""

import sys
import types

import numpy as np
import pytest

from jaxcollide.kinematics import fk
from jaxcollide.model_file import dumps_robot, load_robot, loads_robot, presets, save_robot

TREE = """
format = 1
name = "tree_arm"
angle_unit = "deg"
base = "base"

[[joints]]
name = "j1"
type = "revolute"
parent = "base"
child = "l1"
xyz = [0.0, 0.0, 0.3]
rpy = [0.0, 0.0, 90.0]
axis = [0.0, 0.0, 1.0]
lower = -170.0
upper = 170.0
velocity = 90.0

[[joints]]
name = "slide"
type = "prismatic"
parent = "l1"
child = "l2"
xyz = [0.5, 0.0, 0.0]
rpy = [10.0, -20.0, 30.0]
axis = [1.0, 0.0, 0.0]
lower = 0.0
upper = 0.4
velocity = 0.25

[[joints]]
name = "mount"
type = "fixed"
parent = "l2"
child = "tool"
xyz = [0.1, 0.0, 0.0]

[[joints]]
name = "wrist"
type = "continuous"
parent = "tool"
child = "l3"
axis = [0.0, 1.0, 1.0]
offset = 15.0

[[bodies]]
name = "base"
frame = "base"
[[bodies.shapes]]
type = "cylinder"
p0 = [0.0, 0.0, -0.2]
p1 = [0.0, 0.0, 0.3]
radius = 0.2

[[bodies]]
name = "l2"
frame = "l2"
[[bodies.shapes]]
type = "capsule"
p0 = [0.0, 0.0, 0.0]
p1 = [0.3, 0.0, 0.0]
radius = 0.05
[[bodies.shapes]]
type = "box"
frame = "tool"
center = [0.05, 0.0, 0.0]
rpy = [0.0, 0.0, 45.0]
half_extents = [0.05, 0.02, 0.02]

[[bodies]]
name = "l3"
frame = "l3"
[[bodies.shapes]]
type = "sphere"
center = [0.0, 0.1, 0.0]
radius = 0.04

[[bodies]]
name = "table"
frame = "world"
[[bodies.shapes]]
type = "box"
center = [0.0, 0.0, -0.25]
half_extents = [1.0, 1.0, 0.05]

[collision]
exclude = [["base", "table"]]
"""


def _same_robot(a, b, qs):
    assert a.name == b.name and a.body_names == b.body_names
    assert a.pair_names == b.pair_names and a.excluded == b.excluded
    assert a.kinematics.frame_names == b.kinematics.frame_names
    for x in ("q_lower", "q_upper", "velocity_limits"):
        np.testing.assert_array_equal(getattr(a, x), getattr(b, x))
    for ba, bb in zip(a.bodies, b.bodies, strict=True):
        assert ba.frame == bb.frame and len(ba.shapes) == len(bb.shapes)
        for sa, sb in zip(ba.shapes, bb.shapes, strict=True):
            assert sa.kind == sb.kind
            for f in sa._fields:
                np.testing.assert_allclose(getattr(sa, f), getattr(sb, f), atol=1e-15)
    np.testing.assert_allclose(
        np.asarray(fk(a.kinematics, qs)), np.asarray(fk(b.kinematics, qs)), atol=1e-12
    )


def test_presets_and_paper(x64):
    assert "paper" in presets()
    r = load_robot("paper")
    assert r.name == "paper" and r.dof == 7 and len(r.pairs) == 25
    # L4's upper boom is given in frame O2_q3 as (0,0,0.5)->(5,0,0.5); in L4's frame O3 (= O2_q3
    # moved by Tz(0.5) Tx(5), alpha_3 = 0) it is (-5,0,0)->(0,0,0).
    boom = r.body("L4").shapes[0]
    np.testing.assert_allclose(boom.p0, [-5.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(boom.p1, [0.0, 0.0, 0.0], atol=1e-12)
    # J5 given in O4_q5 as (0,0,0)->(0,0,0.5); O5 = O4_q5 Tz(0.5) Rx(-90°), so it is (0,0.5,0)->0.
    j5 = r.body("L6").shapes[0]
    np.testing.assert_allclose(j5.p0, [0.0, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(j5.p1, [0.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("source", ["paper", "tree"])
def test_round_trip(x64, tmp_path, source):
    r = load_robot("paper") if source == "paper" else loads_robot(TREE, "tree.toml")
    path = tmp_path / "saved.toml"
    save_robot(r, path)
    back = load_robot(path)
    qs = np.random.default_rng(0).uniform(-1, 1, size=(5, r.dof)) * 0.3
    _same_robot(r, back, qs)
    if source == "paper":  # DH numbers are written as read: the text is a fixed point
        assert dumps_robot(back) == path.read_text()


def test_tree_model_contents(x64):
    r = loads_robot(TREE, "tree.toml")
    assert r.joint_names == ("j1", "slide", "wrist")
    np.testing.assert_allclose(r.q_upper[:2], [np.radians(170), 0.4])  # prismatic limit in metres
    np.testing.assert_allclose(r.velocity_limits[:2], [np.radians(90), 0.25])
    assert r.kinematics.joint("wrist").type == "continuous"
    np.testing.assert_allclose(r.kinematics.joint("wrist").offset, np.radians(15))
    # the box given in frame "tool" sits 0.1 further along l2's x axis, turned 45° about z
    box = r.body("l2").shapes[1]
    np.testing.assert_allclose(box.center, [0.15, 0, 0], atol=1e-12)
    c = np.cos(np.pi / 4)
    np.testing.assert_allclose(box.rotation, [[c, -c, 0], [c, c, 0], [0, 0, 1]], atol=1e-12)
    assert ("base", "table") in r.excluded and r.body("table").frame == "world"


def test_urdf_paths_go_to_from_urdf(monkeypatch):
    calls = []
    stub = types.ModuleType("jaxcollide.urdf")
    stub.from_urdf = lambda path, srdf=None, package_dirs=(): calls.append(
        (path, srdf, package_dirs)
    )
    monkeypatch.setitem(sys.modules, "jaxcollide.urdf", stub)
    load_robot("robots/arm.URDF", srdf="arm.srdf", package_dirs=("pkgs",))
    assert calls == [("robots/arm.URDF", "arm.srdf", ("pkgs",))]


def _edit(old, new):
    assert old in TREE
    return TREE.replace(old, new, 1)


BAD = [
    ("format = 1", "", r"top level: missing key 'format'"),
    ('name = "tree_arm"', "name = 3", r"'name' must be a string"),
    ('type = "prismatic"', 'type = "ball"', r"joints\[1\] \('slide'\): unknown joint type 'ball'"),
    ('parent = "l1"', 'parent = "l9"', r"unknown parent frame 'l9'"),
    ("radius = 0.04", "radius = -0.04", r"bodies\[2\] \('l3'\)\.shapes\[0\]: .*radius.*> 0"),
    ("radius = 0.04", 'radius = "big"', r"'radius' must be a number"),
    (
        'exclude = [["base", "table"]]',
        'exclude = [["base", "chair"]]',
        r"exclude\[0\]: unknown body 'chair'",
    ),
    ('frame = "l3"', 'frame = "l33"', r"bodies\[2\] \('l3'\): unknown frame 'l33'"),
    ("lower = -170.0", "", r"joints\[0\] \('j1'\): a revolute joint needs 'lower' and 'upper'"),
    ("xyz = [0.0, 0.0, 0.3]", "xyz = [0.0, 0.3]", r"'xyz' must be an array of 3 numbers"),
    ("velocity = 0.25", "velocty = 0.25", r"unknown key\(s\) \['velocty'\]"),
    ('angle_unit = "deg"', 'angle_unit = "grad"', r"angle_unit must be 'rad' or 'deg'"),
    ("half_extents = [0.05, 0.02, 0.02]", "half_extents = [0.05, 0.0, 0.02]", r"half_extents"),
    ('type = "sphere"', 'type = "cone"', r"unknown shape type 'cone'"),
    ('[[joints]]\nname = "j1"', '[[joints]]\nname = "slide"', r"duplicate joint name"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD, ids=[b[2][:30] for b in BAD])
def test_errors_name_file_entry_and_problem(tmp_path, old, new, message):
    path = tmp_path / "bad.toml"
    path.write_text(_edit(old, new))
    with pytest.raises(ValueError, match=message) as err:
        load_robot(path)
    assert str(err.value).startswith(str(path))


def test_other_errors(tmp_path):
    with pytest.raises(ValueError, match=r"unknown robot 'papr'.*paper"):
        load_robot("papr")
    missing = tmp_path / "missing.toml"
    with pytest.raises(ValueError, match=r"missing\.toml: cannot read model file"):
        load_robot(missing)
    (tmp_path / "x.toml").write_text("format = = 1")
    with pytest.raises(ValueError, match=r"x\.toml: not valid TOML"):
        load_robot(tmp_path / "x.toml")
    both = TREE + '\n[dh]\nconvention = "standard"\n'
    with pytest.raises(ValueError, match=r"exactly one of \[dh\]"):
        loads_robot(both, "both.toml")
    with pytest.raises(ValueError, match="not rigidly attached"):
        loads_robot(_edit('frame = "tool"', 'frame = "l3"'), "rigid.toml")
