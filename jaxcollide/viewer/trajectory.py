"""Trajectories for the viewer: the ``.npz`` that ``jaxcollide plan`` writes, played back in time.

The file holds ``q`` (``(N, dof)`` waypoints, radians), ``t`` (``(N,)`` seconds, non-decreasing)
and optionally ``clearance`` and ``success`` (the planner's certificate). Between waypoints the
motion is the straight line in joint space, as the planner verifies it.
"""

from __future__ import annotations

import os
import zipfile
from typing import NamedTuple

import numpy as np


class Trajectory(NamedTuple):
    """Waypoints ``q`` ``(N, dof)`` (radians / metres) at times ``t`` ``(N,)`` (seconds, from 0).

    clearance: the planner's certified minimum clearance (metres; NaN when the file has none).
    success: the planner's verdict (None when the file has none). source: the file it came from.
    """

    q: np.ndarray
    t: np.ndarray
    clearance: float = float("nan")
    success: bool | None = None
    source: str = ""

    @property
    def duration(self) -> float:
        """Seconds from the first waypoint to the last."""
        return float(self.t[-1] - self.t[0])

    def at(self, time: float) -> np.ndarray:
        """``(dof,)`` joint values at ``time`` seconds (clamped to the trajectory), interpolated
        linearly between waypoints."""
        t = self.t - self.t[0]
        time = float(np.clip(time, 0.0, t[-1]))
        return np.array([np.interp(time, t, self.q[:, j]) for j in range(self.q.shape[1])])

    def samples(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` times evenly spread over the duration and the ``(n, dof)`` configurations there."""
        times = np.linspace(0.0, self.duration, n)
        return times, np.stack([self.at(s) for s in times])


def load_trajectory(path: str | os.PathLike, dof: int | None = None) -> Trajectory:
    """Read a trajectory ``.npz`` (as ``jaxcollide plan`` writes it).

    ValueError, naming the file, when it cannot be read, is not an ``.npz``, lacks ``q`` or ``t``,
    has arrays of the wrong shape or non-finite values, times that decrease, or (with ``dof``) a
    joint count other than ``dof``.
    """
    name = os.fspath(path)
    try:
        with np.load(name, allow_pickle=False) as f:
            arrays = {k: np.asarray(f[k]) for k in f.files}
    except FileNotFoundError:
        raise ValueError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"{name}: is a directory, not a trajectory .npz") from None
    except OSError as err:
        raise ValueError(f"{name}: cannot read the file ({err.strerror or err})") from None
    except (ValueError, zipfile.BadZipFile, EOFError) as err:
        raise ValueError(f"{name}: not a trajectory .npz ({err})") from None
    if not isinstance(arrays, dict) or "q" not in arrays or "t" not in arrays:
        raise ValueError(f"{name}: expected arrays 'q' and 't' (as jaxcollide plan writes)")
    try:
        q = np.asarray(arrays["q"], np.float64)
        t = np.asarray(arrays["t"], np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: 'q' and 't' must be numeric arrays") from None
    if q.ndim != 2 or q.shape[0] < 1 or q.shape[1] < 1:
        raise ValueError(f"{name}: 'q' must be (waypoints, joints), got shape {q.shape}")
    if t.shape != (q.shape[0],):
        raise ValueError(
            f"{name}: 't' must have one time per waypoint ({q.shape[0]}), got {t.size}"
        )
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise ValueError(f"{name}: 'q' and 't' must be finite")
    if np.any(np.diff(t) < 0):
        raise ValueError(f"{name}: the times 't' decrease")
    if dof is not None and q.shape[1] != dof:
        raise ValueError(f"{name}: the robot has {dof} joints, the trajectory {q.shape[1]}")
    clearance = float("nan")
    if "clearance" in arrays and arrays["clearance"].size == 1:
        clearance = float(np.asarray(arrays["clearance"], np.float64).reshape(()))
    success = None
    if "success" in arrays and arrays["success"].size == 1:
        success = bool(arrays["success"].reshape(()))
    return Trajectory(q=q, t=t - t[0], clearance=clearance, success=success, source=name)
