"""Which objects the hand can reach: the screw position at which each fingertip first touches a cylinder.

    from blocks.hand import reach
    reach.contact_positions(30.0)                # [41.3, 33.0, 41.3] mm: E of fingers 1, 2, 3 at first touch
    reach.reachable(12.0, y=5.0, P_approach=52.0) # True: every finger touches before its screw reaches 52 mm

A finger's fingertip (a sphere of radius r_t) moves along its heading as the screw advances (``nominal.fingertip``:
the finger's default link lengths and its *mean* lock position, fingers 1 and 3 at rotation ``phi``). It touches a
vertical cylinder of radius R_o centred at (x, y) at the smallest screw position E at which the distance in the palm
plane from the fingertip centre to the cylinder's axis falls to R_o + r_t. The object is taken where it starts: a
finger that touches first pushes it a little (the support's friction holds it, docs/grasp.md), which this ignores.

An object is *reachable* with an approach setpoint P_approach when every finger touches it at E <= P_approach -
``margin``: then the Phase-1 approach (a ramp to P_approach, docs/grasp.md) meets it before stopping. The random
lock position moves a post-lock contact by a fraction of a millimetre, hence the margin.
"""

from __future__ import annotations

import numpy as np

from .nominal import fingertip
from .params import HandParams

__all__ = ["contact_positions", "reachable", "STROKE", "REACH_MARGIN"]

#: the lead screw's travel between its hard stops, mm
STROKE = 60.0
#: mm kept between a reachable object's farthest contact and P_approach (the lock position's spread, +-0.8 mm)
REACH_MARGIN = 0.5
#: screw positions at which the fingertips are evaluated, mm (the encoder's 0.01-mm lattice)
_E = np.round(np.arange(0.0, STROKE + 0.005, 0.01), 2)
_TIPS: dict = {}


def _tip_path(finger: int, phi: float) -> np.ndarray:
    """(len(_E), 2) fingertip centres in the palm plane along the whole stroke (cached per finger and angle)."""
    key = (finger, float(phi))
    if key not in _TIPS:
        _TIPS[key] = fingertip(finger, _E, phi=phi)[:, :2]
    return _TIPS[key]


def contact_positions(radius: float, x: float = 0.0, y: float = 0.0, phi: float = 20.0,
                      tip_radius: float | None = None) -> np.ndarray:
    """E (mm) at which fingers 1, 2 and 3 first touch a cylinder of ``radius`` (mm) centred at (``x``, ``y``) (mm),
    with fingers 1 and 3 at rotation ``phi`` (deg; the approach angle A_approach). NaN for a finger that never
    touches it within the stroke (0-60 mm) or that starts inside it. Linear interpolation between 0.01-mm samples.
    """
    radius, x, y, phi = (float(v) for v in (radius, x, y, phi))
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive number of mm, got {radius!r}")
    if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(phi)):
        raise ValueError(f"x, y and phi must be finite, got {x!r}, {y!r}, {phi!r}")
    r_t = HandParams().tip_radius if tip_radius is None else float(tip_radius)
    reach = radius + r_t
    out = np.full(3, np.nan)
    for i in (1, 2, 3):
        gap = np.hypot(*(_tip_path(i, phi) - (x, y)).T) - reach      # > 0: not touching yet
        inside = np.flatnonzero(gap <= 0.0)
        if inside.size == 0 or inside[0] == 0:
            continue
        k = inside[0]
        g0, g1 = gap[k - 1], gap[k]
        out[i - 1] = _E[k - 1] + (_E[k] - _E[k - 1]) * g0 / (g0 - g1)
    return out


def reachable(radius: float, x: float = 0.0, y: float = 0.0, P_approach: float = 52.0, phi: float = 20.0,
              margin: float = REACH_MARGIN) -> bool:
    """True when every finger touches the cylinder (``contact_positions``) at E <= ``P_approach`` - ``margin``."""
    E = contact_positions(radius, x, y, phi)
    return bool(np.all(np.isfinite(E)) and np.all(E <= P_approach - margin))
