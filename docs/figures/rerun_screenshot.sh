#!/usr/bin/env bash
# A screenshot of the Rerun web viewer showing a recording, with the blueprint the recording
# carries (irmap's: world view, scan view, time series), at the end of its timeline.
#
#   docs/figures/rerun_screenshot.sh SESSION.rrd OUT.png [WIDTHxHEIGHT]   (default 1600x1000)
#
# e.g. irmap run --config configs/room.yaml -q        (writes logs/room-seed0/session.rrd)
#      docs/figures/rerun_screenshot.sh logs/room-seed0/session.rrd docs/figures/rerun_view.png
#
# Needs `rerun` on PATH (the rerun-sdk the project depends on; it bundles the web viewer) and
# the Debian packages chromium and python3 (standard library only). No display and no GPU:
# headless Chromium draws the viewer's WebGL2 with SwiftShader, on the CPU.
#
# How: `rerun --serve-web` serves the web viewer and the recording (gRPC) on free ports of
# 127.0.0.1; headless Chromium, driven over the DevTools protocol on a pipe, opens the viewer,
# waits until its canvas is shown and then until two screenshots 2 s apart are identical (the
# recording has loaded and the views have settled), and writes the last one. About 20-35 s
# for the sample session, 1-2 minutes for a whole room session.
# The viewer marks the picture "Software rasterizer" (SwiftShader), and the height it gives the
# time panel at the bottom varies from run to run (about 150 or 250 px at 1000 px, as the data
# arrive before or after the panel is first laid out): run it again for the other.
# A fixed `chromium --screenshot` does not work here: it fires at the page's load event, while
# the viewer's wasm is still starting, and --virtual-time-budget does not wait for that either.
set -euo pipefail

if [ $# -lt 2 ] || [ $# -gt 3 ]; then
    echo "usage: $0 SESSION.rrd OUT.png [WIDTHxHEIGHT]" >&2
    exit 2
fi
rrd=$1
out=$2
size=${3:-1600x1000}
[ -f "$rrd" ] || { echo "$0: no such recording: $rrd" >&2; exit 2; }
for cmd in rerun chromium python3 setsid; do
    command -v "$cmd" >/dev/null || { echo "$0: needs $cmd on PATH" >&2; exit 2; }
done

tmp=$(mktemp -d)
server=
cleanup() {
    if [ -n "$server" ]; then
        kill -- "-$server" 2>/dev/null || true      # the server's own process group
        wait "$server" 2>/dev/null || true
    fi
    rm -rf "$tmp"
}
trap cleanup EXIT

# Two free ports on the loopback interface: the web viewer's (HTTP) and the recording's (gRPC).
read -r web_port grpc_port < <(python3 -c '
import socket
socks = [socket.socket() for _ in range(2)]
for s in socks:
    s.bind(("127.0.0.1", 0))
print(*(s.getsockname()[1] for s in socks))
for s in socks:
    s.close()')

# --serve-web rather than --web-viewer: the latter also tries to open a browser of its own.
setsid rerun --serve-web --bind 127.0.0.1 --web-viewer-port "$web_port" --port "$grpc_port" "$rrd" \
    >"$tmp/rerun.log" 2>&1 &
server=$!

url="http://127.0.0.1:$web_port/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A$grpc_port%2Fproxy"
if ! python3 - "$url" "$out" "$size" "$tmp" <<'PY'
import base64, json, os, signal, socket, subprocess, sys, time, urllib.request

url, out, size, tmp = sys.argv[1:5]
width, height = (int(v) for v in size.lower().split("x"))
START_S, SETTLE_S, STEP_S, MAX_S = 60, 5, 2, 180   # viewer shown / let it draw / between shots / all


def wait_for_server(deadline):
    """Until the web viewer answers over HTTP and the gRPC port accepts connections."""
    grpc_port = int(url.rsplit("%3A", 1)[1].split("%2F")[0])
    while True:
        try:
            urllib.request.urlopen(url.split("?")[0], timeout=2).read()
            socket.create_connection(("127.0.0.1", grpc_port), timeout=2).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                sys.exit("the rerun server did not come up; its log:\n" + open(os.path.join(tmp, "rerun.log")).read())
            time.sleep(0.25)


# Chromium reads DevTools commands on fd 3 and writes replies on fd 4 (--remote-debugging-pipe).
to_chrome_r, to_chrome_w = os.pipe()
from_chrome_r, from_chrome_w = os.pipe()


def child_fds():
    os.dup2(to_chrome_r, 3)
    os.dup2(from_chrome_w, 4)


wait_for_server(time.monotonic() + 30)
chrome = subprocess.Popen(
    ["chromium", "--headless=new", "--no-sandbox", "--remote-debugging-pipe",
     "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
     f"--window-size={width},{height}", "--hide-scrollbars", "--no-first-run", "--no-default-browser-check",
     f"--user-data-dir={os.path.join(tmp, 'profile')}", "about:blank"],
    preexec_fn=child_fds, pass_fds=(3, 4), start_new_session=True, stdin=subprocess.DEVNULL,
    stdout=open(os.path.join(tmp, "chromium.log"), "w"), stderr=subprocess.STDOUT)
os.close(to_chrome_r)
os.close(from_chrome_w)
pending, next_id = b"", 0


def call(method, params=None, session=None):
    """Send one DevTools command and return its result (events in between are dropped)."""
    global pending, next_id
    next_id += 1
    msg = {"id": next_id, "method": method, "params": params or {}}
    if session:
        msg["sessionId"] = session
    os.write(to_chrome_w, json.dumps(msg).encode() + b"\0")
    while True:
        while b"\0" not in pending:
            chunk = os.read(from_chrome_r, 1 << 20)
            if not chunk:
                raise EOFError("chromium closed the DevTools pipe; see its log")
            pending += chunk
        raw, pending = pending.split(b"\0", 1)
        reply = json.loads(raw)
        if reply.get("id") == next_id:
            if "error" in reply:
                raise RuntimeError(f"{method}: {reply['error']}")
            return reply.get("result", {})


try:
    target = call("Target.createTarget", {"url": "about:blank"})["targetId"]
    page = call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
    call("Emulation.setDeviceMetricsOverride",
         {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, session=page)
    t0 = time.monotonic()
    call("Page.navigate", {"url": url}, session=page)
    # The viewer's index.html shows its canvas (class "visible") once the wasm app runs.
    shown = "(c => !!c && c.classList.contains('visible'))(document.getElementById('the_canvas_id'))"
    while not call("Runtime.evaluate", {"expression": shown, "returnByValue": True},
                   session=page)["result"].get("value"):
        if time.monotonic() - t0 > START_S:
            raise TimeoutError(f"the viewer did not start within {START_S} s")
        time.sleep(0.5)
    time.sleep(SETTLE_S)
    previous = None
    while True:
        shot = base64.b64decode(call("Page.captureScreenshot", {"format": "png"}, session=page)["data"])
        if shot == previous:
            break
        if time.monotonic() - t0 > MAX_S:
            print(f"the view was still changing after {MAX_S} s; keeping the last screenshot", file=sys.stderr)
            break
        previous = shot
        time.sleep(STEP_S)
    with open(out, "wb") as f:
        f.write(shot)
    print(f"{out}: {width}x{height}, {len(shot) // 1024} KiB, {time.monotonic() - t0:.0f} s after opening the viewer")
finally:
    try:
        call("Browser.close")
    except (EOFError, OSError, RuntimeError):
        pass
    try:
        chrome.wait(timeout=15)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(chrome.pid, signal.SIGKILL)      # helpers left in its session, if any
    except ProcessLookupError:
        pass
    chrome.wait()
PY
then
    echo "$0: the screenshot failed; the rerun server's log:" >&2
    cat "$tmp/rerun.log" >&2
    exit 1
fi
