"""The ``jaxcollide`` command line: ``check`` output (text and JSON, checked against coal), every
bad-input path (one line on stderr, exit status 2), and the installed script as a subprocess."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxcollide import cli
from jaxcollide.monitor import pair_thresholds

FIG10 = "89,-74,180,180,34,-73,153"
FIG13 = "-97,-11,-137,91,9,6,20"
SCRIPT = Path(sys.executable).with_name("jaxcollide")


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


def test_negative_list_values_parse():
    """``--deg -49,-13,...`` must not be read as an option (the leading minus)."""
    args = cli.build_parser().parse_args(cli._join_list_values(["check", "--deg", "-49,-13,1"]))
    assert cli.parse_floats(args.deg, "--deg") == [-49.0, -13.0, 1.0]


def test_command_modules_registry():
    """Every listed module contributes a subcommand through add_cli(subparsers)."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"check", "demo"} <= set(sub.choices)
    assert "jaxcollide.demo" in cli._COMMAND_MODULES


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
# check: results, against coal


@pytest.fixture(scope="module")
def paper():
    return cli.load_preset("paper")


def test_check_json_against_coal(capsys, paper):
    from test_monitor import coal_pair_distances

    rc, out, err = run_main(capsys, "check", "--robot", "paper", "--deg", FIG10, "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert {"min_distance", "closest_pair", "abort", "threshold", "pairs"} <= set(res)
    pairs = res["pairs"]
    assert [(p["a"], p["b"]) for p in pairs] == paper.pair_names
    ref = coal_pair_distances(paper, np.radians([float(v) for v in FIG10.split(",")]))
    np.testing.assert_allclose([p["distance"] for p in pairs], ref, atol=1e-4)
    assert res["closest_pair"] == ["L6", "L8"]
    assert res["min_distance"] == pytest.approx(ref.min(), abs=1e-4)
    thr = pair_thresholds(paper, cli.DEFAULT_PERIOD)
    np.testing.assert_allclose([p["threshold"] for p in pairs], thr)
    assert res["abort"] == bool(np.any(ref < thr)) and res["abort"] is False
    k = paper.pair_names.index(tuple(res["critical_pair"]))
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
    from jaxcollide._xla import default_cache_dir

    monkeypatch.setenv("JAXCOLLIDE_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("JAXCOLLIDE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert default_cache_dir() == tmp_path / "x" / "jaxcollide" / "xla"


def test_installed_script_fills_the_cache_and_reads_it_back(tmp_path):
    """``jaxcollide check`` with its own cache directory writes compiled programs there; a second
    command line in a fresh process gives the same answer and loads them (JAX's cache-hit event)."""
    cache = tmp_path / "xla"
    drop = ("JAXCOLLIDE_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")  # ours, not an inherited one
    env = {k: v for k, v in os.environ.items() if k not in drop}
    # Every program cached, however fast this machine compiles it.
    env.update(
        JAXCOLLIDE_CACHE_DIR=str(cache),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        PYTHONWARNINGS="ignore",
    )
    args = ["check", "--robot", "paper", "--deg", FIG10, "--json"]
    first = subprocess.run(
        [str(SCRIPT), *args], capture_output=True, text=True, timeout=300, env=env
    )
    assert first.returncode == 0, first.stderr
    assert any(cache.iterdir()), "nothing written to the cache"
    probe = (
        "import sys, jax; hits = []\n"
        "jax.monitoring.register_event_listener(\n"
        "    lambda e, **k: hits.append(e) if e == '/jax/compilation_cache/cache_hits' else None)\n"
        "from jaxcollide import cli\n"
        f"rc = cli.main({args!r})\n"
        "print('hits', len(hits), file=sys.stderr); sys.exit(rc)\n"
    )
    second = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, env=env
    )
    assert second.returncode == 0, second.stderr
    assert json.loads(second.stdout) == json.loads(first.stdout)
    hits = int(second.stderr.strip().splitlines()[-1].split()[1])
    assert hits >= 1, second.stderr[-2000:]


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
