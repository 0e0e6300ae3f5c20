"""Reports (uuvnet.app.report): intervals against hand calculations, the numbers against a
recomputation from the parquet table, batch files, plots and the command."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from scipy import stats

from uuvnet.app.batch import run_batch, summarise
from uuvnet.app.batch.sweep import plan_sweep, run_sweep
from uuvnet.app.batch.table import rows_to_table
from uuvnet.app.cli.main import main
from uuvnet.app.report import make_report, mean_interval, median_interval, wilson_interval

Z95 = 1.959963984540054  # the 97.5 % point of the standard normal


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Any:
    out = tmp_path_factory.mktemp("rep")
    grid = {"fleet.n_uuvs": [6, 8], "faults.schedule": ["[]", "[{time_s = 6.0, count = 2}]"]}
    plan = plan_sweep("quick", grid, runs=2)
    return run_sweep(plan, out, workers=2, progress=False)


@pytest.fixture(scope="module")
def reported(swept, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """``uuvnet report`` of the sweep's parquet table."""
    out = tmp_path_factory.mktemp("rep_out")
    res = CliRunner().invoke(main, ["report", str(swept.results_path), "--out", str(out)])
    return out, res


def _hand_wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_wilson_interval_against_a_hand_calculation() -> None:
    for k, n in ((7, 10), (0, 5), (5, 5), (13, 40)):
        assert wilson_interval(k, n) == pytest.approx(_hand_wilson(k, n), abs=1e-9)
    # 7 of 10 by hand: centre 0.6528, half-width 0.2477 -> [0.3968, 0.8922]
    assert wilson_interval(7, 10) == pytest.approx((0.3968, 0.8922), abs=1e-4)
    # negative control: the Wald interval p +- z sqrt(p(1-p)/n) is not what we compute
    wald = 0.7 - Z95 * math.sqrt(0.21 / 10), 0.7 + Z95 * math.sqrt(0.21 / 10)
    assert wilson_interval(7, 10) != pytest.approx(wald, abs=1e-3)


def test_median_and_mean_intervals_by_hand() -> None:
    x = np.arange(1.0, 11.0)  # n = 10: the 95 % order-statistic interval is (x(2), x(9))
    assert median_interval(x) == (2.0, 9.0)
    assert median_interval(x[:5]) == (None, None)  # 5 values cannot give 95 %
    lo, hi = mean_interval(x)
    half = stats.t.ppf(0.975, 9) * x.std(ddof=1) / math.sqrt(10)
    assert (lo, hi) == pytest.approx((5.5 - half, 5.5 + half))
    assert mean_interval(np.array([3.0])) == (None, None)


def _recompute(table: Any) -> dict[tuple, dict[str, Any]]:
    """Per cell, straight from the parquet columns (pyarrow + numpy + scipy only)."""
    out: dict[tuple, dict[str, Any]] = {}
    keys = sorted(
        {(a, b) for a, b in zip(table["fleet.n_uuvs"].to_pylist(),
                                table["faults.schedule"].to_pylist(), strict=True)}
    )  # fmt: skip
    for n, sched in keys:
        mask = pc.and_(
            pc.equal(table["fleet.n_uuvs"], n), pc.equal(table["faults.schedule"], sched)
        )
        t = table.filter(mask)
        ok = np.asarray(t["success"].to_pylist(), dtype=bool)
        rdv = np.asarray(t["rendezvous_time_s"].to_pylist(), dtype=float)[ok]
        th1 = np.asarray(t["theorem1_violations"].to_pylist(), dtype=float)
        arrived = np.asarray(t["n_arrived"].to_pylist(), dtype=float)
        healthy = np.asarray(t["n_healthy"].to_pylist(), dtype=float)
        sent = np.asarray(t["messages_sent"].to_pylist(), dtype=float)
        reb = np.asarray(t["rebuilds"].to_pylist(), dtype=float)
        ready = np.asarray([x for x in t["tree_ready_s"].to_pylist() if x is not None])
        rebroadcasts = np.asarray(t["bfs_rebroadcasts"].to_pylist(), dtype=float)
        half = stats.t.ppf(0.975, len(sent) - 1) * sent.std(ddof=1) / math.sqrt(len(sent))
        out[(n, sched)] = {
            "n": t.num_rows,
            "k": int(ok.sum()),
            "wilson": _hand_wilson(int(ok.sum()), t.num_rows),
            "median_rdv": float(np.median(rdv)),
            "mean_rdv": float(rdv.mean()),
            "th1": float(th1.mean()),
            "arrived": float((arrived / healthy).mean()),
            "arrived_total": int(arrived.sum()),
            "sent": float(sent.mean()),
            "sent_ci": (sent.mean() - half, sent.mean() + half),
            "rebuilds": float(reb.mean()),
            "tree_ready": float(np.median(ready)),
            "rebroadcasts": float(rebroadcasts.mean()),
        }
    return out


def _check(cells: list[dict[str, Any]], expected: dict[tuple, dict[str, Any]]) -> None:
    assert len(cells) == len(expected)
    for c in cells:
        e = expected[(c["params"]["fleet.n_uuvs"], c["params"]["faults.schedule"])]
        s = c["stats"]
        assert s["n_runs"] == e["n"] and s["success"]["k"] == e["k"]
        assert (s["success"]["low"], s["success"]["high"]) == pytest.approx(e["wilson"])
        assert s["rendezvous_time_s"]["value"] == pytest.approx(e["median_rdv"])
        assert s["mean_rendezvous_time_s"]["value"] == pytest.approx(e["mean_rdv"])
        assert s["theorem1_violations"]["value"] == pytest.approx(e["th1"])
        assert s["arrived_fraction"]["value"] == pytest.approx(e["arrived"])
        assert s["arrived_total"] == e["arrived_total"]
        assert s["messages_sent"]["value"] == pytest.approx(e["sent"])
        lo, hi = s["messages_sent"]["low"], s["messages_sent"]["high"]
        assert (lo, hi) == pytest.approx(e["sent_ci"])
        assert s["rebuilds"]["value"] == pytest.approx(e["rebuilds"])
        assert s["tree_ready_s"]["value"] == pytest.approx(e["tree_ready"])
        assert s["bfs_rebroadcasts"]["value"] == pytest.approx(e["rebroadcasts"])


def test_report_numbers_equal_a_recomputation_from_parquet(swept, reported, tmp_path) -> None:
    table = pq.read_table(swept.results_path)
    expected = _recompute(table)
    on_disk = json.loads((reported[0] / "summary.json").read_text())["cells"]
    _check(on_disk, expected)
    report = make_report(swept.out_dir, tmp_path / "r", plots=False)  # the sweep folder
    _check(report.cells, expected)
    faulty = [c for c in report.cells if c["params"]["faults.schedule"] != "[]"]
    assert all(c["stats"]["rebuilds"]["value"] >= 1 for c in faulty)  # the faults mattered
    # negative control: plant a changed rendezvous time in the table; the report follows it
    times = table["rendezvous_time_s"].to_pylist()
    times[0] = times[0] + 1000.0
    planted = table.set_column(
        table.column_names.index("rendezvous_time_s"), "rendezvous_time_s", [times]
    )
    pq.write_table(planted, tmp_path / "planted.parquet")
    moved = make_report(tmp_path / "planted.parquet", tmp_path / "p", plots=False)
    with pytest.raises(AssertionError):
        _check(moved.cells, expected)
    _check(moved.cells, _recompute(planted))


def test_report_of_a_batch_file_matches_its_batch_summary(tmp_path) -> None:
    out = tmp_path / "b.jsonl"
    run_batch("quick", [0, 1, 2], out, workers=1, progress=False)
    report = make_report(out, tmp_path / "r", plots=False)
    assert len(report.cells) == 1 and report.params == []
    s = report.cells[0]["stats"]
    b = summarise(out)
    assert s["n_runs"] == b.n_runs and s["success"]["k"] == b.n_success
    assert s["rendezvous_time_s"]["value"] == pytest.approx(b.rendezvous_time_s.median)
    assert s["messages_sent"]["value"] == pytest.approx(b.messages_sent.mean)
    assert s["arrived_total"] == b.arrived_total and s["n_theorem1_runs"] == b.n_theorem1_runs


def _png(path: Path) -> np.ndarray:
    img = matplotlib.image.imread(path)
    return np.round(img[..., :3] * 255).astype(int)


def test_report_command_writes_markdown_and_plots(reported, tmp_path) -> None:
    out, res = reported
    assert res.exit_code == 0, res.output
    md = (out / "report.md").read_text()
    for png in ("ecdf_rendezvous_time.png", "metrics.png", "messages_by_kind.png"):
        assert f"]({png})" in md
        img = _png(out / png)
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50, png  # not blank
    assert md.count("\n| ") == 2 * (1 + 4)  # two tables: header + one row per cell
    for col in ("success", "Theorem 1", "healthy arrived", "rebuilds", "power raises",
                "messages sent", "rendezvous median", "tree ready median",
                "handshake latency median", "BFS re-broadcasts", "hop mismatches"):  # fmt: skip
        assert col in md
    assert (out / "summary.csv").read_text().count("\n") == 5
    res = CliRunner().invoke(main, ["report", str(tmp_path), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "no results.parquet or runs.jsonl" in res.output


def test_infinite_swept_values_stay_cells_of_their_own(tmp_path) -> None:
    """A swept ``inf`` (e.g. channel.bitrate_bps) is a value, not a missing one."""
    rows = [
        {"channel.bitrate_bps": b, "success": ok, "rendezvous_time_s": t, "seed": s,
         "scenario": "toy", "scenario_hash": str(b), "n_healthy": 4, "n_arrived": 4}
        for b, ok, t, s in ((math.inf, True, 10.0, 0), (math.inf, True, 12.0, 1),
                            (9600.0, True, 20.0, 0), (9600.0, False, None, 1))
    ]  # fmt: skip
    table = rows_to_table(rows, ["channel.bitrate_bps"])
    assert table["channel.bitrate_bps"].to_pylist() == [math.inf, math.inf, 9600.0, 9600.0]
    pq.write_table(table, tmp_path / "t.parquet")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no NaN arithmetic on the inf axis
        report = make_report(tmp_path / "t.parquet", tmp_path / "r")
    by = {c["params"]["channel.bitrate_bps"]: c["stats"] for c in report.cells}
    assert by[math.inf]["success"]["k"] == 2 and by[9600.0]["success"]["k"] == 1
    assert by[math.inf]["rendezvous_time_s"]["value"] == 11.0
    assert (tmp_path / "r" / "metrics.png").is_file()


# ------------------------------------------------------------------ what the data supports


def _sweep_table(tmp_path: Path) -> Path:
    """A small two-cell "sweep" table (4 successful runs), as a sweep writes it."""
    rows = [
        {"fleet.n_uuvs": n, "success": True, "rendezvous_time_s": 10.0 + s, "seed": s,
         "scenario": "toy", "scenario_hash": f"h{n}", "cell": i, "n_healthy": n,
         "n_arrived": n}
        for i, n in enumerate((6, 8)) for s in range(2)
    ]  # fmt: skip
    path = tmp_path / "good.parquet"
    pq.write_table(rows_to_table(rows, ["fleet.n_uuvs"]), path)
    return path


def _planted(table: Any, name: str) -> Any:
    """The table with one fault planted (the names are the test's ids)."""
    import pyarrow as pa

    meta = table.schema.metadata
    if name == "no success":
        return table.drop_columns(["success"])
    if name == "success as strings":
        col = pa.array([str(x).lower() for x in table["success"].to_pylist()])
        return table.set_column(table.schema.get_field_index("success"), "success", col)
    if name == "success missing in a row":
        col = pa.array([None, *table["success"].to_pylist()[1:]], type=pa.bool_())
        return table.set_column(table.schema.get_field_index("success"), "success", col)
    if name == "no rendezvous time":
        return table.drop_columns(["rendezvous_time_s"])
    if name == "rendezvous time missing for a success":
        col = pa.array([None, 11.0, 10.0, 11.0])
        i = table.schema.get_field_index("rendezvous_time_s")
        return table.set_column(i, "rendezvous_time_s", col)
    if name == "no swept column":
        return table.drop_columns(["fleet.n_uuvs"]).replace_schema_metadata(meta)
    if name == "metadata lost":  # re-saved by a tool that drops it: cells unnamed
        return table.replace_schema_metadata(None)
    if name == "metric as strings":
        col = pa.array(["5", "6", "7", "8"])
        return table.append_column("rebuilds", col)
    if name == "seed as text":
        return table.set_column(
            table.schema.get_field_index("seed"), "seed", pa.array(["0", "1", "0", "1"])
        )
    raise AssertionError(name)


PLANTED = {
    "no success": "required column 'success' is missing",
    "success as strings": "column 'success': expected booleans (true/false), found strings",
    "success missing in a row": "column 'success': missing in 1 of 4 rows",
    "no rendezvous time": "required column 'rendezvous_time_s' is missing",
    "rendezvous time missing for a success": "missing for 1 successful runs",
    "no swept column": "swept parameter column 'fleet.n_uuvs' is missing",
    "metadata lost": "rows of 2 sweep cells but no swept parameter columns",
    "metric as strings": "column 'rebuilds': expected numbers, found strings",
    "seed as text": "column 'seed': expected integers",
}


@pytest.mark.parametrize("fault", list(PLANTED))
def test_report_refuses_what_it_cannot_report_truthfully(tmp_path: Path, fault: str) -> None:
    """A table missing a required or a swept column, or with the wrong types: exit 2,
    one line naming the file and the column, nothing written."""
    good = _sweep_table(tmp_path)
    bad = tmp_path / "bad.parquet"
    pq.write_table(_planted(pq.read_table(good), fault), bad)
    res = CliRunner().invoke(main, ["report", str(bad), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"uuvnet: {bad}: "), res.output
    assert PLANTED[fault] in lines[0], res.output
    assert not (tmp_path / "r" / "report.md").exists()


def test_an_intact_table_reports_every_success(tmp_path: Path) -> None:
    """Negative control of the refusals: the table they were planted in reports 2/2 in
    each of its two cells, labelled by the swept value, not pooled."""
    report = make_report(_sweep_table(tmp_path), tmp_path / "r", plots=False)
    assert [c["label"] for c in report.cells] == ["n_uuvs=6", "n_uuvs=8"]
    assert [c["stats"]["success"]["k"] for c in report.cells] == [2, 2]


def test_lost_metadata_is_recovered_from_the_sweep_plan(tmp_path: Path) -> None:
    """A sweep folder's table without its metadata: the cells come from sweep.json next
    to it (and are refused when that names a column the table lacks)."""
    table = _planted(pq.read_table(_sweep_table(tmp_path)), "metadata lost")
    pq.write_table(table, tmp_path / "results.parquet")
    (tmp_path / "sweep.json").write_text(json.dumps({"params": ["fleet.n_uuvs"]}))
    report = make_report(tmp_path / "results.parquet", tmp_path / "r", plots=False)
    assert [c["params"] for c in report.cells] == [{"fleet.n_uuvs": 6}, {"fleet.n_uuvs": 8}]
    (tmp_path / "sweep.json").write_text(json.dumps({"params": ["channel.bitrate_bps"]}))
    with pytest.raises(ValueError, match="no column 'channel.bitrate_bps' of sweep.json"):
        make_report(tmp_path / "results.parquet", tmp_path / "r", plots=False)


def test_a_batch_file_with_success_as_strings_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "b.jsonl"
    run_batch("quick", [0, 1], out, workers=1, progress=False)
    records = [json.loads(x) for x in out.read_text().splitlines()]
    assert make_report(out, tmp_path / "ok", plots=False).cells  # negative control
    bad = tmp_path / "bad.jsonl"
    bad.write_text("".join(json.dumps({**r, "success": "true"}) + "\n" for r in records))
    res = CliRunner().invoke(main, ["report", str(bad), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "column 'success': expected booleans" in res.output
    assert len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output


def test_a_report_that_cannot_be_written_leaves_no_half_file(tmp_path: Path, monkeypatch) -> None:
    """The disk fills while the report is written (planted: half of summary.json, then
    ENOSPC): exit 1 in one line, and the previous summary.json is still whole."""
    import uuvnet.app.report as report_module
    from uuvnet.app.outputs import atomic_output

    out = tmp_path / "r"
    source = _sweep_table(tmp_path)
    make_report(source, out, plots=False)
    before = (out / "summary.json").read_text()

    def full_disk(path: Any, text: str, what: str) -> Path:
        with atomic_output(path, what) as tmp:
            tmp.write_text(text[: len(text) // 2])
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(report_module, "write_text_atomic", full_disk)
    res = CliRunner().invoke(main, ["report", str(source), "--out", str(out)])
    assert res.exit_code == 1, res.output
    assert res.output.strip().splitlines() == [
        f"uuvnet: output error: report file {out / 'summary.json'}: cannot write: "
        "No space left on device"
    ]
    assert (out / "summary.json").read_text() == before
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
