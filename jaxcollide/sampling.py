"""Configurations drawn uniformly within the joint limits, reproducibly by index.

The collision matrix, the workspace maps and the planners draw their samples here: configuration
``i`` of seed ``s`` is the same whatever the chunking or the device count, because each is drawn
from ``fold_in(key(s), i)``.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollide.robot import Robot


def sample_bounds(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` sampling box: the joint limits, with [-π, π] for unlimited joints."""
    lo = np.asarray(robot.q_lower, np.float64).copy()
    hi = np.asarray(robot.q_upper, np.float64).copy()
    lo[~np.isfinite(lo)] = -math.pi
    hi[~np.isfinite(hi)] = math.pi
    return lo, hi


def sample_q(key, lo, span, idx):
    """``(..., dof)`` uniform samples ``lo + span * U`` from ``fold_in(key, idx)`` for int
    ``idx (...,)`` (traceable; see :func:`sampler_args` for the arguments)."""
    idx = jnp.asarray(idx, jnp.int32)

    def one(i):
        return lo + span * jax.random.uniform(jax.random.fold_in(key, i), lo.shape, lo.dtype)

    flat = jax.vmap(one)(idx.reshape(-1))
    return flat.reshape((*idx.shape, lo.shape[0]))


def sampler_args(robot: Robot, seed: int, dtype: Any = None):
    """``(key, lo, span)`` device arrays for :func:`sample_q` (see :func:`sampler`)."""
    dtype = dtype or jnp.result_type(float)
    lo, hi = sample_bounds(robot)
    return jax.random.key(int(seed)), jnp.asarray(lo, dtype), jnp.asarray(hi - lo, dtype)


def sampler(robot: Robot, seed: int, dtype: Any = None):
    """``q(index)`` for int32 ``index`` ``(...,)``: uniform in :func:`sample_bounds`, ``(..., dof)``.

    The same index and seed always give the same configuration (any chunking, any device count).
    """
    key, lo, span = sampler_args(robot, seed, dtype)
    return lambda idx: sample_q(key, lo, span, idx)
