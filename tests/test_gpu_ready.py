"""GPU readiness of the hot paths (issue #4): no host round-trip inside a jitted program.

A jitted function can only reach the host through a callback primitive (``pure_callback``,
``io_callback``, ``debug_callback``, ``debug_print``, ...): anything else that needs a value on
the host fails to trace. So each hot path is traced (``jax.make_jaxpr``, no compile) and its jaxpr, every nested
jaxpr included (loops, conditionals, custom derivative and batching rules, nested jits), is
searched for such primitives. The walker is checked on a function that does call back, so the
test can fail.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxpr_walk import equations

import jaxcollide as jc
from jaxcollide import check, monitor

CALLBACKS = ("callback", "debug_print", "outside_call", "host", "infeed", "outfeed")


def host_primitives(jaxpr) -> set[str]:
    """Names of the primitives in ``jaxpr`` (and every nested jaxpr) that reach the host. Custom
    derivative and batching rules keep their rules as functions in the params; the traced bodies
    are what runs, and custom_vmap's rule is traced under vmap (the vmapped cases below)."""
    names = (eqn.primitive.name for eqn in equations(jaxpr))
    return {n for n in names if any(c in n for c in CALLBACKS)}


def test_walker_finds_a_callback_in_a_loop():
    def f(x):
        def body(_, y):
            return jax.pure_callback(np.sin, jax.ShapeDtypeStruct(y.shape, y.dtype), y)

        return jax.lax.fori_loop(0, 2, body, x)

    assert "pure_callback" in host_primitives(jax.make_jaxpr(f)(jnp.ones(3)))
    jp = jax.make_jaxpr(lambda x: jax.debug.print("{}", x) or x)(1.0)
    assert host_primitives(jp)
    assert not host_primitives(jax.make_jaxpr(jnp.sin)(jnp.ones(3)))


def _q(robot, n):
    rng = np.random.default_rng(0)
    return jnp.asarray(rng.uniform(-np.pi, np.pi, (n, robot.dof)), jnp.float32)


def test_geometry_has_no_host_round_trip():
    cyl = jc.Cylinder(jnp.zeros((4, 3)), jnp.ones((4, 3)), jnp.full((4,), 0.1))
    shapes = [
        cyl,
        jc.Capsule(jnp.zeros((4, 3)), jnp.ones((4, 3)), jnp.full((4,), 0.1)),
        jc.Sphere(jnp.ones((4, 3)), jnp.full((4,), 0.2)),
        jc.Box(jnp.ones((4, 3)), jnp.broadcast_to(jnp.eye(3), (4, 3, 3)), jnp.full((4, 3), 0.2)),
    ]
    grad = jax.grad(lambda a, b: jc.signed_distance(a, b).sum())
    for i, a in enumerate(shapes):
        for b in shapes[i:]:  # the other argument order runs the same kernel, swapped
            for fn in (jc.signed_distance, jc.intersects, jc.closest_points, grad):
                assert not host_primitives(jax.make_jaxpr(fn)(a, b)), (type(a), type(b))


def test_robot_checks_have_no_host_round_trip(paper):
    q = _q(paper, 16)
    thr = jnp.asarray(monitor.pair_thresholds(paper, 0.1), jnp.float32)
    md = lambda q: jc.min_distance(paper, q)  # noqa: E731
    fns = {
        "min_distance": md,
        "below_threshold": lambda q: jc.below_threshold(paper, q, thr),
        "self_collision": lambda q: jc.self_collision(paper, q).min_distance,
        "pair_distances": lambda q: check.pair_distances(paper, q),
        "grad": jax.grad(lambda q: md(q).sum()),
        "vmap value_and_grad": jax.vmap(jax.value_and_grad(md)),
        "base pose": lambda q: jc.min_distance(paper, q, jnp.asarray([0, 0, 0, 1.0, 0, 0, 0])),
    }
    for name, fn in fns.items():
        assert not host_primitives(jax.make_jaxpr(fn)(q)), name


def test_monitor_step_has_no_host_round_trip(paper):
    # The programs Monitor.step runs (traced here, not compiled: building a Monitor compiles):
    # the certified bounds, the exact kernels on the budget, and every pair's exact distance.
    from jaxcollide import realtime

    q = jnp.zeros((paper.dof,), jnp.float32)
    base = jnp.asarray([0, 0, 0, 1.0, 0, 0, 0], jnp.float32)
    thr = jnp.asarray(monitor.pair_thresholds(paper, 0.1), jnp.float32)
    lay = realtime.Layout(paper)
    fns = {
        "bounds": lambda q, b: realtime.decide_fn(paper, lay, 0, q, b, thr),
        "budget": lambda q, b: realtime.decide_fn(paper, lay, realtime.BUDGET, q, b, thr),
        "every pair": lambda q, b: monitor._exact_step_fn(paper, q, b, thr),
    }
    for name, fn in fns.items():
        assert not host_primitives(jax.make_jaxpr(fn)(q, base)), name


def test_planner_and_filter_have_no_host_round_trip(paper):
    from planners import make_filter
    from planners.costs import capsule_pair_lower_bound
    from planners.trajopt import Planner, TrajOptOptions

    opts = TrajOptOptions(n_waypoints=8, max_iterations=4, min_iterations=2)
    planner = Planner(paper, options=opts, n_seeds=2, verify_samples=64, exact_samples=8)
    s = jnp.zeros((1, paper.dof), jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(0), 1)
    assert not host_primitives(jax.make_jaxpr(planner._solve)(s, s + 0.5, keys))
    assert not host_primitives(jax.make_jaxpr(planner._check)(jnp.zeros((8, paper.dof))))
    thr = jnp.asarray(monitor.pair_thresholds(paper, 0.1), jnp.float32)
    v = jnp.asarray(paper.velocity_limits, jnp.float32)
    step = make_filter(capsule_pair_lower_bound(paper), thr + 0.02, v, 0.1)
    assert not host_primitives(jax.make_jaxpr(step)(s[0], v * 0.1))
