"""The persistent XLA compilation cache that the CLI turns on.

A compiled sweep or gait kernel is written to a user cache directory, so the next run of the
same command skips most of its compile time (``experiments/bench.py`` measures
``compile_s_first`` against ``compile_s_cached``). The directory is

* ``$DIFFGAIT_CACHE_DIR`` if set (``off``, ``none``, ``0`` or empty disable the cache),
* else ``$XDG_CACHE_HOME/diffgait/jax``, else ``~/.cache/diffgait/jax``.

Its ``exported/`` subfolder keeps the programs ``diffgait._aot`` traced once (the fit, the
optimiser's loop): deleting the folder only makes the next run trace and compile again.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir", "enable_compilation_cache"]

_OFF = ("", "0", "off", "none", "false", "no")
MIN_COMPILE_TIME_S = 0.1
"""Compilations faster than this are not written (eager one-op kernels would swamp the cache)."""


def cache_dir() -> Path | None:
    """The cache directory the environment asks for, or ``None`` when it is switched off."""
    env = os.environ.get("DIFFGAIT_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "diffgait" / "jax"


def enable_compilation_cache(path=None) -> Path | None:
    """Point JAX's persistent compilation cache at ``path`` (default ``cache_dir()``).

    Call before the first compilation of the process. Returns the directory used, or ``None``
    when the cache is off or the directory cannot be created (the run goes on uncached).
    """
    import jax

    path = cache_dir() if path is None else Path(path)
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    return path
