"""Models declare what the channel may skip (``never_loses``, ``scalar_delay``), instead
of the channel testing their classes; a plug-in that declares none of it gets the
general path and the same results (docs/channel.md, "Models declare what they need")."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import simpy

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.acoustics.propagation import NoDelay, PropagationDelay, SoundSpeedProfile, scalar_delay
from uuvnet.acoustics.reception import BernoulliLoss, LinkBudget, NoLoss, never_loses
from uuvnet.acoustics.registry import ModelOutputError, import_permission
from uuvnet.core.config import ChannelConfig

sys.path.insert(0, str(Path(__file__).parent))
from test_channel import Log, at, hop, ping  # noqa: E402
from test_channel import ReachMedium as Reach  # noqa: E402

#: plug-ins written before the declarations existed, and ones that use them
PLUGINS = """
import numpy as np

calls = {"delay": 0, "per": 0, "scalar": 0}

class PlainDelay:
    '''d / 1500, no scalar_delay: the channel asks delay() with a one-link array.'''
    uses_depth = False
    def __init__(self, cfg):
        pass
    def delay(self, distance_m, sender_depth_m, receiver_depth_m):
        calls["delay"] += 1
        return np.asarray(distance_m) / 1500.0

class FastDelay(PlainDelay):
    '''The same, declaring its one-link delay (model_options.bad plants a NaN).'''
    def __init__(self, cfg):
        self.bad = cfg.model_options.get("bad", False)
    def scalar_delay(self, distance_m):
        calls["scalar"] += 1
        return float("nan") if self.bad else distance_m / 1500.0

class PlainLoss:
    '''PER 0, without never_loses: the channel asks it and draws nothing.'''
    uses_source_level = False
    def __init__(self, cfg):
        pass
    def packet_error_rate(self, source_level_db, distance_m, bits):
        calls["per"] += 1
        return 0.0

class Lossless(PlainLoss):
    never_loses = True
"""


@pytest.fixture
def plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    name = f"declared_{abs(hash(str(tmp_path))) % 10**8}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(PLUGINS))
    monkeypatch.syspath_prepend(str(tmp_path))
    __import__(name)
    yield name, sys.modules[name]
    sys.modules.pop(name, None)


def _run(cfg: dict, medium_cls=Reach, seed: int = 3) -> tuple[list, dict]:
    """Unicasts and broadcasts among 5 UUVs, one of them dead after t = 1."""
    rng = np.random.default_rng(5)
    medium = medium_cls(rng.uniform(0, 40, (5, 3)), rng.random((5, 5)) < 0.6)
    env, log = simpy.Environment(), Log()
    with import_permission():
        ch = AcousticChannel(env, ChannelConfig(**cfg), medium, np.random.default_rng(seed), [log])
    m = [ch.modem(i) for i in range(5)]
    for k in range(60):
        s, to = k % 5, (k * 3 + 1) % 5
        msg = hop(s) if k % 4 == 0 else ping(s, None if to == s else to)
        at(env, 0.05 * k, lambda mm=m[s], msg=msg: mm.send(msg))
    at(env, 1.0, lambda: ch.disable(4))
    env.run(until=10)
    return log.rows, ch.stats()


def test_the_builtin_models_declare_their_shortcuts() -> None:
    assert never_loses(NoLoss()) and never_loses(BernoulliLoss(0.0))
    assert not never_loses(BernoulliLoss(0.1))
    assert scalar_delay(PropagationDelay(1500.0))(150.0) == 150.0 / 1500.0
    assert scalar_delay(NoDelay())(150.0) == 0.0
    assert scalar_delay(SoundSpeedProfile([(0.0, 1500.0)])) is None  # needs depths


def test_a_model_that_declares_nothing_gets_the_safe_defaults(plugins) -> None:
    name, mod = plugins
    assert not never_loses(mod.PlainLoss(None)) and scalar_delay(mod.PlainDelay(None)) is None
    assert never_loses(mod.Lossless(None))

    class Sloppy:  # says nothing at all, not even uses_depth
        pass

    assert not never_loses(Sloppy()) and scalar_delay(Sloppy()) is None
    assert not never_loses(LinkBudget.__new__(LinkBudget))  # declares False


def test_plugins_without_declarations_give_the_builtins_results(plugins) -> None:
    """Plain plug-ins (the general path: delay() per link, PER asked) give exactly the
    deliveries, arrival times and counters of the built-ins (the fast paths)."""
    name, mod = plugins
    builtin = _run({})
    plain = _run({"propagation": f"{name}:PlainDelay", "reception": f"{name}:PlainLoss"})
    assert plain == builtin
    assert _run({"sound_speed_m_s": 1485.0})[0] != builtin[0]  # the comparison sees a change
    assert mod.calls["delay"] > 0 and mod.calls["per"] > 0 and mod.calls["scalar"] == 0
    rows, stats = plain
    assert stats["unreachable"]["ping"] > 0 and stats["disabled"]["ping"] > 0 and len(rows) > 40


def test_declared_shortcuts_of_a_plugin_are_used_and_checked(plugins) -> None:
    name, mod = plugins
    builtin = _run({})
    fast = _run({"propagation": f"{name}:FastDelay", "reception": f"{name}:Lossless"})
    assert fast == builtin
    assert mod.calls["scalar"] > 0 and mod.calls["per"] == 0  # declared lossless: not asked
    bad = {"propagation": f"{name}:FastDelay", "model_options": {"bad": True}}
    with pytest.raises(
        ModelOutputError, match=r"channel\.propagation = .*scalar_delay returned nan"
    ):
        _run(bad)
