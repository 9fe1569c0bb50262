"""Driving one block by hand, on either backend: for block tests and for checking that a block's kernels compile
and agree bit for bit with their interpreted run.

    outs, x = drive_block(PID(kp=2), [(1.0, 0.0, False, 0.0)] * 100, dt=1e-3)            # interpreted
    assert_backends_agree(PID(kp=2), [(1.0, 0.0, False, 0.0)] * 100, dt=1e-3)           # + compiled

Inputs are one tuple per tick, in the order of the block's ``inputs`` (defaults are not filled in). The block runs
as the engine runs it: ``configure(dt * period)``, ``params()``, ``init(1, streams)`` for one member, then per tick
``output_kernel`` and (if the block has state) ``update_kernel``.
"""

from __future__ import annotations

import numpy as np

from .block import Block, MemberStreams

__all__ = ["drive_block", "assert_backends_agree", "bits"]


def _draws(block: Block, streams: MemberStreams, ticks: int) -> np.ndarray | None:
    if not block.draws_per_tick:
        return None
    g = block.draw_generators(streams)[0]
    shape = (ticks, block.draws_per_tick)
    return g.standard_normal(shape) if block.draw_kind == "normal" else g.random(shape)


def drive_block(block: Block, inputs, dt: float = 1e-3, backend: str = "interpreted", seed: int = 0,
                member: int = 0, state=None):
    """Run a kernel block over ``inputs`` (one tuple per tick). Returns (outputs per tick, final state row).

    backend: 'interpreted' (the kernels as Python, state a list of floats) or 'compiled' (the kernels compiled by
    numba, state a float64 array). Outputs per tick are what the output kernel returned (a tuple when the block
    has several outputs). ``state`` overrides the initial state row.
    """
    if not block.is_kernel_block():
        raise TypeError(f"{type(block).__name__} is not written to the compiled contract (no state_names)")
    block.configure(dt * block.period)
    p = block.params()
    streams = MemberStreams(seed, block.name or type(block).__name__, [member])
    x0 = np.asarray(block.init(1, streams), dtype=float)[0] if state is None else np.asarray(state, dtype=float)
    inputs = [tuple(u) for u in inputs]
    w = _draws(block, streams, len(inputs))
    fo, fu = block.output_kernel, block.update_kernel
    if backend == "compiled":
        from .jit import jit_kernel
        fo = jit_kernel(fo) if fo is not None else None
        fu = jit_kernel(fu) if fu is not None else None
        x = x0.copy()
        conv = _compiled_arg
    elif backend == "interpreted":
        x = x0.tolist()
        conv = _interpreted_arg
    else:
        raise ValueError(f"backend must be 'interpreted' or 'compiled', got {backend!r}")
    outs = []
    for k, u in enumerate(inputs):
        t = k * dt * block.period
        args = (t, x, p) + ((w[k] if backend == "compiled" else w[k].tolist(),) if w is not None else ()) \
            + tuple(conv(v) for v in u)
        y = fo(*args) if fo is not None else ()
        outs.append(y)
        if fu is not None:
            fu(*args)
    return outs, np.asarray(x, dtype=float)


def _interpreted_arg(v):
    if isinstance(v, np.ndarray):
        return v
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    return float(v)


def _compiled_arg(v):
    if isinstance(v, (list, tuple)):
        return np.asarray(v, dtype=float)
    return _interpreted_arg(v)


def bits(values) -> bytes:
    """The exact bits of a sequence of outputs (floats, bools, arrays, tuples of them), for equality tests."""
    parts = []

    def add(v):
        if isinstance(v, tuple):
            for e in v:
                add(e)
        else:
            a = np.asarray(v)
            parts.append(a.astype(bool if a.dtype == bool else float).tobytes())
    for v in values:
        add(v)
    return b"".join(parts)


def assert_backends_agree(block: Block, inputs, dt: float = 1e-3, seed: int = 0, member: int = 0) -> list:
    """Drive ``block`` on both backends and assert the outputs and final state agree bit for bit; returns the
    interpreted outputs."""
    a, xa = drive_block(block, inputs, dt, "interpreted", seed, member)
    b, xb = drive_block(block, inputs, dt, "compiled", seed, member)
    if bits(a) != bits(b):
        first = next(k for k, (ya, yb) in enumerate(zip(a, b)) if bits([ya]) != bits([yb]))
        raise AssertionError(f"{type(block).__name__}: outputs differ at tick {first}: interpreted {a[first]!r}, "
                             f"compiled {b[first]!r}")
    if xa.tobytes() != xb.tobytes():
        raise AssertionError(f"{type(block).__name__}: final states differ: {xa!r} vs {xb!r}")
    return a
