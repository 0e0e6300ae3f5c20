"""Results as DataFrames (uuvnet.app.batch.load, uuvnet.load / load_events): the three
kinds of result, the swept keys as columns, the events, refusals in one line, pandas
imported only when asked, and the examples of docs/batch.md run as written."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

import uuvnet
from uuvnet.app.batch import read_records, run_batch
from uuvnet.app.batch.sweep import plan_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A run's JSON, a 3-seed batch file with a retried seed, and a 2 x 2 sweep."""
    d = tmp_path_factory.mktemp("load")
    run = uuvnet.run("quick", seed=1, record_trajectory=False)
    run.to_json(d / "run.json")
    run_batch("quick", [0, 1, 2], d / "b.jsonl", workers=1, progress=False)
    first = (d / "b.jsonl").read_text().splitlines()[0]
    with (d / "b.jsonl").open("a") as f:  # seed 0 again (a retried run): the last counts
        f.write(json.dumps({**json.loads(first), "wall_time_s": -1.0}) + "\n")
    grid = {"fleet.n_uuvs": [6, 8], "channel.sound_speed_m_s": [1400.0, 1500.0]}
    sweep = run_sweep(plan_sweep("quick", grid, runs=2), d / "sweep", workers=1, progress=False)
    return {"dir": d, "run": run, "sweep": sweep}


def test_a_runs_json_is_one_row_of_its_summary(results) -> None:
    frame = uuvnet.load(results["dir"] / "run.json")
    s = results["run"].summary
    assert len(frame) == 1
    row = frame.iloc[0]
    assert row["seed"] == s["seed"] == 1 and bool(row["success"]) is s["success"]
    assert row["rendezvous_time_s"] == pytest.approx(s["rendezvous_time_s"])
    assert row["messages_sent"] == sum(s["messages_sent"].values())


def test_a_batch_file_is_one_row_per_seed_the_last_record_counting(results) -> None:
    frame = uuvnet.load(results["dir"] / "b.jsonl")
    assert sorted(frame["seed"]) == [0, 1, 2]
    assert frame.set_index("seed").loc[0, "wall_time_s"] == -1.0  # the retried record
    records = {r["seed"]: r for r in read_records(results["dir"] / "b.jsonl")}
    for _, row in frame.iterrows():
        assert bool(row["success"]) is records[row["seed"]]["success"]


def test_a_sweep_folder_has_the_swept_keys_as_columns(results) -> None:
    sweep = results["sweep"]
    frame = uuvnet.load(sweep.out_dir)
    assert list(frame.columns[:2]) == ["fleet.n_uuvs", "channel.sound_speed_m_s"]
    assert len(frame) == 8 and frame.groupby("fleet.n_uuvs").size().to_dict() == {6: 4, 8: 4}
    assert frame.equals(pq.read_table(sweep.results_path).to_pandas())
    # its runs.jsonl alone (a sweep cut before its table) gives the same rows and columns
    (sweep.out_dir / "results.parquet").rename(sweep.out_dir / "kept.parquet")
    try:
        from_runs = uuvnet.load(sweep.out_dir)
    finally:
        (sweep.out_dir / "kept.parquet").rename(sweep.out_dir / "results.parquet")
    key = ["fleet.n_uuvs", "channel.sound_speed_m_s", "seed"]
    a = frame.sort_values(key).reset_index(drop=True)[[*key, "success", "rendezvous_time_s"]]
    b = from_runs.sort_values(key).reset_index(drop=True)[[*key, "success", "rendezvous_time_s"]]
    assert a.equals(b)


def test_events_of_a_run_and_of_a_sweep(results) -> None:
    events = uuvnet.load_events(results["dir"] / "run.json")
    mine = results["run"].events
    assert len(events) == len(mine)
    assert list(events["kind"]) == [e.kind for e in mine]
    assert list(events["t"]) == pytest.approx([e.t for e in mine])
    assert set(events["seed"]) == {1}
    swept = uuvnet.load_events(results["sweep"].out_dir)
    assert {"fleet.n_uuvs", "channel.sound_speed_m_s", "seed", "t", "kind"} <= set(swept)
    per_run = swept.groupby(["fleet.n_uuvs", "channel.sound_speed_m_s", "seed"]).size()
    assert len(per_run) == 8 and (swept["kind"] == "deployed").sum() == 8


def test_what_is_not_a_result_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "x.txt").write_text("hello")
    (tmp_path / "bad.json").write_text('{"a": 1}')
    (tmp_path / "torn.json").write_text('{"seed": 1, "succ')
    os.mkfifo(tmp_path / "pipe.jsonl")
    cases = [
        (tmp_path / "x.txt", ValueError, "expected a run's .json"),
        (tmp_path / "bad.json", ValueError, "not a run's JSON"),
        (tmp_path / "torn.json", ValueError, "not a run's JSON"),
        (tmp_path / "pipe.jsonl", ValueError, "not a regular file"),
        (tmp_path / "nope.jsonl", FileNotFoundError, "no such file"),
        (tmp_path, FileNotFoundError, "no results.parquet or runs.jsonl"),
    ]
    for path, error, text in cases:
        with pytest.raises(error, match=re.escape(text)) as e:
            uuvnet.load(path)
        assert len(str(e.value).splitlines()) == 1


def _imports_pandas(code: str) -> bool:
    out = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys; print('pandas' in sys.modules)"],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    return out.stdout.strip().splitlines()[-1] == "True"


def test_pandas_is_imported_only_when_a_frame_is_asked_for(results) -> None:
    run = (
        "from uuvnet.app.cli.main import main\n"
        "try:\n    main(['run', 'quick', '-q', '--set', 'run.t_max_s=3'])\n"
        "except SystemExit:\n    pass"
    )
    assert not _imports_pandas(run)
    assert not _imports_pandas("import uuvnet; uuvnet.run('quick', seed=0)")
    # negative control: the probe sees pandas once a frame is loaded
    assert _imports_pandas(f"import uuvnet; uuvnet.load({str(results['dir'] / 'run.json')!r})")


def _python_blocks(section: str) -> list[str]:
    text = (ROOT / "docs" / "batch.md").read_text()
    body = text.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", body, re.S)


def test_the_dataframe_examples_of_docs_batch_md_run_as_written(
    tmp_path: Path, monkeypatch
) -> None:
    blocks = _python_blocks("DataFrames (`uuvnet.load`)")
    assert blocks, "no example found"
    monkeypatch.chdir(tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        for code in blocks:
            exec(compile(code, "docs/batch.md", "exec"), {"__name__": "__docs__"})
    out = printed.getvalue()
    assert "rendezvous_time_s" in out and "fleet.n_uuvs" in out, out
    assert (tmp_path / "sweep-n" / "results.parquet").is_file()
