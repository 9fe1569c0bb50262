"""Command ``graspsim report grasp RESULTS --out DIR [--animate]``: the paper's Figs. 21-24 for a stable-grasp run
(``graspsim run diagrams/stable_grasp.yaml``). See reports/grasp_report.py."""

from __future__ import annotations


def cmd_report_grasp(args) -> int:
    from reports.grasp_report import build_report
    from reports.hand_cli import load_results
    r = load_results(args.results)
    path = build_report(r, args.out, animate=args.animate, member=args.member, models=args.models,
                        title=args.title, where=args.results, frames=args.frames)
    print(f"wrote {path}")
    return 0


def register(commands, reports) -> None:
    p = reports.add_parser(
        "grasp", help="stable-grasp report (the paper's Figs. 21-24)",
        description="E-L curves over the contact model's band with the detected contacts, desired / estimated / "
                    "true forces per finger with the phases shaded, the object's path and the push, rotation "
                    "angles against their targets, a top view of the palm at the key moments, and the Figs. "
                    "22-24 acceptance criteria with pass/fail, all from the plant's ground truth.")
    p.add_argument("results", help="results folder of a stable-grasp run (graspsim run diagrams/stable_grasp.yaml "
                                   "--out DIR, or a variant such as grasp_push.yaml)")
    p.add_argument("--animate", action="store_true",
                   help="also write an animation of the top view over the whole run (GIF; MP4 too with ffmpeg)")
    p.add_argument("--frames", type=int, default=200, help="most frames of the animation (default 200)")
    p.add_argument("--member", type=int, default=0, help="ensemble member drawn (default 0)")
    p.add_argument("--models", default=None,
                   help="folder of the contact models finger1..3.npz (default: the repository's diagrams/models)")
    p.add_argument("--title", default=None, help="page title")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_report_grasp)
