"""Stream compaction for the batched loops: the indices of a mask's True entries, in order.

``jnp.nonzero(mask, size=s, fill_value=f)`` runs a cumulative sum, a scatter-add of ones and a
second cumulative sum; :func:`nonzero` is one cumulative sum and one scatter of the indices to
their ranks, with the indices known unique: about half the time of ``jnp.nonzero`` on a large mask.
The tiers of the cylinder kernel compact three such masks per batch."""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def nonzero(mask: Array, size: int, fill_value: int) -> Array:
    """``jnp.nonzero(mask, size=size, fill_value=fill_value)[0]`` of a 1-D boolean ``mask``, as
    int32: the indices of its first ``size`` True entries in increasing order, then
    ``fill_value``."""
    (m,) = mask.shape
    iota = jnp.arange(m, dtype=jnp.int32)
    rank = jnp.cumsum(mask.astype(jnp.int32)) - 1
    # Every update gets its own target (the unique-indices promise holds): a True entry its rank,
    # a False one a slot past both the output and every rank, dropped like ranks >= size.
    far = max(size, m)
    target = jnp.where(mask, rank, far + iota)
    out = jnp.full((size,), fill_value, jnp.int32)
    return out.at[target].set(iota, mode="drop", unique_indices=True)
