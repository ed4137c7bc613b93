"""Traced once per machine: a disk cache of exported (traced and lowered) programs.

JAX's persistent compilation cache (``diffgait._cache``) saves the XLA compile of a kernel,
but every process still traces and lowers it in Python first, and for the optimiser's loop or
the fit's vmapped Adam-then-L-BFGS that is most of a command's time. ``call`` serialises the
program with ``jax.export`` the first time and, in later processes, deserialises it and calls
it, skipping the trace; XLA's cache then supplies the compile.

The key of a program is its ``name``, the caller's ``static`` description of everything the
trace closes over (settings, a robot's fingerprint), the inputs' tree structure, shapes and
dtypes, the JAX version, the x64 flag, the backend, and a hash of diffgait's own source: any
change to the code gives a new key, so a stale program is never called. Anything that goes
wrong with the cache (none configured, unreadable, a program that does not deserialise) falls
back to the plain call: the cache changes how fast a result comes, never the result.
"""

from __future__ import annotations

import functools
import hashlib
import pickle
from pathlib import Path

import jax

from diffgait import _cache
from diffgait._io import atomic_write_bytes

__all__ = ["call", "source_hash"]

_FORMAT = 1


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 of every ``.py`` file of the diffgait package (names and contents)."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _folder() -> Path | None:
    """``exported/`` inside the compilation cache's folder (``diffgait._cache``; off when it is off)."""
    base = _cache.cache_dir()
    return None if base is None else base / "exported"


def _key(name: str, static: str, treedef, leaves) -> str:
    avals = [(tuple(jax.numpy.shape(x)), str(jax.numpy.result_type(x)), bool(getattr(x, "weak_type", False)))
             for x in leaves]
    parts = (_FORMAT, name, static, str(treedef), avals, jax.__version__, bool(jax.config.jax_enable_x64),
             str(jax.config.jax_numpy_dtype_promotion), jax.default_backend(), source_hash())
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]


_loaded: dict[str, tuple] = {}  # key -> (exported, output treedef), for repeated calls in one process


def call(name: str, fn, args: tuple, *, static: str):
    """``fn(*args)``, from a program exported by an earlier process where there is one.

    ``fn`` must be a pure function of the array pytrees ``args`` once ``static`` is fixed:
    ``static`` describes, as text, everything else the trace depends on (two calls with equal
    ``static`` and equal input shapes must trace to the same program).
    """
    from jax import export

    leaves, treedef = jax.tree_util.tree_flatten(args)
    folder = _folder()
    if folder is None:
        return fn(*args)
    key = _key(name, static, treedef, leaves)
    if key not in _loaded:
        path = folder / f"{name}-{key}.bin"
        try:
            blob = pickle.loads(path.read_bytes())
            _loaded[key] = (export.deserialize(bytearray(blob["program"])), blob["out_tree"])
        except Exception:  # absent, unreadable or from another layout: trace it now
            out_tree = []

            def flat(*xs):
                out = fn(*jax.tree_util.tree_unflatten(treedef, xs))
                flat_out, tree = jax.tree_util.tree_flatten(out)
                out_tree.append(tree)
                return flat_out

            try:
                exported = export.export(jax.jit(flat))(*leaves)
                blob = {"program": bytes(exported.serialize()), "out_tree": out_tree[0]}
            except Exception:  # a program jax.export cannot serialise: call it as it is
                return fn(*args)
            try:
                folder.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(path, pickle.dumps(blob), record=False)
            except OSError:
                pass  # a read-only cache: this process still uses the program it traced
            _loaded[key] = (exported, blob["out_tree"])
    exported, out_tree = _loaded[key]
    # committed to one device, as its own outputs are: a loop that feeds them back compiles once
    leaves = jax.device_put(leaves, jax.local_devices()[0])
    return jax.tree_util.tree_unflatten(out_tree, exported.call(*leaves))
