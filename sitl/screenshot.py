"""A PNG of a recording as the Rerun viewer shows it, from a headless viewer (``sitl plot DIR --screenshot``)."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO

#: Headless screenshots: how long to wait for the viewer to load a file and paint [s], and how often to ask.
SCREENSHOT_LOAD_TIMEOUT_S = 60.0
SCREENSHOT_POLL_S = 0.25
#: Frames the software rasterizer gets after loading, so every view has painted its data before the shot [s].
SCREENSHOT_SETTLE_S = 3.0


def screenshot(rrd: Path, png: Path, window_size: tuple[int, int] = (1280, 720), port: int | None = None) -> Path:
    """A PNG of the viewer showing ``rrd`` with its stored blueprint, from a headless viewer (needs a Vulkan
    driver; on a CPU-only Debian machine ``mesa-vulkan-drivers`` and ``libvulkan1``).  ``rerun --screenshot-to``
    shoots before a large file has loaded, so this drives the viewer: open, wait for the load, shoot, quit.
    The viewer's server listens on 127.0.0.1:``port`` (a free one by default) for the few seconds this takes."""
    from rerun.experimental import ViewerClient  # rerun only when a screenshot is asked for

    if port is None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = int(sock.getsockname()[1])
    exe = Path(sys.executable).with_name("rerun")
    exe_s = str(exe) if exe.exists() else shutil.which("rerun") or "rerun"
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(
            [exe_s, "--headless", "--window-size", f"{window_size[0]}x{window_size[1]}", "--port", str(port),
             "--bind", "127.0.0.1", "--hide-welcome-screen"],
            stdout=subprocess.DEVNULL, stderr=err,
        )
        try:
            deadline = time.monotonic() + SCREENSHOT_LOAD_TIMEOUT_S
            client = None
            while client is None:
                try:
                    client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                    client.get_state()
                except Exception:  # the server is not up yet
                    client = None
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError(viewer_failed(err)) from None
                    time.sleep(SCREENSHOT_POLL_S)
            client.open(str(Path(rrd).resolve()))
            while client.get_state().loading:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{rrd}: the viewer did not finish loading")
                time.sleep(SCREENSHOT_POLL_S)
            time.sleep(SCREENSHOT_SETTLE_S)
            png = Path(png).resolve()
            png.parent.mkdir(parents=True, exist_ok=True)
            client.save_screenshot(str(png))
        finally:
            if proc.poll() is None:
                proc.terminate()
            proc.wait(timeout=SCREENSHOT_LOAD_TIMEOUT_S)
    return png


#: What a headless screenshot needs on a machine without a GPU (Debian package names).
VULKAN_HINT = ("it needs a Vulkan driver: on a CPU-only Debian or Ubuntu machine `apt-get install "
               "mesa-vulkan-drivers libvulkan1` (lavapipe)")


def viewer_failed(err: IO[bytes]) -> str:
    """Why the headless viewer did not start: the hint, and the last line it wrote, if any."""
    err.seek(0)
    lines = [ln for ln in err.read().decode(errors="replace").splitlines() if ln.strip()]
    said = f"; the viewer said: {lines[-1].strip()}" if lines else ""
    return f"the headless viewer did not start: {VULKAN_HINT}{said}"
