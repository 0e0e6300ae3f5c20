"""Generate the key reference of ``docs/scenarios.md`` from ``uuvnet/core/config.py``.

    .venv/bin/python tools/gen_config_docs.py          # rewrite the generated part
    .venv/bin/python tools/gen_config_docs.py --check  # exit 1 if the docs are stale

The tables between the ``BEGIN``/``END`` markers of ``docs/scenarios.md`` are produced
from the pydantic models (type, default, allowed range from the field constraints);
a field's text is its ``Field(description=...)`` or, when it has none, the entry of
:data:`DESCRIPTIONS` below. A config field with neither is an error, so a new field
cannot go undocumented.
"""

from __future__ import annotations

import math
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal

import annotated_types
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from uuvnet.core.config import Scenario

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenarios.md"
BEGIN = "<!-- BEGIN GENERATED CONFIG REFERENCE (tools/gen_config_docs.py) -->"
END = "<!-- END GENERATED CONFIG REFERENCE -->"

#: Text of the fields that have no ``Field(description=...)`` in config.py.
DESCRIPTIONS: dict[str, str] = {
    "name": "scenario name (default: the file name without .toml)",
    "description": "one line shown by `uuvnet scenarios`",
    "workspace.size_m": "box [0, x] x [0, y] x [0, z] in m, NED frame (model §1)",
    "obstacles.n_spheres": "random static spheres, centres uniform in the box (model §1)",
    "obstacles.radius_min_m": "sphere radius drawn uniformly in [radius_min_m, radius_max_m]",
    "obstacles.radius_max_m": "upper bound of the sphere radius (>= radius_min_m)",
    "obstacles.meshes": "static triangle-mesh obstacles, `[[obstacles.meshes]]` tables",
    "obstacles.moving_spheres": (
        "moving spheres, `[[obstacles.moving_spheres]]`: at constant velocity, or aimed "
        "after deployment (dynamic scenarios)"
    ),
    "obstacles.meshes.scale": "uniform scale applied to the mesh (before translate_m)",
    "obstacles.meshes.translate_m": "translation applied after scaling, m",
    "obstacles.moving_spheres.center_m": "centre at t = 0, m",
    "obstacles.moving_spheres.radius_m": "radius, m",
    "obstacles.moving_spheres.velocity_m_s": "constant velocity, m/s",
    "signal.profile": "`paper`: +gamma*(d-1) as eq 5 is printed; `physical`: -alpha (Thorp)",
    "signal.p0_db": "nominal emission power P0 of eq 5 (paper: 100 dB)",
    "signal.ep": "path-loss exponent Ep of eq 5 (paper: 2)",
    "signal.gamma_db_m": "gamma of eq 5, dB/m (paper: 0.05; `paper` profile only)",
    "signal.sigma_db": "standard deviation of the RSSI noise n of eq 5 (paper: 1)",
    "signal.d_min_m": "distances below this are clamped in eq 5 (model §2)",
    "signal.carrier_khz": "carrier frequency for Thorp's absorption (`physical` profile)",
    "fleet.n_uuvs": "number of UUVs N (paper: 50)",
    "fleet.deployment": "initial placement rule (model §9), see below",
    "fleet.sensor_dr_m": "body offset dr of the six intensity sensors (Figure 3)",
    "fleet.r_s_m": "sensing range r_s: P_thres = Pbar(r_s) (model §3)",
    "fleet.epsilon_m": "encounter distance epsilon: P_e = Pbar(epsilon) (model §3)",
    "fleet.neighbour_samples": "samples averaged when measuring the neighbour set",
    "fleet.attitude_drift_deg_s": "slow random attitude drift, deg/s (model §1)",
    "fleet.walk_step_min": "walk step >= walk_step_min * r_s from the previous UUV",
    "fleet.walk_step_max": "walk step <= walk_step_max * r_s (>= walk_step_min)",
    "fleet.obstacle_clearance_m": "placed UUVs at least this far from every obstacle",
    "fleet.max_rejections": "rejections in a row before the walk re-draws its anchor",
    "motion.dt_s": "time step of eq 8",
    "motion.s_max_m_s": "speed bound s_max (eq 17)",
    "motion.beta": "gain beta of eq 17",
    "motion.avoidance_margin_m": "reactive avoidance keeps UUVs this far from obstacles",
    "channel.profile": "fills the unset keys: `ideal`, `paper` (delay only), `modem`, `custom`",
    "channel.sound_speed_m_s": 'fixed sound speed of `propagation = "constant"`',
    "channel.salinity_ppt": "salinity for Mackenzie (1981)",
    "channel.depth_m": "depth of the z = 0 plane, m (Mackenzie, sound-speed profile)",
    "channel.bitrate_bps": "modem bit rate; `inf` = no serialisation delay (profile)",
    "channel.processing_s": "fixed processing delay per delivery",
    "channel.loss_probability": '`reception = "bernoulli"`: loss probability per delivery',
    "channel.collisions": "overlapping receptions at one receiver both fail (profile)",
    "channel.comm_margin_db": "heard when noise-free power > P_thres - margin (model §5)",
    "channel.max_retries": "retries of an unacknowledged message",
    "faults.schedule": "scheduled faults, `[[faults.schedule]]` tables",
    "faults.schedule.time_s": "time of the fault, s",
    "faults.schedule.kind": "`dead`: silent and still; `static_beacon`: still, keeps emitting",
    "faults.schedule.count": "number of random UUVs that break (when `uuvs` is not given)",
    "faults.schedule.uuvs": "explicit ids that break",
    "faults.schedule.include_root": "whether the random draw may pick the root",
    "faults.approach": "section 4.3.1 `discard` or 4.3.2 `waypoint` (model §8)",
    "faults.ping_interval_s": "pings between tree neighbours every this many s",
    "faults.missed_acks": "encounter requests without a reply before suspicion",
    "faults.lost_signal_s": "a tracked signal lost this long after backtracking: probe it",
    "faults.indirect_probes": "helpers asked to probe a UUV that missed a direct probe",
    "faults.suspicion_timeout_s": "suspected this long without refutation: confirmed faulty",
    "faults.power_step_db": "P0 raise per step when the tree does not span (model §8)",
    "faults.power_max_db": "highest P0 a UUV raises to",
    "faults.rebuild_hop_s": "per-hop bound of a rebuild: no hop count by then raises P0",
    "run.t_max_s": "run ends as a failure at this time (model §7)",
    "run.seed": "random seed of the run",
    "run.theorem1_margin_db": "Theorem 1 graph links at P_thres - margin (model §7)",
}

_TYPE_NAMES = {bool: "bool", int: "int", float: "float", str: "string"}


def _type_name(annotation: Any) -> str:
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _type_name(args[0])
    if origin is Literal:
        return "string"
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return " or ".join(_type_name(a) for a in inner) + (
            " (optional)" if len(inner) < len(args) else ""
        )
    if origin is tuple:
        return f"array of {len(args)} {_type_name(args[0])}"
    if origin is list:
        return f"array of {_type_name(args[0])}" if args else "array"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "table"
    return _TYPE_NAMES.get(annotation, getattr(annotation, "__name__", str(annotation)))


def _limits(metadata: list[Any]) -> list[str]:
    out = []
    for m in metadata:
        if isinstance(m, FieldInfo):
            out += _limits(m.metadata)
            continue
        for attr, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
            v = getattr(m, attr, None)
            if v is not None and isinstance(m, annotated_types.BaseMetadata):
                out.append(f"{op} {_num(v)}")
    return out


def _num(v: Any) -> str:
    if isinstance(v, float):
        if math.isinf(v):
            return "inf"
        return f"{v:g}"
    return str(v)


def _allowed(field: FieldInfo) -> str:
    annotation = field.annotation
    parts = _limits(field.metadata)
    inner = annotation
    origin, args = typing.get_origin(inner), typing.get_args(inner)
    if origin in (typing.Union, types.UnionType):
        inner = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(inner), typing.get_args(inner)
    if origin is Literal:
        parts.append(" / ".join(f"`{a}`" for a in args))
    if origin is tuple and args and typing.get_origin(args[0]) is typing.Annotated:
        parts += [f"each {x}" for x in _limits(list(typing.get_args(args[0])[1:]))]
    if origin is typing.Annotated:
        parts += _limits(list(args[1:]))
    return ", ".join(parts) or "any"


def _default(field: FieldInfo) -> str:
    if field.default is PydanticUndefined:
        return "required"
    v = field.default
    if v is None:
        return "unset"
    if isinstance(v, bool):
        return f"`{str(v).lower()}`"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, BaseModel):
        return "table"
    if isinstance(v, tuple | list):
        return "`[" + ", ".join(_num(x) for x in v) + "]`"
    return f"`{_num(v)}`"


def _describe(key: str, field: FieldInfo) -> str:
    text = field.description or DESCRIPTIONS.get(key)
    if not text:
        raise SystemExit(
            f"config field {key} has no description: add Field(description=...) in "
            f"uuvnet/core/config.py or an entry in DESCRIPTIONS of {Path(__file__).name}"
        )
    return text.replace("|", "\\|")


def _list_model(annotation: Any) -> type[BaseModel] | None:
    if typing.get_origin(annotation) is list:
        (arg,) = typing.get_args(annotation)
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def _table(model: type[BaseModel], prefix: str, header: str) -> list[str]:
    doc = " ".join((model.__doc__ or "").split())
    lines = [f"### `{header}`", ""]
    if doc:
        lines += [doc, ""]
    lines += ["| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]
    subs = []
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        sub = _list_model(field.annotation)
        if isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel):
            continue  # a section: its own table
        lines.append(
            f"| `{name}` | {_type_name(field.annotation)} | {_default(field)} | "
            f"{_allowed(field)} | {_describe(key, field)} |"
        )
        if sub is not None:
            subs.append((sub, f"{key}.", f"[[{key}]]"))
    lines.append("")
    for sub, p, h in subs:
        lines += _table(sub, p, h)
    return lines


def render() -> str:
    """The generated Markdown (without the markers)."""
    lines = [
        "Generated from `uuvnet/core/config.py` by `tools/gen_config_docs.py`; "
        "do not edit by hand.",
        "",
    ]
    lines += _table(Scenario, "", "top level")
    lines[-1:] = [
        "| `extends` | string | unset | a scenario name or a path relative to the file | "
        "parent scenario, deep-merged under this file |",
        "",
    ]
    for name, field in Scenario.model_fields.items():
        ann = field.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            lines += _table(ann, f"{name}.", f"[{name}]")
    return "\n".join(lines).rstrip() + "\n"


def updated(text: str) -> str:
    """``text`` (the docs file) with the generated part replaced."""
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{DOC}: markers {BEGIN!r} / {END!r} not found")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n\n{render()}\n{END}{tail}"


def main(argv: list[str]) -> int:
    """Rewrite docs/scenarios.md, or with ``--check`` report whether it is stale."""
    text = DOC.read_text(encoding="utf-8")
    new = updated(text)
    if "--check" in argv:
        if new != text:
            print(f"{DOC} is out of date: run .venv/bin/python tools/gen_config_docs.py")
            return 1
        return 0
    if new != text:
        DOC.write_text(new, encoding="utf-8")
        print(f"updated {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
