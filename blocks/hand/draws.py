"""HandPlant's random draws: per-run, per-bend and their streams.

Every Gaussian draw is truncated by resampling (a true truncated normal: a draw outside the bounds is drawn again
from the same stream, so nothing piles up at the bounds): the lock position at +-lock_clip, the relative lock step
at +-lock_step_clip, every other per-run Gaussian at +-3 standard deviations. An untruncated low lock step leaves a
run below every training run of the contact model, which then flags a finger that is never touched.

Streams (all from the member's own stream, so member k alone is bit-identical to member k of an ensemble): per
member one ``init`` stream for the per-run draws, one per finger for the per-bend lock draws, one for the per-tick
load-cell noise (children 0-4 of the member's seed sequence). The kernels cannot draw: the per-bend draws of the
first ``REBENDS`` re-bends of each finger are made at init (the same values, in the same order, that drawing at
each re-bend gives: each finger's lock stream serves only them), and the per-tick noise comes in as the block's
``w`` (``HandPlant.draw_generators`` names the noise stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TRUNC_SIGMA", "truncated_normals", "member_streams", "noise_generator", "per_run_draws",
           "per_bend_draws", "rebend_draws"]

#: every per-run Gaussian draw without its own bound is truncated at +- this many standard deviations
TRUNC_SIGMA = 3.0


@dataclass
class Streams:
    init: np.random.Generator
    locks: list
    noise: np.random.Generator


def _child(g: np.random.Generator, k: int) -> np.random.Generator:
    """Child ``k`` of a generator's seed sequence: what the first ``g.spawn(n)`` gives as its k-th generator, but
    without spawning (so it does not depend on how often the member's streams were spawned before)."""
    ss = g.bit_generator.seed_seq
    child = np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (k,), pool_size=ss.pool_size)
    return np.random.Generator(type(g.bit_generator)(child))


def member_streams(rng) -> list:
    """Per member: the init, lock (one per finger) and noise streams, children 0-4 of the member's stream."""
    return [Streams(_child(g, 0), [_child(g, 1), _child(g, 2), _child(g, 3)], _child(g, 4)) for g in rng.generators]


def noise_generator(g: np.random.Generator) -> np.random.Generator:
    """The per-tick load-cell noise stream of the member whose stream is ``g``."""
    return _child(g, 4)


def _bound(clip: float, sd: float) -> float:
    """A truncation of +-clip (in the draw's units) as a bound on the standard normal; inf if sd = 0."""
    return math.inf if sd == 0.0 else clip / sd


def truncated_normals(gen: np.random.Generator, bounds: np.ndarray) -> np.ndarray:
    """Standard normals z_j with |z_j| <= bounds[j], by resampling from ``gen``."""
    z = gen.standard_normal(bounds.shape[0])
    bad = np.abs(z) > bounds
    while bad.any():
        z[bad] = gen.standard_normal(int(bad.sum()))
        bad = np.abs(z) > bounds
    return z


def per_run_draws(p, gens: list) -> dict:
    """The per-run draws of every member (arrays with a leading member axis)."""
    det = p.deterministic
    sd = (lambda v: 0.0) if det else (lambda v: v)       # noqa: E731
    bounds = np.concatenate([np.full(3, TRUNC_SIGMA), np.full(3, _bound(p.lock_step_clip, p.lock_step_sd)),
                             np.full(6, TRUNC_SIGMA), np.full(3, _bound(p.lock_clip, p.lock_sd))])
    z = np.stack([truncated_normals(g, bounds) for g in gens])       # (n, 15), fixed layout
    unif = np.stack([g.random(8) for g in gens])                      # (n, 8)
    out = {
        "ggain": np.asarray(p.gravity_gain) * (1.0 + sd(p.gravity_gain_sd) * z[:, 0:3]),
        "lockf": np.asarray(p.lock_step) * (1.0 + sd(p.lock_step_sd) * z[:, 3:6]),
        "o_run": sd(p.zero_sd) * z[:, 6:9],
        "s_home": sd(p.home_sd) * z[:, 9:12],
        "sL": np.asarray(p.lock_mean) + sd(p.lock_sd) * z[:, 12:15],
    }
    lo, hi = p.vibration_freq
    out["vib_w"] = 2 * math.pi * (lo + (hi - lo) * unif[:, 0])
    out["vib_ph"] = 2 * math.pi * unif[:, 1:4]
    n = len(gens)
    if p.object is not None:
        spread = 0.0 if det else p.object.spread
        out["obj_xy"] = np.asarray(p.object.position) + spread * (2.0 * unif[:, 4:6] - 1.0)
    dist = p.disturbance
    if dist is not None:
        ds = 0.0 if det else dist.direction_spread
        deg = dist.direction + ds * (2.0 * unif[:, 6] - 1.0)
        ang = deg * (math.pi / 180.0)
        out["dirx"], out["diry"] = np.cos(ang), np.sin(ang)
        out["push_angle"] = deg - 90.0              # deg from +y, positive toward -x
    else:
        out["dirx"], out["diry"] = np.zeros(n), np.zeros(n)
        out["push_angle"] = np.zeros(n)
    return out


def per_bend_draws(p, finger: int, gens: list):
    """New lock position and lock step of ``finger`` (0-based) for the members whose lock streams are ``gens``."""
    bounds = np.array([_bound(p.lock_clip, p.lock_sd), _bound(p.lock_step_clip, p.lock_step_sd)])
    z = np.stack([truncated_normals(g, bounds) for g in gens])
    if p.deterministic:
        z[:] = 0.0
    return p.lock_mean[finger] + p.lock_sd * z[:, 0], p.lock_step[finger] * (1.0 + p.lock_step_sd * z[:, 1])


def rebend_draws(p, finger: int, gen: np.random.Generator, count: int):
    """The lock positions and lock steps of ``finger``'s (0-based) next ``count`` bends, from its lock stream
    ``gen``: the values :func:`per_bend_draws` gives when called once per bend (the same normals, consumed in
    the same order: each bend draws two, then redraws the out-of-range ones in order until both are in range)."""
    bounds = (_bound(p.lock_clip, p.lock_sd), _bound(p.lock_step_clip, p.lock_step_sd))
    buf = gen.standard_normal(2 * count + 16).tolist()
    pos = 0
    sL, lockf = [], []
    for _ in range(count):
        z = [0.0, 0.0]
        todo = [0, 1]
        while todo:
            if pos + len(todo) > len(buf):
                buf += gen.standard_normal(64).tolist()
            for j in todo:
                z[j] = buf[pos]
                pos += 1
            todo = [j for j in (0, 1) if abs(z[j]) > bounds[j]]
        if p.deterministic:
            z = [0.0, 0.0]
        sL.append(p.lock_mean[finger] + p.lock_sd * z[0])
        lockf.append(p.lock_step[finger] * (1.0 + p.lock_step_sd * z[1]))
    return sL, lockf
