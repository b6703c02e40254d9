"""``jaxcollide demo``: the paper's scenario end to end (:func:`jaxcollide.demo.run_demo`).

jaxcollide demo [--out DIR] [--batch N] [--period T]
"""

from __future__ import annotations

import argparse

from jaxcollide.cli.args import (
    DEFAULT_PERIOD,
    add_command,
    check_output_dir,
    int_at_least,
    positive_float,
)


def add_cli(subparsers) -> None:
    """Add the ``demo`` subcommand."""
    p = add_command(
        subparsers,
        "demo",
        run,
        help="the paper's scenario end to end (figures, monitor, throughput, pictures)",
        description="The paper's scenario end to end on the reconstructed 7-DOF arm: the four "
        "figure configurations, a trajectory streamed through the monitor to its first abort, the "
        "batched throughput, and PNG pictures in --out.",
    )
    p.add_argument("--out", default="out/demo", help="directory for the PNGs (default out/demo)")
    p.add_argument(
        "--batch",
        type=int_at_least(1),
        default=8192,
        help="random configurations for the throughput measurement (default 8192)",
    )
    p.add_argument(
        "--period",
        type=positive_float,
        default=DEFAULT_PERIOD,
        help=f"control period T in seconds (default {DEFAULT_PERIOD})",
    )


def run(args: argparse.Namespace) -> int:
    """Run the demo, writing its pictures to ``--out``."""
    from jaxcollide.demo import run_demo

    check_output_dir(args.out, "--out")
    run_demo(args.out, batch=args.batch, control_period=args.period)
    return 0
