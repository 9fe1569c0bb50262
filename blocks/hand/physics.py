"""The plant's physics, written once: kinematics, the sub-stepped dynamics, the contact forces, the sensors.

This is the single description of the equations of docs/model.md. ``codegen.py`` rewrites each section into one
scalar kernel function over one member's state (see there for the conventions: ``for i in FINGERS`` unrolled,
``x[i]`` -> ``x_i``, upper-case names are the params fields, ``WHERE``/``WHEN`` select). Units inside: mm, N, s,
rad; N mm for torques. The state groups (``q``, ``d``, ``kin``, ``sense``, ...) are laid out in ``state.py``.
"""

from __future__ import annotations

from .codegen import Section, expand

# ---------------------------------------------------------------------------------------------- kinematics
# Finger chain in its bending plane: q1 = K1 smin(s, s_L), q12 = q1 + K2 (s - smin) with the softplus smooth
# minimum smin = s_L - w log(1 + exp((s_L - s)/w)) (evaluated as max(t, 0) + log1p(exp(-|t|)), t = (s_L - s)/w,
# and its slope, the logistic sigmoid, from the same exponential); r = L1 sin q1 + L2 sin q12, z = L1 cos q1 +
# L2 cos q12 (depth below the palm; cos x = sin(x + pi/2)); gravity on the screw by virtual work F_grav =
# GA sin(q1) dq1/ds + GC sin(q12) dq12/ds; the lock engagement lam = (1 + tanh((s - s_L)/w_L))/2 =
# 1 - 1/(1 + exp(2 (s - s_L)/w_L)); headings h_i(phi) and dh_i/dphi (only when the joints moved: ROT, else the
# previous ones stand); fingertip X_i = B_i + r_i h_i.
KINEMATICS = Section("hand_kinematics", """
for i in FINGERS:
    t[i] = (sL[i] - s[i]) * INV_WS
    at[i] = -ABS(t[i])
    g2[i] = (s[i] - sL[i]) * INV_WL2
    e[i] = EXP(at[i])
    eg[i] = EXPC(g2[i])
    l1p[i] = LOG1P(e[i])
    sp[i] = MAX(t[i], 0.0) + l1p[i]
    smin[i] = sL[i] - WS * sp[i]
    sig[i] = WHERE(t[i] >= 0.0, 1.0 / (1.0 + e[i]), e[i] / (1.0 + e[i]))
    lam[i] = 1.0 - 1.0 / (1.0 + eg[i])
    q1[i] = K1 * smin[i]
    smax[i] = s[i] - smin[i]
    q12[i] = q1[i] + K2 * smax[i]
    dq1[i] = K1 * sig[i]
    dq12[i] = K2 + (K1 - K2) * sig[i]
    s1[i] = SIN(q1[i])
    s12[i] = SIN(q12[i])
    c1[i] = SIN(q1[i] + HALF_PI)
    c12[i] = SIN(q12[i] + HALF_PI)
    r[i] = L1[i] * s1[i] + L2[i] * s12[i]
    z[i] = L1[i] * c1[i] + L2[i] * c12[i]
    drds[i] = L1[i] * c1[i] * dq1[i] + L2[i] * c12[i] * dq12[i]
    dzds[i] = -(L1[i] * s1[i] * dq1[i] + L2[i] * s12[i] * dq12[i])
    Fgrav[i] = GA[i] * s1[i] * dq1[i] + GC * s12[i] * dq12[i]
if ROT:
    for m, i in ROTS:
        sph[m] = SIN(phi[m])
        cph[m] = SIN(phi[m] + HALF_PI)
    hx[0] = sph[0]
    hx[1] = 0.0
    hx[2] = -sph[1]
    hy[0] = -cph[0]
    hy[1] = 1.0
    hy[2] = -cph[1]
    dhx[0] = cph[0]
    dhx[1] = 0.0
    dhx[2] = -cph[1]
    dhy[0] = sph[0]
    dhy[1] = 0.0
    dhy[2] = sph[1]
for i in FINGERS:
    X[i] = BX[i] + r[i] * hx[i]
    Y[i] = BY[i] + r[i] * hy[i]
""", reads=("q", "d", "kin"), writes=("kin",), args=("ROT",))

# ---------------------------------------------------------------------------------------------- contact
# Per fingertip (centre (PX, PY) at depth PZ, velocity (VX, VY, VZ)) against the cylinder (centre (xo, yo), depth
# zc0 + zo, velocities vxo, vyo, om, vz): touching iff the penetration delta = R_o + r_t - |x_o - X| > 0 and the
# tip's depth lies within the cylinder's height; normal force fn = max(0, k_c delta + c_c d(delta)/dt); bristle
# friction (tangential t = (-ny, nx) and vertical) f = k_t xi + c_t v_rel, scaled back into the cone |f| <= mu fn,
# the bristle integrating the relative velocity; Fp = force on the object in the plane, Fzo its vertical part.
_CONTACT_IN = ["PX[*]", "PY[*]", "PZ[*]", "VX[*]", "VY[*]", "VZ[*]", "xo", "yo", "zo", "vxo", "vyo", "om", "vz", "zc0",
               "xit[*]", "xiz[*]"]
_CONTACT_OUT = ["tc[*]", "fn[*]", "ft[*]", "xit_n[*]", "xiz_n[*]", "Fpx[*]", "Fpy[*]", "Fzo[*]"]
CONTACT = Section("hand_contact", """
zc = zc0 + zo
for i in FINGERS:
    ddx[i] = xo - PX[i]
    ddy[i] = yo - PY[i]
    dist[i] = SQRT(ddx[i] * ddx[i] + ddy[i] * ddy[i])
    delta[i] = RT_O - dist[i]
    tc[i] = delta[i] > 0.0 and ABS(PZ[i] - zc) <= H2_O
    if WHEN(tc[i]):
        inv[i] = 1.0 / MAX(dist[i], 1e-9)
        nx[i] = ddx[i] * inv[i]
        ny[i] = ddy[i] * inv[i]
        rvx[i] = vxo - VX[i]
        rvy[i] = vyo - VY[i]
        fn[i] = MAX(KC * delta[i] + CC * -(nx[i] * rvx[i] + ny[i] * rvy[i]), 0.0)
        vt[i] = (-ny[i] * rvx[i] + nx[i] * rvy[i]) - R_O * om
        vzr[i] = vz - VZ[i]
        ftt[i] = KT * xit[i] + CT * vt[i]
        fzz[i] = KT * xiz[i] + CT * vzr[i]
        mag[i] = SQRT(ftt[i] * ftt[i] + fzz[i] * fzz[i])
        cap[i] = MU * fn[i]
        sc[i] = WHERE(mag[i] > cap[i], cap[i] / MAX(mag[i], 1e-300), 1.0)
        ft[i] = ftt[i] * sc[i]
        xit_n[i] = xit[i] * sc[i] + H * vt[i]
        xiz_n[i] = xiz[i] * sc[i] + H * vzr[i]
        Fpx[i] = fn[i] * nx[i] + ft[i] * ny[i]
        Fpy[i] = fn[i] * ny[i] - ft[i] * nx[i]
        Fzo[i] = -(fzz[i] * sc[i])
    else:
        fn[i] = 0.0
        ft[i] = 0.0
        xit_n[i] = 0.0
        xiz_n[i] = 0.0
        Fpx[i] = 0.0
        Fpy[i] = 0.0
        Fzo[i] = 0.0
""", signature=("p", *expand(_CONTACT_IN)), returns=_CONTACT_OUT)


def _call(section: Section, inputs: list, outputs: list) -> str:
    """A line of the description that calls another section's function: ``outputs = name(p, inputs)``."""
    def sub(names):
        return [f"{nm[:-3]}[{k}]" if nm.endswith("[*]") else nm for nm in names for k in
                ((0, 1, 2) if nm.endswith("[*]") else (None,))]
    return f"{', '.join(sub(outputs))} = {section.name}(p, {', '.join(sub(inputs))})"


CONTACT_CALL = _call(CONTACT, _CONTACT_IN, _CONTACT_OUT)

# the fingertips' velocities at the current state (screw and rotation joint along the step's Jacobians)
_TIP_VELOCITY = """
wf[0] = w[0]
wf[1] = 0.0
wf[2] = w[1]
for i in FINGERS:
    dv[i] = drds[i] * v[i]
    cw[i] = r[i] * wf[i]
    VX[i] = dv[i] * hx[i] + cw[i] * dhx[i]
    VY[i] = dv[i] * hy[i] + cw[i] * dhy[i]
    VZ[i] = dzds[i] * v[i]
"""


def _indent(text: str, by: str) -> str:
    return "\n".join(by + line if line else line for line in text.strip("\n").splitlines())


# ---------------------------------------------------------------------------------------------- one control step
# Inputs are held over the step; the kinematic map (kin) is the one at the step's start and the fingertips move
# along its Jacobians inside the step. Per sub-step of h:
# - screw (implicit back-EMF and Karnopp friction): p = (m_eq/h) v + G_F u - F_load, F_max = mu_sl |F_load| + F_c0,
#   v+ = sign(p) max(|p| - F_max, 0) / (m_eq/h + B_emf), s+ = s + h v+, rigid stops at 0 and the stroke;
#   F_load = F_grav + (dr/ds)(F_touch + Fp.h) + (dz/ds) Fz;
# - rotation joint: J dw/dt = k_r u_r - b_r w + tau_c, tau_c = -r (dh/dphi . Fp), damping implicit; with the
#   self-lock option Karnopp friction mu_r |tau_c| + T_c0 against it, solved like the screw's;
# - object: semi-implicit Euler of (x, y, theta, z) under the contact, external and weight forces; a support (or
#   the floor) carries it while it rests, with implicit Coulomb friction mu N in the plane and mu N 2R/3 about z.
# CONTACT (a fingertip may touch during the step), ROT (a joint may move) and OBJ (the object may move) skip what
# cannot change; the tick logic (plant.py) decides them.
STEP = Section("hand_step", """
for i in FINGERS:
    s0[i] = s[i]
    GU[i] = GF * MIN(MAX(u[i], -UMAX), UMAX)
    F0[i] = Fgrav[i] + drds[i] * tch[i]
    cc0[i] = GU[i] - F0[i]
    Fm0[i] = MU_SL * ABS(F0[i]) + FC0
    cc[i] = cc0[i]
    Fm[i] = Fm0[i]
if ROT:
    for m, i in ROTS:
        phi0[m] = phi[m]
        tm[m] = KR * MIN(MAX(ur[m], -URMAX), URMAX)
        tq[m] = tm[m]
        tcm[m] = 0.0
for _ in range(NSUB):
    if CONTACT:
        dph[0] = phi[0] - phi0[0]
        dph[1] = 0.0
        dph[2] = phi[1] - phi0[1]
        for i in FINGERS:
            ds[i] = (s[i] - s0[i]) * drds[i]
            cr[i] = dph[i] * r[i]
            PX[i] = (X[i] + ds[i] * hx[i]) + cr[i] * dhx[i]
            PY[i] = (Y[i] + ds[i] * hy[i]) + cr[i] * dhy[i]
            PZ[i] = z[i] + (s[i] - s0[i]) * dzds[i]
TIP_VELOCITY
CONTACT_FORCES
        for i in FINGERS:
            Fl[i] = F0[i] + (drds[i] * (Fpx[i] * hx[i] + Fpy[i] * hy[i]) + dzds[i] * Fzo[i])
            cc[i] = WHERE(tc[i], GU[i] - Fl[i], cc0[i])
            Fm[i] = WHERE(tc[i], MU_SL * ABS(Fl[i]) + FC0, Fm0[i])
            tcf[i] = WHERE(tc[i], -(r[i] * (Fpx[i] * dhx[i] + Fpy[i] * dhy[i])), 0.0)
    for i in FINGERS:
        pm[i] = A_S * v[i] + cc[i]
        v[i] = COPYSIGN(MAX(ABS(pm[i]) - Fm[i], 0.0), pm[i]) * INV_S
        s[i] = s[i] + H * v[i]
        v[i] = WHERE(s[i] < 0.0, MAX(v[i], 0.0), WHERE(s[i] > STROKE, MIN(v[i], 0.0), v[i]))
        s[i] = WHERE(s[i] < 0.0, 0.0, WHERE(s[i] > STROKE, STROKE, s[i]))
    if ROT:
        for m, i in ROTS:
            if CONTACT:
                tcm[m] = tcf[i]
                tq[m] = WHERE(tc[i], tm[m] + tcm[m], tm[m])
            if SELF_LOCK:
                pr[m] = JH * w[m] + tq[m]
                w[m] = COPYSIGN(MAX(ABS(pr[m]) - (MU_R * ABS(tcm[m]) + TC0_R), 0.0), pr[m]) * INV_R
            else:
                w[m] = (w[m] + HJ * tq[m]) * DAMP
            phi[m] = phi[m] + H * w[m]
            w[m] = WHERE(phi[m] < PHI_LO, MAX(w[m], 0.0), WHERE(phi[m] > PHI_HI, MIN(w[m], 0.0), w[m]))
            phi[m] = WHERE(phi[m] < PHI_LO, PHI_LO, WHERE(phi[m] > PHI_HI, PHI_HI, phi[m]))
    if OBJ:
        if CONTACT:
            for i in FINGERS:
                xit[i] = xit_n[i]
                xiz[i] = xiz_n[i]
            anyc = (tc[0] or tc[1]) or tc[2]
            Fx = WHERE(anyc, fex + ((Fpx[0] + Fpx[1]) + Fpx[2]), fex)
            Fy = WHERE(anyc, fey + ((Fpy[0] + Fpy[1]) + Fpy[2]), fey)
            Fzs = WHERE(anyc, W_O + ((Fzo[0] + Fzo[1]) + Fzo[2]), W_O)
            Tq = WHERE(anyc, R_O * ((ft[0] + ft[1]) + ft[2]), 0.0)
        else:
            Fx = fex
            Fy = fey
            Fzs = W_O
            Tq = 0.0
        vz_free = vz + HM * Fzs
        rest = vz_free >= 0.0 and ((sup and zo >= 0.0) or zo >= FLOOR)
        vz = WHERE(rest, 0.0, vz_free)
        zo = zo + H * vz
        zo = WHERE(sup and zo > 0.0, 0.0, zo)
        zo = WHERE(zo > FLOOR, FLOOR, zo)
        vx = vxo + HM * Fx
        vy = vyo + HM * Fy
        omf = om + HI * Tq
        Nr = WHERE(rest, MAX(Fzs, 0.0), 0.0)
        dvr = HM * MU_REST * Nr
        spd = SQRT(vx * vx + vy * vy)
        kr = MAX(spd - dvr, 0.0) / MAX(spd, 1e-300)
        vxo = vx * kr
        vyo = vy * kr
        om = COPYSIGN(MAX(ABS(omf) - HI * MU_REST * Nr * TWO3R, 0.0), omf)
        xo = xo + H * vxo
        yo = yo + H * vyo
        th = th + H * om
""".replace("TIP_VELOCITY", _indent(_TIP_VELOCITY, " " * 8)).replace("CONTACT_FORCES", " " * 8 + CONTACT_CALL),
    reads=("q", "d", "kin"), writes=("q",),
    args=("CONTACT", "ROT", "OBJ", "u_0", "u_1", "u_2", "ur_0", "ur_1", "tch_0", "tch_1", "tch_2", "fex", "fey"))

# ---------------------------------------------------------------------------------------------- forces at a state
# The contact forces at the current state (end of a step), for the sensors and the ground truth: fn, the force
# opposing each tip's motion fh = -F_on_finger . h = Fp . h, the vertical force Fzo, and touching; then the
# dropped flag, latched once the object is unsupported and untouched.
SENSE = Section("hand_sense", _TIP_VELOCITY + """
for i in FINGERS:
    PX[i] = X[i]
    PY[i] = Y[i]
    PZ[i] = z[i]
""" + CONTACT_CALL + """
for i in FINGERS:
    fh[i] = Fpx[i] * hx[i] + Fpy[i] * hy[i]
untouched = not ((tc[0] or tc[1]) or tc[2])
dropped = dropped or ((not sup) and untouched)
""", reads=("q", "d", "kin"), writes=("sense", "dropped"))

# ---------------------------------------------------------------------------------------------- contact possible?
# A bound on how far any fingertip can approach the cylinder during the next step, from the geometry: the tip
# moves at most |dr/ds| |v| + r |w| with |dr/ds| <= JR_MAX = L1 k1 + L2 max(k1, k2) and r <= L1 + L2, the screw speed
# stays within max(|v|, G_F u_max/B_emf) and the joint speed within max(|w|, k_r u_r,max/b_r) (friction and the
# self-lock only slow them; the load alone never drives a self-locking screw), and the object moves at most
# |v_o| + dt |F_ext|/m_o in the plane. No contact is possible if every gap exceeds the travel.
POSSIBLE = Section("hand_possible", """
vmax = MAX(MAX(MAX(ABS(v[0]), ABS(v[1])), ABS(v[2])), VTERM)
wmax = MAX(MAX(ABS(w[0]), ABS(w[1])), WTERM)
reach = DT * (JR_MAX * vmax + RMAX * wmax + SQRT(vxo * vxo + vyo * vyo) + DT * SQRT(fex * fex + fey * fey) * INV_M)
gap = RT_O + reach + 1e-6
for i in FINGERS:
    ddx[i] = xo - X[i]
    ddy[i] = yo - Y[i]
    near[i] = ddx[i] * ddx[i] + ddy[i] * ddy[i] < gap * gap
pos = (near[0] or near[1]) or near[2]
""", reads=("q", "kin"), args=("fex", "fey"), returns=["pos"])

# ---------------------------------------------------------------------------------------------- sensors
# The load cell's noise at this tick: white n = noise_sd wd[0:3] and the drift random walk d(t), whose increments
# drift_step wd[3:6] are summed NOISE_CHUNK ticks at a time onto the drift at the chunk's start (nbase + ncsum; the
# running sum within the chunk is ncsum; nrow the tick's row in its chunk); wd are the tick's N(0, 1) draws
# (HandPlant.draws_per_tick), unused in deterministic mode. Vibration a_v sin(w_v t + ph_i).
# L_true = g_i F_grav + lam (dL_lock + k_sp smax) + b_L v + split (dr/ds F_tip + dz/ds Fz), split = k_pre (1 - lam)
# + k_post lam; L = Q_resL(sat(L_true + o_run + drift + white + vibration, +-L_range)); E = Q_resE(s - s_home);
# A = Q_resA(phi in deg). F_tip = Fp.h + the touch force. The push's drawn direction (pang, deg from +y) is passed
# through as ground truth.
NOISE = """
for i in FINGERS:
    white[i] = NOISE_SD * WHERE(DETERMINISTIC, 0.0, wd[i])
    dinc[i] = DRIFT_STEP * WHERE(DETERMINISTIC, 0.0, wd[i + 3])
    if nrow == 0.0:
        base[i] = nbase[i] + ncsum[i]
        csum[i] = dinc[i]
    else:
        base[i] = nbase[i]
        csum[i] = ncsum[i] + dinc[i]
"""
OUTPUTS = Section("hand_output", NOISE + """
for i in FINGERS:
    drift[i] = base[i] + csum[i]
    vib[i] = WHERE(A_V != 0.0, A_V * SIN(vib_w * t + vib_ph[i]), 0.0)
    eq[i] = (s[i] - s_home[i]) * INV_RES_E
    E[i] = RINT(eq[i]) * RES_E
    Lgrav[i] = ggain[i] * Fgrav[i]
    Llock[i] = lam[i] * (lockf[i] + KSP[i] * smax[i])
    Ldrag[i] = B_L * v[i]
    Ftip[i] = fh[i] + tch[i]
    split[i] = KPRE[i] + (KPOST[i] - KPRE[i]) * lam[i]
    Lcontact[i] = split[i] * (drds[i] * Ftip[i] + dzds[i] * Fzo[i])
    Lnoise[i] = ((o_run[i] + drift[i]) + white[i]) + vib[i]
    Lt[i] = (((Lgrav[i] + Llock[i]) + Ldrag[i]) + Lcontact[i]) + Lnoise[i]
    lq[i] = MIN(MAX(Lt[i], -L_RANGE), L_RANGE) * INV_RES_L
    L[i] = RINT(lq[i]) * RES_L
    tip[i] = ARRAY(X[i], Y[i], z[i])
for m, i in ROTS:
    phid[m] = phi[m] * INV_DEG
    aq[m] = phid[m] * INV_RES_A
    A[m] = RINT(aq[m]) * RES_A
pose = ARRAY(xo, yo, zo, th * INV_DEG)
slip = WHERE(zlift != zlift, 0.0, zo - zlift)
""", reads=("q", "d", "kin", "sense", "tch", "noise"),
    raw=("wd",), signature=("t", "x", "p", "wd", "u1", "u2", "u3", "ur1", "ur3", "Fx", "Fy", "touch1", "touch2",
                            "touch3", "lift"),
    returns=["E[*]", "L[*]", "A[r]", "s[*]", "v[*]", "sL[*]", "lam[*]", "fn[*]", "Ftip[*]", "Lgrav[*]", "Llock[*]",
             "Ldrag[*]", "Lcontact[*]", "Lnoise[*]", "phid[r]", "tip[*]", "pose", "slip", "dropped", "tc[*]",
             "lockf[*]", "pang"])

#: the noise of a tick as the update commits it (the same statements as the output's)
NOISE_ADVANCE = Section("hand_noise", NOISE + """
nrow = WHERE(nrow < NOISE_CHUNK - 1.0, nrow + 1.0, 0.0)
for i in FINGERS:
    nbase[i] = base[i]
    ncsum[i] = csum[i]
""", reads=("noise",), writes=("noise",), args=("wd",), raw=("wd",))

SECTIONS = (KINEMATICS, CONTACT, STEP, SENSE, POSSIBLE, OUTPUTS, NOISE_ADVANCE)
