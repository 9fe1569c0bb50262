"""Work on many processes: ensembles split across workers, and parameter sweeps (grid or Latin hypercube).

Both run on local worker processes by default, or on a Dask distributed cluster given its scheduler address
(``dask.distributed`` is an optional extra). The unit of work is independent by construction: an ensemble member
draws only from its own random streams (keyed by its index), and a sweep point is seeded from the sweep's seed
and its coordinates, so results do not depend on where or in which order the work ran.

    result, diagram = run_split("diagrams/finger_bend.yaml", ensemble=2000, workers=2)  # == sim.run(d, 2000)
    run_sweep("sweep.yaml", out="sweeps/kp", workers=2)                             # results.csv, summary.png
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import sys
import time
import zlib
from pathlib import Path
from typing import Annotated, Any, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .checks import distribution, evaluate, wilson_interval
from .engine import decide_backend, n_ticks, run
from .errors import SimulationError, UserError, did_you_mean
from .fileio import atomic_write_text, atomic_writer
from .fileio import write_table as write_columns
from .loader import compose, load, read_yaml
from .loader.overrides import missing_key, no_key_message
from .montecarlo import run_ensemble
from .results import RunResult


# ---------------------------------------------------------------------- executors
class Executor:
    """Maps a function over jobs, yielding ``(index, result)`` as jobs finish.

    workers=1 and no scheduler: in this process. workers>1: a pool of local processes (forked on Linux, so the
    imported modules come along). scheduler: a Dask distributed cluster at that address ('tcp://host:8786').
    """

    def __init__(self, workers: int | None = 1, scheduler: str | None = None):
        if workers is not None and workers < 1:
            raise UserError(f"--workers must be >= 1, got {workers}")
        self.scheduler = scheduler
        self.client = None
        self.pool = None
        if scheduler:
            try:
                from distributed import Client
            except ImportError:
                raise UserError("--scheduler needs dask.distributed: pip install 'graspsim[dask]'") from None
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as e:
                raise UserError(f"--scheduler {scheduler}: cannot connect ({e})") from None
            self.workers = workers or max(1, sum(self.client.nthreads().values()))
        else:
            self.workers = workers or 1
            if self.workers > 1:
                import multiprocessing
                from concurrent.futures import ProcessPoolExecutor
                methods = multiprocessing.get_all_start_methods()
                ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
                self.pool = ProcessPoolExecutor(self.workers, mp_context=ctx)

    def map_unordered(self, fn, jobs: list):
        if self.client is not None:
            from distributed import as_completed
            futures = self.client.map(fn, jobs, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for f in as_completed(futures):
                yield index[f.key], f.result()
                f.release()
        elif self.pool is not None:
            from concurrent.futures import as_completed
            futures = {self.pool.submit(fn, job): i for i, job in enumerate(jobs)}
            for f in as_completed(futures):
                yield futures[f], f.result()
        else:
            for i, job in enumerate(jobs):
                yield i, fn(job)

    def close(self):
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)
        if self.client is not None:
            self.client.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------------- an ensemble split across workers
def _run_members(job: dict) -> dict:
    """Worker: run some members of an ensemble; signals with the member axis always first."""
    cpu0 = time.process_time()
    d = load(job["path"], overrides=job["overrides"])
    stopped = None
    try:
        r = run(d, ensemble=job["ensemble"], seed=job["seed"], members=job["members"], duration=job["duration"],
                backend=job.get("backend", "auto"))
    except SimulationError as e:
        if e.result is None:
            raise
        r, stopped = e.result, e.message
    signals = {k: (v[None] if len(job["members"]) == 1 else v) for k, v in r.signals.items()}
    return {"signals": signals, "ticks": len(r.t), "stopped": stopped, "run_s": r.info["timings"]["run_s"],
            "cpu_s": time.process_time() - cpu0}


def resolve_backend(diagram, backend: str, members: int, duration: float) -> str:
    """The backend every job of a split run or a sweep uses (:func:`sim.engine.decide_backend`)."""
    return decide_backend(diagram, backend, members, duration)[0]


def chunks(n: int, k: int) -> list[list[int]]:
    """Members 0..n-1 in k contiguous chunks of nearly equal size (none empty)."""
    k = max(1, min(k, n))
    edges = [round(i * n / k) for i in range(k + 1)]
    return [list(range(a, b)) for a, b in zip(edges, edges[1:]) if b > a]


def run_split(path, overrides=(), ensemble: int | None = None, seed: int | None = None, duration=None,
              workers: int | None = 2, scheduler: str | None = None, progress: bool = False,
              backend: str = "auto"):
    """Run an ensemble in member chunks on local processes or a Dask cluster; gather ``(RunResult, Diagram)``.

    The gathered signals are bit-identical to ``sim.run(load(path), ensemble, seed)`` in one process: each member
    draws only from its own streams. If a member's signal turns non-finite, every chunk is cut at the earliest
    stopping tick, which is where the one-process run stops, and a SimulationError carries the gathered result.
    """
    t0 = time.perf_counter()
    diagram = load(path, overrides=overrides)
    ensemble = diagram.ensemble if ensemble is None else int(ensemble)
    seed = diagram.seed if seed is None else int(seed)
    duration = diagram.duration if duration is None else float(duration)
    if ensemble < 1:
        raise UserError(f"ensemble must be >= 1, got {ensemble}")
    n_full = n_ticks(duration, diagram.dt)
    backend = resolve_backend(diagram, backend, ensemble, duration)
    with Executor(workers, scheduler) as ex:
        parts = chunks(ensemble, ex.workers)
        jobs = [{"path": str(path), "overrides": list(overrides or ()), "ensemble": ensemble, "seed": seed,
                 "duration": duration, "members": p, "backend": backend} for p in parts]
        bar = _bar(len(jobs), f"{diagram.title} ({ensemble} members)", "chunk") if progress else None
        out: dict[str, np.ndarray] = {}
        ticks, stops, run_s, cpu = [], [], 0.0, []
        for i, part in ex.map_unordered(_run_members, jobs):
            rows = slice(parts[i][0], parts[i][-1] + 1)
            for name, v in part["signals"].items():
                if name not in out:      # every tick of the run: a chunk that stopped early is shorter
                    out[name] = np.empty((ensemble,) + v.shape[1:-1] + (n_full,), dtype=v.dtype)
                out[name][rows, ..., :v.shape[-1]] = v
            ticks.append(part["ticks"])
            run_s = max(run_s, part["run_s"])
            cpu.append(part["cpu_s"])
            if part["stopped"]:
                stops.append((part["ticks"], i, part["stopped"]))
            if bar:
                bar.update(1)
        if bar:
            bar.close()
        n_workers = ex.workers
    K = min(ticks)
    # one member has no member axis, as in sim.run
    signals = {k: (v[0, ..., :K] if ensemble == 1 else v[..., :K]) for k, v in out.items()}
    wall = time.perf_counter() - t0
    info = {"diagram": diagram.title, "seed": seed, "ensemble": ensemble, "members": None, "dt": diagram.dt,
            "duration": duration, "ticks": K, "n_members": ensemble, "stopped": None,
            "workers": n_workers, "scheduler": scheduler,
            "timings": {"build_s": 0.0, "run_s": wall, "us_per_tick": 1e6 * wall / max(K, 1),
                        "slowest_chunk_s": run_s, "chunk_cpu_s": cpu}}
    config = None
    if diagram.source is not None:
        config = {**diagram.source, "seed": seed, "duration": duration, "ensemble": ensemble}
    result = RunResult(np.arange(K) * diagram.dt, signals, info, config=config)
    if stops:
        msg = min(stops)[2]
        info["stopped"] = msg
        raise SimulationError(msg, result=result)
    return result, diagram


def _bar(total: int, desc: str, unit: str, initial: int = 0):
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, leave=False, file=sys.stderr)


# ---------------------------------------------------------------------- sweep files
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Linspace(_Strict):
    """``num`` evenly spaced values from ``start`` to ``stop`` (both included)."""
    start: float
    stop: float
    num: int = Field(ge=1)


class Sample(_Strict):
    """A Latin hypercube sample of ``n`` points over ``ranges`` (each ``[low, high]``)."""
    n: int = Field(ge=1, description="number of points")
    ranges: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(
        description="--set key -> [low, high]")

    @model_validator(mode="after")
    def _ordered(self):
        for k, (lo, hi) in self.ranges.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"range of {k} must be [low, high] with low <= high, got [{lo}, {hi}]")
        if not self.ranges:
            raise ValueError("sample needs at least one range")
        return self


class SweepFile(_Strict):
    """A parameter sweep: a grid or a Latin hypercube sample over --set keys of one diagram."""
    diagram: str = Field(description="diagram file, relative to the sweep file")
    seed: int = Field(0, ge=0, description="the sweep's seed; each point's run seed comes from it and the "
                                           "point's coordinates")
    ensemble: int = Field(1, ge=1, description="members per point (each point is an ensemble when > 1)")
    set: list[str] = Field(default_factory=list, description="fixed overrides KEY=VALUE applied to every point")
    grid: Optional[dict[str, Union[list[Any], Linspace]]] = Field(
        None, description="--set key -> values (a list, or {start, stop, num}); every combination runs")
    sample: Optional[Sample] = None

    @model_validator(mode="after")
    def _one_design(self):
        if (self.grid is None) == (self.sample is None):
            raise ValueError("give exactly one of grid or sample")
        if self.grid is not None:
            if not self.grid:
                raise ValueError("grid needs at least one key")
            for k, v in self.grid.items():
                if isinstance(v, list) and not v:
                    raise ValueError(f"grid.{k}: no values")
        return self


def load_sweep(path) -> tuple[SweepFile, Path]:
    """Read and check a sweep file (errors located as file:line:col: key.path)."""
    src = read_yaml(path)
    try:
        spec = SweepFile.model_validate(src.data)
    except ValidationError as e:
        errors = e.errors()
        # a grid value that is a mapping meant {start, stop, num}: report that alternative of the union
        errors = [x for x in errors if "list[any]" not in x["loc"]] or errors
        err = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
        loc = tuple(err["loc"])
        if err["type"] == "extra_forbidden" and len(loc) == 1:
            fields = list(SweepFile.model_fields)
            raise UserError(f"unknown key{did_you_mean(loc[-1], fields, cutoff=0.5)} (expected one of: "
                            f"{', '.join(fields)})", src.where(loc)) from None
        if err["type"] == "missing":
            raise UserError(f"missing required key {loc[-1]!r}", src.where(loc[:-1]) if loc[:-1]
                            else f"{src.path}:1:1") from None
        msg = err["msg"]
        msg = msg[len("Value error, "):] if msg.startswith("Value error, ") else \
            f"{msg[0].lower()}{msg[1:]}, got {err.get('input')!r}"
        # a union's alternatives add their names to the location: drop them
        loc = tuple(p for p in loc if p not in ("list[any]", "Linspace"))
        raise UserError(msg, src.where(loc)) from None
    diagram = Path(spec.diagram)
    if not diagram.is_absolute():
        diagram = Path(path).parent / diagram
    if not diagram.is_file():
        raise UserError(f"no diagram file {diagram}", src.where(("diagram",)))
    _keys_exist(spec, diagram, src)
    return spec, diagram


def _keys_exist(spec: "SweepFile", diagram: Path, src) -> None:
    """A swept key must name a value already in the diagram as the loader composes it (its ``extends:`` base
    merged in; ``subsystems.NAME...`` in the file or library defining NAME): a typo would sweep nothing, silently."""
    top, defined = compose(diagram)
    section = "grid" if spec.grid is not None else "sample"
    for key in (spec.grid or spec.sample.ranges):
        parts = key.split(".")
        # a library holds its subsystems under the same key path as the file itself
        owner = defined.get(parts[1], top) if len(parts) > 2 and parts[0] == "subsystems" else top
        gap = missing_key(owner.data, parts)
        if gap is not None:
            kp = (section, key) if section == "grid" else (section, "ranges", key)
            raise UserError(f"{Path(owner.path).name} has {no_key_message(parts, *gap, top='the top level')}",
                            src.where(kp))


def points(spec: SweepFile) -> list[dict]:
    """The sweep's points, each ``{key: value}``, in a fixed order (grid: row-major over the keys as written)."""
    if spec.grid is not None:
        axes = []
        for v in spec.grid.values():
            axes.append(list(np.linspace(v.start, v.stop, v.num).tolist()) if isinstance(v, Linspace) else v)
        return [dict(zip(spec.grid, combo)) for combo in itertools.product(*axes)]
    from scipy.stats import qmc
    keys = list(spec.sample.ranges)
    u = qmc.LatinHypercube(d=len(keys), seed=spec.seed).random(spec.sample.n)
    lo = np.array([spec.sample.ranges[k][0] for k in keys])
    hi = np.array([spec.sample.ranges[k][1] for k in keys])
    x = lo + u * (hi - lo)
    return [{k: float(row[j]) for j, k in enumerate(keys)} for row in x]


def point_seed(sweep_seed: int, coords: dict) -> int:
    """The run seed of a point: from the sweep's seed and the point's coordinates only."""
    key = json.dumps(coords, sort_keys=True)
    ss = np.random.SeedSequence(entropy=sweep_seed, spawn_key=(zlib.crc32(key.encode()),))
    return int(ss.generate_state(1, np.uint32)[0])


def _override(key: str, value) -> str:
    return f"{key}={json.dumps(value)}"      # JSON is YAML: numbers keep every digit, strings are quoted


# ---------------------------------------------------------------------- one point
def run_point(job: dict) -> dict:
    """Worker: run one sweep point (a run or an ensemble), evaluate its checks, return its table row."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    row: dict = {"point": job["index"], **job["coords"], "seed": job["seed"]}
    try:
        d = load(job["path"], overrides=job["overrides"])
        if job["ensemble"] > 1:      # reduced chunk by chunk, as graspsim check --ensemble does
            mc = run_ensemble(job["path"], job["overrides"], diagram=d, ensemble=job["ensemble"], seed=job["seed"],
                              keep=0, backend=job.get("backend", "auto"), command="check")
            outcomes = mc.outcomes
            row.update(point_columns(outcomes, job["ensemble"]))
            for name, r in mc.rates().items():       # the domain's rates (the grasp: held, dropped)
                row[f"{name}.rate"] = r["rate"]
                row[f"{name}.rate_ci95"] = r["ci95"]
        else:
            result = run(d, ensemble=1, seed=job["seed"], backend=job.get("backend", "auto"))
            outcomes = evaluate(d.checks, result)
            row.update(point_columns(outcomes, job["ensemble"]))
        row["passed"] = all(o.ok for o in outcomes)
        row["error"] = ""
    except UserError as e:     # a point whose values the diagram refuses, or a run that blew up: a failed point
        row["passed"] = False
        row["error"] = str(e)
    row["elapsed_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - cpu0
    row["pid"] = os.getpid()
    return row


def point_columns(outcomes, ensemble: int) -> dict:
    cols = {}
    for o in outcomes:
        name = o.check.name
        if ensemble == 1:
            cols[f"{name}.passed"] = bool(o.passed[0])
            for m, v in o.metrics.items():
                cols[f"{name}.{m}"] = float(v[0])
        else:
            cols[f"{name}.pass_rate"] = o.pass_rate
            cols[f"{name}.pass_rate_ci95"] = list(wilson_interval(int(o.passed.sum()), len(o.passed)))
            cols[f"{name}.passed"] = bool(o.ok)
            for m, v in o.metrics.items():
                for stat, x in distribution(v).items():
                    cols[f"{name}.{m}.{stat}"] = math.nan if x is None else float(x)
    return cols


# ---------------------------------------------------------------------- a whole sweep
def run_sweep(path, out=None, workers: int | None = 1, scheduler: str | None = None, progress: bool = False,
              log=None, backend: str = "auto") -> dict:
    """Run every point of a sweep file not already finished in ``out``; write the table and the plot.

    Each finished point is saved at once as ``out/points/NNNNN.json`` (atomically), keyed by a hash of the
    diagram file's text and the point's overrides, seed and ensemble size: an interrupted sweep, rerun, skips
    the points whose key matches and redoes the rest. Returns a summary dict (counts, paths).
    """
    spec, diagram_path = load_sweep(path)
    out = Path(out) if out else Path("sweeps") / Path(path).stem
    coords = points(spec)
    # check the diagram, the fixed overrides and the first point's keys now: a typo is a bad input (exit 2),
    # not a table of failed points
    first = load(diagram_path, overrides=spec.set + [_override(k, v) for k, v in coords[0].items()])
    check_columns = [c.name for c in first.checks]
    text_hash = hashlib.sha256(diagram_path.read_bytes()).hexdigest()
    # every point has the same structure: one decision (and one compilation) serves them all
    backend = resolve_backend(first, backend, spec.ensemble * len(coords), first.duration)
    jobs = []
    for i, c in enumerate(coords):
        overrides = spec.set + [_override(k, v) for k, v in c.items()]
        seed = point_seed(spec.seed, c)
        key = hashlib.sha256(json.dumps([text_hash, overrides, seed, spec.ensemble]).encode()).hexdigest()[:16]
        jobs.append({"index": i, "coords": c, "overrides": overrides, "seed": seed, "ensemble": spec.ensemble,
                     "path": str(diagram_path.resolve()), "key": key, "backend": backend})
    pdir = out / "points"
    rows: dict[int, dict] = {}
    for job in jobs:
        f = pdir / f"{job['index']:05d}.json"
        if f.exists():
            try:
                saved = json.loads(f.read_text())
            except (OSError, ValueError):
                continue
            if saved.get("key") == job["key"]:
                rows[job["index"]] = saved["row"]
    todo = [j for j in jobs if j["index"] not in rows]
    t0 = time.perf_counter()
    if todo:
        bar = _bar(len(jobs), Path(path).stem, "point", initial=len(rows)) if progress else None
        with Executor(workers, scheduler) as ex:
            for i, row in ex.map_unordered(run_point, todo):
                job = todo[i]
                rows[job["index"]] = row
                atomic_write_text(pdir / f"{job['index']:05d}.json",
                                  json.dumps({"key": job["key"], "row": _jsonable(row)}))
                if bar:
                    bar.update(1)
        if bar:
            bar.close()
    elapsed = time.perf_counter() - t0
    table = [rows[i] for i in range(len(jobs))]
    keys = list(coords[0])
    files = write_table(table, out, keys)
    plot = plot_sweep(table, keys, first.checks, out / "summary.png")
    summary = {"sweep": str(path), "diagram": str(diagram_path), "points": len(jobs), "ran": len(todo),
               "resumed": len(jobs) - len(todo), "passed": sum(bool(r.get("passed")) for r in table),
               "failed": sum(not r.get("passed") for r in table), "errors": sum(bool(r.get("error")) for r in table),
               "elapsed_s": elapsed, "cpu_s_by_worker": _cpu_by_worker(rows[j["index"]] for j in todo),
               "checks": check_columns, "files": [str(f) for f in files + [plot]]}
    atomic_write_text(out / "sweep.json", json.dumps(summary, indent=2))
    return summary


def _cpu_by_worker(rows) -> list[float]:
    """CPU seconds spent on points by each worker process (those that ran now), largest first."""
    by: dict = {}
    for r in rows:
        by[r.get("pid")] = by.get(r.get("pid"), 0.0) + float(r.get("cpu_s") or 0.0)
    return sorted(by.values(), reverse=True)


#: columns of the table that depend on where and when a point ran, kept out of results.csv
VOLATILE = ("elapsed_s", "cpu_s", "pid")


def table_columns(table: list[dict], keys: list[str]) -> list[str]:
    cols = ["point"] + keys + ["seed", "passed", "error"]
    for r in table:
        for c in r:
            if c not in cols and c not in VOLATILE:
                cols.append(c)
    return cols


def write_table(table: list[dict], out: Path, keys: list[str]) -> list[Path]:
    """results.csv (exact float text) and, when pyarrow is installed, results.parquet."""
    cols = table_columns(table, keys)
    return write_columns({c: [r.get(c) for r in table] for c in cols}, cols, out, "results")


def _jsonable(row: dict) -> dict:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}


def read_table(path) -> list[dict]:
    """results.csv back as rows of text (for tests and tools)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_sweep(table: list[dict], keys: list[str], checks, path: Path) -> Path:
    """Write ``summary.png`` (:func:`sweep_figure`) to ``path``."""
    import matplotlib.pyplot as plt
    fig = sweep_figure(table, keys, checks)
    atomic_writer(path, lambda tmp: fig.savefig(tmp, dpi=90, format="png"))
    plt.close(fig)
    return path


def _limited_metrics(table: list[dict], checks) -> list[tuple]:
    """(check name, metric, table column, limit, unit) per limited metric; an ensemble sweep's column is the
    metric's median over the members."""
    from .checks import metric_unit
    panels = []
    for c in checks:
        for m, lim in c.limits.items():
            col = f"{c.name}.{m}"
            if not any(col in r for r in table):
                col = f"{c.name}.{m}.median"
            panels.append((c.name, m, col, lim, metric_unit(c, m)))
    return panels


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def sweep_figure(table: list[dict], keys: list[str], checks):
    """The figure of ``summary.png``. A sweep over exactly two numeric keys is a map, x the first key and y the
    second: a panel of pass (green) and fail (red; grey: the point raised an error) per point, then one panel per
    limited metric (at most 8) coloured by its value (an ensemble's: the median), its colour bar marking the limit
    (dashed); a full grid is drawn as cells, a sample as markers. Any other sweep: each limited metric against
    each swept key (at most 3), points green where that check passed, red where it failed."""
    import matplotlib
    matplotlib.use("Agg")
    if len(keys) == 2 and all(_number(r.get(k)) for k in keys for r in table) and table:
        return _map_figure(table, keys, checks)
    import matplotlib.pyplot as plt
    panels = [p[:4] for p in _limited_metrics(table, checks)][:8] or [(None, None, None, None)]
    xs = [k for k in keys if all(_number(r.get(k)) for r in table)][:3] or keys[:1]
    fig, axes = plt.subplots(len(panels), len(xs), figsize=(4.2 * len(xs), 2.8 * len(panels)), squeeze=False)
    for i, (cname, metric, col, lim) in enumerate(panels):
        for j, key in enumerate(xs):
            ax = axes[i][j]
            if col is None:
                ax.text(0.5, 0.5, "no checks with limits", ha="center", transform=ax.transAxes)
                continue
            ok = [bool(r.get(f"{cname}.passed")) for r in table]
            x = [r.get(key) for r in table]
            y = [r.get(col) if _number(r.get(col)) else math.nan for r in table]
            for flag, colour, label in ((True, "tab:green", "pass"), (False, "tab:red", "fail")):
                sel = [k for k, f in enumerate(ok) if f == flag]
                ax.scatter([x[k] for k in sel], [y[k] for k in sel], s=14, c=colour, label=label)
            for side in ("min", "max"):
                if side in lim:
                    ax.axhline(lim[side], color="0.4", ls="--", lw=0.8)
            ax.set_xlabel(key)
            ax.set_ylabel(f"{cname}\n{metric}", fontsize=8)
            ax.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _grid_cells(x: np.ndarray, y: np.ndarray):
    """(x edges, y edges, index of each point's cell (iy, ix)) when the points are a full grid (every pair of the
    distinct x and y values once), else None."""
    ux, uy = np.unique(x), np.unique(y)
    if len(ux) * len(uy) != len(x) or len(ux) < 2 or len(uy) < 2:
        return None
    ix, iy = np.searchsorted(ux, x), np.searchsorted(uy, y)
    if len(set(zip(ix.tolist(), iy.tolist()))) != len(x):
        return None

    def edges(u):
        mid = (u[1:] + u[:-1]) / 2
        return np.concatenate([[u[0] - (mid[0] - u[0])], mid, [u[-1] + (u[-1] - mid[-1])]])
    return edges(ux), edges(uy), (iy, ix)


def _map_figure(table: list[dict], keys: list[str], checks):
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    kx, ky = keys
    x = np.array([float(r[kx]) for r in table])
    y = np.array([float(r[ky]) for r in table])
    metrics = _limited_metrics(table, checks)[:8]
    n = 1 + len(metrics)
    ncols = min(n, 3)
    nrows = -(-n // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.8 * nrows), squeeze=False)
    cells = _grid_cells(x, y)
    # pass/fail: 0 fail, 1 pass, 2 error
    state = np.array([2.0 if r.get("error") else (1.0 if r.get("passed") else 0.0) for r in table])
    colours = ["tab:red", "tab:green", "0.6"]
    ax = axes[0][0]
    if cells is not None:
        ex, ey, (iy, ix) = cells
        z = np.full((len(ey) - 1, len(ex) - 1), np.nan)
        z[iy, ix] = state
        ax.pcolormesh(ex, ey, z, cmap=ListedColormap(colours), vmin=-0.5, vmax=2.5, edgecolors="white", lw=0.5)
    else:
        ax.scatter(x, y, c=[colours[int(v)] for v in state], s=30, marker="s")
    from matplotlib.patches import Patch
    handles = [Patch(color=colours[1], label=f"pass ({int((state == 1).sum())})"),
               Patch(color=colours[0], label=f"fail ({int((state == 0).sum())})")]
    if (state == 2).any():
        handles.append(Patch(color=colours[2], label=f"error ({int((state == 2).sum())})"))
    ax.legend(handles=handles, fontsize=7, loc="upper right", framealpha=0.8)
    ax.set_title("pass/fail (every check)", fontsize=9, loc="left")
    for k, (cname, metric, col, lim, unit) in enumerate(metrics, start=1):
        ax = axes[k // ncols][k % ncols]
        v = np.array([float(r[col]) if _number(r.get(col)) else np.nan for r in table])
        finite = v[np.isfinite(v)]
        bounds = [lim[s] for s in ("min", "max") if s in lim]
        vmin = min([*finite, *bounds]) if len(finite) or bounds else 0.0
        vmax = max([*finite, *bounds]) if len(finite) or bounds else 1.0
        if vmin == vmax:
            vmin, vmax = vmin - 0.5, vmax + 0.5
        if cells is not None:
            ex, ey, (iy, ix) = cells
            z = np.full((len(ey) - 1, len(ex) - 1), np.nan)
            z[iy, ix] = v
            art = ax.pcolormesh(ex, ey, np.ma.masked_invalid(z), cmap="viridis", vmin=vmin, vmax=vmax,
                                edgecolors="white", lw=0.5)
            ax.set_facecolor("0.85")         # an undefined metric (never settles) shows as a grey cell
        else:
            ok = np.isfinite(v)
            art = ax.scatter(x[ok], y[ok], c=v[ok], cmap="viridis", vmin=vmin, vmax=vmax, s=30, marker="s")
            ax.scatter(x[~ok], y[~ok], c="0.6", marker="s", s=30)     # undefined (never settles): grey
        with np.errstate(invalid="ignore"):
            missed = ~np.isfinite(v) | (v > lim.get("max", np.inf)) | (v < lim.get("min", -np.inf))
        if missed.any():                      # the points where this metric misses its limit
            ax.scatter(x[missed], y[missed], s=18, c="tab:red", marker="x", lw=0.9, label="misses the limit")
            ax.legend(fontsize=7, loc="upper right", framealpha=0.8)
        cbar = fig.colorbar(art, ax=ax)
        text = " and ".join(f"{'>=' if side == 'min' else '<='} {lim[side]:g}" for side in ("min", "max")
                            if side in lim)
        cbar.set_label(f"{metric}" + (f" [{unit}]" if unit else "") + f"; limit {text} (dashed)", fontsize=8)
        for side in ("min", "max"):
            if side in lim:
                cbar.ax.axhline(lim[side], color="tab:red", ls="--", lw=1.5)
        ax.set_title(f"{cname}: {metric}" + (" (median)" if col.endswith(".median") else ""), fontsize=9,
                     loc="left")
    for k in range(n):
        ax = axes[k // ncols][k % ncols]
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
    for k in range(n, nrows * ncols):
        axes[k // ncols][k % ncols].set_axis_off()
    fig.tight_layout()
    return fig


__all__ = ["Executor", "run_split", "chunks", "run_sweep", "load_sweep", "points", "point_seed", "run_point",
           "read_table", "plot_sweep", "sweep_figure"]
