"""The ``jaxcollide`` command line: ``check`` output (text and JSON, checked against coal), the shared
parsing (lists that start with a minus sign, no abbreviations, the same robot options everywhere,
output paths checked first), the subcommand registry and the ``plan`` entry point, the layout (no
library module imports the CLI; no import cycles), every bad-input path (one line on stderr, exit
status 2), and the installed script as a subprocess."""

import argparse
import json
import os
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from jaxcollide import cli
from jaxcollide.cli import args as cli_args
from jaxcollide.model_file import load_preset
from jaxcollide.monitor import pair_thresholds

FIG10 = "89,-74,180,180,34,-73,153"
FIG13 = "-97,-11,-137,91,9,6,20"
SCRIPT = Path(sys.executable).with_name("jaxcollide")
ROOT = Path(__file__).resolve().parents[1]


def run_main(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def assert_usage_error(capsys, *argv, match: str):
    rc, out, err = run_main(capsys, *argv)
    assert rc == 2, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "error" in lines[0] and match in lines[0], lines[0]
    assert out == ""
    return lines[0]


def leaf_parsers(parser=None, path=()):
    """``{("map", "joints"): parser, ...}``: every subcommand parser without subcommands."""
    parser = parser or cli.build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return {path: parser}
    out = {}
    for name, p in subs[0].choices.items():
        out.update(leaf_parsers(p, (*path, name)))
    return out


# ----------------------------------------------------------------------------------------------
# Bad input: each through main(argv)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["check", "--deg", "1,2,3"], "7 joints, got 3"),
        (["check", "--rad", "1,2,3,4,5,6,7,8"], "7 joints, got 8"),
        (["check", "--deg", "1,2,x,4,5,6,7"], "'x'"),
        (["check", "--deg", "1,2,,4,5,6,7"], "cannot parse"),
        (["check", "--deg", "1,2,nan,4,5,6,7"], "not a finite number"),
        (["check", "--deg", "-1,2,nan,4,5,6,7"], "not a finite number"),
        (["check", "--robot", "no_such_robot", "--deg", FIG10], "no_such_robot"),
        (["check", "--robot", "/nonexistent/arm.toml", "--deg", FIG10], "/nonexistent/arm.toml"),
        (["check", "--deg", FIG10, "--base", "0,0,0,1,0,0"], "--base: expected 7"),
        (["check", "--deg", FIG10, "--base", "0,0,0,2,0,0,0"], "unit norm"),
        (["check", "--deg", FIG10, "--base", "0,0,0,one,0,0,0"], "'one'"),
        (["check", "--deg", FIG10, "--period", "-0.1"], "--period"),
        (["check", "--deg", FIG10, "--period", "abc"], "--period"),
        (["check", "--deg", FIG10, "--margin", "-1"], "--margin"),
        (["check"], "--deg"),
        (["check", "--deg", FIG10, "--rad", FIG10], "not allowed"),
        (["check", "--deg"], "--deg"),
        (["check", "--deg", FIG10, "--top", "1e400"], "--top"),
        (["frobnicate"], "frobnicate"),
        ([], "required"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv, match):
    assert_usage_error(capsys, *argv, match=match)


def test_bad_model_file(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 1\n[[bodies]]\nname = 3\n")
    line = assert_usage_error(capsys, "check", "--robot", str(bad), "--deg", "0", match="bad.toml")
    assert "--robot" in line
    garbage = tmp_path / "garbage.toml"
    garbage.write_text("this is = = not toml")
    assert_usage_error(capsys, "check", "--robot", str(garbage), "--deg", "0", match="garbage.toml")
    unreadable = tmp_path / "dir.toml"
    unreadable.mkdir()
    assert_usage_error(capsys, "check", "--robot", str(unreadable), "--deg", "0", match="dir.toml")


def test_bad_input_through_installed_script():
    assert SCRIPT.exists(), SCRIPT
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    res = subprocess.run(
        [str(SCRIPT), "check", "--robot", "paper", "--deg", "1,2"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert res.returncode == 2, res
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "7 joints, got 2" in lines[0], res.stderr
    assert res.stdout == ""


# ----------------------------------------------------------------------------------------------
# Lists that start with a minus sign, in every list-valued option of every subcommand

NEG7 = "-97,0,0,91,9,6,20"
NEG7_RAD = "-1.5,-.25,0,1e-3,-1e-3,0,0.5"

# (argv, dest, expected value): every option that takes a comma-separated list, given one that
# starts with a minus sign, separated from its option by a space as users type it.
NEGATIVE_LISTS = [
    (["check", "--deg", NEG7], "deg", (-97, 0, 0, 91, 9, 6, 20)),
    (["check", "--rad", NEG7_RAD], "rad", (-1.5, -0.25, 0, 1e-3, -1e-3, 0, 0.5)),
    (["check", "--rad", "0", "--base", "-1,-2,-3,1,0,0,0"], "base", (-1, -2, -3, 1, 0, 0, 0)),
    (["map", "joints", "--joints", "2,3", "--out", "s.png", "--at-deg", NEG7], "at_deg",
     (-97, 0, 0, 91, 9, 6, 20)),
    (["map", "joints", "--joints", "2,3", "--out", "s.png", "--at-rad", NEG7_RAD], "at_rad",
     (-1.5, -0.25, 0, 1e-3, -1e-3, 0, 0.5)),
    (["map", "workspace", "--out", "w.png", "--point", "-0.1,-2,0"], "point", (-0.1, -2, 0)),
    (["plan", "--goal-deg", "0", "--out", "t.npz", "--start-deg", NEG7], "start_deg",
     (-97, 0, 0, 91, 9, 6, 20)),
    (["plan", "--goal-deg", "0", "--out", "t.npz", "--start-rad", NEG7_RAD], "start_rad",
     (-1.5, -0.25, 0, 1e-3, -1e-3, 0, 0.5)),
    (["plan", "--start-deg", "0", "--out", "t.npz", "--goal-deg", NEG7], "goal_deg",
     (-97, 0, 0, 91, 9, 6, 20)),
    (["plan", "--start-deg", "0", "--out", "t.npz", "--goal-rad", NEG7_RAD], "goal_rad",
     (-1.5, -0.25, 0, 1e-3, -1e-3, 0, 0.5)),
    (["acm", "--default-deg", NEG7], "default_deg", (-97, 0, 0, 91, 9, 6, 20)),
    (["acm", "--default-rad", NEG7_RAD], "default_rad", (-1.5, -0.25, 0, 1e-3, -1e-3, 0, 0.5)),
    (["view", "--deg", NEG7], "deg", (-97, 0, 0, 91, 9, 6, 20)),
    (["view", "--rad", NEG7_RAD], "rad", (-1.5, -0.25, 0, 1e-3, -1e-3, 0, 0.5)),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "dest", "want"), NEGATIVE_LISTS)
def test_list_starting_with_a_minus_sign(argv, dest, want):
    args = cli.build_parser().parse_args(argv)
    np.testing.assert_allclose(getattr(args, dest), want)


def test_every_list_option_is_covered():
    """The table above names every list-valued option of every subcommand (plugins included)."""
    found = set()
    for path, p in leaf_parsers().items():
        for a in p._actions:
            if isinstance(a.type, cli_args.NumberList) or a.type is cli_args.base_pose:
                found.add((path[0], a.dest))
    listed = {(argv[0], dest) for argv, dest, _ in NEGATIVE_LISTS}
    assert found == listed


def test_negative_values_for_number_options_and_fixed_joints():
    args = cli.build_parser().parse_args(["fit", "a.urdf", "--out", "a.toml", "--fix", "j1=-0.5"])
    assert args.fix == [("j1", -0.5)]
    # A negative number where a positive one is required is a value, refused by its type.
    with pytest.raises(cli_args.UsageError, match="--period: must be a positive number"):
        cli.build_parser().parse_args(["check", "--deg", "0", "--period", "-0.1"])


def test_map_joints_at_deg_negative_end_to_end_is_exact(capsys, tmp_path, paper):
    """``map joints --at-deg -97,...`` as users type it, at the default method: the slice holds the
    exact distances (coal's at the cells without penetration), not the capsule lower bound."""
    from test_monitor import coal_pair_distances

    # 32 x 32 cells of joints 2 and 3 in one chunk: the program of the README's joint_slice
    # snippet (the fixed joints and the thresholds are its arguments), compiled once for both.
    out = tmp_path / "s.npz"
    rc, printed, err = run_main(capsys, "map", "joints", "--robot", "paper", "--joints", "2,3",
                                "--res", "32", "--at-deg", FIG13, "--chunk", "1024", "--quiet",
                                "--out", str(out))  # fmt: skip
    assert rc == 0, err
    assert "wrote" in printed and "lower bound" not in printed
    with np.load(out) as z:
        assert str(z["method"]) == "exact"
        assert z["min_distance"].shape == (32, 32)
        np.testing.assert_allclose(z["q"], np.radians([float(v) for v in FIG13.split(",")]))
        checked = 0
        cells = (0, 15, 31)  # 3 x 3 cells against coal: both ends of each axis and the middle
        for i in cells:
            for j in cells:
                a, b = z["axis0"][i], z["axis1"][j]
                q = np.array(z["q"], np.float64)
                q[1], q[2] = a, b
                ref = coal_pair_distances(paper, q)
                if ref.min() > 1e-3:  # coal's GJK distance is meaningful without penetration
                    assert z["min_distance"][i, j] == pytest.approx(ref.min(), abs=1e-4)
                    checked += 1
        assert checked >= 2


# ----------------------------------------------------------------------------------------------
# No abbreviations; the same options everywhere


def test_abbreviated_options_are_unknown(capsys):
    """A prefix of an option is an unknown option in every subcommand (never a silent match)."""
    line = assert_usage_error(capsys, "check", "--de", NEG7, match="unrecognized option --de")
    assert "check" in line
    n, parser = 0, cli.build_parser()
    for path, p in leaf_parsers(parser).items():
        for opt in p._option_string_actions:
            short = opt[:-1]
            if not opt.startswith("--") or len(opt) < 5 or short in p._option_string_actions:
                continue
            with pytest.raises(cli_args.UsageError, match=f"unrecognized option {short}"):
                parser.parse_args([*path, short, "1"])
            n += 1
    assert n > 40


ROBOT_OPTIONS = ["--srdf", "--package-dir", "--mesh-fit", "--segments", "--shape-margin",
                 "--mimic", "--fix"]  # fmt: skip
ROBOT_COMMANDS = [
    ("check",),
    ("acm",),
    ("map", "joints"),
    ("map", "workspace"),
    ("plan",),
    ("fit",),
]


def test_every_robot_command_takes_every_robot_option():
    leaves = leaf_parsers()
    for path in ROBOT_COMMANDS:
        p = leaves[path]
        for opt in ROBOT_OPTIONS:
            assert opt in p._option_string_actions, (path, opt)
        assert ("--robot" in p._option_string_actions) == (path != ("fit",)), path
    # The same meaning everywhere: every command parses them to the same values.
    extra = ["--srdf", "x.srdf", "--package-dir", "d1", "--package-dir", "d2", "--mesh-fit",
             "capsule", "--segments", "2", "--shape-margin", "0.01", "--mimic", "independent",
             "--fix", "j=0.5"]  # fmt: skip
    need = {
        ("check",): ["--robot", "r.urdf", "--rad", "0"],
        ("acm",): ["--robot", "r.urdf"],
        ("map", "joints"): ["--robot", "r.urdf", "--joints", "1,2", "--out", "s.png"],
        ("map", "workspace"): ["--robot", "r.urdf", "--out", "w.png"],
        ("plan",): ["--robot", "r.urdf", "--start-rad", "0", "--goal-rad", "0", "--out", "t.npz"],
        ("fit",): ["r.urdf", "--out", "r.toml"],
    }
    for path in ROBOT_COMMANDS:
        a = cli.build_parser().parse_args([*path, *need[path], *extra])
        assert a.robot == "r.urdf" and a.srdf == "x.srdf" and a.package_dirs == ["d1", "d2"]
        assert (a.mesh_fit, a.segments, a.shape_margin, a.mimic) == (
            "capsule",
            2,
            0.01,
            "independent",
        )
        assert a.fix == [("j", 0.5)]


def test_urdf_options_are_refused_for_a_preset(capsys):
    for opt, value in [("--mimic", "independent"), ("--mesh-fit", "capsule"), ("--fix", "q1=0"),
                       ("--package-dir", "."), ("--segments", "2"), ("--shape-margin", "0.1")]:  # fmt: skip
        assert_usage_error(capsys, "check", "--deg", FIG10, opt, value,
                           match=f"{opt}: applies to a URDF robot only")  # fmt: skip


def test_srdf_of_a_preset_is_applied_not_ignored(capsys, tmp_path):
    from jaxcollide.cli.args import load_robot_from_args

    paper = load_preset("paper")
    a, b = paper.pair_names[0]
    srdf = tmp_path / "p.srdf"
    srdf.write_text(f'<robot name="p"><disable_collisions link1="{a}" link2="{b}" reason="Never"/>'
                    "</robot>")  # fmt: skip
    args = cli.build_parser().parse_args(["check", "--deg", FIG10, "--srdf", str(srdf)])
    robot = load_robot_from_args(args)
    assert robot.pair_names == paper.pair_names[1:]
    missing = str(tmp_path / "missing.srdf")
    assert_usage_error(capsys, "check", "--deg", FIG10, "--srdf", missing, match="missing.srdf")


# ----------------------------------------------------------------------------------------------
# Output paths are checked before any computation (the robot below would fail to load)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["map", "joints", "--joints", "2,3", "--out", "{dir}"], "is a directory"),
        (["map", "joints", "--joints", "2,3", "--out", "{dir}/no/x.png"], "does not exist"),
        (["map", "joints", "--joints", "2,3", "--out", "{file}/x.png"], "not a directory"),
        (["map", "joints", "--joints", "2,3", "--out", "x.jpg"], ".npz, .png, .pdf or .svg"),
        (["map", "workspace", "--out", "{dir}"], "is a directory"),
        (["plan", "--start-deg", "0", "--goal-deg", "0", "--out", "{dir}/t"], "ending in .npz"),
        (["plan", "--start-deg", "0", "--goal-deg", "0", "--out", "{dir}"], "is a directory"),
        (["plan", "--start-deg", "0", "--goal-deg", "0", "--out", "{dir}/t.npz", "--plot", "{dir}"],
         "--plot"),
        (["acm", "--out", "{dir}"], "is a directory"),
        (["acm", "--out", "{dir}/no/x.srdf"], "does not exist"),
        (["demo", "--out", "{file}"], "is not a directory"),
        (["fit", "{dir}/robot.urdf", "--out", "{dir}"], "is a directory"),
    ],
)  # fmt: skip
def test_output_paths_are_checked_first(capsys, tmp_path, argv, match):
    blocker = tmp_path / "file"
    blocker.write_text("")
    argv = [a.format(dir=tmp_path, file=blocker) for a in argv]
    if argv[0] != "fit" and argv[0] != "demo":
        argv += ["--robot", str(tmp_path / "missing.toml")]
    line = assert_usage_error(capsys, *argv, match=match)
    assert "missing.toml" not in line


# ----------------------------------------------------------------------------------------------
# Registry, entry point and layout


def test_core_commands_and_the_plan_entry_point():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"check", "demo", "fit", "acm", "map", "view", "plan"} == set(sub.choices)
    assert "jaxcollide.cli.demo" in cli.COMMANDS
    assert not any("planners" in m for m in cli.COMMANDS)
    (ep,) = [e for e in entry_points(group=cli.ENTRY_POINT_GROUP) if e.name == "plan"]
    assert ep.value == "planners.cli:add_cli"
    assert sub.choices["plan"].prog == "jaxcollide plan"
    # Parsing a core command does not look the entry points up; any other name does.
    core = cli.build_parser("check")
    sub = next(a for a in core._actions if a.dest == "command")
    assert "check" in sub.choices and "plan" not in sub.choices
    sub = next(a for a in cli.build_parser("plan")._actions if a.dest == "command")
    assert "plan" in sub.choices


# ----------------------------------------------------------------------------------------------
# check: results, against coal


def test_check_json_against_coal(capsys, paper):
    from test_monitor import coal_pair_distances

    rc, out, err = run_main(capsys, "check", "--robot", "paper", "--deg", FIG10, "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert {"min_distance", "closest_pair", "abort", "threshold", "pairs"} <= set(res)
    pairs = res["pairs"]
    assert [(p["a"], p["b"]) for p in pairs] == list(paper.pair_names)
    ref = coal_pair_distances(paper, np.radians([float(v) for v in FIG10.split(",")]))
    np.testing.assert_allclose([p["distance"] for p in pairs], ref, atol=1e-4)
    assert res["closest_pair"] == ["L6", "L8"]
    assert res["min_distance"] == pytest.approx(ref.min(), abs=1e-4)
    thr = pair_thresholds(paper, cli.DEFAULT_PERIOD)
    np.testing.assert_allclose([p["threshold"] for p in pairs], thr)
    assert res["abort"] == bool(np.any(ref < thr)) and res["abort"] is False
    k = list(paper.pair_names).index(tuple(res["critical_pair"]))
    assert res["threshold"] == pytest.approx(thr[k])


def test_check_text_and_options(capsys, paper):
    # --period scales every threshold; --margin adds to them; Fig 13 aborts (L0-L4 at 0.042 m)
    rc, out, err = run_main(
        capsys, "check", "--deg", FIG13, "--period", "0.01", "--margin", "0.05", "--json"
    )
    assert rc == 0, err
    res = json.loads(out)
    thr = pair_thresholds(paper, 0.01) + 0.05
    d = np.array([p["distance"] for p in res["pairs"]])
    assert res["closest_pair"] == ["L0", "L4"] and res["min_distance"] == pytest.approx(
        0.042, abs=1e-3
    )
    assert res["abort"] == bool(np.any(d < thr)) and res["abort"] is True
    base = "1,2,3,0.9238795,0,0.3826834,0"  # a 45 deg turn about y: same self-distances
    rc, out, err = run_main(
        capsys,
        "check",
        "--rad",
        ",".join(map(str, np.radians([float(v) for v in FIG13.split(",")]))),
        "--base",
        base,
        "--top",
        "3",
    )
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert "L0 - L4" in lines[2] and "0.042" in lines[2]
    assert lines[-1] == "abort: YES"
    assert sum("threshold" in line and " m" in line for line in lines[2:5]) == 3


# ----------------------------------------------------------------------------------------------
# the persistent compilation cache


def test_cache_switch(monkeypatch, capsys):
    """Every command turns the cache on unless JAXCOLLIDE_NO_CACHE is set (the suite sets it)."""
    calls = []
    monkeypatch.setattr(cli, "enable_compilation_cache", lambda: calls.append(1))
    monkeypatch.delenv("JAXCOLLIDE_NO_CACHE", raising=False)
    argv = ["check", "--robot", "paper", "--deg", "1,2"]  # parses, then fails fast: 7 joints
    assert cli.main(argv) == 2 and calls == [1]
    monkeypatch.setenv("JAXCOLLIDE_NO_CACHE", "1")
    assert cli.main(argv) == 2 and calls == [1]
    capsys.readouterr()


def test_default_cache_dir(monkeypatch, tmp_path):
    from jaxcollide.xla import default_cache_dir

    monkeypatch.setenv("JAXCOLLIDE_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("JAXCOLLIDE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert default_cache_dir() == tmp_path / "x" / "jaxcollide" / "xla"


def test_installed_script_fills_the_cache_and_reads_it_back(tmp_path):
    """``jaxcollide check`` with its own cache directory writes compiled programs there; a second
    command line in a fresh process gives the same answer and loads them (JAX's cache-hit event).

    The robot is a model file of spheres and capsules (the 3R arm of test_collision_matrix): the
    cache works the same for every robot, and its programs compile in a fraction of the time the
    paper arm's cylinder kernels take in each fresh process."""
    from test_collision_matrix import synthetic_arm

    from jaxcollide.model_file import save_robot

    model = tmp_path / "arm.toml"
    save_robot(synthetic_arm(), model)
    cache = tmp_path / "xla"
    drop = ("JAXCOLLIDE_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")  # ours, not an inherited one
    env = {k: v for k, v in os.environ.items() if k not in drop}
    # Every program cached, however fast this machine compiles it.
    env.update(
        JAXCOLLIDE_CACHE_DIR=str(cache),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        PYTHONWARNINGS="ignore",
    )
    args = ["check", "--robot", str(model), "--deg", "10,-20,30", "--json"]
    first = subprocess.run(
        [str(SCRIPT), *args], capture_output=True, text=True, timeout=300, env=env
    )
    assert first.returncode == 0, first.stderr
    assert any(cache.iterdir()), "nothing written to the cache"
    # The check's batched program is kept whole (jaxcollide.program_cache) beside the cache.
    assert any((tmp_path / "xla-programs").glob("*.bin")), "no program kept"
    probe = (
        "import sys, jax; hits = []\n"
        "jax.monitoring.register_event_listener(\n"
        "    lambda e, **k: hits.append(e) if e == '/jax/compilation_cache/cache_hits' else None)\n"
        "from jaxcollide import cli, program_cache\n"
        "writes = []; write = program_cache._write\n"
        "program_cache._write = lambda *a: (writes.append(1), write(*a))\n"
        f"rc = cli.main({args!r})\n"
        "print('hits', len(hits), len(writes), file=sys.stderr); sys.exit(rc)\n"
    )
    second = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, env=env
    )
    assert second.returncode == 0, second.stderr
    assert json.loads(second.stdout) == json.loads(first.stdout)
    _, hits, writes = second.stderr.strip().splitlines()[-1].split()
    assert int(hits) >= 1, second.stderr[-2000:]
    assert int(writes) == 0, "the second process compiled the check's program again"


def test_unwritable_cache_directory_is_not_fatal(monkeypatch, tmp_path, capsys):
    """A cache directory that cannot be created costs the cache, not the command."""
    import jax

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.delenv("JAXCOLLIDE_NO_CACHE", raising=False)
    monkeypatch.setenv("JAXCOLLIDE_CACHE_DIR", str(blocker / "xla"))
    prev = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)  # as if none were configured
    try:
        assert cli.main(["check", "--robot", "paper", "--deg", "1,2"]) == 2  # fails fast after
        assert not jax.config.jax_compilation_cache_dir
    finally:
        jax.config.update("jax_compilation_cache_dir", prev)
    err = capsys.readouterr().err
    assert "no compilation cache" in err and "7 joints, got 2" in err
