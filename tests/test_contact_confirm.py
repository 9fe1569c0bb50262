"""The contact detector's ``confirm`` option: contact only after k consecutive raw contact decisions.

The raw decisions of the constructed sequences are known from the brute-force reference (bands.brute_contact), not
from the code under test. confirm 1 is the block without the option, kernel for kernel and bit for bit.
"""

import csv
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import bands  # noqa: E402

import sim  # noqa: E402
from blocks.contact import ContactDetector  # noqa: E402
from blocks.contact.detector import confirm_runs  # noqa: E402
from sim.errors import ParameterError  # noqa: E402
from sim.testing import assert_backends_agree, drive_block  # noqa: E402


@pytest.fixture(scope="module")
def case(band_model):
    """The session's band model, a recorded touched run of it (bands.bend_run, seed 21, touched at E = 15 mm) and
    two lattice points whose raw decisions the reference knows: ``free`` (not contact) and ``touch`` (contact)."""
    m, raw = band_model
    E, L, f = bands.bend_run(np.random.default_rng(21), e_max=30.0, touches=((15.0, 2.5),))
    D = m.U_
    free = D[len(D) // 2]
    touch = free + np.array([0, 300])                       # 3 N above the band
    ref = bands.brute_contact(m, np.array([free[0], touch[0]]), np.array([free[1], touch[1]]))
    assert ref.tolist() == [False, True]
    run_raw = bands.brute_contact(m, np.rint(E / 0.01).astype(np.int64), np.rint(L / 0.01).astype(np.int64))
    assert 50 < run_raw.sum() < len(E) - 50                 # the run has contact and non-contact samples
    return m, E, L, run_raw, tuple(free * 0.01), tuple(touch * 0.01)


def drive(blk, seq, latch=False, resets=None):
    resets = resets or [False] * len(seq)
    inputs = [(e, l, r) if latch else (e, l) for (e, l), r in zip(seq, resets)]
    return drive_block(blk, inputs)[0]


def pattern(free, touch, bits):
    """A reading sequence whose raw decisions are ``bits`` (1: the contact point, 0: the free one)."""
    return [touch if b else free for b in bits]


# ---------------------------------------------------------------------- confirm 1 is today's block
@pytest.mark.parametrize("latch", [False, True])
def test_confirm_1_is_the_block_without_it_bit_for_bit(case, latch):
    m, E, L, run_raw, free, touch = case
    old, new = ContactDetector(model=m, latch=latch), ContactDetector(model=m, latch=latch, confirm=1)
    assert new.confirm == 1
    assert (new.output_kernel, new.update_kernel, new.state_names) == (old.output_kernel, old.update_kernel,
                                                                       old.state_names)
    assert new.params() is old.params()                     # the same query arrays (the model caches them)
    assert new.inputs == old.inputs and new.outputs == old.outputs
    seq = list(zip(E.tolist(), L.tolist()))
    got = drive(new, seq, latch)
    assert got == drive(old, seq, latch)
    want = np.maximum.accumulate(run_raw) if latch else run_raw
    assert got == want.tolist()                              # today's decisions (the reference's, latched or not)
    assert np.array_equal(new.decide(E, L), run_raw)


# ---------------------------------------------------------------------- the delay and the suppression
@pytest.mark.parametrize("k", [1, 2, 3, 4, 6])
@pytest.mark.parametrize("index", ["table", "grid"])
def test_a_clean_contact_is_flagged_k_minus_1_samples_later(case, k, index):
    m, E, L, run_raw, free, touch = case
    bits = [0] * 40 + [1] * 60 + [0] * 20
    seq = pattern(free, touch, bits)
    for latch in (False, True):
        got = np.array(drive(ContactDetector(model=m, index=index, confirm=k, latch=latch), seq, latch))
        assert int(np.argmax(got)) == 40 + k - 1 and not got[:40 + k - 1].any()
        if latch:
            assert got[40 + k - 1:].all()
        else:
            assert got[40 + k - 1:100].all() and not got[100:].any()
    Es, Ls = np.array(seq).T
    assert np.flatnonzero(ContactDetector(model=m, index=index, confirm=k).decide(Es, Ls))[0] == 40 + k - 1


@pytest.mark.parametrize("k", [1, 2, 3, 4, 6])
def test_a_3_sample_spurious_flag_is_suppressed_from_k_4(case, k):
    m, E, L, run_raw, free, touch = case
    bits = [0] * 30 + [1] * 3 + [0] * 30 + [1, 0, 1, 1, 0] + [0] * 10
    seq = pattern(free, touch, bits)
    for latch in (False, True):
        got = np.array(drive(ContactDetector(model=m, confirm=k, latch=latch), seq, latch))
        if k >= 4:
            assert not got.any()
        else:
            assert int(np.argmax(got)) == 30 + k - 1
            if not latch:       # the confirmed samples: those ending k raw contacts in a row
                want = np.array([all(bits[j - i] for i in range(k)) if j >= k - 1 else False
                                 for j in range(len(bits))])
                assert got.tolist() == want.tolist()


def test_latched_confirm_and_reset(case):
    """Latched: confirmed_k or (contact_{k-1} and not reset_k); the run keeps counting while latched, so a reset
    during a contact that has already held k samples gives contact at once."""
    m, E, L, run_raw, free, touch = case
    blk = ContactDetector(model=m, confirm=3, latch=True)
    assert blk.state_names == ("run", "next_run", "latched", "next_latched") and "reset" in blk.inputs
    bits = [0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 0, 1, 1]
    reset = [0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 0]
    want = [0, 0, 0, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 0]
    got = drive(blk, pattern(free, touch, bits), latch=True, resets=[bool(r) for r in reset])
    assert got == [bool(w) for w in want]


def test_confirm_runs_restart_with_the_run_label():
    raw = np.array([1, 1, 1, 1, 1, 1, 0, 1, 1], dtype=bool)
    run = np.array([0, 0, 1, 1, 1, 1, 1, 2, 2])
    assert confirm_runs(raw, 3).tolist() == [0, 0, 1, 1, 1, 1, 0, 0, 0]
    assert confirm_runs(raw, 3, run).tolist() == [0, 0, 0, 0, 1, 1, 0, 0, 0]
    two = np.stack([raw, raw[::-1]])
    assert np.array_equal(confirm_runs(two, 2), np.stack([confirm_runs(raw, 2), confirm_runs(raw[::-1], 2)]))


# ---------------------------------------------------------------------- the engine and both backends
def test_a_diagram_with_confirm(case, tmp_path):
    """Through the loader and the engine (interpreted): E steps onto the contact point at t = 5 ms."""
    m, E, L, run_raw, free, touch = case
    m.save(tmp_path / "m.npz")
    text = f"""dt: 1.0e-3
duration: 0.02
blocks:
  E:   {{type: Constant, value: {free[0]}}}
  L:   {{type: Step, step_time: 0.005, initial: {free[1]}, final: {touch[1]}}}
  det: {{type: ContactDetector, model: m.npz, confirm: 4, latch: true}}
wires: [E.y -> det.E, L.y -> det.L]
log: [det.contact]
"""
    d = sim.loader.loads(text, base_dir=tmp_path)
    r = sim.run(d, backend="interpreted")
    c = np.asarray(r["det.contact"]).ravel()
    assert np.flatnonzero(c)[0] == 5 + 3 and c[8:].all()


def test_both_backends_agree(case):
    """One compiled test: the confirming kernels, latched (table) and not (grid), on the recorded run."""
    m, E, L, run_raw, free, touch = case
    rng = np.random.default_rng(3)
    reset = (rng.random(len(E)) < 0.003).tolist()
    latched = assert_backends_agree(ContactDetector(model=m, confirm=4, latch=True),
                                    list(zip(E.tolist(), L.tolist(), reset)))
    free_ = assert_backends_agree(ContactDetector(model=m, confirm=4, index="grid"), list(zip(E.tolist(), L.tolist())))
    assert free_ == confirm_runs(run_raw, 4).tolist() and any(latched)


# ---------------------------------------------------------------------- bad values
@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2", None, 2_000_000])
def test_bad_confirm_is_refused_naming_it(case, bad):
    with pytest.raises(ParameterError) as e:
        ContactDetector(model=case[0], confirm=bad)
    msg = str(e.value)
    assert msg.startswith("ContactDetector: confirm must be") and "\n" not in msg


def _model_and_run(m, E, L, tmp_path):
    """The model saved and the run written as a CSV with E, L and one run label: the files graspsim detect reads."""
    model = str(m.save(tmp_path / "m.npz"))
    path = tmp_path / "run.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["E", "L", "run"])
        w.writerows([[f"{e:.2f}", f"{l:.2f}", 0] for e, l in zip(E, L)])
    return model, path


def test_detect_cli_confirm(case, tmp_path, run_cli):
    m, E, L, run_raw, free, touch = case
    model, path = _model_and_run(m, E, L, tmp_path)
    out = tmp_path / "flagged.csv"
    for k in (1, 3):
        code, stdout, err = run_cli("detect", model, path, "--confirm", k, "--out", out)
        assert code == 0, err
        with open(out) as f:
            got = np.array([int(r["contact"]) for r in csv.DictReader(f)], dtype=bool)
        assert got.tolist() == (run_raw if k == 1 else confirm_runs(run_raw, 3)).tolist()
    code, stdout, err = run_cli("detect", model, path, "--confirm", 0)
    assert code == 2 and "--confirm" in err and len(err.strip().splitlines()) == 1


def test_detect_cli_e_slack(case, tmp_path, run_cli):
    """``graspsim detect --e-slack MM`` is the block's decision with that e_slack (and --side); bad values exit 2."""
    m, E, L, run_raw, free, touch = case
    model, path = _model_and_run(m, E, L, tmp_path)
    out = tmp_path / "flagged.csv"
    Eq, Lq = np.round(np.asarray(E), 2), np.round(np.asarray(L), 2)
    for side, slack in (("above", 0.2), ("both", 0.3)):
        code, stdout, err = run_cli("detect", model, path, "--e-slack", slack, "--side", side, "--out", out)
        assert code == 0, err
        with open(out) as f:
            got = np.array([int(r["contact"]) for r in csv.DictReader(f)], dtype=bool)
        ref = np.asarray(ContactDetector(model=m, side=side, e_slack=slack).decide(Eq, Lq), dtype=bool)
        assert got.tolist() == ref.tolist()
    code, stdout, err = run_cli("detect", model, path, "--e-slack", -0.1)
    assert code == 2 and "--e-slack" in err and len(err.strip().splitlines()) == 1
