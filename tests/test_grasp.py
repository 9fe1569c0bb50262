"""Grasp blocks (ForwardKinematics, VirtualFrame, PhaseLogic, PhaseSelect, OnDelay, SqueezeSchedule) against
independent references.

References written here, not taken from blocks/grasp.py: the virtual frame re-derived with plain vector algebra
(centroid, projection, barycentric inside test, Lami's theorem through cross products), the hand plant's own
fingertip ground truth for the forward kinematics, and plain state machines of the phase rules, the timer and
the squeeze schedule. The blocks are written once to the compiled contract (``sim/block.py``): they run here on the
interpreted backend through ``sim.testing.drive_block``, and every block's kernels are checked to give the same
bits compiled (``assert_backends_agree``) on inputs that cover every branch and option.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import sim
from blocks.grasp import ForwardKinematics, OnDelay, PhaseLogic, PhaseSelect, SqueezeSchedule, VirtualFrame
from sim.errors import ParameterError, UserError
from sim.testing import assert_backends_agree, drive_block

D2 = np.array([0.0, 1.0])


def cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _member(v, j):
    """Member j's value of an input given for several members: a row of an (n, 2) array, an element of an (n,)
    array; anything else is shared by every member."""
    if isinstance(v, np.ndarray) and v.ndim == 2:
        return v[j]
    if isinstance(v, np.ndarray) and v.ndim == 1:
        return bool(v[j]) if v.dtype == bool else float(v[j])
    return v


def _stack(values):
    if isinstance(values[0], np.ndarray):
        return np.stack(values)
    return np.array(values, dtype=bool if isinstance(values[0], (bool, np.bool_)) else float)


def run_block(block, inputs_per_tick, n):
    """Drive a block tick by tick (interpreted backend); returns the list of outputs per tick. With ``n`` > 1 the
    inputs hold n members ((n, 2) and (n,) arrays; other values are shared): each member is driven alone and each
    output is stacked member-first. With ``n`` = 1 vector inputs are (2,) arrays."""
    if n == 1:
        return drive_block(block, inputs_per_tick, 1e-3)[0]
    per_member = [drive_block(block, [tuple(_member(v, j) for v in u) for u in inputs_per_tick], 1e-3)[0]
                  for j in range(n)]
    res = []
    for k in range(len(inputs_per_tick)):
        ys = [m[k] for m in per_member]
        res.append(tuple(_stack([y[p] for y in ys]) for p in range(len(ys[0]))) if isinstance(ys[0], tuple)
                   else _stack(ys))
    return res


# ====================================================================== virtual frame
def random_geometries(n, seed):
    """Random fingertip triangles with the centroid's projection P strictly inside (test's own algebra)."""
    rng = np.random.default_rng(seed)
    X1 = rng.uniform([-80, -20], [0, 80], (4 * n, 2))
    X2 = rng.uniform([-30, -90], [30, -10], (4 * n, 2))
    X3 = rng.uniform([0, -20], [80, 80], (4 * n, 2))
    G = (X1 + X2 + X3) / 3
    s = (G - X2) @ D2
    P = X2 + s[:, None] * D2
    # barycentric coordinates of P in X1 X2 X3: all > margin means strictly inside
    T = np.stack([X1 - X3, X2 - X3], axis=-1)                  # (m, 2, 2)
    lam12 = np.linalg.solve(T, (P - X3)[..., None])[..., 0]
    lam = np.column_stack([lam12, 1 - lam12.sum(axis=1)])
    keep = (lam > 1e-3).all(axis=1) & (s > 0)
    return X1[keep][:n], X2[keep][:n], X3[keep][:n], P[keep][:n]


def test_virtual_frame_balances_forces_on_random_geometries():
    n = 2500
    X1, X2, X3, P = random_geometries(n, seed=1)
    assert len(X1) == n
    F2 = np.random.default_rng(2).uniform(1.0, 20.0, n)
    vf = VirtualFrame(angles="desired")
    (Fd1, Fd2, Fd3, Ad1, Ad3, Pout, valid), = run_block(vf, [(X1, X2, X3, 0.0, 0.0, F2)], n)
    assert valid.all()
    np.testing.assert_allclose(Pout, P, atol=1e-9)
    u1 = (P - X1) / np.linalg.norm(P - X1, axis=1)[:, None]
    u3 = (P - X3) / np.linalg.norm(P - X3, axis=1)[:, None]
    u2 = np.broadcast_to(D2, u1.shape)
    # the desired angles are the obtuse angles between the force vectors
    np.testing.assert_allclose(Ad1, np.degrees(np.arccos(np.clip(u1 @ D2, -1, 1))), atol=1e-6)
    np.testing.assert_allclose(Ad3, np.degrees(np.arccos(np.clip(u3 @ D2, -1, 1))), atol=1e-6)
    # positive magnitudes, force balance, Lami's ratios
    assert (Fd1 > 0).all() and (Fd3 > 0).all()
    np.testing.assert_array_equal(Fd2, F2)
    resid = Fd1[:, None] * u1 + Fd2[:, None] * u2 + Fd3[:, None] * u3
    assert np.abs(np.linalg.norm(resid, axis=1)).max() <= 1e-9
    k1 = Fd1 / np.abs(cross(u2, u3))
    k2 = Fd2 / np.abs(cross(u1, u3))
    k3 = Fd3 / np.abs(cross(u1, u2))
    np.testing.assert_allclose(k1, k2, rtol=1e-9)
    np.testing.assert_allclose(k3, k2, rtol=1e-9)
    # moment balance about the centroid of the triangle (any point works when the lines meet at P)
    G = (X1 + X2 + X3) / 3
    moment = sum(cross(X - G, F) for X, F in ((X1, Fd1[:, None] * u1), (X2, Fd2[:, None] * u2),
                                               (X3, Fd3[:, None] * u3)))
    assert np.abs(moment).max() <= 1e-6


def test_virtual_frame_measured_angles_equal_desired_at_the_fixed_point():
    X1, X2, X3, P = random_geometries(300, seed=3)
    F2 = np.full(len(X1), 10.0)
    d = run_block(VirtualFrame(angles="desired"), [(X1, X2, X3, 0.0, 0.0, F2)], len(X1))[0]
    # encoders reading phi = 180 - Ad: the measured mode must give the same forces
    m = run_block(VirtualFrame(angles="measured"), [(X1, X2, X3, 180.0 - d[3], 180.0 - d[4], F2)], len(X1))[0]
    np.testing.assert_allclose(m[0], d[0], rtol=1e-9)
    np.testing.assert_allclose(m[2], d[2], rtol=1e-9)
    # measured mode uses the encoders, not the geometry: 180 - phi = A (Eqs. 9-10 with the given angles)
    phi1, phi3 = np.full(len(X1), 30.0), np.full(len(X1), 40.0)
    m = run_block(VirtualFrame(angles="measured", projection="abs"), [(X1, X2, X3, phi1, phi3, F2)], len(X1))[0]
    A1, A3 = np.radians(150.0), np.radians(140.0)
    np.testing.assert_allclose(m[0], -10 * math.sin(A3) / math.sin(A1 + A3), rtol=1e-12)
    np.testing.assert_allclose(m[2], -10 * math.sin(A1) / math.sin(A1 + A3), rtol=1e-12)
    assert m[6].all()


def outside_geometries(n, seed):
    """P outside the triangle (fingers 1 and 3 on one side, or the centroid behind finger 2)."""
    rng = np.random.default_rng(seed)
    X1 = rng.uniform([-80, -20], [80, 80], (6 * n, 2))
    X2 = rng.uniform([-30, -90], [30, 90], (6 * n, 2))
    X3 = rng.uniform([-80, -20], [80, 80], (6 * n, 2))
    G = (X1 + X2 + X3) / 3
    s = (G - X2) @ D2
    P = X2 + s[:, None] * D2
    T = np.stack([X1 - X3, X2 - X3], axis=-1)
    with np.errstate(all="ignore"):
        lam12 = np.linalg.solve(T, (P - X3)[..., None])[..., 0]
    lam = np.column_stack([lam12, 1 - lam12.sum(axis=1)])
    out = (lam < -1e-3).any(axis=1) | (s < -1e-3)
    return X1[out][:n], X2[out][:n], X3[out][:n], s[out][:n]


def test_virtual_frame_outside_the_triangle_is_invalid_and_holds_the_last_targets():
    n = 1000
    X1, X2, X3, _ = random_geometries(n, seed=4)
    Y1, Y2, Y3, s = outside_geometries(n, seed=5)
    assert len(Y1) == n and (s < 0).any() and (s > 0).any()
    F2 = np.full(n, 10.0)
    for tau in (0.0, 0.05):
        vf = VirtualFrame(angles="desired", angle_tau=tau)
        ticks = [(X1, X2, X3, 0.0, 0.0, F2), (Y1, Y2, Y3, 0.0, 0.0, F2 * 2), (Y1, Y2, Y3, 0.0, 0.0, F2 * 3)]
        good, bad, bad2 = run_block(vf, ticks, n)
        assert good[6].all() and not bad[6].any() and not bad2[6].any()
        for j in range(6):
            np.testing.assert_array_equal(bad[j], good[j])
            np.testing.assert_array_equal(bad2[j], good[j])
    # before any valid sample: Fd = 0, Ad = 180, P = (0, 0)
    first, = run_block(VirtualFrame(angles="desired"), [(Y1, Y2, Y3, 0.0, 0.0, F2)], n)
    assert not first[6].any() and not first[0].any() and (first[3] == 180.0).all() and not first[5].any()


def test_virtual_frame_abs_projection_reflects_and_gives_unbalanced_forces():
    n = 400
    Y1, Y2, Y3, s = outside_geometries(4 * n, seed=6)
    behind = s < -1.0
    Y1, Y2, Y3 = Y1[behind][:n], Y2[behind][:n], Y3[behind][:n]
    F2 = np.full(len(Y1), 10.0)
    Fd1, Fd2, Fd3, Ad1, Ad3, P, valid = run_block(VirtualFrame(angles="desired", projection="abs"),
                                                  [(Y1, Y2, Y3, 0.0, 0.0, F2)], len(Y1))[0]
    assert valid.all()                                    # the paper's Eq. 7 has no guard
    G = (Y1 + Y2 + Y3) / 3
    np.testing.assert_allclose(P[:, 1], Y2[:, 1] + np.abs((G - Y2) @ D2), atol=1e-9)   # reflected
    u1 = (P - Y1) / np.linalg.norm(P - Y1, axis=1)[:, None]
    u3 = (P - Y3) / np.linalg.norm(P - Y3, axis=1)[:, None]
    resid = np.linalg.norm(Fd1[:, None] * u1 + Fd2[:, None] * D2 + Fd3[:, None] * u3, axis=1)
    bad = (Fd1 <= 0) | (Fd3 <= 0) | (resid > 1e-6)
    assert bad.mean() > 0.5, "a reflected projection should mostly fail (negative or unbalanced forces)"


def symmetric_135(F2=5.0, d=10.0):
    """Fingertips 1 and 3 at 135 deg from finger 2's push, the centroid's projection exactly at P = (0, 0)."""
    c = math.sqrt(0.5)
    X1 = np.array([-d * c, d * c])
    X3 = np.array([d * c, d * c])
    X2 = np.array([0.0, -2 * d * c])
    return X1, X2, X3, F2


def test_virtual_frame_sign_trap_at_135_degrees():
    X1, X2, X3, F2 = symmetric_135()
    expected = F2 * math.sqrt(0.5)                        # Lami: f1 = F2 sin 135 / sin 90 = 3.54 N
    vf = VirtualFrame(angles="desired")
    Fd1, _, Fd3, Ad1, Ad3, P, valid = run_block(vf, [(X1, X2, X3, 0.0, 0.0, F2)], 1)[0]
    assert valid and Ad1 == pytest.approx(135.0, abs=1e-9) and Ad3 == pytest.approx(135.0, abs=1e-9)
    assert Fd1 == pytest.approx(expected, rel=1e-12) and Fd3 == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(P, [0.0, 0.0], atol=1e-12)
    # acute deviation angles (45 deg) in the same formula: -3.54 N (the paper's formula as printed, no guard)
    Fd1, _, Fd3, _, _, _, valid = run_block(VirtualFrame(angles="desired", convention="acute", projection="abs"),
                                            [(X1, X2, X3, 0.0, 0.0, F2)], 1)[0]
    assert valid and Fd1 == pytest.approx(-expected, rel=1e-12) and Fd3 == pytest.approx(-expected, rel=1e-12)
    # with the guard the negative targets are refused
    assert not run_block(VirtualFrame(angles="desired", convention="acute"), [(X1, X2, X3, 0.0, 0.0, F2)], 1)[0][6]
    # the measured mode with the encoders at phi = 45 deg: 180 - 45 = 135 (obtuse), 45 with acute
    m = run_block(VirtualFrame(), [(X1, X2, X3, 45.0, 45.0, F2)], 1)[0]
    assert m[0] == pytest.approx(expected, rel=1e-12)
    m = run_block(VirtualFrame(convention="acute", projection="abs"), [(X1, X2, X3, 45.0, 45.0, F2)], 1)[0]
    assert m[0] == pytest.approx(-expected, rel=1e-12)


def test_virtual_frame_angle_low_pass():
    X1, X2, X3, F2 = symmetric_135()
    Y1 = X1 + np.array([-3.0, 0.0])           # finger 1 further out: its desired angle changes
    tau, T = 0.05, 1e-3
    ticks = [(X1, X2, X3, 0.0, 0.0, F2)] + [(Y1, X2, X3, 0.0, 0.0, F2)] * 5
    plain = run_block(VirtualFrame(angles="desired"), ticks, 1)
    filt = run_block(VirtualFrame(angles="desired", angle_tau=tau), ticks, 1)
    a = T / (tau + T)
    ref = plain[0][3]
    for k in range(1, 6):
        ref = ref + a * (plain[k][3] - ref)
        assert filt[k][3] == pytest.approx(ref, abs=1e-12)
        assert filt[k][0] == plain[k][0]       # the forces use the unfiltered angles


def vf_ticks(seed, K=600):
    """Random fingertips (mostly outside any grasp), encoders and forces as ticks of one member, with the cases
    that take every branch: all fingertips at one point, a fingertip at infinity or NaN, a NaN encoder, F2 = 0,
    repeated ticks, and grasp-like triangles (valid in the checked modes)."""
    rng = np.random.default_rng(seed)
    G1, G2, G3, _ = random_geometries(K, seed + 1)
    out = []
    for k in range(K):
        if k % 3 == 0:
            X = [G1[k], G2[k], G3[k]]
        else:
            X = [rng.uniform([-60, -80], [60, 80]) for _ in range(3)]
        a1, a3, F2 = float(rng.uniform(0, 100)), float(rng.uniform(0, 100)), float(rng.uniform(1, 15))
        if k % 41 == 5:
            X = [np.zeros(2)] * 3
        if k % 43 == 6:
            X[k % 3] = np.array([math.inf if k % 2 else math.nan, 1.0])
        if k % 47 == 7:
            a1 = math.nan
        if k % 53 == 8:
            F2 = 0.0
        out.append((*X, a1, a3, F2))
        if k % 11 == 9:
            out.append(out[-1])
    return out


@pytest.mark.parametrize("angles", ["measured", "desired"])
@pytest.mark.parametrize("projection", ["checked", "abs"])
@pytest.mark.parametrize("convention", ["obtuse", "acute"])
def test_virtual_frame_backends_agree(angles, projection, convention):
    """The compiled kernels give the interpreted bits in every mode (one compilation: the options are data)."""
    ticks = vf_ticks(7)
    for tau in (0.0, 0.02):
        out = assert_backends_agree(VirtualFrame(angles=angles, projection=projection, convention=convention,
                                                 angle_tau=tau), ticks)
        valid = [o[6] for o in out]
        assert not all(valid)
        # acute angles inside the triangle always give negative targets, which the guard refuses
        assert any(valid) == (not (convention == "acute" and projection == "checked" and angles == "desired"))


def test_outputs_are_new_arrays_whose_values_follow_the_inputs():
    """Vector outputs are new arrays every tick (never an input, never shared between ticks), and repeated inputs
    give the values of a fresh evaluation."""
    seq = [(30.0, 33.0, 41.0, 20.0, 25.0), (30.0, 33.0, 41.0, 20.0, 25.0), (30.0, 33.5, 41.0, 21.0, 25.0),
           (30.0, 33.5, 41.0, 20.0, 25.0), (30.0, 33.0, 41.0, 20.0, 25.0)]
    got = run_block(ForwardKinematics(), seq, 1)
    for k, u in enumerate(seq):
        fresh = run_block(ForwardKinematics(), [u], 1)[0]
        for i in range(3):
            assert type(got[k][i]) is np.ndarray and got[k][i].dtype == float and got[k][i].shape == (2,)
            assert np.array_equal(got[k][i], fresh[i])
    assert len({id(X) for tick in got for X in tick}) == 15
    # the frame: the same fingertips, the angles changing, then an invalid sample (held), then repeats
    X = got[0]
    Y = (np.array([-20.0, 0.0]), np.array([0.0, 50.0]), np.array([20.0, 0.0]))      # centroid behind finger 2
    ticks = [(*X, 20.0, 25.0, 10.0), (*X, 20.0, 25.0, 10.0), (*X, 20.0, 26.0, 10.0), (*Y, 20.0, 26.0, 10.0),
             (*Y, 20.0, 26.0, 10.0), (*X, 20.0, 26.0, 12.0), (*X, 20.0, 26.0, 12.0)]
    single = run_block(VirtualFrame(), ticks, 1)
    assert [o[6] for o in single] == [True, True, True, False, False, True, True]
    for k, o in enumerate(single):
        assert all(o[5] is not v for v in ticks[k][:3]) and all(o[5] is not q[5] for q in single[:k])
        if o[6]:
            fresh = run_block(VirtualFrame(), [ticks[k]], 1)[0]
            for p in range(7):
                assert np.array_equal(np.asarray(o[p]), np.asarray(fresh[p])), (k, p)
        else:
            for p in range(6):
                assert np.array_equal(np.asarray(o[p]), np.asarray(single[2][p])), (k, p)
    assert_backends_agree(VirtualFrame(), ticks)


def test_virtual_frame_parameter_errors():
    with pytest.raises(ParameterError, match="angles must be one of"):
        VirtualFrame(angles="measure")
    with pytest.raises(ParameterError, match="projection"):
        VirtualFrame(projection="none")
    with pytest.raises(ParameterError, match="convention"):
        VirtualFrame(convention="right")
    with pytest.raises(ParameterError, match="angle_tau must be >= 0"):
        VirtualFrame(angle_tau=-1)
    assert VirtualFrame(angles="desired").inputs["A1"].default == 0.0 and VirtualFrame().inputs["A1"].default is None



# ---------------------------------------------------------------------- the circumcentre option
def circle_geometries(n, seed):
    """Fingertips on circles round random object centres (radius 20-44 mm, as the tips round a cylinder), finger 2
    below the centre, 1 and 3 on either side above it, each tip jittered by up to 1 mm (the circle then is not
    the object's any more, but still the one through the three points)."""
    rng = np.random.default_rng(seed)
    C = rng.uniform([-15, -15], [15, 15], (n, 2))
    R = rng.uniform(20, 44, n)
    ang = np.column_stack([rng.uniform(100, 170, n), rng.uniform(250, 290, n), rng.uniform(10, 80, n)])
    X = [C + R[:, None] * np.column_stack([np.cos(np.radians(a)), np.sin(np.radians(a))])
         + rng.uniform(-1, 1, (n, 2)) for a in ang.T]
    return X[0], X[1], X[2], C


def circumcentre_reference(X1, X2, X3):
    """The point equidistant from the three tips, by a direct 2x2 solve of |P - X1|^2 = |P - X2|^2 = |P - X3|^2."""
    A = 2 * np.stack([X1 - X2, X3 - X2], axis=1)                                   # (n, 2, 2)
    b = np.stack([(X1 ** 2).sum(1) - (X2 ** 2).sum(1), (X3 ** 2).sum(1) - (X2 ** 2).sum(1)], axis=1)
    return np.linalg.solve(A, b[..., None])[..., 0]


def test_circumcentre_point_and_balance_against_a_direct_solve():
    """``point: circumcentre``: P is the point equidistant from the tips (a direct solve); Fd2 = F2 is finger 2's
    force along d2 with the force itself along P - X2; the three forces balance (sum ~ 0) with every line through
    P (so the moments vanish); Ad_m the angle of P - X_m with d2; measured angles balance the headings."""
    X1, X2, X3, C = circle_geometries(300, 21)
    P = circumcentre_reference(X1, X2, X3)
    F2 = np.random.default_rng(4).uniform(2, 15, len(X1))
    d = run_block(VirtualFrame(angles="desired", point="circumcentre"), [(X1, X2, X3, 0.0, 0.0, F2)], len(X1))[0]
    Fd1, Fd2, Fd3, Ad1, Ad3, Pout, valid = d
    # the reference's own inside test (barycentric coordinates) and finger 2 pushing into the object
    T = np.stack([X1 - X3, X2 - X3], axis=-1)
    lam12 = np.linalg.solve(T, (P - X3)[..., None])[..., 0]
    inside = (np.column_stack([lam12, 1 - lam12.sum(1)]) > 0).all(1) & ((P - X2) @ D2 > 0)
    assert inside.sum() > 250
    assert np.array_equal(valid, inside)
    v = valid
    np.testing.assert_allclose(Pout[v], P[v], atol=1e-9)
    u1 = (P - X1) / np.linalg.norm(P - X1, axis=1)[:, None]
    u3 = (P - X3) / np.linalg.norm(P - X3, axis=1)[:, None]
    w2 = (P - X2) / np.linalg.norm(P - X2, axis=1)[:, None]
    G2 = F2 / (w2 @ D2)
    ref = np.linalg.solve(np.stack([u1, u3], axis=-1), (-G2[:, None] * w2)[..., None])[..., 0]
    np.testing.assert_allclose(Fd1[v], ref[v, 0], rtol=1e-9)
    np.testing.assert_allclose(Fd3[v], ref[v, 1], rtol=1e-9)
    np.testing.assert_array_equal(Fd2[v], F2[v])
    total = Fd1[:, None] * u1 + Fd3[:, None] * u3 + G2[:, None] * w2
    assert np.abs(total[v]).max() < 1e-9 * F2.max() * 10
    np.testing.assert_allclose(Ad1[v], np.degrees(np.arccos(np.clip(u1 @ D2, -1, 1)))[v], atol=1e-7)
    np.testing.assert_allclose(Ad3[v], np.degrees(np.arccos(np.clip(u3 @ D2, -1, 1)))[v], atol=1e-7)
    # without jitter the circumcentre is the object's centre
    Cy = np.random.default_rng(22).uniform(-15, 15, (50, 2))
    Xc = [Cy + 30.0 * np.column_stack([np.cos(np.radians(a)), np.sin(np.radians(a))]) for a in (135.0, 270.0, 45.0)]
    e = run_block(VirtualFrame(angles="desired", point="circumcentre"), [(*Xc, 0.0, 0.0, 10.0)], 50)[0]
    assert e[6].all()
    np.testing.assert_allclose(e[5], Cy, atol=1e-9)
    np.testing.assert_allclose(e[0], e[2], rtol=1e-12)            # the symmetric case: Fd1 = Fd3 = F2/sqrt(2)
    np.testing.assert_allclose(e[0], 10.0 / np.sqrt(2), rtol=1e-12)
    # measured angles: the targets balance the headings (sin phi, -cos phi) and (-sin phi, -cos phi)
    phi1, phi3 = 180.0 - Ad1 + 3.0, 180.0 - Ad3 - 2.0
    m = run_block(VirtualFrame(angles="measured", point="circumcentre"), [(X1, X2, X3, phi1, phi3, F2)], len(X1))[0]
    h1 = np.column_stack([np.sin(np.radians(phi1)), -np.cos(np.radians(phi1))])
    h3 = np.column_stack([-np.sin(np.radians(phi3)), -np.cos(np.radians(phi3))])
    refm = np.linalg.solve(np.stack([h1, h3], axis=-1), (-G2[:, None] * w2)[..., None])[..., 0]
    ok = m[6]
    assert ok.sum() > 200 and not (ok & ~valid).any()
    np.testing.assert_allclose(m[0][ok], refm[ok, 0], rtol=1e-9)
    np.testing.assert_allclose(m[2][ok], refm[ok, 1], rtol=1e-9)
    assert ((refm[valid & ~ok] <= 0).any(axis=1)).all()             # refused only for a non-positive force
    np.testing.assert_array_equal(m[3][ok], Ad1[ok])                 # Ad from the geometry in both modes


def test_circumcentre_on_finger_2s_line_is_the_paper():
    """When the circumcentre lies on finger 2's line (w_2 = d2) the targets are Eqs. 9-10 with that P."""
    C, r = np.array([3.0, 5.0]), 40.0
    X1, X2, X3 = (C + r * np.array([np.cos(np.radians(a)), np.sin(np.radians(a))]) for a in (140.0, 270.0, 30.0))
    P = circumcentre_reference(X1[None], X2[None], X3[None])[0]
    assert abs(P[0] - X2[0]) < 1e-9 and np.allclose(P, C)
    c = run_block(VirtualFrame(angles="desired", point="circumcentre"), [(X1, X2, X3, 0.0, 0.0, 8.0)], 1)[0]
    a1, a3 = P - X1, P - X3
    s1, s3 = abs(a1[0]) / np.linalg.norm(a1), abs(a3[0]) / np.linalg.norm(a3)
    c1, c3 = a1[1] / np.linalg.norm(a1), a3[1] / np.linalg.norm(a3)
    s13 = s1 * c3 + c1 * s3
    assert c[6]
    np.testing.assert_allclose([c[0], c[2]], [-8.0 * s3 / s13, -8.0 * s1 / s13], rtol=1e-9)


def test_circumcentre_invalid_geometry_holds():
    """Collinear tips, P outside the triangle (an obtuse triangle), P behind finger 2 and a non-finite tip are
    invalid: every output holds its last valid value."""
    good = (np.array([-30.0, 30.0]), np.array([0.0, -40.0]), np.array([30.0, 30.0]))
    bad = [(np.array([-30.0, 0.0]), np.array([0.0, 0.0]), np.array([30.0, 0.0])),          # collinear
           (np.array([-30.0, -30.0]), np.array([0.0, -40.0]), np.array([30.0, -30.0])),    # obtuse: P outside
           (np.array([-30.0, 30.0]), np.array([0.0, 40.0]), np.array([30.0, 30.0])),       # P behind finger 2
           (np.array([-30.0, 30.0]), np.array([0.0, -40.0]), np.array([math.inf, 30.0]))]  # non-finite
    for angles in ("desired", "measured"):
        ticks = [(*good, 45.0, 45.0, 10.0)] + [(*b, 45.0, 45.0, 10.0) for b in bad] + [(*good, 45.0, 45.0, 10.0)]
        out = run_block(VirtualFrame(angles=angles, point="circumcentre"), ticks, 1)
        assert [o[6] for o in out] == [True, False, False, False, False, True], angles
        for o in out[1:5]:
            for k in range(6):
                assert np.array_equal(np.asarray(o[k]), np.asarray(out[0][k]))
        assert_backends_agree(VirtualFrame(angles=angles, point="circumcentre"), ticks)
    first = run_block(VirtualFrame(angles="desired", point="circumcentre"), [(*bad[0], 0.0, 0.0, 10.0)], 1)[0]
    assert first[:5] == (0.0, 0.0, 0.0, 180.0, 180.0) and np.array_equal(first[5], [0.0, 0.0]) and not first[6]


@pytest.mark.parametrize("angles", ["measured", "desired"])
def test_circumcentre_backends_agree(angles):
    """The circumcentre kernels give the interpreted bits compiled, with and without the angle filter, on ticks
    with valid and invalid geometry."""
    ticks = vf_ticks(7)
    X1, X2, X3, _ = circle_geometries(20, 23)
    ticks += [(X1[k], X2[k], X3[k], 30.0 + k, 28.0 - k / 2, 5.0 + k) for k in range(20)]
    for tau in (0.0, 0.02):
        out = assert_backends_agree(VirtualFrame(angles=angles, angle_tau=tau, point="circumcentre"), ticks)
        valid = [o[6] for o in out]
        assert any(valid) and not all(valid)


def test_point_projection_is_the_default_bit_for_bit():
    """``point: projection`` is the default and leaves the block as it was: the same kernels, the same state
    layout, the same outputs."""
    a, b = VirtualFrame(), VirtualFrame(point="projection")
    assert a.state_names == b.state_names and len(a.state_names) == 14
    assert a.output_kernel is b.output_kernel and a.update_kernel is b.update_kernel
    c = VirtualFrame(point="circumcentre")
    assert len(c.state_names) == 15 and c.output_kernel is not a.output_kernel
    ticks = vf_ticks(3)
    for x, y in zip(run_block(a, ticks, 1), run_block(b, ticks, 1)):
        for k in range(7):
            assert np.asarray(x[k]).tobytes() == np.asarray(y[k]).tobytes()


def test_point_parameter_errors():
    with pytest.raises(ParameterError, match="point must be one of"):
        VirtualFrame(point="centre")
    with pytest.raises(ParameterError, match="projection: abs applies to point: projection only"):
        VirtualFrame(point="circumcentre", projection="abs")
    with pytest.raises(ParameterError, match="convention: acute"):
        VirtualFrame(point="circumcentre", convention="acute")


# ====================================================================== forward kinematics
FK_PLANT = """
name: fk-truth
duration: 5.0
blocks:
  hand: {type: HandPlant, object: null, deterministic: true, lock_mean: 45.0, res_E: 1.0e-12, res_A: 1.0e-12}
  u1: {type: Constant, value: 3.0}
  u2: {type: Constant, value: 2.4}
  u3: {type: Constant, value: 2.8}
  r1: {type: Pulse, amplitude: 3.0, baseline: -1.0, pulse_period: 1.3}
  r3: {type: Pulse, amplitude: 2.5, baseline: -0.5, pulse_period: 0.9, delay: 0.3}
wires: [u1.y -> hand.u1, u2.y -> hand.u2, u3.y -> hand.u3, r1.y -> hand.ur1, r3.y -> hand.ur3]
log: [hand.E*, hand.A*, hand.X*, hand.lock*]
"""


@pytest.fixture(scope="module")
def fk_truth():
    return sim.run(sim.loader.loads(FK_PLANT))


def fk_samples(E1, E2, E3, A1, A3, backend="interpreted"):
    """The stateless kinematics at every sample (one tick per sample): X1, X2, X3 as (samples, 2) arrays."""
    ticks = [tuple(map(float, u)) for u in zip(E1, E2, E3, A1, A3)]
    out, _ = drive_block(ForwardKinematics(), ticks, 1e-3, backend)
    return [np.stack([o[i] for o in out]) for i in range(3)]


def test_forward_kinematics_matches_the_plant_with_nominal_parameters(fk_truth):
    r = fk_truth
    assert (r["hand.lock1"] == 45.0).all()
    E = [r[f"hand.E{i}"] for i in (1, 2, 3)]
    A1, A3 = r["hand.A1"], r["hand.A3"]
    assert E[0].min() < 1 and E[0].max() > 55 and np.ptp(A1) > 20 and np.ptp(A3) > 20   # through the lock
    X = fk_samples(E[0], E[1], E[2], A1, A3)
    for i in range(3):
        truth = r[f"hand.X{i + 1}"][:2].T          # results keep time on the last axis
        np.testing.assert_allclose(X[i], truth, rtol=0, atol=1e-9)


def test_forward_kinematics_uses_the_nominal_lock_not_the_draw():
    # at E = 47 mm a plant bend whose lock came out at 45.6 mm is 1.4 mm past its lock, the model 2 mm
    fk = ForwardKinematics()
    X1 = run_block(fk, [(47.0, 47.0, 47.0, 20.0, 20.0)], 1)[0][0]
    X1b = run_block(ForwardKinematics(lock=45.6), [(47.0, 47.0, 47.0, 20.0, 20.0)], 1)[0][0]
    assert np.linalg.norm(X1 - X1b) > 0.1
    with pytest.raises(ParameterError, match="link_lengths"):
        ForwardKinematics(link_lengths=[[70, 50]])
    with pytest.raises(ParameterError, match="lock"):
        ForwardKinematics(lock=[45, 45])
    with pytest.raises(ParameterError, match="kappa1 must be > 0"):
        ForwardKinematics(kappa1=0)


def test_forward_kinematics_same_bits_as_the_plant_kinematics_near_and_far_from_the_lock():
    """Both backends against the plant's own ``finger_kinematics`` and ``headings`` (B_i + r h_i) to the bit, with
    the screw positions far before the lock (where log(1 + exp(t)) = t is taken without the call), in the lock
    zone and past it, and the boundary of the shortcut itself."""
    from blocks.hand.kinematics import FINGER_BASES, finger_kinematics, finger_reach, headings
    fk = ForwardKinematics()
    L = fk.link_lengths
    rng = np.random.default_rng(21)
    w = fk.smin_width
    edge = 45.0 - 36.0 * w                      # t = (s_L - E)/w = 36 here
    sets = {"mixed": rng.uniform(-2.0, 70.0, (3, 600)), "far": rng.uniform(0.0, 40.0, (3, 200)),
            "zone": rng.uniform(42.0, 48.0, (3, 200)),
            "edge": edge + np.array([-3, -2, -1, 0, 1, 2, 3])[None, :] * 1e-13 + np.zeros((3, 1))}
    for name, E in sets.items():
        A1, A3 = rng.uniform(0.0, 100.0, E.shape[1]), rng.uniform(0.0, 100.0, E.shape[1])
        got = fk_samples(E[0], E[1], E[2], A1, A3)
        compiled = fk_samples(E[0], E[1], E[2], A1, A3, backend="compiled")
        for i, phi in ((0, A1), (1, np.zeros_like(A1)), (2, A3)):
            r = finger_kinematics(E[i], 45.0, L[i, 0], L[i, 1], fk._k1, fk._k2, w)[0]
            np.testing.assert_array_equal(finger_reach(E[i], 45.0, L[i, 0], L[i, 1], fk._k1, fk._k2, w), r)
            h, _ = headings(i + 1, phi * (math.pi / 180.0))
            want = np.asarray(FINGER_BASES[i]) + r[:, None] * h
            np.testing.assert_array_equal(got[i], want, err_msg=f"{name}: finger {i + 1}")
            np.testing.assert_array_equal(compiled[i], want, err_msg=f"{name}: finger {i + 1}, compiled")
    # a lock per finger, and the exact lock position t = 0 (log 2 without the call)
    ticks = [(44.0, 45.5, 46.0, 10.0, 80.0), (30.0, 45.5, 60.0, 0.0, 100.0)] + \
        [tuple(map(float, u)) for u in zip(*rng.uniform(40.0, 50.0, (3, 50)), *rng.uniform(0, 100, (2, 50)))]
    assert_backends_agree(ForwardKinematics(lock=[44.0, 45.5, 46.0]), ticks)


def test_virtual_frame_same_bits_compiled_on_random_grasps():
    """The desired angles (atan2) and forces of 2000 grasp geometries, one tick each: the compiled kernels give
    the interpreted bits, and a geometry evaluated after the others gives the bits of the same geometry alone (a
    valid sample without the angle filter does not depend on the state)."""
    X1, X2, X3, _ = random_geometries(2000, seed=31)
    F2 = np.random.default_rng(32).uniform(1.0, 20.0, len(X1))
    for angles in ("desired", "measured"):
        phi = np.random.default_rng(33).uniform(0.0, 100.0, (2, len(X1)))
        ticks = [(X1[k], X2[k], X3[k], float(phi[0][k]), float(phi[1][k]), float(F2[k])) for k in range(len(X1))]
        full = assert_backends_agree(VirtualFrame(angles=angles), ticks)
        assert any(o[6] for o in full)
        for k in range(0, len(X1), 50):
            if full[k][6]:
                one = run_block(VirtualFrame(angles=angles), [ticks[k]], 1)[0]
                for p in range(7):
                    assert np.array_equal(np.asarray(one[p]), np.asarray(full[k][p])), (angles, k, p)


@pytest.mark.parametrize("convention", ["obtuse", "acute"])
def test_virtual_frame_measured_forces_follow_eqs_9_10_on_random_encoders(convention):
    """Eqs. 9-10 as printed, with A_m = 180 - phi_m (obtuse) or phi_m (acute), evaluated here in radians with
    the math module: the block's algebraic form must agree on random encoder readings (no geometry guard)."""
    n = 3000
    rng = np.random.default_rng(41)
    phi1, phi3 = rng.uniform(0.0, 100.0, n), rng.uniform(0.0, 100.0, n)
    F2 = rng.uniform(0.5, 20.0, n)
    A1 = np.radians(180.0 - phi1) if convention == "obtuse" else np.radians(phi1)
    A3 = np.radians(180.0 - phi3) if convention == "obtuse" else np.radians(phi3)
    keep = np.abs(np.sin(A1 + A3)) > 0.05
    X1, X2, X3 = np.tile([-30.0, 20.0], (n, 1)), np.tile([0.0, -40.0], (n, 1)), np.tile([30.0, 20.0], (n, 1))
    Fd1, Fd2, Fd3, _, _, _, valid = run_block(VirtualFrame(projection="abs", convention=convention),
                                              [(X1, X2, X3, phi1, phi3, F2)], n)[0]
    assert valid.all()
    want1 = np.array([-f * math.sin(a3) / math.sin(a1 + a3) for f, a1, a3 in zip(F2, A1, A3)])
    want3 = np.array([-f * math.sin(a1) / math.sin(a1 + a3) for f, a1, a3 in zip(F2, A1, A3)])
    # (the reference's sin(pi - A) loses relative accuracy when a force is near 0: an absolute floor of 1e-12 N)
    np.testing.assert_allclose(Fd1[keep], want1[keep], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Fd3[keep], want3[keep], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(Fd2, F2)


@pytest.mark.parametrize("angles", ["measured", "desired"])
@pytest.mark.parametrize("projection", ["checked", "abs"])
def test_virtual_frame_non_finite_fingertips_are_invalid(angles, projection):
    """A fingertip at infinity or NaN makes the sample invalid in every mode and on both backends (the outputs
    hold)."""
    X1, X2, X3, F2 = symmetric_135()
    bad = [((math.inf, X1[1]), X2, X3), ((X1[0], -math.inf), X2, X3), (X1, (math.nan, X2[1]), X3),
           (X1, X2, (X3[0], math.inf)), (X1, X2, (math.inf, math.inf))]
    for B1, B2, B3 in bad:
        ticks = [(X1, X2, X3, 45.0, 45.0, F2), (np.array(B1), np.array(B2), np.array(B3), 45.0, 45.0, F2)]
        good, held = run_block(VirtualFrame(angles=angles, projection=projection), ticks, 1)
        assert good[6] and not held[6]
        for p in range(6):
            assert np.array_equal(np.asarray(held[p]), np.asarray(good[p]))
        compiled = assert_backends_agree(VirtualFrame(angles=angles, projection=projection), ticks)
        assert compiled[0][6] and not compiled[1][6]

# ====================================================================== phase logic
def reference_phases(contacts, E, resets):
    """The phase rules as a plain state machine, one tick at a time (independent of the block)."""
    phase, lat, Es, in3 = [1, 1, 1], [False] * 3, [0.0] * 3, False
    out = []
    for c, e, rs in zip(contacts, E, resets):
        enter2, enter3 = [False] * 3, False
        if rs:
            phase, lat, Es, in3 = [1, 1, 1], [False] * 3, list(e), False
        else:
            for i in range(3):
                if phase[i] == 1 and c[i]:
                    phase[i], lat[i], enter2[i] = 2, True, True
                if not lat[i] or enter2[i]:
                    Es[i] = e[i]
            if all(lat) and not in3:
                phase, in3, enter3 = [3, 3, 3], True, True
        out.append((list(phase), list(lat), list(Es), enter2, enter3))
    return out


def phase_ticks(contacts, E, resets):
    return [(*c, *e, r) for c, e, r in zip(contacts, E, resets)]


def check_phase_outputs(got, ref):
    for k, (g, (ph, lat, Es, e2, e3)) in enumerate(zip(got, ref)):
        assert list(g[0:3]) == ph, k
        assert list(g[3:6]) == lat, k
        assert list(g[6:9]) == Es, k
        assert list(g[9:12]) == e2, k
        assert g[12] == e3, k


def test_phase_logic_transitions():
    # finger 2 first (tick 2), then 1 (tick 4, its contact drops later), finger 3 last (tick 7): 1 -> 2 -> 3 at once
    C = [(0, 0, 0), (0, 0, 0), (0, 1, 0), (0, 1, 0), (1, 1, 0), (0, 1, 0), (0, 0, 0), (0, 0, 1), (0, 0, 0),
         (1, 1, 1), (0, 0, 0), (0, 0, 0), (1, 0, 0), (1, 1, 1)]
    C = [tuple(bool(v) for v in c) for c in C]
    E = [(10.0 + k, 20.0 + k, 30.0 + k) for k in range(len(C))]
    R = [False] * 10 + [True, False, False, False]
    got = run_block(PhaseLogic(), phase_ticks(C, E, R), 1)
    ref = reference_phases(C, E, R)
    check_phase_outputs(got, ref)
    ph = [g[0:3] for g in got]
    assert ph[1] == (1.0, 1.0, 1.0) and ph[2] == (1.0, 2.0, 1.0) and ph[4] == (2.0, 2.0, 1.0)
    assert ph[6] == (2.0, 2.0, 1.0)                       # contact lost: no way back
    assert ph[7] == (3.0, 3.0, 3.0) and got[7][11] and got[7][12]      # the last finger: 1 -> 2 -> 3 in one tick
    assert not any(g[12] for k, g in enumerate(got) if k != 7 and k < 10)
    assert got[4][6] == 14.0 and got[8][6] == 14.0 and got[1][6] == 11.0   # E_stop frozen at detection
    assert ph[10] == (1.0, 1.0, 1.0) and not any(got[10][3:6])            # reset ignores that tick's contact
    assert ph[12] == (2.0, 1.0, 1.0) and ph[13] == (3.0, 3.0, 3.0)
    assert got[13][9] is False and got[13][10] and got[13][11] and got[13][12]
    # all three on the same first sample
    got = run_block(PhaseLogic(), phase_ticks([(False,) * 3, (True,) * 3], E[:2], [False, False]), 1)
    assert got[1][0:3] == (3.0, 3.0, 3.0) and all(got[1][9:13])


def test_phase_logic_never_goes_backwards_and_backends_agree_on_random_sequences():
    rng = np.random.default_rng(11)
    n, K = 64, 120
    C = rng.random((K, n, 3)) < 0.03
    E = np.round(rng.uniform(0, 55, (K, n, 3)), 2)
    R = rng.random((K, n)) < 0.01
    ens = run_block(PhaseLogic(), [(*(C[k, :, i] for i in range(3)), *(E[k, :, i] for i in range(3)), R[k])
                                   for k in range(K)], n)
    for j in range(n):
        cj = [tuple(bool(v) for v in C[k, j]) for k in range(K)]
        ej = [tuple(float(v) for v in E[k, j]) for k in range(K)]
        rj = [bool(R[k, j]) for k in range(K)]
        single = run_block(PhaseLogic(), phase_ticks(cj, ej, rj), 1)
        check_phase_outputs(single, reference_phases(cj, ej, rj))
        for k in range(K):
            for p in range(13):
                assert np.asarray(single[k][p]) == np.asarray(ens[k][p])[j]
            if k and not rj[k]:
                assert all(a >= b for a, b in zip(single[k][0:3], single[k - 1][0:3]))   # never backwards
    assert any(e[12].any() for e in ens)
    # one long sequence (several grasps and resets, contacts dropping and coming back) on both backends
    K = 3000
    C = rng.random((K, 3)) < 0.02
    R = rng.random(K) < 0.004
    E = np.round(rng.uniform(0, 55, (K, 3)), 2)
    ticks = phase_ticks([tuple(bool(v) for v in c) for c in C], [tuple(float(v) for v in e) for e in E],
                        [bool(r) for r in R])
    out = assert_backends_agree(PhaseLogic(), ticks)
    check_phase_outputs(out, reference_phases([t[0:3] for t in ticks], [t[3:6] for t in ticks], [t[6] for t in ticks]))
    assert sum(o[12] for o in out) > 3


# ====================================================================== phase select
def test_phase_select():
    ps = PhaseSelect(n_inputs=3)
    phases = [0.0, 1.0, 1.4, 2.0, 2.6, 3.0, 7.0, -2.0]
    expect = [10.0, 10.0, 10.0, 20.0, 30.0, 30.0, 30.0, 10.0]
    got = [run_block(ps, [(p, 10.0, 20.0, 30.0)], 1)[0] for p in phases]
    assert got == expect
    arr = run_block(PhaseSelect(n_inputs=3), [(np.array(phases), np.full(8, 10.0), np.full(8, 20.0), 30.0)], 8)[0]
    np.testing.assert_array_equal(arr, expect)
    # the rounding boundaries, a NaN phase (u1), phases far out of range and infinite (clamped)
    edges = [0.5, 0.49999999999999994, 1.5, 1.4999999999999998, 2.5, 2.4999999999999996, 3.5, 1e300, -1e300,
             math.inf, -math.inf, math.nan]
    want = [10.0, 10.0, 20.0, 10.0, 30.0, 20.0, 30.0, 30.0, 10.0, 30.0, 10.0, 10.0]
    ticks = [(p, 10.0, 20.0, 30.0) for p in phases + edges]
    assert assert_backends_agree(PhaseSelect(n_inputs=3), ticks) == expect + want
    assert assert_backends_agree(PhaseSelect(n_inputs=1), [(p, 5.0) for p in phases + edges]) == [5.0] * 20
    with pytest.raises(ParameterError, match="n_inputs"):
        PhaseSelect(n_inputs=0)


# ====================================================================== on-delay timer
def reference_on_delay(u, threshold, need, latch):
    out, n, on = [], 0, False
    for v in u:
        n = n + 1 if v >= threshold else 0
        y = on or n >= need
        on = on or (latch and y)
        out.append(y)
    return out


@pytest.mark.parametrize("latch", [True, False])
def test_on_delay(latch):
    u = [0, 3, 3, 3, 1, 3, 3, 3, 3, 3, 0, 0, 3, 3, 3, 3, 0]
    for delay, need in ((0.0, 1), (0.003, 4), (0.0024, 3), (0.0026, 4), (1.0, 1001)):
        blk = OnDelay(delay=delay, threshold=2.5, latch=latch)
        got = run_block(blk, [(float(v),) for v in u], 1)
        assert got == reference_on_delay(u, 2.5, need, latch), delay
        ens = run_block(OnDelay(delay=delay, threshold=2.5, latch=latch),
                        [(np.array([float(v), 0.0]),) for v in u], 2)
        assert [bool(e[0]) for e in ens] == got and not any(e[1] for e in ens)
        assert assert_backends_agree(OnDelay(delay=delay, threshold=2.5, latch=latch),
                                     [(float(v),) for v in u]) == got
    with pytest.raises(ParameterError, match="delay must be >= 0"):
        OnDelay(delay=-1)
    with pytest.raises(ParameterError, match="latch"):
        OnDelay(latch=1)


# ====================================================================== squeeze schedule
def reference_squeeze(ticks, grip, tol, hold_n, timeout_n, ramp_n):
    """Plain re-statement of the schedule: (F, aligned) per tick; ``ramp_n`` samples from the grip to F2."""
    out, n, c, on, steps = [], 0, 0, False, 0
    for phase, a1, r1, a3, r3, F2 in ticks:
        g = min(grip, F2)
        if phase < 2.5:
            out.append((g, False))
            n, c, on, steps = 0, 0, False, 0
            continue
        frac = min(1.0, steps / ramp_n) if ramp_n else float(steps > 0)
        out.append((g + frac * (F2 - g), on))
        n += 1
        c = c + 1 if max(abs(a1 - r1), abs(a3 - r3)) <= tol else 0
        on = on or c >= hold_n or n >= timeout_n
        steps += on
    return out


def squeeze_ticks(rng, K, F2=10.0):
    phase = np.where(np.arange(K) < 5, 2.0, 3.0)
    phase[60:63] = 1.0                                    # a reset (e.g. a new grasp) restarts the schedule
    err = np.where(np.arange(K) < 20, 8.0, 1.0) * rng.choice([-1.0, 1.0], K)
    err[30] = 2.5                                         # one sample out of tolerance restarts the count
    return [(phase[k], 20.0 + err[k], 20.0, 30.0 - 0.5 * err[k], 30.0, F2) for k in range(K)]


@pytest.mark.parametrize("hold,timeout,ramp", [(0.005, 1.0, 0.01), (0.05, 0.012, 0.0), (0.0, 1.0, 0.004)])
def test_squeeze_schedule_against_a_plain_reference(hold, timeout, ramp):
    K = 100
    ticks = squeeze_ticks(np.random.default_rng(3), K)
    rnd = lambda v: max(1, int(round(v / 1e-3)))         # noqa: E731
    want = reference_squeeze(ticks, 3.0, 2.0, rnd(hold), rnd(timeout), int(round(ramp / 1e-3)))
    got = run_block(SqueezeSchedule(grip=3.0, tol=2.0, hold=hold, timeout=timeout, ramp=ramp), ticks, 1)
    for k, ((F, al), (Fw, alw)) in enumerate(zip(got, want)):
        assert F == pytest.approx(Fw, abs=1e-12) and al == alw, k
    assert got[4] == (3.0, False) and got[-1][0] == 10.0            # the grip before Phase 3, F2 at the end
    assert any(3.0 < F < 10.0 for F, _ in got) == (ramp > 0)           # ... through a ramp, or a step


def test_squeeze_schedule_members_and_backends_agree_and_infinite_grip_is_the_step():
    rng = np.random.default_rng(5)
    K, n = 90, 6
    members = [squeeze_ticks(rng, K, F2=float(f)) for f in (10.0, 2.0, 6.0, 10.0, 1.0, 8.0)]
    ens_ticks = [tuple(np.array([members[j][k][i] for j in range(n)]) for i in range(6)) for k in range(K)]
    ens = run_block(SqueezeSchedule(hold=0.01, timeout=0.03, ramp=0.02), ens_ticks, n)
    for j in range(n):
        single = run_block(SqueezeSchedule(hold=0.01, timeout=0.03, ramp=0.02), members[j], 1)
        for k in range(K):
            assert single[k][0] == ens[k][0][j] and single[k][1] == bool(ens[k][1][j]), (j, k)
        assert assert_backends_agree(SqueezeSchedule(hold=0.01, timeout=0.03, ramp=0.02), members[j]) == single
    for kw in ({"grip": math.inf}, {"grip": 3.0, "ramp": 0.0}, {"hold": 0.0, "ramp": 0.004}):
        assert_backends_agree(SqueezeSchedule(**kw), [t for m in members for t in m])
    step = run_block(SqueezeSchedule(grip=math.inf), members[0], 1)
    assert all(F == 10.0 for F, _ in step)               # the paper's step: F2 from the Phase 3 entry
    small = run_block(SqueezeSchedule(grip=3.0), members[4], 1)
    assert all(F == 1.0 for F, _ in small)               # F2 below the grip: F2 throughout


def test_squeeze_schedule_parameter_errors():
    for kw, msg in (({"grip": -1.0}, "grip must be >= 0"), ({"tol": 0.0}, "tol must be > 0"),
                    ({"hold": -0.1}, "hold must be >= 0"), ({"timeout": float("nan")}, "timeout must be finite"),
                    ({"ramp": "x"}, "ramp must be a number")):
        with pytest.raises(ParameterError, match=msg):
            SqueezeSchedule(**kw)


# ====================================================================== in a diagram file
def test_bad_parameters_are_located_in_the_file():
    text = "duration: 1\nblocks:\n  vf: {type: VirtualFrame, angles: measure}\n"
    with pytest.raises(UserError, match=r"3:\d+: blocks\.vf.*angles must be one of"):
        sim.loader.loads(text)


def test_blocks_document_their_equations():
    from sim.commands import describe_block
    for cls, words in ((ForwardKinematics, ["smin", "X_i  = B_i + r*h_i", "lock"]),
                       (VirtualFrame, ["Eq. 7", "Eq. 9", "Eq. 10", "180 - phi_m", "strictly inside"]),
                       (PhaseLogic, ["1 -> 2 -> 3", "enter3", "E_stop"]),
                       (PhaseSelect, ["n_inputs"]), (OnDelay, ["(n_k - 1)*T >= delay - T/2"]),
                       (SqueezeSchedule, ["g_k = min(grip, F2_k)", "r + T/ramp", "N_timeout"])):
        text = describe_block(cls)
        for w in words:
            assert w in text, (cls.__name__, w)
        assert set(cls.parameters()) <= set(cls.parameter_docs())
