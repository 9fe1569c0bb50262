"""Linear blocks: Gain, Sum, UnitDelay, ZeroOrderHold and LTI (a python-control system).

Speed: for a single run every kernel here is plain Python float arithmetic. :class:`LTI` and :class:`Sum` generate
their kernels once (at ``configure``/construction) as straight-line Python source with the coefficients written as
float literals (``repr(float)`` round-trips exactly) and compile it. The source is built by this module from
numbers only, never from user text, and is kept in ``generated_source`` for inspection. The ensemble kernels are
the same expressions evaluated on numpy columns, term by term in the same order (no matrix product: BLAS may
reorder sums or fuse multiply-adds), so member k of an ensemble is bit-identical to a single run.
"""

import math

import numpy as np

from sim.block import Block, MemberStreams, Port, check_choice, check_finite, check_int, check_vector

__all__ = ["Gain", "Sum", "UnitDelay", "ZeroOrderHold", "LTI"]


def _compile(source: str, filename: str) -> dict:
    """Compile module-generated kernel source; returns its namespace (numpy is available as ``_np``)."""
    namespace: dict = {"_np": np}
    exec(compile(source, filename, "exec"), namespace)   # noqa: S102 - source built from numbers by this module
    return namespace


class Gain(Block):
    """Multiplies its input by a constant.

    ``y_k = k * u_k``.

    Parameters
    ----------
    k : float
        The gain (output unit per input unit).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}

    def __init__(self, k: float = 1.0):
        self.k = check_finite(self, "k", k)

    def output(self, t, x, u):
        return self.k * u


class Sum(Block):
    """Adds and subtracts its inputs.

    ``y_k = s_1 u1_k + s_2 u2_k + ... + s_n un_k``, evaluated left to right, with ``s_i`` the i-th character of
    ``signs`` (``"+-"``: ``y = u1 - u2``). Inputs are ``u1`` .. ``un``, n = ``len(signs)``.

    Parameters
    ----------
    signs : str
        One '+' or '-' per input, in input order (an integer n means n '+').
    """

    outputs = {"y": Port()}

    def __init__(self, signs: str | int = "++"):
        if isinstance(signs, (int, np.integer)) and not isinstance(signs, bool):
            signs = "+" * check_int(self, "signs", signs, minimum=1)
        if not isinstance(signs, str) or not signs or set(signs) - {"+", "-"}:
            raise self.error(f"signs must be a non-empty string of '+' and '-' (one per input), got {signs!r}")
        self.signs = signs
        names = [f"u{i + 1}" for i in range(len(signs))]
        self.inputs = {nm: Port() for nm in names}
        self.outputs = {"y": Port(feedthrough=tuple(names))}
        terms = []
        for i, (s, nm) in enumerate(zip(signs, names)):
            if i == 0:
                terms.append(f"-{nm}" if s == "-" else (f"+{nm}" if len(signs) == 1 else nm))
            else:
                terms.append(f" {s} {nm}")
        self.generated_source = f"def output(t, x, {', '.join(names)}):\n    return {''.join(terms)}\n"
        self._build()

    def _build(self):
        self.output = _compile(self.generated_source, f"<Sum {self.signs!r}>")["output"]

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("output", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._build()


class UnitDelay(Block):
    """Delays its input by one sample.

    ``y_k = x_k``, ``x_{k+1} = u_k``, ``x_0 = initial``; so ``y_k = u_{k-1}``, no feedthrough (it breaks
    algebraic loops). A list ``initial`` makes ``u`` and ``y`` vector ports of that length.

    Parameters
    ----------
    initial : float or list of float
        Output at the first tick, ``y_0``.
    """

    def __init__(self, initial: float | list = 0.0):
        if isinstance(initial, (list, tuple, np.ndarray)):
            self.initial = check_vector(self, "initial", initial)
            shape = self.initial.shape
        else:
            self.initial = check_finite(self, "initial", initial)
            shape = ()
        self.inputs = {"u": Port(shape=shape)}
        self.outputs = {"y": Port(shape=shape, feedthrough=())}
        if shape:
            self.scalar_update = self._copy_update

    def init(self, n, rng: MemberStreams):
        if isinstance(self.initial, np.ndarray):
            return self.initial.copy() if n == 1 else np.tile(self.initial, (n, 1))
        return self.initial if n == 1 else np.full(n, self.initial)

    def scalar_output(self, t, x, u):
        return x

    def scalar_update(self, t, x, u):
        return u

    def _copy_update(self, t, x, u):      # vector port, single run: keep a copy, not the upstream array
        return np.array(u, dtype=float)

    def output(self, t, x, u):
        return x

    def update(self, t, x, u):
        # a fresh array: the output handed out this tick is the old state and must not change under a reader
        if isinstance(u, np.ndarray) and u.shape == x.shape:
            return u.astype(float)          # a copy
        return np.array(np.broadcast_to(u, x.shape), dtype=float)


class ZeroOrderHold(Block):
    """Samples its input every ``period`` base steps and holds it in between.

    ``y_k = u_{k_j}`` with ``k_j`` the block's latest tick (``k_j = offset + j*period <= k``). The block itself is
    the identity; the hold between its ticks is the engine's (every slower block's outputs hold). Its rate comes
    from its ``period`` and ``offset`` attributes, which these parameters set.

    Parameters
    ----------
    period : int
        Sample time in base steps of the diagram (>= 1).
    offset : int
        First tick at which it samples, in base steps (0 <= offset < period).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}

    def __init__(self, period: int = 1, offset: int = 0):
        self.period = check_int(self, "period", period, minimum=1)
        self.offset = check_int(self, "offset", offset, minimum=0)
        if self.offset >= self.period:
            raise self.error(f"offset must be < period, got {self.offset} >= {self.period}")

    def scalar_output(self, t, x, u):
        return u

    def output(self, t, x, u):
        return u.copy() if isinstance(u, np.ndarray) else u   # a held value must not alias the upstream buffer


# ---------------------------------------------------------------------- LTI
_METHODS = ("zoh", "foh", "tustin", "bilinear", "euler", "backward_diff")
#: methods whose discrete D is non-zero for a strictly proper continuous system (C B != 0)
_IMPLICIT = ("foh", "tustin", "bilinear", "backward_diff")


def _lti_kernels(A, B, C, D, scalar_in: bool, scalar_out: bool) -> str:
    """Source of the four LTI kernels for ``x+ = A x + B u``, ``y = C x + D u``.

    Terms with a zero coefficient are left out; every other term is ``coefficient*variable`` (never a bare
    variable, so no output aliases the state). The scalar and array kernels share each expression verbatim.
    """
    nx, m, p = A.shape[0], B.shape[1], C.shape[0]
    xs = [f"x{i}" for i in range(nx)]
    us = [f"u{j}" for j in range(m)]

    def expr(coefs_x, coefs_u):
        terms = [f"{float(c)!r}*{v}" for c, v in zip(coefs_x, xs) if c != 0.0]
        terms += [f"{float(c)!r}*{v}" for c, v in zip(coefs_u, us) if c != 0.0]
        return " + ".join(terms) if terms else "0.0"

    xe = [expr(A[i], B[i]) for i in range(nx)]
    ye = [expr(C[i], D[i]) for i in range(p)]
    uarg = "u0" if scalar_in else "u"
    lines = []

    def unpack_scalar():
        out = []
        if nx:
            out.append(f"    {', '.join(xs)}, = x")
        if not scalar_in:
            out.append(f"    {', '.join(us)}, = u")
        return out

    def unpack_array():
        out = [f"    {v} = x[:, {i}]" for i, v in enumerate(xs)]
        if not scalar_in:
            out += [f"    {v} = u[..., {j}]" for j, v in enumerate(us)]
        return out

    # single run: tuple state, Python floats
    lines.append(f"def scalar_output(t, x, {uarg}):")
    lines += unpack_scalar()
    lines.append(f"    return {ye[0]}" if scalar_out else f"    return _np.array(({', '.join(ye)},))")
    lines.append(f"def scalar_update(t, x, {uarg}):")
    lines += unpack_scalar()
    lines.append(f"    return ({''.join(e + ', ' for e in xe)})")
    # ensemble: state array (n, nx), same expressions on columns
    lines.append(f"def output(t, x, {uarg}):")
    lines += unpack_array()
    if scalar_out:   # an (n,) array even when y does not depend on the state (u may be a plain float)
        lines.append(f"    return {ye[0]}" if np.any(C[0] != 0.0) else f"    return _np.full(x.shape[0], {ye[0]})")
    else:
        lines.append(f"    y = _np.empty((x.shape[0], {p}))")
        lines += [f"    y[:, {i}] = {e}" for i, e in enumerate(ye)]
        lines.append("    return y")
    lines.append(f"def update(t, x, {uarg}):")
    lines += unpack_array()
    lines += [f"    n{i} = {e}" for i, e in enumerate(xe)]
    lines += [f"    x[:, {i}] = n{i}" for i in range(nx)]
    lines.append("    return x")
    return "\n".join(lines) + "\n"


#: discretizations shared by every LTI block (key: :meth:`LTI._discretization_key`): a sweep reloads its diagram
#: per point, and discretizing and compiling the same system again cost ~10 ms each time
_DISCRETIZED: dict = {}
_DISCRETIZED_MAX = 256


class LTI(Block):
    """A linear time-invariant system, from python-control or from YAML.

    ``x_{k+1} = Ad x_k + Bd u_k``, ``y_k = Cd x_k + Dd u_k``, ``x_0 = x0``, where (Ad, Bd, Cd, Dd) is the system
    itself if it is discrete (its dt must equal the block's sample time) or, if it is continuous, its
    discretization at the block's sample time by ``method`` (``control.sample_system``). A transfer function is
    first converted to state space (``control.ss``; TF arithmetic loses accuracy at 1 ms sampling); the state is
    that realization's. ``y`` has feedthrough from ``u`` only if Dd can be non-zero (D != 0, or a method other
    than zoh/euler), so a loop through a strictly proper, zoh-discretized plant is not an algebraic loop.
    Single input/output: scalar ports ``u``, ``y``; m inputs or p outputs make them vector ports of that length.
    After ``configure``, ``sysd`` is the discrete python-control StateSpace that runs.

    YAML: ``sys: {tf: [[1], [1, 2, 1]]}``, ``{ss: [A, B, C, D]}``, ``{zpk: [zeros, poles, gain]}`` (complex
    roots as strings, ``"-1+2j"``), each with optional ``dt``: null or 0 = continuous (the default), a number in
    seconds = discrete with that sample time, true = discrete at the block's sample time.

    Parameters
    ----------
    sys : dict or control.StateSpace or control.TransferFunction
        The system: ``{tf: [num, den]}``, ``{ss: [A, B, C, D]}`` or ``{zpk: [zeros, poles, gain]}`` plus ``dt``
        (s; null = continuous), or a python-control object.
    method : str
        Discretization of a continuous system: 'zoh', 'foh', 'tustin' (= 'bilinear'), 'euler', 'backward_diff'.
        Ignored for a discrete system.
    x0 : list of float or None
        Initial state (of the discretized realization; for zoh and euler that is the continuous one). None = 0.
    """

    # the single-input single-output ports (the constructor sets the actual ones from the system)
    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}

    def __init__(self, sys: dict | None = None, method: str = "zoh", x0: list | None = None):
        if sys is None:
            raise self.error("sys is required: {tf: [num, den]}, {ss: [A, B, C, D]} or {zpk: [zeros, poles, gain]}")
        self.method = check_choice(self, "method", method, _METHODS)
        self.sys, self.sys_dt = self._parse(sys)          # a control.StateSpace; dt: 0, a float or True
        A, B, C, D = (np.asarray(M, dtype=float) for M in (self.sys.A, self.sys.B, self.sys.C, self.sys.D))
        for nm, M in zip("ABCD", (A, B, C, D)):
            if not np.all(np.isfinite(M)):
                raise self.error(f"sys: {nm} must be finite, got {M.tolist()}")
        self.order, self.n_inputs, self.n_outputs = A.shape[0], B.shape[1], C.shape[0]
        self.x0 = (np.zeros(self.order) if x0 is None else check_vector(self, "x0", x0, length=self.order))
        feed = bool(np.any(D != 0.0))
        if self.sys_dt == 0 and self.method in _IMPLICIT:
            # these methods give Dd != 0 whenever the transfer function is not identically zero, i.e. whenever
            # a Markov parameter C A^k B (k < order) is non-zero
            M = B
            for _ in range(self.order):
                feed = feed or bool(np.any(C @ M != 0.0))
                M = A @ M
        self.feedthrough = feed
        ishape = () if self.n_inputs == 1 else (self.n_inputs,)
        oshape = () if self.n_outputs == 1 else (self.n_outputs,)
        self.inputs = {"u": Port(shape=ishape)}
        self.outputs = {"y": Port(shape=oshape, feedthrough=("u",) if feed else ())}
        self.sysd = None
        self.generated_source = ""
        # sample time -> discretized matrices and kernels; shared by the engine's per-compile copies of this block
        self._by_dt: dict = {}

    # ------------------------------------------------------------------ parameters
    def _parse(self, sys):
        import control
        if isinstance(sys, (control.TransferFunction, control.StateSpace)):
            if sys.isctime():
                dt = 0
            else:
                dt = True if sys.dt is True or sys.dt is None else float(sys.dt)
            try:
                ss = control.ss(sys) if isinstance(sys, control.TransferFunction) else sys
            except (ValueError, TypeError, np.linalg.LinAlgError) as e:
                raise self.error(f"sys: cannot convert to state space: {e}") from None
            return ss, dt
        if not isinstance(sys, dict):
            raise self.error(f"sys must be a mapping like {{tf: [num, den]}} or a python-control system, "
                             f"got {sys!r}")
        kinds = [k for k in ("tf", "ss", "zpk") if k in sys]
        unknown = set(sys) - {"tf", "ss", "zpk", "dt"}
        if unknown:
            import difflib
            bad = sorted(map(str, unknown))[0]
            near = difflib.get_close_matches(bad, ["tf", "ss", "zpk", "dt"], n=1)
            raise self.error(f"sys: unknown key {bad!r}" + (f"; did you mean {near[0]!r}?" if near else
                                                            " (expected one of tf, ss, zpk, plus dt)"))
        if len(kinds) != 1:
            raise self.error(f"sys must have exactly one of tf, ss, zpk, got {kinds or 'none'}")
        kind = kinds[0]
        dt = sys.get("dt")
        if dt is None or dt is False:
            dt = 0
        elif dt is True:
            dt = True
        else:
            dt = check_finite(self, "sys.dt", dt)
            if dt < 0:
                raise self.error(f"sys.dt must be >= 0 (0 or null: continuous), got {dt}")
        val = sys[kind]
        try:
            if kind == "tf":
                if not isinstance(val, (list, tuple)) or len(val) != 2:
                    raise self.error(f"sys.tf must be [num, den], got {val!r}")
                num = np.trim_zeros(check_vector(self, "sys.tf num", val[0]), "f")
                den = np.trim_zeros(check_vector(self, "sys.tf den", val[1]), "f")
                if den.size == 0:
                    raise self.error("sys.tf: the denominator must not be zero")
                if num.size == 0:
                    num = np.zeros(1)
                if num.size > den.size:
                    raise self.error(f"sys.tf must be proper (deg num <= deg den), got degrees "
                                     f"{num.size - 1} > {den.size - 1}")
                ss = control.ss(control.tf(num, den))
            elif kind == "zpk":
                if not isinstance(val, (list, tuple)) or len(val) != 3:
                    raise self.error(f"sys.zpk must be [zeros, poles, gain], got {val!r}")
                zeros, poles = self._roots("zeros", val[0]), self._roots("poles", val[1])
                gain = check_finite(self, "sys.zpk gain", val[2])
                if len(zeros) > len(poles):
                    raise self.error(f"sys.zpk must be proper (no more zeros than poles), got "
                                     f"{len(zeros)} > {len(poles)}")
                for nm, r in (("zeros", zeros), ("poles", poles)):
                    if not np.allclose(np.sort_complex(r), np.sort_complex(np.conj(r))):
                        raise self.error(f"sys.zpk {nm} must come in complex-conjugate pairs, got {r.tolist()}")
                num, den = gain * np.real(np.poly(zeros)), np.real(np.poly(poles))
                ss = control.ss(control.tf(num, den))
            else:
                if not isinstance(val, (list, tuple)) or len(val) != 4:
                    raise self.error(f"sys.ss must be [A, B, C, D], got {val!r}")
                ss = control.ss(*self._ss_matrices(val))
        except (ValueError, TypeError, np.linalg.LinAlgError) as e:
            raise self.error(f"sys.{kind}: {e}") from None
        return ss, dt

    def _roots(self, what, value) -> np.ndarray:
        vals = value if isinstance(value, (list, tuple)) else [value]
        out = []
        for v in vals:
            if isinstance(v, str):
                try:
                    c = complex(v.replace(" ", ""))
                except ValueError:
                    raise self.error(f"sys.zpk {what}: cannot read {v!r} as a number like '-1+2j'") from None
            else:
                c = check_finite(self, f"sys.zpk {what}", v)
            if not (math.isfinite(c.real) and math.isfinite(c.imag)):
                raise self.error(f"sys.zpk {what} must be finite, got {v!r}")
            out.append(complex(c))
        return np.array(out, dtype=complex)

    def _ss_matrices(self, val):
        def mat(nm, v):
            try:
                M = np.array(v, dtype=float)
            except (TypeError, ValueError):
                raise self.error(f"sys.ss {nm} must be a matrix of numbers, got {v!r}") from None
            if M.ndim > 2:
                raise self.error(f"sys.ss {nm} must be a matrix, got {M.ndim} dimensions")
            return M
        A, B, C, D = (mat(nm, v) for nm, v in zip("ABCD", val))
        A = A.reshape(0, 0) if A.size == 0 else np.atleast_2d(A)
        nx = A.shape[0]
        if A.shape != (nx, nx):
            raise self.error(f"sys.ss A must be square, got shape {A.shape}")
        if B.ndim < 2:   # a flat list: one input column
            B = B.reshape(nx, -1) if B.size else np.zeros((nx, 1))
        if C.ndim < 2:   # a flat list: one output row
            C = C.reshape(1, nx) if C.size or nx == 0 else np.zeros((1, nx))
        D = np.atleast_2d(D)
        if D.shape == (1, 1) and (C.shape[0], B.shape[1]) != (1, 1):
            D = np.full((C.shape[0], B.shape[1]), D[0, 0])
        if B.shape[0] != nx or C.shape[1] != nx or D.shape != (C.shape[0], B.shape[1]):
            raise self.error(f"sys.ss shapes do not agree: A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape} "
                             f"(need A (n,n), B (n,m), C (p,n), D (p,m))")
        return A, B, C, D

    # ------------------------------------------------------------------ contract
    _COMPILED = ("sysd", "Ad", "Bd", "Cd", "Dd", "generated_source", "scalar_output", "scalar_update", "output",
                 "update")

    def configure(self, dt):
        cached = self._by_dt.get(dt)
        key = None
        if cached is None:               # the same system discretized by another LTI block (a sweep's reloads)
            key = self._discretization_key(dt)
            cached = _DISCRETIZED.get(key)
        if cached is not None:           # compiled at this sample time before: the kernels are still valid
            self.__dict__.update(cached)
            self._by_dt[dt] = cached
            return
        import control
        if self.sys_dt == 0:
            method = "bilinear" if self.method == "tustin" else self.method
            sysd = control.sample_system(self.sys, dt, method=method)
        else:
            if self.sys_dt is not True and not math.isclose(self.sys_dt, dt, rel_tol=1e-9, abs_tol=0.0):
                where = f" {self.name}" if self.name else ""
                raise self.error(f"block{where}: the discrete system has dt = {self.sys_dt} s but the block runs "
                                 f"every {dt} s; give a continuous system (dt: null) or set the block's period so "
                                 f"that its sample time is {self.sys_dt} s")
            sysd = control.ss(self.sys.A, self.sys.B, self.sys.C, self.sys.D, dt)
        A, B, C, D = (np.asarray(M, dtype=float) for M in (sysd.A, sysd.B, sysd.C, sysd.D))
        if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
            raise self.error(f"sys: discretizing with {self.method!r} at dt = {dt} s gives non-finite matrices")
        if not self.feedthrough and np.any(D != 0.0):   # cannot happen by construction; guard the loop check
            raise self.error("internal: discretized D is non-zero but y was declared without feedthrough")
        self.sysd = sysd
        self.Ad, self.Bd, self.Cd, self.Dd = A, B, C, D
        self.generated_source = _lti_kernels(A, B, C, D, self.n_inputs == 1, self.n_outputs == 1)
        self._build()
        self._by_dt[dt] = {k: self.__dict__[k] for k in self._COMPILED}
        _DISCRETIZED[key] = self._by_dt[dt]
        while len(_DISCRETIZED) > _DISCRETIZED_MAX:
            _DISCRETIZED.pop(next(iter(_DISCRETIZED)))

    def _discretization_key(self, dt) -> tuple:
        """What the discretized matrices and kernels depend on: the system's exact bits, its dt, the method."""
        mats = tuple((M.shape, M.tobytes()) for M in
                     (np.asarray(X, dtype=float) for X in (self.sys.A, self.sys.B, self.sys.C, self.sys.D)))
        return (mats, self.sys_dt, self.method, dt)

    def _build(self):
        # the kernels are pure functions of the matrices (no block state), so blocks with one system share them
        ns = _compile(self.generated_source, f"<LTI {self.name or ''} kernels>")
        # instance attributes shadow the class's placeholders; kernels() picks them up
        self.scalar_output, self.scalar_update = ns["scalar_output"], ns["scalar_update"]
        self.output, self.update = ns["output"], ns["update"]

    def init(self, n, rng: MemberStreams):
        if n == 1:
            return tuple(float(v) for v in self.x0)
        return np.tile(self.x0, (n, 1))

    # placeholders until configure() generates the kernels (they also mark the block as stateful)
    def output(self, t, x, u):
        raise RuntimeError("LTI: configure(dt) must be called before running the block")

    def update(self, t, x, u):
        raise RuntimeError("LTI: configure(dt) must be called before running the block")

    # pickling (process pools): generated functions and python-control objects travel as their numbers
    def __getstate__(self):
        state = dict(self.__dict__)
        for k in ("scalar_output", "scalar_update", "output", "update"):
            state.pop(k, None)
        state["_by_dt"] = {}
        for k in ("sys", "sysd"):
            s = state.get(k)
            if s is not None:
                state[k] = (np.array(s.A), np.array(s.B), np.array(s.C), np.array(s.D), s.dt)
        return state

    def __setstate__(self, state):
        import control
        for k in ("sys", "sysd"):
            if state.get(k) is not None:
                state[k] = control.ss(*state[k])
        self.__dict__.update(state)
        if self.generated_source:
            self._build()
