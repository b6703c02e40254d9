"""Batched ``signed_distance`` for every kind pair, against coal's distance on the same pairs.

For each of the 10 unordered kind pairs: float32, ``jaxcollide.signed_distance`` called on concrete
arrays (the library's own compiled program for the shape: see jaxcollide/geometry/distance.py),
warm, ``block_until_ready``, at 1 and 1e6 pairs by default (``--sizes``; compile time reported
apart, for the largest shape): the median of 5 runs, or, for a call that takes over a second (the
iterative kernels at 1e6), one timed run of the already compiled program. One more row: the
cylinder pairs at the largest size inside a user's ``jax.jit`` (the process-wide XLA settings). coal's ``coal.distance`` on the same pairs called from a Python loop (so
the coal figure includes Python call overhead, stated in the table), and the ratio. XLA's static
flop count per pair (the jitted executable's cost analysis; loops counted once per body, so the
iterative kernels are undercounted) is put against the measured peak of ``machine_limit.py`` when
its JSON exists.

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): the largest size is measured
first for every pair (the issue asks per-pair time at 1e6), then the smaller sizes while the
``--budget`` (75 s from the process start) allows; a cell that would end past it says "not run". The
section is rewritten after every pair, so a run killed part-way leaves the rows measured so far
(marked partial).

Run: ``.venv/bin/python benchmarks/geometry.py`` (``--sizes 1 1000 1000000 --budget 0`` for the
full table without a budget, ``--no-write`` to leave RESULTS.md alone).
"""

from __future__ import annotations

import argparse
import itertools

import _common as C
import jax
import numpy as np

import jaxcollide as jc
from jaxcollide.geometry import distance as D
from jaxcollide.xla import forward_jit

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

    # Only the first ``count`` shapes (converting the full 1e6-shape arrays per pair took minutes).
    A, B = (jax.tree.map(lambda x: np.asarray(x)[:count], s) for s in (A, B))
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


DEFAULT_BUDGET = 58.0  # seconds from process start: ~70 % of run_all.LIMITS[this script]


def _cell(t: dict | str | None) -> str:
    if t is None:
        return C.PENDING
    if isinstance(t, str):
        return t
    return C.fmt_s(t["median"]) + (" (1 run)" if t.get("single") else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 1_000_000])
    ap.add_argument("--coal-pairs", type=int, default=2000)
    ap.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        help="seconds from process start; smaller sizes past it are not run (0: no budget)",
    )
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument(
        "--pairs", nargs="+", help="only these pairs, e.g. capsule-capsule (implies --no-write)"
    )
    args = ap.parse_args()
    budget = C.Budget(args.budget)
    rng = np.random.default_rng(0)
    # The library's own call on concrete arrays: one program per shape, compiled with the forward
    # options (jaxcollide/geometry/distance.py); compiling it here fills the cache that the timed
    # public calls then hit. The traced row: the same function inside a user's jax.jit.
    lib = forward_jit(D._signed_distance)
    traced = jax.jit(jc.signed_distance)
    limit = C.load_json("machine_limit") or {}
    peak = limit.get("peak_flops")
    pairs = [tuple(p.split("-")) for p in args.pairs] if args.pairs else PAIRS
    sizes = sorted(set(args.sizes))
    nmax = sizes[-1]
    small = sizes[:-1]
    write = not (args.no_write or args.pairs)
    res: dict = {}  # pair -> {"times": {n: dict | str}, "compile": {n: s}, "coal", "flops"}

    def gflops(flops: float, per_pair_s: float) -> str:
        """The GFLOP/s cell: XLA's static flops per pair over the measured time per pair."""
        rate = flops / per_pair_s if flops == flops else float("nan")
        return f"{rate / 1e9:.1f}" + (f" ({100 * rate / peak:.0f}% of peak)" if peak else "")

    def body(final: bool) -> str:
        rows = []
        for ka, kb in pairs:
            r = res.get((ka, kb))
            if r is None:
                rows.append([f"{ka}–{kb}", *(C.PENDING for _ in sizes), *(["—"] * 5)])
                continue
            t = r["times"]
            big = t.get(nmax)
            big_s = big["median"] / nmax if isinstance(big, dict) else float("nan")
            rows.append(
                [
                    f"{ka}–{kb}",
                    *(
                        _cell({**t[n], "median": t[n]["median"] / n})
                        if isinstance(t.get(n), dict)
                        else _cell(t.get(n))
                        for n in sizes
                    ),
                    C.fmt_s(r["compile"]),
                    C.fmt_s(r["coal"]),
                    f"{r['coal'] / big_s:.1f}×",
                    f"{r['flops']:.0f}",
                    gflops(r["flops"], big_s),
                ]
            )
        tr = res.get("traced")
        if tr is not None:
            r = res[("cylinder", "cylinder")]
            big_s = tr["t"]["median"] / nmax
            rows.append(
                [
                    "cylinder–cylinder, traced (`jax.jit(jc.signed_distance)`)",
                    *("—" for _ in sizes[:-1]),
                    _cell({**tr["t"], "median": big_s}),
                    C.fmt_s(tr["compile"]),
                    C.fmt_s(r["coal"]),
                    f"{r['coal'] / big_s:.1f}×",
                    "(as above)",
                    gflops(r["flops"], big_s),
                ]
            )
        labels = [C.fmt_n(n) for n in sizes]
        headers = [
            "pair",
            *(f"per pair @ {s}" for s in labels),
            f"compile ({labels[-1]})",
            "coal.distance per pair (Python loop)",
            f"coal / ours @ {labels[-1]}",
            "XLA flops/pair",
            f"GFLOP/s @ {labels[-1]}",
        ]
        peak_txt = (
            f"Peak: {peak / 1e9:.1f} GFLOP/s, the best rate measured by `machine_limit.py`."
            if peak
            else "No machine_limit.json found: run `benchmarks/machine_limit.py` for the peak."
        )
        info = C.machine_info()
        budget_txt = (
            f"The {labels[-1]} column is measured for every pair first; the smaller sizes then run "
            f"while the script's budget ({budget.seconds:.0f} s from its start, `--budget`) allows; "
            'a cell that would have ended past it says "not run (budget)".'
            if budget.seconds
            else "No time budget (`--budget 0`)."
        )
        parts = [
            f"Command: `{C.command_line()}`",
            *([] if final else [C.PARTIAL_NOTE]),
            f"{C.cpu_model()}, {info['cores']} cores, {C.load_note()}, {info['date']}. float32, "
            "`jaxcollide.signed_distance(a, b)` called on concrete arrays (the library runs one "
            "program per batch shape, compiled with `jaxcollide.xla.forward_options()`: XLA's "
            "CPU fusion emitters on; the compile column is that program's trace, lower and "
            "compile, done beforehand), warm, "
            "`block_until_ready`, time per pair = batch time / batch size: the median of 5 runs, "
            'or one timed run where a single call takes over 1 s (marked "1 run"). '
            f"{budget_txt} Random arm-scale pairs (about half penetrating). coal 3 is called once "
            "per pair from a Python loop over the same pairs (its time includes Python call "
            "overhead; best of 3).",
            C.table(headers, rows),
            "The traced row is the same function inside a user's `jax.jit` (the process-wide "
            "settings of `jaxcollide.xla`: XLA's legacy CPU emitters), as a planner's or a "
            "user's own jitted program runs it. "
            "XLA flops/pair is XLA's static estimate (loops counted once per body, so the iterative "
            "kernels — cylinder pairs — are undercounted). " + peak_txt,
        ]
        return "\n\n".join(parts)

    def flush(final: bool = False) -> None:
        text = body(final)
        if write:
            C.write_section(TITLE, text)
        if final:
            print(text)

    # Pass 1: the largest size (the per-pair figure) for every pair, and coal.
    shapes = {}
    for ka, kb in pairs:
        A = random_shapes(ka, nmax, rng, 0.0)
        B = random_shapes(kb, nmax, rng, 0.6)
        exe, cs = C.compile_fn(lib, A, B)
        flops = C.xla_cost(exe).get("flops", float("nan")) / nmax
        del exe
        t = C.time_sized(jc.signed_distance, A, B, repeats=5, max_time=10.0)
        if (ka, kb) == ("cylinder", "cylinder"):
            exe, cs_t = C.compile_fn(traced, A, B)
            res["traced"] = {
                "t": C.time_sized(exe, A, B, repeats=5, max_time=10.0),
                "compile": cs_t,
            }
            del exe
        coal_s = time_coal(A, B, min(args.coal_pairs, nmax))
        res[(ka, kb)] = {"times": {nmax: t}, "compile": cs, "coal": coal_s, "flops": flops,
                         "compile_small": []}  # fmt: skip
        if small:
            m = small[-1]
            shapes[(ka, kb)] = jax.tree.map(lambda x, m=m: x[:m], (A, B))
        print(f"{ka}–{kb} @ {C.fmt_n(nmax)}: compile {cs:.2f} s, {t}", flush=True)
        flush()
    # Pass 2: the smaller sizes, while the budget allows (estimate: this pair's compile + 1 s).
    for n in reversed(small):
        for ka, kb in pairs:
            r = res[(ka, kb)]
            est = max([r["compile"] * 0.8, *r["compile_small"]]) + 1.0
            if not budget.fits(est):
                r["times"][n] = budget.why(est, short=True)
                continue
            A, B = shapes[(ka, kb)]
            a, b = jax.tree.map(lambda x, n=n: x[:n], A), jax.tree.map(lambda x, n=n: x[:n], B)
            _, cs = C.compile_fn(lib, a, b)
            r["compile_small"].append(cs)
            r["times"][n] = C.time_sized(jc.signed_distance, a, b, repeats=5, max_time=10.0)
            print(f"{ka}–{kb} @ {C.fmt_n(n)}: compile {cs:.2f} s, {r['times'][n]}", flush=True)
            flush()
    flush(final=True)


if __name__ == "__main__":
    main()
