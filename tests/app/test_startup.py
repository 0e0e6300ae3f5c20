"""Start-up: the command line imports heavy libraries only where a command uses them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = (
    "matplotlib", "networkx", "trimesh", "dask", "distributed", "rerun", "pyarrow", "pandas",
)  # fmt: skip


def heavy_imported(code: str) -> list[str]:
    """The heavy top-level packages loaded after running ``code`` in a fresh interpreter."""
    probe = (
        f"{code}\nimport json, sys\n"
        f"print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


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
