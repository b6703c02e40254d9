"""Compile times of the public jitted functions, with and without ``--xla_cpu_use_fusion_emitters=false``.

The evidence for the choice made in ``jaxcollide/xla.py``. Two variants, each case in its own fresh
subprocess (XLA reads ``XLA_FLAGS`` once, when its backend starts; a fresh process also means no
in-memory compilation cache, and the persistent cache is off):

* **emitters off** (jaxcollide's default): ``import jaxcollide`` appends the flag to ``XLA_FLAGS``;
* **emitters on** (XLA's default): ``JAXCOLLIDE_KEEP_XLA_FLAGS=1`` and the flag removed.

Cases (float32): ``signed_distance`` of N cylinder pairs (one jitted call over batched Cylinders),
its gradient w.r.t. every field (``vmap(grad)``), ``min_distance`` of the paper arm for B
configurations and its gradient w.r.t. q (``vmap(grad)``), and building ``Monitor(paper,
control_period=0.1)`` (it compiles its single-configuration step when built: two executables).
Compile = trace + lower + XLA compile (``jax.jit(f).lower(...).compile()``); run = median of warm
calls of the compiled executable, on the same inputs, so the variants' run speeds compare too.
A case that exceeds the per-case limit is killed and reported as "> limit".

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): every cell is a fresh process
that compiles from scratch, so the run is bounded by ``--budget`` (``DEFAULT_BUDGET`` seconds for all
cells, about 70 % of that limit) and ``--limit`` (40 s per cell). The cells of the setting the library
uses for each function (``LIBRARY``) run first, then the other variant of each, so a spent budget
cuts cells of the other variant, which then say "not run (time budget spent)". Every case:
``--budget 400 --limit 120``.

Run: ``.venv/bin/python benchmarks/compile_times.py`` (``--tiny`` for a smoke run, ``--limit S``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TITLE = "Compile times"
CASES = ("sd_cyl", "sd_cyl_grad", "min_distance", "min_distance_grad", "monitor")
LABELS = {
    "sd_cyl": "`signed_distance`, N cylinder pairs",
    "sd_cyl_grad": "`vmap(grad(signed_distance))`, N cylinder pairs, all fields",
    "min_distance": "`min_distance(paper, q)`, B configurations",
    "min_distance_grad": "`vmap(grad(min_distance))` w.r.t. q, B configurations",
    "monitor": "`Monitor(paper, control_period=0.1)` (compiles its step when built: 2 executables)",
}
VARIANTS = {
    "off": "emitters off (`--xla_cpu_use_fusion_emitters=false`, jaxcollide's default)",
    "on": "emitters on (XLA's default; `JAXCOLLIDE_KEEP_XLA_FLAGS=1`)",
}
FLAG = "--xla_cpu_use_fusion_emitters"
# The variant each function is compiled with by the library itself: its cell runs first (a spent
# budget then cuts the other variant's cells) and is bold in the table. ``min_distance`` on concrete
# arrays compiles with ``forward_options()`` (emitters on) from ``check.EMITTERS_FROM``
# configurations, so with the process default at this script's B = 1,000; the Monitor compiles
# its executables with ``forward_options()`` in either variant.
LIBRARY = {
    "sd_cyl": "off",
    "sd_cyl_grad": "off",
    "min_distance": "off",
    "min_distance_grad": "off",
    "monitor": "off",
}
DEFAULT_BUDGET = 76.0  # seconds for all cells: ~70 % of run_all.LIMITS[this script]


# ----------------------------------------------------------------------------------------------
# Child: compile and run one case in this process
# ----------------------------------------------------------------------------------------------


def _case(name: str, n: int):
    """(function to jit, example args) for a case; the function is what a user would jit."""
    import _common as C
    import jax
    import jax.numpy as jnp

    from jaxcollide import Cylinder
    from jaxcollide.geometry.distance import signed_distance

    if name.startswith("sd_cyl"):
        args = tuple(jnp.asarray(a) for a in C.random_cylinder_pairs(n, seed=1))

        def sd(p0a, p1a, ra, p0b, p1b, rb):
            return signed_distance(Cylinder(p0a, p1a, ra), Cylinder(p0b, p1b, rb))

        if name == "sd_cyl":
            return sd, args
        return jax.vmap(jax.grad(sd, argnums=tuple(range(6)))), args

    from jaxcollide.check import min_distance
    from jaxcollide.model_file import load_robot

    robot = load_robot("paper")
    q = jnp.asarray(C.random_configs(robot, n, seed=1))
    if name == "min_distance":
        return (lambda q: min_distance(robot, q)), (q,)
    if name == "min_distance_grad":
        return jax.vmap(jax.grad(lambda q: min_distance(robot, q))), (q,)
    raise ValueError(f"unknown case {name!r}")


def child(name: str, n: int) -> dict:
    import _common as C
    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    out = {"case": name, "n": n, "xla_flags": os.environ.get("XLA_FLAGS", "")}
    if name == "noop":  # the smoke test's case: checks the variant plumbing in seconds
        import jax.numpy as jnp

        compiled, out["compile_s"] = C.compile_fn(jnp.sin, jnp.ones(n))
        out["run_s"] = C.time_fn(compiled, jnp.ones(n), repeats=3, min_time=0.01)["median"]
        return out
    if name == "monitor":
        import numpy as np

        from jaxcollide.model_file import load_robot
        from jaxcollide.monitor import Monitor

        robot = load_robot("paper")
        t0 = time.perf_counter()
        mon = Monitor(robot, control_period=0.1)
        out["compile_s"] = time.perf_counter() - t0
        qs = C.random_configs(robot, 2000, seed=2).astype(np.float32)
        lat = C.time_each(lambda q: mon.step(q).abort, list(qs))
        out["run_s"] = lat["median"]
        return out
    fn, args = _case(name, n)
    compiled, out["compile_s"] = C.compile_fn(fn, *args)
    out["run_s"] = C.time_fn(compiled, *args, repeats=5, min_time=0.2, max_time=10)["median"]
    return out


# ----------------------------------------------------------------------------------------------
# Parent: one subprocess per (variant, case)
# ----------------------------------------------------------------------------------------------


def variant_env(variant: str) -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    flags = " ".join(f for f in env.get("XLA_FLAGS", "").split() if not f.startswith(FLAG))
    env["XLA_FLAGS"] = flags
    env.pop("JAXCOLLIDE_KEEP_XLA_FLAGS", None)
    if variant == "on":
        env["JAXCOLLIDE_KEEP_XLA_FLAGS"] = "1"
    return env


def run_case(variant: str, name: str, n: int, limit: float) -> dict:
    cmd = [sys.executable, str(HERE / "compile_times.py"), "--child", name, "--n", str(n)]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(
            cmd, env=variant_env(variant), capture_output=True, text=True, timeout=limit
        )
    except subprocess.TimeoutExpired:
        return {"case": name, "timeout": limit}
    wall = time.perf_counter() - t0
    for line in reversed(p.stdout.splitlines()):
        if line.startswith("{"):
            res = json.loads(line)
            res["wall_s"] = wall
            return res
    return {"case": name, "error": (p.stderr.strip().splitlines() or ["no output"])[-1][:200]}


def _cell(r: dict, key: str) -> str:
    import _common as C

    if "timeout" in r:
        return f"> {r['timeout']:.0f} s (killed)" if key == "compile_s" else "—"
    if "error" in r:
        msg = r["error"] if r["error"].startswith("not run") else f"error: {r['error']}"
        return msg if key == "compile_s" else "—"
    return C.fmt_s(r[key])


def markdown(results: dict, sizes: dict, limit: float, command: str) -> str:
    import _common as C

    rows = []
    for name in CASES:
        off, on = results["off"][name], results["on"][name]
        label = (
            LABELS[name].replace(" N ", f" N = {sizes['N']} ").replace(" B ", f" B = {sizes['B']} ")
        )
        if name == "monitor":
            label += "; run = one step, NumPy in → bool out"
        ratio = "—"
        if "compile_s" in off and "compile_s" in on:
            ratio = f"{on['compile_s'] / off['compile_s']:.2g}×"
        elif "compile_s" in off and "timeout" in on:
            ratio = f"> {on['timeout'] / off['compile_s']:.2g}×"
        cells = {v: _cell(results[v][name], "compile_s") for v in VARIANTS}
        lib = LIBRARY[name]
        if "compile_s" in results[lib][name]:
            cells[lib] = f"**{cells[lib]}**"
        rows.append(
            [
                label,
                cells["off"],
                cells["on"],
                ratio,
                _cell(off, "run_s"),
                _cell(on, "run_s"),
            ]
        )
    seen = {
        v: next((r.get("xla_flags") for r in results[v].values() if "xla_flags" in r), "?")
        for v in VARIANTS
    }
    return "\n".join(
        [
            f"Command: `{command}` ({C.load_note()}). Each cell is a fresh subprocess (no compilation "
            f"cache); compile = trace + lower + XLA compile; run = median of warm calls; per-case "
            f"limit {limit:.0f} s. XLA_FLAGS seen by the children: off = `{seen['off'] or '(empty)'}`, "
            f"on = `{seen['on'] or '(empty)'}`.",
            "",
            C.table(
                [
                    "function (float32)",
                    "compile, emitters off",
                    "compile, emitters on",
                    "on / off",
                    "run, off",
                    "run, on",
                ],
                rows,
            ),
            "",
            f"Variants: off = {VARIANTS['off']}; on = {VARIANTS['on']}. Bold: the setting the "
            "library compiles that function with (a concrete call of `min_distance` compiles with "
            "`jaxcollide.xla.forward_options()`, the emitters on for that one program, from "
            "`jaxcollide.check.EMITTERS_FROM` = 1,024 configurations; the "
            "Monitor builds its executables that way in both variants); those cells run first, "
            "so a spent time budget cuts the other variant's. Target: every public jitted "
            "function compiles in ≤ 10 s.",
        ]
    )


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", choices=(*CASES, "noop"), help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=1000, help=argparse.SUPPRESS)
    ap.add_argument("--tiny", action="store_true", help="tiny sizes, emitters-off only cases")
    ap.add_argument("--limit", type=float, default=40.0, help="seconds per case before killing it")
    ap.add_argument(
        "--budget", type=float, default=DEFAULT_BUDGET, help="seconds for all cases together"
    )
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated subset of cases")
    ap.add_argument("--results", type=Path, default=None, help="markdown file to update")
    ap.add_argument("--no-write", action="store_true", help="print only; touch no file")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.n)))
        return {}
    import _common as C

    sizes = {"N": 16, "B": 4} if args.tiny else {"N": 10_000, "B": 1_000}
    cases = [c for c in args.cases.split(",") if c]
    results: dict = {v: {} for v in VARIANTS}
    t0 = time.perf_counter()
    walls: list[float] = []
    # The library's own setting of every case first, then the other variant of each.
    order = [(name, LIBRARY[name]) for name in CASES]
    order += [(name, v) for name in CASES for v in VARIANTS if v != LIBRARY[name]]
    for name, v in order:
        left = args.budget - (time.perf_counter() - t0)
        # Do not start a cell the budget would cut short: it needs about as long as the other
        # variant of the same case (or the longest cell so far), and 10 s at least.
        other = results[next(u for u in VARIANTS if u != v)].get(name, {}).get("wall_s")
        need = max(10.0, other or 0.0, 0.0 if other else max(walls, default=0.0))
        if name not in cases or left < need:
            why = "not run" if name not in cases else "not run (time budget spent)"
            results[v][name] = {"case": name, "error": why}
            continue
        n = sizes["N"] if name.startswith("sd_cyl") else sizes["B"]
        r = run_case(v, name, n, min(args.limit, left))
        results[v][name] = r
        walls.append(r.get("wall_s", r.get("timeout", 0.0)))
        print(f"[compile_times] {v:3s} {name:18s} {r}", flush=True)
    text = markdown(results, sizes, args.limit, C.command_line())
    print(f"## {TITLE}\n\n{text}")
    if not args.no_write:
        C.save_json("compile_times", {"sizes": sizes, "results": results})
        C.write_section(TITLE, text, args.results or C.RESULTS)
    return results


if __name__ == "__main__":
    main()
