"""Monitor latency: ``Monitor.step`` from a NumPy ``q`` in to a Python ``bool`` out, per case, on the
paper arm and the Panda, beside pinocchio + coal on the same pairs.

Cases (:func:`mixed_run`): configurations far from every threshold, uniform random ones, random ones
whose exact clearance is within 2 cm of a threshold, and a motion into contact (the paper arm:
Fig. 13's, joint 2 driving the arm into its base; the Panda: a straight line in joint space from a
safe configuration into a colliding one). Every decision is compared with the exact distances
(``Monitor.evaluate``); the table says how many steps each way of deciding took (certified bounds,
exact kernels on the budget, every pair) and how many decisions were wrong (must be 0). Reports the
median, p99 and max per case and over the whole mixed run, the compilations and traces while
timing (must be 0), the monitor's build (compile) time, and pinocchio + coal's
``computeDistances`` / ``computeCollisions`` per configuration on the same shape pairs. Then the
functional API on one configuration per case (``below_threshold``, beside its batched path on the
same configurations, with their disagreements; ``min_distance`` and ``self_collision`` likewise).

    .venv/bin/python benchmarks/monitor_latency.py [--n 1000] [--n-func 200] [--no-write]

Timings on a shared machine: the load average goes with them.
"""

from __future__ import annotations

import argparse
import os
import sys
import sysconfig
import time
from pathlib import Path

import _common as C
import jax
import numpy as np

from jaxcollide.demo import demo_trajectory
from jaxcollide.model_file import load_preset
from jaxcollide.monitor import Monitor, count_compilations

# Control periods: the paper's T for its arm; the Panda's 1 kHz torque loop would make every
# threshold a millimetre, so a 100 Hz supervisory loop (thresholds of centimetres) is used.
PERIODS = {"paper": 0.05, "panda": 0.01}


def panda():
    """example-robot-data's Panda (URDF + SRDF, mimic joints independent, as pinocchio loads it)."""
    from jaxcollide.urdf import from_urdf

    share = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share"
    erd = share / "example-robot-data/robots/panda_description"
    return from_urdf(erd / "urdf/panda.urdf", erd / "srdf/panda.srdf", [share], mimic="independent")


def load(name: str):
    return load_preset("paper") if name == "paper" else panda()


def _limits(robot):
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    return lo, hi


def mixed_run(robot, monitor: Monitor, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``{case: (m, dof) float32 configurations}``: ``far`` (every pair at least 5 cm clear of
    its threshold), ``random``, ``near threshold`` (the least exact ``distance - threshold``
    within 2 cm of 0, either side) and ``into contact`` (a motion ending in penetration), ``n``
    each (fewer where the sampling finds fewer)."""
    rng = np.random.default_rng(seed)
    lo, hi = _limits(robot)
    pool = rng.uniform(lo, hi, size=(max(20 * n, 4096), robot.dof)).astype(np.float32)
    tr = monitor.evaluate(pool)
    margin = np.min(tr.distances - monitor.thresholds, axis=1)
    cases = {
        "far": pool[margin > 0.05][:n],
        "random": pool[:n],
        "near threshold (±2 cm)": pool[np.abs(margin) < 0.02][:n],
    }
    if robot.name == "paper":
        traj = demo_trajectory(robot, 0.1).astype(np.float32)  # sampled on into contact
        reps = -(-n // len(traj))
        cases["into contact (Fig. 13)"] = np.tile(traj, (reps, 1))[:n]
    else:
        start = pool[np.argmax(margin)]
        inside = pool[np.min(tr.distances, axis=1) < -0.01]
        end = inside[0] if len(inside) else pool[np.argmin(margin)]
        s = np.linspace(0.0, 1.0, n, dtype=np.float32)[:, None]
        cases["into contact (joint-space line)"] = (1 - s) * start + s * end
    return cases


def time_steps(monitor: Monitor, qs: np.ndarray):
    """Per-step wall seconds of ``bool(monitor.step(q).abort)``, the decisions, how each was
    reached, and the compilations and traces seen while timing."""
    for q in qs[:50]:  # warm
        monitor.step(q)
    times = np.empty(len(qs))
    aborts = np.empty(len(qs), bool)
    by: list[str] = []
    with count_compilations() as c:
        for k, q in enumerate(qs):
            t0 = time.perf_counter()
            d = monitor.step(q)
            aborts[k] = bool(d.abort)
            times[k] = time.perf_counter() - t0
            by.append(d.by)
    return times, aborts, by, c.compiles + c.traces


def pin_coal_times(robot, monitor: Monitor, qs: np.ndarray) -> dict[str, np.ndarray]:
    """Per-configuration seconds of pinocchio + coal on the robot's checked shape pairs."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import peers

    pm = peers.PinocchioModel(robot, monitor.thresholds)
    out = {}
    for name, fn in (("computeDistances", pm.distances), ("computeCollisions", pm.collides)):
        qp = [pm.q(q) for q in qs.astype(np.float64)]
        for q in qp[:20]:
            fn(q)
        t = np.empty(len(qp))
        for k, q in enumerate(qp):
            t0 = time.perf_counter()
            fn(q)
            t[k] = time.perf_counter() - t0
        out[name] = t
    return out


def functional_rows(name: str, robot, thr: np.ndarray, cases: dict, n: int) -> list[list[str]]:
    """``below_threshold(robot, q, thr)``, ``min_distance(robot, q)`` and
    ``self_collision(robot, q)`` of one configuration per case, each beside itself with its
    single-configuration path switched off (the batched path, as the call runs it then), over the
    case's configurations in turn, twice (an A/B under the same load): median, p99, max; how many
    configurations the single-configuration path answered itself (the rest it passed to the
    batched path); how far its answers are from the batched path's (decisions that differ;
    distances: the largest difference); compiles."""
    import jaxcollide as jc
    from jaxcollide import realtime

    thr_p = np.asarray(thr, np.float64)
    calls = {
        "below_threshold(robot, q, thresholds)": (
            "below_threshold_one",
            lambda q: bool(jc.below_threshold(robot, q, thr)),
            lambda q: realtime.below_threshold_one(robot, q, thr_p),
        ),
        "min_distance(robot, q)": (
            "min_distance_one",
            lambda q: float(jc.min_distance(robot, q)),
            lambda q: realtime.min_distance_one(robot, q),
        ),
        "self_collision(robot, q)": (
            "pair_distances_one",
            lambda q: np.asarray(jc.self_collision(robot, q).distances),
            lambda q: realtime.pair_distances_one(robot, q),
        ),
    }

    def batched(attr, fn):
        def run(q):
            single = getattr(realtime, attr)
            setattr(realtime, attr, lambda *a: None)  # the caller's own path for every q
            try:
                return fn(q)
            finally:
                setattr(realtime, attr, single)

        return run

    rows = []
    for case, qs in cases.items():
        qs = qs[:n]
        for label, (attr, fn, own_fn) in calls.items():
            fns = {label: fn, f"{label.split('(')[0]}, the batched path": batched(attr, fn)}
            for q in qs:  # warm on the case itself: every path these take compiled before timing
                for f in fns.values():
                    f(q)
            t = {k: [] for k in fns}
            out = {k: [] for k in fns}
            with count_compilations() as c:
                for rep in range(2):  # blocks in turn: A, B, A, B (the same load on each)
                    for k, f in fns.items():
                        for q in qs:
                            t0 = time.perf_counter()
                            v = f(q)
                            t[k].append(time.perf_counter() - t0)
                            if rep == 0:
                                out[k].append(v)
            own = sum(own_fn(q) is not None for q in qs)
            a, b = (np.asarray(out[k]) for k in fns)
            if a.dtype == bool:
                diff = str(int(np.sum(a != b)))
            else:
                fin = np.isfinite(b)
                diff = f"{np.max(np.abs(a[fin] - b[fin]), initial=0.0):.1e} m"
            for k in fns:
                extra = [f"{own} / {len(qs) - own} batched", diff] if k == label else ["", ""]
                rows.append(
                    [
                        f"{name}: {k}, {case}",
                        str(len(qs)),
                        *stats(np.asarray(t[k])),
                        *extra,
                        str(c.compiles + c.traces),
                    ]
                )
                print(rows[-1], flush=True)
    return rows


def stats(t: np.ndarray) -> list[str]:
    return [C.fmt_s(float(np.median(t))), C.fmt_s(float(np.percentile(t, 99))), C.fmt_s(t.max())]


def robot_rows(name: str, n: int, n_func: int, log) -> tuple[list, dict]:
    robot = load(name)
    T = PERIODS[name]
    t0 = time.perf_counter()
    mon = Monitor(robot, control_period=T)
    t_build = time.perf_counter() - t0
    cases = mixed_run(robot, mon, n)
    rows, all_t, wrong_total, recompiles = [], [], 0, 0
    all_q = []
    for case, qs in cases.items():
        t, aborts, by, rc = time_steps(mon, qs)
        ref = mon.evaluate(qs).abort
        wrong = int(np.sum(aborts != ref))
        wrong_total += wrong
        recompiles += rc
        all_t.append(t)
        all_q.append(qs)
        counts = {k: by.count(k) for k in ("bound", "exact", "every pair", "non-finite")}
        rows.append(
            [
                f"{name}: {case}",
                str(len(qs)),
                *stats(t),
                " / ".join(str(counts[k]) for k in ("bound", "exact", "every pair")),
                str(wrong),
                str(rc),
            ]
        )
        log(rows[-1])
    t = np.concatenate(all_t)
    rows.append([f"**{name}: mixed run (all of the above)**", str(len(t)), *stats(t), "", "", ""])
    # Fail-safe: NaN in q aborts.
    q = all_q[0][0].copy()
    q[0] = np.nan
    nan_ok = mon.step(q).abort
    peer = pin_coal_times(robot, mon, np.concatenate(all_q))
    for pname, pt in peer.items():
        rows.append([f"{name}: pinocchio + coal {pname}", str(len(pt)), *stats(pt), "", "", ""])
    # The functional API on one configuration, per case: below_threshold beside its batched path
    # on the same q (dof,) in turn (an A/B under the same load); the decisions must agree.
    rows += functional_rows(name, robot, mon.thresholds, cases, n_func)
    facts = dict(
        build=t_build,
        wrong=wrong_total,
        recompiles=recompiles,
        nan_aborts=bool(nan_ok),
        pairs=len(robot.pairs),
        shape_pairs=robot.n_shape_pairs,
        T=T,
        thresholds=(float(mon.thresholds.min()), float(mon.thresholds.max())),
        median=float(np.median(t)),
        p99=float(np.percentile(t, 99)),
        max=float(t.max()),
    )
    return rows, facts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300, help="steps per case")
    ap.add_argument("--robots", default="paper,panda")
    ap.add_argument(
        "--n-func", type=int, default=200, help="configurations per case, functional API"
    )
    ap.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = ap.parse_args()
    load_before = C.load_note()
    # The floor of any step: one trivial jitted call, NumPy in, one small array out.
    triv = jax.jit(lambda q: q * 2.0)
    q0 = np.zeros(7, np.float32)
    for _ in range(100):
        np.asarray(triv(q0))
    tt = np.empty(3000)
    for k in range(len(tt)):
        t0 = time.perf_counter()
        np.asarray(triv(q0))
        tt[k] = time.perf_counter() - t0
    rows, facts = [["a trivial jitted call (the floor)", str(len(tt)), *stats(tt), "", "", ""]], {}
    for name in args.robots.split(","):
        r, f = robot_rows(name, args.n, args.n_func, lambda x: print(x, flush=True))
        rows += r
        facts[name] = f
    device = str(jax.devices()[0])
    lines = [
        f"Command: `{C.command_line()}`",
        "",
        f"Device: {device}, {C.cpu_model()}, {len(os.sched_getaffinity(0))} cores; before: "
        f"{load_before}; after: {C.load_note()}. float32. Time = NumPy `q` in → "
        "`bool(decision.abort)` out (host wall clock, `time.perf_counter`), after 50 warm-up "
        "steps per case; pinocchio + coal = one `computeDistances` / `computeCollisions` "
        "(stop at first) call per configuration on the same shape pairs, same configurations.",
        "",
        C.table(
            [
                "case",
                "steps",
                "median",
                "p99",
                "max",
                "decided by bound / exact / every pair",
                "wrong decisions",
                "compiles + traces while timed",
            ],
            rows,
        ),
        "",
    ]
    for name, f in facts.items():
        lines.append(
            f"- {name}: {f['pairs']} pairs ({f['shape_pairs']} shape pairs), control period "
            f"{f['T']} s (thresholds {f['thresholds'][0]:.4f} .. {f['thresholds'][1]:.4f} m); "
            f"monitor built (2 executables and the host step compiled) in {f['build']:.1f} s; "
            f"wrong decisions "
            f"{f['wrong']}; NaN in q aborts: {f['nan_aborts']}; recompilations while timed "
            f"{f['recompiles']}."
        )
    lines += [
        "",
        "Floors (issue #26): mixed run median ≤ 25 µs, p99 ≤ 60 µs, max ≤ 150 µs; 0 wrong "
        "decisions; a single configuration through `min_distance` or `below_threshold` median ≤ "
        "100 µs. Functional API rows: the decided-by column says how many configurations the "
        "call's single-configuration path (the host step's certified bounds) answered itself / "
        "passed on to the batched path, and the wrong column how far its answers are from the "
        "batched path's (decisions that differ; for distances the largest difference, the "
        "batched path's float32 kernels' error); its batched-path rows time the same call with "
        "that path switched off, on the same configurations, in turn with it (two blocks "
        "each). "
        "The p99 and max of a process on a shared, loaded 2-core machine include the "
        "scheduler's preemptions (see the load average); the first row is the cost of any "
        "jitted call here.",
    ]
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        C.write_section("Monitor latency", body)


if __name__ == "__main__":
    main()
