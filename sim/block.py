"""The block contract.

A block is a *description*: its ports, its parameters and pure functions of (time, state, parameters, inputs).
Its state lives outside it, in arrays the engine owns, so one block object can run any number of times, in
ensembles, or be linearized around any state (the System/Context split of Drake). The engine (``sim/engine.py``)
states the tick semantics exactly; this module states how a block is written.

Writing a block (the compiled contract)
---------------------------------------
Every block of this project is written **once**, as scalar code over *one* ensemble member, in the subset of
Python that numba compiles. The same two functions serve a single run, every member of an ensemble, the
interpreted backend (plain CPython) and the compiled one (numba), so the backends agree bit for bit::

    X_INT, X_PREV = 0, 1                       # named state slots: module-level int constants

    def _accumulate_output(t, x, p, u):        # -> outputs: one value, or a tuple in the order of ``outputs``
        return x[X_INT] + p.gain * u

    def _accumulate_update(t, x, p, u):        # writes x+ into x in place; returns nothing
        x[X_PREV] = x[X_INT]
        x[X_INT] = x[X_INT] + p.gain * u

    AccumulatorParams = collections.namedtuple("AccumulatorParams", "gain")

    class Accumulator(Block):
        inputs = {"u": Port()}
        outputs = {"y": Port(feedthrough=("u",))}
        state_names = ("integral", "previous")  # one float64 slot per name, per member
        output_kernel = staticmethod(_accumulate_output)
        update_kernel = staticmethod(_accumulate_update)

        def __init__(self, gain=1.0):
            self.gain = check_finite(self, "gain", gain)

        def params(self):                      # numeric data for the kernels, after configure(dt)
            return AccumulatorParams(gain=self.gain)

The rules:

- **Kernels** are plain module-level functions ``output_kernel(t, x, p, *inputs)`` and ``update_kernel(t, x, p,
  *inputs)`` (a stateless block has no update kernel). ``t`` is the time in seconds (float), ``x`` one member's
  state, ``p`` what ``params()`` returned, inputs positionally in the order of ``inputs``. Scalar ports carry a
  float or a bool, vector ports a 1-D float64 (or bool) numpy array. A vector output is a new array (never ``x``
  or an input). Inputs and ``p`` are read-only.
- **State** is one float64 vector per member whose slots ``state_names`` names (set it in the constructor when
  the layout depends on parameters). Counters, flags and phases are stored as floats (exact up to 2**53). In the
  interpreted backend ``x`` is a Python list of floats (fast scalar access), in the compiled one a row of a numpy
  array: index it one slot at a time (``x[I]``) or copy a range out (``np.copy(x[a:b])``), never call array
  methods on ``x`` itself.
- **init(n, rng)** returns the initial state of ``n`` members, a float64 array of shape (n, len(state_names))
  (default: zeros). ``rng`` is a :class:`MemberStreams`; draws made here (an object's random pose, a random lock
  position) are per member, so row k depends only on member k.
- **params()** returns a ``collections.namedtuple`` of floats, ints, bools and contiguous numpy arrays: the
  numbers the kernels use. Parameters are *data*: a changed value reuses the compiled code, so give every field a
  fixed type (``float(v)``, not ``v``). Options that change behaviour are encoded as numbers (``p.mode == 1``) and
  branched on at run time, or select a different kernel function (instance attributes ``output_kernel`` /
  ``update_kernel``): a different function is a different structure and compiles once more.
- **update after output.** At every tick where a block is due the engine calls ``output_kernel`` and then, after
  every other output of the tick, ``update_kernel`` with the same ``x`` and inputs. So ``output_kernel`` may
  write intermediate results into scratch slots of ``x`` for ``update_kernel`` to reuse (the PID does), provided
  the outputs depend only on the state proper.
- **Helpers** a kernel calls are module-level functions decorated with :func:`kernel_function` (plain Python in
  the interpreted backend, compiled alongside the kernel in the compiled one). No objects, ``None``, dicts,
  lists of mixed types, closures or exceptions with formatted messages inside kernels; ``math`` functions and
  numpy on arrays are fine. A kernel may raise with a constant message (``raise ValueError("...")``).
- **Per-tick randomness**: a block that needs fresh random numbers every tick sets ``draws_per_tick`` (and
  ``draw_kind``, 'normal' for N(0, 1) or 'uniform' for U[0, 1)); its kernels then take ``w``, a float64 array of
  that tick's draws, as the argument after ``p``: ``output_kernel(t, x, p, w, *inputs)``. Row k of member m comes
  from member m's own stream, in tick order, whatever the backend and the chunking.
- ``configure(dt)`` is called once before ``params()``, with the block's own sample time in seconds (``period``
  base steps); a block computes constants that depend on it there (a discretized LTI, ``Ki*Ts``).

Parameters are the constructor's keyword arguments. They are validated there with messages that name the block
type and the parameter (``PID: kp must be finite, got nan``), through :func:`check_finite` and friends. The class
docstring documents them numpy-style (``name : type`` then an indented description, with units); ``graspsim
blocks`` prints that documentation and ``graspsim schema`` derives the JSON Schema from the signature.

Interpreted-only blocks (plugins)
---------------------------------
A block that sets no ``state_names`` follows the older, interpreted-only contract: ``init(n, rng)`` returns any
Python object, ``output(t, x, *inputs)`` returns the outputs, ``update(t, x, *inputs)`` returns x+ (it may mutate
``x``). The engine always runs such a block one member at a time (n = 1: floats and bools on scalar ports), and a
diagram that holds one runs on the interpreted backend; the run says so (``info["backend_reason"]``). A block
that does not override ``update`` is stateless and its update is never called.
"""

from __future__ import annotations

import inspect
import math
import zlib
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import ParameterError

__all__ = [
    "Port", "Block", "MemberStreams", "check_finite", "check_positive", "check_nonnegative", "check_int",
    "check_choice", "check_vector", "samples", "is_scalar_mode", "kernel_function", "KERNEL_FUNCTIONS",
    "MAX_INPUTS", "MAX_BUFFER", "check_operators",
]

#: the most data inputs a block with a variable number of them takes (Sum, PhaseSelect, MinMax, Product): a count
#: from a file (``signs: 1e8``) is refused before its ports are made, not after memory runs out
MAX_INPUTS = 10_000
#: the most samples one parameter of a block keeps in its state (a delay line, an averaging window, a guard): a
#: million float64 slots, 8 MB per ensemble member; a count from a file (``N: 1e8``) is refused before the state
#: layout is made, not after tens of gigabytes are allocated
MAX_BUFFER = 1_000_000


@dataclass(frozen=True)
class Port:
    """A named input or output.

    shape:       () for a scalar signal, (k,) for a vector.
    dtype:       float or bool.
    feedthrough: for outputs only, the names of the inputs this output reads at the same tick; ``None`` means all
                 of them (the conservative default, as in Drake). Algebraic loops are found from these.
    default:     for inputs only, the value used when the input is left unconnected (``None``: it must be wired).
    unit, doc:   documentation shown by ``graspsim blocks``.
    """

    shape: tuple = ()
    dtype: type = float
    feedthrough: tuple | None = None
    default: Any = None
    unit: str = ""
    doc: str = ""

    def describe(self) -> str:
        kind = "bool" if self.dtype is bool else "float"
        shape = "" if self.shape == () else f"[{','.join(str(s) for s in self.shape)}]"
        return f"{kind}{shape}" + (f" {self.unit}" if self.unit else "")


class Block:
    """Base class of every block. See the module docstring for the contract."""

    inputs: dict = {}
    outputs: dict = {}
    period: int = 1          # sample time in base steps of the diagram
    offset: int = 0          # first tick (in base steps) at which the block runs; 0 <= offset < period
    #: constructor parameters that are file paths: the loader resolves relative ones against the diagram's folder
    path_params: tuple = ()
    #: True if the outputs never change (no inputs, no state, independent of t): the engine computes them once
    constant_output: bool = False

    #: set by the diagram when the block is added; used in error messages and to key random streams
    name: str = ""

    # ------------------------------------------------------------------ the compiled contract
    #: names of one member's float64 state slots; ``None`` marks an interpreted-only block (older contract)
    state_names: tuple | None = None
    #: ``output_kernel(t, x, p, [w,] *inputs) -> outputs`` (a plain function; see the module docstring)
    output_kernel = None
    #: ``update_kernel(t, x, p, [w,] *inputs) -> None``, writing x+ into x; ``None``: stateless
    update_kernel = None
    #: random numbers the kernels need per tick (passed as ``w``); 0 for none
    draws_per_tick: int = 0
    #: 'normal' (standard normal) or 'uniform' (on [0, 1)): the distribution of ``w``
    draw_kind: str = "normal"

    # ------------------------------------------------------------------ the contract
    def configure(self, dt: float) -> None:
        """Called once at compile time with this block's sample time in seconds."""

    def init(self, n: int, rng: "MemberStreams"):
        """State for ``n`` ensemble members: a float64 array (n, len(state_names)) of zeros for a kernel block,
        ``None`` for an interpreted-only one."""
        if self.state_names is None:
            return None
        return np.zeros((n, len(self.state_names)))

    def params(self) -> tuple:
        """The kernels' numeric data (a namedtuple; see the module docstring). Called after ``configure``."""
        return ()

    def draw_generators(self, rng: "MemberStreams") -> list:
        """The generators of the per-tick draws ``w``, one per member (default: the members' streams, the same
        ones ``init`` drew from). A block that keeps its per-tick noise on a stream of its own returns it here.
        The engine calls this once per run, after ``init``."""
        return rng.generators

    def output(self, t, x, *u):
        raise NotImplementedError(f"{type(self).__name__} does not define output()")

    def update(self, t, x, *u):
        return x

    # ------------------------------------------------------------------ helpers for the engine and tools
    @classmethod
    def type_name(cls) -> str:
        return cls.__name__

    def is_kernel_block(self) -> bool:
        """True for a block written to the compiled contract (kernels over one member's state)."""
        return self.state_names is not None

    def is_stateless(self) -> bool:
        if self.is_kernel_block():
            return self.update_kernel is None
        return type(self).update is Block.update

    def kernel_signature_extra(self) -> int:
        """How many arguments a kernel takes before the inputs: t, x, p, and w when the block draws per tick."""
        return 4 if self.draws_per_tick else 3

    def output_feedthrough(self, out: str) -> tuple:
        ft = self.outputs[out].feedthrough
        return tuple(self.inputs) if ft is None else tuple(ft)

    def kernels(self, n: int = 1):
        """(output, update) callables of one member, in the older form ``output(t, x, *u)``, ``update(t, x, *u)
        -> x+``, for tools that drive one block by hand (linearization, tests). A kernel block's are its kernels
        with ``params()`` bound (call ``configure`` first); its state is one row, as a list: ``init(1, rng)[0]
        .tolist()``. ``n`` is accepted for compatibility; a block always sees one member."""
        if not self.is_kernel_block():
            out, upd = self.output, (None if self.is_stateless() else self.update)
            return getattr(self, "scalar_output", out), (None if upd is None else getattr(self, "scalar_update", upd))
        p, fo, fu = self.params(), self.output_kernel, self.update_kernel

        def output(t, x, *u):
            return fo(t, x, p, *u)

        def update(t, x, *u):
            fu(t, x, p, *u)
            return x
        return (output if fo is not None else None), (update if fu is not None else None)

    def error(self, message: str) -> ParameterError:
        """A ParameterError prefixed with this block's type, for use in constructors."""
        return ParameterError(f"{type(self).__name__}: {message}")

    @classmethod
    def parameters(cls) -> dict[str, inspect.Parameter]:
        """The constructor's keyword parameters, by name."""
        sig = inspect.signature(cls.__init__)
        return {k: p for k, p in sig.parameters.items()
                if k != "self" and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}

    @classmethod
    def parameter_docs(cls) -> dict[str, str]:
        """Parameter descriptions parsed from the numpy-style ``Parameters`` section of the class docstring."""
        return _parse_param_docs(inspect.getdoc(cls) or "")

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name or '(unnamed)'}>"


#: helpers registered by :func:`kernel_function`, compiled by the compiled backend before the kernels
KERNEL_FUNCTIONS: list = []


def kernel_function(func):
    """Mark a module-level helper that block kernels call. It stays the plain Python function (no cost in the
    interpreted backend); the compiled backend registers it with numba (``register_jitable``) before compiling."""
    KERNEL_FUNCTIONS.append(func)
    return func


def _parse_param_docs(doc: str) -> dict[str, str]:
    """``{name: "type — description"}`` from a numpy-style ``Parameters`` section."""
    lines = doc.splitlines()
    out: dict[str, list[str]] = {}
    inside, current = False, None
    for i, line in enumerate(lines):
        nxt = lines[i + 1].strip() if i + 1 < len(lines) else ""
        is_header = bool(line.strip()) and nxt and set(nxt) <= set("-=")
        if is_header:
            inside = line.strip() == "Parameters"
            current = None
            continue
        if not inside or set(line.strip()) <= set("-="):
            continue
        if line.strip() and not line.startswith((" ", "\t")):
            name, _, kind = line.partition(" : ")
            current = name.strip()
            out[current] = [kind.strip() + " —"] if kind.strip() else []
        elif current and line.strip():
            out[current].append(line.strip())
    return {k: " ".join(v).rstrip(" —") for k, v in out.items()}


def is_scalar_mode(x) -> bool:
    """True if ``x`` is a Python/numpy scalar (single-run signal), False for an ensemble array."""
    return not isinstance(x, np.ndarray) or x.ndim == 0


# ---------------------------------------------------------------------- randomness
class MemberStreams:
    """Independent random streams, one per ensemble member, for one block.

    Member ``k`` of block ``name`` under ``seed`` always gets the same stream, whatever the ensemble size, so an
    ensemble member is bit-identical to that member run alone (``sim.run(d, members=[k])``). Streams come from
    ``numpy.random.SeedSequence(seed, spawn_key=(crc32(name), k))``.

    Draws return arrays with a leading member axis: ``normal(scale=0.1)`` has shape (n,), ``normal(size=3)``
    shape (n, 3). ``noise_source`` gives per-tick white noise drawn in chunks (a 1 kHz loop must not call
    1000 generators every tick).
    """

    def __init__(self, seed: int, name: str, members: Sequence[int]):
        self.seed = int(seed)
        self.name = name
        self.members = list(members)
        self._generators = None

    @property
    def generators(self) -> list:
        """One ``numpy.random.Generator`` per member (made on first use: most blocks draw nothing)."""
        if self._generators is None:
            key = zlib.crc32(self.name.encode())
            self._generators = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed,
                                                                                             spawn_key=(key, m))))
                                for m in self.members]
        return self._generators

    @property
    def n(self) -> int:
        return len(self.members)

    def _stack(self, draw) -> np.ndarray:
        return np.stack([draw(g) for g in self.generators])

    def normal(self, loc=0.0, scale=1.0, size=()) -> np.ndarray:
        return self._stack(lambda g: g.normal(loc, scale, size))

    def uniform(self, low=0.0, high=1.0, size=()) -> np.ndarray:
        return self._stack(lambda g: g.uniform(low, high, size))

    def noise_source(self, scale=1.0, chunk=1024) -> "ChunkedNormal":
        return ChunkedNormal(self.generators, scale, chunk)


class ChunkedNormal:
    """Per-tick N(0, scale^2) noise for every member, drawn ``chunk`` ticks at a time from each member's stream.

    ``next()`` returns an array of shape (n,). Each member's sequence of values does not depend on n.
    """

    def __init__(self, generators, scale, chunk):
        self.generators = generators
        self.scale = float(scale)
        self.chunk = int(chunk)
        self.i = self.chunk
        self.buf = None

    def next(self) -> np.ndarray:
        if self.i >= self.chunk:
            self.buf = np.stack([g.standard_normal(self.chunk) for g in self.generators], axis=1) * self.scale
            self.i = 0
        v = self.buf[self.i]
        self.i += 1
        return v


# ---------------------------------------------------------------------- parameter validation
def _name(block) -> str:
    return block if isinstance(block, str) else type(block).__name__


def check_finite(block, pname: str, value, allow_inf=False) -> float:
    """A real number (finite unless ``allow_inf``); returns it as float."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{_name(block)}: {pname} must be a number, got {value!r}")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ParameterError(f"{_name(block)}: {pname} must be finite, got {v}")
    return v


def check_positive(block, pname: str, value, allow_inf=False) -> float:
    v = check_finite(block, pname, value, allow_inf)
    if not v > 0:
        raise ParameterError(f"{_name(block)}: {pname} must be > 0, got {v}")
    return v


def check_nonnegative(block, pname: str, value, allow_inf=False) -> float:
    v = check_finite(block, pname, value, allow_inf)
    if v < 0:
        raise ParameterError(f"{_name(block)}: {pname} must be >= 0, got {v}")
    return v


def check_int(block, pname: str, value, minimum=None, maximum=None, unit: str = "") -> int:
    """An integer (an integral float such as ``1e3`` from a file too) in ``minimum`` .. ``maximum`` (each
    optional); ``unit`` names what is counted in the message of a too-large value (``"inputs"``)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) and not (
            isinstance(value, float) and value.is_integer()):
        raise ParameterError(f"{_name(block)}: {pname} must be an integer, got {value!r:.40}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ParameterError(f"{_name(block)}: {pname} must be >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        what = f" {unit}" if unit else ""
        raise ParameterError(f"{_name(block)}: {pname} must be at most {maximum:,}{what}, got {value!r:.40}")
    return v


def check_operators(block, pname: str, value, symbols: str) -> str:
    """A per-input operator string (Sum's ``signs`` of '+'/'-', Product's ``ops`` of '*'/'/'): one symbol of
    ``symbols`` per input, at most ``MAX_INPUTS``; an integer n means n times the first symbol."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = symbols[0] * check_int(block, pname, value, minimum=1, maximum=MAX_INPUTS, unit="inputs")
    if not isinstance(value, str) or not value or set(value) - set(symbols):
        a, b = symbols
        raise ParameterError(f"{_name(block)}: {pname} must be a non-empty string of '{a}' and '{b}' (one per "
                             f"input), got {value!r:.80}")
    check_int(block, pname, len(value), maximum=MAX_INPUTS, unit="inputs")
    return value


def samples(block, pname: str, seconds: float, T: float, maximum: int | None = None) -> int:
    """``seconds`` (a checked time parameter, s) as a whole number of samples of ``T`` s, ``floor(seconds/T +
    0.5)`` (round, halves up): the one conversion of every time parameter of the blocks (OnDelay, SqueezeSchedule,
    TransportDelay). More samples than ``maximum`` (default ``sim.engine.MAX_TICKS``, the most ticks any run has)
    is refused with the parameter named, before ``int()`` of a huge (or infinite) quotient fails, a count is
    compared forever or a buffer of that many samples is allocated."""
    if maximum is None:
        from .engine import MAX_TICKS
        maximum, why = MAX_TICKS, "the most ticks a run can have"
    else:
        why = "the most this block buffers"
    n = seconds / T
    if not n <= maximum:
        raise ParameterError(f"{_name(block)}: {pname} = {seconds:g} s is more than {maximum:,} samples of {T:g} s "
                             f"({why})")
    return int(math.floor(n + 0.5))


def check_choice(block, pname: str, value, choices) -> str:
    if value not in choices:
        import difflib
        near = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise ParameterError(f"{_name(block)}: {pname} must be one of {', '.join(map(repr, choices))}, "
                             f"got {value!r}{hint}")
    return value


def check_vector(block, pname: str, value, length=None) -> np.ndarray:
    """A finite 1-D vector of numbers (optionally of a given length)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{_name(block)}: {pname} must be a list of numbers, got {value!r}") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or (length is not None and arr.shape[0] != length):
        want = f"{length} numbers" if length is not None else "a flat list of numbers"
        raise ParameterError(f"{_name(block)}: {pname} must be {want}, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{_name(block)}: {pname} must be finite, got {value!r}")
    return arr
