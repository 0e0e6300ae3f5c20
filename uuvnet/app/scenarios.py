"""Scenario files: TOML loading, ``extends``, dotted overrides and readable errors.

A scenario is a TOML file whose tables are the sections of :class:`uuvnet.core.config.Scenario`
(``[workspace]``, ``[fleet]``, ...). ``load_scenario("paper")`` finds ``paper.toml`` in the
search path (the directories of ``$UUVNET_SCENARIOS``, separated by ``os.pathsep``, then the
repository's ``scenarios/`` folder); ``load_scenario("some/file.toml")`` reads that file.

A file may start with ``extends = "paper"`` (a scenario name, or a ``.toml`` path
relative to the file's folder): the parent is loaded first and the child's tables are
deep-merged over it (tables merge key by key, every other value, arrays included, is
replaced). Overrides such as ``{"fleet.n_uuvs": 10}`` (the CLI's ``--set
fleet.n_uuvs=10``) are applied last; string values are parsed as TOML literals (``10``,
``1.5``, ``true``, ``[1, 2, 3]``, ``{time_s = 20}``) and kept as plain strings when they
do not parse (``ball``).

Every problem is a :class:`ScenarioError` whose message names the file, the dotted key,
the value and what is allowed, one line per problem, e.g.::

    scenarios/x.toml: fleet.n_uuvs = 1: must be >= 2

A scenario is data (docs/scenarios.md, "Trust"): the files it names are checked for their
kind before they are opened (:mod:`uuvnet.core.files`), the values of a file the user did
not name are never quoted, and channel import paths need ``allow_import``.
"""

from __future__ import annotations

import os
import tomllib
import typing
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from uuvnet.acoustics.registry import ModelError, check_channel, import_permission
from uuvnet.app.errors import OVERRIDE_SOURCE, format_key_error, format_validation, literal
from uuvnet.core.config import Scenario, config_hash
from uuvnet.core.files import file_problem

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
    "scenario_warnings",
]

#: Environment variable with extra scenario directories (searched before the built-in one).
ENV_VAR = "UUVNET_SCENARIOS"
#: The repository's scenario folder.
BUILTIN_DIR = Path(__file__).resolve().parents[2] / "scenarios"
#: A scenario file larger than this is not one (the shipped ones are a few kB).
MAX_FILE_BYTES = 1_000_000
#: Arrays and tables nest at most this deep in a scenario (the schema needs 4).
MAX_DEPTH = 32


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
            names.update(p.stem for p in d.glob("*.toml") if p.is_file())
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
            why = file_problem(c, None, "a scenario file")
            if why is not None:
                raise ScenarioError(f"{_show_path(c)}: {why}")
            return c.resolve()
    for c in candidates:
        if c.exists():
            raise ScenarioError(f"{_show_path(c)}: not a scenario file (a directory or device)")
    avail = ", ".join(available_scenarios()) or "(none)"
    where = ", ".join(_show_path(d) for d in scenario_dirs())
    raise ScenarioError(
        f"unknown scenario {str(name_or_path)!r}: no such file, and no {with_toml.name} in the "
        f"scenario search path ({where}; add directories with ${ENV_VAR}). "
        f"Available scenarios: {avail}."
    )


def _find_parent(ref: str, child: Path) -> Path:
    """The file ``extends = ref`` names in ``child``: a scenario name (``"paper"``: the
    child's folder, then the search path) or a ``.toml`` path relative to the child's
    folder (or absolute). Anything else is refused before it is read."""
    p = Path(ref).expanduser()
    bare = not p.is_absolute() and len(p.parts) == 1
    if p.suffix.lower() != ".toml" and (p.suffix or not bare):
        raise ScenarioError(
            "not a scenario: extends takes a scenario name or a path ending in .toml"
        )
    name = p.name if p.suffix.lower() == ".toml" else f"{p.name}.toml"
    if bare:
        candidates = [child.parent / name, *(d / name for d in scenario_dirs())]
    else:
        candidates = [p if p.is_absolute() else child.parent / p]
    for c in candidates:
        if os.path.lexists(c):
            why = file_problem(c, (".toml",), "a scenario file")
            if why is not None:
                raise ScenarioError(f"{_show_path(c)}: {why}")
            return c.resolve()
    if bare:
        avail = ", ".join(available_scenarios()) or "(none)"
        raise ScenarioError(
            f"no {name} next to this file or in the scenario search path; available "
            f"scenarios: {avail}"
        )
    raise ScenarioError(f"no such file ({_show_path(candidates[0])})")


def describe_scenarios() -> list[tuple[str, str, Path]]:
    """``(name, description, path)`` of every available scenario (descriptions inherited
    through ``extends``; a file that does not load is described by its error)."""
    out = []
    for name in available_scenarios():
        try:
            path = find_scenario(name)
            raw, _ = _load_tree(path, ())
            desc = str(raw.get("description", ""))
        except ScenarioError as e:
            desc = f"(does not load: {e})"
        out.append((name, desc, path))
    return out


def _in_search_path(p: Path) -> bool:
    """Whether ``p`` lies in a folder of the scenario search path (a published scenario,
    whose values messages may quote)."""
    real = p.resolve()
    return any(real.is_relative_to(d.resolve()) for d in scenario_dirs())


def _show_path(p: Path) -> str:
    """A path as short as possible for messages: relative to the cwd when under it."""
    try:
        return str(Path(p).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


# --------------------------------------------------------------------------- raw TOML


def _read_toml(path: Path, named: bool = True) -> dict[str, Any]:
    """The TOML document of ``path``: UTF-8 text (TOML's encoding) with at least one key.
    A file the user did not name (``named=False``: an ``extends`` parent) is never quoted."""
    why = file_problem(path, None, "a scenario file")
    if why is not None:
        raise ScenarioError(f"{_show_path(path)}: {why}")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ScenarioError(
            f"{_show_path(path)}: {path.stat().st_size} bytes: not a scenario file "
            f"(at most {MAX_FILE_BYTES} bytes)"
        )
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{_show_path(path)}: cannot read: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        byte = f"byte 0x{data[e.start]:02x} " if named else ""
        raise ScenarioError(
            f"{_show_path(path)}: not UTF-8 text ({byte}at line {line}): "
            "a TOML scenario file must be UTF-8"
        ) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{_show_path(path)}: TOML syntax error: {e}") from None
    except RecursionError:
        doc = None
    if doc is None or _depth(doc) > MAX_DEPTH:
        raise ScenarioError(
            f"{_show_path(path)}: arrays or tables nested more than {MAX_DEPTH} deep: "
            "not a scenario file"
        )
    if not doc:
        raise ScenarioError(
            f"{_show_path(path)}: empty scenario file (no keys); for the defaults write "
            '`extends = "paper"` or at least a `name`'
        )
    return doc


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
    named = not chain  # the file the user named; its ancestors are never quoted
    raw = _read_toml(path, named)
    parent_ref = raw.pop("extends", None)
    raw.pop("sweep", None)  # a study's [sweep] table (uuvnet.app.batch.sweep), not a scenario key
    own_name = raw.get("name")
    merged: dict[str, Any] = {}
    origin: dict[str, Path] = {}
    if parent_ref is not None:
        shown = f" = {literal(parent_ref)}" if named else ""
        if not isinstance(parent_ref, str):
            raise ScenarioError(
                f"{_show_path(path)}: extends{shown}: expected a string "
                "(a scenario name or a path relative to this file)"
            )
        try:
            parent = _find_parent(parent_ref, path)
        except ScenarioError as e:
            raise ScenarioError(f"{_show_path(path)}: extends{shown}: {e}") from None
        merged, origin = _load_tree(parent, (*chain, path))
        merged = _rebase_meshes(merged, parent.parent, path.parent)
    merged = _deep_merge(merged, raw)
    origin.update(dict.fromkeys(_leaf_keys(raw), path))
    if own_name is None:
        merged["name"] = path.stem
    return merged, origin


# --------------------------------------------------------------------------- overrides


def _parse_value(value: Any, key: str = "value") -> Any:
    """A string is read as a TOML literal when it parses, else kept as the bare string
    (``key`` names it in the error about a value nested too deeply)."""
    if not isinstance(value, str):
        return value
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return value
    except RecursionError:
        parsed = None
    if parsed is None or _depth(parsed) > MAX_DEPTH:
        raise ScenarioError(
            f"{OVERRIDE_SOURCE} {key}: arrays or tables nested more than {MAX_DEPTH} deep"
        )
    return parsed


def _depth(value: Any) -> int:
    """How deeply arrays and tables nest in ``value`` (0 for a scalar), without recursion."""
    deepest = 0
    stack = [(value, 0)]
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def parse_set_options(items: typing.Iterable[str]) -> dict[str, Any]:
    """``["fleet.n_uuvs=10", ...]`` -> ``{"fleet.n_uuvs": "10", ...}`` (values parsed later
    by :func:`load_scenario`). Raises ScenarioError on an item without ``=``, and on a key
    given twice (which value was meant cannot be known; the last must not win silently)."""
    out: dict[str, Any] = {}
    given: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(
                f"{OVERRIDE_SOURCE} {item!r}: expected KEY=VALUE with a dotted key, "
                "e.g. fleet.n_uuvs=10"
            )
        key = key.strip()
        if key in given:
            raise ScenarioError(
                f"{OVERRIDE_SOURCE} {key}: given twice ({given[key]!r} and {item!r}); give it once"
            )
        given[key] = item
        out[key] = value.strip()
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
        value = _parse_value(value, key)
        current = _child(node, parts[-1])
        if isinstance(value, dict) and isinstance(current, dict):
            value = _deep_merge(current, value)  # a table sets its keys, like `extends`
        _set_child(node, parts[-1], value, key, file)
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


# --------------------------------------------------------------------------- loading


def load_scenario_with_path(
    name_or_path: str | Path,
    overrides: dict[str, Any] | None = None,
    allow_import: bool = False,
) -> tuple[Scenario, Path]:
    """Load and validate a scenario; also return its file (mesh paths are relative to
    ``path.parent``). ``allow_import``: honour channel import paths (they run code)."""
    path = find_scenario(name_or_path)
    raw, origin_paths = _load_tree(path, ())
    shown = _show_path(path)
    origin = {k: _show_path(p) for k, p in origin_paths.items()}
    quotable = frozenset(_show_path(p) for p in set(origin_paths.values()) if _in_search_path(p))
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
        raise ScenarioError(format_validation(e, raw, origin, shown, quotable)) from None
    _check_meshes(scenario, path.parent, origin.get("obstacles.meshes", shown))
    try:  # the channel's models by name or import path, before any work starts
        with import_permission(allow_import):
            check_channel(scenario.channel)
    except ModelError as e:
        why = format_key_error(e.key, e.value, e.why, origin, shown, quotable)
        raise ScenarioError(why) from None
    return scenario, path


def _check_meshes(scenario: Scenario, base_dir: Path, where: str) -> None:
    """Load every mesh obstacle once now, so that a missing or unreadable mesh file is
    reported with its key before any work starts (not as a failure of every run)."""
    from uuvnet.physics.obstacles import load_mesh, mesh_file_problem

    for i, m in enumerate(scenario.obstacles.meshes):
        p = base_dir / m.path
        key = f"obstacles.meshes[{i}].path = {literal(m.path)}"
        why = mesh_file_problem(p)  # the kind of file, before it is opened
        if why is not None:
            raise ScenarioError(f"{where}: {key}: {why} ({_show_path(p)})")
        try:
            load_mesh(p, m.scale, m.translate_m)
        except ValueError as e:
            raise ScenarioError(f"{where}: {key}: {e}") from None


#: Where Mackenzie's (1981) sound-speed equation was fitted: temperature (°C), salinity
#: (ppt), depth (m). Outside it the equation still gives a number, of unknown accuracy.
MACKENZIE_VALIDITY = {
    "temperature_c": (2.0, 30.0),
    "salinity_ppt": (25.0, 40.0),
    "depth_m": (0.0, 8000.0),
}


def scenario_warnings(scenario: Scenario) -> list[str]:
    """Values that are allowed but probably not meant: one line each, for stderr."""
    out = []
    ch = scenario.channel
    if ch.temperature_c is not None:  # the sound speed comes from Mackenzie's equation
        for key, (lo, hi) in MACKENZIE_VALIDITY.items():
            v = getattr(ch, key)
            if not lo <= v <= hi:
                out.append(
                    f"channel.{key} = {v:g} is outside the range of Mackenzie's sound-speed "
                    f"equation ({lo:g} to {hi:g}); the sound speed is an extrapolation"
                )
    return out


def load_scenario(
    name_or_path: str | Path, overrides: dict[str, Any] | None = None, allow_import: bool = False
) -> Scenario:
    """Load a scenario by name (``"paper"``) or path, merge ``extends``, apply dotted
    ``overrides`` and validate (``allow_import``: honour channel import paths). Raises
    :class:`ScenarioError`."""
    return load_scenario_with_path(name_or_path, overrides, allow_import)[0]


def scenario_hash(scenario: Scenario) -> str:
    """16 hex digits of the sha256 of the resolved config's JSON, without ``name``,
    ``description`` and ``run.seed`` (same physics, same hash). The same value as
    :func:`uuvnet.core.config.config_hash`, which run results carry."""
    return config_hash(scenario)
