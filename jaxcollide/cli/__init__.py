"""The ``jaxcollide`` command: one module per subcommand, and the only place that prints errors.

    jaxcollide check --robot paper --deg 89,-74,180,180,34,-73,153 [--json]
    jaxcollide demo [--out DIR]
    jaxcollide fit robot.urdf --out robot.toml
    jaxcollide acm --robot paper [--out paper.srdf]
    jaxcollide map joints --robot paper --joints 2,3 --out slice.png
    jaxcollide map workspace --robot paper --out ws.png
    jaxcollide plan --robot paper --start-deg ... --goal-deg ... --out traj.npz
    jaxcollide view --robot paper [--deg ...] [--trajectory traj.npz] [--export scene.html]

The core's subcommands are the modules in :data:`COMMANDS`; each defines ``add_cli(subparsers)``,
which adds its parser with :func:`jaxcollide.cli.args.add_command`. Other packages add theirs
through the entry point group ``jaxcollide.commands`` (``name = "module:add_cli"``), as
``planners`` adds ``plan``. The shared options (robot, joint vectors, numbers, output paths) live
in :mod:`jaxcollide.cli.args`.

Bad input prints one line ``jaxcollide <cmd>: error: ...`` on stderr and exits with status 2: a
:class:`~jaxcollide.cli.args.UsageError`, or a ValueError / OSError from the library.

Every command keeps its compiled programs in JAX's persistent compilation cache
(:func:`jaxcollide.enable_compilation_cache`: ``$JAXCOLLIDE_CACHE_DIR``, else
``~/.cache/jaxcollide/xla``), so that the second ``jaxcollide check`` loads what the first compiled;
``JAXCOLLIDE_NO_CACHE=1`` turns that off.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

from jaxcollide.cli.args import DEFAULT_PERIOD, CommandParser, UsageError
from jaxcollide.model_file import load_preset  # noqa: F401  (the shared preset, also from here)
from jaxcollide.xla import enable_compilation_cache

__all__ = ["COMMANDS", "DEFAULT_PERIOD", "ENTRY_POINT_GROUP", "UsageError", "build_parser", "main"]

# The core's subcommands, in the order `jaxcollide --help` lists them.
COMMANDS = (
    "jaxcollide.cli.check",
    "jaxcollide.cli.demo",
    "jaxcollide.cli.fit",
    "jaxcollide.cli.acm",
    "jaxcollide.cli.map",
    "jaxcollide.cli.view",
)

# Entry points of this group add subcommands from other packages: add_cli(subparsers).
ENTRY_POINT_GROUP = "jaxcollide.commands"


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser: the core's subcommands, then those of the entry points. With
    ``command`` one of the core's (the one about to run), the entry points are not looked up:
    the core's command of a name wins anyway, and scanning every installed package's metadata
    for them is a good part of a short command's time."""
    parser = CommandParser(
        prog="jaxcollide",
        description="Batched, differentiable self-collision checking of robot manipulators.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=CommandParser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(name).add_cli(sub)
    if command is not None and command in sub.choices:
        return parser
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        if ep.name in sub.choices:
            continue  # the core's own command of that name wins
        try:
            ep.load()(sub)
        except Exception as err:  # a broken plugin must not take the other commands down
            print(f"jaxcollide: command {ep.name!r} ({ep.value}) not loaded: {err}",
                  file=sys.stderr)  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 bad input; a command may use 1)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = None
    try:
        try:
            args = build_parser(argv[0] if argv else None).parse_args(argv)
        except SystemExit as done:  # --help has been printed
            return int(done.code or 0)
        if not os.environ.get("JAXCOLLIDE_NO_CACHE"):
            # A command compiles the same programs every time it runs: keep them on disk.
            try:
                enable_compilation_cache()
            except (OSError, RuntimeError) as err:  # unwritable or unknown home: no cache
                print(f"jaxcollide: no compilation cache ({err})", file=sys.stderr)
        return int(args.func(args) or 0)
    except (UsageError, ValueError, OSError) as err:
        msg = str(err).strip() or type(err).__name__
        if not isinstance(err, UsageError):
            msg = msg.splitlines()[0]  # a library error: its first line says what is wrong
        if not msg.startswith("jaxcollide"):
            prog = getattr(args, "prog", None)
            if prog is None:
                prog = "jaxcollide " + (argv[0] if argv and not argv[0].startswith("-") else "")
            msg = f"{prog.strip()}: error: {msg}"
        print(" ".join(msg.split("\n")), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
