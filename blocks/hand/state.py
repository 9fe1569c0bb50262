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

__all__ = ["HandState", "Layout", "LAYOUTS", "names"]


def names(group: list) -> list:
    """The expanded slot names of a group (``s[*]`` -> s_0, s_1, s_2)."""
    return _expand(group)


class Layout:
    """Where each element of a group lives in one mode: slot k (scalar: one float per element), or row j of the
    (3, n) / (2, n) array in slot k (ensemble: one array per per-finger or per-joint name)."""

    def __init__(self, group: list, scalar: bool):
        self.group, self.scalar = list(group), scalar
        self.where: dict = {}
        if scalar:
            for k, nm in enumerate(_expand(group)):
                self.where[nm] = (k, None)
        else:
            for k, nm in enumerate(group):
                if nm[-3:] in ("[*]", "[r]"):
                    base = nm[:-3]
                    for j, el in enumerate(_expand([nm])):
                        self.where[el] = (k, j)
                else:
                    self.where[nm] = (k, None)
        self.size = len(_expand(group)) if scalar else len(group)
        self._plans: dict = {}

    def get(self, values: list, name: str):
        k, j = self.where[name]
        return values[k] if j is None else values[k][j]

    def set(self, values: list, name: str, value) -> None:
        k, j = self.where[name]
        if j is None:
            values[k] = value
        else:
            a = values[k].copy()
            a[j] = value
            values[k] = a

    def pack(self, elements: dict, n: int) -> list:
        """Slot values from {element name: (n,) array}."""
        if self.scalar:
            return [np.asarray(elements[nm]).tolist()[0] for nm in _expand(self.group)]
        out = []
        for nm in self.group:
            if nm[-3:] in ("[*]", "[r]"):
                out.append(np.array([np.broadcast_to(elements[el], (n,)) for el in _expand([nm])]))
            else:
                out.append(np.ascontiguousarray(np.broadcast_to(elements[nm], (n,))).copy())
        return out

    def unpack(self, values: list, start: int = 0, stop: int | None = None) -> list:
        """The element values of slots start..stop-1 in the expanded order (rows of the ensemble arrays)."""
        if self.scalar:
            return list(values[start:stop])
        key = (start, stop)
        plan = self._plans.get(key)
        if plan is None:
            end = len(self.group) if stop is None else stop
            plan = self._plans[key] = [(k, j) for nm, (k, j) in self.where.items()
                                       if start <= k < end and (j is not None or nm == self.group[k])]
        return [values[k] if j is None else values[k][j] for k, j in plan]


_GROUPS = {"q": physics.Q, "d": physics.D, "kin": physics.KIN, "sense": physics.SENSE, "inp": physics.INP,
           "noise": physics.NOISE, "tch": ["tch[*]"], "outputs": physics.OUTPUTS.returns}
#: the layouts of every group, by (group, scalar)
LAYOUTS = {(g, sc): Layout(lst, sc) for g, lst in _GROUPS.items() for sc in (True, False)}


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
    #: load-cell noise of the current tick: white[*], drift[*]
    noise: list = field(default_factory=list)
    #: random streams: per member, one for each finger's per-bend lock draws and one for the per-tick noise
    lock_gen: list = field(default_factory=list)
    noise_gen: list = field(default_factory=list)
    #: per-tick noise, drawn in chunks (white and drift of each finger per tick), and the read position
    wbuf: object = None
    ni: int = 0
    #: bend bookkeeping per finger: above ``rebend_below`` since the last bend; a new bend is pending
    was_high: object = None
    pending: object = None
    #: start time of each configured touch per member (NaN: not triggered yet)
    touch_t0: object = None
    #: a single run's load-cell vibration for a table of ticks: their times, the three values per tick, the next
    vib_t: list = field(default_factory=list)
    vib_rows: list = field(default_factory=list)
    vi: int = 0

    def layout(self, group: str) -> Layout:
        return LAYOUTS[group, self.n == 1]

    def slots(self) -> dict:
        """{group.element: value} of the layout (for a reader and for tests)."""
        out = {}
        for group in ("q", "d", "kin", "sense"):
            lay = self.layout(group)
            for nm in lay.where:
                if nm in _expand(lay.group):
                    out[f"{group}.{nm}"] = lay.get(getattr(self, group), nm)
        return out

    def get(self, group: str, name: str):
        """One element's value(s) as a numpy array of shape (n,)."""
        return np.atleast_1d(np.asarray(self.layout(group).get(getattr(self, group), name)))

    def set(self, group: str, name: str, value) -> None:
        """Set one element (every member to ``value``, or one value per member)."""
        v = np.broadcast_to(np.asarray(value, dtype=bool if name in ("sup", "dropped") else float), (self.n,))
        self.layout(group).set(getattr(self, group), name, v.tolist()[0] if self.n == 1 else v.copy())
