"""The compiled backend: a diagram's tick loop generated as Python source, compiled by numba, cached on disk.

The loop is the engine's tick semantics (``sim/engine.py``) over every member, as one function::

    for m in members:                       # one member at a time: its state rows stay in cache
        for k in range(k0, k1):
            t = k * dt
            y_b = output_kernel_b(t, x_b, p_b, inputs...)    # every due block, in schedule order
            log[m, k, col] = ...                             # the logged signals, one row per tick
            if any float signal is NaN/Inf: record (tick, signal, value) for m and stop member m
            update_kernel_b(t, x_b, p_b, inputs...)          # every due block with state

It calls the blocks' kernels, each compiled by numba (``sim/jit.py``) as its own function, so the loop itself
stays small however large the diagram. Numeric parameters are arguments (the blocks' ``params()``), so every
parameter value, sweep point, ensemble size and choice of logged signals reuses one compilation (which signals
are logged is a column index per signal, data too); only the structure (blocks, kernels, wires, rates) is in the
code.

Cache: the generated module is written to ``cache_dir()/loops/loop_<key>.py`` and compiled with numba's
``cache=True``, so a later process loads the machine code instead of compiling. ``<key>`` hashes the generated
source, the source text of every module that defines a kernel or a kernel helper, and the numba and Python
versions: an edited block or a changed structure compiles again; a changed parameter does not. The module file
is created once, atomically (written elsewhere, then hard-linked into place), so processes compiling the same
diagram at once never see a half-written file and never change one another's file under numba's feet.
"""

from __future__ import annotations

import glob
import hashlib
import importlib.util
import inspect
import os
import sys
import time

import numpy as np

from .block import KERNEL_FUNCTIONS
from .engine import Outcome, _InterruptFlag, _kernel_states, loop_title
from .errors import UserError
from .jit import cache_dir, jit_kernel, numba, numba_available

__all__ = ["why_not_compilable", "is_cached", "loop_source", "run_compiled", "structure_key", "CompileNotice"]

#: a call of the compiled loop returns to Python about this often (s): Ctrl-C and the progress bar act there
CALL_SECONDS = 0.25

_loaded: dict = {}        # structure key -> the loaded module (once per process)


def why_not_compilable(compiled) -> str:
    """Why this diagram cannot run compiled ('' when it can)."""
    if not numba_available():
        return "numba is not installed (pip install numba)"
    for path in compiled.order:
        block = compiled.flat.blocks[path]
        if not block.is_kernel_block():
            return (f"block {path} ({type(block).__name__}) is interpreted-only (it does not follow the compiled "
                    f"block contract of sim/block.py)")
    return ""


# ---------------------------------------------------------------------- code generation
class _Plan:
    """What the generated loop needs to know about each block, signal and log buffer."""

    def __init__(self, compiled):
        self.c = compiled
        self.blocks = [compiled.flat.blocks[p] for p in compiled.order]
        self.var = compiled.var                       # "block.port" -> s<i>
        self.index = {v: i for i, v in enumerate(compiled.var.values())}
        self.port_of = {compiled.var[ref]: block.outputs[port] for ref, block, port in compiled.signals}
        self.primary = list(compiled.primary)          # logged signal variables, each recorded once
        self.draw_blocks = [i for i, b in enumerate(self.blocks) if b.draws_per_tick]
        self.held = [compiled.var[f"{p}.{o}"] for p, b in zip(compiled.order, self.blocks) if b.period > 1
                     for o in b.outputs]
        self.constants: dict = {}
        # the log: one row of floats and one of bools per member and tick (columns in the order of the logged
        # signals), so a tick's writes are contiguous however many signals are logged
        self.columns: dict = {}                        # signal variable -> (is bool, first column, size)
        nf = nb = 0
        for v in self.primary:
            port = self.port_of[v]
            size = int(np.prod(port.shape, dtype=int)) if port.shape else 1
            if port.dtype is bool:
                self.columns[v] = (True, nb, size)
                nb += size
            else:
                self.columns[v] = (False, nf, size)
                nf += size
        self.n_float_columns, self.n_bool_columns = nf, nb


def _zero(port) -> str:
    if port.shape:
        return f"np.zeros({tuple(port.shape)!r}, {'np.bool_' if port.dtype is bool else 'np.float64'})"
    return "False" if port.dtype is bool else "0.0"


def _default(plan: _Plan, port) -> str:
    if port.shape:
        name = f"c{len(plan.constants)}"
        plan.constants[name] = np.ascontiguousarray(port.default, dtype=np.bool_ if port.dtype is bool else float)
        return name
    return repr(bool(port.default)) if port.dtype is bool else repr(float(port.default))


def loop_source(compiled) -> str:
    """The generated source of the compiled loop of ``compiled`` (a :class:`sim.engine.CompiledDiagram`)."""
    return _generate(_Plan(compiled))[0]


def _generate(plan: _Plan) -> tuple[str, dict]:
    c = plan.c
    nb = len(plan.blocks)
    args = ["m0", "m1", "k0", "k1", "dt"] + [f"X{i}" for i in range(nb)] + [f"P{i}" for i in range(nb)] \
        + [f"W{i}" for i in plan.draw_blocks] + ["LF", "LB", "COL"] \
        + [f"H{j}" for j in range(len(plan.held))] + ["status", "badval"]
    ind = " " * 12
    pre, outs, logs, guards, upds, hoisted = [], [], [], [], [], []
    for bi, (path, block) in enumerate(zip(c.order, plan.blocks)):
        head = ["t", f"x{bi}", f"P{bi}"] + ([f"w{bi}"] if block.draws_per_tick else [])
        ins = []
        for pname, port in block.inputs.items():
            src = c.flat.drivers.get(f"{path}.{pname}")
            ins.append(plan.var[src] if src is not None else _default(plan, port))
        call_args = ", ".join(head + ins)
        ys = [plan.var[f"{path}.{o}"] for o in block.outputs]
        due = None if block.period == 1 else f"k % {block.period} == {block.offset}"
        note = f"  # {path} ({type(block).__name__})"
        if block.draws_per_tick:
            pre.append(f"w{bi} = W{bi}[m - m0, k - k0]{note}")
        if ys and block.output_kernel is not None:
            lhs = ", ".join(ys) + ("," if len(ys) == 1 and len(block.outputs) > 1 else "")
            call = f"{lhs} = o{bi}({call_args}){note}"
            if block.constant_output and not block.inputs and block.is_stateless():
                hoisted.append(call.replace("(t,", "(0.0,"))
            elif due is None:
                outs.append(call)
            else:
                outs.append(f"if {due} or k == 0:\n{ind}    {call}")
        if block.update_kernel is not None:
            call = f"u{bi}({call_args}){note}"
            upds.append(call if due is None else f"if {due}:\n{ind}    {call}")
    # which signals are logged is data (COL: a signal's first column in its row, -1 if not logged), so any log
    # reuses the compilation
    for v, i in plan.index.items():
        port = plan.port_of[v]
        row = "LB" if port.dtype is bool else "LF"
        size = int(np.prod(port.shape, dtype=int)) if port.shape else 0
        target = f"{row}[m, k, COL[{i}]]" if not port.shape else f"{row}[m, k, COL[{i}]:COL[{i}] + {size}]"
        logs.append(f"if COL[{i}] >= 0:\n{ind}    {target} = {v}")
    for v, i in plan.index.items():
        port = plan.port_of[v]
        if port.dtype is bool:
            continue
        test = f"{v} - {v} != 0.0" if not port.shape else f"_nonfinite({v})"
        value = v if not port.shape else f"_first_nonfinite({v})"
        guards.append(f"if {test}:\n{ind}    status[m, 0] = k\n{ind}    status[m, 1] = {i}\n"
                      f"{ind}    badval[m] = {value}\n{ind}    break")
    inits = [f"{v} = {_zero(plan.port_of[v])}" for v in plan.index if v not in plan.held]
    held_in = [f"{v} = H{j}[m]" if not plan.port_of[v].shape else f"{v} = H{j}[m].copy()"
               for j, v in enumerate(plan.held)]
    held_out = [f"H{j}[m] = {v}" if not plan.port_of[v].shape else f"H{j}[m, :] = {v}"
                for j, v in enumerate(plan.held)]
    rows = [f"x{i} = X{i}[m]" for i in range(nb)]
    body = [
        "# Generated by sim/compiled.py from the diagram's structure only (no user text): the compiled loop.",
        "import numpy as np",
        "from numba import njit",
        "",
        "",
        "@njit(cache=True)",
        "def _nonfinite(v):",
        "    for e in v.flat:",
        "        if e - e != 0.0:",
        "            return True",
        "    return False",
        "",
        "",
        "@njit(cache=True)",
        "def _first_nonfinite(v):",
        "    for e in v.flat:",
        "        if e - e != 0.0:",
        "            return float(e)",
        "    return 0.0",
        "",
        "",
        "@njit(cache=True)",
        f"def run_loop({', '.join(args)}):",
        "    for m in range(m0, m1):",
        "        if status[m, 0] >= 0:",
        "            continue",
        *[f"        {line}" for line in rows + inits + held_in + hoisted],
        "        for k in range(k0, k1):",
        "            t = k * dt",
        *[f"{ind}{line}" for line in pre + outs + logs + guards + upds],
        *[f"        {line}" for line in held_out],
        "    return 0",
        "",
    ]
    return "\n".join(body), plan.constants


# ---------------------------------------------------------------------- the cache
def _kernel_functions(blocks) -> list:
    funcs = []
    for b in blocks:
        for f in (b.output_kernel, b.update_kernel):
            if f is not None and f not in funcs:
                funcs.append(f)
    return funcs


def _code_text(func) -> str:
    """The text a kernel's compiled code depends on: its module's source (constants and helpers included), or
    the source it was generated from."""
    generated = getattr(func, "__graspsim_source__", None)
    if generated is not None:
        return generated
    module = inspect.getmodule(func)
    try:
        return inspect.getsource(module) if module is not None else func.__code__.co_code.hex()
    except (OSError, TypeError):
        return func.__code__.co_code.hex()


def _dependencies(funcs: list) -> list:
    """The kernels and every kernel helper they reach (through the global names their code uses), in a fixed
    order: what the compiled code is made of."""
    helpers = set(map(id, KERNEL_FUNCTIONS))
    seen, order, todo = set(), [], list(funcs)
    while todo:
        f = todo.pop(0)
        if id(f) in seen:
            continue
        seen.add(id(f))
        order.append(f)
        code, glb = getattr(f, "__code__", None), getattr(f, "__globals__", {})
        if code is None:
            continue
        names = set(code.co_names)
        for const in code.co_consts:             # nested code (comprehensions) names globals too
            if hasattr(const, "co_names"):
                names.update(const.co_names)
        todo += [glb[n] for n in sorted(names) if n in glb and id(glb[n]) in helpers]
    return order


def structure_key(compiled) -> str:
    """The cache key of a diagram's compiled loop (see the module docstring); computed once per compiled diagram
    (auto's cache test and the load both ask for it)."""
    key = getattr(compiled, "_structure_key", None)
    if key is None:
        key = compiled._structure_key = _structure_key(compiled)
    return key


def _structure_key(compiled) -> str:
    plan = _Plan(compiled)
    source, _ = _generate(plan)
    h = hashlib.sha256(source.encode())
    funcs = _kernel_functions(plan.blocks)
    texts = {}
    for f in _dependencies(funcs):
        name = getattr(f, "__module__", "?")
        if hasattr(f, "__graspsim_source__"):      # generated: its own source, whatever module it names
            name += "." + f.__qualname__
        texts.setdefault(name, _code_text(f))
    for i, f in enumerate(funcs):
        h.update(f"\0kernel {i}: {f.__module__}.{f.__qualname__}".encode())
        if hasattr(f, "__graspsim_source__"):
            h.update(f.__graspsim_source__.encode())
    for name in sorted(texts):
        h.update(f"\0module {name}\0".encode() + texts[name].encode())
    h.update(f"\0numba {_numba_version()} python {sys.version}".encode())
    return h.hexdigest()[:24]


def _numba_version() -> str:
    try:
        from importlib.metadata import version
        return version("numba")
    except Exception:
        return "?"


def _loop_dir():
    return cache_dir() / "loops"


def is_cached(compiled) -> bool:
    """True if this diagram's loop was compiled and cached before (by any process)."""
    if why_not_compilable(compiled):
        return False
    return (_loop_dir() / f"loop_{structure_key(compiled)}.ok").exists()


def _write_once(path, text: str) -> None:
    """Create ``path`` with ``text`` unless it exists; atomic, and an existing file is never rewritten."""
    if path.exists():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    try:
        os.link(tmp, path)
    except FileExistsError:
        pass
    except OSError:                 # a file system without hard links
        if not path.exists():
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


class CompileNotice:
    """What the first compilation of a diagram says on a terminal (stderr), and how long it took."""

    def __init__(self, key: str, title: str, n_kernels: int, verbose: bool):
        self.key, self.title, self.n_kernels, self.verbose = key, loop_title(title), n_kernels, verbose
        self.seconds = None

    def start(self):
        if self.verbose:
            print(f"graspsim: compiling {self.title or 'the diagram'} ({self.n_kernels} block kernels) with numba; "
                  f"this takes about {max(5, 2 * self.n_kernels)} s once and is cached in {_loop_dir()}",
                  file=sys.stderr, flush=True)
        self.t0 = time.perf_counter()

    def done(self):
        self.seconds = time.perf_counter() - self.t0
        if self.verbose:
            print(f"graspsim: compiled in {self.seconds:.1f} s", file=sys.stderr, flush=True)


def _load(compiled, fresh: bool = False):
    """(module, key, was_cached): the loop module of this structure, its kernels bound, imported once per
    process (``fresh``: imported again, for a new dispatcher)."""
    key = structure_key(compiled)
    mod = None if fresh else _loaded.get(key)
    if mod is not None:
        return mod, key, True
    plan = _Plan(compiled)
    source, constants = _generate(plan)
    path = _loop_dir() / f"loop_{key}.py"
    _write_once(path, source)
    numba()                                             # sets NUMBA_CACHE_DIR before numba is imported
    name = f"graspsim_loop_{key}"           # the same name when imported afresh: numba's cache records it
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    # the kernels and constant arrays the loop calls are globals of the module, bound before the first call
    for i, b in enumerate(plan.blocks):
        if b.output_kernel is not None:
            setattr(mod, f"o{i}", jit_kernel(b.output_kernel))
        if b.update_kernel is not None:
            setattr(mod, f"u{i}", jit_kernel(b.update_kernel))
    for cname, value in constants.items():
        setattr(mod, cname, value)
    _loaded[key] = mod
    return mod, key, (_loop_dir() / f"loop_{key}.ok").exists()


# ---------------------------------------------------------------------- running
def run_compiled(compiled, K: int, seed: int, members: list, buffers: list, bar, verbose: bool | None = None):
    """Run every member through the compiled loop; on return ``buffers`` (a list with one entry per log name) holds
    each logged signal, an array of shape (n, K, ...) (a view of the log's rows). Returns an
    :class:`sim.engine.Outcome`; its kind is 'compiled-raised' when a
    kernel raised inside compiled code (the caller reruns interpreted to say where). Raises CompileFailure when
    the loop cannot be compiled (or loaded)."""
    mod, key, cached = _load(compiled)
    plan = _Plan(compiled)          # this run's blocks: the loaded module may have been built from other ones
    n = len(members)
    states, streams = _kernel_states(compiled, seed, members)
    X = [states[p] for p in compiled.order]
    P = [b.params() for b in plan.blocks]
    try:
        LF = np.zeros((n, K, max(plan.n_float_columns, 1)))
        LB = np.zeros((n, K, max(plan.n_bool_columns, 1)), dtype=bool)
    except MemoryError:
        raise UserError(f"not enough memory for {n} members over {K} ticks: run fewer members or a shorter "
                        f"duration") from None
    COL = np.full(len(plan.index), -1, dtype=np.int64)
    for v, (_, c, _) in plan.columns.items():
        COL[plan.index[v]] = c
    L = [LF, LB, COL]
    H = [np.zeros((n,) + tuple(plan.port_of[v].shape), dtype=bool if plan.port_of[v].dtype is bool else float)
         for v in plan.held]
    status = np.full((n, 2), -1, dtype=np.int64)
    badval = np.zeros(n)
    if verbose is None:
        verbose = sys.stderr.isatty()
    t_compile = time.perf_counter()
    notice = None
    if not cached:
        notice = CompileNotice(key, compiled.flat.title, len(_kernel_functions(plan.blocks)), verbose)
        notice.start()
    try:
        _compile_or_load(mod, compiled, plan, X, P, streams, L, H, status, badval)
    except _CacheUnreadable:          # a cache entry this numba cannot load: drop it, compile afresh, once
        _purge(key)
        mod, key, cached = _load(compiled, fresh=True)
        if notice is None:
            notice = CompileNotice(key, compiled.flat.title, len(_kernel_functions(plan.blocks)), verbose)
            notice.start()
        try:
            _compile_or_load(mod, compiled, plan, X, P, streams, L, H, status, badval)
        except _CacheUnreadable as e:
            raise CompileFailure(str(e)) from None
    compile_s = time.perf_counter() - t_compile         # compiling, or loading the cached machine code
    if notice is not None:
        notice.done()
        _write_once(_loop_dir() / f"loop_{key}.ok", f"{loop_title(compiled.flat.title)}\n")
    outcome = Outcome(K, time.perf_counter())
    group, ticks = 1, min(K, 4096)
    m, done = 0, 0
    with _InterruptFlag() as interrupted:
        while m < n:
            m1 = min(n, m + group)
            k = 0
            while k < K:
                k1 = min(K, k + ticks)
                W = [_draw(streams[compiled.order[i]], plan.blocks[i], m, m1, k1 - k) for i in plan.draw_blocks]
                t0 = time.perf_counter()
                try:
                    mod.run_loop(m, m1, k, k1, compiled.dt, *X, *P, *W, *L, *H, status, badval)
                except KeyboardInterrupt:
                    raise
                except Exception as exc:       # a kernel raised: the caller reruns interpreted to locate it
                    outcome.kind, outcome.exc = "compiled-raised", exc
                    return outcome
                elapsed = time.perf_counter() - t0
                k = k1
                if bar:
                    bar(done + (m1 - m) * k)
                if interrupted.is_set() and (k < K or m1 < n):
                    outcome.kind, outcome.members_done = "interrupted", m if k < K else m1
                    outcome.at = k
                    if outcome.members_done == 0:
                        outcome.ticks = k
                    break
                if elapsed < CALL_SECONDS / 2:
                    if k < K:
                        ticks *= 2
                    else:
                        group *= 2
            if outcome.kind == "interrupted":
                break
            done += (m1 - m) * K
            m = m1
    # each logged signal is a view of its columns (a signal logged under two names: the same view twice)
    for v, names in compiled.log_names_of.items():
        is_bool, c, size = plan.columns[v]
        rows = LB if is_bool else LF
        view = rows[:, :, c] if not plan.port_of[v].shape else \
            rows[:, :, c:c + size].reshape((n, K) + tuple(plan.port_of[v].shape))
        for i in names:
            buffers[i] = view
    stopped = np.nonzero(status[:, 0] >= 0)[0]
    if len(stopped) and outcome.kind != "interrupted":
        order = sorted(stopped, key=lambda i: (status[i, 0], status[i, 1], i))
        i = order[0]
        k, sig = int(status[i, 0]), int(status[i, 1])
        outcome.kind, outcome.at, outcome.member = "nonfinite", k, members[i]
        outcome.ticks = k + 1
        bad = [0.0] * len(plan.index)
        bad[sig] = float(badval[i])
        outcome.bad = tuple(bad)
    outcome.compile_s = compile_s
    outcome.loop_file = str(_loop_dir() / f"loop_{key}.py")
    return outcome


class CompileFailure(Exception):
    """numba could not compile the diagram (a kernel outside the compiled subset); the message names the block."""


def _compile_failure(plan: _Plan, compiled, exc) -> str:
    """One line: which block's kernel numba refused, and numba's first line about it."""
    text = str(exc)
    first = next((line.strip() for line in text.splitlines() if line.strip()), type(exc).__name__)
    for i, (path, block) in enumerate(zip(compiled.order, plan.blocks)):
        for f in (block.output_kernel, block.update_kernel):
            if f is not None and f.__name__ in text:
                return (f"block {path} ({type(block).__name__}) could not be compiled by numba: {first} "
                        f"(its kernel {f.__name__}); it runs interpreted")
    return f"the diagram could not be compiled by numba: {first}; it runs interpreted"


def _compile_or_load(mod, compiled, plan, X, P, streams, L, H, status, badval) -> None:
    """Compile the loop for these argument types, or load it from the cache: a call over no members, so no
    kernel runs and whatever goes wrong here is the compilation's (CompileFailure), never a block's."""
    W = [_draw(streams[compiled.order[i]], plan.blocks[i], 0, 0, 1) for i in plan.draw_blocks]
    try:
        mod.run_loop(0, 0, 0, 0, compiled.dt, *X, *P, *W, *L, *H, status, badval)
    except KeyboardInterrupt:
        raise
    except Exception as exc:
        if _is_typing_error(exc):
            raise CompileFailure(_compile_failure(plan, compiled, exc)) from None
        raise _CacheUnreadable(f"the compiled loop could not be compiled or loaded from the cache "
                               f"({type(exc).__name__}: {_one_line(exc)}); 'graspsim cache clear' empties the "
                               f"cache") from None


class _CacheUnreadable(Exception):
    """The loop's dispatcher failed before running anything, for another reason than numba's typing."""


def _one_line(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else "(no message)"


def _purge(key: str) -> None:
    """Remove numba's cache files of one loop (index and data), so the next dispatcher compiles afresh."""
    root = numba().config.CACHE_DIR or str(cache_dir() / "numba")
    for f in glob.glob(os.path.join(root, "**", f"loop_{key}.*"), recursive=True):
        try:
            os.unlink(f)
        except OSError:
            pass


def _is_typing_error(exc) -> bool:
    """True for numba's compile-time errors (a kernel outside the compiled subset): those are not the block
    failing at run time, and must be reported as such."""
    try:
        from numba.core.errors import NumbaError
    except ImportError:
        return False
    return isinstance(exc, NumbaError)


def _draw(streams: list, block, m0: int, m1: int, ticks: int) -> np.ndarray:
    """Per-tick draws of members m0..m1-1 (indices into the run's members) for ``ticks`` ticks, each from the
    member's own generator (``streams``, one per member) in tick order: shape (m1 - m0, ticks, draws_per_tick)."""
    out = np.empty((m1 - m0, ticks, block.draws_per_tick))
    normal = block.draw_kind == "normal"
    for j, g in enumerate(streams[m0:m1]):
        out[j] = g.standard_normal((ticks, block.draws_per_tick)) if normal else g.random((ticks,
                                                                                             block.draws_per_tick))
    return out
