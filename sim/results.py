"""Logged signals of a run: access, save, load, plot.

A run folder holds:
- ``signals.npz``: key ``t`` (s) plus one key per logged signal (``plant.y``), time on the last axis, the ensemble
  axis first when more than one member ran;
- ``signals.csv``: the same for a single run, one column per signal (``t`` first);
- ``config.yaml``: the resolved configuration (every ``$name`` and ``--set`` applied), enough to rerun it;
- ``summary.json``: seed, ensemble, timings, versions, final values, and why the run stopped if it did;
- ``*.png`` with ``--plot``.

Every file is written atomically (temporary file, then rename).
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import platform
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
            import difflib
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

    def summary(self) -> dict:
        final = {}
        for k, v in self.signals.items() if len(self.t) else ():     # a run stopped at tick 0 has no final value
            last = np.asarray(v)[..., -1]
            final[k] = float(last) if last.ndim == 0 else {"mean": float(np.mean(last)), "min": float(np.min(last)),
                                                            "max": float(np.max(last))}
        return {**self.info, "signals": list(self.signals), "final": final, "versions": versions()}

    # ------------------------------------------------------------------ files
    def save(self, folder, plot: bool = False) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays = {"t": self.t, **self.signals}
        atomic_writer(folder / "signals.npz", lambda tmp: np.savez_compressed(tmp, **arrays))
        if self.n_members == 1 and all(np.asarray(v).ndim == 1 for v in self.signals.values()):
            atomic_write_text(folder / "signals.csv", self.to_csv())
        if self.config is not None:
            import yaml
            atomic_write_text(folder / "config.yaml", yaml.safe_dump(self.config, sort_keys=False))
        atomic_write_text(folder / "summary.json", json.dumps(_jsonable(self.summary()), indent=2))
        if plot:
            self.plot(folder)
        return folder

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["t"] + self.names)
        cols = [self.t] + [np.asarray(v, dtype=float) for v in self.signals.values()]
        for row in zip(*cols):
            w.writerow([repr(float(x)) for x in row])
        return buf.getvalue()

    def plot(self, folder) -> list[Path]:
        """One PNG per block (its logged signals against time; an ensemble as thin lines plus the mean)."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        groups: dict[str, list[str]] = {}
        for name in self.signals:
            groups.setdefault(name.rpartition(".")[0], []).append(name)
        paths = []
        for block, names in groups.items():
            fig, ax = plt.subplots(figsize=(7, 3.5))
            for name in names:
                v = np.asarray(self.signals[name], dtype=float)
                if v.ndim == 1:
                    ax.plot(self.t, v, label=name)
                elif self.n_members > 1 and v.ndim == 2:
                    lines = ax.plot(self.t, v[: min(len(v), 50)].T, lw=0.5, alpha=0.4)
                    ax.plot(self.t, v.mean(axis=0), color=lines[0].get_color(), lw=1.5, label=f"{name} (mean)")
                else:
                    ax.plot(self.t, v.reshape(-1, v.shape[-1]).T, lw=0.8)
                    ax.plot([], [], label=name)
            ax.set_xlabel("t [s]")
            ax.set_title(block)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            path = folder / f"{block}.png"
            atomic_writer(path, lambda tmp: fig.savefig(tmp, dpi=100, bbox_inches="tight"))
            plt.close(fig)
            paths.append(path)
        return paths


def load(folder) -> RunResult:
    """Read a run folder written by :meth:`RunResult.save` (or a ``signals.npz`` path)."""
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
