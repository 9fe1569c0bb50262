"""Fingertip contact detection: Algorithm 1 (DBSCAN parameter tuning) and Algorithm 2 (real-time detector).

docs/method.md section 3 states these conventions and why. Conventions (the paper's variants selectable):

- **Lattice.** Data are rounded to the resolution (dE, dL) and stored as integer lattice indices (iE, iL); duplicates
  are removed (the paper's cleaning). Distances are compared as exact integer squares in a base unit ``u`` with
  dE = A*u and dL = B*u (A, B integers; 0.01/0.01 gives A = B = 1): d^2 = A^2 dIE^2 + B^2 dIL^2. Eps lives on the
  DeltaEps = max(dE, dL) grid, Eps = k * DeltaEps, so Eps^2 = (k*max(A, B))^2 exactly. The metric is Euclidean on
  [E, L] with 1 mm == 1 N (no axis weights; rescale L before fitting to weight it).
- **Count rule** (``count_rule``): a point is core when its number of *other* points within Eps (closed ball) is
  >= m (``ge_others``, default; sklearn ``min_samples = m + 1``), > m (``gt_others``; ``m + 2``), or when the count
  including itself is >= m (``ge_incl_self``; ``m``). Algorithm 2 uses the same rule: a real-time point x is
  contact iff, appended to D, it would not be core, i.e. n_D(x; tEps) < threshold(tMinPts).
- **Algorithm 1** (``method``): ``literal`` runs scikit-learn's DBSCAN in the paper's loop (line 7 with *or*);
  ``fast`` returns the identical (Eps, MinPts, number of checks) using monotonicity: Eps is the smallest grid value at
  which MinPts = 1 passes (found from the Euclidean MST of D via a Delaunay triangulation, then verified exactly), and
  MinPts the largest passing m <= MaxPts at that Eps (bisection). Each check is exact: neighbour pairs from a k-d tree
  (a superset radius), filtered by integer squared distance; cores, connected components of core-core pairs, noise.
  tEps = RoundUp(Eps * FoS_eps) on the DeltaEps grid, tMinPts = max(1, RoundDown(MinPts * FoS_pts)); FoS values are
  read as exact decimals (1.1 means 11/10), so no float drift changes a rounding.
- **Algorithm 2.** Real-time points are rounded to the lattice (the sensors are quantised) and never appended to D.
  Two indices, both exact: ``table`` (default), a precomputed lattice table of the decision for every lattice point
  within tEps of D, held as 32x32 bit tiles in a dict (pure-Python lookup, well under 2 us a call); tiles absent from
  the table hold no D point within tEps, so they are contact. The table is built from exact integer counts (row
  prefix sums over the tEps disc); a saved model also stores it, under a digest of D, the parameters and the
  table, and a load uses it only when every check passes (else it is rebuilt; see ``_stored_table``). ``grid``,
  the paper's algorithm literally: a uniform grid with cells of at least tEps (a guaranteed superset of the
  tEps-ball in the 3x3 block), check round 1 on the candidate count, then exact counting with early exit.
- Non-finite real-time inputs give contact = True (fail-safe: the finger stops).
- **Side** (the detector's ``side``): ``both`` (default, the paper's form) flags any reading outside the band of D;
  ``above`` does not flag one that lies below the band: iL < F(iE), F(iE) = the smallest iL of the D points with
  |iE_D - iE| <= rE = floor(R / A) (the E reach of the tEps disc; no such point: nothing is below). A contact only
  raises L, so it never produces such a reading. Readings outside the box (non-finite, far) stay contact.
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

from sim.block import Block, Port, check_choice, check_int, check_positive, is_scalar_mode
from sim.errors import DataError, ParameterError

__all__ = ["ContactDetector"]

COUNT_RULES = ("ge_others", "gt_others", "ge_incl_self")
_RULE_OFFSET = {"ge_others": 0, "gt_others": 1, "ge_incl_self": -1}
METHODS = ("fast", "literal")
FORMAT = "graspsim-contact-model/1"
#: the stored lattice table's layout; change it whenever LatticeTable's arrays or their meaning change
TABLE_FORMAT = "graspsim-lattice-table/1"
#: the model file's optional entries holding the lattice table (older files have none of them)
TABLE_ENTRIES = ("table_digest", "table_keys", "table_bits", "table_self_counts")
_log = logging.getLogger("graspsim.contact")
_MAX_PAIRS = 60_000_000
_COORD_LIMIT = 2 ** 30


def _exact(x) -> Fraction:
    """A float read as the decimal the user wrote (0.01 -> 1/100, 1.1 -> 11/10)."""
    return Fraction(repr(float(x))).limit_denominator(10 ** 6)


def threshold(m: int, count_rule: str) -> int:
    """Minimum number of *other* points within Eps for a point to be core under ``count_rule``."""
    return m + _RULE_OFFSET[count_rule]


def sklearn_min_samples(m: int, count_rule: str) -> int:
    """scikit-learn's ``min_samples`` (which counts the point itself) equivalent to MinPts = m under ``count_rule``."""
    return threshold(m, count_rule) + 1


class Lattice:
    """The integer lattice of a resolution (dE, dL): base unit u, dE = A u, dL = B u, DeltaEps = M u."""

    def __init__(self, resolution, who="ContactModel"):
        try:
            dE, dL = (float(r) for r in resolution)
        except (TypeError, ValueError):
            raise ParameterError(f"{who}: resolution must be two numbers (dE mm, dL N), got {resolution!r}") from None
        for name, v in (("resolution[0] (dE)", dE), ("resolution[1] (dL)", dL)):
            if not math.isfinite(v) or v <= 0:
                raise ParameterError(f"{who}: {name} must be a finite number > 0, got {v}")
        self.dE, self.dL = dE, dL
        fe, fl = _exact(dE), _exact(dL)
        if fe == 0 or fl == 0:
            raise ParameterError(f"{who}: resolution {resolution!r} is too small")
        g = Fraction(math.gcd(fe.numerator * fl.denominator, fl.numerator * fe.denominator),
                     fe.denominator * fl.denominator)
        self.unit = g
        self.A = int(fe / g)
        self.B = int(fl / g)
        self.M = max(self.A, self.B)
        self.delta_eps = fe if self.A >= self.B else fl        # exact DeltaEps = max(dE, dL)

    def eps(self, k: int) -> float:
        return float(k * self.delta_eps)

    def index(self, E, L):
        """Integer lattice indices of arrays E, L (round half to even)."""
        iE = np.rint(np.asarray(E, dtype=float) / self.dE)
        iL = np.rint(np.asarray(L, dtype=float) / self.dL)
        return iE.astype(np.int64), iL.astype(np.int64)


# ---------------------------------------------------------------------- data
def lattice_points(points, lattice: Lattice, who="ContactModel") -> tuple[np.ndarray, int]:
    """Validate ``points`` (n, 2) [E, L], round to the lattice and de-duplicate: (unique int64 (m, 2), n_raw)."""
    try:
        P = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{who}: points must be numbers, an (n, 2) array of [E, L]") from None
    if P.ndim != 2 or P.shape[1] != 2:
        raise DataError(f"{who}: points must be an (n, 2) array of [E, L], got shape {P.shape}")
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"{who}: point {i} is not finite ({P[i, 0]!r}, {P[i, 1]!r}); remove NaN/inf rows")
    iE, iL = lattice.index(P[:, 0], P[:, 1])
    lim = _COORD_LIMIT // max(lattice.A, lattice.B)
    if P.shape[0] and (np.abs(iE).max() >= lim or np.abs(iL).max() >= lim):
        raise DataError(f"{who}: values too large for resolution {lattice.dE, lattice.dL} "
                        f"(lattice index beyond {lim}); check the units")
    U = np.unique(np.column_stack([iE, iL]), axis=0)
    if U.shape[0] < 2:
        raise DataError(f"{who}: need at least 2 distinct points after rounding to the resolution, "
                        f"got {U.shape[0]} (from {P.shape[0]} rows)")
    return U, int(P.shape[0])


def _sorted_unique_rows(U: np.ndarray) -> bool:
    """True iff the rows of the int (n, 2) array U are strictly increasing in lexicographic order (iE, then iL):
    U is then exactly ``np.unique(U, axis=0)`` (distinct rows in that order). Linear, no copy of U."""
    e, l = U[:, 0], U[:, 1]
    e0, e1 = e[:-1], e[1:]
    return bool(np.all((e0 < e1) | ((e0 == e1) & (l[:-1] < l[1:]))))


def _coords(U: np.ndarray, lat: Lattice) -> np.ndarray:
    """Integer coordinates in base units (int64, (n, 2))."""
    return U * np.array([lat.A, lat.B], dtype=np.int64)


# ---------------------------------------------------------------------- exact neighbourhood checks (fast Alg. 1)
class _Pairs:
    """All pairs within radius R (base units, exact integer squared distances) from one k-d tree query."""

    def __init__(self, X: np.ndarray, tree, R: int):
        self.n = X.shape[0]
        self.R = R
        sample = X[np.random.default_rng(0).integers(0, self.n, min(self.n, 256))].astype(float)
        est = float(np.mean(tree.query_ball_point(sample, R + 0.5, return_length=True))) * self.n / 2
        if est > _MAX_PAIRS:
            raise DataError(f"Algorithm 1: about {est:,.0f} neighbour pairs at this Eps; D has far outliers "
                            "or the resolution does not match the units (set eps_max to stop earlier)")
        pr = tree.query_pairs(R + 0.5, output_type="ndarray")
        d = X[pr[:, 0]] - X[pr[:, 1]]
        d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        keep = d2 <= R * R
        self.i = pr[keep, 0].astype(np.int64)
        self.j = pr[keep, 1].astype(np.int64)
        self.d2 = d2[keep]
        self._counts = None

    def within(self, R: int) -> "_Pairs":
        sub = object.__new__(_Pairs)
        sub.n, sub.R = self.n, R
        keep = self.d2 <= R * R
        sub.i, sub.j, sub.d2 = self.i[keep], self.j[keep], self.d2[keep]
        sub._counts = None
        return sub

    def counts(self) -> np.ndarray:
        if getattr(self, "_counts", None) is None:
            self._counts = np.bincount(self.i, minlength=self.n) + np.bincount(self.j, minlength=self.n)
        return self._counts

    def noise_free(self, c: int) -> bool:
        """Cheap necessary condition: at least one core and every non-core point has a core neighbour."""
        core = self.counts() >= c
        if not core.any():
            return False
        if core.all():
            return True
        has = core.copy()
        has[self.i[core[self.j]]] = True
        has[self.j[core[self.i]]] = True
        return bool(has.all())

    def dbscan(self, c: int, counts=None):
        """(n_cluster, n_outlier, core mask, labels) of DBSCAN with core <=> other-count >= c."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        counts = self.counts() if counts is None else counts
        core = counts >= c
        n = self.n
        labels = np.full(n, -1, dtype=np.int64)
        if not core.any():
            return 0, n, core, labels
        ci, cj = core[self.i], core[self.j]
        both = ci & cj
        g = coo_matrix((np.ones(int(both.sum()), dtype=np.int8), (self.i[both], self.j[both])), shape=(n, n))
        _, lab = connected_components(g, directed=False)
        core_lab = lab[core]
        uniq, inv = np.unique(core_lab, return_inverse=True)
        labels[core] = inv
        # border points: take the label of one core neighbour
        bi = self.i[cj & ~ci]
        bj = self.j[cj & ~ci]
        labels[bi] = labels[bj]
        bj2 = self.j[ci & ~cj]
        bi2 = self.i[ci & ~cj]
        labels[bj2] = labels[bi2]
        return int(uniq.size), int((labels < 0).sum()), core, labels

    def passes(self, c: int, counts=None) -> bool:
        if not self.noise_free(c):
            return False
        nc, no, _, _ = self.dbscan(c, counts)
        return nc == 1 and no == 0


def _mst_max_sq(X: np.ndarray) -> int | None:
    """Squared longest edge of a Euclidean MST of X (int coords), from a Delaunay triangulation; None if unusable.

    Every edge of the complete graph is bridged in any Delaunay triangulation by a path of edges no longer than it
    (Gabriel argument), so the bottleneck value is exact; the caller still verifies it with exact checks.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
    n = X.shape[0]
    if n <= 2:
        d = X[1] - X[0]
        return int(d @ d)
    try:
        from scipy.spatial import Delaunay
        tri = Delaunay(X.astype(float))
    except Exception:       # QhullError: collinear / degenerate input
        return _collinear_mst_max_sq(X)
    s = tri.simplices
    e = np.vstack([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    d = X[e[:, 0]] - X[e[:, 1]]
    w = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]).astype(float)
    g = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    if connected_components(g, directed=False)[0] != 1:
        return None
    mst = minimum_spanning_tree(g)
    return int(mst.data.max())


def _collinear_mst_max_sq(X: np.ndarray) -> int | None:
    d = X - X[0]
    far = d[np.argmax(np.abs(d).sum(axis=1))]
    cross = d[:, 0] * far[1] - d[:, 1] * far[0]
    if np.any(cross != 0):
        return None
    order = np.argsort(d @ far, kind="stable")
    s = np.diff(X[order], axis=0)
    return int((s[:, 0] * s[:, 0] + s[:, 1] * s[:, 1]).max())


def _n_checks(k: int, m: int, max_pts: int) -> int:
    """Number of DBSCAN checks the paper's loop makes before it stops at (k, m)."""
    return (k - 1) * max_pts + (max_pts - m + 1)


def tune_fast(U, lat: Lattice, max_pts: int, count_rule="ge_others", eps_max=None):
    """Algorithm 1, exact fast path. Returns dict(k, m, n_checks, n_evals)."""
    from scipy.spatial import cKDTree
    X = _coords(U, lat)
    M = lat.M
    n = X.shape[0]
    c1 = threshold(1, count_rule)
    if c1 > n - 1:
        raise DataError(f"Algorithm 1: count_rule {count_rule!r} needs at least {c1 + 1} distinct points, got {n}")
    k_guard = _k_guard(X, lat, eps_max)
    sq = _mst_max_sq(X)
    if sq is None:
        k0 = 1
    else:
        r = math.isqrt(sq)
        r += r * r < sq
        k0 = max(1, -(-r // M))
    _check_guard(k0 if sq is not None else 1, k_guard, lat, eps_max)
    tree = cKDTree(X.astype(float))
    evals = 0
    cache: dict[int, _Pairs] = {}

    def pairs(k):
        if k not in cache:
            big = [kk for kk in cache if kk >= k]
            cache[k] = cache[min(big)].within(k * M) if big else _Pairs(X, tree, k * M)
        return cache[k]

    def ok(k, m):
        nonlocal evals
        evals += 1
        return pairs(k).passes(threshold(m, count_rule))

    # smallest k at which m = 1 passes: bracket [lo fails, hi passes]. With c(1) <= 1 and the MST hint, k0 passes
    # without a check: the spanning tree's edges are real pairs no longer than k0 * DeltaEps, so the graph is
    # connected and every point has a neighbour.
    lo, hi = 0, None
    if (sq is not None and c1 <= 1) or ok(k0, 1):
        hi = k0
        if k0 > 1:
            pairs(k0)                   # one k-d tree query serves k0 - 1 and the MinPts search at k0
            if ok(k0 - 1, 1):          # the MST hint was not tight: search below it
                hi = k0 - 1
            else:
                lo = k0 - 1
    else:
        lo, step = k0, 1
        while hi is None:
            k = lo + step
            _check_guard(k, k_guard, lat, eps_max)
            if ok(k, 1):
                hi = k
            else:
                lo, step = k, step * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid, 1):
            hi = mid
        else:
            lo = mid
    k = hi
    _check_guard(k, k_guard, lat, eps_max)
    # largest passing m <= MaxPts at that k
    if ok(k, max_pts):
        m = max_pts
    else:
        mlo, mhi = 1, max_pts
        while mhi - mlo > 1:
            mid = (mlo + mhi) // 2
            if ok(k, mid):
                mlo = mid
            else:
                mhi = mid
        m = mlo
    return {"k": k, "m": m, "n_checks": _n_checks(k, m, max_pts), "n_evals": evals}


def _k_guard(X, lat, eps_max):
    """Largest k the loop may reach: eps_max, or the diameter bound (at Eps >= diameter every point is core)."""
    if eps_max is not None:
        return int(math.floor(Fraction(repr(float(eps_max))) / lat.delta_eps))
    span = X.max(axis=0) - X.min(axis=0)
    diam = math.isqrt(int(span[0]) ** 2 + int(span[1]) ** 2) + 1
    return -(-diam // lat.M) + 1


def _check_guard(k, k_guard, lat, eps_max):
    if k > k_guard:
        what = f"eps_max = {eps_max}" if eps_max is not None else "the diameter of D"
        raise DataError(f"Algorithm 1: Eps would exceed {what} (reached Eps = {lat.eps(k):g} without one cluster "
                        "and no outliers); check the units, the resolution or the data")


def tune_literal(U, lat: Lattice, max_pts: int, count_rule="ge_others", eps_max=None, progress=None):
    """Algorithm 1 as printed, with scikit-learn's DBSCAN in the loop (the reference). dict(k, m, n_checks)."""
    from sklearn.cluster import DBSCAN
    X = _coords(U, lat)
    n = X.shape[0]
    c1 = threshold(1, count_rule)
    if c1 > n - 1:
        raise DataError(f"Algorithm 1: count_rule {count_rule!r} needs at least {c1 + 1} distinct points, got {n}")
    k_guard = _k_guard(X, lat, eps_max)
    Xf = X.astype(float)
    m, k, checks = max_pts, 1, 0
    while True:
        labels = DBSCAN(eps=float(k * lat.M), min_samples=sklearn_min_samples(m, count_rule),
                        algorithm="kd_tree").fit(Xf).labels_
        checks += 1
        if progress:
            progress(checks, k, m)
        n_cluster = np.unique(labels[labels >= 0]).size
        n_outlier = int((labels == -1).sum())
        if n_cluster != 1 or n_outlier != 0:          # line 7: "or"
            if m > 1:
                m -= 1
            else:
                k += 1
                m = max_pts
                _check_guard(k, k_guard, lat, eps_max)
        else:
            break
    return {"k": k, "m": m, "n_checks": checks, "n_evals": checks}


# ---------------------------------------------------------------------- Algorithm 2 indices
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
        self._make_tiles()

    @classmethod
    def from_arrays(cls, R: int, T: int, sh: int, keys, bits, self_counts) -> "LatticeTable":
        """A table from its arrays (as stored by ``ContactModel.save``); the caller has checked them."""
        t = object.__new__(cls)
        t.R, t.T, t.sh = R, T, sh
        t.keys, t.bits, t.self_counts = keys, bits, self_counts
        t._make_tiles()
        return t

    def _make_tiles(self):
        self.tiles = {k: bytes(b) for k, b in zip(self.keys.tolist(), self.bits)}

    def nbytes(self) -> int:
        """Memory of the index: the bit tiles (bytes objects), the dict, and the array copy used for batches."""
        import sys
        return int(self.bits.nbytes + self.keys.nbytes + sum(sys.getsizeof(v) for v in self.tiles.values())
                   + sys.getsizeof(self.tiles) + 28 * len(self.tiles))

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
    """Uniform grid with cells of at least tEps per axis (lattice steps): the 3x3 block is a superset of the ball."""

    def __init__(self, U: np.ndarray, lat: Lattice, R: int, T: int):
        self.R2, self.T = R * R, T
        self.A, self.B = lat.A, lat.B
        self.cE = max(1, R // lat.A)
        self.cL = max(1, R // lat.B)
        X = _coords(U, lat)
        cells: dict = {}
        for (ie, il), (x, y) in zip(U.tolist(), X.tolist()):
            cells.setdefault((ie // self.cE, il // self.cL), []).append((x, y))
        self.cells = cells

    def nbytes(self) -> int:
        import sys
        return int(sys.getsizeof(self.cells) + sum(sys.getsizeof(v) + 64 * len(v) for v in self.cells.values()))

    def contact(self, qe: int, ql: int) -> bool:
        T = self.T
        if T <= 0:
            return False
        ce, cl = qe // self.cE, ql // self.cL
        get = self.cells.get
        cand = [c for c in (get((ce + a, cl + b)) for a in (-1, 0, 1) for b in (-1, 0, 1)) if c]
        if sum(len(c) for c in cand) < T:          # check round 1 (sound: superset)
            return True
        x0, y0, R2, n = qe * self.A, ql * self.B, self.R2, 0
        for c in cand:                              # check round 2, exact, early exit
            for x, y in c:
                dx, dy = x - x0, y - y0
                if dx * dx + dy * dy <= R2:
                    n += 1
                    if n >= T:
                        return False
        return True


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


def _stored_table(stored: dict, model: "ContactModel", U: np.ndarray) -> "LatticeTable | None":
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


def _stored_table_problem(stored: dict, model: "ContactModel", U: np.ndarray) -> str | None:
    """Why the stored table's entries cannot be used (one phrase), or None (see :func:`_stored_table`)."""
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


SIDES = ("both", "above")


def lower_envelope(U: np.ndarray, lat: Lattice, R: int, box) -> np.ndarray:
    """The ``above`` side's floor: F[iE - e_lo], iE = e_lo .. e_hi (the box of D), is the smallest iL of the D
    points with |iE_D - iE| <= R // A (A |dIE| <= R: the E reach of the tEps disc); a reading is below the band iff
    iL < F. Where no D point lies in that strip, F = l_lo - 1: nothing there is below the band. int64, exact."""
    e_lo, e_hi, l_lo, l_hi = box
    rE = R // lat.A
    empty = l_hi + 1
    col = np.full(e_hi - e_lo + 1 + 2 * rE, empty, dtype=np.int64)     # column minima, padded by rE each side
    np.minimum.at(col, U[:, 0] - e_lo + rE, U[:, 1])
    F = np.lib.stride_tricks.sliding_window_view(col, 2 * rE + 1).min(axis=1)
    F[F == empty] = l_lo - 1
    return F


# ---------------------------------------------------------------------- the model
class ContactModel:
    """A per-finger contact model: Algorithm 1 fits (tEps, tMinPts) on non-contact data D; Algorithm 2 answers.

    Parameters
    ----------
    max_pts : int
        Upper end of the MinPts tuning range (>= 1). 20-50 is a good range: MinPts often comes out equal to a smaller MaxPts.
    fos : float
        Safety factor for both outputs (paper-faithful, default 1.5).
    fos_eps, fos_pts : float or None
        Separate safety factors for tEps and tMinPts (docs/method.md section 3); default: ``fos``.
    resolution : (float, float)
        Lattice steps (dE mm, dL N); DeltaEps = max of the two.
    count_rule : str
        ``ge_others`` (default; sklearn min_samples = MinPts + 1), ``gt_others`` or ``ge_incl_self``.
    method : str
        Algorithm 1 implementation: ``fast`` (default, exact) or ``literal`` (sklearn DBSCAN in the loop).
    eps_max : float or None
        Eps guard: raise instead of growing Eps beyond this (default: the diameter of D, which always suffices).

    Learned attributes: ``eps_``, ``min_pts_``, ``t_eps_``, ``t_min_pts_``, ``n_points_`` (distinct lattice points),
    ``n_raw_points_``, ``n_checks_`` (checks the paper's loop makes), ``n_evals_`` (checks actually run),
    ``fit_seconds_``, ``table_source_`` (``built`` from D, ``stored``: read from the model file, or ``rebuilt (why)``
    when the file's table failed a check), ``loo_contact_fraction_`` (Algorithm 2 on D's own points,
    leave-one-out; docs/method.md section 3, "criterion mismatch"), ``index_bytes_``.
    """

    def __init__(self, max_pts=20, fos=1.5, fos_eps=None, fos_pts=None, resolution=(0.01, 0.01),
                 count_rule="ge_others", method="fast", eps_max=None):
        who = "ContactModel"
        self.max_pts = check_int(who, "max_pts", max_pts, minimum=1)
        self.fos = check_positive(who, "fos", fos)
        self.fos_eps = self.fos if fos_eps is None else check_positive(who, "fos_eps", fos_eps)
        self.fos_pts = self.fos if fos_pts is None else check_positive(who, "fos_pts", fos_pts)
        self.lattice = Lattice(resolution, who)
        self.resolution = (self.lattice.dE, self.lattice.dL)
        self.count_rule = check_choice(who, "count_rule", count_rule, COUNT_RULES)
        self.method = check_choice(who, "method", method, METHODS)
        self.eps_max = None if eps_max is None else check_positive(who, "eps_max", eps_max)
        self._fitted = False

    def get_params(self) -> dict:
        return {"max_pts": self.max_pts, "fos": self.fos, "fos_eps": self.fos_eps, "fos_pts": self.fos_pts,
                "resolution": self.resolution, "count_rule": self.count_rule, "method": self.method,
                "eps_max": self.eps_max}

    # -------------------------------------------------------------- Algorithm 1
    def fit(self, points, progress=None) -> "ContactModel":
        """Tune (tEps, tMinPts) on non-contact data ``points`` ((n, 2) [E, L]); returns self."""
        t0 = time.perf_counter()
        U, n_raw = lattice_points(points, self.lattice)
        tune = tune_fast if self.method == "fast" else tune_literal
        kw = {"progress": progress} if self.method == "literal" else {}
        res = tune(U, self.lattice, self.max_pts, self.count_rule, self.eps_max, **kw)
        self._set(U, n_raw, res["k"], res["m"], res["n_checks"], res["n_evals"])
        self.fit_seconds_ = time.perf_counter() - t0
        return self

    def _set(self, U, n_raw, k, m, n_checks, n_evals, tk=None, tm=None, stored=None):
        lat = self.lattice
        fe, fp = _exact(self.fos_eps), _exact(self.fos_pts)
        self.U_ = U
        self.n_points_, self.n_raw_points_ = int(U.shape[0]), int(n_raw)
        self.eps_k_, self.min_pts_ = int(k), int(m)
        if tk is None:
            tk = max(1, -((-k * fe.numerator) // fe.denominator))       # RoundUp(Eps*FoS) on the DeltaEps grid
        if tm is None:
            tm = max(1, (m * fp.numerator) // fp.denominator)           # RoundDown(MinPts*FoS), clamp >= 1
        self.t_eps_k_, self.t_min_pts_ = int(tk), int(tm)
        self.eps_ = lat.eps(self.eps_k_)
        self.t_eps_ = lat.eps(self.t_eps_k_)
        self.delta_eps_ = float(lat.delta_eps)
        self.n_checks_, self.n_evals_ = int(n_checks), int(n_evals)
        self.R_ = self.t_eps_k_ * lat.M                  # tEps in base units
        self.T_ = threshold(self.t_min_pts_, self.count_rule)
        self._build_index(stored)
        self._fitted = True

    def _build_index(self, stored=None):
        """The lattice table: the one stored in the model file (``stored``: its entries, from :meth:`load`) when it
        passes every check of :func:`_stored_table`, else built from D. ``table_source_`` says which."""
        table = None if stored is None else _stored_table(stored, self, self.U_)
        if table is None:
            if stored is None:
                self.table_source_ = "built"
            table = LatticeTable(self.U_, self.lattice, self.R_, self.T_)
        self.table_ = table
        self._grid = None
        self._tiles = self.table_.tiles
        self._sh = self.table_.sh
        self._mask = (1 << self.table_.sh) - 1
        self.index_bytes_ = self.table_.nbytes()
        self.index_tiles_ = len(self._tiles)
        # Lattice indices farther than tEps from D's bounding box have no neighbour in D: they are contact (the
        # exact answer whenever tMinPts >= 1, and the fail-safe one in any case). Checking this box first keeps
        # every other query inside the table's tile range, so no absurd reading can alias another tile.
        rE, rL = self.R_ // self.lattice.A, self.R_ // self.lattice.B
        self.box_ = (int(self.U_[:, 0].min()) - rE, int(self.U_[:, 0].max()) + rE,
                     int(self.U_[:, 1].min()) - rL, int(self.U_[:, 1].max()) + rL)
        # leave-one-out on D's own points: the others number self_count - 1
        self.loo_contact_count_ = int(np.sum(self.table_.self_counts - 1 < self.T_))
        self.loo_contact_fraction_ = self.loo_contact_count_ / self.U_.shape[0]
        self._kernel = _make_scalar_kernel(self)

    def _need_fit(self):
        if not self._fitted:
            raise ParameterError("ContactModel: not fitted yet; call fit(points) or ContactModel.load(path)")

    @property
    def grid_(self) -> Grid:
        self._need_fit()
        if self._grid is None:
            self._grid = Grid(self.U_, self.lattice, self.R_, self.T_)
        return self._grid

    # -------------------------------------------------------------- Algorithm 2
    def is_contact(self, E, L, index="table"):
        """Algorithm 2: True where (E, L) is a contact point. Scalars give a bool, arrays a bool array.

        A reading that is NaN or infinite, or farther than tEps from the bounding box of D (e.g. a load cell
        reading of 1e9 N), is contact: fail-safe, and exact for such far points whenever tMinPts >= 1.
        """
        self._need_fit()
        if is_scalar_mode(E) and is_scalar_mode(L):
            if index == "grid":
                return _grid_query(self.grid_, self.lattice.dE, self.lattice.dL, self.box_)(E, L)
            return self._kernel(E, L)
        qE, qL, inside = self.lattice_indices(*np.broadcast_arrays(np.asarray(E, dtype=float),
                                                                  np.asarray(L, dtype=float)))
        return self.band_contact(qE, qL, index) | ~inside

    def band_contact(self, qE, qL, index="table"):
        """Arrays of lattice indices (from :meth:`lattice_indices`) -> fewer than tMinPts points of D within tEps,
        through the table or the candidate grid; readings outside the box of D are the caller's to decide."""
        if index == "grid":
            g = self.grid_
            return np.array([g.contact(a, b) for a, b in zip(qE.ravel().tolist(), qL.ravel().tolist())],
                            dtype=bool).reshape(qE.shape)
        if self.T_ <= 0:
            return np.zeros(qE.shape, dtype=bool)
        return ~self.table_.noncontact(qE, qL)

    def lattice_indices(self, E, L):
        """(qE, qL, inside): int64 lattice indices of float arrays, 0 where the reading is outside the box of D
        (see :meth:`is_contact`), and the mask of the readings inside it (NaN and inf are outside)."""
        e_lo, e_hi, l_lo, l_hi = self.box_
        with np.errstate(over="ignore", invalid="ignore"):
            fE = np.rint(np.asarray(E, dtype=float) / self.lattice.dE)
            fL = np.rint(np.asarray(L, dtype=float) / self.lattice.dL)
            inside = (fE >= e_lo) & (fE <= e_hi) & (fL >= l_lo) & (fL <= l_hi)
        return (np.where(inside, fE, 0.0).astype(np.int64), np.where(inside, fL, 0.0).astype(np.int64), inside)

    def contact_scalar(self, E, L) -> bool:
        """The pure-Python fast path for one point (floats)."""
        return self._kernel(E, L)

    def neighbour_counts(self, E, L) -> np.ndarray:
        """Brute-force n_D((E, L); tEps) for arrays (exact integer arithmetic; the reference, O(|D|) per query).

        Readings outside the box of D (see :meth:`is_contact`), NaN and inf included, have no neighbour: 0.
        Inside it every coordinate is below 2**31, so each squared difference fits int64; the test
        ``dx^2 <= R^2 - dy^2`` never forms the sum, which could overflow.
        """
        self._need_fit()
        qE, qL, inside = self.lattice_indices(np.atleast_1d(E), np.atleast_1d(L))
        X = _coords(self.U_, self.lattice)
        Q = np.column_stack([qE * self.lattice.A, qL * self.lattice.B])
        R2 = self.R_ * self.R_
        out = np.empty(Q.shape[0], dtype=np.int64)
        for s in range(0, Q.shape[0], 256):
            d = X[None, :, :] - Q[s:s + 256, None, :]
            dy2 = d[..., 1] * d[..., 1]
            out[s:s + 256] = ((dy2 <= R2) & (d[..., 0] * d[..., 0] <= R2 - dy2)).sum(axis=1)
        return np.where(inside, out, 0)

    def points(self) -> np.ndarray:
        """D as float [E, L] (the distinct lattice points)."""
        self._need_fit()
        return np.column_stack([self.U_[:, 0] * self.lattice.dE, self.U_[:, 1] * self.lattice.dL])

    def summary(self) -> dict:
        self._need_fit()
        return {"eps": self.eps_, "min_pts": self.min_pts_, "t_eps": self.t_eps_, "t_min_pts": self.t_min_pts_,
                "eps_k": self.eps_k_, "t_eps_k": self.t_eps_k_, "delta_eps": self.delta_eps_,
                "n_points": self.n_points_, "n_raw_points": self.n_raw_points_, "n_checks": self.n_checks_,
                "n_evals": self.n_evals_, "method": self.method, "count_rule": self.count_rule,
                "max_pts": self.max_pts, "fos_eps": self.fos_eps, "fos_pts": self.fos_pts,
                "resolution": list(self.resolution), "loo_contact_fraction": self.loo_contact_fraction_,
                "loo_contact_count": self.loo_contact_count_,
                "index_bytes": self.index_bytes_, "index_tiles": self.index_tiles_}

    # -------------------------------------------------------------- persistence (npz, never pickle)
    def save(self, path) -> Path:
        from sim.fileio import atomic_writer
        self._need_fit()
        t = self.table_
        table = (t.keys.astype(np.int64), t.bits.astype(np.uint8), t.self_counts.astype(np.int64))
        arrays = {
            "format": np.array(FORMAT), "count_rule": np.array(self.count_rule), "method": np.array(self.method),
            "D": self.U_.astype(np.int64), "resolution": np.array(self.resolution, dtype=float),
            "ints": np.array([self.max_pts, self.eps_k_, self.min_pts_, self.t_eps_k_, self.t_min_pts_,
                              self.n_raw_points_, self.n_checks_, self.n_evals_], dtype=np.int64),
            "floats": np.array([self.fos, self.fos_eps, self.fos_pts,
                                np.nan if self.eps_max is None else self.eps_max], dtype=float),
            # the lattice table, so that a load need not rebuild it (optional entries; see _stored_table)
            "table_digest": np.array(table_digest(self.U_, self.lattice, self.R_, self.T_, self.t_eps_k_,
                                                  self.t_min_pts_, self.count_rule, *table)),
            "table_keys": table[0], "table_bits": table[1], "table_self_counts": table[2],
        }

        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
        return atomic_writer(path, write)

    @classmethod
    def load(cls, path) -> "ContactModel":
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

    def __repr__(self):
        if not self._fitted:
            return f"ContactModel(max_pts={self.max_pts}, fos_eps={self.fos_eps}, fos_pts={self.fos_pts})"
        return (f"ContactModel(eps={self.eps_:g}, min_pts={self.min_pts_}, t_eps={self.t_eps_:g}, "
                f"t_min_pts={self.t_min_pts_}, n_points={self.n_points_})")


# ---------------------------------------------------------------------- the block
class ContactDetector(Block):
    """Algorithm 2: fingertip contact from the lead-screw position E and the load cell L (docs/method.md section 3).

    Contact is True when (E, L), rounded to the model's lattice, has fewer than tMinPts points of D within tEps
    (count rule as fitted). D is never modified. With ``side: above``, such a reading is not contact when it lies
    below the band: its lattice iL is less than the iL of every D point whose E lies within tEps of its E
    (|iE_D - iE| <= floor(tEps / dE); at least one such point). A fingertip contact only raises L, so it cannot
    produce such a reading (a low load-cell sample does). Readings outside the box of D (NaN, inf, far values) are
    contact either way.

    Parameters
    ----------
    model : str or ContactModel
        A fitted ContactModel or the path of one saved with ``ContactModel.save`` (``graspsim learn-contact``).
    latch : bool
        Once contact, stay contact until the ``reset`` input is True (default False: the paper's stateless form).
    index : str
        ``table`` (precomputed lattice table, default) or ``grid`` (the paper's candidate grid + exact count).
    side : str
        ``both`` (default, the paper's form: any departure from the band is contact) or ``above`` (a departure
        below the band is not contact; docs/method.md section 3).
    """

    inputs = {"E": Port(unit="mm", doc="lead-screw position"), "L": Port(unit="N", doc="load cell")}
    outputs = {"contact": Port(dtype=bool, feedthrough=("E", "L"), doc="contact detected")}
    path_params = ("model",)     # a relative path in a diagram file is relative to that file

    def __init__(self, model=None, latch=False, index="table", side="both"):
        if model is None:
            raise self.error("model is required (a path to a contact model .npz or a ContactModel)")
        if isinstance(model, (str, Path)):
            model = ContactModel.load(model)
        elif not isinstance(model, ContactModel):
            raise self.error(f"model must be a path or a ContactModel, got {type(model).__name__}")
        model._need_fit()
        if not isinstance(latch, (bool, np.bool_)):
            raise self.error(f"latch must be true or false, got {latch!r}")
        self.model = model
        self.latch = bool(latch)
        self.index = check_choice(self, "index", index, ("table", "grid"))
        self.side = check_choice(self, "side", side, SIDES)
        if self.latch:
            self.inputs = {**type(self).inputs,
                           "reset": Port(dtype=bool, default=False, doc="clear the latch")}
            self.outputs = {"contact": Port(dtype=bool, feedthrough=("E", "L", "reset"), doc="contact (latched)")}
        m = model
        # ``above``: the floor F as an int64 array (the ensemble path) and a list of ints (the scalar path)
        self._floor = lower_envelope(m.U_, m.lattice, m.R_, m.box_) if self.side == "above" else None
        floor = None if self._floor is None else self._floor.tolist()
        if self.index == "grid":
            raw = _grid_query(m.grid_, m.lattice.dE, m.lattice.dL, m.box_, floor)
        else:
            raw = m._kernel if floor is None else _make_scalar_kernel(m, floor=floor)
        self._raw = raw
        if self.latch:
            self.scalar_output = self._latched_scalar_output
            self.scalar_update = self._latched_scalar_update
        elif self.index == "grid":
            self.scalar_output = lambda t, x, E, L: raw(E, L)
        else:
            self.scalar_output = _make_scalar_kernel(m, block_signature=True, floor=floor)

    def is_stateless(self) -> bool:
        return not self.latch

    def init(self, n, rng):
        if not self.latch:
            return None
        return [False] if n == 1 else np.zeros(n, dtype=bool)

    def output(self, t, x, E, L, reset=False):
        if is_scalar_mode(E) and is_scalar_mode(L):      # in an ensemble one input may still be a float
            c = bool(self._raw(E, L))
            return c or (self.latch and bool(x[0]) and not reset)
        if self._floor is None:
            c = self.model.is_contact(E, L, index=self.index)
        else:
            c = self._contact_above(E, L)
        if self.latch:
            c = c | (x & ~np.asarray(reset, dtype=bool))
        return c

    def update(self, t, x, E, L, reset=False):
        if not self.latch:
            return x
        if is_scalar_mode(E) and is_scalar_mode(L):
            x[0] = self.output(t, x, E, L, reset)
            return x
        return self.output(t, x, E, L, reset)

    def _contact_above(self, E, L):
        """Arrays, ``side: above``: the model's decision (as :meth:`ContactModel.is_contact`), then a reading outside
        the band is contact unless iL < F(iE); readings outside the box of D are contact."""
        m = self.model
        qE, qL, inside = m.lattice_indices(*np.broadcast_arrays(np.asarray(E, dtype=float),
                                                               np.asarray(L, dtype=float)))
        c = m.band_contact(qE, qL, self.index)
        F = self._floor[np.where(inside, qE - m.box_[0], 0)]       # qE is 0 outside the box: any valid index
        return (c & (qL >= F)) | ~inside

    def _latched_scalar_output(self, t, x, E, L, reset=False):
        if x[0] and not reset:
            return True
        return self._raw(E, L)

    def _latched_scalar_update(self, t, x, E, L, reset=False):
        if not (x[0] and not reset):
            x[0] = self._raw(E, L)
        return x


def _grid_query(grid: Grid, dE: float, dL: float, box, floor=None):
    """One-point query through the candidate grid, with the table's conventions for NaN, inf and far points.

    ``floor``: the ``above`` side's F (a list indexed by iE - e_lo, see :func:`lower_envelope`), or None (``both``).
    """
    e_lo, e_hi, l_lo, l_hi = box

    def raw(E, L):
        try:
            qe = round(E / dE)
            ql = round(L / dL)
        except (ValueError, OverflowError):
            return True
        if not (e_lo <= qe <= e_hi and l_lo <= ql <= l_hi):
            return True
        if not grid.contact(qe, ql):
            return False
        return floor is None or ql >= floor[qe - e_lo]
    return raw


#: The table query of the 1 kHz loop, written once and specialised by text: the (E, L) or the block's (t, x, E, L)
#: signature, and ``side: both`` (a reading outside the band is contact) or ``above`` (unless it lies below F). A
#: wrapper or a runtime branch would add a call or a test to every query; the factory binds every constant as a
#: closure cell, as a hand-written closure would.
_KERNEL_TEMPLATE = """
def factory(tiles_get, dE, dL, sh, mask, K, absent, e_lo, e_hi, l_lo, l_hi, floor):
    def kernel({args}):
        try:
            qe = round(E / dE)
            ql = round(L / dL)
        except (ValueError, OverflowError):
            return True
        if not (e_lo <= qe <= e_hi and l_lo <= ql <= l_hi):
            return True
        tile = tiles_get(((qe >> sh) << K) + (ql >> sh))
{decision}
    return kernel
"""
_DECIDE_BOTH = """        if tile is None:
            return absent
        i = ((qe & mask) << sh) | (ql & mask)
        return not (tile[i >> 3] >> (i & 7)) & 1"""
_DECIDE_ABOVE = """        if tile is None:
            if not absent:
                return False
        else:
            i = ((qe & mask) << sh) | (ql & mask)
            if (tile[i >> 3] >> (i & 7)) & 1:
                return False
        return ql >= floor[qe - e_lo]"""
_KERNEL_FACTORIES: dict = {}


def _kernel_factory(block_signature: bool, above: bool):
    key = (block_signature, above)
    if key not in _KERNEL_FACTORIES:
        src = _KERNEL_TEMPLATE.format(args="t, x, E, L" if block_signature else "E, L",
                                      decision=_DECIDE_ABOVE if above else _DECIDE_BOTH)
        namespace: dict = {}
        # generated on purpose: one source for the four variants of the hot-path query (see _KERNEL_TEMPLATE)
        exec(compile(src, f"<contact kernel {key}>", "exec"), namespace)  # noqa: S102
        _KERNEL_FACTORIES[key] = namespace["factory"]
    return _KERNEL_FACTORIES[key]


def _make_scalar_kernel(m: ContactModel, block_signature=False, floor=None):
    """A closure over the table with every constant bound locally: one query in well under 2 us.

    ``block_signature``: the closure takes (t, x, E, L), the block's ``scalar_output``. ``floor``: the ``above``
    side's F (a list indexed by iE - e_lo, see :func:`lower_envelope`), or None (``both``, the paper's form).
    """
    e_lo, e_hi, l_lo, l_hi = m.box_
    return _kernel_factory(block_signature, floor is not None)(
        m._tiles.get, m.lattice.dE, m.lattice.dL, m._sh, m._mask, _KEY, m.T_ > 0, e_lo, e_hi, l_lo, l_hi, floor)
