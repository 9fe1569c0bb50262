"""The ContactDetector block (Algorithm 2 in a diagram), written to the compiled contract (sim/block.py): its
kernels are in kernels.py, its params the arrays of the model's index (index.TableQuery / index.GridQuery)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.block import Block, Port, check_choice

from .index import SIDES
from .kernels import (contact_grid_latch_output, contact_grid_output, contact_latch_update,
                      contact_table_latch_output, contact_table_output)
from .model import ContactModel


class ContactDetector(Block):
    """Algorithm 2: fingertip contact from the lead-screw position E and the load cell L (docs/method.md section 3).

    Contact is True when (E, L), rounded to the model's lattice, has fewer than tMinPts points of D within tEps
    (count rule as fitted). D is never modified. With ``side: above``, such a reading is not contact when it lies
    below the band: its lattice iL is less than the iL of every D point whose E lies within tEps of its E
    (|iE_D - iE| <= floor(tEps / dE); at least one such point). A fingertip contact only raises L, so it cannot
    produce such a reading (a low load-cell sample does). Readings outside the box of D (NaN, inf, far values) are
    contact either way.

    State: none; with ``latch``, ``latched`` (1.0 while the latch holds) and ``next_latched`` (this tick's output,
    left by the output kernel for the update). Latched: contact_k = raw_k or (contact_{k-1} and not reset_k).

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
    state_names = ()
    output_kernel = staticmethod(contact_table_output)
    update_kernel = None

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
        # the index and the side are data (the params' arrays and the ``above`` flag); the index and the latch
        # select the kernel functions (a different structure: the latch adds the reset input and the state)
        self._p = model.query_params(self.index, self.side)
        grid = self.index == "grid"
        if self.latch:
            self.inputs = {**type(self).inputs,
                           "reset": Port(dtype=bool, default=False, doc="clear the latch")}
            self.outputs = {"contact": Port(dtype=bool, feedthrough=("E", "L", "reset"), doc="contact (latched)")}
            self.state_names = ("latched", "next_latched")
            self.output_kernel = contact_grid_latch_output if grid else contact_table_latch_output
            self.update_kernel = contact_latch_update
        elif grid:
            self.output_kernel = contact_grid_output

    def params(self):
        """index.TableQuery (index 'table') or index.GridQuery ('grid'): numbers and arrays only."""
        return self._p

    def decide(self, E, L) -> np.ndarray:
        """Offline: the unlatched decision for arrays (or floats) of readings, as a bool array of their broadcast
        shape: the table or grid query of the kernels applied to each reading (not the engine's path)."""
        q = self._p
        f = contact_grid_output if self.index == "grid" else contact_table_output
        Eb, Lb = np.broadcast_arrays(np.asarray(E, dtype=float), np.asarray(L, dtype=float))
        out = [f(0.0, None, q, e, l) for e, l in zip(Eb.ravel().tolist(), Lb.ravel().tolist())]
        return np.array(out, dtype=bool).reshape(Eb.shape)

    def output(self, t, x, E, L, reset=False):
        """The unlatched decision of :meth:`decide` (kept for offline callers; the engine runs the kernels)."""
        return self.decide(E, L)
