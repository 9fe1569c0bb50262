"""Commands ``graspsim learn-contact``, ``graspsim detect`` and ``graspsim report contact``.

Data files: CSV with a header holding columns ``E`` (lead-screw position, mm) and ``L`` (load cell, N), optionally
``run``; or .npz with arrays ``E``, ``L`` (and optionally ``run``). Bad data raises a DataError (one line, exit 2).
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from sim.errors import DataError, UserError


# ---------------------------------------------------------------------- data files
class Data:
    """E, L (float arrays), run (int array or None) and, for CSV, the header and raw rows (kept for ``detect``)."""

    def __init__(self, E, L, run=None, header=None, rows=None, path=""):
        self.E, self.L, self.run, self.header, self.rows, self.path = E, L, run, header, rows, path

    def points(self) -> np.ndarray:
        return np.column_stack([self.E, self.L])


def read_data(path, min_points=2) -> Data:
    """Read a bends file (.csv or .npz) with clear one-line errors."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: file not found")
    if p.suffix.lower() == ".npz":
        data = _read_npz(p)
    else:
        data = _read_csv(p)
    if data.E.size < min_points:
        raise DataError(f"{p}: need at least {min_points} data points, got {data.E.size}")
    return data


def _read_npz(p: Path) -> Data:
    try:
        with np.load(p, allow_pickle=False) as z:
            files = set(z.files)
            missing = [c for c in ("E", "L") if c not in files]
            if missing:
                raise DataError(f"{p}: missing array {missing[0]!r} (arrays: {', '.join(sorted(files)) or 'none'})")
            E, L = np.asarray(z["E"]), np.asarray(z["L"])
            run = np.asarray(z["run"]) if "run" in files else None
    except DataError:
        raise
    except Exception as e:
        raise DataError(f"{p}: not a readable .npz file ({type(e).__name__})") from None
    out = []
    for name, a in (("E", E), ("L", L)):
        if a.ndim != 1 or a.dtype.kind not in "iuf":
            raise DataError(f"{p}: array {name!r} must be a 1-D numeric array, got {a.dtype} {a.shape}")
        a = a.astype(float)
        bad = ~np.isfinite(a)
        if bad.any():
            raise DataError(f"{p}: array {name!r} element {int(np.flatnonzero(bad)[0])} is not finite ({a[bad][0]})")
        out.append(a)
    if out[0].shape != out[1].shape:
        raise DataError(f"{p}: arrays 'E' and 'L' differ in length ({out[0].size} vs {out[1].size})")
    if run is not None:
        if run.shape != out[0].shape or run.dtype.kind not in "iuf":
            raise DataError(f"{p}: array 'run' must be numeric with the length of 'E'")
        run = run.astype(np.int64)
    return Data(out[0], out[1], run, path=str(p))


def _read_csv(p: Path) -> Data:
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"{p}: cannot read ({type(e).__name__})") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(f"{p}: empty file (expected a header with columns E and L)") from None
    except csv.Error as e:
        raise DataError(f"{p}:1: malformed CSV ({e})") from None
    names = [h.strip() for h in header]
    for col in ("E", "L"):
        if col not in names:
            import difflib
            near = difflib.get_close_matches(col, names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near and near[0] != col else ""
            raise DataError(f"{p}:1: missing column {col!r} (columns: {', '.join(names) or 'none'}){hint}")
    iE, iL = names.index("E"), names.index("L")
    iR = names.index("run") if "run" in names else None
    rows, E, L, R = [], [], [], []
    try:
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < len(names):
                raise DataError(f"{p}:{lineno}: expected {len(names)} columns, got {len(row)}")
            vals = []
            for col, i in (("E", iE), ("L", iL)):
                try:
                    v = float(row[i])
                except ValueError:
                    raise DataError(f"{p}:{lineno}: column {col}: {row[i].strip()!r} is not a number") from None
                if not math.isfinite(v):
                    raise DataError(f"{p}:{lineno}: column {col}: value {row[i].strip()!r} is not finite")
                vals.append(v)
            E.append(vals[0])
            L.append(vals[1])
            if iR is not None:
                try:
                    R.append(int(float(row[iR])))
                except (ValueError, OverflowError):
                    raise DataError(f"{p}:{lineno}: column run: {row[iR].strip()!r} is not an integer") from None
            rows.append(row)
    except csv.Error as e:
        raise DataError(f"{p}: malformed CSV ({e})") from None
    return Data(np.array(E, dtype=float), np.array(L, dtype=float), np.array(R, dtype=np.int64) if iR is not None
                else None, header, rows, str(p))


def load_model(path):
    from blocks.contact import ContactModel
    return ContactModel.load(path)


# ---------------------------------------------------------------------- handlers
def cmd_learn(args) -> int:
    from blocks.contact import ContactModel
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
    model = load_model(args.model)
    data = read_data(args.data, min_points=1)
    if args.side == "both":
        c = np.asarray(model.is_contact(data.E, data.L), dtype=bool)
    else:           # the detector block's own decision, so an offline run matches what a diagram's detector says
        from blocks.contact import ContactDetector
        c = np.asarray(ContactDetector(model=model, side=args.side).decide(data.E, data.L), dtype=bool)
    if args.latch:
        c = _latch(c, data.run)
    out = args.out
    if data.rows is not None:
        lines = io.StringIO()
        w = csv.writer(lines, lineterminator="\n")
        w.writerow(list(data.header) + ["contact"])
        for row, ci in zip(data.rows, c.tolist()):
            w.writerow(list(row[:len(data.header)]) + [int(ci)])
        text = lines.getvalue()
    else:
        lines = io.StringIO()
        w = csv.writer(lines, lineterminator="\n")
        cols = ["E", "L"] + (["run"] if data.run is not None else [])
        w.writerow(cols + ["contact"])
        for i in range(data.E.size):
            w.writerow([repr(float(data.E[i])), repr(float(data.L[i]))]
                       + ([int(data.run[i])] if data.run is not None else []) + [int(c[i])])
        text = lines.getvalue()
    if out in (None, "-"):
        sys.stdout.write(text)
    else:
        from sim.fileio import atomic_write_text
        atomic_write_text(out, text)
        n = int(c.sum())
        first = f"; first at row {int(np.argmax(c)) + 1} (E = {data.E[np.argmax(c)]:g} mm)" if n else ""
        print(f"{out}: {n} of {c.size} samples flagged as contact{first}")
    return 0


def _latch(c: np.ndarray, run) -> np.ndarray:
    """Once contact, stay contact until the run changes."""
    if run is None:
        return np.maximum.accumulate(c)
    out = c.copy()
    starts = np.flatnonzero(np.r_[True, run[1:] != run[:-1]])
    ends = np.r_[starts[1:], c.size]
    for s, e in zip(starts, ends):
        out[s:e] = np.maximum.accumulate(c[s:e])
    return out


def cmd_report(args) -> int:
    from reports.contact import build_report
    model = load_model(args.model)
    data = read_data(args.data)
    run = read_data(args.run, min_points=1) if args.run else None
    path = build_report(model, data, args.out, run=run, title=args.title)
    print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------------- registration
def register(commands, reports) -> None:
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
    p.set_defaults(func=cmd_learn)

    p = commands.add_parser(
        "detect", help="flag contact samples in a run (Algorithm 2)",
        description="Run the contact detector (the paper's Algorithm 2) over every row of a data file and write "
                    "the rows with a contact column (0/1).")
    p.add_argument("model", help="contact model (.npz from learn-contact)")
    p.add_argument("data", help="run file (.csv or .npz) with columns E, L")
    p.add_argument("--out", default=None, help="output CSV (default: standard output)")
    p.add_argument("--latch", action="store_true", help="once contact, stay contact until the run changes")
    p.add_argument("--side", choices=("both", "above"), default="both",
                   help="both (default, the paper's form): any reading outside the band is contact; above: a reading "
                        "below the band is not (a contact only raises L; the grasp diagrams' detectors use it)")
    p.set_defaults(func=cmd_detect)

    p = reports.add_parser(
        "contact", help="contact-model report (the paper's Figs. 8, 11, 13, 14)",
        description="Figures of a contact model and its data: bends, density, tuned clusters, a run with flags.")
    p.add_argument("model", help="contact model (.npz)")
    p.add_argument("--data", required=True, help="the bends the model was learned from (.csv or .npz)")
    p.add_argument("--run", default=None, help="a run to flag (default: the first run of --data)")
    p.add_argument("--title", default=None, help="page title")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_report)
