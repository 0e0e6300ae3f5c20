"""World files: export the world a seed deploys, import it, and get the same run."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

import uuvnet
from uuvnet.app.cli.main import main
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.sim.simulation import Simulation
from uuvnet.sim.world_file import WorldFileError, deploy_world, read_world, write_world

FAULTS = {"faults.schedule": [{"time_s": 6.0, "count": 3, "kind": "dead"}]}


def _sim(name="quick", seed=4, overrides=None, world=None):
    sc, path = load_scenario_with_path(name, overrides or {})
    return Simulation(sc, seed, base_dir=path.parent, world=world)


def _outcome(result):
    s = result.summary
    return s["success"], s["rendezvous_time_s"], s["arrival_time_s"], s["path_length_m"]


def _export(tmp_path, name="quick", seed=4, overrides=None):
    sc, path = load_scenario_with_path(name, overrides or {})
    return sc, write_world(tmp_path / "w.json", deploy_world(sc, seed, path.parent))


def test_round_trip_gives_the_same_run(tmp_path):
    sc, file = _export(tmp_path)
    doc = json.loads(file.read_text())
    base = _sim()
    # the file holds what the run uses, exactly (JSON floats round-trip)
    np.testing.assert_array_equal(doc["positions"], base.world.positions)
    np.testing.assert_array_equal(doc["rotations"], base.world.rot)
    centers, radii = base.obstacles.spheres()
    np.testing.assert_array_equal(doc["spheres"]["centers"], centers)
    np.testing.assert_array_equal(doc["spheres"]["radii"], radii)
    assert doc["root"] == 11 and doc["p0_db"] == 100.0 and doc["faults"] == []
    assert doc["schema_version"] == 1 and doc["seed"] == 4
    # the rotations are rotations, body to world (a sensor offset lands where eq 16 says)
    r = np.asarray(doc["rotations"])
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(np.linalg.det(r), 1.0)
    ran = base.run()
    want = _outcome(ran)
    got = _sim(world=read_world(file, sc)).run()
    assert _outcome(got) == want
    assert got.summary["scenario_hash"] == doc["scenario_hash"]
    assert got.summary["world_hash"] == ran.summary["world_hash"]
    assert _outcome(uuvnet.run("quick", seed=4, world=file, record_trajectory=False)) == want
    # another seed on the same world: the same deployment, other noise, another run
    reseeded = _sim(seed=5, world=read_world(file, sc)).run()
    np.testing.assert_array_equal(reseeded.setup.initial_positions, doc["positions"])
    assert reseeded.summary["world_hash"] == ran.summary["world_hash"]
    assert _outcome(reseeded) != want
    # negative control: one UUV 1.5 m away in the file, another run
    doc["positions"][3][0] += 1.5
    moved = tmp_path / "moved.json"
    moved.write_text(json.dumps(doc))
    other = _sim(world=read_world(moved, sc)).run()
    assert other.trajectory[0][3][0] == pytest.approx(got.trajectory[0][3][0] + 1.5, abs=2.0)
    assert _outcome(other) != want
    assert other.summary["world_hash"] != ran.summary["world_hash"]


def test_faults_resolved_for_the_seed_travel_with_the_world(tmp_path):
    sc, file = _export(tmp_path, overrides=FAULTS)
    doc = json.loads(file.read_text())
    base = _sim(overrides=FAULTS).run()
    broken = [{"uuv": e.uuv, "time_s": e.t, "kind": e.data["kind"]}
              for e in base.events if e.kind == "fault"]  # fmt: skip
    assert len(broken) == 3 and doc["faults"] == broken
    # the same scenario on the file: the same run
    assert _outcome(_sim(overrides=FAULTS, world=read_world(file, sc)).run()) == _outcome(base)
    # a scenario without a schedule takes the file's faults (detection on, as with faults)
    plain, _ = load_scenario_with_path("quick")
    r = _sim(world=read_world(file, plain)).run()
    assert [(e.uuv, e.t) for e in r.events if e.kind == "fault"] == [
        (f["uuv"], f["time_s"]) for f in broken
    ]
    assert _outcome(r) == _outcome(base)
    # negative control: the file without its faults runs without faults
    doc["faults"] = []
    (tmp_path / "nofault.json").write_text(json.dumps(doc))
    r = _sim(world=read_world(tmp_path / "nofault.json", plain)).run()
    assert not any(e.kind == "fault" for e in r.events)


def _cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_cli_show_then_run_on_a_mesh_world(tmp_path):
    """The mesh scenario copied elsewhere: the world file names the mesh relative to
    itself, and `run --world` reproduces `run` for the same seed."""
    src, _ = load_scenario_with_path("mesh-wall")
    here = tmp_path / "scn"
    shutil.copytree(_scenario_dir() / "meshes", here / "meshes")
    for name in ("mesh-wall.toml", "quick.toml", "paper.toml"):
        shutil.copy(_scenario_dir() / name, here / name)
    file = tmp_path / "out" / "world.json"
    r = _cli("show", here / "mesh-wall.toml", "--seed", 2, "--world-json", file)
    assert r.exit_code == 0, r.output
    doc = json.loads(file.read_text())
    assert doc["meshes"][0]["path"] == "../scn/meshes/wall.obj"
    assert doc["meshes"][0]["transform"][0] == [
        1.0,
        0.0,
        0.0,
        src.obstacles.meshes[0].translate_m[0],
    ]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    r = _cli("run", here / "mesh-wall.toml", "--seed", 2, "--world", file, "--json", a, "-q")
    assert r.exit_code in (0, 1), r.output
    r = _cli("run", here / "mesh-wall.toml", "--seed", 2, "--json", b, "-q")
    assert r.exit_code in (0, 1), r.output
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    ra.pop("wall_time_s"), rb.pop("wall_time_s")
    assert ra == rb
    assert ra["obstacle_penetrations"] == 0 and ra["n_uuvs"] == len(doc["positions"])


def _scenario_dir():
    _, path = load_scenario_with_path("quick")
    return path.parent


def _broken(doc, edit):
    doc = json.loads(json.dumps(doc))
    edit(doc)
    return doc


BAD = [
    (lambda d: d["positions"][3].__setitem__(1, "x"), "positions[3][1]", "valid number"),
    (lambda d: d.pop("root"), "root", "Field required"),
    (lambda d: d["spheres"]["radii"].__setitem__(0, -1.0), "spheres.radii[0]", "greater than 0"),
    (lambda d: d["faults"].append({"uuv": 2, "time_s": 1.0, "kind": "zombie"}), "faults[0].kind",
     "'dead' or 'static_beacon'"),
    (lambda d: d["faults"].append({"uuv": 40, "time_s": 1.0, "kind": "dead"}), "faults[0].uuv",
     "0 to 11"),
    (lambda d: d["rotations"][5][0].__setitem__(0, 2.0), "rotations[5]", "not a rotation"),
    (lambda d: d["positions"][7].__setitem__(2, 61.0), "positions[7]", "outside the box"),
    (lambda d: d["positions"].__setitem__(2, d["spheres"]["centers"][0]), "positions[2]",
     "inside an obstacle"),
    (lambda d: d["positions"].pop(), "positions", "fleet.n_uuvs = 12"),
    (lambda d: d.__setitem__("root", 3), "root", "has root 11"),
    (lambda d: d.__setitem__("p0_db", 90.0), "p0_db", "signal.p0_db = 100"),
    (lambda d: d.__setitem__("schema_version", 2), "schema_version", "not supported"),
    (lambda d: d.__setitem__("colour", "red"), "colour", "Extra inputs"),
    # the rules of a scenario file: no booleans for numbers or ids
    (lambda d: d["positions"][0].__setitem__(0, True), "positions[0][0]", "valid number"),
    (lambda d: d["rotations"][1][2].__setitem__(2, True), "rotations[1][2][2]", "valid number"),
    (lambda d: d.__setitem__("root", True), "root", "valid integer"),
    (lambda d: d.__setitem__("schema_version", True), "schema_version", "not supported"),
    (lambda d: d.__setitem__("schema_version", 1.0), "schema_version", "not supported"),
    (lambda d: d.__setitem__("p0_db", True), "p0_db", "valid number"),
    (lambda d: d.__setitem__("seed", 2**63), "seed", "less than or equal to 9223372036854775807"),
    (lambda d: d["faults"].append({"uuv": True, "time_s": 1.0, "kind": "dead"}), "faults[0].uuv",
     "valid integer"),
    (lambda d: d["faults"].append({"uuv": 1, "time_s": False, "kind": "dead"}),
     "faults[0].time_s", "valid number"),
    # two UUVs in one place, a UUV broken twice, no two healthy UUVs, a fault never reached
    (lambda d: d["positions"].__setitem__(5, list(d["positions"][2])), "positions[5]",
     "is where UUV 2 is"),
    (lambda d: d["positions"][5].__setitem__(0, d["positions"][2][0] + 1e-9)
     or d["positions"][5].__setitem__(1, d["positions"][2][1])
     or d["positions"][5].__setitem__(2, d["positions"][2][2]), "positions[5]",
     "cannot share a place"),
    (lambda d: d["faults"].extend([{"uuv": 2, "time_s": 1.0, "kind": "dead"},
                                   {"uuv": 2, "time_s": 9.0, "kind": "static_beacon"}]),
     "faults[1].uuv", "UUV 2 already breaks in faults[0]"),
    (lambda d: d["faults"].extend({"uuv": u, "time_s": 1.0, "kind": "dead"} for u in range(12)),
     "faults", "12 faulty UUVs of 12: at most 10"),
    (lambda d: d["faults"].extend({"uuv": u, "time_s": 1.0, "kind": "dead"} for u in range(11)),
     "faults", "11 faulty UUVs of 12: at most 10"),
    (lambda d: d["faults"].append({"uuv": 3, "time_s": 1e9, "kind": "dead"}), "faults[0].time_s",
     "after run.t_max_s"),
    # a mesh of the wrong kind is refused before it is opened
    (lambda d: d["meshes"].append({"path": "/etc/passwd"}), "meshes[0].path", "not a mesh file"),
    (lambda d: d["meshes"].append({"path": "/proc/self/environ.obj"}), "meshes[0].path",
     "under /proc"),
]  # fmt: skip


@pytest.mark.parametrize(("edit", "key", "says"), BAD)
def test_a_malformed_world_file_is_one_line_exit_2(tmp_path, edit, key, says):
    _, file = _export(tmp_path)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_broken(json.loads(file.read_text()), edit)))
    out = tmp_path / "r.json"
    r = _cli("run", "quick", "--seed", 4, "--world", bad, "--json", out)
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.output
    assert lines[0].startswith(f"uuvnet: world file error: {bad}: {key}: "), lines[0]
    assert says in lines[0]
    assert not out.exists()  # checked before the run starts


def test_unreadable_world_files(tmp_path):
    sc, _ = load_scenario_with_path("quick")
    text = tmp_path / "t.json"
    text.write_text("{positions: [")
    with pytest.raises(WorldFileError, match=r"t\.json: not valid JSON"):
        read_world(text, sc)
    with pytest.raises(WorldFileError, match=r"nope\.json: no such file"):
        read_world(tmp_path / "nope.json", sc)
    r = _cli("run", "quick", "--world", tmp_path / "nope.json")
    assert r.exit_code == 2 and "no such file" in r.stderr and "Traceback" not in r.output


def test_world_files_by_the_rules_of_scenario_files(tmp_path):
    """Neighbours of the table above: nesting, system files, FIFOs; and the negative
    control, ten faults of twelve (two healthy UUVs left) and UUVs 1 mm apart, accepted."""
    sc, file = _export(tmp_path)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(WorldFileError, match=r"deep\.json: nested too deeply"):
        read_world(deep, sc)
    with pytest.raises(WorldFileError, match=r"environ: under /proc"):
        read_world("/proc/self/environ", sc)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(WorldFileError, match="not a regular file"):
        read_world(fifo, sc)  # never opened: a FIFO would block
    doc = json.loads(file.read_text())
    doc["faults"] = [{"uuv": u, "time_s": 1.0, "kind": "dead"} for u in range(10)]
    doc["positions"][5] = [doc["positions"][2][0] + 1e-3, *doc["positions"][2][1:]]
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps(doc))
    world = read_world(ok, sc)
    assert len(world.faults) == 10
