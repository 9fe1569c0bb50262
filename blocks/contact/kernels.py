"""Algorithm 2 per reading, and the ContactDetector's kernels, in the subset numba compiles (sim/block.py).

One source for every path: the detector's kernels (interpreted and compiled) and ``ContactModel``'s one-point
queries call the same functions, over the arrays of ``index.TableQuery`` / ``index.GridQuery`` (the params).

A reading (E, L) is rounded to the lattice, qe = round(E / dE), ql = round(L / dL) (half to even). It is contact
when it falls outside the box of D (NaN, inf and far readings included: the quotient bounds of the params fail for
them), else when fewer than T points of D lie within tEps (the table's bit, or the grid's exact count); with
``above``, a reading below the band (ql < floor[qe - e_lo]) is not contact; with ``e_slack`` (w E lattice steps)
a reading is not contact when the band holds (qe + d, ql) for some |d| <= w (the band widened along E). Integers
stay far below 2**63: the box lies within 2**31 lattice steps (checked when the params are made).
"""

from __future__ import annotations

from sim.block import kernel_function

#: the latched detector's state slots: the latch, and the output's decision left for the update
LATCHED, NEXT_LATCHED = 0, 1


@kernel_function
def lower_bound(a, v):
    """First index i of the sorted int64 array ``a`` with a[i] >= v (len(a) if none): a binary search."""
    lo = 0
    hi = len(a)
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@kernel_function
def tile_noncontact(keys, bits, sh, absent, qe, ql):
    """The table's decision at lattice point (qe, ql) of the box by searching its tiles (keys sorted,
    key = (tile_E << 32) + tile_L; bit i = 1 <=> not contact): True = not contact. A point in no stored tile is
    not contact iff not ``absent``."""
    key = ((qe >> sh) << 32) + (ql >> sh)
    pos = lower_bound(keys, key)
    if pos == len(keys) or keys[pos] != key:
        return not absent
    mask = (1 << sh) - 1
    i = ((qe & mask) << sh) | (ql & mask)
    return ((bits[pos, i >> 3] >> (i & 7)) & 1) == 1


@kernel_function
def contact_table_output(t, x, p, E, L):
    """Contact at (E, L) through the lattice table (the stateless detector's output kernel, index 'table'). With
    ``e_slack`` (w > 0 E lattice steps): not contact when the table holds (qe + d, ql) for some |d| <= w within the
    box of D (qe itself first)."""
    dE, dL, fe_lo, fe_hi, fl_lo, fl_hi, base, NL, nonc, dense, above, floor, e_lo, sh, keys, bits, absent, w, \
        be_lo, be_hi = p
    fe = E / dE
    fl = L / dL
    if fe_lo <= fe <= fe_hi and fl_lo <= fl <= fl_hi:
        qe = round(fe)
        ql = round(fl)
        lo = qe - w
        hi = qe + w
        if lo < be_lo:
            lo = be_lo
        if hi > be_hi:
            hi = be_hi
        if w == 0 or lo <= qe <= hi:        # the reading's own E first (w = 0: the only one)
            if dense:
                if nonc[qe * NL + ql - base]:
                    return False
            elif tile_noncontact(keys, bits, sh, absent, qe, ql):
                return False
        if w > 0:
            for e in range(lo, hi + 1):
                if dense:
                    if nonc[e * NL + ql - base]:
                        return False
                elif tile_noncontact(keys, bits, sh, absent, e, ql):
                    return False
        if above:
            return not ql < floor[qe - e_lo]
    return True


@kernel_function
def grid_noncontact(p, qe, ql):
    """The paper's query at lattice point (qe, ql) of the box: the 3x3 cells around its cell hold at least T
    candidates (check round 1) and at least T of them lie within tEps (round 2, exact, early exit). True = not
    contact. T <= 0: every point of the box is not contact."""
    A, B, cE, cL, R2, T, ce0, cl0, ncl = p.A, p.B, p.cE, p.cL, p.R2, p.T, p.ce0, p.cl0, p.ncl
    if T <= 0:
        return True
    gstart, pkeys, gx, gy = p.gstart, p.pkeys, p.gx, p.gy
    first = (qe // cE - ce0 - 1) * ncl + (ql // cL - cl0 - 1)    # cell (ce - 1, cl - 1)
    if p.dense:
        s0, e0 = gstart[first], gstart[first + 3]
        s1, e1 = gstart[first + ncl], gstart[first + ncl + 3]
        s2, e2 = gstart[first + 2 * ncl], gstart[first + 2 * ncl + 3]
    else:
        s0, e0 = lower_bound(pkeys, first), lower_bound(pkeys, first + 3)
        s1, e1 = lower_bound(pkeys, first + ncl), lower_bound(pkeys, first + ncl + 3)
        s2, e2 = lower_bound(pkeys, first + 2 * ncl), lower_bound(pkeys, first + 2 * ncl + 3)
    if (e0 - s0) + (e1 - s1) + (e2 - s2) < T:       # check round 1 (sound: a superset of the tEps disc)
        return False
    x0 = qe * A
    y0 = ql * B
    n = 0
    for s, e in ((s0, e0), (s1, e1), (s2, e2)):     # check round 2, exact, early exit
        for j in range(s, e):
            dx = gx[j] - x0
            dy = gy[j] - y0
            if dx * dx + dy * dy <= R2:
                n += 1
                if n >= T:
                    return True
    return False


@kernel_function
def contact_grid_output(t, x, p, E, L):
    """Contact at (E, L) through the candidate grid (the stateless detector's output kernel, index 'grid'); with
    ``e_slack`` as :func:`contact_table_output`."""
    fe = E / p.dE
    fl = L / p.dL
    if p.fe_lo <= fe <= p.fe_hi and p.fl_lo <= fl <= p.fl_hi:
        qe = round(fe)
        ql = round(fl)
        w = p.w
        lo = qe - w
        hi = qe + w
        if lo < p.be_lo:
            lo = p.be_lo
        if hi > p.be_hi:
            hi = p.be_hi
        if w == 0 or lo <= qe <= hi:
            if grid_noncontact(p, qe, ql):
                return False
        if w > 0:
            for e in range(lo, hi + 1):
                if grid_noncontact(p, e, ql):
                    return False
        if p.above:
            return not ql < p.floor[qe - p.e_lo]
    return True


def contact_table_latch_output(t, x, p, E, L, reset):
    """Latched, index 'table': contact_k = raw_k or (contact_{k-1} and not reset_k); leaves it for the update."""
    if x[LATCHED] != 0.0 and not reset:
        c = True
    else:
        c = contact_table_output(t, x, p, E, L)
    x[NEXT_LATCHED] = 1.0 if c else 0.0
    return c


def contact_grid_latch_output(t, x, p, E, L, reset):
    """Latched, index 'grid' (as :func:`contact_table_latch_output`)."""
    if x[LATCHED] != 0.0 and not reset:
        c = True
    else:
        c = contact_grid_output(t, x, p, E, L)
    x[NEXT_LATCHED] = 1.0 if c else 0.0
    return c


def contact_latch_update(t, x, p, E, L, reset):
    """The latch takes the decision the output kernel left (the engine calls the output first)."""
    x[LATCHED] = x[NEXT_LATCHED]


#: the confirming detector's state slots (``confirm`` k > 1): the run of consecutive raw contact decisions up to
#: the previous tick (saturated at k) and this tick's, left by the output kernel for the update; with ``latch`` the
#: latch and its next value follow
RUN, NEXT_RUN, C_LATCHED, C_NEXT_LATCHED = 0, 1, 2, 3


@kernel_function
def confirm_count(x, k, raw):
    """The run of consecutive raw contact decisions including this tick's ``raw``, saturated at ``k``; left in
    x[NEXT_RUN] for the update."""
    n = x[RUN] + 1.0 if raw else 0.0
    if n > k:
        n = float(k)
    x[NEXT_RUN] = n
    return n


def contact_table_confirm_output(t, x, p, E, L):
    """``confirm`` k > 1, index 'table': contact iff the last k raw decisions (this tick's included) are contact."""
    return confirm_count(x, p.k, contact_table_output(t, x, p.q, E, L)) >= p.k


def contact_grid_confirm_output(t, x, p, E, L):
    """``confirm`` k > 1, index 'grid' (as :func:`contact_table_confirm_output`)."""
    return confirm_count(x, p.k, contact_grid_output(t, x, p.q, E, L)) >= p.k


def contact_confirm_update(t, x, p, E, L):
    """The run counter takes the value the output kernel left."""
    x[RUN] = x[NEXT_RUN]


def contact_table_confirm_latch_output(t, x, p, E, L, reset):
    """``confirm`` k > 1 and ``latch``, index 'table': contact_k = (the last k raw decisions are contact) or
    (contact_{k-1} and not reset_k). The raw decision is taken every tick, latched or not, so the run is current
    when a reset clears the latch."""
    n = confirm_count(x, p.k, contact_table_output(t, x, p.q, E, L))
    c = n >= p.k or (x[C_LATCHED] != 0.0 and not reset)
    x[C_NEXT_LATCHED] = 1.0 if c else 0.0
    return c


def contact_grid_confirm_latch_output(t, x, p, E, L, reset):
    """``confirm`` k > 1 and ``latch``, index 'grid' (as :func:`contact_table_confirm_latch_output`)."""
    n = confirm_count(x, p.k, contact_grid_output(t, x, p.q, E, L))
    c = n >= p.k or (x[C_LATCHED] != 0.0 and not reset)
    x[C_NEXT_LATCHED] = 1.0 if c else 0.0
    return c


def contact_confirm_latch_update(t, x, p, E, L, reset):
    """The run counter and the latch take the values the output kernel left."""
    x[RUN] = x[NEXT_RUN]
    x[C_LATCHED] = x[C_NEXT_LATCHED]
