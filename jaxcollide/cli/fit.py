"""``jaxcollide fit``: import a URDF (meshes replaced by fitted shapes) and write a TOML model file.

    jaxcollide fit robot.urdf --out robot.toml [--srdf robot.srdf] [--package-dir DIR]
                   [--mesh-fit cylinder|capsule|cylinders|pyroki_capsule] [--segments N]
                   [--shape-margin M] [--mimic error|independent] [--fix JOINT=VALUE]

The model file (:func:`jaxcollide.model_file.save_robot`) loads back as the same robot, for
inspection and editing; the per-mesh fit report (volume against the mesh's convex hull) is printed.
"""

from __future__ import annotations

import argparse

from jaxcollide.cli.args import (
    UsageError,
    add_command,
    add_robot_options,
    check_output_file,
    urdf_import_from_args,
)


def add_cli(subparsers) -> None:
    """Add ``jaxcollide fit URDF --out robot.toml`` with the robot options."""
    p = add_command(
        subparsers,
        "fit",
        run,
        help="import a URDF (meshes -> fitted cylinders) and write a TOML model file",
        description="Import a URDF, replace meshes by fitted enclosing shapes, write a TOML model.",
    )
    add_robot_options(p, positional=True)
    p.add_argument("--out", required=True, help="output TOML model file")


def run(args: argparse.Namespace) -> int:
    """Import, write the model file, print the import and fit report."""
    from jaxcollide.model_file import save_robot

    check_output_file(args.out, "--out")
    imp = urdf_import_from_args(args)
    try:
        save_robot(imp.robot, args.out)
    except OSError as err:
        raise UsageError(f"--out {args.out}: cannot write ({err.strerror or err})") from None
    r = imp.robot
    print(f"{args.robot}: {r.dof} joints ({', '.join(r.joint_names)}), {len(r.bodies)} bodies")
    print(
        f"{len(r.pairs)} pairs checked, {len(r.excluded)} excluded ({len(imp.disabled)} from SRDF)"
    )
    if imp.fits:
        kind, margin = args.mesh_fit or "cylinder", args.shape_margin or 0.0
        print(f"mesh fits ({kind}, margin {margin} m): volume / convex-hull volume")
        for key, mf in imp.fits.items():
            # A flat mesh (a plate, no hull volume) has no ratio to print.
            ratio = f"x{mf.ratio:.2f}" if mf.hull_volume > 0 else "flat mesh (no hull volume)"
            print(f"  {key:40s} {len(mf.shapes)} shape(s)  {mf.volume:.3e} m^3  {ratio}")
    print(f"wrote {args.out}")
    return 0
