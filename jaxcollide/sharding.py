"""Evaluate a function of the configuration index over huge batches: chunked, sharded, streamed.

Every batch job in jaxcollide (collision matrix statistics, joint-space maps, workspace maps) is the
same loop: a jitted *chunk function* receives the global indices ``start + arange(chunk)`` of one
fixed-size chunk of configurations, builds those configurations **on the device** from the indices
(a grid cell, or a random sample drawn from ``fold_in(key, index)``), evaluates them, and returns

- ``per_config``: a dict of arrays with a leading ``chunk`` axis (e.g. the minimum distance of each
  configuration), which the host copies out chunk by chunk, into memory or straight to ``.npy``
  files on disk (:class:`NpyWriter`), and
- ``partial``: a dict of arrays already reduced over the chunk (counts, minima, histograms), which
  are folded into device-resident accumulators with ``"sum"``, ``"min"`` or ``"max"``.

Because configurations are made from indices, no configuration data travels from the host, results
do not depend on the chunk size or the number of devices, and a run of 1e9 configurations holds only
one chunk plus the accumulators in memory. The last chunk is padded; the chunk function receives a
``valid`` mask and must neutralise padded lanes in its ``partial`` outputs (per-config outputs of
padded lanes are dropped here).

Sharding: with a ``mesh`` (:func:`batch_mesh`, a 1-D mesh named ``"batch"``), the index vector is
constrained to ``NamedSharding(mesh, P("batch"))``, so XLA splits every chunk across the devices and
reduces the partials across them; the chunk size is rounded up to a multiple of the device count.

Multi-host: call ``jax.distributed.initialize()`` in every process first (on a cluster with SLURM or
similar the arguments are found automatically; otherwise pass ``coordinator_address``,
``num_processes`` and ``process_id``), then build the mesh over ``jax.devices()``, which then lists
the devices of all processes. Every process runs the same program (same ``n``, chunk and seed); each
device computes its slice of every chunk; the reduced outputs come back replicated on every process;
per-config outputs are gathered to every process (``process_allgather``), so for per-config
streaming let only ``jax.process_index() == 0`` write files (:func:`map_chunks` does this when given
an ``out_dir``). Example, two hosts with one GPU each::

    # on host A:  python job.py --coordinator hostA:1234 --num-processes 2 --process-id 0
    # on host B:  python job.py --coordinator hostA:1234 --num-processes 2 --process-id 1
    jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    mesh = batch_mesh()                       # 2 devices across 2 processes
    stats = collision_matrix(robot, n_samples=10**9, mesh=mesh)

Indices are int32, so one run covers at most 2**31 - 1 configurations.
"""

from __future__ import annotations

import math
import os
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

BATCH_AXIS = "batch"
MAX_CONFIGS = 2**31 - 1
_REDUCTIONS = ("sum", "min", "max")

ChunkFn = Callable[[jax.Array, jax.Array], tuple[dict[str, jax.Array], dict[str, jax.Array]]]


class Static:
    """Wrap a hashable Python value so it passes through ``jit`` arguments as static data
    (a pytree with no leaves whose treedef carries the value)."""

    def __init__(self, value: Any):
        self.value = value

    def __hash__(self) -> int:
        return hash(self.value)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Static) and self.value == other.value

    def __repr__(self) -> str:
        return f"Static({self.value!r})"


jax.tree_util.register_pytree_node(Static, lambda s: ((), s.value), lambda v, _: Static(v))


def batch_mesh(devices: Any = None) -> Mesh:
    """A 1-D device mesh with axis ``"batch"`` (default: ``jax.devices()``, all processes)."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("batch_mesh: no devices")
    return Mesh(np.array(devs), (BATCH_AXIS,))


class ChunkResult(NamedTuple):
    """What :func:`map_chunks` returns.

    per_config: name -> ``(n, ...)`` NumPy array, or a read-only memmap of the ``.npy`` file written
      in ``out_dir`` when streaming.
    reduced: name -> NumPy array, the partials folded over all chunks.
    n: number of configurations evaluated. seconds: wall time of the loop (compile included).
    """

    per_config: dict[str, np.ndarray]
    reduced: dict[str, np.ndarray]
    n: int
    seconds: float


class NpyWriter:
    """Write a ``.npy`` file of known final shape sequentially, chunk by chunk (bounded memory).

    The header is written first for the full shape ``(n, *tail)``; then ``write`` appends rows.
    ``close`` checks that exactly ``n`` rows arrived. ``np.load(path, mmap_mode="r")`` reads it back.
    """

    def __init__(self, path: str | os.PathLike, n: int, tail: tuple[int, ...], dtype: Any):
        self.path = os.fspath(path)
        self.n = int(n)
        self.tail = tuple(int(t) for t in tail)
        self.dtype = np.dtype(dtype)
        self.rows = 0
        self._f = open(self.path, "wb")  # closed in close()
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False}
        header["shape"] = (self.n, *self.tail)
        np.lib.format.write_array_header_1_0(self._f, header)

    def write(self, rows: np.ndarray) -> None:
        rows = np.ascontiguousarray(rows, dtype=self.dtype)
        if rows.shape[1:] != self.tail:
            raise ValueError(f"NpyWriter({self.path}): row shape {rows.shape[1:]} != {self.tail}")
        if self.rows + rows.shape[0] > self.n:
            raise ValueError(f"NpyWriter({self.path}): more than {self.n} rows written")
        self._f.write(rows.tobytes())
        self.rows += rows.shape[0]

    def close(self) -> None:
        self._f.close()
        if self.rows != self.n:
            raise ValueError(f"NpyWriter({self.path}): {self.rows} rows written, expected {self.n}")


def _identity(op: str, dtype: Any) -> Any:
    dtype = np.dtype(dtype)
    if op == "sum" or op.startswith("argmin:"):
        return 0
    if np.issubdtype(dtype, np.floating):
        return np.inf if op == "min" else -np.inf
    if dtype == np.bool_:
        return op == "min"
    info = np.iinfo(dtype)
    return info.max if op == "min" else info.min


def _combine(op: str, a: jax.Array, b: jax.Array) -> jax.Array:
    if op == "sum":
        return a + b
    if op == "min":
        return jnp.minimum(a, b)
    return jnp.maximum(a, b)


def _to_host(x: jax.Array) -> np.ndarray:
    """Copy a (possibly multi-process) array to this host."""
    if x.is_fully_addressable:
        return np.asarray(x)
    if x.is_fully_replicated:
        return np.asarray(x.addressable_data(0))
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def _round_chunk(chunk: int, mesh: Mesh | None) -> int:
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    if mesh is None:
        return chunk
    k = mesh.devices.size
    return int(math.ceil(chunk / k) * k)


_STEP_CACHE: OrderedDict = OrderedDict()
_STEP_CACHE_SIZE = 32


def _compiled_step(fn, chunk: int, mesh, reductions: tuple, per_names: tuple):
    """The jitted chunk step for ``fn`` (LRU-cached so repeated runs reuse the compilation)."""
    key = (fn, chunk, mesh, reductions, per_names)
    if key in _STEP_CACHE:
        _STEP_CACHE.move_to_end(key)
        return _STEP_CACHE[key]
    red = dict(reductions)
    idx_sharding = None if mesh is None else NamedSharding(mesh, P(BATCH_AXIS))

    def step(acc, start, n_total, args):
        idx = start + jnp.arange(chunk, dtype=jnp.int32)
        if idx_sharding is not None:
            idx = jax.lax.with_sharding_constraint(idx, idx_sharding)
        valid = idx < n_total
        per_config, partial = fn(idx, valid, *args)
        new_acc = {}
        for k in acc:
            op = red[k]
            if op.startswith("argmin:"):
                # Take the companion of the chunk whose minimum is strictly smaller (first wins ties).
                key = op.split(":", 1)[1]
                new_acc[k] = jnp.where(partial[key] < acc[key], partial[k], acc[k])
            else:
                new_acc[k] = _combine(op, acc[k], partial[k])
        return new_acc, per_config

    if mesh is None:
        jstep = jax.jit(step)
    else:
        rep, bat = NamedSharding(mesh, P()), NamedSharding(mesh, P(BATCH_AXIS))
        out_sh = ({k: rep for k, _ in reductions}, {k: bat for k in per_names})
        jstep = jax.jit(step, out_shardings=out_sh)
    _STEP_CACHE[key] = jstep
    if len(_STEP_CACHE) > _STEP_CACHE_SIZE:
        _STEP_CACHE.popitem(last=False)
    return jstep


def map_chunks(
    fn: ChunkFn,
    n: int,
    *,
    args: tuple = (),
    chunk: int = 65536,
    reductions: Mapping[str, str] | None = None,
    mesh: Mesh | None = None,
    out_dir: str | os.PathLike | None = None,
    keep: bool = True,
    progress: bool = False,
    desc: str = "configs",
) -> ChunkResult:
    """Run ``fn`` over indices ``0 .. n-1`` in fixed-size jitted chunks.

    Args:
      fn: ``fn(idx, valid, *args) -> (per_config, partial)``; ``idx`` ``(chunk,)`` int32 global
        indices (padded lanes run past ``n``), ``valid`` ``(chunk,)`` bool. Pure JAX, traced once.
        ``per_config`` arrays lead with the chunk axis; ``partial`` arrays are reduced over the
        chunk with padded lanes neutralised.
      args: a pytree passed to ``fn`` as traced arguments (static leafless pytrees such as a
        Robot stay static). The compiled step is cached per ``(fn, chunk, mesh, reductions)``, so
        a module-level ``fn`` with its parameters in ``args`` compiles once for many calls.
      n: number of configurations, 1 .. 2**31 - 1.
      chunk: configurations per compiled call (memory bound); rounded up to a multiple of the mesh
        size; for small ``n`` it shrinks to ``n`` (rounded the same way).
      reductions: ``partial`` name -> ``"sum" | "min" | "max" | "argmin:<key>"``; every partial
        needs one. ``"argmin:<key>"`` keeps the value from the chunk where partial ``<key>``
        (reduced by ``"min"``, same shape) was smallest, e.g. the index of the minimum.
      mesh: a :func:`batch_mesh` to shard each chunk over; None = default device.
      out_dir: if given, every per-config output ``name`` streams to ``out_dir/name.npy`` (written by
        process 0 only) and is returned as a read-only memmap; nothing of size ``n`` is held.
      keep: if False (and no ``out_dir``), per-config outputs are discarded (reductions only).
      progress: show a tqdm bar with configurations per second.
      desc: the bar's label.

    Returns:
      :class:`ChunkResult`.
    """
    n = int(n)
    if not 1 <= n <= MAX_CONFIGS:
        raise ValueError(f"n must be in 1 .. {MAX_CONFIGS}, got {n}")
    reductions = dict(reductions or {})
    for name, op in reductions.items():
        if op.startswith("argmin:"):
            key = op.split(":", 1)[1]
            if reductions.get(key) != "min":
                raise ValueError(f"reduction for {name!r}: {op!r} needs {key!r} reduced by 'min'")
        elif op not in _REDUCTIONS:
            raise ValueError(f"reduction for {name!r} must be one of {_REDUCTIONS}, got {op!r}")
    chunk = _round_chunk(min(int(chunk), n), mesh)

    # Shapes of the outputs, without running anything.
    args = tuple(args)
    probe = jax.eval_shape(
        fn,
        jax.ShapeDtypeStruct((chunk,), jnp.int32),
        jax.ShapeDtypeStruct((chunk,), jnp.bool_),
        *args,
    )
    per_shapes, partial_shapes = probe
    missing = set(partial_shapes) - set(reductions)
    if missing:
        raise ValueError(f"map_chunks: no reduction given for partial output(s) {sorted(missing)}")
    extra = set(reductions) - set(partial_shapes)
    if extra:
        raise ValueError(
            f"map_chunks: reduction given for unknown partial output(s) {sorted(extra)}"
        )
    for k, s in per_shapes.items():
        if s.shape[:1] != (chunk,):
            raise ValueError(
                f"map_chunks: per-config output {k!r} has shape {s.shape}, not (chunk, ...)"
            )
    acc = {
        k: jnp.full(s.shape, _identity(reductions.get(k, "sum"), s.dtype), s.dtype)
        for k, s in partial_shapes.items()
    }
    if mesh is not None:
        acc = jax.device_put(acc, NamedSharding(mesh, P()))
    jstep = _compiled_step(fn, chunk, mesh, tuple(sorted(reductions.items())), tuple(per_shapes))

    streaming = out_dir is not None
    write_here = streaming and jax.process_index() == 0
    writers: dict[str, NpyWriter] = {}
    buffers: dict[str, np.ndarray] = {}
    if write_here:
        os.makedirs(out_dir, exist_ok=True)
        for k, s in per_shapes.items():
            writers[k] = NpyWriter(os.path.join(out_dir, f"{k}.npy"), n, s.shape[1:], s.dtype)
    elif keep and not streaming:
        for k, s in per_shapes.items():
            buffers[k] = np.empty((n, *s.shape[1:]), s.dtype)

    def drain(start: int, outs: dict[str, jax.Array]) -> None:
        m = min(chunk, n - start)
        for k, v in outs.items():
            if k in writers:
                writers[k].write(_to_host(v)[:m])
            elif k in buffers:
                buffers[k][start : start + m] = _to_host(v)[:m]

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n, unit="cfg", unit_scale=True, desc=desc, smoothing=0.1)
    need_per_config = bool(writers or buffers)
    t0 = time.perf_counter()
    pending: tuple[int, dict[str, jax.Array]] | None = None
    n_arr = jnp.int32(n)
    try:
        for start in range(0, n, chunk):
            new_acc, per_config = jstep(acc, jnp.int32(start), n_arr, args)
            # One chunk in flight: wait for the previous one while this one runs.
            if pending is not None:
                if need_per_config:
                    drain(*pending)
                else:
                    jax.block_until_ready(acc)
                if bar is not None:
                    bar.update(min(chunk, n - pending[0]))
            acc = new_acc
            pending = (start, per_config if need_per_config else {})
        if pending is not None:
            if need_per_config:
                drain(*pending)
            jax.block_until_ready(acc)
            if bar is not None:
                bar.update(min(chunk, n - pending[0]))
    finally:
        if bar is not None:
            bar.close()
        for w in writers.values():
            w._f.close()
    for w in writers.values():
        w.close()
    seconds = time.perf_counter() - t0

    reduced = {k: _to_host(v) for k, v in acc.items()}
    if streaming:
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils

            multihost_utils.sync_global_devices("jaxcollide.map_chunks: files written")
        per = {k: np.load(os.path.join(out_dir, f"{k}.npy"), mmap_mode="r") for k in per_shapes}
    else:
        per = buffers
    return ChunkResult(per, reduced, n, seconds)
