"""The paper's real-time self-collision monitor (s1–s4, eq. 3) on its 7-DOF space manipulator.

    .venv/bin/python examples/paper_monitor.py

Every claim printed is also asserted (tests/test_examples.py runs this script).
"""

import numpy as np

import jaxcollide as jc
from jaxcollide.demo import TRAJ_AT_FIG13, demo_trajectory

robot = jc.load_robot("paper")  # the reconstructed arm: 9 bodies, 25 checked pairs
assert len(robot.body_names) == 9 and len(robot.pair_names) == 25
monitor = jc.Monitor(robot, control_period=0.1)  # per-pair eq. 3 thresholds, compiled once here

# One configuration at a time (what a control loop calls every period). Fig. 10 is safe; in
# Fig. 13 the boom L4 is about to hit the base column L0. The exact distances of the closest pairs
# are those of docs/paper_arm.md.
FIGURES = [
    (10, [89, -74, 180, 180, 34, -73, 153], ("L6", "L8"), 0.1585, False),
    (13, [-97, -11, -137, 91, 9, 6, 20], ("L0", "L4"), 0.0423, True),
]
for fig, deg, closest, exact_distance, abort in FIGURES:
    d = monitor.step(np.radians(deg))
    # d.by: how the step decided ("bound": certified bounds settled every pair); the distances
    # printed are exact, computed when first read, after the decision.
    print(
        f"Fig {fig}: closest {d.closest_pair} at {d.min_distance:.3f} m (decided by {d.by}); "
        f"deciding pair {d.pair} at {d.distance:.3f} m vs threshold {d.threshold:.3f} m "
        f"-> abort={d.abort}"
    )
    assert d.abort == abort and d.closest_pair == closest
    assert d.abort == (d.distance < d.threshold)
    assert d.lower <= d.distance <= d.upper  # the certified bounds of the deciding pair
    assert abs(d.min_distance - exact_distance) < 1e-4

# A whole trajectory (one row per control period) in one batched call: the first step to abort.
# The trajectory drives q2 and q3 at their velocity limits towards Fig. 13 and past it.
traj = demo_trajectory(robot, monitor.control_period)
first = monitor.run(traj)
print(f"trajectory of {len(traj)} steps: first abort at step {first}")
assert first is not None and first < TRAJ_AT_FIG13  # stopped before the arm reaches Fig. 13
assert not any(monitor.step(q).abort for q in traj[:first])  # step by step: the same decision
assert monitor.step(traj[first]).abort
