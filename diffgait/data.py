"""Recorded swimming: loaders for tracked midlines and their preprocessing into a body frame.

Data flow: file -> ``Recording`` (raw points, file units, validity mask) ->
``diffgait.bodyframe.preprocess`` -> ``Midlines`` (body frame, arc-length stations, body lengths) ->
``diffgait.fit``. This module reads the files.

Loaders (one per format, each returns a ``Recording``; ``load`` picks one by name or content):

* ``load_midline_csv``: long table ``t, frame, point, x, y`` (e.g. ``t,frame,point,mxmm,mymm``);
  units from the column names (``..mm``, ``..px``, ``..m``); empty cells are missing points.
* ``load_sleap_csv``: the SLEAP analysis CSV export
  ``track, frame_idx, instance.score, <kp>.x, <kp>.y, <kp>.score, ...`` (pixels; no frame rate
  stored, so ``fps`` is required).
* ``load_dlc_csv`` / ``load_dlc_h5``: DeepLabCut output, a header of scorer / (individuals) /
  bodyparts / coords rows with ``x, y, likelihood`` per body part (pixels). The H5 file is a
  pandas HDF store (PyTables), read with the optional extra ``pip install 'diffgait[dlc]'``.
* ``load_npy``: ``.npy`` or ``.npz`` array of shape (frames, points, 2), NaN = missing
  (an ``.npz`` may add ``t`` (s), ``mask`` (bool), ``fps``).
* ``load_tail_angles``: (frames, segments) angles of successive body segments (absolute or
  relative, radians or degrees) with a segment length, chained into midlines.

Keypoints (SLEAP, DLC): ``keypoints`` names the midline points head to tail; ``"a+b"`` is the
midpoint of two keypoints (e.g. the two caudal-fin tips). Without it a default is chosen (see
``default_keypoints``) and reported in ``Recording.notes``.

Missing data: a point whose score (SLEAP point score, DLC likelihood) is below ``min_score`` or
whose coordinates are empty or NaN is masked, never read as zero. ``fill_gaps`` interpolates
runs of at most ``max_gap`` masked frames linearly in time (the user's choice); longer gaps stay
masked.

Data attribution for the bundled real recordings (``diffgait.datasets``): fishmechr 1.0.3 by
E. D. Tytell, CC BY 4.0; method: Hawkins, Di Santo and Tytell 2025, doi:10.1016/bs.fp.2025.06.003.
"""
from __future__ import annotations

import csv
import dataclasses
import math
import re
import warnings
from pathlib import Path

import numpy as np

from diffgait.datasets import _catalog as datasets

__all__ = [
    "Recording",
    "FORMATS",
    "load",
    "load_midline_csv",
    "load_sleap_csv",
    "load_dlc_csv",
    "load_dlc_h5",
    "load_npy",
    "load_tail_angles",
    "default_keypoints",
    "DATA_ATTRIBUTION",
    "attribution_for",
]

FORMATS = ("auto", "midline-csv", "sleap-csv", "dlc", "npy", "tail-angles")

DATA_ATTRIBUTION = datasets.ATTRIBUTION

_UNIT_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}



def attribution_for(path):
    """``DATA_ATTRIBUTION`` for one of the bundled recordings (by name or file name), else ``None``."""
    return DATA_ATTRIBUTION if datasets.resolve(path)[1] is not None else None


@dataclasses.dataclass(frozen=True)
class Recording:
    """Tracked points over time, as read from a file (no processing beyond masking).

    Attributes:
      t: (F,) times in s.
      frame: (F,) the file's frame numbers (ints).
      xy: (F, P, 2) point coordinates in ``unit``, head (0) to tail (P-1); NaN where masked.
      mask: (F, P) bool, True where the point is valid.
      point_names: P names.
      unit: ``"m"`` (SI, converted from mm/cm/m files) or ``"px"`` / ``"unit"`` (unscaled).
      fps: frames per second.
      source: the file name and format.
      notes: choices the loader made (default keypoints, track, ...), for the report.
    """

    t: np.ndarray
    frame: np.ndarray
    xy: np.ndarray
    mask: np.ndarray
    point_names: tuple
    unit: str
    fps: float
    source: str
    notes: tuple = ()

    @property
    def x(self):
        """(F, P) x coordinates in ``unit``."""
        return self.xy[..., 0]

    @property
    def y(self):
        """(F, P) y coordinates in ``unit``."""
        return self.xy[..., 1]


# ----------------------------------------------------------------------------- helpers


def _fail(path, msg):
    raise ValueError(f"{Path(path).name}: {msg}")


def _check_fps(path, fps, required=True):
    if fps is None:
        if required:
            _fail(path, "this format stores no frame rate; give --fps (frames per second)")
        return None
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        _fail(path, f"fps = {fps!r} is not a number")
    if not (math.isfinite(fps) and fps > 0):
        _fail(path, f"fps = {fps:g} must be a finite number > 0")
    return fps


def _read_rows(path):
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{path.name}: no such file ({path})") from None
    except UnicodeDecodeError:
        _fail(path, "is not a text (CSV) file")
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if not rows:
        _fail(path, "is empty")
    return rows


def _num(path, cell, line, column):
    c = cell.strip()
    if c == "" or c.lower() in ("nan", "na", "null"):
        return math.nan
    try:
        return float(c)
    except ValueError:
        _fail(path, f"line {line}, column {column!r}: {cell!r} is not a number")


def _check_fields(path, row, width, line):
    """A data row has the header's fields (extra ones only if empty, as a trailing comma leaves)."""
    if len(row) < width:
        _fail(path, f"line {line} has {len(row)} fields, the header has {width} (truncated file?)")
    if any(c.strip() for c in row[width:]):
        _fail(path, f"line {line} has {len(row)} fields, the header has {width} (a stray separator?)")


def _table(path, rows, header, n_header_lines):
    """Rows below the header as a float array (NaN for empty); errors name line and column."""
    width = len(header)
    out = np.empty((len(rows), width))
    for i, row in enumerate(rows):
        line = i + n_header_lines + 1
        _check_fields(path, row, width, line)
        out[i] = [_num(path, row[j], line, header[j]) for j in range(width)]
    return out


def _finite_points(xy, mask):
    mask = mask & np.all(np.isfinite(xy), axis=-1)
    xy = np.where(mask[..., None], xy, np.nan)
    return xy, mask


def _finish(path, t, frame, xy, mask, names, unit, fps, fmt, notes=()):
    xy, mask = _finite_points(np.asarray(xy, dtype=float), np.asarray(mask, dtype=bool))
    if xy.shape[0] == 0:
        _fail(path, "has no frames")
    if xy.shape[1] < 2:
        _fail(path, f"needs at least 2 points along the body, found {xy.shape[1]}")
    counts = mask.sum(axis=0)
    if not mask.any():
        _fail(path, "every point is missing (all NaN or below the score threshold)")
    dead = [names[i] for i in range(len(names)) if counts[i] == 0]
    if dead:
        _fail(path, f"point(s) {', '.join(map(str, dead))} are missing in every frame (all NaN or below the "
                    "score threshold); choose other --keypoints")
    unit_scale = _UNIT_M.get(unit)
    if unit_scale is not None:
        xy = xy * unit_scale
        unit = "m"
    return Recording(t=np.asarray(t, dtype=float), frame=np.asarray(frame, dtype=np.int64), xy=xy, mask=mask,
                     point_names=tuple(str(n) for n in names), unit=unit, fps=float(fps),
                     source=f"{Path(path).name} ({fmt})", notes=tuple(notes))


def _unit_of(name):
    m = re.fullmatch(r"m?[xy][_ ]?\(?(mm|cm|px|m)?\)?", name.strip().lower())
    return (m.group(1) or "unit") if m else None


def _frame_grid(path, frames):
    """Sorted unique frames -> (full integer range, index of each input frame)."""
    if not np.all(np.isfinite(frames)):
        _fail(path, "has an empty or non-numeric frame number")
    if np.any(frames != np.round(frames)):
        _fail(path, "frame numbers must be whole numbers")
    f = frames.astype(np.int64)
    lo, hi = int(f.min()), int(f.max())
    if hi - lo > 10_000_000:
        _fail(path, f"frame numbers span {lo}..{hi}, too many frames")
    grid = np.arange(lo, hi + 1)
    return grid, f - lo


# ----------------------------------------------------------------------------- loaders


def load_midline_csv(path, fps=None) -> Recording:
    """Long midline table: one row per (frame, point), columns ``t``, ``frame``, ``point``, x, y.

    Column names are matched case-insensitively: time ``t`` or ``time`` (s), ``frame``,
    ``point``, and x / y columns like ``x``, ``mxmm``, ``x_px`` (the suffix gives the unit:
    mm, cm, m, px; none means unscaled). Without a time column ``fps`` is required; with
    both, they must agree to 1%.
    """
    rows = _read_rows(path)
    header = [h.strip().lower() for h in rows[0]]
    data = rows[1:]
    if not data:
        _fail(path, "has a header but no data rows")
    col = {h: i for i, h in enumerate(header)}
    need = [c for c in ("frame", "point") if c not in col]
    xs = [h for h in header if _unit_of(h) is not None and h.lstrip("m").startswith("x")]
    ys = [h for h in header if _unit_of(h) is not None and h.lstrip("m").startswith("y")]
    if need or not xs or not ys:
        missing = need + ([] if xs else ["x (e.g. x, mxmm, x_px)"]) + ([] if ys else ["y (e.g. y, mymm, y_px)"])
        _fail(path, f"missing column(s) {', '.join(missing)} for a midline CSV (found: {', '.join(header)})")
    ux, uy = _unit_of(xs[0]), _unit_of(ys[0])
    if ux != uy:
        _fail(path, f"x column {xs[0]!r} and y column {ys[0]!r} have different units")
    tcol = next((c for c in ("t", "time", "time_s") if c in col), None)
    a = _table(path, data, header, 1)
    frame_v, point_v = a[:, col["frame"]], a[:, col["point"]]
    grid, fi = _frame_grid(path, frame_v)
    if not np.all(np.isfinite(point_v)):
        _fail(path, "has an empty or non-numeric point number")
    points = np.unique(point_v)
    pi = np.searchsorted(points, point_v)
    key = fi * points.size + pi
    uk, first, counts = np.unique(key, return_index=True, return_counts=True)
    if np.any(counts > 1):
        i = int(first[np.argmax(counts > 1)])
        _fail(path, f"frame {int(frame_v[i])}, point {point_v[i]:g} appears {int(counts.max())} times "
                    f"(first on line {i + 2}); each (frame, point) needs one row")
    xy = np.full((grid.size, points.size, 2), np.nan)
    xy[fi, pi, 0] = a[:, col[xs[0]]]
    xy[fi, pi, 1] = a[:, col[ys[0]]]
    mask = np.zeros(xy.shape[:2], dtype=bool)
    mask[fi, pi] = True
    fps = _check_fps(path, fps, required=tcol is None)
    if tcol is not None:
        tv = a[:, tcol and col[tcol]]
        ok = np.isfinite(tv)
        if ok.sum() < 2:
            _fail(path, f"column {tcol!r} has fewer than two times")
        slope, intercept = np.polyfit(fi[ok].astype(float), tv[ok], 1)
        if not slope > 0:
            _fail(path, f"column {tcol!r} does not increase with the frame number")
        resid = np.abs(tv[ok] - (slope * fi[ok] + intercept))
        if np.max(resid) > 0.25 * slope:
            _fail(path, f"column {tcol!r} is not evenly spaced in frames (off by up to {np.max(resid):.3g} s)")
        file_fps = 1.0 / slope
        if fps is not None and abs(fps / file_fps - 1) > 0.01:
            _fail(path, f"--fps {fps:g} disagrees with the file's time column ({file_fps:.6g} frames/s)")
        fps = file_fps
        t = intercept + slope * np.arange(grid.size)
    else:
        t = grid / fps
    names = [f"point{int(p)}" if float(p).is_integer() else f"point{p:g}" for p in points]
    return _finish(path, t, grid, xy, mask, names, ux, fps, "midline-csv")


_OFF_MIDLINE = ("left", "right", "eye", "tip", "pec", "pectoral", "_l", "_r")
_HEAD_NAMES = ("snout", "head", "nose", "mouth", "rostrum")


def default_keypoints(names, valid_fraction, mean_xy):
    """The default midline keypoints, head to tail, from the names and where they sit.

    Keeps keypoints whose names do not suggest a paired or off-midline point (left/right,
    eye, fin tip, pectoral) and that are valid in at least half the frames; the head is the
    first name containing snout/head/nose (else the first kept); the rest are ordered by
    their mean distance from it. Returns a list of names.
    """
    names = list(names)
    vf = dict(zip(names, valid_fraction))
    pos = dict(zip(names, mean_xy))

    def off(n):
        low = n.lower()
        return any(tok in low for tok in _OFF_MIDLINE[:6]) or low.endswith(("_l", "_r", ".l", ".r"))

    keep = [n for n in names if not off(n) and vf[n] >= 0.5]
    if len(keep) < 2:
        keep = [n for n in names if vf[n] >= 0.5] or names
    head = next((n for n in keep if any(h in n.lower() for h in _HEAD_NAMES)), keep[0])
    rest = sorted((n for n in keep if n != head), key=lambda n: float(np.hypot(*(pos[n] - pos[head]))))
    return [head] + rest


def _select_keypoints(path, names, xs, ys, ok, keypoints):
    """(F, P, 2) and mask for the chosen keypoints (``a+b`` = midpoint); the names; a note."""
    idx = {n: i for i, n in enumerate(names)}
    note = None
    if keypoints is None:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean_xy = np.stack([np.nanmean(np.where(ok, xs, np.nan), axis=0),
                                np.nanmean(np.where(ok, ys, np.nan), axis=0)], axis=-1)
        chosen = default_keypoints(names, ok.mean(axis=0), np.nan_to_num(mean_xy))
        note = f"keypoints (default, head to tail): {','.join(chosen)}"
    else:
        chosen = [k.strip() for k in (keypoints.split(",") if isinstance(keypoints, str) else keypoints)]
        chosen = [k for k in chosen if k]
        if len(chosen) < 2:
            _fail(path, f"--keypoints needs at least two names, got {keypoints!r}")
    cols_xy, cols_ok = [], []
    for k in chosen:
        parts = [p.strip() for p in k.split("+")]
        bad = [p for p in parts if p not in idx]
        if bad:
            _fail(path, f"unknown keypoint(s) {', '.join(bad)}; the file has: {', '.join(names)}")
        j = [idx[p] for p in parts]
        cols_xy.append(np.stack([xs[:, j].mean(axis=1), ys[:, j].mean(axis=1)], axis=-1))
        cols_ok.append(ok[:, j].all(axis=1))
    return np.stack(cols_xy, axis=1), np.stack(cols_ok, axis=1), chosen, note


def load_sleap_csv(path, fps=None, keypoints=None, min_score=0.3) -> Recording:
    """SLEAP analysis CSV: ``track, frame_idx, instance.score, <kp>.x, <kp>.y, <kp>.score ...``.

    Pixels. ``fps`` is required (the file stores none). With several tracks the one with
    the most rows is used; a frame repeated within it keeps its highest ``instance.score``.
    Frames absent from the file are masked. Points with ``score < min_score`` are masked.
    """
    rows = _read_rows(path)
    header = [h.strip() for h in rows[0]]
    fps = _check_fps(path, fps)
    if "frame_idx" not in header:
        _fail(path, f"missing column 'frame_idx' for a SLEAP analysis CSV (found: {', '.join(header[:6])}...)")
    kps = [h[:-2] for h in header if h.endswith(".x")]
    missing = [f"{k}{s}" for k in kps for s in (".y", ".score") if f"{k}{s}" not in header]
    if not kps or missing:
        _fail(path, f"missing column(s) {', '.join(missing) or '<keypoint>.x'} for a SLEAP analysis CSV")
    data = rows[1:]
    if not data:
        _fail(path, "has a header but no data rows")
    tracks = [r[0].strip() if header[0] == "track" and r else "" for r in data]
    notes = []
    uniq, counts = np.unique(tracks, return_counts=True)
    if uniq.size > 1:
        track = uniq[np.argmax(counts)]
        data = [r for r, tr in zip(data, tracks) if tr == track]
        notes.append(f"track {track!r} used ({counts.max()} of {len(tracks)} rows; {uniq.size} tracks)")
    numeric = [h for h in header if h != "track"]
    ci = {h: header.index(h) for h in numeric}
    sub = [[r[ci[h]] if ci[h] < len(r) else None for h in numeric] for r in data]
    for i, r in enumerate(data):
        _check_fields(path, r, len(header), i + 2)
    a = _table(path, sub, numeric, 1)
    col = {h: i for i, h in enumerate(numeric)}
    grid, fi = _frame_grid(path, a[:, col["frame_idx"]])
    score = a[:, col["instance.score"]] if "instance.score" in col else np.zeros(len(a))
    order = np.lexsort((-np.nan_to_num(score, nan=-np.inf), fi))
    first = np.ones(order.size, dtype=bool)
    first[1:] = fi[order][1:] != fi[order][:-1]
    keep = order[first]
    if keep.size < len(a):
        notes.append(f"{len(a) - keep.size} duplicate frame row(s) dropped (kept the highest instance.score)")
    F = grid.size
    xs = np.full((F, len(kps)), np.nan)
    ys = np.full((F, len(kps)), np.nan)
    sc = np.full((F, len(kps)), np.nan)
    for j, k in enumerate(kps):
        xs[fi[keep], j] = a[keep, col[f"{k}.x"]]
        ys[fi[keep], j] = a[keep, col[f"{k}.y"]]
        sc[fi[keep], j] = a[keep, col[f"{k}.score"]]
    ok = np.isfinite(xs) & np.isfinite(ys) & (np.nan_to_num(sc, nan=-np.inf) >= min_score)
    xy, mask, chosen, note = _select_keypoints(path, kps, xs, ys, ok, keypoints)
    if note:
        notes.append(note)
    return _finish(path, grid / fps, grid, xy, mask, chosen, "px", fps, "sleap-csv", notes)


def _dlc_frame(path, columns, values, index, fps, keypoints, min_score, fmt):
    """Shared DLC reader: ``columns`` a list of (individual, bodypart, coord) tuples."""
    fps = _check_fps(path, fps)
    inds = list(dict.fromkeys(c[0] for c in columns))
    notes = []
    if len(inds) > 1:
        notes.append(f"individual {inds[0]!r} used (of {len(inds)})")
    parts = list(dict.fromkeys(c[1] for c in columns if c[0] == inds[0]))
    pos = {c: i for i, c in enumerate(columns)}
    missing = [f"{p}/{q}" for p in parts for q in ("x", "y", "likelihood") if (inds[0], p, q) not in pos]
    if not parts or missing:
        _fail(path, f"missing DeepLabCut column(s) {', '.join(missing) or 'x, y, likelihood'}")
    get = lambda p, q: values[:, pos[(inds[0], p, q)]]  # noqa: E731
    xs = np.stack([get(p, "x") for p in parts], axis=1)
    ys = np.stack([get(p, "y") for p in parts], axis=1)
    lk = np.stack([get(p, "likelihood") for p in parts], axis=1)
    ok = np.isfinite(xs) & np.isfinite(ys) & (np.nan_to_num(lk, nan=-np.inf) >= min_score)
    frames = np.asarray(index, dtype=float)
    if not np.all(np.isfinite(frames)) or np.any(np.diff(frames) <= 0):
        frames = np.arange(len(values), dtype=float)
        notes.append("frame numbers taken from row order")
    grid, fi = _frame_grid(path, frames)
    full = lambda a: np.full((grid.size,) + a.shape[1:], np.nan if a.dtype.kind == "f" else False, a.dtype)  # noqa
    X, Y, valid = full(xs), full(ys), full(ok)
    X[fi], Y[fi], valid[fi] = xs, ys, ok
    xy, mask, chosen, note = _select_keypoints(path, parts, X, Y, valid, keypoints)
    if note:
        notes.append(note)
    return _finish(path, grid / fps, grid, xy, mask, chosen, "px", fps, fmt, notes)


def load_dlc_csv(path, fps=None, keypoints=None, min_score=0.3) -> Recording:
    """DeepLabCut CSV: header rows ``scorer``, optional ``individuals``, ``bodyparts``, ``coords``.

    The first column is the frame index (row order if it is not numeric, e.g. image paths).
    Pixels; points with ``likelihood < min_score`` are masked. ``fps`` is required.
    """
    rows = _read_rows(path)
    labels = {}
    n = 0
    while n < len(rows) and rows[n][0].strip().lower() in ("scorer", "individuals", "bodyparts", "coords"):
        labels[rows[n][0].strip().lower()] = [c.strip() for c in rows[n]]
        n += 1
    if "bodyparts" not in labels or "coords" not in labels:
        _fail(path, "is not a DeepLabCut CSV: expected header rows scorer, bodyparts, coords")
    width = len(labels["coords"])
    inds = labels.get("individuals", ["", *["single"] * (width - 1)])
    columns = [(inds[j], labels["bodyparts"][j], labels["coords"][j]) for j in range(1, width)]
    data = rows[n:]
    if not data:
        _fail(path, "has a header but no data rows")
    index = []
    for i, r in enumerate(data):
        _check_fields(path, r, width, n + i + 1)
        try:
            index.append(float(r[0]))
        except ValueError:
            index.append(math.nan)
    values = _table(path, [r[1:width] for r in data], [f"{c[1]}.{c[2]}" for c in columns], n)
    return _dlc_frame(path, columns, values, index, fps, keypoints, min_score, "dlc-csv")


def load_dlc_h5(path, fps=None, keypoints=None, min_score=0.3) -> Recording:
    """DeepLabCut H5 (a pandas HDF store); needs the optional extra ``diffgait[dlc]`` (pandas, tables)."""
    try:
        import pandas as pd
    except ImportError:
        _fail(path, "reading DeepLabCut .h5 needs pandas and PyTables: pip install 'diffgait[dlc]'")
    if not Path(path).exists():
        raise ValueError(f"{Path(path).name}: no such file ({path})")
    try:
        df = pd.read_hdf(path)
    except ImportError:
        _fail(path, "reading DeepLabCut .h5 needs PyTables: pip install 'diffgait[dlc]'")
    except Exception as e:  # noqa: BLE001 (pandas/tables raise many kinds)
        _fail(path, f"is not a readable DeepLabCut H5 file ({type(e).__name__}: {str(e).splitlines()[0][:120]})")
    cols = df.columns
    names = [str(n).lower() for n in (cols.names or [])]
    if getattr(cols, "nlevels", 1) < 3 or "bodyparts" not in names or "coords" not in names:
        _fail(path, "is not a DeepLabCut H5 file: expected column levels scorer, bodyparts, coords")
    bi, ci = names.index("bodyparts"), names.index("coords")
    ii = names.index("individuals") if "individuals" in names else None
    columns = [("single" if ii is None else str(c[ii]), str(c[bi]), str(c[ci])) for c in cols]
    try:
        values = df.to_numpy(dtype=float)
    except (TypeError, ValueError):
        _fail(path, "has non-numeric values")
    try:
        index = np.asarray(df.index, dtype=float)
    except (TypeError, ValueError):
        index = np.full(len(df), np.nan)
    return _dlc_frame(path, columns, values, index, fps, keypoints, min_score, "dlc-h5")


def _load_array(path):
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path.name}: no such file ({path})")
    try:
        obj = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001
        _fail(path, f"is not a readable NumPy file ({type(e).__name__})")
    if isinstance(obj, np.ndarray):
        return obj, {}
    with obj:
        keys = list(obj.keys())
        extra = {k: obj[k] for k in keys}
    return None, extra


def load_npy(path, fps=None, unit="unit") -> Recording:
    """NumPy ``.npy`` array (frames, points, 2), or ``.npz`` holding one under ``points`` /
    ``midline`` / ``xy`` (or its only array), optionally with ``t`` (s), ``mask``, ``fps``.

    NaN marks a missing point. ``unit``: ``"mm"``, ``"m"``, ``"px"`` or ``"unit"`` (unscaled).
    """
    arr, extra = _load_array(path)
    notes = []
    if arr is None:
        key = next((k for k in ("points", "midline", "midlines", "xy") if k in extra), None)
        arrays = [k for k, v in extra.items() if np.ndim(v) == 3]
        if key is None and len(arrays) == 1:
            key = arrays[0]
        if key is None:
            _fail(path, f"has no (frames, points, 2) array named points/midline/xy (keys: {', '.join(extra)})")
        arr = extra[key]
        if "fps" in extra and fps is None:
            v = np.asarray(extra["fps"])
            if v.size != 1 or v.dtype.kind not in "fiu":
                _fail(path, f"fps must be one number, got {v.dtype} of shape {v.shape}")
            fps = float(v.ravel()[0])
    if arr.dtype.kind not in "fiu" or arr.ndim != 3 or arr.shape[-1] != 2:
        _fail(path, f"expected a numeric array of shape (frames, points, 2), got {arr.dtype} {arr.shape}")
    if arr.shape[1] < 3:
        _fail(path, f"has {arr.shape[1]} point(s) per frame; a midline needs at least 3, head to tail (shape {arr.shape})")
    if arr.shape[1] > arr.shape[0]:
        _fail(path, f"has more points ({arr.shape[1]}) than frames ({arr.shape[0]}): is it (points, frames, 2)? "
                    "expected (frames, points, 2)")
    arr = arr.astype(float)
    F = arr.shape[0]
    if "t" in extra:
        t = np.asarray(extra["t"], dtype=float).ravel()
        if t.size != F or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            _fail(path, f"t must be {F} increasing finite times")
        file_fps = (F - 1) / (t[-1] - t[0]) if F > 1 else None
        if file_fps is not None and np.max(np.abs(np.diff(t) * file_fps - 1)) > 0.25:
            _fail(path, "t is not evenly spaced (frames are taken as one sample period apart)")
        fps = _check_fps(path, fps, required=False)
        if fps is not None and file_fps is not None and abs(fps / file_fps - 1) > 0.01:
            _fail(path, f"--fps {fps:g} disagrees with the file's times ({file_fps:.6g} frames/s)")
        fps = file_fps or fps
    else:
        fps = _check_fps(path, fps)
        t = np.arange(F) / fps
    mask = np.all(np.isfinite(arr), axis=-1)
    if "mask" in extra:
        m = np.asarray(extra["mask"], dtype=bool)
        if m.shape != mask.shape:
            _fail(path, f"mask has shape {m.shape}, expected {mask.shape}")
        mask &= m
    names = [f"point{i + 1}" for i in range(arr.shape[1])]
    return _finish(path, t, np.arange(F), arr, mask, names, unit, fps, "npy", notes)


def load_tail_angles(path, fps=None, segment_length=None, degrees=False, relative=False) -> Recording:
    """Tail-segment angles (frames, segments) chained head to tail into midlines.

    ``path``: ``.npy`` / ``.npz`` (array ``angles``) or a CSV of numbers (an optional header
    row is skipped). Angle k is the direction of segment k (``relative``: its angle to segment
    k-1, the first absolute) in radians (``degrees=True`` for degrees). ``segment_length`` in m
    (one number, or one per segment); without it each segment is 1/segments of an unscaled body.
    A NaN angle masks every point after it in that frame.
    """
    p = Path(path)
    if p.suffix.lower() in (".npy", ".npz"):
        arr, extra = _load_array(p)
        if arr is None:
            arr = extra.get("angles", next((v for v in extra.values() if np.ndim(v) == 2), None))
            if arr is None:
                _fail(p, "has no (frames, segments) array named angles")
    else:
        rows = _read_rows(p)
        first = rows[0]
        try:
            [float(c) for c in first if c.strip()]
            header, body = [f"col{j}" for j in range(len(first))], rows
        except ValueError:
            header, body = [h.strip() for h in first], rows[1:]
        if not body:
            _fail(p, "has a header but no data rows")
        arr = _table(p, body, header, len(rows) - len(body))
    if arr.dtype.kind not in "fiu" or arr.ndim != 2 or arr.shape[1] < 1:
        _fail(p, f"expected a numeric (frames, segments) array, got {arr.dtype} {arr.shape}")
    ang = arr.astype(float)
    if degrees:
        ang = np.radians(ang)
    if relative:
        ang = np.cumsum(ang, axis=1)
    S = ang.shape[1]
    fps = _check_fps(p, fps)
    if segment_length is None:
        seg, unit = np.full(S, 1.0 / S), "unit"
    else:
        seg = np.broadcast_to(np.asarray(segment_length, dtype=float), (S,)).copy()
        if not np.all(np.isfinite(seg) & (seg > 0)):
            _fail(p, f"segment length {segment_length} must be > 0")
        unit = "m"
    steps = seg[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (F, S, 2)
    bad = np.cumsum(~np.isfinite(ang), axis=1) > 0
    xy = np.concatenate([np.zeros((ang.shape[0], 1, 2)), np.cumsum(np.nan_to_num(steps), axis=1)], axis=1)
    mask = np.concatenate([np.ones((ang.shape[0], 1), bool), ~bad], axis=1)
    names = ["head"] + [f"segment{k + 1}_end" for k in range(S)]
    F = ang.shape[0]
    return _finish(p, np.arange(F) / fps, np.arange(F), xy, mask, names, unit, fps, "tail-angles")


def _sniff(path):
    p = Path(path)
    suf = p.suffix.lower()
    if suf in (".h5", ".hdf5", ".hdf"):
        return "dlc"
    if suf in (".npy", ".npz"):
        arr, extra = _load_array(p)
        arr = arr if arr is not None else next(iter(extra.values()), np.zeros((0, 0, 2)))
        return "tail-angles" if np.ndim(arr) == 2 else "npy"
    rows = _read_rows(p)
    head = [c.strip().lower() for c in rows[0]]
    if head and head[0] == "scorer":
        return "dlc"
    if "frame_idx" in head and any(h.endswith(".x") for h in head):
        return "sleap-csv"
    if "point" in head and "frame" in head:
        return "midline-csv"
    _fail(p, "format not recognised (expected a midline, SLEAP or DeepLabCut CSV); give --format")


def load(path, format="auto", *, fps=None, keypoints=None, min_score=0.3, unit="unit",
         segment_length=None, degrees=False, relative=False) -> Recording:
    """Read a recording in any supported ``format`` (``FORMATS``; ``auto`` sniffs the file).

    ``path`` is a file or the name of a bundled recording (``diffgait.datasets.names()``), whose
    frame rate and format are the defaults then.
    """
    if format not in FORMATS:
        raise ValueError(f"format {format!r} is not one of {', '.join(FORMATS)}")
    path, bundled = datasets.resolve(path)
    if bundled is not None:
        fps = bundled.fps if fps is None else fps
        format = bundled.format if format == "auto" else format
    if not path.exists():
        raise ValueError(f"{path.name}: no such file ({path}); bundled recordings: {', '.join(datasets.names())}")
    from diffgait import _bounds, _io

    _io.check_input(path, "recording", limit=_bounds.MAX_RECORDING_BYTES, kind="recording (CSV, H5, .npy or .npz)")
    fmt = _sniff(path) if format == "auto" else format
    if fmt == "midline-csv":
        return load_midline_csv(path, fps)
    if fmt == "sleap-csv":
        return load_sleap_csv(path, fps, keypoints, min_score)
    if fmt == "dlc":
        if Path(path).suffix.lower() in (".h5", ".hdf5", ".hdf"):
            return load_dlc_h5(path, fps, keypoints, min_score)
        return load_dlc_csv(path, fps, keypoints, min_score)
    if fmt == "npy":
        return load_npy(path, fps, unit)
    return load_tail_angles(path, fps, segment_length, degrees, relative)
