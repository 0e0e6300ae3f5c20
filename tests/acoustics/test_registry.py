"""The trust model of channel models (docs/channel.md, "Trust"): a scenario's import path
imports nothing without the user's permission, a factory is checked before it is called,
and installed plug-ins are found by their entry point."""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from uuvnet.acoustics.registry import (
    ENTRY_POINT_GROUP,
    ModelError,
    build_all,
    check_channel,
    plugin_names,
)
from uuvnet.app.scenarios import ScenarioError, load_scenario
from uuvnet.core.config import ChannelConfig

UUVNET = str(Path(sys.executable).parent / "uuvnet")

MODELS = """
import numpy as np

class Deaf:
    uses_source_level = False
    def __init__(self, cfg):
        self.p = float(cfg.model_options.get("p", 0.0))
    def packet_error_rate(self, source_level_db, distance_m, bits):
        return np.full(len(np.atleast_1d(distance_m)), self.p)

def factory(cfg):
    return Deaf(cfg)

def no_argument():
    return Deaf(None)

class Maker:
    @classmethod
    def make(cls, cfg):
        return Deaf(cfg)

class NoMethods:
    def __init__(self, cfg):
        raise AssertionError("a class without the protocol's methods must not be called")

VALUE = 3
"""


@pytest.fixture
def module_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder on sys.path with a module whose import leaves a marker file, and models."""
    name = tmp_path.name.replace("-", "_")
    (tmp_path / f"marks_{name}.py").write_text(
        "import pathlib\npathlib.Path(__file__).with_suffix('.imported').write_text('x')\n"
        "class Model:\n    def __init__(self, cfg):\n        pass\n"
    )
    (tmp_path / f"models_{name}.py").write_text(textwrap.dedent(MODELS))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for mod in (f"marks_{name}", f"models_{name}"):
        sys.modules.pop(mod, None)


def _names(d: Path) -> tuple[str, str]:
    name = d.name.replace("-", "_")
    return f"marks_{name}", f"models_{name}"


def test_an_import_path_imports_nothing_without_permission(module_dir: Path) -> None:
    marks, _ = _names(module_dir)
    with pytest.raises(ScenarioError) as e:
        load_scenario("quick", {"channel.reception": f"{marks}:Model"})
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("scenarios/quick.toml (--set channel.reception): channel.reception")
    assert "--allow-import" in msg and "built in: none, bernoulli, link_budget" in msg
    assert ENTRY_POINT_GROUP in msg
    assert marks not in sys.modules and not (module_dir / f"{marks}.imported").exists()
    # negative control: with permission the same path is imported (then refused: no method)
    with pytest.raises(ScenarioError, match="does not implement ReceptionModel"):
        load_scenario("quick", {"channel.reception": f"{marks}:Model"}, allow_import=True)
    assert (module_dir / f"{marks}.imported").exists()


def test_the_python_api_refuses_too(module_dir: Path) -> None:
    _, models = _names(module_dir)
    with pytest.raises(ModelError, match="not allowed") as e:
        build_all(ChannelConfig(reception=f"{models}:Deaf"))
    assert e.value.key == "channel.reception"
    assert models not in sys.modules
    assert build_all(ChannelConfig(reception=f"{models}:Deaf"), allow_import=True).reception


def test_a_module_that_exits_on_import_cannot_end_uuvnet(tmp_path: Path) -> None:
    """``sys.exit(0)`` at import time: without permission uuvnet says no (exit 2, one
    line, nothing imported); with it (the negative control) the module is imported, and
    its exit is reported on the key instead of ending uuvnet with exit 0."""
    (tmp_path / "quitter.py").write_text("import sys\nsys.exit(0)\n")
    (tmp_path / "s.toml").write_text('extends = "quick"\n[channel]\nmac = "quitter:Mac"\n')
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    run = [UUVNET, "show", "s.toml"]
    refused = subprocess.run(run, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert refused.returncode == 2 and refused.stdout == ""
    assert refused.stderr.count("\n") == 1 and "Traceback" not in refused.stderr
    assert refused.stderr.startswith('uuvnet: scenario error: s.toml: channel.mac = "quitter:Mac"')
    assert "--allow-import" in refused.stderr
    allowed = subprocess.run(
        [*run, "--allow-import"], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert allowed.returncode == 2 and allowed.stderr.count("\n") == 1
    assert "importing module 'quitter' called sys.exit(0)" in allowed.stderr


@pytest.mark.parametrize(
    ("target", "why"),
    [
        ("builtins:print", "is a builtin_function_or_method, not a model class"),
        ("{models}:VALUE", "is a int, not a model class"),
        ("{models}:no_argument", "does not take one argument"),
        ("{models}:NoMethods", "does not implement ReceptionModel (no packet_error_rate)"),
    ],
)
def test_a_permitted_object_is_checked_before_it_is_called(
    module_dir: Path, capsys: pytest.CaptureFixture[str], target: str, why: str
) -> None:
    _, models = _names(module_dir)
    target = target.format(models=models)
    with pytest.raises(ScenarioError) as e:
        load_scenario("quick", {"channel.reception": target}, allow_import=True)
    assert "\n" not in str(e.value) and why in str(e.value)
    out = capsys.readouterr()
    assert out.out == out.err == ""  # print was never called with the config


def test_a_factory_function_and_a_class_are_both_models(module_dir: Path) -> None:
    _, models = _names(module_dir)
    for target in (f"{models}:factory", f"{models}:Deaf", f"{models}:Maker.make"):
        sc = load_scenario("quick", {"channel.reception": target}, allow_import=True)
        assert type(build_all(sc.channel).reception).__name__ == "Deaf"


def test_permission_travels_with_the_checked_config_to_workers(module_dir: Path) -> None:
    """A worker process unpickles the scenario and builds its channel without being
    asked: the permitted paths travel with the config, and only those."""
    _, models = _names(module_dir)
    sc = load_scenario("quick", {"channel.reception": f"{models}:Deaf"}, allow_import=True)
    copy = pickle.loads(pickle.dumps(sc))
    assert build_all(copy.channel).reception is not None
    # the mark is not data: the same config from its values (a file) is refused
    again = ChannelConfig.model_validate(sc.channel.model_dump())
    with pytest.raises(ModelError, match="not allowed"):
        build_all(again)
    # and a marked config does not vouch for another path
    other = copy.channel.model_copy(update={"mac": f"{models}:factory"})
    with pytest.raises(ModelError, match=r"channel\.mac = .*not allowed"):
        check_channel(other)


def _install_plugin(site: Path, name: str, target: str) -> None:
    """An installed distribution (its metadata) registering ``name`` -> ``target``."""
    info = site / "uuvnet_test_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: uuvnet-test-plugin\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{name} = {target}\n")


def test_an_installed_plugin_is_used_by_name_without_permission(module_dir: Path) -> None:
    _, models = _names(module_dir)
    with pytest.raises(ScenarioError, match="unknown reception model") as e:
        load_scenario("quick", {"channel.reception": "deaf_plugin"})
    assert "plug-ins (entry-point group 'uuvnet.channel'): none" in str(e.value)
    _install_plugin(module_dir, "deaf_plugin", f"{models}:Deaf")
    assert "deaf_plugin" in plugin_names()
    sc = load_scenario(
        "quick", {"channel.reception": "deaf_plugin", "channel.model_options": {"p": 0.25}}
    )
    assert build_all(sc.channel).reception.p == 0.25
    with pytest.raises(ScenarioError) as e:
        load_scenario("quick", {"channel.reception": "deaf_plugni"})
    assert "): deaf_plugin;" in str(e.value)  # the registered names are listed
