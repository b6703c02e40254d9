"""The paper's real-time self-collision monitor (s1–s4, eq. 3) on its 7-DOF space manipulator.

.venv/bin/python examples/paper_monitor.py
"""

import numpy as np

import jaxcollide as jc
from jaxcollide.demo import demo_trajectory

robot = jc.load_robot("paper")  # the reconstructed arm: 9 bodies, 25 checked pairs
monitor = jc.Monitor(robot, control_period=0.1)  # per-pair eq. 3 thresholds, compiled once here

# One configuration at a time (what a control loop calls every period).
for fig, deg in [(10, [89, -74, 180, 180, 34, -73, 153]), (13, [-97, -11, -137, 91, 9, 6, 20])]:
    d = monitor.step(np.radians(deg))
    # exact=False: the cheap capsule bounds already clear every threshold; the distances printed
    # are then those lower bounds (below the truth), and the decision is the exact one.
    kind = "exact" if d.exact else "capsule lower bound"
    print(
        f"Fig {fig}: closest {d.closest_pair} at {d.min_distance:.3f} m ({kind}); deciding pair "
        f"{d.pair} at {d.distance:.3f} m vs threshold {d.threshold:.3f} m -> abort={d.abort}"
    )

# A whole trajectory (one row per control period) in one batched call: the first step to abort.
traj = demo_trajectory(robot, monitor.control_period)
print(f"trajectory of {len(traj)} steps: first abort at step {monitor.run(traj)}")
