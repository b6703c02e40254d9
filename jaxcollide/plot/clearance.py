"""Clearance over time: the monitor along a trajectory, and a planned trajectory's joints and
clearance.

Each function returns or writes a matplotlib figure; distances in metres, times in seconds.
"""

from __future__ import annotations

import numpy as np

from jaxcollide.plot.backend import pyplot

_THRESHOLD_COLOR = "#d62728"


def plot_clearance(
    times: np.ndarray,
    distances: dict[str, np.ndarray],
    threshold: np.ndarray | float,
    *,
    abort_index: int | None = None,
    title: str | None = None,
    path: str | None = None,
    xlabel: str = "time [s]",
    threshold_label: str = "threshold (eq. 3)",
):
    """Distances along a trajectory with the safety threshold and the abort step marked.

    Args:
      times: ``(N,)`` the abscissa (time or step index).
      distances: ``{label: (N,) distance in metres}``, drawn in order (the first one bold).
      threshold: scalar or ``(N,)`` threshold in metres.
      abort_index: the first aborting step (drawn as a vertical line), or None.
      title, path: as in :func:`draw_bodies`.

    Returns:
      the matplotlib Figure.
    """
    plt = pyplot()
    times = np.asarray(times, float)
    fig, ax = plt.subplots(figsize=(8, 4))
    for k, (label, d) in enumerate(distances.items()):
        ax.plot(
            times,
            np.asarray(d, float),
            label=label,
            color=f"C{k}",
            linewidth=2.0 if k == 0 else 1.0,
            alpha=1.0 if k == 0 else 0.7,
        )
    thr = np.broadcast_to(np.asarray(threshold, float), times.shape)
    ax.plot(times, thr, "--", color=_THRESHOLD_COLOR, label=threshold_label)
    ax.axhline(0.0, color="black", linewidth=0.8)
    if abort_index is not None:
        ax.axvline(
            times[abort_index], color="gray", linestyle=":", label=f"abort (step {abort_index})"
        )
    ax.set_xlabel(xlabel)
    ax.set_ylabel("signed distance [m]")
    ax.grid(True, alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title, fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def plot_trajectory(robot, planner, res, path: str, samples: int = 200) -> None:
    """Write a PNG: joint angles (degrees) over time, and the exact minimum clearance over time
    with the margin and the certified bound.

    Args:
      robot: the :class:`~jaxcollide.robot.Robot` the trajectory was planned for.
      planner: anything with the required clearance ``margin`` (a :class:`planners.Planner`).
      res: a :class:`planners.PlanResult` (``q``, ``t``, ``clearance``, ``success``).
      path: the picture file. samples: points in time where the exact clearance is evaluated.
    """
    from jaxcollide.check import min_distance_chunked

    plt = pyplot()
    q, t = np.asarray(res.q), np.asarray(res.t)
    # Dense samples uniform in time on the piecewise-linear path (t is uniform per segment).
    ts = np.linspace(t[0], t[-1], samples) if t[-1] > 0 else np.zeros(samples)
    qs = (
        np.stack([np.interp(ts, t, q[:, j]) for j in range(q.shape[1])], axis=1)
        if t[-1] > 0
        else (np.repeat(q[:1], samples, axis=0))
    )
    dmin = np.asarray(min_distance_chunked(robot, np.asarray(qs, np.float32), chunk=256))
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
