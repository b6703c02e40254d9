"""Monitor latency: ``Monitor.step`` from a NumPy ``q`` in to a Python ``bool`` out, paper arm, float32.

Cases: a configuration far from every threshold (Fig 10: the capsule prefilter decides, no exact
kernel runs), one inside a threshold (Fig 13: the exact kernels run), a stream of random
configurations, and the same with ``prefilter=False`` (always exact). Reports the median, p99 and
max over many calls, the number of XLA compilations and traces during the timed calls (must be 0),
the compile time of the monitor, and the raw executable call without the Python Decision around it.

    .venv/bin/python benchmarks/monitor_latency.py [--calls 1000] [--no-write]

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): most of the time is the two
monitors' compiles; 1000 timed calls per case keep the p99 meaningful (10 calls above
it).
"""

from __future__ import annotations

import argparse
import time

import _common as C
import jax
import numpy as np

from jaxcollide.cli import load_preset
from jaxcollide.demo import FIGURES
from jaxcollide.monitor import Monitor, count_compilations


def time_steps(monitor: Monitor, qs: np.ndarray, calls: int):
    """Per-call wall seconds of ``bool(monitor.step(q).abort)`` cycling through ``qs``, the process
    CPU seconds per call (all threads; less sensitive to other processes on a busy machine),
    compilations and traces seen while timing, and the fraction of calls on the exact path."""
    for k in range(50):  # warm
        monitor.step(qs[k % len(qs)])
    times = np.empty(calls)
    exact = 0
    cpu0 = time.process_time()
    with count_compilations() as c:
        for k in range(calls):
            q = qs[k % len(qs)]
            t0 = time.perf_counter()
            d = monitor.step(q)
            abort = bool(d.abort)
            times[k] = time.perf_counter() - t0
            exact += d.exact
            del abort
    cpu = (time.process_time() - cpu0) / calls
    return times, cpu, c.compiles, c.traces, exact / calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=1000, help="timed step() calls per case")
    ap.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = ap.parse_args()

    robot = load_preset("paper")
    rng = np.random.default_rng(0)
    fig10 = np.radians(FIGURES[0][1])[None].astype(np.float32)
    fig13 = np.radians(FIGURES[3][1])[None].astype(np.float32)
    rand = rng.uniform(robot.q_lower, robot.q_upper, size=(256, robot.dof)).astype(np.float32)

    t0 = time.perf_counter()
    mon = Monitor(robot, control_period=0.1)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    mon_exact = Monitor(robot, control_period=0.1, prefilter=False)
    t_build_exact = time.perf_counter() - t0

    cases = [
        ("Fig 10 (far: prefilter decides)", mon, fig10),
        ("Fig 13 (inside threshold: exact)", mon, fig13),
        ("256 random configurations", mon, rand),
        ("Fig 10, prefilter=False (always exact)", mon_exact, fig10),
        ("256 random, prefilter=False", mon_exact, rand),
    ]
    rows = []
    worst_compiles = 0
    for name, m, qs in cases:
        t, cpu, compiles, traces, frac = time_steps(m, qs, args.calls)
        worst_compiles = max(worst_compiles, compiles + traces)
        rows.append(
            [
                name,
                C.fmt_s(float(np.median(t))),
                C.fmt_s(float(np.percentile(t, 99))),
                C.fmt_s(float(t.max())),
                C.fmt_s(cpu),
                f"{100 * frac:.0f}%",
                f"{compiles} / {traces}",
            ]
        )
        print(rows[-1], flush=True)

    # The raw compiled call of the prefilter executable (NumPy in, one device->host copy out),
    # without building a Decision: what Fig 10 costs below Monitor.step's Python.
    bound, _ = mon._compiled("pose7")
    ident = mon._identity
    q = fig10[0]
    for _ in range(50):
        np.asarray(bound(q, ident, mon._thr_device))
    raw = np.empty(args.calls)
    for k in range(args.calls):
        t0 = time.perf_counter()
        np.asarray(bound(q, ident, mon._thr_device))
        raw[k] = time.perf_counter() - t0
    rows.append(
        [
            "raw prefilter executable call, Fig 10 (no Decision)",
            C.fmt_s(float(np.median(raw))),
            C.fmt_s(float(np.percentile(raw, 99))),
            C.fmt_s(float(raw.max())),
            "—",
            "—",
            "—",
        ]
    )

    device = str(jax.devices()[0])
    body = "\n".join(
        [
            f"Command: `{C.command_line()}`",
            "",
            f"Device: {device}, {C.cpu_model()}, {len(__import__('os').sched_getaffinity(0))} "
            f"cores; {C.load_note()}. Paper arm (25 pairs, 37 cylinder pairs), float32, control "
            f"period 0.1 s, {args.calls} timed calls per case after 50 warm-up calls. Time = "
            "NumPy `q` in → `bool(decision.abort)` out (host wall clock, `time.perf_counter`); "
            "CPU time / call = process CPU time (all threads) over the timed calls / calls.",
            "",
            C.table(
                [
                    "case",
                    "median",
                    "p99",
                    "max",
                    "CPU time / call",
                    "exact path",
                    "compiles / traces while timed",
                ],
                rows,
            ),
            "",
            f"Monitor construction (compile of `step`, prefilter + exact kernels): "
            f"{t_build:.1f} s; with `prefilter=False`: {t_build_exact:.1f} s (compiled functions "
            "are cached per robot object, so a second monitor of the same robot compiles nothing).",
            f"Recompilations in steady state: {worst_compiles} (counted with "
            "`jaxcollide.monitor.count_compilations`, a `jax.monitoring` listener).",
            "Issue targets: median ≤ 100 µs (floor), ideally ≤ 20 µs. Timings on a shared, loaded "
            "2-core machine (see the load average) are upper bounds of what an idle core does.",
        ]
    )
    print(body)
    if not args.no_write:
        C.write_section("Monitor latency", body)


if __name__ == "__main__":
    main()
