"""Command ``graspsim report grasp RESULTS --out DIR [--animate]``: the paper's Figs. 21-24 for a stable-grasp run
(``graspsim run diagrams/stable_grasp.yaml``), or for an ensemble's folder (``--ensemble N``: members.csv and
summary.json) its distributions first, then a kept member's figures. See reports/grasp_report.py and
reports/ensemble_figures.py."""

from __future__ import annotations

from pathlib import Path


def cmd_report_grasp(args) -> int:
    from reports.ensemble_figures import load_ensemble
    from reports.grasp_report import build_ensemble_report, build_report
    from reports.bends_data import load_results
    ens = load_ensemble(args.results) if Path(args.results).is_dir() else None
    opts = dict(animate=args.animate, models=args.models, title=args.title, where=args.results, frames=args.frames)
    if ens is None:                 # a single run (or an ensemble of the plain runner): today's report
        r = load_results(args.results)
        path = build_report(r, args.out, member=0 if args.member is None else args.member, **opts)
    else:
        r = load_results(args.results) if (Path(args.results) / "signals.npz").is_file() else None
        path = build_ensemble_report(ens, r, args.out, member=args.member, **opts)
    print(f"wrote {path}")
    return 0


def add_report_grasp(reports):
    p = reports.add_parser(
        "grasp", help="stable-grasp report (the paper's Figs. 21-24; an ensemble's distributions)",
        description="E-L curves over the contact model's band with the detected contacts, desired / estimated / "
                    "true forces per finger with the phases shaded, the object's path and the push, rotation "
                    "angles against their targets, a top view of the palm at the key moments, and the Figs. "
                    "22-24 acceptance criteria with pass/fail, all from the plant's ground truth. Of an ensemble's "
                    "folder (graspsim run ... --ensemble N): the grasp's success rate, each check's pass rate with "
                    "its 95 % interval and worst members, histograms of the summary metrics, then the figures of "
                    "one kept member (--member).")
    p.add_argument("results", help="results folder of a stable-grasp run (graspsim run diagrams/stable_grasp.yaml "
                                   "--out DIR, or a variant such as grasp_push.yaml), or of an ensemble of it")
    p.add_argument("--animate", action="store_true",
                   help="also write an animation of the top view over the whole run (GIF; MP4 too with ffmpeg)")
    p.add_argument("--frames", type=int, default=200, help="most frames of the animation (default 200)")
    p.add_argument("--member", type=int, default=None,
                   help="member drawn: of an ensemble's folder, the ensemble member index, one of the kept ones "
                        "(default: the first kept); else the row of the signals (default 0)")
    p.add_argument("--models", default=None,
                   help="folder of the contact models finger1..3.npz (default: the repository's diagrams/models)")
    p.add_argument("--title", default=None, help="page title")
    p.add_argument("--out", required=True, help="output folder")
    return p
