"""Scenario files: shipped scenarios, extends, overrides, error messages, generated docs."""

from __future__ import annotations

import importlib.util
import re
import tomllib
from pathlib import Path

import pytest
from pydantic import BaseModel

from uuvnet.app.scenarios import (
    BUILTIN_DIR,
    ScenarioError,
    available_scenarios,
    describe_scenarios,
    find_scenario,
    load_scenario,
    load_scenario_with_path,
    parse_set_options,
    scenario_hash,
)
from uuvnet.core.config import Scenario, config_hash

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ["paper", "paper-discard", "paper-waypoint", "quick", "ball", "mesh-wall"]


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def _error(*args, **kwargs) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(*args, **kwargs)
    return str(info.value)


# --------------------------------------------------------------------------- shipped


def test_every_shipped_scenario_is_available():
    assert set(SHIPPED) <= set(available_scenarios())


@pytest.mark.parametrize("name", available_scenarios())
def test_shipped_scenario_loads_and_validates(name):
    sc, path = load_scenario_with_path(name)
    assert isinstance(sc, Scenario)
    assert path == BUILTIN_DIR / f"{name}.toml"
    assert sc.name == name
    assert sc.description
    # the resolved config survives a JSON round trip through validation
    assert Scenario.model_validate(sc.model_dump()) == sc
    for mesh in sc.obstacles.meshes:
        assert (path.parent / mesh.path).is_file()


def test_paper_values_match_spec():
    sc = load_scenario("paper")
    assert sc.workspace.size_m == (200.0, 200.0, 200.0)
    assert (sc.obstacles.n_spheres, sc.obstacles.radius_min_m, sc.obstacles.radius_max_m) == (
        100,
        3.0,
        12.0,
    )
    assert (sc.signal.p0_db, sc.signal.ep, sc.signal.gamma_db_m, sc.signal.sigma_db) == (
        100.0,
        2.0,
        0.05,
        1.0,
    )
    f = sc.fleet
    assert (f.n_uuvs, f.root_id, f.deployment, f.r_s_m, f.epsilon_m) == (50, 49, "walk", 10, 1)
    assert (f.walk_step_min, f.walk_step_max, f.walk_spacing) == (0.6, 0.9, 0.5)
    assert (f.obstacle_clearance_m, f.max_rejections) == (0.5, 200)
    assert (sc.motion.dt_s, sc.motion.s_max_m_s, sc.motion.beta) == (0.3, 2.0, 10.0)
    assert sc.channel.sound_speed_m_s == 1500.0
    assert sc.faults.schedule == []


def _fields(model: type[BaseModel]) -> dict[str, type[BaseModel] | None]:
    out = {}
    for name, field in model.model_fields.items():
        ann = field.annotation
        out[name] = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return out


def test_paper_toml_writes_every_value_explicitly():
    """Every key that TOML can express (not the unset optionals) is written in paper.toml."""
    raw = tomllib.loads((BUILTIN_DIR / "paper.toml").read_text())
    missing = []
    for section, model in _fields(Scenario).items():
        if model is None:
            assert section in raw, section
            continue
        for key, field in model.model_fields.items():
            if field.default is not None and key not in raw.get(section, {}):
                missing.append(f"{section}.{key}")
    assert missing == []


def test_paper_is_the_config_defaults():
    sc = load_scenario("paper")
    assert sc == Scenario(name="paper", description=sc.description)


def test_fault_scenarios_differ_from_paper_only_in_faults():
    base = load_scenario("paper").model_dump()
    for name, kind, approach in [
        ("paper-discard", "dead", "discard"),
        ("paper-waypoint", "static_beacon", "waypoint"),
    ]:
        sc = load_scenario(name)
        d = sc.model_dump()
        changed = {k for k in d if d[k] != base[k]}
        assert changed == {"name", "description", "faults"}, name
        (event,) = sc.faults.schedule
        assert (event.time_s, event.kind, event.count, event.include_root) == (
            20.0,
            kind,
            25,
            False,
        )
        assert sc.faults.approach == approach
        assert sc.fleet.n_uuvs == 50


def test_ball_and_quick_and_mesh():
    assert load_scenario("ball").fleet.deployment == "ball"
    q = load_scenario("quick")
    assert q.fleet.n_uuvs == 12 and q.workspace.size_m == (60.0, 60.0, 60.0)
    assert q.obstacles.n_spheres == 8 and q.run.t_max_s == 600.0
    sc, path = load_scenario_with_path("mesh-wall")
    (mesh,) = sc.obstacles.meshes
    mesh_file = path.parent / mesh.path
    assert mesh_file.suffix == ".obj" and mesh_file.stat().st_size < 100_000


def test_describe_scenarios_gives_descriptions():
    described = {name: desc for name, desc, _ in describe_scenarios()}
    for name in SHIPPED:
        assert described[name] == load_scenario(name).description


# --------------------------------------------------------------------------- locating


def test_load_by_path_and_name_with_suffix(tmp_path):
    assert load_scenario(BUILTIN_DIR / "quick.toml") == load_scenario("quick")
    assert load_scenario("quick.toml") == load_scenario("quick")
    p = _write(tmp_path / "mine.toml", "[fleet]\nn_uuvs = 7\n")
    sc = load_scenario(str(p))
    assert sc.name == "mine" and sc.fleet.n_uuvs == 7


def test_env_var_adds_search_dir(tmp_path, monkeypatch):
    _write(tmp_path / "extra-one.toml", 'extends = "quick"\n[fleet]\nn_uuvs = 5\n')
    monkeypatch.setenv("UUVNET_SCENARIOS", str(tmp_path))
    assert "extra-one" in available_scenarios()
    assert "paper" in available_scenarios()
    sc = load_scenario("extra-one")
    assert sc.fleet.n_uuvs == 5 and sc.workspace.size_m == (60.0, 60.0, 60.0)
    assert find_scenario("extra-one") == (tmp_path / "extra-one.toml").resolve()


def test_unknown_scenario_lists_available():
    msg = _error("no-such-scenario")
    assert "no-such-scenario" in msg
    for name in SHIPPED:
        assert name in msg
    assert "UUVNET_SCENARIOS" in msg


# --------------------------------------------------------------------------- extends


def test_extends_deep_merges(tmp_path):
    p = _write(
        tmp_path / "child.toml",
        'extends = "paper"\ndescription = "c"\n[fleet]\nn_uuvs = 20\n[signal]\nsigma_db = 0.0\n',
    )
    sc = load_scenario(p)
    paper = load_scenario("paper")
    assert sc.name == "child"
    assert sc.fleet.n_uuvs == 20 and sc.signal.sigma_db == 0.0
    # untouched keys of the same sections come from the parent
    assert sc.fleet.deployment == paper.fleet.deployment == "walk"
    assert sc.signal.p0_db == paper.signal.p0_db
    assert sc.obstacles == paper.obstacles


def test_extends_chain_relative_path_and_arrays_replace(tmp_path):
    _write(tmp_path / "a.toml", "[fleet]\nn_uuvs = 9\n[[faults.schedule]]\ntime_s = 1.0\n")
    _write(tmp_path / "sub" / "b.toml", 'extends = "../a.toml"\n[fleet]\nr_s_m = 12.0\n')
    c = _write(
        tmp_path / "c.toml",
        'extends = "sub/b.toml"\n[[faults.schedule]]\ntime_s = 5.0\ncount = 2\n',
    )
    sc = load_scenario(c)
    assert (sc.fleet.n_uuvs, sc.fleet.r_s_m) == (9, 12.0)
    assert [(e.time_s, e.count) for e in sc.faults.schedule] == [(5.0, 2)]  # replaced


def test_extends_cycle_and_bad_parent(tmp_path):
    _write(tmp_path / "x.toml", 'extends = "y.toml"\n')
    _write(tmp_path / "y.toml", 'extends = "x.toml"\n')
    msg = _error(tmp_path / "x.toml")
    assert "cycle" in msg and "x.toml" in msg and "y.toml" in msg
    _write(tmp_path / "z.toml", 'extends = "nothing-like-this"\n')
    msg = _error(tmp_path / "z.toml")
    assert "z.toml" in msg and "extends" in msg and "paper" in msg


def test_extends_rebases_mesh_paths(tmp_path):
    child = _write(tmp_path / "deep" / "wall2.toml", 'extends = "mesh-wall"\n')
    sc, path = load_scenario_with_path(child)
    (mesh,) = sc.obstacles.meshes
    assert (path.parent / mesh.path).resolve() == (BUILTIN_DIR / "meshes" / "wall.obj").resolve()


# --------------------------------------------------------------------------- overrides


def test_overrides_parse_toml_literals():
    sc = load_scenario(
        "paper",
        {
            "fleet.n_uuvs": "10",
            "signal.sigma_db": "0.5",
            "channel.collisions": "true",
            "workspace.size_m": "[100, 120, 140]",
            "fleet.deployment": "ball",  # bare string
            "fleet.root": 3,  # non-strings are used as given
            "faults.schedule": "[{time_s = 20, kind = 'dead', count = 4}]",
        },
    )
    assert sc.fleet.n_uuvs == 10 and sc.signal.sigma_db == 0.5 and sc.channel.collisions
    assert sc.workspace.size_m == (100.0, 120.0, 140.0)
    assert sc.fleet.deployment == "ball" and sc.fleet.root_id == 3
    assert sc.faults.schedule[0].count == 4


def test_override_array_item_and_parse_set_options():
    sets = parse_set_options(["faults.schedule.0.count=3", "run.seed = 7"])
    assert sets == {"faults.schedule.0.count": "3", "run.seed": "7"}
    sc = load_scenario("paper-discard", sets)
    assert sc.faults.schedule[0].count == 3 and sc.run.seed == 7
    assert load_scenario("paper-discard").faults.schedule[0].count == 25  # no mutation
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_set_options(["fleet.n_uuvs"])


def test_a_table_override_sets_its_keys_and_keeps_the_others(tmp_path):
    """``--set channel={...}`` (or a table-valued sweep axis) merges into the file's own
    table as ``extends`` does; an array still replaces the whole array."""
    f = tmp_path / "s.toml"
    f.write_text('extends = "paper"\n[channel]\nack_timeout_s = 2.5\nmax_retries = 7\n')
    sc = load_scenario(f, {"channel": "{loss_probability = 0.1, collisions = true}"})
    assert sc.channel.loss_probability == 0.1 and sc.channel.collisions is True
    # keys the table does not name keep the file's values (not the schema defaults)
    assert (sc.channel.ack_timeout_s, sc.channel.max_retries) == (2.5, 7)
    assert sc == load_scenario(f, {"channel.loss_probability": "0.1", "channel.collisions": "true"})
    # an array replaces: one event instead of the file's schedule
    sc = load_scenario("paper-discard", {"faults.schedule": "[{time_s = 5.0, count = 2}]"})
    assert [(e.time_s, e.count) for e in sc.faults.schedule] == [(5.0, 2)]


def test_override_errors_name_the_override():
    msg = _error("paper", {"fleet.n_uuvs": "1"})
    assert msg.endswith("paper.toml (--set fleet.n_uuvs): fleet.n_uuvs = 1: must be >= 2")
    msg = _error("paper", {"fleet.n_uuvs.x": "1"})
    assert "fleet.n_uuvs" in msg and "not a table" in msg
    msg = _error("paper", {"fleet.root": "60"})
    assert "--set fleet.root" in msg and "root (60) must be < n_uuvs (50)" in msg


# --------------------------------------------------------------------------- errors


def test_range_error_names_file_key_and_limit(tmp_path):
    p = _write(tmp_path / "x.toml", "[fleet]\nn_uuvs = 1\n")
    msg = _error(p)
    assert re.fullmatch(r".*x\.toml: fleet\.n_uuvs = 1: must be >= 2", msg), msg
    p = _write(tmp_path / "y.toml", "[channel]\nloss_probability = 1.5\n")
    assert "y.toml: channel.loss_probability = 1.5: must be <= 1" in _error(p)
    p = _write(tmp_path / "z.toml", "[motion]\ndt_s = 0\n")
    assert "z.toml: motion.dt_s = 0: must be > 0" in _error(p)


def test_unknown_key_suggests_and_lists_allowed(tmp_path):
    p = _write(tmp_path / "x.toml", "[fleet]\nn_uuv = 10\n")
    msg = _error(p)
    assert "x.toml: fleet.n_uuv = 10: unknown key" in msg
    assert "did you mean 'n_uuvs'?" in msg
    for key in ("n_uuvs", "root", "deployment", "walk_step_min", "max_deploy_attempts"):
        assert key in msg
    p = _write(tmp_path / "y.toml", "[fleeet]\nn_uuvs = 10\n")
    msg = _error(p)
    assert "fleeet" in msg and "did you mean 'fleet'?" in msg and "workspace" in msg


def test_wrong_type_says_expected_type(tmp_path):
    p = _write(tmp_path / "x.toml", '[signal]\nep = "two"\n[fleet]\ndeployment = "grid"\n')
    msg = _error(p)
    assert 'x.toml: signal.ep = "two": expected a number' in msg
    assert "x.toml: fleet.deployment = \"grid\": must be 'walk' or 'ball'" in msg
    p = _write(tmp_path / "y.toml", "[workspace]\nsize_m = [1.0, 2.0]\n")
    assert "workspace.size_m = [1.0, 2.0]" in (m := _error(p)) and "array of 3 numbers" in m
    p = _write(tmp_path / "z.toml", "signal = 3\n")
    assert "z.toml: signal = 3: expected a table [signal]" in _error(p)
    p = _write(tmp_path / "w.toml", "[fleet]\nn_uuvs = 2.5\n")
    assert "fleet.n_uuvs = 2.5: expected an integer" in _error(p)


def test_every_error_is_reported(tmp_path):
    p = _write(
        tmp_path / "x.toml",
        "[fleet]\nn_uuvs = 1\nmax_rejections = 0\n[run]\nt_max = 5\n"
        "[[faults.schedule]]\ntime_s = -1\ncout = 2\n",
    )
    lines = _error(p).splitlines()
    assert len(lines) == 5
    text = "\n".join(lines)
    assert "fleet.n_uuvs = 1: must be >= 2" in text
    assert "fleet.max_rejections = 0: must be >= 1" in text
    assert "run.t_max = 5: unknown key (did you mean 't_max_s'?)" in text
    assert "faults.schedule[0].time_s = -1: must be >= 0" in text
    assert "faults.schedule[0].cout = 2: unknown key (did you mean 'count'?)" in text
    assert all(line.startswith(str(p.name)) or "x.toml" in line for line in lines)


def test_error_in_parent_names_the_parent(tmp_path):
    _write(tmp_path / "parent.toml", "[fleet]\nwalk_step_min = 1.5\n")
    child = _write(tmp_path / "child.toml", 'extends = "parent.toml"\n[fleet]\nn_uuvs = 4\n')
    msg = _error(child)
    assert "parent.toml: fleet.walk_step_min: must be <= 1" in msg
    assert "1.5" not in msg  # a file the user did not name is never quoted


def test_a_parent_in_the_search_path_is_quoted(tmp_path, monkeypatch):
    """A published scenario (in $UUVNET_SCENARIOS) is quoted like the named file; the
    same parent outside the search path is not (the test below)."""
    other = tmp_path / "published"
    _write(other / "base.toml", "[fleet]\nwalk_step_min = 1.375\n")
    child = _write(tmp_path / "child.toml", 'extends = "published/base.toml"\n')
    assert "1.375" not in _error(child)
    monkeypatch.setenv("UUVNET_SCENARIOS", str(other))
    assert "base.toml: fleet.walk_step_min = 1.375: must be <= 1" in _error(child)


def test_a_parent_file_is_never_quoted(tmp_path):
    """``extends`` reaching another TOML file: its keys and file are named, its values
    (strings, numbers, rules quoting them) never are; the named file's values are."""
    other = tmp_path / "elsewhere"
    _write(other / "secret.toml", 'api_token = "hunter2"\n[channel]\nmac = "s3cr3t"\n'
           "[fleet]\nn_uuvs = 4\nroot = 918273\n")  # fmt: skip
    child = _write(tmp_path / "child.toml", 'extends = "elsewhere/secret.toml"\n')
    msg = _error(child)
    assert "secret.toml: api_token: unknown key" in msg
    assert "fleet.root" in msg or "fleet" in msg
    for value in ("hunter2", "918273"):
        assert value not in msg, msg
    _write(other / "secret.toml", '[channel]\nmac = "s3cr3t"\n')
    msg = _error(child)
    assert "secret.toml: channel.mac: unknown mac model" in msg and "s3cr3t" not in msg
    # negative control: the same values in the file the user names are quoted
    own = _write(tmp_path / "own.toml", 'api_token = "hunter2"\n')
    assert 'api_token = "hunter2"' in _error(own)


def test_model_level_errors(tmp_path):
    p = _write(tmp_path / "x.toml", "[obstacles]\nradius_min_m = 5.0\nradius_max_m = 4.0\n")
    msg = _error(p)
    assert "x.toml: obstacles: radius_max_m (4.0) must be >= radius_min_m (5.0)" in msg


def test_toml_syntax_error_gives_the_line(tmp_path):
    p = _write(tmp_path / "x.toml", "[fleet]\nn_uuvs = = 3\n")
    msg = _error(p)
    assert "x.toml" in msg and "TOML syntax error" in msg and "line 2" in msg


def test_missing_required_key(tmp_path):
    p = _write(tmp_path / "x.toml", "[[obstacles.meshes]]\nscale = 2.0\n")
    assert "x.toml: obstacles.meshes[0].path: required key is missing" in _error(p)


# --------------------------------------------------------------------------- hash


def test_scenario_hash():
    a, b = load_scenario("paper"), load_scenario("paper")
    h = scenario_hash(a)
    assert re.fullmatch(r"[0-9a-f]{16}", h)
    assert h == scenario_hash(b)
    assert h != scenario_hash(load_scenario("paper", {"fleet.n_uuvs": 10}))
    assert h != scenario_hash(load_scenario("paper-discard"))
    # the hash is of the resolved config, not of the file text; names do not count
    assert scenario_hash(Scenario(name="paper", description=a.description)) == h
    assert scenario_hash(load_scenario("paper", {"name": "other", "description": "x"})) == h
    assert h == config_hash(a)  # the value run results carry


# --------------------------------------------------------------------------- docs


def _generator():
    spec = importlib.util.spec_from_file_location(
        "gen_config_docs", ROOT / "tools/gen_config_docs.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_docs_config_reference_is_up_to_date():
    gen = _generator()
    text = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert gen.updated(text) == text, "run .venv/bin/python tools/gen_config_docs.py"


def test_docs_cover_every_config_key():
    rendered = _generator().render()
    for section, model in _fields(Scenario).items():
        if model is None:
            assert f"| `{section}` |" in rendered
            continue
        assert f"### `[{section}]`" in rendered
        for key in model.model_fields:
            assert f"| `{key}` |" in rendered, f"{section}.{key}"


def test_sphere_cap_admits_the_bench_scale_and_refuses_above_it():
    """The bench's scale rule at 10,000 UUVs asks 282,843 spheres (100,000 UUVs: about
    8.9 million); both are accepted, one more than the cap is a one-line range error."""
    import math

    from uuvnet.core.config import MAX_SPHERES

    side = 200.0 * math.sqrt(10_000 / 50)
    asked = round(side**3 / 80_000)
    assert asked == 282_843
    sc = load_scenario("paper", {"obstacles.n_spheres": str(asked)})
    assert sc.obstacles.n_spheres == asked
    big = load_scenario("paper", {"obstacles.n_spheres": str(8_944_272)})
    assert big.obstacles.n_spheres <= MAX_SPHERES
    msg = _error("paper", {"obstacles.n_spheres": str(MAX_SPHERES + 1)})
    assert "\n" not in msg
    assert msg.endswith(
        f"(--set obstacles.n_spheres): obstacles.n_spheres = {MAX_SPHERES + 1}: "
        f"must be <= {MAX_SPHERES}"
    ), msg
    # negative control: the old cap refused the 10,000-UUV scale rule
    assert asked > 100_000


def test_the_tick_limit_names_the_key_the_user_set(tmp_path):
    """The tick bound depends on two keys; the error names the file and key that departs
    from its default (found by hypothesis: a tiny dt in a child file was blamed on the
    parent's t_max)."""
    small = tmp_path / "small_dt.toml"
    small.write_text('extends = "quick"\n[motion]\ndt_s = 1e-9\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario(small)
    assert str(e.value).startswith(f"{small}: motion.dt_s = 1e-09: ")
    long = tmp_path / "long.toml"
    long.write_text('extends = "quick"\n[run]\nt_max_s = 1e12\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario(long)
    assert "long.toml: run.t_max_s = " in str(e.value) and "ticks, at most" in str(e.value)


@pytest.mark.parametrize("command", ["run", "show", "mc"])
def test_a_set_key_given_twice_is_refused_by_every_command(command):
    """``--set a=1 --set a=2``: which was meant cannot be known, so no command lets the
    last one win silently (one line, exit 2, before any work). Negative control: two
    different keys are taken."""
    from click.testing import CliRunner

    from uuvnet.app.cli.main import main

    extra = ["--runs", "1", "--no-progress", "-o", "never.jsonl"] if command == "mc" else []
    res = CliRunner().invoke(
        main, [command, "quick", "--set", "run.seed=1", "--set", "run.seed=2", *extra]
    )
    assert res.exit_code == 2 and res.output.count("\n") == 1, res.output
    assert "run.seed: given twice" in res.output and "Traceback" not in res.output
    assert parse_set_options(["run.seed=1", "fleet.n_uuvs=6"]) == {
        "run.seed": "1",
        "fleet.n_uuvs": "6",
    }
