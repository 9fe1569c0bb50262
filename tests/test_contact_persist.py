"""The contact model file: D's order check on load, and the lattice table stored next to D.

References: a Python sort of D's distinct rows (for the order), the lattice table built from D in memory (for the
stored one: every array bit for bit), and a brute-force integer neighbour count (for the detections).
"""

import hashlib
import logging
import os
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

sys.path.insert(0, os.path.dirname(__file__))
import bands  # noqa: E402

from blocks.contact import (TABLE_ENTRIES, ContactDetector, ContactModel, LatticeTable,  # noqa: E402
                            _sorted_unique_rows, table_digest)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TABLE_ARRAYS = ("keys", "bits", "self_counts")


@pytest.fixture(scope="module")
def fitted():
    raw = bands.points(bands.make_bands(3, seed=5, e_max=25.0))
    m = ContactModel(max_pts=20, fos=1.5).fit(raw)
    assert m.resolution == (0.01, 0.01) and m.count_rule == "ge_others" and m.table_source_ == "built"
    return m


@pytest.fixture(scope="module")
def queries(fitted):
    rng = np.random.default_rng(3)
    D = fitted.U_
    R = round(fitted.t_eps_ / 0.01)
    near = D[rng.integers(0, len(D), 3000)] + rng.integers(-2 * R, 2 * R + 1, (3000, 2))
    lo, hi = D.min(axis=0) - 3 * R, D.max(axis=0) + 3 * R
    wide = np.column_stack([rng.integers(lo[0], hi[0], 1000), rng.integers(lo[1], hi[1], 1000)])
    Q = np.vstack([near, wide])
    return Q, bands.brute_contact(fitted, Q[:, 0], Q[:, 1])


def arrays_of(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def write(path, arrays) -> str:
    np.savez_compressed(path, **arrays)
    return str(path)


def assert_same_table(a: LatticeTable, b: LatticeTable):
    assert (a.R, a.T, a.sh) == (b.R, b.T, b.sh)
    for name in TABLE_ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.tiles == b.tiles


def assert_detects(m, Q, ref):
    E, L = Q[:, 0] * 0.01, Q[:, 1] * 0.01
    assert np.array_equal(m.is_contact(E, L), ref)
    assert [m.is_contact(float(e), float(l)) for e, l in zip(E[:800], L[:800])] == ref[:800].tolist()
    assert np.array_equal(m.is_contact(E[:400], L[:400], index="grid"), ref[:400])


# ---------------------------------------------------------------------- D's order
@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(-4, 4), st.integers(-4, 4)), min_size=2, max_size=12))
def test_sortedness_check_is_exactly_equal_to_its_unique(rows):
    U = np.array(rows, dtype=np.int64)
    ref = sorted(set(rows)) == rows            # strictly increasing tuples <=> sorted and distinct
    assert _sorted_unique_rows(U) == ref
    assert ref == (U.shape == np.unique(U, axis=0).shape and np.array_equal(U, np.unique(U, axis=0)))


def test_sortedness_check_on_large_values():
    big = 2 ** 29
    assert _sorted_unique_rows(np.array([[-big, big], [-big, big + 1], [big, -big]], dtype=np.int64))
    assert not _sorted_unique_rows(np.array([[big, -big], [-big, big]], dtype=np.int64))
    assert not _sorted_unique_rows(np.array([[0, 5], [0, 5]], dtype=np.int64))
    assert not _sorted_unique_rows(np.array([[0, 5], [0, 4]], dtype=np.int64))


@pytest.mark.parametrize("table", ["with table", "without table"])
@pytest.mark.parametrize("edit", ["shuffled", "duplicates", "shuffled with duplicates"])
def test_a_file_with_an_unsorted_D_loads_to_the_same_model(fitted, queries, tmp_path, edit, table):
    p = fitted.save(tmp_path / "m.npz")
    a = arrays_of(p)
    rng = np.random.default_rng(9)
    D = a["D"]
    if "duplicates" in edit:
        D = np.vstack([D, D[rng.integers(0, len(D), 500)]])
    if "shuffled" in edit:
        D = D[rng.permutation(len(D))]
    assert not _sorted_unique_rows(D)
    a["D"] = D
    if table == "without table":
        for k in TABLE_ENTRIES:
            del a[k]
    m = ContactModel.load(write(tmp_path / "edited.npz", a))
    ref_U = np.array(sorted(set(map(tuple, D.tolist()))), dtype=np.int64)     # D's distinct rows, sorted
    assert np.array_equal(m.U_, ref_U) and np.array_equal(m.U_, np.unique(D, axis=0))
    assert np.array_equal(m.U_, fitted.U_)
    assert m.summary() == fitted.summary()
    # the table belongs to the set D, not to the file's row order: a stored one is still valid
    assert m.table_source_ == ("stored" if table == "with table" else "built")
    assert_same_table(m.table_, LatticeTable(ref_U, m.lattice, m.R_, m.T_))
    assert_detects(m, *queries)


# ---------------------------------------------------------------------- the stored table
def test_stored_table_equals_a_rebuilt_one_bit_for_bit(fitted, queries, tmp_path):
    p = fitted.save(tmp_path / "m.npz")
    a = arrays_of(p)
    assert set(TABLE_ENTRIES) <= set(a)
    m = ContactModel.load(p)
    assert m.table_source_ == "stored"
    rebuilt = LatticeTable(m.U_, m.lattice, m.R_, m.T_)
    assert_same_table(m.table_, rebuilt)
    assert_same_table(m.table_, fitted.table_)
    assert m.summary() == fitted.summary()
    assert_detects(m, *queries)
    # saved again, the loaded model writes the same bytes (deterministic, no timestamps)
    assert m.save(tmp_path / "again.npz").read_bytes() == p.read_bytes()


@pytest.mark.parametrize("finger", [1, 2, 3])
def test_shipped_models_carry_their_table(finger):
    m = ContactModel.load(os.path.join(ROOT, "diagrams", "models", f"finger{finger}.npz"))
    assert m.table_source_ == "stored"
    assert_same_table(m.table_, LatticeTable(m.U_, m.lattice, m.R_, m.T_))
    # the leave-one-out diagnostic from the stored self-counts equals a brute-force count on a sample of D
    rng = np.random.default_rng(finger)
    idx = rng.choice(len(m.U_), 300, replace=False)
    R = round(m.t_eps_ / 0.01)
    E = m.U_[:, 0]                               # D is sorted by iE: only the rows with |dIE| <= R can count
    n = []
    for e, l in m.U_[idx]:
        near = m.U_[np.searchsorted(E, e - R):np.searchsorted(E, e + R, side="right")]
        n.append(int((((near[:, 0] - e) ** 2 + (near[:, 1] - l) ** 2) <= R * R).sum()))
    assert m.table_.self_counts[idx].tolist() == n


def _tamper(a, how, rng):
    a = dict(a)
    if how == "digest changed":
        h = str(a["table_digest"])
        a["table_digest"] = np.array(("0" if h[0] != "0" else "1") + h[1:])
    elif how == "digest not a string":
        a["table_digest"] = np.frombuffer(hashlib.sha256(b"x").digest(), dtype=np.uint8)
    elif how == "keys wrong shape":
        a["table_keys"] = a["table_keys"][:-1]
    elif how == "keys 2-d":
        a["table_keys"] = a["table_keys"][:, None]
    elif how == "bits wrong shape":
        a["table_bits"] = a["table_bits"][:, :-1]
    elif how == "bits wrong dtype":
        a["table_bits"] = a["table_bits"].astype(np.int16)
    elif how == "self_counts wrong length":
        a["table_self_counts"] = a["table_self_counts"][1:]
    elif how == "self_counts int32":
        a["table_self_counts"] = a["table_self_counts"].astype(np.int32)
    elif how == "keys big-endian":
        a["table_keys"] = a["table_keys"].astype(">i8")
    elif how == "one bit flipped":               # the digest no longer matches the table's bytes
        b = a["table_bits"].copy()
        b[rng.integers(0, b.shape[0]), rng.integers(0, b.shape[1])] ^= 1 << int(rng.integers(0, 8))
        a["table_bits"] = b
    elif how == "keys swapped":
        k = a["table_keys"].copy()
        k[[0, 1]] = k[[1, 0]]
        a["table_keys"] = k
    elif how == "entry missing":
        del a["table_bits"]
    elif how == "tMinPts changed":               # the model's parameters differ from the table's
        ints = a["ints"].copy()
        ints[4] += 1
        a["ints"] = ints
    elif how == "D changed":
        D = a["D"].copy()
        D[-1, 1] += 1000                         # still sorted and unique: a different D
        a["D"] = D
    else:
        raise AssertionError(how)
    return a


TAMPERS = ["digest changed", "digest not a string", "keys wrong shape", "keys 2-d", "bits wrong shape",
           "bits wrong dtype", "self_counts wrong length", "self_counts int32", "keys big-endian", "one bit flipped",
           "keys swapped", "entry missing", "tMinPts changed", "D changed"]


@pytest.mark.parametrize("how", TAMPERS)
def test_a_tampered_table_is_rebuilt_and_detects_the_same(fitted, queries, tmp_path, how, caplog):
    a = _tamper(arrays_of(fitted.save(tmp_path / "m.npz")), how, np.random.default_rng(4))
    p = write(tmp_path / "tampered.npz", a)
    with caplog.at_level(logging.DEBUG, logger="graspsim.contact"):
        m = ContactModel.load(p)
    assert m.table_source_.startswith("rebuilt (stored table not used: ")
    assert any("stored lattice table not used" in r.getMessage() for r in caplog.records)
    # the model's table is the one built from the file's own D and parameters
    assert_same_table(m.table_, LatticeTable(m.U_, m.lattice, m.R_, m.T_))
    if how in ("tMinPts changed", "D changed"):
        Q, _ = queries
        assert np.array_equal(m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01), bands.brute_contact(m, Q[:, 0], Q[:, 1]))
    else:
        assert m.summary() == fitted.summary()
        assert_detects(m, *queries)


@pytest.mark.parametrize("how", ["bit at a D point flipped", "keys swapped", "empty tile added",
                                 "self-count zero"])
def test_a_forged_table_with_a_valid_digest_fails_its_checks(fitted, queries, tmp_path, how):
    """The digest recomputed over edited arrays: the structural checks still reject them."""
    a = arrays_of(fitted.save(tmp_path / "m.npz"))
    keys, bits, counts = (a[k].copy() for k in ("table_keys", "table_bits", "table_self_counts"))
    m0 = fitted
    if how == "bit at a D point flipped":
        sh = m0.table_.sh
        e, l = (int(v) for v in m0.U_[len(m0.U_) // 2])
        t = int(np.searchsorted(keys, ((e >> sh) << 32) + (l >> sh)))
        i = ((e & ((1 << sh) - 1)) << sh) | (l & ((1 << sh) - 1))
        bits[t, i >> 3] ^= np.uint8(1 << (i & 7))
        reason = "disagree on D"
    elif how == "keys swapped":
        keys[[0, 1]] = keys[[1, 0]]
        reason = "keys not strictly increasing"
    elif how == "empty tile added":
        keys = np.append(keys, keys[-1] + 1)
        bits = np.vstack([bits, np.zeros((1, bits.shape[1]), dtype=np.uint8)])
        reason = "an empty tile"
    else:
        counts[0] = 0
        reason = "self-counts out of range"
    a.update(table_keys=keys, table_bits=bits, table_self_counts=counts,
             table_digest=np.array(table_digest(m0.U_, m0.lattice, m0.R_, m0.T_, m0.t_eps_k_, m0.t_min_pts_,
                                                m0.count_rule, keys, bits, counts)))
    m = ContactModel.load(write(tmp_path / "forged.npz", a))
    assert m.table_source_.startswith("rebuilt") and reason in m.table_source_, m.table_source_
    assert_same_table(m.table_, fitted.table_)
    assert_detects(m, *queries)


def test_a_table_entry_that_needs_pickle_is_rebuilt(fitted, queries, tmp_path):
    a = arrays_of(fitted.save(tmp_path / "m.npz"))
    a["table_keys"] = np.array([object()] * 3, dtype=object)
    p = tmp_path / "pickled.npz"
    np.savez(p, **a)                             # np.savez pickles object arrays; the load must not unpickle
    m = ContactModel.load(p)
    assert m.table_source_ == "rebuilt (stored table not used: missing table_keys)"
    assert_detects(m, *queries)


def test_a_file_of_the_first_format_loads_and_works(fitted, queries, tmp_path):
    a = arrays_of(fitted.save(tmp_path / "m.npz"))
    old = {k: v for k, v in a.items() if k not in TABLE_ENTRIES}
    assert sorted(old) == sorted(["format", "count_rule", "method", "D", "resolution", "ints", "floats"])
    m = ContactModel.load(write(tmp_path / "old.npz", old))
    assert m.table_source_ == "built"
    assert_same_table(m.table_, fitted.table_)
    assert m.summary() == fitted.summary()
    assert_detects(m, *queries)
    # saving it writes the table too
    assert ContactModel.load(m.save(tmp_path / "new.npz")).table_source_ == "stored"


@pytest.mark.parametrize("side", ["both", "above"])
@pytest.mark.parametrize("index", ["table", "grid"])
def test_detector_from_a_stored_and_a_rebuilt_table_agree(fitted, queries, tmp_path, side, index):
    p = fitted.save(tmp_path / "m.npz")
    a = _tamper(arrays_of(p), "digest changed", np.random.default_rng(0))
    q = write(tmp_path / "rebuilt.npz", a)
    Q, _ = queries
    E, L = Q[:, 0] * 0.01, Q[:, 1] * 0.01
    outs = []
    for model in (fitted, str(p), q):
        blk = ContactDetector(model=model, side=side, index=index)
        out, _ = blk.kernels(1)
        outs.append(([out(0.0, [], float(e), float(l)) for e, l in zip(E[:600], L[:600])],
                     blk.decide(E, L).tolist()))
    assert ContactDetector(model=str(p)).model.table_source_ == "stored"
    assert ContactDetector(model=q).model.table_source_.startswith("rebuilt")
    assert outs[0] == outs[1] == outs[2]
