"""Open a recorded run in the Rerun viewer (native, or the web viewer on 127.0.0.1).

``uuvnet replay RUN.rrd`` starts the native viewer when a display is available and
otherwise prints how to open the file; ``--web`` serves the web viewer instead and prints
its URL. :class:`WebViewerServer` runs ``rerun --serve-web`` as its own process group so
it can be stopped cleanly (the browser test uses it too).
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any
from urllib.parse import quote

from uuvnet.app.signals import sigterm_as_interrupt, tie_child_to_parent


def rerun_executable() -> str:
    """Path of the native ``rerun`` binary shipped with rerun-sdk (not the Python wrapper)."""
    env = os.environ.get("RERUN_CLI_PATH")
    if env:
        return env
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun.exe" if os.name == "nt" else "rerun")
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("no rerun executable found; install rerun-sdk")
    return found


def tool_path(name: str) -> str:
    """The ``name`` command installed with uuvnet, by its real path, for hints the user
    copies: the one next to this Python (a venv's ``bin``, active or not), else the one
    on ``PATH``, else the bare name."""
    here = Path(sys.executable).parent / name
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    return shutil.which(name) or name


def has_display() -> bool:
    """True when a native window can be opened (X11/Wayland on Linux; always elsewhere)."""
    if sys.platform.startswith("linux") or "bsd" in sys.platform:
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def web_viewer_url(web_port: int, grpc_port: int, host: str = "127.0.0.1") -> str:
    """The web viewer's URL, connected to the gRPC server that streams the recording."""
    proxy = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={quote(proxy, safe='')}"


def instructions(path: str | Path) -> str:
    """How to open a recording by hand (the commands by their real paths, so they run
    as printed without an activated venv)."""
    p = shlex.quote(str(path))
    rerun, uuvnet = shlex.quote(tool_path("rerun")), shlex.quote(tool_path("uuvnet"))
    return (
        f"No display available to open the Rerun viewer on {p}.\n"
        f"On a machine with a display:   {rerun} {p}\n"
        f"In a browser (served here):    {rerun} --serve-web --bind 127.0.0.1 {p}\n"
        "  then open http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy\n"
        f"  (or: {uuvnet} replay {p} --web); forward the ports 9090 and 9876 with ssh -L\n"
        "  to view it from another machine."
    )


class WebViewerServer:
    """``rerun --serve-web`` on 127.0.0.1 serving one recording, in its own process group.

    With ``path=None`` it serves no file: SDKs stream to its gRPC port (:attr:`grpc_url`)
    and the web viewer shows what arrives (live mode). Use as a context manager;
    :attr:`url` is the page to open. :meth:`stop` kills the whole process group (the
    native viewer binary and anything it started).
    """

    def __init__(
        self,
        path: str | Path | None,
        web_port: int | None = None,
        grpc_port: int | None = None,
        host: str = "127.0.0.1",
        log: IO[Any] | int | None = subprocess.DEVNULL,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.host = host
        self.web_port = web_port or free_port(host)
        self.grpc_port = grpc_port or free_port(host)
        self.log = log
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        """The web viewer's page, connected to this server."""
        return web_viewer_url(self.web_port, self.grpc_port, self.host)

    @property
    def grpc_url(self) -> str:
        """Where an SDK streams to (``RecordingStream.connect_grpc`` / ``GrpcSink``)."""
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def command(self) -> list[str]:
        cmd = [rerun_executable(), "--serve-web", "--bind", self.host]
        cmd += ["--web-viewer-port", str(self.web_port), "--port", str(self.grpc_port)]
        return cmd + ([] if self.path is None else [str(self.path)])

    def start(self, timeout_s: float = 30.0) -> WebViewerServer:
        """Start the server and wait (bounded) until both ports accept connections."""
        if self.path is not None and not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such recording")
        self.proc = subprocess.Popen(
            self.command(),
            stdin=subprocess.DEVNULL,
            stdout=self.log,
            stderr=subprocess.STDOUT if self.log is not None else None,
            **tie_child_to_parent(),  # own process group; killed with us, even by SIGKILL
        )
        deadline = time.monotonic() + timeout_s
        pending = {self.web_port, self.grpc_port}
        while pending:
            if self.proc.poll() is not None:
                raise RuntimeError(f"rerun --serve-web exited with code {self.proc.returncode}")
            if time.monotonic() > deadline:
                self.stop()
                raise TimeoutError(f"rerun --serve-web did not listen within {timeout_s} s")
            for port in list(pending):
                with socket.socket() as s:
                    s.settimeout(0.2)
                    if s.connect_ex((self.host, port)) == 0:
                        pending.discard(port)
            if pending:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.proc.wait(timeout=0.1)  # bounded wait, returns early if it dies
        return self

    def wait(self) -> int:
        """Block until the server exits."""
        assert self.proc is not None
        return self.proc.wait()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Terminate the process group, then kill it if it does not exit in time."""
        proc = self.proc
        if proc is None or proc.returncode is not None:
            return
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=timeout_s)
                break
            except subprocess.TimeoutExpired:
                continue

    def __enter__(self) -> WebViewerServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def replay(
    path: str | Path,
    web: bool = False,
    *,
    web_port: int | None = None,
    grpc_port: int | None = None,
    echo: Callable[[str], None] = print,
) -> int:
    """Open ``path`` in the Rerun viewer; returns the viewer's exit code.

    ``web=False``: the native viewer, or, with no display, print how to open it (exit 0).
    ``web=True``: serve the web viewer on 127.0.0.1, print its URL, run until Ctrl-C.
    """
    from uuvnet.app.recording.reader import check_rrd

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such recording")
    check_rrd(path)  # ValueError naming the file: never serve what the viewer cannot read
    if web:
        server = WebViewerServer(path, web_port=web_port, grpc_port=grpc_port, log=None)
        try:
            with sigterm_as_interrupt():  # `kill` stops the server like Ctrl-C does
                server.start()
                echo(f"Serving {path} in the Rerun web viewer: {server.url}\n(Ctrl-C stops it)")
                return server.wait()
        except KeyboardInterrupt:  # Ctrl-C is how a web replay ends
            return 0
        finally:
            server.stop()
    if not has_display():
        echo(instructions(path))
        return 0
    return subprocess.call([rerun_executable(), str(path)])
