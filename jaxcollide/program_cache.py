"""Compiled programs of the public checks kept on disk, so that a later process skips tracing,
lowering and the compilation cache's lookup (RESULTS.md, "Robots: URDF arms": the first call).

JAX's persistent compilation cache (:mod:`jaxcollide.xla`) is keyed on the lowered program, so a
process still traces and lowers a check before it can load it: about as long as the load itself
for a URDF arm. :func:`run` keys the executable on what the program is made from instead (the
robot's data, the argument shapes and dtypes, the library's source, jax/jaxlib, the backend, the
CPU and the XLA flags) and loads it with ``jax.experimental.serialize_executable``: the same
executable, so the same values.

Used for concrete arguments when the compilation cache is on (not with ``JAXCOLLIDE_NO_CACHE``,
nor with ``jax_enable_compilation_cache`` off or no cache directory); the files sit beside the
compilation cache, in its directory with ``-programs`` appended. A file that is unreadable,
truncated, altered or made for another program, or that loads but fails to run, is ignored: the
call traces and compiles as without it, and the file is replaced by the program compiled, or
removed where JAX's compilation cache answered (such an executable does not serialise whole, so
it is never written: with the compilation cache kept and this directory deleted, those programs
come from JAX's cache from then on). The directory holds at most :data:`MAX_BYTES`: each write
removes the least recently used files beyond it (:func:`prune`).
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
import pickle
import platform
import tempfile
import threading
import time
import weakref
from pathlib import Path

import jax
import numpy as np

from jaxcollide.xla import concrete, forward_jit

MAGIC = b"jaxcollide-program-1\n"

# The most the program directory holds, in bytes: after each write the least recently used files
# (by modification time, which a load refreshes) are removed until the rest fit. A new library
# version, robot or batch shape writes new files and leaves the old ones unused.
MAX_BYTES = 1 << 30
# A temporary file older than this (seconds) is the remains of an interrupted write.
_STALE_TMP_S = 3600.0

# Per robot: its fingerprint and the executables this process holds, by call signature.
_LIVE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

# Programs JAX has loaded from its persistent compilation cache in this process. Such an executable
# does not serialise whole (a process that loads the file fails on its first call with "Function
# ... not found"), so :func:`run` keeps only programs it compiled itself.
_JAX_CACHE_HITS = threading.local()  # per thread: .n


def _hits() -> int:
    return getattr(_JAX_CACHE_HITS, "n", 0)


def _on_event(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _JAX_CACHE_HITS.n = _hits() + 1


jax.monitoring.register_event_listener(_on_event)


class Unkeyable(TypeError):
    """A robot holds something :func:`fingerprint` cannot digest (its program is not kept)."""


def programs_dir() -> Path | None:
    """Where :func:`run` keeps executables: the compilation cache's directory with ``-programs``
    appended (``~/.cache/jaxcollide/xla-programs`` by default); None when the compilation cache
    is off, ``JAXCOLLIDE_NO_CACHE`` is set, or the cache directory is not a local one."""
    return _programs_dir(
        bool(os.environ.get("JAXCOLLIDE_NO_CACHE")),
        bool(jax.config.jax_enable_compilation_cache),
        jax.config.jax_compilation_cache_dir,
    )


@functools.lru_cache(maxsize=8)
def _programs_dir(off: bool, enabled: bool, cache_dir) -> Path | None:
    if off or not enabled or not cache_dir or "://" in str(cache_dir):
        return None
    d = Path(cache_dir)
    return d.with_name(d.name + "-programs")


def _digest(h, x, seen: set) -> None:
    if x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
        h.update(f"{type(x).__name__}:{x!r};".encode())
        return
    if isinstance(x, np.generic):
        h.update(f"{x.dtype.str}:{x.item()!r};".encode())
        return
    if isinstance(x, np.ndarray):
        if x.dtype.hasobject:
            h.update(f"objects{x.shape};".encode())
            for v in x.ravel():
                _digest(h, v, seen)
            return
        h.update(f"array{x.dtype.str}{x.shape};".encode())
        h.update(np.ascontiguousarray(x).tobytes())
        return
    if id(x) in seen:  # a shared (or cyclic) reference: its content is digested once
        h.update(b"seen;")
        return
    seen.add(id(x))
    if isinstance(x, (list, tuple, frozenset, set)):
        items = sorted(x, key=repr) if isinstance(x, (set, frozenset)) else x
        h.update(f"{type(x).__name__}{len(x)}(".encode())
        for v in items:
            _digest(h, v, seen)
        h.update(b")")
        return
    if hasattr(x, "keys") and hasattr(x, "items"):  # dict, MappingProxyType
        h.update(f"map{len(x)}(".encode())
        for k, v in x.items():
            _digest(h, k, seen)
            _digest(h, v, seen)
        h.update(b")")
        return
    if callable(x) or not hasattr(x, "__dict__"):
        raise Unkeyable(f"cannot fingerprint a {type(x).__qualname__}")
    h.update(f"{type(x).__module__}.{type(x).__qualname__}(".encode())
    for k, v in vars(x).items():
        h.update(f"{k}=".encode())
        _digest(h, v, seen)
    h.update(b")")


def fingerprint(robot) -> str:
    """A digest of everything ``robot`` holds (arrays, names, numbers, nested objects): two robots
    built from the same data have the same one. Raises :class:`Unkeyable` for content it cannot
    digest (a function, an object without attributes)."""
    h = hashlib.sha256()
    _digest(h, robot, set())
    return h.hexdigest()


@functools.cache
def _source_digest() -> str:
    """The library's source (every ``.py`` file of the package), jax, jaxlib and the machine."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    import jaxlib

    backend = jax.devices()[0].client
    h.update(
        repr(
            (
                jax.__version__,
                jaxlib.__version__,
                backend.platform,
                backend.platform_version,
                jax.devices()[0].device_kind,
                platform.machine(),
                _cpu_identity(),
                os.environ.get("XLA_FLAGS", ""),
                os.environ.get("JAXCOLLIDE_KEEP_XLA_FLAGS", ""),
            )
        ).encode()
    )
    return h.hexdigest()


def _cpu_identity() -> str:
    """The host CPU's model and feature flags (an XLA CPU executable is compiled for them)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor()
    keep = [ln for ln in text.splitlines() if ln.startswith(("model name", "flags"))]
    return "\n".join(dict.fromkeys(keep))


def _aval(x) -> tuple:
    if isinstance(x, (jax.Array, np.ndarray)):
        return (x.shape, x.dtype, bool(getattr(x, "weak_type", False)))
    a = jax.typeof(x)
    return (tuple(a.shape), a.dtype, bool(getattr(a, "weak_type", False)))


def _signature(jitted, args) -> tuple:
    """What, beside the robot and the source, a compiled program depends on: the function (and
    its compiler options), the arguments' tree, shapes, dtypes and weak types, and the JAX
    settings that change a trace. Cheap: every concrete call computes it."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    return (
        jitted,
        tree,
        tuple([_aval(x) for x in leaves]),
        bool(jax.config.jax_enable_x64),
        str(jax.config.jax_default_matmul_precision),
    )


def _key(robot_fp: str, sig: tuple) -> tuple[str, str]:
    """The file name (a digest) and the full text of the key of a program."""
    jitted, tree, avals, *settings = sig
    fn = getattr(jitted, "__wrapped__", jitted)
    name = (f"{fn.__module__}.{fn.__qualname__}", jitted is forward_jit(fn))
    avals = [(tuple(shape), str(np.dtype(dtype)), weak) for shape, dtype, weak in avals]
    text = repr((robot_fp, _source_digest(), name, str(tree), avals, settings))
    return hashlib.sha256(text.encode()).hexdigest(), text


def _read(path: Path, text: str):
    """``(payload, out_tree)`` of the file at ``path`` if it is whole and made for ``text``."""
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    head = len(MAGIC) + 32
    if len(blob) < head or not blob.startswith(MAGIC):
        return None
    body = blob[head:]
    if hashlib.sha256(body).digest() != blob[len(MAGIC) : head]:
        return None  # truncated or altered
    try:
        stored, payload, out_tree = pickle.loads(body)
    except Exception:  # (a file of another version: any unpickling error)
        return None
    return (payload, out_tree) if stored == text else None


def _write(path: Path, text: str, compiled) -> None:
    from jax.experimental import serialize_executable

    try:
        payload, _, out_tree = serialize_executable.serialize(compiled)
        with io.BytesIO() as f:
            pickle.dump((text, payload, out_tree), f, protocol=pickle.HIGHEST_PROTOCOL)
            body = f.getvalue()
    except Exception:  # (a backend or program that cannot be serialised: not kept)
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp", delete=False) as f:
            tmp = f.name
            f.write(MAGIC + hashlib.sha256(body).digest() + body)
        os.replace(tmp, path)  # atomic: a reader sees the whole file or none
    except OSError:  # an unwritable directory: the program is simply not kept
        if tmp is not None:
            _unlink(Path(tmp))
        return
    prune(path.parent, MAX_BYTES, keep=path)


def prune(d: Path, max_bytes: int, keep: Path | None = None) -> list[Path]:
    """Remove the least recently used programs of directory ``d`` (oldest modification time
    first) until the others total at most ``max_bytes``, and temporary files left by interrupted
    writes; ``keep`` (the file just written) stays whatever its size. Returns what was removed.
    Files another process removes meanwhile are skipped."""
    now = time.time()
    files, removed = [], []
    try:
        entries = list(d.iterdir())
    except OSError:  # (gone, or unreadable: nothing to prune)
        return removed
    for f in entries:
        try:
            st = f.stat()
        except OSError:
            continue
        if f.suffix == ".bin":
            files.append((st.st_mtime, st.st_size, f))
        elif f.suffix == ".tmp" and now - st.st_mtime > _STALE_TMP_S and _unlink(f):
            removed.append(f)
    total = sum(size for _, size, _ in files)
    for _, size, f in sorted(files, key=lambda x: x[0]):
        if total <= max_bytes:
            break
        if f != keep and _unlink(f):
            total -= size
            removed.append(f)
    return removed


def _unlink(f: Path) -> bool:
    try:
        f.unlink()
    except OSError:
        return False
    return True


def _load(path: Path, text: str, robot, args):
    from jax.experimental import serialize_executable

    found = _read(path, text)
    if found is None:
        return None
    payload, out_tree = found
    in_tree = jax.tree_util.tree_structure(((robot, *args), {}))
    try:
        compiled = serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # (stale for this jaxlib or machine: compiled afresh)
        return None
    try:
        os.utime(path)  # used now: the last to be pruned
    except OSError:
        pass
    return compiled


def _entry(jitted, robot, args):
    """``(directory, live, signature)`` of a call :func:`run` keeps, or None where it calls
    ``jitted`` itself (no program directory, traced arguments, a robot without fingerprint)."""
    d = programs_dir()
    if d is None or not concrete(args):
        return None
    live = _LIVE.get(robot)
    if live is None:
        try:
            live = {"fingerprint": fingerprint(robot)}
        except Unkeyable:
            live = {"fingerprint": None}
        _LIVE[robot] = live
    if live["fingerprint"] is None:
        return None
    return d, live, _signature(jitted, args)


def _find(entry, robot, args):
    """``(compiled, loaded, path, text)``: the executable from this process's memory, else from
    its file (``loaded``), else None; with the file's path and its key text (both None for one
    found in memory: the key is computed only on a miss)."""
    d, live, sig = entry
    compiled = live.get(sig)
    if compiled is not None:
        return compiled, False, None, None
    key, text = _key(live["fingerprint"], sig)
    path = d / f"{key}.bin"
    compiled = _load(path, text, robot, args)
    return compiled, compiled is not None, path, text


def _compile(lowered, path: Path, text: str):
    """Compile ``lowered`` and write it to ``path``, unless JAX's compilation cache answered (then
    a file there is of no use: removed where it can be). Thread-safe: the hits are counted per
    thread (JAX reports them on the thread that compiles)."""
    hits = _hits()
    compiled = lowered.compile()
    if _hits() == hits:  # compiled here, not loaded from JAX's cache: kept
        _write(path, text, compiled)
    else:  # a file that was there is of no use (a read-only directory keeps it)
        _unlink(path)
    return compiled


def _call(entry, compiled, path, text, loaded: bool, jitted, robot, args):
    """``compiled(robot, *args)``, the executable kept in memory. A ``loaded`` one (from its
    file) that fails to run is removed and the program compiled afresh."""
    _, live, sig = entry
    try:
        out = compiled(robot, *args)
    except jax.errors.JaxRuntimeError:  # a file that loads but does not run: compiled afresh
        if not loaded:
            raise
        _unlink(path)
        compiled = _compile(jitted.trace(robot, *args).lower(), path, text)
        out = compiled(robot, *args)
    live[sig] = compiled
    return out


def run(jitted, robot, *args):
    """``jitted(robot, *args)``: with concrete ``args`` and a program directory
    (:func:`programs_dir`), the executable comes from this process's memory, else from the file
    an earlier process left, else it is compiled (as ``jitted`` would) and written there.
    ``jitted`` is a ``jax.jit`` of a function whose first argument is the (static) robot."""
    entry = _entry(jitted, robot, args)
    if entry is None:
        return jitted(robot, *args)
    compiled, loaded, path, text = _find(entry, robot, args)
    if compiled is None:
        compiled = _compile(jitted.trace(robot, *args).lower(), path, text)
    return _call(entry, compiled, path, text, loaded, jitted, robot, args)


def run_chain(first, second, robot, *args):
    """``(out, second(robot, *args, *out))`` with ``out = first(robot, *args)``: two programs
    where one would do, as :func:`run` runs each. Where both must be compiled, the first
    compiles on a worker thread while this one traces and compiles the second (XLA releases
    the GIL while it compiles; its result shapes come from the first's lowering): two programs
    compile in much less time than the one program of both (RESULTS.md, "Robots: URDF arms":
    the first call of ``min_distance_and_grad``)."""
    e1 = _entry(first, robot, args)
    if e1 is None:
        out = first(robot, *args)
        return out, second(robot, *args, *out)
    c1, loaded1, path1, text1 = _find(e1, robot, args)
    worker = None
    if c1 is None:
        lowered = first.trace(robot, *args).lower()
        info = lowered.out_info
        box = {}

        def work():
            try:
                box["compiled"] = _compile(lowered, path1, text1)
            except BaseException as err:  # raised again on the calling thread
                box["error"] = err

        worker = threading.Thread(target=work, name="jaxcollide-compile", daemon=True)
        worker.start()
    else:
        info = c1.out_info
    try:
        shapes = [
            jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=getattr(x, "weak_type", False))
            for x in jax.tree_util.tree_leaves(info)
        ]
        later = (*args, *jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(info), shapes))
        e2 = _entry(second, robot, later)
        c2, loaded2, path2, text2 = _find(e2, robot, later)
        if c2 is None:
            c2 = _compile(second.trace(robot, *later).lower(), path2, text2)
    finally:
        if worker is not None:
            worker.join()
    if worker is not None:
        if "error" in box:
            raise box["error"]
        c1 = box["compiled"]
    out = _call(e1, c1, path1, text1, loaded1, first, robot, args)
    return out, _call(e2, c2, path2, text2, loaded2, second, robot, (*args, *out))
