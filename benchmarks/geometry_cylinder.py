"""The exact cylinder kernels, batched, against coal's distance on the same pairs.

``jax.jit(jax.vmap(kernel))`` on float32 arrays (the kernels of :mod:`jaxcollide.geometry.cylinder`
called directly, without the dispatch of ``signed_distance``), warm, ``block_until_ready``, median of
several runs, at 1, 1e3 and 1e6 pairs; compile time reported apart. coal's ``coal.distance`` runs on
the same pairs from a Python loop (so its figure includes Python call overhead). XLA's static flop
count per pair is reported as well; it counts each ``fori_loop`` body once, so the true count is
higher (see the note written with the table).

Run: ``.venv/bin/python benchmarks/geometry_cylinder.py`` (``--sizes 1 1000`` for a quick run,
``--no-write`` to leave RESULTS.md alone).
"""

from __future__ import annotations

import argparse

import _common as C
import jax
import numpy as np
from geometry import random_shapes, time_coal

from jaxcollide.geometry import cylinder as cyl

TITLE = "Geometry: cylinder kernels"


def _args(kind_a, A, B, n):
    if kind_a == "sphere":
        fa = [A.center[:n], A.radius[:n]]
    else:
        fa = [A.p0[:n], A.p1[:n], A.radius[:n]]
    return [np.asarray(x) for x in (*fa, B.p0[:n], B.p1[:n], B.radius[:n])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 1000, 1_000_000])
    ap.add_argument("--coal-pairs", type=int, default=2000)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    limit = C.load_json("machine_limit") or {}
    peak = limit.get("peak_flops")
    nmax = max(args.sizes)
    rows = []
    for kind_a, kernel in (
        ("cylinder", cyl.cylinder_cylinder),
        ("capsule", cyl.capsule_cylinder),
        ("sphere", cyl.sphere_cylinder),
    ):
        A = random_shapes(kind_a, nmax, rng, 0.0)
        B = random_shapes("cylinder", nmax, rng, 0.6)
        fn = jax.jit(jax.vmap(kernel))
        per, compile_s, flops = {}, None, float("nan")
        for n in args.sizes:
            x = _args(kind_a, A, B, n)
            exe, cs = C.compile_fn(fn, *x)
            if n == nmax:
                compile_s = cs
                flops = C.xla_cost(exe).get("flops", float("nan")) / n
            per[n] = C.time_fn(exe, *x, repeats=5, max_time=30.0)["median"] / n
        coal_s = time_coal(A, B, min(args.coal_pairs, nmax))
        big = per[nmax]
        rate = flops / big
        rows.append(
            [
                f"{kind_a}–cylinder",
                *(C.fmt_s(per[n]) for n in args.sizes),
                C.fmt_s(compile_s),
                C.fmt_s(coal_s),
                f"{coal_s / big:.1f}×",
                f"{flops:.0f}",
                f"{rate / 1e9:.1f}" + (f" ({100 * rate / peak:.0f}% of peak)" if peak else ""),
            ]
        )
        print(rows[-1], flush=True)
    sizes = [C.fmt_n(n) for n in args.sizes]
    headers = [
        "pair",
        *(f"per pair @ {s}" for s in sizes),
        f"compile ({sizes[-1]})",
        "coal.distance per pair (Python loop)",
        f"coal / ours @ {sizes[-1]}",
        "XLA flops/pair (static)",
        f"GFLOP/s @ {sizes[-1]} (static count)",
    ]
    peak_txt = (
        f"Machine peak: {peak / 1e9:.1f} GFLOP/s, the best rate measured by `machine_limit.py`."
        if peak
        else "No machine_limit.json found: run `benchmarks/machine_limit.py` for the peak."
    )
    info = C.machine_info()
    body = "\n\n".join(
        [
            f"Command: `{C.command_line()}`",
            f"{C.cpu_model()}, {info['cores']} cores, {C.load_note()}, {info['date']}. float32, "
            "`jax.jit(jax.vmap(kernel))` on the kernels of `jaxcollide/geometry/cylinder.py`, warm, "
            "`block_until_ready`, median of 5 runs, time per pair = batch time / batch size. Random "
            "arm-scale pairs (lengths 0.05–3 m, radii 0.02–0.5 m, centres spread 0.6 m: about half "
            "penetrating). coal 3 `coal.distance` is called once per pair from a Python loop over "
            "the same pairs (its time includes Python call overhead; best of 3).",
            C.table(headers, rows),
            "XLA's static flop count takes each `fori_loop` body once. The cylinder-cylinder kernel "
            "runs 8 ellipse solves x 14 iterations (about 25 flops and one exp each), 8 angle "
            "polishes x 5 iterations (about 30 flops, sin and cos) and 4 rim-rim trust-region Newton "
            "solves x 12 iterations (about 200 flops, 4 square roots each): roughly 2.6k + 1k + 8.8k "
            "= 12k flops per pair more than the static figure (hand count). The capsule kernel is "
            "the same solver with a zero radius; the sphere kernel is closed form. " + peak_txt,
        ]
    )
    if not args.no_write:
        C.write_section(TITLE, body)
    print(body)


if __name__ == "__main__":
    main()
