"""Fuzz run of the loader: many generated diagram files, hostile and broken; each must load or give one UserError.

    python bench/fuzz.py [--files 10000] [--seed 0] [--limit-s 5] [--skip-big] [--families a,b,...]

Files come from seven families, in turn (seeded, so the same command makes the same files):

- ``hostile``: the resource bombs and malformed files of tests/test_loader_fuzz.py (power towers, huge integers,
  deep nesting, alias and reference bombs, subsystem bombs, unknown tags, merge keys, bad offsets and
  durations ...) with random sizes, in the file or through ``--set``;
- ``mutated``: the shipped diagrams with random text edits (characters deleted, inserted or swapped, lines
  duplicated or dropped, values replaced by odd tokens);
- ``structural``: the shipped diagrams' data with structural edits (keys deleted, renamed or moved, blocks renamed,
  duplicated or retyped, wires dropped, reversed or rerouted, nodes swapped for other nodes or odd values;
  ``test_loader_fuzz.structural_mutation``);
- ``strings``: the shipped diagrams with hostile strings (control characters, NUL, paths, YAML syntax, format
  strings, odd Unicode, references) as values and keys (``test_loader_fuzz.hostile_string_mutation``);
- ``composed``: value mutations where composition reaches them: inside the base the variants extend
  (stable_grasp.yaml under grasp_*.yaml), inside the library's subsystem definitions (lib/grasp.yaml, written
  into a copy of diagrams/), in a variant's own edits, and through ``--set subsystems.NAME.blocks...``
  (``test_loader_fuzz.composed_mutation``);
- ``structured``: random mappings of the format's keys with random values;
- ``valid``: small random wirings of library blocks, which must load and then run (1 to 20 ticks).

For each file: no exception other than ``sim.errors.UserError`` (and its message is one line, with no control
character), no warning reaching the user (a library's RuntimeWarning, a LinAlgWarning ...), no file over
``--limit-s`` seconds (a timer interrupts it), and the process's peak memory stays under 1 GiB. Errors a block
raised on a value its own checks missed, which the loader turns into a located line ("X raised OverflowError on
these parameters"), are listed as findings too. Then, unless ``--skip-big``, a 100,000-block generated diagram
is validated and run in a child process (its own peak memory). Prints the figures and every kind of finding
(first file, count), and exits 1 if a criterion is missed.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import sim  # noqa: E402
from sim.errors import UserError  # noqa: E402
from sim.loader import loads  # noqa: E402
import test_loader_fuzz as gen  # noqa: E402   the generators of the test suite

TOKENS = ["", "-", "->", "$", "${", "}", "[", "]", "{", "}", ":", "&a", "*a", "<<", "!!python/object:os.system",
          "!tag", "${10**10**10}", "1e999", ".nan", "-.inf", "1" * 30, "'", '"', "#", "|", ">", "\t", "\x00",
          "\u00e9", "?", "%YAML 1.1", "---", "...", "0o9", "0x", "true", "~", "type", "blocks", "wires"]


def hostile(rng: random.Random):
    kind = rng.randrange(12)
    if kind == 0:
        return gen.nested_lists(rng.randint(65, 100_000)), None
    if kind == 1:
        return gen.nested_mappings(rng.randint(65, 400)), None
    if kind == 2:
        return gen.alias_bomb(rng.randint(6, 14), rng.randint(8, 16)), None
    if kind == 3:
        return gen.reference_bomb(rng.randint(6, 14), rng.randint(8, 16)), None
    if kind == 4:
        return gen.subsystem_bomb(rng.randint(6, 9), rng.randint(12, 30)), None
    if kind == 5:
        return gen.chain_of_subsystems(rng.randint(33, 200)), None
    if kind == 6:
        a, b = rng.randint(2, 10**6), rng.randint(2, 10**6)
        expr = rng.choice([f"{a}**{b}**{b}", f"{a}**{b}", f"{a}.0**{b}", f"(-{a})**0.{b}", f"{a}*" * 40 + "1"])
        return (gen.with_k(f"'${{{expr}}}'"), None) if rng.random() < 0.5 else \
            (gen.BASE, [f"blocks.g.k=${{{expr}}}"])
    if kind == 7:
        digits = "".join(rng.choice("0123456789") for _ in range(rng.randint(19, 6000)))
        return (gen.with_k(digits), None) if rng.random() < 0.5 else (gen.BASE, [f"blocks.g.k={digits}"])
    if kind == 8:
        tag = rng.choice(["!!python/object/apply:os.system", "!!python/name:os.system", "!!binary", "!!set",
                          "!!omap", "!!timestamp", "!x", "!<tag:x.org,2000:y>", "!!python/tuple"])
        return gen.with_k(f"{tag} {rng.choice(['[1]', '{a: 1}', '1', 'x'])}"), None
    if kind == 9:
        n = rng.randint(10**6, 10**12)
        return (gen.BASE.replace("duration: 0.01", f"duration: 0.01\nensemble: {n}"), None) \
            if rng.random() < 0.5 else (gen.BASE, [f"ensemble={n}"])
    if kind == 10:
        p = rng.randint(1, 5)
        return gen.BASE.replace("k: 2.0}", f"k: 2.0, period: {p}, offset: {rng.randint(p, p + 3)}}}"), None
    return gen.BASE.replace("duration: 0.01", f"duration: {rng.choice(['1.0e-6', '.inf', '.nan', '1.0e15'])}"), None


def shipped() -> list[str]:
    return [p.read_text() for p in sorted((ROOT / "diagrams").glob("*.yaml"))]


def mutated(rng: random.Random, texts: list[str]):
    text = rng.choice(texts)
    for _ in range(rng.randint(1, 6)):
        op = rng.randrange(5)
        i = rng.randrange(len(text) + 1)
        if op == 0:
            text = text[:i] + text[i + rng.randint(1, 8):]
        elif op == 1:
            text = text[:i] + rng.choice(TOKENS) + text[i:]
        elif op == 2:
            lines = text.splitlines(True)
            j = rng.randrange(len(lines))
            lines.insert(j, lines[j]) if rng.random() < 0.5 else lines.pop(j)
            text = "".join(lines)
        elif op == 3 and len(text) > 2:
            j = rng.randrange(len(text) - 1)
            text = text[:j] + text[j + 1] + text[j] + text[j + 2:]
        else:
            text = text.replace(rng.choice(["1.0", "0.05", "$kp", "PID", "->", "zoh", "10.0"]),
                                rng.choice(TOKENS), 1)
    return text, None


def structured(rng: random.Random):
    def value(depth=0):
        r = rng.random()
        if depth > 3 or r < 0.5:
            return rng.choice([None, True, 0, -1, 3, 0.5, float("nan"), "", "$kp", "${1/0}", "a.y -> b.u", "Gain",
                               "PID", "x.y.z", "$", "-"])
        if r < 0.75:
            return [value(depth + 1) for _ in range(rng.randint(0, 3))]
        return {rng.choice(["type", "k", "value", "period", "offset", "sys", "tf", "blocks", "wires", "u"]):
                value(depth + 1) for _ in range(rng.randint(0, 3))}
    import yaml
    data = {"duration": rng.choice([0.01, value()])}
    for key in ("dt", "params", "blocks", "wires", "log", "subsystems", "seed", "ensemble", "members", "base_dir"):
        if rng.random() < 0.5:
            data[key] = value()
    return yaml.safe_dump(data), None


def valid(rng: random.Random):
    src = rng.choice(["{type: Constant, value: 1.5}", "{type: Step, step_time: 0.003}", "{type: Ramp}",
                      "{type: Noise, std: 0.1}", "{type: Pulse}"])
    mid = rng.choice(["{type: Gain, k: -2.0}", "{type: Saturation, lower: -1.0, upper: 1.0}", "{type: UnitDelay}",
                      "{type: PID, kp: 1.0, ki: 2.0}", "{type: LTI, sys: {tf: [[1.0], [1.0, 1.0]]}}",
                      "{type: Quantizer, interval: 0.1}", "{type: RateLimiter}"])
    period = rng.randint(1, 3)
    text = (f"duration: {rng.randint(1, 20) * 0.001}\nensemble: {rng.randint(1, 4)}\nseed: {rng.randint(0, 9)}\n"
            f"blocks:\n  s: {src}\n  m: {mid[:-1]}, period: {period}, offset: {rng.randrange(period)}}}\n")
    return text + ("wires: [s.y -> m.u]\n" if "PID" not in mid else "wires: [s.y -> m.r, s.y -> m.y]\n"), None


class Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise Timeout()


def structural(rng: random.Random, data: dict):
    return gen.dump(gen.structural_mutation(rng, rng.choice(data))), None


def strings(rng: random.Random, data: dict):
    return gen.dump(gen.hostile_string_mutation(rng, rng.choice(data))), None


class Composed:
    """``composed`` files: a mutated copy of one file of diagrams/ (in a temporary folder), loaded through another."""

    def __init__(self):
        self.folder = gen.copy_of_diagrams(Path(tempfile.mkdtemp(prefix="graspsim-fuzz-")))

    def __call__(self, rng: random.Random):
        target, load_name, data, overrides = gen.composed_mutation(rng)
        path = self.folder / target
        text = gen.dump(data) if data is not None else None
        return (path, text, self.folder / load_name), overrides


_RAISED = re.compile(r"\braised (\w+)")


def one(item, overrides, limit_s: float) -> tuple[str, float]:
    """(outcome, seconds): 'ok', 'error' (a one-line UserError), 'raised X' (a one-line UserError the loader made
    of a block's exception), or a failure description. ``item``: diagram text, or (file to write, its text, file to
    load) for a ``composed`` case."""
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    t0 = time.perf_counter()
    restore = None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                if isinstance(item, tuple):
                    path, text, load_path = item
                    if text is not None:
                        restore = (path, path.read_text())
                        path.write_text(text)
                    d = sim.load(load_path, overrides=overrides)
                else:
                    d = loads(item, overrides, name="f.yaml", base_dir=ROOT / "diagrams")
                sim.run(d, duration=min(d.duration, 20 * d.dt))     # a few ticks: the run must start cleanly
                outcome = "ok"
            except Timeout:
                outcome = f"over {limit_s} s"
            except UserError as e:
                msg = str(e)
                bad = not msg or any(c in msg for c in "\n\r\x00")
                raised = _RAISED.search(msg)
                outcome = f"bad message {msg[:200]!r}" if bad else \
                    f"converted: {raised.group(1)}: {_kind(msg)}" if raised else "error"
            except Exception as e:        # what the fuzz run looks for
                tb = traceback.extract_tb(e.__traceback__)[-1]
                outcome = f"uncaught {type(e).__name__} at {Path(tb.filename).name}:{tb.lineno}: {str(e)[:160]}"
        if outcome in ("ok", "error") or outcome.startswith("converted"):
            for w in caught:
                outcome = f"warning {w.category.__name__} at {Path(w.filename).name}:{w.lineno}: {str(w.message)[:120]}"
                break
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        if restore is not None:
            restore[0].write_text(restore[1])
    return outcome, time.perf_counter() - t0


def _kind(msg: str) -> str:
    """A message without its location and numbers, to group findings of one kind."""
    msg = re.sub(r"^\S+:\d+:\d+: \S+: |^--set \S+: ", "", msg)
    return re.sub(r"-?\d[\d.e+-]*", "N", msg)[:140]


def big_diagram() -> str:
    """Validate and run a 100,000-block diagram in a child process; its figures as text."""
    code = ("import time, resource, sys\nsys.path.insert(0, %r)\nimport sim, test_loader_fuzz as gen\n"
            "from sim.loader import loads\nt=time.perf_counter(); d=loads(gen.feedthrough_chain(10, 1000), "
            "name='big.yaml'); t1=time.perf_counter()\nflat=d.flatten(); r=sim.run(d); t2=time.perf_counter()\n"
            "assert r['h999.y'].tolist()==[1.0,1.0,1.0]\n"
            "print(f'{len(flat.blocks):,} blocks: loaded and checked in {t1-t:.1f} s, compiled and run in "
            "{t2-t1:.1f} s, peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss/2**20:.2f} GiB')"
            % str(ROOT / "tests"))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    return p.stdout.strip() if p.returncode == 0 else f"FAILED: {p.stderr.strip().splitlines()[-1]}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--files", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit-s", type=float, default=5.0)
    ap.add_argument("--skip-big", action="store_true")
    ap.add_argument("--families", default="hostile,mutated,structural,strings,composed,structured,valid",
                    help="comma-separated families to draw from, in turn")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    texts = shipped()
    data = [gen.shipped_data(name) for name in gen.SHIPPED]
    makers = {"hostile": hostile, "mutated": lambda r: mutated(r, texts), "structural": lambda r: structural(r, data),
              "strings": lambda r: strings(r, data), "structured": structured, "valid": valid}
    wanted = [f.strip() for f in args.families.split(",") if f.strip()]
    unknown = [f for f in wanted if f not in makers and f != "composed"]
    if unknown or not wanted:
        known = ", ".join(list(makers) + ["composed"])
        ap.error(f"unknown family {unknown[0] if unknown else ''!r} (families: {known})")
    if "composed" in wanted:
        makers["composed"] = Composed()
    families = [(name, makers[name]) for name in wanted]
    outcomes: dict[str, Counter] = {name: Counter() for name, _ in families}
    findings: dict[str, list] = {}          # kind -> [count, first file, family, text, overrides]
    failures, slowest, total = 0, (0.0, ""), 0.0
    for text, _ in (valid(random.Random(i)) for i in range(40)):   # imports (python-control, scipy) are not
        one(text, None, 120.0)                                        # part of the first files' times
    t_start = time.perf_counter()
    for i in range(args.files):
        name, make = families[i % len(families)]
        item, overrides = make(rng)
        outcome, seconds = one(item, overrides, args.limit_s)
        total += seconds
        failed = outcome not in ("ok", "error") and not outcome.startswith("converted")
        outcomes[name]["ok" if outcome == "ok" else "error" if outcome == "error" else
                       "converted" if not failed else "FAIL"] += 1
        if outcome not in ("ok", "error"):
            failures += failed
            text = item if isinstance(item, str) else f"{item[0].name} -> {item[2].name}: {(item[1] or '')[:120]}"
            entry = findings.setdefault(outcome, [0, i, name, text, overrides])
            entry[0] += 1
        if seconds > slowest[0]:
            slowest = (seconds, f"file {i} ({name})")
    peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(f"fuzz: {args.files:,} files (seed {args.seed}) in {time.perf_counter() - t_start:.1f} s")
    print(f"{'family':<12}{'files':>8}{'loaded+ran':>12}{'UserError':>11}{'converted':>11}{'failed':>8}")
    for name, c in outcomes.items():
        print(f"{name:<12}{sum(c.values()):>8}{c['ok']:>12}{c['error']:>11}{c['converted']:>11}{c['FAIL']:>8}")
    print(f"slowest file: {slowest[0]:.2f} s ({slowest[1]}); mean {1e3 * total / max(args.files, 1):.1f} ms; "
          f"limit {args.limit_s} s")
    print(f"peak memory of the fuzz process: {peak_gib:.2f} GiB (limit 1 GiB)")
    if findings:
        print(f"findings ({len(findings)} kinds; 'converted': a block's exception the loader located, one line, "
              f"but a check the block lacks):")
    for kind, (count, i, name, text, overrides) in sorted(findings.items(), key=lambda kv: -kv[1][0]):
        print(f"  {count:>5} x {kind}\n        first: file {i} ({name}) {text[:200]!r} {overrides or ''}")
    ok = not failures and slowest[0] <= args.limit_s and peak_gib < 1.0
    if not args.skip_big:
        print("big diagram: " + big_diagram())
    print("all criteria met" if ok else "CRITERIA MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
