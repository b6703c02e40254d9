"""Bad input never gives a silent answer: model files, URDFs, SRDFs, the planner and the command line
refuse what no robot has, with one message that names the file, the entry and the value (a
ValueError from the library, one line on stderr and exit status 2 from the command line)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from jaxcollide import cli
from jaxcollide.kinematics import MAX_SHAPE_PAIRS, count_shape_pairs
from jaxcollide.model_file import load_robot, loads_robot, save_robot

# A two-joint arm whose programs compile in well under a second: a sphere on the base, a capsule
# on the last link (one checked pair).
TINY = """\
format = 1
name = "tiny"
angle_unit = "rad"
base = "base"

[[joints]]
name = "j1"
type = "revolute"
parent = "base"
child = "l1"
xyz = [0.0, 0.0, 0.1]
rpy = [0.0, 0.0, 0.0]
lower = -3.0
upper = 3.0
velocity = 1.0

[[joints]]
name = "j2"
type = "revolute"
parent = "l1"
child = "l2"
xyz = [1.0, 0.0, 0.0]
lower = -2.5
upper = 2.5
velocity = 2.0

[[bodies]]
name = "b0"
frame = "base"
[[bodies.shapes]]
type = "sphere"
center = [0.0, 0.0, 0.0]
radius = 0.1

[[bodies]]
name = "b2"
frame = "l2"
[[bodies.shapes]]
type = "capsule"
p0 = [0.0, 0.0, 0.0]
p1 = [1.0, 0.0, 0.0]
radius = 0.05
[[bodies.shapes]]
type = "box"
center = [0.5, 0.0, 0.0]
half_extents = [0.1, 0.1, 0.1]
"""


def edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def run_main(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def usage_error(capsys, *argv) -> str:
    """The one stderr line of a command that must refuse its input with exit status 2."""
    rc, out, err = run_main(capsys, *argv)
    assert rc == 2, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert out == ""
    return lines[0]


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tiny") / "tiny.toml"
    path.write_text(TINY)
    return path


# ----------------------------------------------------------------------------------------------
# TOML model files

# (old, new, what the message says besides the file and the entry)
BAD_TOML = [
    # NaN, inf and absurd numbers, reported as what they are
    ("lower = -3.0", "lower = nan", ["joints[0] ('j1')", "'lower' = nan", "not a finite number"]),
    ("upper = 3.0", "upper = inf", ["joints[0] ('j1')", "'upper' = inf"]),
    ("lower = -3.0", "lower = -1e300", ["joints[0] ('j1')", "'lower' = -1e+300", "beyond"]),
    ("radius = 0.1", "radius = nan", ["bodies[0] ('b0').shapes[0]", "'radius' = nan"]),
    ("radius = 0.1", "radius = inf", ["bodies[0] ('b0').shapes[0]", "'radius' = inf"]),
    ("radius = 0.1", "radius = 1e300", ["bodies[0] ('b0').shapes[0]", "'radius' = 1e+300"]),
    ("radius = 0.05", "radius = 0.0", ["bodies[1] ('b2').shapes[0]", "'radius' must be > 0"]),
    ("p1 = [1.0, 0.0, 0.0]", "p1 = [nan, 0.0, 0.0]", ["bodies[1] ('b2').shapes[0]", "'p1'"]),
    ("p1 = [1.0, 0.0, 0.0]", "p1 = [1e30, 0.0, 0.0]", ["shapes[0]", "'p1'", "1e+30", "beyond"]),
    ("p1 = [1.0, 0.0, 0.0]", "p1 = [0.0, 0.0, 0.0]", ["shapes[0]", "same point"]),
    ("center = [0.0, 0.0, 0.0]", "center = [0.0, -inf, 0.0]", ["bodies[0] ('b0')", "'center'"]),
    ("half_extents = [0.1, 0.1, 0.1]", "half_extents = [0.1, nan, 0.1]", ["'half_extents'"]),
    ("half_extents = [0.1, 0.1, 0.1]", "half_extents = [0.1, 1e9, 0.1]", ["'half_extents'"]),
    ("half_extents = [0.1, 0.1, 0.1]", "half_extents = [0.1, -0.1, 0.1]", ["> 0"]),
    ("xyz = [1.0, 0.0, 0.0]", "xyz = [1.0, nan, 0.0]", ["joints[1] ('j2')", "'xyz'"]),
    ("xyz = [1.0, 0.0, 0.0]", "xyz = [1e12, 0.0, 0.0]", ["joints[1] ('j2')", "'xyz'", "beyond"]),
    ("rpy = [0.0, 0.0, 0.0]", "rpy = [0.0, nan, 0.0]", ["joints[0] ('j1')", "'rpy'"]),
    # velocity limits: zero, negative, NaN and absurd ones are errors, not "unknown"
    ("velocity = 1.0", "velocity = 0.0", ["joints[0] ('j1')", "'velocity' must be > 0"]),
    ("velocity = 1.0", "velocity = -1.0", ["joints[0] ('j1')", "'velocity' must be > 0"]),
    ("velocity = 1.0", "velocity = nan", ["joints[0] ('j1')", "'velocity' = nan"]),
    ("velocity = 1.0", "velocity = inf", ["joints[0] ('j1')", "'velocity' = inf"]),
    ("velocity = 1.0", "velocity = 1e300", ["joints[0] ('j1')", "'velocity' = 1e+300"]),
    # a missing limit is named as missing, a limit on a fixed joint is not dropped
    ("lower = -3.0\n", "", ["joints[0] ('j1')", "needs 'lower' and 'upper'", "['lower']"]),
    ('type = "revolute"\nparent = "l1"', 'type = "fixed"\nparent = "l1"', ["no 'lower'"]),
]


@pytest.mark.parametrize(("old", "new", "says"), BAD_TOML, ids=[b[1][:24] for b in BAD_TOML])
def test_bad_toml_values_name_file_entry_and_value(tmp_path, old, new, says):
    path = tmp_path / "bad.toml"
    path.write_text(edit(TINY, old, new))
    with pytest.raises(ValueError) as err:
        load_robot(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: "), msg
    assert "\n" not in msg
    for s in says:
        assert s in msg, (s, msg)


def test_angle_unit_is_required_wherever_angles_appear(tmp_path):
    """A file with angles and no angle_unit is an error naming the file and the entry; a file
    without a single angle needs none."""
    no_unit = edit(TINY, 'angle_unit = "rad"\n', "")
    with pytest.raises(ValueError, match=r"no\.toml: joints\[0\] \('j1'\): 'rpy' is an angle"):
        loads_robot(no_unit, "no.toml")
    # The first angle decides the message: here the limits of j1.
    no_rpy = edit(no_unit, "rpy = [0.0, 0.0, 0.0]\n", "")
    with pytest.raises(ValueError, match=r"joints\[0\] \('j1'\): 'lower' is an angle.*angle_unit"):
        loads_robot(no_rpy, "no.toml")
    dh = """format = 1
[dh]
convention = "standard"
[[dh.rows]]
d = 0.5
a = 1.0
alpha = 90.0
lower = -170.0
upper = 170.0
[[bodies]]
name = "b"
frame = "O1"
[[bodies.shapes]]
type = "sphere"
center = [0.0, 0.0, 0.0]
radius = 0.1
"""
    with pytest.raises(ValueError, match=r"dh\.toml: dh\.rows\[0\] \('q1'\): 'alpha' is an angle"):
        loads_robot(dh, "dh.toml")
    deg = loads_robot(dh.replace("format = 1\n", 'format = 1\nangle_unit = "deg"\n'), "dh.toml")
    np.testing.assert_allclose(deg.q_upper, [math.radians(170.0)])
    # Only lengths: a prismatic joint without rpy or angular limits.
    slide = edit(no_rpy, 'type = "revolute"', 'type = "prismatic"')
    slide = edit(slide, 'name = "j2"\ntype = "revolute"', 'name = "j2"\ntype = "prismatic"')
    robot = loads_robot(slide, "slide.toml")
    assert robot.dof == 2 and robot.q_lower.tolist() == [-3.0, -2.5]


def test_empty_arrays_and_a_deep_toml_are_errors_naming_the_file(tmp_path):
    # (top-level keys go before the first table)
    joints = edit(TINY, 'base = "base"\n', 'base = "base"\njoints = []\n')
    joints = joints.split("[[joints]]")[0] + "[[bodies]]" + TINY.split("[[bodies]]", 1)[1]
    with pytest.raises(ValueError, match=r"^e\.toml: top level: 'joints' is empty"):
        loads_robot(joints, "e.toml")
    bodies = edit(TINY, 'base = "base"\n', 'base = "base"\nbodies = []\n').split("[[bodies]]")[0]
    with pytest.raises(ValueError, match=r"^e\.toml: top level: 'bodies' is empty"):
        loads_robot(bodies, "e.toml")
    deep = tmp_path / "deep.toml"
    deep.write_text("format = 1\nx = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ValueError, match=r"deep\.toml: not valid TOML \(.*nested too deeply"):
        load_robot(deep)


def test_saved_models_load_back_without_a_unit_warning(tmp_path, tiny_file):
    """save_robot writes angle_unit, so what it writes always loads."""
    robot = load_robot(tiny_file)
    out = tmp_path / "again.toml"
    save_robot(robot, out)
    again = load_robot(out)
    assert again.pair_names == robot.pair_names
    np.testing.assert_array_equal(again.q_upper, robot.q_upper)


def _many_bodies(n: int) -> str:
    """A chain of n revolute joints with one sphere per link (about n^2 / 2 checked pairs)."""
    out = ['format = 1\nangle_unit = "rad"\nbase = "l0"\n']
    for k in range(1, n + 1):
        out.append(
            f'[[joints]]\nname = "j{k}"\ntype = "revolute"\nparent = "l{k - 1}"\n'
            f'child = "l{k}"\nxyz = [0.1, 0.0, 0.0]\nlower = -1.0\nupper = 1.0\n'
        )
    for k in range(n + 1):
        out.append(
            f'[[bodies]]\nname = "b{k}"\nframe = "l{k}"\n[[bodies.shapes]]\ntype = "sphere"\n'
            "center = [0.0, 0.0, 0.0]\nradius = 0.01\n"
        )
    return "".join(out)


def test_too_many_shape_pairs_are_refused_with_the_count_and_the_limit():
    with pytest.raises(ValueError) as err:
        loads_robot(_many_bodies(600), "big.toml")
    msg = str(err.value)
    n_pairs = 601 * 600 // 2 - 600  # every pair but the 600 adjacent ones
    assert msg.startswith("big.toml: ") and f"{n_pairs:,}" in msg and f"{MAX_SHAPE_PAIRS:,}" in msg


def test_the_pair_count_is_the_robots(paper, tiny_file):
    from jaxcollide.robot import Robot

    small = loads_robot(_many_bodies(12), "chain.toml")
    for robot in (paper, load_robot(tiny_file), small):
        frames = [b.frame for b in robot.bodies]
        counts = [len(b.shapes) for b in robot.bodies]
        idx = {n: i for i, n in enumerate(robot.body_names)}
        model = [(idx[a], idx[b]) for (a, b), why in robot.excluded.items() if why == "model"]
        assert count_shape_pairs(robot.kinematics, frames, counts, model) == robot.n_shape_pairs
        # with a few more exclusions (one of them adjacent: it changes nothing)
        extra = [*model, (0, len(robot.bodies) - 1), (0, 0)]
        names = [(robot.body_names[i], robot.body_names[j]) for i, j in extra if i != j]
        ref = Robot(robot.kinematics, robot.bodies, exclude=names).n_shape_pairs
        assert count_shape_pairs(robot.kinematics, frames, counts, extra) == ref


# ----------------------------------------------------------------------------------------------
# SRDF with a preset or TOML robot


def test_load_robot_applies_an_srdf_to_presets_and_model_files(tmp_path, paper, tiny_file):
    srdf = tmp_path / "p.srdf"
    srdf.write_text(
        '<robot name="paper"><disable_collisions link1="L1" link2="L8" reason="Never"/>'
        '<disable_collisions link1="O3" link2="L8" reason="Never"/></robot>'
    )  # O3 is a frame without a body: nothing to disable
    robot = load_robot("paper", srdf=srdf)
    assert ("L1", "L8") in paper.pair_names and ("L1", "L8") not in robot.pair_names
    assert len(robot.pairs) == len(paper.pairs) - 1
    assert robot.excluded[("L0", "L2")] == "model"  # the model's own exclusion stays
    with pytest.raises(ValueError, match=r"missing\.srdf: SRDF file not found"):
        load_robot("paper", srdf=tmp_path / "missing.srdf")
    with pytest.raises(ValueError, match=r"missing\.srdf: SRDF file not found"):
        load_robot(tiny_file, srdf=tmp_path / "missing.srdf")
    with pytest.raises(ValueError, match=r"p2\.srdf: disable_collisions names unknown link 'zz'"):
        (tmp_path / "p2.srdf").write_text(
            '<robot name="x"><disable_collisions link1="b0" link2="zz"/></robot>'
        )
        load_robot(tiny_file, srdf=tmp_path / "p2.srdf")
    with pytest.raises(ValueError, match="is a directory"):
        load_robot(tiny_file, srdf=tmp_path)
    with pytest.raises(ValueError, match="package_dirs: applies to a URDF robot only"):
        load_robot("paper", package_dirs=["share"])


# ----------------------------------------------------------------------------------------------
# URDF

URDF = """<robot name="arm">
  <link name="base">
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><box size="0.4 0.2 0.2"/></geometry></collision>
  </link>
  <link name="l1">
    <collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.05" length="0.3"/></geometry></collision>
  </link>
  <link name="l2">
    <collision><origin xyz="0 0 0.2"/><geometry><capsule radius="0.03" length="0.4"/></geometry></collision>
    <collision><origin xyz="0 0 0.5"/><geometry><sphere radius="0.04"/></geometry></collision>
  </link>
  <link name="l3">
    <collision><geometry><mesh filename="package://mypkg/meshes/block.stl" scale="0.5 0.5 0.5"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" velocity="1.5" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.6" rpy="1.5707963267948966 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2" effort="1"/></joint>
  <joint name="j3" type="fixed"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.8"/>
    <limit velocity="0" effort="0"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def urdf_dir(tmp_path_factory) -> Path:
    import trimesh

    d = tmp_path_factory.mktemp("urdf")
    (d / "pkgs/mypkg/meshes").mkdir(parents=True)
    trimesh.creation.box(extents=[0.2, 0.1, 0.3]).export(d / "pkgs/mypkg/meshes/block.stl")
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]])
    flat.export(d / "pkgs/mypkg/meshes/flat.stl")
    (d / "arm.urdf").write_text(URDF)
    return d


def _load_urdf(path: Path, d: Path):
    from jaxcollide.urdf import load_urdf

    return load_urdf(path, package_dirs=[d / "pkgs"])


def test_the_urdf_loads(urdf_dir):
    """The base URDF of the cases below is valid (a fixed joint's limit="0" is ignored)."""
    imp = _load_urdf(urdf_dir / "arm.urdf", urdf_dir)
    assert imp.robot.joint_names == ("j1", "j2")
    np.testing.assert_array_equal(imp.robot.velocity_limits, [1.5, 2.0])
    assert [s.kind for s in imp.robot.body("l2").shapes] == ["capsule", "sphere"]


# (old, new, what the message says besides the file)
BAD_URDF = [
    ('scale="0.5 0.5 0.5"', 'scale="0 0 0"', ["link 'l3', collision 0", '<mesh scale="0 0 0">', "flattens"]),
    ('scale="0.5 0.5 0.5"', 'scale="1 0 1"', ["link 'l3'", '<mesh scale="1 0 1">', "flattens"]),
    ('scale="0.5 0.5 0.5"', 'scale="nan 1 1"', ["link 'l3'", "not a finite number"]),
    ('scale="0.5 0.5 0.5"', 'scale="1 1"', ["link 'l3'", "expected 1 or 3 number"]),
    ('scale="0.5 0.5 0.5"', 'scale="1e6 1e6 1e6"', ["link 'l3'", "beyond 10000 m"]),
    ('length="0.3"', 'length="0"', ["link 'l1', collision 0", '<cylinder length="0">', "> 0"]),
    ('length="0.3"', 'length="-0.3"', ["link 'l1'", '<cylinder length="-0.3">', "> 0"]),
    ('length="0.4"', 'length="-0.4"', ["link 'l2', collision 0", '<capsule length="-0.4">']),
    ('<cylinder radius="0.05"', '<cylinder radius="nan"', ["link 'l1'", '<cylinder radius="nan">']),
    ('<cylinder radius="0.05"', '<cylinder radius="1e300"', ["link 'l1'", "beyond"]),
    ('<cylinder radius="0.05"', '<cylinder radius="-0.05"', ["link 'l1'", "> 0"]),
    ('<sphere radius="0.04"/>', '<sphere radius="inf"/>', ["link 'l2', collision 1", "finite"]),
    ('size="0.4 0.2 0.2"', 'size="0.4 0 0.2"', ["link 'base'", '<box size="0.4 0 0.2">', "> 0"]),
    ('size="0.4 0.2 0.2"', 'size="0.4 1e9 0.2"', ["link 'base'", "beyond"]),
    ('<origin xyz="0 0 0.25"/>', '<origin xyz="nan 0 0.25"/>', ["link 'l1'", "<origin xyz="]),
    ('<origin xyz="0 0 0.25"/>', '<origin xyz="1e30 0 0"/>', ["link 'l1'", "beyond"]),
    ('<origin xyz="0 0 0.2"/><axis', '<origin xyz="0 0 0.2" rpy="0 inf 0"/><axis', ["joint 'j1'"]),
    ('<origin xyz="0 0 0.6"', '<origin xyz="1e12 0 0.6"', ["joint 'j2'", "beyond"]),
    ('<axis xyz="0 0 1"/>', '<axis xyz="0 nan 1"/>', ["joint 'j1'", "<axis xyz="]),
    ('lower="-2" upper="2" velocity="1.5"', 'lower="nan" upper="2" velocity="1.5"', ["joint 'j1'", '<limit lower="nan">']),
    ('lower="-2" upper="2" velocity="1.5"', 'lower="-1e300" upper="2" velocity="1.5"', ["joint 'j1'", "beyond"]),
    ('velocity="1.5"', 'velocity="-1.5"', ["joint 'j1'", '<limit velocity="-1.5">', "must be >= 0"]),
    ('velocity="1.5"', 'velocity="nan"', ["joint 'j1'", '<limit velocity="nan">']),
    ('velocity="1.5"', 'velocity="1e300"', ["joint 'j1'", "beyond"]),
    ('lower="-2" upper="2" velocity="1.5"', 'velocity="1.5"', ["joint 'j1'", "a revolute joint needs <limit lower"]),
    ('<limit lower="-2" upper="2" velocity="1.5" effort="1"/>', "", ["joint 'j1'", "needs <limit"]),
    ('<link name="l2">', '<link name="l1">', ["duplicate link name 'l1'"]),
    ('<joint name="j2"', '<joint name="j1"', ["duplicate joint name 'j1'"]),
    ("</robot>", "", ["malformed URDF"]),
    ("block.stl", "missing.stl", ["link 'l3', collision 0", "package://mypkg/meshes/missing.stl", "not found"]),
    ("package://mypkg/meshes/block.stl", "package://../../../../etc/passwd", ["link 'l3'", "expected package://PACKAGE/PATH"]),
    ("package://mypkg/meshes/block.stl", "package://mypkg/../../../../../../etc/passwd", ["link 'l3'", "leaves the package directory"]),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "says"), BAD_URDF, ids=[b[1][:30] for b in BAD_URDF])
def test_bad_urdf_is_refused_naming_file_element_and_value(tmp_path, urdf_dir, old, new, says):
    path = tmp_path / "bad.urdf"
    path.write_text(edit(URDF, old, new))
    with pytest.raises(ValueError) as err:
        _load_urdf(path, urdf_dir)
    msg = str(err.value)
    assert msg.startswith(f"{path}: "), msg
    assert "\n" not in msg and "several roots" not in msg
    for s in says:
        assert s in msg, (s, msg)


def test_urdf_values_that_stay_valid(tmp_path, urdf_dir):
    """A capsule of length 0 is a ball, a limit without velocity is unknown (inf), a relative mesh
    path resolves against the URDF's directory, and a package path may step inside itself."""
    text = edit(URDF, 'length="0.4"', 'length="0"')
    text = edit(text, 'velocity="2" ', "")
    text = edit(text, "package://mypkg/meshes/block.stl", "pkgs/mypkg/meshes/block.stl")
    path = urdf_dir / "valid.urdf"  # beside pkgs/, for the relative mesh path
    path.write_text(text)
    robot = _load_urdf(path, urdf_dir).robot
    assert [s.kind for s in robot.body("l2").shapes] == ["sphere", "sphere"]
    assert robot.velocity_limits.tolist() == [1.5, math.inf]
    inside = edit(URDF, "package://mypkg/meshes/block.stl", "package://mypkg/x/../meshes/block.stl")
    (tmp_path / "inside.urdf").write_text(inside)
    assert _load_urdf(tmp_path / "inside.urdf", urdf_dir).robot.body_names[-1] == "l3"
    # A negative scale factor mirrors the mesh: the fit is the mirror image.
    mirrored = edit(URDF, 'scale="0.5 0.5 0.5"', 'scale="0.5 -0.5 0.5"')
    (tmp_path / "mirror.urdf").write_text(mirrored)
    a = _load_urdf(urdf_dir / "arm.urdf", urdf_dir).robot.body("l3").shapes[0]
    b = _load_urdf(tmp_path / "mirror.urdf", urdf_dir).robot.body("l3").shapes[0]
    assert float(b.radius) == pytest.approx(float(a.radius), rel=1e-6)
    # A frozen joint's limits are not looked at; a robot without a name is named by its file.
    rotor = edit(
        URDF, 'lower="-2" upper="2" velocity="1.5"', 'lower="-1e16" upper="1e16" velocity="0"'
    )
    rotor = edit(rotor, '<robot name="arm">', "<robot>")
    (tmp_path / "rotor.urdf").write_text(rotor)
    from jaxcollide.urdf import from_urdf

    robot = from_urdf(
        tmp_path / "rotor.urdf", package_dirs=[urdf_dir / "pkgs"], fixed_joints={"j1": 0.0}
    )
    assert robot.joint_names == ("j2",) and robot.name == "rotor"


def test_a_huge_urdf_fails_fast_with_the_pair_count(tmp_path):
    """2,000 links: refused after parsing, with the count and the limit (not 24 GB later)."""
    import time

    from jaxcollide.urdf import from_urdf

    n = 2000
    links = "".join(
        f'<link name="l{k}"><collision><geometry><sphere radius="0.01"/></geometry></collision></link>'
        for k in range(n)
    )
    joints = "".join(
        f'<joint name="j{k}" type="revolute"><parent link="l{k - 1}"/><child link="l{k}"/>'
        f'<origin xyz="0.1 0 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'
        for k in range(1, n)
    )
    path = tmp_path / "huge.urdf"
    path.write_text(f'<robot name="huge">{links}{joints}</robot>')
    t0 = time.perf_counter()
    with pytest.raises(ValueError) as err:
        from_urdf(path)
    elapsed = time.perf_counter() - t0
    n_pairs = n * (n - 1) // 2 - (n - 1)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and f"{n_pairs:,}" in msg and f"{MAX_SHAPE_PAIRS:,}" in msg
    assert elapsed < 60, elapsed


# ----------------------------------------------------------------------------------------------
# The command line: joint limits, strict JSON, nothing to check

FIG10 = "89,-74,180,180,34,-73,153"


def test_check_refuses_a_configuration_outside_the_limits(capsys):
    """Degrees given to --rad: refused, naming the joint, its value and its limits (today's
    silent answer was a collision for a pose with 0.1585 m clearance)."""
    line = usage_error(capsys, "check", "--robot", "paper", "--rad", FIG10)
    assert line.startswith("jaxcollide check: error: --rad: joint 'q1' = 89 rad is outside")
    assert "[-4.71239, 4.71239] rad" in line and "--allow-outside-limits" in line
    assert "did you mean --deg" in line
    line = usage_error(capsys, "check", "--robot", "paper", "--deg", "89,-74,180,180,34,-73,300")
    assert "joint 'q7' = 300 deg is outside its limits [-270, 270] deg" in line
    assert "did you mean" not in line


def test_check_outside_the_limits_when_allowed_says_so(capsys, tiny_file):
    rc, out, err = run_main(
        capsys, "check", "--robot", tiny_file, "--rad", "5,-0.5", "--allow-outside-limits", "--json"
    )
    assert rc == 0, err
    res = json.loads(out)
    assert res["within_limits"] is False
    assert res["outside_limits"] == [
        {"joint": "j1", "value": 5.0, "lower": -3.0, "upper": 3.0, "unit": "rad"}
    ]
    rc, out, err = run_main(
        capsys, "check", "--robot", tiny_file, "--deg", "200,0", "--allow-outside-limits"
    )
    assert rc == 0, err
    assert (
        "OUTSIDE THE JOINT LIMITS" in out and "j1 = 200 deg, limits [-171.887, 171.887] deg" in out
    )
    rc, out, err = run_main(capsys, "check", "--robot", tiny_file, "--rad", "0.5,-0.5", "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["within_limits"] is True and res["outside_limits"] == []


def _strict_json(text: str):
    def refuse(name):
        raise AssertionError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_check_json_is_strict():
    """Non-finite numbers become null, each named with its value (JSON has no NaN)."""
    from jaxcollide.cli.check import _json_ready

    notes: dict = {}
    out = _json_ready(
        {"min_distance": math.nan, "pairs": [{"distance": 0.5, "threshold": math.inf}]}, "", notes
    )
    assert out == {"min_distance": None, "pairs": [{"distance": 0.5, "threshold": None}]}
    assert notes == {"min_distance": "nan", "pairs[0].threshold": "inf"}


def test_check_with_no_checked_pairs_says_there_is_nothing_to_check(capsys, tmp_path):
    one = edit(TINY, 'frame = "l2"', 'frame = "base"')  # b2 on the base: adjacent to b0
    path = tmp_path / "none.toml"
    path.write_text(one)
    rc, out, err = run_main(capsys, "check", "--robot", path, "--rad", "0,0")
    assert rc == 0, err
    assert "nothing to check" in out and "abort: no" in out
    rc, out, err = run_main(capsys, "check", "--robot", path, "--rad", "0,0", "--json")
    assert rc == 0, err
    res = _strict_json(out)
    assert res["pairs"] == [] and res["min_distance"] is None and res["abort"] is False
    line = usage_error(capsys, "plan", "--robot", path, "--start-rad", "0,0", "--goal-rad", "1,0",
                       "--out", tmp_path / "t.npz")  # fmt: skip
    assert "no checked pairs: nothing to plan around" in line


def test_map_joints_and_plan_apply_the_same_limits(capsys, tmp_path, tiny_file):
    out = tmp_path / "m.npz"
    line = usage_error(capsys, "map", "joints", "--robot", "paper", "--joints", "1,2",
                       "--at-deg", "0,0,300,0,0,0,0", "--res", "4", "--out", out)  # fmt: skip
    assert "--at-deg: joint 'q3' = 300 deg is outside its limits [-270, 270] deg" in line
    assert "--allow-outside-limits" in line
    # the two swept joints' values are not held: they are not looked at
    args = cli.build_parser().parse_args(
        ["map", "joints", "--joints", "1,2", "--at-rad", "9,9", "--out", "m.npz"]
    )
    from jaxcollide.cli.args import joint_vector

    assert joint_vector(args, 2, "at-", robot=load_robot(tiny_file), ignore=(0, 1)) == [9.0, 9.0]
    line = usage_error(capsys, "plan", "--robot", "paper", "--start-deg", "0,0,300,0,0,0,0",
                       "--goal-deg", "0,0,0,0,0,0,0", "--out", tmp_path / "t.npz")  # fmt: skip
    assert "--start-deg: joint 'q3' = 300 deg is outside its limits [-270, 270] deg" in line
    assert "a plan stays within the joint limits" in line


# ----------------------------------------------------------------------------------------------
# The command line: every bad input is one line and exit status 2


def test_bad_files_through_the_command_line(capsys, tmp_path, urdf_dir, tiny_file):
    deep = tmp_path / "deep.toml"
    deep.write_text("format = 1\nx = " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert "nested too deeply" in usage_error(capsys, "check", "--robot", deep, "--rad", "0")
    empty = tmp_path / "empty.toml"
    empty.write_text(
        edit(TINY, 'base = "base"\n', 'base = "base"\njoints = []\n').split("[[joints]]")[0]
    )
    assert "'joints' is empty" in usage_error(capsys, "check", "--robot", empty, "--rad", "0")
    # velocity="0" (an unspecified limit, as many exporters write it) loads as unknown: the
    # monitor's thresholds then need a limit, and check says so in one line.
    zero_v = tmp_path / "zero_v.urdf"
    zero_v.write_text(edit(URDF, 'velocity="1.5"', 'velocity="0"'))
    line = usage_error(capsys, "check", "--robot", zero_v, "--rad", "0,0",
                       "--package-dir", urdf_dir / "pkgs")  # fmt: skip
    assert "joint 'j1': no finite velocity limit" in line
    dup = tmp_path / "dup.urdf"
    dup.write_text(edit(URDF, '<link name="l2">', '<link name="l1">'))
    line = usage_error(capsys, "fit", dup, "--out", tmp_path / "dup.toml")
    assert "duplicate link name 'l1'" in line
    # --srdf: missing, a directory, with a preset and with a model file
    for robot in ("paper", tiny_file):
        rad = "0,0,0,0,0,0,0" if robot == "paper" else "0,0"
        line = usage_error(capsys, "check", "--robot", robot, "--rad", rad,
                           "--srdf", tmp_path / "missing.srdf")  # fmt: skip
        assert "missing.srdf: SRDF file not found" in line
        line = usage_error(capsys, "check", "--robot", robot, "--rad", rad, "--srdf", tmp_path)
        assert "is a directory" in line
    # abbreviated options
    assert "--de" in usage_error(capsys, "check", "--de", "-97,0,0,91,9,6,20")


def test_unwritable_outputs_are_refused_before_any_work(capsys, tmp_path, tiny_file):
    """Found before the computation, also for root (for whom os.access says yes)."""
    nowhere = "/proc/jaxcollide-test.srdf"  # no one can create a file in /proc
    line = usage_error(capsys, "acm", "--robot", tiny_file, "--samples", "16", "--out", nowhere)
    assert "--out /proc/jaxcollide-test.srdf: cannot write" in line
    line = usage_error(capsys, "demo", "--out", "/proc/jaxcollide-test")
    assert "cannot write in directory /proc" in line
    a_dir = tmp_path / "adir"
    a_dir.mkdir()
    line = usage_error(capsys, "plan", "--robot", tiny_file, "--start-rad", "0,0",
                       "--goal-rad", "0,1", "--out", a_dir)  # fmt: skip
    assert "is a directory" in line
    line = usage_error(capsys, "plan", "--robot", tiny_file, "--start-rad", "0,0",
                       "--goal-rad", "0,1", "--out", tmp_path / "adir2")  # fmt: skip
    assert "expected a file ending in .npz" in line
    line = usage_error(capsys, "map", "joints", "--robot", tiny_file, "--joints", "1,2",
                       "--out", tmp_path / "m.npz", "--res", "100000")  # fmt: skip
    assert "--res: must be <= 8192" in line
    assert not (tmp_path / "m.npz").exists()


def test_fit_says_flat_for_a_mesh_without_hull_volume(capsys, tmp_path, urdf_dir):
    text = edit(URDF, "block.stl", "flat.stl")
    path = urdf_dir / "flat_arm.urdf"
    path.write_text(text)
    rc, out, err = run_main(capsys, "fit", path, "--out", tmp_path / "flat.toml",
                            "--package-dir", urdf_dir / "pkgs")  # fmt: skip
    assert rc == 0, err
    assert "flat mesh (no hull volume)" in out and "xinf" not in out


# ----------------------------------------------------------------------------------------------
# The planner: start = goal


# The planner's surrogate has no boxes: the tiny arm without its box.
TINY_PLAN = TINY.split('[[bodies.shapes]]\ntype = "box"')[0]


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("plan") / "tiny_plan.toml"
    path.write_text(TINY_PLAN)
    return path


@pytest.fixture(scope="module")
def tiny_planner(plan_file):
    from planners.trajopt import get_planner

    return get_planner(load_robot(plan_file), margin=0.05)


def test_plan_with_start_equal_to_goal_is_the_trivial_trajectory(tiny_planner):
    from jaxcollide.check import pair_distances

    q = np.array([0.5, -0.3])
    res = tiny_planner.plan(q, q)
    assert res.success and res.message == ""
    np.testing.assert_array_equal(res.q, q[None])
    np.testing.assert_array_equal(res.t, [0.0])
    assert res.path_length == 0.0 and res.iterations == 0
    exact = np.asarray(pair_distances(tiny_planner.robot, q[None].astype(np.float32)))[0]
    assert res.clearance == pytest.approx(float(exact.min()), abs=1e-7)
    assert res.worst_pair == tiny_planner.robot.pair_names[int(np.argmin(exact))]
    # closer than the margin: the trivial trajectory, not verified
    from planners.trajopt import get_planner

    strict = get_planner(tiny_planner.robot, margin=1.0)  # b2 starts 1 m from the base sphere
    q2 = np.array([0.1, 2.5])
    both = strict.plan_many([q, q2], [q, q2])
    assert [r.q.shape for r in both] == [(1, 2), (1, 2)]
    assert not both[0].success and "start = goal" in both[0].message
    assert both[0].clearance == pytest.approx(res.clearance, abs=1e-7)
    np.testing.assert_array_equal(both[1].q, q2[None])


def test_plan_command_with_start_equal_to_goal(capsys, tmp_path, plan_file):
    out = tmp_path / "t.npz"
    rc, printed, err = run_main(capsys, "plan", "--robot", plan_file, "--start-rad", "0.5,-0.3",
                                "--goal-rad", "0.5,-0.3", "--out", out)  # fmt: skip
    assert rc == 0, err
    assert "1 waypoint," in printed and "duration 0.0 s" in printed and f"wrote {out}" in printed
    with np.load(out) as z:
        assert z["q"].shape == (1, 2) and bool(z["success"])


def test_a_robot_built_in_python_above_the_pair_limit_is_refused_before_listing_its_pairs():
    import time

    import jaxcollide as jc
    from jaxcollide.kinematics import Joint, Kinematics
    from jaxcollide.robot import Body, Robot

    n = 1000  # a chain of 1,001 one-sphere links: about half a million pairs
    joints = [
        Joint(f"j{i}", "revolute", f"l{i}", f"l{i + 1}", origin=np.eye(4), axis=[0, 0, 1],
              lower=-1, upper=1, velocity=1)
        for i in range(n)
    ]  # fmt: skip
    kin = Kinematics(joints, base="l0")
    bodies = [Body(f"b{i}", f"l{i}", jc.Sphere([0, 0, 0], 0.1)) for i in range(n + 1)]
    t = time.perf_counter()
    with pytest.raises(ValueError, match=f"more than the limit of {MAX_SHAPE_PAIRS:,}"):
        Robot(kin, bodies)
    assert time.perf_counter() - t < 5.0  # counted, not listed
    small = Robot(kin, bodies[:300])  # a long chain under the limit loads
    assert len(small.pairs) == 300 * 299 // 2 - 299


@pytest.mark.parametrize(
    "shape",
    [
        lambda jc: jc.Sphere([0.0, float("nan"), 0.0], 0.1),
        lambda jc: jc.Cylinder([0, 0, 0], [0, 0, float("inf")], 0.1),
        lambda jc: jc.Box([0, 0, 0], None, [0.1, float("nan"), 0.1]),
    ],
)
def test_a_body_refuses_non_finite_geometry(shape):
    import jaxcollide as jc
    from jaxcollide.robot import Body

    with pytest.raises(ValueError, match="must be finite"):
        Body("b", "base", shape(jc))


@pytest.fixture(scope="module")
def paper_monitor(paper):
    import jaxcollide as jc

    return jc.Monitor(paper, control_period=0.1)


@pytest.mark.parametrize("q", ["0,0,0,0,0,0,0", None, [1j] * 7, ["0"] * 7, [object()] * 7])
def test_monitor_step_validates_like_self_collision(paper, paper_monitor, q):
    """Strings, None, objects and complex numbers are refused by Monitor.step with the message
    self_collision gives (they used to be converted, the complex ones silently truncated)."""
    import jaxcollide as jc

    with pytest.raises(ValueError, match="q: expected real numbers") as step:
        paper_monitor.step(q)
    with pytest.raises(ValueError, match="q: expected real numbers") as report:
        jc.self_collision(paper, q)
    assert str(step.value) == str(report.value)
    with pytest.raises(ValueError, match="trajectory: expected real numbers"):
        paper_monitor.evaluate([q] if q is not None else None)


def test_monitor_says_when_q_is_outside_the_limits(paper, paper_monitor):
    q = np.radians([89.0, -74, 180, 180, 34, -73, 153])  # Fig 10, within the limits
    assert paper_monitor.step(q).within_limits
    outside = np.degrees(q)  # degrees given as radians: far outside
    d = paper_monitor.step(outside)
    assert not d.within_limits and d.abort in (True, False)  # decided either way, and flagged
    tr = paper_monitor.evaluate(np.stack([q, outside]))
    np.testing.assert_array_equal(tr.within_limits, [True, False])
    # The flag does not change how the step decides: the same decision as the exact distances,
    # from the exact kernels wherever a bound is within its threshold.
    assert d.abort == bool(tr.abort[1])
    assert d.abort and d.exact  # this pose collides: decided on the exact distances
    np.testing.assert_allclose(d.min_distance, tr.min_distance[1], atol=1e-5)
