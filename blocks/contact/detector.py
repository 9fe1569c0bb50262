"""The ContactDetector block (Algorithm 2 in a diagram), written to the compiled contract (sim/block.py): its
kernels are in kernels.py, its params the arrays of the model's index (index.TableQuery / index.GridQuery)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import collections

from sim.block import MAX_BUFFER, Block, Port, check_choice, check_int, check_nonnegative

from .index import SIDES
from .lattice import _exact
from .kernels import (contact_confirm_latch_update, contact_confirm_update, contact_grid_confirm_latch_output,
                      contact_grid_confirm_output, contact_grid_latch_output, contact_grid_output, contact_latch_update,
                      contact_table_confirm_latch_output, contact_table_confirm_output, contact_table_latch_output,
                      contact_table_output)
from .model import ContactModel

#: the params with ``confirm`` k > 1: the index's query arrays ``q`` (index.TableQuery / index.GridQuery) and k
ConfirmQuery = collections.namedtuple("ConfirmQuery", "q k")


class ContactDetector(Block):
    """Algorithm 2: fingertip contact from the lead-screw position E and the load cell L (docs/method.md section 3).

    Contact is True when (E, L), rounded to the model's lattice, has fewer than tMinPts points of D within tEps
    (count rule as fitted). D is never modified. With ``side: above``, such a reading is not contact when it lies
    below the band: its lattice iL is less than the iL of every D point whose E lies within tEps of its E
    (|iE_D - iE| <= floor(tEps / dE); at least one such point). A fingertip contact only raises L, so it cannot
    produce such a reading (a low load-cell sample does). Readings outside the box of D (NaN, inf, far values) are
    contact either way.

    With ``confirm`` k, a raw decision counts only once it has held for k consecutive samples: confirmed_n = raw_n
    and raw_{n-1} and ... and raw_{n-k+1}, so a contact is flagged k - 1 samples after the raw rule first flags
    it, and a raw flag shorter than k samples is never flagged (k = 1: the raw decision, the block without
    ``confirm`` bit for bit).

    With ``e_slack`` s (mm), the band is widened along E: a reading (qe, ql) is not contact when the paper's rule
    (and ``side``) holds some (qe + d, ql), |d| <= w = floor(s / dE) lattice steps, within the box of D, not
    contact; ``side: above``'s floor is then taken over the strip widened by w, and the box of D is widened by w
    along E. Where the band is flat (L changes little with E) this adds next to nothing; where it is steep, in the
    self-lock's step, it covers lock positions up to s beyond those of the bends (docs/guide/contact.md, "The
    self-lock zone"). e_slack 0 (the default) is the block without the option, bit for bit.

    State: none; with ``latch``, ``latched`` (1.0 while the latch holds) and ``next_latched`` (this tick's output,
    left by the output kernel for the update). Latched: contact_n = raw_n or (contact_{n-1} and not reset_n), with
    confirm k > 1 confirmed_n in place of raw_n (the raw decision is then taken every sample, latched or not). With
    confirm k > 1 the state starts with ``run`` (the consecutive raw contact decisions up to the previous sample,
    saturated at k) and ``next_run`` (this sample's, for the update), then, with ``latch``, ``latched`` and
    ``next_latched``.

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
    confirm : int
        Consecutive raw contact samples needed before contact is reported (default 1: every raw decision; k adds
        k - 1 samples of latency and ignores raw flags shorter than k samples; docs/guide/contact.md).
    e_slack : float
        mm, the band's widening along E (default 0: none); rounded down to the model's E lattice step.
    """

    inputs = {"E": Port(unit="mm", doc="lead-screw position"), "L": Port(unit="N", doc="load cell")}
    outputs = {"contact": Port(dtype=bool, feedthrough=("E", "L"), doc="contact detected")}
    path_params = ("model",)     # a relative path in a diagram file is relative to that file
    state_names = ()
    output_kernel = staticmethod(contact_table_output)
    update_kernel = None

    def __init__(self, model=None, latch=False, index="table", side="both", confirm=1, e_slack=0.0):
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
        self.confirm = check_int(self, "confirm", confirm, minimum=1, maximum=MAX_BUFFER, unit="samples")
        self.e_slack = check_nonnegative(self, "e_slack", e_slack)
        w = _exact(self.e_slack) / _exact(model.lattice.dE)
        if w >= MAX_BUFFER:
            raise self.error(f"e_slack must be less than {MAX_BUFFER} E lattice steps "
                             f"({MAX_BUFFER * model.lattice.dE:g} mm), got {self.e_slack:g} mm")
        #: the slack in E lattice steps (the kernels' loop over qe - w .. qe + w)
        self.e_slack_steps = int(w.numerator // w.denominator)
        # the index and the side are data (the params' arrays and the ``above`` flag); the index and the latch
        # select the kernel functions (a different structure: the latch adds the reset input and the state)
        self._p = model.query_params(self.index, self.side, self.e_slack_steps)
        grid = self.index == "grid"
        if self.confirm > 1:           # other kernels and state: confirm 1 keeps the kernels below, bit for bit
            self._p = ConfirmQuery(q=self._p, k=self.confirm)
            if self.latch:
                self.inputs = {**type(self).inputs,
                               "reset": Port(dtype=bool, default=False, doc="clear the latch")}
                self.outputs = {"contact": Port(dtype=bool, feedthrough=("E", "L", "reset"),
                                                doc="contact (confirmed, latched)")}
                self.state_names = ("run", "next_run", "latched", "next_latched")
                self.output_kernel = contact_grid_confirm_latch_output if grid else contact_table_confirm_latch_output
                self.update_kernel = contact_confirm_latch_update
            else:
                self.outputs = {"contact": Port(dtype=bool, feedthrough=("E", "L"), doc="contact (confirmed)")}
                self.state_names = ("run", "next_run")
                self.output_kernel = contact_grid_confirm_output if grid else contact_table_confirm_output
                self.update_kernel = contact_confirm_update
        elif self.latch:
            self.inputs = {**type(self).inputs,
                           "reset": Port(dtype=bool, default=False, doc="clear the latch")}
            self.outputs = {"contact": Port(dtype=bool, feedthrough=("E", "L", "reset"), doc="contact (latched)")}
            self.state_names = ("latched", "next_latched")
            self.output_kernel = contact_grid_latch_output if grid else contact_table_latch_output
            self.update_kernel = contact_latch_update
        elif grid:
            self.output_kernel = contact_grid_output

    def params(self):
        """index.TableQuery (index 'table') or index.GridQuery ('grid'): numbers and arrays only; with confirm
        k > 1 a ConfirmQuery of that and k."""
        return self._p

    def decide(self, E, L, run=None) -> np.ndarray:
        """Offline: the unlatched decision for arrays (or floats) of readings, as a bool array of their broadcast
        shape: the table or grid query of the kernels applied to each reading (not the engine's path). With
        confirm k > 1 the readings are time series along the last axis (each row its own, starting with no raw
        contact before it), and ``run`` (one label per sample of a 1-D series, optional) restarts the count where
        the label changes; a reading is contact iff it and the k - 1 readings before it in its series are."""
        q = self._p if self.confirm == 1 else self._p.q
        f = contact_grid_output if self.index == "grid" else contact_table_output
        Eb, Lb = np.broadcast_arrays(np.asarray(E, dtype=float), np.asarray(L, dtype=float))
        out = [f(0.0, None, q, e, l) for e, l in zip(Eb.ravel().tolist(), Lb.ravel().tolist())]
        raw = np.array(out, dtype=bool).reshape(Eb.shape)
        if self.confirm == 1:
            return raw
        return confirm_runs(raw, self.confirm, run)

    def output(self, t, x, E, L, reset=False):
        """The unlatched decision of :meth:`decide` (kept for offline callers; the engine runs the kernels)."""
        return self.decide(E, L)


def confirm_runs(raw, k: int, run=None) -> np.ndarray:
    """``raw`` (bool, time along the last axis) confirmed: True where that sample and the k - 1 before it in its
    series are all True; ``run`` (labels of a 1-D series) starts a new series where the label changes."""
    raw = np.asarray(raw, dtype=bool)
    if raw.ndim == 0:
        return raw.copy() if k <= 1 else np.zeros((), dtype=bool)
    flat = raw.reshape(-1, raw.shape[-1])
    starts = np.zeros(flat.shape, dtype=bool)
    starts[:, 0] = True
    if run is not None:
        run = np.asarray(run)
        if raw.ndim != 1 or run.shape != raw.shape:
            raise ValueError(f"run must label each sample of a 1-D series ({raw.shape}), got shape {run.shape}")
        starts[0, 1:] = run[1:] != run[:-1]
    out = np.zeros_like(flat)
    for i in range(flat.shape[0]):
        n = 0
        row, st, o = flat[i].tolist(), starts[i].tolist(), out[i]
        for j, (c, s) in enumerate(zip(row, st)):
            n = (0 if s else n) + 1 if c else 0
            o[j] = n >= k
    return out.reshape(raw.shape)
