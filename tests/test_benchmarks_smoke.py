"""Smoke tests of the benchmark machinery (benchmarks/): they import, run at tiny sizes, and the
helpers compute what they claim. No timing claim is asserted here (those live in RESULTS.md).

Covered: run_all's contract (sections written by scripts, failed and timed-out scripts flagged,
stale sections marked, header facts), compile_times' two XLA_FLAGS variants reaching their
subprocesses, machine_limit at tiny sizes, the jaxpr operation counter on functions counted by hand,
the peers' pinocchio / MuJoCo models of the paper arm placed exactly where jaxcollide's FK puts the
shapes, the coal and python-fcl Python loops against pinocchio's computeDistances, and the
markdown of peers.py and compile_times.py from given results.
"""

from __future__ import annotations

import math
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import _common as C  # noqa: E402
import compile_times  # noqa: E402
import machine_limit  # noqa: E402
import peers  # noqa: E402
import run_all  # noqa: E402


@pytest.fixture(scope="module")
def robot():
    from jaxcollide.model_file import load_robot

    return load_robot("paper")


# ----------------------------------------------------------------------------------------------
# run_all


def test_run_all_contract(tmp_path):
    bench = tmp_path / "bench"
    bench.mkdir()
    writer = """
        import os, pathlib
        p = pathlib.Path(os.environ["JAXCOLLIDE_BENCH_RESULTS"])
        text = p.read_text() if p.exists() else ""
        p.write_text(text + "\\n## {title}\\n\\nfresh {title}\\n")
    """
    (bench / "a_writer.py").write_text(textwrap.dedent(writer.format(title="Alpha")))
    (bench / "b_fails.py").write_text("import sys\nsys.exit(3)\n")
    (bench / "c_sleeps.py").write_text("import time\ntime.sleep(60)\n")
    (bench / "_helper.py").write_text("raise SystemExit('helpers are not run')\n")
    results = tmp_path / "RESULTS.md"
    results.write_text("# old header\n\n## Beta\n\nold beta numbers\n")
    rc = run_all.main(
        [
            "--bench-dir",
            str(bench),
            "--results",
            str(results),
            "--budget",
            "60",
            "--max-per-script",
            "3",
        ]
    )
    assert rc == 1  # two scripts failed
    text = results.read_text()
    header, sections = C.split_sections(text)
    titles = [t for t, _ in sections]
    assert titles == ["Alpha", "Beta"]  # written sections first, in script order
    body = dict(sections)
    assert "fresh Alpha" in body["Alpha"] and run_all.NOT_REGENERATED not in body["Alpha"]
    assert run_all.NOT_REGENERATED in body["Beta"] and "old beta numbers" in body["Beta"]
    assert "old header" not in header
    for fact in ("CPU", "cores", "memory", "XLA_FLAGS", "jax 0.", "numpy", "GPU"):
        assert fact in header, fact
    assert "exit 3" in header and "timed out" in header and "_helper" not in header
    # A second run keeps exactly one stale note on Beta and credits Alpha again.
    run_all.main(["--bench-dir", str(bench), "--results", str(results), "--only", "a_writer"])
    body = dict(C.split_sections(results.read_text())[1])
    assert body["Beta"].count(run_all.NOT_REGENERATED) == 1


def test_run_all_order_lists_every_script():
    names = run_all.scripts(BENCH)
    assert "run_all.py" not in names and "_common.py" not in names
    mine = ["machine_limit.py", "compile_times.py", "peers.py"]
    assert all(n in names for n in mine)
    # machine_limit first (peers.py reads its JSON), peers last among the fixed order
    assert names.index("machine_limit.py") < names.index("peers.py")


def test_run_all_limits_fit_the_budget_and_script_budgets_fit_the_limits():
    import re

    present = run_all.scripts(BENCH)
    total = sum(run_all.LIMITS.get(s, run_all.DEFAULT_LIMIT) for s in present)
    assert total <= run_all.BUDGET  # every script gets its whole limit
    for s in present:
        m = re.search(r"^DEFAULT_BUDGET = ([0-9.]+)", (BENCH / s).read_text(), re.M)
        if m:  # a script's own budget leaves >= 25 % of its make-bench limit as margin
            assert float(m.group(1)) <= 0.75 * run_all.LIMITS[s], s


# ----------------------------------------------------------------------------------------------
# helpers


def test_budget_and_sized_timing():
    import time

    # A budget counts from the process start: a test worker may be older than any fixed budget.
    b = C.Budget(100.0)
    assert 0 < b.spent() and abs(b.spent() - C.process_age()) < 1.0
    assert b.fits(1.0) == (b.left() >= 1.0) and not b.fits(1e9)
    young = C.Budget(C.process_age() + 100.0)
    assert young.spent() < young.seconds and young.fits(1.0) and not young.fits(1e9)
    assert "not run" in b.why(5.0) and "100 s budget" in b.why(5.0)
    assert C.Budget(0).fits(1e9) and C.Budget(None).left() == float("inf")
    one = C.time_sized(lambda: time.sleep(0.02), single_above=0.01)
    assert one["single"] and one["samples"] == 1 and one["median"] >= 0.02
    many = C.time_sized(lambda: None, single_above=1.0, repeats=3, min_time=0.0)
    assert not many["single"] and many["samples"] == 3


def test_write_section_replaces_in_place(tmp_path):
    p = tmp_path / "R.md"
    C.write_section("One", "first", p)
    C.write_section("Two", "second", p)
    C.write_section("One", "replaced\n\n```\n## not a section\n```", p)
    _, sections = C.split_sections(p.read_text())
    assert [t for t, _ in sections] == ["One", "Two"]
    assert "replaced" in sections[0][1] and "first" not in p.read_text()


def test_jaxpr_ops_counts_by_hand():
    def f(x, w):
        def body(c, _):
            return c * 2.0 + 1.0, None  # 2 flops per element per step

        y, _ = jax.lax.scan(body, x, None, length=5)
        return jnp.sqrt(y) @ w  # 4 transcendentals; dot (1x4)@(4x3): 2*3*4 flops

    ops = C.jaxpr_ops(f, jnp.ones((1, 4)), jnp.ones((4, 3)))
    assert ops["flops"] == 5 * 2 * 4 + 2 * 3 * 4
    assert ops["transcendentals"] == 4
    assert ops["unknown_loops"] == 0


def test_time_fn_and_formatting():
    import time

    t = C.time_fn(lambda: time.sleep(0.002), repeats=3, min_time=0.0)
    assert t["median"] >= 0.002 and t["samples"] >= 3
    assert C.fmt_s(2.5e-6) == "2.5 µs" and C.fmt_s(3e-8) == "30 ns" and C.fmt_s(1.5) == "1.5 s"
    assert C.fmt_n(1_000_000) == "1e6" and C.fmt_n(100) == "100"


# ----------------------------------------------------------------------------------------------
# the scripts at tiny sizes


def test_machine_limit_tiny():
    res = machine_limit.main(["--tiny", "--no-write"])
    for k in ("matmul_numpy", "matmul_jax", "fma_jax", "bw_numpy", "bw_jax"):
        assert math.isfinite(res[k]) and res[k] > 0, k
    assert res["peak_flops"] >= res["fma_jax"]
    assert "GFLOP/s" in machine_limit.markdown(res, "cmd")


def test_compile_times_variants_reach_subprocesses():
    off = compile_times.run_case("off", "noop", 8, limit=60)
    on = compile_times.run_case("on", "noop", 8, limit=60)
    assert "--xla_cpu_use_fusion_emitters=false" in off["xla_flags"], off
    assert "xla_cpu_use_fusion_emitters" not in on["xla_flags"], on
    assert off["compile_s"] > 0 and on["run_s"] > 0
    fake = {v: {c: dict(off, case=c) for c in compile_times.CASES} for v in ("off", "on")}
    fake["on"]["monitor"] = {"case": "monitor", "timeout": 60.0}
    text = compile_times.markdown(fake, {"N": 8, "B": 2}, 60.0, "cmd")
    assert "> 60 s (killed)" in text and "N = 8" in text and "B = 2" in text
    # The library's own setting is bold: emitters off for the kernels, and for min_distance at
    # the script's B (below check.EMITTERS_FROM configurations).
    cols = {
        line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:4]]
        for line in text.splitlines()
        if line.startswith("| `")
    }
    md = next(v for k, v in cols.items() if k.startswith("`min_distance(paper"))
    sd = next(v for k, v in cols.items() if k.startswith("`signed_distance`"))
    assert md[0].startswith("**") and not md[1].startswith("**"), md
    from jaxcollide.check import EMITTERS_FROM

    assert compile_times.LIBRARY["min_distance"] == ("on" if 1000 >= EMITTERS_FROM else "off")
    assert sd[0].startswith("**") and not sd[1].startswith("**"), sd


def test_peer_models_place_shapes_like_jaxcollide(robot):
    import mujoco

    q = C.random_configs(robot, 3, seed=3).astype(np.float64)
    Ts = np.asarray(robot.fk(jnp.asarray(q, jnp.float32)), np.float64)
    pm = peers.PinocchioModel(robot)
    mj = mujoco.MjModel.from_xml_string(peers.mjcf(robot, "capsule"))
    md = mujoco.MjData(mj)
    qadr = [mj.jnt_qposadr[mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, n)]
            for n in robot.joint_names]  # fmt: skip
    for k in range(len(q)):
        oMg = pm.placements(pm.q(q[k]))
        md.qpos[qadr] = q[k]
        mujoco.mj_kinematics(mj, md)
        for (b, s), g in pm.geom.items():
            want = Ts[k, robot.body_frame[b]] @ peers._shape_pose(robot.bodies[b].shapes[s])[0]
            np.testing.assert_allclose(oMg[g].homogeneous, want, atol=1e-5)
            gid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, f"g{b}_{s}")
            np.testing.assert_allclose(md.geom_xpos[gid], want[:3, 3], atol=1e-5)
            np.testing.assert_allclose(md.geom_xmat[gid].reshape(3, 3), want[:3, :3], atol=1e-5)
    assert len(pm.pairs) == robot.n_shape_pairs


def test_python_loops_match_compute_distances(robot):
    pm = peers.PinocchioModel(robot)
    q = C.random_configs(robot, 3, seed=4).astype(np.float64)
    coal_run, fcl_run = peers.coal_loop(pm), peers.fcl_loop(pm)
    for x in q:
        qp = pm.q(x)
        ref = pm.distances(qp)
        mine = np.full(len(robot.pairs), np.inf)
        np.minimum.at(mine, pm.pair_of, np.asarray(coal_run(qp)))
        # same library, same shapes; pinocchio's own requests use other GJK tolerances (~µm)
        np.testing.assert_allclose(mine, ref, atol=2e-5)
        fcl_d = np.full(len(robot.pairs), np.inf)
        np.minimum.at(fcl_d, pm.pair_of, np.asarray(fcl_run(qp)))
        sep = ref > 0.01
        # python-fcl's cylinder distances are off by up to millimetres (speed-only row)
        np.testing.assert_allclose(fcl_d[sep], ref[sep], atol=0.02)


def test_peers_markdown_from_results():
    row = {"n": 1, "compile_s": 1.0, "xla_mib": 0.1, "median_s": 1e-4, "per_config_s": 1e-4}
    big = dict(row, n=1_000_000, chunked=100, per_config_s=2e-6, median_s=2.0)
    big.pop("compile_s")
    ours = {k: [dict(row, rss_mib=300), dict(big, rss_mib=400)] for k in (
        "pair distances", "min distance", "abort (any pair < its threshold)",
        "min distance: value and gradient")}  # fmt: skip
    res = {
        "robot": "25 checked body pairs, 37 shape pairs",
        "n_max": 1_000_000,
        "n_peer": 500,
        "monitor": {"n": 100, "median": 1e-5, "p90": 2e-5, "p99": 3e-5, "build_s": 2.0},
        "jaxcollide": ours,
        "peers": {
            "pinocchio + coal computeDistances": 4e-5,
            "pinocchio + coal computeCollisions (stop at first)": 1e-5,
            "coal.distance in a Python loop": 2e-4,
            "python-fcl distance in a Python loop": "not installed (x)",
            "_agreement": {"max_abs_diff_separated": 1e-5, "pairs_compared": 9, "abort_agree": 1},
        },
        "mjx": {"cylinder": {"error": "boom", "rows": []}},
        "machine": {"peak_flops": 1e10, "peak_bw": 1e10},
        "ops": {
            k: {
                "jaxpr": {"flops": 1e4, "transcendentals": 10, "unknown_loops": 1},
                "xla_flops": 1e4,
                "xla_transcendentals": 5,
                "xla_bytes": 1e3,
            }
            for k in ("pair distances", "min distance")
        },
    }
    text = peers.markdown(res, "cmd")
    for s in ("1e6 (100 × 1e4 calls, 1 run)", "Monitor", "did not run: boom", "VAMP", "not measured by us",
              "≥ 1e+04", "differ by at most 1.00e-05 m", "no GPU rows"):  # fmt: skip
        assert s in text, s
    # ratio column: ours at batch 1 (1e-4) / computeDistances (4e-5) = 2.5
    assert "| pinocchio + coal computeDistances | 40 µs | 2.5 | 0.05 |" in text
