"""Replaying recordings: instructions without a display, the web viewer, headless Chromium."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import uuvnet
from uuvnet.app import replay as replay_mod
from uuvnet.app.cli.replay import replay_command
from uuvnet.app.recording import RerunRecorder
from uuvnet.app.replay import WebViewerServer, free_port, replay

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# Largest patch of UUV green (pixels) that counts as the rendered fleet: the 12 UUVs,
# drawn 3 m in radius, gather at the root by the end of the run (where the viewer opens);
# the only other green, the viewer's "INFO" letters, makes patches of a few dozen pixels.
MIN_BLOB_PX = 150
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="module")
def big_green_rrd(tmp_path_factory) -> Path:
    """A real quick run, recorded with big UUV points so they show in a screenshot."""
    path = tmp_path_factory.mktemp("replay") / "quick.rrd"
    uuvnet.run("quick", seed=1, observers=[RerunRecorder(path, uuv_radius_m=3.0)])
    return path


def _no_display(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")


def test_replay_without_display_says_how_to_open_it(big_green_rrd, monkeypatch):
    _no_display(monkeypatch)

    def no_viewer(*args, **kwargs):
        raise AssertionError("must not start a viewer without a display")

    monkeypatch.setattr(replay_mod.subprocess, "call", no_viewer)
    lines: list[str] = []
    assert replay(big_green_rrd, echo=lines.append) == 0
    text = "\n".join(lines)
    assert f"rerun {big_green_rrd}" in text
    assert f"rerun --serve-web --bind 127.0.0.1 {big_green_rrd}" in text
    assert "http://127.0.0.1:9090/?url=" in text
    res = CliRunner().invoke(replay_command, [str(big_green_rrd)])
    assert res.exit_code == 0 and "No display available" in res.output


def test_replay_with_display_opens_the_native_viewer(big_green_rrd, monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setenv("DISPLAY", ":0")
    calls = []
    monkeypatch.setattr(replay_mod.subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    assert replay(big_green_rrd) == 0
    assert calls == [[replay_mod.rerun_executable(), str(big_green_rrd)]]
    exe = Path(calls[0][0])
    assert exe.exists() and os.access(exe, os.X_OK)


def test_replay_refuses_a_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        replay(tmp_path / "missing.rrd")
    res = CliRunner().invoke(replay_command, [str(tmp_path / "missing.rrd")])
    assert res.exit_code != 0


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _poll(cond, timeout_s: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
        if proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.1)  # returns at once if it died
        else:
            time.sleep(0.05)  # poll interval only


def test_replay_web_serves_the_viewer_and_stops_on_ctrl_c(big_green_rrd):
    web, grpc = free_port(), free_port()
    code = "from uuvnet.app.cli.replay import replay_command; replay_command()"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(big_green_rrd), "--web",
         "--web-port", str(web), "--port", str(grpc)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
        # as a terminal's Ctrl-C finds it: a suite started in the background (`cmd &`)
        # ignores SIGINT, and a child inherits that, so its Ctrl-C would never arrive
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(
        target=lambda: lines.extend(ln.decode(errors="replace") for ln in proc.stdout),
        daemon=True,
    )
    reader.start()
    url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
    try:
        _poll(lambda: any(url in ln for ln in lines), 60, "the URL to be printed", proc)
        assert _listening(web) and _listening(grpc)
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as resp:
            assert resp.status == 200
            assert b"rerun" in resp.read().lower()
        os.kill(proc.pid, signal.SIGINT)  # Ctrl-C: the command stops its server
        # a bound, not a pause: the server gets 10 s for SIGTERM and 10 s after SIGKILL,
        # and a loaded 2-core machine adds the interpreter's own exit
        assert proc.wait(timeout=90) == 0, "".join(lines)
        reader.join(timeout=30)  # the server held our stdout too: it is gone
        assert not reader.is_alive()
        assert not _listening(web) and not _listening(grpc)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def _green_blob(png: bytes) -> tuple[int, float]:
    """Size and box fill ratio of the largest connected patch of UUV green."""
    import matplotlib.image
    from scipy import ndimage

    img = matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3] * 255
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    mask = (g > 90) & (g - r > 50) & (g - b > 40)
    labels, n = ndimage.label(mask)
    if n == 0:
        return 0, 0.0
    sizes = np.bincount(labels.ravel())[1:]
    k = int(np.argmax(sizes)) + 1
    sl = ndimage.find_objects(labels)[k - 1]
    box = (sl[0].stop - sl[0].start) * (sl[1].stop - sl[1].start)
    return int(sizes[k - 1]), float(sizes[k - 1] / box)


@pytest.mark.browser
def test_web_viewer_renders_the_fleet_in_headless_chromium(big_green_rrd, tmp_path):
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    t0 = time.monotonic()
    log = open(tmp_path / "rerun-serve-web.log", "wb")  # noqa: SIM115
    shot = tmp_path / "viewer.png"
    blob = (0, 0.0)
    try:
        with WebViewerServer(big_green_rrd, log=log) as server, sync_api.sync_playwright() as p:
            profile = tempfile.mkdtemp(prefix="chromium-profile-", dir=tmp_path)
            ctx = p.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                args=CHROMIUM_ARGS,
                headless=True,
                viewport={"width": 1280, "height": 800},
            )
            try:
                page = ctx.new_page()
                page.goto(server.url, wait_until="load", timeout=60_000)
                # On a loaded 2-core machine a software-rendered (SwiftShader) frame can take
                # longer than playwright's default 30 s screenshot timeout: a screenshot that
                # times out is a frame not yet drawn, so poll again until the deadline.
                deadline = time.monotonic() + 180
                png = b""
                while (left := deadline - time.monotonic()) > 0:
                    try:
                        png = page.screenshot(timeout=max(1_000, min(60_000, left * 1000)))
                    except sync_api.TimeoutError:
                        continue
                    blob = _green_blob(png)
                    if blob[0] >= MIN_BLOB_PX and blob[1] >= 0.35:
                        break
                    page.wait_for_timeout(250)  # poll interval
                if png:
                    shot.write_bytes(png)
            finally:
                ctx.close()
    finally:
        log.close()
    elapsed = time.monotonic() - t0
    assert blob[0] >= MIN_BLOB_PX and blob[1] >= 0.35, (
        f"no rendered fleet after {elapsed:.0f} s: largest green patch {blob}; "
        f"screenshot {shot}, server log {tmp_path / 'rerun-serve-web.log'}"
    )
    print(f"web viewer rendered the fleet after {elapsed:.1f} s (green patch {blob})")
