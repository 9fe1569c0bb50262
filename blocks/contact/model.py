"""ContactModel: the scikit-learn-style estimator of one finger's contact model. ``fit`` runs Algorithm 1 on
non-contact data D; ``is_contact`` answers Algorithm 2 (one reading or arrays); ``save``/``load`` keep it in an npz
file. Conventions: the package docstring."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sim.block import check_choice, check_int, check_positive, is_scalar_mode
from sim.errors import ParameterError

from .algorithm1 import METHODS, tune_fast, tune_literal
from .index import Grid, LatticeTable, dense_decisions, dense_size, grid_query, table_query
from .kernels import contact_grid_output, contact_table_output, grid_noncontact
from .lattice import COUNT_RULES, Lattice, _coords, _exact, lattice_points, threshold
from .persistence import stored_table


class ContactModel:
    """A per-finger contact model: Algorithm 1 fits (tEps, tMinPts) on non-contact data D; Algorithm 2 answers.

    Parameters
    ----------
    max_pts : int
        Upper end of the MinPts tuning range (>= 1). 20-50 is a good range: MinPts often comes out equal to a
        smaller MaxPts.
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
        passes every check of :func:`persistence.stored_table`, else built from D. ``table_source_`` says which."""
        table = None if stored is None else stored_table(stored, self, self.U_)
        if table is None:
            if stored is None:
                self.table_source_ = "built"
            table = LatticeTable(self.U_, self.lattice, self.R_, self.T_)
        self.table_ = table
        self._grid = None
        self._dense = self._queries = None
        self._sh = self.table_.sh
        self.index_tiles_ = int(self.table_.keys.size)
        # Lattice indices farther than tEps from D's bounding box have no neighbour in D: they are contact (the
        # exact answer whenever tMinPts >= 1, and the fail-safe one in any case). Checking this box first keeps
        # every other query inside the table's tile range, so no absurd reading can alias another tile.
        rE, rL = self.R_ // self.lattice.A, self.R_ // self.lattice.B
        self.box_ = (int(self.U_[:, 0].min()) - rE, int(self.U_[:, 0].max()) + rE,
                     int(self.U_[:, 1].min()) - rL, int(self.U_[:, 1].max()) + rL)
        # leave-one-out on D's own points: the others number self_count - 1
        self.loo_contact_count_ = int(np.sum(self.table_.self_counts - 1 < self.T_))
        self.loo_contact_fraction_ = self.loo_contact_count_ / self.U_.shape[0]
        self.index_bytes_ = self.table_.nbytes() + dense_size(self.table_, self.box_)

    def _dense_decisions(self):
        """The table over the box of D as one bool array (index.dense_decisions), made on first use; None when
        the box is too large for it (the query then searches the tiles)."""
        if self._dense is None:
            self._dense = (dense_decisions(self.table_, self.box_, self.T_ > 0),)
        return self._dense[0]

    def query_params(self, index="table", side="both", w=0):
        """The params of the per-reading query (index.TableQuery or index.GridQuery), made once per (index,
        side, w) and shared by every detector of this model; ``w``: the detector's ``e_slack`` in E lattice
        steps."""
        self._need_fit()
        if self._queries is None:
            self._queries = {}
        key = (index, side, int(w))
        q = self._queries.get(key)
        if q is None:
            other = self._queries.get(("grid" if index == "table" else "table", side, int(w)))
            floor = other.floor if other is not None and side == "above" else None
            make = grid_query if index == "grid" else table_query
            q = self._queries[key] = make(self, side == "above", floor, int(w))
        return q

    def _need_fit(self):
        if not self._fitted:
            raise ParameterError("ContactModel: not fitted yet; call fit(points) or ContactModel.load(path)")

    @property
    def grid_(self) -> Grid:
        self._need_fit()
        if self._grid is None:
            self._grid = Grid(self.U_, self.lattice, self.R_, self.T_, self.box_)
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
                return contact_grid_output(0.0, None, self.query_params("grid"), E, L)
            return contact_table_output(0.0, None, self.query_params("table"), E, L)
        qE, qL, inside = self.lattice_indices(*np.broadcast_arrays(np.asarray(E, dtype=float),
                                                                  np.asarray(L, dtype=float)))
        return self.band_contact(qE, qL, index) | ~inside

    def band_contact(self, qE, qL, index="table"):
        """Arrays of lattice indices (from :meth:`lattice_indices`) -> fewer than tMinPts points of D within tEps,
        through the table or the candidate grid; readings outside the box of D are the caller's to decide."""
        if index == "grid":
            g = self.grid_.query_arrays()
            return np.array([not grid_noncontact(g, a, b) for a, b in zip(qE.ravel().tolist(), qL.ravel().tolist())],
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
        """The one-point query (floats), through the lattice table: the detector's kernel."""
        return contact_table_output(0.0, None, self.query_params("table"), E, L)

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
        """Write the model (D, the parameters and the lattice table) to an npz file (see persistence.py)."""
        from .persistence import save_model
        self._need_fit()
        return save_model(self, path)

    @classmethod
    def load(cls, path) -> "ContactModel":
        """A model saved with :meth:`save`; its stored lattice table is used when it passes every check."""
        from .persistence import load_model
        return load_model(cls, path)

    def __repr__(self):
        if not self._fitted:
            return f"ContactModel(max_pts={self.max_pts}, fos_eps={self.fos_eps}, fos_pts={self.fos_pts})"
        return (f"ContactModel(eps={self.eps_:g}, min_pts={self.min_pts_}, t_eps={self.t_eps_:g}, "
                f"t_min_pts={self.t_min_pts_}, n_points={self.n_points_})")
