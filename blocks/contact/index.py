"""Algorithm 2's indices, built offline from D: the lattice table (exact decision for every lattice point near D,
32x32 bit tiles), the paper's candidate grid, the ``above`` side's floor, and the numpy arrays the per-reading
query (``kernels.py``) reads from its params. Conventions: the package docstring."""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from sim.errors import ParameterError

from .lattice import Lattice, _coords

_SH = 5                 # tile side 2**_SH lattice steps
_KEY = 32               # key = (tile_E << _KEY) + tile_L


def _disc_halfwidths(R: int, A: int, B: int):
    """rE, rL and, for dIE = -rE..rE, the largest dIL with A^2 dIE^2 + B^2 dIL^2 <= R^2."""
    rE, rL = R // A, R // B
    w = [math.isqrt(R * R - (A * d) ** 2) // B for d in range(-rE, rE + 1)]
    return rE, rL, w


def _tile_shift(R: int, lat: Lattice) -> int:
    """log2 of the table's tile side: at least 2**_SH, and no less than the disc's reach on either axis."""
    sh = _SH
    while (1 << sh) < max(R // lat.A, R // lat.B):
        sh += 1
    return sh


class LatticeTable:
    """Exact precomputed decision for every lattice point: tiles of 2**sh x 2**sh bits, bit = 1 <=> not contact.

    Built from integer neighbour counts (prefix sums along L over the tEps disc). Tiles with no non-contact bit are
    dropped; a query whose tile is absent is contact. ``self_counts`` holds n_D(p; tEps) for every p in D (p itself
    included).
    """

    def __init__(self, U: np.ndarray, lat: Lattice, R: int, T: int):
        self.R, self.T = R, T
        rE, rL, w = _disc_halfwidths(R, lat.A, lat.B)
        self.sh = sh = _tile_shift(R, lat)
        S = 1 << sh
        ptile = np.column_stack([U[:, 0] >> sh, U[:, 1] >> sh])
        pkey = (ptile[:, 0] << _KEY) + ptile[:, 1]
        _, first = np.unique(pkey, return_index=True)
        occupied = ptile[first]
        # candidate tiles: the 3x3 around every occupied tile (the disc's reach rE, rL <= S)
        off = np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)], dtype=np.int64)
        cand = (occupied[:, None, :] + off[None]).reshape(-1, 2)
        ck = (cand[:, 0] << _KEY) + cand[:, 1]
        ck, first = np.unique(ck, return_index=True)
        cand = cand[first]
        HE, HL = S + 2 * rE, S + 2 * rL
        chunk = max(1, int(3e7 // (HE * (HL + 1) * 4)))
        keys_all, bits_all = [], []
        self.self_counts = np.zeros(U.shape[0], dtype=np.int64)
        for c0 in range(0, cand.shape[0], chunk):
            ct = cand[c0:c0 + chunk]
            ckey = ck[c0:c0 + chunk]
            nt = ct.shape[0]
            occ = np.zeros((nt, HE, HL), dtype=np.int32)
            own = None
            for a, b in off:
                tgt = ptile - (a, b)
                tkey = (tgt[:, 0] << _KEY) + tgt[:, 1]
                pos = np.minimum(np.searchsorted(ckey, tkey), nt - 1)
                hit = ckey[pos] == tkey
                lE = U[:, 0] - tgt[:, 0] * S + rE
                lL = U[:, 1] - tgt[:, 1] * S + rL
                hit &= (lE >= 0) & (lE < HE) & (lL >= 0) & (lL < HL)
                occ[pos[hit], lE[hit], lL[hit]] = 1
                if a == 0 and b == 0:
                    own = (np.flatnonzero(hit), pos[hit], lE[hit] - rE, lL[hit] - rL)
            cum = np.zeros((nt, HE, HL + 1), dtype=np.int32)
            np.cumsum(occ, axis=2, out=cum[:, :, 1:])
            del occ
            cnt = np.zeros((nt, S, S), dtype=np.int32)
            for d, wd in zip(range(-rE, rE + 1), w):
                rows = slice(rE + d, rE + d + S)
                cnt += cum[:, rows, rL + wd + 1:rL + wd + 1 + S] - cum[:, rows, rL - wd:rL - wd + S]
            del cum
            idx, pos, e, l = own
            self.self_counts[idx] = cnt[pos, e, l]
            nonc = (cnt >= T).reshape(nt, S * S)
            keep = nonc.any(axis=1)
            keys_all.append(ckey[keep])
            bits_all.append(np.packbits(nonc[keep], axis=1, bitorder="little"))
        self.keys = np.concatenate(keys_all)                     # sorted
        self.bits = np.concatenate(bits_all)

    @classmethod
    def from_arrays(cls, R: int, T: int, sh: int, keys, bits, self_counts) -> "LatticeTable":
        """A table from its arrays (as stored by ``ContactModel.save``); the caller has checked them."""
        t = object.__new__(cls)
        t.R, t.T, t.sh = R, T, sh
        t.keys, t.bits, t.self_counts = keys, bits, self_counts
        return t

    @property
    def tiles(self) -> dict:
        """The tiles as a dict key -> bytes (for inspection and comparisons; the queries read the arrays)."""
        return {k: bytes(b) for k, b in zip(self.keys.tolist(), self.bits)}

    def nbytes(self) -> int:
        """Memory of the table's arrays (keys, bit tiles); see :func:`dense_decisions` for the query's array."""
        return int(self.bits.nbytes + self.keys.nbytes)

    def noncontact(self, qE: np.ndarray, qL: np.ndarray) -> np.ndarray:
        sh, S = self.sh, 1 << self.sh
        qE, qL = np.asarray(qE, dtype=np.int64), np.asarray(qL, dtype=np.int64)
        if self.keys.size == 0:
            return np.zeros(qE.shape, dtype=bool)
        key = ((qE >> sh) << _KEY) + (qL >> sh)
        pos = np.minimum(np.searchsorted(self.keys, key), self.keys.size - 1)
        hit = self.keys[pos] == key
        i = ((qE & (S - 1)) << sh) | (qL & (S - 1))
        bit = (self.bits[pos, i >> 3] >> (i & 7).astype(np.uint8)) & 1
        return hit & (bit == 1)


class Grid:
    """Uniform grid with cells of at least tEps per axis (lattice steps): the 3x3 block is a superset of the ball.

    Held as arrays: D's points in base units (``gx``, ``gy``, int64) sorted by cell, cell (ce, cl) = (iE // cE,
    iL // cL). A cell's number is ``(ce - ce0) * ncl + (cl - cl0)`` over the cells of the box of D and one ring
    around it, so the three cells (ce + a, cl - 1 .. cl + 1) of a row of the 3x3 block are consecutive numbers and
    their points one slice ``pkeys`` in [first, first + 3). ``gstart[c]`` is the first point of cell c or after
    (``gstart`` has one entry per cell number, plus one, when ``dense``; else the query searches ``pkeys``).
    """

    def __init__(self, U: np.ndarray, lat: Lattice, R: int, T: int, box):
        self.R2, self.T = R * R, T
        self.A, self.B = lat.A, lat.B
        self.cE = max(1, R // lat.A)
        self.cL = max(1, R // lat.B)
        e_lo, e_hi, l_lo, l_hi = box
        self.ce0, self.cl0 = e_lo // self.cE - 1, l_lo // self.cL - 1
        self.nce = e_hi // self.cE + 1 - self.ce0 + 1
        self.ncl = l_hi // self.cL + 1 - self.cl0 + 1
        X = _coords(U, lat)
        pk = (U[:, 0] // self.cE - self.ce0) * self.ncl + (U[:, 1] // self.cL - self.cl0)
        order = np.argsort(pk, kind="stable")
        self.pkeys = np.ascontiguousarray(pk[order], dtype=np.int64)
        self.gx = np.ascontiguousarray(X[order, 0], dtype=np.int64)
        self.gy = np.ascontiguousarray(X[order, 1], dtype=np.int64)
        n_cells = self.nce * self.ncl
        self.dense = n_cells + 1 <= DENSE_LIMIT // 8
        self.gstart = (np.searchsorted(self.pkeys, np.arange(n_cells + 1, dtype=np.int64)).astype(np.int64)
                       if self.dense else np.zeros(0, dtype=np.int64))

    def nbytes(self) -> int:
        return int(self.pkeys.nbytes + self.gx.nbytes + self.gy.nbytes + self.gstart.nbytes)

    def contact(self, qe: int, ql: int) -> bool:
        """Fewer than T points of D within tEps of the lattice point (qe, ql) of the box (see kernels.py)."""
        from .kernels import grid_noncontact
        return not grid_noncontact(self.query_arrays(), qe, ql)

    def query_arrays(self):
        q = getattr(self, "_q", None)
        if q is None:
            q = self._q = GridQuery(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.A, self.B, self.cE, self.cL, self.R2, self.T,
                                    self.ce0, self.cl0, self.ncl, self.dense, self.gstart, self.pkeys, self.gx,
                                    self.gy, False, np.zeros(0, dtype=np.int64), 0, 0, 0, 0)
        return q


SIDES = ("both", "above")


def lower_envelope(U: np.ndarray, lat: Lattice, R: int, box, w: int = 0) -> np.ndarray:
    """The ``above`` side's floor: F[iE - e_lo], iE = e_lo .. e_hi (the box of D), is the smallest iL of the D
    points with |iE_D - iE| <= R // A (A |dIE| <= R: the E reach of the tEps disc); a reading is below the band iff
    iL < F. Where no D point lies in that strip, F = l_lo - 1: nothing there is below the band. int64, exact.
    With ``w`` (the ``e_slack`` in E lattice steps) the strip is |iE_D - iE| <= R // A + w (the floor of the band
    widened along E) and ``box`` is the widened box (e_lo, e_hi moved out by w)."""
    e_lo, e_hi, l_lo, l_hi = box
    rE = R // lat.A + w
    empty = l_hi + 1
    col = np.full(e_hi - e_lo + 1 + 2 * rE, empty, dtype=np.int64)     # column minima, padded by rE each side
    np.minimum.at(col, U[:, 0] - e_lo + rE, U[:, 1])
    F = np.lib.stride_tricks.sliding_window_view(col, 2 * rE + 1).min(axis=1)
    F[F == empty] = l_lo - 1
    return F


# ---------------------------------------------------------------------- the arrays of the per-reading query
#: largest dense decision array (bytes: one per lattice point of the tile-aligned box of D) the table query reads;
#: beyond it (a D with far outliers) the query binary-searches the table's tiles instead. Also the bound (in bytes
#: of int64 entries) of the grid's dense cell directory.
DENSE_LIMIT = 1 << 25

#: The table query's params (see kernels.py: ``contact_table_output``), in the order its kernel unpacks them:
#: dE, dL (floats); fe_lo .. fl_hi: E/dE and L/dL bounds of the box of D (a reading rounds into the box iff its
#: quotients lie within them; NaN and inf do not); base, NL: the dense array's index of (qe, ql) is
#: qe * NL + ql - base; nonc: bool, True = not contact (empty unless ``dense``); above: the ``side`` option; floor:
#: the ``above`` floor F indexed by qe - e_lo (empty for ``both``); sh, keys, bits: the table's tiles (searched when
#: not ``dense``); absent: the decision of a lattice point of the box in no stored tile (contact iff T > 0);
#: w: the ``e_slack`` in E lattice steps (0: none), be_lo, be_hi: the E range of the box of D. With w > 0 the box's
#: E bounds fe_lo, fe_hi, e_lo and the floor are those of the box widened by w along E; a reading at qe is not
#: contact iff some qe + d, |d| <= w, within be_lo .. be_hi, is not (docs/guide/contact.md, "The self-lock zone").
TableQuery = namedtuple("TableQuery", "dE dL fe_lo fe_hi fl_lo fl_hi base NL nonc dense above floor e_lo sh keys bits "
                                      "absent w be_lo be_hi")
#: The grid query's params (kernels.py: ``contact_grid_output``); fields as TableQuery's and :class:`Grid`'s.
GridQuery = namedtuple("GridQuery", "dE dL fe_lo fe_hi fl_lo fl_hi A B cE cL R2 T ce0 cl0 ncl dense gstart pkeys gx gy "
                                    "above floor e_lo w be_lo be_hi")


def round_bounds(lo: int, hi: int) -> tuple[float, float]:
    """(f_lo, f_hi): round(f) (half to even, as Python's and numba's ``round``) lies in [lo, hi] iff
    f_lo <= f <= f_hi (False for NaN). lo - 0.5 rounds to lo iff lo is even (else the bound is the next float up);
    likewise hi + 0.5. Exact for |lo|, |hi| < 2**51 (the box of D lies within 2**31)."""
    f_lo, f_hi = lo - 0.5, hi + 0.5
    if lo % 2:
        f_lo = math.nextafter(f_lo, math.inf)
    if hi % 2:
        f_hi = math.nextafter(f_hi, -math.inf)
    return float(f_lo), float(f_hi)


def _dense_shape(table: LatticeTable, box):
    sh = table.sh
    e_lo, e_hi, l_lo, l_hi = box
    te0, te1, tl0, tl1 = e_lo >> sh, e_hi >> sh, l_lo >> sh, l_hi >> sh
    return te0, tl0, te1 - te0 + 1, tl1 - tl0 + 1


def dense_size(table: LatticeTable, box) -> int:
    """Bytes of the table query's dense decision array (0 when the query searches the tiles instead)."""
    _, _, nte, ntl = _dense_shape(table, box)
    n = nte * ntl << (2 * table.sh)
    return n if n <= DENSE_LIMIT else 0


def dense_decisions(table: LatticeTable, box, absent: bool):
    """The table as one bool array over the tile-aligned box of D: (nonc, base, NL), True = not contact at
    nonc[qe * NL + ql - base]; lattice points in no stored tile hold ``not absent``. None when the array would
    exceed DENSE_LIMIT bytes."""
    if not dense_size(table, box):
        return None
    sh = table.sh
    S = 1 << sh
    te0, tl0, nte, ntl = _dense_shape(table, box)
    te1, tl1 = te0 + nte - 1, tl0 + ntl - 1
    grid = np.full((nte, ntl, S * S), not absent, dtype=bool)
    # key = (tile_E << 32) + tile_L: decoded exactly for tile_L in [tl0, tl0 + 2**32); any other stored tile (the
    # ring of candidate tiles around D may reach beyond the box's) decodes outside the box's tiles and is skipped
    te = (table.keys - tl0) >> 32
    tl = table.keys - (te << 32)
    inside = (te >= te0) & (te <= te1) & (tl >= tl0) & (tl <= tl1)
    grid[te[inside] - te0, tl[inside] - tl0] = np.unpackbits(table.bits[inside], axis=1, count=S * S,
                                                             bitorder="little").astype(bool)
    # tile bit i = (qe & (S-1)) << sh | (ql & (S-1)): rows E, columns L within the tile
    nonc = grid.reshape(nte, ntl, S, S).transpose(0, 2, 1, 3).reshape(nte * S * ntl * S)
    NL = ntl * S
    return np.ascontiguousarray(nonc), int((te0 * S) * NL + tl0 * S), int(NL)


def _widened(model, above: bool, w: int, floor):
    """(e_lo, e_hi) of the box of D widened by w along E, their quotient bounds, and the floor over it."""
    b_lo, b_hi, l_lo, l_hi = model.box_
    e_lo, e_hi = b_lo - w, b_hi + w
    if floor is None:
        floor = (lower_envelope(model.U_, model.lattice, model.R_, (e_lo, e_hi, l_lo, l_hi), w) if above
                 else np.zeros(0, np.int64))
    return e_lo, e_hi, round_bounds(e_lo, e_hi), np.ascontiguousarray(floor, dtype=np.int64)


def table_query(model, above: bool, floor=None, w: int = 0) -> TableQuery:
    """The table query's params for a fitted model (``above``: the ``side: above`` floor is read; ``w``: the
    ``e_slack`` in E lattice steps)."""
    b_lo, b_hi, l_lo, l_hi = model.box_
    e_lo, e_hi, (fe_lo, fe_hi), floor = _widened(model, above, w, floor)
    fl_lo, fl_hi = round_bounds(l_lo, l_hi)
    t = model.table_
    absent = bool(model.T_ > 0)
    dense = model._dense_decisions()
    if dense is None:
        nonc, base, NL = np.zeros(0, dtype=bool), 0, 0
    else:
        nonc, base, NL = dense
    return TableQuery(float(model.lattice.dE), float(model.lattice.dL), fe_lo, fe_hi, fl_lo, fl_hi, base, NL, nonc,
                      dense is not None, bool(above), floor, int(e_lo),
                      int(t.sh), np.ascontiguousarray(t.keys, dtype=np.int64),
                      np.ascontiguousarray(t.bits, dtype=np.uint8), absent, int(w), int(b_lo), int(b_hi))


def grid_query(model, above: bool, floor=None, w: int = 0) -> GridQuery:
    """The grid query's params for a fitted model (``w`` as :func:`table_query`'s)."""
    b_lo, b_hi, l_lo, l_hi = model.box_
    e_lo, e_hi, (fe_lo, fe_hi), floor = _widened(model, above, w, floor)
    fl_lo, fl_hi = round_bounds(l_lo, l_hi)
    g = model.grid_
    if g.R2 >= 1 << 62 or max(abs(e_lo), abs(e_hi), abs(l_lo), abs(l_hi)) * max(g.A, g.B) >= 1 << 31:
        raise ParameterError("ContactDetector: tEps or D too large for the grid index (squared distances would "
                             "overflow int64); use index: table")
    return GridQuery(float(model.lattice.dE), float(model.lattice.dL), fe_lo, fe_hi, fl_lo, fl_hi, g.A, g.B, g.cE,
                     g.cL, g.R2, g.T, g.ce0, g.cl0, g.ncl, g.dense, g.gstart, g.pkeys, g.gx, g.gy, bool(above),
                     floor, int(e_lo), int(w), int(b_lo), int(b_hi))
