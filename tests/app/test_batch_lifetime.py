"""Batches clean up and say the truth: workers end with a killed ``mc``, SIGTERM is Ctrl-C,
one batch per results file, exit codes, progress in logs, a loopback dask dashboard."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import pytest
from click.testing import CliRunner
from rich.console import Console

import uuvnet.app.batch.executors as executors
from uuvnet.app.batch import read_records, run_batch
from uuvnet.app.batch.records import FileLock
from uuvnet.app.cli.mc import EXIT_INTERRUPTED, EXIT_RAISED, mc_command
from uuvnet.sim.simulation import Simulation

UUVNET = str(Path(sys.executable).with_name("uuvnet"))


def children(pid: int) -> set[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            status = (d / "status").read_text()
        except OSError:
            continue
        for line in status.splitlines():
            if line.startswith("PPid:") and int(line.split()[1]) == pid:
                out.add(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(cond, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout_s} s: {what}")
        time.sleep(0.05)


needs_proc = pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")


@needs_proc
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_end_with_a_killed_mc(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "b.jsonl"
    proc = subprocess.Popen(
        [UUVNET, "mc", "quick", "-n", "200", "-w", "2", "--no-progress", "-o", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        wait_for(lambda: len(children(proc.pid)) >= 2, 60, "two pool workers started")
        wait_for(lambda: out.exists() and out.stat().st_size > 0, 60, "a first run recorded")
        workers = children(proc.pid)
        proc.send_signal(sig)
        code = proc.wait(timeout=30)
        wait_for(lambda: not any(alive(p) for p in workers), 10, "workers gone")
    finally:
        if proc.poll() is None:
            proc.kill()
    if sig == signal.SIGTERM:  # handled like Ctrl-C: a message and the documented code
        assert code == EXIT_INTERRUPTED
        assert b"interrupted:" in proc.stderr.read()
    else:
        assert code == -signal.SIGKILL
    assert all(r["success"] is not None for r in read_records(out))


@needs_proc
def test_end_with_parent_is_what_stops_orphans(tmp_path: Path) -> None:
    """The mechanism alone, with its negative control: a grandchild that calls
    end_with_parent dies with its killed parent; one that does not, survives."""
    for call, survives in [(True, False), (False, True)]:
        code = (
            "import os, time\n"
            "from uuvnet.app.signals import end_with_parent\n"
            "if os.fork() == 0:\n"
            f"    {'end_with_parent()' if call else 'pass'}\n"
            "    print(os.getpid(), flush=True)  # ready: after the call\n"
            "    time.sleep(60); os._exit(0)\n"
            "time.sleep(60)\n"
        )
        parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        grandchild = int(parent.stdout.readline())
        try:
            parent.kill()
            parent.wait()
            if survives:  # observe it for a second: it must not go away
                deadline = time.monotonic() + 1.0
                while time.monotonic() < deadline:
                    assert alive(grandchild)
                    time.sleep(0.05)
            else:
                wait_for(lambda g=grandchild: not alive(g), 10, "grandchild gone")
        finally:
            if alive(grandchild):
                os.kill(grandchild, signal.SIGKILL)


def test_second_batch_on_a_locked_file_refuses(tmp_path: Path) -> None:
    out = tmp_path / "locked.jsonl"
    args = ["quick", "-n", "1", "-w", "1", "--no-progress", "-o", str(out)]
    with FileLock(out):  # another batch holds the file
        res = CliRunner().invoke(mc_command, args)
        assert res.exit_code == 2, res.output
        assert "another uuvnet mc or sweep is writing" in res.output
        assert read_records(out) == []
    res = CliRunner().invoke(mc_command, args)  # negative control: released, it runs
    assert res.exit_code == 0, res.output
    assert len(read_records(out)) == 1


def test_batch_with_a_raising_run_exits_non_zero(tmp_path: Path, monkeypatch) -> None:
    original = Simulation.run
    args = ["quick", "-n", "2", "-w", "1", "--no-progress"]
    res = CliRunner().invoke(mc_command, [*args, "-o", str(tmp_path / "ok.jsonl")])
    assert res.exit_code == 0, res.output  # negative control

    def boom(self: Simulation):
        if self.seed == 1:
            raise RuntimeError("boom")
        return original(self)

    monkeypatch.setattr(Simulation, "run", boom)
    res = CliRunner().invoke(mc_command, [*args, "-o", str(tmp_path / "bad.jsonl")])
    assert res.exit_code == EXIT_RAISED, res.output
    assert "1 of 2 runs raised (RuntimeError: boom)" in res.output


def test_results_file_must_be_a_regular_file(tmp_path: Path) -> None:
    for target, why in [("/dev/full", "not a regular file"), (str(tmp_path), "is a folder")]:
        res = CliRunner().invoke(mc_command, ["quick", "-n", "1", "-o", target])
        assert res.exit_code == 2 and why in res.output, res.output
        assert "Traceback" not in res.output


def test_progress_lines_when_not_a_terminal(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(executors, "PROGRESS_LOG_EVERY_S", 0.01)
    original = Simulation.run

    def slow(self: Simulation):
        time.sleep(0.1)  # a run that lasts several progress periods
        return original(self)

    monkeypatch.setattr(Simulation, "run", slow)
    for terminal in (False, True):
        buf = io.StringIO()
        console = Console(file=buf, force_terminal=terminal, width=120)
        run_batch("quick", [0, 1], tmp_path / f"{terminal}.jsonl", workers=1, console=console)
        lines = [x for x in buf.getvalue().splitlines() if "runs, ok" in x]
        if terminal:
            assert lines == []  # the live bar instead
        else:
            assert len(lines) >= 2 and lines[-1].startswith("quick: 2/2 runs, ok 2")


def _dashboard_hosts(options: dict | None) -> set[str]:
    with ExitStack() as stack:
        # no workers: the scheduler (and its dashboard) is what is checked, and it is quick
        client, _ = executors._dask_client("local-dask", 0, options, stack)
        sockets = client.cluster.scheduler.http_server._sockets.values()
        assert client.cluster.scheduler.address.startswith("tcp://127.0.0.1:")
        return {s.getsockname()[0] for s in sockets}


def test_local_dask_dashboard_on_loopback() -> None:
    pytest.importorskip("distributed")
    assert _dashboard_hosts(None) == {"127.0.0.1"}
    # negative control: the old setting listens on every interface, which the check sees
    assert _dashboard_hosts({"dashboard_address": ":0"}) - {"127.0.0.1"}


def test_dask_watch_says_when_no_worker_is_left() -> None:
    """A cluster whose workers all went away is reported, and their return too."""

    class FakeClient:
        def __init__(self) -> None:
            self.workers = [{"w1": 1}, {}, {}, {"w2": 1}]

        def nthreads(self) -> dict[str, int]:
            return self.workers.pop(0) if len(self.workers) > 1 else self.workers[0]

    buf = io.StringIO()
    watch = executors._WorkerWatch(FakeClient(), Console(file=buf, width=200), period_s=0.01)
    wait_for(lambda: "workers again" in buf.getvalue(), 10, "the return reported")
    watch.stop()
    text = buf.getvalue()
    assert text.count("no worker left") == 1 and text.index("no worker left") < text.index("again")
    # negative control: a cluster that keeps its workers says nothing
    buf2 = io.StringIO()
    steady = FakeClient()
    steady.workers = [{"w1": 1}]
    watch = executors._WorkerWatch(steady, Console(file=buf2), period_s=0.01)
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        time.sleep(0.05)
    watch.stop()
    assert buf2.getvalue() == ""


@needs_proc
def test_replay_web_server_ends_with_the_command(tmp_path: Path) -> None:
    """``kill`` (SIGTERM, handled) and ``kill -9`` (SIGKILL, which no handler sees) of
    ``uuvnet replay --web`` both take its rerun server down: no orphan process."""
    rrd = tmp_path / "run.rrd"
    from uuvnet.app.cli.main import main

    res = CliRunner().invoke(
        main, ["run", "quick", "-q", "--set", "run.t_max_s=3", "--record", str(rrd)]
    )
    assert rrd.is_file(), res.output
    for sig in (signal.SIGTERM, signal.SIGKILL):
        proc = subprocess.Popen(
            [UUVNET, "replay", str(rrd), "--web"], stdout=subprocess.PIPE, text=True
        )
        server: set[int] = set()
        try:
            assert proc.stdout.readline().startswith("Serving"), "the viewer did not start"
            server = children(proc.pid)
            assert server, "no rerun server process"
            proc.send_signal(sig)
            proc.wait(timeout=30)
            wait_for(lambda s=server: not any(alive(p) for p in s), 15, f"server gone ({sig})")
        finally:
            if proc.poll() is None:
                proc.kill()
            for p in server:
                if alive(p):
                    os.killpg(p, signal.SIGKILL)


@needs_proc
def test_an_untied_server_outlives_a_killed_parent(tmp_path: Path) -> None:
    """Negative control for the test above: a parent that starts the same rerun server
    without ``tie_child_to_parent`` and is SIGKILLed leaves it running (the orphan the
    check must see)."""
    from uuvnet.app.replay import WebViewerServer

    cmd = WebViewerServer(None).command()
    code = (
        "import subprocess, sys; "
        f"p = subprocess.Popen({cmd!r}, start_new_session=True, "
        "stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL); "
        "print(p.pid, flush=True); sys.stdin.read()"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    pid = int(parent.stdout.readline())
    try:
        parent.kill()
        parent.wait(timeout=30)
        assert alive(pid), "an untied server died with its parent: the control shows nothing"
    finally:
        if alive(pid):
            os.killpg(pid, signal.SIGKILL)


def _group_alive(pgid: int) -> set[int]:
    """Live (not zombie) processes of the process group ``pgid``."""
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if os.getpgid(int(d.name)) == pgid and alive(int(d.name)):
                    out.add(int(d.name))
            except OSError:
                continue
    return out


@needs_proc
@pytest.mark.parametrize("command", ["mc", "sweep"])
def test_sigterm_of_a_dask_batch_is_clean(tmp_path: Path, command: str) -> None:
    """SIGTERM to ``mc --dask local`` / ``sweep --dask local`` once it has recorded a run:
    exit 130 within 30 s, no traceback or error on stderr, no process of its group left,
    every recorded line whole."""
    pytest.importorskip("distributed")
    if command == "mc":
        runs = tmp_path / "b.jsonl"
        args = ["mc", "quick", "-n", "200", "-o", str(runs)]
    else:
        runs = tmp_path / "s" / "runs.jsonl"
        args = ["sweep", "quick", "--set", "fleet.n_uuvs=6,8", "-n", "100", "-o", str(runs.parent)]
    proc = subprocess.Popen(
        [UUVNET, *args, "-w", "2", "--dask", "local", "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own group: what it leaves behind is findable
    )
    try:
        wait_for(lambda: runs.exists() and runs.stat().st_size > 0, 120, "a first run recorded")
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - t0 < 30
        wait_for(lambda: not _group_alive(proc.pid), 15, "every process of its group gone")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == EXIT_INTERRUPTED, err
    bad = [x for x in err.splitlines() if "Traceback" in x or "Error" in x]
    assert bad == [], err
    assert "interrupted:" in err
    assert all(r["success"] is not None for r in read_records(runs))
    assert runs.read_bytes().endswith(b"\n")


def test_dask_logs_are_silent_while_closing_and_come_back() -> None:
    """What distributed logs after the silence (our own shutdown) is dropped; before it
    (the control) and after the stack is done it is shown."""
    import logging

    seen: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            seen.append(record.getMessage())

    logger = logging.getLogger("distributed.worker")
    handler = Keep(logging.DEBUG)
    logger.addHandler(handler)
    try:
        with ExitStack() as stack:
            silence = executors._quiet_while_closing(stack)
            logger.error("before")
            silence()
            logger.error("Failed to communicate with scheduler during heartbeat.")
        logger.error("after")
    finally:
        logger.removeHandler(handler)
    assert seen == ["before", "after"]
