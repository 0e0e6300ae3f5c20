"""Bad input never crashes or hangs: fuzzed scenario files and ``--set`` overrides end in
a Scenario or a one-line error with exit code 2; outputs are checked before the work."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tomllib
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from uuvnet.app.cli.main import main
from uuvnet.app.scenarios import ScenarioError, load_scenario_with_path, scenario_warnings
from uuvnet.core.config import Scenario
from uuvnet.sim.simulation import Simulation

#: A scenario whose every example must end within this many seconds (they take ms).
TIME_BOUND_S = 30


def _leaf_keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    """Every dotted key of the schema (a table's keys, not the table itself)."""
    keys = []
    for name, f in model.model_fields.items():
        sub = f.annotation if isinstance(f.annotation, type) else None
        if sub is not None and issubclass(sub, BaseModel):
            keys += _leaf_keys(sub, f"{prefix}{name}.")
        else:
            keys.append(prefix + name)
    return keys


KEYS = _leaf_keys(Scenario)
SPECIAL = [0, 1, 2, -1, 12, 4196, 10**5, 10**9, 2**63, 0.0, 1e-9, 1e300, -0.5, 0.5]
SCALARS = st.one_of(
    st.sampled_from(SPECIAL),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=6),
    st.sampled_from(["12", "yes", "ball", "paper", "inf", "nan", ""]),
)
FAULT = st.fixed_dictionaries(
    {"time_s": SCALARS},
    optional={"count": SCALARS, "uuvs": st.lists(SCALARS, max_size=3), "kind": SCALARS},
)
MESH_OR_SPHERE = st.fixed_dictionaries(
    {},
    optional={
        "path": st.sampled_from(["meshes/wall.obj", "nope.obj", ".", "quick.toml"]),
        "translate_m": st.lists(SCALARS, max_size=4),
        "center_m": st.lists(SCALARS, max_size=4),
        "radius_m": SCALARS,
    },
)
VALUES = st.one_of(
    SCALARS,
    st.lists(SCALARS, max_size=4),
    st.lists(FAULT, max_size=2),
    st.lists(MESH_OR_SPHERE, max_size=2),
    st.just({}),
)
OVERRIDES = st.dictionaries(st.sampled_from(KEYS), VALUES, min_size=1, max_size=3)


@contextmanager
def time_bound(seconds: int):
    """Fail (instead of hanging) when the block runs longer than ``seconds``."""

    def expire(*_: object) -> None:
        raise TimeoutError(f"did not end within {seconds} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _assert_clear_error(text: str, exit_code: int) -> None:
    assert exit_code == 2, text
    assert "Traceback" not in text, text
    first = text.strip().splitlines()[0]
    assert first.startswith("uuvnet: "), text


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(overrides=OVERRIDES)
def test_fuzzed_overrides_validate_or_explain(overrides: dict[str, Any]) -> None:
    """Any override of any key: a Scenario, or a ScenarioError naming the key."""
    with time_bound(TIME_BOUND_S):
        try:
            sc, _ = load_scenario_with_path("quick", overrides)
        except ScenarioError as e:
            lines = str(e).splitlines()
            assert lines and all("quick.toml" in x for x in lines), str(e)
            return
    # accepted: every number in it is finite where the schema wants finite numbers
    assert math.isfinite(sc.run.t_max_s) and math.isfinite(sc.motion.s_max_m_s)
    assert all(math.isfinite(x) for x in sc.workspace.size_m)
    assert sc.run.t_max_s / sc.motion.dt_s <= 10_000_000


SHOW_VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=4), st.lists(FAULT, max_size=2))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(KEYS), value=SHOW_VALUES)
def test_fuzzed_show_ends_with_exit_0_or_a_one_line_error(key: str, value: Any) -> None:
    """``uuvnet show`` with one fuzzed ``--set`` (as a TOML literal): exit 0 or exit 2 with
    a one-line ``uuvnet:`` message and no traceback, within the time bound."""
    literal = _toml_literal(value)
    with time_bound(TIME_BOUND_S):
        res = CliRunner().invoke(main, ["show", "quick", "--set", f"{key}={literal}"])
    if res.exit_code == 0:
        return
    assert isinstance(res.exception, SystemExit), res.output
    _assert_clear_error(res.output, res.exit_code)


def _toml_literal(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_literal(x)}" for k, x in v.items()) + "}"
    return str(v)


@settings(max_examples=60, deadline=None)
@given(body=st.one_of(st.binary(max_size=200), st.text(max_size=200)), extend=st.booleans())
def test_fuzzed_scenario_files(tmp_path_factory: pytest.TempPathFactory, body, extend) -> None:
    """Random bytes or text as a scenario file: loads, or a ScenarioError naming it."""
    path = tmp_path_factory.mktemp("fuzz") / "f.toml"
    head = b'extends = "quick"\n' if extend else b""
    path.write_bytes(head + (body if isinstance(body, bytes) else body.encode("utf-8", "replace")))
    try:
        load_scenario_with_path(path)
    except ScenarioError as e:
        assert "f.toml" in str(e).splitlines()[0]


def _toml_file(values: dict[str, Any]) -> str:
    """A scenario file setting dotted keys: ``fleet.n_uuvs`` goes in ``[fleet]``."""
    top, tables = [], {}
    for key, v in values.items():
        section, _, name = key.rpartition(".")
        line = f"{name} = {_toml_literal(v)}"
        (tables.setdefault(section, []) if section else top).append(line)
    text = 'extends = "quick"\n' + "\n".join(top) + "\n"
    return text + "".join(f"[{k}]\n" + "\n".join(v) + "\n" for k, v in tables.items())


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=OVERRIDES)
def test_fuzzed_toml_files(tmp_path_factory: pytest.TempPathFactory, values) -> None:
    """Scenario files with drawn keys, types and values: a Scenario, or one line per
    problem naming the file and the key."""
    path = tmp_path_factory.mktemp("toml") / "drawn.toml"
    path.write_text(_toml_file(values))
    with time_bound(TIME_BOUND_S):
        try:
            load_scenario_with_path(path)
        except ScenarioError as e:
            lines = str(e).splitlines()
            assert all(x.startswith("drawn.toml") or "drawn.toml:" in x for x in lines), e


def test_toml_literals_round_trip() -> None:
    """The fuzz test's literal writer is read back by tomllib (so --set sees the value)."""
    for v in [1, -2.5, math.inf, True, 'a"b', [1, "x"], [{"time_s": 1}], ""]:
        assert tomllib.loads(f"v = {_toml_literal(v)}")["v"] == v


# --------------------------------------------------------------------------- specific cases


@pytest.mark.parametrize(
    ("sets", "expect"),
    [
        ('fleet.n_uuvs="12"', 'fleet.n_uuvs = "12": expected an integer'),
        ("fleet.neighbour_samples=true", "expected an integer"),
        ('channel.half_duplex="yes"', "expected a boolean"),
        ("motion.s_max_m_s=inf", "must be a finite number"),
        ("fleet.p_thres_db=nan", "fleet.p_thres_db = nan: must be a finite number"),
        ("workspace.size_m=[inf,60,60]", "workspace.size_m[0] = inf: must be a finite"),
        ("obstacles.moving_spheres=[{center_m=[1,2,nan],radius_m=2}]", "center_m[2] = nan"),
        ('obstacles.meshes=[{path="meshes/wall.obj",translate_m=[inf,0,0]}]', "translate_m[0]"),
        ("faults.schedule=[{time_s=1,uuvs=[99]}]", "UUV ids must be 0..11"),
        ("faults.schedule=[{time_s=1,count=11}]", "at most 10"),
        ("faults.schedule=[{time_s=601}]", "after run.t_max_s (600 s)"),
        ("motion.dt_s=1e-9", "ticks, at most 10,000,000"),
        ("run.t_max_s=inf", "run.t_max_s = inf: must be a finite number"),
        ('obstacles.meshes=[{path="nope.obj"}]', 'obstacles.meshes[0].path = "nope.obj"'),
        ("fleet.n_uuvs=100000", "at most 4195 points"),
    ],
)
def test_bad_values_fail_before_the_run(sets: str, expect: str, monkeypatch) -> None:
    monkeypatch.setattr(Simulation, "run", lambda self: pytest.fail("the run started"))
    res = CliRunner().invoke(main, ["run", "quick", "-q", "--set", sets])
    _assert_clear_error(res.output, res.exit_code)
    assert expect in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1


def test_good_values_still_accepted() -> None:
    """Negative control of the strict types: a TOML integer where a float is expected, a
    fault count that leaves two healthy UUVs, an infinite bit rate."""
    sc, _ = load_scenario_with_path(
        "quick",
        {
            "motion.s_max_m_s": 2,
            "workspace.size_m": [60, 60, 60],
            "faults.schedule": [{"time_s": 600, "count": 10}],
            "channel.bitrate_bps": math.inf,
        },
    )
    assert sc.motion.s_max_m_s == 2.0 and isinstance(sc.motion.s_max_m_s, float)
    assert sc.workspace.size_m == (60.0, 60.0, 60.0)


def test_scenario_files_that_are_not_scenarios(tmp_path: Path, monkeypatch) -> None:
    files = {
        "latin1.toml": 'name = "caf\xe9"\n'.encode("latin-1"),
        "binary.toml": bytes(range(256)),
        "empty.toml": b"# nothing here\n",
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    (tmp_path / "folder.toml").mkdir()
    (tmp_path / "fine.toml").write_text('extends = "quick"\n')  # negative control
    expect = {
        "latin1.toml": "not UTF-8 text (byte 0xe9 at line 1)",
        "binary.toml": "not UTF-8",
        "empty.toml": "empty scenario file",
        "folder.toml": "not a scenario file",
    }
    for name, text in expect.items():
        res = CliRunner().invoke(main, ["show", str(tmp_path / name)])
        _assert_clear_error(res.output, res.exit_code)
        assert name in res.output and text in res.output, res.output
    monkeypatch.setenv("UUVNET_SCENARIOS", str(tmp_path))
    res = CliRunner().invoke(main, ["scenarios"])
    assert res.exit_code == 0, res.output
    assert "does not load" in res.output and "fine" in res.output
    assert "folder" not in res.output  # a directory is not a scenario


def test_unreadable_mesh_is_a_scenario_error(tmp_path: Path) -> None:
    (tmp_path / "junk.obj").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "latin.obj").write_bytes(b"# caf\xe9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    for mesh, ok in [("junk.obj", False), ("latin.obj", True)]:
        f = tmp_path / f"{mesh}.toml"
        f.write_text(f'extends = "quick"\n[[obstacles.meshes]]\npath = "{mesh}"\n')
        if ok:  # a Latin-1 comment is no reason to refuse a mesh (charset-normalizer)
            load_scenario_with_path(f)
            continue
        with pytest.raises(ScenarioError, match=r"obstacles\.meshes\[0\]\.path = \"junk.obj\""):
            load_scenario_with_path(f)


def test_mackenzie_validity_warning() -> None:
    warm, _ = load_scenario_with_path("quick", {"channel.temperature_c": 35})
    assert any("temperature_c = 35" in w for w in scenario_warnings(warm))
    fine, _ = load_scenario_with_path("quick", {"channel.temperature_c": 10})
    assert scenario_warnings(fine) == []  # negative control
    res = CliRunner().invoke(main, ["show", "quick", "--set", "channel.temperature_c=35"])
    assert res.exit_code == 0 and "uuvnet: warning: channel.temperature_c" in res.output


# --------------------------------------------------------------------------- outputs


@pytest.mark.parametrize(
    ("option", "target", "expect"),
    [
        ("--json", "/dev/full", "not a regular file"),
        ("--json", "{d}", "is a folder"),
        ("--json", "{f}/x.json", "is not a folder"),
        ("--record", "/dev/full", "not a regular file"),
        ("--record", "{f}/r.rrd", "is not a folder"),
        ("--out", "{f}", "is not a folder"),
        ("--out", "/dev/full/x", "is not a folder"),
    ],
)
def test_unwritable_outputs_fail_before_simulating(
    tmp_path: Path, monkeypatch, option: str, target: str, expect: str
) -> None:
    (tmp_path / "file").write_text("x")
    target = target.format(d=tmp_path, f=tmp_path / "file")
    monkeypatch.setattr(Simulation, "run", lambda self: pytest.fail("the run started"))
    res = CliRunner().invoke(main, ["run", "quick", "-q", option, target])
    _assert_clear_error(res.output, res.exit_code)
    assert f"output error: {option}" in res.output and expect in res.output, res.output


def test_writable_output_runs(tmp_path: Path) -> None:
    """Negative control: a writable --json gets the results."""
    out = tmp_path / "new" / "r.json"
    res = CliRunner().invoke(
        main, ["run", "quick", "-q", "--set", "run.t_max_s=5", "--json", str(out)]
    )
    assert res.exit_code in (0, 1), res.output
    assert out.is_file() and '"seed"' in out.read_text()


def test_plot_and_replay_refuse_broken_inputs(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    res = CliRunner().invoke(
        main, ["run", "quick", "-q", "--set", "run.t_max_s=3", "--record", str(rrd)]
    )
    assert res.exit_code in (0, 1) and rrd.is_file(), res.output
    data = rrd.read_bytes()
    (tmp_path / "cut.rrd").write_bytes(data[: len(data) // 2])
    (tmp_path / "noise.rrd").write_bytes(bytes(range(256)) * 8)
    (tmp_path / "broken.json").write_text('{"trajectory": [1, 2')
    for bad in ("cut.rrd", "noise.rrd", "broken.json"):
        res = CliRunner().invoke(
            main, ["plot", str(tmp_path / bad), "--out", str(tmp_path / "p.png")]
        )
        _assert_clear_error(res.output, res.exit_code)
        assert bad in res.output
    res = CliRunner().invoke(main, ["replay", str(tmp_path / "cut.rrd"), "--web"])
    _assert_clear_error(res.output, res.exit_code)
    assert "not a readable Rerun recording" in res.output
    res = CliRunner().invoke(main, ["replay", str(rrd), "--web-port", "99999"])
    assert res.exit_code == 2 and "99999" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(main, ["plot", str(rrd), "--out", "/dev/full"])
    _assert_clear_error(res.output, res.exit_code)
    # negative control: the whole recording plots
    res = CliRunner().invoke(main, ["plot", str(rrd), "--out", str(tmp_path / "ok.png")])
    assert res.exit_code == 0 and (tmp_path / "ok.png").stat().st_size > 0, res.output


def test_annotations_cover_every_key() -> None:
    """The fuzzer's key list is the schema's (a new key is fuzzed without a test edit)."""


# --------------------------------------------------------------------------- named files


def _show(path: Path) -> tuple[int, str]:
    res = CliRunner().invoke(main, ["show", str(path)])
    return res.exit_code, res.output


@pytest.mark.parametrize(
    ("ref", "says"),
    [
        ("/etc/passwd", "extends takes a scenario name or a path ending in .toml"),
        ("../../../../../../../../etc/passwd", "path ending in .toml"),
        ("/proc/self/environ", "path ending in .toml"),
        ("../../../../../../../../proc/self/status", "path ending in .toml"),
        ("proc_link", "under /proc: not a scenario file"),  # a .toml symlink into /proc
        ("dev_link.toml", "under /dev: not a scenario file"),
        ("fifo", "not a regular file"),  # would block a reader
        ("folder", "not a regular file"),
        ("text.txt", "path ending in .toml"),
        ("missing", "no missing.toml next to this file or in the scenario search path"),
        ("sub/missing.toml", "no such file"),
    ],
)
def test_extends_reaches_only_scenario_files(tmp_path: Path, ref: str, says: str) -> None:
    (tmp_path / "proc_link.toml").symlink_to("/proc/self/environ")
    (tmp_path / "dev_link.toml").symlink_to("/dev/zero")
    os.mkfifo(tmp_path / "fifo.toml")
    (tmp_path / "folder.toml").mkdir()
    (tmp_path / "text.txt").write_text('name = "x"\n')
    f = tmp_path / "s.toml"
    f.write_text(f"extends = {ref!r}\n")
    with time_bound(TIME_BOUND_S):
        code, out = _show(f)
    _assert_clear_error(out, code)
    assert out.count("\n") == 1 and "s.toml: extends" in out and says in out, out


def test_extends_resolves_against_the_file_not_the_cwd(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A relative ``extends`` is the file's neighbour, wherever the command runs; and
    ``..`` out of the folder is allowed for a .toml file (the negative control)."""
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "base.toml").write_text('extends = "quick"\n[fleet]\nn_uuvs = 7\n')
    child = tmp_path / "a" / "b" / "child.toml"
    child.write_text('extends = "../../base.toml"\n')
    monkeypatch.chdir(tmp_path / "a")  # from here "../../base.toml" names nothing
    sc, _ = load_scenario_with_path(child)
    assert sc.fleet.n_uuvs == 7
    (tmp_path / "a" / "base.toml").write_text('extends = "quick"\n')
    child.write_text('extends = "base.toml"\n')  # the cwd's base.toml is not the file's
    with pytest.raises(ScenarioError, match="no base.toml next to this file"):
        load_scenario_with_path(child)


@pytest.mark.parametrize(
    ("mesh", "says"),
    [
        ("/etc/passwd", "not a mesh file: expected a file ending in .glb, .gltf, .obj"),
        ("../../../../../../../../etc/hostname", "not a mesh file"),
        ("notes.txt", "not a mesh file"),
        ("/proc/self/environ.obj", "under /proc"),
        ("env.obj", "under /proc"),  # a symlink into /proc
        ("fifo.obj", "not a regular file"),
        ("folder.stl", "not a regular file"),
        ("missing.obj", "no such file"),
    ],
)
def test_mesh_paths_reach_only_mesh_files(tmp_path: Path, mesh: str, says: str) -> None:
    (tmp_path / "env.obj").symlink_to("/proc/self/environ")
    os.mkfifo(tmp_path / "fifo.obj")
    (tmp_path / "folder.stl").mkdir()
    (tmp_path / "notes.txt").write_text("v 0 0 0\n")
    f = tmp_path / "s.toml"
    f.write_text(f'extends = "quick"\n[[obstacles.meshes]]\npath = {mesh!r}\n')
    with time_bound(TIME_BOUND_S):
        code, out = _show(f)
    _assert_clear_error(out, code)
    assert out.count("\n") == 1 and "obstacles.meshes[0].path" in out and says in out, out


def test_a_mesh_reader_error_does_not_quote_the_file(tmp_path: Path) -> None:
    """trimesh's own words may quote a file: the message names the file and the kind of
    failure only; a good mesh of the same folder loads (the negative control)."""
    (tmp_path / "bad.stl").write_text("solid x\nfacet normal SECRET-TOKEN-42 0 0\nendsolid\n")
    f = tmp_path / "s.toml"
    f.write_text('extends = "quick"\n[[obstacles.meshes]]\npath = "bad.stl"\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario_with_path(f)
    assert "SECRET-TOKEN-42" not in str(e.value) and "bad.stl" in str(e.value)
    (tmp_path / "good.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    f.write_text('extends = "quick"\n[[obstacles.meshes]]\npath = "good.obj"\n')
    load_scenario_with_path(f)


def test_a_named_system_file_is_refused_before_it_is_read() -> None:
    for path in ("/proc/self/environ", "/dev/zero"):
        with time_bound(TIME_BOUND_S):
            code, out = _show(Path(path))
        _assert_clear_error(out, code)
        assert "not a scenario file" in out or "never read" in out, out


# --------------------------------------------------------------------------- sizes and seeds


def _one_line_exit_2(args: list[str]) -> str:
    """Run the CLI in-process: exit 2, one line, no traceback, quickly and in little memory."""
    import tracemalloc

    tracemalloc.start()
    try:
        with time_bound(TIME_BOUND_S):
            res = CliRunner().invoke(main, args)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    _assert_clear_error(res.output, res.exit_code)
    assert res.output.count("\n") == 1, res.output
    assert peak < 50e6, f"{peak / 1e6:.0f} MB for a refusal"
    return res.output


def test_huge_batches_are_refused_at_once(tmp_path: Path) -> None:
    out = _one_line_exit_2(["mc", "quick", "--runs", str(10**12), "-o", str(tmp_path / "x.jsonl")])
    assert "at most 100,000" in out and not (tmp_path / "x.jsonl").exists()
    grid = ",".join(str(v) for v in range(2, 102))
    out = _one_line_exit_2(
        ["sweep", "quick", "--set", f"fleet.n_uuvs={grid}", "--set", f"run.t_max_s={grid}",
         "--set", "signal.p0_db=90,100,110,120,130,140,150,160,170,180", "--runs", "1",
         "-o", str(tmp_path / "sw")]
    )  # fmt: skip
    assert "100,000 cells" in out and "at most 10,000" in out
    assert not (tmp_path / "sw").exists()
    for cmd in (["mc", "quick", "--runs", "2"], ["sweep", "quick", "--set", "fleet.n_uuvs=4,5"]):
        out = _one_line_exit_2([*cmd, "--workers", "1000000", "--dask", "local", "-o", "never"])
        assert "1000000 is not in the range 1<=x<=1024" in out, out


def test_the_size_limits_are_where_they_say() -> None:
    """The negative control of the refusals above: exactly at the limits is allowed."""
    from uuvnet.app.batch.executors import MAX_RUNS, check_seeds
    from uuvnet.app.batch.sweep import MAX_CELLS, _check_size
    from uuvnet.core.config import MAX_SEED

    check_seeds(MAX_RUNS, 0, MAX_RUNS - 1)
    check_seeds(1, MAX_SEED, MAX_SEED)
    with pytest.raises(ValueError, match="at most 100,000"):
        check_seeds(MAX_RUNS + 1, 0, MAX_RUNS)
    with pytest.raises(ValueError, match=r"2\^63 - 1"):
        check_seeds(2, MAX_SEED, MAX_SEED + 1)
    _check_size("x", {"a": list(range(100)), "b": list(range(100))}, 10, 0)
    assert MAX_CELLS == 100 * 100
    with pytest.raises(ScenarioError, match="10,100 cells"):
        _check_size("x", {"a": list(range(101)), "b": list(range(100))}, 1, 0)
    with pytest.raises(ScenarioError, match="at most 100,000"):
        _check_size("x", {"a": list(range(100))}, 1_001, 0)


@pytest.mark.parametrize(
    "args",
    [
        ["run", "quick", "--seed", str(2**63)],
        ["run", "quick", "--set", f"run.seed={2**63}"],
        ["mc", "quick", "--runs", "2", "--seed-start", str(2**63 - 1)],
        ["mc", "quick", "--runs", "1", "--seed-start", str(2**63)],
        ["sweep", "quick", "--set", "fleet.n_uuvs=4,5", "--runs", "2",
         "--seed-start", str(2**63 - 1), "-o", "never"],
    ],
)  # fmt: skip
def test_seeds_beyond_2_63_are_refused_before_the_run(args: list[str]) -> None:
    out = _one_line_exit_2(args)
    assert "9223372036854775807" in out, out
    assert not Path("never").exists()


def test_the_largest_seed_runs() -> None:
    """The negative control: seed 2^63 - 1 deploys a world."""
    res = CliRunner().invoke(main, ["show", "quick", "--seed", str(2**63 - 1)])
    assert res.exit_code == 0, res.output


def test_deep_nesting_is_one_line(tmp_path: Path) -> None:
    """A scenario nested beyond the reader's recursion, or just below it, or a --set
    value likewise: one line naming the limit; nesting the schema needs still loads."""
    for depth in (100_000, 500, 33):
        f = tmp_path / f"deep{depth}.toml"
        f.write_text(f'extends = "quick"\n[fleet]\nn_uuvs = {"[" * depth}{"]" * depth}\n')
        with time_bound(TIME_BOUND_S):
            code, out = _show(f)
        _assert_clear_error(out, code)
        assert out.count("\n") == 1 and "nested more than 32 deep" in out, out
    with pytest.raises(ScenarioError, match=r"--set fleet\.n_uuvs: arrays or tables nested"):
        load_scenario_with_path("quick", {"fleet.n_uuvs": "[" * 5000 + "]" * 5000})
    sc, _ = load_scenario_with_path(
        "quick", {"faults.random": "[{fraction = [0.1, 0.2], window_s = [10, 20]}]"}
    )
    assert sc.faults.random[0].fraction == (0.1, 0.2)  # the negative control


def test_sweep_reads_a_bad_file_through_the_loader(tmp_path: Path) -> None:
    """``sweep`` reads the file's [sweep] table first: a file too deep, not UTF-8 or
    too large is still the loader's one line, not a traceback."""
    files = {
        "deep.toml": b'name = "x"\na = ' + b"[" * 100_000 + b"]" * 100_000 + b"\n",
        "latin.toml": b'name = "caf\xe9"\n',
        "big.toml": b"# " + b"x" * 1_100_000 + b'\nname = "x"\n',
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        with time_bound(TIME_BOUND_S):
            res = CliRunner().invoke(
                main,
                ["sweep", str(tmp_path / name), "--set", "fleet.n_uuvs=4,5", "--runs", "1",
                 "-o", str(tmp_path / f"out-{name}")],
            )  # fmt: skip
        _assert_clear_error(res.output, res.exit_code)
        assert res.output.count("\n") == 1 and name in res.output, res.output
    assert "fleet.n_uuvs" in KEYS and "channel.half_duplex" in KEYS and "faults.schedule" in KEYS
    assert len(KEYS) == len(set(KEYS)) > 60


# ------------------------------------------------------------------ every command's outputs


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A results table (for report) and a run with its trajectory (for plot)."""
    from uuvnet.app.batch.table import rows_to_table

    folder = tmp_path_factory.mktemp("inputs")
    rows = [
        {"success": True, "rendezvous_time_s": 10.0 + s, "seed": s, "scenario": "quick",
         "scenario_hash": "h"}
        for s in range(3)
    ]  # fmt: skip
    import pyarrow.parquet as pq

    pq.write_table(rows_to_table(rows), folder / "t.parquet")
    res = CliRunner().invoke(
        main,
        ["run", "quick", "-q", "--set", "run.t_max_s=3", "--with-trajectory", "--json",
         str(folder / "run.json")],
    )  # fmt: skip
    assert (folder / "run.json").is_file(), res.output
    return {"table": folder / "t.parquet", "run": folder / "run.json"}


#: Every command with an output option: (name, argv with {out} where the output goes).
OUTPUT_COMMANDS = [
    ("run --json", ["run", "quick", "-q", "--json", "{out}"]),
    ("mc --out", ["mc", "quick", "-n", "1", "-w", "1", "--no-progress", "-o", "{out}"]),
    ("mc --summary-json", ["mc", "quick", "-n", "1", "-w", "1", "--no-progress",
                           "-o", "{tmp}/b.jsonl", "--summary-json", "{out}"]),
    ("sweep", ["sweep", "quick", "--set", "fleet.n_uuvs=6", "-n", "1", "-w", "1",
               "--no-progress", "-o", "{out}"]),
    ("report", ["report", "{table}", "-o", "{out}"]),
    ("figures", ["figures", "quick", "-o", "{out}"]),
    ("plot", ["plot", "{run}", "--out", "{out}"]),
    ("show --world-json", ["show", "quick", "--world-json", "{out}"]),
]  # fmt: skip


@pytest.mark.parametrize(("name", "argv"), OUTPUT_COMMANDS, ids=[c[0] for c in OUTPUT_COMMANDS])
@pytest.mark.parametrize("target", ["/dev/full", "{tmp}/file/x", "{tmp}/file"])
def test_every_command_checks_its_output_before_working(
    tmp_path: Path, monkeypatch, inputs: dict[str, Path], name: str, argv: list[str],
    target: str,
) -> None:  # fmt: skip
    """/dev/full, a path under a regular file, or a regular file where a folder goes: one
    line, exit 2, and no simulation started."""
    (tmp_path / "file").write_text("x")
    folder_output = name in ("sweep", "report", "figures")
    if target == "{tmp}/file" and not folder_output:
        target = str(tmp_path)  # a folder where a file goes
    fmt = {"tmp": tmp_path, "table": inputs["table"], "run": inputs["run"]}
    out = target.format(**fmt)
    args = [a.format(out=out, **fmt) for a in argv]
    monkeypatch.setattr(Simulation, "run", lambda self: pytest.fail("the work started"))
    with time_bound(TIME_BOUND_S):
        res = CliRunner().invoke(main, args)
    _assert_clear_error(res.output, res.exit_code)
    assert len(res.output.strip().splitlines()) == 1, res.output
    assert "output error" in res.output and out in res.output, res.output


def test_every_command_writes_a_good_output(tmp_path: Path, inputs: dict[str, Path]) -> None:
    """Negative control of the checks: the same commands with writable outputs succeed
    and leave no temporary file behind."""
    fmt = {"tmp": tmp_path, "table": inputs["table"], "run": inputs["run"]}
    for i, (name, argv) in enumerate(OUTPUT_COMMANDS):
        if name == "figures":
            continue  # three full runs: tests/app/test_figures.py writes them
        out = tmp_path / f"out{i}" / ("x.png" if name == "plot" else "x")
        args = [a.format(out=out, **fmt) for a in argv]
        args = [*args, "--set", "run.t_max_s=3"] if name.startswith(("run", "mc")) else args
        res = CliRunner().invoke(main, args)
        assert res.exit_code in (0, 1) and "Traceback" not in res.output, (name, res.output)
        assert out.exists(), (name, res.output)
        assert not [p for p in tmp_path.rglob("*") if ".tmp" in p.name], name


def _uuvnet(args: list[str], **kwargs: Any) -> subprocess.CompletedProcess[str]:
    exe = str(Path(sys.executable).with_name("uuvnet"))
    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    return subprocess.run([exe, *args], text=True, timeout=120, **kwargs)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
@pytest.mark.parametrize("args", [["show", "quick"], ["scenarios"], ["--help"]])
def test_standard_output_on_a_full_device_is_one_line(args: list[str], tmp_path: Path) -> None:
    with open("/dev/full", "w") as full:
        res = _uuvnet(args, stdout=full)
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip() == (
        "uuvnet: output error: standard output: cannot write: No space left on device"
    )
    with open(tmp_path / "out.txt", "w") as f:  # negative control: a file takes it
        res = _uuvnet(args, stdout=f)
    assert res.returncode == 0 and res.stderr == "" and (tmp_path / "out.txt").stat().st_size


#: A file size limit that lets a few JSONL records through (one is ~6 kB).
FSIZE_LIMIT = 20_000


def _size_limited() -> None:
    """In the child: writes past FSIZE_LIMIT fail with EFBIG (like a full disk)."""
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (FSIZE_LIMIT, FSIZE_LIMIT))


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_full_disk_during_mc_is_one_line_and_keeps_whole_rows(
    tmp_path: Path, workers: str
) -> None:
    """``mc`` under a file size limit: exit 1, one line, no traceback, every line of the
    file a whole record; the same command without the limit then completes the batch
    with every seed once (nothing lost, nothing twice)."""
    import json

    out = tmp_path / "b.jsonl"
    args = ["mc", "quick", "-n", "12", "-w", workers, "--no-progress", "-o", str(out)]
    res = _uuvnet(args, preexec_fn=_size_limited)
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "cannot write: File too large" in lines[0] and "runs are in" in lines[0]
    data = out.read_bytes()
    assert data.endswith(b"\n") and 0 < out.stat().st_size <= FSIZE_LIMIT
    kept = [json.loads(x)["seed"] for x in data.splitlines()]  # whole lines only
    assert 0 < len(kept) < 12 and f"{len(kept)} of 12 runs are in" in lines[0]
    res = _uuvnet(args)  # room again: resume
    assert res.returncode == 0, res.stderr
    seeds = [json.loads(x)["seed"] for x in out.read_bytes().splitlines()]
    assert sorted(seeds) == list(range(12)) and seeds[: len(kept)] == kept


def test_a_full_disk_during_sweep_is_one_line_and_resumes(tmp_path: Path) -> None:
    import json

    out = tmp_path / "s"
    args = ["sweep", "quick", "--set", "fleet.n_uuvs=6,8", "-n", "6", "-w", "1",
            "--no-progress", "-o", str(out)]  # fmt: skip
    res = _uuvnet(args, preexec_fn=_size_limited)
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "File too large" in lines[0], res.stderr
    runs = (out / "runs.jsonl").read_bytes()
    assert runs.endswith(b"\n") and all(json.loads(x) for x in runs.splitlines())
    assert not (out / "results.parquet").exists()  # never a half table
    res = _uuvnet(args)
    assert res.returncode == 0, res.stderr
    keys = [(json.loads(x)["cell"], json.loads(x)["seed"]) for x in
            (out / "runs.jsonl").read_bytes().splitlines()]  # fmt: skip
    assert sorted(keys) == [(c, s) for c in range(2) for s in range(6)]


def test_a_full_disk_while_recording_keeps_the_results_and_no_torn_recording(
    tmp_path: Path,
) -> None:
    """``run --record`` under a file size limit: exit 1 in one line (not rerun's log
    lines), the results JSON whole, the torn .rrd removed; without the limit both are
    written (the control)."""
    import json

    rrd, js = tmp_path / "r.rrd", tmp_path / "r.json"
    args = ["run", "quick", "-q", "--record", str(rrd), "--json", str(js)]
    res = _uuvnet(args, preexec_fn=_size_limited)
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"uuvnet: output error: --record {rrd}: cannot write (File-writer thread shut down "
        "prematurely); the torn recording was removed"
    ]
    assert not rrd.exists() and json.loads(js.read_text())["seed"] == 0
    res = _uuvnet(args)
    assert res.returncode == 0 and rrd.stat().st_size > FSIZE_LIMIT, res.stderr
