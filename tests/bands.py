"""A small synthetic generator of finger-bending data (E, L) for the contact tests and the benchmark.

It stands in for the hand plant's bends (docs/model.md) where a fast, plant-free source is wanted: each run
bends the finger at a constant speed from straight (E = 0) to ``e_max`` and rests there; L is a smooth gravity curve,
a smooth lock shift (tanh ramp of width
``w_lock``) at a per-run lock position drawn from a truncated normal around ``lock_mu`` (45 mm), a per-run zeroing
offset, a random-walk drift, white noise and a hand vibration. E and L are quantised to ``res`` (0.01).
``touches`` adds half-sine fingertip forces (a "contact twice" run, Fig. 7).

Nothing here is the code under test; it only makes data (and :func:`brute_contact`, the contact tests' brute-force
reference of a fitted model's decision).
"""

from __future__ import annotations

import numpy as np


def bend_run(rng, *, e_max=52.0, speed=11.8, dt=1e-3, rest=0.2, lock_mu=45.0, lock_sd=0.4, lock_clip=0.8,
             w_lock=0.25, dl_lock=1.5, k_sp=0.05, gravity=0.6, b_l=0.02, noise=0.03, drift=5e-4, vib=0.015,
             res=0.01, touches=()):
    """One bend: returns (E, L, f_touch) arrays, quantised to ``res``."""
    n_move = int(round(e_max / (speed * dt)))
    n_rest = int(round(rest / dt))
    s = np.concatenate([np.arange(n_move) * speed * dt, np.full(n_rest, e_max)])
    v = np.concatenate([np.full(n_move, speed), np.zeros(n_rest)])
    s_lock = lock_mu + np.clip(rng.normal(0, lock_sd), -lock_clip, lock_clip)
    lam = 0.5 * (1 + np.tanh((s - s_lock) / w_lock))
    grav = gravity * (1 + rng.normal(0, 0.03)) * np.sin(0.5 * np.pi * np.minimum(s, 60.0) / 45.0) ** 2
    shift = lam * (dl_lock * (1 + rng.normal(0, 0.1)) + k_sp * np.maximum(0.0, s - s_lock))
    t = np.arange(s.size) * dt
    f_v = rng.uniform(20, 40)
    phase = rng.uniform(0, 2 * np.pi)
    f_touch = np.zeros_like(s)
    for (e_at, peak) in touches:
        k0 = int(np.argmin(np.abs(s - e_at)))
        k = np.arange(400)
        idx = k0 + k
        ok = idx < s.size
        f_touch[idx[ok]] += peak * np.sin(np.pi * k[ok] / 400)
    gain = np.where(s < s_lock, 1.6, 0.9)
    L = (grav + shift + b_l * v + rng.normal(0, 0.03) + np.cumsum(rng.normal(0, drift, s.size))
         + rng.normal(0, noise, s.size) + vib * np.sin(2 * np.pi * f_v * t + phase) + gain * f_touch)
    E = s + rng.normal(0, 0.02)
    q = lambda x: np.round(x / res) * res  # noqa: E731
    return q(E), q(L), f_touch


def make_bands(n_runs=20, seed=0, **kw):
    """``n_runs`` bends concatenated: dict with float arrays E, L and int array run."""
    rng = np.random.default_rng(seed)
    Es, Ls, runs = [], [], []
    for r in range(n_runs):
        E, L, _ = bend_run(rng, **kw)
        Es.append(E)
        Ls.append(L)
        runs.append(np.full(E.size, r))
    return {"E": np.concatenate(Es), "L": np.concatenate(Ls), "run": np.concatenate(runs)}


def small_band(n=150, seed=0, width=0.05, shift_at=None, res=0.01, duplicates=0):
    """A tiny noisy band (for the literal-vs-fast cross-checks): E uniform in [0, n*res*2), L a smooth curve plus
    noise of ``width``, an optional step-like smooth shift, quantised to ``res``; ``duplicates`` extra copies."""
    rng = np.random.default_rng(seed)
    E = np.sort(rng.uniform(0, n * res * 2, n))
    L = 0.3 * np.sin(E) + rng.normal(0, width, n)
    if shift_at is not None:
        L += 0.2 * 0.5 * (1 + np.tanh((E - shift_at) / 0.05))
    pts = np.column_stack([np.round(E / res) * res, np.round(L / res) * res])
    if duplicates:
        pts = np.vstack([pts, pts[rng.integers(0, n, duplicates)]])
    return pts


def points(data) -> np.ndarray:
    return np.column_stack([data["E"], data["L"]])


def brute_contact(m, qE, qL):
    """contact <=> #{p in D : A^2 dIE^2 + B^2 dIL^2 <= R^2} < T for the fitted model ``m`` at the integer lattice
    queries (qE, qL), in integers (base unit 0.01: A = B = 1 here)."""
    R = round(m.t_eps_ / 0.01)
    T = m.t_min_pts_                         # count rule ge_others: the other points, and a query is not in D
    D = m.U_
    out = []
    for s in range(0, len(qE), 500):
        d0 = D[None, :, 0] - qE[s:s + 500, None]
        d1 = D[None, :, 1] - qL[s:s + 500, None]
        out.append(((d0 * d0 + d1 * d1) <= R * R).sum(axis=1) < T)
    return np.concatenate(out)
