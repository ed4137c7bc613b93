"""Atomic file writes: write a sibling temporary file, flush, fsync, rename over the target."""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from pathlib import Path


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old file or the whole new one."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _named(e: OSError, path) -> OSError:
    """The error ``e`` told about ``path`` (not the temporary file it happened on)."""
    msg = f"cannot write {path}: {e.strerror or e}"
    return OSError(e.errno, msg) if e.errno is not None else OSError(msg)


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (same-directory temporary file, then ``os.replace``).

    The folder is created if missing; the file gets the mode a plain ``open`` would give it
    (0666 less the umask). An error names ``path``, never the temporary file.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _named(e, path) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
            os.fchmod(f.fileno(), 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError):
            raise _named(e, path) from None
        raise


def angle_table_csv(times, joints, angles_rad) -> str:
    """The joint-angle table as CSV text: ``time_s,<joint>_deg,...``, angles converted to degrees.

    ``times`` (s) has shape (T,), ``angles_rad`` shape (T, joints); six decimals.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time_s"] + [f"{j}_deg" for j in joints])
    for ti, row in zip(times, angles_rad):
        w.writerow([f"{float(ti):.6f}"] + [f"{math.degrees(float(v)):.6f}" for v in row])
    return buf.getvalue()


def finite_json(obj):
    """``obj`` with every non-finite float replaced by ``None``, so ``json.dumps`` writes standard JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    return obj


def read_toml(path, what: str) -> tuple[dict, str]:
    """A TOML file's table and its label (``"<what> <path>"``, for messages); ``ValueError`` in
    one line for a file that cannot be read, is not text, or is not valid TOML."""
    from pathlib import Path

    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib

    p = Path(path)
    where = f"{what} {p}"
    try:
        return tomllib.loads(p.read_text(encoding="utf-8")), where
    except OSError as e:
        raise ValueError(f"{where}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not a text file (TOML expected)") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{where}: not valid TOML: {e}") from None
