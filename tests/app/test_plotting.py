"""Paper-style figures from a RunResult, a results JSON and an .rrd recording."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from click.testing import CliRunner
from matplotlib.colors import to_rgba
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Path3DCollection

import uuvnet
from uuvnet.app import plotting
from uuvnet.app.cli.plot import plot_command
from uuvnet.app.plotting import PlotData, draw, figure, load_plot_data
from uuvnet.app.recording import RerunRecorder
from uuvnet.core.observe import UUVStatus

QUICK_FAULTS = {"faults.schedule": [{"time_s": 8.0, "kind": "dead", "count": 3}]}


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("plot")
    rrd = d / "quick.rrd"
    result = uuvnet.run("quick", seed=2, observers=[RerunRecorder(rrd)])
    js = d / "quick.json"
    result.to_json(js, with_trajectory=True)
    return {"result": result, "rrd": rrd, "json": js}


@pytest.fixture(scope="module")
def fault_sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("plot_fault")
    rrd = d / "fault.rrd"
    result = uuvnet.run("quick", seed=2, observers=[RerunRecorder(rrd)], overrides=QUICK_FAULTS)
    return {"result": result, "rrd": rrd}


def _png(path) -> np.ndarray:
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    return np.round(img[..., :3] * 255).astype(int)


def _green(img: np.ndarray) -> int:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((g > 140) & (g - r > 70) & (g - b > 60)).sum())


def _red(img: np.ndarray) -> int:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 170) & (g < 90) & (b < 90)).sum())


def _blue(img: np.ndarray) -> int:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((b > 170) & (r < 90) & (g < 130) & (b - g > 80)).sum())


def _distinct(img: np.ndarray) -> int:
    return len(np.unique(img.reshape(-1, 3), axis=0))


@pytest.mark.parametrize("source", ["result", "rrd", "json"])
def test_three_figures_are_written_and_not_blank(sources, source, tmp_path):
    src = sources[source]
    for which in ("initial", "t20", "final", "trajectories"):
        out = figure(src, which, tmp_path / f"{which}.png")
        assert out.stat().st_size > 20_000
        img = _png(out)
        assert img.shape[0] >= 700 and img.shape[1] >= 800
        assert _distinct(img) > 300, which  # spheres, circles, text: far from blank
        if which != "trajectories":
            assert _green(img) > 50, f"{which}: no green UUV circles"
    healthy_final = _png(tmp_path / "final.png")
    assert _red(healthy_final) == 0  # nobody broke: no red in the final positions
    assert _blue(_png(tmp_path / "initial.png")) > 100  # the blue initial tree


def test_sources_give_the_same_plot_data(sources):
    a = load_plot_data(sources["result"])
    b = load_plot_data(sources["rrd"])
    c = load_plot_data(sources["json"])
    assert a.times[0] == 0.0 and b.times[0] == 0.0  # both with the deployed fleet
    np.testing.assert_allclose(a.times, b.times, atol=1e-6)
    np.testing.assert_allclose(a.trajectory, b.trajectory, atol=1e-4)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_allclose(a.times[1:], c.times, atol=1e-6)  # JSON: ticks only
    np.testing.assert_allclose(a.trajectory[1:], c.trajectory, atol=1e-3)  # rounded to mm
    for other in (b, c):
        assert [t["edges"] for t in other.trees] == [t["edges"] for t in a.trees]
        assert other.root == a.root
        np.testing.assert_allclose(other.sphere_radii, a.sphere_radii, atol=1e-4)
        np.testing.assert_allclose(other.workspace_m, a.workspace_m)


def _path_points(fig) -> np.ndarray:
    """The manoeuvre circles of a figure (the scatter with the most points)."""
    ax = fig.axes[0]
    scatters = [c for c in ax.collections if isinstance(c, Path3DCollection)]
    biggest = max(scatters, key=lambda c: len(c._offsets3d[0]))
    return np.column_stack([np.asarray(v, dtype=float) for v in biggest._offsets3d])


def test_t20_draws_manoeuvres_up_to_the_time_only(sources):
    data = load_plot_data(sources["result"])
    for t in (20.0, 12.0):
        fig = draw(data, "t20", t)
        try:
            pts = _path_points(fig)
        finally:
            matplotlib.pyplot.close(fig)
        k = data.index_from(t)  # the first tick at or after t
        assert data.times[k] >= t - 1e-9 and data.times[k - 1] < t
        allowed = data.trajectory[: k + 1].reshape(-1, 3)
        assert _min_dist(pts, allowed).max() < 1e-6  # every circle is a position until t
        # where every UUV is at t is drawn (the last circle of its path)
        assert _min_dist(data.trajectory[k], pts).max() < 1e-6
        # and no position only reached after t
        later = data.trajectory[k + 1 :].reshape(-1, 3)
        new = later[_min_dist(later, allowed) > 1e-3]
        assert len(new) == 0 or _min_dist(new, pts).min() > 1e-6


def _min_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For every point of ``a``, the distance to the nearest point of ``b``."""
    from scipy.spatial import cKDTree

    return cKDTree(b).query(a)[0]


def test_fault_run_broken_uuvs_are_red(fault_sources, tmp_path):
    for key in ("result", "rrd"):
        src = fault_sources[key]
        initial = _png(figure(src, "initial", tmp_path / f"{key}_initial.png"))
        final = _png(figure(src, "final", tmp_path / f"{key}_final.png"))
        t20 = _png(figure(src, "t20", tmp_path / f"{key}_t20.png"))
        assert _red(initial) == 0  # nobody is broken at t = 0
        assert _red(final) > 50 and _green(final) > 50
        assert _red(t20) > 50
    data = load_plot_data(fault_sources["rrd"])
    broken_final = np.flatnonzero(np.isin(data.status[-1], plotting.BROKEN))
    assert sorted(broken_final.tolist()) == sorted(fault_sources["result"].summary["faulty"])


def _toy(rebuild_t: float = 10.0) -> PlotData:
    n, T = 5, 61
    times = np.arange(T) * 0.3
    traj = np.zeros((T, n, 3))
    traj[:] = np.array([[10.0 + 8 * i, 20.0, 30.0] for i in range(n)])
    traj[:, 0, 0] += times  # u0 swims north
    status = np.full((T, n), int(UUVStatus.MOVING))
    status[times >= rebuild_t, 2] = int(UUVStatus.DEAD)
    return PlotData(
        times=times,
        trajectory=traj,
        status=status,
        root=n - 1,
        workspace_m=np.array([60.0, 60.0, 60.0]),
        sphere_centers=np.array([[30.0, 40.0, 30.0]]),
        sphere_radii=np.array([5.0]),
        trees=[
            {"t": 0.5, "rebuilt": False, "edges": [(0, 1), (1, 2), (2, 3), (3, 4)], "root": 4},
            {"t": rebuild_t, "rebuilt": True, "edges": [(0, 1), (1, 3), (3, 4)], "root": 4},
        ],
        title="toy",
    )


def _segment_colours(fig) -> list[tuple[tuple[float, ...], int]]:
    out = []
    for c in fig.axes[0].collections:
        if isinstance(c, Line3DCollection):
            out.append((tuple(np.round(c.get_colors()[0], 3)), len(c._segments3d)))
    return out


def test_rebuilt_tree_red_only_after_the_rebuild():
    data = _toy(rebuild_t=10.0)
    blue = tuple(np.round(to_rgba(plotting.BLUE), 3))
    red = tuple(np.round(to_rgba(plotting.RED), 3))
    before = draw(data, "t20", 5.0)
    after = draw(data, "t20", 15.0)
    try:
        assert _segment_colours(before) == [(blue, 4)]
        assert _segment_colours(after) == [(blue, 4), (red, 3)]
    finally:
        matplotlib.pyplot.close(before)
        matplotlib.pyplot.close(after)


def test_plot_command(sources, tmp_path):
    runner = CliRunner()
    for src in (sources["rrd"], sources["json"]):
        out = tmp_path / f"{src.suffix[1:]}.png"
        res = runner.invoke(
            plot_command, [str(src), "--figure", "t20", "--out", str(out), "--time", "15"]
        )
        assert res.exit_code == 0, res.output
        assert out.exists() and _distinct(_png(out)) > 300
        assert "wrote" in res.output
    # a results JSON without the trajectory: a clear error, not a traceback
    bare = tmp_path / "bare.json"
    sources["result"].to_json(bare)
    res = runner.invoke(
        plot_command, [str(bare), "--figure", "final", "--out", str(tmp_path / "x")]
    )
    assert res.exit_code != 0 and "with_trajectory=True" in res.output
    res = runner.invoke(plot_command, [str(bare), "--figure", "nope", "--out", "x.png"])
    assert res.exit_code != 0 and "initial" in res.output


@pytest.mark.parametrize("t", ["nan", "inf", "-inf", "-1", "1e9", "after"])
def test_plot_refuses_a_time_the_run_does_not_have(sources, tmp_path, t):
    """--time nan, infinite, negative or after the run's end: exit 2, one line, no file."""
    end = float(sources["result"].times[-1])
    given = str(end + 1.0) if t == "after" else t
    out = tmp_path / "t.png"
    for which in ("t20", "trajectories"):
        res = CliRunner().invoke(
            plot_command,
            [str(sources["json"]), "--figure", which, "--out", str(out), "--time", given],
        )
        assert res.exit_code == 2, res.output
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("uuvnet: plot: --time "), res.output
        assert not out.exists()


def test_plot_draws_any_time_of_the_run(sources, tmp_path):
    """Negative control of the refusals: the start, the middle and the very end draw."""
    end = float(sources["result"].times[-1])
    for which, t in (("t20", "0"), ("trajectories", f"{end / 2}"), ("final", f"{end}")):
        out = tmp_path / f"{which}.png"
        res = CliRunner().invoke(
            plot_command, [str(sources["json"]), "--figure", which, "--out", str(out),
                           "--time", t],
        )  # fmt: skip
        assert res.exit_code == 0 and out.is_file(), res.output


# ------------------------------------------------------------------- framing the fleet


def _limits(fig) -> np.ndarray:
    """(3, 2) axis limits of a figure's 3D axes, each as (low, high)."""
    ax = fig.axes[0]
    return np.array([sorted(ax.get_xlim()), sorted(ax.get_ylim()), sorted(ax.get_zlim())])


def _frames_the_fleet(limits: np.ndarray, points: np.ndarray) -> bool:
    """Every point inside the axes, and no axis wider than the points' extent on it plus
    a margin of 5 m or 10 % of the largest extent (whichever is more) on each side."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    margin = max(5.0, 0.10 * float((hi - lo).max()))
    inside = bool(((points >= limits[:, 0] - 1e-6) & (points <= limits[:, 1] + 1e-6)).all())
    width = limits[:, 1] - limits[:, 0]
    return inside and bool((width <= (hi - lo) + 2 * margin + 1e-6).all())


@pytest.mark.parametrize("which", plotting.FIGURES)
def test_axes_frame_the_fleet_not_the_box(fault_sources, which):
    data = load_plot_data(fault_sources["rrd"])
    fig = draw(data, which)
    try:
        _, k = plotting.figure_time(data, which)
        if which == "initial":
            k = data.index_at(data.trees[0]["t"])  # Fig. 5 shows the tree of t = 1.7 s
        pts = data.trajectory[: k + 1].reshape(-1, 3)
        assert _frames_the_fleet(_limits(fig), pts)
        ax = fig.axes[0]
        aspect = ax.get_box_aspect()
        width = _limits(fig)[:, 1] - _limits(fig)[:, 0]
        np.testing.assert_allclose(aspect / aspect.max(), width / width.max(), rtol=1e-6)
    finally:
        matplotlib.pyplot.close(fig)
    # negative control: the old whole-box framing fails the same check
    old = matplotlib.pyplot.figure()
    try:
        ax = old.add_subplot(projection="3d")
        plotting._setup_axes(ax, np.zeros(3), data.workspace_m)
        assert not _frames_the_fleet(_limits(old), pts)
    finally:
        matplotlib.pyplot.close(old)


def test_obstacles_outside_the_view_are_not_drawn():
    data = _toy()  # the fleet lies along y = 20, z = 30; the sphere at y = 40 is out of view
    fig = draw(data, "final")
    try:
        assert not [c for c in fig.axes[0].collections if type(c).__name__ == "Poly3DCollection"]
    finally:
        matplotlib.pyplot.close(fig)
    data.sphere_centers = np.array([[20.0, 20.0, 30.0]])  # among the fleet: drawn
    fig = draw(data, "final")
    try:
        assert [c for c in fig.axes[0].collections if type(c).__name__ == "Poly3DCollection"]
    finally:
        matplotlib.pyplot.close(fig)


def _scatter(fig, label: str) -> np.ndarray:
    ax = fig.axes[0]
    (c,) = [c for c in ax.collections if c.get_label().startswith(label)]
    return np.column_stack([np.asarray(v, dtype=float) for v in c._offsets3d])


def test_trajectories_mark_starts_and_ends():
    data = _toy()
    fig = draw(data, "trajectories")
    try:
        np.testing.assert_allclose(_scatter(fig, "start"), data.trajectory[0])
        np.testing.assert_allclose(_scatter(fig, "end"), data.trajectory[-1])
    finally:
        matplotlib.pyplot.close(fig)


def test_t20_is_drawn_at_the_tree_rebuilt_after_the_fault(fault_sources):
    data = load_plot_data(fault_sources["rrd"])
    fault = data.fault_time()
    assert fault is not None and fault >= QUICK_FAULTS["faults.schedule"][0]["time_s"]
    answer = data.answer_tree()
    assert answer is not None and answer["rebuilt"] and answer["t"] > fault
    t, k = plotting.figure_time(data, "t20")
    assert t == answer["t"] and k == data.frame_of(answer)  # the tree's own fleet
    assert np.isin(data.status[k], plotting.BROKEN).any()
    # with --time at the fault: the first tick at or after it shows the broken UUVs ...
    _, k_fault = plotting.figure_time(data, "t20", fault)
    assert data.times[k_fault] == fault and np.isin(data.status[k_fault], plotting.BROKEN).any()
    # ... and the last tick at or before the scheduled time shows nobody broken
    before = data.index_at(QUICK_FAULTS["faults.schedule"][0]["time_s"])
    assert before < k_fault and not np.isin(data.status[before], plotting.BROKEN).any()
    fig = draw(data, "t20")
    try:
        labels = [c.get_label() for c in fig.axes[0].collections]
        assert any(lbl.startswith("broken UUV") for lbl in labels)
        rebuilt = [c for c in fig.axes[0].collections if c.get_label().startswith("rebuilt")]
        assert len(rebuilt) == 1  # the tree rebuilt in answer to the fault, in red
        assert tuple(rebuilt[0].get_colors()[0]) == to_rgba(plotting.RED)
        e = np.asarray(answer["edges"])
        np.testing.assert_allclose(
            rebuilt[0]._segments3d,
            np.stack([data.trajectory[k][e[:, 0]], data.trajectory[k][e[:, 1]]], 1),
        )
    finally:
        matplotlib.pyplot.close(fig)
    fig = draw(data, "t20", fault)  # at the fault, before the rebuild: no red tree yet
    try:
        assert not [c for c in fig.axes[0].collections if c.get_label().startswith("rebuilt")]
    finally:
        matplotlib.pyplot.close(fig)


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_plot_format(sources, tmp_path, fmt):
    """--format writes that format (read back by its magic bytes), from the suffix too."""
    magic = {"svg": b"<?xml", "pdf": b"%PDF-"}[fmt]
    runner = CliRunner()
    for args, out in (
        (["--format", fmt], tmp_path / "a.fig"),
        ([], tmp_path / f"b.{fmt}"),
        (["--format", fmt.upper()], tmp_path / f"c.{fmt}"),
    ):
        res = runner.invoke(plot_command, [str(sources["json"]), "--out", str(out), *args])
        assert res.exit_code == 0, res.output
        assert out.read_bytes().startswith(magic), args
    # negative control: the default is PNG
    res = runner.invoke(plot_command, [str(sources["json"]), "--out", str(tmp_path / "d.fig")])
    assert (tmp_path / "d.fig").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize(
    "args", [["--format", "jpg"], ["--format", ""], ["--format", "svg", "--out", "x.png"]]
)
def test_plot_bad_format_is_one_line(sources, tmp_path, args):
    out = ["--out", str(tmp_path / "x.png")] if "--out" not in args else []
    res = CliRunner().invoke(plot_command, [str(sources["json"]), *out, *args])
    assert res.exit_code == 2
    assert len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output
    assert "--format" in res.output and not list(tmp_path.iterdir())
