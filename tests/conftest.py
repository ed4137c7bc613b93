"""Test configuration: float64 and strict dtype promotion, so precision slips fail loudly; one
persistent compilation cache for the whole run, shared by the test processes (pytest-xdist
workers) and every command the tests start in a subprocess, so a kernel compiled once is not
compiled again; the ``slow`` marker for the long end-to-end runs (README: Tests); no heartbeat
lines from long runs (their number follows the machine's speed; the tests of the heartbeat
shrink its interval themselves)."""

import math
import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

# Inherited by the subprocesses the tests start (the CLI reads it) and used here in process.
os.environ.setdefault("DIFFGAIT_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax"))

from diffgait._cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

from hypothesis import settings  # noqa: E402

settings.register_profile("ci", max_examples=40, deadline=None, derandomize=True)
settings.load_profile("ci")


@pytest.fixture(autouse=True)
def _no_heartbeat(monkeypatch):
    """``diffgait._progress``'s heartbeat off: a test that counts a command's lines on stderr
    counts the same on a slow machine as on a fast one."""
    from diffgait import _progress

    monkeypatch.setattr(_progress, "HEARTBEAT_S", math.inf)
