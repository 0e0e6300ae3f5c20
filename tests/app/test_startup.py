"""Start-up: the command line imports heavy libraries only where a command uses them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = (
    "matplotlib", "networkx", "trimesh", "dask", "distributed", "rerun", "pyarrow", "pandas",
)  # fmt: skip


def loaded_after(code: str, names: tuple[str, ...] = HEAVY) -> list[str]:
    """Which of the top-level packages ``names`` are loaded after running ``code`` in a
    fresh interpreter."""
    probe = (
        f"{code}\nimport json, sys\n"
        f"print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & {set(names)!r})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=300
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def heavy_imported(code: str) -> list[str]:
    """The heavy top-level packages loaded after running ``code``."""
    return loaded_after(code, HEAVY)


@pytest.mark.parametrize(
    "module", ["uuvnet.app.cli.main", "uuvnet", "uuvnet.sim.simulation", "uuvnet.app.plotting"]
)
def test_importing_the_cli_and_the_simulation_loads_no_heavy_library(module):
    assert heavy_imported(f"import {module}") == []


def test_the_probe_sees_a_heavy_import_negative_control():
    """Planted: drawing a figure needs matplotlib, a sense of the graph networkx; the
    probe reports both."""
    code = "import uuvnet.app.plotting as p; p._pyplot()\n"
    code += "from uuvnet.sim.checks import discovered_graph; discovered_graph({}, set())"
    found = heavy_imported(code)
    assert "matplotlib" in found and "networkx" in found


RUN_HEAVY = ("matplotlib", "dask", "distributed", "rerun", "pyarrow", "pandas")


def test_a_plain_run_loads_only_what_it_uses():
    """A plain run (no recording, no batch, no figure) loads none of the plotting, table,
    recording or cluster libraries. Negative control: the same run recorded for the
    viewer loads rerun, and the probe sees it."""
    plain = "import uuvnet; uuvnet.run('quick', seed=1, record_trajectory=False)"
    assert loaded_after(plain, RUN_HEAVY) == []
    recorded = (
        "import tempfile, pathlib, uuvnet\n"
        "from uuvnet.app.recording import RerunRecorder\n"
        "d = tempfile.mkdtemp()\n"
        "uuvnet.run('quick', seed=1, observers=[RerunRecorder(pathlib.Path(d) / 'r.rrd')])"
    )
    assert "rerun" in loaded_after(recorded, RUN_HEAVY)


def test_the_channel_models_load_scipy_only_for_a_link_budget():
    """``uuvnet.acoustics.reception`` needs scipy's erfc only to evaluate a BPSK bit error
    rate; importing it (every run does) loads no scipy. Control: evaluating one does."""
    assert loaded_after("import uuvnet.acoustics.reception", ("scipy",)) == []
    used = "from uuvnet.acoustics.reception import bit_error_rate; bit_error_rate('bpsk', 2.0)"
    assert loaded_after(used, ("scipy",)) == ["scipy"]
