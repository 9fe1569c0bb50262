"""Fingertip contact detection: Algorithm 1 (DBSCAN parameter tuning) and Algorithm 2 (real-time detector).

The package, by concern: ``lattice`` (the integer lattice, the count rule, D's cleaning), ``algorithm1`` (tuning:
fast and literal), ``index`` (the lattice table, the candidate grid, the ``above`` floor and the arrays of the
per-reading query), ``kernels`` (Algorithm 2 per reading and the detector's kernels, in the subset numba
compiles), ``persistence`` (model files), ``model`` (ContactModel, the scikit-learn-style estimator) and
``detector`` (the ContactDetector block). Every name below is importable from ``blocks.contact``.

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
  within tEps of D, held as 32x32 bit tiles (sorted keys, bit arrays); tiles absent from the table hold no D point
  within tEps, so they are contact. The table is built from exact integer counts (row prefix sums over the tEps
  disc); a saved model also stores it, under a digest of D, the parameters and the table, and a load uses it only
  when every check passes (else it is rebuilt; see ``stored_table``). The one-point query reads it unpacked over the
  box of D, one byte per lattice point (one array read a call), or searches the tiles when that array would exceed
  ``DENSE_LIMIT``. ``grid``, the paper's algorithm literally: a uniform grid with cells of at least tEps (a
  guaranteed superset of the tEps-ball in the 3x3 block), check round 1 on the candidate count, then exact counting
  with early exit. Both queries are kernel code over arrays (``kernels.py``), interpreted or compiled alike.
- Non-finite real-time inputs give contact = True (fail-safe: the finger stops).
- **Side** (the detector's ``side``): ``both`` (default, the paper's form) flags any reading outside the band of D;
  ``above`` does not flag one that lies below the band: iL < F(iE), F(iE) = the smallest iL of the D points with
  |iE_D - iE| <= rE = floor(R / A) (the E reach of the tEps disc; no such point: nothing is below). A contact only
  raises L, so it never produces such a reading. Readings outside the box (non-finite, far) stay contact.
"""

from .algorithm1 import (METHODS, _MAX_PAIRS, _check_guard, _collinear_mst_max_sq, _k_guard, _mst_max_sq, _n_checks,
                         _Pairs, tune_fast, tune_literal)
from .detector import ContactDetector
from .index import (_KEY, _SH, DENSE_LIMIT, SIDES, Grid, GridQuery, LatticeTable, TableQuery, _disc_halfwidths,
                    _tile_shift, dense_decisions, grid_query, lower_envelope, round_bounds, table_query)
from .lattice import (_COORD_LIMIT, _RULE_OFFSET, COUNT_RULES, Lattice, _coords, _exact, _sorted_unique_rows,
                      lattice_points, sklearn_min_samples, threshold)
from .model import ContactModel
from .persistence import (FORMAT, TABLE_ENTRIES, TABLE_FORMAT, _read_table_entries, _stored_table_problem,
                          load_model, save_model, stored_table, table_digest)

_stored_table = stored_table        # the name before the split

#: the registry offers the blocks listed here (blocks/__init__.py); the other names above are importable too
__all__ = ["ContactDetector"]
