"""jaxcollide.program_cache: the checks' executables kept on disk between processes.

A second fresh process answers from the files the first left, without tracing or compiling, with
the same values; a file that is damaged or made for another program is ignored; the robot's
fingerprint follows its content, not its identity.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
from test_collision_matrix import synthetic_arm

import jaxcollide as jc
from jaxcollide import check, program_cache
from jaxcollide.geometry import Sphere
from jaxcollide.robot import Body, Robot

CHILD = """
import json, sys
import numpy as np
import jaxcollide as jc
from jaxcollide import program_cache

writes = []
write = program_cache._write
program_cache._write = lambda *a: (writes.append(1), write(*a))
robot = jc.load_robot(sys.argv[1])
q = np.random.default_rng(0).uniform(-3, 3, (8, robot.dof)).astype(np.float32)
out = {
    "min_distance": np.asarray(jc.min_distance(robot, q)).tolist(),
    "below_threshold": np.asarray(jc.below_threshold(robot, q, 0.0)).tolist(),
    "below_threshold_0.05": np.asarray(jc.below_threshold(robot, q, 0.05)).tolist(),
    "self_collision": np.asarray(jc.self_collision(robot, q).distances).tolist(),
    "min_distance_and_grad": [np.asarray(x).tolist() for x in jc.min_distance_and_grad(robot, q)],
}
print(json.dumps({"values": out, "compiled": len(writes)}))
"""


def _child(model: Path, cache: Path) -> dict:
    drop = ("JAXCOLLIDE_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    # Every program goes into JAX's cache too (however short its compile), as long ones do.
    env.update(
        JAXCOLLIDE_CACHE_DIR=str(cache),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        PYTHONWARNINGS="ignore",
    )
    p = subprocess.run(
        [sys.executable, "-c", CHILD, str(model)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_the_programs(tmp_path):
    model = tmp_path / "arm.toml"
    jc.save_robot(synthetic_arm(), model)
    cache = tmp_path / "xla"
    first = _child(model, cache)
    # min_distance, the two below_threshold programs, the report, min_distance_and_grad's two
    assert first["compiled"] == 6
    files = sorted((tmp_path / "xla-programs").glob("*.bin"))
    assert len(files) == 6
    second = _child(model, cache)
    assert second["compiled"] == 0
    assert second["values"] == first["values"]
    # A damaged file is ignored (and removed): that program comes from JAX's cache, same values.
    blob = bytearray(files[0].read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    files[0].write_bytes(bytes(blob))
    third = _child(model, cache)
    assert third["compiled"] == 0 and not files[0].exists()
    assert third["values"] == first["values"]
    # The programs deleted, JAX's compilation cache kept: its executables are used, not written
    # (one that JAX loaded does not serialise whole: a later process failed to run the file).
    for f in files[1:]:
        f.unlink()
    fourth = _child(model, cache)
    assert fourth["compiled"] == 0 and not list((tmp_path / "xla-programs").glob("*.bin"))
    assert fourth["values"] == first["values"]
    assert _child(model, cache)["values"] == first["values"]


def test_fingerprint_follows_content():
    a, b = synthetic_arm(), synthetic_arm()
    assert a is not b
    assert program_cache.fingerprint(a) == program_cache.fingerprint(b)
    tip = a.bodies[-1]
    larger = Body(tip.name, tip.frame, Sphere(tip.shapes[0].center, 0.06))
    c = Robot(a.kinematics, [*a.bodies[:-1], larger], name=a.name)
    assert program_cache.fingerprint(c) != program_cache.fingerprint(a)


@pytest.fixture
def programs(monkeypatch, tmp_path):
    """The program cache on, in a directory of the test's own."""
    d = tmp_path / "programs"
    monkeypatch.setattr(program_cache, "programs_dir", lambda: d)
    return d


def test_damaged_or_foreign_files_are_ignored(programs):
    # A batch shape of this test's own: its program is compiled here, not found in JAX's cache
    # (a program JAX's cache answers is not written; the damaged file is then removed instead).
    q = np.random.default_rng(1).uniform(-3, 3, (9, 3)).astype(np.float32)
    got = np.asarray(jc.min_distance(synthetic_arm(), q))
    (path,) = programs.glob("*.bin")
    want = np.asarray(check.concrete_program(check._min_distance, q)(synthetic_arm(), q, None))
    np.testing.assert_array_equal(got, want)
    good = path.read_bytes()
    for bad in (
        b"",  # empty
        good[: len(good) // 2],  # truncated
        good[:-1] + bytes([good[-1] ^ 1]),  # altered
        b"something else entirely",
    ):
        path.write_bytes(bad)
        np.testing.assert_array_equal(np.asarray(jc.min_distance(synthetic_arm(), q)), want)
        assert not path.exists() or path.read_bytes() != bad  # replaced or removed
        path.write_bytes(good)
    # A whole file written for another program (another key's text) is not loaded.
    assert program_cache._read(path, "another program") is None


def test_off_without_the_cache(monkeypatch):
    monkeypatch.setenv("JAXCOLLIDE_NO_CACHE", "1")
    assert program_cache.programs_dir() is None
    monkeypatch.delenv("JAXCOLLIDE_NO_CACHE")
    assert program_cache.programs_dir() is not None
    prev = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        assert program_cache.programs_dir() is None
    finally:
        jax.config.update("jax_enable_compilation_cache", prev)


def test_later_calls_reuse_the_program(programs, monkeypatch):
    robot = synthetic_arm()
    rng = np.random.default_rng(2)
    q1, q2 = (rng.uniform(-3, 3, (8, 3)).astype(np.float32) for _ in range(2))
    jc.min_distance(robot, q1)
    # A second call with the same shapes neither reads the file nor compiles.
    monkeypatch.setattr(program_cache, "_load", lambda *a: pytest.fail("read the file again"))
    fwd = check.concrete_program(check._min_distance, q2)
    monkeypatch.setattr(fwd, "trace", lambda *a: pytest.fail("traced again"), raising=False)
    want = np.asarray(fwd(synthetic_arm(), q2, None))
    np.testing.assert_array_equal(np.asarray(jc.min_distance(robot, q2)), want)


def test_the_directory_keeps_the_most_recently_used_programs_within_its_size(tmp_path):
    d = tmp_path / "programs"
    d.mkdir()
    now = time.time()
    files = []
    for k in range(5):  # 100 bytes each, the oldest first
        f = d / f"{k}.bin"
        f.write_bytes(bytes(100))
        os.utime(f, (now - 100 + k, now - 100 + k))
        files.append(f)
    stale, fresh = d / "a.tmp", d / "b.tmp"  # an interrupted write, and one in progress
    for f, age in ((stale, 2 * program_cache._STALE_TMP_S), (fresh, 1.0)):
        f.write_bytes(b"x")
        os.utime(f, (now - age, now - age))
    removed = program_cache.prune(d, 300, keep=files[0])
    # The file just written stays whatever its age; the two oldest others go, then the sum fits.
    assert sorted(removed) == sorted([files[1], files[2], stale])
    assert sorted(d.iterdir()) == sorted([files[0], files[3], files[4], fresh])
    assert program_cache.prune(d, 300) == []
    # Larger than the limit on its own: kept when it is the one written.
    assert program_cache.prune(d, 0, keep=files[4]) == [files[0], files[3]]
    assert sorted(d.iterdir()) == sorted([files[4], fresh])


def test_a_load_refreshes_the_file_and_a_write_prunes(programs, monkeypatch):
    # Batch shapes of this test's own (as in test_damaged_or_foreign_files_are_ignored): compiled
    # here, so written.
    q = np.random.default_rng(3).uniform(-3, 3, (13, 3)).astype(np.float32)
    jc.min_distance(synthetic_arm(), q)
    (path,) = programs.glob("*.bin")
    old = time.time() - 1e5
    os.utime(path, (old, old))
    jc.min_distance(synthetic_arm(), q)  # a new robot object: the program is loaded from the file
    assert path.stat().st_mtime > old + 1e4
    # A write beyond the limit removes the older files (here the one loaded above).
    monkeypatch.setattr(program_cache, "MAX_BYTES", path.stat().st_size)
    os.utime(path, (old, old))
    jc.min_distance(synthetic_arm(), q[:11])
    (newer,) = programs.glob("*.bin")
    assert newer != path
    assert program_cache.prune(programs / "absent", 0) == []  # a directory that is not there


def test_a_file_that_cannot_be_removed_is_left_in_place(programs, monkeypatch):
    # A read-only programs directory: a stale file cannot be removed, and the check still answers.
    q = np.random.default_rng(4).uniform(-3, 3, (10, 3)).astype(np.float32)
    want = np.asarray(jc.min_distance(synthetic_arm(), q))
    (path,) = programs.glob("*.bin")

    def refuse(self, missing_ok=False):
        raise PermissionError(f"read-only: {self}")

    monkeypatch.setattr(Path, "unlink", refuse)
    monkeypatch.setattr(program_cache, "_write", lambda *a: None)

    # A file that loads but does not run.
    def broken(*a):
        raise jax.errors.JaxRuntimeError("stale executable")

    monkeypatch.setattr(program_cache, "_load", lambda *a: broken)
    np.testing.assert_array_equal(np.asarray(jc.min_distance(synthetic_arm(), q)), want)
    assert path.exists()
    # A file JAX's own cache made useless (its compile counted as a JAX cache hit).
    monkeypatch.setattr(program_cache, "_load", lambda *a: None)
    lowered = []
    compile_lowered = program_cache._compile

    def answered_by_jax_cache(low, *rest):
        lowered.append(low)
        compile_lowered_low = low.compile

        def counted():
            program_cache._JAX_CACHE_HITS.n = program_cache._hits() + 1
            return compile_lowered_low()

        return compile_lowered(type("Lowered", (), {"compile": staticmethod(counted)}), *rest)

    monkeypatch.setattr(program_cache, "_compile", answered_by_jax_cache)
    np.testing.assert_array_equal(np.asarray(jc.min_distance(synthetic_arm(), q)), want)
    assert len(lowered) == 1 and path.exists()


def test_min_distance_and_grad_runs_two_programs_compiled_side_by_side(programs, monkeypatch):
    q = np.random.default_rng(5).uniform(-3, 3, (12, 3)).astype(np.float32)
    q[3] = np.nan
    d, g = jc.min_distance_and_grad(synthetic_arm(), q)
    assert len(list(programs.glob("*.bin"))) == 2  # the search, the gradient at its witness
    # The one program of both (what a traced call runs) gives the same values and gradients.
    d1, g1 = check._min_distance_and_grad_jit(synthetic_arm(), q, None)
    np.testing.assert_allclose(np.asarray(d), np.asarray(d1), atol=1e-6)
    np.testing.assert_allclose(np.asarray(g), np.asarray(g1), atol=1e-5)
    assert np.isnan(np.asarray(d)[3]) and np.isnan(np.asarray(g)[3]).all()
    assert np.isfinite(np.asarray(g)[[0, 1, 2, 4]]).all()
    # A new robot object loads both from their files: nothing is compiled.
    monkeypatch.setattr(program_cache, "_compile", lambda *a: pytest.fail("compiled again"))
    d2, g2 = jc.min_distance_and_grad(synthetic_arm(), q)
    np.testing.assert_array_equal(np.asarray(d2), np.asarray(d))
    np.testing.assert_array_equal(np.asarray(g2), np.asarray(g))


def test_run_chain_raises_the_first_programs_compile_error(programs, monkeypatch):
    # The first program compiles on a worker thread: its error reaches the caller.
    q = np.random.default_rng(6).uniform(-3, 3, (14, 3)).astype(np.float32)
    compile_lowered = program_cache._compile

    def fail_first(lowered, path, text):
        if "select_with_witness" in text:
            raise RuntimeError("compile failed")
        return compile_lowered(lowered, path, text)

    monkeypatch.setattr(program_cache, "_compile", fail_first)
    with pytest.raises(RuntimeError, match="compile failed"):
        jc.min_distance_and_grad(synthetic_arm(), q)
