"""Running a sweep (``diffgait.sweep``'s space and objective): chunked, sharded, resumable, on disk.

* **Chunks and memory.** The chunk size is the largest that keeps one compiled chunk
  (arguments, outputs and XLA temporaries, from ``Compiled.memory_analysis``) inside
  ``max_memory``; a budget too small for one point is a ``ValueError``.
* **Devices.** Each chunk is sharded over the visible devices with a one-axis ``Mesh``
  (``"points"``) and ``NamedSharding``; the numbers do not depend on the device count
  (``tests/test_sweep.py`` runs two host devices in a subprocess). With several processes
  (``jax.distributed``) process ``p`` of ``P`` computes the chunks ``k`` with ``k % P == p`` on
  its own devices and writes its own part files; process 0 assembles after a barrier.
* **Disk.** With ``out`` given, each finished chunk is written atomically to
  ``<out>.parts/chunk_NNNNNN.npz`` next to a ``manifest.json``; ``resume=True`` skips the
  chunks already there (after a kill nothing finished is redone and nothing is lost). At the
  end the parts are joined into ``out`` (npz) and, for at most ``CSV_LIMIT`` points, a CSV
  beside it; then the parts are removed.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
import re
import shutil
import zipfile
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from diffgait import _interrupt
from diffgait._io import atomic_write_bytes, atomic_write_text
from diffgait.sweep import Objective, Space, point_params

__all__ = ["CSV_LIMIT", "SweepResult", "parse_memory", "run_sweep", "load_result", "objective_summary"]

CSV_LIMIT = 10_000
"""Sweeps of at most this many points also get a CSV beside the npz."""

DEFAULT_MAX_CHUNK = 1 << 16
DEFAULT_MEMORY = 1 << 30
DEFAULT_BATCH = 256

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_memory(text) -> int:
    """A memory size in bytes from ``"1GB"``, ``"512MiB"``, ``"2e9"`` (B, KB, MB, GB, KiB, MiB, GiB)."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value, unit = float(text), "b"
    else:
        m = re.fullmatch(rf"\s*({_NUMBER})\s*([kmgt]?i?b?)\s*", str(text), flags=re.IGNORECASE)
        if m is None:
            raise ValueError(f"memory size {text!r} must be a number with an optional unit (B, KB, MB, GB, KiB, MiB, GiB)")
        value, unit = float(m.group(1)), m.group(2).lower()
    unit = unit.rstrip("b") or ""
    scale = {"": 1, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12, "ki": 2**10, "mi": 2**20, "gi": 2**30, "ti": 2**40}
    if unit not in scale:
        raise ValueError(f"memory size {text!r}: unknown unit")
    size = value * scale[unit]
    if not math.isfinite(size) or size <= 0:
        raise ValueError(f"memory size {text!r} must be > 0")
    return int(size)




@dataclasses.dataclass(frozen=True)
class SweepResult:
    """Columns (``index``, each axis in its units, ``harmonics`` when grouped, ``objective``),
    the sweep's description, and the chunk ids this run computed (the others came from disk)."""

    columns: dict
    meta: dict
    computed: tuple[int, ...] = ()

    def best(self, k: int = 5) -> list[dict]:
        """The ``k`` best points (NaN and infinite objectives last), as dicts of column values."""
        obj = self.columns["objective"]
        order = np.argsort(np.where(np.isfinite(obj), -obj, np.inf), kind="stable")[:k]
        return [{c: v[i].item() for c, v in self.columns.items()} for i in order]


def _chunks(space: Space, chunk: int) -> list[tuple[int, int, int]]:
    """``(group, start, stop)`` per chunk, local indices within the group."""
    out = []
    g_size = space.group_size
    for g in range(len(space.groups)):
        for start in range(0, g_size, chunk):
            out.append((g, start, min(start + chunk, g_size)))
    return out


@functools.lru_cache(maxsize=32)
def _chunk_fn(objective: Objective, space: Space, harmonics, chunk: int, devices: tuple, batch: int):
    """Compiled ``indices (chunk,) -> (rows (chunk, n_axes), values (chunk,))``, sharded over ``devices``.

    The compiled function takes ``(indices, seed)``; ``space.seed`` is ignored here (callers
    pass a space with seed 0), so a new seed does not recompile.
    Each device maps over its share in micro-batches of ``batch`` points (``lax.map`` of a
    ``vmap``): the compiled per-point code is the same for every chunk size and device count,
    so the numbers are too (bit for bit), and XLA temporaries scale with ``batch``, not ``chunk``.
    """
    dtype = jnp.result_type(float)
    itype = jnp.result_type(int)
    n_axes = len(space.axes)
    mesh = Mesh(np.asarray(devices, dtype=object), ("points",))
    spec = PartitionSpec("points")
    shard = NamedSharding(mesh, spec)
    if space.random is not None:
        lo = np.asarray([a.low for a in space.axes], dtype=dtype)
        hi = np.asarray([a.high for a in space.axes], dtype=dtype)
        def rows_of(i, seed):
            u = jax.random.uniform(jax.random.fold_in(jax.random.key(seed), i), (n_axes,), dtype=dtype)
            return jnp.asarray(lo) + u * jnp.asarray(hi - lo)
    else:
        sizes = [len(a.values) for a in space.axes]
        strides = [math.prod(sizes[k + 1:]) for k in range(n_axes)]
        table = np.zeros((n_axes, max(sizes, default=1)), dtype=dtype)
        for k, a in enumerate(space.axes):
            table[k, : len(a.values)] = a.values

        def rows_of(i, seed):
            idx = (i // jnp.asarray(strides, itype)) % jnp.asarray(sizes, itype)
            return jnp.asarray(table)[jnp.arange(n_axes), idx]

    def point(i, seed):
        row = rows_of(i, seed)
        value = objective(point_params(space, row, harmonics))
        return row, jnp.asarray(value).astype(dtype)

    def flat(idx, seed):  # this device's share, a multiple of batch, in micro-batches
        rows, values = jax.lax.map(jax.vmap(lambda i: point(i, seed)), idx.reshape(-1, batch))
        return rows.reshape(idx.shape[0], n_axes), values.reshape(idx.shape[0])

    whole = NamedSharding(mesh, PartitionSpec())
    fn = jax.jit(jax.shard_map(flat, mesh=mesh, in_specs=(spec, PartitionSpec()), out_specs=(spec, spec),
                               check_vma=False),
                 in_shardings=(shard, whole), out_shardings=(shard, shard))
    compiled = fn.lower(jax.ShapeDtypeStruct((chunk,), itype, sharding=shard),
                        jax.ShapeDtypeStruct((), itype, sharding=whole)).compile()
    return compiled, shard


def _footprint(compiled) -> int | None:
    try:
        s = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - a backend without memory analysis
        return None
    if s is None:
        return None
    return int(s.argument_size_in_bytes + s.output_size_in_bytes + s.temp_size_in_bytes)


def _round(n: int, k: int) -> int:
    return max(k, (n // k) * k)


def _choose_chunk(objective, space, devices, max_memory, chunk_size, max_chunk, batch) -> int:
    """Points per chunk, a multiple of ``batch`` x devices and at least twice that: ``chunk_size``
    rounded up if given, else the largest within ``max_chunk`` whose compiled footprint fits
    ``max_memory``."""
    space = dataclasses.replace(space, seed=0)  # the seed is a runtime argument
    unit = batch * len(devices)
    smallest = 2 * unit  # two micro-batches per device: XLA inlines a one-trip loop, which changes the code
    h = None if space.harmonics is None else max(space.harmonics)
    group = max(smallest, -(-space.group_size // unit) * unit)
    if chunk_size is not None:
        if int(chunk_size) != chunk_size or chunk_size < 1:
            raise ValueError(f"chunk size {chunk_size} must be a whole number >= 1")
        chunk = min(max(smallest, -(-int(chunk_size) // unit) * unit), group)  # no chunk beyond the points
    else:
        compiled, _ = _chunk_fn(objective, space, h, smallest, devices, batch)
        base = _footprint(compiled)
        _check_fits(base, smallest, max_memory)
        itemsize = jnp.dtype(jnp.result_type(float)).itemsize
        per_point = 2 * (len(space.axes) + 2) * itemsize  # index in; rows and value out, and their stacking
        cap = max_chunk if base is None else smallest + int((max_memory - base) // per_point)
        chunk = max(smallest, min(group, _round(min(cap, max_chunk), unit)))
    while True:
        compiled, _ = _chunk_fn(objective, space, h, chunk, devices, batch)
        size = _footprint(compiled)
        if size is None or size <= max_memory:
            return chunk
        _check_fits(size if chunk <= smallest else None, smallest, max_memory)
        chunk = max(smallest, _round(chunk // 2, unit))


def _check_fits(size, points, max_memory) -> None:
    if size is not None and size > max_memory:
        raise ValueError(
            f"memory budget of {max_memory} bytes is too small: the smallest chunk ({points} points) needs "
            f"{size} bytes, {size / points:.0f} per point; raise --max-memory to at least {size}"
        )


def _columns(space: Space, g: int, start: int, rows: np.ndarray, values: np.ndarray) -> dict:
    n = rows.shape[0]
    cols = {"index": np.arange(start, start + n, dtype=np.int64) + g * space.group_size}
    for k, name in enumerate(space.names):
        cols[name] = np.asarray(rows[:, k], dtype=np.float64)
    if space.harmonics is not None:
        cols["harmonics"] = np.full(n, space.groups[g], dtype=np.int64)
    cols["objective"] = np.asarray(values, dtype=np.float64)
    return cols


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _manifest(space, objective, chunk, n_chunks, dtype, batch) -> dict:
    return {"format": "diffgait-sweep-1", "space": space.describe(), "objective": objective.key,
            "objective_unit": objective.unit, "chunk_size": chunk, "n_chunks": n_chunks, "dtype": str(dtype),
            "batch": batch}


def _same_sweep(a: dict, b: dict) -> bool:
    keys = ("format", "space", "objective", "dtype", "batch")
    return all(a.get(k) == b.get(k) for k in keys)


def run_sweep(space: Space, objective: Objective | Callable, *, out=None, max_memory=DEFAULT_MEMORY,
              chunk_size: int | None = None, max_chunk: int = DEFAULT_MAX_CHUNK, resume: bool = False,
              progress=None, devices=None, process_index: int | None = None,
              process_count: int | None = None, on_chunk: Callable | None = None,
              batch: int = DEFAULT_BATCH) -> SweepResult:
    """Score every point of ``space`` with ``objective``; see the module doc.

    Args:
      space: from ``make_space``.
      objective: an ``Objective`` or any ``f(GaitParams) -> scalar`` (jit- and vmap-able).
      out: npz path; chunks stream to ``<out>.parts/`` and are joined at the end. ``None``:
        in memory only.
      max_memory: bytes (or a string for ``parse_memory``) one compiled chunk may use.
      chunk_size: points per chunk, overriding the memory-based choice (rounded up to a
        multiple of the device count). On ``resume`` the stored chunk size is used.
      resume: keep the finished chunks of the same sweep under ``<out>.parts`` and do the rest.
        Without it, earlier parts are discarded.
      progress: ``progress(done, total)`` in points, after each chunk (``diffgait._progress``: a bar
        or a heartbeat); None (or False): nothing is said.
      devices: the devices to shard over (default ``jax.local_devices()``).
      process_index, process_count: this process's share (default from ``jax.distributed``).
      on_chunk: called as ``on_chunk(chunk_id)`` after each chunk is safely on disk.
      batch: points per micro-batch (the vmap width inside a chunk); part of the sweep's
        identity, since it fixes the compiled per-point code.

    Returns:
      ``SweepResult`` (on a process other than 0 of several: only its own chunks).
    """
    if not isinstance(objective, Objective):
        fn = objective
        objective = Objective(getattr(fn, "__name__", "objective"), fn, "", "user objective",
                              f"callable:{getattr(fn, '__qualname__', 'objective')}")
    max_memory = parse_memory(max_memory)
    devices = tuple(jax.local_devices() if devices is None else devices)
    pi = jax.process_index() if process_index is None else int(process_index)
    pc = jax.process_count() if process_count is None else int(process_count)
    if not 0 <= pi < pc:
        raise ValueError(f"process index {pi} must lie in [0, {pc})")
    dtype = jnp.result_type(float)
    out = None if out is None else Path(out)
    parts = None if out is None else _parts_dir(out)

    lock = None
    if parts is not None and pi == 0:
        lock = _lock(parts)
    try:
        return _run(space, objective, out, parts, resume, chunk_size, max_chunk, max_memory, devices, pi, pc,
                    dtype, batch, progress, on_chunk)
    finally:
        if lock is not None:
            lock.close()
            if parts.is_dir() and not any(f.name != ".lock" for f in parts.iterdir()):
                shutil.rmtree(parts, ignore_errors=True)  # nothing of this run is kept there


def _lock(parts: Path):
    """An exclusive lock on ``parts/.lock`` for the run (``ValueError`` if another run holds it)."""
    import fcntl

    parts.mkdir(parents=True, exist_ok=True)
    f = open(parts / ".lock", "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise ValueError(f"another diffgait sweep is writing {parts.parent / parts.name[: -len('.parts')]} "
                         "(its parts are locked); wait for it to finish or choose another --out") from None
    return f


def _run(space, objective, out, parts, resume, chunk_size, max_chunk, max_memory, devices, pi, pc, dtype, batch,
         progress, on_chunk):
    stored = None
    if out is not None and resume:
        mpath = parts / "manifest.json"
        if mpath.exists():
            try:
                stored = json.loads(mpath.read_text())
            except ValueError:
                raise ValueError(f"{mpath} is not readable (a truncated write?); run without --resume to start over") from None
            probe = _manifest(space, objective, 0, 0, dtype, batch)
            if not _same_sweep(stored, probe):
                raise ValueError(
                    f"{str(parts)!r} holds parts of a different sweep (space, objective or dtype differ); "
                    "run without --resume to start over, or use another --out"
                )
            chunk_size = int(stored["chunk_size"])
        elif out.exists():
            done = load_result(out)
            if _same_sweep(done.meta, _manifest(space, objective, 0, 0, dtype, batch)):
                return done
    chunk = _choose_chunk(objective, space, devices, max_memory, chunk_size, max_chunk, batch)
    plan = _chunks(space, chunk)
    meta = _manifest(space, objective, chunk, len(plan), dtype, batch)
    meta["objective_name"] = objective.name
    if parts is not None:
        if pi == 0 and stored is None:
            if parts.exists():
                for f in parts.glob("chunk_*.npz"):
                    f.unlink()
            parts.mkdir(parents=True, exist_ok=True)
            atomic_write_text(parts / "manifest.json", json.dumps(meta, indent=1) + "\n")
        else:
            parts.mkdir(parents=True, exist_ok=True)
    if pc > 1:  # process 0 has set up the parts directory before anyone writes to it
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("diffgait-sweep-start")

    mine = [k for k in range(len(plan)) if k % pc == pi]
    results: dict[int, dict] = {}
    todo = []
    for k in mine:
        f = None if parts is None else parts / f"chunk_{k:06d}.npz"
        if stored is not None and f.exists():
            try:
                with np.load(f) as z:
                    part = {c: z[c] for c in z.files}
            except (OSError, ValueError, EOFError, zipfile.BadZipFile):
                part = {}  # an unreadable part (a truncated write, a foreign file) is recomputed
            g, start, stop = plan[k]  # so is one that holds other points (written under another plan)
            if np.array_equal(part.get("index"), np.arange(start, stop) + g * space.group_size):
                results[k] = part
                continue
        todo.append(k)

    itype = jnp.result_type(int)

    unseeded = dataclasses.replace(space, seed=0)
    seed = np.asarray(space.seed, dtype=itype)

    def launch(k):
        g, start, stop = plan[k]
        compiled, shard = _chunk_fn(objective, unseeded, space.groups[g], chunk, devices, batch)
        idx = np.minimum(np.arange(start, start + chunk), stop - 1).astype(itype)
        return compiled(jax.device_put(idx, shard), jax.device_put(seed, NamedSharding(shard.mesh, PartitionSpec())))

    computed = []
    done_points = sum(plan[k][2] - plan[k][1] for k in mine if k not in todo)  # kept from an earlier run
    total_points = sum(plan[k][2] - plan[k][1] for k in mine)
    if progress:
        progress(done_points, total_points)
    pending = launch(todo[0]) if todo else None
    for n, k in enumerate(todo):
        current = pending
        pending = launch(todo[n + 1]) if n + 1 < len(todo) else None  # overlap the next chunk
        g, start, stop = plan[k]
        rows, values = (np.asarray(a)[: stop - start] for a in current)
        cols = _columns(space, g, start, rows, values)
        if parts is not None:
            atomic_write_bytes(parts / f"chunk_{k:06d}.npz", _npz_bytes(cols))
        results[k] = cols
        computed.append(k)
        done_points += stop - start
        if progress:
            progress(done_points, total_points)
        _interrupt.check()  # the chunk is on disk: a Ctrl-C, even one swallowed elsewhere, stops here
        if on_chunk is not None:
            on_chunk(k)

    if pc > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("diffgait-sweep-done")
        if pi != 0:
            return SweepResult(_join(results, sorted(results)), meta, tuple(computed))
        for k in range(len(plan)):
            if k not in results:
                with np.load(parts / f"chunk_{k:06d}.npz") as z:
                    results[k] = {c: z[c] for c in z.files}
    columns = _join(results, range(len(plan)))
    result = SweepResult(columns, meta, tuple(computed))
    obj = columns.get("objective", np.zeros(0))
    if obj.size and not np.any(np.isfinite(obj)):  # nothing to rank: an error, not a result
        if parts is not None:
            shutil.rmtree(parts, ignore_errors=True)
        raise ValueError(f"objective {objective.name} gave no number (NaN or infinite) at every one of the "
                         f"{obj.size:,} points: nothing was written; check the objective's settings "
                         "(a target or speed beyond the robot's reach?)")
    if out is not None:
        _write(result, out)
        shutil.rmtree(parts, ignore_errors=True)
    return result


def _join(results: dict, order) -> dict:
    order = list(order)
    if not order:
        return {}
    names = list(results[order[0]])
    return {c: np.concatenate([results[k][c] for k in order]) for c in names}


def _write(result: SweepResult, out: Path) -> None:
    arrays = dict(result.columns)
    arrays["meta"] = np.asarray(json.dumps(result.meta))
    atomic_write_bytes(out, _npz_bytes(arrays))
    n = len(result.columns["objective"])
    if n <= CSV_LIMIT:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        names = list(result.columns)
        w.writerow(names)
        for i in range(n):
            w.writerow([_cell(result.columns[c][i].item()) for c in names])
        atomic_write_text(out.with_suffix(".csv"), buf.getvalue())


def _cell(v) -> str:
    """A CSV cell: the exact repr of a number, empty for NaN or an infinity (no number)."""
    if isinstance(v, float) and not math.isfinite(v):
        return ""
    return repr(v)


def objective_summary(result: SweepResult, scale: float | None = None, rel: float = 1e-9) -> dict:
    """What the objective column says as a whole: ``n``, ``n_missing`` (NaN or infinite points),
    ``low``/``high`` over the finite ones, and ``flat``: True when their spread is round-off,
    at most ``rel`` of ``scale`` (the objective's natural size; default the largest magnitude),
    so that a ranking would only order noise."""
    obj = np.asarray(result.columns.get("objective", np.zeros(0)), dtype=float)
    ok = np.isfinite(obj)
    out = {"n": int(obj.size), "n_missing": int(obj.size - np.count_nonzero(ok)), "low": None, "high": None,
           "flat": False}
    if np.any(ok):
        lo, hi = float(np.min(obj[ok])), float(np.max(obj[ok]))
        size = max(float(np.max(np.abs(obj[ok]))), 0.0 if scale is None else abs(float(scale)))
        out.update(low=lo, high=hi, flat=bool(np.count_nonzero(ok) > 1 and hi - lo <= rel * size))
    return out


def load_result(path) -> SweepResult:
    """A finished sweep's npz as a ``SweepResult`` (``computed`` empty)."""
    try:
        with np.load(path) as z:
            cols = {c: z[c] for c in z.files if c != "meta"}
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"{str(path)!r} is not a readable sweep result ({type(e).__name__}: {str(e) or 'truncated'}); "
                         "delete it and run the sweep again") from None
    return SweepResult(cols, meta, ())
