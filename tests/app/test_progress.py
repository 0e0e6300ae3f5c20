"""Long work shows progress (issue 18, item 8): ``uuvnet run`` and ``uuvnet figures``
draw a live line (simulated time, UUVs arrived) on a terminal, from an observer, at most
a few times a wall second; nothing in a pipe or with ``-q``. The terminal is a real
pseudo-terminal (``pty``), the log a real pipe."""

from __future__ import annotations

import io
import os
import pty
import re
import subprocess
import sys
import time
from pathlib import Path

from rich.console import Console

from uuvnet.app import progress
from uuvnet.app.progress import run_progress
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.sim.simulation import Simulation

UUVNET = str(Path(sys.executable).with_name("uuvnet"))
LINE = re.compile(r"t = ([\d.]+) s simulated \(limit [\d.]+ s\) (\d+)/(\d+) UUVs arrived")
ENV = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "160"}
ENV.pop("NO_COLOR", None)


def _on_pty(args: list[str], cwd: Path) -> str:
    """Run uuvnet with stdout and stderr on a new pseudo-terminal; all it wrote."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([UUVNET, *args], stdin=subprocess.DEVNULL, stdout=slave,
                            stderr=slave, env=ENV, cwd=cwd)  # fmt: skip
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: every writer closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(timeout=300) in (0, 1)
    return b"".join(chunks).decode("utf-8", "replace")


def _plain(text: str) -> str:
    return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text)


def test_run_on_a_terminal_shows_time_and_arrivals(tmp_path):
    out = _plain(_on_pty(["run", "quick", "--seed", "1"], tmp_path))
    lines = LINE.findall(out)
    assert lines, out[-2000:]
    times = [float(t) for t, _, _ in lines]
    assert times == sorted(times)  # simulated time moves forward
    _, arrived, n = lines[-1]  # the last line is the end of the run
    (connected, n_arrived), *_ = re.findall(r"arrived\s*│\s*(\d+) / (\d+)", out)
    assert int(n) == 12 and int(arrived) == int(n_arrived)
    (sim,) = re.findall(r"simulated / wall time\s*│\s*([\d.]+) s", out)
    assert abs(times[-1] - float(sim)) < 0.05


def test_quiet_flag_and_pipes_show_no_progress(tmp_path):
    out = _on_pty(["run", "quick", "--seed", "1", "-q"], tmp_path)
    assert "UUVs arrived" not in out and "simulated" not in out
    res = subprocess.run([UUVNET, "run", "quick", "--seed", "1"], capture_output=True,
                         env=ENV, cwd=tmp_path, timeout=300)  # fmt: skip
    assert res.returncode in (0, 1)
    assert b"UUVs arrived" not in res.stderr + res.stdout
    assert b"\x1b[" not in res.stderr  # not a byte of terminal control in the log
    assert b"rendezvous time" in res.stdout  # the summary is still there


def test_figures_on_a_terminal_show_each_run(tmp_path):
    args = ["figures", "quick", "--set", "fleet.n_uuvs=6", "--seed", "1", "--out", "f"]
    out = _plain(_on_pty(args, tmp_path))
    for variant in ("no faults: quick", "discard: quick", "waypoint: quick"):
        assert variant in out
    assert len(LINE.findall(out)) >= 3
    res = subprocess.run([UUVNET, *args[:-1], "g"], capture_output=True, env=ENV,
                         cwd=tmp_path, timeout=300)  # fmt: skip
    assert res.returncode == 0 and b"UUVs arrived" not in res.stderr + res.stdout


def _redraws(refresh_s: float) -> tuple[int, int, float]:
    """(lines drawn, ticks, wall seconds) of a quick run on a (forced) terminal console."""
    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=160)
    sc, path = load_scenario_with_path("quick")
    ticks = []

    class Count(progress.Observer):
        def on_tick(self, t, positions, status, moving) -> None:
            ticks.append(t)

    t0 = time.monotonic()
    with run_progress(console) as lines:
        obs = lines.observers("quick", sc)
        obs[0].refresh_s = refresh_s
        Simulation(sc, 1, base_dir=path.parent, observers=[*obs, Count()]).run()
    return len(LINE.findall(_plain(buf.getvalue()))), len(ticks), time.monotonic() - t0


def test_redraws_are_throttled_by_wall_time():
    drawn, ticks, wall = _redraws(progress.REFRESH_S)
    assert ticks > 50
    assert 2 <= drawn <= wall / progress.REFRESH_S + 3  # setup, every 0.25 s, the end
    # negative control: without the throttle every tick redraws
    drawn0, ticks0, _ = _redraws(0.0)
    assert drawn0 >= ticks0 > drawn


def test_a_console_that_is_no_terminal_gets_nothing():
    buf = io.StringIO()
    sc, path = load_scenario_with_path("quick")
    with run_progress(Console(file=buf, width=160)) as lines:
        assert lines.observers("quick", sc) == []  # not even an observer
    assert buf.getvalue() == ""
