"""The channel reads a message's header only (docs/channel.md): any ``Header`` subclass
is carried, and its kinds are counted as they appear (no list of the protocol's kinds)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from uuvnet.acoustics.channel import COUNTERS
from uuvnet.acoustics.header import Header
from uuvnet.robot.messages import MESSAGE_KINDS, HopCount, Message

sys.path.insert(0, str(Path(__file__).parent))
from test_channel import LINE, at, build, inbox  # noqa: E402


@dataclass(frozen=True, slots=True)
class Beep(Header):
    """A message of no protocol: a header and a size, nothing else."""

    kind: ClassVar[str] = "beep"
    sender: int
    to: int | None = None
    size: int = 40

    @property
    def bits(self) -> int:
        return self.size


@dataclass(frozen=True, slots=True)
class Chirp(Beep):
    kind: ClassVar[str] = "chirp"
    vocabulary: ClassVar[tuple[str, ...]] = ("chirp", "tweet")


def test_a_header_of_no_protocol_is_carried_and_counted_as_it_appears() -> None:
    env, ch, _, _, m = build(LINE, bitrate_bps=400.0)
    at(env, 0.0, lambda: m[0].send(Beep(0)))
    at(env, 1.0, lambda: m[1].send(Beep(1, to=2, size=80)))
    env.run(until=5)
    assert [b.sender for b in inbox(m[2])] == [0, 1]
    s = ch.stats()
    assert s["sent"] == {"beep": 2}
    assert s["delivered"] == {"beep": 4}  # 3 for the broadcast, 1 for the unicast
    assert all(s[c] == {"beep": 0} for c in COUNTERS if c not in ("sent", "delivered"))


def test_a_vocabulary_lists_every_kind_of_its_protocol_from_its_first_message() -> None:
    env, ch, _, _, m = build(LINE)
    at(env, 0.0, lambda: m[0].send(Beep(0)))
    at(env, 1.0, lambda: m[0].send(Chirp(0)))
    at(env, 2.0, lambda: m[0].send(HopCount(sender=0, epoch=0, p0_db=100.0)))
    env.run(until=5)
    for name, by_kind in ch.stats().items():
        assert list(by_kind) == ["beep", "chirp", "tweet", *MESSAGE_KINDS], name
    s = ch.stats()
    assert s["sent"]["tweet"] == 0 and s["sent"]["hop_count"] == 1
    assert sum(s["sent"].values()) == 3


def test_the_robots_messages_declare_their_vocabulary() -> None:
    assert Message.vocabulary == MESSAGE_KINDS
    assert issubclass(Message, Header) and Header.vocabulary == ()
    assert not hasattr(HopCount(0, 0, 100.0), "__dict__")  # still slotted


def test_the_acoustics_package_loads_nothing_of_the_robot() -> None:
    """At run time too: importing every acoustics module loads no ``uuvnet.robot`` module
    (control: importing the robot's messages does, and the probe sees it)."""
    load_all = (
        "import sys, importlib, pkgutil, uuvnet.acoustics as a\n"
        "for m in pkgutil.iter_modules(a.__path__):\n"
        "    importlib.import_module('uuvnet.acoustics.' + m.name)\n"
    )
    show = "print(sorted(m for m in sys.modules if m.startswith('uuvnet.robot')))"
    for extra, expect in [
        ("", "[]"),
        ("import uuvnet.robot.messages\n", "'uuvnet.robot.messages'"),
    ]:
        out = subprocess.run(
            [sys.executable, "-c", load_all + extra + show],
            capture_output=True, text=True, check=True, timeout=120,
        )  # fmt: skip
        assert expect in out.stdout, out.stdout
