"""Linear blocks: Gain, Sum, UnitDelay, ZeroOrderHold and LTI (a python-control system).

Every block is written once, as kernels over one member (the compiled contract of ``sim/block.py``); the
coefficients are data in ``params()``, so a changed gain or system reuses the compiled code.

:class:`LTI` evaluates ``x+ = A x + B u``, ``y = C x + D u`` term by term, left to right, state terms before input
terms (no matrix product: BLAS may reorder sums or fuse multiply-adds). The general kernels loop over the non-zero
coefficients of each row (a compressed row table in ``params()``: terms with a zero coefficient are left out). A
single-input single-output system of order 1 to 3 (the common plants) has kernels written out term by term over
every coefficient, so the interpreted run stays fast (the row table's loop costs some 8 us a tick interpreted at
order 3, the written-out kernel 0.5 us); a zero coefficient's term there changes at most the sign of a zero
result.
"""

import math
import sys as _sys
import warnings
from collections import namedtuple
from contextlib import contextmanager

import numpy as np

from sim.block import (Block, Port, check_choice, check_finite, check_int, check_operators, check_vector,
                       kernel_function)

__all__ = ["Gain", "Sum", "UnitDelay", "ZeroOrderHold", "LTI"]


# ---------------------------------------------------------------------- Gain
GainParams = namedtuple("GainParams", "k")


def gain_output(t, x, p, u):
    return p.k * u


class Gain(Block):
    """Multiplies its input by a constant.

    ``y_k = k * u_k``. No state.

    Parameters
    ----------
    k : float
        The gain (output unit per input unit).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(gain_output)

    def __init__(self, k: float = 1.0):
        self.k = check_finite(self, "k", k)

    def params(self):
        return GainParams(k=self.k)


# ---------------------------------------------------------------------- Sum
#: neg1..neg3: whether the first three inputs are subtracted (the one- to three-input kernels); signs: every
#: input's sign as +1.0/-1.0 (the kernel of any number of inputs)
SumParams = namedtuple("SumParams", "neg1 neg2 neg3 signs")


# "u1 or -u1, then y = y + u or y - u, left to right" (branches: faster interpreted than multiplying by +-1.0)
def sum1_output(t, x, p, u1):
    return -u1 if p.neg1 else u1


def sum2_output(t, x, p, u1, u2):
    y = -u1 if p.neg1 else u1
    return y - u2 if p.neg2 else y + u2


def sum3_output(t, x, p, u1, u2, u3):
    y = -u1 if p.neg1 else u1
    y = y - u2 if p.neg2 else y + u2
    return y - u3 if p.neg3 else y + u3


def sum_output(t, x, p, *u):
    signs = p.signs
    y = -u[0] if signs[0] < 0.0 else u[0]
    for i in range(1, len(u)):
        if signs[i] < 0.0:
            y = y - u[i]
        else:
            y = y + u[i]
    return y


_SUM_KERNELS = {1: sum1_output, 2: sum2_output, 3: sum3_output}


class Sum(Block):
    """Adds and subtracts its inputs.

    ``y_k = s_1 u1_k + s_2 u2_k + ... + s_n un_k``, evaluated left to right, with ``s_i`` the i-th character of
    ``signs`` (``"+-"``: ``y = u1 - u2``). Inputs are ``u1`` .. ``un``, n = ``len(signs)``. No state.

    Parameters
    ----------
    signs : str
        One '+' or '-' per input, in input order (an integer n means n '+'); at most 10,000 inputs.
    """

    outputs = {"y": Port()}
    state_names = ()

    def __init__(self, signs: str | int = "++"):
        self.signs = signs = check_operators(self, "signs", signs, "+-")
        names = [f"u{i + 1}" for i in range(len(signs))]
        self.inputs = {nm: Port() for nm in names}
        self.outputs = {"y": Port(feedthrough=tuple(names))}
        self.output_kernel = _SUM_KERNELS.get(len(signs), sum_output)

    def params(self):
        neg = [ch == "-" for ch in self.signs[:3]] + [False] * 3
        return SumParams(neg1=neg[0], neg2=neg[1], neg3=neg[2],
                         signs=np.array([-1.0 if ch == "-" else 1.0 for ch in self.signs]))


# ---------------------------------------------------------------------- UnitDelay
UnitDelayParams = namedtuple("UnitDelayParams", "m")


def unit_delay_output(t, x, p, u):
    return x[0]


def unit_delay_update(t, x, p, u):
    x[0] = u


def unit_delay_vector_output(t, x, p, u):
    return np.copy(x[0:p.m])       # a new array: the state row is the engine's


def unit_delay_vector_update(t, x, p, u):
    for i in range(p.m):
        x[i] = float(u[i])


class UnitDelay(Block):
    """Delays its input by one sample.

    ``y_k = x_k``, ``x_{k+1} = u_k``, ``x_0 = initial``; so ``y_k = u_{k-1}``, no feedthrough (it breaks
    algebraic loops). A list ``initial`` makes ``u`` and ``y`` vector ports of that length. State: ``x`` (the
    stored sample), or ``x0`` .. ``x{m-1}`` for a vector of length m.

    Parameters
    ----------
    initial : float or list of float
        Output at the first tick, ``y_0``.
    """

    output_kernel = staticmethod(unit_delay_output)
    update_kernel = staticmethod(unit_delay_update)

    def __init__(self, initial: float | list = 0.0):
        if isinstance(initial, (list, tuple, np.ndarray)):
            self.initial = check_vector(self, "initial", initial)
            shape = self.initial.shape
            self.state_names = tuple(f"x{i}" for i in range(shape[0]))
            self.output_kernel = unit_delay_vector_output
            self.update_kernel = unit_delay_vector_update
        else:
            self.initial = check_finite(self, "initial", initial)
            shape = ()
            self.state_names = ("x",)
        self.inputs = {"u": Port(shape=shape)}
        self.outputs = {"y": Port(shape=shape, feedthrough=())}

    def params(self):
        return UnitDelayParams(m=len(self.state_names))

    def init(self, n, rng=None):
        return np.tile(np.atleast_1d(np.asarray(self.initial, dtype=float)), (n, 1))


# ---------------------------------------------------------------------- ZeroOrderHold
ZeroOrderHoldParams = namedtuple("ZeroOrderHoldParams", "")


def zoh_output(t, x, p, u):
    return u


class ZeroOrderHold(Block):
    """Samples its input every ``period`` base steps and holds it in between.

    ``y_k = u_{k_j}`` with ``k_j`` the block's latest tick (``k_j = offset + j*period <= k``). The block itself is
    the identity; the hold between its ticks is the engine's (every slower block's outputs hold). Its rate comes
    from its ``period`` and ``offset`` attributes, which these parameters set. No state.

    Parameters
    ----------
    period : int
        Sample time in base steps of the diagram (>= 1).
    offset : int
        First tick at which it samples, in base steps (0 <= offset < period).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(zoh_output)

    def __init__(self, period: int = 1, offset: int = 0):
        self.period = check_int(self, "period", period, minimum=1)
        self.offset = check_int(self, "offset", offset, minimum=0)
        if self.offset >= self.period:
            raise self.error(f"offset must be < period, got {self.offset} >= {self.period}")

    def params(self):
        return ZeroOrderHoldParams()


# ---------------------------------------------------------------------- LTI
_METHODS = ("zoh", "foh", "tustin", "bilinear", "euler", "backward_diff")
#: methods whose discrete D is non-zero for a strictly proper continuous system (C B != 0)
_IMPLICIT = ("foh", "tustin", "bilinear", "backward_diff")

#: the general kernels' data: row r of the table is x_r+ (r < nx) or y_{r-nx}; its terms are ptr[r]..ptr[r+1]-1,
#: term k being coef[k] * (x[var[k]] if var[k] < nx else u[var[k] - nx]), the non-zero coefficients only, state
#: terms first, each part in column order
LTIParams = namedtuple("LTIParams", "nx ny ptr var coef")
#: order 1, one input and one output, every coefficient: x+ = a x + b u, y = c x (+ d u)
LTI1Params = namedtuple("LTI1Params", "a b c d")
#: order 2, one input and one output, every coefficient: x+ = A x + B u, y = C x (+ d u)
LTI2Params = namedtuple("LTI2Params", "a00 a01 a10 a11 b0 b1 c0 c1 d")
#: order 3, one input and one output, every coefficient
LTI3Params = namedtuple("LTI3Params", "a00 a01 a02 a10 a11 a12 a20 a21 a22 b0 b1 b2 c0 c1 c2 d")


@kernel_function
def lti_row_scalar_input(x, p, r, u):
    """Row ``r`` of the table for a scalar input ``u``: its terms summed left to right (0.0 if it has none)."""
    ptr, var, coef, nx = p.ptr, p.var, p.coef, p.nx
    start, stop = ptr[r], ptr[r + 1]
    if start == stop:
        return 0.0
    j = var[start]
    acc = coef[start] * (x[j] if j < nx else u)
    for k in range(start + 1, stop):
        j = var[k]
        acc = acc + coef[k] * (x[j] if j < nx else u)
    return float(acc)


@kernel_function
def lti_row_vector_input(x, p, r, u):
    """Row ``r`` of the table for a vector input ``u``."""
    ptr, var, coef, nx = p.ptr, p.var, p.coef, p.nx
    start, stop = ptr[r], ptr[r + 1]
    if start == stop:
        return 0.0
    j = var[start]
    acc = coef[start] * (x[j] if j < nx else u[j - nx])
    for k in range(start + 1, stop):
        j = var[k]
        acc = acc + coef[k] * (x[j] if j < nx else u[j - nx])
    return float(acc)


def lti_output_ss(t, x, p, u):
    return lti_row_scalar_input(x, p, p.nx, u)


def lti_output_vs(t, x, p, u):
    return lti_row_vector_input(x, p, p.nx, u)


def lti_output_sv(t, x, p, u):
    nx = p.nx
    y = np.empty(p.ny)
    for i in range(p.ny):
        y[i] = lti_row_scalar_input(x, p, nx + i, u)
    return y


def lti_output_vv(t, x, p, u):
    nx = p.nx
    y = np.empty(p.ny)
    for i in range(p.ny):
        y[i] = lti_row_vector_input(x, p, nx + i, u)
    return y


def lti_update_s(t, x, p, u):
    """x+ into the scratch slots nx..2nx-1 (every row reads the old x), then copied back."""
    nx = p.nx
    for i in range(nx):
        x[nx + i] = lti_row_scalar_input(x, p, i, u)
    for i in range(nx):
        x[i] = x[nx + i]


def lti_update_v(t, x, p, u):
    nx = p.nx
    for i in range(nx):
        x[nx + i] = lti_row_vector_input(x, p, i, u)
    for i in range(nx):
        x[i] = x[nx + i]


def lti1_output(t, x, p, u):
    return p.c * x[0]


def lti1_output_d(t, x, p, u):
    return p.c * x[0] + p.d * u


def lti1_update(t, x, p, u):
    x[0] = p.a * x[0] + p.b * u


def lti2_output(t, x, p, u):
    return p.c0 * x[0] + p.c1 * x[1]


def lti2_output_d(t, x, p, u):
    return p.c0 * x[0] + p.c1 * x[1] + p.d * u


def lti2_update(t, x, p, u):
    x0 = x[0]
    x1 = x[1]
    x[0] = p.a00 * x0 + p.a01 * x1 + p.b0 * u
    x[1] = p.a10 * x0 + p.a11 * x1 + p.b1 * u


def lti3_output(t, x, p, u):
    return p.c0 * x[0] + p.c1 * x[1] + p.c2 * x[2]


def lti3_output_d(t, x, p, u):
    return p.c0 * x[0] + p.c1 * x[1] + p.c2 * x[2] + p.d * u


def lti3_update(t, x, p, u):
    x0 = x[0]
    x1 = x[1]
    x2 = x[2]
    x[0] = p.a00 * x0 + p.a01 * x1 + p.a02 * x2 + p.b0 * u
    x[1] = p.a10 * x0 + p.a11 * x1 + p.a12 * x2 + p.b1 * u
    x[2] = p.a20 * x0 + p.a21 * x1 + p.a22 * x2 + p.b2 * u


#: the written-out kernels of a single-input single-output system, by order: params, output (no D), output
#: (with D), update
_WRITTEN_OUT = {1: (LTI1Params, lti1_output, lti1_output_d, lti1_update),
                2: (LTI2Params, lti2_output, lti2_output_d, lti2_update),
                3: (LTI3Params, lti3_output, lti3_output_d, lti3_update)}


def _lti_table(A, B, C, D) -> LTIParams:
    """The general kernels' row table of (A, B, C, D) (see :data:`LTIParams`)."""
    nx = A.shape[0]
    ptr, var, coef = [0], [], []
    for M, N in [(A[i], B[i]) for i in range(nx)] + [(C[i], D[i]) for i in range(C.shape[0])]:
        for j, c in enumerate(M):
            if c != 0.0:
                var.append(j)
                coef.append(float(c))
        for j, c in enumerate(N):
            if c != 0.0:
                var.append(nx + j)
                coef.append(float(c))
        ptr.append(len(var))
    return LTIParams(nx=int(nx), ny=int(C.shape[0]), ptr=np.array(ptr, dtype=np.int64),
                     var=np.array(var, dtype=np.int64), coef=np.array(coef, dtype=np.float64))


@contextmanager
def _checked_numerics(block, what: str):
    """Run a conversion or a discretization whose results are checked for finiteness afterwards, without its
    numerical warnings reaching the terminal: overflow and invalid-value warnings (numpy's and scipy's) give
    non-finite matrices, refused by that check with the parameter named; scipy's BadCoefficients (a numerator
    near zero after normalizing, as with a gain of 1e-15; only python-control's conversion of a system object
    emits it) is spurious here, the realization stays exact; an ill-conditioned solve (LinAlgWarning) would give
    meaningless matrices, so it is refused as a ParameterError. Any other warning is passed on. The warning
    classes are those of scipy's modules already imported (one that is not imported warned nothing), so this
    imports neither scipy.linalg nor scipy.signal."""
    with warnings.catch_warnings(record=True) as caught, np.errstate(all="ignore"):
        warnings.simplefilter("always")
        yield
    linalg, signal = _sys.modules.get("scipy.linalg"), _sys.modules.get("scipy.signal")
    ill = (linalg.LinAlgWarning,) if linalg is not None else ()
    spurious = (RuntimeWarning,) + ((signal.BadCoefficients,) if signal is not None else ())
    for w in caught:
        if ill and issubclass(w.category, ill):
            raise block.error(f"sys: {what} is ill-conditioned ({w.message}); the result would be meaningless "
                              f"(rescale the system's coefficients)")
        if not issubclass(w.category, spurious):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


# ---------------------------------------------------------------------- LTI numerics without python-control
# python-control 0.10 without slycot realizes a transfer function through scipy.signal.tf2ss and discretizes
# through scipy.signal.cont2discrete. These functions are those algorithms, operation for operation (so the
# matrices are the very same bits; tests/test_hardening.py checks them against python-control), on numpy and
# scipy.linalg only: importing python-control costs some 1.5 s (matplotlib, scipy.signal), scipy.linalg 0.2 s.
def tf_to_ss(num, den) -> tuple:
    """(A, B, C, D) of the single-input single-output transfer function num/den (coefficients in descending
    powers), as ``control.ss(control.tf(num, den))``: a zero numerator is the static gain 0; a static num/den
    (both constants) has no state; otherwise the controllable canonical form of scipy's ``tf2ss`` after its
    ``normalize`` (den[0] scaled to 1; leading numerator coefficients within 1e-14 of zero dropped)."""
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size == 0:
        raise ValueError("the denominator must not be zero")
    if num.size == 0:                          # python-control: a zero numerator makes the denominator 1
        num, den = np.zeros(1), np.ones(1)
    if num.size > den.size:
        raise ValueError("transfer function is non-proper; can't convert to StateSpace system")
    if num.size == 1 and den.size == 1:        # static: no state
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[0] / den[0]]])
    num, den = num / den[0], den / den[0]      # scipy.signal.normalize
    lead = 0
    while lead < num.size and abs(num[lead]) <= 1e-14:
        lead += 1
    if lead:
        num = num[min(lead, num.size - 1):]
    K = den.size                               # scipy.signal.tf2ss, controller canonical form
    num = np.hstack((np.zeros(K - num.size), num))
    A = np.r_[-np.array([den[1:]]), np.eye(K - 2, K - 1)]
    B = np.eye(K - 1, 1)
    C = np.atleast_2d(num[1:] - num[0] * den[1:])
    D = np.array([[num[0]]])
    return A, B, C, D


def discretize(A, B, C, D, dt: float, method: str) -> tuple:
    """(Ad, Bd, Cd, Dd): the continuous (A, B, C, D) at the sample time ``dt`` by ``method`` ('zoh', 'foh',
    'tustin'/'bilinear', 'euler', 'backward_diff'), as ``control.sample_system`` (scipy's ``cont2discrete``):
    zoh and foh by the matrix exponential of the augmented matrix, the others by the generalized bilinear
    transformation with alpha 0.5, 0 and 1."""
    from scipy import linalg
    if method == "zoh":
        n, m = A.shape[0], B.shape[1]
        em = np.vstack((np.hstack((A, B)), np.zeros((m, n + m))))
        ms = linalg.expm(dt * em)[:n, :]
        return ms[:, 0:n], ms[:, n:], C, D
    if method == "foh":
        n, m = A.shape[0], B.shape[1]
        em_upper = linalg.block_diag(np.block([A, B]) * dt, np.eye(m))
        em = np.block([[em_upper], [np.zeros((m, n + 2 * m))]])
        ms = linalg.expm(em)
        ms11, ms12, ms13 = ms[:n, 0:n], ms[:n, n:n + m], ms[:n, n + m:]
        return ms11, ms12 - ms13 + ms11 @ ms13, C, D + C @ ms13
    alpha = {"tustin": 0.5, "bilinear": 0.5, "euler": 0.0, "backward_diff": 1.0}[method]
    ima = np.eye(A.shape[0]) - alpha * dt * A
    ad = linalg.solve(ima, np.eye(A.shape[0]) + (1.0 - alpha) * dt * A)
    bd = linalg.solve(ima, dt * B)
    cd = linalg.solve(ima.transpose(), C.transpose()).transpose()
    return ad, bd, cd, D + alpha * np.dot(C, bd)


def _control_system(sys):
    """The python-control module if ``sys`` is one of its TransferFunction or StateSpace objects (whoever made
    it imported python-control), else None; never imports python-control itself."""
    control = _sys.modules.get("control")
    if control is not None and isinstance(sys, (control.TransferFunction, control.StateSpace)):
        return control
    return None


#: discretizations shared by every LTI block (key: :meth:`LTI._discretization_key`): a sweep reloads its diagram
#: per point, and discretizing the same system again costs ~10 ms each time
_DISCRETIZED: dict = {}
_DISCRETIZED_MAX = 256


class LTI(Block):
    """A linear time-invariant system, from python-control or from YAML.

    ``x_{k+1} = Ad x_k + Bd u_k``, ``y_k = Cd x_k + Dd u_k``, ``x_0 = x0``, where (Ad, Bd, Cd, Dd) is the system
    itself if it is discrete (its dt must equal the block's sample time) or, if it is continuous, its
    discretization at the block's sample time by ``method`` (``control.sample_system``). A transfer function is
    first converted to state space (``control.ss``; TF arithmetic loses accuracy at 1 ms sampling); the state is
    that realization's. Both are python-control's algorithms computed with numpy and scipy.linalg (the same
    matrices): python-control is imported only for a system object of its own, or when ``sys`` or ``sysd`` is
    read. ``y`` has feedthrough from ``u`` only if Dd can be non-zero (D != 0, or a method other
    than zoh/euler), so a loop through a strictly proper, zoh-discretized plant is not an algebraic loop.
    Single input/output: scalar ports ``u``, ``y``; m inputs or p outputs make them vector ports of that length.
    After ``configure``, ``sysd`` is the discrete python-control StateSpace that runs and ``Ad``, ``Bd``, ``Cd``,
    ``Dd`` its matrices.

    State: ``x0`` .. ``x{n-1}``, the realization's state (n = its order). A system of order 1 to 3 with one
    input and one output has just these; any other adds ``next_x0`` .. ``next_x{n-1}``, scratch slots where the
    update puts x+ before copying it (every row reads the old x).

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
        with _checked_numerics(self, "converting the system to state space"):
            (A, B, C, D), self.sys_dt, self._sys_obj = self._parse(sys)     # dt: 0, a float or True
        A, B, C, D = (np.asarray(M, dtype=float) for M in (A, B, C, D))
        self._abcd = (A, B, C, D)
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
            with np.errstate(all="ignore"):     # a product beyond floats is inf or NaN, != 0: feedthrough kept
                for _ in range(self.order):
                    feed = feed or bool(np.any(C @ M != 0.0))
                    M = A @ M
        self.feedthrough = feed
        ishape = () if self.n_inputs == 1 else (self.n_inputs,)
        oshape = () if self.n_outputs == 1 else (self.n_outputs,)
        self.inputs = {"u": Port(shape=ishape)}
        self.outputs = {"y": Port(shape=oshape, feedthrough=("u",) if feed else ())}
        self._sysd_box = None
        self._params = None
        # sample time -> discretized matrices and params; shared by the engine's per-compile copies of this block
        self._by_dt: dict = {}
        self._choose_kernels()

    # ------------------------------------------------------------------ parameters
    def _parse(self, sys):
        """((A, B, C, D), dt, the python-control StateSpace given or None) of the ``sys`` parameter. A mapping
        from a file is converted with numpy alone (:func:`tf_to_ss`); python-control is used only for an object
        of its own."""
        control = _control_system(sys)
        if control is not None:
            if sys.isctime():
                dt = 0
            else:
                dt = True if sys.dt is True or sys.dt is None else float(sys.dt)
            try:
                ss = control.ss(sys) if isinstance(sys, control.TransferFunction) else sys
            except (ValueError, TypeError, np.linalg.LinAlgError) as e:
                raise self.error(f"sys: cannot convert to state space: {e}") from None
            return (ss.A, ss.B, ss.C, ss.D), dt, ss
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
                abcd = tf_to_ss(num, den)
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
                abcd = tf_to_ss(num, den)
            else:
                if not isinstance(val, (list, tuple)) or len(val) != 4:
                    raise self.error(f"sys.ss must be [A, B, C, D], got {val!r}")
                abcd = self._ss_matrices(val)
        except (ValueError, TypeError, np.linalg.LinAlgError) as e:
            raise self.error(f"sys.{kind}: {e}") from None
        return abcd, dt, None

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
    _COMPILED = ("_sysd_box", "Ad", "Bd", "Cd", "Dd", "_params")

    def _choose_kernels(self):
        """Kernels and state layout from the structure: order, port shapes, feedthrough."""
        n, siso = self.order, self.n_inputs == 1 and self.n_outputs == 1
        names = tuple(f"x{i}" for i in range(n))
        if siso and n in _WRITTEN_OUT:
            _, out, out_d, upd = _WRITTEN_OUT[n]
            self.state_names = names
            self.output_kernel = out_d if self.feedthrough else out
            self.update_kernel = upd
            return
        self.state_names = names + tuple(f"next_x{i}" for i in range(n))
        vin, vout = self.n_inputs != 1, self.n_outputs != 1
        self.output_kernel = {(False, False): lti_output_ss, (True, False): lti_output_vs,
                              (False, True): lti_output_sv, (True, True): lti_output_vv}[vin, vout]
        self.update_kernel = None if n == 0 else (lti_update_v if vin else lti_update_s)

    def _make_params(self, A, B, C, D):
        if self.n_inputs == 1 and self.n_outputs == 1 and self.order in _WRITTEN_OUT:
            return _WRITTEN_OUT[self.order][0](*(float(v) for v in (*A.ravel(), *B.ravel(), *C.ravel(), *D.ravel())))
        return _lti_table(A, B, C, D)

    def configure(self, dt):
        cached = self._by_dt.get(dt)
        key = None
        if cached is None:               # the same system discretized by another LTI block (a sweep's reloads)
            key = self._discretization_key(dt)
            cached = _DISCRETIZED.get(key)
        if cached is not None:           # discretized at this sample time before
            self.__dict__.update(cached)
            self._by_dt[dt] = cached
            return
        if self.sys_dt == 0:
            with _checked_numerics(self, f"discretizing with {self.method!r} at dt = {dt} s"):
                sysd = discretize(*self._abcd, dt, self.method)
        else:
            if self.sys_dt is not True and not math.isclose(self.sys_dt, dt, rel_tol=1e-9, abs_tol=0.0):
                where = f" {self.name}" if self.name else ""
                raise self.error(f"block{where}: the discrete system has dt = {self.sys_dt} s but the block runs "
                                 f"every {dt} s; give a continuous system (dt: null) or set the block's period so "
                                 f"that its sample time is {self.sys_dt} s")
            sysd = self._abcd
        A, B, C, D = (np.asarray(M, dtype=float) for M in sysd)
        if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
            raise self.error(f"sys: discretizing with {self.method!r} at dt = {dt} s gives non-finite matrices")
        if not self.feedthrough and np.any(D != 0.0):   # cannot happen by construction; guard the loop check
            raise self.error("internal: discretized D is non-zero but y was declared without feedthrough")
        self._sysd_box = {"dt": dt, "ss": None}      # the python-control object, made when asked for
        self.Ad, self.Bd, self.Cd, self.Dd = A, B, C, D
        self._params = self._make_params(A, B, C, D)
        self._by_dt[dt] = {k: self.__dict__[k] for k in self._COMPILED}
        _DISCRETIZED[key] = self._by_dt[dt]
        while len(_DISCRETIZED) > _DISCRETIZED_MAX:
            _DISCRETIZED.pop(next(iter(_DISCRETIZED)))

    def _discretization_key(self, dt) -> tuple:
        """What the discretized matrices depend on: the system's exact bits, its dt, the method."""
        mats = tuple((M.shape, M.tobytes()) for M in self._abcd)
        return (mats, self.sys_dt, self.method, dt)

    def params(self):
        if self._params is None:
            raise self.error("configure(dt) must be called before running the block")
        return self._params

    def init(self, n, rng=None):
        x = np.zeros((n, len(self.state_names)))
        x[:, :self.order] = self.x0
        return x

    # ------------------------------------------------------------------ python-control views
    @property
    def sys(self):
        """The system as a python-control StateSpace: the object given, else made (importing python-control)
        from the realization of the YAML form, continuous (``sys_dt`` holds the dt it was given with)."""
        if self._sys_obj is None:
            import control
            self._sys_obj = control.ss(*self._abcd)
        return self._sys_obj

    @property
    def sysd(self):
        """The discrete python-control StateSpace that runs (after ``configure``; None before), made when first
        asked for (importing python-control) and shared by the blocks that share the discretization."""
        box = self._sysd_box
        if box is None:
            return None
        if box["ss"] is None:
            import control
            box["ss"] = control.ss(self.Ad, self.Bd, self.Cd, self.Dd, box["dt"])
        return box["ss"]

    # pickling (process pools): python-control objects are left out (made again from the numbers when asked for)
    def __getstate__(self):
        state = dict(self.__dict__)
        state["_by_dt"] = {}
        state["_sys_obj"] = None
        if state.get("_sysd_box") is not None:
            state["_sysd_box"] = {"dt": state["_sysd_box"]["dt"], "ss": None}
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
