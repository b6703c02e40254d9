"""Shared helpers for the benchmark scripts: timing, compile time, memory, machine facts, RESULTS.md.

Every benchmark script imports this module first (it imports :mod:`jaxcollide`, which sets the XLA CPU
flag before JAX starts a backend, and opts in to :func:`jaxcollide.retain_freed_memory`). Timing rules (STYLE.md, principle 9): compile time is measured apart
from run time (``jax.jit(f).lower(...).compile()``), every timed call ends with ``block_until_ready``,
the figure reported is the median of several warm runs, and the device and batch size go with it.

RESULTS.md is made of ``## Title`` sections. A script owns its sections and replaces them with
:func:`write_section` (text between its ``## Title`` line and the next ``## `` line); ``run_all.py``
rewrites only the header above the first section and reorders/annotates sections.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib.metadata
import json
import os
import platform
import resource
import shlex
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

# The benchmarks time compiles: no persistent compilation cache unless a script asks for one
# (importing jaxcollide turns it on by default; benchmarks/robots.py times first calls with it).
os.environ.setdefault("JAXCOLLIDE_NO_CACHE", "1")

import jaxcollide  # sets XLA_FLAGS before any JAX backend starts

# The benchmarks measure the library as a throughput user runs it: with glibc keeping freed memory
# (jaxcollide.retain_freed_memory, an opt-in; docs/performance.md).
RETAINED_MEMORY = jaxcollide.retain_freed_memory()

ROOT = Path(__file__).resolve().parent.parent
# run_all.py passes its --results path down to the scripts it runs.
RESULTS = Path(os.environ.get("JAXCOLLIDE_BENCH_RESULTS", ROOT / "benchmarks" / "RESULTS.md"))
OUT = ROOT / "out" / "bench"

# Packages whose versions go into the RESULTS.md header (distribution names).
VERSION_PACKAGES = (
    "jax",
    "jaxlib",
    "numpy",
    "scipy",
    "optax",
    "coal",
    "pin",
    "python-fcl",
    "mujoco",
    "mujoco-mjx",
    "trimesh",
    "yourdfpy",
)


# ----------------------------------------------------------------------------------------------
# Timing
# ----------------------------------------------------------------------------------------------


def block(x: Any) -> Any:
    """``block_until_ready`` on every array leaf of ``x`` (a no-op for non-JAX values)."""
    import jax

    return jax.block_until_ready(x)


def compile_fn(fn: Callable, *args: Any, **kwargs: Any) -> tuple[Callable, float]:
    """Ahead-of-time compile ``jax.jit(fn, **kwargs)`` for ``args``; return (executable, seconds).

    The seconds cover tracing, lowering and XLA compilation: what a user waits for on the first call.
    ``fn`` may already be jitted: without ``kwargs`` it is lowered itself, so that its own
    ``compiler_options`` hold (JAX refuses them on a nested jit) and its compilation cache is the
    one its later calls hit.
    """
    import jax

    t0 = time.perf_counter()
    jitted = fn if not kwargs and hasattr(fn, "lower") else jax.jit(fn, **kwargs)
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def time_fn(
    fn: Callable,
    *args: Any,
    repeats: int = 7,
    min_time: float = 0.2,
    max_time: float = 20.0,
    warmup: int = 1,
) -> dict:
    """Median wall time of ``fn(*args)`` (blocked until ready), over warm runs.

    Each sample times ``n`` back-to-back calls, with ``n`` chosen so that one sample lasts at least
    ``min_time / repeats`` seconds (so that microsecond calls are not dominated by timer resolution);
    ``repeats`` samples are taken, or fewer if ``max_time`` would be exceeded (never fewer than
    ``min(3, repeats)``).
    Returns seconds per call: ``median``, ``min``, ``max`` (over samples), ``samples``, ``calls``.
    """
    for _ in range(warmup):
        block(fn(*args))
    # Calibrate the number of calls per sample.
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            out = fn(*args)
        block(out)
        dt = time.perf_counter() - t0
        target = min_time / repeats
        if dt >= target or n >= 1 << 20:
            break
        n = max(2 * n, min(16 * n, int(n * target / max(dt, 1e-9)) + 1))
    per = [dt / n]
    start = time.perf_counter()
    while len(per) < repeats and (
        len(per) < min(3, repeats) or time.perf_counter() - start < max_time
    ):
        t0 = time.perf_counter()
        for _ in range(n):
            out = fn(*args)
        block(out)
        per.append((time.perf_counter() - t0) / n)
    return {
        "median": statistics.median(per),
        "min": min(per),
        "max": max(per),
        "samples": len(per),
        "calls": n,
    }


def time_sized(
    fn: Callable,
    *args: Any,
    single_above: float = 1.0,
    repeats: int = 5,
    min_time: float = 0.2,
    max_time: float = 10.0,
) -> dict:
    """Time an already compiled ``fn(*args)``, sized to what one call costs.

    The first call is timed on its own. If it took ``single_above`` seconds or more, that single
    call is the result (``samples == 1``, ``single`` True): a large batch of a slow kernel is timed
    by one warm run (compiled beforehand, so no compile in it) rather than not at all. Otherwise it
    served as the warm-up and :func:`time_fn` takes the median of ``repeats`` samples.
    """
    t0 = time.perf_counter()
    block(fn(*args))
    first = time.perf_counter() - t0
    if first >= single_above:
        return {
            "median": first,
            "min": first,
            "max": first,
            "samples": 1,
            "calls": 1,
            "single": True,
        }
    out = time_fn(fn, *args, repeats=repeats, min_time=min_time, max_time=max_time, warmup=0)
    return {**out, "single": False}


def time_each(fn: Callable, inputs: Sequence[Any], warmup: int = 20) -> dict:
    """Per-call latencies of ``fn(x)`` for each ``x`` in ``inputs`` (one timer pair per call).

    For single-call latency (e.g. a monitor step from NumPy in to a Python bool out): returns
    seconds ``median``, ``p90``, ``p99``, ``min``, ``max`` and ``n``.
    """
    for x in inputs[:warmup]:
        fn(x)
    lat = []
    for x in inputs:
        t0 = time.perf_counter()
        fn(x)
        lat.append(time.perf_counter() - t0)
    lat.sort()
    n = len(lat)

    def q(p: float) -> float:
        return lat[min(n - 1, int(p * n))]

    return {
        "median": statistics.median(lat),
        "p90": q(0.90),
        "p99": q(0.99),
        "min": lat[0],
        "max": lat[-1],
        "n": n,
    }


# ----------------------------------------------------------------------------------------------
# Time budget of a script
# ----------------------------------------------------------------------------------------------


def process_age() -> float:
    """Seconds since this process started (``/proc/self/stat``; since import of this module if that
    cannot be read), so that a budget counts the interpreter's and JAX's start-up too."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    return time.perf_counter() - _IMPORTED


_IMPORTED = time.perf_counter()


class Budget:
    """The wall-clock seconds a script allows itself, counted from its process start.

    ``make bench`` (benchmarks/run_all.py) kills a script at its time limit; a script that checks
    :meth:`fits` before each optional step instead stops starting steps that would end past its own
    budget (set below that limit) and reports them as not run, with :meth:`why`.
    """

    def __init__(self, seconds: float | None):
        self.seconds = None if seconds is None or seconds <= 0 else float(seconds)
        self._t0 = time.perf_counter() - process_age()

    def spent(self) -> float:
        return time.perf_counter() - self._t0

    def left(self) -> float:
        return float("inf") if self.seconds is None else self.seconds - self.spent()

    def fits(self, estimate: float = 0.0) -> bool:
        """True when a step estimated to take ``estimate`` seconds would end inside the budget."""
        return estimate <= self.left()

    def why(
        self, estimate: float | None = None, flag: str = "--budget", short: bool = False
    ) -> str:
        """The reason for a step not run, e.g. "not run: ~40 s needed, 12 s left of the 60 s budget"
        (``short``: "not run (budget)", for table cells whose section explains the budget)."""
        if short:
            return "not run (budget)"
        need = (
            f"~{estimate:.0f} s needed, " if estimate is not None and estimate == estimate else ""
        )
        left = max(0.0, self.left())
        return (
            f"not run: {need}{left:.0f} s left of the script's {self.seconds:.0f} s budget "
            f"(`{flag}` to change)"
        )


PARTIAL_NOTE = (
    "> **Partial: written while the script was still running; it stopped (time limit or error) "
    "before the rows marked pending were measured.**"
)
PENDING = "pending"


# ----------------------------------------------------------------------------------------------
# Memory and cost
# ----------------------------------------------------------------------------------------------


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far, MiB (``getrusage``; monotone in time)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def xla_buffer_mib(compiled: Any) -> float | None:
    """Arguments + outputs + temporaries of a compiled executable, MiB (XLA's memory analysis)."""
    try:
        m = compiled.memory_analysis()
    except Exception:  # some backends do not implement it
        return None
    if m is None:
        return None
    total = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
    return (total - m.alias_size_in_bytes) / 2**20


def xla_cost(compiled: Any) -> dict:
    """XLA's static cost estimate of a compiled executable: ``flops``, ``transcendentals``, ``bytes``.

    XLA counts one flop per elementwise add/mul/compare/select, and a transcendental (sin, exp, sqrt,
    atan2...) separately; loops (``while``) are counted once per body, not per iteration.
    """
    try:
        c = compiled.cost_analysis()
    except Exception:
        return {}
    if isinstance(c, (list, tuple)):
        c = c[0] if c else {}
    c = c or {}
    return {
        "flops": float(c.get("flops", float("nan"))),
        "transcendentals": float(c.get("transcendentals", float("nan"))),
        "bytes": float(c.get("bytes accessed", float("nan"))),
    }


# ----------------------------------------------------------------------------------------------
# Formatting
# ----------------------------------------------------------------------------------------------


def fmt_s(seconds: float | None) -> str:
    """A duration with a readable unit (ns, µs, ms, s)."""
    if seconds is None or seconds != seconds:
        return "—"
    a = abs(seconds)
    if a < 1e-6:
        return f"{seconds * 1e9:.0f} ns"
    if a < 1e-3:
        return f"{seconds * 1e6:.3g} µs"
    if a < 1.0:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds:.3g} s"


def fmt_n(n: int) -> str:
    """A batch size as 1, 100, 1e4, 1e6 (powers of ten above 1000 in e-notation)."""
    if n >= 10_000 and str(n).rstrip("0") == "1":
        return f"1e{len(str(n)) - 1}"
    return str(n)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command that ran this script, relative to the repository root, for RESULTS.md."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]).resolve()
    with contextlib.suppress(ValueError):
        argv[0] = str(script.relative_to(ROOT))
    return ".venv/bin/python " + " ".join(shlex.quote(a) for a in argv)


# ----------------------------------------------------------------------------------------------
# Machine facts
# ----------------------------------------------------------------------------------------------


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (plus family/model numbers, which name the core)."""
    info: dict[str, str] = {}
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if ":" in line:
                k, v = (s.strip() for s in line.split(":", 1))
                info.setdefault(k, v)
    name = info.get("model name", platform.processor() or "unknown")
    fam, mod = info.get("cpu family"), info.get("model")
    return f"{name} (family {fam}, model {mod})" if fam and mod else name


def cpu_flags() -> set[str]:
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    return set()


def mem_total_gib() -> float:
    with contextlib.suppress(OSError), open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    return float("nan")


def versions() -> dict[str, str]:
    """Versions of python and the packages in :data:`VERSION_PACKAGES` (``—`` when missing)."""
    v = {"python": platform.python_version()}
    for name in VERSION_PACKAGES:
        try:
            v[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            v[name] = "—"
    return v


def machine_info() -> dict:
    """Facts for the RESULTS.md header: CPU, cores, memory, load, JAX devices, XLA_FLAGS, versions."""
    import jax

    return {
        "cpu": cpu_model(),
        "cores": len(os.sched_getaffinity(0)),
        "mem_gib": mem_total_gib(),
        "avx2_fma": {"avx2", "fma"} <= cpu_flags(),
        "load": os.getloadavg(),
        "jax_devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "versions": versions(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }


def load_note() -> str:
    """One line: the 1-minute load average, flagged when the machine was busy (> 1.5)."""
    la = os.getloadavg()[0]
    flag = " — machine busy: timings not publishable" if la > 1.5 else ""
    return f"load average {la:.2f}{flag}"


# ----------------------------------------------------------------------------------------------
# RESULTS.md sections
# ----------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _locked(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(path.suffix + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def split_sections(text: str) -> tuple[str, list[tuple[str, str]]]:
    """Split markdown into (header before the first ``## ``, [(title, body including its line)])."""
    header: list[str] = []
    sections: list[tuple[str, list[str]]] = []
    in_code = False
    for line in text.splitlines(keepends=True):
        if line.lstrip().startswith("```"):
            in_code = not in_code
        if not in_code and line.startswith("## "):
            sections.append((line[3:].strip(), [line]))
        elif sections:
            sections[-1][1].append(line)
        else:
            header.append(line)
    return "".join(header), [(t, "".join(b)) for t, b in sections]


def join_sections(header: str, sections: Sequence[tuple[str, str]]) -> str:
    parts = [header.rstrip("\n") + "\n\n"] if header.strip() else []
    parts += [body.rstrip("\n") + "\n\n" for _, body in sections]
    return "".join(parts).rstrip("\n") + "\n"


def write_section(title: str, body: str, path: Path = RESULTS) -> None:
    """Replace (or append) the section ``## {title}`` of ``path`` with ``body`` (file-locked)."""
    block_ = f"## {title}\n\n{body.strip()}\n"
    with _locked(path):
        text = path.read_text() if path.exists() else "# Benchmark results\n"
        header, sections = split_sections(text)
        for k, (t, _) in enumerate(sections):
            if t == title:
                sections[k] = (title, block_)
                break
        else:
            sections.append((title, block_))
        path.write_text(join_sections(header, sections))


def save_json(name: str, data: Any) -> Path:
    """Write ``out/bench/{name}.json`` (machine-readable results other scripts may read)."""
    OUT.mkdir(parents=True, exist_ok=True)
    p = OUT / f"{name}.json"
    p.write_text(json.dumps(data, indent=1, default=float))
    return p


def load_json(name: str) -> Any | None:
    p = OUT / f"{name}.json"
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except ValueError:
        return None


# ----------------------------------------------------------------------------------------------
# Inputs shared by several scripts
# ----------------------------------------------------------------------------------------------


def random_configs(robot: Any, n: int, seed: int = 0, dtype: Any = "float32") -> Any:
    """``(n, dof)`` NumPy joint values drawn uniformly within the robot's limits (±π if unlimited)."""
    import numpy as np

    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    rng = np.random.default_rng(seed)
    return (lo + (hi - lo) * rng.random((n, robot.dof))).astype(dtype)


def random_cylinder_pairs(n: int, seed: int = 0, dtype: Any = "float32") -> tuple:
    """Arm-scale cylinder pairs as NumPy arrays ``(p0a, p1a, ra, p0b, p1b, rb)``, leading axis n.

    Lengths 0.05–5 m, radii 0.02–0.5 m, centres uniform in a 3 m cube, directions uniform.
    """
    import numpy as np

    rng = np.random.default_rng(seed)

    def one():
        c = rng.uniform(-1.5, 1.5, (n, 3))
        u = rng.standard_normal((n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        h = 0.5 * rng.uniform(0.05, 5.0, (n, 1))
        r = rng.uniform(0.02, 0.5, n)
        return (c - h * u).astype(dtype), (c + h * u).astype(dtype), r.astype(dtype)

    return one() + one()


# ----------------------------------------------------------------------------------------------
# Counting operations by walking the jaxpr (loops multiplied by their trip counts)
# ----------------------------------------------------------------------------------------------

_TRANSCENDENTAL = {
    "sqrt", "rsqrt", "cbrt", "exp", "exp2", "log", "log1p", "expm1", "sin", "cos", "tan",
    "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
    "logistic", "erf", "erfc", "erf_inv", "pow", "lgamma", "digamma",
}  # fmt: skip
_ARITH = {
    "add", "add_any", "sub", "mul", "div", "rem", "max", "min", "neg", "abs", "sign", "floor",
    "ceil", "round", "select_n", "eq", "ne", "lt", "le", "gt", "ge", "and", "or", "not", "xor",
    "is_finite", "nextafter", "square", "reciprocal", "copysign", "clamp",
}  # fmt: skip
_REDUCE = {"reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "argmin", "argmax",
           "reduce_and", "reduce_or", "cumsum", "cummax", "cummin", "cumprod"}  # fmt: skip


def _size(aval: Any) -> int:
    import numpy as np

    return int(np.prod(getattr(aval, "shape", ()), dtype=np.int64))


def _count_jaxpr(jaxpr: Any, acc: dict, mult: float) -> None:
    import jax.extend.core as jcore
    import numpy as np

    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        p = eqn.params
        out = max((_size(v.aval) for v in eqn.outvars), default=0)
        if name == "scan":
            _count_jaxpr(p["jaxpr"].jaxpr, acc, mult * p["length"])
        elif name == "while":
            acc["unknown_loops"] += 1  # trip count not static: counted once
            _count_jaxpr(p["body_jaxpr"].jaxpr, acc, mult)
            _count_jaxpr(p["cond_jaxpr"].jaxpr, acc, mult)
        elif name == "cond":
            best: dict | None = None
            for br in p["branches"]:
                sub = {"flops": 0.0, "transcendentals": 0.0, "unknown_loops": 0}
                _count_jaxpr(br.jaxpr, sub, mult)
                if best is None or sub["flops"] > best["flops"]:
                    best = sub
            for k in acc:
                acc[k] += best[k] if best else 0
        elif name == "dot_general":
            (lc, _), _ = p["dimension_numbers"]
            shp = eqn.invars[0].aval.shape
            k = int(np.prod([shp[i] for i in lc], dtype=np.int64)) if lc else 1
            acc["flops"] += mult * 2.0 * out * k
        elif name in _TRANSCENDENTAL:
            acc["transcendentals"] += mult * out
        elif name in _ARITH:
            acc["flops"] += mult * out
        elif name == "integer_pow":
            acc["flops"] += mult * out * max(1, abs(int(p["y"])) - 1)
        elif name in _REDUCE:
            acc["flops"] += mult * max((_size(v.aval) for v in eqn.invars), default=0)
        else:
            # Calls (jit, custom_jvp/vjp, remat, ...): recurse into any sub-jaxpr they carry.
            for v in p.values():
                for sub in v if isinstance(v, (tuple, list)) else (v,):
                    if isinstance(sub, jcore.ClosedJaxpr):
                        _count_jaxpr(sub.jaxpr, acc, mult)
                    elif isinstance(sub, jcore.Jaxpr):
                        _count_jaxpr(sub, acc, mult)


def jaxpr_ops(fn: Callable, *args: Any) -> dict:
    """Count arithmetic operations of ``fn(*args)`` from its jaxpr, loops times their trip count.

    ``flops``: elementwise arithmetic, comparisons and selects (1 per output element), reductions
    (1 per input element), ``dot_general`` (2·M·N·K); ``transcendentals`` (sqrt, sin, atan2, ...)
    separately, one per element (each costs tens of flops in a vectorised polynomial);
    ``unknown_loops``: ``while`` loops whose trip count is not static (counted once). Data movement
    (gather, broadcast, reshape, concatenate) counts 0. This is a count of what the program asks
    for, before XLA's simplifications.
    """
    import jax

    acc = {"flops": 0.0, "transcendentals": 0.0, "unknown_loops": 0}
    _count_jaxpr(jax.make_jaxpr(fn)(*args).jaxpr, acc, 1.0)
    return acc
