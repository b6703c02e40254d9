"""The real-time path's certified bounds: every lower bound at or below the exact distance, every
upper bound at or above it, on the paper arm and the Panda (cylinders and boxes), with the
hand-checkable cases of touching, separated and penetrating pairs, and NaN read as an abort."""

import sysconfig
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxcollide import realtime
from jaxcollide.check import pair_distances
from jaxcollide.geometry import Box, Cylinder
from jaxcollide.kinematics import Joint, Kinematics, transform
from jaxcollide.robot import Body, Robot


def load_panda():
    """example-robot-data's Panda (URDF + SRDF, mimic joints independent)."""
    from jaxcollide.urdf import from_urdf

    share = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share"
    erd = share / "example-robot-data/robots/panda_description"
    return from_urdf(erd / "urdf/panda.urdf", erd / "srdf/panda.srdf", [share], mimic="independent")


def _bounds_fn(robot):
    """``(q) -> (lower (S,), upper (S,), exact per shape pair (S,))`` jitted once per robot."""
    import jax

    from jaxcollide.world import World

    lay = realtime.Layout(robot)

    def f(q):
        lo, up = realtime.shape_pair_bounds(robot, lay, q, None, q.dtype)
        w = World(robot, q, None)
        exact = jnp.concatenate([w.group_distances(g) for g in robot.groups])
        return lo, up, exact

    return jax.jit(jax.vmap(f))


def _check_bounds(robot, qs, tol=1e-4, dtype=jnp.float32):
    """Bounds against the exact kernels, within ``tol``: in float32 the kernels' own error (about
    1e-5 m, at most 1e-4 m) is of the order of the bounds' round-off slack."""
    lo, up, exact = (np.asarray(x) for x in _bounds_fn(robot)(jnp.asarray(qs, dtype)))
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(up))
    assert np.all(lo <= exact + tol), float(np.max(lo - exact))
    assert np.all(exact <= up + tol), float(np.max(exact - up))
    return lo, up, exact


def _random(robot, n, seed):
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, (n, robot.dof)).astype(np.float32)


def test_bounds_hold_on_the_paper_arm(paper):
    lo, up, _ = _check_bounds(paper, _random(paper, 512, 0))
    # and they are tight where it matters: most shape pairs within a millimetre either side
    assert np.mean(up - lo < 1e-3) > 0.5


def test_bounds_hold_on_the_panda(panda):
    kinds = {(g.kind_a, g.kind_b) for g in panda.groups}
    assert ("cylinder", "box") in kinds  # the fingers: boxes against the links' cylinders
    _check_bounds(panda, _random(panda, 512, 1))


def test_bounds_hold_in_float64(paper, panda, x64):
    for robot, seed in ((paper, 2), (panda, 3)):
        lo, up, _ = _check_bounds(robot, _random(robot, 128, seed), 1e-8, jnp.float64)
        assert np.median(up - lo) < 1e-6  # alternating projection converged on most pairs


def _slider():
    """A cylinder on a prismatic joint sliding along x towards a box and a cylinder on the world frame."""
    kin = Kinematics(
        [Joint("x", "prismatic", "base", "s", np.eye(4), (1, 0, 0), lower=-2, upper=2, velocity=1)]
    )
    bodies = [
        Body("slide", "s", [Cylinder([0, 0, -0.5], [0, 0, 0.5], 0.1)]),
        Body(
            "box", "world", [Box([1.0, 0, 0], transform(rpy=(0, 0, 0.3))[:3, :3], [0.2, 0.3, 0.4])]
        ),
        Body("post", "world", [Cylinder([-1.0, 0, -0.2], [-1.0, 0, 0.2], 0.05)]),
    ]
    return Robot(kin, bodies, name="slider")


def test_bounds_hand_made_cases():
    robot = _slider()
    # x = 0: the post 0.85 m away (side by side, exact); the box's near face about 0.7 m away
    xs = np.array([[0.0], [0.5], [-0.85], [-0.95], [0.68]], np.float32)
    lo, up, _ = _check_bounds(robot, xs)
    post = [i for i, g in enumerate(robot.groups) if g.kind_b == "cylinder"]
    assert post  # the cylinder-cylinder pair
    d = np.asarray(pair_distances(robot, jnp.asarray(xs)))
    np.testing.assert_allclose(d[:3, robot.pair_names.index(("slide", "post"))],
                               [0.85, 1.35, 0.0], atol=1e-5)  # fmt: skip
    # parallel side by side: the bounds meet (decided without the exact kernel)
    k = robot.n_shape_pairs - 1 if robot.groups[-1].kind_b == "cylinder" else 0
    np.testing.assert_allclose(lo[:3, k], up[:3, k], atol=1e-4)


def test_read_non_finite_aborts(paper):
    import jax

    f = realtime.step_function(paper, 0)
    thr = jnp.full((len(paper.pairs),), 0.01, jnp.float32)
    base = jnp.asarray([0, 0, 0, 1, 0, 0, 0], jnp.float32)
    # q as Monitor.step passes it on the CPU (a committed device array): the monitor's program
    dev = jax.devices()[0]
    q = np.zeros(7, np.float32)
    v = realtime.read(np.asarray(f(jax.device_put(q, dev), base, thr)).tolist(), len(paper.pairs))
    assert v.how in (realtime.SAFE, realtime.ABORT, realtime.OPEN)
    for bad in (np.nan, np.inf):
        q2 = q.copy()
        q2[6] = bad
        v = realtime.read(
            np.asarray(f(jax.device_put(q2, dev), base, thr)).tolist(), len(paper.pairs)
        )
        assert v.how == realtime.NON_FINITE and v.abort
    b2 = np.array([0, 0, np.nan, 1, 0, 0, 0], np.float32)
    v = realtime.read(np.asarray(f(jax.device_put(q, dev), b2, thr)).tolist(), len(paper.pairs))
    assert v.how == realtime.NON_FINITE and v.abort
