"""Reports of batches and sweeps: per-cell statistics with confidence intervals, plots
and one ``report.md``.

>>> from uuvnet.app.report import make_report
>>> report = make_report("out/sweep", "out/sweep/report")  # doctest: +SKIP

The input is a sweep folder (its ``results.parquet``), a parquet table written by a sweep,
or a JSONL batch file (``uuvnet mc``). A cell is one combination of the swept parameters
(a batch is one cell per scenario hash). Per cell: the success rate with a Wilson score
interval, medians with the distribution-free order-statistic interval
(:func:`scipy.stats.quantile_test`) and means with Student t intervals, all at
``confidence`` (0.95). Files written: ``report.md``, ``summary.csv``, ``summary.json``,
``ecdf_rendezvous_time.png``, ``metrics.png`` and ``messages_by_kind.png`` (or ``.svg``,
``.pdf`` with ``fmt``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from textwrap import fill
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.csv as pacsv  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
from scipy import stats  # noqa: E402

from uuvnet.app.batch.records import _read  # noqa: E402
from uuvnet.app.batch.table import record_row, rows_to_table, table_params  # noqa: E402
from uuvnet.app.outputs import atomic_output, writable_dir, write_text_atomic  # noqa: E402
from uuvnet.app.plotting import save_figure  # noqa: E402

#: Confidence level of every interval.
CONFIDENCE = 0.95
#: Formats the plots can be written in (matplotlib's names).
PLOT_FORMATS = ("png", "svg", "pdf")


@dataclass(frozen=True)
class Metric:
    """One reported quantity: a column, how it is summarised, and its label."""

    name: str
    column: str
    kind: str  # "rate" (Wilson), "median" (order statistics) or "mean" (t)
    label: str
    successful_only: bool = False


#: What every report shows, in order (the numbers the README quotes).
METRICS: tuple[Metric, ...] = (
    Metric("success", "success", "rate", "success rate"),
    Metric("rendezvous_time_s", "rendezvous_time_s", "median", "rendezvous time [s]", True),
    Metric("mean_rendezvous_time_s", "rendezvous_time_s", "mean", "mean rendezvous time [s]",
           True),
    Metric("theorem1_violations", "theorem1_violations", "mean", "Theorem 1 violations"),
    Metric("arrived_fraction", "arrived_fraction", "mean", "healthy UUVs arrived (fraction)"),
    Metric("rebuilds", "rebuilds", "mean", "tree rebuilds"),
    Metric("power_raises", "power_raises", "mean", "power raises"),
    Metric("tree_depth", "tree_depth", "median", "tree depth (hops)"),
    Metric("messages_sent", "messages_sent", "mean", "messages sent"),
    Metric("messages_received", "messages_received", "mean", "messages received (receptions)"),
    Metric("messages_collided", "messages_collided", "mean", "messages collided"),
    Metric("obstacle_contacts", "obstacle_contacts", "mean", "obstacle contacts"),
    # protocol timing (uuvnet/sim/handshakes.py, docs/results.md)
    Metric("tree_ready_s", "tree_ready_s", "median", "tree ready: root's start [s]"),
    Metric("encounter_latency_s", "encounter_latency_median_s", "median",
           "encounter handshake latency, run median [s]"),
    Metric("encounter_requests_per_confirmed", "encounter_requests_per_confirmed", "mean",
           "encounter requests per confirmed encounter"),
    # the mutual test's length: mover's first reading above P_e to the confirming reading
    Metric("encounter_ticks", "encounter_ticks_median", "median",
           "encounter test, run median [ticks]"),
    Metric("bfs_rebroadcasts", "bfs_rebroadcasts", "mean", "BFS re-broadcasts (re-parentings)"),
    Metric("bfs_hop_mismatches", "bfs_hop_mismatches", "mean",
           "tree hops != networkx shortest hops (UUVs)"),
)  # fmt: skip


# --------------------------------------------------------------------------- intervals


def _none_if_nan(x: float) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of ``k`` successes in ``n`` trials."""
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)


def median_interval(
    x: np.ndarray, confidence: float = CONFIDENCE
) -> tuple[float | None, float | None]:
    """Distribution-free interval of the median from order statistics (``None`` when
    there are too few values for that confidence, e.g. fewer than 6 at 95 %)."""
    if len(x) == 0:
        return None, None
    ci = stats.quantile_test(np.asarray(x, dtype=float), p=0.5).confidence_interval(confidence)
    return _none_if_nan(ci.low), _none_if_nan(ci.high)


def mean_interval(
    x: np.ndarray, confidence: float = CONFIDENCE
) -> tuple[float | None, float | None]:
    """Student t interval of the mean (``None`` with fewer than 2 values)."""
    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        return None, None
    sem = stats.sem(x)
    if sem == 0:
        return float(x.mean()), float(x.mean())
    lo, hi = stats.t.interval(confidence, len(x) - 1, loc=x.mean(), scale=sem)
    return float(lo), float(hi)


# --------------------------------------------------------------------------- loading


def load_results(source: str | Path) -> tuple[pa.Table, list[str]]:
    """The runs table and the columns that define a cell.

    ``source``: a sweep folder, its ``results.parquet`` or a JSONL file (batch or sweep
    ``runs.jsonl``). For a batch without swept parameters the cell is the scenario hash.
    """
    path = Path(source)
    if path.is_dir():
        if (path / "results.parquet").is_file():
            path = path / "results.parquet"
        elif (path / "runs.jsonl").is_file():
            path = path / "runs.jsonl"
        else:
            raise FileNotFoundError(f"{path}: no results.parquet or runs.jsonl in this folder")
    if path.exists() and not path.is_file():  # a pipe or a device would be read for ever
        raise ValueError(f"{path}: not a regular file, so not a results file")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if path.suffix == ".parquet":
        table = pq.read_table(path)
        params = table_params(table)
    elif path.suffix == ".jsonl":
        records, _ = _read(path)
        latest: dict[Any, dict[str, Any]] = {}
        for r in records:
            key = (r.get("scenario_hash"), json.dumps(r.get("params") or {}, sort_keys=True))
            latest[(*key, int(r["seed"]))] = r
        params = list(dict.fromkeys(k for r in latest.values() for k in r.get("params") or {}))
        table = rows_to_table([record_row(r) for r in latest.values()], params)
    else:
        raise ValueError(f"{path}: expected a sweep folder, a .parquet table or a .jsonl file")
    if table.num_rows == 0:
        raise ValueError(f"{path}: no runs in this file")
    params = _cell_columns(table, params, path)
    check_results(table, params, path)
    return table, params


class ResultsError(ValueError):
    """A results table the report cannot summarise truthfully; the message names the
    file, the column and what is wrong with it."""


#: Columns every report needs: what a cell's numbers are made of.
REQUIRED_COLUMNS = ("success", "rendezvous_time_s", "seed")


def _cell_columns(table: pa.Table, params: list[str], path: Path) -> list[str]:
    """The columns that tell the cells apart; refuses a table whose cells cannot be told
    apart (they would be pooled as "all runs")."""
    names = set(table.column_names)
    missing = [k for k in params if k not in names]
    if missing:
        raise ResultsError(
            f"{path}: swept parameter column {missing[0]!r} is missing (the table names "
            f"{', '.join(map(repr, params))} as swept); without it cells would be pooled"
        )
    if params:
        return params
    if "cell" in names and len(set(table.column("cell").to_pylist())) > 1:
        from_plan = _plan_params(path)
        lost = [k for k in from_plan if k not in names]
        if from_plan and not lost:
            return from_plan
        what = f"column {lost[0]!r} of sweep.json" if lost else "swept parameter columns"
        raise ResultsError(
            f"{path}: rows of {len(set(table.column('cell').to_pylist()))} sweep cells but "
            f"no {what}; without them cells would be pooled (report the sweep folder, or "
            "its runs.jsonl)"
        )
    if "scenario_hash" not in names:
        raise ResultsError(
            f"{path}: no column 'scenario_hash' and no swept parameter columns: the runs "
            "cannot be told apart by scenario, so they would be pooled"
        )
    if len(set(table.column("scenario_hash").to_pylist())) > 1:
        return ["scenario_hash"]
    return []


def _plan_params(path: Path) -> list[str]:
    """The swept keys of the ``sweep.json`` next to a results table ([] if none)."""
    plan = path.with_name("sweep.json")
    try:
        doc = json.loads(plan.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    params = doc.get("params") if isinstance(doc, dict) else None
    return [str(k) for k in params] if isinstance(params, list) else []


def _kind(t: pa.DataType) -> str:
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return "strings"
    if pa.types.is_boolean(t):
        return "booleans"
    if pa.types.is_integer(t) or pa.types.is_floating(t):
        return "numbers"
    return str(t)


def _is_number(t: pa.DataType) -> bool:
    return pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_null(t)


def check_results(table: pa.Table, params: Sequence[str], path: str | Path) -> None:
    """Refuse a table the report would summarise wrongly (:class:`ResultsError`, one
    line): a required column missing, ``success`` not booleans or missing in some rows,
    a successful run without a rendezvous time, a metric column that is not numbers."""
    names = set(table.column_names)
    for col in REQUIRED_COLUMNS:
        if col not in names:
            raise ResultsError(f"{path}: required column {col!r} is missing")
    success = table.column("success")
    if not pa.types.is_boolean(success.type):
        raise ResultsError(
            f"{path}: column 'success': expected booleans (true/false), found {_kind(success.type)}"
        )
    if success.null_count:
        raise ResultsError(
            f"{path}: column 'success': missing in {success.null_count} of {table.num_rows} rows"
        )
    if not pa.types.is_integer(table.column("seed").type):
        raise ResultsError(
            f"{path}: column 'seed': expected integers, found {_kind(table.column('seed').type)}"
        )
    numeric = {m.column for m in METRICS if m.kind != "rate"}
    for col in sorted(numeric & names):
        t = table.column(col).type
        if not _is_number(t):
            raise ResultsError(f"{path}: column {col!r}: expected numbers, found {_kind(t)}")
    rdv = table.column("rendezvous_time_s").to_pylist()
    ok = success.to_pylist()
    lacking = sum(
        1 for s, t in zip(ok, rdv, strict=True) if s and (t is None or not math.isfinite(t))
    )
    if lacking:
        raise ResultsError(
            f"{path}: column 'rendezvous_time_s': missing for {lacking} successful runs"
        )


# --------------------------------------------------------------------------- per cell


def _values(rows: list[dict[str, Any]], column: str) -> np.ndarray:
    v = [r.get(column) for r in rows]
    return np.asarray([float(x) for x in v if x is not None and math.isfinite(float(x))])


def summarise_cell(rows: list[dict[str, Any]], confidence: float = CONFIDENCE) -> dict:
    """Every :data:`METRICS` entry of one cell's rows: value, interval, n."""
    out: dict[str, Any] = {"n_runs": len(rows)}
    ok = [r for r in rows if r.get("success") is True]
    for m in METRICS:
        if m.kind == "rate":
            k, n = len(ok), len(rows)
            lo, hi = wilson_interval(k, n, confidence) if n else (None, None)
            out[m.name] = {"k": k, "n": n, "value": k / n if n else None, "low": lo, "high": hi}
            continue
        x = _values(ok if m.successful_only else rows, m.column)
        if m.kind == "median":
            value = float(np.median(x)) if len(x) else None
            lo, hi = median_interval(x, confidence)
        else:
            value = float(x.mean()) if len(x) else None
            lo, hi = mean_interval(x, confidence)
        out[m.name] = {"n": int(len(x)), "value": value, "low": lo, "high": hi}
    out["n_theorem1_runs"] = sum((r.get("theorem1_violations") or 0) > 0 for r in rows)
    out["arrived_total"] = int(sum(r.get("n_arrived") or 0 for r in rows))
    out["healthy_total"] = int(sum(r.get("n_healthy") or 0 for r in rows))
    out["n_errors"] = sum(r.get("error") is not None for r in rows)
    return out


def _message_kinds(table: pa.Table, which: str) -> list[str]:
    prefix = f"{which}_"
    return [c[len(prefix) :] for c in table.column_names if c.startswith(prefix)]


@dataclass
class Report:
    """What :func:`make_report` computed and wrote."""

    params: list[str]
    cells: list[dict[str, Any]]  # {"params": {...}, "label": str, "stats": summarise_cell}
    files: dict[str, Path]
    source: Path


def cell_rows(table: pa.Table, params: Sequence[str]) -> list[tuple[dict, list[dict]]]:
    """``(params of the cell, its rows)`` in order of first appearance."""
    groups: dict[str, tuple[dict, list[dict]]] = {}
    for r in table.to_pylist():
        p = {k: r.get(k) for k in params}
        groups.setdefault(json.dumps(p, sort_keys=True, default=str), (p, []))[1].append(r)
    return list(groups.values())


def _short(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def _label(params: dict[str, Any], varying: Sequence[str]) -> str:
    return ", ".join(f"{_short(k)}={params[k]}" for k in varying) or "all runs"


def make_report(
    source: str | Path,
    out_dir: str | Path,
    confidence: float = CONFIDENCE,
    plots: bool = True,
    fmt: str = "png",
) -> Report:
    """Summarise ``source`` (see :func:`load_results`) per cell and write the report
    (``plots=False``: the numbers and report.md only, no figures; ``fmt``: the figures'
    format, png, svg or pdf)."""
    if fmt not in PLOT_FORMATS:
        raise ValueError(f"format {fmt!r}: choose one of {', '.join(PLOT_FORMATS)}")
    out = writable_dir(out_dir, "report folder")  # before the (slow) reading
    table, params = load_results(source)
    groups = cell_rows(table, params)
    varying = [k for k in params if len({json.dumps(p[k], default=str) for p, _ in groups}) > 1]
    cells = [
        {"params": p, "label": _label(p, varying), "stats": summarise_cell(rows, confidence)}
        for p, rows in groups
    ]
    files: dict[str, Path] = {}
    files["summary.json"] = write_text_atomic(
        out / "summary.json",
        json.dumps(
            {"source": str(source), "params": params, "confidence": confidence, "cells": cells},
            indent=1,
            default=str,
        )
        + "\n",
        "report file",
    )
    files["summary.csv"] = out / "summary.csv"
    with atomic_output(files["summary.csv"], "report file") as tmp:
        pacsv.write_csv(_summary_table(cells, params), tmp)
    if plots:
        files["ecdf"] = _plot_ecdf(groups, varying, out / f"ecdf_rendezvous_time.{fmt}")
        files["metrics"] = _plot_metrics(cells, varying, out / f"metrics.{fmt}", confidence)
        files["messages"] = _plot_messages(table, groups, varying, out / f"messages_by_kind.{fmt}")
    report = Report(params, cells, files, Path(source))
    files["report.md"] = write_text_atomic(
        out / "report.md", _markdown(report, table, varying, confidence, plots), "report file"
    )
    return report


def _summary_table(cells: list[dict[str, Any]], params: Sequence[str]) -> pa.Table:
    rows = []
    for c in cells:
        row: dict[str, Any] = {k: c["params"][k] for k in params}
        row["n_runs"] = c["stats"]["n_runs"]
        for m in METRICS:
            s = c["stats"][m.name]
            row[m.name] = s["value"]
            row[f"{m.name}_low"] = s["low"]
            row[f"{m.name}_high"] = s["high"]
        rows.append(row)
    return rows_to_table(rows, params)


# --------------------------------------------------------------------------- plots


def _colours(n: int) -> list[Any]:
    cmap = plt.get_cmap("viridis" if n > 10 else "tab10")
    return [cmap(i / max(1, n - 1)) if n > 10 else cmap(i) for i in range(n)]


def _plot_ecdf(groups: list[tuple[dict, list[dict]]], varying: Sequence[str], path: Path) -> Path:
    """Fraction of a cell's runs at rendezvous by time t (runs that failed never get
    there, so a curve ends at the success rate)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=120)
    styles = ("-", "--", "-.", ":")  # cells with equal curves stay distinguishable
    for j, ((p, rows), colour) in enumerate(zip(groups, _colours(len(groups)), strict=True)):
        t = np.sort(_values([r for r in rows if r.get("success") is True], "rendezvous_time_s"))
        if len(t) == 0:
            continue
        y = np.arange(1, len(t) + 1) / len(rows)
        ax.step(np.concatenate([[0.0], t]), np.concatenate([[0.0], y]), where="post",
                color=colour, linestyle=styles[j % len(styles)], linewidth=2.2 - 0.3 * (j % 4),
                label=f"{_label(p, varying)} (n={len(rows)})")  # fmt: skip
    ax.set_xlabel("rendezvous time t [s]")
    ax.set_ylabel("fraction of runs at rendezvous by t")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title("Empirical CDF of the rendezvous time per cell")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    try:
        save_figure(fig, path, "report file", path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def _numeric(values: list[Any]) -> bool:
    """Finite numbers only (a value such as inf makes the axis categorical)."""
    return all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values
    )


def metric_varies(m: Metric, cells: list[dict[str, Any]]) -> bool:
    """Whether metric ``m`` takes more than one value in the data: its value differs
    between cells, or some cell's runs differ (a success rate strictly between 0 and 1,
    an interval wider than a point)."""
    values = {json.dumps(c["stats"][m.name]["value"]) for c in cells}
    if len(values) > 1:
        return True
    for c in cells:
        s = c["stats"][m.name]
        if m.kind == "rate":
            if 0 < s["k"] < s["n"]:
                return True
        elif s["low"] is not None and s["high"] is not None and s["high"] > s["low"]:
            return True
    return False


def _plot_metrics(
    cells: list[dict[str, Any]], varying: Sequence[str], path: Path, confidence: float
) -> Path:
    """Write :func:`metrics_figure` to ``path`` (its suffix names the format)."""
    fig = metrics_figure(cells, varying, confidence)
    try:
        save_figure(fig, path, "report file", path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def metrics_figure(
    cells: list[dict[str, Any]], varying: Sequence[str], confidence: float = CONFIDENCE
) -> Any:
    """Every metric that varies (:func:`metric_varies`; the constant ones are named under
    the plots) against the first varying parameter, one series per combination of the
    others, with its interval as error bars. Lines join numeric x values only; a
    categorical x (or a single cell) gets markers alone."""
    x_key = varying[0] if varying else None
    series: dict[str, list[dict[str, Any]]] = {}
    for c in cells:
        rest = {k: c["params"][k] for k in varying if k != x_key}
        series.setdefault(_label(rest, list(rest)) if rest else "", []).append(c)
    xs_all = [c["params"][x_key] for c in cells] if x_key else []
    numeric = bool(x_key) and _numeric(xs_all)
    categories = list(dict.fromkeys(json.dumps(v, default=str) for v in xs_all)) or ["all"]
    shown = [m for m in METRICS if metric_varies(m, cells)]
    constant = [m for m in METRICS if m not in shown]
    n = len(shown)
    ncols = min(3, max(1, n))
    nrows = max(1, math.ceil(n / ncols))
    same = [f"{m.label} = {_fmt(cells[0]['stats'][m.name]['value'])}" for m in constant
            if cells[0]["stats"][m.name]["value"] is not None]  # fmt: skip
    empty = [m.label for m in constant if cells[0]["stats"][m.name]["value"] is None]
    note = "\n".join(
        fill(text, 40 * ncols)
        for text in (
            f"The same in every run (not drawn): {'; '.join(same)}." if same else "",
            f"No values (not drawn): {'; '.join(empty)}." if empty else "",
        )
        if text
    )
    note_in = 0.17 * (note.count("\n") + 1) + 0.1 if note else 0.0  # inches under the plots
    height = 3.0 * nrows + 0.9 + note_in
    fig, axes = plt.subplots(nrows, ncols, figsize=(4 * ncols, height), dpi=110, squeeze=False)
    colours = _colours(len(series))
    span = np.ptp([float(v) for v in xs_all]) if numeric and xs_all else float(len(categories))
    dodge = 0.012 * (span or 1.0)  # series side by side, so equal values stay visible
    for ax, m in zip(axes.flat, shown, strict=False):
        for j, ((name, cs), colour) in enumerate(zip(series.items(), colours, strict=True)):
            shift = (j - (len(series) - 1) / 2) * dodge
            if numeric:
                xs = np.asarray([float(c["params"][x_key]) for c in cs]) + shift
            elif x_key:
                xs = shift + np.asarray(
                    [categories.index(json.dumps(c["params"][x_key], default=str)) for c in cs]
                )
            else:
                xs = np.zeros(len(cs)) + shift
            v = np.asarray([_nan(c["stats"][m.name]["value"]) for c in cs])
            lo = np.asarray([_nan(c["stats"][m.name]["low"]) for c in cs])
            hi = np.asarray([_nan(c["stats"][m.name]["high"]) for c in cs])
            err = np.vstack([np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)])
            err = np.nan_to_num(err)
            order = np.argsort(xs)
            ax.errorbar(xs[order], v[order], yerr=err[:, order], marker="o", capsize=3,
                        linestyle="-" if numeric else "none", color=colour,
                        label=name or None)  # fmt: skip
        ax.set_title(f"{m.label} ({m.kind})", fontsize=9)
        if m.kind == "rate" or m.name == "arrived_fraction":
            ax.set_ylim(-0.03, 1.05)
        ax.grid(alpha=0.3)
        if x_key:
            ax.set_xlabel(x_key, fontsize=8)
        if numeric and len(set(xs_all)) <= 12:
            ticks = sorted({float(v) for v in xs_all})
            ax.set_xticks(ticks, [f"{v:g}" for v in ticks], fontsize=8)
        elif not numeric:
            ax.set_xticks(range(len(categories)), categories, fontsize=7)
            ax.set_xlim(-0.6, len(categories) - 0.4)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    if not shown:
        axes.flat[0].set_visible(True)
        axes.flat[0].set_axis_off()
        axes.flat[0].text(0.5, 0.5, "no metric varies", ha="center", va="center")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if labels:
        fig.legend(handles, labels, loc="upper right", fontsize=8, ncol=min(4, len(labels)))
    pct = round(100 * confidence)
    fig.suptitle(
        f"Per cell: value and {pct} % interval (rate: Wilson; median: order statistics; mean: t)",
        fontsize=10,
        x=0.02,
        ha="left",
    )
    if note:
        fig.text(0.02, 0.05 / height, note, fontsize=7, va="bottom", ha="left")
    fig.tight_layout(rect=(0, note_in / height, 1, 1 - 0.35 / height))
    return fig


def _nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


def _plot_messages(
    table: pa.Table, groups: list[tuple[dict, list[dict]]], varying: Sequence[str], path: Path
) -> Path:
    """Mean messages sent and received (receptions) per run, by kind, one bar per cell."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), dpi=110)
    for ax, which in zip(axes, ("messages_sent", "messages_received"), strict=True):
        kinds = _message_kinds(table, which)
        means = np.asarray(
            [[_values(rows, f"{which}_{k}").mean() if rows else 0 for k in kinds]
             for _, rows in groups]
        )  # fmt: skip
        keep = [i for i, _ in enumerate(kinds) if means.size and np.nanmax(means[:, i]) > 0]
        kinds = [kinds[i] for i in keep]
        width = 0.8 / max(1, len(groups))
        x = np.arange(len(kinds))
        for j, ((p, _), colour) in enumerate(zip(groups, _colours(len(groups)), strict=True)):
            ax.bar(x + (j - (len(groups) - 1) / 2) * width, means[j, keep] if kinds else [],
                   width, color=colour, label=_label(p, varying))  # fmt: skip
        ax.set_xticks(x, [k.replace("_", " ") for k in kinds], rotation=30, ha="right")
        ax.set_ylabel("mean per run")
        ax.set_title(which.replace("_", " ") + " by kind", fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=8)
    fig.tight_layout()
    try:
        save_figure(fig, path, "report file", path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


# --------------------------------------------------------------------------- markdown


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}g}"


def _with_ci(s: dict[str, Any], digits: int = 3) -> str:
    if s["value"] is None:
        return "-"
    ci = "" if s["low"] is None else f" [{_fmt(s['low'], digits)}, {_fmt(s['high'], digits)}]"
    return f"{_fmt(s['value'], digits)}{ci}"


def _markdown(
    report: Report, table: pa.Table, varying: Sequence[str], confidence: float, plots: bool
) -> str:
    pct = round(100 * confidence)
    names = (
        sorted(set(table.column("scenario").to_pylist()), key=str)
        if "scenario" in (table.column_names)
        else ["(unnamed scenario)"]
    )
    lines = [
        f"# Report: {', '.join(map(str, names))}",
        "",
        f"Source: `{report.source}`, {table.num_rows} runs in {len(report.cells)} cells"
        + (f"; swept: {', '.join(f'`{k}`' for k in report.params)}." if report.params else "."),
        "",
        f"Intervals at {pct} %: success rate, Wilson score interval; medians, order-statistic "
        "interval (none with too few runs); means, Student t interval. Rendezvous times are "
        "of the successful runs. Healthy arrived is the mean per-run fraction of healthy "
        "UUVs that reached the root (totals in brackets).",
        "",
    ]
    header = [*(f"`{k}`" for k in report.params), "runs", "success", "rendezvous median [s]",
              "rendezvous mean [s]", "Theorem 1 violations (runs)", "healthy arrived",
              "rebuilds", "power raises", "messages sent", "received", "tree depth"]  # fmt: skip
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "---|" * len(header))
    for c in report.cells:
        s = c["stats"]
        succ = s["success"]
        row = [
            *(str(c["params"][k]) for k in report.params),
            str(s["n_runs"]),
            f"{succ['k']}/{succ['n']} = {_with_ci(succ, 3)}",
            _with_ci(s["rendezvous_time_s"], 4),
            _with_ci(s["mean_rendezvous_time_s"], 4),
            f"{_with_ci(s['theorem1_violations'])} ({s['n_theorem1_runs']})",
            f"{_with_ci(s['arrived_fraction'])} ({s['arrived_total']}/{s['healthy_total']})",
            _with_ci(s["rebuilds"]),
            _with_ci(s["power_raises"]),
            _with_ci(s["messages_sent"], 4),
            _with_ci(s["messages_received"], 4),
            _with_ci(s["tree_depth"]),
        ]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Protocol timing and the tree: the time the root starts Algorithm 2 (the "
              "tree is ready), each run's median encounter handshake latency (first request "
              "to confirmation), requests per confirmed encounter, each run's median "
              "encounter test in ticks (the mover's first reading above P_e to the target's "
              "confirming reading), receptions lost to "
              "collisions, BFS re-broadcasts (a UUV's hop-count floods beyond its first) and "
              "UUVs whose tree hop count differs from networkx's shortest path (first tree).",
              ""]  # fmt: skip
    header = [*(f"`{k}`" for k in report.params), "tree ready median [s]",
              "handshake latency median [s]", "requests / encounter",
              "encounter test median [ticks]", "collided",
              "BFS re-broadcasts", "hop mismatches"]  # fmt: skip
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "---|" * len(header))
    for c in report.cells:
        s = c["stats"]
        row = [
            *(str(c["params"][k]) for k in report.params),
            _with_ci(s["tree_ready_s"], 4),
            _with_ci(s["encounter_latency_s"]),
            _with_ci(s["encounter_requests_per_confirmed"]),
            _with_ci(s["encounter_ticks"]),
            _with_ci(s["messages_collided"], 4),
            _with_ci(s["bfs_rebroadcasts"]),
            _with_ci(s["bfs_hop_mismatches"]),
        ]
        lines.append("| " + " | ".join(row) + " |")
    n_err = sum(c["stats"]["n_errors"] for c in report.cells)
    if n_err:
        lines += ["", f"{n_err} runs raised an error (counted as failures)."]
    if plots:
        lines += [
            "",
            "## Rendezvous time",
            "",
            f"![ECDF of the rendezvous time]({report.files['ecdf'].name})",
            "",
            "## Metrics per cell" + (f" against `{varying[0]}`" if varying else ""),
            "",
            f"![metrics]({report.files['metrics'].name})",
            "",
            "## Messages by kind",
            "",
            f"![messages by kind]({report.files['messages'].name})",
        ]
    lines += ["", "Numbers: `summary.csv`, `summary.json`.", ""]
    return "\n".join(lines)
