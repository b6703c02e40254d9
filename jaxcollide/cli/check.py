"""``jaxcollide check``: the distances of every checked pair at one configuration, and the monitor's
decision.

    jaxcollide check --robot paper --deg 89,-74,180,180,34,-73,153 [--base x,y,z,qw,qx,qy,qz]
                     [--period T] [--margin M] [--top N] [--json] [--allow-outside-limits]

A configuration outside the joint limits is refused (one line naming the joint, its value and its
limits; exit status 2) unless ``--allow-outside-limits`` is given; the result then says so
(``within_limits`` and ``outside_limits`` in the JSON, values in radians or metres). A robot with
no checked pairs has nothing to check: the command says so and exits 0. ``--json`` writes strict
JSON: a non-finite number is null, named with its value in ``"non_finite"``.
"""

from __future__ import annotations

import argparse
import json
import math

from jaxcollide.cli.args import (
    ALLOW_OUTSIDE_LIMITS,
    DEFAULT_PERIOD,
    add_command,
    add_joint_vector,
    add_limits_option,
    add_robot_options,
    base_pose,
    int_at_least,
    joint_vector,
    load_robot_from_args,
    non_negative_float,
    outside_limits,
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
    add_limits_option(p)


def _json_ready(value, path: str, non_finite: dict):
    """``value`` with every non-finite float replaced by None, its path and value noted in
    ``non_finite`` (JSON has no NaN or Infinity)."""
    if isinstance(value, dict):
        return {
            k: _json_ready(v, f"{path}.{k}" if path else k, non_finite) for k, v in value.items()
        }
    if isinstance(value, list | tuple):
        return [_json_ready(v, f"{path}[{i}]", non_finite) for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        non_finite[path] = repr(value)
        return None
    return value


def check_result(args: argparse.Namespace) -> dict:
    """The ``check`` command's result as a JSON-ready dict (see :func:`run_check`)."""
    import numpy as np

    from jaxcollide.monitor import Monitor

    robot = load_robot_from_args(args)
    q = joint_vector(args, robot.dof, robot=robot)
    outside = outside_limits(robot, q)
    base = None if args.base is None else list(args.base)
    res = {
        "robot": args.robot,
        "dof": robot.dof,
        "q_rad": q,
        "base_pose": base,
        "within_limits": not outside,
        "outside_limits": [
            {
                **{k: o[k] for k in ("joint", "value", "lower", "upper")},
                "unit": "m" if robot.kinematics.joint(o["joint"]).type == "prismatic" else "rad",
            }
            for o in outside
        ],
        "control_period": args.period,
        "margin": args.margin,
    }
    if len(robot.pairs) == 0:
        res.update(
            min_distance=None, closest_pair=None, abort=False, in_collision=False, threshold=None,
            critical_pair=None, scalar_threshold=None, pairs=[],
            note="the robot has no checked pairs: nothing can collide",
        )  # fmt: skip
        return res
    monitor = Monitor(robot, control_period=args.period, margin=args.margin, precompile=False)
    detail = monitor.evaluate(np.asarray([q]), None if base is None else np.asarray([base]))
    d = np.asarray(detail.distances[0], float)
    thr = np.asarray(monitor.thresholds, float)
    names = monitor.pair_names
    crit = int(detail.pair_index[0])
    closest = int(np.argmin(d))
    res.update(
        {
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
    )
    return res


def run_check(args: argparse.Namespace) -> int:
    """Print the closest pairs, distances, threshold and the abort decision (or one JSON object).

    The JSON is strict (no NaN or Infinity): a non-finite number is written as null and named,
    with its value, in ``"non_finite"``.
    """
    res = check_result(args)
    if args.json:
        non_finite: dict = {}
        out = _json_ready(res, "", non_finite)
        if non_finite:
            out["non_finite"] = non_finite
        print(json.dumps(out, allow_nan=False))
        return 0
    unit = "deg" if args.deg is not None else "rad"
    pairs = sorted(res["pairs"], key=lambda p: p["distance"])
    print(
        f"robot {res['robot']}: {res['dof']} joints, {len(pairs)} checked pairs, "
        f"control period {res['control_period']:g} s"
    )
    if res["outside_limits"]:
        print(f"OUTSIDE THE JOINT LIMITS (checked with {ALLOW_OUTSIDE_LIMITS}):")
    for item in res["outside_limits"]:
        deg = unit == "deg" and item["unit"] == "rad"
        v, lo, hi = (math.degrees(item[k]) if deg else item[k] for k in ("value", "lower", "upper"))
        shown = "deg" if deg else item["unit"]
        print(f"  {item['joint']} = {v:.6g} {shown}, limits [{lo:.6g}, {hi:.6g}] {shown}")
    if not pairs:
        print("no checked pairs: nothing to check")
        print("abort: no")
        return 0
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
