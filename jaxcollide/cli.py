"""The ``jaxcollide`` command.

    jaxcollide check --robot paper --deg 89,-74,180,180,34,-73,153 [--base x,y,z,qw,qx,qy,qz]
                     [--period T] [--margin M] [--top N] [--json]
    jaxcollide demo [--out DIR]

Subcommands live in the modules listed in ``_COMMAND_MODULES``; each defines
``add_cli(subparsers)``, which adds its subparser(s) and sets ``func`` (a callable taking the parsed
``argparse.Namespace`` and returning an exit status) with ``set_defaults(func=...)``. To add one,
append the module name to the list.

Bad input (unparsable numbers, wrong number of joints, unknown robot, unreadable model file, bad base
pose) prints one line ``jaxcollide <cmd>: error: ...`` on stderr and exits with status 2.

Every command keeps its compiled programs in JAX's persistent compilation cache
(:func:`jaxcollide.enable_compilation_cache`: ``$JAXCOLLIDE_CACHE_DIR``, else
``~/.cache/jaxcollide/xla``), so that the second ``jaxcollide check`` loads what the first compiled;
``JAXCOLLIDE_NO_CACHE=1`` turns that off.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import math
import os
import sys
from collections.abc import Sequence

from jaxcollide._xla import enable_compilation_cache

# Modules that contribute subcommands (each defines add_cli(subparsers)). Others append theirs here.
_COMMAND_MODULES: list[str] = [
    "jaxcollide.cli",
    "jaxcollide.demo",
    "jaxcollide.urdf",
    "jaxcollide.collision_matrix",
    "jaxcollide.maps",
    "planners.cli",
]

# Options whose value is a comma-separated list that may start with a minus sign ("-49,-13,...").
_LIST_OPTIONS = ("--deg", "--rad", "--base")

# Default control period when none is given (seconds). The paper gives no value; 0.1 s (10 Hz) is a
# typical supervisory control cycle of a large space manipulator.
DEFAULT_PERIOD = 0.1


class UsageError(Exception):
    """Bad command-line input: reported as one line on stderr with exit status 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (no usage block) and exit status 2."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: error: {message}")


def parse_floats(text: str, what: str, count: int | None = None) -> list[float]:
    """Parse ``"1,2.5,-3"`` into floats; raise UsageError naming ``what`` on bad input.

    Non-finite values are rejected here: the command line has no fail-safe use for them.
    """
    parts = [p.strip() for p in text.split(",")]
    values = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise UsageError(f"{what}: cannot parse {p!r} as a number (in {text!r})") from None
        if not math.isfinite(v):
            raise UsageError(f"{what}: {p!r} is not a finite number")
        values.append(v)
    if count is not None and len(values) != count:
        raise UsageError(f"{what}: expected {count} comma-separated numbers, got {len(values)}")
    return values


def parse_base(text: str) -> list[float]:
    """Parse a base pose ``x,y,z,qw,qx,qy,qz`` (metres, unit quaternion scalar first)."""
    v = parse_floats(text, "--base", count=7)
    norm = math.sqrt(sum(c * c for c in v[3:]))
    if abs(norm - 1.0) > 1e-3:
        raise UsageError(
            f"--base: quaternion (qw,qx,qy,qz) must have unit norm, got norm {norm:.6g}"
        )
    return v[:3] + [c / norm for c in v[3:]]


def _join_list_values(argv: Sequence[str]) -> list[str]:
    """Turn ``--deg -49,-13`` into ``--deg=-49,-13`` so argparse does not read it as an option."""
    out: list[str] = []
    it = iter(argv)
    for tok in it:
        if tok in _LIST_OPTIONS:
            nxt = next(it, None)
            if nxt is None:
                out.append(tok)
            else:
                out.append(f"{tok}={nxt}")
        else:
            out.append(tok)
    return out


def add_robot_options(p: argparse.ArgumentParser) -> None:
    """The options that choose a robot model; shared by subcommands that load one."""
    p.add_argument(
        "--robot",
        default="paper",
        help='preset name ("paper") or a model file (.toml or .urdf); default: paper',
    )
    p.add_argument(
        "--srdf", default=None, help="SRDF file with disabled collision pairs (URDF only)"
    )
    p.add_argument(
        "--package-dir",
        action="append",
        default=[],
        dest="package_dirs",
        help="directory that package:// URIs resolve against (URDF only; repeatable)",
    )


@functools.lru_cache(maxsize=8)
def load_preset(name: str):
    """The shipped preset ``name``, loaded once per process.

    Presets are read-only package data, so one Robot object can serve every command run in this
    process; the jit caches are keyed on the Robot object, so this also shares compiled functions.
    """
    from jaxcollide.model_file import load_robot

    return load_robot(name)


def load_robot_from_args(args: argparse.Namespace):
    """Load ``args.robot`` (name or path) with the URDF options, turning failures into UsageError."""
    from jaxcollide.model_file import load_robot, presets

    kwargs = {}
    if getattr(args, "srdf", None) is not None:
        kwargs["srdf"] = args.srdf
    if getattr(args, "package_dirs", None):
        kwargs["package_dirs"] = tuple(args.package_dirs)
    try:
        if not kwargs and args.robot in presets():
            return load_preset(args.robot)
        return load_robot(args.robot, **kwargs)
    except (ValueError, OSError, KeyError) as err:
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UsageError(f"--robot {args.robot}: {msg}") from None
    except TypeError as err:
        raise UsageError(f"--robot {args.robot}: {err}") from None


def joint_values_from_args(args: argparse.Namespace, dof: int) -> list[float]:
    """Joint angles in radians from ``--deg`` or ``--rad``, checked against ``dof``."""
    if args.deg is not None:
        deg = parse_floats(args.deg, "--deg")
        if len(deg) != dof:
            raise UsageError(f"--deg: the robot has {dof} joints, got {len(deg)} values")
        return [math.radians(v) for v in deg]
    rad = parse_floats(args.rad, "--rad")
    if len(rad) != dof:
        raise UsageError(f"--rad: the robot has {dof} joints, got {len(rad)} values")
    return rad


def int_at_least(minimum: int):
    """argparse type: an integer >= ``minimum`` (``1e6`` notation accepted), with a one-line error."""

    def parse(text: str) -> int:
        try:
            v = int(float(text)) if "e" in text.lower() else int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"cannot parse {text!r} as an integer") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text!r}")
        return v

    return parse


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"cannot parse {text!r} as a number") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"cannot parse {text!r} as an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return v


def _non_negative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"cannot parse {text!r} as a number") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a non-negative number, got {text!r}")
    return v


def add_cli(subparsers) -> None:
    """Add the ``check`` subcommand."""
    p = subparsers.add_parser(
        "check",
        help="distances of all checked pairs at one configuration, and the monitor's decision",
        description="Self-collision check of one configuration: the closest pairs, their signed "
        "distances (metres, negative = penetration), the eq. 3 threshold and the abort decision.",
    )
    add_robot_options(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--deg", help="joint values in degrees, comma-separated")
    g.add_argument("--rad", help="joint values in radians, comma-separated")
    p.add_argument("--base", default=None, help="base pose x,y,z,qw,qx,qy,qz (default: identity)")
    p.add_argument(
        "--period",
        type=_positive,
        default=DEFAULT_PERIOD,
        help=f"control period T in seconds for the threshold (default {DEFAULT_PERIOD})",
    )
    p.add_argument(
        "--margin", type=_non_negative, default=0.0, help="extra safety margin in metres"
    )
    p.add_argument("--top", type=int, default=5, help="how many closest pairs to print (default 5)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=run_check)


def check_result(args: argparse.Namespace) -> dict:
    """The ``check`` command's result as a JSON-ready dict (see ``run_check``)."""
    import numpy as np

    from jaxcollide.monitor import Monitor

    robot = load_robot_from_args(args)
    q = joint_values_from_args(args, robot.dof)
    base = parse_base(args.base) if args.base is not None else None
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
    """Print the closest pairs, distances, threshold and the abort decision."""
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
    for p in pairs[: max(args.top, 1)]:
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


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = _Parser(
        prog="jaxcollide",
        description="Batched, differentiable self-collision checking of robot manipulators.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in _COMMAND_MODULES:
        importlib.import_module(name).add_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(_join_list_values(argv))
        if not os.environ.get("JAXCOLLIDE_NO_CACHE"):
            # A command compiles the same programs every time it runs: keep them on disk.
            try:
                enable_compilation_cache()
            except (OSError, RuntimeError) as err:  # unwritable or unknown home: no cache
                print(f"jaxcollide: no compilation cache ({err})", file=sys.stderr)
        return int(args.func(args) or 0)
    except UsageError as err:
        msg = str(err)
        if not msg.startswith("jaxcollide"):
            cmd = argv[0] if argv and not argv[0].startswith("-") else ""
            msg = f"jaxcollide {cmd}: error: {msg}".replace("  ", " ")
        print(msg.replace("\n", " "), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
