"""Cylinder–cylinder accuracy against the independent oracle (not a timing).

float64: the kernel against ``tests/reference/support.py`` on N random arm-scale pairs (centres in a
2 m box, lengths 0.05–3 m, radii 0.02–0.5 m). float32: the kernel inside one 8192-pair batch against
the float64 kernel on the same pairs (the batch where the pole-seed bug showed). The N oracle pairs
are evaluated in the same float64 call as the 8192 pairs (one compile fewer; the kernel's result
does not depend on its batch). Writes the section ``## Geometry: cylinder accuracy`` of
benchmarks/RESULTS.md.

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): the oracle costs about 0.25 s
per pair on this machine, so the default is N = 60; the README's figures came from ``--n 300``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax

import jaxcollide  # noqa: F401  (XLA flags before jax computes)

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

from jaxcollide.geometry.cylinder import cylinder_cylinder  # noqa: E402
from tests.reference.support import RefShape, reference_signed_distance  # noqa: E402


def _random_pairs(rng, n):
    def one():
        c = rng.uniform(-1, 1, 3)
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        length, r = rng.uniform(0.05, 3), rng.uniform(0.02, 0.5)
        return c - 0.5 * length * ax, c + 0.5 * length * ax, r

    return [one() + one() for _ in range(n)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=60, help="oracle pairs in float64 (default 60)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    kernel = jax.jit(jax.vmap(cylinder_cylinder))

    pairs = _random_pairs(np.random.default_rng(args.seed), args.n)
    oracle_cols = [np.array([p[k] for p in pairs], np.float64) for k in range(6)]
    ref = np.array(
        [
            reference_signed_distance(
                RefShape("cylinder", p0=p[0], p1=p[1], radius=p[2]),
                RefShape("cylinder", p0=p[3], p1=p[4], radius=p[5]),
            )
            for p in pairs
        ]
    )
    rng = np.random.default_rng(0)
    n = 8192
    p0a = rng.normal(size=(n, 3))
    p1a = p0a + rng.normal(size=(n, 3))
    ra = rng.uniform(0.05, 0.4, n)
    p0b = rng.normal(size=(n, 3))
    p1b = p0b + rng.normal(size=(n, 3))
    rb = rng.uniform(0.05, 0.4, n)
    cols = (p0a, p1a, ra, p0b, p1b, rb)
    both = np.asarray(
        kernel(
            *[jnp.asarray(np.concatenate([x, o])) for x, o in zip(cols, oracle_cols, strict=True)]
        )[0]
    )
    s64, sd = both[:n], both[n:]
    err, sep = sd - ref, ref > 0
    s32 = np.asarray(kernel(*[jnp.asarray(x, jnp.float32) for x in cols])[0], np.float64)
    e32 = s32 - s64

    rows = [
        ["float64 vs oracle, separated", int(sep.sum()), f"{np.abs(err[sep]).max():.1e}", "1e-7"],
        [
            "float64 vs oracle, penetrating",
            int((~sep).sum()),
            f"{np.abs(err[~sep]).max():.1e}",
            "1e-6",
        ],
        ["float32 (8192 batch) vs float64 kernel", n, f"{np.abs(e32).max():.1e}", "1e-4"],
    ]
    body = (
        f"Command: `{C.command_line()}`\n\n"
        + C.table(["comparison", "pairs", "max abs error (m)", "floor (m)"], rows)
        + f"\n\nLargest result above the oracle (float64): {err.max():.1e} m; float32 above the "
        f"float64 kernel: {e32.max():.1e} m."
    )
    print(body)
    if not args.no_write:
        C.write_section("Geometry: cylinder accuracy", body)


if __name__ == "__main__":
    main()
