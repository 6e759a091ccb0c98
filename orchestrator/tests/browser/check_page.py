"""Opens one HTML file in headless Chromium and prints what the browser saw.

usage: python3 check_page.py CHROMIUM PAGE.html [SCREENSHOT.png]

It drives the browser over the DevTools protocol on a pipe (Chromium's
--remote-debugging-pipe: commands in on fd 3, replies and events out on fd 4,
each message JSON ended by a NUL byte), so it needs nothing beyond the
standard library and opens no port. It prints one JSON object:

  requests    every URL the page asked for (Network.requestWillBeSent),
              the page itself included; data: URLs cut to their first 40
              characters
  console     console messages of level error or warning
  exceptions  uncaught exceptions
  log         browser log entries of level error or warning
  dom         counts read from the loaded page (see PROBE)
  pdf_pages   pages of the page printed to PDF

Everything ends within DEADLINE seconds: on time-out the browser is killed
and the script exits 3.
"""

from __future__ import annotations

import base64
import json
import os
import re
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DEADLINE = 90.0

# Read once the page and its fonts are loaded. An SVG counts as rendered
# when the browser laid it out at a visible size.
PROBE = """
(async () => {
  await document.fonts.ready;
  const visible = (el) => {
    const r = el.getBoundingClientRect();
    return r.width > 100 && r.height > 50;
  };
  const svgs = [...document.querySelectorAll('svg')];
  return JSON.stringify({
    svg: svgs.length,
    svg_rendered: svgs.filter(visible).length,
    figures: document.querySelectorAll('figure').length,
    figcaptions: [...document.querySelectorAll('figcaption')].map((f) => f.textContent.trim()),
    tables: document.querySelectorAll('table').length,
    table_rows: [...document.querySelectorAll('table')].map((t) => t.rows.length),
    headings: [...document.querySelectorAll('h1, h2')].map((h) => h.textContent.trim()),
    fonts_loaded: [...document.fonts].filter((f) => f.status === 'loaded').map((f) => f.family.replace(/"/g, '')),
    svg_text_font: [...new Set([...document.querySelectorAll('svg text')].map((t) => getComputedStyle(t).fontFamily.replace(/"/g, '')))],
  });
})()
"""

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--remote-debugging-pipe",
]


class Browser:
    def __init__(self, chromium: str, profile: str):
        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()

        def as_fds_3_and_4() -> None:
            # Through fresh copies: a pipe end may already be fd 3 or 4,
            # and dup2 onto itself would keep it close-on-exec.
            cmd, out = os.dup(cmd_r), os.dup(out_w)
            os.dup2(cmd, 3)
            os.dup2(out, 4)

        self.proc = subprocess.Popen(
            [chromium, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
            preexec_fn=as_fds_3_and_4,
            close_fds=False,  # every other descriptor is close-on-exec already
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        os.close(cmd_r)
        os.close(out_w)
        self._buf = b""
        self._next_id = 0
        self.events: list[dict] = []

    def _read(self, deadline: float) -> dict:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from the browser in time")
            ready, _, _ = select.select([self._out_r], [], [], left)
            if ready:
                chunk = os.read(self._out_r, 1 << 20)
                if not chunk:
                    raise EOFError("the browser closed its pipe")
                self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, deadline: float, session: str | None = None, **params) -> dict:
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            self.events.append(reply)

    def wait_for(self, event: str, deadline: float) -> None:
        if any(e.get("method") == event for e in self.events):
            return
        while True:
            msg = self._read(deadline)
            self.events.append(msg)
            if msg.get("method") == event:
                return

    def drain(self, seconds: float) -> None:
        """Collects events for a while (late requests, console messages)."""
        end = time.monotonic() + seconds
        try:
            while True:
                self.events.append(self._read(end))
        except TimeoutError:
            pass


def main() -> int:
    chromium, page = sys.argv[1], Path(sys.argv[2]).resolve()
    deadline = time.monotonic() + DEADLINE
    with tempfile.TemporaryDirectory() as profile:
        b = Browser(chromium, profile)
        try:
            target = b.call("Target.createTarget", deadline, url="about:blank")["targetId"]
            session = b.call("Target.attachToTarget", deadline, targetId=target, flatten=True)["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                b.call(f"{domain}.enable", deadline, session)
            b.call("Page.navigate", deadline, session, url=page.as_uri())
            b.wait_for("Page.loadEventFired", deadline)
            dom = b.call(
                "Runtime.evaluate", deadline, session, expression=PROBE, awaitPromise=True, returnByValue=True
            )
            b.drain(1.0)
            pdf = base64.b64decode(b.call("Page.printToPDF", deadline, session)["data"])
            if len(sys.argv) > 3:
                shot = b.call("Page.captureScreenshot", deadline, session, captureBeyondViewport=True)
                Path(sys.argv[3]).write_bytes(base64.b64decode(shot["data"]))
            b.call("Browser.close", deadline)
        except (TimeoutError, EOFError) as e:
            b.proc.kill()
            b.proc.wait()
            print(f"check_page: {e}; browser stderr: {b.proc.stderr.read().decode()[-2000:]}", file=sys.stderr)
            return 3
        try:
            b.proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            b.proc.kill()
            b.proc.wait()

    def params(name: str) -> list[dict]:
        return [e["params"] for e in b.events if e.get("method") == name]

    if "exceptionDetails" in dom:
        print(f"check_page: the probe failed: {dom['exceptionDetails']}", file=sys.stderr)
        return 3
    result = {
        "page": page.as_uri(),
        "requests": [
            url[:40] if url.startswith("data:") else url
            for url in (p["request"]["url"] for p in params("Network.requestWillBeSent"))
        ],
        "console": [
            " ".join(str(a.get("value", a.get("description", ""))) for a in p["args"])
            for p in params("Runtime.consoleAPICalled")
            if p["type"] in ("error", "warning", "assert")
        ],
        "exceptions": [p["exceptionDetails"].get("text", "") for p in params("Runtime.exceptionThrown")],
        "log": [p["entry"]["text"] for p in params("Log.entryAdded") if p["entry"]["level"] in ("error", "warning")],
        "dom": json.loads(dom["result"]["value"]),
        "pdf_pages": len(re.findall(rb"/Type\s*/Page\b", pdf)),
    }
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
