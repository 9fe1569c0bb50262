"""The reachable set of the grasp as a figure (docs/grasp.md, "Approach and reach"): ``python -m reports.reach_figure
OUT.png [--approach 52 58]``.

Left: the farthest first-contact screw position over the three fingers (``blocks.hand.reach.contact_positions``)
against the object radius, for an object at the palm centre and for the worst position within the default +-5 mm
pose spread, with the approach setpoints as horizontal lines: an object is reachable when its curve lies below
P_approach - 0.5 mm. Right: for the first setpoint, the reachable positions of the object's centre in the palm
plane for a few radii (every position inside a contour is reachable).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from blocks.hand.reach import REACH_MARGIN, contact_positions

RADII = np.arange(12.0, 36.01, 1.0)
SPREAD = 5.0          # mm, the plant's default pose spread (HandPlant object.spread)
CONTOUR_RADII = (12.0, 14.0, 16.0, 18.0, 20.0)


def farthest_contact(radius: float, x: float, y: float) -> float:
    """The largest first-contact E over the three fingers, mm (inf when a finger never touches)."""
    E = contact_positions(radius, x, y)
    return float(np.max(E)) if np.all(np.isfinite(E)) else np.inf


def worst_over_spread(radius: float, spread: float = SPREAD, n: int = 11) -> float:
    """The farthest contact over a grid of object positions within +-spread mm of the centre."""
    g = np.linspace(-spread, spread, n)
    return max(farthest_contact(radius, x, y) for x in g for y in g)


def plot(out: str, approaches=(52.0, 58.0)) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.3))
    centre = [farthest_contact(r, 0.0, 0.0) for r in RADII]
    worst = [worst_over_spread(r) for r in RADII]
    ax.plot(RADII, centre, "o-", label="object at the centre")
    ax.plot(RADII, worst, "s-", label=f"worst position within +-{SPREAD:g} mm")
    for P, style in zip(approaches, ("--", ":")):
        ax.axhline(P - REACH_MARGIN, color="k", ls=style, lw=1,
                   label=f"P_approach {P:g} mm (reachable below {P - REACH_MARGIN:g})")
    ax.set_xlabel("object radius R_o, mm")
    ax.set_ylabel("farthest first-contact E, mm")
    ax.set_title("Where the fingers first touch")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    P = approaches[0]
    g = np.linspace(-12.0, 12.0, 49)
    X, Y = np.meshgrid(g, g)
    for r in CONTOUR_RADII:
        Z = np.array([[farthest_contact(r, x, y) for x in g] for y in g])
        Z = np.where(np.isfinite(Z), Z, 99.0)
        cs = ax2.contour(X, Y, Z, levels=[P - REACH_MARGIN], colors=[plt.cm.viridis((r - 12.0) / 10.0)])
        ax2.clabel(cs, fmt={P - REACH_MARGIN: f"R {r:g}"}, fontsize=8)
    ax2.add_patch(plt.Rectangle((-SPREAD, -SPREAD), 2 * SPREAD, 2 * SPREAD, fill=False, ls="--", color="grey"))
    ax2.set_aspect("equal")
    ax2.set_xlabel("object centre x, mm")
    ax2.set_ylabel("object centre y, mm (toward fingers 1 and 3)")
    ax2.set_title(f"Reachable centres at P_approach {P:g} mm (inside each contour)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m reports.reach_figure", description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="PNG file to write")
    ap.add_argument("--approach", type=float, nargs="+", default=[52.0, 58.0], help="P_approach values, mm")
    args = ap.parse_args(argv)
    plot(args.out, tuple(args.approach))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
