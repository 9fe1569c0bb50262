"""The integer lattice of Algorithm 1 and 2: resolution (dE, dL) -> base unit u, dE = A u, dL = B u; the count rule;
D rounded to the lattice and de-duplicated (the paper's cleaning). Conventions: the package docstring."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from sim.errors import DataError, ParameterError

COUNT_RULES = ("ge_others", "gt_others", "ge_incl_self")
_RULE_OFFSET = {"ge_others": 0, "gt_others": 1, "ge_incl_self": -1}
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


