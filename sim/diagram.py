"""Diagrams: blocks and the wires between them, built in Python or from YAML, checked at build time.

    d = Diagram("pid-step", dt=1e-3, duration=10.0)
    d.add("pid", PID(kp=2, ki=1, kd=0.05, N=100))
    d.add("plant", LTI(sys={"tf": [[1], [1, 2, 1]]}))
    d.connect("plant.y", "pid.y")
    d.connect("pid.u", "plant.u")

A diagram is itself a block: ``export_input``/``export_output`` give it ports, and ``parent.add("loop", d)`` uses
it as a subsystem, any number of times. Before a run the diagram is *flattened* (every subsystem replaced by its
blocks, named ``loop.pid``) and *checked*: every wire names a known block and port; every input is driven exactly
once or has a default; shapes and dtypes agree (a bool may drive a float input, not the reverse); and there is no
algebraic loop, i.e. no cycle through wires and same-tick feedthrough. A loop is reported as the whole cycle,
port by port: ``algebraic loop: sum.y -> gain.u -> gain.y -> sum.u2 -> sum.y``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

from .block import Block, Port
from .errors import DiagramError


@dataclass(frozen=True)
class Wire:
    src: str          # "block.port" (an output)
    dst: str          # "block.port" (an input)
    where: str = ""   # where it was declared (file:line), for messages


def split_ref(ref: str, where: str = "") -> tuple[str, str]:
    """``"a.b.y"`` -> ``("a.b", "y")``; the last dot separates the port."""
    if not isinstance(ref, str) or "." not in ref or ref.startswith(".") or ref.endswith("."):
        raise DiagramError(f"expected 'block.port', got {ref!r}", where or None)
    block, _, port = ref.rpartition(".")
    return block, port


def _suggest(word: str, options) -> str:
    near = difflib.get_close_matches(word, list(options), n=1)
    return f"; did you mean {near[0]!r}?" if near else ""


class Diagram(Block):
    """Blocks plus wires. Also a block itself (a subsystem) through its exported ports.

    name:     the diagram's title (``result.info["diagram"]``, the default folder of ``graspsim run``, messages).
    dt:       base step, s: the engine's tick; blocks run every ``period`` ticks of it.
    duration: simulated time of a run, s (``sim.run(d, duration=...)`` overrides it).
    seed:     seed of a run (``sim.run(d, seed=...)`` overrides it).
    ensemble: number of ensemble members a run simulates by default.
    log:      glob patterns of the signals a run records (``["plant.y", "hand.E*"]``); ``None`` (default) records
              every top-level signal and every subsystem output.

    The numbers are converted with ``float``/``int`` (a value that is not a number raises ``TypeError`` or
    ``ValueError``) and not checked here: :func:`sim.run` raises a :class:`~sim.errors.UserError` for a duration
    that is not positive or an ensemble out of range. Further attributes a caller may set: ``members`` (run only
    these ensemble members), ``checks`` (:class:`sim.checks.Check` entries, as the loader parses a file's
    ``checks:``), ``plot`` (scope -> logged signal names). Used as a subsystem (``parent.add("loop", d)``), only
    the diagram's blocks, wires and exported ports count, plus ``period``/``offset`` (inherited from
    :class:`~sim.block.Block`: ``d.period = 10`` runs its blocks every 10 base steps of the parent); its ``dt``,
    ``duration``, ``seed``, ``ensemble`` and ``log`` are not used (a run takes the top-level diagram's).
    """

    def __init__(self, name: str = "diagram", dt: float = 1e-3, duration: float = 1.0, seed: int = 0,
                 ensemble: int = 1, log: list[str] | None = None):
        self.title = name
        self.dt = float(dt)
        self.duration = float(duration)
        self.seed = int(seed)
        self.ensemble = int(ensemble)
        self.log = log
        self.members: list[int] | None = None   # run only these ensemble members (default: all)
        self.log_every = 1                      # kept and saved signals hold every log_every-th tick
        self.blocks: dict[str, Block] = {}
        self.wires: list[Wire] = []
        self.inputs: dict[str, Port] = {}
        self.outputs: dict[str, Port] = {}
        self.exported_inputs: dict[str, list[str]] = {}
        self.exported_outputs: dict[str, str] = {}
        self.where: dict[str, str] = {}        # block name -> file:line, for messages
        self.source: dict | None = None       # resolved configuration (set by the loader)
        self.checks: list = []                 # sim.checks.Check entries of the file's checks: section
        self.plot: dict[str, list[str]] = {}   # the file's plot: section, scope -> logged signal names

    # ------------------------------------------------------------------ building
    def add(self, name: str, block: Block, where: str = "") -> Block:
        """Add ``block`` under ``name``; its ports are then referred to as ``"name.port"``.

        name:  a Python identifier (letters, digits, ``_``), unique in this diagram; in a subsystem added as
               ``loop`` the block's signals are ``loop.<name>.<port>`` in the flat diagram and the results.
        block: a :class:`~sim.block.Block` instance (``PID(kp=2)``) or a :class:`Diagram` (a subsystem). The same
               object may be added under several names or to several diagrams: flattening copies it.
        where: where the block was declared (``"file.yaml:12:3"``), prefixed to the messages about it; the
               loader sets it, code usually leaves it empty.

        Returns ``block`` itself (so ``pid = d.add("pid", PID())`` keeps a handle on it).

        Raises :class:`~sim.errors.DiagramError` when ``name`` is not an identifier, is already used in this
        diagram, or ``block`` is not a Block. Nothing else is checked here: the ports are checked by
        :meth:`connect`'s wires when the diagram is flattened.
        """
        if not isinstance(name, str) or not name.isidentifier():
            raise DiagramError(f"block name must be an identifier (letters, digits, _), got {name!r}", where or None)
        if name in self.blocks:
            raise DiagramError(f"block {name!r} defined twice", where or None)
        if not isinstance(block, Block):
            raise DiagramError(f"{name}: expected a Block, got {type(block).__name__}", where or None)
        self.blocks[name] = block
        self.where[name] = where
        return block

    def connect(self, src: str, dst: str, where: str = "") -> None:
        """Wire output ``src`` to input ``dst``: from then on ``dst`` reads ``src``'s value at every tick.

        src:   ``"block.port"``, an output of a block added to this diagram (for a subsystem, one of its exported
               outputs: ``"loop.y"``; a subsystem's inner ports are not reachable from outside).
        dst:   ``"block.port"``, an input of a block added to this diagram (for a subsystem, an exported input).
        where: where the wire was declared (``"file.yaml:30:5"``), prefixed to the messages about it.

        Returns None. The wire is only recorded: it is checked when the diagram is flattened
        (:meth:`flatten`, which :func:`sim.run` and :func:`sim.engine.compile_diagram` call), and a block added
        after the wire is fine. :meth:`flatten` then raises :class:`~sim.errors.DiagramError` when a reference is
        not ``"block.port"``, names an unknown block or port (with the nearest name, and a note when an output is
        wired as an input or the reverse), when ``dst`` is driven twice, when the shapes differ, or when a float
        output drives a bool input.
        """
        self.wires.append(Wire(src, dst, where))

    def export_input(self, name: str, targets, where: str = "") -> None:
        """Give this diagram (as a subsystem) an input ``name`` that drives one inner input or several.

        name:    the input's name: a parent wires to ``"<subsystem>.<name>"``.
        targets: ``"block.port"`` of an input of a block of this diagram, or a list of them (all driven by the
                 same wire of the parent).
        where:   where the port was declared, prefixed to the messages about it.

        Returns None. The new input takes the shape and dtype of the first target, and its default when every
        target has one (an exported input without a default must be wired in the parent). Exporting a name again
        replaces the earlier export.

        Raises :class:`~sim.errors.DiagramError` at once when the list is empty, a target is not ``"block.port"``
        or names an unknown block or input (the block must be added first), or the targets differ in shape or
        dtype (one wire drives them all).
        """
        targets = [targets] if isinstance(targets, str) else list(targets)
        if not targets:
            raise DiagramError(f"exported input {name!r} drives no input: give one \"block.port\" or a non-empty "
                               f"list of them", where or None)
        ports = [self._port(t, "input", where) for t in targets]
        for t, p in zip(targets[1:], ports[1:]):
            if (p.shape, p.dtype) != (ports[0].shape, ports[0].dtype):
                raise DiagramError(f"exported input {name!r} drives inputs of different kinds: {targets[0]} is "
                                   f"{ports[0].describe()} but {t} is {p.describe()} (one wire carries one kind "
                                   f"of signal)", where or None)
        self.exported_inputs[name] = targets
        self.inputs[name] = Port(shape=ports[0].shape, dtype=ports[0].dtype,
                                 default=ports[0].default if all(p.default is not None for p in ports) else None)

    def export_output(self, name: str, source: str, where: str = "") -> None:
        """Give this diagram (as a subsystem) an output ``name``: the value of the inner output ``source``.

        name:   the output's name: a parent reads ``"<subsystem>.<name>"`` (wires, ``log``, results).
        source: ``"block.port"`` of an output of a block of this diagram (an inner subsystem's exported output
                too).
        where:  where the port was declared, prefixed to the messages about it.

        Returns None. The output takes the shape and dtype of ``source``; the results report its unit from the
        inner port. Exporting a name again replaces the earlier export.

        Raises :class:`~sim.errors.DiagramError` at once when ``source`` is not ``"block.port"`` or names an
        unknown block or output (the block must be added first).
        """
        port = self._port(source, "output", where)
        self.exported_outputs[name] = source
        self.outputs[name] = Port(shape=port.shape, dtype=port.dtype)

    def _port(self, ref: str, kind: str, where: str) -> Port:
        bname, pname = split_ref(ref, where)
        if bname not in self.blocks:
            raise DiagramError(f"unknown block {bname!r} in {ref!r}{_suggest(bname, self.blocks)}", where or None)
        ports = self.blocks[bname].inputs if kind == "input" else self.blocks[bname].outputs
        if pname not in ports:
            other = self.blocks[bname].outputs if kind == "input" else self.blocks[bname].inputs
            extra = f" ({pname!r} is an {'output' if kind == 'input' else 'input'})" if pname in other else ""
            known = ", ".join(ports) or "none"
            raise DiagramError(f"{type(self.blocks[bname]).__name__} block {bname!r} has no {kind} {pname!r}"
                               f"{extra}{_suggest(pname, ports)} ({kind}s: {known})", where or None)
        return ports[pname]

    # ------------------------------------------------------------------ flattening and checks
    def flatten(self) -> "FlatDiagram":
        """Every subsystem replaced by its blocks; all checks of the module docstring applied.

        Returns a new :class:`FlatDiagram` (this diagram and its blocks are not changed). Raises
        :class:`~sim.errors.DiagramError` for the first problem found: a block's ``period``/``offset`` out of
        range, a wire naming an unknown block or port, an input driven twice, a shape or dtype mismatch on a wire,
        an input neither wired nor with a default (named as the outermost subsystem input that feeds it), a
        diagram without blocks, or an algebraic loop (the whole cycle, port by port).

        The leaves of the flat diagram are shallow copies of the blocks added, with ``name`` set to their dotted
        path and ``period``/``offset`` to their effective sample time, so compiling (``configure``) never changes
        a block that was added: one block object can serve at two rates, in two diagrams, or in two runs at once.
        A subsystem with ``period`` P and ``offset`` O runs its blocks on a clock of P base steps starting at tick
        O: an inner block with period p and offset o runs every P*p base steps from tick O + P*o.
        """
        flat = FlatDiagram(self.title)
        self._flatten_into(flat, prefix="", period=1, offset=0)
        flat.check()
        return flat

    def _flatten_into(self, flat: "FlatDiagram", prefix: str, period: int, offset: int) -> None:
        for name, block in self.blocks.items():
            path = prefix + name
            _check_rate(path, block, self.where.get(name, ""))
            if isinstance(block, Diagram):
                block._flatten_into(flat, path + ".", period * block.period, offset + period * block.offset)
                for out, src in block.exported_outputs.items():
                    flat.aliases[f"{path}.{out}"] = flat.resolve_output(path + "." + src)
                for ein, targets in block.exported_inputs.items():
                    flat.exports[f"{path}.{ein}"] = [f"{path}.{t}" for t in targets]
            else:
                leaf = _shallow_copy(block)
                leaf.name = path
                leaf.period, leaf.offset = period * block.period, offset + period * block.offset
                flat.blocks[path] = leaf
                flat.where[path] = self.where.get(name, "")
        for w in self.wires:
            sp = self._port(w.src, "output", w.where)
            dp = self._port(w.dst, "input", w.where)
            src = flat.resolve_output(prefix + w.src)
            for dst in flat.resolve_inputs(prefix + w.dst):
                flat.add_wire(src, dst, w, sp, dp)


def _shallow_copy(block: Block) -> Block:
    """A new instance sharing the block's attributes (not ``copy.copy``: that goes through pickling hooks)."""
    leaf = object.__new__(type(block))
    leaf.__dict__.update(block.__dict__)
    return leaf


def _check_rate(path: str, block: Block, where: str) -> None:
    p, o = block.period, block.offset
    if isinstance(p, bool) or not isinstance(p, int) or p < 1 or isinstance(o, bool) or not isinstance(o, int) \
            or not 0 <= o < p:
        raise DiagramError(f"{path}: period must be an integer >= 1 and offset an integer with 0 <= offset < "
                           f"period, got period={p!r}, offset={o!r}", where or None)


class FlatDiagram:
    """A diagram with subsystems expanded: leaf blocks by dotted path, and leaf-to-leaf wires."""

    def __init__(self, title: str = ""):
        self.title = title
        self.blocks: dict[str, Block] = {}
        self.where: dict[str, str] = {}
        self.drivers: dict[str, str] = {}         # "blk.in" -> "blk.out" (leaf names)
        self.driver_where: dict[str, str] = {}
        self.aliases: dict[str, str] = {}         # exported subsystem output -> leaf output
        self.exports: dict[str, list[str]] = {}   # exported subsystem input -> inner refs (maybe nested)

    def resolve_output(self, ref: str) -> str:
        """The leaf output behind ``ref`` (a subsystem's exported output followed to its source); ``ref`` itself
        if it is not an exported output. Never raises."""
        while ref in self.aliases:
            ref = self.aliases[ref]
        return ref

    def exported_as(self, ref: str) -> str:
        """The outermost subsystem input that feeds the inner input ``ref`` (``ref`` itself if none does)."""
        for outer, targets in self.exports.items():
            if ref in targets:
                return self.exported_as(outer)
        return ref

    def resolve_inputs(self, ref: str) -> list[str]:
        """The leaf inputs ``ref`` drives (a subsystem's exported input expanded to every inner input, nested
        exports included); ``[ref]`` if it is not an exported input. Never raises."""
        if ref in self.exports:
            return [leaf for t in self.exports[ref] for leaf in self.resolve_inputs(t)]
        return [ref]

    def add_wire(self, src: str, dst: str, wire: Wire, sp: Port, dp: Port) -> None:
        """Record that leaf output ``src`` drives leaf input ``dst`` (used by :meth:`Diagram.flatten`).

        wire: the declared wire (for its refs and ``where`` in messages); sp, dp: the ports at its two ends as
        declared (for an exported input, the subsystem's port). Returns None; raises
        :class:`~sim.errors.DiagramError` when ``dst`` already has a driver, the shapes differ, or a float output
        would drive a bool input.
        """
        if dst in self.drivers:
            raise DiagramError(f"input {dst} is driven twice: by {self.drivers[dst]} and by {src}",
                               wire.where or None)
        if sp.shape != dp.shape:
            raise DiagramError(f"shape mismatch on {wire.src} -> {wire.dst}: output has shape {sp.shape}, "
                               f"input expects {dp.shape}", wire.where or None)
        if dp.dtype is bool and sp.dtype is not bool:
            raise DiagramError(f"dtype mismatch on {wire.src} -> {wire.dst}: a float output cannot drive a bool "
                               f"input", wire.where or None)
        self.drivers[dst] = src
        self.driver_where[dst] = wire.where

    def check(self) -> None:
        """Raise :class:`~sim.errors.DiagramError` when there are no blocks, an input is neither driven nor has a
        default, or there is an algebraic loop (:meth:`find_algebraic_loop`, shortened to one line when long).
        Returns None."""
        if not self.blocks:
            raise DiagramError("the diagram has no blocks")
        for path, block in self.blocks.items():
            for pname, port in block.inputs.items():
                ref = f"{path}.{pname}"
                if ref not in self.drivers and port.default is None:
                    outer = self.exported_as(ref)
                    if outer != ref:     # name the subsystem's input the user has to wire, not its inner port
                        raise DiagramError(f"input {outer} is not connected (it feeds {ref}, which has no "
                                           f"default; wire something to {outer})", self.where.get(path) or None)
                    raise DiagramError(f"input {ref} is not connected and has no default "
                                       f"(wire something to it)", self.where.get(path) or None)
        cycle = self.find_algebraic_loop()
        if cycle:
            if len(cycle) > 24:      # one line still: the start and the end of a long cycle
                cycle = cycle[:16] + [f"... ({len(cycle) - 21} more ports) ..."] + cycle[-5:]
            raise DiagramError("algebraic loop: " + " -> ".join(cycle))

    def find_algebraic_loop(self) -> list[str] | None:
        """A cycle of ports through wires and same-tick feedthrough, or None.

        Depth-first search with an explicit stack (a chain of 100,000 feedthrough blocks is a normal diagram, far
        deeper than Python's recursion limit).
        """
        succ: dict[str, list[str]] = {}
        for dst, src in self.drivers.items():
            succ.setdefault(src, []).append(dst)           # output -> input (wire)
        for path, block in self.blocks.items():
            for out in block.outputs:
                for inp in block.output_feedthrough(out):
                    succ.setdefault(f"{path}.{inp}", []).append(f"{path}.{out}")   # input -> output
        colour: dict[str, int] = {}        # 1: on the current path, 2: finished
        for root in sorted(succ):
            if root in colour:
                continue
            path, iters = [root], [iter(succ.get(root, ()))]
            colour[root] = 1
            while path:
                nxt = next(iters[-1], None)
                if nxt is None:
                    colour[path.pop()] = 2
                    iters.pop()
                elif colour.get(nxt) == 1:
                    return path[path.index(nxt):] + [nxt]
                elif nxt not in colour:
                    colour[nxt] = 1
                    path.append(nxt)
                    iters.append(iter(succ.get(nxt, ())))
        return None

    def schedule(self) -> list[str]:
        """Leaf blocks in an order where every block's feedthrough inputs are computed before it.

        Depth-first from each block in declaration order (so declaration order is kept where dependencies allow),
        with an explicit stack. Returns the leaf paths; raises :class:`~sim.errors.DiagramError` when a block whose
        outputs have different feedthrough sits inside a loop (it has to be split into two blocks).
        """
        deps: dict[str, list[str]] = {}
        for path, block in self.blocks.items():
            needed = {i for out in block.outputs for i in block.output_feedthrough(out)}
            srcs = {self.drivers[f"{path}.{i}"].rpartition(".")[0] for i in needed if f"{path}.{i}" in self.drivers}
            deps[path] = sorted(srcs)
        order, state = [], {}              # state: 1 visiting, 2 done
        for root in self.blocks:
            if root in state:
                continue
            stack, iters = [root], [iter(deps[root])]
            state[root] = 1
            while stack:
                q = next(iters[-1], None)
                if q is None:
                    p = stack.pop()
                    iters.pop()
                    state[p] = 2
                    order.append(p)
                elif state.get(q) == 1:
                    raise DiagramError(f"block {q} has outputs with different feedthrough inside a loop; "
                                       f"split it into two blocks")
                elif q not in state:
                    state[q] = 1
                    stack.append(q)
                    iters.append(iter(deps[q]))
        return order

    def signal_names(self) -> list[str]:
        """Every leaf output plus the exported outputs of subsystems, as 'block.port'."""
        names = [f"{p}.{o}" for p, b in self.blocks.items() for o in b.outputs]
        return names + list(self.aliases)
