"""Throughput of the collision matrix and the self-collision maps on the paper's arm.

    .venv/bin/python benchmarks/maps.py [--samples 1000000] [--sharded]

Measures, on the default device (this machine's CPU): configurations per second of

- the collision matrix's sampling pass (``method="bounds"``: outer and inner capsule twins of the 28
  non-adjacent pairs) and its adversarial search, at ``--samples`` samples;
- a joint-space slice of ``--samples`` cells (a square grid) and a workspace map of ``--samples``
  samples, both with the capsule lower bound (``method="lower"``);
- a small exact-kernel joint slice, for the cost of the exact cylinder kernel;
- a streamed run to disk with its peak RSS, and with ``--sharded`` the same collision-matrix and
  workspace runs sharded over 4 forced host devices
  (``XLA_FLAGS=--xla_force_host_platform_device_count=4``, in a subprocess that compiles everything
  again).

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): ``--samples`` defaults to
131,072 (two chunks), and the floor asked for (1e6 samples in <= 10 s) is judged from the measured
rate; ``--samples 1000000`` runs the issue's size. The sharded rows are opt-in (``--sharded``).

Compile time is separated from run time: every job runs once on a small count with the same chunk
size first (the compiled chunk step is cached), then the timed run reuses it. Writes the section
``## Maps and collision matrix`` of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import _common as C
import numpy as np

from jaxcollide.collision_matrix import collision_matrix
from jaxcollide.maps import joint_slice, workspace_map
from jaxcollide.model_file import load_robot

CHUNK = 65536


def timed(label, fn, warm):
    t0 = time.perf_counter()
    warm()
    t_warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0, t_warm


def run_jobs(n: int, sharded: bool) -> dict:
    from jaxcollide.sharding import batch_mesh

    robot = load_robot("paper")
    mesh = batch_mesh() if sharded else None
    res = round(np.sqrt(n))
    out = {}
    m, t, tw = timed(
        "acm",
        lambda: collision_matrix(robot, n, seed=0, chunk=CHUNK, mesh=mesh),
        lambda: collision_matrix(robot, CHUNK, seed=1, chunk=CHUNK, mesh=mesh),
    )
    out["acm"] = dict(n=n, seconds=m.seconds["sampling"], adversarial=m.seconds.get("adversarial"),
                      first_small_run=tw, counts=m.counts(), clearance=m.clearance,
                      flagged=m.flagged)  # fmt: skip
    _, t, tw = timed(
        "workspace",
        lambda: workspace_map(robot, n, res=32, method="lower", chunk=CHUNK, mesh=mesh),
        lambda: workspace_map(robot, CHUNK, res=32, method="lower", chunk=CHUNK, mesh=mesh),
    )
    out["workspace"] = dict(n=n, seconds=t, first_small_run=tw)
    if not sharded:
        _, t, tw = timed(
            "slice",
            lambda: joint_slice(robot, (1, 2), res=res, method="lower", chunk=CHUNK),
            lambda: joint_slice(robot, (1, 2), res=256, method="lower", chunk=CHUNK),
        )
        out["slice"] = dict(n=res * res, seconds=t, first_small_run=tw)
        # Exact kernels: a 32 x 32 slice (compile, then the same slice again).
        e, t, tw = timed(
            "slice_exact",
            lambda: joint_slice(robot, (1, 2), res=32, method="exact", chunk=1024),
            lambda: joint_slice(robot, (1, 2), res=32, method="exact", chunk=1024),
        )
        out["slice_exact"] = dict(n=32 * 32, seconds=t, first_small_run=tw)
        lo = joint_slice(robot, (1, 2), res=32, method="lower", chunk=1024)
        out["slice_exact"]["lower_minus_exact_max"] = float(
            np.max(lo.min_distance - e.min_distance)
        )
        # Streaming to disk: per-sample positions and distances, memory bounded by the chunk.
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            workspace_map(robot, n, res=32, method="lower", chunk=CHUNK, out_dir=tmp)
            ts = time.perf_counter() - t0
            size = sum(os.path.getsize(os.path.join(tmp, f)) for f in os.listdir(tmp))
        out["stream"] = dict(n=n, seconds=ts, bytes=size, peak_rss_mib=C.peak_rss_mib())
    import jax

    out["devices"] = [str(d) for d in jax.devices()]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2 * CHUNK)
    ap.add_argument("--sharded", action="store_true", help="also 4 forced host devices")
    ap.add_argument(
        "--no-sharded", action="store_true", help="(the default; kept for old commands)"
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--from-json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.from_json:  # rewrite the section from the last run's numbers (no new measurement)
        d = C.load_json("maps")
        cmd = d.get("command", ".venv/bin/python benchmarks/maps.py")
        write(d["single"], d["sharded"], d.get("load", "load average not recorded"), cmd)
        return
    if args.child:
        print(json.dumps(run_jobs(args.samples, sharded=True)))
        return
    load = C.load_note()
    single = run_jobs(args.samples, sharded=False)
    sharded = None
    if args.sharded and not args.no_sharded:
        env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
        env.pop("JAXCOLLIDE_KEEP_XLA_FLAGS", None)
        p = subprocess.run([sys.executable, __file__, "--child", "--samples", str(args.samples)],
                           env=env, capture_output=True, text=True, check=True)  # fmt: skip
        sharded = json.loads(p.stdout.strip().splitlines()[-1])
    command = C.command_line()
    C.save_json("maps", dict(single=single, sharded=sharded, load=load, command=command))
    write(single, sharded, load, command)


def write(single: dict, sharded: dict | None, load: str, command: str) -> None:
    """Write the RESULTS.md section from the measured numbers."""

    def rate(d):
        return f"{d['n'] / d['seconds']:,.0f}"

    rows = [
        ["collision matrix, sampling (bounds: 2 capsule twins, 28 pairs)", f"{single['acm']['n']:,}",
         C.fmt_s(single["acm"]["seconds"]), rate(single["acm"])],
        ["collision matrix, adversarial search (all Never candidates)", "-", "", "-"],
        ["joint slice q2 x q3 (capsule lower bound)", f"{single['slice']['n']:,}",
         C.fmt_s(single["slice"]["seconds"]), rate(single["slice"])],
        ["joint slice q2 x q3, EXACT cylinder kernels", f"{single['slice_exact']['n']:,}",
         C.fmt_s(single["slice_exact"]["seconds"]), rate(single["slice_exact"])],
        ["workspace map of L8, 32^3 voxels (lower bound)", f"{single['workspace']['n']:,}",
         C.fmt_s(single["workspace"]["seconds"]), rate(single["workspace"])],
        ["workspace map streamed to .npy (positions + distances)", f"{single['stream']['n']:,}",
         C.fmt_s(single["stream"]["seconds"]), rate(single["stream"])],
    ]  # fmt: skip
    if not sharded:
        rows += [
            [f"{job}, 4 forced host devices", "-", "not run (`--sharded` runs it)", "-"]
            for job in ("collision matrix sampling", "workspace map")
        ]
    if sharded:
        rows += [
            ["collision matrix sampling, 4 forced host devices", f"{sharded['acm']['n']:,}",
             C.fmt_s(sharded["acm"]["seconds"]), rate(sharded["acm"])],
            ["workspace map, 4 forced host devices", f"{sharded['workspace']['n']:,}",
             C.fmt_s(sharded["workspace"]["seconds"]), rate(sharded["workspace"])],
        ]  # fmt: skip
    acm = single["acm"]
    gap = single["slice_exact"]["lower_minus_exact_max"]
    if gap <= 1e-4:
        bound_note = "<= 0 up to float32 round-off: the lower bound stayed below the exact kernel"
    else:
        bound_note = (
            "POSITIVE: on some cells the exact kernel reported a smaller distance than the capsule "
            "lower bound, which is impossible for exact values (a capsule contains its cylinder); "
            "the exact cylinder kernel needs checking there"
        )
    per_1e6 = acm["seconds"] * 1e6 / acm["n"]
    floor = f"{'met' if per_1e6 <= 10 else 'NOT met'} here ({per_1e6:.0f} s per 1e6 samples"
    if acm["n"] != 1_000_000:
        floor += f", from the rate on {acm['n']:,} samples; `--samples 1000000` times the full size"
    floor += ")"
    adv = acm["adversarial"]
    rows[1][2] = C.fmt_s(adv) if adv else "- (no Never candidate)"
    body = f"""Command: `{command}` — device {single["devices"][0]}, float32, chunk {CHUNK};
{load}. Times exclude compilation (a first run on one chunk compiles the cached chunk step; the
first-run times are in out/bench/maps.json). 4 forced host devices share the same physical cores, so
they show that the sharded path runs, not a speed-up.

{C.table(["job", "configurations", "time", "configurations/s"], rows)}

Collision matrix at {acm["n"]:,} samples: clearance {acm["clearance"]:.3f} m (largest monitor
threshold at T = 0.1 s + 0.05 m); classes {acm["counts"]}; flagged by the adversarial search:
{acm["flagged"] or "none"}. Floor asked for: 1e6 samples in <= 10 s — {floor}. Exact-kernel slice vs lower
bound on the 32 x 32 grid: max(lower - exact) = {gap:.3g} m ({bound_note}). Streaming wrote
{single["stream"]["bytes"] / 2**20:.0f} MiB; peak RSS of the whole benchmark process
{single["stream"]["peak_rss_mib"]:.0f} MiB.
"""
    C.write_section("Maps and collision matrix", body)
    print(body)


if __name__ == "__main__":
    main()
