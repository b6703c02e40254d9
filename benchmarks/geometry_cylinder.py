"""The exact cylinder kernels, batched, against coal's distance on the same pairs.

``jax.jit(kernel)`` on float32 batches (the kernels of :mod:`jaxcollide.geometry.cylinder` called
directly on the batch, without the dispatch of ``signed_distance``: large batches run the tiered
search), and ``jax.jit(jax.vmap(kernel))`` (every pair searched) for comparison, warm, ``block_until_ready``, at 1e3
and 1e6 pairs by default (``--sizes``): the median of 5 runs, or one timed run of the already
compiled executable where a single call takes over a second; compile time reported apart. coal's
``coal.distance`` runs on the same pairs from a Python loop (so its figure includes Python call
overhead). XLA's static flop count per pair is reported as well; it counts each ``fori_loop`` body
once, so the true count is higher (see the note written with the table).

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): 1e6 (the issue's size) is
measured first for every kernel, then the smaller sizes while the ``--budget`` (``DEFAULT_BUDGET``
seconds from the process start, about 70 % of that limit) allows; the section is rewritten after
every step, so a run killed part-way leaves what it measured.

Run: ``.venv/bin/python benchmarks/geometry_cylinder.py`` (``--sizes 1 1000 1000000 --budget 0``
for every size without a budget, ``--no-write`` to leave RESULTS.md alone).
"""

from __future__ import annotations

import argparse

import _common as C
import jax
import numpy as np
from geometry import random_shapes, time_coal

from jaxcollide.geometry import cylinder as cyl
from jaxcollide.xla import forward_options

TITLE = "Geometry: cylinder kernels"


def _args(kind_a, A, B, n):
    if kind_a == "sphere":
        fa = [A.center[:n], A.radius[:n]]
    else:
        fa = [A.p0[:n], A.p1[:n], A.radius[:n]]
    return [np.asarray(x) for x in (*fa, B.p0[:n], B.p1[:n], B.radius[:n])]


FWD = "cylinder-forward"
LABEL_FWD = "cylinder–cylinder, forward options (fusion emitters on)"
PLAIN = "cylinder-plain"
LABEL_PLAIN = "cylinder–cylinder, every pair searched (`jax.vmap` of single pairs, no tiers)"
EXTRA = (FWD, PLAIN)
LABELS = {FWD: LABEL_FWD, PLAIN: LABEL_PLAIN}
DEFAULT_BUDGET = 52.0  # seconds from process start: ~70 % of run_all.LIMITS[this script]
KERNELS = (
    ("cylinder", cyl.cylinder_cylinder),
    ("capsule", cyl.capsule_cylinder),
    ("sphere", cyl.sphere_cylinder),
)


def _cell(t, n: int) -> str:
    if t is None:
        return C.PENDING
    if isinstance(t, str):
        return t
    return C.fmt_s(t["median"] / n) + (" (1 run)" if t.get("single") else "")


def tier_mix(x) -> dict:
    """The fraction of penetrating pairs and of each tier (settled, kinks, whole) in the draw."""
    sd, _ = jax.jit(cyl.cylinder_cylinder)(*x)
    p0a, p1a, ra, p0b, p1b, rb = cyl.kernels.prep("vvsvvs", *x)
    ca, a, al = cyl.support.centre_axis(p0a, p1a)
    cb, b, be = cyl.support.centre_axis(p0b, p1b)
    geo = (tuple(u - v for u, v in zip(ca, cb, strict=True)), a, al, ra, b, be, rb)
    settled, rim = (np.asarray(x) for x in cyl.tiers.classify(*geo)[1:])
    tiers = [settled.mean(), (~settled & ~rim).mean(), (~settled & rim).mean()]
    return {"pen": float(np.mean(np.asarray(sd) < 0)), "tiers": [float(t) for t in tiers]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 1_000_000])
    ap.add_argument("--coal-pairs", type=int, default=2000)
    ap.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        help="seconds from process start; smaller sizes past it are not run (0: no budget)",
    )
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    budget = C.Budget(args.budget)
    rng = np.random.default_rng(0)
    limit = C.load_json("machine_limit") or {}
    peak = limit.get("peak_flops")
    sizes = sorted(set(args.sizes))
    nmax, small = sizes[-1], sizes[:-1]
    res: dict = {}

    def body(final: bool) -> str:
        rows = []
        for kind_a in [k for k, _ in KERNELS] + list(EXTRA):
            r = res.get(kind_a)
            if r is None:
                if kind_a not in EXTRA:
                    rows.append([f"{kind_a}–cylinder", *(C.PENDING for _ in sizes), *(["—"] * 5)])
                continue
            big = r["times"][nmax]["median"] / nmax
            rate = r["flops"] / big
            rows.append(
                [
                    LABELS.get(kind_a, f"{kind_a}–cylinder"),
                    *(
                        "—"
                        if kind_a in EXTRA and n not in r["times"]
                        else _cell(r["times"].get(n), n)
                        for n in sizes
                    ),
                    C.fmt_s(r["compile"]),
                    C.fmt_s(r["coal"]),
                    f"{r['coal'] / big:.1f}×",
                    f"{r['flops']:.0f}",
                    f"{rate / 1e9:.1f}" + (f" ({100 * rate / peak:.0f}% of peak)" if peak else ""),
                ]
            )
        labels = [C.fmt_n(n) for n in sizes]
        headers = [
            "pair",
            *(f"per pair @ {s}" for s in labels),
            f"compile ({labels[-1]})",
            "coal.distance per pair (Python loop)",
            f"coal / ours @ {labels[-1]}",
            "XLA flops/pair (static)",
            f"GFLOP/s @ {labels[-1]} (static count)",
        ]
        peak_txt = (
            f"Machine peak: {peak / 1e9:.1f} GFLOP/s, the best rate measured by `machine_limit.py`."
            if peak
            else "No machine_limit.json found: run `benchmarks/machine_limit.py` for the peak."
        )
        budget_txt = (
            f"The {labels[-1]} column is measured for every kernel first; the smaller sizes then "
            f"run while the script's budget ({budget.seconds:.0f} s from its start, `--budget`) "
            'allows; a cell that would have ended past it says "not run (budget)".'
            if budget.seconds
            else "No time budget (`--budget 0`)."
        )
        info = C.machine_info()
        return "\n\n".join(
            [
                f"Command: `{C.command_line()}`",
                *([] if final else [C.PARTIAL_NOTE]),
                f"{C.cpu_model()}, {info['cores']} cores, {C.load_note()}, {info['date']}. "
                "float32, `jax.jit(kernel)` on the kernels of "
                "`jaxcollide/geometry/cylinder/` called on the whole batch (as "
                "`signed_distance` calls them: batches of at least "
                f"{cyl.TIER_MIN} pairs run the tiered search), warm (compiled beforehand), "
                "`block_until_ready`, time per pair = batch time / batch size: the median of 5 "
                'runs, or one timed run where a single call takes over 1 s (marked "1 run"). '
                f"{budget_txt} Random arm-scale pairs (lengths 0.05–3 m, radii 0.02–0.5 m, "
                "A at the origin, B's centre spread 0.6 m). "
                + mix_txt()
                + " coal 3 `coal.distance` is called "
                "once per pair from a Python loop over the same pairs (its time includes Python "
                "call overhead; best of 3).",
                C.table(headers, rows),
                "XLA's static flop count takes each loop body once: the tiers' loops over "
                "chunks and the solvers' iterations (8 ellipse problems x "
                f"{cyl.ellipse.ELLIPSE_ITERS_F32}, 4 angle polishes x 5, "
                f"{4 * (cyl.rim.RIM_KEEP_H + cyl.rim.RIM_KEEP_G)} rim-circle solves x "
                f"{cyl.rim.RIM_ITERS_F32} in float32, half of them in the tiers' whole search, two "
                "sign patterns at a time) each "
                "count once, so it is a floor of the work, not the work. The capsule kernel is "
                "the same solver with a zero radius; the sphere kernel is closed form. The "
                "forward-options row is the cylinder kernel compiled with "
                "`jaxcollide.xla.forward_options()` (XLA's CPU fusion emitters on for that one "
                "program), as the library compiles its forward-only programs; the every-pair row "
                "is `jax.jit(jax.vmap(kernel))`, where each pair is a batch of one and runs the "
                "whole search (what the robot checks call on their few pairs). Their other "
                "columns (flop count, coal) are the cylinder row's. " + peak_txt,
            ]
        )

    def flush(final: bool = False) -> None:
        text = body(final)
        if not args.no_write:
            C.write_section(TITLE, text)
        if final:
            print(text)

    def extra_row(key: str, fn, **opts) -> None:
        # FWD: the cylinder kernel compiled as the library's forward-only programs are
        # (min_distance, below_threshold and the Monitor on concrete inputs): XLA's CPU fusion
        # emitters on. PLAIN: vmapped single pairs, each searched whole.
        _, A, B = data["cylinder"]
        x = _args("cylinder", A, B, nmax)
        exe, cs = C.compile_fn(fn, *x, **opts)
        t = C.time_sized(exe, *x, repeats=5, max_time=10.0)
        del exe
        res[key] = {**res["cylinder"], "times": {nmax: t}, "compile": cs}
        print(f"{LABELS[key]} @ {C.fmt_n(nmax)}: compile {cs:.2f} s, {t}", flush=True)
        flush()

    def mix_txt() -> str:
        m = res.get("mix")
        if m is None:
            return ""
        return (
            f"Of the {C.fmt_n(nmax)} cylinder pairs, {100 * m['pen']:.1f} % penetrate; the tiers "
            f"settle {100 * m['tiers'][0]:.1f} % by the certificate, run the kink candidates only "
            f"on {100 * m['tiers'][1]:.1f} % and the whole search on {100 * m['tiers'][2]:.1f} % "
            "(`cylinder.tiers.search_tiered`)."
        )

    data = {}
    for kind_a, kernel in KERNELS:  # pass 1: the largest size, and coal
        A = random_shapes(kind_a, nmax, rng, 0.0)
        B = random_shapes("cylinder", nmax, rng, 0.6)
        fn = jax.jit(kernel)
        x = _args(kind_a, A, B, nmax)
        exe, cs = C.compile_fn(fn, *x)
        flops = C.xla_cost(exe).get("flops", float("nan")) / nmax
        t = C.time_sized(exe, *x, repeats=5, max_time=10.0)
        del exe
        coal_s = time_coal(A, B, min(args.coal_pairs, nmax))
        res[kind_a] = {"times": {nmax: t}, "compile": cs, "flops": flops, "coal": coal_s}
        data[kind_a] = (fn, A, B)
        print(f"{kind_a}–cylinder @ {C.fmt_n(nmax)}: compile {cs:.2f} s, {t}", flush=True)
        flush()
        if kind_a == "cylinder":  # at once, so that the budget never cuts them
            res["mix"] = tier_mix(x)
            extra_row(FWD, fn, compiler_options=forward_options())
            extra_row(PLAIN, jax.jit(jax.vmap(kernel)))
    for n in reversed(small):  # pass 2: smaller sizes while the budget allows
        for kind_a, _ in KERNELS:
            r = res[kind_a]
            est = 0.8 * r["compile"] + 1.0
            if not budget.fits(est):
                r["times"][n] = budget.why(est, short=True)
                continue
            fn, A, B = data[kind_a]
            x = _args(kind_a, A, B, n)
            exe, _ = C.compile_fn(fn, *x)
            r["times"][n] = C.time_sized(exe, *x, repeats=5, max_time=10.0)
            print(f"{kind_a}–cylinder @ {C.fmt_n(n)}: {r['times'][n]}", flush=True)
            flush()
    flush(final=True)


if __name__ == "__main__":
    main()
