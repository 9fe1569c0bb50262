"""Monte Carlo ensembles in bounded memory: members run in chunks, each chunk reduced as soon as it finishes.

An ensemble is run for a number with an error bar (how often the grasp holds, how late the detection is at the
95th percentile, which members fail and why) and for the few members worth looking at, not for every member's
signals. So the members run in chunks sized to a memory budget; each chunk is reduced at once to one row of
scalars per member (every check of the file: ``NAME.passed`` and ``NAME.METRIC``; the diagram's summary metrics,
for the grasp those of ``reports.grasp_summary.columns``; the final value of every logged signal component), and
its signals are dropped except those of the members kept::

    mc = run_ensemble("diagrams/stable_grasp.yaml", ensemble=10_000, workers=2)
    mc.outcomes[0].pass_rate, mc.rates()["held"]     # a check's pass rate; the grasp's success rate and interval
    mc.columns["finger1.lag"]                        # one value per member, in member order
    mc.kept                                          # RunResult of the kept members' signals (None: none kept)
    mc.save("runs/mc")                               # members.csv (+ .parquet), summary.json, signals.npz

Conventions (docs/guide/montecarlo.md):

- **Budget.** ``memory`` (bytes; ``--memory 1GiB``) bounds what one process holds: the running chunk's full-rate
  log times ``WORKING_FACTOR`` (check evaluation and the reductions make temporaries) plus the kept members'
  signals. One member's log is ``sim.engine.log_bytes_per_member``.
- **Kept members.** ``keep=None`` (the default) keeps every member when their signals take at most half the
  budget, else ``DEFAULT_KEEP``. Which ones, when not all: the first ``FIRST_KEPT`` members of the ensemble, then
  those that fail a check (or stopped), worst first, then the rest by their smallest check margin (a limit's
  distance relative to the limit, as ``Outcome.worst``). The ranking depends on a member's own row only, so the
  chunk-by-chunk selection equals the selection over all members at once.
- **Decimation.** ``log_every=K`` keeps (and saves) every K-th tick of the kept members; checks and reductions
  still see every tick.
- **A member that stops** (a NaN, a block raising) fails every check with the reason; the other members of its
  chunk run again without it. It is listed in ``stopped_members`` with the command that reruns it alone.
- **Identical results** whatever the chunking and the number of workers: a member draws only from its own streams
  (``sim.block.MemberStreams``) and every reduction is per member.
"""

from __future__ import annotations

import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .checks import wilson_interval
from .errors import RunInterrupted, SimulationError, UserError

#: the memory budget of one process when none is given, bytes
DEFAULT_MEMORY = 2**30
#: members whose signals are kept when not all of them fit the budget
DEFAULT_KEEP = 10
#: the first members of the ensemble are kept before any other (a typical member to look at)
FIRST_KEPT = 3
#: a chunk's peak memory per byte of its log (check evaluation, reductions and copies of kept members)
WORKING_FACTOR = 1.5
_UNITS = {"": 1, "b": 1, "k": 2**10, "kib": 2**10, "kb": 10**3, "m": 2**20, "mib": 2**20, "mb": 10**6,
          "g": 2**30, "gib": 2**30, "gb": 10**9, "t": 2**40, "tib": 2**40, "tb": 10**12}


def parse_memory(text) -> int:
    """Bytes of a size such as ``1GiB``, ``512MiB``, ``2G`` (K/M/G/T and KiB/MiB/GiB/TiB are powers of 1024,
    KB/MB/GB/TB powers of 1000) or a plain number of bytes."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value, unit = float(text), ""
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
        if not m or m.group(2).lower() not in _UNITS:
            raise UserError(f"expected a size such as 1GiB, 512MiB or 2G, got {text!r}", "memory")
        value, unit = float(m.group(1)), m.group(2).lower()
    size = value * _UNITS[unit]
    if not (math.isfinite(size) and size >= 2**20):
        raise UserError(f"expected at least 1 MiB, got {text!r}", "memory")
    return int(size)


def parse_keep(text) -> int | str | None:
    """``--keep``: a number of members, ``none`` (0) or ``all``; None stays None (the default rule)."""
    if text is None or isinstance(text, int) and not isinstance(text, bool):
        if text is not None and text < 0:
            raise UserError(f"expected a number of members >= 0, 'none' or 'all', got {text}", "keep")
        return text
    t = str(text).strip().lower()
    if t in ("none", "all"):
        return 0 if t == "none" else "all"
    if t.isdigit():
        return int(t)
    raise UserError(f"expected a number of members, 'none' or 'all', got {text!r}", "keep")


def _size(b: float, up: bool = False) -> str:
    """A byte count for people (``up``: rounded up, for a size to ask for: it must not fall short)."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if b >= scale:
            v = math.ceil(b / scale * 10) / 10 if up else b / scale
            return f"{v:.1f} {unit}"
    return f"{math.ceil(b) if up else b:.0f} B"


def runs_chunked(diagram, ensemble=None, members=None, workers=None, scheduler=None) -> bool:
    """Does a run or check of ``diagram`` go through :func:`run_ensemble`: more than one member (``members``, else
    ``ensemble``, else the file's ``members`` or ``ensemble``), or workers / a scheduler asked for. ``members``
    run alone do not combine with workers (a UserError)."""
    if members and ((workers or 0) > 1 or scheduler):
        raise UserError("--member runs members alone; it does not combine with --workers/--scheduler")
    n = len(members) if members else (ensemble if ensemble is not None else
                                      (len(diagram.members) if diagram.members else diagram.ensemble))
    return n > 1 or (workers or 0) > 1 or bool(scheduler)


# ---------------------------------------------------------------------- the plan
@dataclass
class EnsemblePlan:
    """How an ensemble runs within its budget (sizes in bytes)."""
    members: list             # the members to run, in order
    ticks: int                # simulated ticks of every member
    log_every: int            # kept signals hold every log_every-th tick
    member_bytes: int         # one member's full-rate log
    kept_member_bytes: int    # one member's kept (decimated) signals
    memory: int               # the budget of one process
    keep: int                 # members whose signals are kept
    chunk: int                # members per chunk

    def chunks(self) -> list[list[int]]:
        m = self.members
        return [m[i:i + self.chunk] for i in range(0, len(m), self.chunk)]

    def to_json(self) -> dict:
        return {"members": len(self.members), "chunk": self.chunk, "chunks": len(self.chunks()),
                "memory": self.memory, "member_bytes": self.member_bytes, "kept_member_bytes": self.kept_member_bytes,
                "keep": self.keep, "log_every": self.log_every}


def plan_ensemble(diagram, members: list, duration: float, memory=None, keep=None, log_every: int = 1,
                  log=None, workers: int = 1) -> EnsemblePlan:
    """Chunk size and kept count of an ensemble of ``members`` of ``diagram`` over ``duration`` s.

    Parameters
    ----------
    diagram
        The loaded Diagram.
    members
        The members of the ensemble (indices).
    duration
        Simulated time, s.
    memory
        The budget (bytes or a size text; default ``DEFAULT_MEMORY``).
    keep
        None (the default rule, see the module docstring), an int, or 'all' (refused, before anything runs, when
        the kept signals do not fit).
    log_every
        Kept signals hold every log_every-th tick.
    log
        Glob patterns of the logged signals (default: the diagram's own).
    workers
        Chunks are at most an equal share of the members, so every worker gets work.

    Raises
    ------
    UserError
        When one member alone does not fit the budget.
    """
    from .engine import compile_diagram, log_bytes_per_member, n_ticks
    memory = DEFAULT_MEMORY if memory is None else parse_memory(memory)
    keep = parse_keep(keep)
    log_every = _log_every(log_every)
    n = len(members)
    K = n_ticks(duration, diagram.dt)
    compiled = compile_diagram(diagram, 1, log)
    full = max(1, log_bytes_per_member(compiled, K))
    kept = log_bytes_per_member(compiled, -(-K // log_every))
    chunk_cost = full * WORKING_FACTOR
    if chunk_cost > memory:
        raise UserError(f"one member's log needs {_size(chunk_cost)} ({len(compiled.log_names)} signals over {K:,} "
                        f"ticks, with working space), more than the budget of {_size(memory)}: raise it, log fewer "
                        f"signals (log: in the file) or shorten the run", "memory")
    if keep == "all" or (isinstance(keep, int) and keep > 0):
        want = n if keep == "all" else min(int(keep), n)
        if want * kept + chunk_cost > memory:
            fit = max(0, int((memory - chunk_cost) // max(kept, 1)))
            need = _size(want * kept + chunk_cost, up=True).replace(" ", "")
            raise UserError(f"the signals of {want:,} members need {_size(want * kept)} ({_size(kept)} each) and "
                            f"a chunk {_size(chunk_cost)}, more than the memory budget of {_size(memory)}; nothing "
                            f"was run. Keep at most {fit:,} members, raise the memory budget to {need}, log fewer "
                            f"signals, or keep every 10th tick (log_every)", f"keep {keep}")
        keep = want
    elif keep is None:
        keep = n if n * kept <= memory / 2 else min(n, DEFAULT_KEEP)
    else:
        keep = 0
    chunk = max(1, int((memory - keep * kept) // chunk_cost))
    chunk = min(chunk, n, -(-n // max(1, workers)))
    return EnsemblePlan(list(members), K, log_every, full, kept, memory, keep, chunk)


def _log_every(k) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise UserError(f"log_every must be a whole number of ticks >= 1, got {k!r}")
    return int(k)


# ---------------------------------------------------------------------- one chunk, reduced
def _priority(tier: int, margin: float, member: int) -> tuple:
    """The kept-member ranking (smaller first): first members, then failing (worst first), then the rest by
    their smallest check margin; the member index breaks ties."""
    return (tier, -math.inf if math.isnan(margin) else margin, member)


def reduce_chunk(job: dict) -> dict:
    """Worker: run ``job["members"]`` of an ensemble and reduce them (see the module docstring).

    job: ``diagram`` (a Diagram, in-process) or ``path`` + ``overrides``; ``ensemble``, ``seed``, ``duration``,
    ``backend``, ``log``, ``log_every``, ``keep`` (most members of this chunk whose signals come back) and ``first``
    (the members kept first). Returns ``columns`` (name -> list, one entry per member, in member order), ``checks``
    (name -> metrics, passed, notes), ``summaries`` (the domain's per-member metrics or None), ``kept``
    (member -> (priority, signals)) and ``info`` (backend, timings)."""
    from .engine import run
    from .loader import load
    t0 = time.perf_counter()
    diagram = job.get("diagram") or load(job["path"], overrides=job["overrides"])
    todo, parts, info = list(job["members"]), [], {}
    while todo:
        try:
            r = run(diagram, ensemble=job["ensemble"], seed=job["seed"], members=todo, duration=job["duration"],
                    log=job.get("log"), backend=job["backend"])
        except RunInterrupted:
            raise
        except SimulationError as e:
            r, m = e.result, (e.result.info.get("stopped_member") if e.result is not None else None)
            if m is None or m not in todo:
                raise
            parts.append(_reduce(diagram, r, todo, job, stopped=(m, e.message)))
            todo.remove(m)
            continue
        info = {k: r.info.get(k) for k in ("backend", "backend_reason", "compile_s", "loop_file")}
        parts.append(_reduce(diagram, r, todo, job))
        todo = []
    out = _merge_parts(parts, job["keep"], job["members"])
    info["chunk_s"] = time.perf_counter() - t0
    out["info"] = info
    return out


def _member_axis(v, n: int) -> np.ndarray:
    v = np.asarray(v)
    return v[None] if n == 1 else v


def _reduce(diagram, r, members: list, job: dict, stopped=None) -> dict:
    """One run's members reduced; with ``stopped=(member, message)``, only that member (its run stopped)."""
    from .checks import evaluate, stopped_outcome
    n = len(members)
    rows = range(n) if stopped is None else [members.index(stopped[0])]
    picked = [members[i] for i in rows]
    cols: dict[str, list] = {"member": picked, "seed": [job["seed"]] * len(picked),
                             "stopped": [stopped[1] if stopped else ""] * len(picked)}
    checks = {}
    margin = np.full(len(picked), math.inf)
    failing = np.zeros(len(picked), dtype=bool)
    for c in diagram.checks or ():
        o = stopped_outcome(c, r, stopped[1]) if stopped else evaluate([c], r)[0]
        idx = list(rows)
        metrics = {m: np.asarray(v, float)[idx] for m, v in o.metrics.items()}
        passed = np.asarray(o.passed, bool)[idx]
        checks[c.name] = {"metrics": metrics, "passed": passed, "notes": [o.notes[i] for i in idx]}
        cols[f"{c.name}.passed"] = passed.tolist()
        for m, v in metrics.items():
            cols[f"{c.name}.{m}"] = v.tolist()
        margin = np.minimum(margin, o.margins()[idx])
        failing |= ~passed
    summaries = None
    domain = _domain()
    if domain is not None and not stopped:
        summaries = domain.member_metrics(r)
    if summaries is not None:
        flat = [domain.columns(m) for m in summaries]
        for key in flat[0] if flat else ():
            cols[key] = [f[key] for f in flat]
    final_cols = {}
    for label, v in r.components():
        v = _member_axis(v, n)
        last = v[list(rows), -1] if v.shape[-1] and not stopped else np.full(len(picked), np.nan)
        final_cols[f"final.{label}"] = np.asarray(last, float).tolist()
    cols.update(final_cols)
    # candidates for keeping: this part's best-ranked members, their signals decimated (padded when stopped)
    first = set(job.get("first", ()))
    ranked = sorted(_priority(0 if m in first else (1 if (failing[j] or stopped) else 2),
                              -math.inf if stopped else float(margin[j]), m) for j, m in enumerate(picked))
    kept = {}
    every, K = job["log_every"], job["ticks"]
    for key in ranked[:job["keep"]]:
        i = members.index(key[2])
        sig = {}
        for name, v in r.signals.items():
            a = _member_axis(v, n)[i]
            if a.shape[-1] < K:                          # a stopped member: the ticks it did not compute
                pad = np.zeros(a.shape[:-1] + (K - a.shape[-1],), dtype=a.dtype)
                if a.dtype.kind == "f":
                    pad[...] = np.nan
                a = np.concatenate([a, pad], axis=-1)
            sig[name] = np.array(a[..., ::every])
        kept[key[2]] = (key, sig)
    return {"columns": cols, "checks": checks, "summaries": summaries if summaries is not None else
            ([None] * len(picked) if domain is not None else None), "kept": kept}


def _merge_parts(parts: list, keep: int, members: list) -> dict:
    """Parts (of one chunk, or chunks of an ensemble) as one, rows in the order of ``members`` (the run's), the best
    ``keep`` kept."""
    position = {m: i for i, m in enumerate(members)}
    order = np.argsort([position[m] for p in parts for m in p["columns"]["member"]], kind="stable")
    names = list(dict.fromkeys(k for p in parts for k in p["columns"]))
    n_rows = [len(p["columns"]["member"]) for p in parts]
    columns = {}
    for name in names:
        merged = []
        for p, n in zip(parts, n_rows):
            merged.extend(p["columns"].get(name, [None] * n))
        columns[name] = [merged[i] for i in order]
    checks = {}
    for name in dict.fromkeys(k for p in parts for k in p["checks"]):
        ps = [p["checks"][name] for p in parts]
        checks[name] = {"metrics": {m: np.concatenate([x["metrics"][m] for x in ps])[order] for m in ps[0]["metrics"]},
                        "passed": np.concatenate([x["passed"] for x in ps])[order],
                        "notes": [n for x in ps for n in x["notes"]]}
        checks[name]["notes"] = [checks[name]["notes"][i] for i in order]
    summaries = None
    if any(p["summaries"] is not None for p in parts):
        flat = [s for p, n in zip(parts, n_rows) for s in (p["summaries"] or [None] * n)]
        summaries = [flat[i] for i in order]
    kept = {}
    for p in parts:
        kept.update(p["kept"])
    kept = dict(sorted(kept.items(), key=lambda kv: kv[1][0])[:keep])
    return {"columns": columns, "checks": checks, "summaries": summaries, "kept": kept}


def _trim_kept(parts: list, keep: int) -> None:
    """Drop the kept signals of every member outside the best ``keep`` over all ``parts``."""
    ranked = sorted((key, i, m) for i, p in enumerate(parts) for m, (key, _) in p["kept"].items())
    for _, i, m in ranked[keep:]:
        del parts[i]["kept"][m]


def _domain():
    """The domain summary module (``sim.commands.RUN_SUMMARIES``) that reduces members, if installed."""
    import importlib
    import importlib.util
    from .commands import RUN_SUMMARIES
    for name in RUN_SUMMARIES:
        if importlib.util.find_spec(name) is not None:
            mod = importlib.import_module(name)
            if hasattr(mod, "member_metrics") and hasattr(mod, "columns"):
                return mod
    return None


# ---------------------------------------------------------------------- the whole ensemble
@dataclass
class EnsembleResult:
    """An ensemble reduced member by member (see the module docstring)."""
    diagram: object
    plan: EnsemblePlan
    columns: dict                 # column -> list, one value per member in member order (members.csv)
    outcomes: list                # sim.checks.Outcome per check, over every member
    summaries: list | None        # the domain's per-member metrics (reports.grasp_summary.grasp_metrics)
    kept: object                  # RunResult of the kept members, or None
    info: dict = field(default_factory=dict)
    rerun: object = None          # rerun(member) -> the command that reruns one member alone

    @property
    def n_members(self) -> int:
        return len(self.columns["member"])

    def rates(self) -> dict:
        """Every boolean summary column (``held``, ``dropped``) as {rate, count, n, ci95}."""
        out = {}
        for name, v in self.columns.items():
            if name in ("member", "stopped") or name.endswith(".passed") or name.startswith("final."):
                continue
            defined = [x for x in v if x is not None]
            if defined and all(isinstance(x, bool) for x in defined):
                k, n = sum(bool(x) for x in v if x is not None), sum(x is not None for x in v)
                out[name] = {"rate": k / n if n else None, "count": k, "n": n, "ci95": list(wilson_interval(k, n))}
        return out

    def distributions(self) -> dict:
        """Every numeric summary column as min/p05/median/p95/max (over the members where it is defined)."""
        from .checks import distribution
        out = {}
        checks = {f"{o.check.name}.{m}" for o in self.outcomes for m in list(o.metrics) + ["passed"]}
        for name, v in self.columns.items():
            if name in ("member", "seed", "stopped") or name in checks or name.startswith("final."):
                continue
            if any(isinstance(x, bool) for x in v):
                continue
            nums = [np.nan if x is None else x for x in v]
            if all(isinstance(x, (int, float)) for x in nums):
                out[name] = distribution(np.asarray(nums, float))
        return out

    def stopped_members(self) -> list[dict]:
        return [{"member": int(m), "reason": s, "command": self.rerun(int(m)) if self.rerun else None}
                for m, s in zip(self.columns["member"], self.columns["stopped"]) if s]

    def summary_json(self) -> dict:
        """What summary.json and ``check --json`` record for the ensemble."""
        from .checks import summary_json
        return {"members": self.n_members, **summary_json(self.outcomes, self.rerun),
                "rates": self.rates(), "metrics": self.distributions(),
                "stopped_members": self.stopped_members(),
                "kept_members": [] if self.kept is None else list(self.kept.info.get("members") or [0]),
                "plan": self.plan.to_json()}

    def headline(self) -> str | None:
        """The domain's headline rate as one line (the grasp: 'grasp success rate ... 95 % interval ...')."""
        domain = _domain()
        name, label = getattr(domain, "HEADLINE", (None, None))
        r = self.rates().get(name)
        if not r or r["rate"] is None:
            return None
        lo, hi = r["ci95"]
        return (f"{label}: {100 * r['rate']:.2f} % ({r['count']:,} of {r['n']:,}; 95 % interval "
                f"{100 * lo:.2f}-{100 * hi:.2f} %)")

    def domain_text(self) -> str | None:
        domain = _domain()
        ms = [s for s in self.summaries or () if s is not None]      # a stopped member has none
        if domain is None or not ms:
            return None
        return domain.summarize_members(ms)

    def save(self, folder, plot: bool = False, compress: bool = False, log=None) -> Path:
        """members.csv (+ members.parquet with pyarrow), summary.json, config.yaml, and signals.npz of the kept
        members (removed when none is kept, so no stale file stays)."""
        from .fileio import atomic_write_text, write_table
        from .results import _jsonable
        import json
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        write_table(self.columns, list(self.columns), folder, "members")
        summary = self.summary_json()
        if self.kept is not None:
            self.kept.info["checks"] = {"passed": summary["passed"], "checks": summary["checks"]}
            self.kept.info["ensemble_summary"] = summary
            self.kept.save(folder, plot=plot, compress=compress, log=log)
        else:
            for stale in ("signals.npz", "signals.csv"):
                (folder / stale).unlink(missing_ok=True)
            info = {**self.info, "checks": {"passed": summary["passed"], "checks": summary["checks"]},
                    "ensemble_summary": summary}
            if self.kept is None and self.info.get("config") is not None:
                import yaml
                atomic_write_text(folder / "config.yaml", yaml.safe_dump(self.info["config"], sort_keys=False))
            from .results import versions
            info.pop("config", None)
            atomic_write_text(folder / "summary.json", json.dumps(_jsonable({**info, "versions": versions()}),
                                                                  indent=2))
        self.info.setdefault("timings", {})["save_s"] = time.perf_counter() - t0
        return folder


def run_ensemble(path=None, overrides=(), diagram=None, ensemble: int | None = None, seed: int | None = None,
                 members=None, duration: float | None = None, memory=None, keep=None, log_every: int | None = None,
                 workers: int | None = None, scheduler: str | None = None, backend: str = "auto",
                 progress: bool = False, command: str = "run") -> EnsembleResult:
    """Run an ensemble in memory-bounded chunks, in this process or on workers, and reduce it.

    Parameters
    ----------
    path, overrides
        The diagram file and its ``--set`` overrides (workers load it from there).
    diagram
        The loaded Diagram (default: loaded from ``path``).
    ensemble, seed, members, duration
        As :func:`sim.run`.
    memory, keep
        See :func:`plan_ensemble`.
    log_every
        Kept signals hold every log_every-th tick (default: the file's ``log_every``, else 1).
    workers
        Local processes (default: this process alone, or with ``scheduler`` every thread of the cluster).
    scheduler
        A Dask distributed address (chunks go to its workers; the diagram file must be readable there).
    backend
        As :func:`sim.run`, decided once for the whole ensemble.
    progress
        Show a progress bar on stderr.
    command
        'run' or 'check', the command the rerun lines name.

    Returns
    -------
    EnsembleResult
        One row per member (``columns``), each check's outcome over every member (``outcomes``) and the kept
        members' signals (``kept``).

    Ctrl-C raises RunInterrupted whose ``result`` is the EnsembleResult of the chunks finished.
    """
    from .engine import _run_settings, decide_backend
    from .loader import load
    from .sweep import Executor
    t0 = time.perf_counter()
    overrides = list(overrides or ())
    duration_arg = duration           # a duration given here is part of every rerun command
    if diagram is None:
        diagram = load(path, overrides=overrides)
    if members is None:
        members = diagram.members
    ensemble, seed, duration, members, all_members = _run_settings(diagram, ensemble, seed, members, duration)
    if log_every is None:
        log_every = diagram.log_every
    with Executor(workers, scheduler) as ex:
        plan = plan_ensemble(diagram, members, duration, memory, keep, log_every, workers=ex.workers)
        backend, backend_reason = decide_backend(diagram, backend, len(members), duration)
        first = members[:min(FIRST_KEPT, plan.keep)]
        remote = ex.workers > 1 or scheduler
        base = {"ensemble": ensemble, "seed": seed, "duration": duration, "backend": backend, "log": diagram.log,
                "log_every": plan.log_every, "keep": plan.keep, "first": first, "ticks": plan.ticks}
        if remote:
            if path is None:
                raise UserError("workers and a scheduler load the diagram from its file: pass path")
            base.update(path=str(Path(path).resolve()), overrides=overrides)
        else:
            base["diagram"] = diagram
        jobs = [{**base, "members": c} for c in plan.chunks()]
        bar = _bar(len(members), f"{diagram.title} ({len(members):,} members)") if progress else None
        parts, infos = [], []
        try:
            for i, part in ex.map_unordered(reduce_chunk, jobs):
                infos.append(part.pop("info"))
                parts.append(part)
                _trim_kept(parts, plan.keep)     # as chunks come: only `keep` members' signals stay
                if bar:
                    bar.update(len(jobs[i]["members"]))
        except (KeyboardInterrupt, RunInterrupted):
            if bar:
                bar.close()
            if not parts:
                raise RunInterrupted("interrupted before any chunk finished") from None
            mc = _assemble(diagram, plan, parts, infos, seed, ensemble, duration, all_members, overrides, path,
                           command, t0, ex.workers, scheduler, backend_reason, duration_arg)
            done = mc.n_members
            mc.info["stopped"] = msg = f"interrupted after {done:,} of {len(members):,} members"
            raise RunInterrupted(msg, result=mc) from None
        if bar:
            bar.close()
        return _assemble(diagram, plan, parts, infos, seed, ensemble, duration, all_members, overrides, path,
                         command, t0, ex.workers, scheduler, backend_reason, duration_arg)


def _assemble(diagram, plan, parts, infos, seed, ensemble, duration, all_members, overrides, path, command, t0,
              workers, scheduler, backend_reason, duration_arg=None) -> EnsembleResult:
    from .checks import Outcome, rerun_command
    from .results import RunResult
    part = _merge_parts(parts, plan.keep, plan.members)
    members = part["columns"]["member"]
    outcomes = []
    for c in diagram.checks or ():
        x = part["checks"][c.name]
        outcomes.append(Outcome(c, x["metrics"], x["passed"], list(members), x["notes"]))
    wall = time.perf_counter() - t0
    first = infos[0] if infos else {}
    info = {"diagram": diagram.title, "seed": seed, "ensemble": ensemble,
            "members": None if all_members and len(members) == len(plan.members) else members, "dt": diagram.dt,
            "duration": duration, "ticks": plan.ticks, "n_members": len(members), "stopped": None,
            "backend": first.get("backend"), "backend_reason": backend_reason,
            "compile_s": max((x.get("compile_s") or 0.0) for x in infos) if infos else 0.0,
            "workers": workers, "scheduler": scheduler, "log_every": plan.log_every,
            "timings": {"build_s": 0.0, "run_s": wall, "us_per_tick": 1e6 * wall / max(plan.ticks, 1),
                        "chunks_s": [x.get("chunk_s") for x in infos]}}
    config = None
    if diagram.source is not None:
        config = {**diagram.source, "seed": seed, "duration": duration, "ensemble": ensemble}
        if info["members"] is not None:
            config["members"] = info["members"]
    info["config"] = config
    kept = None
    if part["kept"]:
        position = {m: i for i, m in enumerate(plan.members)}
        order = sorted(part["kept"], key=position.get)
        sigs = [part["kept"][m][1] for m in order]
        one = len(order) == 1
        signals = {name: (sigs[0][name] if one else np.stack([s[name] for s in sigs])) for name in sigs[0]}
        kinfo = {k: v for k, v in info.items() if k != "config"}
        kinfo.update(members=order, n_members=len(order), log_dt=diagram.dt * plan.log_every)
        kept = RunResult(np.arange(plan.ticks)[::plan.log_every] * diagram.dt, signals, kinfo, config=config)
    rerun = (rerun_command(path, ensemble, seed, overrides, command, duration=duration_arg) if path is not None
             else None)
    return EnsembleResult(diagram, plan, part["columns"], outcomes, part["summaries"], kept, info, rerun)


def decimate(result, every: int):
    """A RunResult holding every ``every``-th tick of ``result`` (the same object when ``every`` is 1)."""
    from .results import RunResult
    every = _log_every(every)
    if every == 1:
        return result
    info = {**result.info, "log_every": every, "log_dt": result.info.get("dt", 1.0) * every}
    return RunResult(result.t[::every], {k: np.asarray(v)[..., ::every] for k, v in result.signals.items()}, info,
                     config=result.config)


def _bar(total: int, desc: str):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="member", leave=False, file=sys.stderr)


__all__ = ["run_ensemble", "plan_ensemble", "EnsembleResult", "EnsemblePlan", "reduce_chunk", "wilson_interval",
           "parse_memory", "parse_keep", "decimate", "runs_chunked", "DEFAULT_MEMORY", "DEFAULT_KEEP"]
