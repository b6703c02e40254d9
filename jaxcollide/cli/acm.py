"""``jaxcollide acm``: the allowed-collision matrix of a robot (:func:`jaxcollide.collision_matrix`).

    jaxcollide acm --robot paper [--samples N] [--out paper.srdf] [--clearance M] [--period T]
                   [--always F] [--no-adversarial] [--method auto|exact|bounds]

Prints one line per body pair (Adjacent / Default / Always / Never / Checked); ``--out`` writes the
disabled pairs as an SRDF, which ``--srdf`` of every other subcommand reads back.
"""

from __future__ import annotations

import argparse

from jaxcollide.cli.args import (
    DEFAULT_PERIOD,
    UsageError,
    add_command,
    add_robot_options,
    check_output_file,
    fraction,
    int_at_least,
    load_robot_from_args,
    non_negative_float,
    positive_float,
)

MAX_SAMPLES = 2**31 - 1  # int32 sample indices (jaxcollide.sharding)


def add_cli(subparsers) -> None:
    """Add ``jaxcollide acm``."""
    from jaxcollide.collision_matrix import METHODS

    p = add_command(
        subparsers,
        "acm",
        run,
        help="classify every body pair (Adjacent/Default/Always/Never/Checked); write an SRDF",
        description="Allowed-collision matrix by sampling (and an adversarial gradient search for "
        "pairs that look like they never come within the clearance). Prints one line per pair; "
        "--out writes the disabled pairs as <disable_collisions> elements of an SRDF.",
    )
    add_robot_options(p)
    p.add_argument("--samples", type=int_at_least(1, MAX_SAMPLES), default=1_000_000,
                   help="sampled configurations (default 1e6)")  # fmt: skip
    p.add_argument("--seed", type=int_at_least(0), default=0, help="sampling seed (default 0)")
    p.add_argument("--out", default=None, help="write the disabled pairs to this SRDF file")
    p.add_argument("--clearance", type=non_negative_float, default=None,
                   help="'Never' = never closer than this (m); default: the monitor's largest "
                   "threshold at --period plus 0.05 m")  # fmt: skip
    p.add_argument("--period", type=positive_float, default=DEFAULT_PERIOD,
                   help=f"control period (s) for the default clearance (default {DEFAULT_PERIOD})")  # fmt: skip
    p.add_argument("--always", type=fraction, default=0.95,
                   help="'Always' = colliding in at least this fraction of samples (default 0.95)")  # fmt: skip
    p.add_argument("--no-adversarial", action="store_true", help="skip the gradient search")
    p.add_argument("--method", choices=METHODS, default="auto",
                   help="exact kernels, or closed-form capsule bounds (conservative decisions); "
                   "auto = bounds when the robot has cylinders (default)")  # fmt: skip
    p.add_argument(
        "--chunk", type=int_at_least(1), default=65536, help="configurations per compiled call"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Classify the pairs, print them, and write the SRDF of ``--out``."""
    from jaxcollide.collision_matrix import collision_matrix

    if args.out is not None:
        check_output_file(args.out, "--out")
    if args.srdf is not None:
        raise UsageError(
            f"--srdf {args.srdf}: acm classifies every non-adjacent pair itself, so an input SRDF "
            "would change nothing; write the matrix's SRDF with --out"
        )
    robot = load_robot_from_args(args)
    m = collision_matrix(
        robot,
        n_samples=args.samples,
        seed=args.seed,
        clearance=args.clearance,
        always_fraction=args.always,
        control_period=args.period,
        adversarial=not args.no_adversarial,
        method=args.method,
        chunk=args.chunk,
        progress=not args.quiet,
    )
    print(m.summary())
    secs = m.seconds.get("sampling")
    if secs:  # (a robot whose bodies are all adjacent samples nothing)
        print(
            f"sampling: {m.n_samples / secs:,.0f} configurations/s ({secs:.2f} s, compile included)"
        )
    if args.out:
        try:
            m.write_srdf(args.out)
        except OSError as err:
            raise UsageError(f"--out {args.out}: cannot write ({err.strerror or err})") from None
        print(f"wrote {args.out}: {len(m.disabled())} disabled pairs, {len(m.checked())} checked")
    return 0
