"""``jaxcollide plan``: plan a verified trajectory from the command line.

    jaxcollide plan --robot paper --start-deg 0,30,120,0,0,0,0 --goal-deg 0,30,-120,0,0,0,0 \\
                    --out traj.npz [--plot traj.png] [--margin 0.05] [--seeds 1] \\
                    [--time-limit 5] [--rrt]

Runs the planning pipeline (:mod:`planners.pipeline`: the global stage, the optax smoothing, the
timing and the dense exact verification); ``--rrt`` stops after the global stage (its path timed
stop-and-go, verified the same way). Writes ``traj.npz`` (the name must end in ``.npz``) with ``q``
(samples x joints, radians; first row the start, last the goal; one row when the goal equals the
start), ``t`` (seconds, within the joint velocity and acceleration limits), ``clearance`` (the
certified minimum clearance, metres), ``success``, ``margin``, ``max_acceleration`` and
``max_jerk``. Exit status: 0 for a verified plan, 1 when none was found (a start or goal closer than
the margin, a proven wall between them, no path within ``--time-limit``, or no trajectory verified;
the file is still written, with ``success = False``, for inspection), 2 for bad input (one line on
stderr).

The command reaches ``jaxcollide`` through the entry point group ``jaxcollide.commands``
(``plan = "planners.cli:add_cli"`` in pyproject.toml); the core does not name it.
"""

from __future__ import annotations

import argparse

from jaxcollide.cli.args import (
    PICTURE_SUFFIXES,
    UsageError,
    add_command,
    add_joint_vector,
    add_robot_options,
    check_output_file,
    int_at_least,
    joint_vector,
    load_robot_from_args,
    positive_float,
)
from jaxcollide.plot import plot_trajectory

__all__ = ["add_cli", "plot_trajectory", "run_plan"]


def add_cli(subparsers) -> None:
    """Add the ``plan`` subcommand (the ``jaxcollide.commands`` entry point)."""
    p = add_command(
        subparsers,
        "plan",
        run_plan,
        help="plan a verified, smooth, collision-free joint trajectory",
        description="A global stage (batched RRT-Connect, certified edges), optax smoothing, "
        "timing within the velocity and acceleration limits, and the exact, dense verification; "
        "exit 0 only for a verified plan, 1 when none is found (ends closer than the margin, a "
        "proven wall between them, no path within --time-limit), 2 for bad input.",
    )
    add_robot_options(p)
    add_joint_vector(p, "start-", what="start joint values")
    add_joint_vector(p, "goal-", what="goal joint values")
    p.add_argument("--out", required=True, help="output .npz file (q, t, clearance, success)")
    p.add_argument("--plot", default=None,
                   help="optional picture (.png/.pdf/.svg): joint angles and clearance vs time")  # fmt: skip
    p.add_argument("--margin", type=positive_float, default=0.05,
                   help="required clearance in metres (0.05)")  # fmt: skip
    p.add_argument("--seeds", type=int_at_least(1), default=1, help="parallel seeds (1)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--time-limit", type=positive_float, default=5.0,
                   help="seconds for the global stage's search (5)")  # fmt: skip
    p.add_argument(
        "--rrt",
        action="store_true",
        help="the global stage's path only (no smoothing), timed stop-and-go and verified",
    )


def run_plan(args: argparse.Namespace) -> int:
    """Plan, write the .npz (and the picture), print a summary; returns the exit status."""
    import numpy as np

    from planners.trajopt import get_planner, validate_joint_vector

    check_output_file(args.out, "--out", (".npz",))
    if args.plot:
        check_output_file(args.plot, "--plot", PICTURE_SUFFIXES)
    robot = load_robot_from_args(args)
    if len(robot.pairs) == 0:
        raise UsageError(
            f"--robot {args.robot}: the robot has no checked pairs: nothing to plan around"
        )
    within = " (a plan stays within the joint limits)"
    start = joint_vector(args, robot.dof, "start-", robot=robot, hint=within)
    goal = joint_vector(args, robot.dof, "goal-", robot=robot, hint=within)
    start = validate_joint_vector(robot, "--start", start)
    goal = validate_joint_vector(robot, "--goal", goal)
    planner = get_planner(robot, margin=args.margin, n_seeds=args.seeds)
    if args.rrt and not np.array_equal(start, goal):  # (start = goal: the planner's trivial plan)
        from planners.batched import rrt_plan

        res = rrt_plan(
            robot,
            start,
            goal,
            margin=args.margin,
            planner=planner,
            time_limit=args.time_limit,
            key=args.seed,
        )
    else:
        res = planner.plan(start, goal, key=args.seed, time_limit=args.time_limit)
    try:
        np.savez(
            args.out,
            q=res.q,
            t=res.t,
            clearance=np.float64(res.clearance),
            success=np.bool_(res.success),
            margin=np.float64(args.margin),
            max_acceleration=np.float64(res.max_acceleration),
            max_jerk=np.float64(res.max_jerk),
        )
    except OSError as err:
        raise UsageError(f"--out {args.out}: {err.strerror or err}") from None
    a, b = res.worst_pair
    status = "verified" if res.success else "NOT verified"
    print(
        f"plan {status}: {res.q.shape[0]} waypoint{'s' if res.q.shape[0] != 1 else ''}, "
        f"duration {res.t[-1]:.1f} s, "
        f"path length {res.path_length:.3f} rad, certified clearance {res.clearance:.4f} m "
        f"({a}-{b}), margin {args.margin:g} m, {res.time_s:.2f} s"
    )
    if res.success and res.q.shape[0] > 1:
        print(
            f"largest joint acceleration {res.max_acceleration:.3g} rad/s^2, "
            f"jerk {res.max_jerk:.3g} rad/s^3"
        )
    if not res.success:
        print(res.message)
    if args.plot:
        from planners.result import thinned

        plot_trajectory(robot, planner, thinned(res), args.plot)
        print(f"wrote {args.out} and {args.plot}")
    else:
        print(f"wrote {args.out}")
    return 0 if res.success else 1
