"""The click command line: `uuvnet show`, `uuvnet scenarios` and user-error handling."""

from __future__ import annotations

import json
import re

import click
from click.testing import CliRunner

from uuvnet.app.cli.common import UUVNetGroup, scenario_options
from uuvnet.app.cli.main import main
from uuvnet.app.scenarios import ScenarioError


def _run(*args: str):
    return CliRunner().invoke(main, list(args))


def test_show_paper_prints_thresholds_and_world():
    r = _run("show", "paper")
    assert r.exit_code == 0, r.output
    out = r.stdout
    assert re.search(r"P_thres.*80\.45 dB", out)
    assert re.search(r"P_e .*100\.00 dB", out)
    assert re.search(r"r_s .*10\.00 m", out) and re.search(r"epsilon .*1\.00 m", out)
    assert re.search(r"comm range.*14\.50 m", out)
    assert re.search(r"UUVs\s.*\b50\b", out) and re.search(r"root id\s.*\b49\b", out)
    assert re.search(r"obstacles\s.*100 spheres", out)
    assert re.search(r"G0 connected\s.*true", out)
    assert re.search(r"root eccentricity \(BFS tree depth\)\s.*\d+", out)
    assert "deployment wall time" in out
    for section in ("workspace", "obstacles", "signal", "fleet", "motion", "channel", "run"):
        assert section in out


def test_show_prints_the_protocol_timeouts_derived_or_set():
    out = _run("show", "paper").stdout
    assert re.search(r"channel\.ack_timeout_s\s.*\b1 s \(derived\)", out)
    assert re.search(r"motion\.encounter_timeout_s\s.*\b2 s \(derived\)", out)
    r = _run("show", "quick", "--set", "channel.profile=modem",
             "--set", "channel.ack_timeout_s=2.5")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert re.search(r"channel\.ack_timeout_s\s.*2\.5 s \(set; derived 40\.7 s\)", r.stdout)
    assert re.search(r"motion\.encounter_timeout_s\s.*81\.6 s \(derived\)", r.stdout)
    assert re.search(r"longest packet \(hop count\)\s.*568 bits, 7\.1 s", r.stdout)
    assert re.search(r"MAC wait\s.*\b5 s", r.stdout)
    # rebuild_hop_s = one way (7.1 + 0.0097 + 5) + 12 x 7.1 = 97.3 s
    assert re.search(r"faults\.rebuild_hop_s\s.*97\.3 s \(derived\)", r.stdout)
    assert re.search(r"faults\.rebuild_hop_s\s.*0\.5 s \(derived\)", out)


def test_show_overrides_and_seed():
    r = _run("show", "quick", "--set", "fleet.n_uuvs=9", "--seed", "3")
    assert r.exit_code == 0, r.output
    assert re.search(r"UUVs\s.*\b9\b", r.stdout) and re.search(r"root id\s.*\b8\b", r.stdout)
    assert "seed 3" in r.stdout
    a = _run("show", "quick", "--seed", "3").stdout
    b = _run("show", "quick", "--seed", "3").stdout
    strip = re.compile(r"deployment wall time.*")
    assert strip.sub("", a) == strip.sub("", b)


def test_show_mesh_scenario():
    r = _run("show", "mesh-wall")
    assert r.exit_code == 0, r.output
    assert re.search(r"obstacles\s.*4 spheres, 1 meshes", r.stdout)


def test_bad_set_exits_2_and_names_key():
    r = _run("show", "paper", "--set", "fleet.n_uuvs=1")
    assert r.exit_code == 2
    assert "fleet.n_uuvs = 1: must be >= 2" in r.stderr
    assert "Traceback" not in r.output
    r = _run("show", "paper", "--set", "fleet.n_uuv=10", "--set", "signal.ep=x")
    assert r.exit_code == 2
    assert "2 problems" in r.stderr
    assert "fleet.n_uuv" in r.stderr and "did you mean 'n_uuvs'?" in r.stderr
    assert "signal.ep" in r.stderr and "expected a number" in r.stderr
    r = _run("show", "paper", "--set", "fleet.n_uuvs")
    assert r.exit_code == 2 and "KEY=VALUE" in r.stderr


def test_unknown_scenario_exits_2_and_lists_available():
    r = _run("show", "nonexistent")
    assert r.exit_code == 2
    assert "unknown scenario 'nonexistent'" in r.stderr and "paper-discard" in r.stderr


def test_deployment_error_exits_2_without_traceback():
    r = _run(
        "show",
        "quick",
        "--set",
        "obstacles.n_spheres=400",
        "--set",
        "obstacles.radius_min_m=15",
        "--set",
        "obstacles.radius_max_m=20",
    )
    assert r.exit_code == 2
    assert r.stderr.startswith("uuvnet: deployment error: scenario 'quick'")
    assert "To fix:" in r.stderr and "Traceback" not in r.output


def test_scenarios_lists_names_and_descriptions():
    r = _run("scenarios")
    assert r.exit_code == 0, r.output
    for name in ("paper", "paper-discard", "paper-waypoint", "quick", "ball", "mesh-wall"):
        assert name in r.stdout
    assert "discard approach" in r.stdout


def test_new_command_gets_error_handling():
    """A command added to the group in the documented way inherits the exit-2 handling."""

    @click.group(cls=UUVNetGroup)
    def group() -> None:
        pass

    @group.command()
    @scenario_options
    def fail(scenario: str, sets: tuple[str, ...], seed: int | None, allow_import: bool) -> None:
        raise ScenarioError(f"{scenario}: nope {sets} {seed}")

    r = CliRunner().invoke(group, ["fail", "paper", "--set", "a=1", "--seed", "4"])
    assert r.exit_code == 2
    assert "uuvnet: scenario error: paper: nope ('a=1',) 4" in r.stderr


def test_run_writes_spec10_json_to_stdout():
    res = CliRunner().invoke(main, ["run", "quick", "--seed", "1", "--json", "-", "--quiet"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["success"] is True and data["seed"] == 1 and data["scenario"] == "quick"
    assert data["rendezvous_time_s"] > 0
    assert data["bfs_hops_match_networkx"] is True


def test_run_out_dir_writes_results_and_recording(tmp_path):
    res = CliRunner().invoke(main, ["run", "quick", "--seed", "2", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "rendezvous time" in res.output
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["seed"] == 2
    assert (tmp_path / "run.rrd").stat().st_size > 10_000


def test_run_bad_override_is_a_clear_error():
    res = CliRunner().invoke(main, ["run", "quick", "--set", "motion.dt_s=-1"])
    assert res.exit_code == 2
    assert "motion.dt_s = -1: must be > 0" in res.output
