"""XLA settings applied before JAX compiles anything.

JAX 0.10's CPU backend, with its default fusion emitters, was measured here compiling vmapped gradients
of our elementwise geometry kernels for over 100 s and running them ~100x slower; turning the emitters
off (``--xla_cpu_use_fusion_emitters=false``) brought that to seconds. XLA reads ``XLA_FLAGS`` when its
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
