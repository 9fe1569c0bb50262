"""Errors that reach the user as one line.

Every mistake a user can make (a malformed diagram file, an unknown block or port, a bad parameter, a missing data
file, an algebraic loop) raises a :class:`UserError`. The command line prints ``str(error)`` on one line and exits
with code 2; Python callers can catch it. ``where`` says where (``file:line:col``, a key path, ``block.port``) and
``message`` what was expected.
"""

from __future__ import annotations


class UserError(Exception):
    """A mistake in the user's input. ``str(e)`` is one line: ``where: message``."""

    exit_code = 2

    def __init__(self, message: str, where: str | None = None):
        self.message = message
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)

    def at(self, where: str) -> "UserError":
        """The same error with a location prefixed (innermost last): ``outer: inner: message``."""
        inner = f"{self.where}: {self.message}" if self.where else self.message
        err = type(self)(inner, where)
        err.__dict__.update({k: v for k, v in self.__dict__.items() if k not in ("message", "where")})
        return err


class ParameterError(UserError):
    """A block parameter is invalid (raised by block constructors)."""


class DiagramError(UserError):
    """The diagram does not wire up: unknown port, unconnected input, algebraic loop, shape mismatch."""


class DataError(UserError):
    """A data file is missing, unreadable or holds bad values."""


class SimulationError(UserError):
    """The run stopped (NaN/Inf in a signal). ``result`` holds what was computed up to the stop."""

    def __init__(self, message: str, where: str | None = None, result=None):
        super().__init__(message, where)
        self.result = result


class BlockFailure(SimulationError):
    """A block raised an exception during a run; the message names the block path, the tick and the time, and
    the original exception is chained (``__cause__``; ``graspsim --debug`` prints its traceback)."""


class RunInterrupted(SimulationError):
    """The run was interrupted (Ctrl-C) and stopped at the end of a chunk; ``result`` holds the ticks computed."""

    exit_code = 130


def did_you_mean(word, options, cutoff: float = 0.6) -> str:
    """``"; did you mean X?"`` for the option nearest to ``word``, or ``""`` when none is near."""
    import difflib
    near = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=cutoff)
    return f"; did you mean {near[0]}?" if near else ""
