"""The block contract.

A block is a *description*: its ports, its parameters and pure functions of (time, state, inputs). Its state lives
outside it, in whatever ``init`` returns, so one block object can run any number of times, in ensembles, or be
linearized around any state (the System/Context split of Drake).

Contract (the engine, ``sim/engine.py``, states the tick semantics exactly)::

    class Gain(Block):
        inputs = {"u": Port()}
        outputs = {"y": Port(feedthrough=("u",))}

        def output(self, t, x, u):          # inputs arrive positionally, in the order of ``inputs``
            return self.k * u               # one output: the value; several: a tuple in the order of ``outputs``

- ``configure(dt)`` is called once when a diagram is compiled, with the block's own sample time in seconds
  (``period`` base steps); a block caches constants that depend on it (a discretized LTI, ``Ki*Ts``).
- ``init(n, rng)`` returns the state for ``n`` ensemble members. ``rng`` is a :class:`MemberStreams`: one
  independent random stream per member, so member k of an ensemble is bit-identical to member k run alone.
- ``output(t, x, *inputs)`` computes the outputs from the state before the update, x-(t_k), and the inputs.
- ``update(t, x, *inputs)`` returns x+(t_{k+1}). It may mutate ``x`` in place and return it: the engine computes
  every output of the tick before any update and never reads x- again. A block that does not override ``update``
  is stateless and its update is never called. The engine calls ``update`` with the very objects it passed to
  ``output`` in the same tick, so ``output`` may leave intermediate results in a scratch part of ``x`` for
  ``update`` to reuse (the PID does), provided the state proper is unchanged and ``update`` still gives the right
  answer when called alone. Inputs are read-only: a block never writes into an input array.

Signals: a scalar port carries, for a single run (n = 1), a Python ``float``/``bool``; for an ensemble (n > 1) a
numpy array of shape (n,). A vector port of shape (k,) carries a numpy array of shape (k,) or (n, k). Python floats
keep a single run fast (a numpy call on a one-element array costs about 1 us, a float operation about 30 ns). Block
code written with arithmetic works in both modes; a block whose code cannot (``min``/``max``, branches) defines
``scalar_output``/``scalar_update`` (same signatures, used when n = 1) next to the array versions.

Parameters are the constructor's keyword arguments. They are validated there with messages that name the block
type and the parameter (``PID: kp must be finite, got nan``), through :func:`check_finite` and friends. The class
docstring documents them numpy-style (``name : type`` then an indented description, with units); ``graspsim
blocks`` prints that documentation and ``graspsim schema`` derives the JSON Schema from the signature.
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
    "check_choice", "check_vector", "is_scalar_mode",
]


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

    # ------------------------------------------------------------------ the contract
    def configure(self, dt: float) -> None:
        """Called once at compile time with this block's sample time in seconds."""

    def init(self, n: int, rng: "MemberStreams"):
        """State for ``n`` ensemble members (default: stateless, ``None``)."""
        return None

    def output(self, t, x, *u):
        raise NotImplementedError(f"{type(self).__name__} does not define output()")

    def update(self, t, x, *u):
        return x

    # ------------------------------------------------------------------ helpers for the engine and tools
    @classmethod
    def type_name(cls) -> str:
        return cls.__name__

    def is_stateless(self) -> bool:
        return type(self).update is Block.update

    def output_feedthrough(self, out: str) -> tuple:
        ft = self.outputs[out].feedthrough
        return tuple(self.inputs) if ft is None else tuple(ft)

    def kernels(self, n: int):
        """(output, update) callables for ``n`` members: the scalar forms when n = 1 and the block has them."""
        out, upd = self.output, (None if self.is_stateless() else self.update)
        if n == 1:
            out = getattr(self, "scalar_output", out)
            if upd is not None:
                upd = getattr(self, "scalar_update", upd)
        return out, upd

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


def check_int(block, pname: str, value, minimum=None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) and not (
            isinstance(value, float) and value.is_integer()):
        raise ParameterError(f"{_name(block)}: {pname} must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ParameterError(f"{_name(block)}: {pname} must be >= {minimum}, got {v}")
    return v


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
