"""``--set KEY.PATH=VALUE`` overrides, applied to a file's data before it is checked."""

from __future__ import annotations

from ..errors import UserError, did_you_mean
from .yamlsource import parse_value


def apply_overrides(data: dict, overrides) -> dict:
    """``["blocks.pid.kp=3", "params.F2=8"]`` applied in order; values are read as YAML by the files' reader."""
    for item in overrides or ():
        if "=" not in item:
            raise UserError(f"--set {item!r}: expected KEY.PATH=VALUE, e.g. blocks.pid.kp=3")
        key, _, raw = item.partition("=")
        value = parse_value(raw, f"--set {key.strip()}")
        parts = key.strip().split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node, dict) or part not in node:
                opts = list(node) if isinstance(node, dict) else []
                raise UserError(f"--set {key}: no key {part!r} under {'.'.join(parts[:i]) or 'the file'}"
                                f"{did_you_mean(part, opts, cutoff=0.5)}")
            node = node[part]
        if not isinstance(node, dict):
            raise UserError(f"--set {key}: {'.'.join(parts[:-1])} is not a mapping")
        node[parts[-1]] = value
    return data


def overridden_paths(overrides) -> list[tuple]:
    """The key paths that ``overrides`` set (errors about them name ``--set`` instead of a file line)."""
    return [tuple(o.partition("=")[0].strip().split(".")) for o in overrides or ()]
