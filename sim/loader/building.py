"""Validated file data -> :class:`sim.diagram.Diagram`: blocks from the registry, subsystems, wires, checks.

Bounds: a file instantiates at most ``MAX_BLOCKS`` leaf blocks (counted through subsystems before any is built,
so a file whose subsystems multiply is refused at once) and nests subsystems at most ``MAX_SUBSYSTEM_DEPTH`` deep.

Each leaf block is compiled (``configure``) once at load time, on a copy, at its sample time (dt times the periods
of the subsystem instances around it): a parameter that fails only there (a time of more samples than a run has
ticks, a system that does not discretize) is located at its key. An exception a block raises on a value its own
checks missed (an OverflowError, a MemoryError, an OSError on a file it names) becomes one located UserError
(``X raised OverflowError on these parameters: ...``), the original chained for ``--debug``.
"""

from __future__ import annotations

import difflib
import inspect
import math
import re
from pathlib import Path

from .. import registry
from ..block import Block
from ..diagram import Diagram, split_ref
from ..errors import UserError, did_you_mean
from .expressions import Usage, resolve_params, substitute
from .fileformat import (EMPTY_MEANS_NONE, EXTENSION_PREFIX, RESERVED_BLOCK_KEYS, UNSUBSTITUTED_SECTIONS,
                         validate_file, validate_subsystem)
from .includes import collect, extend
from .overrides import apply_overrides, apply_to_included, overridden_paths, split_overrides
from .usage import StaticUse, check_params
from .yamlsource import Source, located_os_errors, printable, refuse_control_characters

MAX_BLOCKS = 200_000
MAX_SUBSYSTEM_DEPTH = 32


def build(src: Source, overrides=None, base_dir: Path = Path(".")) -> Diagram:
    """Apply ``overrides`` to ``src``, substitute ``$names``, validate, and build and check the diagram.

    Every error is one line: control characters quoted from the file (a key holding a newline) are escaped."""
    try:
        return _build(src, overrides, base_dir)
    except UserError as e:
        if printable(e.message) == e.message and (e.where is None or printable(e.where) == e.where):
            raise
        err = type(e)(printable(e.message), None if e.where is None else printable(e.where))
        err.__dict__.update({k: v for k, v in e.__dict__.items() if k not in ("message", "where")})
        raise err from None


def _build(src: Source, overrides, base_dir: Path) -> Diagram:
    src = extend(src, base_dir)
    static = StaticUse(src.data)             # what the files as written use (before --set changes the data)
    own, of_libraries = split_overrides(src.data, overrides)
    data = apply_overrides(src.data, own)
    src.overridden += overridden_paths(own)
    data = {k: v for k, v in data.items() if not (v is None and k in EMPTY_MEANS_NONE)
            and not (isinstance(k, str) and k.startswith(EXTENSION_PREFIX))}
    raw_params = data.get("params", {})
    if not isinstance(raw_params, dict):
        raise UserError(f"params must be a mapping of names to values, got {raw_params!r}", src.where(("params",)))
    usage = Usage()
    names = resolve_params(raw_params, src, ("params",), usage=usage)
    # Substitute first, so that $names work in top-level fields too; subsystems substitute per instance.
    resolved = {k: (v if k in UNSUBSTITUTED_SECTIONS else substitute(v, names, src, (k,)))
                for k, v in data.items()}
    resolved["params"] = dict(names)
    spec = validate_file(resolved, src)
    _check_strings(spec, src)
    _check_run_settings(spec, src)
    d = Diagram(spec.name, dt=spec.dt, duration=spec.duration, seed=spec.seed, ensemble=spec.ensemble,
                log=spec.log)
    d.members = spec.members
    d.log_every = spec.log_every
    file_dir = base_dir          # include paths are relative to the file that names them
    with located_os_errors(f"folder {str(spec.base_dir)[:80]!r}", src.where(("base_dir",))):
        if spec.base_dir is not None:
            base_dir = base_dir / spec.base_dir
            if not base_dir.is_dir():
                raise UserError(f"no such folder {str(base_dir)!r}", src.where(("base_dir",)))
        # the saved configuration reads its files from the same folder, wherever it is saved
        resolved["base_dir"] = str(base_dir.resolve())
    included = collect(resolved.get("include"), src, file_dir, spec.subsystems)
    for name, inc in included.items():
        static.add_library(name, inc.raw)     # before --set changes the run's copy
    for name in apply_to_included(included, of_libraries):
        included[name].spec = validate_subsystem(included[name].raw, included[name].src, name)
    subsystems = {**{n: inc.spec for n, inc in included.items()}, **spec.subsystems}
    raw_subsystems = {**{n: inc.raw for n, inc in included.items()}, **resolved.get("subsystems", {})}
    ctx = _Context(src, subsystems, raw_subsystems, base_dir, {n: inc.src for n, inc in included.items()},
                   dt=spec.dt)
    ctx.check_size(resolved["blocks"], ("blocks",))
    ctx.fill(d, resolved["blocks"], resolved.get("wires", []), ("blocks",), ("wires",), names)
    defined = {**{n: inc.src for n, inc in included.items()}, **dict.fromkeys(spec.subsystems, src)}
    check_params(static, usage, src, resolved["params"], spec.documented,
                 overridden_paths(own) + overridden_paths(of_libraries), defined, raw_subsystems, ctx.instantiated)
    # the configuration as run stands alone: the included subsystems are written out, the include list dropped
    resolved.pop("include", None)
    if raw_subsystems:
        resolved["subsystems"] = raw_subsystems
    _note_substituted(resolved)
    d.source = resolved
    flat, logged = _check(d, src)
    _load_checks(d, flat, logged, resolved.get("checks"), src)
    d.plot = _load_plot(flat, logged, resolved.get("plot"), src)
    d.units = _load_units(flat, spec.units, src)
    return d


def _note_substituted(resolved: dict) -> None:
    """The saved configuration's params that nothing refers to any more (substituted into the blocks, or made
    unused by --set) are listed under ``documented`` (the file's or the subsystem's), so that rerunning it does not
    refuse them; ``--set`` of one of them is still refused on a rerun."""
    static = StaticUse(resolved)
    top = [k for k in static.unused_top() if k not in resolved.get("documented", [])]
    if top:
        resolved["documented"] = list(resolved.get("documented", [])) + top
    subsystems = resolved.get("subsystems") or {}
    for name in list(subsystems):
        raw = subsystems[name]
        more = [k for k in static.unused_in(name) if k not in (raw.get("documented") or [])]
        if more:
            subsystems[name] = {**raw, "documented": list(raw.get("documented") or []) + more}


def _check_strings(spec, src: Source) -> None:
    """The title and the folder: no control characters (a NUL cannot name a file or a compiled loop)."""
    refuse_control_characters(spec.name, "name", src.where(("name",)))
    refuse_control_characters(spec.base_dir, "base_dir", src.where(("base_dir",)))


def _check_run_settings(spec, src: Source) -> None:
    """The tick count and the members, located in the file (the engine checks them again for Python callers)."""
    from ..engine import MAX_TICKS, n_ticks
    if not math.isfinite(spec.duration / spec.dt):     # before n_ticks' int() of an infinite quotient (dt 1e-308)
        raise UserError(f"duration {spec.duration} s is more than {MAX_TICKS:,} steps of dt = {spec.dt} s",
                        src.where(("duration",)))
    K = n_ticks(spec.duration, spec.dt)
    if K < 1:
        raise UserError(f"duration {spec.duration} s is shorter than one step dt = {spec.dt} s",
                        src.where(("duration",)))
    if K > MAX_TICKS:
        raise UserError(f"duration {spec.duration} s is {K:,} steps of dt = {spec.dt} s (at most {MAX_TICKS:,})",
                        src.where(("duration",)))
    for i, m in enumerate(spec.members or ()):
        if m >= spec.ensemble:
            raise UserError(f"member {m} is outside the ensemble of {spec.ensemble} (members are "
                            f"0..{spec.ensemble - 1})", src.where(("members", i)))


def _check(d: Diagram, src: Source):
    """Flatten (wires, shapes, loops) and resolve the log patterns now, so a bad file fails at load time:
    (the flat diagram, the logged signal names)."""
    from ..engine import select_signals
    try:
        flat = d.flatten()
    except UserError as e:
        raise (e if e.where else e.at(src.path)) from None
    try:
        return flat, select_signals(flat, d.log)
    except UserError as e:
        raise e.at(src.where(("log",))) from None


def _load_checks(d: Diagram, flat, logged: list[str], raw, src: Source) -> None:
    """Parse ``checks:`` (sim.checks) and require every signal a check reads to be logged."""
    from ..checks import parse_checks, validate_signals
    d.checks = parse_checks(raw, src.where)
    if not d.checks:
        return

    def shape(name):
        block, _, port = flat.resolve_output(name).rpartition(".")
        b = flat.blocks.get(block)
        return None if b is None or port not in b.outputs else b.outputs[port].shape
    validate_signals(d.checks, logged, shape, src.where)


def _load_plot(flat, logged: list[str], raw, src: Source) -> dict[str, list[str]]:
    """``plot:`` -> scope -> the logged signal names it draws (its patterns matched against what ``log:`` keeps)."""
    if not raw:
        return {}
    from fnmatch import fnmatchcase
    scopes = {}
    for scope, patterns in raw.items():
        single = isinstance(patterns, str)
        if not single and not patterns:
            raise UserError("a scope lists at least one signal, e.g. [vf.Fd1, finger1.F_est]",
                            src.where(("plot", scope)))
        names: list[str] = []
        for i, pat in enumerate([patterns] if single else patterns):
            hits = [n for n in logged if fnmatchcase(n, pat)]
            if not hits:
                where = src.where(("plot", scope) if single else ("plot", scope, i))
                unlogged = [n for n in flat.signal_names() if fnmatchcase(n, pat)]
                if unlogged:
                    raise UserError(f"signal {unlogged[0]} is not logged (add it to log:)", where)
                raise UserError(f"{pat!r} matches no logged signal{did_you_mean(pat, logged, cutoff=0.5)}", where)
            names += [h for h in hits if h not in names]
        scopes[str(scope)] = names
    return scopes


#: the longest unit string of ``units:`` (a label, not a sentence)
MAX_UNIT_LENGTH = 40


def _load_units(flat, raw: dict, src: Source) -> dict[str, str]:
    """``units:`` -> signal name -> unit, for every signal of the diagram an entry matches (a name or a glob
    pattern, as in ``log:``; entries in order, a later one over an earlier). A pattern that matches no signal of
    the diagram is refused, with the nearest name; a signal not logged may be given a unit (it is then unused)."""
    if not raw:
        return {}
    from fnmatch import fnmatchcase
    names = flat.signal_names()
    units: dict[str, str] = {}
    for pat, unit in raw.items():
        where = src.where(("units", pat))
        refuse_control_characters(pat, "a signal name", where)
        refuse_control_characters(unit, "a unit", where)
        if len(unit) > MAX_UNIT_LENGTH:
            raise UserError(f"a unit is a short label such as 'm', 'N' or 'rad/s' (at most {MAX_UNIT_LENGTH} "
                            f"characters), got {unit[:60]!r}", where)
        hits = [n for n in names if fnmatchcase(n, pat)]
        if not hits:
            hint = (f" (units name whole signals: {pat.partition('[')[0]!r})" if "[" in pat and not
                    any(c in pat for c in "*?") else did_you_mean(pat, names, cutoff=0.5))
            raise UserError(f"{pat!r} matches no signal of the diagram{hint}", where)
        units.update(dict.fromkeys(hits, unit))
    return units


class _Context:
    """What building one file needs while it walks blocks and subsystem instances."""

    def __init__(self, src: Source, subsystems: dict, raw_subsystems: dict, base_dir: Path,
                 sources: dict | None = None, dt: float = 1e-3):
        self.src, self.subsystems, self.raw_subsystems, self.base_dir = src, subsystems, raw_subsystems, base_dir
        self.sources = sources or {}      # subsystem name -> the included file it is defined in
        self.dt = dt
        self.stack: list[str] = []
        self.periods: list[int] = []      # the periods of the subsystem instances being built
        self.path: list[str] = []         # ... and their names
        self.instantiated: dict[str, set] = {}   # subsystem name -> the parameters its instances give
        self.n_leaves = 0
        self._signatures: dict = {}
        self._leaves_of: dict[str, int] = {}

    def check_size(self, blocks: dict, kp: tuple) -> None:
        """Refuse, before building anything, a file whose subsystems expand to more than MAX_BLOCKS blocks."""
        total = sum(self.leaves(e.get("type") if isinstance(e, dict) else None, ()) for e in blocks.values())
        if total > MAX_BLOCKS:
            raise UserError(f"the diagram expands to {total:,} blocks through its subsystems (at most "
                            f"{MAX_BLOCKS:,})", self.src.where(kp))

    def leaves(self, type_name, visiting: tuple) -> int:
        """Leaf blocks one block of ``type_name`` expands to (types written as $references count as one)."""
        if not isinstance(type_name, str) or type_name not in self.raw_subsystems:
            return 1
        if type_name in visiting or len(visiting) > MAX_SUBSYSTEM_DEPTH:
            return 1          # reported with its location when it is built
        if type_name not in self._leaves_of:
            inner = self.raw_subsystems[type_name].get("blocks") or {}
            inner = inner if isinstance(inner, dict) else {}
            self._leaves_of[type_name] = sum(
                self.leaves(e.get("type") if isinstance(e, dict) else None, visiting + (type_name,))
                for e in inner.values())
        return self._leaves_of[type_name]

    def fill(self, d: Diagram, blocks: dict, wires: list, bpath: tuple, wpath: tuple, names: dict) -> None:
        for bname, entry in blocks.items():
            kp = bpath + (bname,)
            d.add(str(bname), self.make_block(str(bname), entry, kp, names), where=self.src.where(kp))
        for i, w in enumerate(wires):
            where = self.src.where(wpath + (i,))
            if not isinstance(w, str) or w.count("->") != 1:
                raise UserError(f"a wire is 'src.port -> dst.port', got {w!r}", where)
            a, b = (s.strip() for s in w.split("->"))
            for ref in (a, b):
                split_ref(ref, where)
            d.connect(a, b, where=where)

    def make_block(self, name: str, entry, kp: tuple, names: dict):
        where = self.src.where(kp)
        if not isinstance(entry, dict) or "type" not in entry:
            raise UserError("a block is a mapping with a 'type' (e.g. {type: PID, kp: 1.0})", where)
        type_name = entry["type"]
        if not isinstance(type_name, str):
            raise UserError(f"type must be a block type name, got {type_name!r}", self.src.where(kp + ("type",)))
        rates = {}
        for key in ("period", "offset"):
            if key in entry:
                v = entry[key]
                if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "period" else 0):
                    raise UserError(f"{key} must be an integer {'>= 1' if key == 'period' else '>= 0'} "
                                    f"(base steps), got {v!r}", self.src.where(kp + (key,)))
                rates[key] = v
        params = {k: v for k, v in entry.items() if k not in RESERVED_BLOCK_KEYS}
        if type_name in self.subsystems:
            self.periods.append(rates.get("period", 1))
            self.path.append(name)
            try:
                block = self.make_subsystem(type_name, params, kp, names)
            finally:
                self.periods.pop()
                self.path.pop()
        else:
            try:
                cls = registry.lookup(type_name)
            except UserError as e:
                err = e
                if self.subsystems:
                    near = difflib.get_close_matches(type_name, list(self.subsystems), n=1)
                    if near:
                        err = UserError(f"unknown block type {type_name!r}; did you mean subsystem {near[0]}?")
                raise err.at(self.src.where(kp + ("type",))) from None
            self.n_leaves += 1
            if self.n_leaves > MAX_BLOCKS:
                raise UserError(f"the diagram has more than {MAX_BLOCKS:,} blocks", where)
            block = self.construct(cls, params, kp)
        for key, v in rates.items():
            setattr(block, key, v)
        if block.offset >= block.period:
            raise UserError(f"offset must be < period, got offset {block.offset} >= period {block.period}",
                            self.src.where(kp + ("offset" if "offset" in entry else "period",)))
        if not isinstance(block, Diagram):
            self.try_configure(block, ".".join(self.path + [name]), params, kp)
        return block

    def signature(self, cls) -> tuple:
        """(keyword parameters, takes **kwargs) of a block class, looked up once per class and file."""
        if cls not in self._signatures:
            takes_any = any(p.kind == p.VAR_KEYWORD for p in inspect.signature(cls.__init__).parameters.values())
            self._signatures[cls] = (cls.parameters(), takes_any)
        return self._signatures[cls]

    def construct(self, cls, params: dict, kp: tuple):
        sig, takes_any = self.signature(cls)
        if not takes_any:
            for key in params:
                if key not in sig:
                    raise UserError(f"unknown parameter of {cls.type_name()}{did_you_mean(key, sig, 0.5)} "
                                    f"(parameters: {', '.join(sig) or 'none'})", self.src.where(kp + (key,)))
        missing = [k for k, p in sig.items() if p.default is inspect.Parameter.empty and k not in params]
        if missing:
            raise UserError(f"{cls.type_name()} needs parameter {missing[0]!r}", self.src.where(kp))
        for key in getattr(cls, "path_params", ()):
            if isinstance(params.get(key), str):
                refuse_control_characters(params[key], "a file path", self.src.where(kp + (key,)))
                p = Path(params[key])
                params[key] = str(p if p.is_absolute() else self.base_dir / p)
        try:
            return cls(**params)
        except UserError as e:
            raise self.locate(e, params, kp) from None
        except OSError as e:                  # a file a parameter names: a name too long, no permission ...
            raise self.locate(UserError(f"{cls.type_name()}: cannot read {e.filename or 'a file'}: "
                                        f"{e.strerror or e}"), params, kp) from e
        except (ArithmeticError, ValueError, TypeError, MemoryError) as e:   # a block's own check missed it
            raise self.locate(UserError(f"{cls.type_name()} raised {type(e).__name__} on these parameters: "
                                        f"{str(e) or 'not enough memory'}"), params, kp) from e

    def locate(self, e: UserError, params: dict, kp: tuple) -> UserError:
        """``e`` located at the parameter its message is about (named in it, or its value quoted in it), else at
        the block."""
        bad = next((k for k in params if re.search(rf"\b{re.escape(str(k))}\b", e.message)), None) or \
            next((k for k, v in params.items() if isinstance(v, str) and len(v) > 2 and v in e.message), None)
        path = (bad,) if bad is not None else ()
        value = params.get(bad)
        while isinstance(value, dict):      # a nested key named in the message: "object.radius = 1e+308"
            dotted = ".".join(map(str, path))
            sub = next((k for k in value if re.search(rf"\b{re.escape(f'{dotted}.{k}')}\b", e.message)), None)
            if sub is None:
                break
            path, value = path + (sub,), value[sub]
        return e.at(self.src.where(kp + path))

    def try_configure(self, block, path: str, params: dict, kp: tuple) -> None:
        """Compile a copy of a leaf block at its sample time now, so that a parameter that fails only there (a
        time beyond any run, a system that does not discretize) is located in the file, before any run. The block
        itself is left as added (the engine compiles its own copies; sim.diagram)."""
        if type(block).configure is Block.configure:
            return
        period = block.period
        for p in self.periods:
            period *= p
        probe = object.__new__(type(block))
        probe.__dict__.update(block.__dict__)
        probe.period, probe.name = period, path      # as the flat diagram's leaf is
        dt = self.dt * period
        try:
            probe.configure(dt)
        except UserError as e:
            raise self.locate(e, params, kp) from None
        except (ArithmeticError, ValueError, TypeError, MemoryError) as e:
            raise self.locate(UserError(f"{type(block).type_name()} raised {type(e).__name__} at the sample time "
                                        f"{dt:g} s: {str(e) or 'not enough memory'}"), params, kp) from e

    def make_subsystem(self, type_name: str, params: dict, kp: tuple, outer: dict) -> Diagram:
        if type_name in self.stack:
            raise UserError(f"subsystem {type_name} contains itself ({' -> '.join(self.stack + [type_name])})",
                            self.src.where(kp))
        if len(self.stack) >= MAX_SUBSYSTEM_DEPTH:
            raise UserError(f"subsystems nest more than {MAX_SUBSYSTEM_DEPTH} deep "
                            f"({' -> '.join(self.stack[:3])} -> ... -> {type_name})", self.src.where(kp))
        spec = self.subsystems[type_name]
        raw = self.raw_subsystems[type_name]
        self.instantiated.setdefault(type_name, set()).update(params)
        spath = ("subsystems", type_name)
        for key in params:
            if key not in spec.params:
                raise UserError(f"unknown parameter of subsystem {type_name}{did_you_mean(key, spec.params, 0.5)} "
                                f"(parameters: {', '.join(spec.params) or 'none'})", self.src.where(kp + (key,)))
        # inside the subsystem, errors are located in the file that defines it (an included library)
        outer_src, self.src = self.src, self.sources.get(type_name, self.src)
        try:
            return self._fill_subsystem(type_name, spec, raw, spath, params, outer)
        finally:
            self.src = outer_src

    def _fill_subsystem(self, type_name: str, spec, raw: dict, spath: tuple, params: dict, outer: dict) -> Diagram:
        names = resolve_params(spec.params, self.src, spath + ("params",), outer)
        names.update(params)
        # a value the instance gives is the instance's, not the default's (a --set of that default changes nothing)
        names.origins.update({k: ("instance", type_name, k) for k in params})
        blocks = substitute(raw.get("blocks", {}), names, self.src, spath + ("blocks",))
        sub = Diagram(type_name)
        self.stack.append(type_name)
        self.fill(sub, blocks, raw.get("wires", []), spath + ("blocks",), spath + ("wires",), names)
        self.stack.pop()
        for ein, targets in spec.inputs.items():
            try:
                sub.export_input(ein, targets)
            except UserError as e:
                raise e.at(self.src.where(spath + ("inputs", ein))) from None
        for eout, source in spec.outputs.items():
            try:
                sub.export_output(eout, source)
            except UserError as e:
                raise e.at(self.src.where(spath + ("outputs", eout))) from None
        return sub
