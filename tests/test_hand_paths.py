"""One kernel source, two backends: HandPlant's kernels give the same bits interpreted and compiled by numba, and
skipping the contact computation when the geometry rules contact out changes nothing.

Property test (hypothesis, derandomized): random parameter sets, objects, pushes, touches and motor commands; each
member of a 3-member ensemble run by the compiled kernels is compared with that member run interpreted, and with an
interpreted run that takes the full contact path every step (``HandPlant.always_contact``), output by output, bit
for bit (signs of zeros included). Every configuration shares one compilation (the parameters are data).
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from blocks.hand import HandPlant
from hand_reference import Members, simulate
from sim.block import MemberStreams

TICKS = 200


def run(kw, drive, members, n_ticks=TICKS, always=False, seed=7, backend="interpreted"):
    """[[outputs of member m at tick k, as arrays] per tick] per member, and the port names."""
    p = HandPlant(**kw)
    p.name = "hand"
    p.always_contact = always
    p.configure(1e-3)
    x = Members(p, MemberStreams(seed, "hand", members))
    names = list(p.outputs)
    out, _ = simulate(p, x, n_ticks, inputs=lambda k, t: drive(k, t, len(members)), outs=names, backend=backend)
    n = len(members)
    return names, [[[out[o][k] if n == 1 else out[o][k, m] for o in names] for k in range(n_ticks)]
                   for m in range(n)]


def same_bits(a, b):
    return np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


params = st.fixed_dictionaries({
    "substeps": st.integers(1, 3),
    "rotation_self_lock": st.booleans(),
    "object": st.fixed_dictionaries({
        "radius": st.floats(12.0, 35.0), "mass": st.floats(0.05, 0.6), "spread": st.floats(0.0, 6.0),
        "height": st.floats(20.0, 120.0)}),
    "contact": st.fixed_dictionaries({"k": st.floats(1.0, 8.0), "mu": st.floats(0.0, 1.0)}),
    "support": st.one_of(st.none(), st.fixed_dictionaries({"remove_at": st.floats(0.05, 0.25)})),
    "disturbance": st.one_of(st.none(), st.fixed_dictionaries({
        "force": st.floats(0.0, 15.0), "start": st.floats(0.0, 0.1), "stop": st.floats(0.15, 0.2),
        "ramp": st.floats(0.0, 0.05)})),
    "touches": st.lists(st.fixed_dictionaries({
        "finger": st.integers(1, 3), "at": st.floats(20.0, 45.0), "peak": st.floats(-1.0, 3.0),
        "duration": st.floats(0.02, 0.2)}), max_size=2),
})
commands = st.lists(st.floats(-1.0, 3.0), min_size=3, max_size=3)
closeness = st.floats(-3.0, 1.0)          # mm: how far the screws start from the object's nominal contact


def start_positions(radius, offset):
    """Screw positions near the first touch of a cylinder at the origin (from the nominal fingertip positions)."""
    from blocks.hand import nominal
    E = np.linspace(5.0, 58.0, 2000)
    out = []
    for f in (1, 2, 3):
        xy = nominal.fingertip(f, E)[:, :2]
        gap = np.linalg.norm(xy, axis=1) - (radius + 8.0)
        out.append(float(np.clip(E[int(np.argmax(gap <= 0.0))] + offset, 0.0, 58.0)))
    return out


@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck),
          phases=(Phase.explicit, Phase.generate))       # no shrinking: a failing example is printed as found
@given(kw=params, u=commands, ur=st.lists(st.floats(-1.5, 1.5), min_size=2, max_size=2), off=closeness,
       push=st.floats(-4.0, 4.0))
def test_single_run_ensemble_and_contact_skip_agree_bit_for_bit(kw, u, ur, off, push):
    kw = {**kw, "s0": start_positions(kw["object"]["radius"], off)}
    if kw["disturbance"] and kw["disturbance"]["stop"] < kw["disturbance"]["start"] + kw["disturbance"]["ramp"]:
        kw["disturbance"]["ramp"] = 0.0

    def drive(k, t, n):
        # per-member commands differ (member k gets a scaled copy), so members take different paths
        scale = np.arange(1, n + 1) / n if n > 1 else None
        d = {}
        for i, name in enumerate(("u1", "u2", "u3")):
            d[name] = u[i] * (scale if scale is not None else 1.0)
        if t > 0.08:
            d["ur1"], d["ur3"] = ur[0], ur[1]
        if 0.1 < t < 0.18:
            d["Fx"] = push
        if t > 0.2:
            d["lift"] = 1.0
        return d

    names, ens = run(kw, drive, [0, 1, 2], backend="compiled")
    for m in range(3):
        member_drive = lambda k, t, n, m=m: {key: (v[m] if isinstance(v, np.ndarray) else v)  # noqa: E731
                                             for key, v in drive(k, t, 3).items()}
        _, (alone,) = run(kw, member_drive, [m])
        _, (full,) = run(kw, member_drive, [m], always=True)
        for k in range(TICKS):
            for j, name in enumerate(names):
                e = ens[m][k][j]
                assert same_bits(alone[k][j], e), (m, k, name, alone[k][j], e)
                assert same_bits(full[k][j], alone[k][j]), ("skip", m, k, name, full[k][j], alone[k][j])


def test_the_property_test_exercises_contact_and_motion():
    """The drive of the property test really touches, moves and drops objects (else it could not fail)."""
    kw = {"object": {"radius": 30.0, "spread": 3.0}, "support": {"remove_at": 0.2}, "s0": start_positions(30.0, 0.5),
          "disturbance": {"force": 10.0, "start": 0.05, "stop": 0.15, "ramp": 0.02}}
    names, rec = run(kw, lambda k, t, n: {"u1": 1.5, "u2": 1.5, "u3": 1.5, "ur1": 0.5}, [0, 1, 2])
    fn2 = np.array([[r[names.index("fn2")] for r in m] for m in rec])
    obj = np.array([[r[names.index("obj")] for r in m] for m in rec])
    assert (fn2 > 0.5).any() and np.ptp(obj[:, :, 0]) > 0.1 and np.ptp(obj[:, :, 2]) > 0.1
