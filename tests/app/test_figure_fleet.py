"""Figures that show the fleet (issue 18, item 7): Figure 9 and the ``final`` figure read
back from matplotlib's own artists. Every drawn tree edge joins two UUVs that could hear
each other when the tree was built (at most the hearing range at the power of that
moment), every UUV marker lies inside its axes, and UUVs gathered at the root are counted
in the title and drawn again in a zoomed panel."""

from __future__ import annotations

import re

import matplotlib.pyplot as plt
import numpy as np
import pytest
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Path3DCollection

from uuvnet.app import plotting
from uuvnet.app.figures import PAPER_FIGURES, variants
from uuvnet.app.plotting import PlotData, draw, from_result
from uuvnet.core.observe import UUVStatus
from uuvnet.physics.links import heard_range
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.sim.simulation import Simulation

#: Seed 3: the tree rebuilt after the fault (33.0 s, nominal power) drawn on the fleet at
#: the fault (20.1 s), as the old code did, has an edge of 14.7 m > the 10 m range.
# the negative control needs a fleet that moved between the fault and the rebuilt tree
# (seed 3 did before issue 17's protocol; now its rebuild follows the fault closely)
SEED = 6
TOL_M = 0.05  # positions of a tick against the tree's own instant


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in ("no faults", "discard"):
        sc, path = variants("paper")[name]
        result = Simulation(sc, SEED, base_dir=path.parent).run()
        out[name] = (sc, result, from_result(result))
    return out


def _range_at(sc, result, t: float) -> float:
    """Hearing range (noise-free eq 5 at P_thres) at the highest power adopted by ``t``."""
    signal = SignalModel(sc.signal)
    p0 = max(
        [sc.signal.p0_db]
        + [e.data["p0_db"] for e in result.events if e.kind == "power_raised" and e.t <= t]
    )
    return float(heard_range(signal, thresholds(signal, sc.fleet).p_thres_db, p0))


def _axes3d(fig) -> list:
    return [ax for ax in fig.axes if ax.name == "3d"]


def _limits(ax) -> np.ndarray:
    return np.array([sorted(ax.get_xlim()), sorted(ax.get_ylim()), sorted(ax.get_zlim())])


def _markers(ax) -> np.ndarray:
    """Every scatter point of the axes (UUVs, root, path circles, start/end marks)."""
    pts = [
        np.column_stack([np.asarray(v, dtype=float) for v in c._offsets3d])
        for c in ax.collections
        if isinstance(c, Path3DCollection)
    ]
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _tree_edges(ax) -> list[tuple[float, np.ndarray]]:
    """(time from the legend label, (E, 2, 3) segments) of every drawn tree."""
    out = []
    for c in ax.collections:
        if isinstance(c, Line3DCollection):
            (t,) = re.findall(r"t = ([\d.]+) s", c.get_label())
            out.append((float(t), np.asarray(c._segments3d, dtype=float)))
    return out


def fleet_problems(fig, sc, result) -> list[str]:
    """What the figure gets wrong about the fleet (empty when it shows it right)."""
    problems = []
    for ax in _axes3d(fig):
        lim = _limits(ax)
        pts = _markers(ax)
        out = ~((pts >= lim[:, 0] - 1e-6) & (pts <= lim[:, 1] + 1e-6)).all(axis=1)
        if out.any():
            problems.append(f"{out.sum()} markers outside the axes {ax.get_title()!r}")
        for t, segs in _tree_edges(ax):
            length = np.linalg.norm(segs[:, 0] - segs[:, 1], axis=1)
            limit = _range_at(sc, result, t + 0.05)  # the label rounds t to 0.1 s
            if length.max() > limit + TOL_M:
                problems.append(f"tree of t = {t}: an edge of {length.max():.2f} m > {limit:.2f}")
    return problems


def _figure9(runs):
    (number, variant, which, _), *_ = [f for f in PAPER_FIGURES if f[0] == 9]
    sc, result, data = runs[variant]
    return sc, result, data, draw(data, which)


def test_figure9_tree_edges_are_links_of_their_own_moment(runs):
    sc, result, data, fig = _figure9(runs)
    try:
        assert fleet_problems(fig, sc, result) == []
        trees = _tree_edges(fig.axes[0])
        assert len(trees) == 2  # the first tree (blue) and the one rebuilt after the fault
        answer = data.answer_tree()
        _, k = plotting.figure_time(data, "t20")
        assert k == data.frame_of(answer)  # the fleet drawn is the rebuilt tree's fleet
        # the rebuilt tree's edges end on the drawn UUVs
        ends = trees[1][1].reshape(-1, 3)
        fleet = data.trajectory[k]
        assert np.min(np.linalg.norm(ends[:, None] - fleet[None], axis=2), axis=1).max() < 1e-9
    finally:
        plt.close(fig)


def test_figure9_negative_control_trees_on_another_frame_fail(runs, monkeypatch):
    sc, result, data = runs["discard"]
    _, k = plotting.figure_time(data, "t20")
    # planted fault: every tree paired with the figure's frame instead of its own
    monkeypatch.setattr(PlotData, "frame_of", lambda self, tree: k)
    fig = draw(data, "t20")
    try:
        assert any("tree of t = 1." in p for p in fleet_problems(fig, sc, result))
    finally:
        plt.close(fig)


def test_figure9_negative_control_the_old_pairing_fails(runs):
    """The old code drew the tree rebuilt after the fault on the fleet at the fault."""
    sc, result, data = runs["discard"]
    answer = data.answer_tree()
    k_fault = data.index_from(data.fault_time())
    assert data.frame_of(answer) > k_fault
    fig = plt.figure()
    try:
        ax = fig.add_subplot(projection="3d")
        lo, hi = plotting.view_box(data.trajectory, data.workspace_m)
        plotting._setup_axes(ax, lo, hi)
        label = f"rebuilt tree (built t = {answer['t']:.1f} s)"
        plotting._draw_tree(ax, data.trajectory[k_fault], answer["edges"], plotting.RED, label)
        assert fleet_problems(fig, sc, result)
    finally:
        plt.close(fig)


@pytest.mark.parametrize("variant", ["no faults", "discard"])
def test_final_shows_every_uuv_and_counts_those_at_the_root(runs, variant):
    sc, result, data = runs[variant]
    fig = draw(data, "final")
    try:
        assert fleet_problems(fig, sc, result) == []
        main, *zoom = _axes3d(fig)
        root = data.root_at(float(data.times[-1]))
        pos = data.trajectory[-1]
        (n,) = map(int, re.findall(rf"(\d+) UUVs at the root u{root}", main.get_title()))
        arrived = np.flatnonzero(data.status[-1] == int(UUVStatus.ARRIVED))
        arrived = arrived[arrived != root]
        if variant == "no faults":
            assert n == len(arrived) == sc.fleet.n_uuvs - 1  # every UUV met the root
        else:
            assert n >= len(arrived) > 0  # the arrived, and broken UUVs that lie there
        (panel,) = zoom
        shown = np.unique(_markers(panel), axis=0)  # the root has a circle and a star
        assert len(shown) == n + 1  # the gathered UUVs and the root, each drawn
        near = np.linalg.norm(pos - pos[root], axis=1)
        assert np.sort(near)[: n + 1].max() <= np.ptp(_limits(panel), axis=1).max()
        # zoomed: the panel spans a small part of the main view
        assert np.ptp(_limits(panel), axis=1).max() < 0.1 * np.ptp(_limits(main), axis=1).max()
    finally:
        plt.close(fig)


def test_final_negative_controls_hidden_or_cut_crowd_fail(runs, monkeypatch):
    sc, result, data = runs["no faults"]
    # a zoom that frames the root alone leaves the gathered UUVs outside its axes
    monkeypatch.setattr(plotting, "inset_box", lambda pts: (pts[0] - 0.01, pts[0] + 0.01))
    fig = draw(data, "final")
    try:
        assert any("outside the axes" in p for p in fleet_problems(fig, sc, result))
    finally:
        plt.close(fig)
    monkeypatch.undo()
    # without the zoom (the old figure) nobody is counted at the root
    monkeypatch.setattr(plotting, "GATHER_FRACTION", 0.0)
    fig = draw(data, "final")
    try:
        assert "at the root" not in fig.axes[0].get_title() and len(_axes3d(fig)) == 1
    finally:
        plt.close(fig)
