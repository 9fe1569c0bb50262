"""Product (multiply and divide, as Simulink's Product) and Lookup1D (a 1-D lookup table).

Both are stateless and written once, as kernels over one member (the compiled contract of ``sim/block.py``), with
feedthrough from every input.

Division follows IEEE 754 in both backends (plain Python would raise ZeroDivisionError, numba's default error
model too): ``x/0`` is ``+-inf`` with the sign of x times the sign of the zero (``1/-0.0 = -inf``), ``0/0`` and
``nan/0`` are nan. In a diagram, the engine's guard then stops the run at that tick and names the block's output
(``sim/engine.py``), so a division by zero is reported, never silently carried on.
"""

import math
from collections import namedtuple

import numpy as np

from blocks.contact.kernels import lower_bound
from sim.block import Block, Port, check_choice, check_operators, check_vector, kernel_function

__all__ = ["Product", "Lookup1D"]


# ---------------------------------------------------------------------- Product
@kernel_function
def ieee_divide(a, b):
    """a / b with IEEE 754 results for b == 0 (see the module docstring) instead of an exception."""
    if b == 0.0:
        if a == 0.0 or a != a:
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)
    return a / b


#: div1, div2: whether the first two inputs divide (the two-input kernel); divs: every input's, as bools
ProductParams = namedtuple("ProductParams", "div1 div2 divs")


def product2_output(t, x, p, u1, u2):
    y = ieee_divide(1.0, u1) if p.div1 else u1
    return ieee_divide(y, u2) if p.div2 else y * u2


def product_output(t, x, p, *u):
    divs = p.divs
    y = ieee_divide(1.0, u[0]) if divs[0] else u[0]
    for i in range(1, len(u)):
        if divs[i]:
            y = ieee_divide(y, u[i])
        else:
            y = y * u[i]
    return y


class Product(Block):
    """Multiplies and divides its inputs (Simulink's Product, element-wise on scalars).

    ``y_k = o_1(u1_k) o_2 u2_k ... o_n un_k``, evaluated left to right, with ``o_i`` the i-th character of ``ops``:
    ``"*/"`` gives ``y = u1 / u2``, ``"**"`` ``y = u1 * u2``, ``"/"`` ``y = 1 / u1`` and ``"/*"`` ``y = (1/u1) *
    u2``. A leading '/' inverts the first input, as in Simulink. Inputs are ``u1`` .. ``un``, n = ``len(ops)``;
    feedthrough from all of them. No state. Division by zero follows IEEE 754 (module docstring): ``x/0 = +-inf``,
    ``0/0 = nan``, and in a diagram the engine's guard stops the run there, naming this block's output.

    Parameters
    ----------
    ops : str
        One '*' (multiply) or '/' (divide) per input, in input order (an integer n means n '*'); at most 10,000
        inputs.
    """

    outputs = {"y": Port()}
    state_names = ()

    def __init__(self, ops: str | int = "**"):
        self.ops = ops = check_operators(self, "ops", ops, "*/")
        names = tuple(f"u{i + 1}" for i in range(len(ops)))
        self.inputs = {nm: Port() for nm in names}
        self.outputs = {"y": Port(feedthrough=names)}
        self.output_kernel = product2_output if len(ops) == 2 else product_output

    def params(self):
        divs = np.array([ch == "/" for ch in self.ops], dtype=bool)
        return ProductParams(div1=bool(divs[0]), div2=bool(divs[1]) if len(divs) > 1 else False, divs=divs)


# ---------------------------------------------------------------------- Lookup1D
#: breakpoints, values (n each), slopes (n-1: slopes[j] = (values[j+1]-values[j]) / (breakpoints[j+1]-
#: breakpoints[j])), linear: extrapolate linearly (else clamp)
Lookup1DParams = namedtuple("Lookup1DParams", "breakpoints values slopes linear")


def lookup1d_output(t, x, p, u):
    bp, v, s = p.breakpoints, p.values, p.slopes
    last = len(bp) - 1
    if u <= bp[0]:
        if p.linear and u < bp[0]:
            return float(s[0] * (u - bp[0]) + v[0])
        return float(v[0])
    if u >= bp[last]:
        if p.linear and u > bp[last]:
            return float(s[last - 1] * (u - bp[last - 1]) + v[last - 1])
        return float(v[last])
    if u != u:
        return u                      # nan passes through (the engine's guard reports it)
    i = lower_bound(bp, u)            # bp[i-1] < u <= bp[i], 1 <= i <= last
    if bp[i] == u:
        return float(v[i])
    j = i - 1
    return float(s[j] * (u - bp[j]) + v[j])


class Lookup1D(Block):
    """A 1-D lookup table with linear interpolation (Simulink's 1-D Lookup Table, numpy.interp inside the table).

    With breakpoints ``b_0 < b_1 < ... < b_{n-1}`` and values ``v_0 .. v_{n-1}``: at a breakpoint ``y = v_j``
    exactly; for ``b_j < u < b_{j+1}``, ``y = s_j*(u - b_j) + v_j`` with the segment's slope ``s_j = (v_{j+1} -
    v_j)/(b_{j+1} - b_j)`` (numpy.interp's formula, to its bits). Outside the table, ``extrapolation: clamp``
    holds the end value (``y = v_0`` for ``u < b_0``, ``v_{n-1}`` for ``u > b_{n-1}``, as numpy.interp), and
    ``extrapolation: linear`` continues the end segment (``y = s_0*(u - b_0) + v_0`` below,
    ``s_{n-2}*(u - b_{n-2}) + v_{n-2}`` above). A nan input gives nan. Feedthrough from ``u``; no state.

    Parameters
    ----------
    breakpoints : list of float
        The input values of the table, strictly increasing, at least two, in the input's unit.
    values : list of float
        The output at each breakpoint (as many as breakpoints), in the output's unit.
    extrapolation : str
        'clamp' (hold the end values; default) or 'linear' (extend the first and last segments).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(lookup1d_output)

    def __init__(self, breakpoints: list = (0.0, 1.0), values: list = (0.0, 1.0), extrapolation: str = "clamp"):
        bp = check_vector(self, "breakpoints", breakpoints)
        if bp.shape[0] < 2:
            raise self.error(f"breakpoints must hold at least 2 numbers, got {bp.shape[0]}")
        v = check_vector(self, "values", values)
        if v.shape[0] != bp.shape[0]:
            raise self.error(f"values must hold as many numbers as breakpoints ({bp.shape[0]}), got {v.shape[0]}")
        steps = np.diff(bp)
        if not np.all(steps > 0):
            j = int(np.argmin(steps > 0))
            raise self.error(f"breakpoints must be strictly increasing, got breakpoints[{j}] = {bp[j]:g} >= "
                             f"breakpoints[{j + 1}] = {bp[j + 1]:g}")
        with np.errstate(over="ignore", invalid="ignore"):
            slopes = (v[1:] - v[:-1]) / steps
        if not np.all(np.isfinite(slopes)):
            j = int(np.argmin(np.isfinite(slopes)))
            raise self.error(f"the slope between breakpoints[{j}] and breakpoints[{j + 1}] overflows "
                             f"(values {v[j]:g} -> {v[j + 1]:g} over {steps[j]:g})")
        self.extrapolation = check_choice(self, "extrapolation", extrapolation, ("clamp", "linear"))
        for arr in (bp, v, slopes):
            arr.flags.writeable = False        # shared by every run: nobody may write into them
        self.breakpoints, self.values, self._slopes = bp, v, slopes

    def params(self):
        return Lookup1DParams(breakpoints=np.ascontiguousarray(self.breakpoints, dtype=np.float64),
                              values=np.ascontiguousarray(self.values, dtype=np.float64),
                              slopes=np.ascontiguousarray(self._slopes, dtype=np.float64),
                              linear=self.extrapolation == "linear")
