"""Results in the PyData stack (sim.pydata: RunResult.to_pandas / to_xarray) and the block classes as names of the
``blocks`` package (``from blocks import PID``)."""

import json
import subprocess
import sys

import numpy as np
import pytest

import sim
from sim.errors import DataError, UserError
from sim.results import RunResult, components, signal_units

K = 7
T = np.arange(K) * 0.01


def single_run() -> RunResult:
    """A hand-made single run: a float scalar, a 3-vector, a bool, a 2x2 matrix."""
    rng = np.random.default_rng(1)
    signals = {"plant.y": rng.normal(size=K), "hand.obj": rng.normal(size=(3, K)),
               "det.contact": rng.random(K) > 0.5, "m.M": rng.normal(size=(2, 2, K))}
    info = {"diagram": "hand-made", "seed": 4, "dt": 0.01, "duration": 0.07, "ticks": K, "n_members": 1,
            "members": None, "stopped": None, "units": {"plant.y": "mm", "hand.obj": "N", "det.contact": ""}}
    return RunResult(T, signals, info)


def ensemble_run(members=(2, 5, 7)) -> RunResult:
    rng = np.random.default_rng(2)
    n = len(members)
    signals = {"plant.y": rng.normal(size=(n, K)), "hand.obj": rng.normal(size=(n, 3, K)),
               "det.contact": rng.random((n, K)) > 0.5}
    info = {"diagram": "hand-made-ensemble", "seed": 9, "dt": 0.01, "ticks": K, "n_members": n,
            "members": list(members), "units": {"hand.obj": "mm"}}
    return RunResult(T, signals, info)


# ---------------------------------------------------------------------- pandas
def test_single_run_to_pandas_is_indexed_by_t_with_one_column_per_component():
    pytest.importorskip("pandas")
    r = single_run()
    df = r.to_pandas()
    labels = [label for label, _ in r.components()]
    assert df.columns.tolist() == labels
    assert labels[:5] == ["plant.y", "hand.obj[0]", "hand.obj[1]", "hand.obj[2]", "det.contact"]
    assert "m.M[1,0]" in labels
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), T)
    for label, series in r.components():
        np.testing.assert_array_equal(df[label].to_numpy(), series)
    np.testing.assert_array_equal(df["hand.obj[1]"].to_numpy(), r["hand.obj"][1])
    assert df["det.contact"].dtype == bool and df["plant.y"].dtype == np.float64
    assert df.attrs["units"] == {"t": "s", "plant.y": "mm", "hand.obj[0]": "N", "hand.obj[1]": "N",
                                 "hand.obj[2]": "N"}
    assert (df.attrs["seed"], df.attrs["dt"], df.attrs["diagram"]) == (4, 0.01, "hand-made")


def test_ensemble_to_pandas_is_long_with_member_and_t_columns():
    pytest.importorskip("pandas")
    r = ensemble_run()
    df = r.to_pandas()
    assert df.columns.tolist() == ["member", "t", "plant.y", "hand.obj[0]", "hand.obj[1]", "hand.obj[2]",
                                   "det.contact"]
    assert len(df) == 3 * K
    assert df["member"].tolist() == [2] * K + [5] * K + [7] * K
    for row, member in enumerate((2, 5, 7)):
        part = df[df["member"] == member]
        np.testing.assert_array_equal(part["t"].to_numpy(), T)
        np.testing.assert_array_equal(part["plant.y"].to_numpy(), r["plant.y"][row])
        np.testing.assert_array_equal(part["hand.obj[2]"].to_numpy(), r["hand.obj"][row, 2])
        np.testing.assert_array_equal(part["det.contact"].to_numpy(), r["det.contact"][row])
    assert df["det.contact"].dtype == bool
    assert df.attrs["units"]["hand.obj[0]"] == "mm" and "plant.y" not in df.attrs["units"]


def test_members_default_to_range_when_all_ran():
    pytest.importorskip("xarray")
    r = ensemble_run()
    r.info["members"] = None
    assert r.to_pandas()["member"].unique().tolist() == [0, 1, 2]
    assert r.to_xarray()["member"].values.tolist() == [0, 1, 2]


# ---------------------------------------------------------------------- xarray
def test_single_run_to_xarray_has_a_member_dim_of_one():
    pytest.importorskip("xarray")
    r = single_run()
    ds = r.to_xarray()
    assert sorted(ds.data_vars) == sorted(r.names)
    assert ds["plant.y"].dims == ("member", "time")
    assert ds["hand.obj"].dims == ("member", "hand.obj_component", "time")
    assert ds["m.M"].dims == ("member", "m.M_component0", "m.M_component1", "time")
    assert ds.sizes["member"] == 1 and ds["member"].values.tolist() == [0]
    np.testing.assert_array_equal(ds["time"].values, T)
    assert ds["time"].attrs["units"] == "s"
    np.testing.assert_array_equal(ds["hand.obj"].values[0], r["hand.obj"])
    np.testing.assert_array_equal(ds["m.M"].values[0], r["m.M"])
    np.testing.assert_array_equal(ds["hand.obj_component"].values, [0, 1, 2])
    assert ds["det.contact"].dtype == bool
    np.testing.assert_array_equal(ds["det.contact"].values[0], r["det.contact"])
    assert ds["plant.y"].attrs == {"units": "mm"} and ds["hand.obj"].attrs == {"units": "N"}
    assert ds["det.contact"].attrs == {} and ds["m.M"].attrs == {}          # "" or unknown: no units attr
    assert ds.attrs == {"diagram": "hand-made", "seed": 4, "dt": 0.01, "duration": 0.07, "n_members": 1,
                        "ticks": K}                                        # None values are left out
    np.testing.assert_array_equal(ds.squeeze("member")["plant.y"].values, r["plant.y"])


def test_ensemble_to_xarray_equals_the_arrays():
    pytest.importorskip("xarray")
    r = ensemble_run()
    ds = r.to_xarray()
    assert ds["member"].values.tolist() == [2, 5, 7]
    for name in r.names:
        np.testing.assert_array_equal(ds[name].values, r[name])
        assert ds[name].dtype == r[name].dtype
    np.testing.assert_array_equal(ds["hand.obj"].sel(member=5, time=0.03).values, r["hand.obj"][1, :, 3])
    assert ds["hand.obj"].attrs["units"] == "mm" and "units" not in ds["plant.y"].attrs
    assert ds.attrs["seed"] == 9 and ds.attrs["diagram"] == "hand-made-ensemble"


def test_a_run_without_ticks_converts_to_empty_tables():
    pytest.importorskip("xarray")
    r = RunResult(np.zeros(0), {"a.y": np.zeros(0), "v.y": np.zeros((2, 0))}, {"n_members": 1})
    assert r.to_pandas().shape == (0, 3)
    assert r.to_xarray()["v.y"].shape == (1, 2, 0)


def test_a_signal_that_does_not_fit_the_time_vector_is_a_data_error():
    pytest.importorskip("xarray")
    r = RunResult(T, {"a.y": np.zeros((2, K))}, {"n_members": 3})
    with pytest.raises(DataError, match=r"signal 'a.y' has shape \(2, 7\), expected \(3, \.\.\., 7\)"):
        r.to_xarray()
    with pytest.raises(DataError, match="signal 'a.y'"):
        RunResult(T, {"a.y": np.zeros(K + 1)}).to_pandas()


# ---------------------------------------------------------------------- runs, saved and loaded
LOOP = """
name: pydata-loop
dt: 0.01
duration: 0.2
seed: 3
blocks:
  e:   {type: Constant, value: 20.0}
  a:   {type: Constant, value: 5.0}
  fk:  {type: ForwardKinematics}
  w:   {type: Noise, std: 1.0}
  on:  {type: OnDelay, delay: 0.05, threshold: 0.0}
wires:
  - e.y -> fk.E1
  - e.y -> fk.E2
  - e.y -> fk.E3
  - a.y -> fk.A1
  - a.y -> fk.A3
  - w.y -> on.u
log: [fk.X1, w.y, on.y]
"""


@pytest.mark.parametrize("ensemble", [None, 3])
def test_a_saved_and_loaded_run_converts_the_same(tmp_path, ensemble):
    pd = pytest.importorskip("pandas")
    xr = pytest.importorskip("xarray")
    from sim.loader import loads
    d = loads(LOOP)
    r = sim.run(d, ensemble=ensemble, backend="interpreted")
    r.info["units"] = signal_units(d, r.names)
    assert r.info["units"]["fk.X1"] == "mm"
    r.save(tmp_path / "run")
    back = sim.results.load(tmp_path / "run")
    pd.testing.assert_frame_equal(back.to_pandas(), r.to_pandas())
    assert back.to_pandas().attrs == r.to_pandas().attrs
    xr.testing.assert_identical(back.to_xarray(), r.to_xarray())
    ds = back.to_xarray()
    assert ds["fk.X1"].attrs["units"] == "mm" and ds["on.y"].dtype == bool
    assert ds.attrs["diagram"] == "pydata-loop" and ds.attrs["seed"] == 3 and ds.attrs["dt"] == 0.01
    assert ds.sizes["member"] == (ensemble or 1)


def test_a_folder_written_by_graspsim_run_loads_with_its_units(tmp_path):
    pytest.importorskip("xarray")
    from sim.cli import main
    path = tmp_path / "loop.yaml"
    path.write_text(LOOP)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet", "--ensemble", "5", "--member", "1",
                 "--member", "4", "--backend", "interpreted"]) == 0
    assert json.loads((out / "summary.json").read_text())["units"]["fk.X1"] == "mm"
    r = sim.results.load(out)
    df = r.to_pandas()
    assert df["member"].unique().tolist() == [1, 4]
    assert df.attrs["units"]["fk.X1[0]"] == "mm"
    ds = r.to_xarray()
    assert ds["member"].values.tolist() == [1, 4] and ds["fk.X1"].attrs["units"] == "mm"
    np.testing.assert_array_equal(ds["fk.X1"].values, r["fk.X1"])
    labels = [label for label, _ in components("fk.X1", r["fk.X1"], r.n_members)]
    np.testing.assert_array_equal(df[df["member"] == 4][labels[1]].to_numpy(), r["fk.X1"][1, 1])


# ---------------------------------------------------------------------- pandas/xarray missing
@pytest.mark.parametrize("module, method", [("pandas", "to_pandas"), ("xarray", "to_xarray")])
def test_a_missing_dependency_names_the_pip_command(monkeypatch, module, method):
    monkeypatch.setitem(sys.modules, module, None)          # "import pandas" now raises ModuleNotFoundError
    with pytest.raises(UserError) as e:
        getattr(single_run(), method)()
    msg = str(e.value)
    assert msg == (f"RunResult.{method}() needs {module}, which is not installed; install it with: "
                   f"pip install 'graspsim[pydata]'")
    assert "\n" not in msg


def test_a_broken_install_says_it_cannot_be_imported(monkeypatch):
    import sim.pydata

    def broken(name):
        raise ImportError("numpy.core.multiarray failed to import\n(version mismatch)")
    monkeypatch.setattr(sim.pydata.importlib, "import_module", broken)
    with pytest.raises(UserError) as e:
        single_run().to_pandas()
    assert "needs pandas, which cannot be imported (ImportError: numpy.core.multiarray failed" in str(e.value)
    assert "pip install 'graspsim[pydata]'" in str(e.value) and "\n" not in str(e.value)


# ---------------------------------------------------------------------- from blocks import PID
def test_from_blocks_import_pid():
    from blocks import LTI, PID, Step
    from blocks.linear import LTI as LTI_
    from blocks.pid import PID as PID_
    from blocks.sources import Step as Step_
    assert (PID, LTI, Step) == (PID_, LTI_, Step_)


def test_every_registered_built_in_type_is_a_name_of_blocks():
    import blocks
    from sim.registry import block_types
    built_in = {name: cls for name, cls in block_types().items() if cls.__module__.split(".")[0] == "blocks"}
    assert {"PID", "LTI", "Step", "HandPlant", "ContactDetector"} <= set(built_in)
    for name, cls in built_in.items():
        assert getattr(blocks, name) is cls, name
        namespace = {}
        exec(f"from blocks import {name}", namespace)
        assert namespace[name] is cls
    assert set(built_in) <= set(dir(blocks)) and set(blocks.MODULES) <= set(dir(blocks))


def test_unknown_names_raise_attribute_error_with_a_suggestion():
    import blocks
    with pytest.raises(AttributeError, match=r"module 'blocks' has no attribute 'Satruation'; did you mean "
                                             r"'Saturation'\?"):
        blocks.Satruation
    with pytest.raises(AttributeError, match="no attribute 'zzzz' .block modules: "):
        blocks.zzzz
    with pytest.raises(ImportError):
        exec("from blocks import NoSuchBlock", {})
    assert not hasattr(blocks, "__wrapped__")


def test_import_blocks_imports_no_block_module_and_a_name_only_its_own():
    code = ("import sys, blocks\n"
            "loaded = lambda: sorted(m for m in sys.modules if m.startswith('blocks.'))\n"
            "assert loaded() == [], loaded()\n"
            "assert 'PID' in dir(blocks) and loaded() == [], loaded()\n"
            "from blocks import PID\n"
            "assert loaded() == ['blocks.pid'], loaded()\n"
            "assert blocks.linear.LTI.__name__ == 'LTI'\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_module_lookup_discovers_modules_generically(tmp_path, monkeypatch):
    """A block module added to the package is found from its __all__ (a literal, or computed), nothing listed."""
    import blocks
    folder = tmp_path / "pkg"
    folder.mkdir()
    (folder / "literal.py").write_text("__all__ = ['Alpha']\nAlpha = 1\n")
    (folder / "computed.py").write_text("__all__ = [n for n in ('Beta',)]\nBeta = 2\n")
    (folder / "augmented.py").write_text("__all__ = ['Gamma']\n__all__ += ['Delta']\nGamma, Delta = 3, 4\n")
    (folder / "silent.py").write_text("Hidden = 5\n")
    monkeypatch.setattr(blocks, "__path__", [str(folder)] + list(blocks.__path__))
    monkeypatch.setattr(blocks, "MODULES", ("augmented", "computed", "literal", "silent"))
    monkeypatch.setattr(blocks, "_EXPORTS", None)
    for mod in ("augmented", "computed", "literal", "silent"):
        monkeypatch.delitem(sys.modules, f"blocks.{mod}", raising=False)
    try:
        assert blocks._exports() == {"Gamma": "augmented", "Delta": "augmented", "Beta": "computed",
                                     "Alpha": "literal"}
        assert "blocks.literal" not in sys.modules                  # read from its source, not imported
        assert (blocks.Alpha, blocks.Beta, blocks.Delta) == (1, 2, 4)
        with pytest.raises(AttributeError):
            blocks.Hidden
    finally:
        for name in ("Alpha", "Beta", "Delta"):
            vars(blocks).pop(name, None)
        for mod in ("augmented", "computed", "literal", "silent"):
            sys.modules.pop(f"blocks.{mod}", None)
