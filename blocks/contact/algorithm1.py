"""Algorithm 1 (DBSCAN parameter tuning): ``tune_fast`` (exact, by monotonicity: the Euclidean MST of D, then
bisection over exact checks) and ``tune_literal`` (the paper's loop with scikit-learn's DBSCAN, the reference).
Offline code: plain Python, numpy and scipy. Conventions: the package docstring."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from sim.errors import DataError

from .lattice import Lattice, _coords, sklearn_min_samples, threshold

METHODS = ("fast", "literal")
_MAX_PAIRS = 60_000_000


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
