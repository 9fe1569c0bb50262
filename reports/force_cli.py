"""Command ``graspsim report force RESULTS --out DIR``: the paper's Figs. 15/16 for a run with a plant, a contact
detector and force estimators (e.g. ``graspsim run diagrams/force_touch.yaml``). See reports/force.py."""

from __future__ import annotations


def cmd_report_force(args) -> int:
    from reports.force import build_report
    from reports.bends_data import load_results
    r = load_results(args.results)
    path = build_report(r, args.out, finger=args.finger, member=args.member, title=args.title)
    print(f"wrote {path}")
    return 0


def add_report_force(reports):
    p = reports.add_parser(
        "force", help="force-estimation report (the paper's Figs. 15/16)",
        description="Load cell and its decomposition (gravity, lock, drag, contact, noise), each estimator's "
                    "L_challenges against the true one around detection, the estimated force against the true "
                    "tip force, and a table of estimator errors over every member of the run.")
    p.add_argument("results", help="results folder of a run with a HandPlant, a ContactDetector and estimators "
                                   "(e.g. diagrams/force_touch.yaml)")
    p.add_argument("--finger", type=int, default=None, choices=(1, 2, 3),
                   help="finger (default: the one the estimators read, from the run's wires)")
    p.add_argument("--member", type=int, default=0, help="ensemble member drawn in the figures (default 0)")
    p.add_argument("--title", default=None, help="page title")
    p.add_argument("--out", required=True, help="output folder")
    return p
