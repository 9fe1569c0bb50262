"""Fuzz run of the loader: many generated diagram files, hostile and broken; each must load or give one UserError.

    python bench/fuzz.py [--files 10000] [--seed 0] [--limit-s 5] [--skip-big]

Files come from four families, in turn (seeded, so the same command makes the same files):

- ``hostile``: the resource bombs and malformed files of tests/test_loader_fuzz.py (power towers, huge integers,
  deep nesting, alias and reference bombs, subsystem bombs, unknown tags, merge keys, bad offsets and
  durations ...) with random sizes, in the file or through ``--set``;
- ``mutated``: the shipped diagrams with random edits (characters deleted, inserted or swapped, lines duplicated
  or dropped, values replaced by odd tokens);
- ``structured``: random mappings of the format's keys with random values;
- ``valid``: small random wirings of library blocks, which must load and then run (1 to 20 ticks).

For each file: no exception other than ``sim.errors.UserError`` (and its message is one line), no file over
``--limit-s`` seconds (a timer interrupts it), and the process's peak memory stays under 1 GiB. Then, unless
``--skip-big``, a 100,000-block generated diagram is validated and run in a child process (its own peak memory).
Prints the figures, and exits 1 if a criterion is missed.
"""

from __future__ import annotations

import argparse
import os
import random
import resource
import signal
import subprocess
import sys
import time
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


def one(text: str, overrides, limit_s: float) -> tuple[str, float]:
    """(outcome, seconds): 'ok', 'error' (a one-line UserError), or a failure description."""
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    t0 = time.perf_counter()
    try:
        d = loads(text, overrides, name="f.yaml")
        sim.run(d, duration=min(d.duration, 20 * d.dt))     # a few ticks: the run must start cleanly
        outcome = "ok"
    except Timeout:
        outcome = f"over {limit_s} s"
    except UserError as e:
        outcome = "error" if "\n" not in str(e) and str(e) else f"bad message {str(e)[:200]!r}"
    except Exception as e:        # what the fuzz run looks for
        outcome = f"uncaught {type(e).__name__}: {str(e)[:200]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    return outcome, time.perf_counter() - t0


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
    args = ap.parse_args()
    rng = random.Random(args.seed)
    texts = shipped()
    families = [("hostile", hostile), ("mutated", lambda r: mutated(r, texts)), ("structured", structured),
                ("valid", valid)]
    outcomes: dict[str, Counter] = {name: Counter() for name, _ in families}
    failures, slowest, total = [], (0.0, ""), 0.0
    for text, _ in (valid(random.Random(i)) for i in range(40)):   # imports (python-control, scipy) are not
        one(text, None, 120.0)                                        # part of the first files' times
    t_start = time.perf_counter()
    for i in range(args.files):
        name, make = families[i % len(families)]
        text, overrides = make(rng)
        outcome, seconds = one(text, overrides, args.limit_s)
        total += seconds
        outcomes[name]["ok" if outcome == "ok" else "error" if outcome == "error" else "FAIL"] += 1
        if outcome not in ("ok", "error"):
            failures.append((i, name, outcome, text[:300], overrides))
        if seconds > slowest[0]:
            slowest = (seconds, f"file {i} ({name})")
    peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(f"fuzz: {args.files:,} files (seed {args.seed}) in {time.perf_counter() - t_start:.1f} s")
    print(f"{'family':<12}{'files':>8}{'loaded+ran':>12}{'UserError':>11}{'failed':>8}")
    for name, c in outcomes.items():
        print(f"{name:<12}{sum(c.values()):>8}{c['ok']:>12}{c['error']:>11}{c['FAIL']:>8}")
    print(f"slowest file: {slowest[0]:.2f} s ({slowest[1]}); mean {1e3 * total / max(args.files, 1):.1f} ms; "
          f"limit {args.limit_s} s")
    print(f"peak memory of the fuzz process: {peak_gib:.2f} GiB (limit 1 GiB)")
    for i, name, outcome, text, overrides in failures[:10]:
        print(f"  FAILED file {i} ({name}): {outcome}\n    {text[:200]!r} {overrides or ''}")
    ok = not failures and slowest[0] <= args.limit_s and peak_gib < 1.0
    if not args.skip_big:
        print("big diagram: " + big_diagram())
    print("all criteria met" if ok else "CRITERIA MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
