"""Commands ``graspsim export`` (run results -> per-finger E, L, run CSV) and ``graspsim report bends``.

``export`` cleans the bends as the paper does: every value rounded to its resolution (the plant's
sensors already are), the runs concatenated in member order, duplicate (E, L) lattice points removed (``--unique
all``: over all runs, the first occurrence kept; ``run``: within each run; ``none``: keep every sample), and a
``run`` column holding the ensemble member. One file per finger: ``finger1.csv`` ... with header ``E,L,run``;
this is what ``graspsim learn-contact`` reads. The cleaning and the files are :mod:`reports.bends_data`'s; this
module is imported by every ``graspsim`` call (the parsers), its handlers import the libraries.
"""

from __future__ import annotations

import math
from pathlib import Path

from sim.errors import UserError


#: the bends-data functions this module held before reports.bends_data (``from reports.hand_cli import clean_bends``
#: keeps working; imported on first use, so that building the parsers does not import numpy)
_MOVED = ("load_results", "finger_signals", "clean_bends", "write_csv")


def __getattr__(name):
    if name in _MOVED:
        from reports import bends_data
        return getattr(bends_data, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def cmd_export(args) -> int:
    from reports.bends_data import clean_bends, finger_signals, load_results, write_csv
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
    from reports.bends_data import load_results
    r = load_results(args.results)
    touch = load_results(args.touch) if args.touch else None
    path = build_report(r, args.out, touch=touch, finger=args.finger, title=args.title)
    print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------------- parsers (the table: sim.cli.COMMANDS)
def add_export(commands):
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
    return p


def add_report_bends(reports):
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
    return p
