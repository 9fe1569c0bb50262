"""Commands ``graspsim learn-contact``, ``graspsim detect`` and ``graspsim report contact``.

Data files: CSV with a header holding columns ``E`` (lead-screw position, mm) and ``L`` (load cell, N), optionally
``run``; or .npz with arrays ``E``, ``L`` (and optionally ``run``), read by :mod:`reports.bends_data`. Bad data
raises a DataError (one line, exit 2). This module is imported by every ``graspsim`` call (the parsers): the
libraries are imported inside the handlers.
"""

from __future__ import annotations

import json
import math
import sys

from sim.errors import UserError


def load_model(path):
    from blocks.contact import ContactModel
    return ContactModel.load(path)


# ---------------------------------------------------------------------- handlers
def cmd_learn(args) -> int:
    from blocks.contact import ContactModel
    from reports.bends_data import read_data
    if args.max_pts is not None and args.max_pts < 1:
        raise UserError(f"--max-pts must be >= 1, got {args.max_pts}")
    dE, dL = args.resolution
    for v in (dE, dL):
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"--resolution must be two numbers > 0 (dE mm, dL N), got {dE} {dL}")
    data = read_data(args.data)
    model = ContactModel(max_pts=args.max_pts, fos=args.fos, fos_eps=args.fos_eps, fos_pts=args.fos_pts,
                         resolution=(dE, dL), count_rule=args.count_rule, method=args.method, eps_max=args.eps_max)
    progress = None
    if args.method == "literal" and sys.stderr.isatty() and not args.json:
        def progress(n, k, m):
            print(f"\r  check {n}: Eps = {model.lattice.eps(k):g}, MinPts = {m}   ", end="", file=sys.stderr)
    model.fit(data.points(), progress=progress)
    if progress:
        print(file=sys.stderr)
    if args.out:
        model.save(args.out)
    s = model.summary()
    s["fit_seconds"] = round(model.fit_seconds_, 4)
    s["out"] = str(args.out) if args.out else None
    if args.json:
        print(json.dumps(s))
    else:
        print(f"{data.path}: {s['n_raw_points']} rows, {s['n_points']} distinct lattice points")
        print(f"Algorithm 1 ({s['method']}, {s['count_rule']}): Eps = {s['eps']:g}, MinPts = {s['min_pts']} "
              f"after {s['n_checks']} checks ({s['n_evals']} evaluated, {s['fit_seconds']:.3g} s)")
        print(f"tEps = {s['t_eps']:g} (FoS_eps {s['fos_eps']:g}), tMinPts = {s['t_min_pts']} "
              f"(FoS_pts {s['fos_pts']:g})")
        print(f"leave-one-out: {s['loo_contact_count']:,} of {s['n_points']:,} points of D read as contact "
              f"({100 * s['loo_contact_fraction']:.3g} %); index {s['index_bytes']:,} bytes")
        if args.out:
            print(f"saved {args.out}")
    return 0


def cmd_detect(args) -> int:
    import numpy as np
    from reports.bends_data import flagged_csv, latch, read_data
    if args.confirm < 1:
        raise UserError(f"--confirm must be an integer >= 1, got {args.confirm}")
    if not (args.e_slack >= 0 and np.isfinite(args.e_slack)):
        raise UserError(f"--e-slack must be a number of mm >= 0, got {args.e_slack}")
    model = load_model(args.model)
    data = read_data(args.data, min_points=1)
    if args.confirm > 1 or args.e_slack > 0:    # the block's own decision, confirmation counted afresh per run
        from blocks.contact import ContactDetector
        from sim.errors import ParameterError
        try:
            det = ContactDetector(model=model, side=args.side, confirm=args.confirm, e_slack=args.e_slack)
        except ParameterError as e:
            raise UserError(f"--e-slack: {e}") from None
        c = np.asarray(det.decide(data.E, data.L, run=data.run), dtype=bool)
    elif args.side == "both":
        c = np.asarray(model.is_contact(data.E, data.L), dtype=bool)
    else:           # the detector block's own decision, so an offline run matches what a diagram's detector says
        from blocks.contact import ContactDetector
        c = np.asarray(ContactDetector(model=model, side=args.side).decide(data.E, data.L), dtype=bool)
    if args.latch:
        c = latch(c, data.run)
    out = args.out
    text = flagged_csv(data, c)
    if out in (None, "-"):
        sys.stdout.write(text)
    else:
        from sim.fileio import atomic_write_text
        atomic_write_text(out, text)
        n = int(c.sum())
        first = f"; first at row {int(np.argmax(c)) + 1} (E = {data.E[np.argmax(c)]:g} mm)" if n else ""
        print(f"{out}: {n} of {c.size} samples flagged as contact{first}")
    return 0


def cmd_report(args) -> int:
    from reports.bends_data import read_data
    from reports.contact import build_report
    model = load_model(args.model)
    data = read_data(args.data)
    run = read_data(args.run, min_points=1) if args.run else None
    path = build_report(model, data, args.out, run=run, title=args.title)
    print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------------- parsers (the table: sim.cli.COMMANDS)
def add_learn_contact(commands):
    p = commands.add_parser(
        "learn-contact", help="learn a contact model (Algorithm 1) from non-contact bends",
        description="Tune DBSCAN's (Eps, MinPts) on non-contact finger-bending data (the paper's Algorithm 1) and "
                    "save the contact model. Data: CSV with columns E (mm) and L (N), optionally run; or .npz.")
    p.add_argument("data", help="bends file (.csv or .npz)")
    p.add_argument("--max-pts", type=int, default=20, help="upper end of the MinPts range (default 20)")
    p.add_argument("--fos", type=float, default=1.5, help="safety factor for both tEps and tMinPts (default 1.5)")
    p.add_argument("--fos-eps", type=float, default=None, help="safety factor for tEps only (default --fos)")
    p.add_argument("--fos-pts", type=float, default=None, help="safety factor for tMinPts only (default --fos)")
    p.add_argument("--resolution", type=float, nargs=2, default=(0.01, 0.01), metavar=("DE", "DL"),
                   help="lattice steps of E (mm) and L (N) (default 0.01 0.01)")
    p.add_argument("--count-rule", default="ge_others", choices=("ge_others", "gt_others", "ge_incl_self"),
                   help="core-point rule (default ge_others: sklearn min_samples = MinPts + 1)")
    p.add_argument("--method", default="fast", choices=("fast", "literal"),
                   help="fast (exact, default) or literal (scikit-learn DBSCAN in the paper's loop)")
    p.add_argument("--eps-max", type=float, default=None, help="stop with an error if Eps would exceed this")
    p.add_argument("--out", default=None, help="save the model here (.npz)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def add_detect(commands):
    p = commands.add_parser(
        "detect", help="flag contact samples in a run (Algorithm 2)",
        description="Run the contact detector (the paper's Algorithm 2) over every row of a data file and write "
                    "the rows with a contact column (0/1).")
    p.add_argument("model", help="contact model (.npz from learn-contact)")
    p.add_argument("data", help="run file (.csv or .npz) with columns E, L")
    p.add_argument("--out", default=None, help="output CSV (default: standard output)")
    p.add_argument("--latch", action="store_true", help="once contact, stay contact until the run changes")
    p.add_argument("--confirm", type=int, default=1, metavar="K",
                   help="contact only after K consecutive contact samples of a run (default 1: every sample; K adds "
                        "K - 1 samples of latency)")
    p.add_argument("--e-slack", type=float, default=0.0, metavar="MM",
                   help="a reading the band holds within +-MM of its E is no contact (default 0: the paper's band; "
                        "the grasp diagrams use 0.1, which covers the self-lock zone's sparse bends)")
    p.add_argument("--side", choices=("both", "above"), default="both",
                   help="both (default, the paper's form): any reading outside the band is contact; above: a reading "
                        "below the band is not (a contact only raises L; the grasp diagrams' detectors use it)")
    return p


def add_report(reports):
    p = reports.add_parser(
        "contact", help="contact-model report (the paper's Figs. 8, 11, 13, 14)",
        description="Figures of a contact model and its data: bends, density, tuned clusters, a run with flags.")
    p.add_argument("model", help="contact model (.npz)")
    p.add_argument("--data", required=True, help="the bends the model was learned from (.csv or .npz)")
    p.add_argument("--run", default=None, help="a run to flag (default: the first run of --data)")
    p.add_argument("--title", default=None, help="page title")
    p.add_argument("--out", required=True, help="output folder")
    return p
