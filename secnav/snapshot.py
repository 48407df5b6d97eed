"""A screenshot of the real Rerun viewer showing a recording, with the data loaded and the time cursor placed.

``rerun --headless --screenshot-to`` takes its picture before the data has arrived; here the viewer runs
headless (``rerun --headless --port P``, Vulkan; on a machine without a GPU Mesa's lavapipe renders on the CPU)
and is driven through ``rerun.experimental.ViewerClient``: open the file, wait for its timelines, put the cursor
on ``sim_time`` = T, then wait until two consecutive small screenshots are identical (the viewer fetches a
file's chunks in the background, and its start-up notices fade out) before taking the full-size one.

:func:`vulkan_missing` says why the viewer cannot start here (no Vulkan loader or no driver), or None.
"""

from __future__ import annotations

import ctypes.util
import glob
import io
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from secnav.files import atomic_write_bytes

__all__ = ["SnapshotError", "SnapshotInfo", "snapshot", "vulkan_missing"]

TIMELINE = "sim_time"
ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
VULKAN_APT = "apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1"


class SnapshotError(RuntimeError):
    """The viewer could not be started or did not show the recording."""


@dataclass(frozen=True)
class SnapshotInfo:
    """What :func:`snapshot` wrote: the PNG, the time it shows, the recording's time range, the view names."""

    path: Path
    time_s: float
    start_s: float
    end_s: float
    views: tuple[str, ...]
    settle_s: float  # seconds from opening the file to a stable picture


def vulkan_missing() -> str | None:
    """None where the viewer can render (a Vulkan loader and an installable client driver), else the reason."""
    if ctypes.util.find_library("vulkan") is None:
        return f"no Vulkan loader (libvulkan.so.1); install it: {VULKAN_APT}"
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return None
    if not any(glob.glob(os.path.join(d, "*.json")) for d in ICD_DIRS):
        return f"no Vulkan driver in {', '.join(ICD_DIRS)}; install Mesa's software one: {VULKAN_APT}"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rerun_command() -> list[str]:
    """The rerun viewer of the installed rerun-sdk: the ``rerun`` script beside this Python, else ``-m rerun``."""
    script = Path(sys.executable).with_name("rerun")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "rerun"]


def _start_viewer(size: tuple[int, int], port: int, log: Any) -> subprocess.Popen:
    env = dict(os.environ)
    env.setdefault("WGPU_BACKEND", "vulkan")
    env["RERUN_APP_ONLY"] = "true"  # no analytics prompt
    cmd = [*_rerun_command(), "--headless", "--port", str(port), "--window-size", f"{size[0]}x{size[1]}"]
    cmd.append("--hide-welcome-screen")
    # Its own process group: the python shim starts the native viewer as a child, and both must go at the end.
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _stop_viewer(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def _connect(proc: subprocess.Popen, port: int, deadline: float) -> Any:
    from rerun.experimental import ViewerClient

    while True:
        if proc.poll() is not None:
            raise SnapshotError(f"the viewer exited with status {proc.returncode} before it listened")
        try:
            client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
            client.get_state()
            return client
        except Exception as err:
            if time.monotonic() > deadline:
                raise SnapshotError(f"the viewer did not answer on port {port}: {err}") from err
            time.sleep(0.2)


def _time_range(client: Any, deadline: float) -> tuple[float, float, tuple[str, ...]]:
    """Wait until the active recording reports its ``sim_time`` range; returns it in seconds, and the views."""
    while True:
        state = client.get_state()
        for rec in state.recordings:
            if rec.store_id != state.active_recording:
                continue
            for tl in rec.timelines:
                if tl.name == TIMELINE and tl.start is not None and tl.end is not None and not state.loading:
                    return tl.start / 1e9, tl.end / 1e9, tuple(v.name for v in state.views)
        if time.monotonic() > deadline:
            raise SnapshotError(f"the recording showed no {TIMELINE} timeline (is it a secnav recording?)")
        time.sleep(0.2)


def _settle(client: Any, deadline: float, interval_s: float = 0.7) -> None:
    """Until two consecutive thumbnails are equal: the chunks have arrived and nothing animates."""
    previous = None
    while time.monotonic() < deadline:
        thumb = client.take_screenshot(max_size=480)
        if thumb == previous:
            return
        previous = thumb
        time.sleep(interval_s)
    # A picture that never settled is still a picture; the caller sees the time it took in settle_s.


def snapshot(
    rrd: str | Path,
    out_png: str | Path,
    *,
    time_s: float | None = None,
    size: tuple[int, int] = (1600, 900),
    timeout_s: float = 60.0,
    colors: int | None = None,
) -> SnapshotInfo:
    """Screenshot of the viewer showing ``rrd`` with the cursor at ``time_s`` seconds of ``sim_time`` (None: end).

    ``colors``: write a palette PNG of that many colours (2..256; about a fifth of the size, for docs).

    Raises :class:`SnapshotError` when the viewer cannot start or show the file, ``ValueError`` for a ``time_s``
    outside the recording's range, ``FileNotFoundError`` for a missing file.
    """
    rrd = Path(rrd).resolve()
    if colors is not None and not 2 <= colors <= 256:
        raise ValueError(f"--colors {colors} is outside 2..256")
    if not rrd.is_file():
        raise FileNotFoundError(f"no such recording: {rrd}")
    reason = vulkan_missing()
    if reason is not None:
        raise SnapshotError(reason)
    port = _free_port()
    log_path = Path(out_png).with_suffix(".viewer.log")
    log_path.parent.mkdir(parents=True, exist_ok=True)
    keep_log = False  # only a viewer that failed leaves its log, named in the error
    with open(log_path, "wb") as log:
        proc = _start_viewer(size, port, log)
        try:
            return _shoot(proc, port, rrd, Path(out_png), time_s, time.monotonic() + timeout_s, colors)
        except SnapshotError as err:
            keep_log = True
            tail = log_path.read_text(errors="replace").strip().splitlines()[-3:]
            raise SnapshotError(f"{err}; viewer log {log_path}: {' | '.join(tail)}") from err
        finally:
            _stop_viewer(proc)
            if not keep_log:
                log_path.unlink(missing_ok=True)


def _palette(png: bytes, colors: int) -> bytes:
    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    buf = io.BytesIO()
    image.quantize(colors=colors, dither=Image.Dither.NONE).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def _shoot(
    proc: subprocess.Popen,
    port: int,
    rrd: Path,
    out_png: Path,
    time_s: float | None,
    deadline: float,
    colors: int | None,
) -> SnapshotInfo:
    client = _connect(proc, port, deadline)
    t_open = time.monotonic()
    client.open(str(rrd))
    start, end, views = _time_range(client, deadline)
    t = end if time_s is None else float(time_s)
    if not start - 1e-9 <= t <= end + 1e-9:
        raise ValueError(f"--time {t:g} s is outside the recording's {TIMELINE} range [{start:g}, {end:g}] s")
    client.set_time(timeline=TIMELINE, duration=t, play_state="paused")
    _settle(client, deadline)
    png = client.take_screenshot()
    if not png:
        raise SnapshotError("the viewer returned an empty screenshot")
    atomic_write_bytes(out_png, png if colors is None else _palette(png, colors))
    return SnapshotInfo(out_png, t, start, end, views, time.monotonic() - t_open)
