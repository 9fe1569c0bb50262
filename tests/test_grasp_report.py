"""``graspsim report grasp``: on one real grasp with a push (run once per session), the report's files exist, its
numbers equal those computed here independently from the plant's ground truth, the GIF has the frames asked for,
and the HTML renders in headless Chromium with every image loaded (a screenshot is kept in the tmp folder)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.cli import main

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 24
#: the shipped push as it is: Fig. 23 is judged from 2 s into Phase 3 (~5.7 s) until the push at 7 s, and the
#: object watched 3 s after the release (9.4 s); a 1 s push moves the rotations by only 0.9 deg
PUSH_SETS: list[str] = []


@pytest.fixture(scope="session")
def grasp_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("grasp_report") / "run"
    d = sim.load(ROOT / "diagrams" / "grasp_push.yaml", overrides=PUSH_SETS)
    r = sim.run(d, seed=14)
    r.save(out)
    return out, sim.results.load(out)


@pytest.fixture(scope="session")
def report(grasp_run, tmp_path_factory):
    folder, _ = grasp_run
    out = folder.parent / "report"
    assert main(["report", "grasp", str(folder), "--out", str(out), "--animate", "--frames", str(FRAMES)]) == 0
    return out


def first(mask):
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def test_files(report):
    for name in ("index.html", "report.md", "metrics.json", "animation.gif", "el_curves.png", "forces.png",
                 "object.png", "angles.png", "topview.png"):
        assert (report / name).stat().st_size > 1000, name
    md = (report / "report.md").read_text()
    for heading in ("Fig. 22", "Fig. 23", "Fig. 24"):
        assert heading in md
    assert "FAIL" not in md, md           # this grasp meets every criterion (the return too)


def test_metrics_from_ground_truth(grasp_run, report):
    """Every number re-derived here from the plant's truth with plain numpy, not with the report's code."""
    _, r = grasp_run
    m = json.loads((report / "metrics.json").read_text())
    t = np.asarray(r.t)
    dt = t[1] - t[0]
    k3 = first(r["phase.phase1"] >= 3)
    for i in (1, 2, 3):
        kd, kt = first(r[f"finger{i}.contact"]), first(r[f"hand.fn{i}"] > 0)
        f = m["fig22"]["fingers"][i - 1]
        assert f["lag"] == kd - kt
        assert f["F_tip"] == pytest.approx(r[f"hand.Ftip{i}"][kd], abs=1e-12)
        assert f["moved"] == pytest.approx(np.max(np.abs(r[f"hand.E{i}"][kd:max(k3, kd + 1)] - r[f"hand.E{i}"][kd])))
    assert m["fig22"]["k3"] == k3 == max(first(r[f"finger{i}.contact"]) for i in (1, 2, 3))
    # Fig. 23 from 2 s after Phase 3 begins until the push
    dist = r.config["blocks"]["hand"]["disturbance"]
    ks, kp = k3 + round(2.0 / dt), round(dist["start"] / dt)
    rms = max(np.sqrt(np.mean((r[f"finger{i}.F_est"][ks:kp] - r[f"vf.Fd{i}"][ks:kp]) ** 2)) for i in (1, 2, 3))
    true = max(np.mean(np.abs(r[f"hand.Ftip{i}"][ks:kp] / r[f"vf.Fd{i}"][ks:kp] - 1)) for i in (1, 2, 3))
    assert m["fig23"]["rms"] == pytest.approx(rms, rel=1e-9)
    assert m["fig23"]["true_mean"] == pytest.approx(true, rel=1e-9)
    # ... and on the fingers whose screw stays below its lock zone (the lock mean - 1.3 mm) through Phase 3
    zone = {1: 44.6 - 1.3, 2: 45.4 - 1.3, 3: 45.0 - 1.3}
    clear = [np.mean(np.abs(r[f"hand.Ftip{i}"][ks:kp] / r[f"vf.Fd{i}"][ks:kp] - 1)) for i in (1, 2, 3)
             if np.max(r[f"hand.E{i}"][k3:kp]) < zone[i]]
    assert clear, "the 30 mm object's grasp has fingers clear of the lock"
    assert m["fig23"]["true_clear"] == pytest.approx(max(clear), rel=1e-9)
    # the balance through Lami's theorem instead of the vector sum: f_i / sin(angle between the other two) equal
    P = r["vf.P"][:, k3:kp]
    u = [(P - r[f"fk.X{i}"][:, k3:kp]) / np.linalg.norm(P - r[f"fk.X{i}"][:, k3:kp], axis=0) for i in (1, 2, 3)]
    sin = lambda a, b: np.abs(a[0] * b[1] - a[1] * b[0])  # noqa: E731
    lami = [r[f"vf.Fd{i}"][k3:kp] / sin(u[(i) % 3], u[(i + 1) % 3]) for i in (1, 2, 3)]
    assert np.allclose(lami[0], lami[1], rtol=1e-9) and np.allclose(lami[1], lami[2], rtol=1e-9)
    assert m["fig23"]["balance"] <= 1e-6
    phi_err = max(np.max(np.abs(r[f"hand.A{j}"][ks:kp] - np.clip(180 - r[f"vf.Ad{j}"][ks:kp], 0, 100))) for j in (1, 3))
    assert m["fig23"]["angle"] == pytest.approx(phi_err, rel=1e-12)
    # Fig. 24: forces while the push is at full force, slip and peak displacement until the release
    k_on, k_off = round((dist["start"] + dist["ramp"]) / dt), round(dist["stop"] / dt)
    k_rel = round((dist["stop"] + dist["ramp"]) / dt)
    fn_min = min(r[f"hand.fn{i}"][k_on:k_off].min() for i in (1, 2, 3))
    xy = r["hand.obj"][:2]
    peak = np.max(np.hypot(xy[0, kp:k_rel] - xy[0, kp], xy[1, kp:k_rel] - xy[1, kp]))
    assert m["fig24"]["fn_min"] == pytest.approx(fn_min, rel=1e-12)
    assert m["fig24"]["slip"] == pytest.approx(r["hand.slip"][k_rel] - r["hand.slip"][kp], abs=1e-12)
    assert m["fig24"]["peak"] == pytest.approx(peak, rel=1e-12)
    assert m["fig24"]["dropped"] is bool(np.any(r["hand.dropped"]))
    print(f"\nreport grasp: lag {[f['lag'] for f in m['fig22']['fingers']]}, RMS {rms:.3f} N, true {true:.3f}, "
          f"push fn_min {fn_min:.2f} N, peak {peak:.2f} mm")
    # the tables show the same numbers, and a pass only where the limits hold
    md = (report / "report.md").read_text()
    assert re.search(rf"\| RMS F_est - F_d, N, worst finger \| {rms:.3g} \| <= 0.2 \| "
                     rf"{'pass' if rms <= 0.2 else 'FAIL'} \|", md), md


def test_gif_has_the_frames(report):
    from PIL import Image
    with Image.open(report / "animation.gif") as im:
        assert im.n_frames == FRAMES
        assert im.size[0] > 100 and im.size[1] > 100


def test_html_renders_in_chromium(report, tmp_path):
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("no chromium on PATH (apt-get install chromium; .ci/run installs it)")
    html = (report / "index.html").read_text()
    n_img = html.count("<img ")
    assert n_img == 6          # five figures and the animation
    # a copy of the page with a probe that lists every image's natural width once the page has loaded
    probe = ("<script>window.addEventListener('load',function(){var im=[].slice.call(document.images);"
             "var p=document.createElement('pre');p.id='probe';p.textContent=im.map(function(i){"
             "return i.complete?i.naturalWidth:0}).join(',');document.body.appendChild(p);});</script>")
    page = tmp_path / "probe.html"
    page.write_text(html.replace("</body>", probe + "</body>"))
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=10000"]
    dom = subprocess.run(flags + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120).stdout
    found = re.search(r'<pre id="probe">([0-9,]*)</pre>', dom)
    assert found, dom[-2000:]
    widths = [int(w) for w in found.group(1).split(",")]
    assert len(widths) == n_img and min(widths) > 0, widths
    shot = tmp_path / "grasp_report.png"
    subprocess.run(flags + ["--window-size=1100,3000", f"--screenshot={shot}", (report / "index.html").as_uri()],
                   capture_output=True, timeout=120)
    assert shot.stat().st_size > 10000
    print(f"\nscreenshot: {shot}")


@pytest.mark.parametrize("case, message", [
    ("empty", "no run results"),
    ("not_grasp", "not a stable-grasp run: missing logged signal(s) hand.E1"),
    ("missing", "missing logged signal(s) vf.P"),
])
def test_bad_input_is_one_line_exit_2(case, message, grasp_run, tmp_path, capsys):
    folder, r = grasp_run
    target = tmp_path / case
    if case == "not_grasp":
        sim.run(sim.load(ROOT / "diagrams" / "pid_step.yaml"), duration=0.01).save(target)
    elif case == "missing":
        with np.load(folder / "signals.npz") as z:
            arrays = {k: z[k] for k in z.files if k != "vf.P"}
        target.mkdir()
        np.savez(target / "signals.npz", **arrays)
        shutil.copy(folder / "config.yaml", target / "config.yaml")
    else:
        target.mkdir()
    assert main(["report", "grasp", str(target), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_the_summary_names_the_push_direction_drawn_for_the_run(grasp_run):
    """The push line of the grasp summary states the logged direction (that ``hand.push_angle`` is the direction
    the object is pushed along is tested on the plant itself, in tests/test_hand_plant.py)."""
    from reports.grasp_summary import format_single, grasp_metrics
    r = grasp_run[1]
    m = grasp_metrics(r)
    angle = float(np.asarray(r["hand.push_angle"])[0])
    assert m["push"]["angle"] == angle and -20.0 <= angle <= 20.0
    line = next(x for x in format_single(m) if x.lstrip().startswith("push "))
    assert f"at {angle:+.1f} deg from +y:" in line
