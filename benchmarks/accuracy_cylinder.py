"""Cylinder–cylinder accuracy against the independent oracle (not a timing).

float64: the kernel against ``tests/reference/support.py`` on N random arm-scale pairs (centres in a
2 m box, lengths 0.05–3 m, radii 0.02–0.5 m). float32: the kernel inside one 8192-pair batch against
the float64 kernel on the same pairs (the batch where the pole-seed bug showed). The N oracle pairs
are evaluated in the same float64 call as the 8192 pairs (one compile fewer; the kernel's result
does not depend on its batch). Writes the section ``## Geometry: cylinder accuracy`` of
benchmarks/RESULTS.md.

Second table, the screen: the oracle is too slow for large samples, so ``--screen`` pairs per named
case of tests/test_cylinder.py (and of the benchmarks' random arm-scale distribution) go through the
float64 kernel and through :func:`_support_screen`, an independent search for a direction whose
support value beats the kernel's: any unit n gives a lower bound -h(n) of the signed distance, so a
screen value above the kernel's proves a miss (the kernel's figure is then too low: the safe side,
but outside the accuracy floor). A screen, not a proof of correctness: a miss it does not find is
not ruled out.

Sizing (``make bench`` kills it at its entry in ``run_all.LIMITS``): the oracle costs about 0.25 s
per pair on this machine, so the default is N = 60; the README's figures came from ``--n 300``.
The screen's default of 1,000 pairs per case takes about 25 s.

The kernel is called as ``jax.vmap`` of single pairs: the plain search, which the robot checks and
small batches run. ``--tiered`` calls it on the whole batch instead, so that batches of at least
``cylinder.TIER_MIN`` pairs (``--screen 5000``) run the tiered search of ``signed_distance``.
``--forward`` compiles it as ``signed_distance`` compiles itself for concrete arrays
(``jaxcollide.xla.forward_options()``: XLA's CPU fusion emitters on) instead of as a traced call.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax

import jaxcollide  # (XLA flags before jax computes; also used below)

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

from jaxcollide.geometry.cylinder import cylinder_cylinder  # noqa: E402
from jaxcollide.xla import forward_options  # noqa: E402
from tests.reference.support import RefShape, reference_signed_distance  # noqa: E402


def _random_pairs(rng, n):
    def one():
        c = rng.uniform(-1, 1, 3)
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        length, r = rng.uniform(0.05, 3), rng.uniform(0.02, 0.5)
        return c - 0.5 * length * ax, c + 0.5 * length * ax, r

    return [one() + one() for _ in range(n)]


def _support_screen(cols, samples: int = 2048, starts: int = 6, iters: int = 50):
    """A lower bound of sd per pair, found independently of the kernel: -h(n) at the best of
    ``samples`` Fibonacci directions, each of the ``starts`` best refined by a pattern search on the
    sphere (four tangent moves per step, the step shrinking 0.7x per iteration, the tangent frame
    turned by a golden angle each time so that a ridge cannot trap it). ``-h(n) <= sd`` holds for
    every unit ``n``, so a value above the kernel's proves that the kernel missed the minimum."""
    p0a, p1a, ra, p0b, p1b, rb = (jnp.asarray(c, jnp.float64) for c in cols)

    def axis(p0, p1):
        u = p1 - p0
        length = jnp.linalg.norm(u, axis=-1, keepdims=True)
        return 0.5 * (p0 + p1), u / length, 0.5 * length

    ca, a, al = axis(p0a, p1a)
    cb, b, be = axis(p0b, p1b)
    d = ca - cb

    def h(n):  # n (P, K, 3) unit
        an = jnp.einsum("pkc,pc->pk", n, a)
        bn = jnp.einsum("pkc,pc->pk", n, b)
        return (
            jnp.einsum("pkc,pc->pk", n, d)
            + al * jnp.abs(an)
            + be * jnp.abs(bn)
            + ra[:, None] * jnp.linalg.norm(jnp.cross(a[:, None], n), axis=-1)
            + rb[:, None] * jnp.linalg.norm(jnp.cross(b[:, None], n), axis=-1)
        )  # |a x n|, not sqrt(1 - (a.n)^2): no cancellation next to a pole

    i = np.arange(samples) + 0.5
    z = 1 - 2 * i / samples
    phi = np.pi * (1 + np.sqrt(5)) * i
    dirs = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], -1)
    hs = h(jnp.broadcast_to(jnp.asarray(dirs), (len(d), samples, 3)))
    n = jnp.asarray(dirs)[jnp.argsort(hs, axis=-1)[:, :starts]]  # (P, K, 3)
    best = h(n)
    step = 0.05
    for it in range(iters):
        ref = jnp.where(jnp.abs(n[..., :1]) < 0.9, jnp.array([1.0, 0, 0]), jnp.array([0, 1.0, 0]))
        t1 = jnp.cross(n, ref)
        t1 /= jnp.linalg.norm(t1, axis=-1, keepdims=True)
        t2 = jnp.cross(n, t1)
        ang = it * 2.399963
        u, v = np.cos(ang) * t1 + np.sin(ang) * t2, -np.sin(ang) * t1 + np.cos(ang) * t2
        for m in (u, -u, v, -v):
            cand = n + step * m
            cand /= jnp.linalg.norm(cand, axis=-1, keepdims=True)
            hc = h(cand)
            better = hc < best
            n = jnp.where(better[..., None], cand, n)
            best = jnp.where(better, hc, best)
        step *= 0.7
    return -np.asarray(jnp.min(best, axis=-1))


def _paper_pairs(count: int) -> list[np.ndarray]:
    """``count`` cylinder pairs of the paper arm, each a checked shape pair in a uniform random
    configuration (seed 1): robot geometry has what random pairs rarely do, perpendicular and
    parallel axes and end faces meeting (the kernel once missed separated minima there)."""
    from jaxcollide.world import World

    robot = jaxcollide.load_robot("paper")
    grp = robot.groups[0]
    rng = np.random.default_rng(1)
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, (count, robot.dof)))
    w = World(robot, q, None)
    a = w.shapes("cylinder", grp.ia, dynamic=False)
    b = w.shapes("cylinder", grp.ib, dynamic=False)
    j = rng.integers(0, len(grp), count)
    k = np.arange(count)
    ra, rb = np.asarray(a.radius)[j], np.asarray(b.radius)[j]
    return (
        [np.asarray(x)[k, j] for x in (a.p0, a.p1)]
        + [ra]
        + [np.asarray(x)[k, j] for x in (b.p0, b.p1)]
        + [rb]
    )


def _screen(per_case: int, kernel) -> str:
    from tests.test_cylinder import CASES, _draw

    sets = []
    for i, case in enumerate(c for c in CASES if c != "touching"):
        rng = np.random.default_rng(500 + i)
        P = [_draw(case, rng) for _ in range(per_case)]
        sets.append((case, [np.array([p[k][j] for p in P]) for k in range(2) for j in range(3)]))
    sets.append(("random arm-scale", list(C.random_cylinder_pairs(per_case, 5, "float64"))))
    sets.append(("paper arm, random configurations", _paper_pairs(per_case)))
    rows = []
    for name, cols in sets:
        ours = np.asarray(kernel(*[jnp.asarray(c, jnp.float64) for c in cols])[0])
        chunk = 500
        lower = np.concatenate(
            [_support_screen([c[k : k + chunk] for c in cols]) for k in range(0, per_case, chunk)]
        )
        # The default float32 kernel on the same pairs (rounded to float32 first: coordinates
        # move by ~1e-7 m, far below its 1e-4 m floor).
        ours32 = np.asarray(kernel(*[jnp.asarray(c, jnp.float32) for c in cols])[0], np.float64)
        miss = lower - ours  # > 0: the kernel is below the truth by at least this much
        miss32 = lower - ours32
        floor = np.where(ours < 0, 1e-6, 1e-7)
        rows.append(
            [
                name,
                per_case,
                int((miss > floor).sum()),
                f"{max(miss.max(), 0.0):.1e}",
                int((miss32 > 1e-4).sum()),
                f"{max(miss32.max(), 0.0):.1e}",
            ]
        )
    return (
        "Screen: a lower bound of each pair's distance found without the kernel (float64 dense "
        "sampling of the support function and a pattern search; `_support_screen`). Where it lies "
        "above the kernel's value the kernel provably missed the minimum by at least the "
        "difference; it cannot show a clearance reported too high (the oracle rows above do). "
        "Floors: float64 1e-7 m separated, 1e-6 m penetrating; float32 1e-4 m.\n\n"
        + C.table(
            [
                "case",
                "pairs",
                "float64: proven misses beyond the floor",
                "float64: largest (m)",
                "float32: proven misses beyond the floor",
                "float32: largest (m)",
            ],
            rows,
        )
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=60, help="oracle pairs in float64 (default 60)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--screen", type=int, default=1000, help="screened pairs per case (0: none)")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument(
        "--tiered",
        action="store_true",
        help="call the kernel on whole batches (the tiered search of signed_distance) instead of "
        "vmapped single pairs (the plain search); implies --no-write",
    )
    ap.add_argument(
        "--forward",
        action="store_true",
        help="compile with jaxcollide.xla.forward_options() (XLA's CPU fusion emitters on), as "
        "signed_distance compiles itself for concrete arrays; implies --no-write",
    )
    args = ap.parse_args(argv)
    kernel = jax.jit(
        cylinder_cylinder if args.tiered else jax.vmap(cylinder_cylinder),
        compiler_options=forward_options() if args.forward else None,
    )
    if args.tiered or args.forward:
        args.no_write = True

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
    if args.screen:
        body += "\n\n" + _screen(args.screen, kernel)
    print(body)
    if not args.no_write:
        C.write_section("Geometry: cylinder accuracy", body)


if __name__ == "__main__":
    main()
