"""The contact commands: learn-contact, detect, report contact; bad data gives one line and exit code 2."""

import csv
import json
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import bands  # noqa: E402

from sim.cli import main  # noqa: E402


def write_csv(path, cols, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows)
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("contact")
    data = bands.make_bands(2, seed=2, e_max=20.0)
    bends = write_csv(d / "bends.csv", ["E", "L", "run"],
                      [[f"{e:.2f}", f"{l:.2f}", r] for e, l, r in zip(data["E"], data["L"], data["run"])])
    E, L, f_touch = bands.bend_run(np.random.default_rng(5), e_max=20.0, touches=((10.0, 2.5),))
    run = write_csv(d / "run.csv", ["t", "E", "L"], [[i, f"{e:.2f}", f"{l:.2f}"] for i, (e, l) in enumerate(zip(E, L))])
    np.savez(d / "bends.npz", E=data["E"], L=data["L"], run=data["run"])
    return d, bends, run, f_touch


def test_learn_json_detect_report(files, run_cli):
    d, bends, run, f_touch = files
    model = str(d / "f1.npz")
    code, out, err = run_cli(["learn-contact", bends, "--max-pts", "20", "--fos", "1.5", "--resolution", "0.01",
                              "0.01", "--out", model, "--json"])
    assert code == 0, err
    s = json.loads(out)
    for k in ("eps", "min_pts", "t_eps", "t_min_pts", "n_points", "n_checks"):
        assert k in s
    assert s["t_eps"] >= s["eps"] and s["t_min_pts"] >= 1 and os.path.exists(model)
    from blocks.contact import ContactModel
    m = ContactModel.load(model)       # the leave-one-out diagnostic is a count, recomputed here from D itself
    others = m.neighbour_counts(m.points()[:, 0], m.points()[:, 1]) - 1
    assert s["loo_contact_count"] == int((others < m.T_).sum())
    code, text, _ = run_cli(["learn-contact", bends, "--max-pts", "20", "--fos", "1.5"])
    assert f"leave-one-out: {s['loo_contact_count']:,} of {s['n_points']:,} points of D read as contact" in text
    # the npz input gives the same model; literal gives the same numbers
    code, out2, _ = run_cli(["learn-contact", str(d / "bends.npz"), "--json"])
    s2 = json.loads(out2)
    assert (s2["eps"], s2["min_pts"], s2["n_checks"]) == (s["eps"], s["min_pts"], s["n_checks"])
    code, out3, _ = run_cli(["learn-contact", bends, "--fos-eps", "2", "--fos-pts", "1", "--json"])
    s3 = json.loads(out3)
    assert s3["min_pts"] == s["min_pts"] and s3["t_min_pts"] == s["min_pts"]

    flagged = str(d / "flagged.csv")
    code, out, err = run_cli(["detect", model, run, "--out", flagged])
    assert code == 0, err
    assert "flagged" in out
    with open(flagged) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "E", "L", "contact"] and len(rows) == len(f_touch) + 1
    c = np.array([int(r[3]) for r in rows[1:]])
    assert set(c.tolist()) <= {0, 1}
    assert c[f_touch > 1.0].mean() > 0.9        # the touch is flagged

    out_dir = d / "rep"
    code, out, err = run_cli(["report", "contact", model, "--data", bends, "--run", run, "--out", str(out_dir)])
    assert code == 0, err
    for f in ("index.html", "report.md", "bends.png", "density.png", "clusters.png", "run.png"):
        assert (out_dir / f).exists()


def test_literal_method_cli(tmp_path, run_cli):
    P = bands.small_band(120, seed=1)
    path = write_csv(tmp_path / "b.csv", ["E", "L"], [[f"{e:.2f}", f"{l:.2f}"] for e, l in P])
    outs = []
    for method in ("fast", "literal"):
        code, out, err = run_cli(["learn-contact", path, "--max-pts", "5", "--method", method, "--json"])
        assert code == 0, err
        outs.append(json.loads(out))
    keys = ("eps", "min_pts", "t_eps", "t_min_pts", "n_points", "n_checks")
    assert [outs[0][k] for k in keys] == [outs[1][k] for k in keys]


BAD = {
    "missing_column": (["E", "X"], [["1", "2"], ["2", "3"]], "missing column 'L'"),
    "non_numeric": (["E", "L"], [["1", "2"], ["2", "abc"]], "'abc' is not a number"),
    "nan": (["E", "L"], [["1", "2"], ["nan", "3"]], "not finite"),
    "one_point": (["E", "L"], [["1", "2"]], "at least 2"),
    "one_distinct": (["E", "L"], [["1", "2"], ["1.001", "2"]], "at least 2 distinct"),
    "empty": (["E", "L"], [], "at least 2"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_data_one_line_exit_2(case, tmp_path, run_cli):
    cols, rows, msg = BAD[case]
    path = write_csv(tmp_path / "bad.csv", cols, rows)
    code, out, err = run_cli(["learn-contact", path])
    assert code == 2
    assert msg in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize("argv,msg", [
    (["--resolution", "0", "0.01"], "resolution"), (["--resolution", "0.01", "-1"], "resolution"),
    (["--max-pts", "0"], "max-pts"), (["--fos", "-1"], "fos"),
])
def test_bad_options_exit_2(argv, msg, tmp_path, run_cli):
    path = write_csv(tmp_path / "b.csv", ["E", "L"], [["0", "0"], ["0.01", "0.02"], ["0.02", "0.01"]])
    code, out, err = run_cli(["learn-contact", path] + argv)
    assert code == 2 and msg in err and err.count("\n") == 1


def test_missing_files_exit_2(tmp_path, run_cli):
    code, _, err = run_cli(["learn-contact", str(tmp_path / "none.csv")])
    assert code == 2 and "not found" in err
    path = write_csv(tmp_path / "b.csv", ["E", "L"], [["0", "0"], ["0.01", "0.02"]])
    code, _, err = run_cli(["detect", str(tmp_path / "none.npz"), path])
    assert code == 2 and "not found" in err
    (tmp_path / "junk.npz").write_bytes(b"junk")
    code, _, err = run_cli(["detect", str(tmp_path / "junk.npz"), path])
    assert code == 2 and "not a contact model" in err
    np.savez(tmp_path / "noL.npz", E=np.arange(3.0))
    code, _, err = run_cli(["learn-contact", str(tmp_path / "noL.npz")])
    assert code == 2 and "missing array 'L'" in err


def test_detect_latch_and_stdout(tmp_path, capsys, run_cli):
    P = np.array([[i * 0.01, 0.0] for i in range(50)])
    bends = write_csv(tmp_path / "b.csv", ["E", "L"], [[f"{e:.2f}", f"{l:.2f}"] for e, l in P])
    model = str(tmp_path / "m.npz")
    assert run_cli(["learn-contact", bends, "--max-pts", "2", "--fos", "1", "--out", model])[0] == 0
    run = write_csv(tmp_path / "r.csv", ["E", "L", "run"],
                    [["0.10", "0.00", 0], ["0.11", "2.00", 0], ["0.12", "0.00", 0], ["0.13", "0.00", 1]])
    code, out, _ = run_cli(["detect", model, run])
    assert [r.split(",")[-1] for r in out.strip().splitlines()[1:]] == ["0", "1", "0", "0"]
    code, out, _ = run_cli(["detect", model, run, "--latch"])
    assert [r.split(",")[-1] for r in out.strip().splitlines()[1:]] == ["0", "1", "1", "0"]
    # a band along L = E (N, mm): at E = 0.50 a reading of 0.30 N lies below the band (inside the box of D), 0.80 N
    # above it; two-sided both are contact, with --side above only the high one
    P2 = [[i * 0.01, i * 0.01] for i in range(100)]
    bends2 = write_csv(tmp_path / "b2.csv", ["E", "L"], [[f"{e:.2f}", f"{l:.2f}"] for e, l in P2])
    model2 = str(tmp_path / "m2.npz")
    assert run_cli(["learn-contact", bends2, "--max-pts", "2", "--fos", "1", "--out", model2])[0] == 0
    low = write_csv(tmp_path / "low.csv", ["E", "L"], [["0.50", "0.30"], ["0.50", "0.80"], ["0.50", "0.50"]])
    code, out, _ = run_cli(["detect", model2, low])
    assert [r.split(",")[-1] for r in out.strip().splitlines()[1:]] == ["1", "1", "0"]
    code, out, _ = run_cli(["detect", model2, low, "--side", "above"])
    assert [r.split(",")[-1] for r in out.strip().splitlines()[1:]] == ["0", "1", "0"]
    with pytest.raises(SystemExit) as exit_:         # argparse's one line, exit code 2
        main(["detect", model2, low, "--side", "below"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "--side" in err and "Traceback" not in err


def test_diagram_model_path_is_relative_to_the_diagram_file(files, run_cli, tmp_path, monkeypatch):
    """`model: f1.npz` in a diagram file means the file beside the diagram, whatever the current folder."""
    d, bends, run, f_touch = files
    assert run_cli(["learn-contact", bends, "--out", str(d / "rel.npz")])[0] == 0
    (d / "detect.yaml").write_text("""dt: 1.0e-3
duration: 0.01
blocks:
  E:   {type: Constant, value: 5.0}
  L:   {type: Constant, value: 0.0}
  det: {type: ContactDetector, model: rel.npz}
wires: [E.y -> det.E, L.y -> det.L]
""")
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(["run", str(d / "detect.yaml"), "--out", str(tmp_path / "o")])
    assert code == 0, err
    (d / "missing.yaml").write_text((d / "detect.yaml").read_text().replace("rel.npz", "nope.npz"))
    code, out, err = run_cli(["validate", str(d / "missing.yaml")])
    assert code == 2 and "blocks.det.model" in err and "nope.npz" in err and len(err.strip().splitlines()) == 1
