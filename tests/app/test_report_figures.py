"""``metrics.png`` of ``uuvnet report`` (issue 18, item 7): only metrics that vary are
drawn, and no line joins categorical x values; ``--format`` for the report's figures.
Read back from matplotlib's own artists (axes titles, the errorbar containers' lines)."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from uuvnet.app import report as report_mod
from uuvnet.app.batch.table import rows_to_table
from uuvnet.app.cli.main import main
from uuvnet.app.report import METRICS, make_report, metrics_figure, summarise_cell


def _cells(xs: list, key: str = "channel.mac") -> list[dict]:
    """Two runs per cell: rendezvous time differs by cell, Theorem 1 violations are 0
    and tree depth is 3 everywhere, success is 1 of 2 only in the last cell."""
    cells = []
    for i, x in enumerate(xs):
        last = i == len(xs) - 1
        rows = [
            {"success": True, "rendezvous_time_s": 10.0 + 5 * i + s, "theorem1_violations": 0,
             "tree_depth": 3, "n_healthy": 4, "n_arrived": 4, "arrived_fraction": 1.0}
            for s in range(2)
        ]  # fmt: skip
        if last:
            rows[1]["success"] = False
        cells.append({"params": {key: x}, "label": str(x), "stats": summarise_cell(rows)})
    return cells


def _drawn(fig) -> dict[str, object]:
    """Metric label -> its axes, for every visible panel."""
    out = {}
    for ax in fig.axes:
        if ax.get_visible() and ax.get_title():
            out[ax.get_title().rsplit(" (", 1)[0]] = ax
    return out


def _joined(ax) -> bool:
    """Whether any errorbar series draws a line between its points."""
    return any(c.lines[0].get_linestyle() not in ("None", "none", "") for c in ax.containers)


def test_only_metrics_that_vary_are_drawn():
    fig = metrics_figure(_cells(["aloha", "csma", "none"]), ["channel.mac"])
    try:
        drawn = _drawn(fig)
        label = {m.name: m.label for m in METRICS}
        assert label["rendezvous_time_s"] in drawn  # differs between cells
        assert label["success"] in drawn  # 1 of 2 in one cell
        assert label["theorem1_violations"] not in drawn  # 0 in every run
        assert label["tree_depth"] not in drawn  # 3 in every run
        notes = " ".join(t.get_text() for t in fig.texts)
        assert "Theorem 1 violations = 0" in notes  # named, not silently dropped
    finally:
        plt.close(fig)


def test_negative_control_every_metric_drawn(monkeypatch):
    monkeypatch.setattr(report_mod, "metric_varies", lambda m, cells: True)
    fig = metrics_figure(_cells(["aloha", "csma"]), ["channel.mac"])
    try:
        assert len(_drawn(fig)) == len(METRICS)  # the old figure: constants drawn too
    finally:
        plt.close(fig)


@pytest.mark.parametrize("xs", [["aloha", "csma", "none"], [math.inf, 9600.0], None])
def test_categories_get_markers_not_lines(xs):
    cells = _cells(xs or ["only"])
    fig = metrics_figure(cells, ["channel.mac"] if xs else [])
    try:
        panels = list(_drawn(fig).values())
        assert panels and not any(_joined(ax) for ax in panels)
        # markers are drawn: one point per cell
        assert all(len(ax.containers[0].lines[0].get_xdata()) == len(cells) for ax in panels)
    finally:
        plt.close(fig)


def test_numeric_x_is_joined_by_lines():
    """Negative control of the line check: a numeric x keeps its lines."""
    fig = metrics_figure(_cells([1400.0, 1500.0, 1600.0], "c"), ["c"])
    try:
        assert all(_joined(ax) for ax in _drawn(fig).values())
    finally:
        plt.close(fig)


@pytest.fixture
def table_file(tmp_path):
    rows = [
        {"channel.mac": mac, "success": True, "rendezvous_time_s": t, "seed": s,
         "scenario": "toy", "scenario_hash": mac, "n_healthy": 4, "n_arrived": 4}
        for mac, t, s in (("aloha", 10.0, 0), ("aloha", 12.0, 1), ("none", 20.0, 0),
                          ("none", 21.0, 1))
    ]  # fmt: skip
    path = tmp_path / "t.parquet"
    pq.write_table(rows_to_table(rows, ["channel.mac"]), path)
    return path


@pytest.mark.parametrize("fmt,magic", [("svg", b"<?xml"), ("pdf", b"%PDF-")])
def test_report_format(table_file, tmp_path, fmt, magic):
    out = tmp_path / "r"
    res = CliRunner().invoke(main, ["report", str(table_file), "--out", str(out), "--format", fmt])
    assert res.exit_code == 0, res.output
    md = (out / "report.md").read_text()
    for name in ("ecdf_rendezvous_time", "metrics", "messages_by_kind"):
        assert (out / f"{name}.{fmt}").read_bytes().startswith(magic)
        assert f"]({name}.{fmt})" in md
        assert not (out / f"{name}.png").exists()


def test_report_bad_format_is_one_line(table_file, tmp_path):
    res = CliRunner().invoke(
        main, ["report", str(table_file), "--out", str(tmp_path / "r"), "--format", "tiff"]
    )
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1
    assert "--format" in res.output and not (tmp_path / "r").exists()
    with pytest.raises(ValueError, match="format"):
        make_report(table_file, tmp_path / "r2", fmt="jpeg")
