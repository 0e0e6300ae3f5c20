"""``uuvnet figures``: the paper's Figures 5-13 from three runs of one scenario and seed."""

from __future__ import annotations

import re

import matplotlib.image
import numpy as np
import pytest
from click.testing import CliRunner

from uuvnet.app.cli.main import main
from uuvnet.app.figures import PAPER_FIGURES, variants
from uuvnet.app.scenarios import ScenarioError


def test_variants_use_the_sibling_files_or_the_papers_faults():
    v = variants("paper")
    assert [sc.name for sc, _ in v.values()] == ["paper", "paper-discard", "paper-waypoint"]
    q = variants("quick")
    d, w = q["discard"][0], q["waypoint"][0]
    assert d.faults.approach == "discard" and w.faults.approach == "waypoint"
    (fd,), (fw,) = d.faults.schedule, w.faults.schedule
    assert (fd.time_s, fd.kind, fd.count) == (20.0, "dead", 6)  # half of 12, at 20 s
    assert (fw.kind, fw.count, fw.include_root) == ("static_beacon", 6, False)
    with pytest.raises(ScenarioError, match="fault-free"):
        variants("paper-discard")


def test_figures_command_writes_figures_5_to_13_and_an_index(tmp_path):
    out = tmp_path / "figs"
    res = CliRunner().invoke(main, ["figures", "quick", "--seed", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    index = (out / "index.md").read_text()
    numbers = [int(n) for n in re.findall(r"## Figure (\d+):", index)]
    assert numbers == list(range(5, 14)) == [f[0] for f in PAPER_FIGURES]
    pngs = sorted(out.glob("fig*.png"))
    assert len(pngs) == 9
    for p in pngs:
        assert f"]({p.name})" in index
        img = np.round(matplotlib.image.imread(p)[..., :3] * 255).astype(int)
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 300, p.name  # not blank
    # Fig. 6 at 20 s; Fig. 9 after the fault at 20 s, on the tree rebuilt in answer to it
    t6, t9 = (
        float(re.search(rf"## Figure {n}:.*?drawn at t = ([\d.]+) s", index, re.S).group(1))
        for n in (6, 9)
    )
    assert 20.0 <= t6 < 20.0 + 0.31 and t9 > 20.0 + 0.31
    assert "| discard | quick | 2 | yes |" in index or "| discard | quick | 2 | no |" in index


def test_figures_format_and_bad_format(tmp_path):
    out = tmp_path / "svg"
    small = ["--set", "fleet.n_uuvs=6", "--seed", "1", "--out", str(out), "-q"]
    res = CliRunner().invoke(main, ["figures", "quick", *small, "--format", "svg"])
    assert res.exit_code == 0, res.output
    svgs = sorted(out.glob("fig*"))
    assert len(svgs) == 9 and all(p.suffix == ".svg" for p in svgs)
    assert all(p.read_bytes().startswith(b"<?xml") for p in svgs)
    assert all(f"]({p.name})" in (out / "index.md").read_text() for p in svgs)
    res = CliRunner().invoke(
        main, ["figures", "quick", "--out", str(tmp_path / "x"), "--format", "gif"]
    )
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1
    assert "--format" in res.output and not (tmp_path / "x").exists()
