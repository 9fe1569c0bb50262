"""``--set KEY.PATH=VALUE`` overrides, applied to a file's data before it is checked.

A key path follows the file's own layout: ``blocks.pid.kp=3``, ``params.F2=8``, ``duration=5``. A subsystem is
reached under ``subsystems.NAME...`` whether the file defines it or an included library does
(``subsystems.fingertip_controller.blocks.est.N=20`` changes the estimator of every fingertip controller); the
override then applies to the run's copy of the library's definition, never to the library file.
"""

from __future__ import annotations

from ..errors import UserError, did_you_mean
from .yamlsource import parse_value


def parse_override(item: str) -> tuple[str, list[str], object]:
    """``"blocks.pid.kp=3"`` -> ``("blocks.pid.kp", ["blocks", "pid", "kp"], 3)``; the value read as YAML."""
    if "=" not in item:
        raise UserError(f"--set {item!r}: expected KEY.PATH=VALUE, e.g. blocks.pid.kp=3")
    key, _, raw = item.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not all(parts):
        raise UserError(f"--set {item!r}: the key path {key!r} has an empty part "
                        "(KEY.PATH=VALUE, e.g. blocks.pid.kp=3)")
    return key, parts, parse_value(raw, f"--set {key}")


def missing_key(data, parts) -> tuple[int, list] | None:
    """Where the key path ``parts`` leaves ``data``: (index of the first part not found, the keys there), or None
    when every part exists. Shared by ``--set`` and the sweeps' key check, so both name a missing key alike."""
    node = data
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            return i, (list(node) if isinstance(node, dict) else [])
        node = node[part]
    return None


def no_key_message(parts, i: int, options: list, prefix: tuple = (), top: str = "the file") -> str:
    """``no key 'x' under a.b; did you mean y?`` for the missing part ``parts[i]`` (``top``: the name of the
    outermost level)."""
    under = ".".join(list(prefix) + list(parts[:i])) or top
    return f"no key {parts[i]!r} under {under}{did_you_mean(parts[i], options, cutoff=0.5)}"


def set_path(data: dict, key: str, parts: list[str], value, prefix: tuple = ()) -> None:
    """``data[parts[0]]...[parts[-1]] = value``; every mapping on the way must exist (``prefix``: for messages)."""
    gap = missing_key(data, parts[:-1])
    if gap is not None:
        raise UserError(f"--set {key}: {no_key_message(parts, *gap, prefix=prefix)}")
    node = data
    for part in parts[:-1]:
        node = node[part]
    if not isinstance(node, dict):
        raise UserError(f"--set {key}: {'.'.join(list(prefix) + parts[:-1])} is not a mapping")
    node[parts[-1]] = value


def apply_overrides(data: dict, overrides) -> dict:
    """``["blocks.pid.kp=3", "params.F2=8"]`` applied in order; values are read as YAML by the files' reader."""
    for item in overrides or ():
        set_path(data, *parse_override(item))
    return data


def split_overrides(data: dict, overrides) -> tuple[list[str], list[str]]:
    """(overrides of the file itself, overrides of subsystems it does not define: those of an included library)."""
    own, included = [], []
    local = data.get("subsystems") if isinstance(data.get("subsystems"), dict) else {}
    for item in overrides or ():
        parts = item.partition("=")[0].strip().split(".")
        is_library = len(parts) >= 2 and parts[0] == "subsystems" and parts[1] not in local
        (included if is_library else own).append(item)
    return own, included


def apply_to_included(included: dict, overrides) -> set[str]:
    """Apply ``subsystems.NAME...`` overrides to the included definitions (``Included.raw``); the names changed.

    ``included`` maps a subsystem name to its :class:`sim.loader.includes.Included`.
    """
    changed = set()
    for item in overrides or ():
        key, parts, value = parse_override(item)
        name = parts[1]
        if name not in included:
            raise UserError(f"--set {key}: no subsystem {name!r} in the file or its included libraries"
                            f"{did_you_mean(name, list(included), cutoff=0.5)}")
        if len(parts) == 2:              # the whole definition replaced
            if not isinstance(value, dict):
                raise UserError(f"--set {key}: a subsystem is a mapping with blocks (and params, inputs, outputs, "
                                f"wires), got {value!r}")
            included[name].raw.clear()
            included[name].raw.update(value)
        else:
            set_path(included[name].raw, key, parts[2:], value, prefix=("subsystems", name))
        included[name].src.overridden.append(tuple(parts))
        changed.add(name)
    return changed


def overridden_paths(overrides) -> list[tuple]:
    """The key paths that ``overrides`` set (errors about them name ``--set`` instead of a file line)."""
    return [tuple(o.partition("=")[0].strip().split(".")) for o in overrides or ()]
