"""``graspsim tune --write``: put tuned gains back into the YAML file(s) that define them, keeping comments.

    from reports.tune_write import write_gains
    write_gains(Path("diagrams/stable_grasp.yaml"), "finger2.force", 0.29, 0.68, 0.0)

Each gain of the PID block is followed to the value that defines it, across the files the loader composes
(``sim.loader``: ``include:`` libraries and ``extends:`` bases, each key located in the file that wrote it):

- a number written at the block (``kp: 0.5``) is replaced there;
- ``$name`` inside a subsystem is the instance's parameter when the instance sets it (``angle1: {kp: $kp_A}``),
  else the subsystem's default (``subsystems.angle_controller.params.kp`` in the library), else a name of the
  scope around it; ``$name`` at the top is ``params.name``, in whichever file (the diagram or its base) wrote it.
  The chain is followed until it ends at a number, which is replaced;
- a gain the block does not set yet is added to the block's mapping, first (a comment-keeping text insert), unless
  its tuned value is the block's default (a PI's kd = 0), which the block already has;
- two gains that end at the same number (``kp: $k, ki: $k``) take one value: written when their values as written
  (6 significant digits) are equal (a P controller's ki = kd = 0 through one ``$zero``), else refused, naming both
  and their values (after tuning: the values are not known before);
- a number a block gets through a YAML merge key (``pid: {<<: *pid}``) lives in the anchor, which other mappings
  share: refused, naming the merge key's line; edit the anchor or write the gain in the block;
- an expression (``${radians(30)}``, ``2*$k``) has no single number to replace: refused, with the file, line and
  column of the expression (exit 2).

ruamel.yaml's round-trip loader gives each value's line and column; only that token of the text changes, so
comments, alignment, flow mappings and line endings (CRLF stays CRLF) stay. Each edited file is read back with
the safe loader and must equal the old tree with the new values, each intended value at its key, or nothing is
written. A value shared (the parameter of several blocks, a library
default used by other diagrams, a base extended by variants) changes for every user; the message says which file
and key were written.
"""

from __future__ import annotations

import inspect
import os
import re
from dataclasses import dataclass
from pathlib import Path

from sim.errors import UserError

_NAME = re.compile(r"\s*\$([A-Za-z_]\w*)\s*")
GAINS = ("kp", "ki", "kd")
# Line breaks as ruamel.yaml counts them (its line numbers index these lines; str.splitlines also splits on \f etc.)
_LINE_END = re.compile(r"(?<=[\n\x85\u2028\u2029])|(?<=\r)(?!\n)")


@dataclass
class _Scope:
    """Where names resolve: the top of the diagram, or a subsystem definition with the instance that uses it."""

    src: object                     # the loader's Source of the file holding this scope's keys
    prefix: tuple                   # () at the top, ("subsystems", type) for a subsystem
    instance: tuple | None = None   # (Source, key path) of the instance block in the scope around it


@dataclass
class Target:
    """A gain's defining value: the file and key path of the number to replace (or of the key to add)."""

    path: str
    keypath: tuple
    exists: bool
    chain: list
    where: str = ""                 # file:line:col: key.path of the value (or of the block, for a key to add)


def _get(data, keypath):
    for k in keypath:
        if not isinstance(data, dict) or k not in data:
            return None
        data = data[k]
    return data


def _file_of(src, keypath) -> str:
    files = getattr(src, "files", None)     # a variant merged over its base: each key's own file
    kp = tuple(keypath)
    while files is not None and kp:
        if kp in files:
            return files[kp]
        kp = kp[:-1]
    return src.path


def _dotted(keypath) -> str:
    return ".".join(str(k) for k in keypath)


def _sources(path: Path):
    """The diagram as the loader composes it: (merged top Source, {subsystem name: (Source, key path)})."""
    from sim.loader import compose
    top, defined = compose(path)
    return top, {name: (src, ("subsystems", name)) for name, src in defined.items()}


def find_target(path: Path, pid_path: str, key: str) -> Target:
    """Follow gain ``key`` of the PID block at ``pid_path`` to the number that defines it."""
    top, subs = _sources(path)
    scopes = [_Scope(top, ())]
    parts = pid_path.split(".")
    for i, name in enumerate(parts):
        scope = scopes[-1]
        bkp = scope.prefix + ("blocks", name)
        node = _get(scope.src.data, bkp)
        if not isinstance(node, dict):
            where = "the file" if not scope.prefix else _dotted(scope.prefix)
            raise UserError(f"--write: {pid_path}: no block {name!r} in {where}", scope.src.where(scope.prefix))
        if i == len(parts) - 1:
            return _follow(scope.src, bkp + (key,), scopes, [f"{key} -> {_dotted(bkp + (key,))}"], key, pid_path)
        sub_type = node.get("type")
        if sub_type not in subs:
            raise UserError(f"--write: {'.'.join(parts[:i + 1])} is a {sub_type}, not a subsystem",
                            scope.src.where(bkp))
        ssrc, sprefix = subs[sub_type]
        scopes.append(_Scope(ssrc, sprefix, (scope.src, bkp)))
    raise UserError(f"--write: cannot find {pid_path}")


def _follow(src, keypath, scopes, chain, key, pid_path) -> Target:
    """The value at ``keypath`` of ``src``: a number (the target), ``$name`` (followed), or an expression (refused)."""
    value = _get(src.data, keypath)
    where = _file_of(src, keypath)
    if value is None:
        return _not_merged(Target(where, keypath, False, chain, src.where(keypath[:-1])), key, pid_path)
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise UserError(f"--write: {key} of {pid_path} is {value!r}, not a number", src.where(keypath))
    if not isinstance(value, str):
        return _not_merged(Target(where, keypath, True, chain, src.where(keypath)), key, pid_path)
    m = _NAME.fullmatch(value)
    if not m:
        raise UserError(f"--write: {key} of {pid_path} is the expression {value!r}, which has no single number to "
                        f"replace; edit it by hand", src.where(keypath))
    return _resolve(m.group(1), len(scopes) - 1, scopes, chain, key, pid_path, src.where(keypath))


def find_targets(path: Path, pid_path: str, values: dict | None = None) -> dict:
    """``{gain: Target}`` for kp, ki, kd. Two gains that end at the same number take one value: with ``values``
    (the gains to write, as written) that is refused unless they are equal; without (the check before tuning,
    when the values are not known yet) it is let through."""
    targets = {k: find_target(Path(path), pid_path, k) for k in GAINS}
    if values is not None:
        first = {}
        for k, t in targets.items():
            other = first.setdefault((os.path.realpath(t.path), t.keypath), k)
            if other != k and values[other] != values[k]:
                raise UserError(f"--write: {other} and {k} of {pid_path} both come from {_dotted(t.keypath)}, one "
                                f"number that cannot hold two different tuned gains ({other} = {values[other]:g}, "
                                f"{k} = {values[k]:g}); give each gain its own parameter or number", t.where)
    return targets


def _not_merged(t: Target, key: str, pid_path: str) -> Target:
    """``t``, unless a mapping on its key path gets the key through a YAML merge key (the number is in the anchor,
    shared by every mapping that merges it): refused, naming the merge key's line and the anchor."""
    from ruamel.yaml import YAML
    text = _read(t.path)
    node = YAML(typ="rt").load(text)
    keypath = t.keypath if t.exists else t.keypath[:-1]
    for k in keypath:
        if not hasattr(node, "merge") or k not in node:
            return t
        if k not in node.lc.data:          # not written in this mapping: it comes from a merged one
            anchors = [m.anchor.value for m in node.merge if k in m and m.anchor.value]
            at = _merge_line(text, node.lc.line)
            alias = f"*{anchors[0]}" if anchors else "..."
            raise UserError(f"--write: {key} of {pid_path} is set through the merge key `<<: {alias}` at "
                            f"{t.path}:{at}; edit the anchor{f' &{anchors[0]}' if anchors else ''} by hand or write "
                            f"{key} in the block", t.where)
        node = node[k]
    return t


def _merge_line(text: str, start: int) -> int:
    """1-based line of the first ``<<`` at or after 0-based line ``start`` (where the merging mapping begins)."""
    lines = _LINE_END.split(text)
    for i in range(start, len(lines)):
        if "<<" in lines[i]:
            return i + 1
    return start + 1


def _resolve(name, i, scopes, chain, key, pid_path, where_used) -> Target:
    """Where ``$name`` used in scope ``i`` gets its value (the loader's order: instance, default, outer scope)."""
    scope = scopes[i]
    if scope.instance is not None:
        isrc, ikp = scope.instance
        if name in (_get(isrc.data, ikp) or {}):
            kp = ikp + (name,)
            return _follow(isrc, kp, scopes[:i], chain + [_dotted(kp)], key, pid_path)
    pkp = scope.prefix + ("params", name)
    if _get(scope.src.data, scope.prefix + ("params",)) is not None and name in _get(scope.src.data,
                                                                                      scope.prefix + ("params",)):
        return _follow(scope.src, pkp, scopes[:i + 1], chain + [_dotted(pkp)], key, pid_path)
    if i == 0:
        raise UserError(f"--write: {key} of {pid_path} refers to ${name}, which is not in params", where_used)
    return _resolve(name, i - 1, scopes, chain, key, pid_path, where_used)


def write_gains(path: Path, pid_path: str, kp: float, ki: float, kd: float) -> str:
    """Write the gains where they are defined (see the module's docstring); returns what was written where."""
    from ruamel.yaml import YAML
    from sim.fileio import atomic_write_text
    values = {"kp": _round(kp), "ki": _round(ki), "kd": _round(kd)}
    targets = find_targets(Path(path), pid_path, values)
    defaults = _pid_defaults()
    files, left_out, seen = {}, [], set()
    for k, t in targets.items():
        key = (os.path.realpath(t.path), t.keypath)
        if key in seen:
            continue                   # a number shared with a gain before (an equal value): written once
        seen.add(key)
        if t.exists and _current(t) == values[k]:
            continue                   # already that value: its file is not touched
        if not t.exists and values[k] == defaults[k]:
            left_out.append(k)         # the block's default already (a PI's kd = 0): nothing to add
            continue
        files.setdefault(t.path, []).append((t, values[k]))
    # ruamel's round-trip loader builds plain mappings, lists and scalars only (no Python objects), and every file
    # has already been read and validated by the project's own safe reader (tags refused) before tuning.
    new_texts = {}
    for fpath, edits in files.items():
        text = _read(fpath)
        new_text, expected = _edit(text, edits)
        got = YAML(typ="safe").load(new_text)
        if _plain(got) != _plain(expected) or any(_get(got, t.keypath) != v for t, v in edits):
            raise UserError(f"--write: could not edit {fpath} safely (its layout defeats the editor); set the gains "
                            f"by hand: kp = {values['kp']:g}, ki = {values['ki']:g}, kd = {values['kd']:g}")
        new_texts[fpath] = new_text
    for fpath, new_text in new_texts.items():
        atomic_write_text(Path(fpath), new_text)
    where = [f"{' -> '.join(t.chain)} ({t.path})" if t.path != str(path) or len(t.chain) > 1 else t.chain[0]
             for k, t in targets.items() if k not in left_out]
    where += [f"{k} = {values[k]:g} is the block's default, not added" for k in left_out]
    return (f"wrote {', '.join(f'{k} = {v:g}' for k, v in values.items())} to "
            f"{', '.join(sorted(new_texts)) or 'no file (unchanged)'} ({'; '.join(where)}{_shared(path, targets)})")


def _edit(text: str, edits):
    """The text with each (target, value) spliced in, and the safe-loaded tree it must read back as."""
    from ruamel.yaml import YAML
    data, expected = YAML(typ="rt").load(text), YAML(typ="safe").load(text)
    newline = "\r\n" if "\r\n" in text else "\n"
    splices = []
    for t, value in edits:
        parent, leaf = _get(data, t.keypath[:-1]), t.keypath[-1]
        _get(expected, t.keypath[:-1])[leaf] = value
        if t.exists:
            splices.append((*parent.lc.value(leaf), None, value))
            continue
        if not parent.lc.data:        # no key of its own to put the new one before
            raise UserError(f"--write: cannot add {leaf} to {_dotted(t.keypath[:-1])} in {t.path}; write "
                            f"{leaf}: {value:g} in the block by hand", t.where)
        line, col = min(v[:2] for v in parent.lc.data.values())     # the mapping's first key
        sep = ", " if parent.fa.flow_style() else newline + " " * col
        splices.append((line, col, f"{leaf}: {float(value)!r}{sep}", None))
    return _splice(text, splices), expected


def _pid_defaults() -> dict:
    from blocks.pid import PID
    params = inspect.signature(PID.__init__).parameters
    return {k: float(params[k].default) for k in GAINS}


def _read(path) -> str:
    """The file's text with its line endings as they are (CRLF stays CRLF when spliced and written back)."""
    with open(path, encoding="utf-8", newline="") as f:
        return f.read()


def _current(t: Target):
    from ruamel.yaml import YAML
    v = _get(YAML(typ="safe").load(_read(t.path)), t.keypath)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _shared(path: Path, targets) -> str:
    """Which other blocks of the top file use a top-level parameter that was written."""
    top, _ = _sources(Path(path))
    notes = []
    for t in targets.values():
        if t.keypath[:1] != ("params",) or len(t.keypath) != 2:
            continue
        ref = f"${t.keypath[1]}"
        users = [b for b, spec in (top.data.get("blocks") or {}).items()
                 if isinstance(spec, dict) and any(isinstance(v, str) and v.strip() == ref for v in spec.values())]
        if len(users) > 1:
            notes.append(f"params.{t.keypath[1]} is shared by {', '.join(users)}")
    return "; " + "; ".join(notes) if notes else ""


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_plain(v) for v in x]
    return x


def _splice(text: str, edits) -> str:
    """Apply each (line, col, insert, value) from the last to the first: insert the text at (line, col), or replace
    the scalar token starting there by the value. Only those characters change."""
    lines = _LINE_END.split(text)
    for line, col, insert, value in sorted(edits, key=lambda e: e[:2], reverse=True):
        s = lines[line]
        end = col if insert is not None else _token_end(s, col)
        lines[line] = s[:col] + (insert if insert is not None else repr(float(value))) + s[end:]
    return "".join(lines)


def _token_end(s: str, col: int) -> int:
    if s[col] in "'\"":
        q = s[col]
        j = col + 1
        while j < len(s):
            if s[j] == q and not (q == "'" and j + 1 < len(s) and s[j + 1] == "'"):
                return j + 1
            j += 2 if (q == "'" and s[j] == "'") else 1
        return len(s)
    j = col
    while j < len(s) and s[j] not in ",}]\r\n" and not (s[j] == "#" and s[j - 1] in " \t"):
        j += 1
    while j > col and s[j - 1] in " \t":
        j -= 1
    return j


def _round(v: float) -> float:
    return float(f"{v:.6g}")
