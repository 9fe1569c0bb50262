"""The grasp summary that ``graspsim run`` prints for a stable-grasp run, from the plant's ground truth.

A run qualifies when it logged the hand plant (a block named ``hand`` with its ``fn``, ``Ftip``, ``E``, ``obj``,
``slip`` and ``dropped`` outputs), the phase logic (``phase.phase1..3``) and the fingertip controllers
(``finger1..3.contact``, ``finger1..3.F_est``) with the virtual frame's targets (``vf.Fd1..3``): the names
``diagrams/stable_grasp.yaml`` uses. Per finger: the detection time, E and the true tip force at detection, the
samples between the first true contact force and the detection, and how far E moved after detection while in
Phase 2; when the phase logic ended the attempt (``phase.failed``, logged), the finger and the reason; then the
start of Phase 3, the force tracking error after 2 s of Phase 3 (estimate and truth against the
target), the object's slip after the support went away, whether it is held, and the push's peak displacement.
"""

from __future__ import annotations

import math

import numpy as np

REQUIRED = ("hand.fn1", "hand.Ftip1", "hand.E1", "hand.obj", "hand.slip", "hand.dropped", "phase.phase1",
            "finger1.contact", "finger1.F_est", "vf.Fd1")
SETTLE = 2.0          # s into Phase 3 after which the force tracking is judged
HELD_SLIP = 5.0       # mm: more slip than this is a drop


def applies(result) -> bool:
    return all(name in result for name in REQUIRED)


def _member(a, k):
    a = np.asarray(a)
    return a if k is None else a[k]


def _first(mask) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def push_window(config) -> tuple[float, float, float] | None:
    """(start, stop, ramp) of the hand's configured push, s, or None."""
    try:
        d = config["blocks"]["hand"].get("disturbance")
    except (KeyError, TypeError, AttributeError):
        return None
    if not isinstance(d, dict) or not d.get("force"):
        return None
    return float(d.get("start", 0.0)), float(d.get("stop", 2.2)), float(d.get("ramp", 0.2))


def grasp_metrics(result, k: int | None = None) -> dict:
    """The summary's numbers for member ``k`` of ``result`` (None: a single run)."""
    t = np.asarray(result.t)
    dt = float(t[1] - t[0]) if t.size > 1 else 1e-3
    g = lambda name: _member(result[name], k)  # noqa: E731
    phase = g("phase.phase1")
    k3 = _first(phase >= 3)
    fingers = []
    for i in (1, 2, 3):
        contact, fn, E = g(f"finger{i}.contact"), g(f"hand.fn{i}"), g(f"hand.E{i}")
        kd, kt = _first(contact), _first(fn > 0)
        f = {"finger": i, "detected": None if kd is None else float(t[kd]),
             "E": None if kd is None else float(E[kd]), "F_tip": None if kd is None else float(g(f"hand.Ftip{i}")[kd]),
             "lag": None if kd is None or kt is None else kd - kt, "moved": None}
        if kd is not None:
            end = k3 if k3 is not None else t.size
            f["moved"] = float(np.abs(E[kd:max(end, kd + 1)] - E[kd]).max())
        fingers.append(f)
    m = {"fingers": fingers, "phase3": None if k3 is None else float(t[k3]), "tracking": None,
         "failed": None, "reason": None}
    if "phase.failed" in result.signals:
        failed = g("phase.failed")
        kf = _first(failed > 0)
        if kf is not None:
            i = int(failed[kf])
            m["failed"] = i
            m["reason"] = (f"finger {i} reached P_approach (E = {float(g(f'hand.E{i}')[kf]):.2f} mm at "
                           f"{float(t[kf]):.3f} s) without contact: object beyond reach")
    push = push_window(result.config)
    if k3 is not None:
        k_settle = k3 + int(round(SETTLE / dt))
        k_end = t.size if push is None else min(t.size, int(round(push[0] / dt)))
        if k_settle < k_end:
            est, true = [], []
            for i in (1, 2, 3):
                Fd = g(f"vf.Fd{i}")[k_settle:k_end]
                est.append(float(np.sqrt(np.mean((g(f"finger{i}.F_est")[k_settle:k_end] - Fd) ** 2))))
                true.append(float(np.sqrt(np.mean((g(f"hand.Ftip{i}")[k_settle:k_end] - Fd) ** 2))))
            m["tracking"] = {"from": float(t[k_settle]), "to": float(t[k_end - 1]), "estimated": est, "true": true}
    slip = g("hand.slip")
    m["slip"] = float(np.max(slip))
    m["dropped"] = bool(np.any(g("hand.dropped")))
    m["held"] = k3 is not None and not m["dropped"] and m["slip"] <= HELD_SLIP
    m["push"] = None
    if push is not None:
        start, stop, ramp = push
        k0 = int(round(start / dt))
        if k0 < t.size:
            xy = g("hand.obj")[:2]
            disp = np.hypot(xy[0] - xy[0, k0], xy[1] - xy[1, k0])
            k1 = min(t.size, int(round((stop + ramp) / dt)) + 1)
            k_ret = min(t.size - 1, int(round((stop + ramp + 3.0) / dt)))
            m["push"] = {"start": start, "stop": stop + ramp, "peak": float(disp[k0:k1].max()),
                         "after_3s": float(disp[k_ret]) if k_ret >= k1 else None,
                         # the direction drawn for this run (deg from +y, positive toward -x), when logged
                         "angle": float(g("hand.push_angle")[0]) if "hand.push_angle" in result.signals else None}
    return m


def _num(v, fmt="{:.2f}", none="-"):
    return none if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def format_single(m: dict) -> list[str]:
    lines = ["  finger  detected [s]  E [mm]  true tip force [N]  lag [samples]  E moved after [mm]"]
    for f in m["fingers"]:
        lines.append(f"  {f['finger']:<6}  {_num(f['detected'], '{:.3f}'):>12}  {_num(f['E']):>6}  "
                     f"{_num(f['F_tip']):>18}  {_num(f['lag'], '{:d}'):>13}  {_num(f['moved']):>18}")
    if m["phase3"] is None:
        lines.append(f"  attempt ended: {m['reason']}" if m.get("reason")
                     else "  Phase 3 never began (not every finger detected a contact)")
        return lines
    lines.append(f"  Phase 3 from {m['phase3']:.3f} s")
    tr = m["tracking"]
    if tr is not None:
        lines.append(f"  force error, RMS {tr['from']:.2f}-{tr['to']:.2f} s: estimated vs target "
                     f"{' / '.join(_num(v) for v in tr['estimated'])} N; true vs target "
                     f"{' / '.join(_num(v) for v in tr['true'])} N")
    state = "held" if m["held"] else ("dropped" if m["dropped"] else "not held")
    lines.append(f"  object: {state}, slip {m['slip']:.2f} mm after the support went away")
    p = m["push"]
    if p is not None:
        toward = "" if p.get("angle") is None else f" at {p['angle']:+.1f} deg from +y"
        lines.append(f"  push {p['start']:.2f}-{p['stop']:.2f} s{toward}: peak displacement {p['peak']:.2f} mm, "
                     f"{_num(p['after_3s'])} mm 3 s after the release")
    return lines


def format_ensemble(ms: list[dict]) -> list[str]:
    from sim.montecarlo import wilson_interval
    n = len(ms)
    held = sum(m["held"] for m in ms)
    lo, hi = wilson_interval(held, n)
    lines = [f"  held in {held} of {n} members ({100.0 * held / n:.1f} %, 95 % interval {100 * lo:.1f}-"
             f"{100 * hi:.1f} %); dropped in {sum(m['dropped'] for m in ms)}; Phase 3 reached in "
             f"{sum(m['phase3'] is not None for m in ms)}"]
    failed = [m["failed"] for m in ms if m.get("failed")]
    if failed:
        lines.append(f"  attempt ended with the object beyond reach in {len(failed)} (a finger reached P_approach "
                     f"without contact: " + ", ".join(f"finger {i} in {failed.count(i)}" for i in (1, 2, 3)
                                                      if failed.count(i)) + ")")
    for i in range(3):
        dets = [m["fingers"][i] for m in ms if m["fingers"][i]["detected"] is not None]
        if dets:
            lag = [f["lag"] for f in dets if f["lag"] is not None]
            lines.append(f"  finger {i + 1}: detected in {len(dets)}; E {np.mean([f['E'] for f in dets]):.2f} mm mean; "
                         f"true tip force at detection max {max(f['F_tip'] for f in dets):.2f} N; lag max "
                         f"{max(lag) if lag else '-'} samples; E moved after max "
                         f"{max(f['moved'] for f in dets):.2f} mm")
    tr = [m["tracking"] for m in ms if m["tracking"] is not None]
    if tr:
        est = np.array([x["estimated"] for x in tr])
        true = np.array([x["true"] for x in tr])
        lines.append(f"  force error after {SETTLE:g} s of Phase 3 (RMS, worst finger): estimated median "
                     f"{np.median(est.max(axis=1)):.2f} N, max {est.max():.2f} N; true median "
                     f"{np.median(true.max(axis=1)):.2f} N, max {true.max():.2f} N")
    lines.append(f"  slip: median {np.median([m['slip'] for m in ms]):.2f} mm, max {max(m['slip'] for m in ms):.2f} mm")
    pushes = [m["push"] for m in ms if m["push"] is not None]
    if pushes:
        lines.append(f"  push: peak displacement median {np.median([p['peak'] for p in pushes]):.2f} mm, max "
                     f"{max(p['peak'] for p in pushes):.2f} mm")
    return lines


def member_metrics(result) -> list[dict] | None:
    """:func:`grasp_metrics` of every member of ``result`` (a list of one for a single run), or None when the run
    is not a stable grasp. What an ensemble reduces each chunk of members to (``sim.montecarlo``)."""
    if not applies(result):
        return None
    if result.n_members == 1:
        return [grasp_metrics(result)]
    return [grasp_metrics(result, k) for k in range(result.n_members)]


def columns(m: dict) -> dict:
    """One member's metrics as flat columns (members.csv): ``held``, ``dropped``, ``slip`` (mm), ``phase3`` (s),
    ``failed`` (0, or the finger that reached P_approach without contact),
    per finger ``fingerI.detected`` (s), ``.E`` (mm), ``.F_tip`` (N, true tip force at detection), ``.lag``
    (samples), ``.moved`` (mm), then ``force_errorI.estimated`` / ``.true`` (RMS N after SETTLE s of Phase 3) and
    the push's ``push.peak`` / ``push.after_3s`` (mm). Undefined values are None."""
    out = {"held": bool(m["held"]), "dropped": bool(m["dropped"]), "slip": m["slip"], "phase3": m["phase3"],
           "failed": m.get("failed") or 0}
    for f in m["fingers"]:
        for key in ("detected", "E", "F_tip", "lag", "moved"):
            out[f"finger{f['finger']}.{key}"] = f[key]
    tr = m["tracking"]
    for i in range(3):
        out[f"force_error{i + 1}.estimated"] = None if tr is None else tr["estimated"][i]
        out[f"force_error{i + 1}.true"] = None if tr is None else tr["true"][i]
    p = m["push"]
    out["push.peak"] = None if p is None else p["peak"]
    out["push.after_3s"] = None if p is None else p["after_3s"]
    return out


#: summary.json's key for :func:`json_summary`
JSON_KEY = "grasp"

#: the column ``sim.montecarlo`` reports first, as the ensemble's headline rate
HEADLINE = ("held", "grasp success rate (object held)")


def summarize_members(ms: list[dict]) -> str:
    """The grasp summary of many members from their :func:`grasp_metrics`."""
    return "\n".join(["grasp:"] + format_ensemble(ms))


def json_summary(result) -> dict | None:
    """The single run's :func:`grasp_metrics` for summary.json (key ``grasp``), or None when it is not a grasp."""
    if not applies(result) or result.n_members != 1:
        return None
    return grasp_metrics(result)


def summarize(diagram, result) -> str | None:
    """The grasp summary as text, or None when the run is not a stable grasp (see the module docstring)."""
    if not applies(result):
        return None
    if result.n_members == 1:
        return "\n".join(["grasp:"] + format_single(grasp_metrics(result)))
    return summarize_members(member_metrics(result))
