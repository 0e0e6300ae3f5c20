"""Scenario files: TOML loading, ``extends``, dotted overrides and readable errors.

A scenario is a TOML file whose tables are the sections of :class:`uuvnet.config.Scenario`
(``[workspace]``, ``[fleet]``, ...). ``load_scenario("paper")`` finds ``paper.toml`` in the
search path (the directories of ``$UUVNET_SCENARIOS``, separated by ``os.pathsep``, then the
repository's ``scenarios/`` folder); ``load_scenario("some/file.toml")`` reads that file.

A file may start with ``extends = "paper"`` (a scenario name, or a path relative to the
file): the parent is loaded first and the child's tables are deep-merged over it (tables
merge key by key, every other value, arrays included, is replaced). Overrides such as
``{"fleet.n_uuvs": 10}`` (the CLI's ``--set fleet.n_uuvs=10``) are applied last; string
values are parsed as TOML literals (``10``, ``1.5``, ``true``, ``[1, 2, 3]``,
``{time_s = 20}``) and kept as plain strings when they do not parse (``ball``).

Every problem is a :class:`ScenarioError` whose message names the file, the dotted key,
the value and what is allowed, one line per problem, e.g.::

    scenarios/x.toml: fleet.n_uuvs = 1: must be >= 2
"""

from __future__ import annotations

import difflib
import json
import math
import os
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from .config import Scenario, config_hash

__all__ = [
    "ScenarioError",
    "available_scenarios",
    "describe_scenarios",
    "find_scenario",
    "load_scenario",
    "load_scenario_with_path",
    "parse_set_options",
    "scenario_dirs",
    "scenario_hash",
]

#: Environment variable with extra scenario directories (searched before the built-in one).
ENV_VAR = "UUVNET_SCENARIOS"
#: The repository's scenario folder.
BUILTIN_DIR = Path(__file__).resolve().parents[1] / "scenarios"
#: Where a value given by ``overrides`` comes from, in messages.
OVERRIDE_SOURCE = "--set"


class ScenarioError(ValueError):
    """A scenario file or override that cannot be loaded; the message says why and where."""


# --------------------------------------------------------------------------- locating


def scenario_dirs() -> list[Path]:
    """The scenario search path: ``$UUVNET_SCENARIOS`` entries, then ``scenarios/``."""
    dirs = [Path(p) for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p.strip()]
    dirs.append(BUILTIN_DIR)
    return dirs


def available_scenarios() -> list[str]:
    """Names of every scenario in the search path (file stems, sorted, no duplicates)."""
    names: set[str] = set()
    for d in scenario_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def find_scenario(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    """Resolve a scenario name or path to an existing file, or raise ScenarioError.

    A bare name (``paper``) is looked up in :func:`scenario_dirs` only; anything with a
    ``.toml`` suffix or a directory part is a path (relative to the cwd). ``relative_to``
    (used for ``extends``) is tried first, with and without an added ``.toml``.
    """
    p = Path(name_or_path).expanduser()
    with_toml = p if p.suffix == ".toml" else p.parent / f"{p.name}.toml"
    candidates: list[Path] = []
    if relative_to is not None and not p.is_absolute():
        candidates += [relative_to / p, relative_to / with_toml]
    bare = not p.is_absolute() and len(p.parts) == 1
    if p.suffix == ".toml" or not bare:
        candidates.append(p)
    if bare:
        candidates += [d / with_toml.name for d in scenario_dirs()]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    avail = ", ".join(available_scenarios()) or "(none)"
    where = ", ".join(_show_path(d) for d in scenario_dirs())
    raise ScenarioError(
        f"unknown scenario {str(name_or_path)!r}: no such file, and no {with_toml.name} in the "
        f"scenario search path ({where}; add directories with ${ENV_VAR}). "
        f"Available scenarios: {avail}."
    )


def describe_scenarios() -> list[tuple[str, str, Path]]:
    """``(name, description, path)`` of every available scenario (descriptions inherited
    through ``extends``; a file that does not load is described by its error)."""
    out = []
    for name in available_scenarios():
        path = find_scenario(name)
        try:
            raw, _ = _load_tree(path, ())
            desc = str(raw.get("description", ""))
        except ScenarioError as e:
            desc = f"(does not load: {e})"
        out.append((name, desc, path))
    return out


def _show_path(p: Path) -> str:
    """A path as short as possible for messages: relative to the cwd when under it."""
    try:
        return str(Path(p).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


# --------------------------------------------------------------------------- raw TOML


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{_show_path(path)}: cannot read: {e.strerror or e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{_show_path(path)}: TOML syntax error: {e}") from None


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base``: tables recursively, other values replaced."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _leaf_keys(d: dict[str, Any], prefix: str = "") -> list[str]:
    keys = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        keys.append(key)
        if isinstance(v, dict):
            keys += _leaf_keys(v, key + ".")
    return keys


def _rebase_meshes(raw: dict[str, Any], src_dir: Path, dst_dir: Path) -> dict[str, Any]:
    """Rewrite relative mesh paths declared in a parent file so they stay valid relative
    to the child file's directory (mesh paths are relative to the file that names them)."""
    obs = raw.get("obstacles")
    if not isinstance(obs, dict) or not isinstance(obs.get("meshes"), list):
        return raw
    if src_dir.resolve() == dst_dir.resolve():
        return raw
    meshes = []
    for m in obs["meshes"]:
        if isinstance(m, dict) and isinstance(m.get("path"), str):
            p = Path(m["path"])
            if not p.is_absolute():
                rel = os.path.relpath((src_dir / p).resolve(), dst_dir.resolve())
                m = {**m, "path": Path(rel).as_posix()}
        meshes.append(m)
    return {**raw, "obstacles": {**obs, "meshes": meshes}}


def _load_tree(path: Path, chain: tuple[Path, ...]) -> tuple[dict[str, Any], dict[str, Path]]:
    """The merged raw dict of ``path`` and its ``extends`` ancestors, and for every dotted
    key the file that set it last (for messages)."""
    if path in chain:
        cycle = " -> ".join(_show_path(p) for p in (*chain, path))
        raise ScenarioError(f"{_show_path(path)}: extends cycle: {cycle}")
    raw = _read_toml(path)
    parent_ref = raw.pop("extends", None)
    own_name = raw.get("name")
    merged: dict[str, Any] = {}
    origin: dict[str, Path] = {}
    if parent_ref is not None:
        if not isinstance(parent_ref, str):
            raise ScenarioError(
                f"{_show_path(path)}: extends = {_literal(parent_ref)}: expected a string "
                "(a scenario name or a path relative to this file)"
            )
        try:
            parent = find_scenario(parent_ref, relative_to=path.parent)
        except ScenarioError as e:
            raise ScenarioError(f"{_show_path(path)}: extends = {parent_ref!r}: {e}") from None
        merged, origin = _load_tree(parent, (*chain, path))
        merged = _rebase_meshes(merged, parent.parent, path.parent)
    merged = _deep_merge(merged, raw)
    origin.update(dict.fromkeys(_leaf_keys(raw), path))
    if own_name is None:
        merged["name"] = path.stem
    return merged, origin


# --------------------------------------------------------------------------- overrides


def _parse_value(value: Any) -> Any:
    """A string is read as a TOML literal when it parses, else kept as the bare string."""
    if not isinstance(value, str):
        return value
    try:
        return tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return value


def parse_set_options(items: typing.Iterable[str]) -> dict[str, Any]:
    """``["fleet.n_uuvs=10", ...]`` -> ``{"fleet.n_uuvs": "10", ...}`` (values parsed later
    by :func:`load_scenario`). Raises ScenarioError on an item without ``=``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(
                f"{OVERRIDE_SOURCE} {item!r}: expected KEY=VALUE with a dotted key, "
                "e.g. fleet.n_uuvs=10"
            )
        out[key.strip()] = value.strip()
    return out


def _apply_overrides(raw: dict[str, Any], overrides: dict[str, Any], file: str) -> dict[str, Any]:
    raw = _deep_merge(raw, {})
    for key, value in overrides.items():
        parts = key.split(".")
        node: Any = raw
        for i, part in enumerate(parts[:-1]):
            sub = _child(node, part)
            if sub is None:
                sub = {}
                _set_child(node, part, sub, key, file)
            elif isinstance(sub, dict):
                sub = dict(sub)
                _set_child(node, part, sub, key, file)
            elif isinstance(sub, list):
                sub = list(sub)
                _set_child(node, part, sub, key, file)
            else:
                where = ".".join(parts[: i + 1])
                raise ScenarioError(
                    f"{file}: {OVERRIDE_SOURCE} {key}: {where} is a value, not a table"
                )
            node = sub
        _set_child(node, parts[-1], _parse_value(value), key, file)
    return raw


def _child(node: Any, part: str) -> Any:
    if isinstance(node, list):
        try:
            return node[int(part)]
        except (ValueError, IndexError):
            return None
    return node.get(part)


def _set_child(node: Any, part: str, value: Any, key: str, file: str) -> None:
    if isinstance(node, list):
        try:
            node[int(part)] = value
        except (ValueError, IndexError):
            raise ScenarioError(
                f"{file}: {OVERRIDE_SOURCE} {key}: {part!r} is not an index of an array "
                f"of {len(node)} items"
            ) from None
    else:
        node[part] = value


# --------------------------------------------------------------------------- errors


def _literal(v: Any) -> str:
    """A value written the way TOML would write it, for messages."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_literal(x)}" for k, x in v.items()) + "}"
    return repr(v)


def _dotted(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """BaseModel classes found in an annotation (through list[...], X | None, ...)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for a in typing.get_args(annotation) for m in _models_in(a)]


def _field_at(loc: tuple[Any, ...]) -> tuple[type[BaseModel] | None, Any]:
    """The model that owns the last key of ``loc`` and that field's annotation."""
    model: type[BaseModel] | None = Scenario
    owner: type[BaseModel] | None = Scenario
    annotation: Any = None
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None or part not in model.model_fields:
            return model, None
        owner = model
        annotation = model.model_fields[part].annotation
        found = _models_in(annotation)
        model = found[0] if found else None
    return owner, annotation


def _section_model(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The model whose table is at ``loc`` (the section holding an unknown key)."""
    model: type[BaseModel] | None = Scenario
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None or part not in model.model_fields:
            return None
        found = _models_in(model.model_fields[part].annotation)
        model = found[0] if found else None
    return model


def _describe_type(annotation: Any) -> str:
    """What a TOML value of this annotation looks like, in words."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        return _describe_type(args[0])
    if origin is Literal:
        return "one of " + ", ".join(_literal(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        text = " or ".join(_describe_type(a) for a in inner)
        return text + (" (omit the key for the default)" if len(inner) < len(args) else "")
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"an array of {_describe_type(args[0])}s"
        kinds = {_describe_type(a) for a in args}
        if len(kinds) == 1:
            return f"an array of {len(args)} {_plural(kinds.pop())}"
        return f"an array of {len(args)} items"
    if origin is list:
        return f"an array of {_plural(_describe_type(args[0]))}" if args else "an array"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "a table"
    return {
        bool: "a boolean (true or false)",
        int: "an integer",
        float: "a number",
        str: "a string",
    }.get(annotation, getattr(annotation, "__name__", str(annotation)))


def _plural(text: str) -> str:
    for article in ("an ", "a "):
        if text.startswith(article):
            text = text[len(article) :]
    if text == "table":
        return "tables"
    return (
        text.replace("integer", "integers")
        .replace("number", "numbers")
        .replace("string", "strings")
    )


_LIMITS = {
    "greater_than_equal": (">=", "ge"),
    "greater_than": (">", "gt"),
    "less_than_equal": ("<=", "le"),
    "less_than": ("<", "lt"),
}


def _explain(err: dict[str, Any], loc: tuple[Any, ...]) -> str:
    """The 'what is allowed' part of one pydantic error."""
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind in _LIMITS:
        op, name = _LIMITS[kind]
        limit = ctx.get(name)
        if isinstance(limit, float) and limit.is_integer():
            limit = int(limit)
        return f"must be {op} {limit}"
    if kind == "extra_forbidden":
        model = _section_model(loc[:-1])
        allowed = list(model.model_fields) if model else []
        section = _dotted(loc[:-1]) or "top level"
        hint = difflib.get_close_matches(str(loc[-1]), allowed, n=1, cutoff=0.6)
        text = "unknown key"
        if hint:
            text += f" (did you mean {hint[0]!r}?)"
        if not loc[:-1]:
            allowed = [*allowed, "extends"]
        return text + f"; allowed keys in [{section}]: " + ", ".join(allowed)
    if kind == "literal_error":
        return f"must be {ctx.get('expected', '')}"
    if kind == "missing":
        if loc and isinstance(loc[-1], int):
            _, annotation = _field_at(loc[:-1])
            return f"too few items: expected {_describe_type(annotation)}"
        return "required key is missing"
    if kind in ("too_short", "too_long"):
        _, annotation = _field_at(loc)
        return f"wrong number of items: expected {_describe_type(annotation)}"
    if kind == "value_error":
        return str(err["msg"]).removeprefix("Value error, ")
    _, annotation = _field_at(loc)
    if kind == "int_from_float":
        return "expected an integer, got a number with a fractional part"
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        return f"expected a table [{_dotted(loc)}]"
    if annotation is not None:
        return f"expected {_describe_type(annotation)}"
    return str(err["msg"])


def _lookup(raw: Any, loc: tuple[Any, ...]) -> tuple[bool, Any]:
    node = raw
    for part in loc:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return False, None
    return True, node


def _origin_of(loc: tuple[Any, ...], origin: dict[str, str], default: str) -> str:
    """Where the value at ``loc`` was set: the override or file that set it or, for an
    error about a whole table, an override inside that table."""
    keys = [str(p) for p in loc if not isinstance(p, int)]
    inner = [
        v for k, v in origin.items() if OVERRIDE_SOURCE in v and k.startswith(f"{_dotted(loc)}.")
    ]
    if inner:
        return inner[0] if len(set(inner)) == 1 else f"{default} ({OVERRIDE_SOURCE})"
    while keys:
        k = ".".join(keys)
        if k in origin:
            return origin[k]
        keys.pop()
    return default


def _format_validation(
    e: ValidationError, raw: dict[str, Any], origin: dict[str, str], default: str
) -> str:
    lines = []
    seen: set[str] = set()
    for err in e.errors():
        loc = tuple(err["loc"])
        if err["type"] == "missing" and loc and isinstance(loc[-1], int):
            loc = loc[:-1]  # a too-short array: report the array once
        key = _dotted(loc) or "(top level)"
        present, value = _lookup(raw, loc)
        what = _explain(err, tuple(err["loc"]))
        shown = f" = {_literal(value)}" if present and not isinstance(value, dict) else ""
        line = f"{_origin_of(loc, origin, default)}: {key}{shown}: {what}"
        if line not in seen:
            seen.add(line)
            lines.append(line)
    return "\n".join(lines)


# --------------------------------------------------------------------------- loading


def load_scenario_with_path(
    name_or_path: str | Path, overrides: dict[str, Any] | None = None
) -> tuple[Scenario, Path]:
    """Load and validate a scenario; also return its file (mesh paths are relative to
    ``path.parent``)."""
    path = find_scenario(name_or_path)
    raw, origin_paths = _load_tree(path, ())
    shown = _show_path(path)
    origin = {k: _show_path(p) for k, p in origin_paths.items()}
    if overrides:
        raw = _apply_overrides(raw, overrides, shown)
        for key in overrides:
            origin[key] = f"{shown} ({OVERRIDE_SOURCE} {key})"
            origin[".".join(p for p in key.split(".") if not p.isdigit())] = origin[key]
    if "extends" in raw:
        raise ScenarioError(f"{shown}: extends can only be given in a file, not overridden")
    try:
        scenario = Scenario.model_validate(raw)
    except ValidationError as e:
        raise ScenarioError(_format_validation(e, raw, origin, shown)) from None
    return scenario, path


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a scenario by name (``"paper"``) or path, merge ``extends``, apply dotted
    ``overrides`` and validate. Raises :class:`ScenarioError`."""
    return load_scenario_with_path(name_or_path, overrides)[0]


def scenario_hash(scenario: Scenario) -> str:
    """16 hex digits of the sha256 of the resolved config's JSON, without ``name`` and
    ``description`` (same physics, same hash). The same value as
    :func:`uuvnet.config.config_hash`, which run results carry."""
    return config_hash(scenario)
