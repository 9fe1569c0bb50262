"""Results read at a glance: the diagram file's ``units:`` (summary.json, plot labels, the check table), each
check's window and limits drawn on its signal (``run --plot``, ``check --plot DIR``), and the map of a two-key
sweep (summary.png). Figures are checked by their structure (axes, labels, artists), not by pixels."""

import json

import numpy as np
import pytest

from sim.checks import check_marks, evaluate, parse_checks, table_rows
from sim.engine import run
from sim.errors import UserError
from sim.loader import loads
from sim.results import check_figure, signal_units
from sim.sweep import sweep_figure

LOOP = """
name: units-loop
dt: 1.0e-3
duration: 1.0
params: {kp: 3.0}
blocks:
  ref:   {type: Step, step_time: 0.1}
  pid:   {type: PID, kp: $kp, ki: 1.0}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, 2.0, 1.0]]}}
wires: [ref.y -> pid.r, plant.y -> pid.y, pid.u -> plant.u]
log: [plant.y, pid.u, ref.y]
units: {'p*.*': N, plant.y: m}
checks:
  - {name: rise, kind: step, signal: plant.y, step_time: 0.1, final: 1.0, overshoot: {max: 15},
     settling_time: {max: 0.8}}
  - {name: stay, kind: bounds, signal: plant.y, start: 0.5, min: 0.2, max: 1.3}
"""


@pytest.fixture
def loop_file(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text(LOOP)
    return path


def _run(text=LOOP):
    d = loads(text)
    r = run(d)
    r.info["units"] = signal_units(d, r.names)
    return d, r


def _labels(ax):
    return [a.get_label() for a in ax.get_lines() + ax.patches + ax.collections]


# ---------------------------------------------------------------------- units:
def test_units_override_the_ports_in_order_and_reach_summary_json(loop_file, tmp_path, run_cli):
    d = loads(LOOP)
    # 'p*.*' matches pid.u and plant.y; the later plant.y entry wins for it; ref.y keeps its port's (none)
    assert d.units == {"pid.u": "N", "plant.y": "m"}
    assert signal_units(d, ["plant.y", "pid.u", "ref.y"]) == {"plant.y": "m", "pid.u": "N", "ref.y": ""}
    code, out, err = run_cli("run", loop_file, "--out", tmp_path / "out", "--quiet")
    assert code == 0, err
    units = json.loads((tmp_path / "out" / "summary.json").read_text())["units"]
    assert units == {"plant.y": "m", "pid.u": "N", "ref.y": ""}


def test_a_file_without_units_keeps_the_ports_units():
    d = loads(LOOP.replace("units: {'p*.*': N, plant.y: m}\n", ""))
    assert d.units == {}
    assert signal_units(d, ["plant.y"]) == {"plant.y": ""}


@pytest.mark.parametrize("entry, where, message", [
    ("{plant.yy: m}", "units.plant.yy", "'plant.yy' matches no signal of the diagram; did you mean plant.y?"),
    ("{'plant.y[0]': m}", "units.plant.y[0]", "units name whole signals: 'plant.y'"),
    ("{'q*': m}", "units.q*", "'q*' matches no signal"),
    ("{plant.y: 3}", "units.plant.y", "input should be a valid string, got 3"),
    ("{plant.y: \"m\\n\"}", "units.plant.y", "a unit must not contain control characters"),
    (f"{{plant.y: {'x' * 41}}}", "units.plant.y", "a unit is a short label"),
    ("[plant.y]", "units", "input should be a valid dictionary"),
])
def test_a_bad_units_entry_is_a_located_error(entry, where, message):
    text = LOOP.replace("units: {'p*.*': N, plant.y: m}", f"units: {entry}")
    with pytest.raises(UserError) as e:
        loads(text)
    line = next(i for i, s in enumerate(text.splitlines(), 1) if s.startswith("units:"))
    assert str(e.value).startswith(f"<string>:{line}:"), str(e.value)
    assert f": {where}: " in str(e.value) and message in str(e.value), str(e.value)


def test_a_unit_for_a_signal_not_logged_is_accepted():
    d = loads(LOOP.replace("plant.y: m}", "plant.y: m, pid.u: V}").replace("log: [plant.y, pid.u, ref.y]",
                                                                       "log: [plant.y, ref.y]"))
    assert d.units["pid.u"] == "V"


# ---------------------------------------------------------------------- plot labels and check marks
def test_run_plot_labels_name_the_file_units_and_draw_the_checks():
    d, r = _run()
    figs = dict(r.figures())
    assert figs["plant"].axes[0].get_ylabel() == "[m]"
    assert figs["pid"].axes[0].get_ylabel() == "[N]"
    assert figs["ref"].axes[0].get_ylabel() == "value"
    ax = figs["plant"].axes[0]
    labels = _labels(ax)
    for want in ("plant.y", "rise: window", "rise: settling band", "rise: overshoot max",
                 "rise: settling_time max", "stay: window", "stay: min", "stay: max"):
        assert want in labels, (want, labels)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert lines["stay: max"].get_ydata()[0] == 1.3 and lines["stay: min"].get_ydata()[0] == 0.2
    assert lines["rise: overshoot max"].get_ydata()[0] == pytest.approx(1.15)
    assert lines["rise: settling_time max"].get_xdata()[0] == pytest.approx(0.9)
    window = next(p for p in ax.patches if p.get_label() == "stay: window")
    # a Rectangle in matplotlib >= 3.9, a Polygon before
    xs = [window.get_x(), window.get_x() + window.get_width()] if hasattr(window, "get_width") else \
        np.asarray(window.get_xy())[:, 0]
    assert min(xs) == pytest.approx(0.5) and max(xs) == pytest.approx(0.999)
    # no check reads pid.u: its axis has no marks
    assert _labels(figs["pid"].axes[0]) == ["pid.u"]


def test_scopes_carry_units_and_marks():
    text = LOOP + "plot: {response: [ref.y, plant.y], command: pid.u}\n"
    d, r = _run(text)
    r.info["scopes"] = d.plot
    fig = dict(r.figures())["plot"]
    response, command = fig.axes
    assert response.get_title(loc="left") == "response" and response.get_ylabel() == "[m]"
    assert command.get_ylabel() == "[N]"
    assert "stay: max" in _labels(response) and "stay: max" not in _labels(command)


def test_marks_of_each_kind_follow_the_spec():
    d, r = _run()
    checks = parse_checks([
        {"name": "d", "kind": "disturbance", "signal": "plant.y", "start": 0.3, "stop": 0.5, "baseline": 0.5,
         "band": 0.05, "max_deviation": {"max": 0.4}, "recovery_time": {"max": 0.2}},
        {"name": "l", "kind": "latency", "trigger": "ref.y > 0.5", "response": "plant.y > 0.1",
         "latency": {"max": 0.3}},
        {"name": "a", "kind": "bounds", "signal": "plant.y", "after": "plant.y > 0.1", "start": 0.1,
         "max": 2.0}], lambda kp: str(kp))
    dist, lat, after = (check_marks(c, r) for c in checks)
    assert dist.window == (0.3, 0.999) and (0.5, "baseline") in dist.lines
    assert (0.9, "max_deviation max") in dist.lines and dist.band == (0.45, 0.55, "recovery band")
    assert [label for _, label in dist.times] == ["disturbance stops", "recovery_time max"]
    assert dist.times[1][0] == pytest.approx(0.7)
    assert lat.times[0] == (pytest.approx(0.1), "trigger: ref.y > 0.5")
    assert lat.times[1] == (pytest.approx(0.4), "latency max")
    event = float(r.t[np.argmax(r["plant.y"] > 0.1)])
    assert after.times[0] == (event, "after: plant.y > 0.1")
    assert after.window[0] == pytest.approx(event + 0.1)


def test_the_check_table_prints_the_signal_unit_for_value_like_metrics(loop_file, run_cli):
    d, r = _run()
    rows = table_rows(evaluate(d.checks, r), r.info["units"])
    by = {(row[1]): row[2] for row in rows}
    assert by["min"].endswith(" m") and by["max"].endswith(" m")
    assert by["overshoot"].endswith(" %") and by["settling_time"] == "-"      # never settles: no unit
    plain = {row[1]: row[2] for row in table_rows(evaluate(d.checks, r))}    # without units: as before
    assert plain["min"] == by["min"][:-2] and plain["overshoot"] == by["overshoot"]
    code, out, _ = run_cli("check", loop_file)
    assert code == 1
    assert any(line.split()[:1] == ["stay"] and line.split()[3] == "m" for line in out.splitlines()), out


# ---------------------------------------------------------------------- check --plot
def test_check_plot_writes_one_png_per_check_with_the_verdict_in_the_title(loop_file, tmp_path, run_cli):
    code, out, err = run_cli("check", loop_file, "--plot", tmp_path / "plots")
    assert code == 1, err
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["loop-rise.png", "loop-stay.png"]
    assert f"check plots in {tmp_path / 'plots'}/" in out
    d, r = _run()
    outcomes = evaluate(d.checks, r)
    titles = [check_figure(o, r, r.info["units"]).axes[0].get_title(loc="left") for o in outcomes]
    assert titles == ["rise: FAIL (step check of plant.y)", "stay: FAIL (bounds check of plant.y)"]
    below = parse_checks([{"name": "below", "kind": "bounds", "signal": "plant.y", "max": 1.3}], str)
    fig = check_figure(evaluate(below, r)[0], r, r.info["units"])
    assert fig.axes[0].get_title(loc="left") == "below: PASS (bounds check of plant.y)"
    fig = check_figure(outcomes[1], r, r.info["units"])
    ax = fig.axes[0]
    assert ax.get_ylabel() == "plant.y [m]"
    assert {"stay: window", "stay: min", "stay: max"} <= set(_labels(ax))
    box = ax.texts[0].get_text()
    assert "min = 0.186159 m  (limit >= 0.2) FAIL" in box and "(limit <= 1.3) ok" in box


def test_check_plot_of_an_ensemble_draws_the_band_and_the_worst_member(tmp_path):
    from sim.checks import run_checks
    noisy = LOOP.replace("  ref:   {type: Step, step_time: 0.1}",
                         "  ref:   {type: Step, step_time: 0.1}\n  noise: {type: Noise, std: 0.05}\n"
                         "  meas: {type: Sum, signs: '++'}").replace(
        "plant.y -> pid.y", "plant.y -> meas.u1, noise.y -> meas.u2, meas.y -> pid.y")
    path = tmp_path / "noisy.yaml"
    path.write_text(noisy)
    rep = run_checks(path, ensemble=4, keep_signals=True)
    assert rep.result is not None and rep.result.n_members == 4
    o = rep.outcomes[0]
    fig = check_figure(o, rep.result, {"plant.y": "m"})
    ax = fig.axes[0]
    assert ax.get_title(loc="left").startswith(f"rise: {'PASS' if o.ok else 'FAIL'}, ")
    assert "members pass" in ax.get_title(loc="left")
    labels = _labels(ax)
    assert "5-95 % of 4 kept members" in labels
    worst = int(o.members[o.worst()])
    assert f"plant.y, worst member {worst}" in labels
    assert ax.texts[0].get_text().startswith(f"member {worst} (worst)")
    assert run_checks(path, ensemble=4).result is None        # signals are kept only when asked


def test_check_plot_folder_that_cannot_be_made_is_bad_input(loop_file, tmp_path, run_cli):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run_cli("check", loop_file, "--plot", blocker / "sub")
    assert code == 2 and "--plot" in err


# ---------------------------------------------------------------------- the sweep map
def _sweep_table(keys, values):
    """Synthetic sweep rows over ``keys`` (no run): rise passes where overshoot <= 15."""
    import itertools
    rows = []
    for i, combo in enumerate(itertools.product(*values)):
        os_ = 5.0 * sum(combo)
        ok = os_ <= 15
        rows.append({"point": i, **dict(zip(keys, combo)), "passed": ok, "error": "", "rise.passed": ok,
                     "rise.overshoot": os_, "rise.settling_time": np.nan if i == 0 else 0.5})
    return rows


CHECKS = parse_checks([{"name": "rise", "kind": "step", "signal": "plant.y", "overshoot": {"max": 15},
                        "settling_time": {"max": 0.8}}], lambda kp: str(kp))


def test_a_two_key_sweep_is_a_map_with_a_panel_per_limited_metric():
    table = _sweep_table(["params.kp", "params.kd"], [[1.0, 2.0, 3.0], [0.0, 0.5]])
    fig = sweep_figure(table, ["params.kp", "params.kd"], CHECKS)
    panels = [ax for ax in fig.axes if ax.get_title(loc="left")]
    # the metrics in the order of METRICS (the check's limits)
    assert [ax.get_title(loc="left") for ax in panels] == ["pass/fail (every check)", "rise: settling_time",
                                                          "rise: overshoot"]
    for ax in panels:
        assert ax.get_xlabel() == "params.kp" and ax.get_ylabel() == "params.kd"
    # a full grid is drawn as cells: a QuadMesh of 2 x 3
    mesh = panels[0].collections[0]
    assert mesh.get_array().shape == (2, 3)
    np.testing.assert_array_equal(np.asarray(panels[2].collections[0].get_array()),
                                  [[5, 10, 15], [7.5, 12.5, 17.5]])
    assert np.ma.getmaskarray(panels[1].collections[0].get_array())[0, 0]     # undefined: a grey (masked) cell
    # each metric panel has its colour bar, labelled with the unit and the limit, the limit drawn on it
    bars = [ax for ax in fig.axes if ax not in panels and ax.get_visible() and ax.get_ylabel()]
    assert [b.get_ylabel() for b in bars] == ["settling_time [s]; limit <= 0.8 (dashed)",
                                              "overshoot [%]; limit <= 15 (dashed)"]
    assert [ln.get_ydata()[0] for ln in bars[1].get_lines()] == [15]
    legend = [t.get_text() for t in panels[0].get_legend().get_texts()]
    assert legend == ["pass (5)", "fail (1)"]
    np.testing.assert_array_equal(np.asarray(mesh.get_array()), [[1, 1, 1], [1, 1, 0]])     # 1 pass, 0 fail


def test_a_two_key_sample_is_a_map_of_markers():
    rng = np.random.default_rng(0)
    table = [{"point": i, "params.kp": float(a), "params.kd": float(b), "passed": bool(a < 2),
              "error": "" if i else "refused", "rise.passed": bool(a < 2), "rise.overshoot": float(10 * a),
              "rise.settling_time": 0.5} for i, (a, b) in enumerate(rng.uniform(0, 3, (7, 2)))]
    fig = sweep_figure(table, ["params.kp", "params.kd"], CHECKS)
    passfail = fig.axes[0]
    assert len(passfail.collections[0].get_offsets()) == 7
    assert [t.get_text() for t in passfail.get_legend().get_texts()][-1] == "error (1)"


@pytest.mark.parametrize("keys, values", [(["params.kp"], [[1.0, 2.0, 3.0]]),
                                          (["a", "b", "c"], [[1.0, 2.0], [0.0, 1.0], [3.0, 4.0]])])
def test_one_or_three_keys_keep_the_scatter_plots(keys, values):
    table = _sweep_table(keys, values)
    fig = sweep_figure(table, keys, CHECKS)
    assert len(fig.axes) == 2 * len(keys)                  # a row per limited metric, a column per key
    assert [ax.get_xlabel() for ax in fig.axes[:len(keys)]] == keys
    assert fig.axes[0].get_ylabel() == "rise\nsettling_time"


def test_a_two_key_sweep_with_a_text_key_keeps_the_scatter_plots():
    table = _sweep_table(["params.kp", "blocks.plant.method"], [[1.0, 2.0], [0.0, 1.0]])
    for r in table:
        r["blocks.plant.method"] = "zoh" if r["blocks.plant.method"] else "tustin"
    fig = sweep_figure(table, ["params.kp", "blocks.plant.method"], CHECKS)
    assert not any(ax.get_title(loc="left") for ax in fig.axes)
    assert [ax.get_xlabel() for ax in fig.axes] == ["params.kp"] * 2
