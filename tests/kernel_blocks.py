"""Small blocks written to the compiled contract, for the engine's tests (importable by name, so numba's cache
keys them the same way in every process)."""

from collections import namedtuple

import numpy as np

from sim.block import Block, Port, kernel_function

LagParams = namedtuple("LagParams", "a b")


def lag_output(t, x, p, u):
    return x[0]


def lag_update(t, x, p, u):
    x[0] = p.a * x[0] + p.b * u


class Lag(Block):
    """y_k = x_k, x_{k+1} = a x_k + b u_k (a first-order discrete plant, no feedthrough)."""
    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=())}
    state_names = ("y",)
    output_kernel = staticmethod(lag_output)
    update_kernel = staticmethod(lag_update)

    def __init__(self, a=0.99, b=0.01, x0=0.0):
        self.a, self.b, self.x0 = float(a), float(b), float(x0)

    def init(self, n, rng):
        x = np.zeros((n, 1))
        x[:, 0] = self.x0 + rng.normal(scale=0.1)      # a per-member random initial state
        return x

    def params(self):
        return LagParams(self.a, self.b)


NoisyParams = namedtuple("NoisyParams", "std")


@kernel_function
def _scaled(w, std):
    return std * w


def noisy_output(t, x, p, w, u):
    return u + _scaled(w[0], p.std), np.array([w[0], w[1]]), w[0] > 0.0


class Noisy(Block):
    """y = u + std*w0; also the draws as a vector and a flag: two draws per tick (normal or uniform)."""
    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",)), "w": Port(shape=(2,), feedthrough=()),
               "positive": Port(dtype=bool, feedthrough=())}
    state_names = ()
    draws_per_tick = 2
    output_kernel = staticmethod(noisy_output)

    def __init__(self, std=0.01, kind="normal"):
        self.std, self.draw_kind = float(std), kind

    def params(self):
        return NoisyParams(self.std)


CounterParams = namedtuple("CounterParams", "fail_at nan_at nan_member")


def counter_output(t, x, p):
    if x[0] >= p.fail_at:
        raise ValueError("the counter failed")
    if x[0] >= p.nan_at and (p.nan_member < 0 or x[1] == p.nan_member):
        return np.nan
    return x[0]


def counter_update(t, x, p):
    x[0] = x[0] + 1.0


class Counter(Block):
    """Counts its updates; raises at count ``fail_at``; outputs NaN from count ``nan_at`` (in member
    ``nan_member`` only, or all when -1)."""
    outputs = {"y": Port(feedthrough=())}
    state_names = ("count", "member")
    output_kernel = staticmethod(counter_output)
    update_kernel = staticmethod(counter_update)

    def __init__(self, fail_at=1e300, nan_at=1e300, nan_member=-1):
        self.fail_at, self.nan_at, self.nan_member = float(fail_at), float(nan_at), float(nan_member)

    def init(self, n, rng):
        x = np.zeros((n, 2))
        x[:, 1] = rng.members
        return x

    def params(self):
        return CounterParams(self.fail_at, self.nan_at, self.nan_member)


def untypable_output(t, x, p, u):
    return int.from_bytes(b"\x01", "little") * u       # fine in Python, outside what numba compiles


class Untypable(Block):
    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(untypable_output)


class PythonOnly(Block):
    """An interpreted-only block (the older contract), as a plugin might write it."""
    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}

    def output(self, t, x, u):
        return 2.0 * u
