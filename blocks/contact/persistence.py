"""Persistence of a ContactModel: one npz file (never pickle) holding D, the parameters and, optionally, the lattice
table under a digest of everything it was built from; a load uses the stored table only when every check passes
(else it is rebuilt). Offline code."""

from __future__ import annotations

import hashlib
import logging
import math
from pathlib import Path

import numpy as np

from sim.errors import DataError, ParameterError

from .index import _KEY, _SH, LatticeTable, _tile_shift
from .lattice import Lattice, _COORD_LIMIT, _sorted_unique_rows

FORMAT = "graspsim-contact-model/1"
#: the stored lattice table's layout; change it whenever LatticeTable's arrays or their meaning change
TABLE_FORMAT = "graspsim-lattice-table/1"
#: the model file's optional entries holding the lattice table (older files have none of them)
TABLE_ENTRIES = ("table_digest", "table_keys", "table_bits", "table_self_counts")
_log = logging.getLogger("graspsim.contact")


def table_digest(U: np.ndarray, lat: Lattice, R: int, T: int, t_eps_k: int, t_min_pts: int, count_rule: str,
                 keys: np.ndarray, bits: np.ndarray, self_counts: np.ndarray) -> str:
    """sha256 (hex) of one lattice table and of everything it was built from: the table format, every parameter
    the table depends on (the lattice (dE, dL, A, B), tEps in DeltaEps steps and in base units, tMinPts, the count
    rule and its threshold, the tile size, the key layout), D's bytes (int64 little-endian, row-major, with its
    shape), then the table's own arrays (keys, bits, self_counts; dtypes and shapes checked by the caller). A
    stored table whose digest does not match the file's D, the model's parameters and its own arrays is not used."""
    h = hashlib.sha256(TABLE_FORMAT.encode())
    h.update(repr({"resolution": (lat.dE, lat.dL), "A": lat.A, "B": lat.B, "t_eps_k": int(t_eps_k), "R": int(R),
                   "t_min_pts": int(t_min_pts), "count_rule": count_rule, "T": int(T), "sh": _tile_shift(R, lat),
                   "min_sh": _SH, "key": _KEY, "D": tuple(U.shape), "keys": tuple(keys.shape),
                   "bits": tuple(bits.shape), "self_counts": tuple(self_counts.shape)}).encode())
    for a in (U, keys, self_counts):
        h.update(np.ascontiguousarray(a, dtype="<i8").tobytes())
    h.update(np.ascontiguousarray(bits, dtype=np.uint8).tobytes())
    return h.hexdigest()


def stored_table(stored: dict, model, U: np.ndarray) -> "LatticeTable | None":
    """The lattice table held by a model file's entries ``stored`` (name -> array, see TABLE_ENTRIES), or None
    when it is missing, does not belong to this D and these parameters, or fails a check (the caller rebuilds).

    Checked: dtypes and shapes (keys int64 (n,), bits uint8 (n, S*S/8), self_counts int64 (|D|,)); the digest (of
    D, the parameters and the arrays; see :func:`table_digest`); keys strictly increasing; no all-zero tile (the
    builder drops them); every self-count in 1..|D| (a point counts itself); and, for every point p of D, the
    table says "not contact" at p iff self_count(p) >= the core threshold (the table and its counts agree on D)."""
    why, table = _stored_table_problem(stored, model, U), None
    if why is None:
        sh = _tile_shift(model.R_, model.lattice)
        table = LatticeTable.from_arrays(model.R_, model.T_, sh, stored["table_keys"], stored["table_bits"],
                                         stored["table_self_counts"])
        if not np.array_equal(table.noncontact(U[:, 0], U[:, 1]), table.self_counts >= model.T_):
            why, table = "the table and its self-counts disagree on D", None
    if table is None:
        if why == "none in the file":           # a file of the first format, or written without the table
            model.table_source_ = "built"
            return None
        _log.debug("contact model: stored lattice table not used (%s); rebuilding it", why)
        model.table_source_ = f"rebuilt (stored table not used: {why})"
        return None
    model.table_source_ = "stored"
    return table


def _stored_table_problem(stored: dict, model, U: np.ndarray) -> str | None:
    """Why the stored table's entries cannot be used (one phrase), or None (see :func:`stored_table`)."""
    missing = [k for k in TABLE_ENTRIES if k not in stored]
    if missing:
        return "none in the file" if len(missing) == len(TABLE_ENTRIES) else f"missing {', '.join(missing)}"
    dig, keys, bits, counts = (stored[k] for k in TABLE_ENTRIES)
    if not all(isinstance(a, np.ndarray) for a in (dig, keys, bits, counts)):
        return "entries are not arrays"
    if not (dig.dtype.kind == "U" and dig.ndim == 0):
        return "the digest is not a string"
    S = 1 << _tile_shift(model.R_, model.lattice)
    n = keys.shape[0] if keys.ndim == 1 else -1
    for name, a, dtype, shape in (("keys", keys, np.dtype(np.int64), (n,)),
                                  ("bits", bits, np.dtype(np.uint8), (n, S * S // 8)),
                                  ("self_counts", counts, np.dtype(np.int64), (U.shape[0],))):
        if a.dtype != dtype or a.shape != shape:
            return f"{name} is {a.dtype} {a.shape}, expected {dtype} {shape}"
    want = table_digest(U, model.lattice, model.R_, model.T_, model.t_eps_k_, model.t_min_pts_, model.count_rule,
                        keys, bits, counts)
    if str(dig) != want:
        return "the digest does not match D, the parameters and the table"
    if n > 1 and not np.all(keys[1:] > keys[:-1]):
        return "keys not strictly increasing"
    if n and not bits.any(axis=1).all():
        return "an empty tile"
    if counts.min() < 1 or counts.max() > U.shape[0]:
        return "self-counts out of range"
    return None


def _read_table_entries(z, path) -> dict:
    """The stored table's entries of an open model file (those present; see TABLE_ENTRIES). An entry that cannot
    be read without pickle (or at all) is left out, so the table is rebuilt: it is an optional cache."""
    out = {}
    for name in TABLE_ENTRIES:
        if name in z.files:
            try:
                out[name] = z[name]
            except Exception as e:      # an object array (needs pickle), a damaged member
                _log.debug("%s: stored lattice table entry %s not read (%s: %s)", path, name, type(e).__name__, e)
    return out


def save_model(model, path) -> Path:
    """ContactModel.save: D, the parameters and the lattice table, in one npz file (never pickle)."""
    from sim.fileio import atomic_writer
    t = model.table_
    table = (t.keys.astype(np.int64), t.bits.astype(np.uint8), t.self_counts.astype(np.int64))
    arrays = {
        "format": np.array(FORMAT), "count_rule": np.array(model.count_rule), "method": np.array(model.method),
        "D": model.U_.astype(np.int64), "resolution": np.array(model.resolution, dtype=float),
        "ints": np.array([model.max_pts, model.eps_k_, model.min_pts_, model.t_eps_k_, model.t_min_pts_,
                          model.n_raw_points_, model.n_checks_, model.n_evals_], dtype=np.int64),
        "floats": np.array([model.fos, model.fos_eps, model.fos_pts,
                            np.nan if model.eps_max is None else model.eps_max], dtype=float),
        # the lattice table, so that a load need not rebuild it (optional entries; see stored_table)
        "table_digest": np.array(table_digest(model.U_, model.lattice, model.R_, model.T_, model.t_eps_k_,
                                              model.t_min_pts_, model.count_rule, *table)),
        "table_keys": table[0], "table_bits": table[1], "table_self_counts": table[2],
    }

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    return atomic_writer(path, write)


def load_model(cls, path):
    """ContactModel.load (``cls``: the class): the file's stored lattice table is used when it passes every check."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"contact model {str(p)!r} not found")
    try:
        z = np.load(p, allow_pickle=False)
    except Exception:   # not an npz at all (a CSV, a pickle): say what was expected
        raise DataError(f"{p}: not a contact model (expected a .npz written by 'graspsim learn-contact')") \
            from None
    try:
        with z:
            if not hasattr(z, "files") or "format" not in z.files or str(z["format"]) != FORMAT:
                raise DataError(f"{p}: not a graspsim contact model (format {FORMAT!r} expected)")
            D = np.asarray(z["D"], dtype=np.int64)
            res = z["resolution"].astype(float)
            ints = [int(v) for v in z["ints"]]
            fl = [float(v) for v in z["floats"]]
            rule, method = str(z["count_rule"]), str(z["method"])
            stored = _read_table_entries(z, p)
    except DataError:
        raise
    except Exception as e:
        raise DataError(f"{p}: malformed contact model ({type(e).__name__}: {e})") from None
    if D.ndim != 2 or D.shape[1] != 2 or D.shape[0] < 2 or len(ints) != 8 or len(fl) != 4:
        raise DataError(f"{p}: malformed contact model (bad array shapes)")
    max_pts, k, m, tk, tm, n_raw, n_checks, n_evals = ints
    try:
        model = cls(max_pts=max_pts, fos=fl[0], fos_eps=fl[1], fos_pts=fl[2], resolution=tuple(res),
                    count_rule=rule, method=method, eps_max=None if math.isnan(fl[3]) else fl[3])
    except ParameterError as e:
        raise DataError(f"{p}: malformed contact model ({e})") from None
    if k < 1 or m < 1 or tk < 1 or tm < 1:
        raise DataError(f"{p}: malformed contact model (non-positive parameters)")
    lim = _COORD_LIMIT // max(model.lattice.A, model.lattice.B)
    if np.abs(D).max() >= lim:
        raise DataError(f"{p}: malformed contact model (lattice indices beyond {lim})")
    if not _sorted_unique_rows(D):       # a file written by save() is sorted and unique: a linear check
        D = np.unique(D, axis=0)
    model._set(D, n_raw, k, m, n_checks, n_evals, tk, tm, stored=stored)
    model.fit_seconds_ = float("nan")
    return model
