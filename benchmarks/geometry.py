"""Batched ``signed_distance`` for every kind pair, against coal's distance on the same pairs.

For each of the 10 unordered kind pairs: float32, ``jax.jit``, warm, ``block_until_ready``, median
of several runs, at 1, 1e3 and 1e6 pairs (compile time reported apart, for the 1e6 shape); coal's
``coal.distance`` on the same pairs called from a Python loop (so the coal figure includes Python
call overhead, stated in the table), and the ratio. XLA's static flop count per pair (the jitted
executable's cost analysis; loops counted once per body, so the iterative kernels are undercounted)
is put against the measured peak of ``machine_limit.py`` when its JSON exists.

Run: ``.venv/bin/python benchmarks/geometry.py`` (``--sizes 1 1000`` for a quick run,
``--no-write`` to leave RESULTS.md alone).
"""

from __future__ import annotations

import argparse
import itertools

import _common as C
import jax
import numpy as np

import jaxcollide as jc

TITLE = "Geometry: all pairs"
KINDS = ("sphere", "capsule", "cylinder", "box")
PAIRS = list(itertools.combinations_with_replacement(KINDS, 2))


def _rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def random_shapes(kind, n, rng, spread):
    """``n`` random arm-scale shapes (lengths 0.05–3 m, radii/half extents 0.02–0.5 m), NumPy f32."""
    c = (rng.normal(size=(n, 3)) * spread).astype(np.float32)
    if kind == "sphere":
        return jc.Sphere(c, rng.uniform(0.02, 0.5, n).astype(np.float32))
    if kind == "box":
        R = _rotations(rng, n).astype(np.float32)
        return jc.Box(c, R, rng.uniform(0.02, 0.5, (n, 3)).astype(np.float32))
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    hl = rng.uniform(0.025, 1.5, (n, 1))
    cls = jc.Capsule if kind == "capsule" else jc.Cylinder
    return cls(
        (c - hl * a).astype(np.float32),
        (c + hl * a).astype(np.float32),
        rng.uniform(0.02, 0.5, n).astype(np.float32),
    )


def _coal_geometry(s, i):
    """coal geometry + transform of instance ``i`` (coal's cylinder/capsule lie along local z)."""
    import coal

    f = {k: np.asarray(v, np.float64) for k, v in zip(s._fields, jax.tree.leaves(s), strict=True)}
    if s.kind == "sphere":
        return coal.Sphere(float(f["radius"][i])), coal.Transform3s(np.eye(3), f["center"][i])
    if s.kind == "box":
        return (
            coal.Box(*(2 * f["half_extents"][i])),
            coal.Transform3s(f["rotation"][i], f["center"][i]),
        )
    p0, p1 = f["p0"][i], f["p1"][i]
    d = p1 - p0
    L = float(np.linalg.norm(d))
    z = d / L
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    cls = coal.Capsule if s.kind == "capsule" else coal.Cylinder
    return cls(float(f["radius"][i]), L), coal.Transform3s(R, 0.5 * (p0 + p1))


def time_coal(A, B, count):
    """Seconds per pair of ``coal.distance`` over ``count`` pairs, from a Python loop."""
    import time

    import coal

    objs = [(_coal_geometry(A, i), _coal_geometry(B, i)) for i in range(count)]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for (ga, ta), (gb, tb) in objs:
            res.clear()
            coal.distance(ga, ta, gb, tb, req, res)
        best = min(best, (time.perf_counter() - t0) / count)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 1000, 1_000_000])
    ap.add_argument("--coal-pairs", type=int, default=2000)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument(
        "--pairs", nargs="+", help="only these pairs, e.g. capsule-capsule (implies --no-write)"
    )
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    sd = jax.jit(jc.signed_distance)
    limit = C.load_json("machine_limit") or {}
    peak = limit.get("peak_flops")
    rows = []
    pairs = [tuple(p.split("-")) for p in args.pairs] if args.pairs else PAIRS
    for ka, kb in pairs:
        nmax = max(args.sizes)
        A = random_shapes(ka, nmax, rng, 0.0)
        B = random_shapes(kb, nmax, rng, 0.6)
        per, compile_s, flops = {}, None, None
        for n in args.sizes:
            a, b = jax.tree.map(lambda x, n=n: x[:n], A), jax.tree.map(lambda x, n=n: x[:n], B)
            exe, cs = C.compile_fn(sd, a, b)
            if n == nmax:
                compile_s = cs
                cost = C.xla_cost(exe)
                flops = cost.get("flops", float("nan")) / n
            per[n] = C.time_fn(exe, a, b, repeats=5, max_time=30.0)["median"] / n
        coal_s = time_coal(A, B, min(args.coal_pairs, nmax))
        big = per[nmax]
        rate = flops / big if flops == flops else float("nan")
        rows.append(
            [
                f"{ka}–{kb}",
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
        "XLA flops/pair",
        f"GFLOP/s @ {sizes[-1]}",
    ]
    peak_txt = (
        f"Peak: {peak / 1e9:.1f} GFLOP/s, the best rate measured by `machine_limit.py`."
        if peak
        else "No machine_limit.json found: run `benchmarks/machine_limit.py` for the peak."
    )
    body = "\n\n".join(
        [
            f"Command: `{C.command_line()}`",
            f"{C.cpu_model()}, {C.machine_info()['cores']} cores, {C.load_note()}, "
            f"{C.machine_info()['date']}. float32, `jax.jit(jaxcollide.signed_distance)`, warm, "
            "`block_until_ready`, median of 5 runs, time per pair = batch time / batch size. "
            "Random arm-scale pairs (about half penetrating). coal 3 is called once per pair from "
            "a Python loop over the same pairs (its time includes Python call overhead; best of 3).",
            C.table(headers, rows),
            "XLA flops/pair is XLA's static estimate (loops counted once per body, so the iterative "
            "kernels — cylinder pairs — are undercounted). " + peak_txt,
        ]
    )
    if not (args.no_write or args.pairs):
        C.write_section(TITLE, body)
    print(body)


if __name__ == "__main__":
    main()
