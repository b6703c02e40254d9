"""Plan a verified trajectory for the paper arm, then steer the same motion with the avoidance filter.

    .venv/bin/python examples/plan_paper.py [--out out/plan] [--no-plot]

1. The straight joint-space line between two clear configurations passes through the arm; the
   planner (global stage, optax smoothing, B-spline timing within the velocity and acceleration
   limits) finds a trajectory and the exact dense verification certifies it (writes ``traj.npz``
   and, unless ``--no-plot``, ``traj.png``: joint angles and clearance over time). A second
   problem, start and goal far apart in every joint, needs the global stage; a third, across the
   joint-4 fold, has no path, and the planner says so at once.
2. A proportional joint-velocity command along the same line is aborted by the monitor (eq. 3
   thresholds); with the control-barrier filter the arm slides past and reaches the goal without
   the monitor ever aborting.

Every claim printed is also asserted (tests/test_examples.py runs this script).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxcollide  # noqa: F401  (XLA flags before JAX starts)
from jaxcollide.model_file import load_robot
from jaxcollide.monitor import Monitor, pair_thresholds
from jaxcollide.plot import plot_trajectory
from planners import avoid
from planners.costs import capsule_pair_lower_bound
from planners.result import thinned
from planners.trajopt import get_planner

START = np.radians([-6.0, -44.0, 18.0, 7.0, -30.0, -55.0, 12.0])
GOAL = np.radians([-17.0, -101.0, -26.0, -27.0, -58.0, -37.0, -37.0])
FAR_START = np.radians([146.2, -115.0, -60.6, -41.2, -31.8, 8.7, 109.0])
FAR_GOAL = np.radians([73.7, 154.2, -138.8, 7.5, 108.5, 125.5, 65.7])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/plan")
    ap.add_argument("--no-plot", action="store_true", help="write traj.npz only, no picture")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("paper")

    # 1. Trajectory optimisation with verification.
    planner = get_planner(robot, margin=0.05)
    line = planner.verify(np.stack([START, GOAL]))
    print(
        f"straight line: certified clearance {float(line.clearance):.3f} m (verified: {bool(line.ok)})"
    )
    assert not line.ok and line.clearance < 0  # the straight line passes through the arm
    res = planner.plan(START, GOAL, time_limit=60.0)  # seconds of search at most
    a, b = res.worst_pair
    print(
        f"planned: success={res.success}, certified clearance {res.clearance:.3f} m ({a}-{b}), "
        f"{res.q.shape[0]} samples over {res.t[-1]:.1f} s, largest joint acceleration "
        f"{res.max_acceleration:.3g} rad/s^2, jerk {res.max_jerk:.3g} rad/s^3"
    )
    assert res.success and res.clearance >= planner.margin  # certified along the whole path
    assert np.allclose(res.q[[0, -1]], [START, GOAL], atol=1e-6)  # from the start to the goal
    dt = np.diff(res.t)
    assert np.all(np.abs(np.diff(res.q, axis=0)) <= robot.velocity_limits * dt[:, None] * 1.00001)
    far = planner.plan(FAR_START, FAR_GOAL, key=1, time_limit=60.0)
    print(
        f"far apart: success={far.success}, certified clearance {far.clearance:.3f} m, "
        f"{far.t[-1]:.1f} s of motion, planned in {far.time_s:.1f} s"
    )
    assert far.success and np.allclose(far.q[[0, -1]], [FAR_START, FAR_GOAL], atol=1e-6)
    fold = np.radians([[0.0, 30.0, 60.0, -60.0, 0.0, 0.0, 0.0], [0.0, 30.0, 60.0, -120.0, 0, 0, 0]])
    none = planner.plan(fold[0], fold[1])
    print(f"across the fold: success={none.success}: {none.message}")
    assert not none.success and "wall" in none.message
    np.savez(out / "traj.npz", q=res.q, t=res.t)
    written = [out / "traj.npz"]
    if not args.no_plot:
        plot_trajectory(robot, planner, thinned(res), str(out / "traj.png"))
        written.append(out / "traj.png")

    # 2. Real-time avoidance: the same motion as a velocity command, filtered.
    T = 0.1
    mon = Monitor(robot, control_period=T)
    d_safe = pair_thresholds(robot, T) + 0.02
    lower = capsule_pair_lower_bound(robot)  # a lower bound of the exact distances
    v = jnp.asarray(robot.velocity_limits, jnp.float32)
    step = avoid.make_filter(lower, jnp.asarray(d_safe, jnp.float32), v, T)
    s, g = jnp.asarray(START, jnp.float32), jnp.asarray(GOAL, jnp.float32)
    run = jax.jit(lambda f: avoid.simulate(f, lower, s, g, v, T, 600, gain=0.5), static_argnums=0)
    raw = np.asarray(run(None)[0])
    first = next((k for k in range(len(raw)) if mon.step(raw[k]).abort), None)
    assert first is not None  # the monitor stops the unfiltered motion
    print(f"unfiltered command: the monitor aborts at step {first} (t = {first * T:.1f} s)")
    qs = np.asarray(run(step)[0])
    aborted = [k for k in range(len(qs)) if mon.step(qs[k]).abort]
    err = np.degrees(np.abs(qs[-1] - GOAL)).max()
    print(
        f"filtered command: {len(qs) - 1} steps, monitor aborts: {len(aborted)}, "
        f"final joint error {err:.2g} deg"
    )
    assert not aborted and err < 1e-2  # the filtered motion reaches the goal, never aborted
    assert all(p.exists() for p in written)
    print("wrote " + " and ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
