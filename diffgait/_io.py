"""Files in and out: atomic writes (a sibling temporary file, flush, fsync, rename over the target)
and the one reader of input files (``read_input``: a regular file of a stated size, checked before
a byte is read)."""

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


WRITTEN: list[str] = []
"""Every file ``atomic_write_bytes`` has written in this process, in order (a cache's own writes
aside): what an interrupted command says it wrote."""


def atomic_write_bytes(path, data: bytes, *, record: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (same-directory temporary file, then ``os.replace``).

    The folder is created if missing; the file gets the mode a plain ``open`` would give it
    (0666 less the umask). An error names ``path``, never the temporary file. After Ctrl-C
    (``diffgait._interrupt.requested``) nothing is written: ``KeyboardInterrupt`` instead, before
    the folder is made and again before the file is replaced. ``record``: list it in ``WRITTEN``
    (a cache's writes are not).
    """
    from diffgait import _interrupt

    _interrupt.check()
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _named(e, path) from None
    _interrupt.TEMPORARIES.add(tmp)  # removed if Ctrl-C has to end the process mid-write
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
            os.fchmod(f.fileno(), 0o666 & ~_umask())
        _interrupt.check()
        os.replace(tmp, path)
        if record:
            WRITTEN.append(str(path))
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError):
            raise _named(e, path) from None
        raise
    finally:
        _interrupt.TEMPORARIES.discard(tmp)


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


def _too_big(limit: int) -> str:
    return f"{limit >> 20} MiB" if limit >= 4 << 20 else f"{limit >> 10} KiB"


def _check_info(info, p, what: str, limit: int, kind: str) -> None:
    import stat

    if stat.S_ISDIR(info.st_mode):
        raise ValueError(f"{what} {p} is a folder; give a {kind}")
    if not stat.S_ISREG(info.st_mode):
        raise ValueError(f"{what} {p} is not a regular file (a device, pipe or socket); give a {kind}")
    if info.st_size > limit:
        raise ValueError(f"{what} {p} is larger than {_too_big(limit)}; a {kind} is far smaller (docs/limits.md)")


def check_input(path, what: str, *, limit: int | None = None, kind: str = "TOML file") -> None:
    """Refuse, by ``os.stat`` alone (nothing is opened), an input ``path`` that is missing, a folder,
    not a regular file (a device such as ``/dev/zero``, a named pipe, a socket) or larger than
    ``limit`` bytes (default ``_bounds.MAX_TOML_BYTES``): ``ValueError`` in one line naming ``what``
    and ``kind``. For readers that open the file themselves (NumPy, HDF5); ``read_input`` checks so too."""
    from diffgait import _bounds

    limit = _bounds.MAX_TOML_BYTES if limit is None else limit
    p = Path(path)
    if not str(path).strip():
        raise ValueError(f"{what}: the file name is empty; give a {kind}")
    try:
        info = os.stat(p)
    except OSError as e:
        raise ValueError(f"{what} {p}: {e.strerror or e}") from None
    _check_info(info, p, what, limit, kind)


def read_input(path, what: str, *, limit: int | None = None, kind: str = "TOML file") -> bytes:
    """The bytes of the input file ``path``, at most ``limit`` (default ``_bounds.MAX_TOML_BYTES``);
    ``ValueError`` in one line, before a byte is read, for anything else.

    ``check_input`` first: a folder, a device (``/dev/zero``), a named pipe or a socket is refused
    by its type, a file larger than ``limit`` by its size, so nothing hangs or fills the memory.
    The file is then opened without blocking (a pipe put in its place since is not waited on),
    checked again and read to ``limit + 1`` bytes at most. ``what`` names it in messages
    (``"task"``, ``"--map"``), ``kind`` says what was expected (``"TOML file"``, ``"JSON file"``).
    """
    from diffgait import _bounds

    limit = _bounds.MAX_TOML_BYTES if limit is None else limit
    check_input(path, what, limit=limit, kind=kind)
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as e:
        raise ValueError(f"{what} {p}: {e.strerror or e}") from None
    try:
        _check_info(os.fstat(fd), p, what, limit, kind)
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as e:
        raise ValueError(f"{what} {p}: {e.strerror or e}") from None
    finally:
        os.close(fd)
    if size > limit:  # it grew while read
        raise ValueError(f"{what} {p} is larger than {_too_big(limit)}; a {kind} is far smaller (docs/limits.md)")
    return b"".join(chunks)


def read_input_text(path, what: str, *, limit: int | None = None, kind: str = "TOML file") -> str:
    """``read_input`` decoded as UTF-8 (a byte-order mark dropped); ``ValueError`` for bytes that are not text."""
    data = read_input(path, what, limit=limit, kind=kind)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError(f"{what} {Path(path)}: not a text file ({kind} expected)") from None


def read_toml(path, what: str) -> tuple[dict, str]:
    """A TOML file's table and its label (``"<what> <path>"``, for messages), read by ``read_input``;
    ``ValueError`` in one line for a file that cannot be read, is too large or not a regular
    file, is not text, or is not valid TOML."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib

    where = f"{what} {Path(path)}"
    text = read_input_text(path, what)
    try:
        return tomllib.loads(text), where
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{where}: not valid TOML: {e}") from None


def read_json(path, what: str, *, hint: str = "") -> object:
    """A JSON file's value, read by ``read_input`` (at most ``_bounds.MAX_DATA_BYTES``); ``ValueError``
    in one line for a file that cannot be read or is not JSON (``hint``: what writes one)."""
    import json

    from diffgait import _bounds

    text = read_input_text(path, what, limit=_bounds.MAX_DATA_BYTES, kind="JSON file")
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise ValueError(f"{what} {Path(path)}: not a JSON file{hint}") from None
