"""The paper's Figures 5-13 in one go: a fault-free run, a discard run and a waypoint run
of one scenario with one seed, drawn by :mod:`uuvnet.app.plotting`, with an index.

>>> from uuvnet.app.figures import make_paper_figures
>>> made = make_paper_figures("paper", "out/figures", seed=0)  # doctest: +SKIP

The fault variants are the scenario's siblings ``NAME-discard`` and ``NAME-waypoint`` when
they exist (``paper-discard.toml``, ``paper-waypoint.toml``); otherwise the scenario with
the paper's faults (sections 5.1, 5.2): half the fleet (never the root) breaks at 20 s,
dead and discarded, or static beacons used as waypoints (docs/model.md §8, §9).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt

from uuvnet.app.outputs import writable_dir, write_text_atomic
from uuvnet.app.plotting import FORMATS, draw, figure_time, from_result, save_figure
from uuvnet.app.scenarios import ScenarioError, load_scenario_with_path
from uuvnet.core.config import Scenario
from uuvnet.core.observe import Observer
from uuvnet.sim.simulation import Simulation

#: Paper 5.1, 5.2: when the faults happen.
FAULT_TIME_S = 20.0

#: (figure number, variant, figure kind, caption), in the paper's order.
PAPER_FIGURES: tuple[tuple[int, str, str, str], ...] = (
    (5, "no faults", "initial", "Initial positions of the UUVs and the initial tree T"),
    (6, "no faults", "t20", "Manoeuvres until t = 20 s, no faults"),
    (7, "no faults", "trajectories", "Trajectories until rendezvous, no faults"),
    (8, "no faults", "final", "Final positions, no faults"),
    (9, "discard", "t20", "The broken UUVs and the tree rebuilt after the fault (discard)"),
    (10, "discard", "trajectories", "Trajectories until rendezvous, broken UUVs discarded"),
    (11, "discard", "final", "Final positions, broken UUVs discarded"),
    (12, "waypoint", "trajectories", "Trajectories until rendezvous, broken UUVs as waypoints"),
    (13, "waypoint", "final", "Final positions, broken UUVs as waypoints"),
)


@dataclass(frozen=True)
class MadeFigure:
    """One written figure."""

    number: int
    variant: str
    which: str
    caption: str
    path: Path
    scenario: str
    seed: int
    time_s: float


def _fault_overrides(sc: Scenario, approach: str) -> dict[str, Any]:
    kind = "dead" if approach == "discard" else "static_beacon"
    schedule = [
        {"time_s": FAULT_TIME_S, "kind": kind, "count": sc.fleet.n_uuvs // 2,
         "include_root": False}
    ]  # fmt: skip
    return {"faults.approach": approach, "faults.schedule": schedule}


def variants(
    scenario: str | Path, overrides: Mapping[str, Any] | None = None
) -> dict[str, tuple[Scenario, Path]]:
    """The three scenarios of the figure set (fault-free, discard, waypoint)."""
    ov = dict(overrides or {})
    base, path = load_scenario_with_path(scenario, ov)
    if base.faults.schedule:
        raise ScenarioError(
            f"{path.name}: faults.schedule is not empty: give the fault-free scenario "
            "(the discard and waypoint runs are derived from it)"
        )
    out = {"no faults": (base, path)}
    for approach in ("discard", "waypoint"):
        sibling = path.with_name(f"{path.stem}-{approach}.toml")
        if sibling.is_file():
            out[approach] = load_scenario_with_path(sibling, ov)
        else:
            out[approach] = load_scenario_with_path(
                path, {**ov, **_fault_overrides(base, approach)}
            )
    return out


def make_paper_figures(
    scenario: str | Path,
    out_dir: str | Path,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    fmt: str = "png",
    observe: Callable[[str, Scenario], Sequence[Observer]] | None = None,
) -> list[MadeFigure]:
    """Run the three variants with ``seed`` and write Figures 5-13 (as ``fmt``: png, svg
    or pdf) and ``index.md``. ``observe(variant, scenario)`` gives extra observers for a
    variant's run (the command line's progress line)."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: choose one of {', '.join(FORMATS)}")
    out = writable_dir(out_dir, "figures folder")  # before the three runs
    runs = {}
    for name, (sc, path) in variants(scenario, overrides).items():
        extra = list(observe(name, sc)) if observe is not None else []
        result = Simulation(sc, seed, base_dir=path.parent, observers=extra).run()
        runs[name] = (from_result(result), result)
    made = []
    for number, variant, which, caption in PAPER_FIGURES:
        data, result = runs[variant]
        fig = draw(data, which)
        p = out / f"fig{number:02d}_{variant.replace(' ', '_')}_{which}.{fmt}"
        try:
            save_figure(fig, p, "figure", fmt)
        finally:
            plt.close(fig)
        made.append(
            MadeFigure(number, variant, which, caption, p, result.setup.scenario,
                       int(result.setup.seed), _figure_time(data, which))
        )  # fmt: skip
    _write_index(out / "index.md", made, runs)
    return made


def _figure_time(data: Any, which: str) -> float:
    return float(data.times[figure_time(data, which)[1]])


def _write_index(path: Path, made: list[MadeFigure], runs: dict[str, Any]) -> None:
    lines = ["# The paper's Figures 5-13", ""]
    lines += ["| run | scenario | seed | rendezvous | time [s] | broken UUVs | rebuilds |"]
    lines += ["|---|---|---|---|---|---|---|"]
    for name, (_, result) in runs.items():
        s = result.summary
        rdv = s["rendezvous_time_s"]
        lines.append(
            f"| {name} | {s['scenario']} | {s['seed']} | {'yes' if s['success'] else 'no'} | "
            f"{'-' if rdv is None else f'{rdv:.1f}'} | {len(s.get('faulty') or {})} | "
            f"{s['rebuilds']} |"
        )
    lines.append("")
    for m in made:
        lines += [
            f"## Figure {m.number}: {m.caption}",
            "",
            f"`{m.scenario}`, seed {m.seed}, drawn at t = {m.time_s:.1f} s.",
            "",
            f"![Figure {m.number}]({m.path.name})",
            "",
        ]
    write_text_atomic(path, "\n".join(lines), "index")
