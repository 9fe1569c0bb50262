"""The engine: a diagram compiled once into a straight-line step loop, then run.

Tick semantics (the one place they are written down)
----------------------------------------------------
Time is discrete: t_k = k * dt for k = 0 .. K-1, with K = round(duration / dt). A block with ``period`` p and
``offset`` o is *due* at ticks k with k mod p = o. At each tick k:

1. **Outputs.** In an order where every block comes after the blocks that feed its feedthrough inputs (found from
   the ports' declared feedthrough; a cycle is an algebraic loop and is refused at build time), each due block
   computes ``y = output(t_k, x-, u)`` from its state *before* the update, x-(t_k), and its inputs at t_k.
   A block that is not due holds its last outputs (zero-order hold); every block also computes its outputs at
   k = 0, so a slow block's initial outputs are defined.
2. **Log.** The selected signals are recorded for t_k.
3. **Guard.** If any float signal is NaN or +-Inf the run stops: the error names the first such ``block.port`` in
   evaluation order and t_k, and the result holds ticks 0..k. (Logged signals are checked in the log, a piece of
   ticks at a time, and unlogged ones at every tick; the run may compute a few ticks past t_k before it stops,
   but what it reports and returns is exactly the above.)
4. **Update.** Every due block with state computes ``x+ = update(t_k, x-, u)`` from the *same* inputs as step 1.
   Updates cannot see each other: all outputs of tick k were computed before the first update.

So a wire carries, at tick k, the value its source computed at tick k: a block without feedthrough (a UnitDelay, a
plant) breaks a loop because its output at t_k depends on x-(t_k) only. Example, kept true by
``tests/test_engine.py::test_tick_semantics_example``: a Constant 1 into a Sum whose second input is a UnitDelay
(initial 0) of the Sum's output gives y = 1, 2, 3, ... at ticks 0, 1, 2: the delay outputs 0 at tick 0 (its
initial state), the Sum outputs 1 and the delay stores it for tick 1.

Members: every block is written as kernels over one member (``sim/block.py``), so an ensemble is the same loop
run member after member; member k draws from its own random streams, so it is bit-identical to
``run(d, members=[k])``. Logged signals have shape (members, ticks, ...) in memory and come back with time last.

Backends (``run(..., backend=)``): **interpreted** runs the loop below as generated Python source, calling the
kernels as plain Python (state a list of floats; interpreted-only blocks of the older contract run here too);
**compiled** (``sim/compiled.py``) generates the same tick semantics as a numba function over every member, calls
the kernels compiled by numba, and caches the machine code per user; **auto** compiles when the compilation is
cached or the work is large (:func:`choose_backend`). Both give the same bits: numba's scalar arithmetic and
``math`` functions equal CPython's, the loop evaluates the same kernels in the same order, and per-tick random
draws come from the same per-member streams in tick order.

Speed of the interpreted loop: Python source generated once per run, with one local variable per signal and one
call per block and tick, no dictionaries, graph walks or checks inside the loop (stateless blocks' updates are
skipped). Its logged scalar signals are packed into one row of bytes per tick (one ``struct.pack_into`` call per 200
signals instead of one numpy store per signal); after each piece of at most ``LOG_ROWS`` ticks the rows are copied
into the per-signal arrays and checked for NaN/Inf there, with one numpy call per signal instead of one addition
per signal and tick.
"""

from __future__ import annotations

import fnmatch
import itertools
import linecache
import math
import signal
import struct
import threading
import time
from collections import deque

import numpy as np

from .block import Block, MemberStreams
from .diagram import Diagram, FlatDiagram, _suggest
from .errors import BlockFailure, DiagramError, RunInterrupted, SimulationError, UserError
from .results import RunResult, signal_units

__all__ = ["run", "compile_diagram", "CompiledDiagram", "log_bytes_per_member", "MAX_ENSEMBLE", "MAX_TICKS",
           "MAX_LOG_BYTES"]

#: the largest ensemble a run accepts
MAX_ENSEMBLE = 1_000_000
#: the most ticks a run accepts (duration / dt)
MAX_TICKS = 10 ** 9
#: the most memory the logged signals of one run (and its time vector) may take before the run is refused
MAX_LOG_BYTES = 8 * 2**30
#: the generated loop returns to Python between chunks this often (s of wall time): Ctrl-C and the progress bar
#: act there
CHUNK_SECONDS = 0.25
#: float signals summed per statement in the NaN guard (a single sum of 100,000 terms is too deep to compile), and
#: signals packed per ``struct.pack_into`` call of the log
_GUARD_TERMS = 200
#: the generated loop runs at most this many ticks between two copies of the packed log into the signal arrays
LOG_ROWS = 1024
#: ... and its packed rows take at most this many bytes
_LOG_SCRATCH_BYTES = 4 * 2**20
_loop_ids = itertools.count(1)
_registered_sources: deque = deque(maxlen=32)   # linecache names of recent loops (older ones are dropped)


def n_ticks(duration: float, dt: float) -> int:
    """The number of ticks of ``duration`` s at the step ``dt`` s, round(duration/dt). A quotient beyond floats
    (``duration=1e308``, ``dt=1e-308``) or NaN is a UserError, not the OverflowError/ValueError of ``int()``."""
    q = duration / dt
    if not math.isfinite(q):
        raise UserError(f"duration {duration} s is not a finite number of steps of dt = {dt} s (at most "
                        f"{MAX_TICKS:,})")
    return int(round(q))


def loop_title(title) -> str:
    """The diagram's title as it appears in a generated loop's file name and the compiled backend's notices:
    control characters (NUL reached ``compile()``, a newline split the name) shown escaped, as ``repr`` does; a
    title without them (every title from a file: the loader refuses them) is unchanged, so names and cache
    notes stay as they were."""
    text = str(title or "")
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


class CompiledDiagram:
    """A flattened, scheduled diagram with its generated step loop, for one ensemble size."""

    def __init__(self, flat: FlatDiagram, dt: float, n: int, log_patterns):
        self.flat, self.dt, self.n = flat, float(dt), n
        self.order = flat.schedule()
        self.signals: list[tuple[str, Block, str]] = []          # (ref, block, port) in evaluation order
        var: dict[str, str] = {}
        for path in self.order:
            block = flat.blocks[path]
            block.configure(self.dt * block.period)
            for out in block.outputs:
                ref = f"{path}.{out}"
                var[ref] = f"s{len(self.signals)}"
                self.signals.append((ref, block, out))
        self.var = var
        self.log_names = select_signals(flat, log_patterns)
        self._plan_log()
        self.constants: dict[str, object] = {}
        self._comments: dict[str, str] = {}          # line comment -> what the line computes ("pid (PID)")
        self.source = self._generate()
        self.filename = f"<graspsim loop {next(_loop_ids)}: {loop_title(flat.title) or 'diagram'}>"
        self.line_of = {i + 1: self._comments[line.rpartition("  # ")[2]]
                        for i, line in enumerate(self.source.splitlines()) if "  # " in line}
        _register_source(self.filename, self.source)
        namespace = dict(self.constants)
        namespace["_any"] = np.any
        namespace["_bad"] = _any_nonfinite
        namespace.update((f"_pk{g}", struct.Struct(fmt).pack_into) for g, (fmt, _, _) in enumerate(self.pack_groups))
        # Our own generated source (names and calls only, no text from the file): compiled on purpose.
        exec(compile(self.source, self.filename, "exec"), namespace)  # noqa: S102
        self._loop_factory = namespace["_make_loop"]

    # ------------------------------------------------------------------ code generation
    def _input_expr(self, path: str, pname: str, port) -> str:
        src = self.flat.drivers.get(f"{path}.{pname}")
        if src is not None:
            return self.var[src]
        name = f"c{len(self.constants)}"
        self.constants[name] = np.asarray(port.default, dtype=port.dtype) if port.shape else port.dtype(port.default)
        return name

    def _plan_log(self) -> None:
        """How the loop records each logged signal: packed into the row of bytes of its tick (a single run's scalar
        signals: floats, then bools) or stored into its array (vectors, an ensemble's signals). A signal logged
        under two names is recorded once and copied. Everything here is linear in the number of signals."""
        port_of = {self.var[ref]: block.outputs[port] for ref, block, port in self.signals}
        self.log_vars = [self.var[self.resolve(name)] for name in self.log_names]
        self.log_names_of: dict[str, list] = {}     # signal variable -> indices of the log names recording it
        for i, v in enumerate(self.log_vars):
            self.log_names_of.setdefault(v, []).append(i)
        self.primary = {v: names[0] for v, names in self.log_names_of.items()}
        # Vectors are stored into their arrays: unpacking a numpy array into the pack call costs more than the
        # store.
        single = self.n == 1
        floats = [v for v in self.primary if single and port_of[v].dtype is not bool and port_of[v].shape == ()]
        bools = [v for v in self.primary if single and port_of[v].dtype is bool and port_of[v].shape == ()]
        self.packed = floats + bools
        self.column = {v: c for c, v in enumerate(self.packed)}      # the signal's column in the row
        self.n_float_columns, self.n_bool_columns = len(floats), len(bools)
        packed = set(self.packed)
        self.direct = [v for v in self.primary if v not in packed]
        self.direct_float = [v for v in self.direct if port_of[v].dtype is not bool]
        self.row_bytes = -(-(8 * len(floats) + len(bools)) // 8) * 8     # rows stay 8-byte aligned
        self.pack_groups = []                                # (struct format, byte offset in the row, variables)
        offset = 0
        for i in range(0, len(self.packed), _GUARD_TERMS):
            group = self.packed[i:i + _GUARD_TERMS]
            codes = "".join("?" if port_of[v].dtype is bool else "d" for v in group)
            self.pack_groups.append(("=" + codes, offset, group))
            offset += struct.calcsize("=" + codes)
        self.guarded = {v for v in self.var.values() if v not in self.primary and port_of[v].dtype is not bool}

    def _generate(self) -> str:
        outs, upds, guards, constant_outs = [], [], [], []
        draws = []
        for bi, path in enumerate(self.order):
            block = self.flat.blocks[path]
            note = self._note(f"{path} ({type(block).__name__})", f"block {path} ({type(block).__name__})")
            head = ["t", f"x{bi}"]
            if block.is_kernel_block():
                head.append(f"p{bi}")
                if block.draws_per_tick:
                    head.append(f"w{bi}")
                    draws.append(f"w{bi} = d{bi}()" + note)
            args = ", ".join(head + [self._input_expr(path, p, port) for p, port in block.inputs.items()])
            ys = [self.var[f"{path}.{o}"] for o in block.outputs]
            due = None if block.period == 1 else f"k % {block.period} == {block.offset}"
            hoist = block.constant_output and not block.inputs and block.is_stateless()
            if ys:
                lhs = ys[0] if len(ys) == 1 else ", ".join(ys)
                call = f"{lhs} = o{bi}({args}){note}"
                if hoist:
                    constant_outs.append(call.replace("(t,", "(0.0,"))
                else:
                    outs.append(call if due is None else f"if {due} or k == 0:\n                {call}")
            if not block.is_stateless():
                # a kernel block's update writes x+ into its state row; an interpreted-only block returns x+
                call = (f"u{bi}({args}){note}" if block.is_kernel_block() else f"x{bi} = u{bi}({args}){note}")
                upds.append(call if due is None else f"if {due}:\n                {call}")
            for o, port in block.outputs.items():
                v = self.var[f"{path}.{o}"]
                if v in self.guarded:           # logged signals are checked in the log, a piece at a time
                    guards.append(v if port.shape == () else f"{v}.sum()")
        name = {v: self.log_names[i] for v, i in self.primary.items()}
        logs = [f"L{self.primary[v]}[k] = {v}{self._note(f'log {name[v]}', f'logging {name[v]}')}"
                for v in self.direct]
        for g, (_, offset, group) in enumerate(self.pack_groups):
            listed = ", ".join(name[v] for v in group)
            what = name[group[0]] + (f" and {len(group) - 1} more signals" if len(group) > 1 else "")
            logs.append(f"_pk{g}(_B, _o{f' + {offset}' if offset else ''}, {', '.join(group)})"
                        + self._note(f"log {listed}", f"logging {what}"))
        if self.pack_groups:
            logs.append(f"_o += {self.row_bytes}")
        nb = len(self.order)
        state_unpack = ", ".join(f"x{i}" for i in range(nb)) + ("," if nb == 1 else "")
        all_signals = ", ".join(v for v in self.var.values()) + ("," if len(self.var) == 1 else "")
        held = [self.var[f"{p}.{o}"] for p in self.order if self.flat.blocks[p].period > 1
                for o in self.flat.blocks[p].outputs]
        held_unpack = ", ".join(held) + ("," if len(held) == 1 else "")
        self.n_held = len(held)
        # The sum of the float signals is finite unless one of them is not (or the sum overflows, which the
        # exact per-signal check _bad then clears); the common path costs one addition per signal.
        exact = f"_bad(({', '.join(guards)},))"
        sums = [" + ".join(guards[i:i + _GUARD_TERMS]) for i in range(0, len(guards), _GUARD_TERMS)]
        total = "\n            ".join([f"_g = {sums[0]}"] + [f"_g += {more}" for more in sums[1:]]) if guards else ""
        if not guards:
            guard = "if False:"
        elif self.n == 1:
            guard = f"{total}\n            if _g - _g != 0 and {exact}:"
        else:
            guard = f"{total}\n            if _any(_g - _g) and {exact}:"
        ind = "\n            "
        lines = [
            # The kernels come in one tuple and are unpacked into locals: fast to load, and compiling stays
            # linear in the number of blocks (tens of thousands of closure variables compile in quadratic time).
            "def _make_loop(F):",
            "    def _loop(k0, k1, dt, X, H, _B):",
            "        " + ", ".join([f"o{i}" for i in range(nb)] + [f"u{i}" for i in range(nb)]
                           + [f"p{i}" for i in range(nb)] + [f"d{i}" for i in range(nb)]
                           + [f"L{i}" for i in range(len(self.log_names))]) + ", = F",
            f"        {state_unpack} = X" if nb else "        pass",
            f"        {held_unpack} = H" if held else "",
            # An output that does not feed through is computed before its inputs are (that is the point of
            # declaring it); its call still receives every input, as None or a stale value, and must not read it.
            "        " + " = ".join([v for v in self.var.values() if v not in held] + ["None"]),
            ("        " + "\n        ".join(constant_outs)) if constant_outs else "",
            "        _o = 0" if self.pack_groups else "",
            "        for k in range(k0, k1):",
            "            t = k * dt",
            ("            " + ind.join(draws)) if draws else "",
            ("            " + ind.join(outs)) if outs else "",
            ("            " + ind.join(logs)) if logs else "",
            "            " + guard,
            f"                X[:] = [{', '.join(f'x{i}' for i in range(nb))}]",
            f"                return k, ({all_signals})",
            ("            " + ind.join(upds)) if upds else "",
            f"        X[:] = [{', '.join(f'x{i}' for i in range(nb))}]",
            f"        H[:] = [{', '.join(held)}]" if held else "",
            "        return k1, None",
            "    return _loop",
        ]
        source = "\n".join(l for l in lines if l) + "\n"
        # the update statements follow the guard's return: a block failing there failed after its tick was logged
        self._updates_from = next(i for i, line in enumerate(source.splitlines(), 1)
                                  if line.strip().startswith("return k, (")) + 1
        return source

    def _note(self, comment: str, meaning: str) -> str:
        self._comments[comment] = meaning
        return f"  # {comment}"

    def resolve(self, name: str) -> str:
        return self.flat.resolve_output(name)

    def failure(self, exc: BaseException):
        """(what failed, tick) for an exception raised inside the loop, from its traceback; or (None, None)."""
        what, k, _ = self._failure_line(exc)
        return what, k

    def _failure_line(self, exc: BaseException):
        """(what failed, tick, line number in the generated loop) of an exception raised inside the loop."""
        tb, found = exc.__traceback__, (None, None, None)
        while tb is not None:
            if tb.tb_frame.f_code.co_filename == self.filename:
                found = (self.line_of.get(tb.tb_lineno), tb.tb_frame.f_locals.get("k"), tb.tb_lineno)
            tb = tb.tb_next
        return found

    # ------------------------------------------------------------------ running
    def make_loop(self, buffers, draws=None):
        """``loop(k0, k1, dt, X, H)``: run ticks k0..k1-1 of one member; returns (k1, None), or (k, the values of
        every signal at tick k) when a float signal is NaN or Inf at tick k (the first such tick). It runs the
        generated loop a piece of ticks at a time and moves each piece's packed log into ``buffers`` (one array
        per logged signal, ticks first). ``draws``: per block, a callable giving that tick's random draws (blocks
        with ``draws_per_tick``), else None."""
        blocks = [self.flat.blocks[p] for p in self.order]
        kernels = [(b.output_kernel, b.update_kernel) if b.is_kernel_block() else b.kernels(1) for b in blocks]
        params = [b.params() if b.is_kernel_block() else None for b in blocks]
        draws = draws or [None] * len(blocks)
        step = self._loop_factory((*[k[0] for k in kernels], *[k[1] for k in kernels], *params, *draws, *buffers))
        log = _Log(self, buffers)

        def loop(k0, k1, dt, X, H):
            k = k0
            while k < k1:
                end = min(k1, k + log.rows)
                try:
                    stopped, bad = step(k, end, dt, X, H, log.scratch)
                except BaseException as exc:
                    # A non-finite logged signal before the failure stops the run there, as the guard would have.
                    _, at, line = self._failure_line(exc)
                    if at is None:
                        raise
                    first = log.flush(k, at + 1 if line >= self._updates_from else at)
                    if first is None:
                        raise
                    return first, log.values_at(first)
                first = log.flush(k, stopped + 1 if bad is not None else stopped)
                if first is not None and (bad is None or first < stopped):
                    return first, log.values_at(first)
                if bad is not None:
                    return stopped, bad
                k = end
            return k1, None
        return loop


class _Log:
    """The packed rows of one piece of ticks (a single run's signals) and their way into the signal arrays;
    the NaN/Inf check of every logged float signal."""

    def __init__(self, compiled: CompiledDiagram, buffers: list):
        self.compiled, self.buffers = compiled, buffers
        width = compiled.row_bytes
        self.rows = max(1, min(LOG_ROWS, _LOG_SCRATCH_BYTES // width)) if width else LOG_ROWS
        self.scratch = np.zeros(self.rows * width, dtype=np.uint8) if width else None
        nf, nb = compiled.n_float_columns, compiled.n_bool_columns
        self.floats = np.ndarray((self.rows, nf), float, self.scratch, 0, (width, 8)) if nf else None
        bools = np.ndarray((self.rows, nb), np.bool_, self.scratch, 8 * nf, (width, 1)) if nb else None
        #: (log name index, its packed columns) and (log name index, index of the buffer it copies)
        self.unpack = []
        for v in compiled.packed:
            c = compiled.column[v]
            view = self.floats[:, c] if c < nf else bools[:, c - nf]
            self.unpack += [(i, view) for i in compiled.log_names_of[v]]
        self.copies = [(i, names[0]) for v in compiled.direct for names in (compiled.log_names_of[v],)
                       for i in names[1:]]
        self.checked = [compiled.primary[v] for v in compiled.direct_float]
        #: for each signal in evaluation order, the index of a log buffer that holds it (None: not logged)
        self.source = [compiled.primary.get(compiled.var[ref]) for ref, _, _ in compiled.signals]

    def flush(self, k0: int, k1: int):
        """Move the rows of ticks k0..k1-1 into the signal arrays; the first tick with a non-finite float, or None."""
        n = k1 - k0
        if n <= 0:
            return None
        for i, column in self.unpack:
            self.buffers[i][k0:k1] = column[:n]
        for i, j in self.copies:
            self.buffers[i][k0:k1] = self.buffers[j][k0:k1]
        first = n
        if self.floats is not None:
            first = _first_false(np.isfinite(self.floats[:n]).all(axis=1), first)
        for i in self.checked:
            if first == 0:
                break
            first = _first_false(np.isfinite(self.buffers[i][k0:k0 + first].reshape(first, -1)).all(axis=1), first)
        return k0 + first if first < n else None

    def values_at(self, k: int) -> tuple:
        """Every signal's value at tick k, in evaluation order, for the error message: the logged ones from the
        log; the others were checked in the loop at every tick, so they were finite at k (0.0 stands for them)."""
        return tuple(0.0 if i is None else self.buffers[i][k] for i in self.source)


def _first_false(ok: np.ndarray, default: int) -> int:
    return default if ok.all() else int(np.argmin(ok))


def select_signals(flat: FlatDiagram, patterns) -> list[str]:
    """Signal names matching the glob patterns (default: every top-level signal and subsystem output)."""
    names = flat.signal_names()
    if patterns is None:
        return [n for n in names if "." not in n.rpartition(".")[0] or n in flat.aliases]
    if isinstance(patterns, str):
        patterns = [patterns]
    chosen: list[str] = []
    for pat in patterns:
        hits = [n for n in names if fnmatch.fnmatchcase(n, pat)]
        if not hits:
            raise DiagramError(f"log pattern {pat!r} matches no signal{_suggest(pat, names)}")
        chosen += [h for h in hits if h not in chosen]
    return chosen


def _register_source(filename: str, source: str) -> None:
    """Make the generated loop's lines show in tracebacks and debuggers (``linecache``), for recent loops."""
    if len(_registered_sources) == _registered_sources.maxlen:
        linecache.cache.pop(_registered_sources[0], None)
    _registered_sources.append(filename)
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)


def compile_diagram(diagram: Diagram, n: int = 1, log=None) -> CompiledDiagram:
    return CompiledDiagram(diagram.flatten(), diagram.dt, n, diagram.log if log is None else log)


def run(diagram: Diagram, ensemble: int | None = None, seed: int | None = None, members=None,
        duration: float | None = None, log=None, progress: bool = False, backend: str = "auto"):
    """Simulate ``diagram`` and return a :class:`sim.results.RunResult`.

    diagram:  a :class:`sim.diagram.Diagram` (built in Python or by ``sim.load``).
    ensemble: number of members (default: the diagram's ``ensemble``); member k uses random streams keyed by k.
    seed:     the run's seed (default: the diagram's).
    members:  member indices to run (default: the diagram's ``members``, else ``range(ensemble)``);
              ``members=[k]`` runs member k alone (without ``ensemble``, the ensemble is taken large enough to
              hold them).
    duration: seconds (default: the diagram's); there are round(duration/dt) ticks, t_k = k*dt.
    log:      glob patterns of signals to record ('hand.E*'); default: the diagram's ``log``, else every
              top-level signal.
    progress: show a progress bar on stderr (used by the CLI on a terminal).
    backend:  'interpreted' (the blocks' kernels as Python, one member after another), 'compiled' (the diagram's
              loop compiled by numba, cached on disk; see ``sim/compiled.py``) or 'auto' (compiled when a
              compilation is cached or the work is large, see :func:`choose_backend`). Both give the same bits.
              ``result.info["backend"]`` says which ran and ``info["backend_reason"]`` why.

    Signals come back with time on the last axis; the ensemble axis comes first when more than one member runs.
    The run stops early, raising a :class:`sim.errors.SimulationError` whose ``result`` holds the ticks computed,
    when a float signal becomes NaN or Inf, when a block raises (:class:`~sim.errors.BlockFailure`, naming the
    block, tick and time), or on Ctrl-C in the main thread (:class:`~sim.errors.RunInterrupted`, at the end of
    the current chunk of about ``CHUNK_SECONDS``; a second Ctrl-C interrupts at once). In an ensemble the result
    holds the ticks every member computed (members run one after another: on Ctrl-C, the members finished).
    """
    t_start = time.perf_counter()
    if members is None:
        members = diagram.members
    ensemble, seed, duration, members, all_members = _run_settings(diagram, ensemble, seed, members, duration)
    n = len(members)
    compiled = compile_diagram(diagram, 1, log)
    K = n_ticks(duration, diagram.dt)
    _check_log_memory(compiled, K, n)
    chosen, reason = choose_backend(compiled, backend, n, K)
    bar = _progress(K * n, loop_title(diagram.title)) if progress else None
    outcome = None
    buffers = [None] * len(compiled.log_names)          # the compiled backend fills them with views of its log
    if chosen == "compiled":
        from .compiled import CompileFailure, run_compiled
        try:
            outcome = run_compiled(compiled, K, seed, members, buffers, bar)
        except CompileFailure as e:           # a kernel outside the compiled subset: say so, run interpreted
            if backend == "compiled":
                raise UserError(f"--backend compiled: {e}") from None
            chosen, reason = "interpreted", str(e)
        else:
            if outcome.kind == "compiled-raised":   # a kernel raised in compiled code: rerun interpreted to locate it
                exc = outcome.exc
                chosen, reason = "interpreted", (f"compiled code raised {type(exc).__name__}: {_one_line(exc)}; "
                                                 f"rerun interpreted to locate it")
                outcome = None
    if outcome is None:
        try:
            buffers = _log_buffers(compiled, K, n)
        except MemoryError:
            raise UserError(f"not enough memory for {n} members over {K} ticks: run fewer members or a shorter "
                            f"duration") from None
        outcome = _run_interpreted(compiled, K, seed, members, buffers, bar)
    t_done = time.perf_counter()
    if bar:
        bar(None)
    return _result(diagram, compiled, outcome, buffers, seed, ensemble, duration, members, all_members,
                   {"backend": chosen, "backend_reason": reason, "t_start": t_start, "t_done": t_done,
                    "t_built": outcome.t_built})


class Outcome:
    """How a run ended: ``ticks`` complete for every member, and why it stopped early (if it did).

    kind: None (ran to the end), 'nonfinite' (``bad``: the signal values at tick ``at`` of member ``member``),
    'raised' (``exc`` raised at tick ``at``, ``what`` the block), 'interrupted' (Ctrl-C; ``members_done``).
    """

    def __init__(self, ticks, t_built):
        self.ticks, self.t_built = ticks, t_built
        self.kind = self.bad = self.exc = self.what = self.member = None
        self.at = None
        self.members_done = None


def choose_backend(compiled: "CompiledDiagram", backend: str, n: int, K: int) -> tuple[str, str]:
    """(backend, why) for a run of ``n`` members over ``K`` ticks.

    'auto' compiles when every block is written to the compiled contract, numba is installed, and either this
    diagram's compilation is already cached or the work is large (members x ticks x blocks >= ``AUTO_WORK``, about
    5 s interpreted); otherwise it interprets, so a small cold run starts at once.
    """
    if backend not in ("auto", "interpreted", "compiled"):
        raise UserError(f"backend must be 'auto', 'interpreted' or 'compiled', got {backend!r}")
    if backend == "interpreted":
        return "interpreted", "asked for"
    from . import compiled as comp
    why_not = comp.why_not_compilable(compiled)
    if why_not:
        if backend == "compiled":
            raise UserError(f"--backend compiled: {why_not}")
        return "interpreted", why_not
    if backend == "compiled":
        return "compiled", "asked for"
    if comp.is_cached(compiled):
        return "compiled", "its compilation is cached"
    work = n * K * max(len(compiled.order), 1)
    if work >= AUTO_WORK:
        return "compiled", f"large run: {n} members x {K} ticks x {len(compiled.order)} blocks"
    return "interpreted", (f"small cold run: {n} member{'s' if n > 1 else ''} x {K} ticks x "
                           f"{len(compiled.order)} blocks; --backend compiled compiles and caches it")


def decide_backend(diagram: Diagram, backend: str, members: int, duration: float) -> tuple[str, str]:
    """(backend, why) of work made of many runs of ``diagram`` (an ensemble in chunks, a sweep's points): 'auto'
    is decided once on the whole work, ``members`` runs of ``duration`` s, so the runs compile once (the first
    compiles and caches, the rest load it)."""
    return choose_backend(compile_diagram(diagram), backend, members, n_ticks(duration, diagram.dt))


#: members x ticks x blocks from which ``backend='auto'`` compiles a cold diagram (about 5 s interpreted)
AUTO_WORK = 5_000_000


def _kernel_states(compiled: "CompiledDiagram", seed: int, members: list) -> tuple[dict, dict]:
    """The initial states (n, nx) of every kernel block, and the generators of the blocks' per-tick draws (one
    per member, from ``draw_generators``; blocks that draw nothing have none)."""
    states, streams = {}, {}
    n = len(members)
    for path in compiled.order:
        block = compiled.flat.blocks[path]
        if block.is_kernel_block():
            s = MemberStreams(seed, path, members)
            x = np.asarray(block.init(n, s), dtype=float)
            if x.shape != (n, len(block.state_names)):
                raise DiagramError(f"{path} ({type(block).__name__}): init returned state of shape {x.shape}, "
                                   f"expected ({n}, {len(block.state_names)})")
            states[path] = x
            if block.draws_per_tick:
                streams[path] = list(block.draw_generators(s))
    return states, streams


def member_states(compiled: "CompiledDiagram", seed: int, member: int) -> tuple[list, list]:
    """(initial states, per-tick draw sources) of one member, as the interpreted loop takes them: a list per
    kernel block, and per block the callable giving its draws of the next tick (None for blocks that draw none)."""
    return _member_inputs(compiled, *_kernel_states(compiled, seed, [member]), seed, 0, member)


def _member_inputs(compiled: "CompiledDiagram", kstates: dict, streams: dict, seed: int, i: int, m: int):
    """Row ``i`` (member ``m``) of the kernel blocks' states as lists, an interpreted-only block's own init for
    that member, and the member's draw sources: what the interpreted loop runs one member on."""
    blocks = [compiled.flat.blocks[p] for p in compiled.order]
    states = [kstates[p][i].tolist() if p in kstates else b.init(1, MemberStreams(seed, p, [m]))
              for p, b in zip(compiled.order, blocks)]
    draws = [_Draws(streams[p][i], b).next if p in streams else None for p, b in zip(compiled.order, blocks)]
    return states, draws


class _Draws:
    """One member's per-tick random draws for one block, from that member's stream, a chunk of ticks at a time:
    ``next()`` is the list of this tick's ``draws_per_tick`` values (row k of the stream = tick k)."""

    def __init__(self, generator, block: Block, chunk: int = 1024):
        self.g, self.count, self.chunk = generator, block.draws_per_tick, chunk
        self.normal = block.draw_kind == "normal"
        self.rows, self.i = [], 0

    def next(self) -> list:
        if self.i >= len(self.rows):
            shape = (self.chunk, self.count)
            self.rows = (self.g.standard_normal(shape) if self.normal else self.g.random(shape)).tolist()
            self.i = 0
        row = self.rows[self.i]
        self.i += 1
        return row


def _run_interpreted(compiled: "CompiledDiagram", K: int, seed: int, members: list, buffers, bar) -> Outcome:
    """Every member in turn through the generated Python loop; stops where the first member stopped."""
    kstates, streams = _kernel_states(compiled, seed, members)
    outcome = Outcome(K, time.perf_counter())
    done_ticks = 0
    with _InterruptFlag() as interrupted:
        for i, m in enumerate(members):
            states, draws = _member_inputs(compiled, kstates, streams, seed, i, m)
            loop = compiled.make_loop([buf[i] for buf in buffers], draws)
            held: list = [None] * compiled.n_held
            member_bar = (lambda k, base=done_ticks: bar(None if k is None else base + k)) if bar else None
            k, bad, stop = _run_chunks(compiled, loop, outcome.ticks, states, held, member_bar, interrupted)
            done_ticks += outcome.ticks
            if isinstance(stop, KeyboardInterrupt):
                outcome.kind, outcome.at = "interrupted", k
                outcome.members_done = i
                if i == 0:                  # nothing complete: the first member's ticks so far
                    outcome.ticks = k
                break
            if bad is not None or stop is not None:
                what, at = compiled.failure(stop) if stop is not None else (None, None)
                if at is not None:      # stopped inside a chunk: ticks before ``at`` are complete
                    k = at
                ticks = k + 1 if bad is not None else k
                if ticks < outcome.ticks or outcome.kind is None:
                    outcome.ticks, outcome.at, outcome.member = ticks, k, m
                    outcome.kind = "nonfinite" if bad is not None else "raised"
                    outcome.bad, outcome.exc, outcome.what = bad, stop, what
    return outcome


def _result(diagram, compiled, outcome: Outcome, buffers, seed, ensemble, duration, members, all_members, timing):
    """The RunResult of a run (raised inside a SimulationError when the run stopped early)."""
    ticks, n = outcome.ticks, len(members)
    keep = n
    if outcome.kind == "interrupted":          # members run one after another: those finished, else the first
        keep = max(outcome.members_done, 1)
    signals = {}
    for name, buf in zip(compiled.log_names, buffers):
        arr = buf[:keep, :ticks]
        if arr.ndim > 2:                                    # vectors: (members, components, time)
            arr = np.moveaxis(arr, 1, -1)
        signals[name] = arr[0] if n == 1 else arr          # a view: no copy
    run_members = members[:keep]
    info = {"diagram": diagram.title, "seed": seed, "ensemble": ensemble,
            "members": None if (all_members and keep == n) else run_members, "dt": diagram.dt,
            "duration": duration, "ticks": ticks, "n_members": len(run_members), "stopped": None,
            "stopped_member": None, "backend": timing["backend"], "backend_reason": timing["backend_reason"],
            "compile_s": getattr(outcome, "compile_s", 0.0),       # compiling (or loading the cache) the loop
            **({"loop_file": outcome.loop_file} if getattr(outcome, "loop_file", None) else {}),
            "timings": {"build_s": timing["t_built"] - timing["t_start"], "run_s": timing["t_done"] - timing["t_built"],
                        "us_per_tick": 1e6 * (timing["t_done"] - timing["t_built"]) / max(ticks, 1)}}
    config = None
    if diagram.source is not None:   # the configuration as run: rerunning it reproduces this run
        config = {**diagram.source, "seed": seed, "duration": duration, "ensemble": ensemble,
                  "members": info["members"]}
        if config["members"] is None:
            config.pop("members")
    result = RunResult(np.arange(ticks) * diagram.dt, signals, info, config=config)
    result.info["units"] = signal_units(diagram, list(signals), compiled.flat)    # plots, xarray attrs
    k = outcome.at
    if outcome.kind == "nonfinite":
        ref, value = _first_nonfinite(compiled, outcome.bad, [outcome.member])
        if n > 1:
            ref += f" (member {outcome.member})"
        msg = f"{ref} became {value} at t = {k * diagram.dt:.6g} s (tick {k}); the run stopped there"
        result.info["stopped"], result.info["stopped_member"] = msg, outcome.member
        raise SimulationError(msg, result=result)
    if outcome.kind == "interrupted":
        K = n_ticks(duration, diagram.dt)
        where = f" (member {members[outcome.members_done]})" if n > 1 else ""
        result.info["stopped"] = msg = f"interrupted at t = {k * diagram.dt:.6g} s (tick {k} of {K}){where}"
        raise RunInterrupted(msg, result=result)
    if outcome.kind == "raised":
        stop = outcome.exc
        where = f" (member {outcome.member})" if n > 1 else ""
        result.info["stopped_member"] = outcome.member
        result.info["stopped"] = msg = (f"{outcome.what or 'the step loop'} raised {type(stop).__name__}: "
                                        f"{_one_line(stop)} at t = {k * diagram.dt:.6g} s (tick {k}){where}")
        raise BlockFailure(msg, result=result) from stop
    return result


def _run_settings(diagram, ensemble, seed, members, duration):
    """Checked (ensemble, seed, duration, members, all_members) of a run."""
    if ensemble is None:   # members alone imply an ensemble large enough to hold them
        ensemble = max([diagram.ensemble] + [int(m) + 1 for m in members or ()])
    ensemble = int(ensemble)
    seed = diagram.seed if seed is None else int(seed)
    duration = diagram.duration if duration is None else float(duration)
    if not 1 <= ensemble <= MAX_ENSEMBLE:
        raise UserError(f"ensemble must be between 1 and {MAX_ENSEMBLE:,}, got {ensemble}")
    if not (duration > 0 and math.isfinite(duration)):
        raise UserError(f"duration must be a positive number of seconds, got {duration}")
    K = n_ticks(duration, diagram.dt)
    if K < 1:
        raise UserError(f"duration {duration} s is shorter than one step dt = {diagram.dt} s")
    if K > MAX_TICKS:
        raise UserError(f"duration {duration} s is {K:,} steps of dt = {diagram.dt} s (at most {MAX_TICKS:,})")
    if seed < 0:
        raise UserError(f"seed must be >= 0, got {seed}")
    all_members = members is None
    members = list(range(ensemble)) if all_members else [int(m) for m in members]
    if not members:
        raise UserError("members must name at least one ensemble member")
    bad = [m for m in members if not 0 <= m < ensemble]
    if bad:
        raise UserError(f"member {bad[0]} is outside the ensemble of {ensemble} (members are 0..{ensemble - 1}; "
                        f"set the ensemble size too)")
    return ensemble, seed, duration, members, all_members


def _log_buffers(compiled: "CompiledDiagram", K: int, n: int) -> list:
    buffers = []
    for name in compiled.log_names:
        block_path, _, port_name = compiled.resolve(name).rpartition(".")
        port = compiled.flat.blocks[block_path].outputs[port_name]
        buffers.append(np.zeros((n, K) + tuple(port.shape), dtype=port.dtype))
    return buffers


def _run_chunks(compiled, loop, K: int, states, held, bar, interrupted=None):
    """Run ticks 0..K-1 in chunks of about CHUNK_SECONDS: (ticks done, non-finite signals or None, stop or None).

    ``stop`` is the KeyboardInterrupt of a Ctrl-C (seen between chunks, through the ``interrupted`` flag) or the
    exception a block raised.
    """
    k, bad, stop, chunk = 0, None, None, 64
    try:
        while k < K and bad is None:
            t0 = time.perf_counter()
            k, bad = loop(k, min(K, k + chunk), compiled.dt, states, held)
            if bar:
                bar(k)
            if interrupted is not None and interrupted.is_set() and k < K and bad is None:
                stop = KeyboardInterrupt()
                break
            if time.perf_counter() - t0 < CHUNK_SECONDS / 2:
                chunk *= 2
    except KeyboardInterrupt as e:      # the second Ctrl-C, inside a chunk: stop where the last one ended
        stop = e
    except Exception as e:              # a block failed: reported with its path, tick and time
        stop = e
    return k, bad, stop


class _InterruptFlag:
    """While active (main thread only), the first Ctrl-C sets a flag instead of raising; a second one raises."""

    def __enter__(self):
        self.flag, self.previous = threading.Event(), None
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self.previous = signal.signal(signal.SIGINT, self._handle)
        return self.flag

    def _handle(self, signum, frame):
        self.flag.set()
        signal.signal(signal.SIGINT, self.previous)

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        return False


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else "(no message)"


def log_bytes_per_member(compiled: CompiledDiagram, K: int) -> int:
    """Bytes one member's logged signals take over ``K`` ticks (what the run holds in memory per member)."""
    total = 0
    for name in compiled.log_names:
        block_path, _, port_name = compiled.resolve(name).rpartition(".")
        port = compiled.flat.blocks[block_path].outputs[port_name]
        total += K * int(np.prod(port.shape, dtype=int)) * np.dtype(port.dtype).itemsize
    return total


def _check_log_memory(compiled: CompiledDiagram, K: int, n: int) -> None:
    total = n * log_bytes_per_member(compiled, K)
    if total > MAX_LOG_BYTES:
        raise UserError(f"logging {len(compiled.log_names)} signals over {K} ticks x {n} members needs "
                        f"{total / 2**30:.1f} GiB (limit {MAX_LOG_BYTES / 2**30:.0f} GiB): shorten duration, "
                        f"raise dt, log fewer signals or run fewer members")


def _any_nonfinite(values) -> bool:
    return not all(np.all(np.isfinite(v)) for v in values)


def _first_nonfinite(compiled: CompiledDiagram, values, members) -> tuple[str, str]:
    """The first non-finite float signal in evaluation order, with the first member that has it."""
    for (ref, block, port), v in zip(compiled.signals, values):
        if block.outputs[port].dtype is bool:
            continue
        a = np.asarray(v, dtype=float)
        if np.all(np.isfinite(a)):
            continue
        bad = a[~np.isfinite(a)].flat[0]
        where = ""
        if len(members) > 1 and a.ndim >= 1 and a.shape[0] == len(members):
            bad_rows = ~np.isfinite(a.reshape(len(members), -1)).all(axis=1)
            where = f" (member {members[int(np.argmax(bad_rows))]})"
        return ref + where, "NaN" if math.isnan(bad) else str(bad)
    return "a signal", "non-finite"


def _progress(total: int, label: str):
    """A tqdm progress bar on stderr: call with the tick count so far, then None to finish."""
    from tqdm import tqdm
    bar = tqdm(total=total, desc=label, unit="tick", unit_scale=True, leave=False)

    def update(k):
        if k is None:
            bar.close()
        else:
            bar.update(k - bar.n)
    return update
