"""Running a per-pair function over a flat batch: in chunks, on the pairs of a mask, on columns.

The tiers (:mod:`.tiers`) and the rim circles (:mod:`.rim`) pay for an expensive search only on the
pairs that need it by gathering those pairs into chunks inside one program (no host round trip);
the cheap first tier runs over the whole batch in chunks that stay in cache.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jaxcollide import compact


def map_in_chunks(f, args, chunk: int):
    """``f(*args)`` for an elementwise ``f`` of flat ``(M,)`` arrays (pytrees of them), computed
    about ``chunk`` pairs at a time in a loop (:func:`jax.lax.map`) when ``M > chunk``, so that
    the intermediate arrays of each chunk stay in cache. Where no slightly smaller chunk divides
    M, the last chunk is padded with copies of the last pair; the results are those of
    ``f(*args)`` exactly (elementwise). Traced, inside one
    program: not :func:`jaxcollide.sharding.map_chunks`, which drives compiled chunk steps from
    the host."""
    m = jax.tree.leaves(args)[0].shape[0]
    if m <= chunk:
        return f(*args)
    count = -(-m // chunk)
    # Equal chunks where a few more of them divide M (1e6: 32 of 31,250 instead of 31 of 32,768
    # and a padded last one), so that neither the inputs are padded nor the results sliced
    # (copies of every array).
    count = next((k for k in range(count, min(2 * count, count + 8) + 1) if m % k == 0), count)
    chunk = -(-m // count)
    pad = count * chunk - m
    if pad:
        args = jax.tree.map(lambda x: jnp.pad(x, (0, pad), mode="edge"), args)
    out = lax.map(lambda g: f(*g), jax.tree.map(lambda x: x.reshape(count, chunk), args))
    return jax.tree.map(lambda x: x.reshape(count * chunk)[:m] if pad else x.reshape(m), out)


def run_tier(mask, search, geometry, found, chunk: int, with_found: bool = False):
    """Overwrite ``found`` (``(h, n, i, coef)`` of flat ``(M,)`` arrays) with ``search`` on the
    pairs where ``mask`` holds, gathered ``chunk`` at a time into a loop that runs as many times as
    there are chunks of such pairs (no host round trip; a batch with none runs none). With
    ``with_found``, ``search`` also gets the chunk's ``found`` first."""
    m = mask.shape[0]
    count = jnp.sum(mask, dtype=jnp.int32)
    idx = compact.nonzero(mask, m + chunk, m)

    def body(c, found):
        ids = lax.dynamic_slice(idx, (c * chunk,), (chunk,))
        take = jnp.minimum(ids, m - 1)
        g = jax.tree.map(lambda x: x[take], geometry)
        search_c = on_columns(search)  # see there
        res = (
            search_c(*g) if not with_found else search_c(jax.tree.map(lambda x: x[take], found), *g)
        )
        return jax.tree.map(lambda o, r: o.at[ids].set(r, mode="drop"), found, res)

    return lax.fori_loop(0, (count + chunk - 1) // chunk, body, found)


def on_columns(f):
    """``f`` run on its arguments (pytrees of arrays) with a trailing axis of length 1, which its
    results then drop: the same numbers, faster on XLA's CPU backend. Its buffer assignment may
    let an elementwise kernel write its result over an input that dies there, and with the legacy
    CPU emitters the vector form of the kernel's loop is guarded by a test that its output
    overlaps no input, so such a kernel runs its scalar loop; a result of another shape is never
    written over an input. :func:`.solve.rebuild` runs about 4x faster this way, and the later
    tiers' searches a few per cent."""

    def g(*args, **kwargs):
        args, kwargs = jax.tree.map(lambda x: x[..., None], (args, kwargs))
        return jax.tree.map(lambda x: x[..., 0], f(*args, **kwargs))

    return g
