"""Fuzzing the inputs a user hands the command line: mutated TOML model files, mutated URDFs and
generated argument lists, fed to :func:`jaxcollide.cli.main` in-process.

Every run must end in exit status 2 with exactly one line on stderr, or in exit status 0 for an
input that is valid, with the right answer; never in a traceback (any other exception fails the
test with the input that raised it). The examples are derandomised (the same inputs on every run)
and cheap: the model files go through a subcommand that loads the robot and stops before any
computation, the URDFs through ``fit`` (NumPy only), and the argument lists reach the computations
only through stand-ins that check what the command line hands them.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from test_bad_input import TINY, URDF

from jaxcollide import cli
from jaxcollide.kinematics import MAX_LENGTH, MAX_SHAPE_PAIRS, MAX_WORLD_COORDINATE
from jaxcollide.model_file import dumps_robot, load_robot, loads_robot
from jaxcollide.robot import SHAPE_FIELDS, WORLD

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

# Values a mutation puts where a TOML or URDF value was: valid ones, wrong types, NaN, inf,
# zero, negative and absurd numbers.
TOML_VALUES = ["nan", "inf", "-inf", "0", "0.0", "-1.0", "1e300", "-1e300", "1e-300", "2.5",
               "true", '"x"', '""', "[]", "[1.0, 2.0]", "[nan, 0.0, 0.0]", "[0.0, 0.0, 1e30]",
               "[1.0, 0.0, 0.0]", "{}", "3", "[[1.0]]", '"deg"', '"rad"', '"revolute"',
               '"fixed"', '"continuous"', '"prismatic"', '"base"', '"l1"', '"world"',
               "99999999999999999999", "-0.0"]  # fmt: skip
URDF_VALUES = ["0", "-1", "nan", "inf", "-inf", "1e300", "0 0 0", "1 1", "1 0 0", "nan 0 0",
               "0.1 0.1 0.1", "", "x", "l1", "base", "revolute", "fixed", "continuous",
               "prismatic", "floating", "package://../../etc/passwd", "package://mypkg/x.stl",
               "1e-9", "2", "0.5 0.5 0.5", "-0.5 0.5 0.5"]  # fmt: skip


def _call(argv: list[str], capsys) -> tuple[int, str, str]:
    """``cli.main(argv)``: its exit status, stdout and stderr; any exception escapes."""
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert "error" in lines[0], lines[0]
    return lines[0]


def assert_sane(robot) -> None:
    """What every loaded robot satisfies: finite shapes within the bounds, positive sizes,
    ordered limits, positive velocities, a bounded pair count; and it saves and loads back."""
    for body in robot.bodies:
        reach = MAX_WORLD_COORDINATE if body.frame == WORLD else MAX_LENGTH
        for s in body.shapes:
            for f in SHAPE_FIELDS[s.kind]:
                v = np.asarray(getattr(s, f), np.float64)
                assert np.all(np.isfinite(v)), (body.name, f, v)
                bound = 1.0 + 1e-9 if f == "rotation" else reach
                assert np.all(np.abs(v) <= bound + 1e-9 * bound), (body.name, f, v)
            if s.kind in ("sphere", "capsule", "cylinder"):
                assert 0 < float(s.radius) <= MAX_LENGTH
            if s.kind == "box":
                assert np.all(np.asarray(s.half_extents) > 0)
            if s.kind in ("capsule", "cylinder"):
                assert np.linalg.norm(np.asarray(s.p1) - np.asarray(s.p0)) > 0
    assert not np.any(np.isnan(robot.q_lower)) and not np.any(np.isnan(robot.q_upper))
    assert np.all(robot.q_lower <= robot.q_upper)
    assert np.all(robot.velocity_limits > 0)
    assert robot.n_shape_pairs <= MAX_SHAPE_PAIRS
    text = dumps_robot(robot)
    assert dumps_robot(loads_robot(text, "again.toml")) == text


# ----------------------------------------------------------------------------------------------
# TOML model files


@st.composite
def toml_mutation(draw, text: str = TINY) -> str:
    """1-3 edits of a valid model: a line deleted or duplicated, a value replaced, a key
    renamed, the text cut short, or a line of junk inserted."""
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        if not lines:
            break
        k = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "value", "value", "value", "dup", "key", "cut",
                                   "junk"]))  # fmt: skip
        if op == "delete":
            del lines[k]
        elif op == "dup":
            lines.insert(k, lines[k])
        elif op == "value" and "=" in lines[k]:
            key = lines[k].split("=", 1)[0]
            lines[k] = f"{key}= {draw(st.sampled_from(TOML_VALUES))}"
        elif op == "key" and "=" in lines[k]:
            keys = sorted({ln.split("=", 1)[0].strip() for ln in lines if "=" in ln})
            lines[k] = f"{draw(st.sampled_from(keys))} =" + lines[k].split("=", 1)[1]
        elif op == "cut":
            lines[k] = lines[k][: draw(st.integers(0, len(lines[k])))]
            del lines[k + 1 :]
        elif op == "junk":
            junk = draw(st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]),
                                max_size=20))  # fmt: skip
            lines.insert(k, junk)
    return "\n".join(lines) + "\n"


@st.composite
def harmless_toml(draw, text: str = TINY) -> str:
    """Edits that change nothing a reader of the format sees: comments, blank lines, spaces
    around '=', and another spelling of the same number."""
    out = []
    for line in text.splitlines():
        if draw(st.booleans()) and "=" in line:
            key, value = line.split("=", 1)
            value = value.strip()
            try:
                x = float(value)
            except ValueError:
                x = None
            if x is not None and draw(st.booleans()):
                value = draw(st.sampled_from([f"{x!r}0" if "." in repr(x) else repr(x),
                                              f"{x:e}", f"+{x!r}" if x >= 0 else repr(x)]))  # fmt: skip
            line = f"{key.strip()}{' ' * draw(st.integers(0, 3))}={' ' * draw(st.integers(0, 3))}{value}"
            if draw(st.booleans()):
                line += "   # a comment"
        out.append(line)
        if draw(st.integers(0, 5)) == 0:
            out.append(draw(st.sampled_from(["", "# comment", "   "])))
    return "\n".join(out) + "\n"


@pytest.fixture(scope="module")
def work_dir():
    with tempfile.TemporaryDirectory(prefix="jaxcollide-fuzz-") as d:
        yield Path(d)


def _load_through_cli(capsys, path: Path, work: Path) -> str:
    """Load the model through the command line and stop before any computation: map workspace
    refuses the body ``__nobody__`` after loading the robot. Returns the one stderr line."""
    rc, out, err = _call(["map", "workspace", "--robot", path, "--body", "__nobody__",
                          "--out", work / "ws.npz"], capsys)  # fmt: skip
    assert rc == 2 and out == "", (rc, out, err)
    return _one_line(err)


@FUZZ
@given(text=toml_mutation())
def test_fuzz_toml_models(capsys, work_dir, text):
    path = work_dir / "model.toml"
    path.write_text(text)
    line = _load_through_cli(capsys, path, work_dir)
    event("loaded" if "unknown body '__nobody__'" in line else "refused")
    if "unknown body '__nobody__'" in line:
        assert_sane(loads_robot(text, str(path)))  # it loaded: it is a robot
    else:
        assert f"--robot {path}: {path}: " in line, line  # refused: naming the file
        with pytest.raises(ValueError):
            loads_robot(text, str(path))


@settings(FUZZ, max_examples=60)
@given(text=harmless_toml())
def test_fuzz_harmless_toml_edits_load_the_same_robot(capsys, work_dir, text):
    path = work_dir / "same.toml"
    path.write_text(text)
    line = _load_through_cli(capsys, path, work_dir)
    assert "unknown body '__nobody__'" in line and "(bodies: b0, b2)" in line, line
    assert dumps_robot(loads_robot(text, "tiny")) == dumps_robot(loads_robot(TINY, "tiny"))


@settings(FUZZ, max_examples=4)
@given(text=harmless_toml())
def test_fuzz_harmless_toml_edits_check_the_same(capsys, work_dir, text):
    """Through a real ``check`` (the tiny robot compiles in well under a second): the same JSON."""
    path = work_dir / "check.toml"
    path.write_text(text)
    argv = ["check", "--robot", path, "--rad", "0.4,-1.1", "--json"]
    rc, out, err = _call(argv, capsys)
    assert rc == 0, err
    ref = work_dir / "ref.toml"
    if not ref.exists():
        ref.write_text(TINY)
    rc, ref_out, err = _call([*argv[:2], ref, *argv[3:]], capsys)
    assert rc == 0, err
    assert out.replace(str(path), "X") == ref_out.replace(str(ref), "X")


# ----------------------------------------------------------------------------------------------
# URDF files


@st.composite
def urdf_mutation(draw, text: str = URDF) -> str:
    """1-3 edits of a valid URDF: an attribute value replaced, a line deleted or duplicated, an
    element's tag renamed, or the text cut short."""
    import re

    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["attr", "attr", "attr", "delete", "dup", "tag", "cut"]))
        if op == "attr":
            spans = [m.span(1) for m in re.finditer(r'="([^"]*)"', text)]
            if spans:
                a, b = draw(st.sampled_from(spans))
                text = text[:a] + draw(st.sampled_from(URDF_VALUES)) + text[b:]
        elif op in ("delete", "dup") and text.strip():
            lines = text.splitlines()
            k = draw(st.integers(0, len(lines) - 1))
            if op == "delete":
                del lines[k]
            else:
                lines.insert(k, lines[k])
            text = "\n".join(lines)
        elif op == "tag" and re.search(r"<\w", text):
            tags = sorted(set(re.findall(r"<(\w+)", text)))
            old, new = draw(st.sampled_from(tags)), draw(st.sampled_from([*tags, "cone"]))
            text = text.replace(f"<{old}", f"<{new}", 1)
        elif op == "cut":
            text = text[: draw(st.integers(0, len(text)))]
    return text


@pytest.fixture(scope="module")
def urdf_pkg(work_dir):
    import trimesh

    (work_dir / "pkgs/mypkg/meshes").mkdir(parents=True)
    trimesh.creation.box(extents=[0.2, 0.1, 0.3]).export(work_dir / "pkgs/mypkg/meshes/block.stl")
    return work_dir / "pkgs"


@FUZZ
@given(text=urdf_mutation())
def test_fuzz_urdf_files(capsys, work_dir, urdf_pkg, text):
    from jaxcollide.urdf import from_urdf

    path = work_dir / "arm.urdf"
    path.write_text(text)
    out = work_dir / "arm.toml"
    with contextlib.suppress(FileNotFoundError):
        os.remove(out)
    rc, printed, err = _call(["fit", path, "--out", out, "--package-dir", urdf_pkg], capsys)
    event(f"exit status {rc}")
    if rc == 0:
        # A valid URDF: the model written is the URDF's robot, and it is sane.
        robot = from_urdf(path, package_dirs=[urdf_pkg])
        assert_sane(robot)
        assert dumps_robot(load_robot(out)) == dumps_robot(robot)
        assert f"wrote {out}" in printed
    else:
        assert rc == 2, (rc, printed, err)
        line = _one_line(err)
        assert printed == "" and str(path) in line, line
        assert not out.exists()


# ----------------------------------------------------------------------------------------------
# Argument lists


class _Reached(Exception):
    """Raised by the stand-ins of the computations: the command line accepted its input."""


def _stand_ins(mp: pytest.MonkeyPatch, seen: list) -> None:
    """Replace every computation a subcommand starts by a check of what it is handed."""
    import importlib

    # (the package re-exports functions of the same names as some modules: import the modules)
    cm, demo, maps, monitor, batched, trajopt = (
        importlib.import_module(m)
        for m in ("jaxcollide.collision_matrix", "jaxcollide.demo", "jaxcollide.maps",
                  "jaxcollide.monitor", "planners.batched", "planners.trajopt")
    )  # fmt: skip

    def check_q(robot, q, allow=False, free=()):
        q = np.asarray(q, np.float64)
        assert q.shape == (robot.dof,) and np.all(np.isfinite(q)), q
        if not allow:
            held = np.setdiff1d(np.arange(robot.dof), list(free))
            tol = 1e-6
            assert np.all(q[held] >= robot.q_lower[held] - tol), q
            assert np.all(q[held] <= robot.q_upper[held] + tol), q

    class Monitor:
        def __init__(self, robot, control_period, margin, precompile):
            assert control_period > 0 and math.isfinite(control_period)
            assert margin >= 0 and math.isfinite(margin)
            self.robot = robot

        def evaluate(self, q, base):
            assert q.shape == (1, self.robot.dof) and np.all(np.isfinite(q))
            seen.append(("check", self.robot, q[0], ()))
            raise _Reached

    def joint_slice(robot, joints, res, q, thresholds, chunk, method, progress):
        assert len(set(joints)) == 2 and all(0 <= j < robot.dof for j in joints)
        assert 2 <= res <= 8192 and chunk >= 1 and method in ("exact", "lower")
        seen.append(("map joints", robot, q, joints))
        raise _Reached

    def workspace_map(robot, n, body, point, res, seed, chunk, method, progress):
        assert body in robot.body_names and 1 <= res <= 256 and n >= 1
        assert np.all(np.isfinite(point))
        raise _Reached

    def collision_matrix(robot, **kw):
        assert kw["n_samples"] >= 1
        raise _Reached

    def run_demo(out, batch, control_period):
        assert batch >= 1 and control_period > 0
        raise _Reached

    def get_planner(robot, margin, n_seeds):
        assert margin > 0 and n_seeds >= 1
        raise _Reached

    mp.setattr(monitor, "Monitor", Monitor)
    mp.setattr(maps, "joint_slice", joint_slice)
    mp.setattr(maps, "workspace_map", workspace_map)
    mp.setattr(cm, "collision_matrix", collision_matrix)
    mp.setattr(demo, "run_demo", run_demo)
    mp.setattr(trajopt, "get_planner", get_planner)
    mp.setattr(batched, "rrt_plan", lambda *a, **k: (_ for _ in ()).throw(_Reached()))
    seen.append(("check_q", check_q))


# Per subcommand, its options and the kind of value each takes (None: a flag).
GRAMMAR = {
    ("check",): {"--robot": "robot", "--deg": "q", "--rad": "q", "--base": "base",
                 "--period": "num", "--margin": "num", "--top": "int", "--json": None,
                 "--allow-outside-limits": None, "--srdf": "srdf", "--fix": "fix"},
    ("map", "joints"): {"--robot": "robot", "--joints": "joints", "--res": "int",
                        "--at-deg": "q", "--at-rad": "q", "--period": "num",
                        "--method": "method", "--out": "out", "--chunk": "int", "--quiet": None,
                        "--allow-outside-limits": None},
    ("map", "workspace"): {"--robot": "robot", "--samples": "int", "--body": "body",
                           "--point": "point", "--res": "int", "--seed": "int",
                           "--method": "method", "--out": "out", "--quiet": None},
    ("acm",): {"--robot": "robot", "--samples": "int", "--seed": "int", "--out": "out",
               "--clearance": "num", "--period": "num", "--always": "num",
               "--no-adversarial": None, "--method": "method", "--srdf": "srdf"},
    ("plan",): {"--robot": "robot", "--start-deg": "q", "--start-rad": "q", "--goal-deg": "q",
                "--goal-rad": "q", "--out": "out", "--plot": "out", "--margin": "num",
                "--seeds": "int", "--rrt": None},
    ("fit",): {"--out": "out", "--srdf": "srdf", "--package-dir": "dir",
               "--mesh-fit": "method", "--segments": "int", "--shape-margin": "num",
               "--mimic": "method", "--fix": "fix"},
    ("demo",): {"--out": "dir", "--batch": "int", "--period": "num"},
}  # fmt: skip
JUNK = ["--de", "--robo", "-x", "--", "-", "--json=1", "--help", "frobnicate", "", "--rad"]


@pytest.fixture(scope="module")
def argv_values(work_dir, urdf_pkg):
    tiny = work_dir / "argv_tiny.toml"
    tiny.write_text(TINY)
    urdf = work_dir / "argv_arm.urdf"
    urdf.write_text(URDF.replace("package://mypkg/meshes/block.stl", "pkgs/mypkg/meshes/block.stl"))
    deep = work_dir / "argv_deep.toml"
    deep.write_text("format = 1\nx = " + "[" * 10_000 + "]" * 10_000 + "\n")
    srdf = work_dir / "argv.srdf"
    srdf.write_text('<robot name="t"><disable_collisions link1="b0" link2="b2"/></robot>')
    bad_srdf = work_dir / "argv_bad.srdf"
    bad_srdf.write_text("<robot")
    w = str(work_dir)
    return {
        "robot": [str(tiny), str(tiny), "paper", str(urdf), str(deep), w, f"{w}/missing.toml",
                  "papr"],
        "urdf": [str(urdf), str(tiny), f"{w}/missing.urdf", w],
        "q": ["0.4,-1.1", "0.4,-1.1", "5,0", "0,9", "0,0,0,0,0,0,0", "89,-74,180,180,34,-73,153",
              "-97,0,0,91,9,6,20", "1,2,3", "nan,0", "", "x", "0.4,-1.1,"],
        "base": ["0,0,0,1,0,0,0", "0,0,0,2,0,0,0", "1e9,0,0,1,0,0,0", "0,0,0", "nan,0,0,1,0,0,0"],
        "num": ["0.1", "0.5", "0", "-1", "nan", "inf", "1e400", "x", "2"],
        "int": ["4", "16", "0", "-1", "1e6", "1e400", "2.5", "x", "100000"],
        "out": [f"{w}/o.npz", f"{w}/o.png", f"{w}/o.srdf", f"{w}/o.toml", "/proc/x.npz", w,
                f"{w}/nodir/x.npz", f"{w}/o"],
        "dir": [f"{w}/odir", w, "/proc/x", str(urdf_pkg), f"{w}/o.npz"],
        "srdf": [str(srdf), str(bad_srdf), f"{w}/missing.srdf", w],
        "joints": ["1,2", "2,3", "1,1", "0,1", "1,9", "x", "1"],
        "method": ["exact", "lower", "auto", "bounds", "capsule", "cylinder", "error",
                   "independent", "x"],
        "body": ["b0", "b2", "L8", "__nobody__", ""],
        "point": ["0,0,0", "nan,0,0", "1,2", "0.1,-0.2,1e3"],
        "fix": ["j1=0.5", "j1", "zz=1", "j1=nan", "q1=0.1"],
    }  # fmt: skip


# The options each subcommand needs (the first of a pair is enough).
REQUIRED = {("check",): ["--rad"], ("map", "joints"): ["--joints", "--out"],
            ("map", "workspace"): ["--out"], ("plan",): ["--start-rad", "--goal-rad", "--out"],
            ("fit",): ["--out"]}  # fmt: skip


@st.composite
def command_line(draw, values: dict) -> list[str]:
    """A subcommand with the options it needs (most of the time) and a few others, each with a
    value of its kind (good or bad), and now and then a junk token anywhere. Drawn from a seeded
    random generator, so that whole valid command lines are common."""
    rnd = random.Random(draw(st.integers(0, 2**32 - 1)))
    sub = rnd.choice(sorted(GRAMMAR))
    argv = list(sub)
    if sub == ("fit",) and rnd.random() < 0.9:
        argv.append(rnd.choice(values["urdf"]))
    options = GRAMMAR[sub]
    required = REQUIRED.get(sub, [])
    chosen = [o for o in required if rnd.random() < 0.85]
    chosen += [o for o in sorted(options) if o not in required and rnd.random() < 0.15]
    rnd.shuffle(chosen)
    robot = "paper"
    if "--robot" in chosen and rnd.random() < 0.95:
        robot = rnd.choice(values["robot"])
    good_q = "0.4,-1.1" if robot.endswith("tiny.toml") else "0.1,0.2,0.3,0.4,0.5,0.6,0.7"
    for opt in chosen:
        argv.append(opt)
        kind = options[opt]
        if opt == "--robot":
            argv.append(robot)
        elif kind == "q" and rnd.random() < 0.5:
            argv.append(good_q)  # a valid configuration for the robot, half of the time
        elif kind is not None and rnd.random() < 0.95:
            # the first value of each kind is a good one: take it half of the time
            argv.append(values[kind][0] if rnd.random() < 0.5 else rnd.choice(values[kind]))
    while rnd.random() < 0.1:
        argv.insert(rnd.randint(0, len(argv)), rnd.choice(JUNK))
    return argv


@FUZZ
@given(data=st.data())
def test_fuzz_command_lines(capsys, work_dir, argv_values, data):
    argv = data.draw(command_line(argv_values))
    sub = argv[:2] if argv[:1] == ["map"] else argv[:1]
    seen: list = []
    with pytest.MonkeyPatch.context() as mp:
        _stand_ins(mp, seen)
        check_q = seen.pop()[1]
        try:
            rc, out, err = _call(argv, capsys)
        except _Reached:
            # The command accepted the input and started computing with what it was handed:
            # joint values in range (outside the limits only when allowed).
            capsys.readouterr()
            for _kind, robot, q, free in seen:
                check_q(robot, q, "--allow-outside-limits" in argv, free)
            event(f"accepted by {' '.join(sub)}")
            return
    event(f"exit status {rc}")
    if rc == 0:
        # Only --help, fit of a valid URDF and check of a robot without checked pairs finish
        # without computing.
        assert err == "", err
        if "--help" in argv:
            return
        if sub == ["check"]:
            assert "nothing to check" in out, out
            robot = argv[argv.index("--robot") + 1] if "--robot" in argv else "paper"
            srdf = argv[argv.index("--srdf") + 1] if "--srdf" in argv else None
            assert len(load_robot(robot, srdf=srdf).pairs) == 0
            return
        assert sub == ["fit"], (argv, out)
        out_file = argv[argv.index("--out") + 1]
        assert f"wrote {out_file}" in out
        assert_sane(load_robot(out_file))
    else:
        assert rc == 2, (argv, rc, out, err)
        _one_line(err)
