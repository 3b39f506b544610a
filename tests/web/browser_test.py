#!/usr/bin/env python3
"""The web view in a real browser: headless Chromium, driven over the
DevTools protocol (a small client on the `websockets` package), loads the
page of a running motiond, checks that it shows the expected robots,
selects a session, checks that the live plot advances (the samples drawn
and the newest tick drawn both grow between two reads, and the canvases
have ink on them), and saves a screenshot.

Run by tests/web.rs against its own daemon; by hand:
    python3 tests/web/browser_test.py --url http://127.0.0.1:8080/ \
        --session s1 --robots sim --screenshot /tmp/web_view.png
Exit status 0 when every check passed; otherwise 1 with the reason.
"""

import argparse
import asyncio
import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request

import websockets


class Failed(Exception):
    """A check of the page failed."""


class DevTools:
    """One DevTools protocol connection to a page: calls in order, events
    kept for the exceptions the page threw."""

    def __init__(self, ws):
        self.ws = ws
        self.next_id = 0
        self.exceptions = []
        self.console = []

    async def call(self, method, **params):
        self.next_id += 1
        my_id = self.next_id
        await self.ws.send(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            msg = json.loads(await asyncio.wait_for(self.ws.recv(), 30))
            if msg.get("id") == my_id:
                if "error" in msg:
                    raise Failed(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if msg.get("method") == "Runtime.exceptionThrown":
                details = msg["params"]["exceptionDetails"]
                self.exceptions.append(details.get("exception", {}).get("description") or details.get("text"))
            elif msg.get("method") == "Runtime.consoleAPICalled":
                args = msg["params"].get("args", [])
                self.console.append(" ".join(str(a.get("value", a.get("description", ""))) for a in args))

    async def evaluate(self, expression):
        """The value of a JavaScript expression (awaited if a promise)."""
        r = await self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise Failed(f"{expression}: {r['exceptionDetails'].get('text')}")
        return r["result"].get("value")

    async def wait_for(self, expression, what, timeout=15.0):
        """Polls until `expression` is truthy; returns its value."""
        deadline = time.monotonic() + timeout
        while True:
            value = await self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise Failed(f"timed out after {timeout} s waiting for {what}")
            await asyncio.sleep(0.1)


def start_chromium(binary, profile, log):
    """Headless Chromium with a DevTools port of its choosing; returns the
    process and the port (read from DevToolsActivePort)."""
    args = [
        binary,
        "--headless",
        "--no-sandbox",  # root in CI; the page is our own
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-extensions",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--window-size=1400,1000",
        "--remote-debugging-address=127.0.0.1",
        "--remote-debugging-port=0",
        f"--user-data-dir={profile}",
        "about:blank",
    ]
    proc = subprocess.Popen(args, stdout=log, stderr=log, stdin=subprocess.DEVNULL)
    port_file = os.path.join(profile, "DevToolsActivePort")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise Failed(f"chromium exited with {proc.returncode}")
        try:
            with open(port_file) as f:
                port = int(f.readline().strip())
            return proc, port
        except (OSError, ValueError):
            time.sleep(0.1)
    raise Failed("chromium did not open its DevTools port within 30 s")


def page_socket(port):
    """The WebSocket URL of the browser's first page."""
    deadline = time.monotonic() + 10
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                targets = json.load(r)
            for t in targets:
                if t.get("type") == "page":
                    return t["webSocketDebuggerUrl"]
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise Failed("no page target in the browser")
        time.sleep(0.1)


async def check_page(ws_url, args):
    async with websockets.connect(ws_url, max_size=64 * 1024 * 1024, open_timeout=10) as ws:
        dt = DevTools(ws)
        await dt.call("Page.enable")
        await dt.call("Runtime.enable")
        await dt.call("Emulation.setDeviceMetricsOverride", width=1400, height=1000, deviceScaleFactor=1, mobile=False)
        await dt.call("Page.navigate", url=args.url)
        await dt.wait_for("document.readyState === 'complete'", "the page to load")
        if args.token:
            # Auth is on: the page asks for a token once, then keeps it
            # for the tab.
            await dt.wait_for("!document.getElementById('login').hidden", "the token form")
            await dt.evaluate(f"document.getElementById('token').value = {json.dumps(args.token)}")
            await dt.evaluate("document.querySelector('#login button').click()")
            await dt.wait_for("document.getElementById('login').hidden", "the form to go once the token is given")

        # The fleet table shows the robots (refreshed from /api/fleet).
        want = [r for r in args.robots.split(",") if r]
        shown = await dt.wait_for(
            "(() => { const n = [...document.querySelectorAll('#robots tbody tr[data-robot]')]"
            ".map(tr => tr.dataset.robot); return n.length ? [...new Set(n)] : null; })()",
            "robots in the table",
        )
        missing = [r for r in want if r not in shown]
        if missing:
            raise Failed(f"robots {missing} not shown; the table has {shown}")
        state = await dt.wait_for(
            f"(() => {{ const b = document.querySelector('button[data-session=\"{args.session}\"]');"
            " return b && b.closest('tr').children[5].textContent; })()",
            f"session {args.session} in the table",
        )
        if "running" not in state:
            raise Failed(f"session {args.session} shows state {state!r}")

        # Choose the session, as a person would: click it.
        await dt.evaluate(f"document.querySelector('button[data-session=\"{args.session}\"]').click()")
        read = ("(() => { const p = document.getElementById('plots'); return "
                "[Number(p.dataset.samplesDrawn), Number(p.dataset.lastTick)]; })()")
        await dt.wait_for(f"{read}[0] > 0", "the first samples drawn")
        first = await dt.evaluate(read)
        await asyncio.sleep(1.5)
        second = await dt.evaluate(read)
        if not (second[0] > first[0] and second[1] > first[1]):
            raise Failed(f"the plot did not advance: (samples drawn, last tick) {first} then {second}")

        # Let the plot fill a little (for the picture, too).
        await asyncio.sleep(args.settle)

        # The data is drawn: each plot has its series' colours on it (the
        # page's own: phase, setpoint, measured), well beyond the legend's
        # swatches, which alone are ~30 pixels.
        ink = await dt.evaluate(
            "(() => { const count = (c, rgb) => {"
            " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;"
            " for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 200 && Math.abs(d[i] - rgb[0])"
            " + Math.abs(d[i + 1] - rgb[1]) + Math.abs(d[i + 2] - rgb[2]) < 60) n++; return n; };"
            " return { phase: count(document.getElementById('phase'), [0x6f, 0x42, 0xc1]),"
            " joints: [...document.querySelectorAll('#joints canvas')].map(c =>"
            " [count(c, [0x1f, 0x6f, 0xeb]), count(c, [0xd9, 0x48, 0x0f])]) }; })()"
        )
        if len(ink["joints"]) != args.joints:
            raise Failed(f"want {args.joints} joint plot(s), the page has {len(ink['joints'])}")
        if ink["phase"] < 100 or any(min(j) < 100 for j in ink["joints"]):
            raise Failed(f"a series is not drawn (pixels of its colour: phase, [setpoint, measured] per joint): {ink}")
        status = await dt.evaluate("document.getElementById('watch-status').textContent")
        if dt.exceptions:
            raise Failed(f"the page threw: {dt.exceptions}")

        # The page down to the end of its content (not the empty window).
        height = await dt.evaluate("Math.ceil(document.querySelector('main').getBoundingClientRect().bottom) + 8")
        clip = {"x": 0, "y": 0, "width": 1400, "height": min(max(int(height), 200), 1000), "scale": 1}
        shot = await dt.call("Page.captureScreenshot", format="png", clip=clip)
        data = base64.b64decode(shot["data"])
        os.makedirs(os.path.dirname(os.path.abspath(args.screenshot)), exist_ok=True)
        tmp = args.screenshot + ".tmp"
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, args.screenshot)

        if args.token:
            # Reloaded, the tab still has its token: no form, robots shown.
            await dt.call("Page.reload")
            await dt.wait_for("document.readyState === 'complete' && "
                              "document.querySelectorAll('#robots tbody tr[data-robot]').length > 0",
                              "the robots after a reload")
            if not await dt.evaluate("document.getElementById('login').hidden"):
                raise Failed("the page asked for the token again after a reload")
            kept = await dt.evaluate("sessionStorage.getItem('motion.token')")
            if kept != args.token:
                raise Failed("the token is not the one kept in sessionStorage")
        if dt.exceptions:
            raise Failed(f"the page threw: {dt.exceptions}")
        return {
            "robots": shown,
            "samples_drawn": [first[0], second[0]],
            "last_tick": [first[1], second[1]],
            "ink": ink,
            "status": status,
            "asked_for_token": bool(args.token),
            "screenshot_bytes": len(data),
        }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", required=True, help="the web view, e.g. http://127.0.0.1:8080/")
    p.add_argument("--session", required=True, help="a live session id to select, e.g. s1")
    p.add_argument("--robots", default="", help="robots the table must show, comma-separated")
    p.add_argument("--token", default="", help="a viewer token to type in when the page asks (auth on)")
    p.add_argument("--joints", type=int, default=1, help="joint plots the session must get")
    p.add_argument("--screenshot", required=True, help="PNG file to write")
    p.add_argument("--settle", type=float, default=3.0, help="seconds of plot before the screenshot")
    p.add_argument("--chromium", default=shutil.which("chromium") or "chromium")
    args = p.parse_args()

    profile = tempfile.mkdtemp(prefix="motion-chromium-")
    log_path = os.path.join(profile, "chromium.log")
    proc = None
    try:
        with open(log_path, "wb") as log:
            proc, port = start_chromium(args.chromium, profile, log)
            result = asyncio.run(check_page(page_socket(port), args))
        print("web view in chromium: ok:", json.dumps(result))
        return 0
    except (Failed, OSError, asyncio.TimeoutError, websockets.exceptions.WebSocketException) as e:
        print(f"web view in chromium: FAILED: {e}", file=sys.stderr)
        try:
            with open(log_path, errors="replace") as f:
                tail = f.read()[-3000:]
            print(f"--- chromium log (tail) ---\n{tail}", file=sys.stderr)
        except OSError:
            pass
        return 1
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
