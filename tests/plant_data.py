"""Hand-plant data shared by the contact tests, made once per test session (module-level caches).

D: ``diagrams/finger_bend.yaml`` run as an ensemble of ``N_D`` = 200 bends with seed 1 (the paper's 200 runs per
finger), cleaned as ``graspsim export`` does (``reports.hand_cli.clean_bends``: rounded to 0.01, duplicate lattice
points removed over all runs); one contact model per finger fitted with Algorithm 1 (fast) and the defaults
MaxPts 20, FoS 1.5, resolution 0.01 x 0.01.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

import sim

ROOT = Path(__file__).resolve().parents[1]
RES = 0.01
MAX_PTS, FOS = 20, 1.5
N_D, D_SEED = 200, 1


def rows(a):
    a = np.asarray(a, dtype=float)
    return a[None, :] if a.ndim == 1 else a


@lru_cache(maxsize=None)
def bends():
    d = sim.load(ROOT / "diagrams/finger_bend.yaml")
    log = [f"hand.{n}{i}" for n in ("E", "L", "lock") for i in (1, 2, 3)]
    return sim.run(d, ensemble=N_D, seed=D_SEED, log=log)


@lru_cache(maxsize=None)
def lattice(finger: int) -> np.ndarray:
    """D of one finger as unique integer lattice points (n, 2) [iE, iL]."""
    from reports.hand_cli import clean_bends
    r = bends()
    iE, iL, _ = clean_bends(rows(r[f"hand.E{finger}"]), rows(r[f"hand.L{finger}"]), RES, RES, "all")
    return np.column_stack([iE, iL])


@lru_cache(maxsize=None)
def model(finger: int):
    from blocks.contact import ContactModel
    return ContactModel(max_pts=MAX_PTS, fos=FOS, resolution=(RES, RES)).fit(lattice(finger) * RES)


@lru_cache(maxsize=None)
def touch_run(seed: int):
    """The contact-twice run (finger_touch.yaml: finger 1 touched before and after the lock) with ``seed``."""
    d = sim.load(ROOT / "diagrams/finger_touch.yaml")
    log = [f"hand.{n}{i}" for n in ("E", "L") for i in (1, 2, 3)] + ["hand.Ftip1", "hand.fn1", "hand.lam1",
                                                                      "hand.lock1"]
    return sim.run(d, seed=seed, log=log)
