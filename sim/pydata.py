"""Run results in the PyData stack: a pandas DataFrame or an xarray Dataset of a :class:`sim.results.RunResult`.

    r = sim.run(d)                                  # or sim.results.load("runs/pid-step")
    df = r.to_pandas()                              # df["plant.y"], indexed by t (s)
    ds = r.to_xarray()                              # ds["plant.y"].sel(member=0), ds["plant.y"].attrs["units"]

pandas and xarray are optional dependencies, installed with ``pip install 'graspsim[pydata]'``; they are imported
only inside :func:`to_pandas` and :func:`to_xarray`, and a missing one raises a :class:`sim.errors.UserError`
naming that command. A results folder read back with :func:`sim.results.load` converts exactly like the run that
wrote it: ``summary.json`` brings back the members, the units and the run info.

Layouts (``K`` ticks, ``n`` members; a component label is the one :func:`sim.results.components` gives, ``plant.y``
for a scalar signal, ``hand.obj[0]`` ... for a vector, ``name[i,j]`` for a higher-rank signal):

- :func:`to_pandas`, a single run: one row per tick, indexed by ``t`` (s), one column per component label.
- :func:`to_pandas`, an ensemble: long format, ``n * K`` rows (member after member, each in time order), columns
  ``member`` (the member's ensemble index), ``t`` (s), then one column per component label.
- :func:`to_xarray`: dims ``member`` (always, length 1 for a single run) and ``time``, one variable per signal
  named as logged (``ds["plant.y"]``), a vector signal with one more dim ``<signal>_component`` between them.

Values keep their dtype (a bool signal stays bool). Units: ``result.info["units"]`` (signal -> unit), which
:func:`sim.run` fills from the diagram file's ``units:`` and the output ports' declared units, and summary.json
records.
"""

from __future__ import annotations

import importlib

import numpy as np

from .errors import DataError, UserError
from .results import components

#: the pip command that installs the optional dependencies of this module
INSTALL = "pip install 'graspsim[pydata]'"

#: keys of ``result.info`` copied into the attrs of a Dataset (and a DataFrame) when they hold a str or a number
RUN_ATTRS = ("diagram", "seed", "dt", "duration", "ensemble", "n_members", "ticks", "log_every", "log_dt", "backend",
             "stopped")


def to_pandas(result):
    """The logged signals of ``result`` as a :class:`pandas.DataFrame`.

    result: a :class:`sim.results.RunResult`, from :func:`sim.run` or :func:`sim.results.load`.

    Returns, for a single run (``result.n_members == 1``), a DataFrame with one row per tick, indexed by the time
    ``t`` (s, the index's name), and one column per scalar component of every signal, labelled as
    :meth:`RunResult.components` labels them (``plant.y``; ``hand.obj[0]``, ``hand.obj[1]``, ... for a vector
    signal), in the order of ``result.names``. For an ensemble, the long format: one row per member and tick
    (member after member, each in time order), a default integer index, and the columns ``member`` (the member's
    ensemble index: ``result.info["members"]``, else ``0 .. n-1``), ``t`` (s), then one column per component as
    above; ``df.set_index(["member", "t"])`` makes it a two-level index, ``df.groupby("member")`` iterates over
    the members. Each column keeps the dtype of its signal (bool stays bool).

    ``df.attrs["units"]`` maps each column with a known unit to it (``t``: ``s``; the signals' from
    ``result.info["units"]``); ``df.attrs`` also holds the run info of :data:`RUN_ATTRS` found in ``result.info``
    (``seed``, ``dt``, ``diagram``: the diagram's title, ...).

    Raises :class:`sim.errors.UserError` when pandas is not installed (the message names the pip command), and
    :class:`sim.errors.DataError` when a signal's shape does not match the time vector and the number of members.
    """
    pd, t, n, members, units = _start(result, "pandas", "RunResult.to_pandas()")
    columns, column_units = {}, {"t": "s"}
    for name, value in result.signals.items():
        _check_shape(name, value, n, len(t))
        for label, series in components(name, value, n):
            columns[label] = np.asarray(series).reshape(-1)     # an ensemble's (n, K) member after member
            if units.get(name):
                column_units[label] = units[name]
    if n == 1:
        df = pd.DataFrame(columns, index=pd.Index(t, name="t"))
    else:
        df = pd.DataFrame({"member": np.repeat(np.asarray(members, dtype=np.int64), len(t)),
                           "t": np.tile(t, n), **columns})
    df.attrs.update(_run_attrs(result))
    df.attrs["units"] = column_units
    return df


def to_xarray(result):
    """The logged signals of ``result`` as an :class:`xarray.Dataset`.

    result: a :class:`sim.results.RunResult`, from :func:`sim.run` or :func:`sim.results.load`.

    Returns a Dataset with

    - dims ``member`` and ``time``. ``member`` is always there, of length 1 for a single run, so code written for
      an ensemble runs unchanged on a single run (``ds.isel(member=0)`` or ``ds.squeeze("member")`` drops it);
    - coordinates ``member`` (the ensemble index of each member: ``result.info["members"]``, else ``0 .. n-1``)
      and ``time`` (``result.t``, s; its attrs ``units: s``);
    - one data variable per logged signal, named as logged (``ds["plant.y"]``; the dot rules out attribute access,
      ``ds.plant``), of dims ``(member, time)`` for a scalar signal and ``(member, <signal>_component, time)`` for a
      vector one (``hand.obj_component``, with coordinate ``0 .. size-1``; a signal of rank r > 1 gets the dims
      ``<signal>_component0`` ... ``<signal>_component{r-1}``). Values keep their dtype (a bool signal stays bool);
      ``attrs["units"]`` is the signal's unit when ``result.info["units"]`` gives one (absent otherwise);
    - Dataset attrs: the run info of :data:`RUN_ATTRS` found in ``result.info`` that is a str or a number
      (``diagram``: the diagram's title, ``seed``, ``dt`` in s, ``duration``, ``ensemble``, ``n_members``,
      ``ticks`` simulated, ``log_every`` and ``log_dt`` when only every log_every-th tick was kept, ``backend``,
      and ``stopped`` when the run stopped early).

    The arrays are not copied where numpy can avoid it (a single run's signals get a leading member axis of
    length 1, a view).

    Raises :class:`sim.errors.UserError` when xarray is not installed (the message names the pip command), and
    :class:`sim.errors.DataError` when a signal's shape does not match the time vector and the number of members.
    """
    xr, t, n, members, units = _start(result, "xarray", "RunResult.to_xarray()")
    coords = {"member": ("member", np.asarray(members, dtype=np.int64)),
              "time": ("time", t, {"units": "s", "long_name": "time"})}
    variables = {}
    for name, value in result.signals.items():
        v = _check_shape(name, value, n, len(t))
        if n == 1:
            v = v[np.newaxis]
        inner = v.shape[1:-1]
        comp_dims = [f"{name}_component"] if len(inner) == 1 else [f"{name}_component{i}" for i in range(len(inner))]
        for dim, size in zip(comp_dims, inner):
            coords[dim] = (dim, np.arange(size))
        variables[name] = xr.Variable(("member", *comp_dims, "time"), v,
                                      {"units": units[name]} if units.get(name) else {})
    return xr.Dataset(variables, coords=coords, attrs=_run_attrs(result))


# ---------------------------------------------------------------------- helpers
def _start(result, module: str, what: str):
    """(the imported ``module``, time vector, number of members, their indices, signal -> unit) of a conversion."""
    lib = _require(module, what)
    n, members = _members(result)
    return lib, np.asarray(result.t), n, members, dict(result.info.get("units") or {})


def _require(module: str, what: str):
    """Import ``module`` or raise a one-line UserError naming the pip command that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        missing = isinstance(e, ModuleNotFoundError) and (e.name or module).split(".")[0] == module
        why = "is not installed" if missing else f"cannot be imported ({type(e).__name__}: {e})".replace("\n", " ")
        raise UserError(f"{what} needs {module}, which {why}; install it with: {INSTALL}") from None


def _members(result) -> tuple[int, list[int]]:
    """(number of members, their ensemble indices)."""
    n = result.n_members
    members = result.info.get("members")
    if members is None:
        return n, list(range(n))
    members = [int(m) for m in members]
    if len(members) != n:
        raise DataError(f"the run info lists {len(members)} members ({members}) but n_members is {n}")
    return n, members


def _check_shape(name: str, value, n: int, ticks: int) -> np.ndarray:
    """The signal as an array, after checking that it has ``ticks`` samples (and ``n`` members first)."""
    v = np.asarray(value)
    ok = v.ndim >= 1 and v.shape[-1] == ticks and (n == 1 or (v.ndim >= 2 and v.shape[0] == n))
    if not ok:
        expected = f"({n}, ..., {ticks})" if n > 1 else f"(..., {ticks})"
        raise DataError(f"signal {name!r} has shape {v.shape}, expected {expected} for {n} member"
                        f"{'s' if n > 1 else ''} and {ticks} ticks")
    return v


def _run_attrs(result) -> dict:
    """The run info worth keeping next to the data: the keys of RUN_ATTRS holding a str or a number."""
    out = {}
    for key in RUN_ATTRS:
        value = result.info.get(key)
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, (str, int, float)) and not isinstance(value, bool):
            out[key] = value
    return out


__all__ = ["to_pandas", "to_xarray", "INSTALL"]
