"""HandPlant's state: one float64 vector per member, in one named layout (the block's ``state_names``).

Groups, in order (``s[*]`` stands for the fingers' s_0, s_1, s_2 and ``phi[r]`` for the two rotation joints'
phi_0, phi_1; 0-based here, fingers 1-3 and joints 1, 3 on the ports):

- ``q``      the dynamic state: screw positions and speeds, joint angles and speeds, object pose and velocities,
             bristle deflections, support present, dropped, the object's depth at the lift (NaN before it);
- ``d``      per-run and per-bend draws: lock positions and steps, load-cell gains and zeroing errors, encoder
             zeroing, vibration, push direction, the object's centre depth at the start, the push angle;
- ``kin``    the kinematic map at the current state (recomputed after every step);
- ``sense``  the contact forces at the current state (fn, fh, Fzo, touching);
- ``tch``    the touch forces of the last update (read by the outputs as part of F_tip);
- ``noise``  the load-cell drift: its value at the start of the current noise chunk, the running sum within it,
             the tick's row in the chunk;
- ``bend``   per finger: above ``rebend_below`` since the last bend, a new bend pending, re-bends so far;
- ``rebend`` per finger the lock positions and lock steps of its next ``REBENDS`` bends, drawn at init;
- ``touch``  the start time of each configured touch (NaN: not triggered yet), one slot per touch.

Flags (``BOOLS``) are stored as 0.0/1.0.
"""

from __future__ import annotations

from .codegen import expand

__all__ = ["GROUPS", "BOOLS", "REBENDS", "Layout", "LAYOUT", "layout_for"]

#: re-bends per finger and run whose lock draws are made at init (beyond them the draws repeat, see HandPlant)
REBENDS = 32

GROUPS = {
    "q": ["s[*]", "v[*]", "phi[r]", "w[r]", "xo", "yo", "vxo", "vyo", "th", "om", "zo", "vz", "xit[*]", "xiz[*]",
          "sup", "dropped", "zlift"],
    "d": ["sL[*]", "lockf[*]", "ggain[*]", "o_run[*]", "s_home[*]", "vib_w", "vib_ph[*]", "dirx", "diry", "zc0",
          "pang"],
    "kin": ["r[*]", "z[*]", "drds[*]", "dzds[*]", "Fgrav[*]", "lam[*]", "smax[*]", "hx[*]", "hy[*]", "dhx[*]",
            "dhy[*]", "X[*]", "Y[*]"],
    "sense": ["fn[*]", "fh[*]", "Fzo[*]", "tc[*]"],
    "tch": ["tch[*]"],
    "noise": ["nbase[*]", "ncsum[*]", "nrow"],
    "bend": ["was_high[*]", "pending[*]", "nbend[*]"],
    "rebend": [f"rb_sL_{i}_{k}" for i in range(3) for k in range(REBENDS)]
    + [f"rb_lockf_{i}_{k}" for i in range(3) for k in range(REBENDS)],
}
BOOLS = frozenset(expand(["sup", "dropped", "tc[*]", "was_high[*]", "pending[*]"]))


class Layout:
    """Slot names and indices of one member's state."""

    def __init__(self, groups: dict, extra=()):
        self.groups = dict(groups)
        self.names = [nm for g in self.groups.values() for nm in expand(g)] + list(extra)
        self.index = {nm: k for k, nm in enumerate(self.names)}
        self.bools = BOOLS
        self.size = len(self.names)

    def names_of(self, groups) -> list:
        """The slot names (unexpanded) of some groups; a name that is not a group stands for itself."""
        out = []
        for g in groups:
            out += self.groups[g] if g in self.groups else [g]
        return out

    def slots(self, group: str) -> range:
        """The indices of one group (contiguous)."""
        names = expand(self.groups[group])
        return range(self.index[names[0]], self.index[names[-1]] + 1)


#: the fixed part of the layout (every HandPlant's); the touch slots follow it
LAYOUT = Layout(GROUPS)
#: first slot of the touch start times
TOUCH0 = LAYOUT.size


def layout_for(n_touches: int) -> Layout:
    """The layout of a plant with ``n_touches`` configured touches."""
    return Layout(GROUPS, [f"touch_t0_{j}" for j in range(n_touches)])
