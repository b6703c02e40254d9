"""The machine's limit: measured peak float32 flop rate and memory bandwidth of this CPU.

Measured, all cores, float32:
  * dense matmul (NumPy → OpenBLAS, and ``jnp.dot`` → XLA/Eigen), 2·N³ flops;
  * an elementwise FMA chain in JAX (``y = y·a_k + b_k``, 256 distinct steps fused into one XLA loop
    over a cache-sized array): the rate our own elementwise geometry kernels could reach at best;
  * streaming bandwidth: NumPy copy and a JAX ``x + 1`` over arrays far larger than the caches
    (bytes read + bytes written per second).
By hand: cores × flops/cycle × clock, with flops/cycle of the core named by /proc/cpuinfo (AMD family
23 = Zen/Zen+/Zen 2: Zen 1 has two 128-bit FMA pipes → 16 float32 flops/cycle; Zen 2 two 256-bit
→ 32). ``peers.py`` reads the JSON this writes to place our kernel against these ceilings.

Run: ``.venv/bin/python benchmarks/machine_limit.py`` (``--tiny`` for a seconds-long smoke run).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import _common as C
import jax
import jax.numpy as jnp
import numpy as np

TITLE = "Machine limit"


def _best_of(fn, reps: int) -> float:
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        C.block(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def matmul_numpy(n: int, reps: int) -> float:
    a = np.random.default_rng(0).standard_normal((n, n), dtype=np.float32)
    b = np.random.default_rng(1).standard_normal((n, n), dtype=np.float32)
    a @ b
    return 2.0 * n**3 / _best_of(lambda: a @ b, reps)


def matmul_jax(n: int, reps: int) -> float:
    a = jnp.asarray(np.random.default_rng(0).standard_normal((n, n), dtype=np.float32))
    f = jax.jit(jnp.dot).lower(a, a).compile()
    C.block(f(a, a))
    return 2.0 * n**3 / _best_of(lambda: f(a, a), reps)


def fma_chain_jax(n_elem: int, steps: int, reps: int, chains: int = 8) -> float:
    """Elementwise multiply-add chains fused by XLA into one loop; 2 flops per step per element.

    ``chains`` independent chains per element give the core instruction-level parallelism (one
    chain alone is bound by the FMA latency, not its throughput).
    """
    rng = np.random.default_rng(2)
    ab = rng.uniform(0.9, 1.1, size=(chains, steps, 2)).astype(np.float32)

    def chain(x):
        ys = [x + float(c) for c in range(chains)]
        for k in range(steps):  # unrolled: distinct constants, so nothing folds away
            ys = [y * ab[c, k, 0] + ab[c, k, 1] * 1e-3 for c, y in enumerate(ys)]
        return sum(ys[1:], ys[0])

    x = jnp.asarray(rng.uniform(-1, 1, n_elem).astype(np.float32))
    f = jax.jit(chain).lower(x).compile()
    C.block(f(x))
    flops = (2.0 * steps + 2.0) * chains * n_elem  # + the offsets and the final sum
    return flops / _best_of(lambda: f(x), reps)


def _page_aligned(n: int) -> np.ndarray:
    """``n`` float32 zeros starting on a 4 KiB boundary."""
    raw = np.zeros(n + 1024, np.float32)
    skip = (-raw.ctypes.data % 4096) // 4
    return raw[skip : skip + n]


def bandwidth_numpy(n_bytes: int, reps: int) -> float:
    # Both arrays on page boundaries: where the destination sat 16-64 bytes (mod 4 KiB) past the
    # source, glibc's memcpy of 512 MiB ran at 7-9 instead of 26-29 GB/s (the same offset, or 1
    # KiB: fast). NumPy aligns its data to 16 bytes only: large arrays from mmap all sit 16 bytes
    # past a page boundary, those from the heap that jaxcollide.xla.retain_freed_memory leaves
    # in use anywhere (session 15, benchmarks/RESULTS.md's session table).
    src = _page_aligned(n_bytes // 4)
    src[:] = 1.0
    dst = _page_aligned(src.size)
    np.copyto(dst, src)
    return 2.0 * src.nbytes / _best_of(lambda: np.copyto(dst, src), reps)


def bandwidth_jax(n_bytes: int, reps: int) -> float:
    # The input buffer is donated and reused, so the time is streaming, not page-faulting a new
    # output on every call.
    f = jax.jit(lambda v: v + 1.0, donate_argnums=0)
    x = f(jnp.ones(n_bytes // 4, jnp.float32))
    C.block(x)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        x = C.block(f(x))
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n_bytes / best


def by_hand() -> dict:
    """Nominal peak from the core type and clock (only for AMD family 23/25; else unknown)."""
    fam = mod = None
    mhz = None
    with open("/proc/cpuinfo") as f:
        for line in f:
            k, _, v = line.partition(":")
            k, v = k.strip(), v.strip()
            if k == "cpu family" and fam is None:
                fam = int(v)
            elif k == "model" and mod is None:
                mod = int(v)
            elif k == "cpu MHz" and mhz is None:
                mhz = float(v)
    cores = len(os.sched_getaffinity(0))
    per_cycle, core = None, "unknown core"
    if fam == 23 and mod is not None and mod < 0x30:
        per_cycle, core = 16, "Zen/Zen+ (2 × 128-bit FMA pipes)"
    elif fam == 23:
        per_cycle, core = 32, "Zen 2 (2 × 256-bit FMA pipes)"
    elif fam == 25:
        per_cycle, core = 32, "Zen 3/4 (2 × 256-bit FMA pipes)"
    peak = cores * per_cycle * mhz * 1e6 if per_cycle and mhz else None
    return {"core": core, "flops_per_cycle": per_cycle, "mhz": mhz, "cores": cores, "peak": peak}


def run(tiny: bool) -> dict:
    if tiny:
        sizes = dict(mm=128, fma=4096, steps=4, bw=1 << 20, reps=2)
    else:
        sizes = dict(mm=2048, fma=1 << 16, steps=32, bw=1 << 29, reps=7)
    reps = sizes["reps"]
    res = {
        "matmul_numpy": matmul_numpy(sizes["mm"], reps),
        "matmul_jax": matmul_jax(sizes["mm"], reps),
        "fma_jax": fma_chain_jax(sizes["fma"], sizes["steps"], max(reps, 20)),
        "bw_numpy": bandwidth_numpy(sizes["bw"], reps),
        "bw_jax": bandwidth_jax(sizes["bw"], reps),
        "by_hand": by_hand(),
        "sizes": sizes,
    }
    # The ceilings other scripts compare against: the best measured rates.
    res["peak_flops"] = max(res["matmul_numpy"], res["matmul_jax"], res["fma_jax"])
    res["peak_bw"] = max(res["bw_numpy"], res["bw_jax"])
    return res


def markdown(res: dict, command: str) -> str:
    s, h = res["sizes"], res["by_hand"]
    g = 1e-9
    rows = [
        [f"float32 matmul {s['mm']}² (NumPy → OpenBLAS)", f"{res['matmul_numpy'] * g:.1f} GFLOP/s"],
        [f"float32 matmul {s['mm']}² (jnp.dot → XLA CPU)", f"{res['matmul_jax'] * g:.1f} GFLOP/s"],
        [
            f"float32 elementwise multiply-add, 8 chains × {s['steps']} steps × {s['fma']} elements "
            "(JAX, one fused loop)",
            f"{res['fma_jax'] * g:.1f} GFLOP/s",
        ],
        [
            f"stream copy {s['bw'] >> 20} MiB (NumPy), read + write",
            f"{res['bw_numpy'] * g:.1f} GB/s",
        ],
        [
            f"stream x + 1 over {s['bw'] >> 20} MiB (JAX), read + write",
            f"{res['bw_jax'] * g:.1f} GB/s",
        ],
    ]
    hand = (
        f"{h['cores']} cores × {h['flops_per_cycle']} flop/cycle × {h['mhz']:.0f} MHz = "
        f"{h['peak'] * g:.1f} GFLOP/s nominal ({h['core']}, from /proc/cpuinfo)"
        if h["peak"]
        else "unknown core: no nominal figure"
    )
    return "\n".join(
        [
            f"Command: `{command}` ({C.load_note()}, {C.machine_info()['date']}). All cores, "
            f"float32, best of {s['reps']} runs; CPU: {C.cpu_model()}.",
            "",
            C.table(["measurement", "rate"], rows),
            "",
            f"By hand: {hand}. The ceilings this run leaves for the scripts run after it "
            f"(peers.py and geometry.py read them; their sections give their own dates): "
            f"{res['peak_flops'] * g:.1f} GFLOP/s and {res['peak_bw'] * g:.1f} GB/s (best measured). "
            "This machine's speed varies by up to ~30 % between runs minutes apart.",
        ]
    )


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiny", action="store_true", help="tiny sizes (smoke test)")
    ap.add_argument("--results", type=Path, default=C.RESULTS, help="markdown file to update")
    ap.add_argument("--no-write", action="store_true", help="print only; touch no file")
    args = ap.parse_args(argv)
    res = run(args.tiny)
    text = markdown(res, C.command_line())
    print(f"## {TITLE}\n\n{text}")
    if not args.no_write:
        C.save_json("machine_limit", res)
        C.write_section(TITLE, text, args.results)
    return res


if __name__ == "__main__":
    main()
