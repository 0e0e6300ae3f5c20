"""Explain a scenario that fails validation: one line per problem, naming the file, the
dotted key, the value given and the allowed range or choices."""

from __future__ import annotations

import difflib
import json
import math
import types
import typing
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from uuvnet.core.config import Scenario

#: How an override given on the command line is named in messages.
OVERRIDE_SOURCE = "--set"


def literal(v: Any) -> str:
    """A value written the way TOML would write it, for messages."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {literal(x)}" for k, x in v.items()) + "}"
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
        return "one of " + ", ".join(literal(a) for a in args)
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
    for word in ("integer", "number", "string"):  # the first one named, once
        if word in text and f"{word}s" not in text:
            return text.replace(word, f"{word}s", 1)
    return text


_LIMITS = {
    "greater_than_equal": (">=", "ge"),
    "greater_than": (">", "gt"),
    "less_than_equal": ("<=", "le"),
    "less_than": ("<", "lt"),
}


#: Strict type errors (a string or a boolean where a number is expected, ...) by kind.
_TYPE_ERRORS = {
    "float_type": "a number",
    "int_type": "an integer",
    "bool_type": "a boolean (true or false)",
    "string_type": "a string",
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
    if kind == "scenario_rule":
        return str(err["msg"])
    if kind == "finite_number":
        return "must be a finite number (not inf or nan)"
    if kind in _TYPE_ERRORS and (loc and isinstance(loc[-1], int)):
        return f"expected {_TYPE_ERRORS[kind]}"  # one item of an array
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


def format_validation(
    e: ValidationError,
    raw: dict[str, Any],
    origin: dict[str, str],
    default: str,
    quotable: frozenset[str] = frozenset(),
) -> str:
    """One line per problem: the file (or ``--set``), the dotted key, the value and what is
    allowed; values are quoted only from ``default`` (the file the user named), its
    ``--set`` items and the files in ``quotable`` (scenarios of the search path)."""
    lines = []
    seen: set[str] = set()
    for err in e.errors():
        loc = tuple(err["loc"])
        if err["type"] == "scenario_rule":  # a rule between keys: the key it is about
            loc = (*loc, *err["ctx"]["at"])
        if err["type"] == "missing" and loc and isinstance(loc[-1], int):
            loc = loc[:-1]  # a too-short array: report the array once
        key = _dotted(loc) or "(top level)"
        present, value = _lookup(raw, loc)
        what = _explain(err, tuple(err["loc"]))
        source = _origin_of(loc, origin, default)
        named = _named(source, default, quotable)
        show = present and not isinstance(value, dict) and named
        shown = f" = {literal(value)}" if show else ""
        if not named and err["type"] in ("value_error", "scenario_rule"):
            what = (  # these explanations quote values: not those of a file not named
                "refused by a rule between keys (values of a file you did not name are "
                f"not quoted: run `uuvnet show {source}` to see them)"
            )
        line = f"{source}: {key}{shown}: {what}"
        if line not in seen:
            seen.add(line)
            lines.append(line)
    return "\n".join(lines)


def _named(source: str, default: str, quotable: frozenset[str] = frozenset()) -> bool:
    """Whether ``source`` is the file the user named (``default``), a ``--set`` on it or a
    scenario of the search path: values from any other file (an ``extends`` parent
    elsewhere) are never quoted in messages."""
    return (
        source == default
        or source.startswith(f"{default} ({OVERRIDE_SOURCE} ")
        or source in quotable
    )


def format_key_error(
    key: str,
    value: Any,
    why: str,
    origin: dict[str, str],
    default: str,
    quotable: frozenset[str] = frozenset(),
) -> str:
    """One line for a problem found after validation (e.g. a channel model name); the
    value is quoted only when the user's own file, ``--set`` or a ``quotable`` file gave
    it."""
    loc = tuple(key.split("."))
    source = _origin_of(loc, origin, default)
    shown = f" = {literal(value)}" if _named(source, default, quotable) else ""
    return f"{source}: {key}{shown}: {why}"
