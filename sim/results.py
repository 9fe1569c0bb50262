"""Logged signals of a run: access, save, load, plot.

A run folder holds:
- ``signals.npz``: key ``t`` (s) plus one key per logged signal (``plant.y``), time on the last axis, the ensemble
  axis first when more than one member ran; stored uncompressed by default (``compress=True``, ``graspsim run
  --compress``, deflates it: on a 200-member finger bend, 374 MB, uncompressed wrote 17-18x and read 4-8x
  faster than compressed, for 3.9x the size; docs/guide/results.md has the figures). :func:`load` reads both;
- ``signals.csv``: the same for a single run, one column per scalar signal or per component of a vector signal
  (``hand.obj[0]``, ``hand.obj[1]``, ...: the syntax checks use to name a component), ``t`` first;
- ``config.yaml``: the resolved configuration (every ``$name`` and ``--set`` applied), enough to rerun it;
- ``summary.json``: seed, ensemble, timings, versions, final values, and why the run stopped if it did;
- ``*.png`` with ``--plot``.

Every file is written atomically (temporary file, then rename).
"""

from __future__ import annotations

import csv
import difflib
import fnmatch
import io
import json
import platform
import time
from pathlib import Path

import numpy as np

from .errors import DataError
from .fileio import atomic_write_text, atomic_writer


class RunResult:
    """Time ``t`` (s) and logged signals by name: ``r["plant.y"]``, ``r.names``, ``r.select("hand.E*")``."""

    def __init__(self, t, signals: dict, info: dict | None = None, config: dict | None = None):
        self.t = np.asarray(t)
        self.signals = dict(signals)
        self.info = dict(info or {})
        self.config = config

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            near = difflib.get_close_matches(name, list(self.signals), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f" (logged: {', '.join(self.signals)})"
            raise KeyError(f"no logged signal {name!r}{hint}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.signals

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    @property
    def n_members(self) -> int:
        """Members in the ensemble axis (1 for a single run)."""
        return int(self.info.get("n_members", 1))

    def select(self, pattern: str) -> dict[str, np.ndarray]:
        return {k: v for k, v in self.signals.items() if fnmatch.fnmatchcase(k, pattern)}

    def components(self):
        """(label, series) per scalar component of every signal, in order; see :func:`components`."""
        for name, value in self.signals.items():
            yield from components(name, value, self.n_members)

    def final_values(self) -> dict:
        """Last sample per component label: a float for a single run, else mean/min/max over the members."""
        final = {}
        for label, v in self.components() if len(self.t) else ():   # a run stopped at tick 0 has no final value
            last = np.asarray(v)[..., -1]
            final[label] = float(last) if last.ndim == 0 else {"mean": float(np.mean(last)),
                                                               "min": float(np.min(last)),
                                                               "max": float(np.max(last))}
        return final

    def summary(self) -> dict:
        return {**self.info, "signals": list(self.signals), "final": self.final_values(), "versions": versions()}

    # ------------------------------------------------------------------ the PyData stack
    def to_pandas(self):
        """A pandas DataFrame: a single run indexed by ``t`` (s), one column per component (``hand.obj[0]``); an
        ensemble in long format (columns ``member``, ``t``, then the components). See :func:`sim.pydata.to_pandas`;
        needs pandas (``pip install 'graspsim[pydata]'``)."""
        from .pydata import to_pandas
        return to_pandas(self)

    def to_xarray(self):
        """An xarray Dataset: dims ``member`` (length 1 for a single run) and ``time``, one variable per signal
        (a vector one with a ``<signal>_component`` dim), units in its attrs, the run info in the Dataset's. See
        :func:`sim.pydata.to_xarray`; needs xarray (``pip install 'graspsim[pydata]'``)."""
        from .pydata import to_xarray
        return to_xarray(self)

    # ------------------------------------------------------------------ files
    @property
    def nbytes(self) -> int:
        """Bytes of the time vector and every signal in memory (about the size of an uncompressed signals.npz)."""
        return int(self.t.nbytes + sum(np.asarray(v).nbytes for v in self.signals.values()))

    def save(self, folder, plot: bool = False, compress: bool = False, log=None) -> Path:
        """Write the run folder; ``info["timings"]["save_s"]`` (recorded in summary.json) is the time taken by
        signals.npz, signals.csv and config.yaml. ``log``: a text stream that gets one line, "saving N MB to
        folder/ ... saved in X s", so a long save is not a silent wait."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        if log is not None:
            mb = self.nbytes / 1e6
            print(f"saving {mb:.{0 if mb >= 10 else 1}f} MB{' (compressing)' if compress else ''} to {folder}/ ...",
                  end="", file=log, flush=True)
        t0 = time.perf_counter()
        arrays = {"t": self.t, **self.signals}
        savez = np.savez_compressed if compress else np.savez
        atomic_writer(folder / "signals.npz", lambda tmp: savez(tmp, **arrays))
        if self.n_members == 1:
            atomic_write_text(folder / "signals.csv", self.to_csv())
        if self.config is not None:
            import yaml
            atomic_write_text(folder / "config.yaml", yaml.safe_dump(self.config, sort_keys=False))
        save_s = time.perf_counter() - t0
        self.info["timings"] = {**self.info.get("timings", {}), "save_s": save_s}
        self.info["compressed"] = bool(compress)
        atomic_write_text(folder / "summary.json", json.dumps(_jsonable(self.summary()), indent=2))
        if log is not None:
            print(f" saved in {save_s:.2f} s", file=log, flush=True)
        if plot:
            self.plot(folder)
        return folder

    def to_csv(self) -> str:
        """``t`` and one column per scalar component, each value written as Python's shortest round-trip repr."""
        buf = io.StringIO()
        labels, cols = ["t"], [self.t]
        for label, v in self.components():
            labels.append(label)
            cols.append(v)
        csv.writer(buf, lineterminator="\n").writerow(labels)       # a label like name[0,1] gets quoted
        # numbers never need quoting: join the reprs of plain floats (float(x) per numpy scalar costs 2x)
        text = [list(map(repr, np.asarray(c, dtype=float).tolist())) for c in cols]
        buf.writelines(",".join(row) + "\n" for row in zip(*text))
        return buf.getvalue()

    def plot(self, folder) -> list[Path]:
        """The run's PNGs (see :meth:`figures`): ``folder/plot.png`` for a file with a ``plot:`` section, else
        ``folder/<block>.png`` per block."""
        import matplotlib.pyplot as plt
        paths = []
        for name, fig in self.figures():
            path = Path(folder) / f"{name}.png"
            atomic_writer(path, lambda tmp: fig.savefig(tmp, dpi=100, bbox_inches="tight"))
            plt.close(fig)
            paths.append(path)
        return paths

    def figures(self):
        """Yield (name, figure). With scopes (``info["scopes"]``, the file's ``plot:`` section) one figure
        ``plot``, one axis per scope with its signals overlaid; otherwise one figure per block, its logged signals
        against time on one axis per unit. The y label names the units (``info["units"]``: the file's ``units:``,
        else the ports' declared units); every component of a vector signal is a line; an ensemble is drawn as its
        mean with the 5-95 % band of the members around it. An axis showing a checked signal also shows the check's
        window and limits (:meth:`check_marks`, :func:`draw_marks`)."""
        import matplotlib
        matplotlib.use("Agg")
        scopes = self.info.get("scopes")
        if scopes:
            yield "plot", self._figure("", {name: [s for s in names if s in self.signals]
                                            for name, names in scopes.items()})
            return
        units = self.info.get("units", {})
        blocks: dict[str, dict[str, list[str]]] = {}          # block -> unit -> signal names
        for name in self.signals:
            blocks.setdefault(name.rpartition(".")[0], {}).setdefault(units.get(name, ""), []).append(name)
        for block, by_unit in blocks.items():
            yield block, self._figure(block, {f"[{u}]" if u else "value": names for u, names in by_unit.items()},
                                      titles=False)

    def check_marks(self) -> list:
        """The window and limits of each check of the run's configuration (``config["checks"]``) on the signals
        logged here (:func:`sim.checks.check_marks`; an ensemble's on its mean); ``[]`` without checks, and for
        checks that do not parse or read a signal not logged here (a figure never fails on them)."""
        raw = (self.config or {}).get("checks") if isinstance(self.config, dict) else None
        if not raw or not len(self.t):
            return []
        from .checks import check_marks, parse_checks
        from .errors import UserError
        try:
            checks = parse_checks(raw, lambda kp: ".".join(map(str, kp)))
        except UserError:
            return []
        out = []
        for c in checks:
            if all(ref.name in self.signals for _, ref in c.refs()):
                try:
                    out.append(check_marks(c, self))
                except (IndexError, ValueError):
                    continue
        return out

    def _figure(self, title: str, axes_signals: dict[str, list[str]], titles: bool = True):
        """One figure, an axis per entry of ``axes_signals`` (label -> signals), the time axis shared.

        ``titles``: the labels title the axes (scopes; the y label then names the units), else they are the y
        labels themselves (one axis per unit)."""
        import matplotlib.pyplot as plt
        units = self.info.get("units", {})
        fig, axes = plt.subplots(len(axes_signals), 1, figsize=(7, 1.2 + 2.3 * len(axes_signals)), sharex=True,
                                 squeeze=False)
        marks = self.check_marks()
        for ax, (label, names) in zip(axes[:, 0], axes_signals.items()):
            drawn = []
            for name in names:
                for comp, v in components(name, self.signals[name], self.n_members):
                    self._plot_series(ax, comp, np.asarray(v, dtype=float))
                    drawn.append(comp)
            for m in marks:
                if m.signal in drawn:
                    draw_marks(ax, m)
            if titles:
                ax.set_title(label, fontsize=9, loc="left")
                used = list(dict.fromkeys(units.get(n, "") for n in names if units.get(n, "")))
                ax.set_ylabel(f"[{', '.join(used)}]" if used else "value")
            else:
                ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if ax.get_lines():
                ax.legend(fontsize=7, ncol=1 + len(ax.get_lines()) // 8)
        band = f" (mean and 5-95 % of {self.n_members} members)" if self.n_members > 1 else ""
        if title or band:
            fig.suptitle(title + band, fontsize=10) if titles else axes[0, 0].set_title(title + band)
        axes[-1, 0].set_xlabel("t [s]")
        return fig

    def _plot_series(self, ax, label: str, v: np.ndarray) -> None:
        if v.ndim == 1:
            ax.plot(self.t, v, lw=1.0, label=label)
            return
        lo, hi = np.percentile(v, [5.0, 95.0], axis=0)       # v: (members, ticks)
        line, = ax.plot(self.t, v.mean(axis=0), lw=1.2, label=label)
        ax.fill_between(self.t, lo, hi, color=line.get_color(), alpha=0.25, lw=0)


def draw_marks(ax, marks) -> None:
    """Draw a check's :class:`sim.checks.Marks` on an axis showing its signal: the window as a shaded span, a
    band as a lighter box over the window, limits as dashed horizontal lines, times as dotted vertical lines; each
    artist labelled ``"CHECK: what"`` (a legend entry)."""
    name = marks.check
    if marks.window is not None:
        ax.axvspan(*marks.window, color="0.55", alpha=0.12, lw=0, label=f"{name}: window")
        if marks.band is not None:
            lo, hi, what = marks.band
            ax.fill_between(list(marks.window), [lo, lo], [hi, hi], color="tab:green", alpha=0.15, lw=0,
                            label=f"{name}: {what}")
    for value, what in marks.lines:
        ax.axhline(value, color="tab:red", ls="--", lw=0.9, label=f"{name}: {what}")
    for when, what in marks.times:
        ax.axvline(when, color="tab:purple", ls=":", lw=0.9, label=f"{name}: {what}")


def check_figure(outcome, result=None, units: dict | None = None):
    """One check drawn on its signal (``graspsim check --plot``): the signal over the run with the check's window
    and limits (:func:`draw_marks`), its metric values in a box (value, limit, pass), pass or FAIL in the title.
    A single run draws its member; an ensemble (``result``: its kept members) the 5-95 % band of the kept members
    and the worst member among them (the one with the smallest limit margin, ``Outcome.worst_rows``), its window
    and values. ``result`` None (no signals kept): the values only. Returns the matplotlib Figure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .checks import _parse_ref, check_marks, fmt, metric_unit, Condition, _u
    c = outcome.check
    ens = len(outcome.passed) > 1
    verdict = "PASS" if outcome.ok else "FAIL"
    ref = Condition.parse(c.spec.response).ref if c.kind == "latency" else _parse_ref(c.signal)
    unit = (units or {}).get(ref.name, "")
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    title = f"{c.name}: {verdict} ({c.kind} check of {ref})"
    row = 0                      # the row of outcome's members described in the box
    if ens:
        title = (f"{c.name}: {verdict}, {int(outcome.passed.sum()):,} of {len(outcome.passed):,} members pass "
                 f"({100 * outcome.pass_rate:.1f} %; need {100 * c.spec.pass_rate:.4g} %)")
    drawable = result is not None and len(result.t) and ref.name in result.signals and \
        all(r.name in result.signals for _, r in c.refs())
    if drawable:
        t = np.asarray(result.t, float)
        Y = ref.series(result)
        kept = list(result.info.get("members") or range(result.n_members))
        rows = {int(m): i for i, m in enumerate(outcome.members)}
        if ens:
            order = [r for r in outcome.worst_rows(len(outcome.passed)) if int(outcome.members[r]) in kept]
            row = order[0] if order else outcome.worst()
            member = int(outcome.members[row])
            k = kept.index(member) if member in kept else 0
            if len(Y) > 1:
                lo, hi = np.percentile(Y, [5.0, 95.0], axis=0)
                ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.2, lw=0,
                                label=f"5-95 % of {len(Y)} kept member{'s' if len(Y) > 1 else ''}")
            ax.plot(t, Y[k], color="tab:blue", lw=1.1, label=f"{ref}, worst member {kept[k]}")
            draw_marks(ax, check_marks(c, result, row=k))
        else:
            row = rows.get(int(kept[0]), 0) if kept else 0
            ax.plot(t, Y[0], color="tab:blue", lw=1.1, label=str(ref))
            draw_marks(ax, check_marks(c, result, row=0))
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{ref} [{unit}]" if unit else str(ref))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    else:
        ax.set_axis_off()
        if ens:
            row = outcome.worst()
    lines = [f"member {outcome.members[row]} (worst)"] if ens else []
    for metric, v in outcome.metrics.items():
        if c.limits and metric not in c.limits:
            continue
        lim = c.limits.get(metric, {})
        x = float(v[row])
        ok = "" if not lim else (" FAIL" if np.isnan(x) or ("max" in lim and x > lim["max"]) or
                                 ("min" in lim and x < lim["min"]) else " ok")
        bound = " and ".join(b for b in ((f">= {fmt(lim['min'])}" if "min" in lim else ""),
                                         (f"<= {fmt(lim['max'])}" if "max" in lim else "")) if b)
        text = fmt(x) + (_u(metric_unit(c, metric, units)) if not np.isnan(x) else "")
        lines.append(f"{metric} = {text}" + (f"  (limit {bound}){ok}" if bound else ""))
    note = outcome.notes[row] if row < len(outcome.notes) else ""
    if note:
        lines.append(note)
    ax.text(0.99 if drawable else 0.0, 0.02 if drawable else 0.5, "\n".join(lines), transform=ax.transAxes,
            fontsize=7.5, family="monospace", ha="right" if drawable else "left", multialignment="left",
            va="bottom" if drawable else "center", bbox={"boxstyle": "round", "fc": "white", "ec": "0.7",
                                                         "alpha": 0.85})
    ax.set_title(title, fontsize=10, loc="left", color="black" if outcome.ok else "tab:red")
    fig.tight_layout()
    return fig


def components(name: str, value, n_members: int = 1):
    """Yield (label, series) per scalar component of one logged signal, time last in each series.

    A scalar signal yields itself under its name. A vector signal of shape ``(n, ticks)`` (``(members, n, ticks)``
    for an ensemble) yields ``name[0]`` ... ``name[n-1]``, the labels checks accept (:class:`sim.checks.Ref`);
    a higher-rank signal yields ``name[i,j]`` per element in C order.
    """
    from .checks import Ref
    v = np.asarray(value)
    shape = v.shape[(1 if n_members > 1 else 0):-1]
    if not shape:
        yield name, v
        return
    for idx in np.ndindex(shape):
        label = str(Ref(name, idx[0])) if len(idx) == 1 else f"{name}[{','.join(map(str, idx))}]"
        yield label, v[(Ellipsis,) + idx + (slice(None),)]


def signal_units(diagram, names, flat=None) -> dict[str, str]:
    """Unit of each logged signal name: the diagram file's ``units:`` entry for it (``diagram.units``, set by the
    loader), else the unit declared by the output port behind it (``""`` when neither gives one). ``flat``: the
    diagram flattened already (the engine has it), else it is flattened here."""
    own = getattr(diagram, "units", None) or {}
    if flat is None and any(n not in own for n in names):
        flat = diagram.flatten()
    units = {}
    for name in names:
        if name in own:
            units[name] = own[name]
            continue
        block, _, port = flat.resolve_output(name).rpartition(".")
        out = getattr(flat.blocks.get(block), "outputs", {}).get(port)
        units[name] = getattr(out, "unit", "") or ""
    return units


def load(folder) -> RunResult:
    """Read a run folder written by :meth:`RunResult.save` (or a ``signals.npz`` path), compressed or not."""
    folder = Path(folder)
    path = folder if folder.suffix == ".npz" else folder / "signals.npz"
    if not path.exists():
        raise DataError(f"no run results at {path} (expected a folder written by 'graspsim run --out')")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:   # a corrupt or foreign file
        raise DataError(f"{path}: not a results file ({e})") from None
    if "t" not in arrays:
        raise DataError(f"{path}: no time vector 't'")
    t = arrays.pop("t")
    info, config = {}, None
    summary = path.parent / "summary.json"
    if summary.exists():
        info = {k: v for k, v in json.loads(summary.read_text()).items() if k not in ("final", "signals")}
    cfg = path.parent / "config.yaml"
    if cfg.exists():
        import yaml
        config = yaml.safe_load(cfg.read_text())
    return RunResult(t, arrays, info, config)


def versions() -> dict:
    import importlib.metadata as md
    out = {"python": platform.python_version()}
    for pkg in ("graspsim", "numpy", "scipy", "control"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            pass
    return out


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj


__all__ = ["RunResult", "load"]
