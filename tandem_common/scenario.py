"""Scenario files: the TOML format all three programs read, with errors that name file, key and value.

A scenario is a TOML document of sections. This module is the format itself: reading a file
(``[scenario] extends`` a built-in scenario or another file, table by table), ``--set
SECTION.KEY=VALUE`` overrides, the built-in scenarios (``tandem_common/scenarios/*.toml``), the
``Field`` declarations and their checks, and the list of every section any program reads.

Each program declares and validates the sections it reads and passes the others through
untouched (``Scenario.foreign``): the shared ones (``[scenario]`` here, ``[home]``,
``[initial]`` and the readers of ``[autopilot]`` in ``tandem_common.sections``), the
simulator's own (``[simulation]``, ``[plant]``, ``[wind]``, ``[sensors]``, ``[[plant_change]]``
in ``simulator.scenario``), the autopilot's (``[start]``, ``[reference]``) and the ground
station's (``[mission]``, ``[fence]``, ``[rally]``). A section no program knows is an error
everywhere.
"""
from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from .validate import number, read_toml


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message is one line naming file, key and value."""


@dataclass(frozen=True)
class Field:
    kind: type                 # float, int, bool, str or list
    default: Any
    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False      # True: value must be > lo (not >=)
    check: Callable[[Any], Any] | None = None   # list fields: value -> converted value, ValueError(why)


Schema = dict[str, dict[str, Field]]


def num(default, unit, doc, lo=None, hi=None, lo_open=False) -> Field:
    """A float field."""
    return Field(float, default, unit, doc, lo, hi, lo_open)


# [scenario]: the file's own section
SCENARIO_FIELDS: dict[str, Field] = {
    "name": Field(str, "", "", "short name (defaults to the file's stem)"),
    "description": Field(str, "", "", "one line on what the scenario is for"),
    "extends": Field(str, "", "", "a scenario (name or file, relative to this one) whose settings this one starts from"),
    "duration_s": num(60.0, "s", "simulated time after which the simulator ends the run (0: run until stopped)", 0.0),
}

# Every section some program reads, in the order of the documentation; the array-of-tables ones
# are lists, the others tables.
SECTIONS = ("scenario", "simulation", "home", "plant", "initial", "wind", "sensors", "plant_change",
            "autopilot", "reference", "start", "mission", "fence", "rally")
ARRAY_SECTIONS = ("plant_change",)


@dataclass(frozen=True)
class Scenario:
    path: str
    name: str
    values: dict[str, dict[str, Any]]      # every section of the reader's schema, defaults filled in
    foreign: dict[str, Any]               # the other sections, as read (other programs validate them)

    def section(self, name: str) -> dict[str, Any]:
        return self.values[name]


def check_value(where: str, key: str, field: Field, value: Any) -> Any:
    """The value converted to the field's kind, or ScenarioError naming where, key and value."""
    def bad(why: str) -> ScenarioError:
        return ScenarioError(f"{where}: key '{key}' = {value!r}: {why}")

    if field.kind is bool:
        if not isinstance(value, bool):
            raise bad("must be true or false")
        return value
    if field.kind is str:
        if not isinstance(value, str):
            raise bad("must be a string")
        return value
    if field.kind is list:
        if not isinstance(value, list):
            raise bad("must be a list")
        if field.check is None:
            return value
        try:
            return field.check(value)
        except ValueError as e:
            raise bad(str(e)) from None
    try:
        v = number(value, f"key '{key}'", field.lo, field.hi, lo_open=field.lo_open, unit=field.unit,
                   whole=field.kind is int)
    except ValueError as e:
        raise ScenarioError(f"{where}: {e}") from None
    return int(v) if field.kind is int else v


def validate(raw: dict[str, Any], path: str, schema: Schema) -> Scenario:
    """Check the schema's sections of a parsed document (defaults filled in); keep the other known
    sections as they are; refuse unknown sections and keys."""
    values: dict[str, dict[str, Any]] = {}
    for section, fields in schema.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise ScenarioError(f"{path}: key '{section}' = {given!r}: must be a table [{section}]")
        for key in given:
            if key not in fields:
                known = ", ".join(fields)
                raise ScenarioError(f"{path}: key '{section}.{key}' = {given[key]!r}: unknown key (known: {known})")
        values[section] = {k: check_value(path, f"{section}.{k}", f, given[k]) if k in given else f.default
                           for k, f in fields.items()}
    foreign = {}
    for key, v in raw.items():
        if key in schema:
            continue
        if key not in SECTIONS:
            raise ScenarioError(f"{path}: key '{key}' = {v!r}: unknown section (known: {', '.join(SECTIONS)})")
        if key in ARRAY_SECTIONS:
            if not isinstance(v, list):
                raise ScenarioError(f"{path}: key '{key}' = {v!r}: must be an array of tables [[{key}]]")
        elif not isinstance(v, dict):
            raise ScenarioError(f"{path}: key '{key}' = {v!r}: must be a table [{key}]")
        foreign[key] = v
    name = (values.get("scenario") or {}).get("name") or Path(path).stem
    return Scenario(path=path, name=name, values=values, foreign=foreign)


def scenario_dir():
    return resources.files("tandem_common") / "scenarios"


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in scenario_dir().iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str) -> str:
    """A built-in scenario's name or a file path -> the path of the file to read."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or "/" in name_or_path:
        if not p.is_file():
            raise ScenarioError(f"{name_or_path}: no such scenario file")
        return str(p)
    f = scenario_dir() / f"{name_or_path}.toml"
    if not f.is_file():
        raise ScenarioError(f"{name_or_path}: no such scenario (built-in: {', '.join(builtin_names())})")
    return str(f)


def parse_override(text: str) -> tuple[list[str], Any]:
    """'section.key=value' with a TOML value (a bare word is taken as a string).

    ``plant_change=[{t_s = 10.0, m_p_kg = 1.0}]`` replaces the list of plant changes.
    """
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected SECTION.KEY=VALUE")
    key, val = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts) or (len(parts) < 2 and parts[0] not in ARRAY_SECTIONS):
        raise ScenarioError(f"--set {text!r}: expected SECTION.KEY=VALUE (or plant_change=[{{t_s = ..., ...}}])")
    try:
        value = tomllib.loads(f"v = {val.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = val.strip()
    return parts, value


def _merge(base: dict, top: dict) -> dict:
    """Tables merge key by key; everything else (values, arrays) in ``top`` replaces ``base``."""
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


MAX_EXTENDS = 32      # scenarios an extends chain may go through


def _read(path: str, chain: tuple[str, ...] = ()) -> dict:
    """The TOML document at path with its ``scenario.extends`` chain resolved."""
    raw = read_toml(path, ScenarioError)
    parent = raw.get("scenario", {}).get("extends") if isinstance(raw.get("scenario"), dict) else None
    if not parent:
        return raw
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: key 'scenario.extends' = {parent!r}: must be a scenario name or file")
    local = Path(path).parent / parent
    try:
        base_path = str(local) if local.is_file() else resolve(parent)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: key 'scenario.extends' = {parent!r}: {e}") from None
    seen = {os.path.realpath(p) for p in chain + (path,)}     # the same file however it is spelt
    if os.path.realpath(base_path) in seen:
        raise ScenarioError(f"{path}: key 'scenario.extends' = {parent!r}: extends itself (cycle)")
    if len(chain) >= MAX_EXTENDS:
        raise ScenarioError(f"{path}: key 'scenario.extends' = {parent!r}: more than {MAX_EXTENDS} scenarios deep")
    base = _read(base_path, chain + (path,))
    base.get("scenario", {}).pop("name", None)
    merged = _merge(base, raw)
    merged["scenario"].pop("extends", None)
    return merged


def read(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> tuple[str, dict]:
    """(path, document): the file read (following ``extends``) with the ``--set`` overrides applied."""
    path = resolve(name_or_path)
    raw = _read(path)
    for text in overrides:
        parts, value = parse_override(text)
        node = raw
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {text!r}: '{part}' is not a table")
        node[parts[-1]] = value
    return path, raw


def load(name_or_path: str, overrides: list[str] | tuple[str, ...], schema: Schema) -> Scenario:
    """Read, apply overrides, validate the schema's sections; ScenarioError on a problem."""
    path, raw = read(name_or_path, overrides)
    return validate(raw, path, schema)


def markdown_rows(schema: Schema) -> list[str]:
    """One table row per key: key, default, unit, range, meaning."""
    rows = []
    for section, fields in schema.items():
        for key, f in fields.items():
            lo = "" if f.lo is None else (f"> {f.lo:g}" if f.lo_open else f">= {f.lo:g}")
            hi = "" if f.hi is None else f"<= {f.hi:g}"
            rng = ", ".join(x for x in (lo, hi) if x)
            default = str(f.default).lower() if f.kind is bool else f.default
            rows.append(f"| `{section}.{key}` | `{default}` | {f.unit} | {rng} | {f.doc} |")
    return rows
