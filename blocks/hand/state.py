"""HandPlant's state: what lives outside the block between ticks, by group, in one visible layout.

Each group is a list of named slots (``physics.Q``, ``D``, ``KIN``, ...; ``s[*]`` stands for s_1, s_2, s_3 and
``phi[r]`` for the two rotation joints). For a single run every slot holds a Python float (or bool); for an ensemble
a numpy array with one value per member. ``HandState.slots()`` lists the layout with the current values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import physics
from .codegen import _expand

__all__ = ["HandState", "names"]


def names(group: list) -> list:
    """The expanded slot names of a group (``s[*]`` -> s_0, s_1, s_2)."""
    return _expand(group)


@dataclass
class HandState:
    """The state of ``n`` members of one HandPlant."""

    n: int
    #: dynamic state (physics.Q): screw positions and speeds, joint angles and speeds, object pose and velocities,
    #: bristle deflections, support present, dropped, depth at the lift
    q: list
    #: per-run and per-bend draws (physics.D): lock positions and steps, gains, zeroing errors, vibration, push
    #: direction, the object's centre depth at the start
    d: list
    #: the kinematic map at the current state (physics.KIN), recomputed after every step
    kin: list = field(default_factory=list)
    #: contact forces at the current state (physics.SENSE)
    sense: list = field(default_factory=list)
    #: touch forces of the last update (per finger), read by the outputs as part of F_tip
    tch: list = field(default_factory=list)
    #: load-cell noise of the current tick (physics.NOISE without the vibration): white[*], drift[*]
    noise: list = field(default_factory=list)
    #: random streams: per member, one for each finger's per-bend lock draws and one for the per-tick noise
    lock_gen: list = field(default_factory=list)
    noise_gen: list = field(default_factory=list)
    #: per-tick noise, drawn in chunks: (chunk, 3) white and drift per member, and the read position
    wbuf: object = None
    dbuf: object = None
    ni: int = 0
    #: bend bookkeeping per finger: above ``rebend_below`` since the last bend; a new bend is pending
    was_high: object = None
    pending: object = None
    #: start time of each configured touch per member (NaN: not triggered yet)
    touch_t0: object = None

    def slots(self) -> dict:
        """{group.slot: value} of the layout (for a reader and for tests)."""
        out = {}
        for group, layout in (("q", physics.Q), ("d", physics.D), ("kin", physics.KIN), ("sense", physics.SENSE)):
            values = getattr(self, group)
            for nm, v in zip(names(layout), values):
                out[f"{group}.{nm}"] = v
        return out

    def get(self, group: str, slot: str):
        """One slot's value(s) as a numpy array of shape (n,)."""
        layout = names({"q": physics.Q, "d": physics.D, "kin": physics.KIN, "sense": physics.SENSE}[group])
        return np.atleast_1d(np.asarray(getattr(self, group)[layout.index(slot)]))

    def set(self, group: str, slot: str, value) -> None:
        """Set one slot (a float for a single run, an array of n values for an ensemble)."""
        layout = names({"q": physics.Q, "d": physics.D, "kin": physics.KIN, "sense": physics.SENSE}[group])
        v = np.asarray(value, dtype=float if slot not in ("sup", "dropped") else bool)
        v = np.broadcast_to(v, (self.n,)).copy()
        getattr(self, group)[layout.index(slot)] = v.tolist()[0] if self.n == 1 else v
