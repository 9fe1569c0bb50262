"""Bends data: the per-finger ``E, L, run`` files ``graspsim export`` writes from run results and
``graspsim learn-contact`` / ``graspsim detect`` read (the commands are thin over this module: reports/hand_cli.py,
reports/contact_cli.py).

Writing (``export``): the bends cleaned as the paper does, every value rounded to its resolution (the plant's
sensors already are), the runs concatenated in member order, duplicate (E, L) lattice points removed (``unique``
``all``: over all runs, the first occurrence kept; ``run``: within each run; ``none``: keep every sample), and a
``run`` column holding the ensemble member; header ``E,L,run``.

Reading: CSV with a header holding columns ``E`` (lead-screw position, mm) and ``L`` (load cell, N), optionally
``run``; or .npz with arrays ``E``, ``L`` (and optionally ``run``). Bad data raises a DataError (one line).
"""

from __future__ import annotations

import csv
import difflib
import io
import math
from pathlib import Path

import numpy as np

from sim import results
from sim.errors import DataError
from sim.fileio import atomic_write_text


# ---------------------------------------------------------------------- reading bends files
class Data:
    """E, L (float arrays), run (int array or None) and, for CSV, the header and raw rows (kept for ``detect``)."""

    def __init__(self, E, L, run=None, header=None, rows=None, path=""):
        self.E, self.L, self.run, self.header, self.rows, self.path = E, L, run, header, rows, path

    def points(self) -> np.ndarray:
        return np.column_stack([self.E, self.L])


def read_data(path, min_points=2) -> Data:
    """Read a bends file (.csv or .npz) with clear one-line errors."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: file not found")
    if p.suffix.lower() == ".npz":
        data = _read_npz(p)
    else:
        data = _read_csv(p)
    if data.E.size < min_points:
        raise DataError(f"{p}: need at least {min_points} data points, got {data.E.size}")
    return data


def _read_npz(p: Path) -> Data:
    try:
        with np.load(p, allow_pickle=False) as z:
            files = set(z.files)
            missing = [c for c in ("E", "L") if c not in files]
            if missing:
                raise DataError(f"{p}: missing array {missing[0]!r} (arrays: {', '.join(sorted(files)) or 'none'})")
            E, L = np.asarray(z["E"]), np.asarray(z["L"])
            run = np.asarray(z["run"]) if "run" in files else None
    except DataError:
        raise
    except Exception as e:
        raise DataError(f"{p}: not a readable .npz file ({type(e).__name__})") from None
    out = []
    for name, a in (("E", E), ("L", L)):
        if a.ndim != 1 or a.dtype.kind not in "iuf":
            raise DataError(f"{p}: array {name!r} must be a 1-D numeric array, got {a.dtype} {a.shape}")
        a = a.astype(float)
        bad = ~np.isfinite(a)
        if bad.any():
            raise DataError(f"{p}: array {name!r} element {int(np.flatnonzero(bad)[0])} is not finite ({a[bad][0]})")
        out.append(a)
    if out[0].shape != out[1].shape:
        raise DataError(f"{p}: arrays 'E' and 'L' differ in length ({out[0].size} vs {out[1].size})")
    if run is not None:
        if run.shape != out[0].shape or run.dtype.kind not in "iuf":
            raise DataError(f"{p}: array 'run' must be numeric with the length of 'E'")
        run = run.astype(np.int64)
    return Data(out[0], out[1], run, path=str(p))


def _read_csv(p: Path) -> Data:
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"{p}: cannot read ({type(e).__name__})") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(f"{p}: empty file (expected a header with columns E and L)") from None
    except csv.Error as e:
        raise DataError(f"{p}:1: malformed CSV ({e})") from None
    names = [h.strip() for h in header]
    for col in ("E", "L"):
        if col not in names:
            near = difflib.get_close_matches(col, names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near and near[0] != col else ""
            raise DataError(f"{p}:1: missing column {col!r} (columns: {', '.join(names) or 'none'}){hint}")
    iE, iL = names.index("E"), names.index("L")
    iR = names.index("run") if "run" in names else None
    rows, E, L, R = [], [], [], []
    try:
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < len(names):
                raise DataError(f"{p}:{lineno}: expected {len(names)} columns, got {len(row)}")
            vals = []
            for col, i in (("E", iE), ("L", iL)):
                try:
                    v = float(row[i])
                except ValueError:
                    raise DataError(f"{p}:{lineno}: column {col}: {row[i].strip()!r} is not a number") from None
                if not math.isfinite(v):
                    raise DataError(f"{p}:{lineno}: column {col}: value {row[i].strip()!r} is not finite")
                vals.append(v)
            E.append(vals[0])
            L.append(vals[1])
            if iR is not None:
                try:
                    R.append(int(float(row[iR])))
                except (ValueError, OverflowError):
                    raise DataError(f"{p}:{lineno}: column run: {row[iR].strip()!r} is not an integer") from None
            rows.append(row)
    except csv.Error as e:
        raise DataError(f"{p}: malformed CSV ({e})") from None
    return Data(np.array(E, dtype=float), np.array(L, dtype=float), np.array(R, dtype=np.int64) if iR is not None
                else None, header, rows, str(p))


def latch(c: np.ndarray, run) -> np.ndarray:
    """Once contact, stay contact until the run changes."""
    if run is None:
        return np.maximum.accumulate(c)
    out = c.copy()
    starts = np.flatnonzero(np.r_[True, run[1:] != run[:-1]])
    ends = np.r_[starts[1:], c.size]
    for s, e in zip(starts, ends):
        out[s:e] = np.maximum.accumulate(c[s:e])
    return out


def flagged_csv(data: Data, contact: np.ndarray) -> str:
    """The rows of ``data`` with a ``contact`` column (0/1) appended: a CSV file's own rows and header as read, or
    for .npz data the columns E, L (run) written out (``graspsim detect``'s output)."""
    lines = io.StringIO()
    w = csv.writer(lines, lineterminator="\n")
    if data.rows is not None:
        w.writerow(list(data.header) + ["contact"])
        for row, ci in zip(data.rows, contact.tolist()):
            w.writerow(list(row[:len(data.header)]) + [int(ci)])
    else:
        cols = ["E", "L"] + (["run"] if data.run is not None else [])
        w.writerow(cols + ["contact"])
        for i in range(data.E.size):
            w.writerow([repr(float(data.E[i])), repr(float(data.L[i]))]
                       + ([int(data.run[i])] if data.run is not None else []) + [int(contact[i])])
    return lines.getvalue()


# ---------------------------------------------------------------------- run results -> bends files
def load_results(folder):
    """The results of a run folder (``sim.results.load``), with one-line errors."""
    p = Path(folder)
    if not p.exists():
        raise DataError(f"{p}: no such results folder (write one with 'graspsim run ... --out {p}')")
    return results.load(p)


def finger_signals(r, finger: int, names=("E", "L")) -> list[np.ndarray]:
    """``hand.E<i>``, ``hand.L<i>`` (or other names) as (members, T) arrays; a single run becomes one member."""
    out = []
    for nm in names:
        key = _find(r, f"{nm}{finger}")
        a = np.asarray(r[key], dtype=float)
        out.append(a[None, :] if a.ndim == 1 else a)
    return out


def _find(r, port: str) -> str:
    hits = [k for k in r.names if k == port or k.endswith("." + port)]
    if not hits:
        near = difflib.get_close_matches(f"hand.{port}", r.names, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else f" (logged: {', '.join(r.names) or 'none'})"
        raise DataError(f"no logged signal 'hand.{port}' in the results{hint}; log it with e.g. "
                        f"'log: [hand.E*, hand.L*]'")
    if len(hits) > 1 and f"hand.{port}" in hits:
        return f"hand.{port}"
    return hits[0]


def _decimals(res: float) -> int:
    """Decimals that write every multiple of ``res`` exactly (0.01 -> 2, 0.025 -> 3), at most 12."""
    for d in range(13):
        if abs(round(res, d) - res) <= 1e-12 * max(1.0, abs(res)):
            return d
    return 12


def clean_bends(E: np.ndarray, L: np.ndarray, res_E=0.01, res_L=0.01, unique="all", members=None):
    """(members, T) arrays -> integer lattice indices (iE, iL, run) after the paper's cleaning.

    ``members`` labels the rows (the ensemble member each came from); default 0, 1, 2, ...
    """
    if E.shape != L.shape:
        raise DataError(f"E and L differ in shape ({E.shape} vs {L.shape})")
    if not (np.all(np.isfinite(E)) and np.all(np.isfinite(L))):
        raise DataError("the results hold non-finite E or L values (did the run stop early?)")
    iE = np.rint(E / res_E).astype(np.int64)
    iL = np.rint(L / res_L).astype(np.int64)
    labels = np.arange(E.shape[0]) if members is None else np.asarray(members, dtype=np.int64)
    if labels.shape != (E.shape[0],):
        raise DataError(f"the results name {labels.size} members but hold {E.shape[0]} runs")
    run = np.broadcast_to(labels[:, None], E.shape)
    iE, iL, run = iE.ravel(), iL.ravel(), run.ravel()
    if unique == "none":
        return iE, iL, run
    if unique == "all":
        key = np.stack([iE, iL], axis=1)
    else:
        key = np.stack([run, iE, iL], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    keep = np.sort(first)
    return iE[keep], iL[keep], run[keep]


def write_csv(path, iE, iL, run, res_E=0.01, res_L=0.01) -> Path:
    dE, dL = _decimals(res_E), _decimals(res_L)
    buf = io.StringIO()
    buf.write("E,L,run\n")
    E = iE * res_E
    L = iL * res_L
    lines = [f"{e:.{dE}f},{l:.{dL}f},{k}" for e, l, k in zip(E.tolist(), L.tolist(), run.tolist())]
    buf.write("\n".join(lines))
    if lines:
        buf.write("\n")
    return atomic_write_text(path, buf.getvalue())
