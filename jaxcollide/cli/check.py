"""``jaxcollide check``: the distances of every checked pair at one configuration, and the monitor's
decision.

    jaxcollide check --robot paper --deg 89,-74,180,180,34,-73,153 [--base x,y,z,qw,qx,qy,qz]
                     [--period T] [--margin M] [--top N] [--json]
"""

from __future__ import annotations

import argparse
import json

from jaxcollide.cli.args import (
    DEFAULT_PERIOD,
    add_command,
    add_joint_vector,
    add_robot_options,
    base_pose,
    int_at_least,
    joint_vector,
    load_robot_from_args,
    non_negative_float,
    positive_float,
)


def add_cli(subparsers) -> None:
    """Add the ``check`` subcommand."""
    p = add_command(
        subparsers,
        "check",
        run_check,
        help="distances of all checked pairs at one configuration, and the monitor's decision",
        description="Self-collision check of one configuration: the closest pairs, their signed "
        "distances (metres, negative = penetration), the eq. 3 threshold and the abort decision.",
    )
    add_robot_options(p)
    add_joint_vector(p)
    p.add_argument("--base", type=base_pose, default=None, metavar="X,Y,Z,QW,QX,QY,QZ",
                   help="base pose, metres and a unit quaternion (default: identity)")  # fmt: skip
    p.add_argument(
        "--period",
        type=positive_float,
        default=DEFAULT_PERIOD,
        help=f"control period T in seconds for the threshold (default {DEFAULT_PERIOD})",
    )
    p.add_argument(
        "--margin", type=non_negative_float, default=0.0, help="extra safety margin in metres"
    )
    p.add_argument("--top", type=int_at_least(1), default=5,
                   help="how many closest pairs to print (default 5)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def check_result(args: argparse.Namespace) -> dict:
    """The ``check`` command's result as a JSON-ready dict (see :func:`run_check`)."""
    import numpy as np

    from jaxcollide.monitor import Monitor

    robot = load_robot_from_args(args)
    q = joint_vector(args, robot.dof)
    base = None if args.base is None else list(args.base)
    monitor = Monitor(robot, control_period=args.period, margin=args.margin, precompile=False)
    detail = monitor.evaluate(np.asarray([q]), None if base is None else np.asarray([base]))
    d = np.asarray(detail.distances[0], float)
    thr = np.asarray(monitor.thresholds, float)
    names = monitor.pair_names
    crit = int(detail.pair_index[0])
    closest = int(np.argmin(d))
    return {
        "robot": args.robot,
        "dof": robot.dof,
        "q_rad": q,
        "base_pose": base,
        "control_period": args.period,
        "margin": args.margin,
        "min_distance": float(d[closest]),
        "closest_pair": list(names[closest]),
        "abort": bool(detail.abort[0]),
        "in_collision": bool(d[closest] < 0.0),
        "threshold": float(thr[crit]),
        "critical_pair": list(names[crit]),
        "scalar_threshold": float(monitor.scalar_threshold),
        "pairs": [
            {"a": a, "b": b, "distance": float(d[i]), "threshold": float(thr[i])}
            for i, (a, b) in enumerate(names)
        ],
    }


def run_check(args: argparse.Namespace) -> int:
    """Print the closest pairs, distances, threshold and the abort decision (or one JSON object)."""
    res = check_result(args)
    if args.json:
        print(json.dumps(res))
        return 0
    pairs = sorted(res["pairs"], key=lambda p: p["distance"])
    print(
        f"robot {res['robot']}: {res['dof']} joints, {len(pairs)} checked pairs, "
        f"control period {res['control_period']:g} s"
    )
    print("closest pairs (signed distance, negative = penetration; per-pair threshold, eq. 3):")
    for p in pairs[: args.top]:
        flag = "  < threshold" if p["distance"] < p["threshold"] + res["margin"] else ""
        print(
            f"  {p['a']:>8s} - {p['b']:<8s} {p['distance']:9.4f} m   "
            f"threshold {p['threshold']:.4f} m{flag}"
        )
    a, b = res["closest_pair"]
    print(f"min distance {res['min_distance']:.4f} m ({a}-{b})")
    ca, cb = res["critical_pair"]
    print(
        f"deciding pair {ca}-{cb}: threshold {res['threshold']:.4f} m "
        f"(+ margin {res['margin']:g} m); scalar eq. 3 threshold {res['scalar_threshold']:.4f} m"
    )
    print(f"abort: {'YES' if res['abort'] else 'no'}")
    return 0
