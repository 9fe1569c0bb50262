"""Contact-model report: the paper's Figs. 8, 11, 13 and 14 for a model and its data, as PNGs and one HTML page.

    from reports.contact import build_report
    build_report(model, data, "reports/finger1/", run=run_data)

``data``/``run`` are :class:`reports.bends_data.Data` objects or dicts with arrays ``E``, ``L`` (and ``run``).
"""

from __future__ import annotations

import numpy as np


def _arrays(d):
    if d is None:
        return None
    if isinstance(d, dict):
        return np.asarray(d["E"], float), np.asarray(d["L"], float), (None if d.get("run") is None
                                                                      else np.asarray(d["run"]))
    return d.E, d.L, d.run


def fig_bends(E, L, run, title="Load cell against lead-screw position (Fig. 8)"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if run is not None and np.unique(run).size <= 400:
        runs = np.unique(run)
        cmap = plt.get_cmap("viridis")
        for i, r in enumerate(runs):
            sel = run == r
            ax.plot(E[sel], L[sel], lw=0.4, color=cmap(i / max(1, runs.size - 1)), alpha=0.7)
    else:
        ax.plot(E, L, ",", color="C0", alpha=0.5)
    ax.set_xlabel("lead-screw position E [mm]")
    ax.set_ylabel("load cell L [N]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return fig


def fig_density(E, L, px=(0.1, 0.02)):
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    fig, ax = plt.subplots(figsize=(8, 4.5))
    be = np.arange(E.min(), E.max() + px[0], px[0])
    bl = np.arange(L.min(), L.max() + px[1], px[1])
    H, xe, ye = np.histogram2d(E, L, bins=[be, bl])
    im = ax.pcolormesh(xe, ye, np.ma.masked_equal(H.T, 0), norm=LogNorm(vmin=1, vmax=max(2, H.max())),
                       cmap="magma_r", shading="flat")
    fig.colorbar(im, ax=ax, label=f"points per {px[0]} mm x {px[1]} N pixel")
    ax.set_xlabel("E [mm]")
    ax.set_ylabel("L [N]")
    ax.set_title("Data density of D (Fig. 11)")
    occ = H[H > 0]
    return fig, {"pixels occupied": int(occ.size), "median count of occupied pixels": float(np.median(occ)),
                 "max count": int(H.max())}


def fig_clusters(model):
    """DBSCAN(D, Eps, MinPts) at the tuned values (exact): core vs border, and D points Alg. 2 flags leave-one-out."""
    import matplotlib.pyplot as plt
    from blocks.contact import _Pairs, _coords, threshold
    from scipy.spatial import cKDTree
    X = _coords(model.U_, model.lattice)
    pairs = _Pairs(X, cKDTree(X.astype(float)), model.eps_k_ * model.lattice.M)
    nc, no, core, labels = pairs.dbscan(threshold(model.min_pts_, model.count_rule))
    P = model.points()
    loo = model.table_.self_counts - 1 < model.T_
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(P[core, 0], P[core, 1], ",", color="C0", label=f"core ({int(core.sum())})")
    ax.plot(P[~core, 0], P[~core, 1], ".", ms=2, color="C1", label=f"border ({int((~core).sum())})")
    if loo.any():
        ax.plot(P[loo, 0], P[loo, 1], "x", ms=4, color="C3",
                label=f"flagged by Alg. 2 leave-one-out ({int(loo.sum())})")
    ax.set_xlabel("E [mm]")
    ax.set_ylabel("L [N]")
    ax.set_title(f"Tuned DBSCAN: Eps = {model.eps_:g}, MinPts = {model.min_pts_}: "
                 f"{nc} cluster(s), {no} outlier(s) (Fig. 13)")
    ax.legend(loc="upper left", markerscale=4, fontsize=8)
    return fig, {"clusters": nc, "outliers": no, "core points": int(core.sum()),
                 "border points": int((~core).sum()), "leave-one-out flagged": int(loo.sum())}


def fig_run(model, E, L, D_pts, name="run"):
    import matplotlib.pyplot as plt
    c = np.asarray(model.is_contact(E, L), dtype=bool)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), gridspec_kw={"height_ratios": [3, 2]})
    ax1.plot(D_pts[:, 0], D_pts[:, 1], ",", color="0.75", label="D (non-contact data)")
    ax1.plot(E[~c], L[~c], ".", ms=1.5, color="C0", label="run: no contact")
    ax1.plot(E[c], L[c], ".", ms=3, color="C3", label=f"run: contact ({int(c.sum())})")
    ax1.set_xlabel("E [mm]")
    ax1.set_ylabel("L [N]")
    ax1.set_title(f"Algorithm 2 on {name}: tEps = {model.t_eps_:g}, tMinPts = {model.t_min_pts_} (Fig. 14)")
    ax1.legend(loc="upper left", markerscale=4, fontsize=8)
    k = np.arange(E.size)
    ax2.plot(k, L, lw=0.6, color="C0", label="L [N]")
    ax2b = ax2.twinx()
    ax2b.fill_between(k, 0, c.astype(float), step="mid", color="C3", alpha=0.3, label="contact")
    ax2b.set_ylim(0, 1.05)
    ax2b.set_ylabel("contact")
    ax2.set_xlabel("sample")
    ax2.set_ylabel("L [N]")
    flagged_E = E[c]
    info = {"samples": int(E.size), "flagged": int(c.sum())}
    if c.any():
        info["first flag at sample"] = int(np.argmax(c))
        info["flagged E range [mm]"] = f"{flagged_E.min():g} .. {flagged_E.max():g}"
    return fig, info


def build_report(model, data, folder, run=None, title=None):
    """Write index.html, report.md and bends/density/clusters/run PNGs into ``folder``; returns the HTML path."""
    import matplotlib
    matplotlib.use("Agg")
    from reports.page import ReportPage
    E, L, runs = _arrays(data)
    s = model.summary()
    page = ReportPage(title or "Contact model")
    page.text(f"Algorithm 1 ({s['method']}, count rule {s['count_rule']}) on {s['n_points']} distinct lattice points "
              f"(from {s['n_raw_points']} rows, resolution {s['resolution'][0]:g} mm x {s['resolution'][1]:g} N): "
              f"Eps = {s['eps']:g}, MinPts = {s['min_pts']} after {s['n_checks']} checks of the paper's loop. "
              f"With FoS_eps = {s['fos_eps']:g} and FoS_pts = {s['fos_pts']:g}: tEps = {s['t_eps']:g}, "
              f"tMinPts = {s['t_min_pts']}. A real-time point is contact when fewer than tMinPts points of D lie "
              f"within tEps of it (closed ball, exact integer lattice distances).")
    page.table(["quantity", "value"], [[k, v] for k, v in s.items()])
    page.figure(fig_bends(E, L, runs), "bends", "Fig. 8: the bends of D, one line per run")
    f, info = fig_density(E, L)
    page.figure(f, "density", "Fig. 11: data density (0.1 mm x 0.02 N pixels, log colour)")
    page.table(["density", "value"], [[k, v] for k, v in info.items()])
    f, info = fig_clusters(model)
    page.figure(f, "clusters", "Fig. 13: DBSCAN at the tuned (Eps, MinPts): one cluster, no outliers")
    page.table(["clusters", "value"], [[k, v] for k, v in info.items()])
    if run is not None:
        rE, rL, _ = _arrays(run)
        name = getattr(run, "path", "") or "the run"
    else:
        if runs is not None:
            sel = runs == runs[0]
            rE, rL, name = E[sel], L[sel], f"run {runs[0]} of D"
        else:
            rE, rL, name = E, L, "D"
    f, info = fig_run(model, rE, rL, model.points(), name)
    page.figure(f, "run", f"Fig. 14: Algorithm 2 on {name}")
    page.table(["run", "value"], [[k, v] for k, v in info.items()])
    return page.write(folder)
