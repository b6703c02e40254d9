"""XLA settings applied before JAX compiles anything.

With JAX 0.10's default CPU fusion emitters, vmapped gradients of elementwise geometry kernels were
reported (before this project) to compile for over 100 s and run ~100x slower. With today's kernels,
``benchmarks/compile_times.py`` measured (2-core CPU, load 3-4, see benchmarks/RESULTS.md): vmapped
gradient of the cylinder signed distance 8.2 s with ``--xla_cpu_use_fusion_emitters=false`` vs 13.5 s
with the emitters; gradient of the paper arm's ``min_distance`` 28 s vs over 38 s (stopped); the
forward kernel 5.2 s vs 4.1 s. Run time with the emitters off was 10-25 % slower. We keep the flag for
the shorter compiles of the gradients (what planners and maps use). XLA reads ``XLA_FLAGS`` when its
backend starts, so appending the flag at import time works as long as no JAX computation has run yet.
Set ``JAXCOLLIDE_KEEP_XLA_FLAGS=1`` to leave ``XLA_FLAGS`` untouched. The flag only affects the CPU
backend; GPU backends ignore it.
"""

from __future__ import annotations

import os

FUSION_FLAG = "--xla_cpu_use_fusion_emitters=false"


def configure_xla_flags() -> None:
    """Append the CPU fusion-emitter flag to ``XLA_FLAGS`` unless the user chose otherwise."""
    if os.environ.get("JAXCOLLIDE_KEEP_XLA_FLAGS"):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {FUSION_FLAG}".strip()
