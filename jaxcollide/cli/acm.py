"""``jaxcollide acm``: the allowed-collision matrix of a robot (:func:`jaxcollide.collision_matrix`).

    jaxcollide acm --robot paper [--samples N] [--out paper.srdf] [--report pairs.csv]
                   [--clearance M] [--period T] [--always F] [--default-deg D1,D2,...]
                   [--no-adversarial] [--method auto|exact|bounds]
    jaxcollide acm --robot X.urdf --audit shipped.srdf [--audit-samples N] [--no-meshes]

Prints one line per body pair (Adjacent / Always / Never / Checked) and the checked pairs that
overlap at the default pose; ``--out`` writes the disabled pairs as an SRDF (each with its evidence
in a comment), which ``--srdf`` of every other subcommand reads back; ``--report`` writes every
pair's evidence as CSV. ``--audit`` (or ``--srdf``, which acm takes like every subcommand but does
not apply: it classifies every pair itself) lists the disabled pairs of another SRDF that collide
within the joint limits, on our envelopes and, for a URDF with pinocchio + coal installed, on its
own collision meshes (:mod:`jaxcollide.audit`).
"""

from __future__ import annotations

import argparse

from jaxcollide.cli.args import (
    DEFAULT_PERIOD,
    UsageError,
    add_command,
    add_joint_vector,
    add_robot_options,
    check_output_file,
    fraction,
    int_at_least,
    joint_vector,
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
        help="classify every body pair (Adjacent/Always/Never/Checked); write an SRDF; audit one",
        description="Allowed-collision matrix by sampling (and an adversarial gradient search for "
        "pairs that look like they never come within the clearance). A pair is disabled only when "
        "adjacent, always in collision or never within the clearance. Prints one line per pair; "
        "--out writes the disabled pairs as <disable_collisions> elements of an SRDF, each with "
        "its evidence; --audit (or --srdf, which acm audits rather than applies) lists the "
        "disabled pairs of another SRDF that collide within the joint limits.",
    )
    add_robot_options(p)
    p.add_argument("--samples", type=int_at_least(1, MAX_SAMPLES), default=1_000_000,
                   help="sampled configurations (default 1e6)")  # fmt: skip
    p.add_argument("--seed", type=int_at_least(0), default=0, help="sampling seed (default 0)")
    p.add_argument("--out", default=None, help="write the disabled pairs to this SRDF file")
    p.add_argument("--report", default=None, metavar="FILE.csv",
                   help="write every pair's class, collision rates, smallest distance and the "
                   "configuration where it occurred (CSV)")  # fmt: skip
    add_joint_vector(p, "default-", required=False,
                     what="the default pose (within the limits; default: 0, or the middle of the "
                     "range where 0 is outside)")  # fmt: skip
    p.add_argument("--audit", default=None, metavar="SRDF",
                   help="list the disabled pairs of this SRDF that collide within the joint "
                   "limits (our envelopes; the URDF's meshes with pinocchio + coal)")  # fmt: skip
    p.add_argument("--audit-samples", type=int_at_least(1), default=20_000, metavar="N",
                   help="random configurations checked on the meshes (default 20,000)")  # fmt: skip
    p.add_argument("--no-meshes", action="store_true", help="audit on our envelopes only")
    p.add_argument("--clearance", type=non_negative_float, default=None,
                   help="'Never' = never closer than this (m); default: the monitor's largest "
                   "threshold at --period plus 0.05 m")  # fmt: skip
    p.add_argument("--period", type=positive_float, default=DEFAULT_PERIOD,
                   help=f"control period (s) for the default clearance (default {DEFAULT_PERIOD})")  # fmt: skip
    p.add_argument("--always", type=fraction, default=0.95,
                   help="'Always' = colliding in at least this fraction of samples (default 0.95)")  # fmt: skip
    p.add_argument("--no-adversarial", action="store_true", help="skip the gradient search")
    p.add_argument("--method", choices=METHODS, default="auto",
                   help="exact kernels, or closed-form bounds (conservative decisions); auto = "
                   "bounds when the robot has cylinders or boxes (default)")  # fmt: skip
    p.add_argument(
        "--chunk", type=int_at_least(1), default=65536, help="configurations per compiled call"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Classify the pairs, print them, write ``--out`` and ``--report``, audit ``--audit``."""
    from jaxcollide.collision_matrix import collision_matrix

    for path, option in ((args.out, "--out"), (args.report, "--report")):
        if path is not None:
            check_output_file(path, option)
    audited = args.audit or args.srdf
    if args.audit and args.srdf and args.audit != args.srdf:
        raise UsageError(
            f"--srdf {args.srdf} and --audit {args.audit}: acm audits one SRDF (it classifies "
            "every pair itself, so --srdf means --audit here)"
        )
    robot = load_robot_from_args(args)
    default = joint_vector(args, robot.dof, "default-", robot=robot)
    m = collision_matrix(
        robot,
        n_samples=args.samples,
        seed=args.seed,
        clearance=args.clearance,
        always_fraction=args.always,
        control_period=args.period,
        default=default,
        adversarial=not args.no_adversarial,
        method=args.method,
        chunk=args.chunk,
        progress=not args.quiet,
    )
    print(m.summary())
    secs = m.seconds.get("sampling")
    if secs:  # (a robot whose bodies are all adjacent samples nothing)
        cpu = m.seconds.get("sampling_cpu", float("nan"))
        print(
            f"sampling: {m.n_samples / secs:,.0f} configurations/s ({secs:.2f} s, compile "
            f"included; {cpu:.2f} s of CPU time)"
        )
    for path, option, write, what in (
        (args.out, "--out", m.write_srdf, f"{len(m.disabled())} disabled pairs, "
         f"{len(m.checked())} checked"),
        (args.report, "--report", m.write_report, f"{len(m.pair_names)} pairs"),
    ):  # fmt: skip
        if path:
            try:
                write(path)
            except OSError as err:
                raise UsageError(f"{option} {path}: cannot write ({err.strerror or err})") from None
            print(f"wrote {path}: {what}")
    if audited:
        print(_audit(args, robot, m, audited).summary())
    return 0


def _audit(args, robot, m, path):
    from jaxcollide.audit import MeshChecker, audit_srdf
    from jaxcollide.collision_matrix import read_srdf_disabled

    try:
        entries = read_srdf_disabled(path)
    except ValueError as err:
        raise UsageError(f"--audit {path}: {err}") from None
    meshes, note = None, None
    if args.no_meshes:
        note = "not checked (--no-meshes)"
    elif not str(args.robot).lower().endswith(".urdf"):
        note = "not checked (the robot is not a URDF)"
    else:
        try:
            meshes = MeshChecker(args.robot, robot, args.package_dirs, dict(args.fix))
        except ImportError:
            note = "not checked (pinocchio and coal are not installed)"
        except ValueError as err:
            note = f"not checked ({err})"
    return audit_srdf(m, entries, meshes, n_mesh=args.audit_samples, seed=args.seed,
                      mesh_note=note, name=path)  # fmt: skip
