"""The ensemble section of ``graspsim report grasp``: what a chunked ensemble's results folder says about the grasp
(``graspsim run diagrams/stable_grasp.yaml --ensemble N --out DIR``, sim/montecarlo.py).

    ens = load_ensemble("runs/mc")            # members.csv, summary.json, config.yaml; None: not an ensemble folder
    add_ensemble_section(page, ens)           # a reports.page.ReportPage

The folder holds ``members.csv`` (one row per member: its checks, the grasp summary columns of
``reports.grasp_summary.columns``, final values), ``summary.json`` (key ``ensemble_summary``: each check's pass rate
with its 95 % Wilson interval and worst members, the rates and distributions of the summary columns, the kept and
stopped members) and, when some members' signals were kept, ``signals.npz`` (those members only; their ensemble
indices in ``info["members"]``). The section: the grasp's success rate (``HEADLINE``, the object held) with its
interval; a table of each check's pass rate, interval and required rate, and a figure of them (a dot and error bar
per check, the required rate marked); the members that failed a check, worst first, with the command that reruns
one alone; histograms of the summary metrics per finger (detection lag, true tip force at detection, force errors
estimated and true) and of Phase 3's start, the slip and the push's peak displacement, with the median, the 5-95 %
range and the checks' limits; and a table of those distributions. Rates and intervals are summary.json's own
(recomputed from members.csv only when a field is missing).
"""

from __future__ import annotations

import json
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reports.grasp_report import COLOURS, _val
from reports.grasp_summary import HEADLINE
from sim.checks import distribution, wilson_interval
from sim.errors import DataError, UserError

#: small multiples, one row per quantity and one column per finger: (x label, members.csv column, the check limit
#: drawn: (check name, metric) with {i} the finger)
FINGER_PANELS = (
    ("detection lag, samples", "finger{i}.lag", ("detect-{i}", "latency_ticks")),
    ("true tip force at detection, N", "finger{i}.F_tip", ("tip-force-at-detection-{i}", "max")),
    ("force error, estimated vs target (RMS), N", "force_error{i}.estimated", None),
    ("force error, true vs target (RMS), N", "force_error{i}.true", None),
)
#: the last row: one quantity per panel
SINGLE_PANELS = (
    ("Phase 3 begins, s", "phase3", None),
    ("slip after the support went away, mm", "slip", ("held", "max")),
    ("push, peak planar displacement, mm", "push.peak", None),
)
MAX_BINS = 30
#: a check's limit is drawn on a histogram when the axis then spans at most this many times the data's range
LIMIT_SPAN = 12


@dataclass
class Ensemble:
    """An ensemble's results folder as read by :func:`load_ensemble`."""
    folder: Path
    columns: dict            # members.csv: column -> values (None for an empty cell), in member order
    summary: dict            # summary.json's ensemble_summary
    info: dict               # the rest of summary.json (diagram, seed, ticks, dt, ...)
    required: dict           # check name -> the pass rate it requires (config.yaml's checks; 1 by default)
    config: dict | None

    @property
    def n_members(self) -> int:
        return len(self.columns["member"])

    @property
    def name(self) -> str:
        return str((self.config or {}).get("name") or self.info.get("diagram") or "ensemble")

    @property
    def kept(self) -> list:
        """The members whose signals are in the folder's signals.npz (none without it)."""
        if not (self.folder / "signals.npz").is_file():
            return []
        return list(self.summary.get("kept_members") or [])


# ---------------------------------------------------------------------- reading the folder
def load_ensemble(folder) -> Ensemble | None:
    """The ensemble in ``folder``, or None when it is not an ensemble's folder (no members.csv; or a single run's
    signals.npz and summary.json beside an older members.csv)."""
    folder = Path(folder)
    table = folder / "members.csv"
    if not table.is_file():
        return None
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    if not isinstance(summary, dict) or not isinstance(summary.get("ensemble_summary"), dict):
        if (folder / "signals.npz").is_file():
            return None                       # a single run written over an ensemble's folder
        raise DataError(f"{folder}: members.csv but no ensemble summary in summary.json (write the folder with "
                        f"'graspsim run DIAGRAM --ensemble N --out {folder}')")
    from sim.sweep import read_table
    rows = read_table(table)
    columns = {name: [_cell(r[name]) for r in rows] for name in (rows[0] if rows else ())}
    name = HEADLINE[0]
    if "member" not in columns or name not in columns:
        raise DataError(f"{table}: not a stable-grasp ensemble: no '{name}' column (run diagrams/stable_grasp.yaml "
                        f"or a variant with --ensemble N)")
    config = None
    if (folder / "config.yaml").is_file():
        import yaml
        config = yaml.safe_load((folder / "config.yaml").read_text())
    info = {k: v for k, v in summary.items() if k != "ensemble_summary"}
    return Ensemble(folder, columns, summary["ensemble_summary"], info, _required(config), config)


def _cell(text: str):
    """A members.csv cell back as a value: empty -> None, True/False, an int, a float, else the text."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _required(config) -> dict:
    """check name -> its required pass rate, from the configuration's checks (their defaults applied)."""
    from sim.checks import parse_checks
    try:
        checks = parse_checks((config or {}).get("checks"), lambda keypath: "config.yaml")
    except UserError:
        return {}
    return {c.name: float(c.spec.pass_rate) for c in checks}


def _values(ens: Ensemble, column: str) -> np.ndarray:
    """The defined numeric values of a members.csv column."""
    v = [x for x in ens.columns.get(column, ()) if isinstance(x, (int, float)) and not isinstance(x, bool)]
    return np.asarray(v, dtype=float)[~np.isnan(np.asarray(v, dtype=float))] if v else np.zeros(0)


def _rate(ens: Ensemble, column: str) -> dict | None:
    """summary.json's rate of a boolean column (rate, count, n, ci95), else counted in members.csv."""
    r = (ens.summary.get("rates") or {}).get(column)
    if r and r.get("rate") is not None:
        return r
    v = [x for x in ens.columns.get(column, ()) if isinstance(x, bool)]
    if not v:
        return None
    k, n = sum(v), len(v)
    return {"rate": k / n, "count": k, "n": n, "ci95": list(wilson_interval(k, n))}


def check_rates(ens: Ensemble) -> list[dict]:
    """Per check: name, kind, members, passing, pass_rate, ci95, required, passed, and the failing worst members."""
    out = []
    for c in ens.summary.get("checks") or ():
        flags = [x for x in ens.columns.get(f"{c['name']}.passed", ()) if isinstance(x, bool)]
        n = c.get("members", len(flags))
        k = n - c["failed_members"] if "failed_members" in c else sum(flags)
        rate = c.get("pass_rate", k / n if n else None)
        out.append({"name": c["name"], "kind": c.get("kind"), "members": n, "passing": k, "pass_rate": rate,
                    "ci95": list(c.get("pass_rate_ci95") or wilson_interval(k, n)),
                    "required": ens.required.get(c["name"]), "passed": bool(c.get("passed")),
                    "limits": c.get("limits") or {},
                    "worst": [w for w in c.get("worst_members") or () if not w.get("passed", True)]})
    return out


def rerun_line(ens: Ensemble, member: int) -> str | None:
    """The command that reruns ``member`` alone: one of summary.json's rerun commands with its member changed."""
    commands = [w.get("command") for c in ens.summary.get("checks") or () for w in c.get("worst_members") or ()]
    commands += [s.get("command") for s in ens.summary.get("stopped_members") or ()]
    for cmd in filter(None, commands):
        words = shlex.split(cmd)
        if "--member" in words[:-1]:
            words[words.index("--member") + 1] = str(member)
            return shlex.join(words)
    return None


def keep_command(ens: Ensemble) -> str:
    """The command that reruns the ensemble keeping K members' signals."""
    cmd = rerun_line(ens, 0)
    if cmd:
        words = shlex.split(cmd)
        i = words.index("--member")
        return shlex.join(words[:i] + words[i + 2:] + ["--keep", "K", "--out", "DIR"])
    return (f"graspsim run DIAGRAM --ensemble {ens.info.get('ensemble') or ens.n_members} --seed "
            f"{ens.info.get('seed', 0)} --keep K --out DIR")


def keep_hint(ens: Ensemble) -> str:
    """The note of a page without members' figures: how to keep some."""
    return (f"No member's signals were kept in {ens.folder} (signals.npz is absent, e.g. --keep none), so the page "
            f"is the ensemble alone. To draw members' figures, keep K of them: {keep_command(ens)} (the first "
            f"members, then those failing a check, worst first), then 'graspsim report grasp DIR --member M'; or "
            f"rerun one member alone with its command above.")


def kept_row(result, member, ens: Ensemble):
    """(member, row, kept): the ensemble member drawn (default: the first kept), its row in the kept signals
    (None when one member was kept: a single run) and the kept members; refuses a member whose signals were not
    kept, naming those that were."""
    kept = [int(m) for m in (result.info.get("members") or ens.kept or range(result.n_members))]
    if len(kept) != result.n_members:
        raise DataError(f"{ens.folder}: signals.npz holds {result.n_members} member(s) but summary.json names "
                        f"{len(kept)} kept ({', '.join(map(str, kept[:12]))})")
    if member is None:
        member = kept[0]
    if member not in kept:
        where = (f"is not a member of this ensemble ({_members_text(ens.columns['member'])})"
                 if member not in ens.columns["member"] else "was not kept (its signals are not in signals.npz)")
        cmd = rerun_line(ens, member) if member in ens.columns["member"] else None
        raise DataError(f"--member {member}: {where}; kept members: {', '.join(map(str, kept))}"
                        + (f" (rerun it alone: {cmd} --out DIR; or keep more with --keep K)" if cmd else
                           " (keep more with graspsim run ... --keep K)"))
    return member, (kept.index(member) if result.n_members > 1 else None), kept


def ensemble_json(ens: Ensemble) -> dict:
    """The section's numbers (metrics.json's ``ensemble``)."""
    return {"members": ens.n_members, "headline": {"column": HEADLINE[0], **(_rate(ens, HEADLINE[0]) or {})},
            "checks": [{k: c[k] for k in ("name", "members", "passing", "pass_rate", "ci95", "required", "passed")}
                       for c in check_rates(ens)],
            "kept_members": ens.kept,
            "stopped_members": [s["member"] for s in ens.summary.get("stopped_members") or ()]}


# ---------------------------------------------------------------------- the section
def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def _interval(ci) -> str:
    return f"{100 * ci[0]:.2f}-{100 * ci[1]:.2f} %"


def headline(ens: Ensemble) -> str:
    name, label = HEADLINE
    r = _rate(ens, name)
    if r is None:
        return f"{label[:1].upper()}{label[1:]}: no member has a value."
    return (f"{label[:1].upper()}{label[1:]}: {_pct(r['rate'])} ({r['count']:,} of {r['n']:,} members; 95 % "
            f"interval {_interval(r['ci95'])}).")


def add_ensemble_section(page, ens: Ensemble) -> None:
    """Add the ensemble section (module docstring) to ``page``."""
    info, n = ens.info, ens.n_members
    ticks = f", {info['ticks']:,} ticks of {info['dt']:g} s" if info.get("ticks") and info.get("dt") else ""
    page.text(f"Ensemble: {n:,} members of {info.get('diagram') or ens.name}, seed {info.get('seed', '-')}{ticks} "
              f"(from {ens.folder.name}/members.csv and summary.json).")
    page.text(headline(ens))
    dropped, phase3 = _rate(ens, "dropped"), sum(x is not None for x in ens.columns.get("phase3", ()))
    stopped = ens.summary.get("stopped_members") or []
    drops = (f"Dropped in {dropped['count']:,} ({_pct(dropped['rate'])}; 95 % interval "
             f"{_interval(dropped['ci95'])}); " if dropped else "")
    page.text(f"{drops}Phase 3 reached in {phase3:,}; {len(stopped)} member{'s' if len(stopped) != 1 else ''} "
              f"stopped; signals kept for {_members_text(ens.kept)}.")
    rates = check_rates(ens)
    if rates:
        page.text("Checks: the fraction of members passing each, its 95 % (Wilson) interval and the rate it "
                  "requires:")
        page.table(["check", "kind", "members passing", "pass rate", "95 % interval", "required", "result"],
                   [[c["name"], c["kind"] or "", f"{c['passing']:,} of {c['members']:,}", _pct(c["pass_rate"]),
                     _interval(c["ci95"]), "-" if c["required"] is None else f">= {_pct(c['required'])}",
                     "pass" if c["passed"] else "FAIL"] for c in rates])
        page.figure(fig_pass_rates(rates, _rate(ens, HEADLINE[0])), "ensemble_pass_rates",
                    caption="Pass rate per check (dot) with its 95 % interval (bar) and the rate it requires "
                            "(black tick); green: the check passes over the ensemble, red: it fails")
        failing = [[c["name"], w["member"], "; ".join(w.get("failures") or ()) or "-",
                    "yes" if w["member"] in ens.kept else "no", w.get("command") or "-"]
                   for c in rates for w in c["worst"]]
        if failing:
            page.text("Members failing a check, worst first (at most five per check), with the command that reruns "
                      "one alone:")
            page.table(["check", "member", "why", "signals kept", "rerun alone"], failing)
        else:
            page.text("No member failed a check.")
    if stopped:
        page.text("Members that stopped (they fail every check):")
        page.table(["member", "reason", "rerun alone"],
                   [[s["member"], s.get("reason") or "-", s.get("command") or "-"] for s in stopped])
    page.figure(fig_histograms(ens, rates), "ensemble_histograms",
                caption="The grasp summary over the members: per finger (columns) the detection lag, the true tip "
                        "force at detection and the force errors after 2 s of Phase 3; then Phase 3's start, the "
                        "slip and the push. Solid: median; dotted: 5 % and 95 %; red dashed: a check's limit")
    dist = ens.summary.get("metrics") or {}
    if dist:
        page.text("Distributions of the grasp summary over the members where each is defined (summary.json):")
        page.table(["metric", "members", "min", "p05", "median", "p95", "max"],
                   [[name, _values(ens, name).size] + [_val(d.get(q)) if d.get(q) is not None else "-"
                                                       for q in ("min", "p05", "median", "p95", "max")]
                    for name, d in dist.items()])


def _members_text(members) -> str:
    if not members:
        return "no member"
    shown = ", ".join(map(str, members[:12])) + (f", ... {members[-1]}" if len(members) > 12 else "")
    return f"member{'s' if len(members) > 1 else ''} {shown}"


# ---------------------------------------------------------------------- figures
def fig_pass_rates(rates: list[dict], held: dict | None = None):
    """One row per check: the pass rate as a dot, its 95 % interval as an error bar, the required rate a black
    tick; the grasp's success rate (``held``: summary.json's rate) first, in blue."""
    import matplotlib.pyplot as plt
    rows = ([{"name": "grasp success (object held)", "pass_rate": held["rate"], "ci95": held["ci95"],
              "required": None, "colour": "tab:blue"}] if held else [])
    rows += [{**c, "colour": "tab:green" if c["passed"] else "crimson"} for c in rates if c["pass_rate"] is not None]
    fig, ax = plt.subplots(figsize=(9, 1.2 + 0.42 * len(rows)))
    y = np.arange(len(rows))[::-1]
    for yi, r in zip(y, rows):
        p, (lo, hi) = 100 * r["pass_rate"], r["ci95"]
        ax.errorbar(p, yi, xerr=[[p - 100 * lo], [100 * hi - p]], fmt="o", color=r["colour"], ms=7, capsize=4,
                    lw=1.8, zorder=4)
        ax.text(1.01, yi, f"{p:.2f} % [{100 * lo:.1f}, {100 * hi:.1f}]", va="center", fontsize=8, color="0.25",
                transform=ax.get_yaxis_transform(), clip_on=False)
        if r.get("required") is not None:
            ax.plot(100 * r["required"], yi, marker="|", ms=20, mew=2, color="k", zorder=3)
    ax.set_yticks(y, [r["name"] for r in rows], fontsize=8)
    lows = [r["ci95"][0] for r in rows] + [r["required"] for r in rows if r.get("required") is not None]
    ax.set_xlim(max(0.0, 100 * min(lows, default=0.0) - 5), 101.5)
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.set_xlabel("members passing, %  (bar: 95 % interval; black tick: required; right: rate [interval])")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return fig


def _limit(rates: list[dict], spec, i=None):
    """(limit, check name) of a panel's check limit (its max), or None."""
    if spec is None:
        return None
    name, metric = (s.format(i=i) for s in spec)
    for c in rates:
        if c["name"] == name and "max" in (c["limits"].get(metric) or {}):
            return float(c["limits"][metric]["max"]), name
    return None


def _hist(ax, ens: Ensemble, column: str, label: str, colour: str, limit=None) -> None:
    """One panel: the histogram of a members.csv column, its median and 5-95 % lines and a check's limit."""
    v = _values(ens, column)
    ax.set_xlabel(label, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    if not v.size:
        ax.text(0.5, 0.5, f"no member has a value\n({column})", transform=ax.transAxes, ha="center", va="center",
                fontsize=8, color="0.4")
        ax.set_xticks([])
        ax.set_yticks([])
        return
    whole = np.all(v == np.round(v)) and all(isinstance(x, int) for x in ens.columns[column] if x is not None)
    if whole and v.max() - v.min() <= 60:
        bins, width = np.arange(v.min() - 0.5, v.max() + 1.5), 1.0
    else:
        bins = int(min(MAX_BINS, max(1, len(np.histogram_bin_edges(v, "auto")) - 1)))
        width = float(v.max() - v.min()) / bins or 1.0
    ax.hist(v, bins=bins, color=colour, alpha=0.75, edgecolor="white", lw=0.5)
    d = (ens.summary.get("metrics") or {}).get(column) or distribution(v)
    for q, ls in (("median", "-"), ("p05", ":"), ("p95", ":")):
        if d.get(q) is not None:
            ax.axvline(d[q], color="k", ls=ls, lw=1.1)
    note = f"n = {v.size:,}"
    if limit is not None:
        lim, check = limit
        span = max(float(v.max() - v.min()), width)          # drawn unless it squeezes the data into 1/12
        if max(lim, v.max()) - min(lim, v.min()) <= LIMIT_SPAN * span:
            ax.axvline(lim, color="crimson", ls="--", lw=1.4)
            note += f"\nlimit {lim:g} ({check})"
        else:
            note += f"\nlimit {lim:g} ({check}), off scale"
    ax.text(0.98, 0.95, note, transform=ax.transAxes, ha="right", va="top", fontsize=7,
            bbox=dict(facecolor="white", edgecolor="0.8", alpha=0.85))
    ax.set_ylabel("members", fontsize=7)


def fig_histograms(ens: Ensemble, rates: list[dict]):
    """The summary metrics' histograms as small multiples: ``FINGER_PANELS`` (a row each, a column per finger),
    then ``SINGLE_PANELS``."""
    import matplotlib.pyplot as plt
    rows = len(FINGER_PANELS) + 1
    fig, axes = plt.subplots(rows, 3, figsize=(12, 2.5 * rows), squeeze=False)
    for r, (label, column, spec) in enumerate(FINGER_PANELS):
        for i in (1, 2, 3):
            _hist(axes[r, i - 1], ens, column.format(i=i), label, COLOURS[i - 1], _limit(rates, spec, i))
    for i in (1, 2, 3):
        axes[0, i - 1].set_title(f"finger {i}", fontsize=10)
    for ax, (label, column, spec) in zip(axes[-1], SINGLE_PANELS):
        _hist(ax, ens, column, label, "0.45", _limit(rates, spec))
    fig.tight_layout()
    return fig


__all__ = ["Ensemble", "load_ensemble", "add_ensemble_section", "check_rates", "ensemble_json", "fig_histograms",
           "fig_pass_rates", "headline", "keep_command", "keep_hint", "kept_row", "rerun_line"]
