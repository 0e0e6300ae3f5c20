"""Results that mean one thing: one scenario hash per simulation whatever command ran it,
and message counts whose names say what they count."""

from __future__ import annotations

import json
import re

from click.testing import CliRunner

from uuvnet.app.batch.records import read_records
from uuvnet.app.cli.main import main


def _run(*args: str):
    r = CliRunner().invoke(main, list(args))
    return r


def test_run_mc_and_show_agree_on_the_scenario_hash(tmp_path):
    one = tmp_path / "one.json"
    r = _run("run", "quick", "--seed", "3", "--json", str(one), "-q")
    assert r.exit_code == 0, r.output
    rec = json.loads(one.read_text())
    h = rec["scenario_hash"]
    assert rec["seed"] == 3 and re.fullmatch(r"[0-9a-f]{16}", h)
    batch = tmp_path / "b.jsonl"
    r = _run("mc", "quick", "-n", "2", "--seed-start", "3", "-w", "1", "-o", str(batch),
             "--no-progress")  # fmt: skip
    assert r.exit_code == 0, r.output
    records = {x["seed"]: x for x in read_records(batch)}
    assert set(records) == {3, 4}
    assert {x["scenario_hash"] for x in records.values()} == {h}  # the seed is not in it
    assert records[3]["rendezvous_time_s"] == rec["rendezvous_time_s"]  # the same run
    assert f"hash {h}" in _run("show", "quick", "--seed", "5").stdout
    # negative control: another configuration has another hash
    other = tmp_path / "other.json"
    r = _run("run", "quick", "--seed", "3", "--set", "fleet.n_uuvs=10", "--json", str(other),
             "-q")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert json.loads(other.read_text())["scenario_hash"] != h


def test_received_counts_receptions_and_can_exceed_sent(tmp_path):
    out = tmp_path / "r.json"
    r = _run("run", "quick", "--seed", "1", "--json", str(out))
    assert r.exit_code == 0, r.output
    rec = json.loads(out.read_text())
    assert "messages_delivered" not in rec
    sent, received = rec["messages_sent"], rec["messages_received"]
    # a hop count is broadcast once per UUV and received by each neighbour in range
    assert sent["hop_count"] == 12 and received["hop_count"] > sent["hop_count"]
    # a unicast on a lossless channel is received once
    assert received["encounter"] == sent["encounter"]
    assert re.search(r"messages sent / received \(per receiver\)\s.*\b"
                     rf"{sum(sent.values())} / {sum(received.values())}\b", r.stdout)  # fmt: skip
    summary = tmp_path / "s.json"
    batch = str(tmp_path / "b.jsonl")
    r = _run("mc", "quick", "-n", "1", "--seed-start", "1", "-w", "1", "-o", batch,
             "--no-progress", "--summary-json", str(summary))  # fmt: skip
    assert r.exit_code == 0, r.output
    text = re.sub(r"\s+", " ", r.stdout)
    assert "messages received" in text
    assert "messages received counts receptions: a broadcast once per receiver" in text
    s = json.loads(summary.read_text())
    assert s["messages_received"]["mean"] == sum(received.values())
    assert s["messages_sent"]["mean"] == sum(sent.values())


def test_a_failed_run_says_who_did_not_arrive(tmp_path):
    out = tmp_path / "r.json"
    r = _run("run", "quick", "--seed", "0", "--set", "run.t_max_s=20", "--json", str(out))
    assert r.exit_code == 1, r.output  # a failed run, not a user error
    rec = json.loads(out.read_text())
    assert rec["success"] is False and rec["rendezvous_time_s"] is None and rec["not_arrived"]
    assert re.search(r"rendezvous time\s.*-", r.stdout)
    named = ", ".join(map(str, rec["not_arrived"]))
    assert re.search(rf"did not arrive\s.*{re.escape(named)}", r.stdout)
