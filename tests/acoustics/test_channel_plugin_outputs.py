"""A plug-in model's outputs are checked where they enter the channel (docs/channel.md,
"Trust"): delays finite and >= 0, one per receiver; packet error rates finite and in
[0, 1]; MAC times finite and not in the past. Each bad value is one
:class:`ModelOutputError` naming the key and the value; the same model with good values
runs (the negative control), and the built-in models skip the check."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import simpy

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.acoustics.registry import ModelOutputError, import_permission
from uuvnet.core.config import ChannelConfig

sys.path.insert(0, str(Path(__file__).parent))
from test_channel import LINE, FakeMedium, at, hop, ping  # noqa: E402

UUVNET = str(Path(sys.executable).parent / "uuvnet")

#: The module's models answer according to ``model_options.mode``.
PLUGINS = """
import numpy as np

BAD = {
    "nan": lambda d: np.full(len(d), np.nan),
    "inf": lambda d: np.full(len(d), np.inf),
    "negative": lambda d: -np.asarray(d),
    "short": lambda d: np.asarray(d)[:-1],
    "long": lambda d: np.concatenate([d, d]),
    "text": lambda d: "soon",
    "none": lambda d: None,
    "ok": lambda d: np.asarray(d) / 1500.0,
}
PER = {
    "above_one": 1.7, "negative": -0.5, "nan": float("nan"), "text": "often",
    "short": [0.0], "ok": 0.0, "half": 0.5,
}

class Delay:
    uses_depth = False
    def __init__(self, cfg):
        self.mode = cfg.model_options["mode"]
    def delay(self, distance_m, sender_depth_m, receiver_depth_m):
        return BAD[self.mode](distance_m)

class Per:
    uses_source_level = False
    def __init__(self, cfg):
        self.mode = cfg.model_options["mode"]
    def packet_error_rate(self, source_level_db, distance_m, bits):
        v = PER[self.mode]
        return v if isinstance(v, (str, list)) else np.full(len(distance_m), v)

class Mac:
    senses_carrier = False
    def __init__(self, cfg):
        self.mode = cfg.model_options["mode"]
    def first_attempt(self, now, rng):
        return {"past": now - 1.0, "nan": float("nan"), "text": "now", "ok": now + 0.5}[self.mode]
    def retry(self, now, busy_until, rng):
        return None
"""


@pytest.fixture
def plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    name = f"plugins_{abs(hash(str(tmp_path))) % 10**8}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(PLUGINS))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.modules.pop(name, None)


def _run(slot: str, target: str, mode: str, unicast: bool = False, **cfg: object) -> dict:
    """Three sends through a channel with one plug-in; its delivered counts."""
    env = simpy.Environment()
    with import_permission():
        ch = AcousticChannel(
            env,
            ChannelConfig(**{slot: target}, model_options={"mode": mode}, **cfg),
            FakeMedium(LINE),
            np.random.default_rng(0),
        )
    m = [ch.modem(i) for i in range(len(LINE))]
    for k in range(3):
        at(env, 1.0 + k, lambda k=k: m[k].send(ping(k, to=3) if unicast else hop(k)))
    env.run(until=10)
    return ch.stats()["delivered"]


@pytest.mark.parametrize("unicast", [False, True])
@pytest.mark.parametrize(
    ("mode", "why"),
    [
        ("nan", "delay returned nan"),
        ("inf", "delay returned inf"),
        ("negative", "delay returned -"),
        ("short", "delay returned shape (2,) for 3 receivers: expected 3 values"),
        ("long", "delay returned shape (6,) for 3 receivers"),
        ("text", "delay returned 'soon'"),
        ("none", "delay returned shape ()"),
    ],
)
def test_bad_delays_are_refused(plugins: str, mode: str, why: str, unicast: bool) -> None:
    with pytest.raises(ModelOutputError) as e:
        _run("propagation", f"{plugins}:Delay", mode, unicast)
    msg = str(e.value)
    assert "\n" not in msg and why in msg
    assert msg.startswith(f"channel.propagation = '{plugins}:Delay': ")
    assert "finite delays >= 0 s" in msg or "values" in msg


@pytest.mark.parametrize(
    ("mode", "why"),
    [
        ("above_one", "returned 1.7"),
        ("negative", "returned -0.5"),
        ("nan", "returned nan"),
        ("text", "returned 'often'"),
        ("short", "shape (1,) for 3 receivers"),
    ],
)
def test_bad_packet_error_rates_are_refused(plugins: str, mode: str, why: str) -> None:
    with pytest.raises(ModelOutputError) as e:
        _run("reception", f"{plugins}:Per", mode)
    msg = str(e.value)
    assert "\n" not in msg and why in msg
    assert msg.startswith(f"channel.reception = '{plugins}:Per': packet_error_rate ")


@pytest.mark.parametrize("mode", ["past", "nan", "text"])
def test_bad_mac_times_are_refused(plugins: str, mode: str) -> None:
    with pytest.raises(ModelOutputError, match=r"channel\.mac = .*first_attempt returned"):
        _run("mac", f"{plugins}:Mac", mode, bitrate_bps=9600.0)


def test_good_plugin_outputs_run(plugins: str) -> None:
    """The negative control: the same plug-ins with values inside their contract."""
    assert sum(_run("propagation", f"{plugins}:Delay", "ok").values()) == 9
    assert sum(_run("propagation", f"{plugins}:Delay", "ok", unicast=True).values()) == 3
    assert sum(_run("reception", f"{plugins}:Per", "ok").values()) == 9
    assert 0 < sum(_run("reception", f"{plugins}:Per", "half").values()) < 9
    assert sum(_run("mac", f"{plugins}:Mac", "ok", bitrate_bps=9600.0).values()) == 9


def test_the_builtin_models_are_not_checked() -> None:
    """The check costs the built-ins nothing: every profile's models skip it."""
    for profile in ("ideal", "paper", "modem"):
        env = simpy.Environment()
        ch = AcousticChannel(
            env, ChannelConfig(profile=profile), FakeMedium(LINE), np.random.default_rng(0)
        )
        checks = (ch._delays._check, ch._delays.scalar, ch._phy._check)
        assert checks[0] is None and checks[2] is None and not ch._mac._check_first, profile
        assert checks[1] is None or checks[1].__self__ is ch.propagation, profile  # unwrapped


def test_a_bad_plugin_output_in_a_run_is_one_line_exit_1(plugins: str, tmp_path: Path) -> None:
    plugin_dir = str(tmp_path)  # where the fixture wrote the module
    base = [UUVNET, "run", "quick", "-q", "--allow-import"]
    env = {"PYTHONPATH": plugin_dir, "PATH": "/usr/bin:/bin"}
    sets = ["--set", f"channel.reception={plugins}:Per"]
    bad = subprocess.run(
        [*base, *sets, "--set", "channel.model_options.mode=above_one"],
        env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert bad.returncode == 1 and "Traceback" not in bad.stderr
    assert bad.stderr.count("\n") == 1
    assert bad.stderr.startswith(f"uuvnet: model error: channel.reception = '{plugins}:Per'")
    good = subprocess.run(
        [*base, *sets, "--set", "channel.model_options.mode=ok"],
        env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert good.returncode == 0, good.stderr
