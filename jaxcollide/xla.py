"""XLA settings, applied when jaxcollide is imported (before JAX compiles anything).

What :func:`configure_xla_flags` sets, and why (figures: benchmarks/RESULTS.md, "Compile times"):

* ``--xla_cpu_use_fusion_emitters=false``: the legacy CPU emitters compile every program of the
  library faster, and gradients of the geometry kernels run fast with them. Forward-only programs
  that run on concrete arrays turn the new emitters back on for themselves
  (:func:`forward_options`, :func:`forward_jit`), where they run faster (the robot checks on
  large batches only: ``jaxcollide.check.EMITTERS_FROM``).
* ``--xla_backend_optimization_level=1``: compiles faster than XLA's default level and runs these
  programs as fast.
* ``--xla_cpu_experimental_ynn_fusion_type=…DOT,…CONVOLUTION`` (jaxlib 0.10 only; XLA aborts on
  a flag it does not know): YNNPACK for matrix products only. As the kernel of small reductions
  (the minimum over a pair's candidate directions) it ran slower and less steadily than XLA's own.
* ``jax_cpu_enable_async_dispatch=False``: a jitted call runs on the calling thread instead of
  being handed to a worker thread and waited for, which shortens the real-time monitor's step.

``XLA_FLAGS`` is read when the backend starts, so these take effect only if jaxcollide is imported
before the first JAX computation. Flags already present in ``XLA_FLAGS`` are kept;
``JAXCOLLIDE_KEEP_XLA_FLAGS=1`` leaves ``XLA_FLAGS`` and the dispatch setting alone, and an
explicit ``JAX_CPU_ENABLE_ASYNC_DISPATCH`` leaves the dispatch setting alone. GPU backends ignore
the CPU flags.

Applied at import unless ``JAXCOLLIDE_NO_CACHE`` is set: :func:`enable_default_cache` (JAX's
persistent compilation cache in :func:`default_cache_dir`, so that a later process loads the
programs a first one compiled). Opt-in, never applied at import: :func:`retain_freed_memory` (glibc
keeps freed memory, so a large batch's temporaries reuse the last call's pages instead of faulting
in fresh ones).
"""

from __future__ import annotations

import ctypes
import functools
import os
import re
import sys
import warnings
from pathlib import Path

FUSION_FLAG = "--xla_cpu_use_fusion_emitters=false"
OPT_LEVEL_FLAG = "--xla_backend_optimization_level=1"
# YNNPACK for dots (and convolutions) only, not for reductions and elementwise kernels: see the
# module docstring. The flag is experimental, and XLA aborts on an unknown one, so it is set for
# the jaxlib series it was measured with only (pyproject pins jax to 0.10).
YNN_FLAG = (
    "--xla_cpu_experimental_ynn_fusion_type="
    "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT,LIBRARY_FUSION_TYPE_INDIVIDUAL_CONVOLUTION"
)
_YNN_FLAG_SERIES = "0.10."


def _jaxlib_version() -> str:
    # jaxlib's own module (jax imports it anyway), not importlib.metadata, which is slow to import.
    try:
        from jaxlib.version import __version__
    except ImportError:
        return ""
    return __version__


def warn_unsafe_flags(flags: str | None = None) -> bool:
    """Warn (``RuntimeWarning``) where ``XLA_FLAGS`` (or ``flags``) holds a setting under which
    the library's results are known to be wrong, and return whether it did.

    ``--xla_backend_optimization_level=0``: on the CPU backend, float32 robot checks compiled at
    that level have given cylinder-cylinder distances wrong by tenths of a metre, above the true
    distance as well as below (float64, and levels 1 and up, agree with the exact reference).
    Only a warning, since the flags are yours (:func:`configure_xla_flags` keeps them)."""
    flags = os.environ.get("XLA_FLAGS", "") if flags is None else flags
    if not re.search(r"--xla_backend_optimization_level=0(\s|$)", flags):
        return False
    warnings.warn(
        "jaxcollide: XLA_FLAGS sets --xla_backend_optimization_level=0, at which the CPU "
        "backend has computed wrong float32 cylinder distances in the robot checks (by tenths "
        "of a metre, above the truth as well as below); remove it (the library sets level 1) "
        "or work in float64.",
        RuntimeWarning,
        stacklevel=2,
    )
    return True


def configure_xla_flags() -> None:
    """Append the CPU fusion-emitter, optimisation-level and YNNPACK flags to ``XLA_FLAGS`` and
    make CPU dispatch synchronous, unless the user chose otherwise; warn about a setting known to
    give wrong results (:func:`warn_unsafe_flags`)."""
    warn_unsafe_flags()
    if os.environ.get("JAXCOLLIDE_KEEP_XLA_FLAGS"):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in flags:
        flags = f"{flags} {FUSION_FLAG}".strip()
    if "xla_backend_optimization_level" not in flags:
        flags = f"{flags} {OPT_LEVEL_FLAG}"
    if "xla_cpu_experimental_ynn_fusion_type" not in flags and _jaxlib_version().startswith(
        _YNN_FLAG_SERIES
    ):
        flags = f"{flags} {YNN_FLAG}"
    os.environ["XLA_FLAGS"] = flags
    if "JAX_CPU_ENABLE_ASYNC_DISPATCH" not in os.environ:
        import jax  # importing jax starts no backend

        jax.config.update("jax_cpu_enable_async_dispatch", False)


# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4


def retain_freed_memory() -> bool:
    """Opt in: make glibc's ``malloc`` keep the memory that large blocks free, for reuse, instead
    of returning it to the system (``mallopt``: no ``mmap`` for large blocks, no heap trimming).

    XLA's CPU runtime allocates each call's temporaries afresh; glibc serves blocks that large
    with ``mmap`` and unmaps them when freed, so every call on a large batch pays a page fault per
    4 KiB it touches. Kept, one call's buffers are the pages of the last (``tests/test_xla.py``
    counts the faults both ways). The price: the process's resident memory stays at its peak,
    and large NumPy copies may meet an unlucky page offset and run slower. Call it once, early;
    it stays for the life of the process.

    Returns:
      whether the settings were applied (not off Linux, nor where the C library has no
      ``mallopt``, e.g. musl).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) & bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))


def forward_options() -> dict:
    """``compiler_options`` for a top-level, forward-only program: XLA's CPU fusion emitters on
    (see the module docstring); empty on other backends or with ``JAXCOLLIDE_KEEP_XLA_FLAGS``."""
    if os.environ.get("JAXCOLLIDE_KEEP_XLA_FLAGS"):
        return {}
    import jax

    return {"xla_cpu_use_fusion_emitters": True} if jax.default_backend() == "cpu" else {}


@functools.cache
def forward_jit(fn):
    """``jax.jit(fn)`` compiled with :func:`forward_options`, one per ``fn``: for calls on
    concrete arrays only (JAX refuses compiler options on a nested ``jit``, and a program that
    is differentiated keeps the default emitters; see :func:`concrete`)."""
    import jax

    return jax.jit(fn, compiler_options=forward_options())


@functools.cache
def plain_jit(fn):
    """``jax.jit(fn)``, one per ``fn``, with the process-wide settings: :func:`forward_jit`'s
    counterpart for the same function (the two are different programs)."""
    import jax

    return jax.jit(fn)


def concrete(*xs) -> bool:
    """Whether no leaf of ``xs`` is a JAX tracer (a call outside ``jit``, ``vmap`` and ``grad``:
    nothing to differentiate, so :func:`forward_jit`'s program may run it)."""
    import jax

    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def transformed_in_jit(*xs) -> bool:
    """Whether a JAX tracer among the leaves of ``xs`` belongs to a transformation (``grad``,
    ``vmap``, ...) applied inside an enclosing ``jit``: where a library function is better traced
    inline than as a nested ``jit``. Linearising a nested ``jit`` traces its body whole first (a
    ``custom_jvp`` function's primal included) and only then its derivative; inline, only the
    derivative rule is traced. False without an enclosing ``jit`` (the nested one is then the
    compiled program) and directly under ``jit`` (where a nested one shares its trace with the
    calls on concrete arrays)."""
    import jax
    from jax.interpreters.partial_eval import DynamicJaxprTracer

    for x in jax.tree_util.tree_leaves(xs):
        if not isinstance(x, jax.core.Tracer) or isinstance(x, DynamicJaxprTracer):
            continue
        trace = getattr(x, "_trace", None)
        while trace is not None:  # the transformations' traces, outermost last
            if type(trace).__name__ == "DynamicJaxprTrace":
                return True
            trace = getattr(trace, "parent_trace", None)
    return False


def default_cache_dir() -> Path:
    """Where :func:`enable_compilation_cache` puts compiled programs by default:
    ``$JAXCOLLIDE_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxcollide/xla``, else
    ``~/.cache/jaxcollide/xla``."""
    if os.environ.get("JAXCOLLIDE_CACHE_DIR"):
        return Path(os.environ["JAXCOLLIDE_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "jaxcollide" / "xla"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path:
    """Turn on JAX's persistent compilation cache for this process, so that a program compiled
    once (the monitor's step, ``min_distance`` of a batch shape, the command line's checks) is
    loaded from disk by later processes instead of compiled again.

    The setting is JAX's and process-wide (``jax_compilation_cache_dir``): every program this
    process compiles for more than JAX's threshold (``jax_persistent_cache_min_compile_time_secs``,
    1 s by default) is written there. If a cache directory is already configured (for example by
    ``JAX_COMPILATION_CACHE_DIR``) it is kept and returned, except the import's default, which a
    ``path`` replaces (call it before the first compile). The command line calls this unless
    ``JAXCOLLIDE_NO_CACHE`` is set, and so does importing jaxcollide (:func:`enable_default_cache`).

    Args:
      path: the directory (created if missing); default :func:`default_cache_dir`.

    Returns:
      the directory in use.

    Raises:
      OSError: the directory cannot be created. RuntimeError: no ``path``, no
        ``$JAXCOLLIDE_CACHE_DIR`` or ``$XDG_CACHE_HOME``, and no home directory.
    """
    import jax

    global _DEFAULT_IN_USE
    current = jax.config.jax_compilation_cache_dir
    # Kept, unless it is the import's default and another path is asked for.
    if current and not (path is not None and current == _DEFAULT_IN_USE):
        return Path(current)
    p = Path(path).expanduser() if path is not None else default_cache_dir()
    p.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(p))
    _DEFAULT_IN_USE = None
    return p


_DEFAULT_IN_USE: str | None = None  # the directory enable_default_cache set, while it is in use


def enable_default_cache() -> Path | None:
    """The library's default, applied when jaxcollide is imported: :func:`enable_compilation_cache`
    in :func:`default_cache_dir`, unless ``JAXCOLLIDE_NO_CACHE`` is set (to anything non-empty).

    Returns:
      the directory in use, or None when turned off or when the directory cannot be created (an
      unwritable or unknown home: the library then runs without a cache).
    """
    global _DEFAULT_IN_USE
    if os.environ.get("JAXCOLLIDE_NO_CACHE"):
        return None
    import jax

    if jax.config.jax_compilation_cache_dir:  # chosen already (JAX_COMPILATION_CACHE_DIR): kept
        return Path(jax.config.jax_compilation_cache_dir)
    try:
        p = enable_compilation_cache()
    except (OSError, RuntimeError):
        return None
    _DEFAULT_IN_USE = str(p)
    return p
