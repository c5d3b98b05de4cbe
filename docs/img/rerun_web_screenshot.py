"""Screenshot a page once it has rendered, through Chromium's DevTools protocol (docs only).

The Rerun web viewer loads a large wasm module and compiles its shaders on the CPU here, which
takes about a minute, so ``chromium --screenshot`` (which fires at page load) only catches the
"Starting viewer..." screen. This drives an already running headless Chromium instead (started
with ``--remote-debugging-port=9222``), waits, and captures. See docs/visualization.md.

Usage: python rerun_web_screenshot.py URL OUT.png [WAIT_SECONDS] [WIDTHxHEIGHT]
"""

from __future__ import annotations

import asyncio
import base64
import json
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import websockets

DEVTOOLS = "http://127.0.0.1:9222/json"


def _page_socket() -> str:
    for _ in range(50):
        try:
            with urllib.request.urlopen(DEVTOOLS) as response:
                targets = json.load(response)
            return str(next(t for t in targets if t["type"] == "page")["webSocketDebuggerUrl"])
        except (OSError, StopIteration):
            time.sleep(0.2)
    msg = f"no Chromium page at {DEVTOOLS} (start it with --remote-debugging-port=9222)"
    raise SystemExit(msg)


async def _capture(url: str, out: Path, wait_s: float, width: int, height: int) -> None:
    async with websockets.connect(_page_socket(), max_size=200_000_000) as socket:
        counter = 0

        async def call(method: str, **params: Any) -> dict[str, Any]:
            nonlocal counter
            counter += 1
            await socket.send(json.dumps({"id": counter, "method": method, "params": params}))
            while True:
                reply = json.loads(await socket.recv())
                if reply.get("id") == counter:
                    return dict(reply)

        await call("Page.enable")
        await call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait_s)
        shot = await call("Page.captureScreenshot", format="png")
        out.write_bytes(base64.b64decode(shot["result"]["data"]))


def main() -> None:
    url, out = sys.argv[1], Path(sys.argv[2])
    wait_s = float(sys.argv[3]) if len(sys.argv) > 3 else 90.0
    width, height = (int(v) for v in (sys.argv[4] if len(sys.argv) > 4 else "1600x1000").split("x"))
    asyncio.run(_capture(url, out, wait_s, width, height))
    print(f"saved {out}")


if __name__ == "__main__":
    main()
