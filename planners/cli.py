"""``jaxcollide plan``: plan a verified trajectory from the command line.

    jaxcollide plan --robot paper --start-deg 0,30,120,0,0,0,0 --goal-deg 0,30,-120,0,0,0,0 \\
                    --out traj.npz [--plot traj.png] [--margin 0.05] [--seeds 4] [--rrt]

Writes ``traj.npz`` with ``q`` (waypoints x joints, radians; first row the start, last the goal),
``t`` (seconds, within the joint velocity limits), ``clearance`` (the certified minimum clearance,
metres) and ``success``. Exit status: 0 for a verified plan, 1 when none was found (the file is still
written, with ``success = False``, for inspection), 2 for bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import math


def add_cli(subparsers) -> None:
    """Add the ``plan`` subcommand (called by :func:`jaxcollide.cli.build_parser`)."""
    from jaxcollide import cli

    # Values like "-49,-13,..." must not be read as options: the CLI's argv pre-pass joins the
    # options listed in cli._LIST_OPTIONS with their value; add ours (build_parser runs first).
    extra = ("--start-deg", "--goal-deg", "--start-rad", "--goal-rad")
    cli._LIST_OPTIONS = tuple(dict.fromkeys((*cli._LIST_OPTIONS, *extra)))

    p = subparsers.add_parser(
        "plan",
        help="plan a verified, smooth, collision-free joint trajectory",
        description="Trajectory optimisation (optax) with exact, dense verification; exit 0 only "
        "for a verified plan, 1 when none is found, 2 for bad input.",
    )
    cli.add_robot_options(p)
    start = p.add_mutually_exclusive_group(required=True)
    start.add_argument("--start-deg", help="start joint angles in degrees, comma separated")
    start.add_argument("--start-rad", help="start joint values in radians, comma separated")
    goal = p.add_mutually_exclusive_group(required=True)
    goal.add_argument("--goal-deg", help="goal joint angles in degrees, comma separated")
    goal.add_argument("--goal-rad", help="goal joint values in radians, comma separated")
    p.add_argument("--out", required=True, help="output .npz file (q, t, clearance, success)")
    p.add_argument("--plot", default=None, help="optional PNG: joint angles and clearance vs time")
    p.add_argument(
        "--margin", type=cli._positive, default=0.05, help="required clearance in metres (0.05)"
    )
    p.add_argument("--seeds", type=cli._positive_int, default=4, help="parallel seeds (4)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument(
        "--rrt", action="store_true", help="use OMPL RRTConnect (same checker) instead of trajopt"
    )
    p.set_defaults(func=run_plan)


def _joints(args, which: str, dof: int) -> list[float]:
    from jaxcollide import cli

    deg = getattr(args, f"{which}_deg")
    if deg is not None:
        v = cli.parse_floats(deg, f"--{which}-deg")
        if len(v) != dof:
            raise cli.UsageError(f"--{which}-deg: the robot has {dof} joints, got {len(v)} values")
        return [math.radians(x) for x in v]
    v = cli.parse_floats(getattr(args, f"{which}_rad"), f"--{which}-rad")
    if len(v) != dof:
        raise cli.UsageError(f"--{which}-rad: the robot has {dof} joints, got {len(v)} values")
    return v


def run_plan(args: argparse.Namespace) -> int:
    """Plan, write the .npz (and the PNG), print a summary; returns the exit status."""
    import numpy as np

    from jaxcollide import cli
    from planners.trajopt import _validate_joint_vector, get_planner

    robot = cli.load_robot_from_args(args)
    start = _joints(args, "start", robot.dof)
    goal = _joints(args, "goal", robot.dof)
    try:
        start = _validate_joint_vector(robot, "--start", start)
        goal = _validate_joint_vector(robot, "--goal", goal)
        planner = get_planner(robot, margin=args.margin, n_seeds=args.seeds)
    except ValueError as err:
        raise cli.UsageError(str(err)) from None
    if args.rrt:
        from planners.batched import rrt_plan

        res = rrt_plan(robot, start, goal, margin=args.margin, planner=planner)
    else:
        res = planner.plan(start, goal, key=args.seed)
    try:
        np.savez(
            args.out,
            q=res.q,
            t=res.t,
            clearance=np.float64(res.clearance),
            success=np.bool_(res.success),
            margin=np.float64(args.margin),
        )
    except OSError as err:
        raise cli.UsageError(f"--out {args.out}: {err.strerror or err}") from None
    a, b = res.worst_pair
    status = "verified" if res.success else "NOT verified"
    print(
        f"plan {status}: {res.q.shape[0]} waypoints, duration {res.t[-1]:.1f} s, "
        f"path length {res.path_length:.3f} rad, certified clearance {res.clearance:.4f} m "
        f"({a}-{b}), margin {args.margin:g} m, {res.time_s:.2f} s"
    )
    if not res.success:
        print(res.message)
    if args.plot:
        plot_trajectory(robot, planner, res, args.plot)
        print(f"wrote {args.out} and {args.plot}")
    else:
        print(f"wrote {args.out}")
    return 0 if res.success else 1


def plot_trajectory(robot, planner, res, path: str, samples: int = 200) -> None:
    """PNG: joint angles (degrees) over time, and the exact minimum clearance over time with the
    margin and the certified bound."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from jaxcollide.check import min_distance_chunked

    q, t = np.asarray(res.q), np.asarray(res.t)
    # Dense samples uniform in time on the piecewise-linear path (t is uniform per segment).
    ts = np.linspace(t[0], t[-1], samples) if t[-1] > 0 else np.zeros(samples)
    qs = (
        np.stack([np.interp(ts, t, q[:, j]) for j in range(q.shape[1])], axis=1)
        if t[-1] > 0
        else (np.repeat(q[:1], samples, axis=0))
    )
    dmin = np.asarray(min_distance_chunked(robot, np.asarray(qs, np.float32), chunk=1024))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j in range(q.shape[1]):
        ax1.plot(ts, np.degrees(qs[:, j]), label=robot.joint_names[j])
    ax1.plot(t, np.degrees(q), "k.", ms=3)
    ax1.set_ylabel("joint angle (deg)")
    ax1.legend(ncol=min(q.shape[1], 7), fontsize=7, loc="upper center")
    ax1.grid(alpha=0.3)
    ax2.plot(ts, dmin, "C0", label="min clearance (exact, all pairs)")
    ax2.axhline(planner.margin, color="C3", ls="--", label=f"margin {planner.margin:g} m")
    ax2.axhline(res.clearance, color="C2", ls=":", label=f"certified bound {res.clearance:.3f} m")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("clearance (m)")
    ax2.set_ylim(min(0.0, dmin.min()) - 0.02, max(dmin.max(), planner.margin) * 1.1 + 0.02)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    status = "verified" if res.success else "NOT verified"
    fig.suptitle(f"{robot.name}: planned trajectory ({status})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
