"""Pictures of self-collision maps (:mod:`jaxcollide.maps`): a joint-space slice and a workspace map.

Both write a file (PNG, or PDF / SVG by the name's suffix) and close the figure. A map computed
with ``method="lower"`` (capsule lower bounds) says so in its title.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from jaxcollide.maps import JointSlice, WorkspaceMap
from jaxcollide.plot.backend import pyplot


def _deg_or_m(robot_joint_is_prismatic: bool) -> tuple[float, str]:
    return (1.0, "m") if robot_joint_is_prismatic else (180.0 / np.pi, "deg")


def plot_joint_slice(
    m: JointSlice,
    path: str | os.PathLike,
    *,
    threshold: float | None = None,
    prismatic: Sequence[bool] = (False, False),
    title: str | None = None,
) -> None:
    """Write a PNG: clearance heat map (left) and the closest pair per cell (right).

    Both panels draw the contact contour (distance 0) and a threshold contour: where the monitor's
    per-pair thresholds say abort (``abort_margin = 0``) if the map has them, else the scalar
    ``threshold`` (metres) if given. The first joint runs along x.
    """
    plt = pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    s0, u0 = _deg_or_m(prismatic[0])
    s1, u1 = _deg_or_m(prismatic[1])
    x = np.asarray(m.axis0) * s0
    y = np.asarray(m.axis1) * s1
    d = np.asarray(m.min_distance, np.float64).T  # rows = second joint (y), columns = first (x)
    cp = np.asarray(m.closest_pair).T
    extent = (x[0], x[-1], y[0], y[-1])

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.4), constrained_layout=True)
    ax = axes[0]
    finite = d[np.isfinite(d)]
    # Collisions are painted over in red, so the colour scale covers the clearances only.
    vmax = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    vmin = 0.0
    im = ax.imshow(
        d, origin="lower", extent=extent, aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax,
        interpolation="nearest",
    )  # fmt: skip
    fig.colorbar(im, ax=ax, label="minimum signed distance (m)")
    coll = np.ma.masked_where(~m.in_collision.T, np.ones_like(d))
    ax.imshow(coll, origin="lower", extent=extent, aspect="auto", cmap=ListedColormap(["#d62728"]),
              alpha=0.85, interpolation="nearest")  # fmt: skip
    handles = [Patch(color="#d62728", label="in collision (d < 0)")]
    am = np.asarray(m.abort_margin, np.float64).T
    if np.isfinite(am).any():
        thr_field, thr_label = am, "monitor threshold (d_p = D_p)"
    elif threshold is not None:
        thr_field, thr_label = d - float(threshold), f"threshold {threshold:.3g} m"
    else:
        thr_field, thr_label = None, ""
    show_thr = thr_field is not None and np.nanmin(thr_field) < 0 < np.nanmax(thr_field)
    if show_thr:
        ax.contour(x, y, thr_field, levels=[0.0], colors="white", linestyles="--", linewidths=1.2)
        handles.append(Line2D([], [], color="white", ls="--", label=thr_label))
    leg = ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.7)
    leg.get_frame().set_facecolor("#555555")
    for t in leg.get_texts():
        t.set_color("white")
    ax.set_xlabel(f"{m.joint_names[0]} (joint {int(m.joints[0]) + 1}) [{u0}]")
    ax.set_ylabel(f"{m.joint_names[1]} (joint {int(m.joints[1]) + 1}) [{u1}]")
    ax.set_title("clearance")

    ax = axes[1]
    present = np.unique(cp)
    # Order the legend by area, largest first; at most 12 named, the rest grouped as "other".
    areas = np.array([(cp == p).sum() for p in present])
    order = present[np.argsort(-areas)]
    named = order[:12]
    lut = np.full(int(cp.max()) + 1, len(named), np.int64)
    lut[named] = np.arange(len(named))
    img = lut[cp]
    base_colors = list(plt.get_cmap("tab20").colors)
    colors = [base_colors[i % 20] for i in range(len(named))] + [(0.6, 0.6, 0.6)]
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(len(colors) + 1) - 0.5, len(colors))
    ax.imshow(img, origin="lower", extent=extent, aspect="auto", cmap=cmap, norm=norm,
              interpolation="nearest")  # fmt: skip
    if finite.size and finite.min() < 0 < finite.max():
        ax.contour(x, y, d, levels=[0.0], colors="black", linewidths=1.2)
    if show_thr:
        ax.contour(x, y, thr_field, levels=[0.0], colors="black", linestyles="--", linewidths=1.0)
    pn = np.asarray(m.pair_names)
    patches = [Patch(color=colors[k], label=f"{pn[p][0]}–{pn[p][1]}") for k, p in enumerate(named)]
    if len(order) > len(named):
        patches.append(Patch(color=colors[-1], label="other pairs"))
    patches.append(Line2D([], [], color="black", label="contact (d = 0)"))
    if show_thr:
        patches.append(Line2D([], [], color="black", ls="--", label=thr_label))
    ax.legend(handles=patches, loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8,
              title="closest pair")  # fmt: skip
    ax.set_xlabel(axes[0].get_xlabel())
    ax.set_ylabel(axes[0].get_ylabel())
    ax.set_title("closest pair")
    others = [i for i in range(len(m.q)) if i not in (int(m.joints[0]), int(m.joints[1]))]
    fixed = ", ".join(f"q{i + 1}={np.degrees(m.q[i]):.0f}°" for i in others)
    note = "; capsule lower bound of the distances" if m.method == "lower" else ""
    fig.suptitle(title or f"{m.robot_name}: joint-space slice ({fixed}){note}", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_workspace(
    m: WorkspaceMap, path: str | os.PathLike, *, at: Sequence[float] | None = None
) -> None:
    """Write a PNG: three orthogonal slices (XY, XZ, YZ) through the voxel containing ``at``
    (default: the voxel with the most samples), of the collision fraction (top row) and the best
    clearance (bottom row). Empty voxels are white."""
    plt = pyplot()
    edges = [np.asarray(m.edges_x), np.asarray(m.edges_y), np.asarray(m.edges_z)]
    if at is None:
        c = np.unravel_index(int(np.argmax(m.count)), m.count.shape)
    else:
        c = tuple(
            int(np.clip(np.searchsorted(e, v) - 1, 0, len(e) - 2))
            for e, v in zip(edges, at, strict=True)
        )
    centers = [0.5 * (e[:-1] + e[1:]) for e in edges]
    frac = m.collision_fraction
    best = np.asarray(m.best_clearance, np.float64)
    names = "xyz"
    views = [(0, 1, 2), (0, 2, 1), (1, 2, 0)]  # (horizontal axis, vertical axis, sliced axis)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.6), constrained_layout=True)
    finite = best[np.isfinite(best)]
    bmin, bmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    for col, (h, v, s) in enumerate(views):
        sl = [slice(None)] * 3
        sl[s] = c[s]
        ext = (edges[h][0], edges[h][-1], edges[v][0], edges[v][-1])
        for row, (data, cmap, lab, lim) in enumerate(
            [
                (frac, "magma_r", "fraction in self-collision", (0.0, 1.0)),
                (best, "viridis", "best clearance seen (m)", (bmin, bmax)),
            ]
        ):
            img = data[tuple(sl)]
            img = img.T if h < v else img  # rows = vertical axis
            ax = axes[row, col]
            cm = plt.get_cmap(cmap).with_extremes(bad="white")
            im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=ext, cmap=cm,
                           vmin=lim[0], vmax=lim[1], interpolation="nearest")  # fmt: skip
            ax.set_xlabel(f"{names[h]} (m)")
            ax.set_ylabel(f"{names[v]} (m)")
            ax.set_aspect("equal")
            ax.set_title(f"{names[s]} = {centers[s][c[s]]:.2f} m", fontsize=10)
            if col == 2:
                fig.colorbar(im, ax=ax, label=lab, shrink=0.9)
    fig.suptitle(
        f"{m.robot_name}: workspace of {m.body} (point {np.round(m.point, 3).tolist()} in its frame), "
        f"{m.n_samples:,} samples" + ("; capsule lower bound" if m.method == "lower" else ""),
        fontsize=11,
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)
