"""Commands ``graspsim export`` (run results -> per-finger E, L, run CSV) and ``graspsim report bends``.

``export`` cleans the bends as the paper does: every value rounded to its resolution (the plant's
sensors already are), the runs concatenated in member order, duplicate (E, L) lattice points removed (``--unique
all``: over all runs, the first occurrence kept; ``run``: within each run; ``none``: keep every sample), and a
``run`` column holding the ensemble member. One file per finger: ``finger1.csv`` ... with header ``E,L,run``;
this is what ``graspsim learn-contact`` reads.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from sim.errors import DataError, UserError
from sim.fileio import atomic_write_text


def load_results(folder):
    """The results of a run folder (``sim.results.load``), with one-line errors."""
    from sim import results
    p = Path(folder)
    if not p.exists():
        raise DataError(f"{p}: no such results folder (write one with 'graspsim run ... --out {p}')")
    return results.load(p)


def finger_signals(r, finger: int, names=("E", "L")) -> list[np.ndarray]:
    """``hand.E<i>``, ``hand.L<i>`` (or other names) as (members, T) arrays; a single run becomes one member."""
    out = []
    for nm in names:
        key = _find(r, f"{nm}{finger}")
        a = np.asarray(r[key], dtype=float)
        out.append(a[None, :] if a.ndim == 1 else a)
    return out


def _find(r, port: str) -> str:
    hits = [k for k in r.names if k == port or k.endswith("." + port)]
    if not hits:
        import difflib
        near = difflib.get_close_matches(f"hand.{port}", r.names, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else f" (logged: {', '.join(r.names) or 'none'})"
        raise DataError(f"no logged signal 'hand.{port}' in the results{hint}; log it with e.g. "
                        f"'log: [hand.E*, hand.L*]'")
    if len(hits) > 1 and f"hand.{port}" in hits:
        return f"hand.{port}"
    return hits[0]


def _decimals(res: float) -> int:
    """Decimals that write every multiple of ``res`` exactly (0.01 -> 2, 0.025 -> 3), at most 12."""
    for d in range(13):
        if abs(round(res, d) - res) <= 1e-12 * max(1.0, abs(res)):
            return d
    return 12


def clean_bends(E: np.ndarray, L: np.ndarray, res_E=0.01, res_L=0.01, unique="all", members=None):
    """(members, T) arrays -> integer lattice indices (iE, iL, run) after the paper's cleaning.

    ``members`` labels the rows (the ensemble member each came from); default 0, 1, 2, ...
    """
    if E.shape != L.shape:
        raise DataError(f"E and L differ in shape ({E.shape} vs {L.shape})")
    if not (np.all(np.isfinite(E)) and np.all(np.isfinite(L))):
        raise DataError("the results hold non-finite E or L values (did the run stop early?)")
    iE = np.rint(E / res_E).astype(np.int64)
    iL = np.rint(L / res_L).astype(np.int64)
    labels = np.arange(E.shape[0]) if members is None else np.asarray(members, dtype=np.int64)
    if labels.shape != (E.shape[0],):
        raise DataError(f"the results name {labels.size} members but hold {E.shape[0]} runs")
    run = np.broadcast_to(labels[:, None], E.shape)
    iE, iL, run = iE.ravel(), iL.ravel(), run.ravel()
    if unique == "none":
        return iE, iL, run
    if unique == "all":
        key = np.stack([iE, iL], axis=1)
    else:
        key = np.stack([run, iE, iL], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    keep = np.sort(first)
    return iE[keep], iL[keep], run[keep]


def write_csv(path, iE, iL, run, res_E=0.01, res_L=0.01) -> Path:
    dE, dL = _decimals(res_E), _decimals(res_L)
    buf = io.StringIO()
    buf.write("E,L,run\n")
    E = iE * res_E
    L = iL * res_L
    lines = [f"{e:.{dE}f},{l:.{dL}f},{k}" for e, l, k in zip(E.tolist(), L.tolist(), run.tolist())]
    buf.write("\n".join(lines))
    if lines:
        buf.write("\n")
    return atomic_write_text(path, buf.getvalue())


def cmd_export(args) -> int:
    for res, nm in ((args.res_E, "--res-E"), (args.res_L, "--res-L")):
        if not (res > 0 and math.isfinite(res)):
            raise UserError(f"{nm} must be a positive resolution, got {res}")
    fingers = _parse_fingers(args.fingers)
    r = load_results(args.results)
    out = Path(args.csv)
    members = r.info.get("members")          # set when only some members ran (graspsim run --member K)
    for i in fingers:
        E, L = finger_signals(r, i)
        iE, iL, run = clean_bends(E, L, args.res_E, args.res_L, args.unique, members=members)
        path = write_csv(out / f"{args.prefix}{i}.csv", iE, iL, run, args.res_E, args.res_L)
        print(f"{path}: {iE.size} points from {E.shape[0]} run{'s' if E.shape[0] != 1 else ''} "
              f"({E.size} samples)")
    return 0


def _parse_fingers(text: str) -> list[int]:
    try:
        fingers = [int(f) for f in str(text).split(",") if f.strip()]
    except ValueError:
        raise UserError(f"--fingers must be a comma-separated list of 1, 2, 3, got {text!r}") from None
    if not fingers or any(f not in (1, 2, 3) for f in fingers):
        raise UserError(f"--fingers must be a comma-separated list of 1, 2, 3, got {text!r}")
    return fingers


def cmd_report_bends(args) -> int:
    from reports.bends import build_report
    r = load_results(args.results)
    touch = load_results(args.touch) if args.touch else None
    path = build_report(r, args.out, touch=touch, finger=args.finger, title=args.title)
    print(f"wrote {path}")
    return 0


def register(commands, reports) -> None:
    p = commands.add_parser(
        "export", help="export finger-bend results as per-finger E, L, run CSV files",
        description="Write one CSV per finger (header E,L,run) from a results folder, cleaned as the paper does: "
                    "rounded to the sensor resolution, duplicate lattice points removed, a run column. "
                    "'graspsim learn-contact' reads these files.")
    p.add_argument("results", help="results folder written by 'graspsim run --out'")
    p.add_argument("--csv", required=True, metavar="FOLDER", help="output folder for finger1.csv ... finger3.csv")
    p.add_argument("--fingers", default="1,2,3", help="fingers to export (default 1,2,3)")
    p.add_argument("--unique", default="all", choices=("all", "run", "none"),
                   help="remove duplicate (E, L) points over all runs (default, the paper's cleaning), within "
                        "each run, or not at all")
    p.add_argument("--res-E", dest="res_E", type=float, default=0.01, help="encoder resolution, mm (default 0.01)")
    p.add_argument("--res-L", dest="res_L", type=float, default=0.01,
                   help="load-cell resolution, N (default 0.01)")
    p.add_argument("--prefix", default="finger", help="file name prefix (default 'finger')")
    p.set_defaults(func=cmd_export)

    p = reports.add_parser(
        "bends", help="finger-bend report (the paper's Figs. 7, 8, 9)",
        description="Load cell against lead-screw position: one bend (Fig. 7, with the contact-twice run if "
                    "--touch is given), every bend per finger (Fig. 8) and the three fingers (Fig. 9), with the "
                    "metrics the paper's figures set as targets.")
    p.add_argument("results", help="results folder of an ensemble of finger_bend.yaml")
    p.add_argument("--touch", default=None, help="results folder of finger_touch.yaml (Fig. 7's contact-twice run)")
    p.add_argument("--finger", type=int, default=1, choices=(1, 2, 3), help="finger of Fig. 7 (default 1)")
    p.add_argument("--title", default=None, help="page title")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_report_bends)
