"""The diagram file format: :class:`DiagramFile` (pydantic), its error messages, and its JSON Schema.

The field descriptions below are the reference of the format; ``graspsim schema`` prints them as JSON Schema.

Top-level keys starting with ``x-`` are ignored (``EXTENSION_PREFIX``): a place for YAML anchors shared by merge
keys (``x-pid: &pid {type: PID, kp: 1}``, then ``pid2: {<<: *pid, kp: 2}``).

To add a top-level section: add a field to :class:`DiagramFile` (a nested model deriving from :class:`Strict`
gets unknown-key suggestions for free), and, if ``$name`` references inside it must not be substituted at the top
level, list it in ``UNSUBSTITUTED_SECTIONS``; if ``key:`` with nothing under it means "none", list it in
``EMPTY_MEANS_NONE``. The builder (``sim.loader.building``) then reads the validated field.
"""

from __future__ import annotations

import inspect
import json
import typing
from typing import Annotated, Any, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from .. import registry
from ..errors import UserError, did_you_mean

#: keys of a block entry that are the engine's, not the block's constructor parameters
RESERVED_BLOCK_KEYS = ("type", "period", "offset")
#: sections whose ``$name`` references are resolved later (per subsystem instance), not at the top level
UNSUBSTITUTED_SECTIONS = ("params", "subsystems", "documented")
#: sections where ``key:`` with nothing under it means an empty section, not an error
EMPTY_MEANS_NONE = ("params", "subsystems", "wires", "include", "documented", "units")
#: top-level keys with this prefix are ignored (anchors for merge keys live there)
EXTENSION_PREFIX = "x-"
#: the largest ensemble (the engine's limit, repeated here so that the file's error is located)
MAX_ENSEMBLE = 1_000_000


class Strict(BaseModel):
    """A section of the file: unknown keys are errors, and no type coercion ("true" is not 1 s, "5" is not 5)."""
    model_config = ConfigDict(extra="forbid", strict=True)


class SubsystemSpec(Strict):
    """A reusable diagram, instantiated as a block: ``{type: NAME, param: value}``."""
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="parameters with their defaults, used as $name inside; an instance "
                                               "overrides them by key; one that nothing inside uses is an error")
    documented: list[str] = Field(default_factory=list,
                                  description="names of params kept as notes, that nothing inside need use (as "
                                              "documented at the top level)")
    inputs: dict[str, Union[str, Annotated[list[str], Field(min_length=1)]]] = Field(
        default_factory=dict, description="exported input -> inner 'block.port' (or a non-empty list)")
    outputs: dict[str, str] = Field(default_factory=dict, description="exported output -> inner 'block.port'")
    blocks: dict[str, dict[str, Any]] = Field(description="inner blocks, as at the top level")
    wires: list[str] = Field(default_factory=list, description="inner wires 'src.port -> dst.port'")


class DiagramFile(Strict):
    """One runnable experiment."""
    name: str = Field("diagram", description="a title for the run")
    dt: float = Field(1e-3, gt=0, allow_inf_nan=False,
                      description="base step, s; every block runs every `period` base steps")
    duration: float = Field(gt=0, allow_inf_nan=False,
                            description="simulated time, s; the run has round(duration/dt) ticks")
    seed: int = Field(0, ge=0, description="seed of every random stream in the run")
    ensemble: int = Field(1, ge=1, le=MAX_ENSEMBLE, description="number of members; each draws its own randomness")
    members: Optional[list[Annotated[int, Field(ge=0)]]] = Field(
        None, min_length=1, description="run only these members of the ensemble (what `graspsim run --member` "
                                        "records in config.yaml); default: all")
    base_dir: Optional[str] = Field(None, description="folder that relative file paths in blocks are read from "
                                                      "(default: the file's folder; config.yaml records it)")
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="named values, used as $name anywhere below; one that nothing uses "
                                               "is an error (sim.loader.usage)")
    documented: list[str] = Field(default_factory=list,
                                  description="names of params kept as notes, that nothing need use (a saved "
                                              "config.yaml lists the ones already substituted into its blocks); "
                                              "--set of one that nothing uses is still an error")
    extends: Optional[str] = Field(None, description="a base diagram file (relative to this file's folder) that this "
                                                     "file is a variant of: its keys are merged over the base's")
    include: list[str] = Field(default_factory=list,
                               description="library files whose subsystems this file uses, each relative to this "
                                           "file's folder; a library holds include and subsystems only")
    subsystems: dict[str, SubsystemSpec] = Field(default_factory=dict,
                                                 description="reusable diagrams, usable as block types")
    blocks: dict[str, dict[str, Any]] = Field(
        description="name -> {type: BlockType, period: base steps (default 1), offset: ticks, ...parameters}")
    wires: list[str] = Field(default_factory=list, description="'src.port -> dst.port', one per line")
    log: Optional[list[str]] = Field(None, description="glob patterns of signals to record, e.g. 'hand.E*'; "
                                                       "default: every top-level signal")
    log_every: int = Field(1, ge=1, description="keep and save every log_every-th tick of the logged signals (long "
                                                "runs, plots, kept ensemble members); checks still see every tick")
    plot: Optional[dict[str, Union[str, list[str]]]] = Field(
        None, description="scopes for --plot: scope name -> the logged signals (names or glob patterns, as in log) "
                          "drawn on one axis, e.g. {force-1: [vf.Fd1, finger1.F_est, hand.fn1]}; with it, --plot "
                          "writes plot.png, one axis per scope in this order, instead of one figure per block")
    units: dict[str, str] = Field(
        default_factory=dict, description="signal -> unit shown in plots, tables and summary.json, e.g. {plant.y: "
                                          "m, 'hand.F*': N}: a name or a glob pattern (as in log) matching signals "
                                          "of the diagram; it replaces the unit the output port declares; entries "
                                          "apply in order, a later one over an earlier (patterns first, names after)")
    checks: Optional[list[Any]] = Field(
        None, description="response checks evaluated after the run: kind step, disturbance, bounds or latency "
                          "(docs/checks.md); each entry is checked by sim.checks")


# ---------------------------------------------------------------------- validation errors, located
def validate_file(resolved: dict, src) -> DiagramFile:
    """The validated file model, or the first problem as one located UserError."""
    try:
        return DiagramFile.model_validate(resolved)
    except ValidationError as e:
        raise pydantic_error(e, src, data=resolved) from None


def validate_subsystem(raw: dict, src, name: str) -> SubsystemSpec:
    """The validated subsystem ``name`` (as written under ``subsystems.name`` of ``src``), or one located error."""
    try:
        return SubsystemSpec.model_validate(raw)
    except ValidationError as e:
        raise pydantic_error(e, src, prefix=("subsystems", name), data=raw) from None


def _file_path(loc: tuple, data, keep_last: bool) -> tuple:
    """The part of pydantic's error location that is a place in ``data``: a union adds the name of the
    alternative it tried (``str``, ``list[str]``) and a mapping's key its ``[key]``, which are no keys of the file.
    ``keep_last``: keep the last element even so (the name of a missing key)."""
    out, node = [], data
    for i, part in enumerate(loc):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif not (keep_last and i == len(loc) - 1):
            continue
        out.append(part)
    return tuple(out)


def pydantic_error(e: ValidationError, src, prefix: tuple = (), data=None) -> UserError:
    """The first problem pydantic found, located in ``src`` (``prefix``: the key path of the validated part;
    ``data``: what was validated, to tell the file's keys from pydantic's own location parts)."""
    errors = e.errors()

    def where(x):
        loc = tuple(x["loc"])
        return prefix + (_file_path(loc, data, x["type"] == "missing") if data is not None else loc)
    # An unknown key explains a "missing" one (a typo), so report it first; of a union's alternatives, the one
    # that got deepest into the value says most (``[3]`` as a list of names: "plot.a.0: a valid string").
    # (and at one depth, a value of the right type that breaks a bound over one of the wrong type: [] as inputs)
    err = next((x for x in errors if x["type"] == "extra_forbidden"), None) or \
        max(errors, key=lambda x: (len(where(x)), not x["type"].endswith("_type")))
    loc = where(err)
    kind = err["type"]
    if kind == "extra_forbidden":
        fields = fields_at(loc[:-1])
        return UserError(f"unknown key{did_you_mean(loc[-1], fields, cutoff=0.5)} "
                         f"(expected one of: {', '.join(fields)})", src.where(loc))
    if kind == "missing":
        return UserError(f"missing required key {loc[-1]!r}", src.where(loc[:-1]) if loc[:-1] else
                         f"{src.path}:1:1")
    value = err.get("input")
    return UserError(f"{err['msg'].lower()}, got {value!r}", src.where(loc))


def fields_at(loc: tuple, model: type = DiagramFile) -> list[str]:
    """The keys the section at key path ``loc`` accepts (walking nested models, dicts and lists of them)."""
    ann: Any = model
    for key in loc:
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            field = ann.model_fields.get(key)
            if field is None:
                return []
            ann = field.annotation
        else:
            ann = _item_type(ann)
        if ann is None:
            return []
    ann = _unwrap_optional(ann)
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return list(ann.model_fields)
    return []


def _unwrap_optional(ann):
    args = [a for a in typing.get_args(ann) if a is not type(None)]
    return args[0] if typing.get_origin(ann) is Union and len(args) == 1 else ann


def _item_type(ann):
    """The element type of ``dict[str, X]`` (X) or ``list[X]`` (X), else None."""
    ann = _unwrap_optional(ann)
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin is dict and len(args) == 2:
        return args[1]
    if origin is list and len(args) == 1:
        return args[0]
    return None


# ---------------------------------------------------------------------- JSON Schema
_REFERENCE = {"type": "string", "pattern": r"\$", "description": "a $name or ${expression} reference"}


def schema() -> dict:
    """JSON Schema of the diagram format, with one entry per registered block type and its parameters."""
    base = DiagramFile.model_json_schema()
    variants = [_block_schema(name, cls) for name, cls in sorted(registry.block_types().items())]
    subsystem = {"type": "object", "title": "subsystem instance", "required": ["type"],
                 "properties": {"type": {"type": "string", "not": {"enum": sorted(registry.block_types())}}}}
    base["properties"]["blocks"]["additionalProperties"] = {"oneOf": variants + [subsystem]}
    from ..checks import schema as checks_schema
    checks = checks_schema()
    base.setdefault("$defs", {}).update(checks.pop("$defs", {}))
    base["properties"]["checks"] = {**checks, "description": base["properties"]["checks"]["description"]}
    base["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    base["title"] = "graspsim diagram file"
    return base


def _block_schema(name: str, cls) -> dict:
    docs = cls.parameter_docs()
    props = {"type": {"const": name}, "period": {"type": "integer", "minimum": 1},
             "offset": {"type": "integer", "minimum": 0}}
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:   # an annotation that does not resolve: fall back to the defaults' types
        hints = {}
    for pname, p in cls.parameters().items():
        prop = _parameter_schema(hints.get(pname, inspect.Parameter.empty), p.default)
        # any value may also be a $name / ${expression} reference, resolved at load time
        prop = {"anyOf": [prop, _REFERENCE]} if prop else {}
        if docs.get(pname):
            prop["description"] = docs[pname]
        props[pname] = prop
    required = ["type"] + [k for k, p in cls.parameters().items() if p.default is inspect.Parameter.empty]
    doc = (inspect.getdoc(cls) or "").split("\n\n")[0]
    return {"type": "object", "title": name, "description": doc, "properties": props,
            "required": required, "additionalProperties": False}


def _parameter_schema(ann, default) -> dict:
    prop: dict = {}
    if ann is not inspect.Parameter.empty:
        try:
            prop = TypeAdapter(ann).json_schema()
        except Exception:
            prop = {}
    elif default is not inspect.Parameter.empty and default is not None:
        prop = _schema_from_default(default)
    if default is not inspect.Parameter.empty:
        try:
            json.dumps(default)
            prop["default"] = default
        except TypeError:
            pass
    return prop


def _schema_from_default(default) -> dict:
    if isinstance(default, bool):
        return {"type": "boolean"}
    if isinstance(default, int):
        return {"type": "integer"}
    if isinstance(default, float):
        return {"type": "number"}
    if isinstance(default, str):
        return {"type": "string"}
    if isinstance(default, (list, tuple)):
        return {"type": "array"}
    if isinstance(default, dict):
        return {"type": "object"}
    return {}
