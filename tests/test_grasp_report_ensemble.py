"""``graspsim report grasp`` of an ensemble's folder: on one 12-member stable-grasp ensemble keeping 2 members' signals
(run once per module), the page opens with the ensemble section (the success rate, each check's pass rate with its
interval, equal to summary.json's and to a count of members.csv, the histograms, counted from members.csv), then a
kept member's figures; ``--member`` names the ensemble member and maps to its row in the kept signals (folders
rewritten here with the kept members in another order, and with one kept); a member not kept is refused naming
those kept; a folder without signals is the ensemble section alone, with the note on --keep; the page renders in
headless Chromium.

The ensemble runs on the interpreted backend: tests/conftest.py gives every test session a fresh compiled-code cache,
so the compiled loop would be built cold each session (~50 s) against ~8 s interpreted."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sim.checks import wilson_interval
from sim.cli import main

ROOT = Path(__file__).resolve().parents[1]
N, KEEP = 12, 2
MEMBER_FIGURES = ("el_curves", "forces", "object", "angles", "topview")
ENSEMBLE_FIGURES = ("ensemble_pass_rates", "ensemble_histograms")


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory):
    out = tmp_path_factory.mktemp("grasp_ensemble") / "ens"
    assert main(["run", str(ROOT / "diagrams" / "stable_grasp.yaml"), "--ensemble", str(N), "--keep", str(KEEP),
                 "--backend", "interpreted", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def summary(ensemble):
    return json.loads((ensemble / "summary.json").read_text())


@pytest.fixture(scope="module")
def rows(ensemble):
    with open(ensemble / "members.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def report(ensemble):
    out = ensemble.parent / "report"
    assert main(["report", "grasp", str(ensemble), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def no_signals(ensemble):
    """The folder as --keep none leaves it: no signals.npz."""
    folder = ensemble.parent / "no_signals"
    shutil.copytree(ensemble, folder, ignore=shutil.ignore_patterns("signals.*"))
    return folder


def _kept_copy(ensemble, folder: Path, members: list[int]) -> Path:
    """A copy of the folder whose signals.npz holds the kept ``members``, in that order (one: no member axis)."""
    summary = json.loads((ensemble / "summary.json").read_text())
    kept = summary["members"]
    with np.load(ensemble / "signals.npz") as z:
        arrays = {k: (z[k] if k == "t" else z[k][[kept.index(m) for m in members]]) for k in z.files}
    if len(members) == 1:
        arrays = {k: (v if k == "t" else v[0]) for k, v in arrays.items()}
    shutil.copytree(ensemble, folder, ignore=shutil.ignore_patterns("signals.*"))
    np.savez(folder / "signals.npz", **arrays)
    summary.update(members=members, n_members=len(members))
    summary["ensemble_summary"]["kept_members"] = members
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_the_ensemble_section_comes_first_then_a_kept_members_figures(report, summary):
    assert summary["ensemble_summary"]["kept_members"] == list(range(KEEP))
    for name in ENSEMBLE_FIGURES + MEMBER_FIGURES:
        assert (report / f"{name}.png").stat().st_size > 5000, name
    md = (report / "report.md").read_text()
    order = [md.index(s) for s in ("Ensemble: 12 members", "Grasp success rate (object held):", "| check | kind |",
                                   "ensemble_pass_rates.png", "ensemble_histograms.png", "Member 0: the per-run",
                                   "Fig. 22", "el_curves.png")]
    assert order == sorted(order), order
    assert "signals kept: members 0, 1" in md
    m = json.loads((report / "metrics.json").read_text())
    assert m["member"] == 0 and m["ensemble"]["kept_members"] == [0, 1]
    assert {"summary", "fig22", "fig23", "criteria"} <= set(m)          # the single run's numbers, as today


def test_pass_rates_and_intervals_are_summary_jsons_and_count_members_csv(report, summary, rows):
    ens = summary["ensemble_summary"]
    md = (report / "report.md").read_text()
    m = json.loads((report / "metrics.json").read_text())["ensemble"]
    held = ens["rates"]["held"]
    k = sum(r["held"] == "True" for r in rows)
    assert (held["count"], held["n"]) == (k, N) and held["ci95"] == pytest.approx(wilson_interval(k, N))
    assert (f"Grasp success rate (object held): {100 * held['rate']:.2f} % ({k} of {N} members; 95 % interval "
            f"{100 * held['ci95'][0]:.2f}-{100 * held['ci95'][1]:.2f} %)") in md
    assert m["headline"]["rate"] == held["rate"] and m["headline"]["ci95"] == held["ci95"]
    assert [c["name"] for c in m["checks"]] == [c["name"] for c in ens["checks"]]
    for c, mine in zip(ens["checks"], m["checks"]):
        passing = sum(r[f"{c['name']}.passed"] == "True" for r in rows)
        lo, hi = c["pass_rate_ci95"]
        assert c["pass_rate"] == passing / N and (lo, hi) == pytest.approx(wilson_interval(passing, N))
        assert (mine["pass_rate"], mine["ci95"], mine["required"], mine["passed"]) == (c["pass_rate"], [lo, hi], 1.0,
                                                                                        c["passed"])
        row = (f"| {c['name']} | {c['kind']} | {passing} of {N} | {100 * c['pass_rate']:.2f} % | "
               f"{100 * lo:.2f}-{100 * hi:.2f} % | >= 100.00 % | {'pass' if c['passed'] else 'FAIL'} |")
        assert row in md, row
        for w in c["worst_members"]:
            if not w["passed"]:           # the failing ones are listed with the command that reruns one alone
                assert f"| {c['name']} | {w['member']} |" in md and w["command"] in md


def test_the_histograms_count_members_csv(ensemble, rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from reports.ensemble_figures import FINGER_PANELS, SINGLE_PANELS, check_rates, fig_histograms, load_ensemble
    ens = load_ensemble(ensemble)
    fig = fig_histograms(ens, check_rates(ens))
    columns = [c.format(i=i) for _, c, _ in FINGER_PANELS for i in (1, 2, 3)] + [c for _, c, _ in SINGLE_PANELS]
    assert len(fig.axes) == len(columns)
    for ax, column in zip(fig.axes, columns):
        values = [float(r[column]) for r in rows if r[column] != ""]
        assert sum(p.get_height() for p in ax.patches) == len(values), column
        if values:                       # the bars span the values (their edges are float32 in matplotlib)
            tol = 1e-6 * (1 + max(map(abs, values)))
            assert min(p.get_x() for p in ax.patches) - tol <= min(values), column
            assert max(values) <= max(p.get_x() + p.get_width() for p in ax.patches) + tol, column
    lag = fig.axes[0]                    # detect-1's limit drawn on finger 1's lag
    assert any(line.get_xdata()[0] == 10 and line.get_linestyle() == "--" for line in lag.get_lines())
    plt.close(fig)


@pytest.mark.parametrize("kept, member", [([1, 0], 1), ([1], 1)])
def test_member_is_the_ensemble_index_mapped_to_its_row(ensemble, rows, tmp_path, kept, member):
    """Kept members in another order than their rows (or one kept: a single run's signals): --member draws that
    member, so the report's numbers are its row of members.csv."""
    folder = _kept_copy(ensemble, tmp_path / "ens", kept)
    out = tmp_path / "report"
    assert main(["report", "grasp", str(folder), "--out", str(out), "--member", str(member)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    row = next(r for r in rows if int(r["member"]) == member)
    assert m["member"] == member
    s = m["summary"]
    assert s["held"] == (row["held"] == "True") and s["slip"] == pytest.approx(float(row["slip"]), abs=1e-15)
    assert s["phase3"] == pytest.approx(float(row["phase3"]), abs=1e-12)
    for f in s["fingers"]:
        i = f["finger"]
        assert f["lag"] == int(row[f"finger{i}.lag"]), i
        assert f["F_tip"] == pytest.approx(float(row[f"finger{i}.F_tip"]), abs=1e-15), i
        assert f["E"] == pytest.approx(float(row[f"finger{i}.E"]), abs=1e-12), i
    assert f"Member {member}: the per-run" in (out / "report.md").read_text()


def test_a_member_not_kept_is_refused_naming_the_kept_ones(ensemble, tmp_path, capsys):
    assert main(["report", "grasp", str(ensemble), "--out", str(tmp_path / "out"), "--member", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "--member 5: was not kept" in err and "kept members: 0, 1" in err, err
    assert "--ensemble 12 --seed 0 --member 5" in err, err             # how to rerun it alone
    assert main(["report", "grasp", str(ensemble), "--out", str(tmp_path / "out"), "--member", "40"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--member 40: is not a member of this ensemble" in err and "kept members: 0, 1" in err, err
    assert not (tmp_path / "out" / "index.html").exists()


def test_without_signals_the_page_is_the_ensemble_alone(no_signals, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["report", "grasp", str(no_signals), "--out", str(out)]) == 0
    for name in ENSEMBLE_FIGURES:
        assert (out / f"{name}.png").is_file()
    for name in MEMBER_FIGURES:
        assert not (out / f"{name}.png").exists(), name
    md = (out / "report.md").read_text()
    assert "Grasp success rate (object held):" in md and "Fig. 22" not in md and "per-run" not in md
    assert "No member's signals were kept" in md and "--keep K --out DIR" in md
    assert "signals kept for no member" in md
    assert json.loads((out / "metrics.json").read_text())["member"] is None
    # asking for a member there says how to keep some
    assert main(["report", "grasp", str(no_signals), "--out", str(out), "--member", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--member 0: no member's signals were kept" in err and "--keep K" in err, err


def test_members_csv_without_an_ensemble_summary_is_one_line_exit_2(no_signals, tmp_path, capsys):
    folder = tmp_path / "half"
    folder.mkdir()
    shutil.copy(no_signals / "members.csv", folder / "members.csv")
    assert main(["report", "grasp", str(folder), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "members.csv but no ensemble summary in summary.json" in err and len(err.splitlines()) == 1, err


def chromium_image_widths(html: Path, tmp_path: Path) -> list[int]:
    """The natural width of every image of the page ``html`` once headless Chromium has loaded it (0: not loaded);
    skips the test when no Chromium is on PATH. The same probe as tests/test_grasp_report.py's, written as a
    function that test could call."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("no chromium on PATH (apt-get install chromium; .ci/run installs it)")
    probe = ("<script>window.addEventListener('load',function(){var im=[].slice.call(document.images);"
             "var p=document.createElement('pre');p.id='probe';p.textContent=im.map(function(i){"
             "return i.complete?i.naturalWidth:0}).join(',');document.body.appendChild(p);});</script>")
    page = tmp_path / "probe.html"
    page.write_text(html.read_text().replace("</body>", probe + "</body>"))
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=10000"]
    dom = subprocess.run(flags + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120).stdout
    found = re.search(r'<pre id="probe">([0-9,]*)</pre>', dom)
    assert found, dom[-2000:]
    return [int(w) for w in found.group(1).split(",") if w]


def test_the_page_renders_in_chromium(report, tmp_path):
    widths = chromium_image_widths(report / "index.html", tmp_path)
    assert len(widths) == len(ENSEMBLE_FIGURES) + len(MEMBER_FIGURES) and min(widths) > 0, widths
