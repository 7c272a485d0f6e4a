"""A screenshot of a recording as the rerun web viewer opens it, taken in headless Chromium.

    python scripts/screenshot_recording.py say.rrd -o say.png [--wait 40]

It serves FILE (and its layout, FILE.rbl, when there is one) with `rerun --serve-web`, opens
the viewer in Debian's `chromium` (software WebGL) and captures the page over the DevTools
protocol once the viewer has had `--wait` seconds to load and lay out the recording's blueprint. This is how the default view of a recording is checked:
the 3D eye, the panels and the plot legends exactly as a reviewer first sees them.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

from websockets.sync.client import connect

# A headless page counts as hidden; unthrottled, the viewer keeps ingesting and drawing.
_NO_THROTTLING = ["--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                  "--disable-backgrounding-occluded-windows"]  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_json(url: str, timeout_s: float) -> list | dict:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return json.loads(r.read())
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit(f"no answer from {url} in {timeout_s:.0f} s") from None
            time.sleep(0.3)


def capture(ws_url: str, width: int, height: int) -> bytes:
    with connect(ws_url, max_size=None) as ws:
        ws.send(json.dumps({"id": 1, "method": "Emulation.setDeviceMetricsOverride", "params": {
            "width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}}))  # fmt: skip
        ws.send(json.dumps({"id": 2, "method": "Page.captureScreenshot", "params": {"format": "png"}}))
        while True:
            msg = json.loads(ws.recv())
            if msg.get("id") == 2:
                return base64.b64decode(msg["result"]["data"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("recording", type=Path, help="The .rrd file.")
    p.add_argument("-o", "--out", type=Path, required=True, help="The PNG to write.")
    p.add_argument("--wait", type=float, default=40.0, help="Seconds the viewer gets to load.")
    p.add_argument("--size", default="1600x900", help="Window size, WIDTHxHEIGHT.")
    args = p.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("chromium not found (Debian: apt-get install chromium)")
    width, height = (int(v) for v in args.size.split("x"))
    web, grpc, devtools = free_port(), free_port(), free_port()
    files = [str(args.recording)]
    if args.recording.with_suffix(".rbl").is_file():
        files.append(str(args.recording.with_suffix(".rbl")))
    server = subprocess.Popen(["rerun", "--serve-web", *files, "--web-viewer-port",
                               str(web), "--port", str(grpc)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)  # fmt: skip
    source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        chrome = subprocess.Popen([browser, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                                   "--enable-unsafe-swiftshader", *_NO_THROTTLING, f"--window-size={width},{height}",
                                   f"--remote-debugging-port={devtools}", f"--user-data-dir={profile}",
                                   f"http://127.0.0.1:{web}/?url={source}"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)  # fmt: skip
        try:
            pages = wait_for_json(f"http://127.0.0.1:{devtools}/json/list", 30)
            page = next(t for t in pages if t.get("type") == "page")
            time.sleep(args.wait)
            args.out.write_bytes(capture(page["webSocketDebuggerUrl"], width, height))
        finally:
            # `rerun` is a launcher: its viewer binary and chromium's helpers are children, so
            # the whole process groups go.
            for proc in (chrome, server):
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(10)
    print(json.dumps({"recording": str(args.recording), "screenshot": str(args.out)}))


if __name__ == "__main__":
    main()
