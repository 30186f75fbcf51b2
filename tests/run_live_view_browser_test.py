#!/usr/bin/python3
"""The live view in a real headless browser, during a run.

Starts ship_server (loopback, port 0, a tokens file, --metrics_listen=127.0.0.1:0 with
--metrics_port_file) and ship_sim --server on a paced paper scenario (--realtime_factor) as
principal alice, then headless chromium driven over the DevTools protocol (a minimal
websocket client below: python3-websocket is not needed). The page is opened at
/live#token=<alice's token>&session=<id> (the token in the fragment, sent only as a header)
and its test hooks on #plots are read twice, 2 s apart:

  - it shows steps, and the last seq and the update count grow between the two reads;
  - the steps it holds are exactly the server's (GET /api/sessions/<id>/steps) up to its last
    seq, and its last position is the server's for that seq;
  - the track plot has drawn paths, and the token is no longer in the address bar.

Then ship_sim is killed (the session stays open, its steps stop) and the same check must
fail: a page that does not update is caught. Skipped (77) without chromium.
With SHIPCTL_LIVE_VIEW_SCREENSHOT=<file.png> it also saves a screenshot of the page.

  run_live_view_browser_test.py SHIP_SERVER SHIP_SIM SOURCE_DIR
"""
import base64
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

ALICE = "alice-live-view-token-0123"
ADMIN = "admin-live-view-token-0123"
# 300 s of the paper scenario at 10x real time: 30 s of steps (20 a second at Ta = 0.5 s),
# room for a slow chromium start on a loaded machine; the check needs about 5 s of them, and
# the run is killed as soon as it has passed (the ring's 600 steps hold the whole run).
SCENARIO_S = 300
REALTIME_FACTOR = 10
READ_GAP_S = 2.0


class Failure(Exception):
    pass


def wait_for(what, predicate, timeout_s, interval_s=0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise Failure(f"timed out after {timeout_s} s waiting for {what}")


def http_json(url, token=None):
    request = urllib.request.Request(url)
    if token:
        request.add_header("Authorization", "Bearer " + token)
    with urllib.request.urlopen(request, timeout=5) as response:
        return json.loads(response.read().decode())


class WebSocket:
    """Just enough of RFC 6455 for the DevTools protocol: text frames, client-masked."""

    def __init__(self, url):
        m = re.match(r"ws://([^/:]+):(\d+)(/.*)", url)
        if not m:
            raise Failure(f"not a ws:// url: {url}")
        self.sock = socket.create_connection((m.group(1), int(m.group(2))), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {m.group(3)} HTTP/1.1\r\nHost: {m.group(1)}:{m.group(2)}\r\n"
                           "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(1)
            if not chunk:
                raise Failure("DevTools closed the websocket handshake")
            head += chunk
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise Failure(f"DevTools refused the websocket: {head[:200]!r}")
        self.next_id = 0

    def _recv_exact(self, n):
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            if not chunk:
                raise Failure("DevTools closed the websocket")
            data += chunk
        return data

    def send_text(self, text):
        payload = text.encode()
        header = bytes([0x81])
        n = len(payload)
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 65536:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        self.sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def recv_text(self):
        message = b""
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._recv_exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._recv_exact(8))[0]
            payload = self._recv_exact(n)
            opcode = b0 & 0x0F
            if opcode == 0x8:
                raise Failure("DevTools closed the websocket")
            if opcode == 0x9:  # ping: answer with a (masked) pong
                mask = os.urandom(4)
                self.sock.sendall(bytes([0x8A, 0x80 | len(payload)]) + mask +
                                  bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
                continue
            if opcode in (0x0, 0x1):
                message += payload
                if b0 & 0x80:
                    return message.decode()

    def call(self, method, **params):
        """One DevTools command; events that arrive meanwhile are dropped."""
        self.next_id += 1
        self.send_text(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self.recv_text())
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise Failure(f"{method}: {reply['error']}")
                return reply.get("result", {})


def page_hooks(ws):
    """The test hooks of #plots (live.html), as the page has them now."""
    result = ws.call("Runtime.evaluate", returnByValue=True, expression="""(() => {
        const p = document.getElementById("plots");
        if (!p) return null;
        const paths = document.querySelectorAll("#plot-track path");
        return {session: p.dataset.session, steps: Number(p.dataset.steps),
                lastSeq: p.dataset.lastSeq === "" ? null : Number(p.dataset.lastSeq),
                lastX: p.dataset.lastX, lastY: p.dataset.lastY,
                updates: Number(p.dataset.updates), trackPaths: paths.length,
                status: document.getElementById("status").textContent, href: location.href};
    })()""")
    return result.get("result", {}).get("value")


def check_page_updates(ws, live, session_id):
    """Two reads READ_GAP_S apart. Raises Failure unless the page shows the session's steps,
    growing, exactly as the server has them."""
    first = page_hooks(ws)
    time.sleep(READ_GAP_S)
    second = page_hooks(ws)
    if first is None or second is None:
        raise Failure("the page has no #plots element")
    if second["session"] != session_id:
        raise Failure(f"the page follows {second['session']!r}, not {session_id}")
    if not second["steps"] > 0 or second["lastSeq"] is None:
        raise Failure(f"the page shows no steps: {second}")
    if not (second["lastSeq"] > (first["lastSeq"] or -1) and
            second["updates"] > first["updates"]):
        raise Failure(f"the page did not update in {READ_GAP_S} s: first {first}, then {second}")
    if ALICE in second["href"]:
        raise Failure(f"the token is still in the address bar: {second['href']}")
    if second["trackPaths"] < 2:
        raise Failure(f"the track plot drew {second['trackPaths']} paths, want the reference "
                      "and the measured track")
    # What the server has, against what the page shows.
    kept = http_json(f"{live}/api/sessions/{session_id}/steps", ALICE)["steps"]
    upto = [s for s in kept if s["seq"] <= second["lastSeq"]]
    if len(upto) != second["steps"]:
        raise Failure(f"the page holds {second['steps']} steps up to seq {second['lastSeq']}, "
                      f"the server {len(upto)}")
    last = upto[-1]
    if last["seq"] != second["lastSeq"]:
        raise Failure(f"the page's last seq {second['lastSeq']} is not a seq of the server's")
    if float(second["lastX"]) != last["x_m"] or float(second["lastY"]) != last["y_m"]:
        raise Failure(f"the page's last position ({second['lastX']}, {second['lastY']}) is not "
                      f"the server's ({last['x_m']}, {last['y_m']}) at seq {last['seq']}")
    return first, second


def main():
    if len(sys.argv) != 4:
        print(__doc__.strip().splitlines()[-1])
        return 2
    server_bin, sim_bin, src = sys.argv[1:]
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if not chromium:
        if os.environ.get("CI") == "true":
            print("FAIL: no chromium under CI=true (scripts/install-deps.sh installs it)")
            return 1
        print("SKIP: no chromium (apt-get install chromium)")
        return 77
    started = time.monotonic()
    work = tempfile.mkdtemp(prefix="live_view_browser.")
    procs = []

    def spawn(args, log):
        p = subprocess.Popen(args, stdout=subprocess.DEVNULL,
                             stderr=open(os.path.join(work, log), "w"),
                             start_new_session=True)
        procs.append(p)
        return p

    try:
        tokens = os.path.join(work, "tokens")
        with open(tokens, "w") as f:
            f.write(f"{ALICE} alice\n{ADMIN} ops admin\n")
        os.chmod(tokens, 0o600)
        port_file = os.path.join(work, "server.port")
        metrics_port_file = os.path.join(work, "metrics.port")
        server = spawn([server_bin, "--listen=127.0.0.1:0", f"--port_file={port_file}",
                        "--metrics_listen=127.0.0.1:0", f"--metrics_port_file={metrics_port_file}",
                        f"--tokens_file={tokens}"], "server.log")
        wait_for("ship_server's port file", lambda: server.poll() is not None or
                 (os.path.exists(port_file) and os.path.getsize(port_file) > 0), 30)
        if server.poll() is not None:
            raise Failure("ship_server exited at start")
        address = open(port_file).read().strip()
        live = "http://" + open(metrics_port_file).read().strip()

        scenario = os.path.join(work, "paper.textproto")
        text = open(os.path.join(src, "sim/scenarios/paper.textproto")).read()
        text = re.sub(r"(?m)^duration_s: .*$", f"duration_s: {SCENARIO_S}", text)
        text = re.sub(r"(?m)^metrics_start_s: .*$", "metrics_start_s: 0", text)
        open(scenario, "w").write(text)
        sim = spawn([sim_bin, f"--scenario={scenario}", f"--server={address}",
                     f"--token={ALICE}", f"--realtime_factor={REALTIME_FACTOR}", "--quiet"],
                    "sim.log")

        def stepping_session():
            sessions = http_json(f"{live}/api/sessions", ADMIN)["sessions"]
            return next((s["session_id"] for s in sessions if s["steps"] > 0), None)
        session_id = wait_for("the run's session to step", stepping_session, 20, 0.1)

        profile = os.path.join(work, "profile")
        spawn([chromium, "--headless=new", "--no-sandbox", "--disable-gpu",
               "--disable-dev-shm-usage", "--no-first-run", "--no-default-browser-check",
               "--disable-extensions", "--disable-background-networking", "--disable-sync",
               f"--user-data-dir={profile}", "--remote-debugging-port=0", "about:blank"],
              "chromium.log")
        active = os.path.join(profile, "DevToolsActivePort")
        wait_for("chromium's DevToolsActivePort", lambda: os.path.exists(active) and
                 len(open(active).read().split()) >= 2, 30)
        devtools_port = open(active).read().split()[0]
        targets = wait_for("a page target", lambda: [
            t for t in http_json(f"http://127.0.0.1:{devtools_port}/json/list")
            if t.get("type") == "page"], 10)
        ws = WebSocket(targets[0]["webSocketDebuggerUrl"])
        url = f"{live}/live#token={ALICE}&session={session_id}"
        ws.call("Page.navigate", url=url)
        wait_for("the page to show steps", lambda: (page_hooks(ws) or {}).get("steps", 0) > 0,
                 15, 0.2)

        first, second = check_page_updates(ws, live, session_id)
        print(f"live view updates: seq {first['lastSeq']} -> {second['lastSeq']}, "
              f"{second['steps']} steps shown, {second['updates']} updates; "
              f"status: {second['status']}")
        if sim.poll() is not None:
            raise Failure("ship_sim ended before the check was done (raise SCENARIO_S)")
        if os.environ.get("SHIPCTL_LIVE_VIEW_SCREENSHOT"):  # to look at the page by hand
            ws.call("Emulation.setDeviceMetricsOverride", width=1400, height=1500,
                    deviceScaleFactor=1, mobile=False)
            time.sleep(1.0)
            shot = ws.call("Page.captureScreenshot", format="png")["data"]
            with open(os.environ["SHIPCTL_LIVE_VIEW_SCREENSHOT"], "wb") as f:
                f.write(base64.b64decode(shot))

        # The steps stop (the session stays open): the same check must now fail.
        sim.send_signal(signal.SIGKILL)
        sim.wait()
        time.sleep(1.0)  # a poll in flight lands
        try:
            check_page_updates(ws, live, session_id)
        except Failure as e:
            print(f"with the steps stopped the check fails, as it must: {e}")
        else:
            raise Failure("the check passed although no step was made: it cannot fail")
        print(f"PASS in {time.monotonic() - started:.1f} s")
        return 0
    except (Failure, OSError, urllib.error.URLError) as e:
        print(f"FAIL: {e}")
        for log in ("server.log", "sim.log", "chromium.log"):
            path = os.path.join(work, log)
            if os.path.exists(path):
                print(f"--- {log}")
                print("".join(open(path, errors="replace").readlines()[-20:]))
        return 1
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for p in procs:
            p.wait()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
