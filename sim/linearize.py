"""Linear models of a diagram at an operating point, as discrete python-control StateSpace systems.

    from sim.linearize import operating_point, linearize, plant_seen_by
    d = sim.load("diagrams/pid_step.yaml")
    op = operating_point(d, t=5.0)                        # x-(t_k) of every block and every signal at t_k
    T = linearize(d, inputs=["pid.r"], outputs=["plant.y"], op=op)      # closed loop r -> y
    H = linearize(d, open_at="plant.y -> pid.y", op=op)   # the loop cut at a wire: destination -> source
    P = plant_seen_by(d, "pid", op=op)                    # what the PID drives: its output u -> its input y

Conventions
-----------
- The model is in *deviation variables* around the operating point and runs at the diagram's base step dt:
  x+ = A x + B w, z = C x + D w, with w the perturbations added at the ``inputs`` and z the changes of the
  ``outputs``. An input reference names a block input (``"pid.r"``: w is added to the value arriving there) or a
  signal (``"pid.u"``: w is added to that output, so every reader of it sees it). An output reference names a
  signal or a block input (the value arriving there).
- The operating point is the state x-(t_k) every block has at tick k = round(t/dt) of the diagram's own run,
  and the signals of that tick (``t=0``: the initial state).
- Each block contributes its own model, assembled along the wires (the diagram has no algebraic loop, so the
  wiring equations have a unique solution):
  * exact models for the linear blocks (Gain, Sum, UnitDelay, ZeroOrderHold at period 1, LTI) and for the PID in
    its linear regime (output strictly inside its limits, no reset, no tracking): its discrete transfer function
    for the block's form and discretization, :func:`pid_state_space`;
  * blocks without float inputs (sources) contribute nothing (their outputs do not respond to perturbations);
  * a block that defines ``linearization(t, x, inputs)`` returning (A, B, C, D) over its own float state gives
    its Jacobians;
  * every other block by central finite differences of its ``output`` and ``update`` at the operating point,
    over the float values of its state (dicts, lists, tuples, dataclasses and float arrays, walked in order;
    arrays and lists of more than :data:`FD_MAX_LEAF` values, such as noise buffers and tables, are held fixed).
    A block that quantizes, sticks (Coulomb friction at rest) or saturates has zero small-signal gain there: that
    is a property of the operating point, not an error of the method; identify a model from an experiment instead
    (:mod:`sim.identify`).
- Breaking a loop at a wire ``src -> dst`` removes that wire; the model's input is added at ``dst`` and its
  output is the signal ``src``. With negative feedback the loop gain is L = -H.
- States that no input reaches or that no output reads are removed (exactly: the transfer function does not
  change). Multi-rate diagrams (a block with period > 1) are refused.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
from dataclasses import dataclass, field

import numpy as np

from .diagram import Diagram, split_ref
from .engine import CompiledDiagram, member_states, n_ticks
from .errors import DiagramError, UserError

__all__ = ["freqresp", "Delayed", "as_delayed", "OperatingPoint", "operating_point", "linearize", "plant_seen_by",
           "pid_state_space", "find_block", "pid_model_parameters", "FD_MAX_LEAF"]

#: float arrays in a block's state with more values than this are held fixed by finite differences
FD_MAX_LEAF = 64
#: relative step of the central finite differences
FD_STEP = 2.0 ** -20
#: share of the integration step on the current sample, per integrator method (as the PID block)
_BETA = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}


@dataclass
class Delayed:
    """A discrete SISO system with a long dead time: P(z) = R(z) z^-d, R a python-control StateSpace, d samples.

    A dead time of d samples realized as states is a shift register of d states; with the 0.157 s delay of the
    grasp's angle loop at 1 kHz that is 157 states, and every frequency response, product and conversion of the
    158-state model costs O(d^3) per frequency. Here the delay stays the exact factor e^{-j w Ts d}:
    :func:`freqresp` multiplies R's response by it, and :meth:`realization` gives the full StateSpace where one
    is needed (closed-loop poles; the tuner's simulation of a closed loop). Both are exact: the same transfer
    function.
    """

    sys: object              # the rational part R(z), a discrete StateSpace
    d: int                   # whole-sample delay

    @property
    def dt(self) -> float:
        return self.sys.dt

    @property
    def nstates(self) -> int:
        return self.sys.nstates + self.d

    def isdtime(self, strict: bool = False) -> bool:
        return True

    def realization(self):
        """The StateSpace of R(z) z^-d: d shift states before R (input -> x_1 -> ... -> x_d -> R)."""
        import control
        if not self.d:
            return self.sys
        d = self.d
        A = np.eye(d, k=-1)
        B = np.zeros((d, 1))
        B[0, 0] = 1.0
        C = np.zeros((1, d))
        C[0, -1] = 1.0
        return control.series(control.ss(A, B, C, 0.0, self.dt), self.sys)

    def series(self, other) -> "Delayed":
        """R(z) z^-d in series with the (small) StateSpace ``other``: the delay stays a factor."""
        import control
        return Delayed(control.series(other, self.sys), self.d)

    def __str__(self) -> str:
        return f"{self.sys.nstates}-state rational part times z^-{self.d}"


def as_delayed(sys) -> Delayed:
    """``sys`` as a :class:`Delayed` (a plain StateSpace is R(z) with d = 0)."""
    return sys if isinstance(sys, Delayed) else Delayed(sys, 0)


def freqresp(sys, w) -> np.ndarray:
    """H(e^{j w dt}) (discrete) or H(j w) (continuous) of a SISO StateSpace at the frequencies ``w`` (rad/s).

    One batched linear solve per frequency, C (zI - A)^{-1} B + D: much faster than evaluating point by point. A
    :class:`Delayed` system is its rational part's response times the exact delay factor e^{-j w dt d}.
    """
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if isinstance(sys, Delayed):
        return freqresp(sys.sys, w) * np.exp(-1j * w * sys.dt * sys.d)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    z = np.exp(1j * w * sys.dt) if sys.isdtime() else 1j * w
    if A.shape[0] == 0:
        return np.full(w.shape, D[0, 0], dtype=complex)
    M = z[:, None, None] * np.eye(A.shape[0])[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B[:, :1], (w.size,) + B[:, :1].shape))
    return (C[:1] @ X)[:, 0, 0] + D[0, 0]


# ---------------------------------------------------------------------- operating point
@dataclass
class OperatingPoint:
    """Every block's state x-(t_k) and every signal at tick k of the diagram's run."""

    t: float
    k: int
    dt: float
    flat: object                                   # sim.diagram.FlatDiagram
    order: list
    states: dict = field(default_factory=dict)     # block path -> state (a private copy)
    signals: dict = field(default_factory=dict)    # "block.port" (leaf output) -> value

    def input_value(self, path: str, port: str):
        src = self.flat.drivers.get(f"{path}.{port}")
        if src is not None:
            return self.signals.get(src)     # None only while the outputs are computed (not fed through)
        p = self.flat.blocks[path].inputs[port]
        return np.asarray(p.default, dtype=p.dtype) if p.shape else p.dtype(p.default)

    def inputs_of(self, path: str) -> list:
        return [self.input_value(path, p) for p in self.flat.blocks[path].inputs]


def operating_point(diagram: Diagram, t: float | None = 0.0, seed: int | None = None) -> OperatingPoint:
    """Run ``diagram`` (one member) up to tick k = round(t/dt) and return its states and signals there.

    ``t=None`` means the last tick of the diagram's duration (its end, usually a steady state).
    """
    flat = diagram.flatten()
    slow = [p for p, b in flat.blocks.items() if b.period != 1]
    if slow:
        raise UserError(f"linearization needs every block at the base step; block {slow[0]} runs every "
                        f"{flat.blocks[slow[0]].period} steps (multi-rate diagrams are not supported)")
    K = n_ticks(diagram.duration, diagram.dt)
    if t is None:
        k = K - 1
    else:
        t = float(t)
        if not (math.isfinite(t) and t >= 0):
            raise UserError(f"operating point time must be >= 0 s, got {t}")
        k = int(round(t / diagram.dt))
    compiled = CompiledDiagram(flat, diagram.dt, 1, [])
    seed = diagram.seed if seed is None else int(seed)
    states, draws = member_states(compiled, seed, 0)
    if k > 0:
        loop = compiled.make_loop([], draws)
        done, bad = loop(0, k, compiled.dt, states, [])
        if bad is not None:
            raise UserError(f"the run became non-finite before the operating point t = {k * diagram.dt:g} s")
    op = OperatingPoint(t=k * diagram.dt, k=k, dt=diagram.dt, flat=flat, order=compiled.order)
    op.states = {p: copy.deepcopy(x) for p, x in zip(compiled.order, states)}
    t_k = k * diagram.dt
    for path in compiled.order:
        block = flat.blocks[path]
        out, _ = block.kernels(1)
        y = out(t_k, copy.deepcopy(op.states[path]), *op.inputs_of(path))
        names = list(block.outputs)
        values = (y,) if len(names) == 1 else tuple(y)
        for name, v in zip(names, values):
            op.signals[f"{path}.{name}"] = v
    return op


# ---------------------------------------------------------------------- per-block models
@dataclass
class BlockModel:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    how: str          # "exact", "finite differences", "block Jacobians", "none"


def _float_ports(ports: dict) -> list[tuple[str, int]]:
    return [(n, int(np.prod(p.shape, dtype=int))) for n, p in ports.items() if p.dtype is not bool]


def pid_model_parameters(block) -> dict:
    """The PID block's parameters that define its linear model (parallel-form gains Ki, Kd)."""
    ideal = block.form == "ideal"
    return {"kp": block.kp, "Ki": block.kp * block.ki if ideal else block.ki,
            "Kd": block.kp * block.kd if ideal else block.kd, "N": block.N,
            "integrator": block.integrator, "filter_method": block.filter_method, "b": block.b, "c": block.c}


def pid_state_space(kp: float, Ki: float, Kd: float, N: float | None, Ts: float,
                    integrator: str = "forward_euler", filter_method: str = "forward_euler",
                    b: float = 1.0, c: float = 1.0, inputs: str = "ry"):
    """The PID block's exact linear model (no limit reached, no reset, no tracking), as (A, B, C, D).

    Parallel gains (kp, Ki, Kd); N in 1/s or None (the plain difference (e_k - e_{k-1})/Ts); integrator and
    filter methods as the block's. States [x_I, x_D] (x_I only when Ki != 0, x_D only when Kd != 0).
    ``inputs='ry'``: inputs (r, y), U = kp(bR - Y) + Ki F_I (R - Y) + Kd G_D (cR - Y); ``inputs='e'``: the single
    input e with b = c = 1.

    The equations (the block's, in the linear regime): e = r - y, e_D = c r - y,
    D = g (Kd e_D - x_D) with g = N/(1 + N beta_D Ts) (or 1/Ts unfiltered), u = kp (b r - y) + x_I + beta_I Ki Ts e
    + D, x_I+ = x_I + Ki Ts e, x_D+ = x_D + Ts D (filtered) or Kd e_D (unfiltered).
    """
    kiTs = Ki * Ts
    kff = _BETA[integrator] * kiTs
    has_d = Kd != 0.0
    if N is None or math.isinf(N):
        g, filt = 1.0 / Ts, False
    else:
        g, filt = N / (1.0 + N * _BETA[filter_method] * Ts), True
    # states: x_I (when Ki != 0), x_D (when Kd != 0); input columns (r, y)
    A, B, C = [], [], []
    if Ki != 0.0:
        A.append([1.0])
        B.append([kiTs, -kiTs])
        C.append(1.0)
    if has_d:
        bd = Ts * g * Kd if filt else Kd
        A.append([(1.0 - Ts * g) if filt else 0.0])
        B.append([bd * c, -bd])
        C.append(-g)
    n = len(A)
    A = np.diag([a[0] for a in A]) if n else np.zeros((0, 0))
    B = np.array(B, dtype=float).reshape(n, 2)
    C = np.array(C, dtype=float).reshape(1, n)
    D = [[kp * b + kff + (g * Kd * c if has_d else 0.0), -(kp + kff + (g * Kd if has_d else 0.0))]]
    A, B, C, D = (np.array(M, dtype=float) for M in (A, B, C, D))
    if inputs == "e":      # the feedback path: u responds to -y (b and c act on r only)
        B = -B[:, 1:2]
        D = -D[:, 1:2]
    return A, B, C, D


def _exact_model(path: str, block, op: OperatingPoint) -> BlockModel | None:
    kind = type(block).type_name()
    nin = sum(s for _, s in _float_ports(block.inputs))
    nout = sum(s for _, s in _float_ports(block.outputs))
    z = lambda r, c: np.zeros((r, c))  # noqa: E731
    if nin == 0:
        return BlockModel(z(0, 0), z(0, 0), z(nout, 0), z(nout, 0), "none")
    if kind == "Gain":
        return BlockModel(z(0, 0), z(0, 1), z(1, 0), np.array([[block.k]]), "exact")
    if kind == "Sum":
        s = np.array([[1.0 if ch == "+" else -1.0 for ch in block.signs]])
        return BlockModel(z(0, 0), z(0, s.shape[1]), z(1, 0), s, "exact")
    if kind == "UnitDelay":
        n = nin
        return BlockModel(z(n, n), np.eye(n), np.eye(n), z(n, n), "exact")
    if kind == "ZeroOrderHold":
        return BlockModel(z(0, 0), z(0, 1), z(1, 0), np.eye(1), "exact")
    if kind == "LTI" and getattr(block, "sysd", None) is not None:
        return BlockModel(block.Ad, block.Bd, block.Cd, block.Dd, "exact")
    if kind == "PID":
        u = op.signals[f"{path}.u"]
        r, y, reset, track = op.inputs_of(path)
        if bool(reset) or block.tracking or not (block.lower < u < block.upper):
            return None          # outside the linear regime: finite differences say what the block does there
        prm = pid_model_parameters(block)
        A, B, C, D = pid_state_space(prm["kp"], prm["Ki"], prm["Kd"], prm["N"], block.Ts, prm["integrator"],
                                     prm["filter_method"], prm["b"], prm["c"])
        # float inputs are (r, y, track): track does not act in the linear regime without tracking
        B = np.hstack([B, z(B.shape[0], 1)])
        D = np.hstack([D, z(1, 1)])
        return BlockModel(A, B, C, D, "exact")
    return None


# ---- finite differences over a block's float state
def _leaves(x, out: list):
    """Append the float values of a state structure to ``out`` (dict order, list order, array order)."""
    if isinstance(x, bool) or x is None:
        return
    if isinstance(x, float):
        if math.isfinite(x):              # NaN/inf mark "not in use" (a depth before a lift): held fixed
            out.append(x)
    elif isinstance(x, np.ndarray):
        if _varied_array(x):
            out.extend(x.ravel().tolist())
    elif isinstance(x, dict):
        for v in x.values():
            _leaves(v, out)
    elif isinstance(x, (list, tuple)):
        if len(x) <= FD_MAX_LEAF:
            for v in x:
                _leaves(v, out)
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        for f in dataclasses.fields(x):
            _leaves(getattr(x, f.name), out)


def _varied_array(x: np.ndarray) -> bool:
    return x.dtype.kind == "f" and x.size <= FD_MAX_LEAF and bool(np.all(np.isfinite(x)))


def _rebuild(x, values, memo):
    """A fresh copy of ``x`` with its float leaves taken in order from the iterator ``values``."""
    if isinstance(x, bool) or x is None:
        return x
    if isinstance(x, float):
        return float(next(values)) if math.isfinite(x) else x
    if isinstance(x, np.ndarray):
        if _varied_array(x):
            return np.array([next(values) for _ in range(x.size)], dtype=x.dtype).reshape(x.shape)
        return copy.deepcopy(x, memo)
    if isinstance(x, dict):
        return {k: _rebuild(v, values, memo) for k, v in x.items()}
    if isinstance(x, (list, tuple)) and len(x) > FD_MAX_LEAF:
        return copy.deepcopy(x, memo)
    if isinstance(x, list):
        return [_rebuild(v, values, memo) for v in x]
    if isinstance(x, tuple):
        return tuple(_rebuild(v, values, memo) for v in x)
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        new = copy.copy(x)
        for f in dataclasses.fields(x):
            object.__setattr__(new, f.name, _rebuild(getattr(x, f.name), values, memo))
        return new
    return copy.deepcopy(x, memo)


def _flat_outputs(y, block) -> np.ndarray:
    names = list(block.outputs)
    values = (y,) if len(names) == 1 else tuple(y)
    parts = [np.ravel(np.asarray(v, dtype=float)) for n, v in zip(names, values)
             if block.outputs[n].dtype is not bool]
    return np.concatenate(parts) if parts else np.zeros(0)


def _fd_model(path: str, block, op: OperatingPoint) -> BlockModel:
    out, upd = block.kernels(1)
    x0 = op.states[path]
    # a kernel block's state is one flat list of floats, however long: every finite slot is a state here
    flat = block.is_kernel_block()

    def leaves(x, acc):
        for v in (x if flat else (x,)):
            _leaves(v, acc)

    def rebuild(values):
        it = iter(values)
        return [_rebuild(v, it, {}) for v in x0] if flat else _rebuild(x0, it, {})
    xv = []
    leaves(x0, xv)
    xv = np.array(xv, dtype=float)
    inputs = op.inputs_of(path)
    fports = [i for i, (n, p) in enumerate(block.inputs.items()) if p.dtype is not bool]
    uv = np.concatenate([np.ravel(np.asarray(inputs[i], dtype=float)) for i in fports]) if fports else np.zeros(0)
    t = op.t

    def evaluate(xvec, uvec):
        x = rebuild(xvec)
        u = list(inputs)
        pos = 0
        for i in fports:
            v = inputs[i]
            size = int(np.size(v))
            if isinstance(v, np.ndarray) and v.ndim:
                u[i] = uvec[pos:pos + size].reshape(v.shape).copy()
            else:
                u[i] = float(uvec[pos])
            pos += size
        y = _flat_outputs(out(t, x, *u), block)
        if upd is None:
            return y, np.zeros(0)
        xn = upd(t, x, *u)
        xl = []
        leaves(xn, xl)
        return y, np.array(xl, dtype=float)

    nx, nu = xv.size, uv.size
    y0, _ = evaluate(xv, uv)
    ny = y0.size
    J = np.zeros((nx + ny, nx + nu))
    base = np.concatenate([xv, uv])
    for j in range(nx + nu):
        h = FD_STEP * max(1.0, abs(base[j]))
        cols = []
        for sgn in (1.0, -1.0):
            p = base.copy()
            p[j] += sgn * h
            y, xn = evaluate(p[:nx], p[nx:])
            if xn.size != nx:
                raise UserError(f"block {path}: its state changes shape in an update, so it cannot be linearized "
                                f"by finite differences")
            cols.append(np.concatenate([xn, y]))
        J[:, j] = (cols[0] - cols[1]) / (2.0 * h)
    A, B = J[:nx, :nx], J[:nx, nx:]
    C, D = J[nx:, :nx], J[nx:, nx:]
    # drop state values nobody reads (constants, caches of unread quantities): exact for the transfer function
    A, B, C = _prune(A, B, C)
    return BlockModel(A, B, C, D, "finite differences")


def _block_model(path: str, block, op: OperatingPoint) -> BlockModel:
    model = _exact_model(path, block, op)
    if model is not None:
        return model
    if hasattr(block, "linearization"):
        A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in
                      block.linearization(op.t, copy.deepcopy(op.states[path]), op.inputs_of(path)))
        return BlockModel(A, B, C, D, "block Jacobians")
    return _fd_model(path, block, op)


def _prune(A, B, C):
    """Remove states that nothing drives or that nothing reads (exact: the input-output map is unchanged)."""
    keep = np.ones(A.shape[0], dtype=bool)
    while True:
        idx = np.flatnonzero(keep)
        a = A[np.ix_(idx, idx)]
        off = a - np.diag(np.diag(a))
        unread = ~(off.any(axis=0) | C[:, idx].any(axis=0))
        undriven = ~(off.any(axis=1) | B[idx].any(axis=1))
        drop = unread | undriven
        if not drop.any():
            break
        keep[idx[drop]] = False
    idx = np.flatnonzero(keep)
    return A[np.ix_(idx, idx)], B[idx], C[:, idx]


# ---------------------------------------------------------------------- assembly
def find_block(diagram: Diagram, path: str):
    """The leaf block at dotted ``path`` ("finger1.force_pid"), or a UserError naming the near miss."""
    flat = diagram.flatten()
    if path in flat.blocks:
        return flat.blocks[path]
    near = difflib.get_close_matches(path, list(flat.blocks), n=1)
    hint = f"; did you mean {near[0]!r}?" if near else f" (blocks: {', '.join(sorted(flat.blocks))})"
    raise UserError(f"no block {path!r} in the diagram{hint}")


def _parse_wire(spec: str) -> tuple[str, str]:
    if not isinstance(spec, str) or "->" not in spec:
        raise UserError(f"a loop opening is a wire 'src.port -> dst.port', got {spec!r}")
    src, _, dst = (s.strip() for s in spec.partition("->"))
    return src, dst


def linearize(diagram: Diagram, inputs=(), outputs=(), t: float | None = 0.0, open_at=None,
              op: OperatingPoint | None = None, return_info: bool = False):
    """The linear model from ``inputs`` to ``outputs`` at an operating point, as a discrete StateSpace.

    ``open_at``: a wire ``"src.port -> dst.port"`` (or a list of them) to cut; with ``inputs`` and ``outputs``
    both empty the model is the loop seen at the single cut wire (input at its destination, output its source).
    ``op`` (from :func:`operating_point`) or ``t`` (seconds; None = the end of the run) gives the operating point.
    With ``return_info`` also returns ``{block path: how it was linearized}``.
    """
    import control

    if op is None:
        op = operating_point(diagram, t)
    flat = op.flat
    cuts = [] if open_at is None else ([open_at] if isinstance(open_at, str) else list(open_at))
    cut_dsts = set()
    for spec in cuts:
        src, dst = _parse_wire(spec)
        s_leaf = flat.resolve_output(src)
        for d in flat.resolve_inputs(dst):
            if flat.drivers.get(d) != s_leaf:
                raise UserError(f"there is no wire {src} -> {dst} to open (wires into {dst}: "
                                f"{flat.drivers.get(d, 'none')})")
            cut_dsts.add(d)
    if not inputs and not outputs:
        if len(cuts) != 1:
            raise UserError("name the inputs and outputs, or open exactly one wire")
        src, dst = _parse_wire(cuts[0])
        inputs, outputs = [dst], [src]
    inputs = [inputs] if isinstance(inputs, str) else list(inputs)
    outputs = [outputs] if isinstance(outputs, str) else list(outputs)

    # index every block's float states, inputs and outputs
    xs, us, ys = {}, {}, {}
    models, info = {}, {}
    nx = nu = ny = 0
    for path in op.order:
        block = flat.blocks[path]
        m = _block_model(path, block, op)
        models[path] = m
        info[path] = m.how
        xs[path] = slice(nx, nx + m.A.shape[0])
        nx += m.A.shape[0]
        for name, size in _float_ports(block.inputs):
            us[f"{path}.{name}"] = slice(nu, nu + size)
            nu += size
        for name, size in _float_ports(block.outputs):
            ys[f"{path}.{name}"] = slice(ny, ny + size)
            ny += size
    A = np.zeros((nx, nx))
    B = np.zeros((nx, nu))
    C = np.zeros((ny, nx))
    D = np.zeros((ny, nu))
    for path in op.order:
        m, block = models[path], flat.blocks[path]
        xi = xs[path]
        ui = [us[f"{path}.{n}"] for n, _ in _float_ports(block.inputs)]
        yi = [ys[f"{path}.{n}"] for n, _ in _float_ports(block.outputs)]
        ucols = np.concatenate([np.arange(s.start, s.stop) for s in ui]) if ui else np.zeros(0, dtype=int)
        yrows = np.concatenate([np.arange(s.start, s.stop) for s in yi]) if yi else np.zeros(0, dtype=int)
        A[xi, xi] = m.A
        if ucols.size:
            B[xi, ucols] = m.B
            D[np.ix_(yrows, ucols)] = m.D
        C[yrows, xi] = m.C
    W = np.zeros((nu, ny))
    for dst, src in flat.drivers.items():
        if dst in us and src in ys and dst not in cut_dsts:
            W[us[dst], ys[src]] = np.eye(us[dst].stop - us[dst].start)

    E = np.zeros((nu, 0))
    F = np.zeros((ny, 0))
    for ref in inputs:
        e_col, f_col = _input_columns(flat, ref, us, ys, nu, ny)
        E = np.hstack([E, e_col])
        F = np.hstack([F, f_col])
    S = np.zeros((0, ny))
    Sw = np.zeros((0, E.shape[1]))
    for ref in outputs:
        rows, rows_w = _output_rows(flat, ref, us, ys, W, E)
        S = np.vstack([S, rows])
        Sw = np.vstack([Sw, rows_w])

    M = np.eye(ny) - D @ W
    try:
        Minv = np.linalg.inv(M)
    except np.linalg.LinAlgError:
        raise DiagramError("the wiring equations are singular (an algebraic loop through the operating point)") \
            from None
    G = D @ E + F
    Al = A + B @ W @ Minv @ C
    Bl = B @ W @ Minv @ G + B @ E
    Cl = S @ Minv @ C
    Dl = S @ Minv @ G + Sw
    Al, Bl, Cl = _prune(Al, Bl, Cl)
    sys = control.ss(Al, Bl, Cl, Dl, op.dt, inputs=[_label(r) for r in inputs],
                     outputs=[_label(r) for r in outputs])
    return (sys, info) if return_info else sys


def _label(ref: str) -> str:
    return ref.replace(".", "_")


def _input_columns(flat, ref, us, ys, nu, ny):
    """Columns of E (added at inputs) and F (added to a signal) for one perturbation input."""
    try:
        split_ref(ref)
    except DiagramError:
        raise UserError(f"linearization input {ref!r}: expected 'block.port'") from None
    leaf = flat.resolve_output(ref)
    if leaf in ys:
        f = np.zeros((ny, ys[leaf].stop - ys[leaf].start))
        f[ys[leaf]] = np.eye(f.shape[1])
        return np.zeros((nu, f.shape[1])), f
    dsts = [d for d in flat.resolve_inputs(ref) if d in us]
    if not dsts:
        raise UserError(f"linearization input {ref!r} is neither a float block input nor a signal of the diagram")
    width = us[dsts[0]].stop - us[dsts[0]].start
    e = np.zeros((nu, width))
    for d in dsts:
        e[us[d]] = np.eye(width)
    return e, np.zeros((ny, width))


def _output_rows(flat, ref, us, ys, W, E):
    leaf = flat.resolve_output(ref)
    if leaf in ys:
        rows = np.zeros((ys[leaf].stop - ys[leaf].start, W.shape[1]))
        rows[:, ys[leaf]] = np.eye(rows.shape[0])
        return rows, np.zeros((rows.shape[0], E.shape[1]))
    dsts = [d for d in flat.resolve_inputs(ref) if d in us]
    if not dsts:
        raise UserError(f"linearization output {ref!r} is neither a float signal nor a block input of the diagram")
    return W[us[dsts[0]]], E[us[dsts[0]]]


def plant_seen_by(diagram: Diagram, pid_path: str, op: OperatingPoint | None = None, t: float | None = None):
    """The loop a PID block closes, with the PID taken out: from its output ``u`` to the value at its input ``y``.

    The wire into ``pid.y`` is cut and a perturbation is added to the signal ``pid.u``; everything else (limits,
    filters, the plant) is linearized at the operating point. With the PID's own C(z) (from e = r - y to u) the
    negative-feedback loop gain is L(z) = C(z) P(z).
    """
    if op is None:
        op = operating_point(diagram, t)
    block = op.flat.blocks.get(pid_path)
    if block is None:
        find_block(diagram, pid_path)
    if type(block).type_name() != "PID":
        raise UserError(f"block {pid_path!r} is a {type(block).type_name()}, not a PID")
    src = op.flat.drivers.get(f"{pid_path}.y")
    if src is None:
        raise UserError(f"PID {pid_path}: its input y is not wired, so it closes no loop")
    return linearize(diagram, inputs=[f"{pid_path}.u"], outputs=[src], open_at=f"{src} -> {pid_path}.y", op=op)
